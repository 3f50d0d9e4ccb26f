//! The cavity block as a distributed thermal body: a diffusion chain of equal layers from face A
//! (the discharge side, where thermometer `cavity_a` is glued) to face B (`cavity_b`), each face
//! exchanging heat with the case through its mount, the discharge heating the layers near
//! [`ThermalSpec::heat_source_position`].
//!
//! Why a chain and not a lumped node: a ring-laser block is a glass-ceramic monolith (Zerodur:
//! diffusivity α ≈ 7.2e-7 m²/s) a few centimetres thick, so heat takes `L²/α` ≈ 1 h to cross it
//! ([`ThermalSpec::block_diffusion_tau_s`]). A surface thermometer then sees the beam's
//! temperature through diffusion, whose transfer function (`~ exp(-√(sτ))` in the continuum) no
//! finite set of derivatives inverts, and the gradient along the gain bores is not the
//! difference of two surface readings.
//!
//! Each layer relaxes exactly (first-order closed form) towards the conductance-weighted mean
//! of its neighbours plus its heating, one layer after the other (a Gauss–Seidel sweep): stable
//! for any step, and accurate when the step is short against the layer time constant.

use crate::spec::ThermalSpec;

/// Positions (0 = face A, 1 = face B) of the two internal points whose difference is the
/// gradient along the gain bores.
pub(crate) const GRADIENT_POSITIONS: (f64, f64) = (0.25, 0.75);

/// The block's layer temperatures and their coupling.
#[derive(Debug, Clone)]
pub(crate) struct Block {
    /// Layer temperatures, °C; 0 = face A, last = face B.
    t: Vec<f64>,
    /// Rate constant of the conduction between two neighbouring layers, 1/s.
    g_link: f64,
    /// Rate constant of face A (layer 0) to the case, 1/s.
    g_face_a: f64,
    /// Rate constant of face B (last layer) to the case, 1/s.
    g_face_b: f64,
    /// Discharge heating per layer, °C/s.
    heat: Vec<f64>,
}

impl Block {
    /// A block at `start_celsius` everywhere; the heating is scaled so that, with the case held,
    /// the block's mean settles `self_heating_celsius` above it.
    pub(crate) fn new(th: &ThermalSpec, start_celsius: f64) -> Self {
        let n = th.block_layers.max(2) as usize;
        let links = (n - 1) as f64;
        // Layer spacing L/(n-1): a link's time constant is (L/(n-1))²/α.
        let g_link = links * links / th.block_diffusion_tau_s;
        // The whole block (n layers) through one face mount would follow the case with the
        // face's time constant: one layer's share of the mount conductance is n / tau.
        let g_face_a = n as f64 / th.block_a_tau_s;
        let g_face_b = n as f64 / th.block_b_tau_s;
        let mut b = Self {
            t: vec![start_celsius; n],
            g_link,
            g_face_a,
            g_face_b,
            heat: vec![0.0; n],
        };
        let shape = interpolation_weights(n, th.heat_source_position);
        let rise = b.steady_state(&shape);
        let mean_rise = rise.iter().sum::<f64>() / n as f64;
        if mean_rise > 0.0 {
            let scale = th.self_heating_celsius / mean_rise;
            b.heat = shape.iter().map(|w| w * scale).collect();
        }
        b
    }

    fn rates(&self, i: usize) -> (f64, f64, f64) {
        let n = self.t.len();
        let left = if i > 0 { self.g_link } else { 0.0 };
        let right = if i + 1 < n { self.g_link } else { 0.0 };
        let case = if i == 0 {
            self.g_face_a
        } else if i + 1 == n {
            self.g_face_b
        } else {
            0.0
        };
        (left, right, case)
    }

    /// The steady layer rise over a case held at 0 °C for heating `heat` (°C/s per layer): the
    /// tridiagonal system solved by the Thomas algorithm.
    fn steady_state(&self, heat: &[f64]) -> Vec<f64> {
        let n = self.t.len();
        let mut diag = vec![0.0; n];
        let mut upper = vec![0.0; n];
        let mut rhs = heat.to_vec();
        for (i, d) in diag.iter_mut().enumerate() {
            let (l, r, c) = self.rates(i);
            *d = l + r + c;
            upper[i] = -r;
        }
        // Forward sweep (the lower diagonal is -g_link, like the upper).
        for i in 1..n {
            let m = -self.g_link / diag[i - 1];
            diag[i] -= m * upper[i - 1];
            rhs[i] -= m * rhs[i - 1];
        }
        let mut x = vec![0.0; n];
        x[n - 1] = rhs[n - 1] / diag[n - 1];
        for i in (0..n - 1).rev() {
            x[i] = (rhs[i] - upper[i] * x[i + 1]) / diag[i];
        }
        x
    }

