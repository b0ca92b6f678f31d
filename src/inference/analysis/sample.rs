//! Posteriors and evidence of a likelihood-mode spec (issue 12): the joint fit first (its
//! optimum and Fisher matrix start the walkers and give the Laplace evidence), then the
//! ensemble sampler or nested sampling on the drag + vacuum model, and the evidence of the
//! vacuum-only model with the same free vacuum parameters for the Bayes factor.
//!
//! Bayes factors: `ln B = ln Z(vacuum + drag) - ln Z(vacuum only)`, both with the vacuum
//! parameters free under the same priors; it depends on the drag's prior volume (kappa
//! log-uniform over its bounds, p uniform over its bounds by default), which the report
//! states. Laplace: SPEC 6's formula at each model's fit.

use crate::error::{Error, Result};
use crate::inference::analysis::noisy::{self, NoisyOutcome};
use crate::inference::analysis::prepare::Prepared;
use crate::inference::config::plan::FitPlan;
use crate::inference::model::budget::ModelBudget;
use crate::inference::model::likelihood::{Joint, Param, NP};
use crate::inference::model::priors::Prior;
use crate::inference::sampling::posterior::{laplace, JointTarget, Laplace};
use crate::inference::sampling::{
    self, Diagnostics, Evidence, Posterior, Problem, SamplerKind, Settings,
};
use crate::inference::solve::joint::JointFit;
use crate::inference::stats::pp::quantile;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// One parameter's posterior summary (natural units; phi0 in orbital rad).
#[derive(Clone, Debug, Serialize)]
pub struct ParamSummary {
    pub name: String,
    pub median: f64,
    pub q05: f64,
    pub q95: f64,
    pub mean: f64,
    pub std: f64,
    /// The fit's Fisher 1-sigma error, and the 90% interval's half-width over it (1.645 for
    /// a Gaussian posterior that matches the Fisher matrix).
    pub fisher_err: Option<f64>,
    pub half90_over_fisher: Option<f64>,
    /// The injection (synthesised data only).
    pub injection: Option<f64>,
    pub prior: Prior,
}

/// What `sinfonia sample` reports.
#[derive(Clone, Debug, Serialize)]
pub struct SampleReport {
    pub spec: String,
    pub sampler: SamplerKind,
    pub seed: u64,
    pub samples: usize,
    pub params: Vec<ParamSummary>,
    pub laplace: Option<Laplace>,
    pub vacuum_laplace: Option<Laplace>,
    /// `ln Z(drag) - ln Z(vacuum)` by Laplace.
    pub ln_bayes_factor_laplace: Option<f64>,
    /// The sampler's evidences with their errors, where it computes them, and the Bayes
    /// factor `[ln B, its error]` from them.
    pub evidence: Option<Evidence>,
    pub ln_bayes_factor_sampler: Option<[f64; 2]>,
    /// Whether the sampler's diagnostics passed.
    pub converged: bool,
    /// The sampler's diagnostics, under its name (`"ensemble": {...}`).
    #[serde(flatten)]
    pub diagnostics: Diagnostics,
    /// The prior volume of the drag parameters (kappa, p) in their natural units, and of
    /// kappa in ln kappa: the Occam factor's scale.
    pub drag_prior: BTreeMap<String, Prior>,
    pub fit_wall_s: f64,
    pub sample_wall_s: f64,
    /// The joint fit's verdict on the same data.
    pub fit_verdict: String,
    /// Whether the joint fit that starts the sampler converged (issue 29.14: a sampler that
    /// starts from an unconverged fit says so).
    pub fit_converged: bool,
    /// The fits (run inside the priors' box) that stopped at a prior's edge: the data's
    /// optimum lies outside the prior there (issue 29.15).
    pub optimum_outside_prior: Vec<PriorEdge>,
    /// What the run's own checks doubt: an unconverged chain, nested sampling against
    /// Laplace where the posterior is near-Gaussian, a model-limited starting fit.
    pub warnings: Vec<String>,
    /// The forward model's error budget at the starting fit (model::budget): the shift of
    /// each parameter, in Fisher errors, by which the posterior is biased (in the bilby
    /// result's meta_data with the rest of this report).
    pub model_budget: Option<ModelBudget>,
    /// The forward model the sampler ran on, `arm@window` or `dop853@<rtol>`.
    pub forward_model: String,
    /// `model.arm = "auto"`: how the ladder chose it (its rungs' budgets at the pilot).
    pub arm_choice: Option<crate::inference::report::likelihood::ArmChoice>,
}

/// A fit that stopped at the edge of a parameter's prior (the fits run inside the priors'
/// support): the data's optimum lies beyond it.
#[derive(Clone, Debug, Serialize)]
pub struct PriorEdge {
    /// `"joint"` (drag + vacuum) or `"vacuum-only"`.
    pub fit: &'static str,
    pub param: String,
    /// The fit's value (natural units) and the prior's edge it stopped at.
    pub value: f64,
    pub edge: f64,
}

