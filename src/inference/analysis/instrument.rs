//! The instrument (SPEC 5): from a fit spec and a phase history to a fitted secular rate,
//! its forward-model floor, the audits and a verdict; and the residual landscape. A free
//! rate (Chebyshev or MLP log-rate) also gets its recovered rate tabulated over the swept
//! span against the injection, its local exponent audited, and its gradient's cost timed.

use crate::error::{Error, Result};
use crate::inference::analysis::free_rate::{
    effective_power_law, evidence_alpha, free_rate_report, information_criterion, residual_scale,
    weight_prior, EVIDENCE_REFITS,
};
use crate::inference::analysis::prepare::{data_fn, sample, Prepared};
use crate::inference::analysis::verdict::{
    decide, p_outside_range, physical_range, NoiseFloor, VerdictInputs,
};
use crate::inference::config::plan::FitPlan;
use crate::inference::config::schema::FitOptions;
use crate::inference::data::history::PhaseHistory;
use crate::inference::model::forward::{law_with, DataFn, Entry, Forward};
use crate::inference::model::rates::{PowerLaw, Rate, RateModel};
use crate::inference::report::fit::{
    EvidenceReport, FitReport, FreeRateReport, ModelChoice, RunReport, ScanRow,
};
use crate::inference::solve::multistart;
use crate::inference::solve::optimise::Optimiser;
use crate::inference::solve::optimise::{self, Objective, Run};
use crate::integrators::truth::Truth;
use rayon::prelude::*;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// The vacuum model's floor (against the vacuum truth) and the data's signal (the vacuum
/// model against the data), RMS in rad.
fn vacuum_floor_and_signal(prep: &Prepared, data: &DataFn<'_>) -> Result<(f64, f64)> {
    let vac = data_fn(&prep.vacuum);
    let fwd = &prep.forward;
    let floor = fwd.residuals::<f64>(None, &vac)?.rms();
    let signal = fwd.residuals::<f64>(None, data)?.rms();
    Ok((floor, signal))
}

/// The objective of the plan's rate family on the data.
pub(crate) fn objective<'a>(
    plan: &FitPlan,
    fwd: &'a Forward,
    data: &'a DataFn<'a>,
) -> Objective<'a> {
    let rate = plan.rate;
    let fit = &plan.spec.fit;
    let mut obj = if rate.is_free() {
        let mut o = Objective::free(fwd, data, rate.n_params(), fit.param_bound, plan.adjoint);
        o.rate_tol = Some(fit.rate_tol);
        o
    } else {
        Objective::new(fwd, data, fit.kappa_bounds, fit.p_bounds)
    };
    obj.adjoint = plan.adjoint;
    obj
}

/// A run and the start `[kappa, p]` it descends from.
struct Descent {
    run: Run,
    start: [f64; 2],
    /// A data-adapted start.
    adapted: bool,
}

/// Which run is best.
#[derive(Clone, Copy)]
enum Best {
    Start(usize),
    Polish(usize),
}

/// What the optimisers found.
struct Optimised {
    /// The first optimiser from every start, in start order.
    starts: Vec<Descent>,
    /// The later optimisers (method `a+b+...`), each from the best so far.
    polishes: Vec<Descent>,
    best: Best,
}

impl Optimised {
    fn best(&self) -> &Descent {
        match self.best {
            Best::Start(i) => &self.starts[i],
            Best::Polish(i) => &self.polishes[i],
        }
    }
}

