//! Own SMO solver for epsilon-SVR, after libsvm's algorithm as published in
//! Fan, Chen & Lin, "Working set selection using second order information for training
//! support vector machines", JMLR 6 (2005), and Chang & Lin's libsvm guide.
//!
//! The dual of epsilon-SVR has 2n variables `a = [a+; a-]` with labels `s = [+1; -1]`:
//! minimise `1/2 a^T Q a + p^T a` subject to `s^T a = 0`, `0 <= a <= C`, where
//! `Q_tk = s_t s_k K(r_t, r_k)`, `r_t = t mod n`, `p = [eps - y; eps + y]`.
//!
//! - Working set: WSS2 (maximal violating `i`, then `j` maximising the second-order decrease).
//! - Shrinking every `min(2n, 1000)` iterations; when the violation first drops below
//!   `10 tol` the gradient is reconstructed and everything is unshrunk once; before declaring
//!   optimality the full gradient is reconstructed and the check repeated on all variables.
//! - Kernel rows are indexed by the n real points (a row serves both `a+` and `a-`), stored as
//!   `f32` (as libsvm does) in an LRU cache with a byte budget.
//! - Squared norms are precomputed; `K(i, j) = exp(-gamma (|x_i|^2 + |x_j|^2 - 2 x_i.x_j))`.
//!   Rows are computed in parallel with rayon above a size threshold when allowed.
//!
//! - A kernel ([`RbfKernel`]: the points, gamma and the row cache) depends neither on C nor on
//!   epsilon, so the search builds one per (fold's training rows, gamma) and lets every solve
//!   of that pair read it ([`solve_with`]); a solve may also start from an earlier solution's
//!   coefficients (a warm start, see [`solve_with`]).
//!
//! Determinism: the iteration is sequential; parallel row computation writes each entry
//! independently, so results do not depend on the number of threads.

use rayon::prelude::*;

use super::kexp::kernel_exp;
use crate::simd::{dispatch, has_avx2};

const TAU: f64 = 1e-12;

/// Passes run over every point while at least `1 / FULL_PASS_SHARE` of them are active
/// ([`Dual::full_passes`]).
const FULL_PASS_SHARE: usize = 4;

/// Solver settings.
#[derive(Debug, Clone)]
pub(crate) struct SmoSettings {
    pub c: f64,
    pub epsilon: f64,
    pub gamma: f64,
    pub tol: f64,
    pub cache_bytes: usize,
    pub shrinking: bool,
    pub parallel_rows: bool,
    pub max_iter: usize,
}

/// Solver result: `f(x) = sum_i coef_i K(x_i, x) + bias`.
#[derive(Debug, Clone)]
pub(crate) struct SmoSolution {
    /// `a+_r - a-_r`, one per point; also what a warm start of another solve takes.
    pub coef: Vec<f64>,
    pub bias: f64,
    pub iterations: usize,
    pub reached_max_iter: bool,
    /// The final gradients (per point, see [`Gradients`]), with which another solve on the
    /// same points starts without recomputing them ([`Start::Solved`]).
    pub grads: Gradients,
}

/// The dual's gradients as a solve ended, one value per point: `f = K coef - y` (the gradient
/// of `a+_r` is `f_r + eps`, that of `a-_r` is `eps - f_r`) and `fbar`, `C` times the sum of
/// the kernel columns of the variables at their upper bound, signed by label (the upper-bound
/// gradient of `a+_r`; that of `a-_r` is `-fbar_r`).
#[derive(Debug, Clone)]
pub(crate) struct Gradients {
    pub f: Vec<f64>,
    pub fbar: Vec<f64>,
}

/// Where a solve starts, other than from zero.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Start<'a> {
    /// Coefficients `a+ - a-` of an earlier solution on the same points (any C or epsilon):
    /// made feasible for this C ([`feasible_start`]), the gradient computed from them (one
    /// kernel row per non-zero coefficient).
    Coef(&'a [f64]),
    /// An earlier solution on the same points at `c <= ` this C, with its final gradients:
    /// feasible as it is, and `f = K coef - y` does not depend on epsilon, so it is taken over
    /// as it is (O(n) instead of O(n n_SV)); at the same C the upper-bound gradient is the
    /// earlier one, at a larger C no variable is at the bound yet (0).
    Solved {
        coef: &'a [f64],
        grads: &'a Gradients,
        c: f64,
    },
}

/// Kernel data: the points by coordinate (`xt[k * n + j]` is coordinate k of point j) and
/// their squared norms.
#[derive(Debug)]
struct KernelData {
    xt: Vec<f64>,
    d: usize,
    n: usize,
    sq: Vec<f64>,
    gamma: f64,
    parallel: bool,
    /// Whether rows are filled by the AVX2 build (detected once, with the kernel).
    avx2: bool,
}

impl KernelData {
    fn fill_row(&self, i: usize, out: &mut [f32]) {
        let xi: Vec<f64> = (0..self.d).map(|k| self.xt[k * self.n + i]).collect();
        let span = |(c, o): (usize, &mut [f32])| {
            let j0 = c * ROW_SPAN;
            fill_span(self.avx2, self, &xi, self.sq[i], j0, o);
        };
        if self.parallel && self.n >= PARALLEL_ROW_MIN {
            out.par_chunks_mut(ROW_SPAN).enumerate().for_each(span);
        } else {
            out.chunks_mut(ROW_SPAN).enumerate().for_each(span);
        }
        out[i] = 1.0;
    }
}

/// Points of a row computed together (and the unit of work when rows are parallel).
const ROW_SPAN: usize = 1024;

/// `out[j - j0] = K(x_i, x_j)` for the points `j0..j0 + out.len()`: the squared distances
/// `|x_i|^2 + |x_j|^2 - 2 x_i.x_j` coordinate by coordinate, then [`kernel_exp`].
#[inline(always)]
fn fill_span_impl(kd: &KernelData, xi: &[f64], sqi: f64, j0: usize, out: &mut [f32]) {
    let m = out.len();
    let mut acc = [0.0f64; ROW_SPAN];
    let acc = &mut acc[..m];
    acc.copy_from_slice(&kd.sq[j0..j0 + m]);
    for (k, &a) in xi.iter().enumerate() {
        let a = -2.0 * a;
        let col = &kd.xt[k * kd.n + j0..k * kd.n + j0 + m];
        for (s, &c) in acc.iter_mut().zip(col) {
            *s += a * c;
        }
    }
    let g = kd.gamma;
    for (o, &s) in out.iter_mut().zip(acc.iter()) {
        *o = kernel_exp(-g * (sqi + s).max(0.0)) as f32;
    }
}

dispatch!(fill_span, fill_span_avx2, fill_span_impl,
    (kd: &KernelData, xi: &[f64], sqi: f64, j0: usize, out: &mut [f32]) -> ());