/// The plan with its fit's bounds intersected with the priors' supports (issue 29.15: on a
/// vacuum history the joint fit's optimum lay outside a uniform prior on eps and the walkers
/// started where the prior is 0), its starts and free vacuum values moved into that box. A
/// log parameter's edge is nudged inward by float steps until `exp(ln edge)` lies inside
/// the support (the fits run on `ln x`).
fn within_priors(plan: &FitPlan, priors: &[Option<Prior>; NP]) -> Result<FitPlan> {
    let mut out = plan.clone();
    let Some(lp) = out.likelihood.as_mut() else {
        return Ok(out);
    };
    let fit = &mut out.spec.fit;
    let mut boxes: [&mut [f64; 2]; NP] = [
        &mut fit.kappa_bounds,
        &mut fit.p_bounds,
        &mut lp.phi0.bounds,
        &mut lp.time_scale.bounds,
        &mut lp.eps.bounds,
        &mut lp.accel.bounds,
    ];
    for (k, b) in boxes.iter_mut().enumerate() {
        let Some(pr) = priors[k] else { continue };
        let par = Param::ALL[k];
        let [lo, hi] = pr.support();
        let (mut a, mut z) = (b[0].max(lo), b[1].min(hi));
        if par.is_log() {
            while par.natural(par.internal(a)) < lo && a < z {
                a = a.next_up();
            }
            while par.natural(par.internal(z)) > hi && z > a {
                z = z.next_down();
            }
        }
        if !(a < z) {
            return Err(Error::msg(format!(
                "{}: the prior of {} ({pr:?}) and the fit's bounds [{:e}, {:e}] do not overlap: the fit that starts the sampler has nowhere to go",
                plan.name(),
                par.name(),
                b[0],
                b[1]
            )));
        }
        **b = [a, z];
    }
    let (kb, pb) = (fit.kappa_bounds, fit.p_bounds);
    for st in out.starts.iter_mut() {
        *st = [st[0].clamp(kb[0], kb[1]), st[1].clamp(pb[0], pb[1])];
    }
    out.starts.dedup();
    for v in [&mut lp.phi0, &mut lp.time_scale, &mut lp.eps, &mut lp.accel] {
        if v.free {
            v.value = v.value.clamp(v.bounds[0], v.bounds[1]);
        }
    }
    Ok(out)
}

/// The sampled parameters at which `fit` stopped on its prior's edge (within 1e-6 of the
/// support's width in the fit's own coordinates, as the fit's at-bound check).
pub(crate) fn prior_edges(
    which: &'static str,
    fit: &JointFit,
    priors: &[Option<Prior>; NP],
) -> Vec<PriorEdge> {
    let mut out = Vec::new();
    for par in &fit.free {
        let Some(pr) = priors[par.index()] else {
            continue;
        };
        let [lo, hi] = pr.support();
        let (a, z) = (par.internal(lo), par.internal(hi));
        let x = fit.full[par.index()];
        let tol = 1e-6 * (z - a);
        for (e, edge) in [(a, lo), (z, hi)] {
            if (x - e).abs() <= tol {
                out.push(PriorEdge {
                    fit: which,
                    param: par.name().to_string(),
                    value: par.natural(x),
                    edge,
                });
            }
        }
    }
    out
}

/// A finished sampling run: the report, the equal-weight posterior, and what the bilby
/// result needs.
pub struct SampleRun {
    pub report: SampleReport,
    pub posterior: Posterior,
    /// Each column's injection, where the data were synthesised.
    pub truths: Vec<Option<f64>>,
    pub priors: Vec<(String, Prior)>,
    /// The fixed parameters (name, value).
    pub fixed: Vec<(String, f64)>,
    /// `ln Z` and its error of the drag model (nested), or the Laplace value (no error).
    pub ln_evidence: Option<(f64, Option<f64>)>,
    pub ln_bayes_factor: Option<f64>,
    pub fit: NoisyOutcome,
}

/// The natural 1-sigma errors of a fit's free parameters, by name.
fn fisher_errors(fit: &JointFit) -> BTreeMap<&'static str, f64> {
    match fit.errors() {
        Some(e) => fit.free.iter().map(|p| p.name()).zip(e).collect(),
        None => BTreeMap::new(),
    }
}

/// Each column's posterior summary: median, 5% and 95% quantiles, mean and standard
/// deviation, against the fit's Fisher error and the injection.
fn param_summaries(
    names: &[String],
    posterior: &Posterior,
    errs: &BTreeMap<&'static str, f64>,
    truths: &[Option<f64>],
    priors: &[Prior],
) -> Vec<ParamSummary> {
    names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            let mut col: Vec<f64> = posterior.samples.iter().map(|r| r[k]).collect();
            col.sort_by(f64::total_cmp);
            let m = col.len().max(1) as f64;
            let mean = col.iter().sum::<f64>() / m;
            let std = (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / m).sqrt();
            let (q05, q50, q95) = (
                quantile(&col, 0.05),
                quantile(&col, 0.5),
                quantile(&col, 0.95),
            );
            let fe = errs.get(n.as_str()).copied();
            ParamSummary {
                name: n.clone(),
                median: q50,
                q05,
                q95,
                mean,
                std,
                fisher_err: fe,
                half90_over_fisher: fe.map(|e| 0.5 * (q95 - q05) / e),
                injection: truths[k],
                prior: priors[k],
            }
        })
        .collect()
}

/// `ln Z(drag) - ln Z(vacuum)` by Laplace: undefined (`None`, JSON null) unless both
/// evidences exist and the difference is finite, so that stdout and the JSON agree (issue
/// 29.13: stdout printed `inf` where the JSON had null).
fn laplace_bayes_factor(lap: Option<&Laplace>, vlap: Option<&Laplace>) -> Option<f64> {
    match (lap, vlap) {
        (Some(a), Some(b)) if (a.ln_z - b.ln_z).is_finite() => Some(a.ln_z - b.ln_z),
        _ => None,
    }
}

/// A sampler's evidences against Laplace's, where both exist.
/// The bounds within which every drag-model parameter's 90% half-width over its Fisher error
/// must lie for the posterior to count as the Gaussian that Laplace assumes (1.645 exactly for
/// a Gaussian matching the Fisher matrix). The Monte Carlo error of a 90% half-width at the
/// ESS of a few hundred is ~5%, and a posterior that Laplace misjudges by many nats (a
/// parameter piled at a prior's edge, a ridge, a second mode) puts some ratio far outside:
/// on vacuum data kappa's is ~1e-3 and p's ~1e2 (session 8).
pub const GAUSSIAN_HALF90: [f64; 2] = [1.3, 2.0];
/// The largest offset of a posterior median from the fit's optimum, in Fisher errors, for the
/// sampler's posterior to be the peak Laplace integrates (a Gaussian's median is its mean:
/// the offset is the Monte Carlo error, 1/sqrt(ESS) sigmas, plus the model's skew).
pub const GAUSSIAN_OFFSET: f64 = 1.0;

