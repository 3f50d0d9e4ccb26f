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

const TAU: f64 = 1e-12;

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
    /// The final gradient and upper-bound gradient of the 2n variables, with which another
    /// solve on the same points starts without recomputing them ([`Start::Solved`]).
    pub grads: Gradients,
}

/// The gradient `G = p + Q a` of the dual's 2n variables and `G_bar = C sum over the variables
/// at their upper bound of Q`'s columns, as a solve ended.
#[derive(Debug, Clone)]
pub(crate) struct Gradients {
    pub grad: Vec<f64>,
    pub grad_bar: Vec<f64>,
}

/// Where a solve starts, other than from zero.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Start<'a> {
    /// Coefficients `a+ - a-` of an earlier solution on the same points (any C or epsilon):
    /// made feasible for this C ([`feasible_start`]), the gradient computed from them (one
    /// kernel row per non-zero coefficient).
    Coef(&'a [f64]),
    /// An earlier solution on the same points at `c <= ` this C, with its final gradients:
    /// feasible as it is, and `p` depends on epsilon only through `+ epsilon` on every
    /// variable, so its gradient is the earlier one plus the change in epsilon (O(n) instead
    /// of O(n n_SV)); at the same C the upper-bound gradient is the earlier one, at a larger C
    /// no variable is at the bound yet (0).
    Solved {
        coef: &'a [f64],
        grads: &'a Gradients,
        c: f64,
        epsilon: f64,
    },
}

/// Kernel data: row-major points and their squared norms.
#[derive(Debug)]
struct KernelData<'a> {
    x: &'a [f64],
    d: usize,
    n: usize,
    sq: Vec<f64>,
    gamma: f64,
    parallel: bool,
}

impl KernelData<'_> {
    fn fill_row(&self, i: usize, out: &mut [f32]) {
        let xi = &self.x[i * self.d..(i + 1) * self.d];
        let sqi = self.sq[i];
        let g = self.gamma;
        let d = self.d;
        let kern = |(j, o): (usize, &mut f32)| {
            let xj = &self.x[j * d..(j + 1) * d];
            let mut dot = 0.0;
            for k in 0..d {
                dot += xi[k] * xj[k];
            }
            let d2 = (sqi + self.sq[j] - 2.0 * dot).max(0.0);
            *o = (-g * d2).exp() as f32;
        };
        if self.parallel && self.n >= PARALLEL_ROW_MIN {
            out.par_iter_mut()
                .enumerate()
                .with_min_len(1024)
                .for_each(kern);
        } else {
            out.iter_mut().enumerate().for_each(kern);
        }
        out[i] = 1.0;
    }
}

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
pub(crate) struct RbfKernel<'a> {
    kd: KernelData<'a>,
    cache: KernelCache,
}