/// Rows shorter than this are computed on one thread.
const PARALLEL_ROW_MIN: usize = 3000;

/// LRU cache of kernel rows (full length n, f32).
#[derive(Debug)]
struct KernelCache {
    n: usize,
    capacity: usize,
    rows: Vec<Option<Box<[f32]>>>,
    prev: Vec<usize>,
    next: Vec<usize>,
    head: usize, // most recent; NONE when empty
    tail: usize, // least recent
    len: usize,
    misses: usize,
}

const NONE: usize = usize::MAX;

impl KernelCache {
    fn new(n: usize, cache_bytes: usize) -> Self {
        let capacity = (cache_bytes / (n.max(1) * 4)).clamp(2, n.max(2));
        Self {
            n,
            capacity,
            rows: (0..n).map(|_| None).collect(),
            prev: vec![NONE; n],
            next: vec![NONE; n],
            head: NONE,
            tail: NONE,
            len: 0,
            misses: 0,
        }
    }

    fn unlink(&mut self, i: usize) {
        let (p, nx) = (self.prev[i], self.next[i]);
        if p != NONE {
            self.next[p] = nx;
        } else {
            self.head = nx;
        }
        if nx != NONE {
            self.prev[nx] = p;
        } else {
            self.tail = p;
        }
        self.prev[i] = NONE;
        self.next[i] = NONE;
    }

    fn push_front(&mut self, i: usize) {
        self.prev[i] = NONE;
        self.next[i] = self.head;
        if self.head != NONE {
            self.prev[self.head] = i;
        }
        self.head = i;
        if self.tail == NONE {
            self.tail = i;
        }
    }

    /// Makes row `i` present and most recent.
    fn touch(&mut self, i: usize, k: &KernelData) {
        if self.rows[i].is_some() {
            if self.head != i {
                self.unlink(i);
                self.push_front(i);
            }
            return;
        }
        self.misses += 1;
        let mut buf = if self.len >= self.capacity {
            let victim = self.tail;
            self.unlink(victim);
            self.len -= 1;
            self.rows[victim]
                .take()
                .unwrap_or_else(|| vec![0f32; self.n].into_boxed_slice())
        } else {
            vec![0f32; self.n].into_boxed_slice()
        };
        k.fill_row(i, &mut buf);
        self.rows[i] = Some(buf);
        self.push_front(i);
        self.len += 1;
    }

    fn row(&self, i: usize) -> &[f32] {
        self.rows[i].as_deref().unwrap_or(&[])
    }
}

/// The Gaussian kernel of one point set and one gamma, with its row cache: what every solve on
/// those points with that gamma shares, whatever its C and epsilon.
///
/// Memory: rows are `f32` of length n, at most `cache_bytes / (4 n)` of them (at least 2), so
/// a kernel holds at most `min(4 n^2, cache_bytes)` bytes of rows (plus `O(n)` bookkeeping).
/// When the budget covers all n rows (`4 n^2 <= cache_bytes`: n <= 8192 for 256 MiB) the cache
/// ends up holding the whole matrix, each row computed once for all the solves that read it;
/// past that it stays an LRU cache and rows are recomputed as they are evicted.
#[derive(Debug)]
pub(crate) struct RbfKernel {
    kd: KernelData,
    cache: KernelCache,
}

impl RbfKernel {
    /// The kernel of row-major `x` (n × d) with width `gamma`, caching at most `cache_bytes`
    /// of rows; `parallel` lets long rows be filled with rayon.
    pub(crate) fn new(x: &[f64], d: usize, gamma: f64, cache_bytes: usize, parallel: bool) -> Self {
        let n = x.len().checked_div(d).unwrap_or(0);
        let sq: Vec<f64> = (0..n)
            .map(|i| x[i * d..(i + 1) * d].iter().map(|v| v * v).sum())
            .collect();
        Self {
            kd: KernelData {
                xt: (0..d)
                    .flat_map(|k| (0..n).map(move |j| x[j * d + k]))
                    .collect(),
                d,
                n,
                sq,
                gamma,
                parallel,
                avx2: has_avx2(),
            },
            cache: KernelCache::new(n, cache_bytes),
        }
    }

    /// Number of points.
    pub(crate) fn n(&self) -> usize {
        self.kd.n
    }

    /// The kernel width.
    pub(crate) fn gamma(&self) -> f64 {
        self.kd.gamma
    }

    /// Kernel rows computed so far (cache misses), over every solve that used this kernel.
    #[cfg(test)]
    pub(crate) fn rows_computed(&self) -> usize {
        self.cache.misses
    }

    fn touch(&mut self, i: usize) {
        self.cache.touch(i, &self.kd);
    }

    fn row(&self, i: usize) -> &[f32] {
        self.cache.row(i)
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Bound {
    Lower,
    Upper,
    Free,
}

/// The state of the 2n dual variables, kept per point.
///
/// The gradients of a point's two variables are tied: with `f_r = (K coef)_r - y_r`,
/// `G(a+_r) = f_r + eps` and `G(a-_r) = eps - f_r`. So one `f` per point is stored and
/// updated (half the work of a gradient per variable), and likewise one `fbar` for the
/// upper-bound gradient (`G_bar(a+_r) = fbar_r = -G_bar(a-_r)`).
///
/// Working-set selection needs, per point, the best of its two variables in each of libsvm's
/// index sets; both variables of a point share `K(i, r)`, so the best is the one with the larger
/// value. That choice depends only on the point's two bounds, so it is kept as an offset
/// (`up_off`, `low_off`: `+eps`, `-eps`, or `-inf` when neither variable is eligible) changed
/// only when a variable of the point changes its bound (two per iteration), and the hot loops
/// are branch-light passes over the active points.
struct Dual<'y> {
    y: &'y [f64],
    c: f64,
    epsilon: f64,
    a_pos: Vec<f64>,
    a_neg: Vec<f64>,
    st_pos: Vec<Bound>,
    st_neg: Vec<Bound>,
    f: Vec<f64>,
    fbar: Vec<f64>,
    /// I_up value of point r: `up_off[r] - f[r]` (`-G(a+)` when a+ < C, `G(a-)` when a- > 0).
    up_off: Vec<f64>,
    /// I_low value of point r: `f[r] + low_off[r]` (`G(a+)` when a+ > 0, `-G(a-)` when a- < C).
    low_off: Vec<f64>,
    /// Active (unshrunk) points, ascending, and the same as flags; an inactive point's
    /// selection offsets are `-inf`.
    active: Vec<u32>,
    is_active: Vec<bool>,
    /// Whether some inactive point's `f` missed updates (passes over the active points only
    /// ran since the last reconstruction); full passes keep every `f` exact.
    stale: bool,
    /// Whether the passes over every point may use AVX2.
    avx2: bool,
    /// The maximal I_up value over the active points and its point, found while the gradient
    /// was last updated; `None` when it has to be searched for.
    next_up: Option<(f64, usize)>,
}

/// An I_up maximum and its point, `NONE` when it is `-inf` (no active variable in I_up).
fn up_found(gmax: f64, at: usize) -> (f64, usize) {
    if gmax == f64::NEG_INFINITY {
        (gmax, NONE)
    } else {
        (gmax, at)
    }
}

/// A variable: point `r`, `neg` for `a-_r`.
#[derive(Clone, Copy)]
struct Var {
    r: usize,
    neg: bool,
}

impl Var {
    fn sign(self) -> f64 {
        if self.neg {
            -1.0
        } else {
            1.0
        }
    }
}

impl<'y> Dual<'y> {
    fn zero(y: &'y [f64], c: f64, epsilon: f64) -> Self {
        let n = y.len();
        Self {
            y,
            c,
            epsilon,
            a_pos: vec![0.0; n],
            a_neg: vec![0.0; n],
            st_pos: vec![Bound::Lower; n],
            st_neg: vec![Bound::Lower; n],
            f: y.iter().map(|v| -v).collect(),
            fbar: vec![0.0; n],
            up_off: vec![0.0; n],
            low_off: vec![0.0; n],
            active: (0..n as u32).collect(),
            is_active: vec![true; n],
            stale: false,
            avx2: has_avx2(),
            next_up: None,
        }
    }