/// How far (nats, beyond d/2) a sampler's best draw may sit below the fit's optimum before it
/// counts as having missed the peak: posterior draws of a d-dimensional Gaussian peak sit
/// chi^2_d / 2 below it, d/2 on average; all of N draws more than d/2 + 5 below has
/// probability P(chi^2_d > d + 10)^N, 0.010^N for d = 5. (Session 9's short-span nested run
/// on a second mode: its best draw 12.5 below, its evidence 26 nats low.)
pub const MISSED_PEAK: f64 = 5.0;

/// What the run's evidence checks see of the sampler's own posterior.
struct Seen {
    /// From [`gaussian_shape`].
    shape: Option<(f64, f64, f64)>,
    /// The largest ln L among the drag model's posterior draws.
    best_ln_l: Option<f64>,
    /// The drag model's dimension.
    dim: usize,
}

/// Whether the sampler's own posterior is the near-Gaussian peak Laplace integrates: every
/// parameter's 90% half-width over its Fisher error inside [`GAUSSIAN_HALF90`] and its median
/// within [`GAUSSIAN_OFFSET`] Fisher errors of the fit's optimum `center`. Returns the ratios'
/// range and the largest offset where it does (`None` where a parameter lacks a Fisher
/// error or the shape is not Gaussian).
fn gaussian_shape(params: &[ParamSummary], center: &[f64]) -> Option<(f64, f64, f64)> {
    let (mut lo, mut hi, mut off) = (f64::INFINITY, 0.0f64, 0.0f64);
    for (p, c) in params.iter().zip(center) {
        let (e, r) = (p.fisher_err?, p.half90_over_fisher?);
        if !(e > 0.0 && r.is_finite()) {
            return None;
        }
        lo = lo.min(r);
        hi = hi.max(r);
        off = off.max((p.median - c).abs() / e);
    }
    (params.len() == center.len()
        && lo >= GAUSSIAN_HALF90[0]
        && hi <= GAUSSIAN_HALF90[1]
        && off <= GAUSSIAN_OFFSET)
        .then_some((lo, hi, off))
}

/// The warnings on a sampler's evidences against Laplace's, and whether the sampler's
/// evidence is to be failed: a gap of many nats where the sampler's own posterior is the
/// Gaussian Laplace integrates (`shape`, from [`gaussian_shape`]) is the sampler's error, not
/// Laplace's, even where the sampler's diagnostics passed (session 8: slice nested sampling
/// 18 nats low on the paper's injection, every diagnostic passed).
fn evidence_warnings(
    kind: SamplerKind,
    evidence: Option<&Evidence>,
    lap: Option<&Laplace>,
    vlap: Option<&Laplace>,
    edges: &[PriorEdge],
    converged: bool,
    seen: &Seen,
) -> (Vec<String>, bool) {
    let more = kind.advice();
    let mut warnings = Vec::new();
    let mut failed = false;
    let shape = seen.shape;
    // a sampler's evidence against Laplace: on a near-Gaussian posterior they agree to a few
    // of the sampler's errors plus the Laplace approximation's own ~1 nat; a gap of many nats
    // means the sampler missed the peak
    if let Some(n) = evidence {
        for (what, z, e, l) in [
            ("vacuum + drag", n.ln_z, n.ln_z_err, lap),
            ("vacuum only", n.vacuum_ln_z, n.vacuum_ln_z_err, vlap),
        ] {
            // a fit stopped on a prior's edge: the Laplace approximation (a Gaussian about an
            // interior peak) does not hold there, so a gap is Laplace's, not the sampler's
            let fit = if what == "vacuum only" {
                "vacuum-only"
            } else {
                "joint"
            };
            let edge: Vec<&str> = edges
                .iter()
                .filter(|e| e.fit == fit)
                .map(|e| e.param.as_str())
                .collect();
            if let Some(l) = l {
                if !l.ln_z.is_finite() {
                    // issue 29.13: not the sampler's fault
                    warnings.push(format!(
                        "Laplace's ln Z of the {what} model is {} (ln L at its fit {:.3}, ln prior there {:.3}): {}; the {} evidence ({z:.3} +- {e:.3}) has no Laplace check",
                        l.ln_z,
                        l.ln_l_max,
                        l.ln_prior_at_max,
                        if !l.ln_prior_at_max.is_finite() {
                            "the fit's optimum lies outside the prior"
                        } else {
                            "the model fails at the fit's optimum"
                        },
                        kind.name()
                    ));
                } else if (z - l.ln_z).abs() > 5.0 + 5.0 * e {
                    let gap = format!(
                        "{} ln Z of the {what} model ({z:.3} +- {e:.3}) is {:.1} nats from Laplace's ({:.3})",
                        kind.name(),
                        (z - l.ln_z).abs(),
                        l.ln_z
                    );
                    // the drag posterior's shape is known (the sampler's own draws); the
                    // vacuum-only model's is not (its draws are not kept)
                    let gaussian = shape.filter(|_| what == "vacuum + drag");
                    // the sampler's best draw far below the fit's optimum, with an evidence
                    // below Laplace's: the peak the fit found holds mass the sampler never saw
                    let missed = seen
                        .best_ln_l
                        .filter(|_| what == "vacuum + drag" && z < l.ln_z)
                        .map(|b| l.ln_l_max - b)
                        .filter(|gap| *gap > MISSED_PEAK + 0.5 * seen.dim as f64);
                    if edge.is_empty() && (gaussian.is_some() || missed.is_some()) {
                        failed = true;
                    }
                    warnings.push(if !edge.is_empty() {
                        format!(
                            "{gap}; the fit stopped on the prior's edge in {}, where the Laplace approximation does not hold: use the sampler's evidence if its diagnostics passed",
                            edge.join(", ")
                        )
                    } else if let Some((lo, hi, off)) = gaussian {
                        format!(
                            "{gap}, yet the {}'s own posterior is the Gaussian Laplace integrates (90% half-width / Fisher {lo:.3}-{hi:.3} for every parameter, 1.645 for a Gaussian; medians within {off:.2} Fisher errors of the fit's optimum): the sampler's evidence is wrong{}; do not trust it, and use Laplace's or another sampler's ({more})",
                            kind.name(),
                            if converged {
                                " although its diagnostics passed"
                            } else {
                                ""
                            }
                        )
                    } else if let Some(m) = missed {
                        format!(
                            "{gap}, and the {}'s best draw has ln L {m:.1} below the fit's optimum ({:.3}): it never reached the peak the fit found, whose mass Laplace counts; the sampler's evidence and posterior are wrong{}: do not trust them ({more})",
                            kind.name(),
                            l.ln_l_max,
                            if converged {
                                " although its diagnostics passed (a second mode, or a thin neck to the first, that its moves did not cross)"
                            } else {
                                ""
                            }
                        )
                    } else if converged {
                        format!(
                            "{gap} and the sampler's diagnostics passed: the posterior is likely far from the Gaussian Laplace assumes (a parameter piled towards a prior's edge or unconstrained, as kappa and p on vacuum data), which makes Laplace's the suspect evidence; cross-check with a second sampler ({more})"
                        )
                    } else {
                        format!(
                            "{gap}: the sampler likely missed the likelihood's peak; do not trust this evidence ({more})"
                        )
                    });
                }
            }
        }
    }
    (warnings, failed)
}