/// The coarse grid of p the data-adapted starts are taken on (within the spec's p bounds).
pub const ADAPTED_P: [f64; 7] = [-1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
/// How many of the data-adapted starts (the lowest residuals) the first optimiser runs from.
pub const ADAPTED_RUNS: usize = 3;

/// The kappa at which the power law of exponent `p` dephases the model from the vacuum
/// truth by `signal` (rad RMS, the data's measured dephasing from the vacuum model): a
/// secant in `(ln kappa, ln dephasing)` from the bounds' geometric mean (dephasing ~ kappa
/// at small kappa), a few forward models; a kappa whose model loses the orbit is stepped back
/// towards the last good one. `None` if no kappa in the bounds gives a model.
pub fn kappa_for_dephasing(
    fwd: &Forward,
    vacuum: &PhaseHistory,
    p: f64,
    signal: f64,
    kappa_bounds: [f64; 2],
    evals: &std::sync::atomic::AtomicU64,
) -> Option<f64> {
    let vac = data_fn(vacuum);
    let (lo, hi) = (kappa_bounds[0].ln(), kappa_bounds[1].ln());
    let d = |lk: f64| -> Option<f64> {
        evals.fetch_add(1, Ordering::Relaxed);
        let r = fwd.residuals::<f64>(Some(&[lk, p]), &vac).ok()?.rms();
        (r.is_finite() && r > 0.0).then(|| r.ln())
    };
    let target = signal.ln();
    // a first kappa with a model: the bounds' geometric mean (nothing from the paper's
    // injection), stepped down by 10 while the model fails
    let mut lk = 0.5 * (lo + hi);
    let mut ld = None;
    for _ in 0..6 {
        ld = d(lk);
        if ld.is_some() || lk <= lo {
            break;
        }
        lk = (lk - 10f64.ln()).max(lo);
    }
    let mut prev = (lk, ld?);
    let mut best = prev;
    let mut slope = 1.0;
    for _ in 0..6 {
        let (lk0, ld0) = prev;
        if (ld0 - target).abs() < 0.05 {
            break;
        }
        let mut step = ((target - ld0) / slope).clamp(-10.0, 10.0);
        let mut next = None;
        for _ in 0..4 {
            let lk1 = (lk0 + step).clamp(lo, hi);
            if let Some(ld1) = d(lk1) {
                next = Some((lk1, ld1));
                break;
            }
            step /= 2.0;
        }
        let Some((lk1, ld1)) = next else { break };
        if (lk1 - lk0).abs() > 1e-12 {
            let s = (ld1 - ld0) / (lk1 - lk0);
            if s.is_finite() && s > 0.05 {
                slope = s;
            }
        }
        if (ld1 - target).abs() < (best.1 - target).abs() {
            best = (lk1, ld1);
        }
        if (lk1 - lk0).abs() < 1e-9 {
            break;
        }
        prev = (lk1, ld1);
    }
    Some(best.0.exp())
}

/// Data-adapted starts `[kappa, p]`: on the coarse grid [`ADAPTED_P`] of p, the kappa whose
/// model dephases from the vacuum as much as the data do ([`kappa_for_dephasing`]); the
/// [`ADAPTED_RUNS`] with the lowest residual against the data, best first.
fn adapted_starts(plan: &FitPlan, prep: &Prepared, obj: &Objective, signal: f64) -> Vec<[f64; 2]> {
    let fit = &plan.spec.fit;
    let [p0, p1] = fit.p_bounds;
    let mut cands: Vec<(f64, [f64; 2])> = ADAPTED_P
        .par_iter()
        .filter(|&&p| p >= p0 && p <= p1)
        .filter_map(|&p| {
            let k = kappa_for_dephasing(
                &prep.forward,
                &prep.vacuum,
                p,
                signal,
                fit.kappa_bounds,
                &obj.totals.evals,
            )?;
            let rms = obj.rms(&PowerLaw::theta(k, p));
            (rms < optimise::FAIL_COST).then_some((rms, [k, p]))
        })
        .collect();
    cands.sort_by(|a, b| a.0.total_cmp(&b.0));
    cands.into_iter().take(ADAPTED_RUNS).map(|c| c.1).collect()
}

/// For each start, the best power law through the same forward model (a two-coefficient
/// Chebyshev line by LM), as a start `[kappa, p]` the free rate begins at exactly. A start
/// whose line fit fails is kept as it was.
fn line_fits(plan: &FitPlan, obj: &Objective) -> Result<Vec<[f64; 2]>> {
    use crate::inference::model::rates::{Chebyshev, LogSpan};
    let [a_min, a_max] = plan.spec.model.a_span;
    let line = Rate::Chebyshev(Chebyshev {
        n: 2,
        span: LogSpan { a_min, a_max },
    });
    let fwd = Forward {
        rate: line,
        ..obj.fwd.clone()
    };
    let mut lobj = Objective::free(&fwd, obj.data, 2, plan.spec.fit.param_bound, false);
    lobj.adjoint = false;
    let mut p2 = plan.clone();
    p2.rate = line;
    let runs = multistart::from_starts(&plan.starts, |s| {
        optimise::levenberg_marquardt(&lobj, &p2.start_theta(s), plan.spec.fit.lm_iters)
    })?;
    let mut out = Vec::new();
    for (s, run) in runs {
        obj.totals.absorb_run(&run);
        let st = if run.rms_rad < optimise::FAIL_COST {
            plan.start_of_line(run.theta[0], run.theta[1])
        } else {
            s
        };
        if !out.contains(&st) {
            out.push(st);
        }
    }
    Ok(out)
}

/// The first optimiser from each start, in parallel (results and counts in start order).
fn descend(
    plan: &FitPlan,
    obj: &Objective,
    starts: &[[f64; 2]],
    adapted: bool,
) -> Result<Vec<Descent>> {
    let first = plan.method().first();
    let fit = &plan.spec.fit;
    let runs = multistart::from_starts(starts, |s| {
        run_optimiser(obj, first, &plan.start_theta(s), fit)
    })?;
    let mut out = Vec::with_capacity(runs.len());
    for (start, run) in runs {
        obj.record(&run);
        out.push(Descent {
            run,
            start,
            adapted,
        });
    }
    Ok(out)
}

/// The plan's method: its first optimiser from every start (in parallel; results and
/// counts in start order), each later one from the best so far. A power law whose best
/// start stays above `audit.ratio_max` x the vacuum floor is retried from data-adapted
/// starts ([`adapted_starts`]) before the later optimisers.
fn optimise(
    plan: &FitPlan,
    prep: &Prepared,
    obj: &Objective,
    (floor, signal): (f64, f64),
    progress: &dyn Fn(&str),
) -> Result<Optimised> {
    let method = plan.method();
    let fit = &plan.spec.fit;
    let first = method.first();
    progress(&format!(
        "{} from {} starts",
        first.name(),
        plan.starts.len()
    ));
    let line_starts;
    let first_starts: &[[f64; 2]] = if plan.rate.is_free() && fit.line_start {
        progress("the best power law first (Levenberg–Marquardt on the line in ln a)");
        line_starts = line_fits(plan, obj)?;
        &line_starts
    } else {
        &plan.starts
    };
    let mut starts = descend(plan, obj, first_starts, false)?;
    let best_of = |starts: &[Descent]| {
        multistart::best(starts, |d| d.run.rms_rad).ok_or_else(|| Error::msg("no optimiser ran"))
    };
    let mut best = best_of(&starts)?;
    let far = starts[best].run.rms_rad > plan.spec.audit.ratio_max * floor;
    if far && !plan.rate.is_free() && signal > floor {
        progress("the starts stay far above the floor: data-adapted starts (kappa from the measured dephasing, along p)");
        let extra = adapted_starts(plan, prep, obj, signal);
        if !extra.is_empty() {
            progress(&format!(
                "{} from {} data-adapted starts",
                first.name(),
                extra.len()
            ));
            starts.extend(descend(plan, obj, &extra, true)?);
            best = best_of(&starts)?;
        }
    }
    let mut out = Optimised {
        starts,
        polishes: Vec::new(),
        best: Best::Start(best),
    };
    for &stage in method.polish() {
        progress(&format!("{} from the best start", stage.name()));
        let b = out.best();
        let (start, best_rms, adapted) = (b.start, b.run.rms_rad, b.adapted);
        let run = run_optimiser(obj, stage, &b.run.theta, fit)?;
        obj.record(&run);
        if run.rms_rad <= best_rms {
            out.best = Best::Polish(out.polishes.len());
        }
        out.polishes.push(Descent {
            run,
            start,
            adapted,
        });
    }
    Ok(out)
}

/// `(kappa, p)` of parameters, for reports: the power law's own, or a free rate's
/// effective power law over `span`.
fn as_power_law(rate: &Rate, theta: &[f64], span: [f64; 2]) -> (f64, f64) {
    if rate.is_free() {
        effective_power_law(rate, theta, span[0], span[1])
    } else {
        PowerLaw::kappa_p(theta)
    }
}

/// A run as reported (a free rate's `(kappa, p)` over its domain).
fn run_report(plan: &FitPlan, d: &Descent) -> RunReport {
    let rate = plan.rate;
    let r = &d.run;
    let (start_kappa, start_p) = if rate.is_free() {
        (d.start[0], d.start[1])
    } else {
        PowerLaw::kappa_p(&r.theta0)
    };
    let (kappa, p) = as_power_law(&rate, &r.theta, plan.spec.model.a_span);
    RunReport {
        method: r.method.name().into(),
        start_kappa,
        start_p,
        kappa,
        p,
        rms_rad: r.rms_rad,
        iterations: r.iterations,
        evaluations: r.evaluations,
        status: r.status.clone(),
        converged: r.converged,
        adapted: d.adapted,
        theta: r.theta.clone(),
    }
}

/// The fitted point as audited and reported.
struct Fitted<'t> {
    theta: &'t [f64],
    /// Power law: its own; free rate: its effective power law over the swept span.
    kappa: f64,
    p: f64,
    residual: f64,
    converged: bool,
    /// The number of residuals of the fit.
    residuals: usize,
}

