//! Seeded generators of the five IEEE noise terms, as rate samples in deg/h.
//!
//! Each term is built so that its Allan variance is exactly the model term:
//! * Q: white angle noise of standard deviation Q (the uniform quantizer of step q has
//!   Q = q / sqrt 12), differenced into rate: `3 Q^2 / tau^2`.
//! * N: white rate noise of standard deviation `N * sqrt(rate)`: `N^2 / tau`.
//! * B: flicker rate noise by Kasdin's method (white noise of standard deviation B filtered by
//!   `(1 - z^-1)^(-1/2)`, done by FFT convolution; one-sided PSD `B^2 / (pi f)`):
//!   `(2 ln 2 / pi) B^2` for `tau` well above the sample interval and below the record length.
//! * K: random walk of rate, steps `K * sqrt(tau0)`: `K^2 tau / 3` (tau >> tau0).
//! * R: a ramp `R t`: `R^2 tau^2 / 2`.
//!
//! [`gauss_markov`] adds a first-order Gauss-Markov process (correlated bias), the bias model
//! navigation filters take ([`crate::filter_params`]).
//!
//! The generator is xoshiro256++ seeded through splitmix64, with Marsaglia's polar method for
//! normals: the same seed gives the same bytes on every platform.

/// Noise coefficients in the paper's units (all default to 0).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct NoiseSpec {
    /// Quantization Q, microradians.
    pub q_urad: f64,
    /// Angle random walk N, deg/sqrt(h).
    pub n_deg_rt_h: f64,
    /// Bias instability B, deg/h.
    pub b_deg_h: f64,
    /// Rate random walk K, deg/h^1.5.
    pub k_deg_h_rt_h: f64,
    /// Rate ramp R, deg/h^2.
    pub r_deg_h2: f64,
}

/// The synthesiser's generator: xoshiro256++ from the shared foundation crate. Its normals are
/// [`Rng::normal_polar`] (Marsaglia's polar method), the stream `synth` has always drawn.
pub use driftfuse_core::rng::Xoshiro256pp as Rng;

/// In-place iterative radix-2 FFT of (re, im); `inverse` without the 1/n factor.
fn fft(re: &mut [f64], im: &mut [f64], inverse: bool) {
    let n = re.len();
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let sign = if inverse { 1.0 } else { -1.0 };
    let mut len = 2;
    while len <= n {
        let ang = sign * 2.0 * std::f64::consts::PI / len as f64;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (s, c) = (ang * k as f64).sin_cos();
                let a = start + k;
                let b = a + len / 2;
                let tr = re[b] * c - im[b] * s;
                let ti = re[b] * s + im[b] * c;
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
            }
        }
        len <<= 1;
    }
}

/// Kasdin flicker (1/f) noise: `n` samples of white noise with standard deviation `sigma`
/// filtered by `(1 - z^-1)^(-1/2)`.
pub fn flicker(n: usize, sigma: f64, rng: &mut Rng) -> Vec<f64> {
    if n == 0 {
        return Vec::new();
    }
    let size = (2 * n).next_power_of_two();
    let mut hr = vec![0.0; size];
    let mut hi = vec![0.0; size];
    let mut wr = vec![0.0; size];
    let mut wi = vec![0.0; size];
    hr[0] = 1.0;
    for k in 1..n {
        hr[k] = hr[k - 1] * (0.5 + k as f64 - 1.0) / k as f64;
    }
    for v in wr.iter_mut().take(n) {
        *v = sigma * rng.normal_polar();
    }
    fft(&mut hr, &mut hi, false);
    fft(&mut wr, &mut wi, false);
    for k in 0..size {
        let (a, b) = (hr[k], hi[k]);
        let (c, d) = (wr[k], wi[k]);
        wr[k] = a * c - b * d;
        wi[k] = a * d + b * c;
    }
    fft(&mut wr, &mut wi, true);
    wr.truncate(n);
    let inv = 1.0 / size as f64;
    wr.iter_mut().for_each(|v| *v *= inv);
    wr
}