/// A fit's optimum and covariance in the target's own columns and natural units (`D C D`,
/// `D` the Jacobian of natural in internal form: the value itself for a log parameter);
/// `None` where the fit's covariance is singular or lacks one of the target's columns.
fn natural_covariance(t: &JointTarget<'_>, fit: &JointFit) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
    let c = fit.cov.as_ref()?;
    let idx: Vec<usize> = t
        .joint
        .free
        .iter()
        .map(|p| fit.free.iter().position(|q| q == p))
        .collect::<Option<_>>()?;
    let center: Vec<f64> = t
        .joint
        .free
        .iter()
        .map(|p| p.natural(fit.full[p.index()]))
        .collect();
    let d: Vec<f64> = t
        .joint
        .free
        .iter()
        .zip(&center)
        .map(|(p, v)| if p.is_log() { *v } else { 1.0 })
        .collect();
    let k = idx.len();
    let cov = (0..k)
        .map(|a| (0..k).map(|b| c[(idx[a], idx[b])] * d[a] * d[b]).collect())
        .collect();
    Some((center, cov))
}

/// `full` (internal form) with the prior-fixed values in place, from parameter `from` on.
fn with_fixed(mut full: [f64; NP], fixed: &[Option<f64>], from: usize) -> [f64; NP] {
    for (k, v) in fixed.iter().enumerate().skip(from) {
        if let Some(v) = v {
            full[k] = Param::ALL[k].internal(*v);
        }
    }
    full
}

/// A second optimum is distinct when it lies this many Fisher sigmas (Mahalanobis distance in
/// the best fit's Fisher metric) from the best.
const DISTINCT_SIGMAS: f64 = 5.0;
/// ... and worth a warning when its chi^2 is within this of the best's: a peak of height ratio
/// `exp(-dchi2 / 2)` >= 1% (volumes aside).
const SECOND_MODE_DCHI2: f64 = 9.21;

/// The optima among `others` (each start's converged fit: its parameters, internal form, and
/// chi^2) that are distinct from `best` and nearly as good: (index, squared Mahalanobis
/// distance, chi^2 above the best's), one per cluster (the first start that found it).
fn distinct_optima(
    free: &[Param],
    fisher: &nalgebra::DMatrix<f64>,
    (best, best_chi2): (&[f64; NP], f64),
    others: &[(&[f64; NP], f64)],
) -> Vec<(usize, f64, f64)> {
    let dist2 = |a: &[f64; NP], b: &[f64; NP]| {
        let d: Vec<f64> = free.iter().map(|p| a[p.index()] - b[p.index()]).collect();
        let mut s = 0.0;
        for i in 0..d.len() {
            for j in 0..d.len() {
                s += d[i] * fisher[(i, j)] * d[j];
            }
        }
        s
    };
    let lim = DISTINCT_SIGMAS * DISTINCT_SIGMAS;
    let mut found: Vec<(usize, f64, f64)> = Vec::new();
    for (k, (x, chi2)) in others.iter().enumerate() {
        let dchi2 = chi2 - best_chi2;
        let m2 = dist2(x, best);
        if !(m2 > lim && dchi2 < SECOND_MODE_DCHI2 && dchi2.is_finite()) {
            continue;
        }
        if found.iter().all(|&(j, _, _)| dist2(x, others[j].0) > lim) {
            found.push((k, m2, dchi2));
        }
    }
    found
}

/// The warnings on the fits that start the sampler: an unconverged joint fit, and each fit
/// stopped at a prior's edge (also returned as data for the report).
fn start_warnings(
    plan: &FitPlan,
    fit: &NoisyOutcome,
    priors: &[Option<Prior>; NP],
) -> (Vec<String>, Vec<PriorEdge>) {
    let mut warnings = Vec::new();
    if !fit.converged {
        warnings.push(format!(
            "the joint fit that starts the sampler did not converge (fit.lm_iters = {}, verdict {}): the walkers start away from the optimum and Laplace's evidence is at a point that is not the peak; raise fit.lm_iters",
            plan.spec.fit.lm_iters, fit.verdict
        ));
    }
    if let Some(b) = fit.report.model_budget.as_ref().filter(|b| b.limited) {
        warnings.push(format!(
            "the forward model's own error shifts {} by {:+.2} sigma at the fit that starts the sampler (chi^2 {:.3} left after the fit): the posterior is biased by about that much and its intervals do not cover the model's error; use a finer model.window or model.arm = \"auto\"",
            b.worst, b.worst_bias_sigma, b.model_error_chi2_fitted
        ));
    }
    let optima: Vec<(&[f64; NP], f64)> = fit
        .runs
        .iter()
        .filter(|r| r.fit.run.converged)
        .map(|r| (&r.fit.full, r.fit.chi2))
        .collect();
    for (k, m2, dchi2) in distinct_optima(
        &fit.best.free,
        &fit.best.fisher,
        (&fit.best.full, fit.best.chi2),
        &optima,
    ) {
        let r = &fit.runs[k];
        warnings.push(format!(
            "the joint fit's start {:?} converged to a second optimum (kappa {:.3e}, p {:.4}) {:.0} Fisher sigmas from the best and only {dchi2:.2} higher in chi^2: the posterior may have more than one mode, or a flat ridge between them, and the samplers that start from the best fit's Laplace approximation (auto, importance, smc's default reference, nuts, the ensemble's ball) see one; use --sampler smc with sampler.reference = \"prior\", or nested",
            r.start,
            r.fit.full[Param::LnKappa.index()].exp(),
            r.fit.full[Param::P.index()],
            m2.sqrt()
        ));
    }
    let mut edges = prior_edges("joint", &fit.best, &priors);
    edges.extend(prior_edges("vacuum-only", &fit.vacuum, &priors));
    for e in &edges {
        warnings.push(format!(
            "the {} fit, run inside the priors, stops at the edge {:e} of the prior of {} ({:e}): the data's optimum (from fit.starts) lies outside the prior; {}",
            e.fit,
            e.edge,
            e.param,
            e.value,
            if e.fit == "joint" {
                "the posterior piles up against that edge (widen the prior if the edge is not physical)"
            } else {
                "the vacuum-only model's Laplace evidence is for a peak cut by the prior (rough)"
            }
        ));
    }
    (warnings, edges)
}

