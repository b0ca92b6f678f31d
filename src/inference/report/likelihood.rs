//! The likelihood part of a fit report (noisy data, free vacuum parameters): estimates with
//! errors, correlations, chi^2/dof, the likelihood ratio, the vacuum re-fit, the physical-unit
//! restatement; and the residual series the plots draw.

use crate::inference::model::budget::ModelBudget;
use serde::Serialize;
use std::collections::BTreeMap;

/// The likelihood part of a fit report (flattened into the fit JSON).
#[derive(Clone, Debug, Serialize)]
pub struct LikelihoodReport {
    /// The free parameters, in the order of `correlation`.
    pub param_names: Vec<String>,
    /// Every parameter's estimate (free or fixed): kappa, p, phi0 (rad, orbital),
    /// time_scale, eps.
    pub params: BTreeMap<String, f64>,
    /// 1-sigma errors of the free parameters (Fisher matrix at the optimum).
    pub errors: BTreeMap<String, f64>,
    /// Correlation matrix of the free parameters (`param_names` order).
    pub correlation: Vec<Vec<f64>>,
    /// chi^2 of the samples (the priors' pulls apart).
    pub chi2: f64,
    /// The vacuum priors' pulls `(x - prior mean) / prior sigma` at the drag fit, and at the
    /// vacuum-only fit (empty without priors).
    pub prior_pulls: BTreeMap<String, f64>,
    pub vacuum_only_prior_pulls: BTreeMap<String, f64>,
    pub dof: usize,
    pub chi2_dof: f64,
    /// `ln L` at the optimum (with its normalisation `-sum ln(sqrt(2 pi) sigma_i)`).
    pub ln_likelihood: f64,
    pub samples: usize,
    /// `known`, `column` or `fitted`.
    pub sigma_mode: String,
    /// The per-sample sigma (rad, orbital): the known one, the fitted one, or the column's
    /// median.
    pub sigma_rad: f64,
    /// The fitted sigma's 1-sigma error (`sigma / sqrt(2 dof)`; fitted sigma only).
    pub sigma_err_rad: Option<f64>,
    /// chi^2 of the vacuum-only fit minus that of the drag fit (same free vacuum
    /// parameters, priors' pulls included; in units of the drag fit's sigma when sigma is
    /// fitted).
    pub delta_chi2_vs_vacuum: f64,
    /// Its Gaussian-equivalent significance (two-sided), Wilks' chi^2_2 approximation.
    pub significance_sigma: f64,
    pub significance_method: String,
    /// The vacuum-only joint fit on the data: its residual RMS and largest magnitude (rad,
    /// orbital): the dephasing that survives the vacuum re-fit.
    pub vacuum_only_rms_rad: f64,
    pub vacuum_only_max_abs_rad: f64,
    pub vacuum_only_params: BTreeMap<String, f64>,
    pub vacuum_only_chi2: f64,
    /// The data against the vacuum at the system's nominal values, at the last sample
    /// (rad, orbital): the raw dephasing.
    pub raw_dephasing_rad: f64,
    /// Iterations of the joint fit (final run) and of the vacuum-only fit (all stages).
    pub fit_iterations: u64,
    pub vacuum_fit_iterations: u64,
    /// Cost of one likelihood (chi^2) evaluation over every sample, and of one residual
    /// Jacobian (forward-mode AD, all free parameters), in seconds (median of 3).
    pub likelihood_eval_s: f64,
    pub jacobian_eval_s: f64,
    pub phase: &'static str,
    /// The same results in physical units (`system.units = "physical"`).
    pub physical: Option<PhysicalReport>,
    /// The forward model's error budget at the estimate (model::budget): the arm against
    /// the exact model, and the shift of each parameter it causes.
    pub model_budget: Option<ModelBudget>,
    /// Why there is no budget, where there is none.
    pub model_budget_missing: Option<String>,
    /// `model.arm = "auto"`: the ladder's rungs, their budgets at the pilot estimate and the
    /// one chosen.
    pub arm_choice: Option<ArmChoice>,
}

/// How `model.arm = "auto"` chose its forward model (analysis::auto_arm).
#[derive(Clone, Debug, Serialize)]
pub struct ArmChoice {
    /// The chosen arm and window, `arm@window`.
    pub chosen: String,
    pub window: String,
    pub reason: String,
    /// The largest |shift| (Fisher errors) a rung may have to be chosen.
    pub target_bias_sigma: f64,
    /// The pilot fit's estimate (the coarsest rung's), where every rung was budgeted.
    pub pilot: String,
    /// Every rung tried, coarsest first.
    pub rungs: Vec<Rung>,
}

/// One rung of the auto arm's ladder, budgeted at the pilot estimate.
#[derive(Clone, Debug, Serialize)]
pub struct Rung {
    /// `arm@window`.
    pub id: String,
    pub window: String,
    pub budget: Option<ModelBudget>,
    /// Why the rung has no budget (its chain or the reference failed).
    pub error: Option<String>,
    /// One likelihood (chi^2) evaluation over every sample, seconds (median of 3; a
    /// measured cost, reported only: the choice reads the budgets).
    pub likelihood_eval_s: f64,
}

/// The likelihood results in physical units and the history's phase.
#[derive(Clone, Debug, Serialize)]
pub struct PhysicalReport {
    /// The history's phase: `gw` (twice the orbital) or `orbital`.
    pub phase: &'static str,
    /// The spec's binary (nominal).
    pub mass_msun: f64,
    pub nu: f64,
    pub r0_m: f64,
    /// The nominal code time unit (s).
    pub t_unit_s: f64,
    /// The initial GW frequency `time_scale / (pi T_u)` and its error (Hz).
    pub f_gw0_hz: f64,
    pub f_gw0_err_hz: f64,
    /// The chirp mass `eps^{3/5} T_u / (time_scale T_sun)` and its error (solar masses).
    pub chirp_mass_msun: f64,
    pub chirp_mass_err_msun: f64,
    /// The data span (s).
    pub span_s: f64,
    /// phi0 and its error, the residual RMS, the surviving dephasing and sigma in the
    /// history's phase (rad).
    pub phi0_rad: f64,
    pub phi0_err_rad: Option<f64>,
    pub residual_rms_rad: f64,
    pub vacuum_only_rms_rad: f64,
    pub raw_dephasing_rad: f64,
    pub sigma_rad: f64,
}

/// The fits' residuals at every sample (code-unit times, orbital rad), for plots.
#[derive(Clone, Debug, Default)]
pub struct ResidualSeries {
    pub t: Vec<f64>,
    /// The drag fit's residual (data minus model: noise where the fit is good).
    pub drag: Vec<f64>,
    /// The vacuum-only fit's residual: the dephasing that survives the vacuum re-fit.
    pub vacuum: Vec<f64>,
}
