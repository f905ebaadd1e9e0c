//! Small dense complex linear algebra (matrices up to a few dozen rows), row-major, f64.
//!
//! The link layer's matrices are tiny (rx ≤ 64, at most a few UAVs), so an LDLᴴ factorisation written
//! out is both faster and easier to audit than a general library call.

use crate::C64;

/// A row-major complex matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct CMatrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<C64>,
}

impl CMatrix {
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![C64::new(0.0, 0.0); rows * cols],
        }
    }

    pub fn identity(n: usize) -> Self {
        let mut m = Self::zeros(n, n);
        for i in 0..n {
            m.data[i * n + i] = C64::new(1.0, 0.0);
        }
        m
    }

    /// A `rows × cols` matrix from row-major data.
    ///
    /// # Panics
    /// If `data.len() != rows · cols`.
    pub fn from_rows(rows: usize, cols: usize, data: Vec<C64>) -> Self {
        assert_eq!(data.len(), rows * cols, "matrix data length");
        Self { rows, cols, data }
    }

    #[inline]
    pub fn at(&self, r: usize, c: usize) -> C64 {
        self.data[r * self.cols + c]
    }

    #[inline]
    pub fn set(&mut self, r: usize, c: usize, v: C64) {
        self.data[r * self.cols + c] = v;
    }

    /// Column `c` as a vector.
    pub fn column(&self, c: usize) -> Vec<C64> {
        (0..self.rows).map(|r| self.at(r, c)).collect()
    }

    /// Conjugate transpose Aᴴ.
    pub fn adjoint(&self) -> Self {
        let mut m = Self::zeros(self.cols, self.rows);
        for r in 0..self.rows {
            for c in 0..self.cols {
                m.set(c, r, self.at(r, c).conj());
            }
        }
        m
    }

    /// Matrix product A·B.
    ///
    /// # Panics
    /// If A's columns are not B's rows.
    pub fn matmul(&self, b: &CMatrix) -> Self {
        assert_eq!(self.cols, b.rows, "matmul shapes");
        let mut m = Self::zeros(self.rows, b.cols);
        for r in 0..self.rows {
            for t in 0..self.cols {
                let a = self.at(r, t);
                for c in 0..b.cols {
                    m.data[r * b.cols + c] += a * b.at(t, c);
                }
            }
        }
        m
    }

    /// A·x.
    ///
    /// # Panics
    /// If `x.len()` is not A's column count.
    pub fn matvec(&self, x: &[C64]) -> Vec<C64> {
        assert_eq!(self.cols, x.len(), "matvec shapes");
        (0..self.rows)
            .map(|r| (0..self.cols).map(|c| self.at(r, c) * x[c]).sum())
            .collect()
    }

    /// Gram matrix AᴴA (cols × cols).
    pub fn gram(&self) -> Self {
        let n = self.cols;
        let mut g = Self::zeros(n, n);
        for i in 0..n {
            for j in i..n {
                let v: C64 = (0..self.rows)
                    .map(|r| self.at(r, i).conj() * self.at(r, j))
                    .sum();
                g.set(i, j, v);
                g.set(j, i, v.conj());
            }
        }
        g
    }

    pub fn is_finite(&self) -> bool {
        self.data
            .iter()
            .all(|c| c.re.is_finite() && c.im.is_finite())
    }
}

/// LDLᴴ factorisation of a Hermitian positive-definite matrix: A = L·D·Lᴴ, L unit lower triangular.
#[derive(Clone, Debug)]
pub struct Ldl {
    pub n: usize,
    /// L, row-major n × n (unit diagonal).
    pub l: Vec<C64>,
    /// D (real, positive).
    pub d: Vec<f64>,
}

impl Ldl {
    /// Factorises `a` (only the lower triangle is read). Returns `None` unless A is positive definite.
    pub fn new(a: &CMatrix) -> Option<Self> {
        assert_eq!(a.rows, a.cols, "LDL needs a square matrix");
        let n = a.rows;
        let mut l = vec![C64::new(0.0, 0.0); n * n];
        let mut d = vec![0.0; n];
        for j in 0..n {
            for i in 0..j {
                let mut v = a.at(j, i);
                for t in 0..i {
                    v -= l[j * n + t] * d[t] * l[i * n + t].conj();
                }
                l[j * n + i] = v / d[i];
            }
            let mut dj = a.at(j, j).re;
            for t in 0..j {
                dj -= l[j * n + t].norm_sqr() * d[t];
            }
            if !(dj > 0.0 && dj.is_finite()) {
                return None;
            }
            d[j] = dj;
            l[j * n + j] = C64::new(1.0, 0.0);
        }
        Some(Self { n, l, d })
    }