    fn n(&self) -> usize {
        self.y.len()
    }

    fn status(&self, a: f64) -> Bound {
        if a >= self.c {
            Bound::Upper
        } else if a <= 0.0 {
            Bound::Lower
        } else {
            Bound::Free
        }
    }

    /// Sets the bounds and selection offsets of point `r` from its alphas.
    fn refresh(&mut self, r: usize) {
        let (sp, sn) = (self.status(self.a_pos[r]), self.status(self.a_neg[r]));
        self.st_pos[r] = sp;
        self.st_neg[r] = sn;
        if !self.is_active[r] {
            self.up_off[r] = f64::NEG_INFINITY;
            self.low_off[r] = f64::NEG_INFINITY;
            return;
        }
        let e = self.epsilon;
        self.up_off[r] = if sn != Bound::Lower {
            e
        } else if sp != Bound::Upper {
            -e
        } else {
            f64::NEG_INFINITY
        };
        self.low_off[r] = if sp != Bound::Lower {
            e
        } else if sn != Bound::Upper {
            -e
        } else {
            f64::NEG_INFINITY
        };
    }

    fn refresh_all(&mut self) {
        for r in 0..self.n() {
            self.refresh(r);
        }
    }

    fn alpha(&self, v: Var) -> f64 {
        if v.neg {
            self.a_neg[v.r]
        } else {
            self.a_pos[v.r]
        }
    }

    fn grad(&self, v: Var) -> f64 {
        if v.neg {
            self.epsilon - self.f[v.r]
        } else {
            self.f[v.r] + self.epsilon
        }
    }

    fn bound(&self, v: Var) -> Bound {
        if v.neg {
            self.st_neg[v.r]
        } else {
            self.st_pos[v.r]
        }
    }

    fn set_alpha(&mut self, v: Var, a: f64) {
        if v.neg {
            self.a_neg[v.r] = a;
        } else {
            self.a_pos[v.r] = a;
        }
    }

    fn is_full(&self) -> bool {
        self.active.len() == self.n()
    }

    /// Whether the passes run over every point (inactive ones masked by their offsets) rather
    /// than over the list of active points: contiguous passes vectorize, and are the faster
    /// ones while at least `1 / FULL_PASS_SHARE` of the points are active.
    fn full_passes(&self) -> bool {
        self.active.len() * FULL_PASS_SHARE >= self.n()
    }

    /// Every point active again, its `f` reconstructed first.
    fn unshrink(&mut self, kernel: &mut RbfKernel) {
        self.reconstruct(kernel);
        self.active = (0..self.n() as u32).collect();
        self.is_active.fill(true);
        self.refresh_all();
        self.next_up = None;
    }

    /// The maximal I_up value over the active points and its point (`NONE` when no active
    /// variable is in I_up).
    fn max_up(&self) -> (f64, usize) {
        let (mut gmax, mut at) = (f64::NEG_INFINITY, NONE);
        if self.full_passes() {
            (gmax, at) = max_up_all(self.avx2, &self.f, &self.up_off);
        } else {
            for &r in &self.active {
                let r = r as usize;
                let v = self.up_off[r] - self.f[r];
                if v >= gmax {
                    gmax = v;
                    at = r;
                }
            }
        }
        up_found(gmax, at)
    }

    /// The maximal I_low value over the active points.
    fn max_low(&self) -> f64 {
        self.active.iter().fold(f64::NEG_INFINITY, |m, &r| {
            let r = r as usize;
            m.max(self.f[r] + self.low_off[r])
        })
    }

    /// WSS2: the maximal violating variable `i` and the `j` of the largest second-order
    /// decrease, or `None` when the maximal violation is below `tol`.
    fn select(&mut self, tol: f64, kernel: &mut RbfKernel) -> Option<(Var, Var)> {
        let (gmax, ri) = match self.next_up.take() {
            Some(found) => found,
            None => self.max_up(),
        };
        if ri == NONE {
            return None;
        }
        kernel.touch(ri);
        let row_i = kernel.row(ri);
        let (gmax2, best) = if self.full_passes() {
            let (gmax2, (obj_min, at)) = select_all(self.avx2, &self.f, &self.low_off, row_i, gmax);
            (gmax2, if obj_min < f64::INFINITY { at } else { NONE })
        } else {
            self.select_active(row_i, gmax)
        };
        if gmax + gmax2 < tol || best == NONE {
            return None;
        }
        let i = Var {
            r: ri,
            neg: self.st_neg[ri] != Bound::Lower,
        };
        let j = Var {
            r: best,
            neg: self.st_pos[best] == Bound::Lower,
        };
        Some((i, j))
    }

    /// [`Self::select`]'s second choice over the active points: `gmax2` and the point.
    fn select_active(&self, row_i: &[f32], gmax: f64) -> (f64, usize) {
        let (mut gmax2, mut best, mut obj_min) = (f64::NEG_INFINITY, NONE, f64::INFINITY);
        // K_ii + K_rr - 2 K_ir = 2 - 2 K_ir for the Gaussian kernel, either variable of r.
        for &r in &self.active {
            let r = r as usize;
            let v = self.f[r] + self.low_off[r];
            gmax2 = gmax2.max(v);
            let gd = gmax + v;
            if gd > 0.0 {
                let quad = (2.0 - 2.0 * row_i[r] as f64).max(TAU);
                let obj = -(gd * gd) / quad;
                if obj <= obj_min {
                    best = r;
                    obj_min = obj;
                }
            }
        }
        (gmax2, best)
    }