/// The audits' outcome.
struct Audit {
    physical: bool,
    floor_at_fit: Option<f64>,
    ratio: f64,
    verdict: &'static str,
    reasons: Vec<String>,
}

/// Physical parameters, the residual against the floor (the vacuum floor, or the model's own
/// error at the fitted point where larger), and the null test: the verdict ([`decide`]).
fn audit(
    plan: &FitPlan,
    prep: &Prepared,
    fit: &Fitted,
    free_rate: Option<&FreeRateReport>,
    (floor, signal): (f64, f64),
    progress: &dyn Fn(&str),
) -> Audit {
    let rate = plan.rate;
    let a = &plan.spec.audit;
    let [pl, ph] = a.p_physical;
    let [tl, th] = physical_range(a);
    let kb = plan.spec.fit.kappa_bounds;
    let mut unphysical = Vec::new();
    if let Some(fr) = free_rate {
        let [a, b] = fr.p_eff_range;
        if !(a >= tl && b <= th) {
            unphysical.push(format!(
                "local exponent p_eff in [{a:.3}, {b:.3}] over the swept span leaves the physical range [{pl}, {ph}] (with its tolerance: [{tl}, {th}])"
            ));
        }
    } else if let Some(why) = p_outside_range(fit.p, a) {
        unphysical.push(why);
    }
    if !rate.is_free() && fit.kappa >= kb[1] / 1.0001 {
        unphysical.push(format!("kappa = {:.3e} at the upper bound", fit.kappa));
    }
    let physical = unphysical.is_empty();
    // The model's own error at the fitted point: the same forward model against the truth of
    // the fitted force (power law, physical fits only). It includes how the trial rate enters
    // (e.g. the shift's cross term), which the vacuum floor cannot see.
    let direct = matches!(plan.entry, Entry::Direct { .. });
    let floor_at_fit = if !rate.is_free() && physical && !direct {
        progress("floor at the fitted point: the model against the truth of the fitted force");
        floor_at(plan, prep, fit).ok()
    } else {
        None
    };
    let d = decide(
        &VerdictInputs {
            signal,
            floor,
            floor_at_fit,
            residual: fit.residual,
            converged: fit.converged,
            unphysical,
            noise: plan.free_noise.map(|nz| NoiseFloor {
                sigma: nz.sigma,
                n: fit.residuals,
            }),
        },
        a,
    );
    Audit {
        physical,
        floor_at_fit,
        ratio: d.ratio,
        verdict: d.verdict,
        reasons: d.reasons,
    }
}

