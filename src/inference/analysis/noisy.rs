//! The instrument on noisy data (SPEC 6): the vacuum-only and the drag fits of the joint
//! model ([`crate::inference::model::likelihood`], [`crate::inference::solve::joint`]) with the free
//! vacuum parameters, their Fisher errors and correlations, chi^2/dof, the likelihood
//! ratio and its significance, the dephasing that survives the vacuum re-fit, the verdict,
//! and the physical-unit restatement.
//!
//! Units in the report: every top-level number is in code units and orbital phase (SPEC 1),
//! like the noiseless protocol's; with `system.units = "physical"` the `physical` block
//! restates them in seconds, hertz, solar masses and the history's phase (`phase`).

use crate::error::{Error, Result};
use crate::inference::analysis::prepare::Prepared;
use crate::inference::analysis::verdict::{decide_noise, p_outside_range, NoiseVerdictInputs};
use crate::inference::config::plan::{FitPlan, LikelihoodPlan};
use crate::inference::data::history::PhaseHistory;
use crate::inference::model::budget::{self, ModelBudget};
use crate::inference::model::likelihood::{Joint, Param, Samples, NP};
use crate::inference::report::likelihood::{LikelihoodReport, PhysicalReport, ResidualSeries};
use crate::inference::solve::joint::{self, JointFit};
use crate::inference::solve::multistart;
use crate::inference::stats::special::significance;
use crate::physics::units::{self, PhaseKind, Physical};
use std::collections::BTreeMap;
use std::time::Instant;

/// Everything the fit report needs from the noisy-data path.
pub struct NoisyOutcome {
    pub kappa: f64,
    pub p: f64,
    pub theta: Vec<f64>,
    pub residual_rms_rad: f64,
    pub converged: bool,
    pub physical: bool,
    pub verdict: &'static str,
    pub reasons: Vec<String>,
    pub samples: usize,
    pub evaluations: u64,
    pub jacobians: u64,
    pub runs: Vec<StartRun>,
    pub report: LikelihoodReport,
    pub series: ResidualSeries,
    /// The best drag fit and the vacuum-only fit.
    pub best: JointFit,
    pub vacuum: JointFit,
}

/// One start of the drag fit.
pub struct StartRun {
    pub start: [f64; 2],
    pub fit: JointFit,
}

/// The likelihood's samples from a history (code units, orbital phase) and the plan.
pub fn samples(h: &PhaseHistory, lp: &LikelihoodPlan, t_end: f64) -> Result<Samples> {
    let n = h.t.partition_point(|&t| t <= t_end * (1.0 + 1e-12));
    let t = h.t[..n].to_vec();
    let phase = h.phase[..n].to_vec();
    let noise = lp.sigma.model(n, h.sigma.as_deref(), &h.source)?;
    Ok(Samples { t, phase, noise })
}

/// Every parameter's value and bounds (internal form) from the plan.
pub fn base_and_bounds(plan: &FitPlan, lp: &LikelihoodPlan) -> ([f64; NP], [[f64; 2]; NP]) {
    let fit = &plan.spec.fit;
    let s0 = plan.starts[0];
    let ln = |b: [f64; 2]| [b[0].ln(), b[1].ln()];
    (
        [
            s0[0].ln(),
            s0[1],
            lp.phi0.value,
            lp.time_scale.value.ln(),
            lp.eps.value.ln(),
            lp.accel.value,
        ],
        [
            ln(fit.kappa_bounds),
            fit.p_bounds,
            lp.phi0.bounds,
            ln(lp.time_scale.bounds),
            ln(lp.eps.bounds),
            lp.accel.bounds,
        ],
    )
}

/// The free parameters of the drag model (rate first, then the free vacuum ones).
pub fn free_params(lp: &LikelihoodPlan) -> Vec<Param> {
    let mut f = vec![Param::LnKappa, Param::P];
    for (on, p) in [
        (lp.phi0.free, Param::Phi0),
        (lp.time_scale.free, Param::LnTimeScale),
        (lp.eps.free, Param::LnEps),
        (lp.accel.free, Param::Accel),
    ] {
        if on {
            f.push(p);
        }
    }
    f
}

fn named(fit: &JointFit, lp_all: bool) -> BTreeMap<String, f64> {
    let params: &[Param] = if lp_all {
        &Param::ALL
    } else {
        &Param::ALL[2..]
    };
    params
        .iter()
        .filter(|p| reported(**p, &fit.free, fit.full[p.index()]))
        .map(|p| (p.name().to_string(), p.natural(fit.full[p.index()])))
        .collect()
}

