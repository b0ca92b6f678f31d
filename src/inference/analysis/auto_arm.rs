//! `model.arm = "auto"` (issue 30.2): the forward model of a likelihood fit chosen by its
//! model-error budget (model::budget) for this spec's span, sample times and noise.
//!
//! The ladder is the J2 map (`j2-exp`, the generator entry) on windows `W, W/2, W/4, W/8`, `W`
//! the spec's `model.window` (default one orbit), then the direct model (DOP853 through the
//! whole force law) at [`DIRECT_RTOL`]. Below half an orbit J2's own error stops falling
//! like `h^4` (measured on the vacuum, `sinfonia bench`: end phase 1.39e-3, 9.2e-5,
//! -1.38e-4, -5.7e-5 rad from one orbit to an eighth; more quadrature nodes change nothing),
//! so the direct model, not a finer window, is the accurate end of the ladder. A rung's cost is its window count: halving
//! the window doubles the chain's windows and so the likelihood's and Jacobian's cost (each
//! rung's measured cost per likelihood is reported beside its budget, never read by the
//! choice, so the choice is a function of the inputs only); its accuracy improves by about
//! 2^4 in phase per halving (measured on the paper's span: raw chi^2 166 at one orbit, 0.72
//! at half an orbit, at sigma 1e-2).
//!
//! The choice: a pilot fit with the coarsest rung gives the estimate; there the exact model
//! is solved once ([`Reference::at`]) and every rung, coarsest first, is budgeted against it
//! (its own chain and Jacobian at the pilot estimate); the first rung whose largest |shift|
//! is below [`TARGET_BIAS_SIGMA`] Fisher errors and whose fitted chi^2 is below the budget's
//! limit is chosen, and the fit is rerun with it (the pilot is kept when the coarsest rung
//! passes). If no rung passes, the finest is used and its own budget makes the verdict
//! model-limited where the shift exceeds the limit. The pilot's estimate is biased by at most
//! the coarsest rung's budget; the budgets' dependence on the estimate is smooth at that
//! scale (the shifts vary by parts in 1e3 across one Fisher error, tests/budget.rs).

use crate::error::Result;
use crate::inference::analysis::noisy::{self, time3, NoisyOutcome};
use crate::inference::analysis::prepare::Prepared;
use crate::inference::config::plan::{FitPlan, LikelihoodPlan};
use crate::inference::model::budget::{budget_with, ModelBudget, Reference, CHI2_LIMIT};
use crate::inference::model::forward::Entry;
use crate::inference::model::likelihood::{Param, Samples};
use crate::inference::report::likelihood::{ArmChoice, Rung};
use crate::maps::chain::WindowRule;

/// The largest |shift| (Fisher errors) of a chosen rung.
pub const TARGET_BIAS_SIGMA: f64 = 0.1;
/// J2 rungs: the spec's window halved up to this many times less one.
pub const RUNGS: u32 = 4;
/// The last rung: the direct model (DOP853 through the whole force law, `entry = "direct"`)
/// at this tolerance. Measured on the paper's span (`sinfonia bench`): end-phase error
/// 6.6e-6 rad in 0.05 s against j2-exp@0.125orbit's 5.7e-5 rad in 0.07 s; in the likelihood
/// 0.12 s per evaluation and 0.18 s per Jacobian, against 0.07 s and ~0.1 s.
pub const DIRECT_RTOL: f64 = 1e-11;

/// The forward model a prepared plan evaluates, `arm@window` or `dop853@<rtol>`.
pub fn model_id(plan: &FitPlan, prep: &Prepared) -> String {
    match prep.forward.entry {
        Entry::Direct { rtol } => format!("dop853@{rtol:e}"),
        _ => format!(
            "{}@{}",
            plan.arm_label(),
            prep.forward.rule.label(&prep.sys)
        ),
    }
}

/// The window of rung `i`: the spec's window over `2^i`.
fn rung_rule(rule: WindowRule, i: u32) -> WindowRule {
    let f = f64::from(1u32 << i);
    match rule {
        WindowRule::Orbits(k) => WindowRule::Orbits(k / f),
        WindowRule::Fixed(h) => WindowRule::Fixed(h / f),
    }
}

