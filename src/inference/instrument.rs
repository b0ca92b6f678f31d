//! The instrument (SPEC 5): from a fit spec and a phase history to a fitted secular rate,
//! its forward-model floor, the audits and a verdict; and the residual landscape. A free
//! rate (Chebyshev or MLP log-rate) also gets its recovered rate tabulated over the swept
//! span against the injection, its local exponent audited, and its gradient's cost timed.

use crate::error::{Error, Result};
use crate::inference::forward::{law_with, DataFn, Entry, Forward};
use crate::inference::history::PhaseHistory;
use crate::inference::optimise::{self, Objective, Run};
use crate::inference::rates::{PowerLaw, Rate, RateModel, PAPER_KAPPA};
pub use crate::inference::spec::Injection;
use crate::inference::spec::{AuditSpec, DataPlan, FitPlan, SigmaPlan, MAX_FORWARD_PARAMS};
use crate::integrators::truth::Truth;
use crate::maps::j2::J2;
use crate::maps::vacuum::VacuumArm;
use crate::physics::real::Dual64;
use crate::physics::system::{t_orb, System};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// Everything a fit needs besides the optimiser.
pub struct Prepared {
    pub sys: System,
    pub t_end: f64,
    pub data: PhaseHistory,
    pub injection: Option<Injection>,
    /// The vacuum truth (for the floor), as a phase history on the same sampling.
    pub vacuum: PhaseHistory,
    pub forward: Forward,
    pub wall_truth_s: f64,
    /// What the preparation dropped (e.g. data rows past the span): for stderr.
    pub warnings: Vec<String>,
}

/// Sample a truth's unwrapped phase every `dt` (plus the end point) as a phase history.
pub fn sample(truth: &Truth, t_end: f64, dt: f64, source: &str) -> Result<PhaseHistory> {
    let n = (t_end / dt).floor() as usize;
    let mut t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    if t_end - t[n] > 1e-9 * dt {
        t.push(t_end);
    }
    let phase = t
        .iter()
        .map(|&x| truth.phase_at(x))
        .collect::<Result<Vec<_>>>()?;
    PhaseHistory::new(&t, &phase, source)
}

/// The forward model a plan asks for, over `0 .. t_end`.
pub fn forward_model(plan: &FitPlan, t_end: f64) -> Result<Forward> {
    let sys = &plan.sys;
    let arm = match &plan.arm {
        Some(id) => VacuumArm::from_id(id, sys, sys.vacuum(), &plan.rule)?,
        // the direct model integrates the force law and never calls its arm
        None => VacuumArm::J2(J2::from_id("j2-exp", sys.vacuum())?),
    };
    Ok(Forward {
        sys: *sys,
        arm,
        rule: plan.rule,
        entry: plan.entry,
        rate: plan.rate,
        t_end,
    })
}