/// Whether a report lists parameter `p` (value `x`, internal form): every parameter but
/// accel, which only where it is in the model (free, or fixed away from 0), so that the
/// reports without it read as before.
pub fn reported(p: Param, free: &[Param], x: f64) -> bool {
    p != Param::Accel || x != 0.0 || free.contains(&p)
}

/// Median of three timings of `f`, in seconds.
pub(crate) fn time3(mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut v = Vec::with_capacity(3);
    for _ in 0..3 {
        let t = Instant::now();
        f()?;
        v.push(t.elapsed().as_secs_f64());
    }
    v.sort_by(f64::total_cmp);
    Ok(v[1])
}

/// Fit the drag and the free vacuum parameters to noisy data, with the vacuum-only fit
/// beside it, and decide.
pub fn fit(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &LikelihoodPlan,
    progress: &dyn Fn(&str),
) -> Result<NoisyOutcome> {
    let data = samples(&prep.data, lp, plan.t_end)?;
    fit_on(plan, prep, lp, &data, progress)
}

/// The plan's joint drag model on prepared samples, with the `[vacuum.prior]` pulls.
pub fn joint_model<'a>(
    plan: &FitPlan,
    prep: &'a Prepared,
    lp: &LikelihoodPlan,
    data: &'a Samples,
) -> Result<Joint<'a>> {
    let (base, bounds) = base_and_bounds(plan, lp);
    let free = free_params(lp);
    let mut j = Joint::new(&prep.forward, data, true, free, base, bounds)?;
    for (vp, p) in [
        (lp.phi0, Param::Phi0),
        (lp.time_scale, Param::LnTimeScale),
        (lp.eps, Param::LnEps),
        (lp.accel, Param::Accel),
    ] {
        if let Some(w) = vp.prior {
            j.prior[p.index()] = Some([p.internal(vp.value), w]);
        }
    }
    Ok(j)
}