    /// One SMO step on the pair: the analytic update, the bounds, `fbar` and `f` (with the
    /// next iteration's I_up maximum found on the way).
    fn step(&mut self, i: Var, j: Var, kernel: &mut RbfKernel) {
        kernel.touch(i.r);
        kernel.touch(j.r);
        let kij = kernel.row(i.r)[j.r] as f64;
        // Q_ij = s_i s_j K_ij ; QD = K_ii = 1 (Gaussian).
        let qij = i.sign() * j.sign() * kij;
        let (old_ai, old_aj) = (self.alpha(i), self.alpha(j));
        let (gi, gj) = (self.grad(i), self.grad(j));
        let (ai, aj) = pair_step(old_ai, old_aj, gi, gj, qij, i.neg == j.neg, self.c);
        let (was_i, was_j) = (self.bound(i) == Bound::Upper, self.bound(j) == Bound::Upper);
        self.set_alpha(i, ai);
        self.set_alpha(j, aj);
        self.refresh(i.r);
        self.refresh(j.r);
        // f_k += s_i dai K_ik + s_j daj K_jk
        let (wi, wj) = (i.sign() * (ai - old_ai), j.sign() * (aj - old_aj));
        self.next_up = Some(self.update_f(kernel.row(i.r), kernel.row(j.r), wi, wj));
        // fbar when a variable enters or leaves the upper bound.
        for (v, was_upper) in [(i, was_i), (j, was_j)] {
            let is_upper = self.bound(v) == Bound::Upper;
            if was_upper != is_upper {
                let w = if is_upper { self.c } else { -self.c } * v.sign();
                add_column(&mut self.fbar, kernel.row(v.r), w);
            }
        }
    }

    /// `f_k += wi K_ik + wj K_jk` over the active points; returns the new I_up maximum.
    fn update_f(&mut self, row_i: &[f32], row_j: &[f32], wi: f64, wj: f64) -> (f64, usize) {
        let (mut gmax, mut at) = (f64::NEG_INFINITY, NONE);
        if self.full_passes() {
            (gmax, at) = update_all(self.avx2, &mut self.f, &self.up_off, row_i, row_j, wi, wj);
        } else {
            self.stale = true;
            for &r in &self.active {
                let r = r as usize;
                let f = self.f[r] + wi * row_i[r] as f64 + wj * row_j[r] as f64;
                self.f[r] = f;
                let v = self.up_off[r] - f;
                if v >= gmax {
                    gmax = v;
                    at = r;
                }
            }
        }
        up_found(gmax, at)
    }

    /// libsvm's do_shrinking at point level: a point leaves the active set when both of its
    /// variables are bounded and cannot move back given the current maximal violations.
    fn shrink(&mut self, gmax1: f64, gmax2: f64) {
        let e = self.epsilon;
        let (f, sp, sn) = (&self.f, &self.st_pos, &self.st_neg);
        let keeps = |r: usize| {
            let pos = match sp[r] {
                Bound::Upper => -(f[r] + e) <= gmax1,
                Bound::Lower => f[r] + e <= gmax2,
                Bound::Free => true,
            };
            let neg = match sn[r] {
                Bound::Upper => f[r] - e <= gmax2,
                Bound::Lower => e - f[r] <= gmax1,
                Bound::Free => true,
            };
            pos || neg
        };
        let (kept, dropped): (Vec<u32>, Vec<u32>) =
            self.active.iter().partition(|&&r| keeps(r as usize));
        self.active = kept;
        for r in dropped {
            let r = r as usize;
            self.is_active[r] = false;
            self.up_off[r] = f64::NEG_INFINITY;
            self.low_off[r] = f64::NEG_INFINITY;
        }
        self.next_up = None;
    }

    /// Recomputes `f` of the inactive points from `fbar` and the free variables.
    fn reconstruct(&mut self, kernel: &mut RbfKernel) {
        if !self.stale {
            return;
        }
        self.stale = false;
        let n = self.n();
        let inactive: Vec<usize> = (0..n).filter(|&r| !self.is_active[r]).collect();
        for &k in &inactive {
            self.f[k] = self.fbar[k] - self.y[k];
        }
        for r in 0..n {
            let free_pos = self.st_pos[r] == Bound::Free;
            let free_neg = self.st_neg[r] == Bound::Free;
            if !(free_pos || free_neg) {
                continue;
            }
            let mut w = 0.0;
            if free_pos {
                w += self.a_pos[r];
            }
            if free_neg {
                w -= self.a_neg[r];
            }
            kernel.touch(r);
            let row = kernel.row(r);
            for &k in &inactive {
                self.f[k] += w * row[k] as f64;
            }
        }
    }

    /// Shrinking, every `min(2n, 1000)` iterations: the first time the violation is below
    /// `10 tol`, the gradient is reconstructed and every point made active once.
    fn shrink_step(&mut self, unshrunk: &mut bool, tol: f64, kernel: &mut RbfKernel) {
        let (gmax1, gmax2) = (self.max_up().0, self.max_low());
        if !*unshrunk && gmax1 + gmax2 <= tol * 10.0 {
            *unshrunk = true;
            self.unshrink(kernel);
        }
        self.shrink(gmax1, gmax2);
    }

    /// rho (libsvm calculate_rho): the mean of `s_t G_t` over the free variables, else the
    /// middle of the bounds' range; `f(x) = sum coef K - rho`.
    fn rho(&self) -> f64 {
        let e = self.epsilon;
        let (mut ub, mut lb, mut sum_free, mut nr_free) =
            (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        // a+ (s G = f + eps), then a- (s G = f - eps), as libsvm's variable order.
        let sides = [(&self.st_pos, e, false), (&self.st_neg, -e, true)];
        for (st, off, neg) in sides {
            for (r, b) in st.iter().enumerate() {
                let yg = self.f[r] + off;
                match (b, neg) {
                    (Bound::Upper, true) | (Bound::Lower, false) => ub = ub.min(yg),
                    (Bound::Upper, false) | (Bound::Lower, true) => lb = lb.max(yg),
                    (Bound::Free, _) => {
                        nr_free += 1;
                        sum_free += yg;
                    }
                }
            }
        }
        if nr_free > 0 {
            sum_free / nr_free as f64
        } else {
            (ub + lb) / 2.0
        }
    }
}

/// Solves the epsilon-SVR dual for row-major `x` (n × d) and targets `y`, from zero, with a
/// kernel of its own.
pub(crate) fn solve(x: &[f64], d: usize, y: &[f64], s: &SmoSettings) -> SmoSolution {
    let mut kernel = RbfKernel::new(x, d, s.gamma, s.cache_bytes, s.parallel_rows);
    solve_with(&mut kernel, y, s, None)
}

/// The dual at the start: from zero, or from an earlier solution ([`Start`]).
fn start_from<'y>(
    start: Option<Start>,
    kernel: &mut RbfKernel,
    y: &'y [f64],
    s: &SmoSettings,
) -> Dual<'y> {
    let mut dual = Dual::zero(y, s.c, s.epsilon);
    match start {
        None => {}
        Some(Start::Solved { coef, grads, c: c0 }) if c0 <= s.c => {
            set_alpha(coef, &mut dual);
            dual.f.copy_from_slice(&grads.f);
            if c0 == s.c {
                dual.fbar.copy_from_slice(&grads.fbar);
            }
        }
        Some(Start::Solved { coef, .. } | Start::Coef(coef)) => {
            start_from_coef(coef, kernel, &mut dual)
        }
    }
    dual.refresh_all();
    dual
}

