//! Reference vectors (allantools' test suite: NBS14, PHASE.DAT with Stable32 tables, GPS,
//! pink frequency), at the upstream tolerances: deviations 1e-4 relative with n exact, CIs 1e-3.
//! Data: tests/data/allan (see its README for provenance).

use driftfuse_allan::{
    analyze, AllanCurve, AllanOptions, CiOptions, DataKind, Deviation, EdfMethod, NoiseModel,
    StopRule, TauSet,
};
use std::io::Read;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/allan");

fn text(rel: &str) -> String {
    let path = format!("{DATA}/{rel}");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    if rel.ends_with(".gz") {
        let mut s = String::new();
        flate2::read::GzDecoder::new(&bytes[..])
            .read_to_string(&mut s)
            .unwrap();
        s
    } else {
        String::from_utf8(bytes).unwrap()
    }
}

fn values(rel: &str) -> Vec<f64> {
    text(rel)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect()
}

#[derive(Debug, Clone, Copy)]
struct Row {
    af: usize,
    n: usize,
    alpha: i32,
    lo: f64,
    dev: f64,
    hi: f64,
}

fn table(rel: &str) -> Vec<Row> {
    text(rel)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let c: Vec<&str> = l.split_whitespace().collect();
            Row {
                af: c[0].parse().unwrap(),
                n: c[2].parse().unwrap(),
                alpha: c[3].parse().unwrap(),
                lo: c[4].parse().unwrap(),
                dev: c[5].parse().unwrap(),
                hi: c[6].parse().unwrap(),
            }
        })
        .collect()
}