/// The ladder's choice at an estimate (module doc): every rung, coarsest first, budgeted
/// at the free parameters `free`/`full` (internal) against one reference solve, until one
/// meets the target; that rung's index and prepared forward model (the finest if none
/// does), every rung tried, and the reason.
pub fn choose(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &LikelihoodPlan,
    data: &Samples,
    free: &[Param],
    full: [f64; 5],
    scale: f64,
    progress: &dyn Fn(&str),
) -> Result<(u32, Prepared, Vec<Rung>, String)> {
    let label = |r: &WindowRule| r.label(&prep.sys);
    let j0 = noisy::joint_model(plan, prep, lp, data)?;
    let jp = j0.with(true, free.to_vec(), full);
    let reference = Reference::at(&jp, &jp.start())?;
    let mut rungs = Vec::new();
    let mut chosen: Option<(u32, Prepared)> = None;
    let n_rungs = RUNGS + 1;
    for i in 0..n_rungs {
        let mut pr = prep.clone();
        if i < RUNGS {
            pr.forward.rule = rung_rule(prep.forward.rule, i);
        } else {
            pr.forward.entry = Entry::Direct { rtol: DIRECT_RTOL };
        }
        let id = model_id(plan, &pr);
        progress(&format!(
            "arm = auto: the budget of {id} at the pilot estimate"
        ));
        let j = noisy::joint_model(plan, &pr, lp, data)?.with(true, free.to_vec(), full);
        let x = j.start();
        let (budget, error) = match budget_with(&j, &x, scale, &reference) {
            Ok(b) => (Some(b), None),
            Err(e) => (None, Some(e.to_string())),
        };
        let likelihood_eval_s = time3(|| j.chi2(&x, j.n()).map(|_| ())).unwrap_or(f64::NAN);
        let pass = budget.as_ref().is_some_and(meets_target);
        rungs.push(Rung {
            window: match pr.forward.entry {
                Entry::Direct { .. } => "direct".into(),
                _ => label(&pr.forward.rule),
            },
            id,
            budget,
            error,
            likelihood_eval_s,
        });
        if pass || i + 1 == n_rungs {
            chosen = Some((i, pr));
            if pass {
                break;
            }
        }
    }
    let (i, pr) = chosen.expect("the ladder has rungs");
    let last = &rungs[rungs.len() - 1];
    let reason = match &last.budget {
        Some(b) if meets_target(b) => format!(
            "the cheapest rung whose largest shift at the pilot estimate ({} {:+.3} sigma) is below {TARGET_BIAS_SIGMA} sigma, with chi^2 {:.3} left after the fit",
            b.worst, b.worst_bias_sigma, b.model_error_chi2_fitted
        ),
        Some(b) => format!(
            "no rung reaches {TARGET_BIAS_SIGMA} sigma: the last ({} {:+.3} sigma, chi^2 {:.3}); the direct model at a tighter direct_rtol is needed",
            b.worst, b.worst_bias_sigma, b.model_error_chi2_fitted
        ),
        None => "no rung could be budgeted: the finest".to_string(),
    };
    Ok((i, pr, rungs, reason))
}

/// A rung's budget meets the ladder's target: its largest |shift| under
/// [`TARGET_BIAS_SIGMA`], its fitted chi^2 under the budget's limit, its reference converged.
fn meets_target(b: &ModelBudget) -> bool {
    b.worst_bias_sigma.abs() < TARGET_BIAS_SIGMA
        && b.model_error_chi2_fitted < CHI2_LIMIT
        && b.reference_ok()
}

/// The likelihood fit of a plan: with `model.arm = "auto"` the ladder's choice (module doc),
/// otherwise [`noisy::fit_on`] with the spec's arm. (The fit report and the campaign call
/// this or [`choose`]; noisy itself knows nothing of the ladder.)
pub fn fit(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &LikelihoodPlan,
    data: &Samples,
    progress: &dyn Fn(&str),
) -> Result<NoisyOutcome> {
    fit_prepared(plan, prep, lp, data, progress).map(|(o, _)| o)
}

/// [`fit`], with the prepared forward model of the chosen rung where it is not `prep`'s own
/// (the sampler runs on it).
pub fn fit_prepared(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &LikelihoodPlan,
    data: &Samples,
    progress: &dyn Fn(&str),
) -> Result<(NoisyOutcome, Option<Prepared>)> {
    if !plan.auto_arm {
        return Ok((noisy::fit_on(plan, prep, lp, data, progress)?, None));
    }
    progress(&format!(
        "arm = auto: the pilot fit with {}@{}",
        plan.arm_label(),
        prep.forward.rule.label(&prep.sys)
    ));
    let pilot = noisy::fit_on(plan, prep, lp, data, progress)?;
    let scale = pilot.best.sigma_hat.map_or(1.0, |s| s * s);
    let (i, pr, rungs, reason) = choose(
        plan,
        prep,
        lp,
        data,
        &pilot.best.free,
        pilot.best.full,
        scale,
        progress,
    )?;
    let last = &rungs[rungs.len() - 1];
    let pilot_at = format!(
        "{} (kappa {:.6e}, p {:.6})",
        rungs[0].id, pilot.kappa, pilot.p
    );
    let (mut out, chosen) = if i == 0 {
        (pilot, None)
    } else {
        progress(&format!("arm = auto: the fit with {}", last.id));
        (noisy::fit_on(plan, &pr, lp, data, progress)?, Some(pr))
    };
    out.report.arm_choice = Some(ArmChoice {
        chosen: last.id.clone(),
        window: last.window.clone(),
        reason,
        target_bias_sigma: TARGET_BIAS_SIGMA,
        pilot: pilot_at,
        rungs,
    });
    Ok((out, chosen))
}
