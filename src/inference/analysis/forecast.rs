//! The detectability forecast (SPEC 6): the smallest drag amplitude kappa a history of the
//! spec's system, sampling, forward model and free vacuum parameters would detect at Z
//! sigma, against the per-sample phase noise sigma, for the spec's drag shape p.
//!
//! Both routes run on Asimov (noiseless) data: the DOP853 truth with the reference drag
//! `kappa_ref` (the spec's `data.kappa`, or 3e-8 where that is 0) sampled as the instrument
//! samples it, fitted with unit weights (sigma = 1 rad of orbital phase, known, not fitted).
//!
//! - Fisher: `F(1) = J^T J`, J the exact Jacobian of the joint model's residuals at the
//!   injection (kappa_ref, p, the vacuum parameters at their nominal values); `F(sigma) =
//!   F(1) / sigma^2`. `sigma_kappa` with p free and with p fixed (the shape known);
//!   `kappa_min^Fisher(Z) = Z sigma_kappa(p fixed)`: an amplitude of known shape.
//! - Likelihood ratio: the vacuum-only and the drag fits of the joint model
//!   ([`joint::fit_vacuum`], [`joint::fit_drag`]) give `Delta chi^2(kappa_ref, 1)`; in the
//!   linear regime `Delta chi^2(kappa, sigma) = Delta chi^2(kappa_ref, 1) (kappa /
//!   kappa_ref)^2 / sigma^2`, checked by a second pair of fits at kappa_ref / 10 (their ratio
//!   should be 100). The Z-sigma threshold for two extra parameters by Wilks' chi^2_2 tail
//!   (as [`crate::inference::stats::special::significance`]): `Delta chi^2_Z = -2 ln erfc(Z / sqrt 2)`, so
//!   `kappa_min^LR(Z, sigma) = kappa_ref sqrt(Delta chi^2_Z / Delta chi^2(kappa_ref, sigma))`.
//!
//! In the linear regime, with the vacuum re-fitted in both, `Delta chi^2 = (kappa /
//! sigma_kappa(p fixed))^2`: the two routes differ by their thresholds only (chi^2_1's
//! `Z^2` against chi^2_2's `-2 ln erfc(Z / sqrt 2)`, a factor 1.07 in kappa at 5 sigma)
//! and by the forward model's own error, which the fits see and the Fisher matrix does not.
//!
//! sigma is given in rad of the spec's history phase (GW phase: twice the orbital) and
//! converted to orbital phase here; kappa is in code units.

use crate::error::{Error, Result};
use crate::inference::analysis::noisy::{joint_model, samples};
use crate::inference::analysis::prepare::{self, sample, Prepared};
use crate::inference::config::plan::{DataPlan, FitPlan, Injection, LikelihoodPlan};
use crate::inference::data::noise::white::White;
use crate::inference::data::noise::NoiseChoice;
use crate::inference::model::budget::{self, ModelBudget, BIAS_LIMIT_SIGMA, CHI2_LIMIT};
use crate::inference::model::forward::law_with;
use crate::inference::model::likelihood::{Param, Samples};
use crate::inference::model::rates::PAPER_KAPPA;
use crate::inference::solve::joint::{self, JointFit};
use crate::inference::stats::linalg::normal_matrix;
use crate::inference::stats::special::ln_erfc;
use crate::integrators::truth::Truth;
use nalgebra::DMatrix;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// The significances the forecast reports.
pub const ZS: [f64; 2] = [3.0, 5.0];

/// The likelihood-ratio threshold for `z` sigma with two extra parameters (Wilks' chi^2_2
/// tail, two-sided Gaussian equivalent): `-2 ln erfc(z / sqrt 2)`.
pub fn lr_threshold(z: f64) -> f64 {
    -2.0 * ln_erfc(z / std::f64::consts::SQRT_2)
}

