//! White Gaussian noise of one unknown sigma common to every sample (the spec's
//! `[noise] sigma = "fit"`, and the default without a `[noise]` table): unit weights, the
//! scale fitted as `sqrt(chi^2 / dof)` of the residuals.

use super::{NoiseModel, Whitening};

/// The report name.
pub const NAME: &str = "fitted";

#[derive(Clone, Debug)]
pub struct Fitted {
    w: Whitening,
}

impl Fitted {
    /// Unit weights at `n` samples.
    pub fn new(n: usize) -> Fitted {
        Fitted {
            w: Whitening::diagonal(vec![1.0; n]),
        }
    }
}

impl NoiseModel for Fitted {
    fn name(&self) -> &'static str {
        NAME
    }

    fn whitening(&self) -> &Whitening {
        &self.w
    }

    fn fitted_scale(&self) -> bool {
        true
    }

    fn level(&self, scale: Option<f64>) -> f64 {
        scale.unwrap_or(f64::NAN)
    }

    fn marginal_sigma(&self) -> Option<Vec<f64>> {
        None
    }
}