    /// Advances the block by `dt` seconds with the case at `case_celsius`.
    pub(crate) fn step(&mut self, case_celsius: f64, dt: f64) {
        let n = self.t.len();
        for i in 0..n {
            let (l, r, c) = self.rates(i);
            let g = l + r + c;
            let mut drive = self.heat[i] + c * case_celsius;
            if i > 0 {
                drive += l * self.t[i - 1];
            }
            if i + 1 < n {
                drive += r * self.t[i + 1];
            }
            let target = drive / g;
            let k = libm::exp(-dt * g);
            self.t[i] = target + (self.t[i] - target) * k;
        }
    }

    /// Temperature at `pos` along the block (0 = face A, 1 = face B), linear between layers.
    pub(crate) fn at(&self, pos: f64) -> f64 {
        interpolation_weights(self.t.len(), pos)
            .iter()
            .zip(&self.t)
            .map(|(w, t)| w * t)
            .sum()
    }

    /// Face A (layer 0), °C.
    pub(crate) fn face_a(&self) -> f64 {
        self.t[0]
    }

    /// Face B (last layer), °C.
    pub(crate) fn face_b(&self) -> f64 {
        self.t[self.t.len() - 1]
    }

    /// Mean over the interior layers (the gain bores run through the block's inside), °C; all
    /// layers when there is no interior.
    pub(crate) fn interior_mean(&self) -> f64 {
        let n = self.t.len();
        let inner = if n > 2 {
            &self.t[1..n - 1]
        } else {
            &self.t[..]
        };
        inner.iter().sum::<f64>() / inner.len() as f64
    }

    /// Mean over every layer, °C.
    #[cfg(test)]
    pub(crate) fn mean(&self) -> f64 {
        self.t.iter().sum::<f64>() / self.t.len() as f64
    }

    /// Gradient along the gain bores: the block at 1/4 minus the block at 3/4 of the way from
    /// face A to face B, °C.
    pub(crate) fn internal_gradient(&self) -> f64 {
        self.at(GRADIENT_POSITIONS.0) - self.at(GRADIENT_POSITIONS.1)
    }
}

/// Weights of the two layers around `pos` (0..=1 along `n` layers), summing to 1.
fn interpolation_weights(n: usize, pos: f64) -> Vec<f64> {
    let mut w = vec![0.0; n];
    let x = pos.clamp(0.0, 1.0) * (n - 1) as f64;
    let i = (x.floor() as usize).min(n - 2);
    let f = x - i as f64;
    w[i] = 1.0 - f;
    w[i + 1] += f;
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> ThermalSpec {
        ThermalSpec::default()
    }

    #[test]
    fn self_heating_settles_at_the_configured_mean_rise() {
        let th = spec();
        let mut b = Block::new(&th, 20.0);
        for _ in 0..(20.0 * 3600.0) as usize {
            b.step(20.0, 1.0);
        }
        let rise = b.mean() - 20.0;
        assert!(
            (rise - th.self_heating_celsius).abs() < 1e-3,
            "mean rise {rise} °C, configured {}",
            th.self_heating_celsius
        );
        // The source sits nearer face A: A is warmer than B, and the inside warmer than both.
        assert!(b.face_a() > b.face_b(), "{} vs {}", b.face_a(), b.face_b());
        assert!(b.interior_mean() > b.face_a().min(b.face_b()));
    }

    #[test]
    fn an_outside_step_reaches_the_inside_late_and_s_shaped() {
        // No heating: a 10 °C case step. Diffusion delays the inside with zero initial slope
        // (the signature a first-order lag lacks), so early on the face has moved and the
        // inside has not.
        let th = ThermalSpec {
            self_heating_celsius: 0.0,
            ..spec()
        };
        let mut b = Block::new(&th, 0.0);
        let mut inside = Vec::new();
        let mut face = Vec::new();
        for _ in 0..3600 {
            b.step(10.0, 1.0);
            inside.push(b.at(0.5));
            face.push(b.face_a());
        }
        assert!(
            face[299] > 3.0 * inside[299],
            "{} vs {}",
            face[299],
            inside[299]
        );
        // Rate of the inside grows at first (S shape): the slope over the second minute exceeds
        // the slope over the first.
        let s1 = inside[59] - inside[0];
        let s2 = inside[119] - inside[60];
        assert!(s2 > 1.5 * s1, "slopes {s1} then {s2}");
        // And it settles: after 20 h the whole block is at the case.
        for _ in 0..(20 * 3600) {
            b.step(10.0, 1.0);
        }
        assert!((b.mean() - 10.0).abs() < 1e-3);
    }

    #[test]
    fn interpolation_weights_sum_to_one_and_hit_the_ends() {
        for n in [2, 3, 8] {
            for pos in [0.0, 0.3, 0.5, 1.0] {
                let w = interpolation_weights(n, pos);
                assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
            }
            assert_eq!(interpolation_weights(n, 0.0)[0], 1.0);
            assert_eq!(interpolation_weights(n, 1.0)[n - 1], 1.0);
        }
    }
}
