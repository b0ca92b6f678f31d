//! White Gaussian noise with known per-sample sigma: one value for every sample (the spec's
//! `[noise] sigma = <rad>`) or the history's own sigma column (`sigma = "column"`).
//! `W = diag(1 / sigma_i)`.

use super::{NoiseModel, Whitening};

/// The report name of a known common sigma.
pub const KNOWN: &str = "known";
/// The report name of the history's sigma column.
pub const COLUMN: &str = "column";

#[derive(Clone, Debug)]
pub struct White {
    name: &'static str,
    w: Whitening,
    /// The per-sample sigmas (rad): a draw is `sigma_i z_i`.
    sigma: Vec<f64>,
    /// The report level: the common sigma, or the column's median.
    level: f64,
}

impl White {
    /// Known sigma `s` (rad) at every one of `n` samples.
    pub fn known(s: f64, n: usize) -> White {
        White {
            name: KNOWN,
            w: Whitening::diagonal(vec![1.0 / s; n]),
            sigma: vec![s; n],
            level: s,
        }
    }

    /// Known constant weight `w = 1 / sigma` at `n` samples (the forecast's Asimov data:
    /// the weight itself, so unit weight is exactly 1).
    pub fn weighted(w: f64, n: usize) -> White {
        White {
            name: KNOWN,
            w: Whitening::diagonal(vec![w; n]),
            sigma: vec![1.0 / w; n],
            level: 1.0 / w,
        }
    }

    /// The per-sample sigmas of a history's column (rad).
    pub fn column(sigma: &[f64]) -> White {
        let mut s = sigma.to_vec();
        s.sort_by(f64::total_cmp);
        White {
            name: COLUMN,
            w: Whitening::diagonal(sigma.iter().map(|v| 1.0 / v).collect()),
            sigma: sigma.to_vec(),
            level: s.get(s.len() / 2).copied().unwrap_or(f64::NAN),
        }
    }
}

impl NoiseModel for White {
    fn name(&self) -> &'static str {
        self.name
    }

    fn whitening(&self) -> &Whitening {
        &self.w
    }

    fn level(&self, _scale: Option<f64>) -> f64 {
        self.level
    }

    /// `sigma_i z_i` (the colouring `W^-1 z` written with the sigmas themselves, so a draw
    /// is the same bits as the known sigma times the normal draw).
    fn draw(&self, z: &[f64]) -> crate::error::Result<Vec<f64>> {
        Ok(z.iter().zip(&self.sigma).map(|(z, s)| s * z).collect())
    }

    fn marginal_sigma(&self) -> Option<Vec<f64>> {
        Some(self.sigma.clone())
    }
}