/// [`fit`] on samples already built by [`samples`].
pub fn fit_on(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &LikelihoodPlan,
    data: &Samples,
    progress: &dyn Fn(&str),
) -> Result<NoisyOutcome> {
    let (base, bounds) = base_and_bounds(plan, lp);
    let j = joint_model(plan, prep, lp, data)?;
    let max_iter = plan.spec.fit.lm_iters;
    progress("the vacuum-only fit (growing spans)");
    let vac = joint::fit_vacuum(&j, max_iter)?;
    // raw dephasing: the vacuum at the nominal values (no free parameter) at the last sample
    let nominal = j.with(false, Vec::new(), base);
    let raw_last = -*nominal.raw_residuals(&[])?.last().unwrap_or(&0.0);
    progress(&format!(
        "the joint fit (drag + {} vacuum parameters) from {} starts",
        j.free.len() - 2,
        plan.starts.len()
    ));
    let runs = joint::fit_drag_all(&j, vac.full, &plan.starts, max_iter)?;
    let best =
        multistart::best(&runs, |r| r.1.chi2).ok_or_else(|| Error::msg("no joint fit ran"))?;
    let fitj = runs[best].1.clone();
    let kappa = fitj.full[0].exp();
    let p = fitj.full[1];
    // significance: both chi^2 in the units of the drag fit's sigma when sigma is fitted
    let scale = fitj.sigma_hat.map_or(1.0, |s| 1.0 / (s * s));
    let dchi2 = (vac.chi2 - fitj.chi2) * scale;
    let z = significance(dchi2, 2);
    let chi2_dof = fitj.chi2_data * scale / fitj.dof as f64;
    let pulls: Vec<(String, f64)> = fitj
        .pulls
        .iter()
        .map(|(p, u)| (p.name().to_string(), *u))
        .collect();
    // the audit's physical range, and parameters pinned at a bound
    let a = &plan.spec.audit;
    let mut unphysical: Vec<String> = p_outside_range(p, a).into_iter().collect();
    unphysical.extend(at_bounds(&fitj, &bounds));
    let (verdict, mut reasons) = decide_noise(
        &NoiseVerdictInputs {
            converged: fitj.run.converged,
            sigma_known: !data.noise.fitted_scale(),
            chi2_dof,
            dof: fitj.dof,
            significance: z,
            unphysical: unphysical.clone(),
            pulls: pulls.clone(),
        },
        a,
    );
    if fitj.cov.is_none() {
        reasons.push(
            "the Fisher matrix is singular: some free parameter is not constrained by the data (no errors)".into(),
        );
    }
    progress("the forward model's error budget (the exact model at the estimate)");
    let (model_budget, model_budget_missing, verdict) =
        model_budget(&j, &fitj, verdict, &mut reasons);
    // cost of one likelihood and one Jacobian at the optimum
    let jb = j.with(true, fitj.free.clone(), fitj.full);
    let xb = jb.start();
    let vj = j.with(false, vac.free.clone(), vac.full);
    let series = ResidualSeries {
        t: data.t.clone(),
        drag: jb.raw_residuals(&xb)?.iter().map(|r| -r).collect(),
        vacuum: vj.raw_residuals(&vj.start())?.iter().map(|r| -r).collect(),
    };
    let likelihood_eval_s = time3(|| jb.chi2(&xb, jb.n()).map(|_| ()))?;
    let jacobian_eval_s = time3(|| jb.jacobian(&xb, jb.n()).map(|_| ()))?;
    // the noise's 1-sigma level (rad: the known sigma, the fitted one, or the column's
    // median) and the Gaussian likelihood's normalisation
    let sigma_rad = data.noise.level(fitj.sigma_hat);
    let ln_norm = data.noise.ln_norm(data.t.len(), fitj.sigma_hat);
    let errors: BTreeMap<String, f64> = match fitj.errors() {
        Some(e) => fitj
            .free
            .iter()
            .zip(e)
            .map(|(p, e)| (p.name().to_string(), e))
            .collect(),
        None => BTreeMap::new(),
    };
    let physical = plan
        .physical
        .map(|ph| physical_report(&ph, plan.phase, &fitj, &vac, raw_last, sigma_rad, &data));
    let report = LikelihoodReport {
        param_names: fitj.free.iter().map(|p| p.name().to_string()).collect(),
        params: named(&fitj, true),
        errors,
        correlation: fitj.correlation().unwrap_or_default(),
        chi2: fitj.chi2_data * scale,
        prior_pulls: pulls.into_iter().collect(),
        vacuum_only_prior_pulls: vac
            .pulls
            .iter()
            .map(|(p, u)| (p.name().to_string(), *u))
            .collect(),
        dof: fitj.dof,
        chi2_dof,
        ln_likelihood: -0.5 * fitj.chi2_data * scale + ln_norm,
        samples: fitj.n,
        sigma_mode: data.noise.name().into(),
        sigma_rad,
        sigma_err_rad: fitj
            .sigma_hat
            .map(|s| s / (2.0 * fitj.dof as f64).sqrt()),
        delta_chi2_vs_vacuum: dchi2,
        significance_sigma: z,
        significance_method: "Wilks chi^2_2 tail (approximate: kappa sits on its boundary and p is undefined at kappa = 0; SPEC 6; calibrated by examples/noise_draws.rs)".into(),
        vacuum_only_rms_rad: vac.rms_rad,
        vacuum_only_max_abs_rad: vac.max_abs_rad,
        vacuum_only_params: named(&vac, false),
        vacuum_only_chi2: vac.chi2 * scale,
        raw_dephasing_rad: raw_last,
        fit_iterations: fitj.run.iterations,
        vacuum_fit_iterations: vac.run.iterations + vac.stage_iterations,
        likelihood_eval_s,
        jacobian_eval_s,
        phase: PhaseKind::Orbital.name(),
        physical,
        model_budget,
        model_budget_missing,
        arm_choice: None,
    };
    let evaluations = vac.evals + runs.iter().map(|r| r.1.evals).sum::<u64>();
    let jacobians = vac.jacobians + runs.iter().map(|r| r.1.jacobians).sum::<u64>();
    Ok(NoisyOutcome {
        kappa,
        p,
        theta: vec![fitj.full[0], fitj.full[1]],
        residual_rms_rad: fitj.rms_rad,
        converged: fitj.run.converged,
        physical: unphysical.is_empty(),
        verdict,
        reasons,
        samples: fitj.n,
        evaluations,
        jacobians,
        runs: runs
            .into_iter()
            .map(|(start, fit)| StartRun { start, fit })
            .collect(),
        report,
        series,
        best: fitj,
        vacuum: vac,
    })
}

