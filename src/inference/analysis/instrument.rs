//! The instrument (SPEC 5): from a fit spec and a phase history to a fitted secular rate,
//! its forward-model floor, the audits and a verdict; and the residual landscape. A free
//! rate (Chebyshev or MLP log-rate) also gets its recovered rate tabulated over the swept
//! span against the injection, its local exponent audited, and its gradient's cost timed.

use crate::error::{Error, Result};
use crate::inference::analysis::prepare::{data_fn, sample, Prepared};
use crate::inference::analysis::verdict::{
    decide, p_outside_range, physical_range, NoiseFloor, VerdictInputs,
};
use crate::inference::config::plan::{FitPlan, Injection};
use crate::inference::config::schema::FitOptions;
use crate::inference::data::history::PhaseHistory;
use crate::inference::model::forward::MAX_FORWARD_PARAMS;
use crate::inference::model::forward::{law_with, DataFn, Entry, Forward};
use crate::inference::model::rates::{PowerLaw, Rate, RateModel, PAPER_KAPPA};
use crate::inference::solve::optimise::Optimiser;
use crate::inference::solve::optimise::{self, Objective, Run};
use crate::inference::solve::{lm, multistart};
use crate::inference::stats::linalg::{covariance_of_normal, laplace_covariance, normal_matrix};
use crate::inference::stats::special::normal_quantile;
use crate::integrators::truth::Truth;
use crate::physics::real::Dual64;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// One optimiser run as reported: its start and result as `(kappa, p)` (a free rate: its
/// start's initial power law, and its effective power law over the rate's domain), and the
/// parameters themselves.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub method: String,
    pub start_kappa: f64,
    pub start_p: f64,
    pub kappa: f64,
    pub p: f64,
    pub rms_rad: f64,
    pub iterations: u64,
    /// This run's own cost and gradient evaluations.
    pub evaluations: u64,
    pub status: String,
    /// Whether the run stopped by its own convergence test (not at its iteration limit).
    pub converged: bool,
    /// A data-adapted start (the retry when the given starts stay far above the floor).
    pub adapted: bool,
    /// The final parameters (internal parameterisation).
    pub theta: Vec<f64>,
}

/// Result of a fit: what the user reads and what the JSON holds.
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub spec: String,
    pub data_source: String,
    pub arm: String,
    pub window: String,
    pub entry: String,
    pub rate: String,
    pub method: String,
    pub kappa: f64,
    pub p: f64,
    pub residual_rms_rad: f64,
    /// The same forward model (vacuum) against the vacuum truth.
    pub floor_rms_rad: f64,
    /// The same model at the fitted parameters against the truth of the fitted force (power
    /// law, physical fits): the floor the residual is audited against when larger.
    pub floor_at_fit_rms_rad: Option<f64>,
    /// The vacuum model against the data: how much the data depart from the vacuum.
    pub signal_rms_rad: f64,
    pub ratio: f64,
    pub physical: bool,
    /// Whether the best run converged (not stopped at its iteration limit).
    pub converged: bool,
    pub verdict: String,
    pub reasons: Vec<String>,
    pub injection: Option<Injection>,
    pub kappa_rel_err: Option<f64>,
    pub p_rel_err: Option<f64>,
    /// Residuals of the fitted model (its unmasked window endpoints); the key `windows` is
    /// kept for the shipped JSON.
    #[serde(rename = "windows")]
    pub residuals: usize,
    /// Cost evaluations and gradient evaluations in all: the runs' own counts (which add
    /// up to `evaluations + gradient_evaluations`) plus, for a free rate, the gradients
    /// timed for its cost.
    pub evaluations: u64,
    pub gradient_evaluations: u64,
    pub failed_evaluations: u64,
    pub last_failure: Option<String>,
    pub wall_s: f64,
    pub wall_truth_s: f64,
    pub starts: Vec<RunReport>,
    pub polish: Option<RunReport>,
    /// The fitted parameters (internal parameterisation; power law: (ln kappa, p)).
    pub theta: Vec<f64>,
    /// Free rates: the recovered rate over the swept span, and the gradient's cost.
    pub free_rate: Option<FreeRateReport>,
    /// The likelihood mode (noise, free vacuum parameters): estimates with errors, the
    /// correlation matrix, chi^2/dof, the likelihood ratio against the vacuum-only fit.
    #[serde(flatten)]
    pub likelihood: Option<crate::inference::analysis::noisy::LikelihoodReport>,
    /// The likelihood fits' residuals at every sample (for plots; not in the JSON).
    #[serde(skip)]
    pub series: Option<crate::inference::analysis::noisy::ResidualSeries>,
}