/// Build the data (synthesised or read), the vacuum truth and the forward model; check that
/// the data fit the plan's system.
pub fn prepare(plan: &FitPlan, spec_dir: &Path, data_override: Option<&Path>) -> Result<Prepared> {
    let sys = plan.sys;
    let t_end = plan.t_end;
    let (rtol, dt) = (plan.spec.data.rtol, plan.spec.data.dt_isco * sys.t_isco);
    let t0 = Instant::now();
    let vac_truth = Truth::solve(&sys, &sys.vacuum(), t_end, rtol)?;
    let vacuum = sample(&vac_truth, t_end, dt, "vacuum truth")?;
    // a file's history in the spec's units and phase, converted to code units and orbital
    // phase (SPEC 6)
    let t_unit = plan.physical.map_or(1.0, |p| p.t_unit_s());
    let per = plan.phase.per_orbital();
    let read = |p: &Path| -> Result<PhaseHistory> {
        let h = PhaseHistory::read(p)?;
        Ok(if t_unit != 1.0 || per != 1.0 {
            h.rescaled(t_unit, per)
        } else {
            h
        })
    };
    let (mut data, injection) = match (data_override, &plan.data) {
        (Some(p), _) => (read(p)?, None),
        (None, DataPlan::File(f)) => (read(&spec_dir.join(f))?, None),
        (None, &DataPlan::Truth(inj)) => {
            if inj.kappa == 0.0 && inj.beta == 0.0 {
                (vacuum.clone(), Some(inj))
            } else {
                let law = law_with(&sys, inj.kappa, inj.p, inj.beta);
                let truth = Truth::solve(&sys, &law, t_end, rtol)?;
                (sample(&truth, t_end, dt, "synthesised truth")?, Some(inj))
            }
        }
    };
    // synthesised data with a known sigma (the likelihood mode, or a free rate's weighted
    // least squares): seeded white noise
    let sigma = plan
        .likelihood
        .map(|l| l.sigma)
        .or(plan.free_noise.map(|n| SigmaPlan::Known(n.sigma)));
    let known = plan
        .likelihood
        .and_then(|l| match l.sigma {
            SigmaPlan::Known(s) => Some((s, l.seed)),
            _ => None,
        })
        .or(plan.free_noise.map(|n| (n.sigma, n.seed)));
    if let (Some((sig, seed)), DataPlan::Truth(_), None) = (known, &plan.data, data_override) {
        {
            let z = crate::inference::noise::standard_normals(seed, data.t.len());
            let noisy: Vec<f64> = data
                .phase
                .iter()
                .zip(&z)
                .map(|(p, n)| p + sig * n)
                .collect();
            data = PhaseHistory {
                phase: noisy,
                source: format!("{} + noise (sigma {sig:e} rad, seed {seed})", data.source),
                ..data
            }
            .with_sigma(vec![sig; z.len()])?;
        }
    }
    // the noise the start checks must tolerate
    let noise_sigma = match sigma {
        Some(SigmaPlan::Known(s)) => s,
        Some(SigmaPlan::Column) => data
            .sigma
            .as_ref()
            .map_or(0.0, |v| v.iter().fold(0.0f64, |m, x| m.max(*x))),
        _ => 0.0,
    };
    let wall_truth_s = t0.elapsed().as_secs_f64();
    // the start checks hold where the vacuum is fixed; free vacuum parameters absorb them
    if !plan.likelihood.is_some_and(|l| l.vacuum_free()) {
        check_data(&sys, &data, &vacuum, 0.05 + 5.0 * noise_sigma)?;
    }
    let mut warnings = Vec::new();
    let past = data
        .t
        .iter()
        .filter(|&&t| t > t_end * (1.0 + 1e-12))
        .count();
    if past > 0 {
        warnings.push(format!(
            "{}: {past} of {} rows lie past the spec's span (t > {t_end:.6} = system.frac {} t_coal) and are not fitted; raise system.frac to use them",
            data.source,
            data.t.len(),
            plan.spec.system.frac
        ));
    }
    let forward = forward_model(plan, t_end.min(*data.t.last().unwrap()))?;
    Ok(Prepared {
        sys,
        t_end,
        data,
        injection,
        vacuum,
        forward,
        wall_truth_s,
        warnings,
    })
}