/// Where the walkers start: the joint fit's optimum (natural units), inside each prior's
/// support, or an error naming the parameter whose optimum lies outside its prior.
fn start_center(
    plan: &FitPlan,
    drag: &JointTarget<'_>,
    names: &[String],
    fit: &NoisyOutcome,
) -> Result<Vec<f64>> {
    // the fit ran inside the support (within_priors); a clamp takes out the last float step
    // of ln/exp round trips
    let center: Vec<f64> = drag
        .natural(&drag.joint.start())
        .iter()
        .zip(&drag.priors)
        .map(|(c, pr)| {
            let [lo, hi] = pr.support();
            c.clamp(lo, hi)
        })
        .collect();
    for ((n, c), pr) in names.iter().zip(&center).zip(&drag.priors) {
        if !pr.ln_pdf(*c).is_finite() {
            return Err(Error::msg(format!(
                "{}: the joint fit's optimum {n} = {c:.6e} lies outside its prior {pr:?} (fit verdict: {}): widen the prior, or the data do not constrain {n}",
                plan.name(),
                fit.verdict
            )));
        }
    }
    Ok(center)
}

/// The fits that start a sampler, or that Laplace's evidences are taken at: the plan boxed
/// inside its priors' support, the priors, the likelihood's samples, the joint and
/// vacuum-only fits, and (`model.arm = "auto"`) the rung the ladder chose.
pub struct Start {
    pub plan: FitPlan,
    pub priors: [Option<Prior>; NP],
    pub data: crate::inference::model::likelihood::Samples,
    pub fit: NoisyOutcome,
    pub chosen: Option<Prepared>,
    pub fit_wall_s: f64,
}

impl Start {
    /// The starting fits of `plan` (likelihood mode, with priors) on `prep`'s data.
    pub fn new(plan: &FitPlan, prep: &Prepared, progress: &dyn Fn(&str)) -> Result<Start> {
        let lp = plan.likelihood.as_ref().ok_or_else(|| {
            Error::msg(format!(
                "{}: sampling needs the likelihood mode: add [noise] with a known sigma",
                plan.name()
            ))
        })?;
        let priors = plan.priors()?;
        // the fits that start the sampler run inside the priors' support
        let boxed = within_priors(plan, &priors)?;
        let lp = boxed.likelihood.as_ref().unwrap_or(lp);
        let t0 = Instant::now();
        let data = noisy::samples(&prep.data, lp, boxed.t_end)?;
        progress("the joint fit (its optimum starts the sampler)");
        let (fit, chosen) =
            crate::inference::analysis::auto_arm::fit_prepared(&boxed, prep, lp, &data, progress)?;
        let fit_wall_s = t0.elapsed().as_secs_f64();
        Ok(Start {
            priors,
            data,
            fit,
            chosen,
            fit_wall_s,
            plan: boxed,
        })
    }

    /// The drag and the vacuum-only models as sampling targets, each based at its fit's
    /// optimum with the prior-fixed values in place.
    fn targets<'a>(&self, j: &Joint<'a>) -> (JointTarget<'a>, JointTarget<'a>) {
        let fixed_by_prior = self.plan.fixed_by_prior();
        let base = with_fixed(self.fit.best.full, &fixed_by_prior, 0);
        let drag = JointTarget::new(&j.with(true, j.free.clone(), base), &self.priors);
        let vac_free: Vec<Param> = j.free.iter().copied().filter(|p| !p.is_drag()).collect();
        let vbase = with_fixed(self.fit.vacuum.full, &fixed_by_prior, 2);
        let vacuum = JointTarget::new(&j.with(false, vac_free, vbase), &self.priors);
        (drag, vacuum)
    }

    /// Laplace's evidences of the drag and the vacuum-only models at their fits (`None`
    /// where the curvature is singular).
    pub fn laplace(&self, prep: &Prepared) -> Result<(Option<Laplace>, Option<Laplace>)> {
        let prep = self.chosen.as_ref().unwrap_or(prep);
        let lp = self
            .plan
            .likelihood
            .as_ref()
            .expect("Start::new checked it");
        let j = noisy::joint_model(&self.plan, prep, lp, &self.data)?;
        let (drag, vacuum) = self.targets(&j);
        Ok((
            laplace(&drag, &self.fit.best),
            laplace(&vacuum, &self.fit.vacuum),
        ))
    }

    /// The forward model the fits ran on, `arm@window` or `dop853@<rtol>`.
    pub fn forward_model(&self, prep: &Prepared) -> String {
        let prep = self.chosen.as_ref().unwrap_or(prep);
        crate::inference::analysis::auto_arm::model_id(&self.plan, prep)
    }
}