/// RMS of the forward model at the fitted power law against the truth synthesised with
/// that drag.
fn floor_at(plan: &FitPlan, prep: &Prepared, fit: &Fitted) -> Result<f64> {
    let law = law_with(&prep.sys, fit.kappa, fit.p, 0.0);
    let data = &plan.spec.data;
    let truth = Truth::solve(&prep.sys, &law, prep.forward.t_end, data.rtol)?;
    let hist = sample(
        &truth,
        prep.forward.t_end,
        data.dt_isco * prep.sys.t_isco,
        "truth at the fit",
    )?;
    let d = data_fn(&hist);
    Ok(prep.forward.residuals::<f64>(Some(fit.theta), &d)?.rms())
}

/// The likelihood mode's fit ([`crate::inference::analysis::noisy`]) as a fit report.
fn noisy_report(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &crate::inference::config::plan::LikelihoodPlan,
    floors: (f64, f64),
    progress: &dyn Fn(&str),
    t0: Instant,
) -> Result<FitReport> {
    let data = crate::inference::analysis::noisy::samples(&prep.data, lp, plan.t_end)?;
    let o = crate::inference::analysis::auto_arm::fit(plan, prep, lp, &data, progress)?;
    let (kerr, perr) = match prep.injection {
        Some(inj) if inj.kappa > 0.0 && inj.force.is_none() => {
            (Some(o.kappa / inj.kappa - 1.0), Some(o.p / inj.p - 1.0))
        }
        _ => (None, None),
    };
    let run_of = |r: &crate::inference::analysis::noisy::StartRun| RunReport {
        method: "lm (joint)".into(),
        start_kappa: r.start[0],
        start_p: r.start[1],
        kappa: r.fit.full[0].exp(),
        p: r.fit.full[1],
        rms_rad: r.fit.rms_rad,
        iterations: r.fit.run.iterations,
        evaluations: r.fit.evals + r.fit.jacobians,
        status: r.fit.run.status.clone(),
        converged: r.fit.run.converged,
        adapted: false,
        // every parameter (internal form); accel only where it is in the model
        theta: crate::inference::model::likelihood::Param::ALL
            .iter()
            .filter(|p| {
                crate::inference::analysis::noisy::reported(**p, &r.fit.free, r.fit.full[p.index()])
            })
            .map(|p| r.fit.full[p.index()])
            .collect(),
    };
    Ok(FitReport {
        spec: plan.name().into(),
        data_source: prep.data.source.clone(),
        // model.arm = "auto": the chosen rung's arm, window and entry
        arm: o.report.arm_choice.as_ref().map_or_else(
            || plan.arm_label().to_string(),
            |c| c.chosen.split('@').next().unwrap_or_default().to_string(),
        ),
        window: o
            .report
            .arm_choice
            .as_ref()
            .map_or_else(|| plan.spec.model.window.clone(), |c| c.window.clone()),
        entry: match &o.report.arm_choice {
            Some(c) if c.window == "direct" => "direct".into(),
            _ => plan.entry.name().into(),
        },
        rate: plan.rate.kind().into(),
        method: "lm (joint likelihood)".into(),
        kappa: o.kappa,
        p: o.p,
        residual_rms_rad: o.residual_rms_rad,
        floor_rms_rad: floors.0,
        floor_at_fit_rms_rad: None,
        signal_rms_rad: floors.1,
        ratio: o.residual_rms_rad / floors.0,
        physical: o.physical,
        converged: o.converged,
        verdict: o.verdict.into(),
        reasons: o.reasons,
        injection: prep.injection,
        kappa_rel_err: kerr,
        p_rel_err: perr,
        residuals: o.samples,
        evaluations: o.evaluations,
        gradient_evaluations: o.jacobians,
        failed_evaluations: 0,
        last_failure: None,
        wall_s: t0.elapsed().as_secs_f64(),
        wall_truth_s: prep.wall_truth_s,
        starts: o.runs.iter().map(run_of).collect(),
        polish: None,
        theta: o.theta,
        free_rate: None,
        likelihood: Some(o.report),
        series: Some(o.series),
    })
}