/// One pair of Asimov fits (vacuum-only and drag) at one injected amplitude.
#[derive(Clone, Debug, Serialize)]
pub struct AsimovFit {
    pub kappa_injected: f64,
    /// chi^2 at unit weights (sigma = 1 rad of orbital phase).
    pub chi2_vacuum: f64,
    pub chi2_drag: f64,
    pub delta_chi2: f64,
    pub vacuum_converged: bool,
    pub drag_converged: bool,
    pub vacuum_status: String,
    pub drag_status: String,
    /// The drag fit's estimates.
    pub kappa_fit: f64,
    pub p_fit: f64,
    /// The vacuum-only fit's residual RMS and largest magnitude (rad, orbital): the
    /// dephasing that survives the vacuum re-fit.
    pub vacuum_rms_rad: f64,
    pub vacuum_max_abs_rad: f64,
    /// The drag fit's residual RMS (rad, orbital): the forward model's own error.
    pub drag_rms_rad: f64,
    pub wall_s: f64,
}

/// One row of the forecast: a noise level and its minimum detectable amplitudes.
#[derive(Clone, Debug, Serialize)]
pub struct ForecastRow {
    /// Per-sample sigma in rad of the history's phase (as given).
    pub sigma_rad: f64,
    /// The same in rad of orbital phase.
    pub sigma_orbital_rad: f64,
    /// Fisher 1-sigma error of kappa at the injection, p free and p fixed.
    pub sigma_kappa_p_free: f64,
    pub sigma_kappa_p_fixed: f64,
    /// Fisher 1-sigma error of p (p free).
    pub sigma_p: f64,
    /// `Z sigma_kappa(p fixed)` for each of [`ZS`].
    pub kappa_min_fisher: Vec<f64>,
    /// `kappa_ref sqrt(Delta chi^2_Z / Delta chi^2(kappa_ref, sigma))` for each of [`ZS`].
    pub kappa_min_lr: Vec<f64>,
    /// `Delta chi^2(kappa_ref, sigma)`.
    pub delta_chi2_ref: f64,
    /// The forward model's error budget at the injection (model::budget) at this sigma: the
    /// largest |shift| of a parameter in its Fisher errors (`1 / sigma` times the unit
    /// one), the chi^2 it leaves after the fit (`1 / sigma^2` times), and whether that makes
    /// a fit at this noise model-limited (None: no budget, see the notes).
    pub model_bias_sigma_max: Option<f64>,
    pub model_error_chi2_fitted: Option<f64>,
    pub model_limited: Option<bool>,
}

/// The forecast.
#[derive(Clone, Debug, Serialize)]
pub struct Forecast {
    pub spec: String,
    /// The forward model (arm, window, entry, rate).
    pub model: String,
    /// The history's phase the sigmas are in (`orbital` or `gw`).
    pub phase: &'static str,
    /// Samples (one per `dt_isco` T_isco, plus the span end), span end (code units).
    pub samples: usize,
    pub dt_isco: f64,
    pub t_end: f64,
    pub span_frac: f64,
    /// The joint model's free parameters (fit order).
    pub free: Vec<String>,
    /// The reference injection (code units) and the drag shape.
    pub kappa_ref: f64,
    pub p: f64,
    /// The vacuum parameters' nominal values (phi0 rad orbital, time_scale, eps).
    pub vacuum_nominal: [f64; 3],
    /// The Fisher matrix at sigma = 1 rad orbital (internal parameters, fit order).
    pub fisher_unit: Vec<Vec<f64>>,
    /// Fisher errors at sigma = 1 rad orbital.
    pub sigma_kappa_unit_p_free: f64,
    pub sigma_kappa_unit_p_fixed: f64,
    pub sigma_p_unit: f64,
    /// Asimov fits at kappa_ref and kappa_ref / 10.
    pub asimov_ref: AsimovFit,
    pub asimov_tenth: AsimovFit,
    /// The Asimov fits' constant weight `1 / sigma` (their chi^2 reported at unit weight).
    pub asimov_weight: f64,
    /// `Delta chi^2(kappa_ref) / Delta chi^2(kappa_ref / 10)`: 100 in the linear regime.
    pub linearity_ratio: f64,
    /// The significances and their thresholds: the LR's (chi^2_2) and the Fisher route's
    /// (`Z^2`, chi^2_1).
    pub z: Vec<f64>,
    pub delta_chi2_threshold_lr: Vec<f64>,
    pub delta_chi2_threshold_fisher: Vec<f64>,
    pub rows: Vec<ForecastRow>,
    pub notes: Vec<String>,
    pub wall_s: f64,
}