/// `a+ = max(coef, 0)`, `a- = max(-coef, 0)` (one coefficient per point).
fn set_alpha(coef: &[f64], dual: &mut Dual) {
    assert_eq!(coef.len(), dual.n(), "one start coefficient per point");
    for (r, &a) in coef.iter().enumerate() {
        dual.a_pos[r] = a.max(0.0);
        dual.a_neg[r] = (-a).max(0.0);
    }
}

/// [`Start::Coef`]: alpha from the coefficients made feasible, `f` and `fbar` computed (one
/// kernel row per non-zero coefficient, in index order: deterministic).
fn start_from_coef(coef: &[f64], kernel: &mut RbfKernel, dual: &mut Dual) {
    let c = dual.c;
    let coef = feasible_start(coef, c);
    set_alpha(&coef, dual);
    for (r, &a) in coef.iter().enumerate() {
        if a == 0.0 {
            continue;
        }
        let up = if dual.a_pos[r] >= c {
            c
        } else if dual.a_neg[r] >= c {
            -c
        } else {
            0.0
        };
        kernel.touch(r);
        let row = kernel.row(r);
        for ((f, fb), &k) in dual.f.iter_mut().zip(dual.fbar.iter_mut()).zip(row) {
            *f += a * k as f64;
            *fb += up * k as f64;
        }
    }
}

/// A feasible start for box `[0, c]` from another solution's coefficients `a+ - a-`: each is
/// clipped to `[-c, c]`, and when clipping broke `sum(a+ - a-) = 0` the side with the larger
/// sum is scaled down until it holds again (scaling down stays in the box). A solution of a
/// smaller C needs neither step: it is feasible as it is.
fn feasible_start(coef: &[f64], c: f64) -> Vec<f64> {
    let mut v: Vec<f64> = coef.iter().map(|a| a.clamp(-c, c)).collect();
    let pos: f64 = v.iter().filter(|a| **a > 0.0).sum();
    let neg: f64 = -v.iter().filter(|a| **a < 0.0).sum::<f64>();
    if pos > neg && pos > 0.0 {
        let f = neg / pos;
        v.iter_mut().filter(|a| **a > 0.0).for_each(|a| *a *= f);
    } else if neg > pos && neg > 0.0 {
        let f = pos / neg;
        v.iter_mut().filter(|a| **a < 0.0).for_each(|a| *a *= f);
    }
    v
}

/// Solves the epsilon-SVR dual for targets `y` on `kernel`'s points (`s.gamma`,
/// `s.cache_bytes` and `s.parallel_rows` are the kernel's, not read here).
///
/// `start`: an earlier solution on the same points (another C or epsilon, see [`Start`]); SMO
/// continues from it. The optimum reached is the same within `tol` (the stopping rule is the
/// same KKT check), not bit for bit.
pub(crate) fn solve_with(
    kernel: &mut RbfKernel,
    y: &[f64],
    s: &SmoSettings,
    start: Option<Start>,
) -> SmoSolution {
    let n = y.len();
    assert_eq!(n, kernel.n(), "one target per kernel point");
    debug_assert_eq!(
        s.gamma.to_bits(),
        kernel.gamma().to_bits(),
        "the kernel's gamma"
    );
    let mut dual = start_from(start, kernel, y, s);
    let l = 2 * n;
    let mut unshrunk = false;
    let mut iter = 0usize;
    let mut counter = l.min(1000) + 1;
    let mut reached_max_iter = false;
    loop {
        if iter >= s.max_iter {
            reached_max_iter = true;
            break;
        }
        counter -= 1;
        if counter == 0 {
            counter = l.min(1000);
            if s.shrinking {
                dual.shrink_step(&mut unshrunk, s.tol, kernel);
            }
        }
        let mut ws = dual.select(s.tol, kernel);
        if ws.is_none() && !dual.is_full() {
            dual.unshrink(kernel);
            ws = dual.select(s.tol, kernel);
            counter = 1;
        }
        let Some((i, j)) = ws else { break };
        iter += 1;
        dual.step(i, j, kernel);
    }
    dual.reconstruct(kernel);
    let bias = -dual.rho();
    let coef: Vec<f64> = dual
        .a_pos
        .iter()
        .zip(&dual.a_neg)
        .map(|(p, m)| p - m)
        .collect();
    SmoSolution {
        coef,
        bias,
        iterations: iter,
        reached_max_iter,
        grads: Gradients {
            f: dual.f,
            fbar: dual.fbar,
        },
    }
}

/// Lanes of the full-length passes: independent running maxima and minima, reduced at the
/// end (the last index wins ties, as in a sequential `>=` / `<=` scan), so that the passes
/// vectorize; the lane count is fixed, so results do not depend on the vector width.
const LANES: usize = 8;

/// `s` as whole lanes and the rest (what `slice::as_chunks` gives from Rust 1.88 on; the
/// chunk length is the constant [`LANES`], so indexing a chunk below it needs no check).
#[inline(always)]
fn lanes<T>(s: &[T]) -> (std::slice::ChunksExact<'_, T>, &[T]) {
    let (body, rest) = s.split_at(s.len() - s.len() % LANES);
    (body.chunks_exact(LANES), rest)
}

/// [`lanes`] of a mutable slice.
#[inline(always)]
fn lanes_mut<T>(s: &mut [T]) -> (std::slice::ChunksExactMut<'_, T>, &mut [T]) {
    let at = s.len() - s.len() % LANES;
    let (body, rest) = s.split_at_mut(at);
    (body.chunks_exact_mut(LANES), rest)
}