/// Fit the plan's rate to the prepared data, and audit it: the floors, the optimisers from
/// the starts, a free rate's recovered rate, the audits and the report.
pub fn fit_and_audit(
    plan: &FitPlan,
    prep: &Prepared,
    progress: &dyn Fn(&str),
) -> Result<FitReport> {
    let t0 = Instant::now();
    let data = data_fn(&prep.data);
    progress("floor: the vacuum model against the vacuum truth");
    let floors = vacuum_floor_and_signal(prep, &data)?;
    if let Some(lp) = &plan.likelihood {
        return noisy_report(plan, prep, lp, floors, progress, t0);
    }
    let mut obj = objective(plan, &prep.forward, &data);
    obj.prior = weight_prior(
        plan,
        &prep.forward,
        &data,
        floors.0,
        plan.spec.model.weight_prior.tau(),
    )?;
    let mut found = optimise(plan, prep, &obj, floors, progress)?;
    let evidence = evidence_refits(plan, &mut obj, floors.0, &mut found, progress)?;
    let best = &found.best().run;
    let theta = best.theta.clone();
    let rate = plan.rate;
    let free_rate = if rate.is_free() {
        progress("the recovered rate, its credible band, and the gradient's cost");
        let first_start = plan.start_theta(plan.starts[0]);
        let mut f = free_rate_report(plan, prep, &obj, &theta, &first_start, floors.0)?;
        f.evidence = evidence;
        if !plan.spec.model.scan.is_empty() {
            let (rms, conv) = (best.rms_rad, best.converged);
            f.model_choice = Some(model_scan(
                plan,
                prep,
                &data,
                floors,
                &f,
                (rms, conv),
                progress,
            )?);
        }
        Some(f)
    } else {
        None
    };
    let span = free_rate
        .as_ref()
        .map_or(plan.spec.model.a_span, |f| f.swept_a);
    let (kappa, p) = as_power_law(&rate, &theta, span);
    let fitted = Fitted {
        theta: &theta,
        kappa,
        p,
        residual: best.rms_rad,
        converged: best.converged,
        residuals: best.residuals,
    };
    let audit = audit(plan, prep, &fitted, free_rate.as_ref(), floors, progress);
    let (kerr, perr) = match prep.injection {
        Some(inj) if inj.kappa > 0.0 && inj.force.is_none() => {
            (Some(kappa / inj.kappa - 1.0), Some(p / inj.p - 1.0))
        }
        _ => (None, None),
    };
    let totals = &obj.totals;
    let report = FitReport {
        spec: plan.name().into(),
        data_source: prep.data.source.clone(),
        arm: plan.arm_label().into(),
        window: plan.spec.model.window.clone(),
        entry: plan.entry.name().into(),
        rate: rate.kind().into(),
        method: plan.method().to_string(),
        kappa,
        p,
        residual_rms_rad: best.rms_rad,
        floor_rms_rad: floors.0,
        floor_at_fit_rms_rad: audit.floor_at_fit,
        signal_rms_rad: floors.1,
        ratio: audit.ratio,
        physical: audit.physical,
        converged: best.converged,
        verdict: audit.verdict.into(),
        reasons: audit.reasons,
        injection: prep.injection,
        kappa_rel_err: kerr,
        p_rel_err: perr,
        residuals: best.residuals,
        evaluations: totals.evals.load(Ordering::Relaxed),
        gradient_evaluations: totals.grad_evals.load(Ordering::Relaxed),
        failed_evaluations: totals.failures.load(Ordering::Relaxed),
        last_failure: totals.last_failure.lock().unwrap().clone(),
        wall_s: t0.elapsed().as_secs_f64(),
        wall_truth_s: prep.wall_truth_s,
        starts: found.starts.iter().map(|d| run_report(plan, d)).collect(),
        polish: found.polishes.last().map(|d| run_report(plan, d)),
        theta,
        free_rate,
        likelihood: None,
        series: None,
    };
    Ok(report)
}

