//! Small dense linear algebra in pure Rust: Householder QR and singular values of a small
//! square matrix (one-sided Jacobi). Enough for least squares with a few dozen terms.

/// Column-major dense matrix.
#[derive(Debug, Clone)]
pub(crate) struct ColMajor {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl ColMajor {
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }
    pub fn col(&self, j: usize) -> &[f64] {
        &self.data[j * self.rows..(j + 1) * self.rows]
    }
    pub fn col_mut(&mut self, j: usize) -> &mut [f64] {
        &mut self.data[j * self.rows..(j + 1) * self.rows]
    }
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[j * self.rows + i]
    }
}

/// Householder QR factorization in place, without pivoting, so column `k` of R belongs to
/// the k-th term as the caller ordered them.
///
/// Returns the Householder vectors (stored below the diagonal of `a`, with `betas`) and the
/// diagonal of R in `rdiag`; the strict upper triangle of R is left in `a`.
pub(crate) struct Qr {
    pub a: ColMajor,
    pub betas: Vec<f64>,
    pub rdiag: Vec<f64>,
}

pub(crate) fn householder_qr(mut a: ColMajor) -> Qr {
    let (m, p) = (a.rows, a.cols);
    let mut betas = vec![0.0; p];
    let mut rdiag = vec![0.0; p];
    for k in 0..p {
        let (head, tail) = a.data.split_at_mut((k + 1) * m);
        let colk = &mut head[k * m..];
        let norm = colk[k..].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm == 0.0 {
            betas[k] = 0.0;
            rdiag[k] = 0.0;
            continue;
        }
        let alpha = if colk[k] > 0.0 { -norm } else { norm };
        // v = x - alpha e1, stored in colk[k..]; beta = 2 / (v^T v)
        colk[k] -= alpha;
        let vtv = colk[k..].iter().map(|v| v * v).sum::<f64>();
        let beta = 2.0 / vtv;
        betas[k] = beta;
        rdiag[k] = alpha;
        for j in 0..(p - k - 1) {
            let cj = &mut tail[j * m..(j + 1) * m];
            let dot: f64 = colk[k..].iter().zip(&cj[k..]).map(|(v, c)| v * c).sum();
            let s = beta * dot;
            for (c, v) in cj[k..].iter_mut().zip(&colk[k..]) {
                *c -= s * v;
            }
        }
    }
    Qr { a, betas, rdiag }
}

impl Qr {
    /// Applies Q^T to `y` in place.
    pub fn apply_qt(&self, y: &mut [f64]) {
        let m = self.a.rows;
        for k in 0..self.a.cols {
            if self.betas[k] == 0.0 {
                continue;
            }
            let v = &self.a.col(k)[k..];
            let dot: f64 = v.iter().zip(&y[k..]).map(|(a, b)| a * b).sum();
            let s = self.betas[k] * dot;
            for (yi, vi) in y[k..m].iter_mut().zip(v) {
                *yi -= s * vi;
            }
        }
    }

    /// R(i, j) for i <= j.
    pub fn r(&self, i: usize, j: usize) -> f64 {
        if i == j {
            self.rdiag[i]
        } else {
            self.a.get(i, j)
        }
    }

    /// Solves R x = b (b has length p).
    pub fn solve_r(&self, b: &[f64]) -> Vec<f64> {
        let p = self.a.cols;
        let mut x = b[..p].to_vec();
        for i in (0..p).rev() {
            let s = (i + 1..p).fold(x[i], |s, j| s - self.r(i, j) * x[j]);
            x[i] = s / self.rdiag[i];
        }
        x
    }

    /// R^{-1} as a dense p×p upper-triangular matrix, row-major.
    pub fn r_inverse(&self) -> Vec<Vec<f64>> {
        let p = self.a.cols;
        let mut inv = vec![vec![0.0; p]; p];
        for col in 0..p {
            let mut e = vec![0.0; p];
            e[col] = 1.0;
            let x = self.solve_r(&e);
            for (row, v) in x.into_iter().enumerate() {
                inv[row][col] = v;
            }
        }
        inv
    }

    /// Singular values of R (= those of the factored matrix), largest first.
    pub fn singular_values(&self) -> Vec<f64> {
        let p = self.a.cols;
        let mut m = vec![vec![0.0; p]; p];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate().skip(i) {
                *v = self.r(i, j);
            }
        }
        jacobi_singular_values(m)
    }
}

/// Singular values of a square matrix given as rows, by one-sided Jacobi rotations on its
/// columns.
fn jacobi_singular_values(rows: Vec<Vec<f64>>) -> Vec<f64> {
    let p = rows.len();
    // columns
    let mut c: Vec<Vec<f64>> = (0..p)
        .map(|j| rows.iter().map(|r| r[j]).collect())
        .collect();
    for _sweep in 0..60 {
        let mut off = 0.0f64;
        for i in 0..p {
            for j in i + 1..p {
                let alpha: f64 = c[i].iter().map(|v| v * v).sum();
                let beta: f64 = c[j].iter().map(|v| v * v).sum();
                let gamma: f64 = c[i].iter().zip(&c[j]).map(|(a, b)| a * b).sum();
                if gamma == 0.0 {
                    continue;
                }
                off = off.max(gamma.abs() / (alpha * beta).sqrt());
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let t = if zeta == 0.0 { 1.0 } else { t };
                let cs = 1.0 / (1.0 + t * t).sqrt();
                let sn = cs * t;
                // i < j, so column i lies in the first half.
                let (a, b) = c.split_at_mut(j);
                let (ci, cj) = (&mut a[i], &mut b[0]);
                for (x, y) in ci.iter_mut().zip(cj.iter_mut()) {
                    let (xi, yj) = (*x, *y);
                    *x = cs * xi - sn * yj;
                    *y = sn * xi + cs * yj;
                }
            }
        }
        if off < 1e-15 {
            break;
        }
    }
    let mut s: Vec<f64> = c
        .iter()
        .map(|col| col.iter().map(|v| v * v).sum::<f64>().sqrt())
        .collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn singular_values_of_diagonal_and_rotation() {
        let s = jacobi_singular_values(vec![vec![3.0, 0.0], vec![0.0, 0.5]]);
        assert!((s[0] - 3.0).abs() < 1e-14 && (s[1] - 0.5).abs() < 1e-14);
        // [[1,1],[0,1]]: singular values (sqrt(5)±1)/2
        let s = jacobi_singular_values(vec![vec![1.0, 1.0], vec![0.0, 1.0]]);
        let g = (5f64.sqrt() + 1.0) / 2.0;
        assert!(
            (s[0] - g).abs() < 1e-13 && (s[1] - 1.0 / g).abs() < 1e-13,
            "{s:?}"
        );
    }

    #[test]
    fn qr_solves_square_system() {
        let mut a = ColMajor::zeros(3, 3);
        let vals = [[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]];
        for (i, row) in vals.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                a.col_mut(j)[i] = *v;
            }
        }
        let qr = householder_qr(a);
        let mut b = vec![3.0, 5.0, 5.0];
        qr.apply_qt(&mut b);
        let x = qr.solve_r(&b);
        for v in x {
            assert!((v - 1.0).abs() < 1e-13);
        }
    }
}