/// A user's history must start at t = 0 from z0, cover a few orbits, and match the
/// system's vacuum phase over the first orbits (where no plausible drag can act yet).
/// `tol`: the largest phase mismatch tolerated at the start (rad; 0.05 for noiseless data,
/// widened by 5 sigma for noisy ones).
pub fn check_data(
    sys: &System,
    data: &PhaseHistory,
    vacuum: &PhaseHistory,
    tol: f64,
) -> Result<()> {
    let src = &data.source;
    let t_first = data.t[0];
    if t_first.abs() > 1e-9 {
        return Err(Error::msg(format!(
            "{src}: the history starts at t = {t_first}, not at t = 0 (z0 of the spec's system)"
        )));
    }
    let t_orb0 = t_orb(&sys.z0())?;
    let t_last = *data.t.last().unwrap();
    if t_last < 5.0 * t_orb0 {
        return Err(Error::msg(format!(
            "{src}: the history covers t = 0 .. {t_last:.4} ({:.2} orbits); at least 5 orbits are needed",
            t_last / t_orb0
        )));
    }
    let phi0 = data.phase[0];
    if phi0.abs() > tol {
        return Err(Error::msg(format!(
            "{src}: the phase at t = 0 is {phi0:.4} rad; the spec's z0 starts at phase 0"
        )));
    }
    // over the first 3 orbits any in-class drag shifts the phase by << 0.01 rad
    let t_check = 3.0 * t_orb0;
    let mut worst: f64 = 0.0;
    let mut t_worst = 0.0;
    for i in 0..=60 {
        let t = t_check * i as f64 / 60.0;
        if let (Some(a), Some(b)) = (data.phase_at(t), vacuum.phase_at(t)) {
            if (a - b).abs() > worst.abs() {
                worst = a - b;
                t_worst = t;
            }
        }
    }
    if worst.abs() > tol {
        return Err(Error::msg(format!(
            "{src}: the data do not match the spec's system (nu = {}, r0 = {}): over the first 3 orbits the phase differs from its vacuum inspiral by {worst:.4} rad (at t = {t_worst:.3}); check the system and the units (SPEC 1: lengths in r0, times in sqrt(r0^3/M))",
            sys.nu, sys.r0
        )));
    }
    Ok(())
}

/// The data as a [`DataFn`].
pub fn data_fn(h: &PhaseHistory) -> impl Fn(f64) -> Option<(f64, f64)> + Sync + '_ {
    // the node slopes once, not two per query (a model asks at every window end)
    let slopes = h.node_slopes();
    move |t| h.phase_and_rate_with(&slopes, t)
}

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
    pub likelihood: Option<crate::inference::noisy::LikelihoodReport>,
    /// The likelihood fits' residuals at every sample (for plots; not in the JSON).
    #[serde(skip)]
    pub series: Option<crate::inference::noisy::ResidualSeries>,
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

/// `s^2 (J^T J + W)^+` (W diagonal, absent: zero): the pseudo-inverse by the symmetric
/// eigendecomposition, directions whose curvature is below `1e-12` of the largest dropped
/// (combinations of parameters that neither the data nor a prior constrain, such as a
/// hidden unit's input weights while its output weight is zero: the rate does not move
/// along them, so they add nothing to its band). Also returns how many were dropped.
pub fn laplace_covariance(
    jac: &[Vec<f64>],
    w: Option<&[f64]>,
    np: usize,
    scale: f64,
) -> (nalgebra::DMatrix<f64>, usize) {
    covariance_of_normal(&normal_matrix(jac, np), w, scale)
}

/// `J^T J` of a Jacobian with `np` columns
/// ([`normal_equations`](crate::inference::lm::normal_equations)).
pub fn normal_matrix(jac: &[Vec<f64>], np: usize) -> nalgebra::DMatrix<f64> {
    crate::inference::lm::normal_equations(jac, None, np).0
}

/// [`laplace_covariance`] from the normal matrix `J^T J`.
pub fn covariance_of_normal(
    jtj: &nalgebra::DMatrix<f64>,
    w: Option<&[f64]>,
    scale: f64,
) -> (nalgebra::DMatrix<f64>, usize) {
    let np = jtj.nrows();
    let mut a = jtj.clone();
    if let Some(w) = w {
        for p in 0..np {
            a[(p, p)] += w[p];
        }
    }
    let eig = a.symmetric_eigen();
    let lmax = eig.eigenvalues.iter().fold(0.0f64, |m, &x| m.max(x));
    let mut cov = nalgebra::DMatrix::<f64>::zeros(np, np);
    let mut dropped = 0;
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        if !(l > 1e-12 * lmax) {
            dropped += 1;
            continue;
        }
        let v = eig.eigenvectors.column(i);
        cov += (v * v.transpose()) * (scale * scale / l);
    }
    (cov, dropped)
}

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