/// Sample the plan's posterior (and, for nested sampling, both models' evidence).
///
/// The same short noisy injection as `compare`'s example, sampled by `auto` (importance
/// sampling from the fit's Laplace approximation, SMC where its k-hat or ESS fails): the
/// diagnostics pass and kappa's 90% interval holds the injection:
///
/// ```
/// use sinfonia::inference::analysis::sample::sample;
/// use sinfonia::inference::config::plan::FitPlan;
/// use sinfonia::inference::sampling::SamplerKind;
/// use std::path::Path;
///
/// let spec = r#"
///     name = "doc-example"
///     [system]
///     frac = 0.05
///     [data]
///     source = "truth"
///     kappa = 3e-6
///     p = 1.0
///     [noise]
///     sigma = 1e-2
///     [vacuum]
///     free = ["phi0", "time_scale", "eps"]
///     [vacuum.prior]
///     time_scale = 1e-4
///     eps = 1e-2
///     [fit]
///     starts = [[3e-6, 1.0]]
///     [prior]
///     kappa = { dist = "log-uniform", min = 1e-9, max = 1e-5 }
///     p = { dist = "uniform", min = -2.0, max = 6.0 }
/// "#;
/// let plan = FitPlan::parse(spec, "<doc>")?;
/// let (prep, _warnings) = sinfonia::cli::fit::prepare_quiet(&plan, Path::new("."), None)?;
/// let run = sample(&plan, &prep, SamplerKind::Auto, Some(1), &|_| {}, None)?;
/// assert!(run.report.converged);
/// let kappa = &run.report.params[0];
/// assert_eq!(kappa.name, "kappa");
/// assert!(kappa.q05 < 3e-6 && 3e-6 < kappa.q95, "{} .. {}", kappa.q05, kappa.q95);
/// # Ok::<(), sinfonia::error::Error>(())
/// ```
pub fn sample(
    plan: &FitPlan,
    prep: &Prepared,
    kind: SamplerKind,
    seed: Option<u64>,
    progress: &dyn Fn(&str),
    tick: Option<&dyn Fn(usize, usize, f64)>,
) -> Result<SampleRun> {
    let start = Start::new(plan, prep, progress)?;
    sample_from(start, prep, kind, seed, progress, tick)
}