/// One row of the recovered-rate table.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RateRow {
    pub a: f64,
    pub edot: f64,
    /// The injected drag's rate `-kappa a^-(p+1)` (None where the data are not synthesised).
    pub edot_injected: Option<f64>,
    /// `edot / edot_injected` (None where the injection is unknown or zero).
    pub ratio: Option<f64>,
    /// The credible band's ends (`edot_lo <= edot <= edot_hi`; see [`Band`]).
    pub edot_lo: f64,
    pub edot_hi: f64,
}

/// The recovered rate's credible band: the Laplace approximation about the fit. The
/// parameters' covariance is `s^2 (J^T J + W)^-1` (`J` the exact Jacobian of the residuals,
/// `W` the weight prior's), mapped to `ln(-Edot(a))` by its gradient; the band is
/// `Edot exp(-+ z sd)`, `z` the normal quantile of `level`.
#[derive(Clone, Debug, Serialize)]
pub struct Band {
    pub level: f64,
    /// The residual scale `s` (rad) and where it comes from.
    pub scale_rad: f64,
    pub scale_from: String,
    /// Curvature directions below 1e-12 of the largest, left out (unconstrained).
    pub unconstrained_directions: usize,
    /// Fraction of the table rows over the central 80% of the swept span whose injected
    /// rate lies inside the band (where the injection is known).
    pub covers_injection_inner: Option<f64>,
}

/// One size of a free rate's model-choice scan.
#[derive(Clone, Debug, Serialize)]
pub struct ScanRow {
    /// Chebyshev coefficients or MLP hidden units.
    pub size: usize,
    pub n_params: usize,
    pub residual_rms_rad: f64,
    /// Bayesian information criterion (lower is preferred): `RSS / s^2 + k ln n`, `s` the
    /// residual scale ([`residual_scale`]).
    pub bic: f64,
    pub converged: bool,
    /// Max |recovered / injected - 1| over the central 80% of the swept span (where known).
    pub max_abs_ratio_err_inner: Option<f64>,
}

/// The model-choice scan: every size fitted by the spec's method, ranked by the BIC.
#[derive(Clone, Debug, Serialize)]
pub struct ModelChoice {
    pub criterion: String,
    pub rows: Vec<ScanRow>,
    /// The size the criterion prefers.
    pub preferred: usize,
}