/// Run one optimiser from theta0 with the spec's iteration limit for it.
fn run_optimiser(
    obj: &Objective,
    method: Optimiser,
    theta0: &[f64],
    fit: &FitOptions,
) -> Result<Run> {
    match method {
        Optimiser::NelderMead => optimise::nelder_mead(obj, theta0, fit.nm_iters),
        Optimiser::Lbfgs => optimise::lbfgs(obj, theta0, fit.lbfgs_iters),
        Optimiser::GradientDescent => optimise::gradient_descent(obj, theta0, fit.gd_iters),
        Optimiser::Lm => optimise::levenberg_marquardt_tol(obj, theta0, fit.lm_iters, fit.lm_ftol),
    }
}

/// The evidence's re-fits: the output-weight prior's `tau` from [`evidence_alpha`] at the
/// fit, the plan's last optimiser from there under it, until `tau` moves by less than 10%
/// (at most [`EVIDENCE_REFITS`]); each re-fit is a polish of `found`, and the last is best.
fn evidence_refits(
    plan: &FitPlan,
    obj: &mut Objective,
    floor: f64,
    found: &mut Optimised,
    progress: &dyn Fn(&str),
) -> Result<Option<EvidenceReport>> {
    if plan.spec.model.weight_prior != crate::inference::config::schema::WeightPriorSpec::Evidence {
        return Ok(None);
    }
    let groups = obj.fwd.rate.prior_groups();
    let n_output = groups
        .iter()
        .filter(|g| **g == crate::inference::model::rates::PriorGroup::Output)
        .count();
    if n_output == 0 {
        return Ok(None);
    }
    let s = plan.free_noise.map_or(floor, |n| n.sigma).max(1e-300);
    let mut tau = plan.spec.model.weight_prior.tau();
    let mut history = vec![tau];
    let stage = *plan
        .method()
        .polish()
        .last()
        .unwrap_or(&plan.method().first());
    let mut converged = false;
    let mut gamma = n_output as f64;
    for _ in 0..EVIDENCE_REFITS {
        let b = found.best();
        let (theta, start, adapted) = (b.run.theta.clone(), b.start, b.adapted);
        let prior = obj
            .prior
            .clone()
            .ok_or_else(|| Error::msg("the evidence needs a weight prior"))?;
        let (r, jac) = obj.jacobian(&theta)?;
        let (alpha, g) = evidence_alpha((&r, &jac), &prior, &groups, &theta, s, 1.0 / (tau * tau));
        gamma = g;
        let next = 1.0 / alpha.sqrt();
        if (next / tau).ln().abs() < 0.1f64.ln_1p() {
            converged = true;
            break;
        }
        tau = next;
        history.push(tau);
        progress(&format!(
            "the evidence: tau = {tau:.3e} ({g:.2} of {n_output} output weights determined), re-fit"
        ));
        // the output weights' prior at the new tau (the rest of the prior is unchanged)
        let mut prior = prior;
        for (w, g) in prior.w.iter_mut().zip(&groups) {
            if *g == crate::inference::model::rates::PriorGroup::Output {
                *w = (s / tau).powi(2);
            }
        }
        obj.prior = Some(prior);
        let run = run_optimiser(obj, stage, &theta, &plan.spec.fit)?;
        obj.record(&run);
        found.polishes.push(Descent {
            run,
            start,
            adapted,
        });
        found.best = Best::Polish(found.polishes.len() - 1);
    }
    Ok(Some(EvidenceReport {
        tau,
        gamma,
        n_output,
        tau_history: history,
        converged,
    }))
}