/// The unit-sigma numbers everything else scales from.
#[derive(Clone, Copy, Debug)]
pub struct UnitForecast {
    pub kappa_ref: f64,
    pub per_orbital: f64,
    pub sigma_kappa_p_free: f64,
    pub sigma_kappa_p_fixed: f64,
    pub sigma_p: f64,
    pub delta_chi2_ref: f64,
    /// The model-error budget at the injection at sigma = 1 rad orbital: the largest
    /// |shift| (Fisher errors) and the fitted chi^2 (None: no budget).
    pub model_bias_unit: Option<f64>,
    pub model_chi2_fitted_unit: Option<f64>,
}

impl UnitForecast {
    /// The row at `sigma` (rad of the history's phase).
    pub fn row(&self, sigma: f64) -> ForecastRow {
        let s = sigma / self.per_orbital;
        let dref = self.delta_chi2_ref / (s * s);
        ForecastRow {
            sigma_rad: sigma,
            sigma_orbital_rad: s,
            sigma_kappa_p_free: self.sigma_kappa_p_free * s,
            sigma_kappa_p_fixed: self.sigma_kappa_p_fixed * s,
            sigma_p: self.sigma_p * s,
            kappa_min_fisher: ZS
                .iter()
                .map(|z| z * self.sigma_kappa_p_fixed * s)
                .collect(),
            kappa_min_lr: ZS
                .iter()
                .map(|&z| self.kappa_ref * (lr_threshold(z) / dref).sqrt())
                .collect(),
            delta_chi2_ref: dref,
            model_bias_sigma_max: self.model_bias_unit.map(|b| b / s),
            model_error_chi2_fitted: self.model_chi2_fitted_unit.map(|c| c / (s * s)),
            model_limited: self
                .model_bias_unit
                .zip(self.model_chi2_fitted_unit)
                .map(|(b, c)| b / s > BIAS_LIMIT_SIGMA || c / (s * s) > CHI2_LIMIT),
        }
    }
}

/// The likelihood plan of a spec, or a message saying what to add.
pub fn likelihood_plan(plan: &FitPlan) -> Result<LikelihoodPlan> {
    plan.likelihood.ok_or_else(|| {
        Error::msg(format!(
            "{}: the forecast needs a likelihood-mode spec (noise and the vacuum's nuisance parameters), and this one has neither a [noise] table nor free vacuum parameters: add `[noise]` with `sigma = 1e-2`, or `[vacuum]` with `free = [\"phi0\", \"time_scale\", \"eps\"]`",
            plan.name()
        ))
    })
}

/// Asimov samples (constant weight `w`, sigma = 1 / w known) from a history.
fn asimov_samples(
    h: &crate::inference::data::history::PhaseHistory,
    lp: &LikelihoodPlan,
    t_end: f64,
    w: f64,
) -> Result<Samples> {
    let fitted = LikelihoodPlan {
        sigma: NoiseChoice::Fitted,
        ..*lp
    };
    let mut s = samples(h, &fitted, t_end)?;
    // constant weights and sigma known: chi^2 is in units of sigma = 1 / w
    s.noise = Arc::new(White::weighted(w, s.t.len()));
    Ok(s)
}

