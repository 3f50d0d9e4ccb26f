//! Cross-check against Python allantools on random series: every deviation, frequency and
//! phase input, agreement <= 1e-9 relative. Skips (with a message) when python3 or allantools
//! is missing; CI installs them with `pip install allantools numpy`.

use driftfuse_allan::synth::{rate_dph, NoiseSpec};
use driftfuse_allan::{analyze, AllanOptions, DataKind, Deviation, StopRule, TauSet};
use std::io::Write;
use std::process::Command;

const SCRIPT: &str = r#"
import sys, json
import numpy as np
import allantools as at
data = np.loadtxt(sys.argv[1])
kind = sys.argv[2]
rate = float(sys.argv[3])
ms = [int(v) for v in sys.argv[4].split(',')]
taus = [m / rate for m in ms]
out = {}
for name in ["adev", "oadev", "mdev", "hdev", "ohdev", "tdev"]:
    f = getattr(at, name)
    t, d, e, n = f(data, rate=rate, data_type=kind, taus=taus)
    out[name] = [[float(a * rate), float(b), int(c)] for a, b, c in zip(t, d, n)]
print(json.dumps(out))
"#;

fn allantools_available() -> bool {
    Command::new("python3")
        .args(["-c", "import allantools, numpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn agrees_with_allantools() {
    if !allantools_available() {
        println!("SKIPPED agrees_with_allantools: python3 with allantools and numpy not found (pip install allantools numpy)");
        return;
    }
    let rate_hz = 8.0;
    let spec = NoiseSpec {
        n_deg_rt_h: 0.01,
        b_deg_h: 0.02,
        k_deg_h_rt_h: 0.05,
        ..Default::default()
    };
    let ms: Vec<usize> = vec![1, 2, 3, 4, 7, 8, 16, 31, 64, 100, 128, 256, 500, 1024];
    let ms_arg = ms
        .iter()
        .map(|m| m.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let dir = tempfile::tempdir().unwrap();
    let mut worst = 0.0f64;
    for (seed, kind) in [(11u64, DataKind::Rate), (12, DataKind::Angle)] {
        let mut data = rate_dph(&spec, rate_hz, 20_000, seed);
        // Add an offset so the mean removal matters.
        data.iter_mut().for_each(|v| *v += 15.0);
        if kind == DataKind::Angle {
            let mut acc = 0.0;
            for v in data.iter_mut() {
                acc += *v / rate_hz;
                *v = acc;
            }
        }
        let path = dir.path().join(format!("series_{seed}.txt"));
        let mut f = std::fs::File::create(&path).unwrap();
        for v in &data {
            writeln!(f, "{v:?}").unwrap();
        }
        drop(f);
        let kind_arg = if kind == DataKind::Rate {
            "freq"
        } else {
            "phase"
        };
        let out = Command::new("python3")
            .args([
                "-c",
                SCRIPT,
                path.to_str().unwrap(),
                kind_arg,
                &rate_hz.to_string(),
                &ms_arg,
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let mut checked = 0;
        for dev in Deviation::ALL {
            let opts = AllanOptions {
                deviation: dev,
                taus: TauSet::Ms(ms.clone()),
                stop: StopRule::MinTerms(2),
                ..Default::default()
            };
            let curve = analyze(&data, kind, rate_hz, &opts).unwrap();
            let rows = py[dev.name()].as_array().unwrap();
            assert_eq!(rows.len(), curve.points.len(), "{dev:?}");
            for (p, r) in curve.points.iter().zip(rows) {
                let m = r[0].as_f64().unwrap().round() as usize;
                let d = r[1].as_f64().unwrap();
                let n = r[2].as_u64().unwrap() as usize;
                assert_eq!((p.m, p.n), (m, n), "{dev:?} {kind:?}");
                let rel = (p.dev - d).abs() / d;
                worst = worst.max(rel);
                assert!(
                    rel <= 1e-9,
                    "{dev:?} {kind:?} m={m}: {} vs {d} (rel {rel:e})",
                    p.dev
                );
                checked += 1;
            }
        }
        assert!(checked >= 6 * 10);
    }
    println!("allantools cross-check: worst relative difference {worst:e}");
}