/// Running maxima of `v` by lane (the last index on ties), reduced with [`later_max`];
/// `select_all` finds its least objective as the greatest negated one.
///
/// Point indices are kept as `f64` lanes (exact below 2^53): a `usize` index chosen by a
/// comparison does not vectorize (each lane was extracted and moved with a scalar `cmov`), an
/// `f64` one is a blend, like the value beside it. The lanes are plain local arrays in the
/// loops that use them (`[f64; LANES]` values, kept in registers), filled by plain `for k in
/// 0..LANES` loops: `std::array::from_fn` there was left uninlined when an unrelated change
/// moved LLVM's inlining budget, and the search ran 3x slower.
#[derive(Clone, Copy)]
struct LaneMax {
    best: [f64; LANES],
    at: [f64; LANES],
}

impl LaneMax {
    fn new() -> Self {
        Self {
            best: [f64::NEG_INFINITY; LANES],
            at: [0.0; LANES],
        }
    }

    /// One chunk's values `v`, its points' indices `here`.
    #[inline(always)]
    fn push(self, v: [f64; LANES], here: [f64; LANES]) -> Self {
        let mut out = self;
        for k in 0..LANES {
            let take = v[k] >= self.best[k];
            out.best[k] = if take { v[k] } else { self.best[k] };
            out.at[k] = if take { here[k] } else { self.at[k] };
        }
        out
    }

    /// The maximum over the lanes and its point.
    #[inline(always)]
    fn reduce(&self) -> (f64, usize) {
        let mut out = (f64::NEG_INFINITY, 0usize);
        for k in 0..LANES {
            out = later_max(out, (self.best[k], self.at[k] as usize));
        }
        out
    }
}

/// The next chunk's point indices.
#[inline(always)]
fn next_chunk(here: [f64; LANES]) -> [f64; LANES] {
    let mut next = here;
    for h in &mut next {
        *h += LANES as f64;
    }
    next
}

/// `[0, 1, .., LANES - 1]` as `f64`: the first chunk's point indices.
#[inline(always)]
fn lane_indices() -> [f64; LANES] {
    let mut here = [0.0; LANES];
    for (k, h) in here.iter_mut().enumerate() {
        *h = k as f64;
    }
    here
}

/// The larger of two (value, index) maxima; the later index on ties.
fn later_max(a: (f64, usize), b: (f64, usize)) -> (f64, usize) {
    if b.0 > a.0 || (b.0 == a.0 && b.1 > a.1) {
        b
    } else {
        a
    }
}

/// The smaller of two (value, index) minima; the later index on ties.
fn later_min(a: (f64, usize), b: (f64, usize)) -> (f64, usize) {
    if b.0 < a.0 || (b.0 == a.0 && b.1 > a.1) {
        b
    } else {
        a
    }
}

/// `f += wi row_i + wj row_j` on every point; returns the maximum of `up - f` and its point
/// (the last one on ties).
#[inline(always)]
fn update_all_impl(
    f: &mut [f64],
    up: &[f64],
    row_i: &[f32],
    row_j: &[f32],
    wi: f64,
    wj: f64,
) -> (f64, usize) {
    let n = f.len();
    let (fc, ft) = lanes_mut(f);
    let (uc, ut) = lanes(&up[..n]);
    let (ic, it) = lanes(&row_i[..n]);
    let (jc, jt) = lanes(&row_j[..n]);
    let mut lanes_max = LaneMax::new();
    let mut here = lane_indices();
    for (((fv, uv), iv), jv) in fc.zip(uc).zip(ic).zip(jc) {
        let mut v = [0.0; LANES];
        for k in 0..LANES {
            let nf = fv[k] + (wi * iv[k] as f64 + wj * jv[k] as f64);
            fv[k] = nf;
            v[k] = uv[k] - nf;
        }
        lanes_max = lanes_max.push(v, here);
        here = next_chunk(here);
    }
    let mut out = lanes_max.reduce();
    let base = n - ft.len();
    for (k, (((fv, &u), &ki), &kj)) in ft.iter_mut().zip(ut).zip(it).zip(jt).enumerate() {
        *fv += wi * ki as f64 + wj * kj as f64;
        out = later_max(out, (u - *fv, base + k));
    }
    out
}

/// The maximum of `up - f` over every point and its point (the last one on ties).
#[inline(always)]
fn max_up_all_impl(f: &[f64], up: &[f64]) -> (f64, usize) {
    let n = f.len();
    let (fc, ft) = lanes(f);
    let (uc, ut) = lanes(&up[..n]);
    let mut lanes_max = LaneMax::new();
    let mut here = lane_indices();
    for (fv, uv) in fc.zip(uc) {
        let mut v = [0.0; LANES];
        for k in 0..LANES {
            v[k] = uv[k] - fv[k];
        }
        lanes_max = lanes_max.push(v, here);
        here = next_chunk(here);
    }
    let mut out = lanes_max.reduce();
    let base = n - ft.len();
    for (k, (&fv, &u)) in ft.iter().zip(ut).enumerate() {
        out = later_max(out, (u - fv, base + k));
    }
    out
}

/// WSS2's second choice over every point: the maximum of `f + low` (`gmax2`) and the point of
/// the least `-(gmax + f + low)^2 / (2 - 2 K_ir)` among those with `gmax + f + low > 0` (the
/// last one on ties; `f64::INFINITY` when there is none).
#[inline(always)]
fn select_all_impl(f: &[f64], low: &[f64], row_i: &[f32], gmax: f64) -> (f64, (f64, usize)) {
    let n = f.len();
    let (fc, ft) = lanes(f);
    let (lc, lt) = lanes(&low[..n]);
    let (ic, it) = lanes(&row_i[..n]);
    let mut g2 = [f64::NEG_INFINITY; LANES];
    // The least objective is the greatest of its negations (exact; ties keep the last point).
    let mut least = LaneMax::new();
    let mut here = lane_indices();
    let obj = |v: f64, k: f32| {
        let gd = gmax + v;
        let quad = (2.0 - 2.0 * k as f64).max(TAU);
        let o = -(gd * gd) / quad;
        if gd > 0.0 {
            o
        } else {
            f64::INFINITY
        }
    };
    for ((fv, lv), iv) in fc.zip(lc).zip(ic) {
        let mut neg_o = [0.0; LANES];
        for k in 0..LANES {
            let v = fv[k] + lv[k];
            g2[k] = g2[k].max(v);
            neg_o[k] = -obj(v, iv[k]);
        }
        least = least.push(neg_o, here);
        here = next_chunk(here);
    }
    let mut gmax2 = f64::NEG_INFINITY;
    for g in g2 {
        gmax2 = gmax2.max(g);
    }
    let (neg_min, at) = least.reduce();
    let mut out = (-neg_min, at);
    let base = n - ft.len();
    for (k, ((&fv, &l), &ki)) in ft.iter().zip(lt).zip(it).enumerate() {
        let v = fv + l;
        gmax2 = gmax2.max(v);
        out = later_min(out, (obj(v, ki), base + k));
    }
    (gmax2, out)
}