    /// ln det A = Σ ln d_j.
    pub fn ln_det(&self) -> f64 {
        self.d.iter().map(|x| x.ln()).sum()
    }

    /// Diagonal of A⁻¹: [A⁻¹]_uu = Σ_{j ≥ u} |(L⁻¹)_{ju}|² / d_j.
    pub fn inverse_diagonal(&self) -> Vec<f64> {
        let n = self.n;
        let m = self.l_inverse();
        (0..n)
            .map(|u| (u..n).map(|j| m[j * n + u].norm_sqr() / self.d[j]).sum())
            .collect()
    }

    /// L⁻¹ (unit lower triangular), row-major.
    fn l_inverse(&self) -> Vec<C64> {
        let n = self.n;
        let mut m = vec![C64::new(0.0, 0.0); n * n];
        for j in 0..n {
            m[j * n + j] = C64::new(1.0, 0.0);
            for i in 0..j {
                let mut v = C64::new(0.0, 0.0);
                for t in i..j {
                    v -= self.l[j * n + t] * m[t * n + i];
                }
                m[j * n + i] = v;
            }
        }
        m
    }

    /// Full inverse A⁻¹ = L⁻ᴴ D⁻¹ L⁻¹.
    pub fn inverse(&self) -> CMatrix {
        let n = self.n;
        let m = self.l_inverse();
        let mut out = CMatrix::zeros(n, n);
        for r in 0..n {
            for c in 0..n {
                let v: C64 = (r.max(c)..n)
                    .map(|j| m[j * n + r].conj() * m[j * n + c] / self.d[j])
                    .sum();
                out.set(r, c, v);
            }
        }
        out
    }
}

/// Largest eigenvalue of a Hermitian matrix (nalgebra's symmetric eigen-decomposition).
pub fn hermitian_max_eigenvalue(a: &CMatrix) -> f64 {
    let m = nalgebra::DMatrix::from_fn(a.rows, a.cols, |r, c| a.at(r, c));
    let eig = nalgebra::SymmetricEigen::new(m);
    eig.eigenvalues
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> CMatrix {
        let h = CMatrix::from_rows(
            3,
            2,
            vec![
                C64::new(1.0, 0.5),
                C64::new(-0.3, 0.2),
                C64::new(0.1, -1.0),
                C64::new(0.7, 0.7),
                C64::new(0.0, 0.4),
                C64::new(1.5, -0.2),
            ],
        );
        let mut a = h.gram();
        for i in 0..2 {
            a.data[i * 2 + i] += 0.5;
        }
        a
    }

    #[test]
    fn ldl_inverse_is_an_inverse() {
        let a = sample();
        let ldl = Ldl::new(&a).unwrap();
        let inv = ldl.inverse();
        let id = a.matmul(&inv);
        for r in 0..2 {
            for c in 0..2 {
                let want = if r == c { 1.0 } else { 0.0 };
                assert!((id.at(r, c) - C64::new(want, 0.0)).norm() < 1e-12);
            }
        }
        let diag = ldl.inverse_diagonal();
        assert!((diag[0] - inv.at(0, 0).re).abs() < 1e-12);
        // 2×2 determinant by hand: a00·a11 − |a01|².
        let det = a.at(0, 0).re * a.at(1, 1).re - a.at(0, 1).norm_sqr();
        assert!((ldl.ln_det() - det.ln()).abs() < 1e-12);
    }

    #[test]
    fn indefinite_matrix_is_rejected() {
        let mut a = CMatrix::identity(2);
        a.set(1, 0, C64::new(2.0, 0.0));
        assert!(Ldl::new(&a).is_none());
    }

    #[test]
    fn max_eigenvalue_of_diagonal() {
        let mut a = CMatrix::identity(3);
        a.set(1, 1, C64::new(4.0, 0.0));
        assert!((hermitian_max_eigenvalue(&a) - 4.0).abs() < 1e-12);
    }
}