fn run(
    data: &[f64],
    kind: DataKind,
    rate: f64,
    dev: Deviation,
    ms: Vec<usize>,
    noise: NoiseModel,
) -> AllanCurve {
    let opts = AllanOptions {
        deviation: dev,
        taus: TauSet::Ms(ms),
        stop: StopRule::MinTerms(2),
        ci: CiOptions {
            edf: EdfMethod::Greenhall,
            noise,
            confidence: 0.682_689_492_137_085_9,
        },
        ..Default::default()
    };
    analyze(data, kind, rate, &opts).unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Checks a Stable32 table; returns the number of values checked.
fn check_table(
    data: &[f64],
    kind: DataKind,
    rate: f64,
    dev: Deviation,
    file: &str,
    check_n: bool,
    ci: Option<(NoiseModel, f64)>,
) -> usize {
    let rows = table(file);
    assert!(!rows.is_empty(), "{file}");
    let noise = ci.map(|c| c.0).unwrap_or(NoiseModel::Fixed(0));
    let curve = run(
        data,
        kind,
        rate,
        dev,
        rows.iter().map(|r| r.af).collect(),
        noise,
    );
    assert_eq!(curve.points.len(), rows.len(), "{file}: point count");
    let mut checked = 0;
    for (p, r) in curve.points.iter().zip(&rows) {
        assert_eq!(p.m, r.af, "{file}");
        assert!(
            rel(p.dev, r.dev) < 1e-4,
            "{file} AF={}: {} vs {}",
            r.af,
            p.dev,
            r.dev
        );
        checked += 1;
        if check_n {
            assert_eq!(p.n, r.n, "{file} AF={}: n", r.af);
        }
        if let Some((_, tol)) = ci {
            if r.lo > 0.0 {
                assert!(
                    rel(p.ci_low, r.lo) < tol,
                    "{file} AF={}: low {} vs {} (alpha {} table {})",
                    r.af,
                    p.ci_low,
                    r.lo,
                    p.alpha,
                    r.alpha
                );
                assert!(
                    rel(p.ci_high, r.hi) < tol,
                    "{file} AF={}: high {} vs {} (alpha {} table {})",
                    r.af,
                    p.ci_high,
                    r.hi,
                    p.alpha,
                    r.alpha
                );
                checked += 2;
            }
        }
    }
    checked
}

const DEVS: [(Deviation, &str); 6] = [
    (Deviation::Adev, "adev"),
    (Deviation::Oadev, "oadev"),
    (Deviation::Mdev, "mdev"),
    (Deviation::Tdev, "tdev"),
    (Deviation::Hdev, "hdev"),
    (Deviation::Ohdev, "ohdev"),
];

#[test]
fn nbs14_10_point_phase_and_frequency() {
    let phase = values("nbs14/nbs14_10pt_phase.txt");
    let freq = values("nbs14/nbs14_10pt_freq.txt");
    assert_eq!((phase.len(), freq.len()), (10, 9));
    let expected = text("nbs14/nbs14_10pt_expected.csv");
    let mut checked = 0;
    for line in expected
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("deviation"))
    {
        let c: Vec<&str> = line.split(',').collect();
        let Some(dev) = Deviation::from_name(c[0]) else {
            continue;
        };
        let want = [c[1].parse::<f64>().unwrap(), c[2].parse::<f64>().unwrap()];
        for (data, kind) in [(&phase, DataKind::Angle), (&freq, DataKind::Rate)] {
            let curve = run(data, kind, 1.0, dev, vec![1, 2], NoiseModel::Fixed(0));
            for (p, w) in curve.points.iter().zip(want) {
                assert!(
                    rel(p.dev, w) < 1e-4,
                    "{} {kind:?} tau={}: {} vs {w}",
                    c[0],
                    p.tau_s,
                    p.dev
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 6 * 2 * 2);
}

#[test]
fn nbs14_1000_point_phase_and_frequency() {
    let freq = values("nbs14/nbs14_1000pt_freq.txt");
    let phase = values("phasedat/PHASE.DAT");
    assert_eq!((freq.len(), phase.len()), (1000, 1001));
    let expected = text("nbs14/nbs14_1000pt_expected.csv");
    let mut checked = 0;
    for line in expected
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("deviation"))
    {
        let c: Vec<&str> = line.split(',').collect();
        let Some(dev) = Deviation::from_name(c[0]) else {
            continue;
        };
        let ms: Vec<usize> = c[1..4].iter().map(|v| v.parse().unwrap()).collect();
        let want: Vec<f64> = c[4..7].iter().map(|v| v.parse().unwrap()).collect();
        for (data, kind) in [(&phase, DataKind::Angle), (&freq, DataKind::Rate)] {
            let curve = run(data, kind, 1.0, dev, ms.clone(), NoiseModel::Fixed(0));
            assert_eq!(curve.points.len(), 3);
            for (p, w) in curve.points.iter().zip(&want) {
                assert!(
                    rel(p.dev, *w) < 1e-4,
                    "{} {kind:?} tau={}: {} vs {w}",
                    c[0],
                    p.tau_s,
                    p.dev
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 6 * 3 * 2);
}

#[test]
fn phase_dat_all_tau_and_octave_with_ci() {
    let phase = values("phasedat/PHASE.DAT");
    let freq = values("nbs14/nbs14_1000pt_freq.txt");
    let mut checked = 0;
    for (dev, name) in DEVS {
        for (data, kind) in [(&phase, DataKind::Angle), (&freq, DataKind::Rate)] {
            checked += check_table(
                data,
                kind,
                1.0,
                dev,
                &format!("phasedat/phase_dat_{name}.txt"),
                true,
                None,
            );
            checked += check_table(
                data,
                kind,
                1.0,
                dev,
                &format!("phasedat/phase_dat_{name}_octave.txt"),
                true,
                Some((NoiseModel::Fixed(0), 1e-3)),
            );
        }
    }
    assert!(checked > 1800, "{checked}");
}

#[test]
fn gps_octave_tables() {
    let phase = values("gps/gps_1pps_phase_data.txt.gz");
    assert_eq!(phase.len(), 241_218);
    let files = [
        (Deviation::Adev, "gps/stable32_ADEV_decade.txt"),
        (Deviation::Oadev, "gps/stable32_OADEV_octave.txt"),
        (Deviation::Mdev, "gps/stable32_MDEV_octave.txt"),
        (Deviation::Tdev, "gps/stable32_TDEV_octave.txt"),
        (Deviation::Hdev, "gps/stable32_HDEV_octave.txt"),
        (Deviation::Ohdev, "gps/stable32_OHDEV_octave.txt"),
    ];
    for (dev, file) in files {
        check_table(&phase, DataKind::Angle, 1.0, dev, file, true, None);
    }
    // CIs with noise identification, upstream rtol 1e-2, where the table's alpha is ours and
    // does not rise with tau (a rise, e.g. Stable32's WPM at OADEV AF=2048, is a misidentified
    // long-tau point whose EDF this crate caps at the previous tau's).
    let mut checked = 0;
    let (mut same_alpha, mut with_ci) = (0, 0);
    for (dev, file) in files {
        let rows = table(file);
        let curve = run(
            &phase,
            DataKind::Angle,
            1.0,
            dev,
            rows.iter().map(|r| r.af).collect(),
            NoiseModel::Acf,
        );
        for (p, r) in curve.points.iter().zip(&rows) {
            let raw = driftfuse_allan::ci::edf_greenhall(
                p.alpha,
                dev.difference_order(),
                p.m,
                phase.len(),
                dev.overlapping(),
                dev.modified(),
            );
            let rising = raw.is_some_and(|e| e > p.edf * (1.0 + 1e-12));
            if r.lo > 0.0 {
                with_ci += 1;
                same_alpha += usize::from(p.alpha == r.alpha);
            }
            if r.lo > 0.0 && p.alpha == r.alpha && !rising {
                assert!(
                    rel(p.ci_low, r.lo) < 1e-2,
                    "{file} AF={}: low {} vs {}",
                    r.af,
                    p.ci_low,
                    r.lo
                );
                assert!(
                    rel(p.ci_high, r.hi) < 1e-2,
                    "{file} AF={}: high {} vs {}",
                    r.af,
                    p.ci_high,
                    r.hi
                );
                checked += 1;
            }
        }
    }
    println!("GPS noise-ID: alpha agrees on {same_alpha}/{with_ci} rows with CIs; CI rows checked: {checked}");
    assert!(checked >= 30, "{checked}");
}

#[test]
fn pink_frequency_tau0_42s() {
    let freq = values("pink_frequency/pink_frequency.txt");
    assert_eq!(freq.len(), 10_000);
    for (dev, name) in DEVS {
        check_table(
            &freq,
            DataKind::Rate,
            1.0 / 42.0,
            dev,
            &format!("pink_frequency/{name}.txt"),
            true,
            None,
        );
    }
}
