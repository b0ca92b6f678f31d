//! Posterior sampling and evidence (SPEC 6): the target trait the samplers run on, the
//! posterior they return, and the [`Sampler`] trait with its registry. The samplers know
//! nothing of orbits: a [`Target`] is a log-likelihood, a normalised log-prior and the
//! prior's transform from the unit cube.
//!
//! **To add a sampler**: its file here (the algorithm, its typed options, its diagnostics
//! type with `Display` and `Serialize`, and `impl Sampler`), its `pub mod` line and one line
//! in the `sampler_registry!` table below. `sinfonia sample --sampler`, the spec's
//! `[campaign] sampler`, the report's diagnostics and bilby's `sampler` field all read the
//! table.

pub mod auto;
pub mod autocorr;
pub mod ensemble;
pub mod importance;
pub mod nested;
pub mod nuts;
pub mod posterior;
pub mod smc;
pub mod testbed;

use serde::Serialize;

/// A posterior target over `R^d`.
///
/// Any posterior can be sampled by the toolkit's samplers once it is a `Target`. Here a
/// two-parameter Gaussian likelihood (widths 0.1 and 0.2, normalised) under a uniform prior on
/// the box `[-5, 5]^2`: its evidence is exactly `1 / 100`, and nested sampling finds it within
/// its own error bar (4 sigma here, with `sqrt(H / n)` for sigma):
///
/// ```
/// use sinfonia::inference::sampling::nested::{run_nested, NestedOptions};
/// use sinfonia::inference::sampling::Target;
///
/// struct Blob;
/// impl Target for Blob {
///     fn dim(&self) -> usize {
///         2
///     }
///     fn ln_likelihood(&self, x: &[f64]) -> f64 {
///         let (a, b) = (x[0] / 0.1, (x[1] - 1.0) / 0.2);
///         -0.5 * (a * a + b * b) - (2.0 * std::f64::consts::PI * 0.1 * 0.2).ln()
///     }
///     fn ln_prior(&self, x: &[f64]) -> f64 {
///         if x.iter().all(|v| v.abs() <= 5.0) { -(100.0f64).ln() } else { f64::NEG_INFINITY }
///     }
///     fn from_unit(&self, u: &[f64]) -> Vec<f64> {
///         u.iter().map(|v| -5.0 + 10.0 * v).collect()
///     }
/// }
///
/// let opts = NestedOptions { live_points: 200, seed: 7, ..NestedOptions::default() };
/// let r = run_nested(&Blob, &opts, None).expect("a valid run");
/// assert!(r.converged);
/// let exact = -(100.0f64).ln();
/// assert!((r.ln_z - exact).abs() < 4.0 * r.ln_z_err, "{} +- {} vs {exact}", r.ln_z, r.ln_z_err);
/// ```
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

/// A target's gradient, for gradient-based samplers ([`nuts`]): its density in the sampler's
/// coordinates `z` (the identity by default; the joint model's internal ones, logs of the
/// log-scaled parameters, for [`posterior::JointTarget`]), the Jacobian included.
pub trait Gradient: Target {
    /// Natural values to `z`.
    fn to_z(&self, x: &[f64]) -> Vec<f64> {
        x.to_vec()
    }
    /// `z` to natural values.
    fn from_z(&self, z: &[f64]) -> Vec<f64> {
        z.to_vec()
    }
    /// `dz_i / dx_i` at `x` (the map is per coordinate).
    fn dz_dx(&self, x: &[f64]) -> Vec<f64> {
        vec![1.0; x.len()]
    }
    /// `(ln L, ln(L pi |dx/dz|), its gradient in z)` at `z`; `None` where the model fails or
    /// `z` leaves the prior's support.
    fn ln_density_grad(&self, z: &[f64]) -> Option<(f64, f64, Vec<f64>)>;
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

impl<T: Target + ?Sized> Target for &T {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        (**self).ln_likelihood(x)
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        (**self).ln_prior(x)
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        (**self).from_unit(u)
    }
}

/// The `[sampler]` settings (the spec's table, checked there) each sampler reads its own
/// from, and the run's seed.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Ensemble walkers (0: `max(4 d, 8)`; made even).
    pub walkers: usize,
    /// The most ensemble steps.
    pub max_steps: usize,
    /// The chain length asked, in autocorrelation times.
    pub tau_multiple: f64,
    /// The start ball's radius in Fisher errors.
    pub ball: f64,
    /// Nested sampling's live points.
    pub live: usize,
    /// How nested sampling finds a new live point.
    pub nested_moves: nested::Moves,
    /// Importance sampling's draws per model.
    pub draws: usize,
    /// Sequential Monte Carlo's particles per model.
    pub particles: usize,
    /// Temper from the prior even where the fit gave a covariance (a posterior with several
    /// modes, which the Laplace approximation sees one of).
    pub prior_reference: bool,
    pub seed: u64,
}

/// A sampling problem: the posterior of the model with the drag, that of the vacuum-only
/// model (with the same vacuum priors; for samplers that compute evidences), and where the
/// joint fit put the peak.
pub struct Problem<'a> {
    pub drag: &'a dyn Target,
    pub vacuum: &'a dyn Target,
    /// The drag model's gradient (for NUTS), where its target gives one.
    pub gradient: Option<&'a dyn Gradient>,
    /// The drag model's parameter names, in column order.
    pub names: &'a [String],
    /// The joint fit's optimum (natural units) and its Fisher errors (`None`: singular).
    pub center: &'a [f64],
    pub errors: &'a [Option<f64>],
    /// Each drag-model parameter's prior support `[lo, hi]` (natural units): samplers start
    /// inside it.
    pub supports: &'a [[f64; 2]],
    /// The joint fit's covariance (natural units, the drag model's columns; `None`:
    /// singular): the importance sampler's proposal.
    pub covariance: Option<&'a [Vec<f64>]>,
    /// The vacuum-only fit's optimum and covariance over the vacuum model's columns.
    pub vacuum_center: Option<&'a [f64]>,
    pub vacuum_covariance: Option<&'a [Vec<f64>]>,
}

