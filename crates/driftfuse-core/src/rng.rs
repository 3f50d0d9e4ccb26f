//! Seeded generators whose streams this file alone fixes.
//!
//! Written here rather than taken from `rand` so that a seed gives the same numbers on every
//! platform and after every dependency update: a simulated dataset, a hyperparameter search and
//! a bootstrap interval are reproducible from their seeds. Transcendentals go through `libm`
//! (pure Rust), not the platform's C library, for the same reason.

/// One SplitMix64 step on `state`: used to expand seeds and to hash (seed, index) pairs.
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in [0, 1) from the top 53 bits of `x`.
#[inline]
fn unit_f64(x: u64) -> f64 {
    (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// SplitMix64: a tiny, well-mixed generator, for light uses (search candidates, bootstrap
/// block starts, test schedules).
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        splitmix64(&mut self.state)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// Uniform in `lo..hi` (`lo` when the range is empty); `hi - lo` must fit in a u64.
    pub fn below(&mut self, lo: u64, hi: u64) -> u64 {
        if hi <= lo {
            lo
        } else {
            lo + self.next_u64() % (hi - lo)
        }
    }
}

/// xoshiro256++ seeded through SplitMix64, with a cached second normal.
#[derive(Debug, Clone)]
pub struct Xoshiro256pp {
    s: [u64; 4],
    spare: Option<f64>,
}

impl Xoshiro256pp {
    /// Seeds the four state words with four SplitMix64 draws from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        let s = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        Self { s, spare: None }
    }

    /// Stream `stream` of `seed`: independent streams drawn from one seed (the simulator's
    /// noise sources).
    pub fn with_stream(seed: u64, stream: u64) -> Self {
        Self::new(seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03))
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// A standard normal by Box–Muller (both outputs used; the simulator's stream).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // u1 in (0, 1] so the log is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let (s, c) = libm::sincos(core::f64::consts::TAU * u2);
        self.spare = Some(r * s);
        r * c
    }

    /// A standard normal by Marsaglia's polar method (both outputs used; the Allan
    /// synthesiser's stream).
    pub fn normal_polar(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = libm::sqrt(-2.0 * libm::log(s) / s);
                self.spare = Some(v * f);
                return u * f;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_fixed_by_this_file() {
        // SplitMix64 from 0 (the reference implementation's first outputs).
        let mut sm = SplitMix64::new(0);
        assert_eq!(sm.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(sm.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let mut a = Xoshiro256pp::with_stream(7, 3);
        let mut b = Xoshiro256pp::new(7 ^ 3u64.wrapping_mul(0xD1B5_4A32_D192_ED03));
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut r = Xoshiro256pp::new(42);
        let n = 200_000;
        let (mut m, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            m += z;
            m2 += z * z;
        }
        assert!((m / n as f64).abs() < 0.01 && (m2 / n as f64 - 1.0).abs() < 0.02);
        let (mut m, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal_polar();
            m += z;
            m2 += z * z;
        }
        assert!((m / n as f64).abs() < 0.01 && (m2 / n as f64 - 1.0).abs() < 0.02);
        for _ in 0..1000 {
            let u = sm.uniform();
            assert!((0.0..1.0).contains(&u));
            assert!((5..9).contains(&sm.below(5, 9)));
        }
        assert_eq!(sm.below(3, 3), 3);
    }
}