/// The recovered free rate and what it cost.
#[derive(Clone, Debug, Serialize)]
pub struct FreeRateReport {
    pub family: String,
    pub n_params: usize,
    /// Separations the fitted model sweeps (its window endpoints).
    pub swept_a: [f64; 2],
    /// The rate's own domain.
    pub a_span: [f64; 2],
    /// Max |ratio - 1| over the swept span (where the injection is known and nonzero).
    pub max_abs_ratio_err: Option<f64>,
    /// The same over the central 80% of the swept span in ln a (the ends, the first and
    /// last orbits, carry the least phase leverage).
    pub max_abs_ratio_err_inner: Option<f64>,
    /// Local exponent `p_eff = -dln(-Edot)/dln a - 1` over the swept span: [min, max].
    pub p_eff_range: [f64; 2],
    /// Max `|Edot| / (3e-8 a^-2)` over the swept span (the paper's injection as the unit).
    pub max_rate_over_paper: f64,
    /// Gradient mode used: `forward(N)` or `adjoint`.
    pub gradient: String,
    /// Median wall time of one forward model (f64) and one gradient, and their ratio.
    pub forward_wall_s: f64,
    pub gradient_wall_s: f64,
    pub gradient_cost_ratio: f64,
    /// The other mode's cost ratio where both apply (forward-mode AD up to 6 parameters).
    pub alt_gradient: Option<(String, f64)>,
    /// Median wall time of the full residual Jacobian (LM's forward-mode passes, in
    /// parallel) and its ratio to one forward model.
    pub jacobian_wall_s: f64,
    pub jacobian_cost_ratio: f64,
    /// The fit's Bayesian information criterion (see [`ScanRow::bic`]).
    pub bic: f64,
    pub band: Band,
    /// The model-choice scan (`model.scan`), if asked for.
    pub model_choice: Option<ModelChoice>,
    /// The output-weight prior chosen by the evidence (`model.weight_prior = "evidence"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evidence: Option<EvidenceReport>,
    pub table: Vec<RateRow>,
    /// Where the table was written (set by the CLI).
    pub table_path: Option<String>,
}

impl FreeRateReport {
    /// CSV `a,edot,edot_lo,edot_hi,edot_injected,ratio` (empty fields where unknown; the
    /// band at the level in the JSON report, 90% by default).
    pub fn to_csv(&self) -> String {
        let mut s = String::from("a,edot,edot_lo,edot_hi,edot_injected,ratio\n");
        let o = |x: Option<f64>| x.map(|v| format!("{v:.10e}")).unwrap_or_default();
        for r in &self.table {
            s.push_str(&format!(
                "{:.10e},{:.10e},{:.10e},{:.10e},{},{}\n",
                r.a,
                r.edot,
                r.edot_lo,
                r.edot_hi,
                o(r.edot_injected),
                o(r.ratio)
            ));
        }
        s
    }
}

/// Median wall time of `f` over `n` runs (s).
fn median_wall(n: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[n / 2]
}