/// The vacuum-only and the drag fits to Asimov data of amplitude `kappa`, weighted by `w`;
/// the chi^2 values are reported at unit weight (divided by `w^2`). The joint model is the
/// fit's own ([`joint_model`]: the same free parameters, bounds and `[vacuum.prior]` pulls),
/// its prior widths divided by `w` so that the pulls are weighted as the samples are.
fn asimov_fit(
    plan: &FitPlan,
    lp: &LikelihoodPlan,
    prep: &Prepared,
    data: &Samples,
    kappa: f64,
    p: f64,
    w: f64,
) -> Result<AsimovFit> {
    let t0 = Instant::now();
    let mut j = joint_model(plan, prep, lp, data)?;
    for pr in j.prior.iter_mut().flatten() {
        pr[1] /= w;
    }
    let max_iter = plan.spec.fit.lm_iters;
    let vac = joint::fit_vacuum(&j, max_iter)?;
    // the injection first, then the spec's starts (lowest chi^2 kept)
    let mut starts = vec![[kappa, p]];
    starts.extend(plan.starts.iter().copied());
    let drag: JointFit = joint::fit_drag(&j, vac.full, &starts, max_iter)?;
    let u = 1.0 / (w * w);
    Ok(AsimovFit {
        kappa_injected: kappa,
        chi2_vacuum: vac.chi2 * u,
        chi2_drag: drag.chi2 * u,
        delta_chi2: (vac.chi2 - drag.chi2) * u,
        vacuum_converged: vac.run.converged,
        drag_converged: drag.run.converged,
        vacuum_status: vac.run.status.clone(),
        drag_status: drag.run.status.clone(),
        kappa_fit: drag.full[Param::LnKappa.index()].exp(),
        p_fit: drag.full[Param::P.index()],
        vacuum_rms_rad: vac.rms_rad,
        vacuum_max_abs_rad: vac.max_abs_rad,
        drag_rms_rad: drag.rms_rad,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// The inverse of a symmetric positive definite matrix, or a message.
fn inverse(f: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    f.clone().cholesky().map(|c| c.inverse()).ok_or_else(|| {
        Error::msg(format!(
            "the Fisher matrix ({what}) is singular at the injection: a free parameter the data do not constrain"
        ))
    })
}

/// The Fisher matrix at the injection and the errors it gives.
struct InjectionFisher {
    free: Vec<Param>,
    fisher: DMatrix<f64>,
    sigma_kappa_p_free: f64,
    sigma_p: f64,
    sigma_kappa_p_fixed: f64,
    /// The model-error budget at the injection, unit weights (or why there is none).
    budget: std::result::Result<ModelBudget, String>,
}

/// The Fisher matrix at the injection (unit weights; the samples' rows and the
/// `[vacuum.prior]` pulls') and kappa's and p's errors, with p free and with p fixed.
fn fisher_at_injection(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &LikelihoodPlan,
    data: &Samples,
    kappa_ref: f64,
    p: f64,
) -> Result<InjectionFisher> {
    let j0 = joint_model(plan, prep, lp, data)?;
    let free = j0.free.clone();
    let mut inj = j0.base;
    inj[Param::LnKappa.index()] = kappa_ref.ln();
    inj[Param::P.index()] = p;
    inj[Param::Phi0.index()] = lp.phi0.value;
    inj[Param::LnTimeScale.index()] = lp.time_scale.value.ln();
    inj[Param::LnEps.index()] = lp.eps.value.ln();
    let j = j0.with(true, free.clone(), inj);
    let (_, jac) = j.jacobian(&j.start(), j.n())?;
    let k = free.len();
    // the samples' rows and the [vacuum.prior] pulls' rows
    let fisher = normal_matrix(&jac, k);
    let cov = inverse(&fisher, "p free")?;
    let ik = free.iter().position(|q| *q == Param::LnKappa).unwrap_or(0);
    let ip = free.iter().position(|q| *q == Param::P).unwrap_or(1);
    let sigma_kappa_p_free = kappa_ref * cov[(ik, ik)].max(0.0).sqrt();
    let sigma_p = cov[(ip, ip)].max(0.0).sqrt();
    let keep: Vec<usize> = (0..k).filter(|&i| i != ip).collect();
    let fixed = DMatrix::<f64>::from_fn(keep.len(), keep.len(), |a, b| fisher[(keep[a], keep[b])]);
    let cov_fixed = inverse(&fixed, "p fixed")?;
    let ikf = keep.iter().position(|&i| i == ik).unwrap_or(0);
    let sigma_kappa_p_fixed = kappa_ref * cov_fixed[(ikf, ikf)].max(0.0).sqrt();
    let budget = budget::budget(&j, &j.start(), 1.0).map_err(|e| e.to_string());
    Ok(InjectionFisher {
        free,
        fisher,
        sigma_kappa_p_free,
        sigma_p,
        sigma_kappa_p_fixed,
        budget,
    })
}

/// The forecast for a likelihood-mode plan at per-sample sigmas `sigmas` (rad of the
/// history's phase, finite and > 0).
pub fn forecast(
    plan: &FitPlan,
    spec_dir: &Path,
    sigmas: &[f64],
    progress: &dyn Fn(&str),
) -> Result<Forecast> {
    let t0 = Instant::now();
    let lp = likelihood_plan(plan)?;
    if let Some(s) = sigmas.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(Error::msg(format!(
            "a forecast sigma must be finite and > 0 (rad), not {s}"
        )));
    }
    let d = &plan.spec.data;
    let kappa_ref = if d.kappa > 0.0 { d.kappa } else { PAPER_KAPPA };
    let p = d.p;
    let mut notes = Vec::new();
    if d.kappa <= 0.0 {
        notes.push(format!(
            "data.kappa is 0: the reference amplitude is the paper's {PAPER_KAPPA:e}"
        ));
    }
    if d.beta != 0.0
        || d.a_los != 0.0
        || d.force.is_some()
        || matches!(plan.data, DataPlan::File(_))
    {
        notes.push(
            "the forecast synthesises its own data (the DOP853 truth with the drag alone, beta = 0, a_los = 0): the spec's data file, radial term, environment force or line-of-sight acceleration is not used".into(),
        );
    }
    // the plan's data as the truth with the reference drag, noiseless (sigma fitted: prepare
    // adds no noise); the Samples get unit weights with sigma known
    let mut ap = plan.clone();
    ap.data = DataPlan::Truth(Injection {
        kappa: kappa_ref,
        p,
        beta: 0.0,
        a_los: 0.0,
        force: None,
    });
    ap.likelihood = Some(LikelihoodPlan {
        sigma: NoiseChoice::Fitted,
        ..lp
    });
    progress("truth solves (DOP853)");
    let prep = prepare::prepare(&ap, spec_dir, None)?;
    let data = asimov_samples(&prep.data, &lp, plan.t_end, 1.0)?;

    // Fisher at the injection, unit weights
    progress("the Fisher matrix at the injection");
    let InjectionFisher {
        free,
        fisher,
        budget,
        sigma_kappa_p_free,
        sigma_p,
        sigma_kappa_p_fixed,
    } = fisher_at_injection(plan, &prep, &lp, &data, kappa_ref, p)?;
    let k = free.len();

    // the likelihood ratio at kappa_ref and kappa_ref / 10. The fits' weight: the
    // Levenberg-Marquardt stop (a step below 1e-3 sigma, `dx^T F dx < 1e-6`) is in units
    // of the weights' sigma, so unit weights would stop at a chi^2 change of 1e-6 against a
    // Delta chi^2 that may be far smaller (short spans). The Asimov fits are therefore
    // weighted so that the Fisher forecast of Delta chi^2 at kappa_ref / 10 is 100 (at least
    // unit weight), and their chi^2 divided back to unit weight: the same optimum, converged
    // to 1e-6 of Delta chi^2 at worst.
    let w = (100.0 * sigma_kappa_p_fixed / kappa_ref).max(1.0);
    let data_w = asimov_samples(&prep.data, &lp, plan.t_end, w)?;
    progress("the Asimov fits at kappa_ref (vacuum-only and drag)");
    let asimov_ref = asimov_fit(plan, &lp, &prep, &data_w, kappa_ref, p, w)?;
    progress("the Asimov fits at kappa_ref / 10 (the linear regime's check)");
    let rtol = plan.spec.data.rtol;
    let dt = plan.spec.data.dt_isco * plan.sys.t_isco;
    let truth = Truth::solve(
        &plan.sys,
        &law_with(&plan.sys, kappa_ref / 10.0, p, 0.0),
        plan.t_end,
        rtol,
    )?;
    let h10 = sample(&truth, plan.t_end, dt, "synthesised truth (kappa_ref / 10)")?;
    let data10 = asimov_samples(&h10, &lp, plan.t_end, w)?;
    let asimov_tenth = asimov_fit(plan, &lp, &prep, &data10, kappa_ref / 10.0, p, w)?;
    let linearity_ratio = asimov_ref.delta_chi2 / asimov_tenth.delta_chi2;
    if asimov_ref.delta_chi2.is_nan() || asimov_ref.delta_chi2 <= 0.0 {
        return Err(Error::msg(format!(
            "{}: the drag does not improve the Asimov fit at kappa_ref = {kappa_ref:e} (Delta chi^2 = {:e}): no forecast; raise data.kappa or system.frac",
            plan.name(),
            asimov_ref.delta_chi2
        )));
    }
    if !asimov_ref.drag_converged || !asimov_ref.vacuum_converged {
        notes.push(format!(
            "an Asimov fit at kappa_ref did not converge (vacuum: {}; drag: {}): raise fit.lm_iters",
            asimov_ref.vacuum_status, asimov_ref.drag_status
        ));
    }
    if (linearity_ratio / 100.0 - 1.0).abs() > 0.1 {
        notes.push(format!(
            "Delta chi^2(kappa_ref) / Delta chi^2(kappa_ref / 10) = {linearity_ratio:.3}, not ~100: outside the linear regime (or the forward model's own error matters); the LR scaling is approximate"
        ));
    }
    let unit = UnitForecast {
        kappa_ref,
        per_orbital: plan.phase.per_orbital(),
        sigma_kappa_p_free,
        sigma_kappa_p_fixed,
        sigma_p,
        delta_chi2_ref: asimov_ref.delta_chi2,
        model_bias_unit: budget.as_ref().ok().map(|b| b.worst_bias_sigma.abs()),
        model_chi2_fitted_unit: budget.as_ref().ok().map(|b| b.model_error_chi2_fitted),
    };
    if let Err(e) = &budget {
        notes.push(format!("no model-error budget: {e}"));
    }
    let rows = sigmas.iter().map(|&s| unit.row(s)).collect();
    Ok(Forecast {
        spec: plan.name().to_string(),
        model: format!(
            "{}@{} (entry {}, rate {})",
            plan.arm_label(),
            plan.spec.model.window,
            plan.entry.name(),
            plan.rate.kind()
        ),
        phase: plan.phase.name(),
        samples: data.t.len(),
        dt_isco: plan.spec.data.dt_isco,
        t_end: plan.t_end,
        span_frac: plan.spec.system.frac,
        free: free.iter().map(|q| q.name().to_string()).collect(),
        kappa_ref,
        p,
        vacuum_nominal: [lp.phi0.value, lp.time_scale.value, lp.eps.value],
        fisher_unit: (0..k)
            .map(|a| (0..k).map(|b| fisher[(a, b)]).collect())
            .collect(),
        sigma_kappa_unit_p_free: sigma_kappa_p_free,
        sigma_kappa_unit_p_fixed: sigma_kappa_p_fixed,
        sigma_p_unit: sigma_p,
        asimov_ref,
        asimov_tenth,
        asimov_weight: w,
        linearity_ratio,
        z: ZS.to_vec(),
        delta_chi2_threshold_lr: ZS.iter().map(|&z| lr_threshold(z)).collect(),
        delta_chi2_threshold_fisher: ZS.iter().map(|z| z * z).collect(),
        rows,
        notes,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}