/// `n` rate samples (deg/h) at `rate_hz` carrying the noise of `spec`, from `seed`.
pub fn rate_dph(spec: &NoiseSpec, rate_hz: f64, n: usize, seed: u64) -> Vec<f64> {
    let tau0 = 1.0 / rate_hz;
    let mut rng = Rng::new(seed);
    let mut y = vec![0.0; n];
    if spec.n_deg_rt_h > 0.0 {
        let sd = spec.n_deg_rt_h * 60.0 * rate_hz.sqrt();
        y.iter_mut().for_each(|v| *v += sd * rng.normal_polar());
    }
    if spec.q_urad > 0.0 {
        // Q in deg/h * s.
        let q = spec.q_urad * 1e-6 * 180.0 / std::f64::consts::PI * 3600.0;
        let mut prev = q * rng.normal_polar();
        for v in y.iter_mut() {
            let e = q * rng.normal_polar();
            *v += (e - prev) / tau0;
            prev = e;
        }
    }
    if spec.b_deg_h > 0.0 {
        let f = flicker(n, spec.b_deg_h, &mut rng);
        y.iter_mut().zip(f).for_each(|(v, fv)| *v += fv);
    }
    if spec.k_deg_h_rt_h > 0.0 {
        let step = spec.k_deg_h_rt_h / 60.0 * tau0.sqrt();
        let mut w = 0.0;
        for v in y.iter_mut() {
            w += step * rng.normal_polar();
            *v += w;
        }
    }
    if spec.r_deg_h2 > 0.0 {
        let r = spec.r_deg_h2 / 3600.0;
        for (i, v) in y.iter_mut().enumerate() {
            *v += r * i as f64 * tau0;
        }
    }
    y
}

/// `n` samples of a first-order Gauss-Markov process at `rate_hz`: stationary standard
/// deviation `sigma`, correlation time `tau_c_s`, from `seed` (any unit; `sigma`'s).
///
/// Exact discretisation of `db/dt = -b / tau_c + w`: `b[k+1] = phi b[k] + sigma sqrt(1 - phi^2)
/// e[k]`, `phi = exp(-tau0 / tau_c)`, started from the stationary distribution, so every sample
/// has variance `sigma^2` and the lag-`j` correlation is `phi^j`. Its Allan variance is
/// [`crate::gauss_markov_avar`] for `tau0 << tau_c` and `tau` of 10 samples or more
/// (checked in the tests of [`crate::filter_params`]); at `tau = tau0` the point samples give
/// `sigma^2 (1 - phi)`, 1.5 times the continuous process's average. Returns zeros when
/// `sigma`, `tau_c_s` or `rate_hz` is not positive.
pub fn gauss_markov(n: usize, sigma: f64, tau_c_s: f64, rate_hz: f64, seed: u64) -> Vec<f64> {
    if !(sigma > 0.0 && tau_c_s > 0.0 && rate_hz > 0.0) {
        return vec![0.0; n];
    }
    let phi = (-1.0 / (rate_hz * tau_c_s)).exp();
    let drive = sigma * (1.0 - phi * phi).sqrt();
    let mut rng = Rng::new(seed);
    let mut b = sigma * rng.normal_polar();
    (0..n)
        .map(|_| {
            let v = b;
            b = phi * b + drive * rng.normal_polar();
            v
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic_and_normal() {
        let mut a = Rng::new(42);
        let mut b = Rng::new(42);
        assert_eq!(a.next_u64(), b.next_u64());
        let xs: Vec<f64> = (0..100_000).map(|_| a.normal_polar()).collect();
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
        assert!(m.abs() < 0.02 && (v - 1.0).abs() < 0.02, "{m} {v}");
    }

    #[test]
    fn fft_round_trips() {
        let mut re: Vec<f64> = (0..16).map(|i| i as f64).collect();
        let mut im = vec![0.0; 16];
        fft(&mut re, &mut im, false);
        fft(&mut re, &mut im, true);
        for (i, v) in re.iter().enumerate() {
            assert!((v / 16.0 - i as f64).abs() < 1e-12);
        }
    }
}
