//! Problems with known evidences, for checking every sampler (issue 32's "known evidences";
//! `examples/known_evidences.rs` runs them over seeds, the samplers' tests run them once).
//!
//! Each is a [`Target`] with its exact `ln Z` and a Laplace approximation (the optimum and the
//! inverse Hessian of `-ln L pi` there, as the joint fit hands the samplers), so that a
//! [`Problem`](super::Problem) can be built as the real one is:
//!
//! - [`Gaussian`]: a normalised multivariate Gaussian likelihood under a uniform box prior, far
//!   inside the box (`Z = 1 / V`); [`Gaussian::narrow`] is the paper's posterior's shape, 5-D,
//!   correlations 0.999, widths 1e-4 of the box; [`Gaussian::wide`] the samplers' older
//!   textbook case (correlations 0.99, box +-30).
//! - [`Edge`]: a Gaussian likelihood whose peak sits on the prior's lower edge, so that the
//!   posterior is a half-Gaussian piled against it (the drag's posterior on vacuum data).
//! - [`Mixture`]: two well-separated Gaussian modes of weights 0.7 and 0.3 (the Laplace
//!   approximation sees the larger only).
//! - [`TwoShells`]: Feroz & Hobson's (2008) two Gaussian shells.

use super::Target;
use crate::inference::stats::special::log_sum_exp;
use nalgebra::{DMatrix, DVector};
use std::f64::consts::PI;

/// A problem with a known evidence.
pub trait Known: Target {
    /// Its name in tables.
    fn name(&self) -> String;
    /// The exact `ln Z`.
    fn ln_z(&self) -> f64;
    /// The Laplace approximation: optimum and covariance.
    fn laplace(&self) -> (Vec<f64>, Vec<Vec<f64>>);
}