/// [`sample`] from fits already made ([`Start::new`]).
pub fn sample_from(
    start: Start,
    prep: &Prepared,
    kind: SamplerKind,
    seed: Option<u64>,
    progress: &dyn Fn(&str),
    tick: Option<&dyn Fn(usize, usize, f64)>,
) -> Result<SampleRun> {
    let plan = &start.plan;
    let lp = plan.likelihood.as_ref().expect("Start::new checked it");
    let priors = start.priors;
    let sm = plan.spec.sampler;
    let seed = seed.unwrap_or(sm.seed);
    let fit_wall_s = start.fit_wall_s;
    // model.arm = "auto": the sampler runs on the rung the ladder chose
    let prep = start.chosen.as_ref().unwrap_or(prep);
    let data = &start.data;
    let j = noisy::joint_model(plan, prep, lp, data)?;
    let (drag, vacuum) = start.targets(&j);
    let fit = &start.fit;
    let lap = laplace(&drag, &fit.best);
    let vlap = laplace(&vacuum, &fit.vacuum);
    let names = drag.names();
    let errs = fisher_errors(&fit.best);
    let center = start_center(plan, &drag, &names, &fit)?;
    let t1 = Instant::now();
    let errors: Vec<Option<f64>> = names
        .iter()
        .map(|n| errs.get(n.as_str()).copied())
        .collect();
    let supports: Vec<[f64; 2]> = drag.priors.iter().map(|p| p.support()).collect();
    let cov = natural_covariance(&drag, &fit.best).map(|(_, c)| c);
    let vac = natural_covariance(&vacuum, &fit.vacuum);
    let problem = Problem {
        drag: &drag,
        vacuum: &vacuum,
        gradient: Some(&drag),
        names: &names,
        center: &center,
        errors: &errors,
        supports: &supports,
        covariance: cov.as_deref(),
        vacuum_center: vac.as_ref().map(|(c, _)| c.as_slice()),
        vacuum_covariance: vac.as_ref().map(|(_, v)| v.as_slice()),
    };
    let settings = Settings {
        walkers: sm.walkers,
        max_steps: sm.max_steps,
        tau_multiple: sm.tau_multiple,
        ball: sm.ball,
        live: sm.live,
        nested_moves: sm.nested_moves,
        draws: sm.draws,
        particles: sm.particles,
        prior_reference: sm.reference == crate::inference::config::schema::SmcReference::Prior,
        seed,
    };
    let run = sampling::run(kind, &problem, &settings, progress, tick).map_err(Error::msg)?;
    let posterior = run.posterior;
    let sample_wall_s = t1.elapsed().as_secs_f64();
    let mut injection: BTreeMap<&str, f64> = match prep.injection {
        // vacuum data carry no drag to mark (kappa = 0 lies outside a log prior)
        Some(inj) if inj.kappa > 0.0 && inj.force.is_none() => {
            [("kappa", inj.kappa), ("p", inj.p)].into_iter().collect()
        }
        Some(_) => BTreeMap::new(),
        None => BTreeMap::new(),
    };
    // synthesised data (in code units) were made with the system's own vacuum: phase offset
    // 0, time scale 1, the system's eps, and the injected line-of-sight acceleration
    if let (Some(inj), None) = (prep.injection, &plan.physical) {
        injection.extend([
            ("phi0", 0.0),
            ("time_scale", 1.0),
            ("eps", prep.sys.eps),
            ("accel", inj.a_los),
        ]);
    }
    let truths: Vec<Option<f64>> = names
        .iter()
        .map(|n| injection.get(n.as_str()).copied())
        .collect();
    let params = param_summaries(&names, &posterior, &errs, &truths, &drag.priors);
    let ln_bf_laplace = laplace_bayes_factor(lap.as_ref(), vlap.as_ref());
    let ln_evidence = match (&run.evidence, &lap) {
        (Some(e), _) => Some((e.ln_z, Some(e.ln_z_err))),
        (None, Some(l)) => Some((l.ln_z, None)),
        _ => None,
    };
    let ln_bayes_factor = run
        .evidence
        .map(|e| e.ln_bayes_factor().0)
        .or(ln_bf_laplace);
    let fixed: Vec<(String, f64)> = Param::ALL
        .iter()
        .filter(|p| !drag.joint.free.contains(p))
        .filter(|p| noisy::reported(**p, &[], drag.joint.base[p.index()]))
        .map(|p| (p.name().to_string(), p.natural(drag.joint.base[p.index()])))
        .collect();
    let drag_prior = names
        .iter()
        .zip(&drag.priors)
        .filter(|(n, _)| *n == "kappa" || *n == "p")
        .map(|(n, p)| (n.clone(), *p))
        .collect();
    let (mut warnings, edges) = start_warnings(plan, &fit, &priors);
    warnings.extend(run.warnings);
    let (ev_warnings, evidence_failed) = evidence_warnings(
        kind,
        run.evidence.as_ref(),
        lap.as_ref(),
        vlap.as_ref(),
        &edges,
        run.converged,
        &Seen {
            shape: gaussian_shape(&params, &center),
            best_ln_l: posterior
                .ln_likelihood
                .iter()
                .copied()
                .filter(|l| l.is_finite())
                .reduce(f64::max),
            dim: names.len(),
        },
    );
    warnings.extend(ev_warnings);
    let report = SampleReport {
        spec: plan.name().into(),
        sampler: kind,
        seed,
        samples: posterior.samples.len(),
        params,
        laplace: lap,
        vacuum_laplace: vlap,
        ln_bayes_factor_laplace: ln_bf_laplace,
        evidence: run.evidence,
        ln_bayes_factor_sampler: run.evidence.map(|e| {
            let (b, err) = e.ln_bayes_factor();
            [b, err]
        }),
        converged: run.converged && !evidence_failed,
        diagnostics: run.diagnostics,
        drag_prior,
        fit_wall_s,
        sample_wall_s,
        fit_verdict: fit.verdict.to_string(),
        fit_converged: fit.converged,
        optimum_outside_prior: edges,
        warnings,
        model_budget: fit.report.model_budget.clone(),
        forward_model: crate::inference::analysis::auto_arm::model_id(plan, prep),
        arm_choice: fit.report.arm_choice.clone(),
    };
    let priors = names
        .iter()
        .cloned()
        .zip(drag.priors.iter().copied())
        .collect();
    drop((drag, vacuum, j));
    Ok(SampleRun {
        priors,
        report,
        posterior,
        truths,
        fixed,
        ln_evidence,
        ln_bayes_factor,
        fit: start.fit,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two parameters of unit Fisher width: a start 8 sigmas away with chi^2 2 higher is a
    /// second mode (reported once, though two starts found it); one 3 sigmas away is the same
    /// peak; one 8 sigmas away but 30 higher in chi^2 is not worth a warning.
    #[test]
    fn a_second_optimum_nearly_as_good_is_found_once() {
        let free = [Param::LnKappa, Param::P];
        let fisher = nalgebra::DMatrix::<f64>::identity(2, 2);
        let best = [0.0; NP];
        let at = |k: f64, p: f64| {
            let mut x = [0.0; NP];
            x[Param::LnKappa.index()] = k;
            x[Param::P.index()] = p;
            x
        };
        let (a, b, c, e) = (at(8.0, 0.0), at(8.1, 0.1), at(0.0, 3.0), at(0.0, -8.0));
        let others = [(&c, 100.5), (&a, 102.0), (&b, 102.1), (&e, 130.0)];
        let found = distinct_optima(&free, &fisher, (&best, 100.0), &others);
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].0, 1);
        assert!((found[0].1 - 64.0).abs() < 1e-12 && (found[0].2 - 2.0).abs() < 1e-12);
    }

    fn lap(ln_l_max: f64, ln_prior_at_max: f64) -> Laplace {
        Laplace {
            ln_z: ln_l_max + ln_prior_at_max,
            ln_l_max,
            ln_prior_at_max,
            ln_det: 0.0,
        }
    }

    /// Issue 29.13: where Laplace's vacuum evidence is -inf because the fit's optimum lies
    /// outside the prior, the warning says so and does not blame the sampler's walk; the
    /// Laplace Bayes factor is then undefined (None), not inf. A finite Laplace far from the
    /// sampler's value still blames the sampler.
    #[test]
    fn an_infinite_laplace_evidence_is_not_blamed_on_the_sampler() {
        let ev = Evidence {
            ln_z: 10.0,
            ln_z_err: 0.5,
            vacuum_ln_z: -20.0,
            vacuum_ln_z_err: 0.5,
        };
        let (a, outside, fails) = (
            lap(11.0, -1.0),
            lap(-15.0, f64::NEG_INFINITY),
            lap(f64::NEG_INFINITY, -1.0),
        );
        let w = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&outside),
            &[],
            false,
            &NONE,
        )
        .0;
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("vacuum only") && w[0].contains("outside the prior"),
            "{w:?}"
        );
        assert!(!w[0].contains("missed"), "{w:?}");
        let w = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&fails),
            &[],
            false,
            &NONE,
        )
        .0;
        assert!(w[0].contains("the model fails"), "{w:?}");
        assert_eq!(laplace_bayes_factor(Some(&a), Some(&outside)), None);
        assert_eq!(
            laplace_bayes_factor(Some(&a), Some(&lap(-19.0, -1.0))),
            Some(30.0)
        );
        let far = lap(-50.0, -1.0);
        let w = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&far),
            &[],
            false,
            &NONE,
        )
        .0;
        assert!(
            w.len() == 1 && w[0].contains("missed the likelihood's peak"),
            "{w:?}"
        );
        // the same gap where the vacuum-only fit stopped on a prior's edge is Laplace's
        let edge = PriorEdge {
            fit: "vacuum-only",
            param: "eps".into(),
            value: 1.0,
            edge: 1.0,
        };
        let w = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&far),
            &[edge],
            false,
            &NONE,
        )
        .0;
        assert!(
            w.len() == 1 && w[0].contains("prior's edge in eps") && !w[0].contains("missed"),
            "{w:?}"
        );
        // a passed run's gap is put on Laplace, with a cross-check asked
        let (w, failed) = evidence_warnings(
            SamplerKind::Smc,
            Some(&ev),
            Some(&a),
            Some(&far),
            &[],
            true,
            &NONE,
        );
        assert!(
            !failed
                && w.len() == 1
                && w[0].contains("suspect")
                && w[0].contains("sampler.particles"),
            "{w:?}"
        );
    }

    const NONE: Seen = Seen {
        shape: None,
        best_ln_l: None,
        dim: 5,
    };

    fn summary(median: f64, fisher: f64, ratio: f64) -> ParamSummary {
        ParamSummary {
            name: "x".into(),
            median,
            q05: median - ratio * fisher,
            q95: median + ratio * fisher,
            mean: median,
            std: fisher,
            fisher_err: Some(fisher),
            half90_over_fisher: Some(ratio),
            injection: None,
            prior: Prior::Uniform {
                min: -1e9,
                max: 1e9,
            },
        }
    }

    /// Session 8's failure: slice nested sampling put the paper's drag evidence 18 nats below
    /// Laplace's, with every diagnostic passed and a posterior whose 90% half-widths were
    /// 1.55-1.62 Fisher errors. Where the sampler's own posterior is the Gaussian Laplace
    /// integrates, the gap is the sampler's: its evidence is failed and the warning says
    /// "do not trust". A ratio outside [1.3, 2.0] (kappa piled at its edge on vacuum data) or a
    /// median off the fit's optimum leaves the blame open, as before; a fit on a prior's edge
    /// keeps it on Laplace.
    #[test]
    fn a_gaussian_posterior_far_from_laplace_fails_the_sampler() {
        let params = [summary(1.0, 0.1, 1.57), summary(-2.0, 0.5, 1.62)];
        let shape = gaussian_shape(&params, &[1.01, -2.1]);
        let (lo, hi, off) = shape.expect("gaussian");
        assert!((lo - 1.57).abs() < 1e-12 && (hi - 1.62).abs() < 1e-12);
        assert!((off - 0.2).abs() < 1e-9, "{off}");
        assert!(
            gaussian_shape(&params, &[1.2, -2.0]).is_none(),
            "2 sigmas off"
        );
        let piled = [summary(1.0, 0.1, 1e-3), summary(-2.0, 0.5, 1.6)];
        assert!(gaussian_shape(&piled, &[1.0, -2.0]).is_none());
        let mut no_fisher = params.clone();
        no_fisher[1].fisher_err = None;
        assert!(gaussian_shape(&no_fisher, &[1.0, -2.0]).is_none());

        let ev = Evidence {
            ln_z: 242692.3,
            ln_z_err: 0.8,
            vacuum_ln_z: -299006.0,
            vacuum_ln_z_err: 0.56,
        };
        let (a, v) = (lap(242760.0, -49.4), lap(-298972.0, -34.3));
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&v),
            &[],
            true,
            &Seen {
                shape,
                best_ln_l: None,
                dim: 2,
            },
        );
        assert!(failed, "{w:?}");
        assert!(
            w.len() == 1
                && w[0].contains("is wrong although its diagnostics passed")
                && w[0].contains("do not trust")
                && w[0].contains("sampler.live"),
            "{w:?}"
        );
        // the same gap without the shape: blame open, not failed
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&v),
            &[],
            true,
            &NONE,
        );
        assert!(!failed && w[0].contains("suspect"), "{w:?}");
        // and within the tolerance nothing is said
        let close = lap(242760.0, -67.0);
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&close),
            Some(&v),
            &[],
            true,
            &Seen {
                shape,
                best_ln_l: None,
                dim: 2,
            },
        );
        assert!(!failed && w.is_empty(), "{w:?}");
        // a fit on a prior's edge: Laplace's
        let edge = PriorEdge {
            fit: "joint",
            param: "kappa".into(),
            value: 1e-14,
            edge: 1e-14,
        };
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&v),
            &[edge],
            true,
            &Seen {
                shape,
                best_ln_l: None,
                dim: 2,
            },
        );
        assert!(!failed && w[0].contains("prior's edge in kappa"), "{w:?}");
    }

    /// Session 9's short-span case: nested sampling settled on a second mode (p = -8.5
    /// against the fit's 1.69), 26 nats below SMC's evidence, with its diagnostics passed,
    /// a non-Gaussian posterior, and its best draw 12.5 below the fit's optimum. Its best draw far below the fit's optimum fails it; a
    /// best draw near the optimum (a posterior that reached the peak) does not.
    #[test]
    fn a_sampler_whose_draws_never_reach_the_fit_is_failed() {
        let ev = Evidence {
            ln_z: 80797.6,
            ln_z_err: 0.7,
            vacuum_ln_z: 77908.5,
            vacuum_ln_z_err: 0.5,
        };
        let (a, v) = (lap(80870.0, -44.0), lap(77940.0, -31.3));
        let seen = |best: f64| Seen {
            shape: None,
            best_ln_l: Some(best),
            dim: 5,
        };
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&v),
            &[],
            true,
            &seen(80842.0),
        );
        assert!(failed, "{w:?}");
        assert!(
            w[0].contains("best draw has ln L 28.0 below the fit's optimum")
                && w[0].contains("do not trust"),
            "{w:?}"
        );
        // a best draw 7.4 below (inside d/2 + 5 = 7.5): not called missed
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&a),
            Some(&v),
            &[],
            true,
            &seen(80862.6),
        );
        assert!(!failed && w[0].contains("suspect"), "{w:?}");
        // an evidence above Laplace's is not a missed peak
        let low = lap(80870.0, -90.0);
        let (w, failed) = evidence_warnings(
            SamplerKind::Nested,
            Some(&ev),
            Some(&low),
            Some(&v),
            &[],
            true,
            &seen(80842.0),
        );
        assert!(!failed && !w[0].contains("best draw"), "{w:?}");
    }
}
