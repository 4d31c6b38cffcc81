//! In-place Cholesky factorisation of the joint-space inertia and solves with it.

use nalgebra::{DMatrix, Dim, Matrix, RawStorageMut};

use crate::model::{Data, Model};

/// Why a matrix could not be factorised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("matrix is not positive definite (pivot {pivot} = {value:e})")]
pub struct NotPositiveDefinite {
    pub pivot: usize,
    pub value: f64,
}

/// Lower Cholesky factor of `data.mass_matrix` (run `crba` first) into `data.mass_matrix_cholesky`.
pub fn decompose<'d>(
    model: &Model,
    data: &'d mut Data,
) -> Result<&'d DMatrix<f64>, NotPositiveDefinite> {
    let n = model.nv;
    factor_lower_into(&data.mass_matrix, &mut data.mass_matrix_cholesky, n)?;
    Ok(&data.mass_matrix_cholesky)
}

/// L with L L^T = `a` (n x n, symmetric; its lower triangle is read) written into `l`.
pub fn factor_lower_into(
    a: &DMatrix<f64>,
    l: &mut DMatrix<f64>,
    n: usize,
) -> Result<(), NotPositiveDefinite> {
    for j in 0..n {
        let mut diag = a[(j, j)];
        for k in 0..j {
            diag -= l[(j, k)] * l[(j, k)];
        }
        if diag.is_nan() || diag <= 0.0 {
            return Err(NotPositiveDefinite {
                pivot: j,
                value: diag,
            });
        }
        let ljj = diag.sqrt();
        l[(j, j)] = ljj;
        let inv = 1.0 / ljj;
        for i in (j + 1)..n {
            let mut sum = a[(i, j)];
            for k in 0..j {
                sum -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = sum * inv;
        }
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
    }
    Ok(())
}

/// Solves (L L^T) X = B in place for every column of `b` (n rows), with `l` from `decompose`.
pub fn solve_in_place<C: Dim, S: RawStorageMut<f64, nalgebra::Dyn, C>>(
    l: &DMatrix<f64>,
    b: &mut Matrix<f64, nalgebra::Dyn, C, S>,
) {
    let n = l.nrows();
    for c in 0..b.ncols() {
        // forward: L y = b
        for i in 0..n {
            let mut sum = b[(i, c)];
            for k in 0..i {
                sum -= l[(i, k)] * b[(k, c)];
            }
            b[(i, c)] = sum / l[(i, i)];
        }
        // backward: L^T x = y
        for i in (0..n).rev() {
            let mut sum = b[(i, c)];
            for k in (i + 1)..n {
                sum -= l[(k, i)] * b[(k, c)];
            }
            b[(i, c)] = sum / l[(i, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factors_and_solves() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0]);
        let mut l = DMatrix::zeros(3, 3);
        factor_lower_into(&a, &mut l, 3).unwrap();
        assert!((&l * l.transpose() - &a).norm() < 1e-14);
        let mut b = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 2.0, 1.0, 3.0, -1.0]);
        let b0 = b.clone();
        solve_in_place(&l, &mut b);
        assert!((&a * b - b0).norm() < 1e-13);
        let not_pd = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert_eq!(factor_lower_into(&not_pd, &mut l, 2).unwrap_err().pivot, 1);
    }
}
