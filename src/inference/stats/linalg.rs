//! Least-squares linear algebra: the normal matrix `J^T J`, the (pseudo-)inverse
//! covariance of a Laplace approximation, and the lower Cholesky factor of a small dense
//! covariance (the samplers' proposals).

use nalgebra::{DMatrix, DVector};

/// `s^2 (J^T J + W)^+` (W diagonal, absent: zero): the pseudo-inverse by the symmetric
/// eigendecomposition, directions whose curvature is below `1e-12` of the largest dropped
/// (combinations of parameters that neither the data nor a prior constrain, such as a
/// hidden unit's input weights while its output weight is zero: the rate does not move
/// along them, so they add nothing to its band). Also returns how many were dropped.
pub fn laplace_covariance(
    jac: &[Vec<f64>],
    w: Option<&[f64]>,
    np: usize,
    scale: f64,
) -> (nalgebra::DMatrix<f64>, usize) {
    covariance_of_normal(&normal_matrix(jac, np), w, scale)
}

/// `J^T J` of a Jacobian with `np` columns ([`normal_equations`] without residuals).
pub fn normal_matrix(jac: &[Vec<f64>], np: usize) -> nalgebra::DMatrix<f64> {
    normal_equations(jac, None, np).0
}

/// [`laplace_covariance`] from the normal matrix `J^T J`.
pub fn covariance_of_normal(
    jtj: &nalgebra::DMatrix<f64>,
    w: Option<&[f64]>,
    scale: f64,
) -> (nalgebra::DMatrix<f64>, usize) {
    let np = jtj.nrows();
    let mut a = jtj.clone();
    if let Some(w) = w {
        for p in 0..np {
            a[(p, p)] += w[p];
        }
    }
    let eig = a.symmetric_eigen();
    let lmax = eig.eigenvalues.iter().fold(0.0f64, |m, &x| m.max(x));
    let mut cov = nalgebra::DMatrix::<f64>::zeros(np, np);
    let mut dropped = 0;
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        if !(l > 1e-12 * lmax) {
            dropped += 1;
            continue;
        }
        let v = eig.eigenvectors.column(i);
        cov += (v * v.transpose()) * (scale * scale / l);
    }
    (cov, dropped)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Laplace covariance of a linear model is its exact least-squares covariance
    /// `s^2 (X^T X)^-1` (closed form for a line on known abscissae), and a direction the data
    /// leave unconstrained is dropped, not inverted.
    #[test]
    fn laplace_covariance_of_a_line_is_exact() {
        let xs = [-1.0, -0.3, 0.2, 0.5, 1.0];
        let jac: Vec<Vec<f64>> = xs.iter().map(|&x| vec![1.0, x, 0.0]).collect();
        let (cov, dropped) = laplace_covariance(&jac, None, 3, 0.5);
        let n = xs.len() as f64;
        let (sx, sxx) = (
            xs.iter().sum::<f64>(),
            xs.iter().map(|x| x * x).sum::<f64>(),
        );
        let det = n * sxx - sx * sx;
        let want = [[sxx / det, -sx / det], [-sx / det, n / det]];
        for p in 0..2 {
            for q in 0..2 {
                assert!((cov[(p, q)] - 0.25 * want[p][q]).abs() < 1e-13, "{p}{q}");
            }
        }
        assert_eq!(dropped, 1);
        assert_eq!(cov[(2, 2)], 0.0);
        // a prior holds the third direction at variance s^2 / w
        let (cov, dropped) = laplace_covariance(&jac, Some(&[0.0, 0.0, 0.25]), 3, 0.5);
        assert_eq!(dropped, 0);
        assert!((cov[(2, 2)] - 1.0).abs() < 1e-12);
    }
}

/// `(J^T J, J^T r)` of Jacobian rows `jac` with `k` columns and residuals `r` (`None`:
/// `J^T J` alone, the second part zero). Each entry sums over the rows in order, so the
/// bits do not depend on who asks.
pub fn normal_equations(
    jac: &[Vec<f64>],
    r: Option<&[f64]>,
    k: usize,
) -> (DMatrix<f64>, DVector<f64>) {
    let mut a = DMatrix::<f64>::zeros(k, k);
    let mut g = DVector::<f64>::zeros(k);
    for (i, row) in jac.iter().enumerate() {
        if let Some(r) = r {
            let ri = r[i];
            for p in 0..k {
                g[p] += row[p] * ri;
            }
        }
        for p in 0..k {
            let rp = row[p];
            for q in 0..=p {
                a[(p, q)] += rp * row[q];
            }
        }
    }
    for p in 0..k {
        for q in 0..p {
            a[(q, p)] = a[(p, q)];
        }
    }
    (a, g)
}

/// The lower Cholesky factor of `scale^2 cov` (rows of a small dense symmetric matrix);
/// `None` where it is not positive definite.
pub fn cholesky_lower(cov: &[Vec<f64>], scale: f64) -> Option<Vec<Vec<f64>>> {
    let d = cov.len();
    let mut l = vec![vec![0.0; d]; d];
    for i in 0..d {
        for j in 0..=i {
            let mut s = cov[i][j] * scale * scale;
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}