/// The standard normal quantile (Acklam's rational approximation: relative error below
/// 1.2e-9, far below what a band's level needs).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -normal_quantile(1.0 - p)
    }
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
    use crate::inference::rates::{Chebyshev, LogSpan};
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
    let runs: Vec<Result<optimise::Run>> = plan
        .starts
        .par_iter()
        .map(|&s| optimise::levenberg_marquardt(&lobj, &p2.start_theta(s), plan.spec.fit.lm_iters))
        .collect();
    let mut out = Vec::new();
    for (run, &s) in runs.into_iter().zip(&plan.starts) {
        let run = run?;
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
    let runs: Vec<Result<Run>> = starts
        .par_iter()
        .map(|&s| optimise::run(obj, first, &plan.start_theta(s), fit))
        .collect();
    let mut out = Vec::with_capacity(runs.len());
    for (run, &start) in runs.into_iter().zip(starts) {
        let run = run?;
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
        (0..starts.len())
            .min_by(|&a, &b| starts[a].run.rms_rad.total_cmp(&starts[b].run.rms_rad))
            .ok_or_else(|| Error::msg("no optimiser ran"))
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
        let run = optimise::run(obj, stage, &b.run.theta, fit)?;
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

/// What the verdict is decided from (all RMS in rad).
#[derive(Clone, Debug, Default)]
pub struct VerdictInputs {
    /// The vacuum model against the data.
    pub signal: f64,
    /// The vacuum model against the vacuum truth.
    pub floor: f64,
    /// The model at the fitted point against the truth of the fitted force, where known.
    pub floor_at_fit: Option<f64>,
    /// The fitted model against the data.
    pub residual: f64,
    /// Whether the best run converged.
    pub converged: bool,
    /// Why the fitted parameters are unphysical (empty: physical).
    pub unphysical: Vec<String>,
    /// Known white phase noise on the data (free-rate fits with `[noise] sigma`): the floor
    /// becomes `sqrt(floor^2 + sigma^2)`, the RMS a correct model leaves, and the null a
    /// chi^2 test of the vacuum model ([`NULL_SIGMAS`]).
    pub noise: Option<NoiseFloor>,
}

/// White phase noise of `sigma` rad on `n` residuals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseFloor {
    pub sigma: f64,
    pub n: usize,
}

/// The null with known noise: the vacuum model's `chi^2 = n signal^2 / (floor^2 +
/// sigma^2)` within this many standard deviations, `sqrt(2 n)`, of its expectation `n`.
pub const NULL_SIGMAS: f64 = 3.0;

/// The verdict and its grounds.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// `null`, `inconclusive`, `not-converged`, `out-of-class` or `in-class`.
    pub verdict: &'static str,
    /// The floor the residual is audited against: the vacuum floor, or the floor at the
    /// fit where larger.
    pub audit_floor: f64,
    /// Residual / audit floor.
    pub ratio: f64,
    pub reasons: Vec<String>,
}