dispatch!(update_all, update_all_avx2, update_all_impl,
    (f: &mut [f64], up: &[f64], row_i: &[f32], row_j: &[f32], wi: f64, wj: f64) -> (f64, usize));
dispatch!(max_up_all, max_up_all_avx2, max_up_all_impl, (f: &[f64], up: &[f64]) -> (f64, usize));
dispatch!(select_all, select_all_avx2, select_all_impl,
    (f: &[f64], low: &[f64], row_i: &[f32], gmax: f64) -> (f64, (f64, usize)));

/// `fbar += w K_col` (a variable entering or leaving its upper bound).
fn add_column(fbar: &mut [f64], row: &[f32], w: f64) {
    for (b, &k) in fbar.iter_mut().zip(row) {
        *b += w * k as f64;
    }
}

/// The analytic step on the pair `(a_i, a_j)` (gradients `g_i`, `g_j`, `Q_ij = qij`, labels
/// equal or not), clipped to the box `[0, c]` along the equality constraint (libsvm's update).
fn pair_step(ai: f64, aj: f64, gi: f64, gj: f64, qij: f64, same_sign: bool, c: f64) -> (f64, f64) {
    let (mut ai, mut aj) = (ai, aj);
    if !same_sign {
        let mut quad = 2.0 + 2.0 * qij;
        if quad <= 0.0 {
            quad = TAU;
        }
        let delta = (-gi - gj) / quad;
        let diff = ai - aj;
        ai += delta;
        aj += delta;
        if diff > 0.0 {
            if aj < 0.0 {
                aj = 0.0;
                ai = diff;
            }
        } else if ai < 0.0 {
            ai = 0.0;
            aj = -diff;
        }
        if diff > 0.0 {
            if ai > c {
                ai = c;
                aj = c - diff;
            }
        } else if aj > c {
            aj = c;
            ai = c + diff;
        }
    } else {
        let mut quad = 2.0 - 2.0 * qij;
        if quad <= 0.0 {
            quad = TAU;
        }
        let delta = (gi - gj) / quad;
        let sum = ai + aj;
        ai -= delta;
        aj += delta;
        if sum > c {
            if ai > c {
                ai = c;
                aj = sum - c;
            }
        } else if aj < 0.0 {
            aj = 0.0;
            ai = sum;
        }
        if sum > c {
            if aj > c {
                aj = c;
                ai = sum - c;
            }
        } else if ai < 0.0 {
            ai = 0.0;
            aj = sum;
        }
    }
    (ai, aj)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// n × 3 points in [-2, 2] (splitmix-like LCG) and a smooth noisy target.
    fn data(n: usize) -> (Vec<f64>, Vec<f64>) {
        let mut state = 12345u64;
        let mut unit = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let x: Vec<f64> = (0..n * 3).map(|_| 4.0 * unit() - 2.0).collect();
        let y = (0..n)
            .map(|i| {
                let r = &x[i * 3..i * 3 + 3];
                (1.5 * r[0]).sin() * r[1].cos() + 0.3 * r[2] + 0.05 * (unit() - 0.5)
            })
            .collect();
        (x, y)
    }

    fn settings(c: f64, epsilon: f64, tol: f64) -> SmoSettings {
        SmoSettings {
            c,
            epsilon,
            gamma: 0.5,
            tol,
            cache_bytes: 64 << 20,
            shrinking: true,
            parallel_rows: false,
            max_iter: 10_000_000,
        }
    }

    /// Decision values on the training points.
    fn decision(x: &[f64], sol: &SmoSolution) -> Vec<f64> {
        let n = sol.coef.len();
        let mut k = RbfKernel::new(x, 3, 0.5, 64 << 20, false);
        (0..n)
            .map(|i| {
                k.touch(i);
                let row = k.row(i);
                sol.coef
                    .iter()
                    .zip(row)
                    .map(|(a, &kk)| a * kk as f64)
                    .sum::<f64>()
                    + sol.bias
            })
            .collect()
    }

    #[test]
    fn a_shared_kernel_solves_bit_identically_and_computes_each_row_once() {
        let (x, y) = data(150);
        let mut kernel = RbfKernel::new(&x, 3, 0.5, 64 << 20, false);
        for (c, eps) in [(0.5, 0.05), (5.0, 0.02), (50.0, 0.01)] {
            let own = solve(&x, 3, &y, &settings(c, eps, 1e-3));
            let shared = solve_with(&mut kernel, &y, &settings(c, eps, 1e-3), None);
            assert_eq!(own.coef, shared.coef);
            assert_eq!(own.bias.to_bits(), shared.bias.to_bits());
            assert_eq!(own.iterations, shared.iterations);
        }
        assert!(kernel.rows_computed() <= 150, "{}", kernel.rows_computed());
    }

    /// The full passes agree with a sequential scan (the last index on ties, ineligible points
    /// at -inf skipped) and give the same bits on the AVX2 and the baseline code.
    #[test]
    fn full_passes_match_a_sequential_scan_on_both_code_paths() {
        let n = 1003; // not a multiple of the lane count
        let (x, y) = data(n);
        let mut k = RbfKernel::new(&x, 3, 0.5, 64 << 20, false);
        k.touch(5);
        k.touch(700);
        let (row_i, row_j) = (k.row(5).to_vec(), k.row(700).to_vec());
        // Offsets with ties (two points share the largest value) and ineligible points.
        let f: Vec<f64> = y.iter().map(|v| (v * 8.0).round() / 8.0).collect();
        let up: Vec<f64> = (0..n)
            .map(|r| match r % 7 {
                0 => f64::NEG_INFINITY,
                1 => 0.01,
                _ => -0.01,
            })
            .collect();
        let low: Vec<f64> = (0..n)
            .map(|r| match r % 5 {
                0 => f64::NEG_INFINITY,
                1 | 2 => 0.01,
                _ => -0.01,
            })
            .collect();
        let seq_max = |f: &[f64]| {
            let mut best = (f64::NEG_INFINITY, 0usize);
            for r in 0..n {
                let v = up[r] - f[r];
                if v >= best.0 {
                    best = (v, r);
                }
            }
            best
        };
        assert_eq!(max_up_all(false, &f, &up), seq_max(&f));
        assert_eq!(max_up_all(has_avx2(), &f, &up), seq_max(&f));
        let (mut f1, mut f2) = (f.clone(), f.clone());
        let a = update_all(false, &mut f1, &up, &row_i, &row_j, 0.3, -0.2);
        let b = update_all(has_avx2(), &mut f2, &up, &row_i, &row_j, 0.3, -0.2);
        let want: Vec<f64> = (0..n)
            .map(|r| f[r] + (0.3 * row_i[r] as f64 + -0.2 * row_j[r] as f64))
            .collect();
        assert_eq!(f1, want);
        assert_eq!(f2, want);
        assert_eq!(a, seq_max(&want));
        assert_eq!(b, a);
        let gmax = 0.4;
        let (mut g2, mut best) = (f64::NEG_INFINITY, (f64::INFINITY, 0usize));
        for r in 0..n {
            let v = f[r] + low[r];
            g2 = g2.max(v);
            let gd = gmax + v;
            if gd > 0.0 {
                let o = -(gd * gd) / (2.0 - 2.0 * row_i[r] as f64).max(TAU);
                if o <= best.0 {
                    best = (o, r);
                }
            }
        }
        assert_eq!(select_all(false, &f, &low, &row_i, gmax), (g2, best));
        assert_eq!(select_all(has_avx2(), &f, &low, &row_i, gmax), (g2, best));
    }

    /// Rows filled by the AVX2 and the baseline code are the same bits, and within f32
    /// rounding of the kernel computed with libm.
    #[test]
    fn kernel_rows_match_across_code_paths_and_libm() {
        let (x, _) = data(2500);
        let kernel = RbfKernel::new(&x, 3, 0.7, 64 << 20, false);
        let xi: Vec<f64> = x[..3].to_vec();
        let sqi: f64 = xi.iter().map(|v| v * v).sum();
        let (mut a, mut b) = (vec![0f32; 1000], vec![0f32; 1000]);
        fill_span(false, &kernel.kd, &xi, sqi, 1200, &mut a);
        fill_span(has_avx2(), &kernel.kd, &xi, sqi, 1200, &mut b);
        assert_eq!(a, b);
        for (j, &k) in a.iter().enumerate() {
            let xj = &x[(1200 + j) * 3..(1201 + j) * 3];
            let d2: f64 = xi.iter().zip(xj).map(|(p, q)| (p - q) * (p - q)).sum();
            let exact = (-0.7 * d2).exp();
            assert!(
                (k as f64 - exact).abs() <= 1e-7 * exact + 1e-12,
                "{j}: {k} vs {exact}"
            );
        }
    }

    #[test]
    fn feasible_start_is_in_the_box_and_balanced() {
        let coef = [3.0, -0.5, 2.0, -4.0, -0.5];
        let v = feasible_start(&coef, 1.0);
        assert!(v.iter().all(|a| (-1.0..=1.0).contains(a)), "{v:?}");
        assert!(v.iter().sum::<f64>().abs() < 1e-15, "{v:?}");
        // The clipped negative side (-1, -0.5, -0.5) is kept; the positive side is scaled.
        assert_eq!(&v[1..], &[-0.5, 1.0, -1.0, -0.5][..]);
        assert!((v[0] - 1.0).abs() < 1e-15);
        // A solution inside the box comes back unchanged.
        let inside = [0.25, -0.25, 0.0];
        assert_eq!(feasible_start(&inside, 1.0), inside.to_vec());
    }

    /// The tight cold solve at C = 10, epsilon = 0.02 that the warm-start tests aim at: its
    /// decision values on the training points and their scale.
    fn cold_reference(x: &[f64], y: &[f64]) -> (Vec<f64>, f64) {
        let cold = solve(x, 3, y, &settings(10.0, 0.02, 1e-7));
        let f_cold = decision(x, &cold);
        let scale = f_cold.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        (f_cold, scale)
    }

    /// The largest |f - f_cold| of `sol` over the training points.
    fn worst_gap(x: &[f64], sol: &SmoSolution, f_cold: &[f64]) -> f64 {
        f_cold
            .iter()
            .zip(&decision(x, sol))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max)
    }

    #[test]
    fn warm_starts_from_smaller_and_larger_c_reach_the_cold_optimum() {
        let (x, y) = data(200);
        let tight = 1e-7;
        let (f_cold, scale) = cold_reference(&x, &y);
        let mut kernel = RbfKernel::new(&x, 3, 0.5, 64 << 20, false);
        for (c0, eps0) in [(1.0, 0.02), (100.0, 0.02), (10.0, 0.04), (3.0, 0.005)] {
            let from = solve_with(&mut kernel, &y, &settings(c0, eps0, 1e-3), None);
            let warm = solve_with(
                &mut kernel,
                &y,
                &settings(10.0, 0.02, tight),
                Some(Start::Coef(&from.coef)),
            );
            assert!(warm.coef.iter().all(|a| a.abs() <= 10.0));
            assert!(warm.coef.iter().sum::<f64>().abs() < 1e-9);
            let worst = worst_gap(&x, &warm, &f_cold);
            assert!(
                worst <= 1e-6 * scale,
                "from C = {c0}, eps = {eps0}: max |f_warm - f_cold| = {worst:e} (scale {scale})"
            );
        }
    }

    /// A start carrying the earlier solve's gradients (same or smaller C) reaches the cold
    /// optimum, and the gradient it carries is the one recomputed from the coefficients.
    #[test]
    fn starts_with_the_earlier_gradients_reach_the_cold_optimum() {
        let (x, y) = data(200);
        let tight = 1e-7;
        let (f_cold, scale) = cold_reference(&x, &y);
        let mut kernel = RbfKernel::new(&x, 3, 0.5, 64 << 20, false);
        for (c0, eps0) in [(1.0, 0.02), (10.0, 0.04), (3.0, 0.005), (10.0, 0.02)] {
            let from = solve_with(&mut kernel, &y, &settings(c0, eps0, 1e-3), None);
            // The carried gradients against ones computed afresh from the coefficients:
            // f = K coef - y, fbar = C (sum of the columns at +C - those at -C).
            for (r, (&f, &fbar)) in from.grads.f.iter().zip(&from.grads.fbar).enumerate() {
                kernel.touch(r);
                let row = kernel.row(r);
                let (mut kc, mut kb) = (-y[r], 0.0);
                for (&a, &k) in from.coef.iter().zip(row) {
                    kc += a * k as f64;
                    if a.abs() >= c0 {
                        kb += c0 * a.signum() * k as f64;
                    }
                }
                assert!((f - kc).abs() < 1e-9, "f[{r}]: {f} vs {kc}");
                assert!((fbar - kb).abs() < 1e-9, "fbar[{r}]: {fbar} vs {kb}");
            }
            let start = Start::Solved {
                coef: &from.coef,
                grads: &from.grads,
                c: c0,
            };
            let warm = solve_with(&mut kernel, &y, &settings(10.0, 0.02, tight), Some(start));
            let worst = worst_gap(&x, &warm, &f_cold);
            assert!(
                worst <= 1e-6 * scale,
                "from C = {c0}, eps = {eps0}: {worst:e}"
            );
        }
    }
}