impl<'a> RbfKernel<'a> {
    /// The kernel of row-major `x` (n × d) with width `gamma`, caching at most `cache_bytes`
    /// of rows; `parallel` lets long rows be filled with rayon.
    pub(crate) fn new(
        x: &'a [f64],
        d: usize,
        gamma: f64,
        cache_bytes: usize,
        parallel: bool,
    ) -> Self {
        let n = x.len().checked_div(d).unwrap_or(0);
        let sq: Vec<f64> = (0..n)
            .map(|i| x[i * d..(i + 1) * d].iter().map(|v| v * v).sum())
            .collect();
        Self {
            kd: KernelData {
                x,
                d,
                n,
                sq,
                gamma,
                parallel,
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

/// Active (unshrunk) variables, split by label: `pos` holds real indices r of active `a+_r`
/// (variable r), `neg` those of active `a-_r` (variable n + r). Both ascending. The split
/// removes the label branch and the index arithmetic from the hot loops.
struct Active {
    pos: Vec<u32>,
    neg: Vec<u32>,
}

impl Active {
    fn full(n: usize) -> Self {
        let all: Vec<u32> = (0..n as u32).collect();
        Self {
            pos: all.clone(),
            neg: all,
        }
    }
    fn len(&self) -> usize {
        self.pos.len() + self.neg.len()
    }
}

/// Solves the epsilon-SVR dual for row-major `x` (n × d) and targets `y`, from zero, with a
/// kernel of its own.
pub(crate) fn solve(x: &[f64], d: usize, y: &[f64], s: &SmoSettings) -> SmoSolution {
    let mut kernel = RbfKernel::new(x, d, s.gamma, s.cache_bytes, s.parallel_rows);
    solve_with(&mut kernel, y, s, None)
}

/// The start's alpha, gradient and upper-bound gradient (`alpha`, `grad = p`, `grad_bar = 0`
/// on entry, as for a start from zero).
#[allow(clippy::too_many_arguments)]
fn start_from(
    start: Start,
    kernel: &mut RbfKernel,
    c: f64,
    epsilon: f64,
    alpha: &mut [f64],
    grad: &mut [f64],
    grad_bar: &mut [f64],
) {
    match start {
        Start::Solved {
            coef,
            grads,
            c: c0,
            epsilon: e0,
        } if c0 <= c => {
            set_alpha(coef, alpha);
            let de = epsilon - e0;
            for (g, &g0) in grad.iter_mut().zip(&grads.grad) {
                *g = g0 + de;
            }
            if c0 == c {
                grad_bar.copy_from_slice(&grads.grad_bar);
            }
        }
        Start::Solved { coef, .. } | Start::Coef(coef) => {
            start_from_coef(coef, kernel, c, alpha, grad, grad_bar)
        }
    }
}

/// `a+ = max(coef, 0)`, `a- = max(-coef, 0)` (one coefficient per point).
fn set_alpha(coef: &[f64], alpha: &mut [f64]) {
    let n = alpha.len() / 2;
    assert_eq!(coef.len(), n, "one start coefficient per point");
    for (r, &a) in coef.iter().enumerate() {
        alpha[r] = a.max(0.0);
        alpha[n + r] = (-a).max(0.0);
    }
}

/// [`Start::Coef`]: alpha from the coefficients made feasible, the gradients computed.
fn start_from_coef(
    coef: &[f64],
    kernel: &mut RbfKernel,
    c: f64,
    alpha: &mut [f64],
    grad: &mut [f64],
    grad_bar: &mut [f64],
) {
    let n = kernel.n();
    let coef = feasible_start(coef, c);
    set_alpha(&coef, alpha);
    // grad_t = p_t + sum_u Q_tu a_u = p_t + s_t (K coef)_r; grad_bar likewise over the
    // variables at their upper bound, in index order (deterministic).
    let (mut v, mut vbar) = (vec![0.0f64; n], vec![0.0f64; n]);
    for (r, &a) in coef.iter().enumerate() {
        if a == 0.0 {
            continue;
        }
        let up = if alpha[r] >= c {
            c
        } else if alpha[n + r] >= c {
            -c
        } else {
            0.0
        };
        kernel.touch(r);
        let row = kernel.row(r);
        for ((vk, bk), &kk) in v.iter_mut().zip(vbar.iter_mut()).zip(row) {
            *vk += a * kk as f64;
            *bk += up * kk as f64;
        }
    }
    for k in 0..n {
        grad[k] += v[k];
        grad[n + k] -= v[k];
        grad_bar[k] = vbar[k];
        grad_bar[n + k] = -vbar[k];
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
    let l = 2 * n;
    let c = s.c;

    // Variable t < n is a+_t (label +1), t >= n is a-_{t-n} (label -1).
    let real = |t: usize| if t < n { t } else { t - n };
    let sign = |t: usize| if t < n { 1.0 } else { -1.0 };
    let p: Vec<f64> = (0..l)
        .map(|t| {
            if t < n {
                s.epsilon - y[t]
            } else {
                s.epsilon + y[t - n]
            }
        })
        .collect();

    let update_status = |a: f64| {
        if a >= c {
            Bound::Upper
        } else if a <= 0.0 {
            Bound::Lower
        } else {
            Bound::Free
        }
    };
    let mut alpha = vec![0.0f64; l];
    let mut grad = p.clone();
    let mut grad_bar = vec![0.0f64; l];
    if let Some(start) = start {
        start_from(
            start,
            kernel,
            c,
            s.epsilon,
            &mut alpha,
            &mut grad,
            &mut grad_bar,
        );
    }
    let mut status: Vec<Bound> = alpha.iter().map(|&a| update_status(a)).collect();
    let mut active = Active::full(n);
    let mut unshrink = false;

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
                let (gmax1, gmax2) = max_violations(n, &active, &grad, &status);
                if !unshrink && gmax1 + gmax2 <= s.tol * 10.0 {
                    unshrink = true;
                    reconstruct_inactive(
                        &active, &mut grad, &grad_bar, &alpha, &status, &p, kernel,
                    );
                    active = Active::full(n);
                }
                shrink(n, &mut active, &grad, &status, gmax1, gmax2);
            }
        }

        let mut ws = select_working_set(n, &active, &grad, &status, s.tol, kernel);
        if ws.is_none() {
            if active.len() < l {
                reconstruct_inactive(&active, &mut grad, &grad_bar, &alpha, &status, &p, kernel);
                active = Active::full(n);
                ws = select_working_set(n, &active, &grad, &status, s.tol, kernel);
                counter = 1;
            }
            if ws.is_none() {
                break;
            }
        }
        let Some((i, j)) = ws else { break };
        iter += 1;

        let (ri, rj) = (real(i), real(j));
        kernel.touch(ri);
        kernel.touch(rj);
        let kij = kernel.row(ri)[rj] as f64;
        // Q_ij = s_i s_j K_ij ; QD = K_ii = 1 (Gaussian).
        let qij = sign(i) * sign(j) * kij;
        let (old_ai, old_aj) = (alpha[i], alpha[j]);
        let (ai, aj) = pair_step(old_ai, old_aj, grad[i], grad[j], qij, sign(i) == sign(j), c);
        alpha[i] = ai;
        alpha[j] = aj;
        let dai = ai - old_ai;
        let daj = aj - old_aj;
        // G_k += Q_ki dai + Q_kj daj = s_k (s_i dai K_ik + s_j daj K_jk)
        let (wi, wj) = (sign(i) * dai, sign(j) * daj);
        update_gradient(&active, &mut grad, kernel.row(ri), kernel.row(rj), wi, wj);
        // grad_bar when a variable enters or leaves the upper bound.
        for t in [i, j] {
            let was_upper = status[t] == Bound::Upper;
            status[t] = update_status(alpha[t]);
            let is_upper = status[t] == Bound::Upper;
            if was_upper != is_upper {
                let w = if is_upper { c } else { -c } * sign(t);
                add_column(&mut grad_bar, kernel.row(real(t)), w);
            }
        }
    }

    if active.len() < l {
        reconstruct_inactive(&active, &mut grad, &grad_bar, &alpha, &status, &p, kernel);
    }

    let rho = calculate_rho(n, &grad, &status);
    let coef: Vec<f64> = (0..n).map(|r| alpha[r] - alpha[r + n]).collect();
    SmoSolution {
        coef,
        bias: -rho,
        iterations: iter,
        reached_max_iter,
        grads: Gradients { grad, grad_bar },
    }
}

/// Reconstructs the gradient of the inactive variables from `grad_bar` and the free ones.
fn reconstruct_inactive(
    active: &Active,
    grad: &mut [f64],
    grad_bar: &[f64],
    alpha: &[f64],
    status: &[Bound],
    p: &[f64],
    kernel: &mut RbfKernel,
) {
    let l = grad.len();
    let n = l / 2;
    if active.len() == l {
        return;
    }
    let real = |t: usize| if t < n { t } else { t - n };
    let sign = |t: usize| if t < n { 1.0 } else { -1.0 };
    let mut is_active = vec![false; l];
    for &r in &active.pos {
        is_active[r as usize] = true;
    }
    for &r in &active.neg {
        is_active[n + r as usize] = true;
    }
    let inactive: Vec<usize> = (0..l).filter(|&t| !is_active[t]).collect();
    for &k in &inactive {
        grad[k] = grad_bar[k] + p[k];
    }
    for j in 0..l {
        if status[j] == Bound::Free {
            kernel.touch(real(j));
            let row = kernel.row(real(j));
            let aj = alpha[j] * sign(j);
            for &k in &inactive {
                grad[k] += aj * sign(k) * row[real(k)] as f64;
            }
        }
    }
}

/// libsvm's do_shrinking, first half: the largest violations "up" (`gmax1`) and "down"
/// (`gmax2`) over the active variables.
fn max_violations(n: usize, active: &Active, grad: &[f64], status: &[Bound]) -> (f64, f64) {
    let (mut gmax1, mut gmax2) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for &r in &active.pos {
        let t = r as usize;
        if status[t] != Bound::Upper {
            gmax1 = gmax1.max(-grad[t]);
        }
        if status[t] != Bound::Lower {
            gmax2 = gmax2.max(grad[t]);
        }
    }
    for &r in &active.neg {
        let t = n + r as usize;
        if status[t] != Bound::Upper {
            gmax2 = gmax2.max(-grad[t]);
        }
        if status[t] != Bound::Lower {
            gmax1 = gmax1.max(grad[t]);
        }
    }
    (gmax1, gmax2)
}

/// libsvm's do_shrinking, second half: drops the bounded variables that cannot move back.
fn shrink(n: usize, active: &mut Active, grad: &[f64], status: &[Bound], gmax1: f64, gmax2: f64) {
    active.pos.retain(|&r| {
        let t = r as usize;
        match status[t] {
            Bound::Upper => -grad[t] <= gmax1,
            Bound::Lower => grad[t] <= gmax2,
            Bound::Free => true,
        }
    });
    active.neg.retain(|&r| {
        let t = n + r as usize;
        match status[t] {
            Bound::Upper => -grad[t] <= gmax2,
            Bound::Lower => grad[t] <= gmax1,
            Bound::Free => true,
        }
    });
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

/// `G_k += w_i K_ik + w_j K_jk` on `a+` and `-=` on `a-`, over the active variables.
fn update_gradient(
    active: &Active,
    grad: &mut [f64],
    row_i: &[f32],
    row_j: &[f32],
    wi: f64,
    wj: f64,
) {
    let n = grad.len() / 2;
    let (gpos, gneg) = grad.split_at_mut(n);
    if active.pos.len() == n && active.neg.len() == n {
        for (((gp, gn), &ki), &kj) in gpos.iter_mut().zip(gneg.iter_mut()).zip(row_i).zip(row_j) {
            let v = wi * ki as f64 + wj * kj as f64;
            *gp += v;
            *gn -= v;
        }
    } else {
        for &r in &active.pos {
            let r = r as usize;
            gpos[r] += wi * row_i[r] as f64 + wj * row_j[r] as f64;
        }
        for &r in &active.neg {
            let r = r as usize;
            gneg[r] -= wi * row_i[r] as f64 + wj * row_j[r] as f64;
        }
    }
}

/// `G_bar += w K_col` on `a+` and `-=` on `a-` (a variable entering or leaving its bound).
fn add_column(grad_bar: &mut [f64], row: &[f32], w: f64) {
    let n = grad_bar.len() / 2;
    let (bpos, bneg) = grad_bar.split_at_mut(n);
    for ((bp, bn), &k) in bpos.iter_mut().zip(bneg.iter_mut()).zip(row) {
        let v = w * k as f64;
        *bp += v;
        *bn -= v;
    }
}

/// rho (libsvm calculate_rho): the mean of `s_t G_t` over the free variables, else the middle
/// of the bounds' range; `f(x) = sum coef K - rho`.
fn calculate_rho(n: usize, grad: &[f64], status: &[Bound]) -> f64 {
    let sign = |t: usize| if t < n { 1.0 } else { -1.0 };
    let (mut ub, mut lb, mut sum_free, mut nr_free) =
        (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
    for (t, st) in status.iter().enumerate() {
        let yg = sign(t) * grad[t];
        match st {
            Bound::Upper => {
                if t >= n {
                    ub = ub.min(yg)
                } else {
                    lb = lb.max(yg)
                }
            }
            Bound::Lower => {
                if t < n {
                    ub = ub.min(yg)
                } else {
                    lb = lb.max(yg)
                }
            }
            Bound::Free => {
                nr_free += 1;
                sum_free += yg;
            }
        }
    }
    if nr_free > 0 {
        sum_free / nr_free as f64
    } else {
        (ub + lb) / 2.0
    }
}

/// WSS2: returns `(i, j)` (variable indices) or `None` when the maximal violation is below
/// `tol`.
fn select_working_set(
    n: usize,
    active: &Active,
    grad: &[f64],
    status: &[Bound],
    tol: f64,
    kernel: &mut RbfKernel,
) -> Option<(usize, usize)> {
    // i: maximal violating variable "up": label +1 below C (-G), label -1 above 0 (G).
    let mut gmax = f64::NEG_INFINITY;
    let mut gmax_idx = NONE;
    for &r in &active.pos {
        let t = r as usize;
        if status[t] != Bound::Upper && -grad[t] >= gmax {
            gmax = -grad[t];
            gmax_idx = t;
        }
    }
    for &r in &active.neg {
        let t = n + r as usize;
        if status[t] != Bound::Lower && grad[t] >= gmax {
            gmax = grad[t];
            gmax_idx = t;
        }
    }
    if gmax_idx == NONE {
        return None;
    }
    let i = gmax_idx;
    let ri = if i < n { i } else { i - n };
    kernel.touch(ri);
    let row_i = kernel.row(ri);
    let mut gmax2 = f64::NEG_INFINITY;
    let mut gmin_idx = NONE;
    let mut obj_diff_min = f64::INFINITY;
    // j: second-order choice; K_ii + K_tt - 2 K_it = 2 - 2 K_it for the Gaussian kernel.
    for &r in &active.pos {
        let t = r as usize;
        if status[t] != Bound::Lower {
            let g = grad[t];
            let grad_diff = gmax + g;
            if g >= gmax2 {
                gmax2 = g;
            }
            if grad_diff > 0.0 {
                let mut quad = 2.0 - 2.0 * row_i[t] as f64;
                if quad <= 0.0 {
                    quad = TAU;
                }
                let obj = -(grad_diff * grad_diff) / quad;
                if obj <= obj_diff_min {
                    gmin_idx = t;
                    obj_diff_min = obj;
                }
            }
        }
    }
    for &r in &active.neg {
        let t = n + r as usize;
        if status[t] != Bound::Upper {
            let g = grad[t];
            let grad_diff = gmax - g;
            if -g >= gmax2 {
                gmax2 = -g;
            }
            if grad_diff > 0.0 {
                let mut quad = 2.0 - 2.0 * row_i[r as usize] as f64;
                if quad <= 0.0 {
                    quad = TAU;
                }
                let obj = -(grad_diff * grad_diff) / quad;
                if obj <= obj_diff_min {
                    gmin_idx = t;
                    obj_diff_min = obj;
                }
            }
        }
    }
    if gmax + gmax2 < tol || gmin_idx == NONE {
        return None;
    }
    Some((i, gmin_idx))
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
            // The carried gradient, shifted to epsilon 0.02, against one computed afresh.
            let (n, de) = (y.len(), 0.02 - eps0);
            let (mut a, mut g, mut gb) = (vec![0.0; 2 * n], vec![0.0; 2 * n], vec![0.0; 2 * n]);
            for t in 0..2 * n {
                g[t] = if t < n { 0.02 - y[t] } else { 0.02 + y[t - n] };
            }
            start_from_coef(&from.coef, &mut kernel, c0, &mut a, &mut g, &mut gb);
            for (fresh, carried) in g.iter().zip(&from.grads.grad) {
                assert!(
                    (fresh - (carried + de)).abs() < 1e-9,
                    "{fresh} vs {carried}"
                );
            }
            let start = Start::Solved {
                coef: &from.coef,
                grads: &from.grads,
                c: c0,
                epsilon: eps0,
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