/// The free parameters that a fit left at a bound (within 1e-6 of the range).
fn at_bounds(fitj: &JointFit, bounds: &[[f64; 2]; NP]) -> Vec<String> {
    let mut unphysical = Vec::new();
    for par in &fitj.free {
        let [lo, hi] = bounds[par.index()];
        let x = fitj.full[par.index()];
        let width = hi - lo;
        if (x - lo).abs() < 1e-6 * width || (hi - x).abs() < 1e-6 * width {
            unphysical.push(format!(
                "{} = {:.6e} at its bound: widen its bounds",
                par.name(),
                par.natural(x)
            ));
        }
    }
    unphysical
}

fn physical_report(
    ph: &Physical,
    phase: PhaseKind,
    fit: &JointFit,
    vac: &JointFit,
    raw_last: f64,
    sigma_rad: f64,
    data: &Samples,
) -> PhysicalReport {
    let per = phase.per_orbital();
    let tu = ph.t_unit_s();
    let s = fit.full[Param::LnTimeScale.index()].exp();
    let eps = fit.full[Param::LnEps.index()].exp();
    let f0 = s / (std::f64::consts::PI * tu);
    let v_s = fit.cov_of(Param::LnTimeScale, Param::LnTimeScale);
    let v_e = fit.cov_of(Param::LnEps, Param::LnEps);
    let c_es = fit.cov_of(Param::LnEps, Param::LnTimeScale);
    // ln M_c = 0.6 ln eps - ln s + const
    let v_mc = (0.36 * v_e + v_s - 1.2 * c_es).max(0.0);
    let mc = units::chirp_mass_msun(eps, tu / s);
    let phi0_err = fit
        .free
        .iter()
        .position(|p| *p == Param::Phi0)
        .and_then(|k| fit.cov.as_ref().map(|c| c[(k, k)].max(0.0).sqrt() * per));
    PhysicalReport {
        phase: phase.name(),
        mass_msun: ph.mass_msun,
        nu: ph.nu,
        r0_m: ph.r0,
        t_unit_s: tu,
        f_gw0_hz: f0,
        f_gw0_err_hz: f0 * v_s.sqrt(),
        chirp_mass_msun: mc,
        chirp_mass_err_msun: mc * v_mc.sqrt(),
        span_s: (data.t.last().unwrap_or(&0.0) - data.t[0]) * tu,
        phi0_rad: fit.full[Param::Phi0.index()] * per,
        phi0_err_rad: phi0_err,
        residual_rms_rad: fit.rms_rad * per,
        vacuum_only_rms_rad: vac.rms_rad * per,
        raw_dephasing_rad: raw_last * per,
        sigma_rad: sigma_rad * per,
    }
}

/// The model-error budget of a drag fit (model::budget) and the verdict it leaves: an
/// in-class or null verdict whose estimate the arm's own error shifts beyond the budget's
/// limits becomes `model-limited` (the reason names the parameter and the shift); a budget
/// whose reference is itself not converged is said so. No budget (no Fisher matrix, no
/// physical drag law, a reference that fails) is reported with its reason, never silently.
fn model_budget(
    j: &Joint<'_>,
    fitj: &JointFit,
    verdict: &'static str,
    reasons: &mut Vec<String>,
) -> (Option<ModelBudget>, Option<String>, &'static str) {
    let jb = j.with(true, fitj.free.clone(), fitj.full);
    let scale = fitj.sigma_hat.map_or(1.0, |s| s * s);
    match budget::budget(&jb, &jb.start(), scale) {
        Ok(b) => {
            let mut verdict = verdict;
            if b.limited && (verdict == "in-class" || verdict == "null") {
                reasons.push(format!(
                    "{} (the fit alone would read {verdict})",
                    b.reason()
                ));
                verdict = "model-limited";
            }
            if !b.reference_ok() {
                reasons.push(format!(
                    "the model-error budget's reference ({}) is itself off by chi^2 = {:.2e} and {:.2e} sigma against rtol {:e}: the budget is only an estimate",
                    b.reference, b.reference_error_chi2, b.reference_bias_sigma_max, b.reference_check_rtol
                ));
            }
            (Some(b), None, verdict)
        }
        Err(e) => {
            let why = format!("no model-error budget: {e}");
            reasons.push(why.clone());
            (None, Some(why), verdict)
        }
    }
}