fn uniform_box(x: &[f64], lo: &[f64], hi: &[f64]) -> f64 {
    if x.iter()
        .zip(lo.iter().zip(hi))
        .all(|(v, (a, b))| (*a..=*b).contains(v))
    {
        -lo.iter().zip(hi).map(|(a, b)| (b - a).ln()).sum::<f64>()
    } else {
        f64::NEG_INFINITY
    }
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// A normalised Gaussian likelihood `N(x; mean, cov)` under the uniform prior `[lo, hi]^d`.
pub struct Gaussian {
    pub mean: DVector<f64>,
    pub cov: DMatrix<f64>,
    prec: DMatrix<f64>,
    ln_norm: f64,
    pub lo: f64,
    pub hi: f64,
    label: String,
}

impl Gaussian {
    /// `cov_ij = s_i s_j (rho + (1 - rho) delta_ij)`.
    pub fn equicorrelated(mean: Vec<f64>, scales: &[f64], rho: f64, lo: f64, hi: f64) -> Self {
        let d = scales.len();
        let cov = DMatrix::from_fn(d, d, |i, j| {
            scales[i] * scales[j] * if i == j { 1.0 } else { rho }
        });
        let ln_det = cov.clone().cholesky().unwrap().determinant().ln();
        let prec = cov.clone().try_inverse().unwrap();
        let ln_norm = -0.5 * (d as f64 * (2.0 * PI).ln() + ln_det);
        Gaussian {
            mean: DVector::from_vec(mean),
            cov,
            prec,
            ln_norm,
            lo,
            hi,
            label: format!("gaussian {d}-D rho {rho}"),
        }
    }

    /// 5-D, correlations 0.999, every width 1e-4 of the box [0, 1] (the peak 0.3..0.7).
    pub fn narrow() -> Self {
        let mut g =
            Self::equicorrelated(vec![0.3, 0.4, 0.5, 0.6, 0.7], &[1e-4; 5], 0.999, 0.0, 1.0);
        g.label = "gaussian 5-D, rho 0.999, widths 1e-4".into();
        g
    }

    /// tests/samplers.rs's 5-D case: correlations 0.99, widths 0.5..3, box +-30.
    pub fn wide() -> Self {
        let mut g = Self::equicorrelated(
            vec![1.0, -2.0, 0.5, 3.0, 0.0],
            &[1.0, 2.0, 0.5, 3.0, 1.0],
            0.99,
            -30.0,
            30.0,
        );
        g.label = "gaussian 5-D, rho 0.99, box +-30".into();
        g
    }
}

impl Target for Gaussian {
    fn dim(&self) -> usize {
        self.mean.len()
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        let r = DVector::from_column_slice(x) - &self.mean;
        self.ln_norm - 0.5 * r.dot(&(&self.prec * &r))
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        let d = x.len();
        uniform_box(x, &vec![self.lo; d], &vec![self.hi; d])
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .map(|u| self.lo + (self.hi - self.lo) * u)
            .collect()
    }
}

impl super::Gradient for Gaussian {
    fn ln_density_grad(&self, z: &[f64]) -> Option<(f64, f64, Vec<f64>)> {
        let lp = self.ln_prior(z);
        if !lp.is_finite() {
            return None;
        }
        let r = DVector::from_column_slice(z) - &self.mean;
        let g = -(&self.prec * &r);
        let l = self.ln_norm + 0.5 * r.dot(&g);
        Some((l, l + lp, g.iter().copied().collect()))
    }
}

impl Known for Gaussian {
    fn name(&self) -> String {
        self.label.clone()
    }
    /// `-d ln(hi - lo)`: the box is >= 9 sds from the mean on every side.
    fn ln_z(&self) -> f64 {
        -(self.mean.len() as f64) * (self.hi - self.lo).ln()
    }
    fn laplace(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        (self.mean.iter().copied().collect(), rows(&self.cov))
    }
}

/// A Gaussian likelihood `exp(-x0^2 / 2 s0^2 - (x1 - m1)^2 / 2 s1^2)` (unnormalised) under the
/// prior `x0 ~ U[0, 1]`, `x1 ~ U[-1, 1]`: the posterior of `x0` is a half-Gaussian on the prior's
/// lower edge. `Z = (s0 sqrt(2 pi) / 2) (s1 sqrt(2 pi)) / 2`, to `Phi(-1 / s0)` and
/// `Phi(-(1 - |m1|) / s1)`, both below 1e-30 here.
pub struct Edge {
    pub s0: f64,
    pub m1: f64,
    pub s1: f64,
}

impl Default for Edge {
    fn default() -> Self {
        Edge {
            s0: 0.01,
            m1: 0.2,
            s1: 0.05,
        }
    }
}

impl Target for Edge {
    fn dim(&self) -> usize {
        2
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        let (a, b) = (x[0] / self.s0, (x[1] - self.m1) / self.s1);
        -0.5 * (a * a + b * b)
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        uniform_box(x, &[0.0, -1.0], &[1.0, 1.0])
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        vec![u[0], -1.0 + 2.0 * u[1]]
    }
}

impl super::Gradient for Edge {
    fn ln_density_grad(&self, z: &[f64]) -> Option<(f64, f64, Vec<f64>)> {
        let lp = self.ln_prior(z);
        if !lp.is_finite() {
            return None;
        }
        let l = self.ln_likelihood(z);
        let g = vec![
            -z[0] / (self.s0 * self.s0),
            -(z[1] - self.m1) / (self.s1 * self.s1),
        ];
        Some((l, l + lp, g))
    }
}

impl Known for Edge {
    fn name(&self) -> String {
        "half-gaussian on the prior's edge".into()
    }
    fn ln_z(&self) -> f64 {
        let r = (2.0 * PI).sqrt();
        (self.s0 * r / 2.0).ln() + (self.s1 * r / 2.0).ln()
    }
    /// The constrained optimum (on the edge) and the curvature there.
    fn laplace(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        (
            vec![0.0, self.m1],
            vec![vec![self.s0 * self.s0, 0.0], vec![0.0, self.s1 * self.s1]],
        )
    }
}

/// Two Gaussian modes, `0.7 N(x; -c, s^2 I) + 0.3 N(x; +c, s^2 I)` (normalised), under the
/// uniform prior `[-1, 1]^2`: `Z = 1 / 4` (each mode >= 25 sds inside the box).
pub struct Mixture {
    pub c: f64,
    pub s: f64,
}

impl Default for Mixture {
    fn default() -> Self {
        Mixture { c: 0.5, s: 0.02 }
    }
}

impl Target for Mixture {
    fn dim(&self) -> usize {
        2
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        let ln_n = |m: f64| {
            let (a, b) = ((x[0] - m) / self.s, (x[1] - m) / self.s);
            -0.5 * (a * a + b * b) - (2.0 * PI * self.s * self.s).ln()
        };
        log_sum_exp(&[(0.7f64).ln() + ln_n(-self.c), (0.3f64).ln() + ln_n(self.c)])
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        uniform_box(x, &[-1.0, -1.0], &[1.0, 1.0])
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        u.iter().map(|u| -1.0 + 2.0 * u).collect()
    }
}

impl Known for Mixture {
    fn name(&self) -> String {
        "bimodal mixture 0.7 / 0.3".into()
    }
    fn ln_z(&self) -> f64 {
        -(4.0f64).ln()
    }
    /// The larger mode's.
    fn laplace(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        let v = self.s * self.s;
        (vec![-self.c, -self.c], vec![vec![v, 0.0], vec![0.0, v]])
    }
}

/// Feroz & Hobson (2008)'s two Gaussian shells in 2-D: radius r = 2, width w = 0.1, centres
/// (+-3.5, 0), uniform prior [-6, 6]^2 (V = 144), `L(x) = sum_c N(|x - c|; r, w)` with
/// `N(rho; r, w) = exp(-(rho - r)^2 / (2 w^2)) / sqrt(2 pi w^2)`.
///
/// Evidence. Per shell, in polar coordinates about its centre (ignoring the box for now),
/// `V Z_c = 2 pi int_0^inf rho N(rho; r, w) d rho = 2 pi [r Phi(r/w) + w phi(r/w)]` (`Phi`,
/// `phi` the standard normal CDF and density). With r/w = 20, `1 - Phi(20) ~ 3e-89` and
/// `w phi(20) ~ 1e-88`: `Z_c = 2 pi r / V` to f64 precision. The box cuts each shell only near
/// its outermost point (3.5 + 2 = 5.5, i.e. 5 w inside the edge x = +-6): the lost mass is below
/// `Phi(-5) ~ 3e-7` of the shell, below 1e-7 in ln Z. The shells' mutual overlap (at |x| ~ 0
/// they are 1.5 = 15 w apart) is likewise negligible. Hence `Z = 2 x 2 pi r / V = 8 pi / 144`
/// and `ln Z = ln(pi / 18) = -1.7456`.
pub struct TwoShells;

impl Target for TwoShells {
    fn dim(&self) -> usize {
        2
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        let (r, w) = (2.0, 0.1);
        let ln_n = |c: f64| {
            let rho = ((x[0] - c).powi(2) + x[1] * x[1]).sqrt();
            -0.5 * ((rho - r) / w).powi(2) - 0.5 * (2.0 * PI * w * w).ln()
        };
        log_sum_exp(&[ln_n(-3.5), ln_n(3.5)])
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        uniform_box(x, &[-6.0, -6.0], &[6.0, 6.0])
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        u.iter().map(|u| -6.0 + 12.0 * u).collect()
    }
}

impl Known for TwoShells {
    fn name(&self) -> String {
        "two gaussian shells".into()
    }
    fn ln_z(&self) -> f64 {
        (PI / 18.0).ln()
    }
    /// A shell has no peak: the Laplace approximation of one shell's point at (-1.5, 0),
    /// with the shell's radial width and its radius across.
    fn laplace(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        (vec![-1.5, 0.0], vec![vec![0.01, 0.0], vec![0.0, 4.0]])
    }
}
