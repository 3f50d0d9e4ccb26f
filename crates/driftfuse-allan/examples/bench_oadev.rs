//! Benchmark: OADEV at octave taus on 1e7 and 1e8 white rate samples (release build).
//! Prints wall time of the phase conversion, of the all-tau OADEV pass, of the full analysis
//! (with CIs), and peak resident memory (VmHWM) against the input size.
//!
//! `cargo run --release -p driftfuse-allan --example bench_oadev [-- N ...]`

use driftfuse_allan::synth::Rng;
use driftfuse_allan::{analyze_phase, raw_sums, AllanOptions, Deviation, Phase, StopRule, TauSet};
use std::time::Instant;

fn vm_hwm_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// `--raw FILE RATE_HZ`: OADEV at octave taus of a raw little-endian f64 file (for a
/// side-by-side run with allantools on the very same series).
fn raw_mode(path: &str, rate_hz: f64) {
    let bytes = std::fs::read(path).expect("read the raw file");
    let y: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    let n = y.len();
    let t0 = Instant::now();
    let phase = Phase::from_rate_vec(y, rate_hz).expect("finite samples");
    let ms: Vec<usize> = (0..)
        .map(|k| 1usize << k)
        .take_while(|&m| m <= (phase.len() - 1) / 4)
        .collect();
    let sums = raw_sums(phase.as_slice(), Deviation::Oadev, &ms);
    let t = t0.elapsed().as_secs_f64();
    println!(
        "raw n={n}: phase+OADEV at {} octave taus {:.4} s",
        ms.len(),
        t
    );
    for (m, r) in ms.iter().zip(&sums).take(3) {
        let d = Deviation::Oadev
            .deviation(r.sum, r.n, *m, phase.scale(), phase.tau0_s())
            .unwrap_or(0.0);
        println!("  m={m} oadev={d:.15e}");
    }
}

fn main() {
    // Start the thread pool outside the timed region (a one-off ~1 ms per process).
    let warm: f64 = {
        use rayon::prelude::*;
        (0..1000u32).into_par_iter().map(f64::from).sum()
    };
    std::hint::black_box(warm);
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 4 && args[1] == "--raw" {
        raw_mode(&args[2], args[3].parse().expect("rate in Hz"));
        return;
    }
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse::<f64>().ok().map(|v| v as usize))
        .collect();
    let sizes = if sizes.is_empty() {
        vec![10_000_000, 100_000_000]
    } else {
        sizes
    };
    println!(
        "threads: {}; VmHWM at start {:.1} MiB",
        rayon::current_num_threads(),
        vm_hwm_bytes().unwrap_or(0) as f64 / 1048576.0
    );
    for n in sizes {
        // Only one series alive at a time, so VmHWM is this size's peak once it exceeds the last.
        let mut rng = Rng::new(n as u64);
        let y: Vec<f64> = (0..n).map(|_| 10.0 + 0.3 * rng.normal_polar()).collect();
        let input_bytes = (n * 8) as f64;
        let hwm0 = vm_hwm_bytes().unwrap_or(0) as f64;

        let t0 = Instant::now();
        let phase = Phase::from_rate_vec(y, 100.0).expect("finite samples");
        let t_phase = t0.elapsed().as_secs_f64();

        let ms: Vec<usize> = (0..)
            .map(|k| 1usize << k)
            .take_while(|&m| m <= (phase.len() - 1) / 4)
            .collect();
        let t1 = Instant::now();
        let sums = raw_sums(phase.as_slice(), Deviation::Oadev, &ms);
        let t_sums = t1.elapsed().as_secs_f64();
        std::hint::black_box(&sums);

        let t2 = Instant::now();
        let opts = AllanOptions {
            taus: TauSet::Octave,
            stop: StopRule::QuarterLength,
            ..Default::default()
        };
        let curve = analyze_phase(&phase, &opts).expect("analysis");
        let t_full = t2.elapsed().as_secs_f64();
        let hwm = vm_hwm_bytes().unwrap_or(0) as f64;
        println!(
            "n={n:e}: {} taus; phase (in place) {:.3} s; OADEV all taus {:.3} s; phase+OADEV {:.3} s; \
             full analysis with CIs {:.3} s; {:.1} Msamples/s; VmHWM {:.0} MiB = {:.3} x input ({:.0} MiB) [before: {:.0} MiB]",
            curve.points.len(),
            t_phase,
            t_sums,
            t_phase + t_sums,
            t_full,
            n as f64 / (t_phase + t_sums) / 1e6,
            hwm / 1048576.0,
            hwm / input_bytes,
            input_bytes / 1048576.0,
            hwm0 / 1048576.0,
        );
        let p = &curve.points[0];
        println!(
            "  tau={} s oadev={:.6e} ci=[{:.6e}, {:.6e}]",
            p.tau_s, p.dev, p.ci_low, p.ci_high
        );
    }
}
