//! Noise models: what the likelihood needs to know of the data's noise, behind one trait.
//!
//! A [`NoiseModel`] is a zero-mean Gaussian with covariance `C = s^2 C0` over a history's
//! samples, given by its **whitening** `W` (lower triangular, `W^T W = C0^-1`): the
//! likelihood applies `W` to the raw residuals `m_i - d_i` and, being linear, to every
//! Jacobian column through the same generic code (dual numbers carry the columns), so the
//! least-squares fits, the Fisher matrix `J^T W^T W J` (the forecast's Asimov weight) and the
//! samplers' `ln L` all see the noise through it. The rest follows from `W`:
//! - `ln det C0 = -2 sum ln W_ii`, the Gaussian's normalisation;
//! - a draw is `W^-1 z` for standard normal `z` (forward substitution), the synthesis of
//!   noisy data;
//! - the scale `s` is 1 when the noise is known, and the fit's `sqrt(chi^2 / dof)` when it
//!   is fitted ([`NoiseModel::fitted_scale`]).
//!
//! `W` is stored banded ([`Whitening`]): a diagonal (white noise, today's models) and
//! optional sub-diagonals (e.g. an AR(p) process's exact whitening). Lower triangular
//! keeps the prefix property the fits rely on: the first `n` whitened residuals depend on the
//! first `n` samples only. The white case costs what the old per-sample weight did: one
//! multiplication per residual (the same operation, the same bits).
//!
//! The models, one per file, and their registry ([`NoiseChoice`], the spec's `[noise] sigma`
//! resolved): [`white`] (a known sigma, per sample or the history's column), [`fitted`]
//! (white with an unknown common sigma). A new model is its own file, one variant and one
//! arm of [`NoiseChoice::model`] below, and its line in the spec's parser
//! (`config::schema::SigmaSpec`).

pub mod fitted;
pub mod white;

use crate::error::{Error, Result};
use crate::physics::real::Real;
use std::fmt::Debug;
use std::sync::Arc;

/// A banded lower-triangular whitening `W`: row `i` is `diag[i] r_i + sum_k sub[k][i]
/// r_{i-k-1}`.
#[derive(Clone, Debug, PartialEq)]
pub struct Whitening {
    /// `W_ii > 0`.
    pub diag: Vec<f64>,
    /// `sub[k][i] = W_{i, i-k-1}` (`sub[k][i]` for `i <= k` is unused).
    pub sub: Vec<Vec<f64>>,
}