/// The verdict, a pure function of the floors, the signal, the fit and the audit settings:
/// - the vacuum model explains the data (signal <= `null_ratio` x floor): `null` if the
///   model resolves drags (floor <= `floor_max_rad`), else `inconclusive`;
/// - otherwise the fit decides: `in-class` if physical with a residual within `ratio_max` x
///   the audit floor (an unconverged run that already meets this keeps it: a longer run
///   can only lower the residual); an unconverged run that does not: `not-converged`;
///   a converged one: `out-of-class`.
pub fn decide(v: &VerdictInputs, a: &AuditSpec) -> Decision {
    let (signal, model_floor, residual) = (v.signal, v.floor, v.residual);
    // with known noise, the RMS a correct model leaves
    let floor = v
        .noise
        .map_or(model_floor, |nz| model_floor.hypot(nz.sigma));
    let audit_floor = v.floor_at_fit.map_or(floor, |f| f.max(floor));
    let ratio = residual / audit_floor;
    let physical = v.unphysical.is_empty();
    let fits = ratio <= a.ratio_max;
    let mut reasons = Vec::new();
    let null = match v.noise {
        None => signal <= a.null_ratio * floor,
        Some(nz) => {
            let n = nz.n.max(1) as f64;
            n * (signal / floor).powi(2) <= n + NULL_SIGMAS * (2.0 * n).sqrt()
        }
    };
    let verdict = if null {
        if model_floor <= a.floor_max_rad {
            reasons.push(match v.noise {
                None => format!(
                    "the vacuum model already fits the data to {signal:.3e} rad, within {} x its own floor {floor:.3e} rad: no significant drag",
                    a.null_ratio
                ),
                Some(nz) => format!(
                    "the vacuum model already fits the data to {signal:.3e} rad: chi^2/n = {:.4} against the noise sigma {:.3e} rad with the floor {model_floor:.3e} rad, within {NULL_SIGMAS} sigma of 1 ({} residuals): no significant drag",
                    (signal / floor).powi(2),
                    nz.sigma,
                    nz.n
                ),
            });
            "null"
        } else {
            reasons.push(format!(
                "the model's own vacuum error {model_floor:.3e} rad is not well below the signal {signal:.3e} rad (a null needs a floor <= audit.floor_max_rad = {} rad): it cannot tell a drag below ~{:.2e} rad",
                a.floor_max_rad,
                a.null_ratio * model_floor
            ));
            "inconclusive"
        }
    } else if !v.converged && !(fits && physical) {
        reasons.push(format!(
            "the best run stopped at its iteration limit with a residual {residual:.3e} rad ({ratio:.1} x the floor {audit_floor:.3e} rad){}: no verdict from an unconverged fit; raise the fit's iteration limits",
            if physical { String::new() } else { format!(" and {}", v.unphysical.join(", ")) }
        ));
        "not-converged"
    } else {
        if !physical {
            reasons.push(format!(
                "unphysical parameters: {}",
                v.unphysical.join(", ")
            ));
        }
        if !fits {
            reasons.push(format!(
                "residual {residual:.3e} rad is {ratio:.1} x the {} {audit_floor:.3e} rad (limit {}): the class cannot explain the data; the data do not match the spec's system, or the force is out of class",
                if v.noise.is_some() { "noise and forward-model floor" } else { "forward-model floor" },
                a.ratio_max
            ));
        }
        if reasons.is_empty() {
            reasons.push(format!(
                "physical parameters and a residual {ratio:.2} x the floor{}",
                if v.converged {
                    ""
                } else {
                    " (the best run stopped at its iteration limit, already within the floor)"
                }
            ));
            "in-class"
        } else {
            "out-of-class"
        }
    };
    Decision {
        verdict,
        audit_floor,
        ratio,
        reasons,
    }
}