/// The rate table, audits and cost of a fitted free rate.
fn free_rate_report(
    plan: &FitPlan,
    prep: &Prepared,
    obj: &Objective,
    theta: &[f64],
    start: &[f64],
    floor: f64,
) -> Result<FreeRateReport> {
    let fwd = &prep.forward;
    let rate = fwd.rate;
    let data = data_fn(&prep.data);
    let ch = fwd.chain::<f64>(Some(theta))?;
    let a_end: Vec<f64> =
        ch.z.iter()
            .map(crate::physics::system::semi_major)
            .collect();
    // within the rate's own domain (outside it a free rate is held constant)
    let [d0, d1] = plan.spec.model.a_span;
    let lo = a_end.iter().copied().fold(f64::INFINITY, f64::min).max(d0);
    let hi = a_end.iter().copied().fold(0.0, f64::max).min(d1);
    let inj = prep.injection.filter(|i| i.kappa > 0.0);
    let known = prep.injection.is_some();
    // the Laplace covariance of theta
    let np = rate.n_params();
    let (r, jac) = obj.jacobian(theta)?;
    let rss: f64 = r.iter().map(|x| x * x).sum();
    let nres = r.len();
    let (scale, scale_from) = residual_scale(plan, floor);
    let (cov, dropped) = laplace_covariance(&jac, obj.prior.as_ref().map(|p| &p.w[..]), np, scale);
    let bic = information_criterion(rss, nres, np, scale);
    let level = BAND_LEVEL;
    let z = normal_quantile(0.5 + 0.5 * level);
    let n = 100;
    let mut table = Vec::with_capacity(n);
    let (mut pmin, mut pmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut worst: Option<f64> = None;
    let mut worst_inner: Option<f64> = None;
    let mut max_paper: f64 = 0.0;
    let (mut inside, mut counted) = (0usize, 0usize);
    let mut grad = vec![0.0; np];
    for i in 0..n {
        let a = (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / (n - 1) as f64).exp();
        let e = rate.edot_grad(theta, a, &mut grad);
        // sd of ln(-Edot): d ln(-Edot) / d theta = grad / e
        let mut var = 0.0;
        for p in 0..np {
            for q in 0..np {
                var += grad[p] / e * cov[(p, q)] * grad[q] / e;
            }
        }
        let sd = var.max(0.0).sqrt();
        let (elo, ehi) = (e * (z * sd).exp(), e * (-z * sd).exp());
        let td: Vec<Dual64> = theta.iter().map(|&x| Dual64::from(x)).collect();
        let ed = rate.edot(&td, Dual64::new(a, 1.0));
        let p_eff = -a * ed.eps / ed.re - 1.0;
        pmin = pmin.min(p_eff);
        pmax = pmax.max(p_eff);
        max_paper = max_paper.max(e.abs() / (PAPER_KAPPA * a.powi(-2)));
        let ei = match (inj, known) {
            (Some(j), _) => Some(-j.kappa * a.powf(-(j.p + 1.0))),
            (None, true) => Some(0.0),
            _ => None,
        };
        let ratio = inj.map(|_| e / ei.unwrap());
        let central = (10..n - 10).contains(&i);
        if let Some(r) = ratio {
            worst = Some(worst.unwrap_or(0.0).max((r - 1.0).abs()));
            if central {
                worst_inner = Some(worst_inner.unwrap_or(0.0).max((r - 1.0).abs()));
            }
        }
        if let (Some(x), true, true) = (ei, central, inj.is_some()) {
            counted += 1;
            if x >= elo && x <= ehi {
                inside += 1;
            }
        }
        table.push(RateRow {
            a,
            edot: e,
            edot_injected: ei,
            ratio,
            edot_lo: elo,
            edot_hi: ehi,
        });
    }
    let band = Band {
        level,
        scale_rad: scale,
        scale_from,
        unconstrained_directions: dropped,
        covers_injection_inner: (counted > 0).then(|| inside as f64 / counted as f64),
    };
    // cost: one forward model against one gradient, at the start
    let reps = 3;
    let fwd_s = median_wall(reps, || {
        let _ = fwd.residuals::<f64>(Some(start), &data);
    });
    let grad_s = median_wall(reps, || {
        let _ = obj.ms_and_grad(start);
    });
    let jac_s = median_wall(reps, || {
        let _ = obj.jacobian(start);
    });
    let mode = if obj.adjoint {
        "adjoint".to_string()
    } else {
        format!("forward({np})")
    };
    let alt = if obj.adjoint && np <= MAX_FORWARD_PARAMS {
        let s = median_wall(reps, || {
            let _ = obj.forward_grad(start);
        });
        Some((format!("forward({np})"), s / fwd_s))
    } else if !obj.adjoint {
        let s = median_wall(reps, || {
            let _ = fwd.adjoint_ms_grad(start, &data);
        });
        Some(("adjoint".to_string(), s / fwd_s))
    } else {
        None
    };
    Ok(FreeRateReport {
        family: rate.kind().into(),
        n_params: np,
        swept_a: [lo, hi],
        a_span: plan.spec.model.a_span,
        max_abs_ratio_err: worst,
        max_abs_ratio_err_inner: worst_inner,
        p_eff_range: [pmin, pmax],
        max_rate_over_paper: max_paper,
        gradient: mode,
        forward_wall_s: fwd_s,
        gradient_wall_s: grad_s,
        gradient_cost_ratio: grad_s / fwd_s,
        alt_gradient: alt,
        jacobian_wall_s: jac_s,
        jacobian_cost_ratio: jac_s / fwd_s,
        bic,
        band,
        model_choice: None,
        evidence: None,
        table,
        table_path: None,
    })
}

/// The credible band's level.
pub const BAND_LEVEL: f64 = 0.9;

/// The residual scale of a free-rate fit's band and information criterion, and where it
/// comes from: the known noise sigma, else the vacuum floor (the forward model's own error
/// against the vacuum truth: on noiseless data, differences below it are not evidence).
pub fn residual_scale(plan: &FitPlan, floor: f64) -> (f64, String) {
    match plan.free_noise {
        Some(nz) => (nz.sigma, "the known noise sigma".into()),
        None => (
            floor.max(1e-300),
            "the vacuum floor: noiseless data, the model's own error as the noise".into(),
        ),
    }
}

/// The BIC of a least-squares fit at residual scale `s`: `RSS / s^2 + k ln n`.
pub fn information_criterion(rss: f64, n: usize, k: usize, s: f64) -> f64 {
    rss / (s * s) + k as f64 * (n.max(1) as f64).ln()
}

/// Effective power law `(kappa, p)` of a rate: least squares of `ln(-Edot)` on `ln a`
/// over `[a0, a1]`.
pub fn effective_power_law(rate: &Rate, theta: &[f64], a0: f64, a1: f64) -> (f64, f64) {
    let n = 64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let x = a0.ln() + (a1.ln() - a0.ln()) * i as f64 / (n - 1) as f64;
        let y = (-rate.edot(theta, x.exp())).ln();
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let nf = n as f64;
    let slope = (nf * sxy - sx * sy) / (nf * sxx - sx * sx);
    let icpt = (sy - slope * sx) / nf;
    (icpt.exp(), -slope - 1.0)
}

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
fn objective<'a>(plan: &FitPlan, fwd: &'a Forward, data: &'a DataFn<'a>) -> Objective<'a> {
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
    let o = crate::inference::analysis::noisy::fit(plan, prep, lp, progress)?;
    let (kerr, perr) = match prep.injection {
        Some(inj) if inj.kappa > 0.0 => (Some(o.kappa / inj.kappa - 1.0), Some(o.p / inj.p - 1.0)),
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
        theta: r.fit.full.to_vec(),
    };
    Ok(FitReport {
        spec: plan.name().into(),
        data_source: prep.data.source.clone(),
        arm: plan.arm_label().into(),
        window: plan.spec.model.window.clone(),
        entry: plan.entry.name().into(),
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

/// The weight prior of the plan's rate ([`Rate::prior_groups`]): the MLP's output weights
/// `N(0, tau_v^2)` and its input weights and biases `N(theta_start, model.input_prior^2)`,
/// as `w_k = s^2 / tau_k^2` against the residual scale `s`, the known noise sigma or else
/// the vacuum floor (the model's own error, the noise level of noiseless data).
fn weight_prior(
    plan: &FitPlan,
    fwd: &Forward,
    data: &DataFn<'_>,
    floor: f64,
    tau_v: f64,
) -> Result<Option<lm::WeightPrior>> {
    use crate::inference::model::rates::PriorGroup;
    let tau_in = plan.spec.model.input_prior;
    let groups = fwd.rate.prior_groups();
    let s = plan.free_noise.map_or(floor, |n| n.sigma).max(1e-300);
    let prec = |tau: f64| if tau > 0.0 { (s / tau).powi(2) } else { 0.0 };
    let w: Vec<f64> = groups
        .iter()
        .map(|g| match g {
            PriorGroup::Free => 0.0,
            PriorGroup::Input => prec(tau_in),
            PriorGroup::Output => prec(tau_v),
        })
        .collect();
    if w.iter().all(|&x| x == 0.0) {
        return Ok(None);
    }
    // the anchors: the seeded draw of the first start (the same for every start)
    let anchor = plan.start_theta(plan.starts[0]);
    let mean = groups
        .iter()
        .zip(&anchor)
        .map(|(g, &a)| if *g == PriorGroup::Input { a } else { 0.0 })
        .collect();
    let n_res = fwd.residuals::<f64>(None, data)?.r.len();
    Ok(Some(lm::WeightPrior { w, mean, n_res }))
}

/// Most re-fits of the evidence's fixed point on the output-weight prior.
pub const EVIDENCE_REFITS: usize = 6;

/// The output-weight prior chosen by the Laplace evidence (`model.weight_prior =
/// "evidence"`).
#[derive(Clone, Debug, Serialize)]
pub struct EvidenceReport {
    /// The chosen `tau` of `v_j ~ N(0, tau^2)`.
    pub tau: f64,
    /// The number of output weights the data determine, `gamma = sum_j (1 - alpha
    /// Sigma_jj)` (`alpha = 1 / tau^2`, `Sigma` the posterior covariance).
    pub gamma: f64,
    pub n_output: usize,
    /// `tau` after each re-fit (the first: the spec's start).
    pub tau_history: Vec<f64>,
    /// The last update moved `tau` by less than 10%.
    pub converged: bool,
}

/// MacKay's fixed point for the output weights' prior precision on the fit's local
/// linear model `r(theta) ~ r0 + J (theta - theta0)` (exact for a linear model): alternate
/// the linear model's MAP `theta(alpha)` with `alpha <- gamma / sum v_j^2`, `gamma = sum_j
/// (1 - alpha Sigma_jj)`, `Sigma = s^2 (J^T J + W)^-1`, to the evidence's stationary point.
/// Returns `(alpha, gamma)`.
fn evidence_alpha(
    (r0, jac): (&[f64], &[Vec<f64>]),
    prior: &lm::WeightPrior,
    groups: &[crate::inference::model::rates::PriorGroup],
    theta0: &[f64],
    s: f64,
    alpha0: f64,
) -> (f64, f64) {
    use crate::inference::model::rates::PriorGroup;
    let np = theta0.len();
    let out: Vec<usize> = (0..np)
        .filter(|&k| groups[k] == PriorGroup::Output)
        .collect();
    // J^T r0
    let mut jtr = vec![0.0; np];
    for (row, r) in jac.iter().zip(r0) {
        for k in 0..np {
            jtr[k] += row[k] * r;
        }
    }
    let jtj = normal_matrix(jac, np);
    let (mut alpha, mut gamma) = (alpha0, out.len() as f64);
    for _ in 0..500 {
        let mut w = prior.w.clone();
        for &k in &out {
            w[k] = alpha * s * s;
        }
        // (J^T J + W)^-1, and the Gauss–Newton MAP of the penalised local model
        let (cov, _) = covariance_of_normal(&jtj, Some(&w), 1.0);
        let g: Vec<f64> = (0..np)
            .map(|k| {
                let m = if groups[k] == PriorGroup::Output {
                    0.0
                } else {
                    prior.mean[k]
                };
                jtr[k] + w[k] * (theta0[k] - m)
            })
            .collect();
        let th: Vec<f64> = (0..np)
            .map(|p| theta0[p] - (0..np).map(|q| cov[(p, q)] * g[q]).sum::<f64>())
            .collect();
        let v2: f64 = out.iter().map(|&k| th[k] * th[k]).sum();
        gamma = out
            .iter()
            .map(|&k| 1.0 - alpha * s * s * cov[(k, k)])
            .sum::<f64>()
            .max(0.0);
        if gamma <= 1e-9 * out.len() as f64 {
            // the data see no output weight at all (a null: the rate is ~0, and so are its
            // derivatives): the evidence is flat in alpha, which stays where it is
            break;
        }
        let next = (gamma / v2.max(1e-300)).clamp(1e-6, 1e12);
        let done = (next / alpha).ln().abs() < 1e-9;
        alpha = next;
        if done {
            break;
        }
    }
    (alpha, gamma)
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
        let inner = prep.injection.filter(|i| i.kappa > 0.0).map(|j| {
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
        Some(inj) if inj.kappa > 0.0 => (Some(kappa / inj.kappa - 1.0), Some(p / inj.p - 1.0)),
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

/// RMS residual over a (kappa, p) grid: `rms[ip][ik]`.
#[derive(Clone, Debug, Serialize)]
pub struct Landscape {
    pub kappa: Vec<f64>,
    pub p: Vec<f64>,
    pub rms: Vec<Vec<f64>>,
}

impl Landscape {
    /// CSV with header `kappa,p,rms_rad,status`.
    pub fn to_csv(&self) -> String {
        // a grid point where the model lost the orbit has no RMS: an empty field and the
        // status `lost`, never a NaN in the numbers
        let mut s = String::from("kappa,p,rms_rad,status\n");
        for (ip, p) in self.p.iter().enumerate() {
            for (ik, k) in self.kappa.iter().enumerate() {
                let r = self.rms[ip][ik];
                if r.is_finite() {
                    s.push_str(&format!("{k:e},{p},{r:e},ok\n"));
                } else {
                    s.push_str(&format!("{k:e},{p},,lost\n"));
                }
            }
        }
        s
    }
    /// The grid minimum `(kappa, p, rms)`.
    pub fn minimum(&self) -> (f64, f64, f64) {
        let mut best = (f64::NAN, f64::NAN, f64::INFINITY);
        for (ip, p) in self.p.iter().enumerate() {
            for (ik, k) in self.kappa.iter().enumerate() {
                if self.rms[ip][ik] < best.2 {
                    best = (*k, *p, self.rms[ip][ik]);
                }
            }
        }
        best
    }
}

/// The landscape's axes: log-spaced kappa and linear p, each ending exactly on its bounds.
pub fn landscape_axes(kappa: [f64; 2], p: [f64; 2], grid: [usize; 2]) -> (Vec<f64>, Vec<f64>) {
    let [nk, np] = grid;
    let ks: Vec<f64> = (0..nk)
        .map(|i| match i {
            0 => kappa[0],
            i if i == nk - 1 => kappa[1],
            i => {
                (kappa[0].ln() + (kappa[1].ln() - kappa[0].ln()) * i as f64 / (nk - 1) as f64).exp()
            }
        })
        .collect();
    let ps: Vec<f64> = (0..np)
        .map(|i| match i {
            0 => p[0],
            i if i == np - 1 => p[1],
            i => p[0] + (p[1] - p[0]) * i as f64 / (np - 1) as f64,
        })
        .collect();
    (ks, ps)
}

/// The RMS residual at the landscape's cells `c = ip * n_kappa + ik` (NaN where the model
/// lost the orbit), in parallel, in the order given: each cell's value depends on the cell
/// alone, so a landscape computed in shards of cells is the one computed whole.
pub fn landscape_cells(
    fwd: &Forward,
    data: &PhaseHistory,
    ks: &[f64],
    ps: &[f64],
    cells: &[usize],
    tick: &(dyn Fn() + Sync),
) -> Vec<f64> {
    let nk = ks.len();
    let mut pl = fwd.clone();
    pl.rate = Rate::PowerLaw;
    let fwd = &pl;
    let d = data_fn(data);
    cells
        .par_iter()
        .map(|&c| {
            let (ip, ik) = (c / nk, c % nk);
            let r = fwd
                .residuals::<f64>(Some(&PowerLaw::theta(ks[ik], ps[ip])), &d)
                .map(|r| r.rms())
                .unwrap_or(f64::NAN);
            tick();
            r
        })
        .collect()
}

/// Evaluate the residual landscape in parallel (rows of p in order: deterministic).
pub fn landscape(
    fwd: &Forward,
    data: &PhaseHistory,
    kappa: [f64; 2],
    p: [f64; 2],
    grid: [usize; 2],
    tick: &(dyn Fn() + Sync),
) -> Landscape {
    let [nk, np] = grid;
    let (ks, ps) = landscape_axes(kappa, p, grid);
    let cells: Vec<usize> = (0..nk * np).collect();
    let vals = landscape_cells(fwd, data, &ks, &ps, &cells, tick);
    let rms = (0..np)
        .map(|ip| vals[ip * nk..(ip + 1) * nk].to_vec())
        .collect();
    Landscape {
        kappa: ks,
        p: ps,
        rms,
    }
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

#[cfg(test)]
mod band_tests {
    use super::*;

    /// MacKay's fixed point, alternated with the MAP solve, on a linear model (where the
    /// Laplace evidence is exact): it lands on the maximum of the analytic log evidence
    /// `ln Z(alpha) = (k/2) ln alpha - (1/2) ln det A - E(theta_MAP)`, `A = J^T J / s^2 +
    /// alpha M`, found independently by golden section (to 1e-5 in ln alpha).
    #[test]
    fn evidence_fixed_point_maximises_the_linear_evidence() {
        use crate::inference::model::rates::PriorGroup;
        use nalgebra::{DMatrix, DVector};
        let (n, s) = (40usize, 0.3);
        // an intercept (free) and 4 shrunk weights on a polynomial basis, data from a
        // smooth function plus a fixed pseudo-noise
        let xs: Vec<f64> = (0..n)
            .map(|i| -1.0 + 2.0 * i as f64 / (n - 1) as f64)
            .collect();
        let jac: Vec<Vec<f64>> = xs
            .iter()
            .map(|&x| vec![1.0, x, x * x, x * x * x, (3.0 * x).sin()])
            .collect();
        let y: Vec<f64> = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| 0.5 + 0.8 * x - 0.3 * x * x + s * ((i as f64 * 2.7).sin()))
            .collect();
        let groups = [
            PriorGroup::Free,
            PriorGroup::Output,
            PriorGroup::Output,
            PriorGroup::Output,
            PriorGroup::Output,
        ];
        let np = 5;
        let xm = DMatrix::from_fn(n, np, |i, j| jac[i][j]);
        let yv = DVector::from_vec(y.clone());
        let mask = DMatrix::from_fn(np, np, |i, j| {
            if i == j && groups[i] == PriorGroup::Output {
                1.0
            } else {
                0.0
            }
        });
        let a_of = |alpha: f64| xm.transpose() * &xm / (s * s) + &mask * alpha;
        let map = |alpha: f64| -> Vec<f64> {
            let a = a_of(alpha);
            let t = a
                .cholesky()
                .unwrap()
                .solve(&(xm.transpose() * &yv / (s * s)));
            t.iter().copied().collect()
        };
        let log_z = |la: f64| {
            let alpha = la.exp();
            let th = map(alpha);
            let r = &xm * DVector::from_vec(th.clone()) - &yv;
            let e = 0.5 * r.norm_squared() / (s * s)
                + 0.5 * alpha * (1..np).map(|k| th[k] * th[k]).sum::<f64>();
            2.0 * alpha.ln() - 0.5 * a_of(alpha).determinant().ln() - e
        };
        // golden section on ln alpha
        let (mut lo, mut hi) = (-12.0f64, 12.0f64);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        while hi - lo > 1e-6 {
            let (c, d) = (hi - g * (hi - lo), lo + g * (hi - lo));
            if log_z(c) > log_z(d) {
                hi = d;
            } else {
                lo = c;
            }
        }
        let best = 0.5 * (lo + hi);
        // the fixed point on the local linear model, from the MAP at alpha = 1 (the model
        // is linear: one call reaches the evidence's maximum)
        let th = map(1.0);
        let r0: Vec<f64> = (&xm * DVector::from_vec(th.clone()) - &yv)
            .iter()
            .copied()
            .collect();
        let prior = lm::WeightPrior {
            w: groups
                .iter()
                .map(|g| if *g == PriorGroup::Output { s * s } else { 0.0 })
                .collect(),
            mean: vec![0.0; np],
            n_res: n,
        };
        let (alpha, gamma) = evidence_alpha((&r0, &jac), &prior, &groups, &th, s, 1.0);
        assert!(gamma > 0.0 && gamma < 4.0, "gamma {gamma}");
        assert!(
            (alpha.ln() - best).abs() < 1e-5,
            "fixed point ln alpha {} against the evidence's maximum {best}",
            alpha.ln()
        );
    }
}