/// Fit every size of `model.scan` (and the spec's own, already fitted as `own`) by the
/// spec's method and rank them by the BIC.
fn model_scan(
    plan: &FitPlan,
    prep: &Prepared,
    data: &DataFn<'_>,
    floors: (f64, f64),
    own: &FreeRateReport,
    (own_rms, own_converged): (f64, bool),
    progress: &dyn Fn(&str),
) -> Result<ModelChoice> {
    let mut sizes = plan.spec.model.scan.clone();
    let own_size = plan.rate.size();
    sizes.retain(|&k| k != own_size);
    sizes.sort_unstable();
    sizes.dedup();
    let mut rows = vec![ScanRow {
        size: own_size,
        n_params: own.n_params,
        residual_rms_rad: own_rms,
        bic: own.bic,
        converged: own_converged,
        max_abs_ratio_err_inner: own.max_abs_ratio_err_inner,
    }];
    for k in sizes {
        progress(&format!("model choice: size {k}"));
        let mut p2 = plan.clone();
        p2.rate = plan.rate.with_size(k);
        let fwd = Forward {
            rate: p2.rate,
            ..prep.forward.clone()
        };
        let mut obj = objective(&p2, &fwd, data);
        obj.prior = weight_prior(&p2, &fwd, data, floors.0, p2.spec.model.weight_prior.tau())?;
        let mut found = optimise(&p2, prep, &obj, floors, &|_| {})?;
        evidence_refits(&p2, &mut obj, floors.0, &mut found, &|_| {})?;
        let run = &found.best().run;
        let r = fwd.residuals::<f64>(Some(&run.theta), data)?;
        let rss: f64 = r.r.iter().map(|x| x * x).sum();
        let np = p2.rate.n_params();
        let inner = prep
            .injection
            .filter(|i| i.kappa > 0.0 && i.force.is_none())
            .map(|j| {
                let [a0, a1] = own.swept_a;
                let (l0, l1) = (a0.ln(), a1.ln());
                (10..90)
                    .map(|i| {
                        let a = (l0 + (l1 - l0) * i as f64 / 99.0).exp();
                        let e = p2.rate.edot(&run.theta, a);
                        (e / (-j.kappa * a.powf(-(j.p + 1.0))) - 1.0).abs()
                    })
                    .fold(0.0, f64::max)
            });
        rows.push(ScanRow {
            size: k,
            n_params: np,
            residual_rms_rad: run.rms_rad,
            bic: information_criterion(rss, r.r.len(), np, residual_scale(&p2, floors.0).0),
            converged: run.converged,
            max_abs_ratio_err_inner: inner,
        });
    }
    rows.sort_by_key(|r| r.size);
    let preferred = rows
        .iter()
        .min_by(|a, b| a.bic.total_cmp(&b.bic))
        .map_or(own_size, |r| r.size);
    Ok(ModelChoice {
        criterion: "BIC".into(),
        rows,
        preferred,
    })
}
