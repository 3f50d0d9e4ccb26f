//! The simulator's seeded randomness: `driftfuse_core::rng::Xoshiro256pp` streams, one per noise
//! source, and normals keyed by (seed, key).

/// The simulator's generator: xoshiro256++ with Box–Muller normals, from the shared foundation
/// crate (its streams are fixed by that crate's source).
pub(crate) type Rng = driftfuse_core::rng::Xoshiro256pp;

/// A standard normal number that depends only on `(seed, key)`: for per-unit, per-mode values
/// that must come back the same whenever the same mode is revisited.
pub(crate) fn keyed_normal(seed: u64, key: u64) -> f64 {
    let mut rng = Rng::with_stream(seed, key.wrapping_add(0x5EED));
    rng.normal()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_moments() {
        let mut r = Rng::with_stream(42, 0);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            s1 += z;
            s2 += z * z;
        }
        let mean = s1 / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
    }

    #[test]
    fn streams_differ_and_repeat() {
        let a: Vec<u64> = (0..4).map(|_| Rng::with_stream(1, 0).next_u64()).collect();
        assert!(a.iter().all(|&x| x == a[0]));
        assert_ne!(
            Rng::with_stream(1, 0).next_u64(),
            Rng::with_stream(1, 1).next_u64()
        );
        assert_eq!(keyed_normal(3, 9), keyed_normal(3, 9));
    }
}
