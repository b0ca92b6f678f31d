//! Posterior sampling and evidence (SPEC 6): the target trait the samplers run on, and the
//! posterior they return. The samplers know nothing of orbits: a [`Target`] is a
//! log-likelihood, a normalised log-prior and the prior's transform from the unit cube.

pub mod autocorr;
pub mod ensemble;
pub mod nested;
pub mod posterior;

/// A posterior target over `R^d`.
pub trait Target: Sync {
    /// Number of parameters.
    fn dim(&self) -> usize;
    /// `ln L(x)`; `f64::NEG_INFINITY` where the model fails or `x` leaves the support.
    fn ln_likelihood(&self, x: &[f64]) -> f64;
    /// The normalised log prior density at `x`; `f64::NEG_INFINITY` outside its support.
    fn ln_prior(&self, x: &[f64]) -> f64;
    /// The prior's transform of a point `u` of the unit cube `[0, 1]^d` (independent
    /// priors: each coordinate's inverse CDF), for nested sampling.
    fn from_unit(&self, u: &[f64]) -> Vec<f64>;
}

/// Equal-weight posterior samples with their log-likelihoods and log-priors.
#[derive(Clone, Debug, Default)]
pub struct Posterior {
    /// Parameter names, in column order.
    pub names: Vec<String>,
    /// One row per sample.
    pub samples: Vec<Vec<f64>>,
    pub ln_likelihood: Vec<f64>,
    pub ln_prior: Vec<f64>,
}