/// Progress of a run: `(step, of, figure)` (an MCMC's step of its most, its running tau; a
/// nested run's iteration with `of = 0`, its remaining `ln Z`).
pub type Tick<'a> = Option<&'a dyn Fn(usize, usize, f64)>;

/// The evidences a sampler computed, with their errors.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Evidence {
    pub ln_z: f64,
    pub ln_z_err: f64,
    pub vacuum_ln_z: f64,
    pub vacuum_ln_z_err: f64,
}

impl Evidence {
    /// `ln Z(drag) - ln Z(vacuum)` and its error (independent runs).
    pub fn ln_bayes_factor(&self) -> (f64, f64) {
        (
            self.ln_z - self.vacuum_ln_z,
            self.ln_z_err.hypot(self.vacuum_ln_z_err),
        )
    }
}

/// One sampler's finished run.
pub struct Run<D> {
    /// Equal-weight posterior samples of the drag model.
    pub posterior: Posterior,
    /// Its diagnostics (autocorrelation times, ESS, evidence errors, ...).
    pub diagnostics: D,
    /// Whether the diagnostics passed (a chain long enough, a run that stopped by its rule).
    pub converged: bool,
    /// The evidences, where the sampler computes them.
    pub evidence: Option<Evidence>,
    /// What the diagnostics doubt, for the report.
    pub warnings: Vec<String>,
}

/// A posterior sampler.
pub trait Sampler {
    /// Its diagnostics: printed (`Display`) and written to the report (`Serialize`).
    type Diagnostics: Serialize + std::fmt::Display + Clone + std::fmt::Debug;
    /// What to try where its evidence disagrees with another (for the report's warnings).
    const ADVICE: &'static str;
    /// Sample `problem` with `settings`; `progress` gets one-line stages, `tick` the steps.
    fn run(
        problem: &Problem<'_>,
        settings: &Settings,
        progress: &dyn Fn(&str),
        tick: Tick<'_>,
    ) -> Result<Run<Self::Diagnostics>, String>;
}

/// The registry table: `Variant("name", "bilby name") => Type,` one line per sampler. It
/// makes [`SamplerKind`] (the `--sampler` / `[campaign] sampler` values), [`Diagnostics`]
/// (one variant per sampler, serialised under the sampler's name) and [`run`].
macro_rules! sampler_registry {
    ($($(#[$m:meta])* $v:ident($name:literal, $bilby:literal) => $ty:ty,)*) => {
        /// Which sampler.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, serde::Deserialize)]
        pub enum SamplerKind {
            $($(#[$m])* #[value(name = $name)] #[serde(rename = $name)] $v,)*
        }

        impl SamplerKind {
            /// The registry name.
            pub fn name(self) -> &'static str {
                match self { $(SamplerKind::$v => $name,)* }
            }
            /// What to try where the sampler's evidence is in doubt ([`Sampler::ADVICE`]).
            pub fn advice(self) -> &'static str {
                match self { $(SamplerKind::$v => <$ty as Sampler>::ADVICE,)* }
            }
            /// The name bilby's result files carry in their `sampler` field.
            pub fn bilby_name(self) -> &'static str {
                match self { $(SamplerKind::$v => $bilby,)* }
            }
        }

        /// A run's diagnostics, under its sampler's name in the report.
        #[derive(Clone, Debug, Serialize)]
        pub enum Diagnostics {
            $(#[serde(rename = $name)] $v(<$ty as Sampler>::Diagnostics),)*
        }

        impl std::fmt::Display for Diagnostics {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                match self { $(Diagnostics::$v(d) => d.fmt(f),)* }
            }
        }

        /// Run the sampler `kind` on `problem`.
        pub fn run(
            kind: SamplerKind,
            problem: &Problem<'_>,
            settings: &Settings,
            progress: &dyn Fn(&str),
            tick: Tick<'_>,
        ) -> Result<Run<Diagnostics>, String> {
            match kind {
                $(SamplerKind::$v => {
                    let r = <$ty as Sampler>::run(problem, settings, progress, tick)?;
                    Ok(Run {
                        posterior: r.posterior,
                        diagnostics: Diagnostics::$v(r.diagnostics),
                        converged: r.converged,
                        evidence: r.evidence,
                        warnings: r.warnings,
                    })
                })*
            }
        }
    };
}

sampler_registry! {
    /// Importance sampling where the Laplace approximation stands, SMC where it does not.
    Auto("auto", "sinfonia-auto") => auto::Auto,
    /// Goodman & Weare's affine-invariant ensemble (emcee's stretch move).
    Ensemble("ensemble", "sinfonia-ensemble") => ensemble::Ensemble,
    /// Skilling's nested sampling (evidence and posterior).
    Nested("nested", "sinfonia-nested") => nested::Nested,
    /// The No-U-Turn Sampler on the exact gradient, dense metric from the fit (no evidence).
    Nuts("nuts", "sinfonia-nuts") => nuts::Nuts,
    /// Importance sampling from the Laplace approximation, checked by PSIS k-hat.
    Importance("importance", "sinfonia-importance") => importance::Importance,
    /// Sequential Monte Carlo with adaptive tempering from the Laplace approximation or the prior.
    Smc("smc", "sinfonia-smc") => smc::Smc,
}
