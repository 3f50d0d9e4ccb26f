//! report.html in a real headless browser (Debian's `chromium`; `.ci/run` installs it when
//! missing, and the test skips with a message where there is none): it renders without script
//! or resource errors, every figure has a non-zero size, nothing is fetched from a network,
//! and a screenshot is saved (its path is printed).

mod common;
use common::{driftfuse, SPEC};
use std::path::Path;
use std::process::Command;

const PIPELINE: &str = r#"name = "html"
[datasets.train]
sim = "short.toml"
seed = 1
[datasets.rerun]
sim = "short.toml"
seed = 2
[gyro]
topic = "/rlg/gyro"
field = "pulses"
[truth]
topic = "/truth/drift_dph"
field = "data"
[signals]
T_a = { topic = "/rlg/temperature/cavity_a", field = "temperature" }
T_h = { topic = "/rlg/temperature/housing", field = "temperature" }
I = { topic = "/rlg/photodiode", field = "data" }
v = { topic = "/rlg/dither", field = "data" }
[grid]
fit = "60s"
evaluation = "10s"
[models.eq1]
role = "baseline"
kind = "poly_ls"
features = ["T_a", "d/dt(T_a)@10min"]
terms = ["1", "T_a", "d/dt(T_a)@10min"]
[models.optical]
role = "submodel"
kind = "svr"
features = ["I", "T_a"]
c = 10.0
gamma = 0.3
solver = "smo"
[models.fused]
role = "fusion"
kind = "fusion"
members = ["eq1", "optical"]
rule = "inverse_variance"
cv = { folds = 3, guard = "20min" }
[evaluation]
bootstrap = { replicates = 20, block = "20min", seed = 7 }
protocols = [{ kind = "cross_dataset", train = ["train"], test = ["rerun"] }]
"#;

/// Records script errors and failed resource loads (capturing `error` events) and
/// `console.error` calls from the very start of the page.
const HEAD_PROBE: &str = "<script>window.__errs=[];window.addEventListener('error',function(e){window.__errs.push(String(e.message||(e.target&&e.target.tagName)||e.type));},true);var __ce=console.error;console.error=function(){window.__errs.push(Array.prototype.join.call(arguments,' '));__ce.apply(console,arguments);};</script>";

/// After load, writes the figure count, zero-size figures and errors into the DOM.
const BODY_PROBE: &str = "<script>window.addEventListener('load',function(){var f=document.querySelectorAll('figure svg');var z=0;for(var i=0;i<f.length;i++){var r=f[i].getBoundingClientRect();if(!(r.width>0&&r.height>0))z++;}var p=document.createElement('pre');p.id='driftfuse-check';p.textContent='RESULT figures='+f.length+' zero='+z+' errors='+window.__errs.length+' ['+window.__errs.join('|')+']';document.body.appendChild(p);});</script>";

fn chromium() -> Option<String> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .map(str::to_string)
}

fn browser(bin: &str, profile: &Path, extra: &[&str], url: &str) -> std::process::Output {
    Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--virtual-time-budget=5000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .output()
        .expect("run the browser")
}

#[test]
fn report_html_renders_in_a_headless_browser() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path();
    std::fs::write(dir.join("short.toml"), SPEC).expect("spec");
    std::fs::write(dir.join("p.toml"), PIPELINE).expect("pipeline");
    let out = driftfuse(
        &["run", "p.toml", "--out", "run", "--cache", "cache", "-q"],
        dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(dir.join("run/report.html")).expect("report.html");
    // Self-contained: no scripts, no fetched resources (only SVG namespace URIs name a host).
    assert!(!html.contains("<script"), "report.html carries no script");
    for attr in ["src=", "href=", "@import", "url("] {
        assert!(
            !html.contains(attr),
            "report.html must not load anything ({attr})"
        );
    }
    let n_svg = html.matches("<svg").count();
    assert_eq!(n_svg, 3, "Allan, bias against time, bias against signals");
    for f in [
        "e01-cross_dataset-rerun-allan.svg",
        "e01-cross_dataset-rerun-bias-time.svg",
        "e01-cross_dataset-rerun-bias-vs-signals.svg",
    ] {
        assert!(dir.join("run").join(f).is_file(), "{f}");
    }

    let Some(bin) = chromium() else {
        eprintln!(
            "skipped the browser check: no chromium on PATH (apt-get install chromium; .ci/run does)"
        );
        return;
    };
    let probe = html
        .replacen("<head>", &format!("<head>{HEAD_PROBE}"), 1)
        .replacen("</body>", &format!("{BODY_PROBE}</body>"), 1);
    std::fs::write(dir.join("probe.html"), probe).expect("probe");
    let url = format!("file://{}", dir.join("probe.html").display());
    let dom = browser(&bin, &dir.join("profile"), &["--dump-dom"], &url);
    let text = String::from_utf8_lossy(&dom.stdout);
    let result = text
        .split("id=\"driftfuse-check\">")
        .nth(1)
        .and_then(|r| r.split('<').next())
        .unwrap_or_else(|| {
            panic!(
                "no result in the DOM; browser stderr: {}",
                String::from_utf8_lossy(&dom.stderr)
            )
        });
    assert_eq!(
        result,
        format!("RESULT figures={n_svg} zero=0 errors=0 []"),
        "every figure drawn with a size, no errors"
    );

    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-html-screenshot.png");
    let url = format!("file://{}", dir.join("run/report.html").display());
    let out = browser(
        &bin,
        &dir.join("profile"),
        &[
            "--window-size=1280,3000",
            &format!("--screenshot={}", shot.display()),
        ],
        &url,
    );
    let size = std::fs::metadata(&shot).map(|m| m.len()).unwrap_or(0);
    assert!(
        size > 10_000,
        "screenshot {} ({size} bytes): {}",
        shot.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("screenshot of report.html: {}", shot.display());
}