/// The physical range `[lo, hi]` widened by the audit's tolerance (`p_tol` relative to each
/// end's magnitude, at least 1).
pub fn physical_range(a: &AuditSpec) -> [f64; 2] {
    let [pl, ph] = a.p_physical;
    [
        pl - a.p_tol * pl.abs().max(1.0),
        ph + a.p_tol * ph.abs().max(1.0),
    ]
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
    } else if !(fit.p >= tl && fit.p <= th) {
        unphysical.push(format!(
            "p = {:.3} outside the physical range [{pl}, {ph}] (with its tolerance: [{tl}, {th}])",
            fit.p
        ));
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

/// The likelihood mode's fit ([`crate::inference::noisy`]) as a fit report.
fn noisy_report(
    plan: &FitPlan,
    prep: &Prepared,
    lp: &crate::inference::spec::LikelihoodPlan,
    floors: (f64, f64),
    progress: &dyn Fn(&str),
    t0: Instant,
) -> Result<FitReport> {
    let o = crate::inference::noisy::fit(plan, prep, lp, progress)?;
    let (kerr, perr) = match prep.injection {
        Some(inj) if inj.kappa > 0.0 => (Some(o.kappa / inj.kappa - 1.0), Some(o.p / inj.p - 1.0)),
        _ => (None, None),
    };
    let run_of = |r: &crate::inference::noisy::StartRun| RunReport {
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
) -> Result<Option<optimise::WeightPrior>> {
    use crate::inference::rates::PriorGroup;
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
    Ok(Some(optimise::WeightPrior { w, mean, n_res }))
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
    prior: &optimise::WeightPrior,
    groups: &[crate::inference::rates::PriorGroup],
    theta0: &[f64],
    s: f64,
    alpha0: f64,
) -> (f64, f64) {
    use crate::inference::rates::PriorGroup;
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
    if plan.spec.model.weight_prior != crate::inference::spec::WeightPriorSpec::Evidence {
        return Ok(None);
    }
    let groups = obj.fwd.rate.prior_groups();
    let n_output = groups
        .iter()
        .filter(|g| **g == crate::inference::rates::PriorGroup::Output)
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
            if *g == crate::inference::rates::PriorGroup::Output {
                *w = (s / tau).powi(2);
            }
        }
        obj.prior = Some(prior);
        let run = optimise::run(obj, stage, &theta, &plan.spec.fit)?;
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

#[cfg(test)]
mod band_tests {
    use super::*;

    /// MacKay's fixed point, alternated with the MAP solve, on a linear model (where the
    /// Laplace evidence is exact): it lands on the maximum of the analytic log evidence
    /// `ln Z(alpha) = (k/2) ln alpha - (1/2) ln det A - E(theta_MAP)`, `A = J^T J / s^2 +
    /// alpha M`, found independently by golden section (to 1e-5 in ln alpha).
    #[test]
    fn evidence_fixed_point_maximises_the_linear_evidence() {
        use crate::inference::rates::PriorGroup;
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
        let prior = optimise::WeightPrior {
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

    /// Known quantiles of the standard normal (to 1e-8).
    #[test]
    fn normal_quantiles() {
        for (p, z) in [
            (0.5, 0.0),
            (0.95, 1.6448536269514722),
            (0.975, 1.959963984540054),
            (0.999, 3.090232306167813),
            (0.01, -2.3263478740408408),
        ] {
            assert!(
                (normal_quantile(p) - z).abs() < 1e-8,
                "{p}: {}",
                normal_quantile(p)
            );
        }
    }

    /// The Laplace covariance of a linear model is its exact least-squares covariance
    /// `s^2 (X^T X)^-1` (closed form for a line on known abscissae), and a direction the data
    /// leave unconstrained is dropped, not inverted.
    #[test]
    fn laplace_covariance_of_a_line_is_exact() {
        let xs = [-1.0, -0.3, 0.2, 0.5, 1.0];
        let jac: Vec<Vec<f64>> = xs.iter().map(|&x| vec![1.0, x, 0.0]).collect();
        let (cov, dropped) = laplace_covariance(&jac, None, 3, 0.5);
        let n = xs.len() as f64;
        let (sx, sxx) = (
            xs.iter().sum::<f64>(),
            xs.iter().map(|x| x * x).sum::<f64>(),
        );
        let det = n * sxx - sx * sx;
        let want = [[sxx / det, -sx / det], [-sx / det, n / det]];
        for p in 0..2 {
            for q in 0..2 {
                assert!((cov[(p, q)] - 0.25 * want[p][q]).abs() < 1e-13, "{p}{q}");
            }
        }
        assert_eq!(dropped, 1);
        assert_eq!(cov[(2, 2)], 0.0);
        // a prior holds the third direction at variance s^2 / w
        let (cov, dropped) = laplace_covariance(&jac, Some(&[0.0, 0.0, 0.25]), 3, 0.5);
        assert_eq!(dropped, 0);
        assert!((cov[(2, 2)] - 1.0).abs() < 1e-12);
    }
}