impl Whitening {
    /// The diagonal whitening `W = diag(w)` (white noise of sigma `1 / w_i`).
    pub fn diagonal(w: Vec<f64>) -> Whitening {
        Whitening {
            diag: w,
            sub: Vec::new(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    pub fn is_empty(&self) -> bool {
        self.diag.is_empty()
    }

    /// `W r` for the raw residuals `r` of the first `r.len()` samples (in place).
    pub fn whiten<T: Real>(&self, r: &mut [T]) {
        // from the last row up: row i reads raw r_{i-k-1}, not yet overwritten
        for i in (0..r.len()).rev() {
            let mut e = r[i] * self.diag[i];
            for (k, s) in self.sub.iter().enumerate() {
                if i > k {
                    e += r[i - k - 1] * s[i];
                }
            }
            r[i] = e;
        }
    }

    /// `W^-1 z` (forward substitution): correlated noise from standard normal draws.
    pub fn colour(&self, z: &[f64]) -> Vec<f64> {
        let mut x = Vec::with_capacity(z.len());
        for (i, zi) in z.iter().enumerate() {
            let mut rhs = *zi;
            for (k, s) in self.sub.iter().enumerate() {
                if i > k {
                    rhs -= s[i] * x[i - k - 1];
                }
            }
            x.push(rhs / self.diag[i]);
        }
        x
    }

    /// `ln det C0 = -2 sum ln W_ii` over the first `n` samples.
    pub fn ln_det_cov(&self, n: usize) -> f64 {
        -2.0 * self.diag[..n].iter().map(|w| w.ln()).sum::<f64>()
    }
}

/// What the likelihood needs of the noise. Object safe: the samples hold an
/// `Arc<dyn NoiseModel>`.
pub trait NoiseModel: Debug + Send + Sync {
    /// The model's name in reports (`"known"`, `"column"`, `"fitted"`).
    fn name(&self) -> &'static str;

    /// The whitening `W` of the unit-scale covariance `C0`.
    fn whitening(&self) -> &Whitening;

    /// Whether the common scale `s` is fitted (the errors then scale with the whitened
    /// residuals' `sqrt(chi^2 / dof)`); otherwise `s = 1`.
    fn fitted_scale(&self) -> bool {
        false
    }

    /// The noise's 1-sigma level in rad for reports: `s` times the samples' typical
    /// marginal sigma (`None` where the scale is fitted and no fit is given).
    fn level(&self, scale: Option<f64>) -> f64;

    /// The Gaussian's log-normalisation over the first `n` samples at scale `s` (`scale`:
    /// the fitted one; ignored when the scale is known):
    /// `-n/2 ln(2 pi) - 1/2 ln det C`, `ln det C = 2 n ln s + ln det C0`.
    fn ln_norm(&self, n: usize, scale: Option<f64>) -> f64 {
        let s = if self.fitted_scale() {
            scale.unwrap_or(f64::NAN)
        } else {
            1.0
        };
        -0.5 * n as f64 * std::f64::consts::TAU.ln()
            - n as f64 * s.ln()
            - 0.5 * self.whitening().ln_det_cov(n)
    }

    /// A draw of the noise at every sample from standard normals `z` (synthesis), or an
    /// error where the model has no known level (a fitted scale).
    fn draw(&self, z: &[f64]) -> Result<Vec<f64>> {
        if self.fitted_scale() {
            return Err(Error::msg(format!(
                "the {} noise model has no known level to draw synthesised noise with",
                self.name()
            )));
        }
        Ok(self.whitening().colour(z))
    }

    /// The marginal per-sample sigma (rad) where it is known (the history's sigma column
    /// of synthesised data), `None` for a fitted scale.
    fn marginal_sigma(&self) -> Option<Vec<f64>>;
}

/// The spec's noise, resolved (`[noise] sigma`): the registry of noise models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NoiseChoice {
    /// White, known per-sample sigma (rad of orbital phase).
    Known(f64),
    /// White, per-sample sigma from the history's sigma column.
    Column,
    /// White, common sigma fitted.
    Fitted,
}

impl NoiseChoice {
    /// The report's name of the choice's model.
    pub fn name(self) -> &'static str {
        match self {
            NoiseChoice::Known(_) => white::KNOWN,
            NoiseChoice::Column => white::COLUMN,
            NoiseChoice::Fitted => fitted::NAME,
        }
    }

    /// The noise model over `n` samples; `column` is the history's sigma column (rad), and
    /// `source` names the history in errors.
    pub fn model(
        self,
        n: usize,
        column: Option<&[f64]>,
        source: &str,
    ) -> Result<Arc<dyn NoiseModel>> {
        Ok(match self {
            NoiseChoice::Known(s) => Arc::new(white::White::known(s, n)),
            NoiseChoice::Column => match column {
                Some(c) => Arc::new(white::White::column(&c[..n])),
                None => {
                    return Err(Error::msg(format!(
                        "{source}: noise.sigma = \"column\" but the history has no sigma column (header t,phase,sigma)"
                    )))
                }
            },
            NoiseChoice::Fitted => Arc::new(fitted::Fitted::new(n)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::stats::rng::standard_normals;

    /// An AR(1) whitening (`e_i = (r_i - rho r_{i-1}) / a`): colouring inverts whitening to
    /// rounding, and the draws have the process's lag-1 correlation rho and marginal
    /// variance `a^2 / (1 - rho^2)` (once stationary) within 5 standard errors.
    #[test]
    fn colouring_inverts_whitening_and_has_the_processes_covariance() {
        let n = 100_000;
        let (a, rho) = (0.5, 0.6);
        let w = Whitening {
            diag: vec![1.0 / a; n],
            sub: vec![vec![-rho / a; n]],
        };
        let z = standard_normals(3, n);
        let x = w.colour(&z);
        let mut back = x.clone();
        w.whiten(&mut back);
        let err = back
            .iter()
            .zip(&z)
            .map(|(b, z)| (b - z).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "whiten(colour(z)) - z = {err:e}");
        let tail = &x[1000..];
        let m = tail.len() as f64;
        let var = tail.iter().map(|v| v * v).sum::<f64>() / m;
        let want = a * a / (1.0 - rho * rho);
        // var of a sample variance of a correlated series ~ 2 var^2 (1 + rho^2)/(1 - rho^2) / m
        let se = want * (2.0 * (1.0 + rho * rho) / (1.0 - rho * rho) / m).sqrt();
        assert!(
            (var - want).abs() < 5.0 * se,
            "var {var} vs {want} (se {se})"
        );
        let lag1 = tail.windows(2).map(|p| p[0] * p[1]).sum::<f64>() / (m - 1.0) / var;
        assert!(
            (lag1 - rho).abs() < 5.0 / m.sqrt() * 2.0,
            "lag-1 {lag1} vs {rho}"
        );
        // ln det C0 = -2 n ln(1/a) = 2 n ln a: the AR(1)'s conditional variances a^2 (the
        // first row's too, since W_00 = 1/a)
        let want_ld = 2.0 * n as f64 * a.ln();
        assert!((w.ln_det_cov(n) - want_ld).abs() < 1e-9 * want_ld.abs());
    }

    /// The normalisation of known white noise equals the sum of the per-sample Gaussians'
    /// `-ln(sqrt(2 pi) sigma_i)`; a fitted scale uses `s` for every sample.
    #[test]
    fn ln_norm_is_the_sum_of_the_samples_gaussians() {
        let sig = [0.01, 0.02, 0.5, 3.0];
        let known = white::White::column(&sig);
        let want: f64 = sig
            .iter()
            .map(|s| -((2.0 * std::f64::consts::PI).sqrt() * s).ln())
            .sum();
        assert!((known.ln_norm(4, None) - want).abs() < 1e-13);
        let want2: f64 = sig[..2]
            .iter()
            .map(|s| -((2.0 * std::f64::consts::PI).sqrt() * s).ln())
            .sum();
        assert!((known.ln_norm(2, None) - want2).abs() < 1e-13);
        let f = fitted::Fitted::new(4);
        let want_f = -4.0 * ((2.0 * std::f64::consts::PI).sqrt() * 0.07).ln();
        assert!((f.ln_norm(4, Some(0.07)) - want_f).abs() < 1e-13);
        assert!(f.ln_norm(4, None).is_nan());
        assert!(f.draw(&[0.0; 4]).is_err());
    }

    /// The column model's draw is sigma_i z_i; a missing column is an error naming the file.
    #[test]
    fn the_column_draws_with_its_sigmas_and_needs_a_column() {
        let m = NoiseChoice::Column
            .model(3, Some(&[0.1, 0.2, 0.3, 9.0]), "h.csv")
            .unwrap();
        assert_eq!(m.draw(&[1.0, -2.0, 0.5]).unwrap(), vec![0.1, -0.4, 0.15]);
        assert_eq!(m.name(), "column");
        let e = NoiseChoice::Column.model(3, None, "h.csv").unwrap_err();
        assert!(e.to_string().contains("h.csv"), "{e}");
    }
}
