//! Model selection on one phase history (issue 33.3): each competing model fitted, its
//! evidence taken by Laplace at its fit or by a sampler, and the table of evidences, Bayes
//! factors against the best, goodness of fit, verdicts and the correlations that make two
//! models degenerate.
//!
//! The models are the joint model's own variants, on the same samples, noise model and
//! priors: `vacuum` (the spec's free vacuum parameters), `accel` (the same with the
//! line-of-sight acceleration freed), `power-law` (the drag `-kappa r^-p v` on top) and
//! `power-law+accel`. Two fits (the drag fit and the vacuum-only fit that every start of the
//! joint fit runs) give two models each, so four models cost two starting fits
//! ([`Start::new`]) and, with a sampler, two sampling runs.
//!
//! Why the evidences are comparable: every model's likelihood is the same chi^2 of the same
//! samples, and the parameters the models share carry the same priors; a model's evidence
//! then differs from another's only by its fit and its own parameters' Occam factors. The
//! line-of-sight acceleration's prior is the spec's (`[prior] accel` or the Gaussian width
//! `vacuum.prior.accel`), and where the spec gives none, uniform over `vacuum.accel_bounds`
//! (stated in the report's notes): the Bayes factor between "drag" and "acceleration" carries
//! that volume, as it carries the drag's (kappa log-uniform, p uniform over their bounds).
//!
//! The free rate and the environment families (SPEC 7) are not models of this command yet:
//! the free rate is fitted with the vacuum parameters fixed (its evidence would not compare
//! with these), and the joint model has only the power law's two rate slots; naming them is
//! refused with that reason rather than answered by something else.

use crate::error::{Error, Result};
use crate::inference::analysis::prepare::Prepared;
use crate::inference::analysis::sample::{prior_edges, sample_from, Start};
use crate::inference::config::plan::{FitPlan, Injection};
use crate::inference::model::likelihood::{Param, NP};
use crate::inference::model::priors::Prior;
use crate::inference::sampling::SamplerKind;
use crate::inference::solve::joint::JointFit;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// A model of the comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum ModelName {
    #[serde(rename = "vacuum")]
    Vacuum,
    #[serde(rename = "accel")]
    Accel,
    #[serde(rename = "power-law")]
    PowerLaw,
    #[serde(rename = "power-law+accel")]
    PowerLawAccel,
    /// The power law with the opposite sign, `+kappa r^-p v`: a force along the velocity
    /// that adds energy (an outward migration torque on circles, SPEC 7's torque with
    /// `K = -kappa`), reported with its signed amplitude `kappa < 0`.
    #[serde(rename = "thrust")]
    Thrust,
}

/// Names the issue lists that are not models of `compare` yet, with the reason.
const NOT_YET: [(&str, &str); 7] = [
    ("free-rate", "the free rate is fitted with the vacuum parameters fixed (model.rate in `sinfonia fit`), so its evidence is not comparable with these models' (vacuum parameters free); fit it with `sinfonia fit` for its rate curve"),
    ("ostriker", "an environment force is an injection only (`[data] force`): the joint model fits the power law's two rate parameters, not (A, alpha, c_s)"),
    ("eddington", "an environment force is an injection only (`[data] force`); Eddington accretion is the power law at p = 0 (`power-law`)"),
    ("bondi", "an environment force is an injection only (`[data] force`): the joint model does not fit (B, alpha)"),
    ("torque", "an environment force is an injection only (`[data] force`); on circles a torque is the power law, an inward one (K > 0) `power-law` and an outward one (K < 0, energy gained) `thrust`"),
    ("edge", "an environment force is an injection only (`[data] force`): the joint model does not fit (r_edge, w)"),
    ("bondi-hoyle", "an environment force is an injection only (`[data] force`): the joint model does not fit (B, alpha)"),
];

impl ModelName {
    pub const ALL: [ModelName; 5] = [
        ModelName::Vacuum,
        ModelName::Accel,
        ModelName::PowerLaw,
        ModelName::PowerLawAccel,
        ModelName::Thrust,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ModelName::Vacuum => "vacuum",
            ModelName::Accel => "accel",
            ModelName::PowerLaw => "power-law",
            ModelName::PowerLawAccel => "power-law+accel",
            ModelName::Thrust => "thrust",
        }
    }

    /// Whether the line-of-sight acceleration is fitted.
    pub fn accel(self) -> bool {
        matches!(self, ModelName::Accel | ModelName::PowerLawAccel)
    }

    /// Whether the drag is fitted (of either sign).
    pub fn drag(self) -> bool {
        matches!(
            self,
            ModelName::PowerLaw | ModelName::PowerLawAccel | ModelName::Thrust
        )
    }

    /// Whether the drag's sign is reversed (a force that adds energy).
    pub fn outward(self) -> bool {
        self == ModelName::Thrust
    }

    /// A comma-separated list (`--models`): each name once, in the order given.
    pub fn parse_list(list: &str) -> Result<Vec<ModelName>> {
        let mut out: Vec<ModelName> = Vec::new();
        for raw in list.split(',') {
            let s = raw.trim();
            if s.is_empty() {
                return Err(Error::domain(
                    "models",
                    list,
                    "an empty model name (a stray comma?)",
                ));
            }
            let m = match ModelName::ALL.iter().find(|m| m.name() == s) {
                Some(m) => *m,
                None => {
                    if let Some((_, why)) = NOT_YET.iter().find(|(n, _)| *n == s) {
                        return Err(Error::domain(
                            "models",
                            s,
                            &format!("not a model of `sinfonia compare` yet: {why}"),
                        ));
                    }
                    let known: Vec<&str> = ModelName::ALL.iter().map(|m| m.name()).collect();
                    return Err(Error::domain(
                        "models",
                        s,
                        &format!("unknown model (known: {})", known.join(", ")),
                    ));
                }
            };
            if out.contains(&m) {
                return Err(Error::domain("models", s, "named twice"));
            }
            out.push(m);
        }
        Ok(out)
    }
}

/// How the evidences are taken.
#[derive(Clone, Copy, Debug)]
pub enum Method {
    /// SPEC 6's Laplace formula at each model's fit (an approximation, labelled so).
    Laplace,
    /// A sampler's evidence (both models of a fit from one run).
    Sampler(SamplerKind),
}

/// One model's row.
#[derive(Clone, Debug, Serialize)]
pub struct ModelResult {
    pub name: ModelName,
    /// ln Z (natural log of the evidence); `None` where it could not be taken (a singular
    /// curvature, or an optimum outside the prior).
    pub ln_evidence: Option<f64>,
    /// Its error (a sampler's); `None` for Laplace, which has no error estimate of its own.
    pub ln_evidence_err: Option<f64>,
    /// `"laplace"` (the approximation) or the sampler's name.
    pub method: String,
    /// `ln Z - ln Z(best)`.
    pub ln_bayes_factor_vs_best: Option<f64>,
    /// chi^2 of the samples at the model's fit, its degrees of freedom, their ratio, and the
    /// excess over the dof in units of its standard deviation `sqrt(2 dof)`.
    pub chi2: f64,
    pub dof: usize,
    pub chi2_dof: f64,
    pub chi2_excess_sigma: f64,
    /// A drag model's: the joint fit's verdict (detected, null, out-of-class, ...); a
    /// vacuum model's: whether its chi^2 is consistent with the noise (`adequate` within 3
    /// sigma of the dof, else `misfit`).
    pub verdict: String,
    pub reasons: Vec<String>,
    /// The free parameters at the fit (natural units; phi0 in orbital rad) and their Fisher
    /// 1-sigma errors.
    pub params: BTreeMap<String, f64>,
    pub errors: BTreeMap<String, f64>,
    /// Every pair's correlation at the fit (`"a,b"`, from the Fisher covariance).
    pub correlations: BTreeMap<String, f64>,
    /// Whether the fit converged and (with a sampler) its diagnostics passed; with Laplace,
    /// also whether the approximation stands (`laplace_trusted`).
    pub converged: bool,
    pub laplace_trusted: bool,
    pub warnings: Vec<String>,
}

/// What `sinfonia compare` reports.
#[derive(Clone, Debug, Serialize)]
pub struct CompareReport {
    pub spec: String,
    pub samples: usize,
    pub forward_model: String,
    pub method: String,
    pub models: Vec<ModelResult>,
    /// The model with the highest evidence.
    pub best: Option<String>,
    /// The priors of the models' own parameters (the Occam factors' scale).
    pub priors: BTreeMap<String, Prior>,
    /// The injection, where the data were synthesised.
    pub injection: Option<Injection>,
    /// What the table cannot say on its own: degeneracies, unresolved choices, priors
    /// chosen for the user.
    pub notes: Vec<String>,
    pub wall_s: f64,
}

/// One model's residual series (data minus model, orbital rad) at its fit.
pub struct Residuals {
    pub name: ModelName,
    pub t: Vec<f64>,
    pub r: Vec<f64>,
}

pub struct CompareRun {
    pub report: CompareReport,
    pub residuals: Vec<Residuals>,
}

/// The plan with the line-of-sight acceleration free (`accel`) or fixed at the spec's value,
/// and, where it is freed without a prior, its prior uniform over its bounds (returned).
pub fn variant(plan: &FitPlan, accel: bool) -> Result<(FitPlan, Option<Prior>)> {
    let mut v = plan.clone();
    let lp = v.likelihood.as_mut().ok_or_else(|| {
        Error::msg(format!(
            "{}: compare needs the likelihood mode: add [noise] with a known sigma and [vacuum] free = [...]",
            plan.name()
        ))
    })?;
    let mut chosen = None;
    let mut given = v.spec.prior.unwrap_or_default();
    lp.accel.free = accel;
    if accel {
        if lp.accel.prior.is_none() && given.accel.is_none() {
            let [min, max] = lp.accel.bounds;
            let pr = Prior::Uniform { min, max };
            given.accel = Some(pr);
            chosen = Some(pr);
        }
        lp.accel.value = lp.accel.value.clamp(lp.accel.bounds[0], lp.accel.bounds[1]);
    } else {
        given.accel = None;
        lp.accel.prior = None;
    }
    v.spec.prior = Some(given);
    Ok((v, chosen))
}

/// Every pair's correlation from a fit's covariance.
fn correlations(fit: &JointFit) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    let Some(c) = &fit.cov else { return out };
    for i in 0..fit.free.len() {
        for j in i + 1..fit.free.len() {
            let d = (c[(i, i)] * c[(j, j)]).sqrt();
            if d > 0.0 {
                out.insert(
                    format!("{},{}", fit.free[i].name(), fit.free[j].name()),
                    c[(i, j)] / d,
                );
            }
        }
    }
    out
}

/// Why Laplace's evidence at `fit` cannot be trusted: the fit stopped at a prior's edge
/// (the peak is cut by the prior), or a parameter's Fisher width is so wide that +-3 sigma
/// does not fit inside its prior's support (the Gaussian Laplace integrates spills out of
/// the prior; on a drag degenerate with the acceleration its volume was 4.4 nats too high
/// against SMC's on tests/fixtures/sample-short.toml).
fn laplace_doubts(fit: &JointFit, priors: &[Option<Prior>; NP]) -> Vec<String> {
    let mut out: Vec<String> = prior_edges("fit", fit, priors)
        .into_iter()
        .map(|e| {
            format!(
                "its fit stops at the edge {:e} of the prior of {}: Laplace integrates a peak cut by the prior",
                e.edge, e.param
            )
        })
        .collect();
    let Some(c) = &fit.cov else { return out };
    for (k, par) in fit.free.iter().enumerate() {
        let Some(pr) = priors[par.index()] else {
            continue;
        };
        let [lo, hi] = pr.support();
        let width = par.internal(hi) - par.internal(lo);
        let sd = c[(k, k)].max(0.0).sqrt();
        if 6.0 * sd > width {
            out.push(format!(
                "the Fisher width of {} ({sd:.3e}{}) is {:.2} of its prior's support: the Gaussian Laplace integrates spills out of the prior",
                par.name(),
                if par.is_log() { " in ln" } else { "" },
                sd / width
            ));
        }
    }
    out
}

/// The outward power law's row with its signed amplitude: the fit's kappa is the magnitude of
/// `+kappa r^-p v`, reported as the drag amplitude `-kappa` (negative: energy gained), its
/// correlations with it turned accordingly.
fn signed_amplitude(r: &mut ModelResult) {
    if let Some(k) = r.params.get_mut("kappa") {
        *k = -*k;
    }
    for (pair, c) in r.correlations.iter_mut() {
        if pair.split(',').any(|p| p == "kappa") {
            *c = -*c;
        }
    }
    // the joint fit's verdict text names its force a drag
    for x in r.reasons.iter_mut() {
        *x = x.replace(" sigma drag ", " sigma thrust ");
    }
    r.reasons.push(
        "kappa < 0: the fitted force is +|kappa| r^-p v, along the velocity; it adds energy (an outward migration torque K = kappa on circles, SPEC 7), never a drag".into(),
    );
}

/// A model's row from its fit (the evidence filled in by the caller).
fn row(name: ModelName, fit: &JointFit, drag_verdict: (&str, &[String])) -> ModelResult {
    let dof = fit.dof.max(1);
    let chi2 = fit.chi2_data;
    let excess = (chi2 - dof as f64) / (2.0 * dof as f64).sqrt();
    let (verdict, reasons) = if name.drag() {
        (drag_verdict.0.to_string(), drag_verdict.1.to_vec())
    } else if excess <= 3.0 {
        ("adequate".to_string(), Vec::new())
    } else {
        (
            "misfit".to_string(),
            vec![format!(
                "chi^2 exceeds its dof by {excess:.1} standard deviations: the model leaves signal in the residual"
            )],
        )
    };
    let natural = fit.natural();
    let errors = fit.errors();
    let mut params = BTreeMap::new();
    let mut errs = BTreeMap::new();
    for (k, p) in fit.free.iter().enumerate() {
        params.insert(p.name().to_string(), natural[k]);
        if let Some(e) = &errors {
            errs.insert(p.name().to_string(), e[k]);
        }
    }
    let mut warnings = Vec::new();
    if !fit.run.converged {
        warnings.push("its fit did not converge: the evidence is at an unconverged optimum".into());
    }
    ModelResult {
        name,
        ln_evidence: None,
        ln_evidence_err: None,
        method: String::new(),
        ln_bayes_factor_vs_best: None,
        chi2,
        dof,
        chi2_dof: chi2 / dof as f64,
        chi2_excess_sigma: excess,
        verdict,
        reasons,
        params,
        errors: errs,
        correlations: correlations(fit),
        converged: fit.run.converged,
        laplace_trusted: true,
        warnings,
    }
}

/// Fit (and, with a sampler, sample) each model on `prep`'s data.
///
/// A strong drag (kappa = 3e-6, p = 1) over 5% of t_coal, white noise of 1e-2 rad, the
/// vacuum's phase offset, clock and coupling free with priors: on so short a span the free
/// vacuum absorbs much of the drag, yet the power law is best by Laplace's evidence (what
/// `sinfonia compare` prints as a table):
///
/// ```
/// use sinfonia::inference::analysis::compare::{compare, Method, ModelName};
/// use sinfonia::inference::config::plan::FitPlan;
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
/// let models = [ModelName::Vacuum, ModelName::PowerLaw];
/// let run = compare(&plan, &prep, &models, Method::Laplace, None, &|_| {})?;
/// assert_eq!(run.report.best.as_deref(), Some("power-law"));
/// let vacuum = &run.report.models[0];
/// assert!(vacuum.ln_bayes_factor_vs_best.unwrap() < 0.0);
/// # Ok::<(), sinfonia::error::Error>(())
/// ```
pub fn compare(
    plan: &FitPlan,
    prep: &Prepared,
    models: &[ModelName],
    method: Method,
    seed: Option<u64>,
    progress: &dyn Fn(&str),
) -> Result<CompareRun> {
    if models.is_empty() {
        return Err(Error::domain("models", "", "no model to compare"));
    }
    let t0 = Instant::now();
    let mut rows: Vec<ModelResult> = Vec::new();
    let mut residuals = Vec::new();
    let mut notes = Vec::new();
    let mut priors = BTreeMap::new();
    let mut forward_model = String::new();
    let mut samples = 0;
    // one pair of fits (the drag's and the vacuum-only) per variant of the plan; the
    // outward variant's vacuum-only fit is the plain one's again and is not reported twice
    for (accel, outward) in [(false, false), (true, false), (false, true)] {
        let here: Vec<ModelName> = models
            .iter()
            .copied()
            .filter(|m| m.accel() == accel && m.outward() == outward)
            .filter(|m| !outward || m.drag())
            .collect();
        if here.is_empty() {
            continue;
        }
        let signed;
        let prep = if outward {
            let mut p = prep.clone();
            p.forward.outward = true;
            signed = p;
            &signed
        } else {
            prep
        };
        let (v, chosen) = variant(plan, accel)?;
        if let Some(pr) = chosen {
            notes.push(format!(
                "accel has no prior in the spec: uniform over vacuum.accel_bounds [{:e}, {:e}] (1 / T_u) is used; the Bayes factors of the accel models carry that volume (give [prior] accel to set it)",
                match pr {
                    Prior::Uniform { min, .. } => min,
                    _ => f64::NAN,
                },
                match pr {
                    Prior::Uniform { max, .. } => max,
                    _ => f64::NAN,
                }
            ));
        }
        let pri = v.priors()?;
        for (k, p) in pri.iter().enumerate() {
            let par = Param::ALL[k];
            if let Some(p) = p {
                if par.is_drag() || par == Param::Accel {
                    priors.insert(par.name().to_string(), *p);
                }
            }
        }
        progress(&format!(
            "the {} models' fits",
            here.iter()
                .map(|m| m.name())
                .collect::<Vec<_>>()
                .join(" and ")
        ));
        let start = Start::new(&v, prep, progress)?;
        forward_model = start.forward_model(prep);
        samples = start.data.t.len();
        let (lap, vlap) = start.laplace(prep)?;
        let mut fitted: Vec<(ModelName, ModelResult)> = Vec::new();
        let (evidence, outcome, sampler_name, extra) = match method {
            Method::Laplace => (None, start.fit, "laplace".to_string(), None),
            Method::Sampler(kind) => {
                progress(&format!("sampling ({})", kind.name()));
                let run = sample_from(start, prep, kind, seed, progress, None)?;
                let rep = run.report;
                (
                    rep.evidence,
                    run.fit,
                    kind.name().to_string(),
                    Some((rep.converged, rep.warnings)),
                )
            }
        };
        for m in &here {
            let (fit, l) = if m.drag() {
                (&outcome.best, &lap)
            } else {
                (&outcome.vacuum, &vlap)
            };
            let mut r = row(*m, fit, (outcome.verdict, &outcome.reasons));
            if m.outward() {
                signed_amplitude(&mut r);
            }
            match (&evidence, &extra) {
                (Some(e), Some((conv, w))) => {
                    let (z, ze) = if m.drag() {
                        (e.ln_z, e.ln_z_err)
                    } else {
                        (e.vacuum_ln_z, e.vacuum_ln_z_err)
                    };
                    r.ln_evidence = Some(z);
                    r.ln_evidence_err = Some(ze);
                    r.method = sampler_name.clone();
                    r.converged &= *conv;
                    // the run's warnings on this model's fit, not the other's
                    let other = if m.drag() {
                        "the vacuum-only"
                    } else {
                        "the joint fit"
                    };
                    r.warnings
                        .extend(w.iter().filter(|x| !x.contains(other)).cloned());
                }
                (None, Some((_, w))) => {
                    // a sampler without an evidence of its own (ensemble, NUTS)
                    r.ln_evidence = l.as_ref().map(|l| l.ln_z).filter(|z| z.is_finite());
                    r.method = format!("laplace ({} computes no evidence)", sampler_name);
                    r.warnings.extend(w.iter().cloned());
                }
                _ => {
                    r.ln_evidence = l.as_ref().map(|l| l.ln_z).filter(|z| z.is_finite());
                    r.method = "laplace".into();
                }
            }
            if r.method.starts_with("laplace") {
                let doubts = laplace_doubts(fit, &pri);
                if !doubts.is_empty() {
                    r.converged = false;
                    r.laplace_trusted = false;
                    r.warnings.extend(doubts);
                    r.warnings.push(
                        "Laplace's evidence of this model is not to be trusted: take it by a sampler (--sampler auto)".into(),
                    );
                }
            }
            if r.ln_evidence.is_none() {
                r.warnings.push(
                    "no evidence: a singular curvature at the fit, or its optimum lies outside the prior"
                        .into(),
                );
            }
            residuals.push(Residuals {
                name: *m,
                t: outcome.series.t.clone(),
                r: if m.drag() {
                    outcome.series.drag.clone()
                } else {
                    outcome.series.vacuum.clone()
                },
            });
            fitted.push((*m, r));
        }
        rows.extend(fitted.into_iter().map(|(_, r)| r));
    }
    // the order asked for
    rows.sort_by_key(|r| models.iter().position(|m| *m == r.name));
    residuals.sort_by_key(|r| models.iter().position(|m| *m == r.name));
    // the best among the models whose evidence stands; a higher one that does not is named
    let (best, note) = best_of(&rows);
    notes.extend(note);
    if let Some((_, zb)) = best {
        for r in rows.iter_mut() {
            r.ln_bayes_factor_vs_best = r.ln_evidence.map(|z| z - zb);
        }
    }
    notes.extend(degeneracy_notes(&rows));
    if let Some((b, _)) = best {
        let close: Vec<String> = rows
            .iter()
            .filter(|r| r.name != b && r.converged)
            .filter_map(|r| {
                let d = -r.ln_bayes_factor_vs_best?;
                let err = r
                    .ln_evidence_err
                    .unwrap_or(0.0)
                    .hypot(row_err(&rows, b).unwrap_or(0.0));
                (d <= 1.0 + 2.0 * err).then(|| format!("{} (ln BF {:.2})", r.name.name(), -d))
            })
            .collect();
        if !close.is_empty() {
            notes.push(format!(
                "the data do not choose between {} and {}: within 1 nat (plus twice the evidences' errors) of the best",
                b.name(),
                close.join(", ")
            ));
        }
        notes.extend(occam_notes(&rows, b));
        if rows.iter().any(|r| r.method == "laplace") {
            notes.push("the evidences are Laplace's approximation at each fit (no error of its own); pass --sampler for sampled evidences with errors".into());
        }
    }
    Ok(CompareRun {
        report: CompareReport {
            spec: plan.name().to_string(),
            samples,
            forward_model,
            method: match method {
                Method::Laplace => "laplace".into(),
                Method::Sampler(k) => k.name().into(),
            },
            models: rows,
            best: best.map(|(b, _)| b.name().to_string()),
            priors,
            injection: prep.injection,
            notes,
            wall_s: t0.elapsed().as_secs_f64(),
        },
        residuals,
    })
}

/// The model named best: the highest evidence among the models that passed their checks and
/// fit the data (a `misfit` vacuum model, whose chi^2 exceeds its dof by more than 3 sd, is
/// never named: on a drag of 400-2,100 nats whose power-law row failed its Laplace checks the
/// misfit vacuum was named best, `examples/compare_calibration.rs`), and the note to print
/// where a model that did not pass has the highest evidence.
fn best_of(rows: &[ModelResult]) -> (Option<(ModelName, f64)>, Option<String>) {
    let top = |trusted: bool| {
        rows.iter()
            .filter(|r| !trusted || (r.converged && r.verdict != "misfit"))
            .filter_map(|r| r.ln_evidence.map(|z| (r.name, z)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    };
    let best = top(true);
    let note = match (top(false), best) {
        (Some((u, zu)), b) if b.is_none_or(|(b, _)| b != u) => Some(format!(
            "{} has the highest evidence ({zu:.3}) but {}, so it is not named best{}: the choice is provisional until that model's fit or evidence is resolved",
            u.name(),
            if rows.iter().any(|r| r.name == u && r.converged) {
                "it misfits the data (its chi^2 exceeds its dof by more than 3 sd)"
            } else {
                "its checks failed (see its warnings)"
            },
            match b {
                Some((b, _)) => format!("; the best model that passed is {}", b.name()),
                None => "; no model passed its checks and fits the data (a misfit is never named best)".into(),
            }
        )),
        _ => None,
    };
    (best, note)
}

/// The sign of a fitted acceleration: on the paper's drag (kappa = 3e-8, p = 1) the accel
/// model alone fits accel = -5.13e-8 / T_u, on an outward torque of the same size +5.10e-8:
/// a negative acceleration mimics an energy loss, a positive one an energy gain.
///
/// Where the best model and another that passed fit the data alike (their chi^2 within 4,
/// a likelihood ratio under 2 nats) but their evidences differ by more than 1 nat: the Bayes
/// factor is then the priors' Occam factor, not the data's choice. A line-of-sight
/// acceleration and a p ~ 0 drag (Eddington accretion) are degenerate at leading order
/// (-4PN, SPEC 7): on Eddington accretion at the paper's rate (3e-8), accel's Laplace evidence
/// beat the power law's by 6.8 nats with chi^2 equal to 0.5.
fn occam_notes(rows: &[ModelResult], best: ModelName) -> Vec<String> {
    let Some(b) = rows.iter().find(|r| r.name == best) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for r in rows.iter().filter(|r| r.name != best && r.converged) {
        let (Some(bf), d) = (r.ln_bayes_factor_vs_best, r.chi2 - b.chi2) else {
            continue;
        };
        if d.abs() < 4.0 && bf < -1.0 {
            let pair = |x: ModelName, y: ModelName| {
                (b.name == x && r.name == y) || (b.name == y && r.name == x)
            };
            let p0 = pair(ModelName::Accel, ModelName::PowerLaw)
                && [b, r]
                    .iter()
                    .any(|m| match (m.params.get("p"), m.errors.get("p")) {
                        (Some(p), Some(e)) => p.abs() < 3.0 * e.max(0.05),
                        _ => false,
                    });
            let absorbed = pair(ModelName::PowerLaw, ModelName::PowerLawAccel);
            out.push(format!(
                "{} and {} fit the data alike (chi^2 differs by {d:+.2}): the ln BF of {bf:.2} is the priors' Occam factor (their parameters' prior volumes), not a preference of the data{}",
                b.name.name(),
                r.name.name(),
                if p0 {
                    "; a p ~ 0 drag (Eddington accretion) and a line-of-sight acceleration are degenerate at leading order (SPEC 7): which of the two it is rests on the priors, not on this history"
                } else if absorbed {
                    "; the power law absorbs an acceleration at this span: its (kappa, p) may be a drag plus an acceleration (see power-law+accel's correlations), not the drag alone"
                } else {
                    ""
                }
            ));
        }
    }
    for r in rows.iter().filter(|r| r.name.accel()) {
        let (Some(a), Some(e)) = (r.params.get("accel"), r.errors.get("accel")) else {
            continue;
        };
        if a.abs() > 3.0 * e && !r.name.drag() {
            out.push(format!(
                "accel = {a:.4e} +- {e:.2e} in {}: a {} acceleration moves the phase as {} does: an acceleration alone cannot be told from that by this model's fit",
                r.name.name(),
                if *a < 0.0 { "negative" } else { "positive" },
                if *a < 0.0 {
                    "a drag (energy lost)"
                } else {
                    "an energy gain (an outward torque, a negative drag: fit it as `thrust`)"
                }
            ));
        }
    }
    out
}

fn row_err(rows: &[ModelResult], m: ModelName) -> Option<f64> {
    rows.iter().find(|r| r.name == m)?.ln_evidence_err
}

/// Where a fitted acceleration and the drag are nearly the same direction in the data: the
/// two cannot be told apart at this span, and a user reading one model's estimate alone
/// would be misled.
fn degeneracy_notes(rows: &[ModelResult]) -> Vec<String> {
    let mut out = Vec::new();
    for r in rows.iter().filter(|r| r.name == ModelName::PowerLawAccel) {
        for drag in ["kappa", "p"] {
            for key in [format!("{drag},accel"), format!("accel,{drag}")] {
                if let Some(c) = r.correlations.get(&key) {
                    if c.abs() > 0.99 {
                        out.push(format!(
                            "in power-law+accel, corr({drag}, accel) = {c:+.6}: a line-of-sight acceleration and the drag move the phase alike at this span; their estimates in that model are not separately meaningful"
                        ));
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::solve::lm::LmRun;
    use nalgebra::DMatrix;

    /// A converged fit of (ln kappa, p) at (ln 3e-8, 1) with the given 1-sigma widths.
    fn fit_at(x: [f64; 2], sd: [f64; 2]) -> JointFit {
        let mut full = [0.0; NP];
        full[Param::LnKappa.index()] = x[0];
        full[Param::P.index()] = x[1];
        let cov = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            sd[0] * sd[0],
            sd[1] * sd[1],
        ]));
        JointFit {
            free: vec![Param::LnKappa, Param::P],
            full,
            chi2: 100.0,
            chi2_data: 100.0,
            pulls: Vec::new(),
            pull_widths: Vec::new(),
            n: 102,
            dof: 100,
            sigma_hat: None,
            fisher: cov.clone().try_inverse().unwrap(),
            cov: Some(cov),
            run: LmRun {
                x: x.to_vec(),
                chi2: 100.0,
                iterations: 5,
                converged: true,
                status: "converged".into(),
                evals: 5,
                jacobians: 5,
            },
            stage_iterations: 0,
            evals: 5,
            jacobians: 5,
            rms_rad: 0.01,
            max_abs_rad: 0.03,
        }
    }

    fn priors() -> [Option<Prior>; NP] {
        let mut p = [None; NP];
        p[Param::LnKappa.index()] = Some(Prior::LogUniform {
            min: 1e-9,
            max: 1e-5,
        });
        p[Param::P.index()] = Some(Prior::Uniform {
            min: -2.0,
            max: 6.0,
        });
        p
    }

    /// Laplace stands for a peak well inside its prior; it is doubted where p's width is a
    /// sixth of its support (8 / 6 = 1.33: 1.4 doubted, 1.2 not), and where the fit sits on
    /// kappa's lower edge (ln 1e-9).
    #[test]
    fn laplace_is_doubted_at_an_edge_and_where_it_spills_out() {
        let x = [3e-8f64.ln(), 1.0];
        assert!(laplace_doubts(&fit_at(x, [0.1, 1.2]), &priors()).is_empty());
        let d = laplace_doubts(&fit_at(x, [0.1, 1.4]), &priors());
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(d[0].contains("Fisher width of p"), "{d:?}");
        let d = laplace_doubts(&fit_at([1e-9f64.ln(), 1.0], [0.1, 0.1]), &priors());
        assert!(d.len() == 1 && d[0].contains("edge"), "{d:?}");
    }

    fn result(name: ModelName, chi2: f64, ln_z: f64, p: Option<(f64, f64)>) -> ModelResult {
        let mut r = row(
            name,
            &fit_at([3e-8f64.ln(), 1.0], [0.1, 0.1]),
            ("in-class", &[]),
        );
        r.chi2 = chi2;
        r.ln_evidence = Some(ln_z);
        r.params.remove("p");
        r.errors.remove("p");
        if let Some((v, e)) = p {
            r.params.insert("p".into(), v);
            r.errors.insert("p".into(), e);
        }
        r
    }

    /// A drag whose Laplace evidence failed its checks, far above a vacuum that misfits: no
    /// model is named best (the misfit vacuum was, before), and the note says why; with the
    /// vacuum adequate it is named, provisionally.
    #[test]
    fn a_misfit_is_never_named_best() {
        let mut vac = result(ModelName::Vacuum, 1000.0, 0.0, None);
        vac.verdict = "misfit".into();
        let mut pl = result(ModelName::PowerLaw, 100.0, 400.0, None);
        pl.converged = false;
        let (best, note) = best_of(&[vac.clone(), pl.clone()]);
        assert!(best.is_none(), "{best:?}");
        let note = note.unwrap();
        assert!(
            note.contains("power-law has the highest evidence") && note.contains("misfit"),
            "{note}"
        );
        vac.verdict = "adequate".into();
        let (best, note) = best_of(&[vac, pl]);
        assert_eq!(best.map(|b| b.0), Some(ModelName::Vacuum));
        assert!(note
            .unwrap()
            .contains("the best model that passed is vacuum"));
    }

    /// Two models level in chi^2 but 6.8 nats apart in evidence get the Occam note, with the
    /// p ~ 0 degeneracy named for accel against a p = 0 power law and not for p = 1; a pair
    /// 10 apart in chi^2 gets none.
    #[test]
    fn level_fits_apart_in_evidence_are_called_occam() {
        let mk = |p: f64, dchi2: f64| {
            let mut a = result(ModelName::Accel, 100.0, 0.0, None);
            a.ln_bayes_factor_vs_best = Some(0.0);
            let mut b = result(ModelName::Accel, 100.0 + dchi2, -6.8, Some((p, 0.03)));
            b.name = ModelName::PowerLaw;
            b.ln_bayes_factor_vs_best = Some(-6.8);
            vec![a, b]
        };
        let n = occam_notes(&mk(-0.016, 0.5), ModelName::Accel);
        assert!(
            n.len() == 1 && n[0].contains("Occam") && n[0].contains("Eddington"),
            "{n:?}"
        );
        let n = occam_notes(&mk(1.0, 0.5), ModelName::Accel);
        assert!(n.len() == 1 && !n[0].contains("Eddington"), "{n:?}");
        assert!(occam_notes(&mk(0.0, 10.0), ModelName::Accel).is_empty());
    }

    #[test]
    fn model_lists_are_parsed_and_refused_by_name() {
        let m = ModelName::parse_list("power-law, vacuum,accel").unwrap();
        assert_eq!(
            m,
            [ModelName::PowerLaw, ModelName::Vacuum, ModelName::Accel]
        );
        for (bad, want) in [
            ("vacuum,,accel", "empty"),
            ("vacuum,vacuum", "twice"),
            ("drag", "unknown model"),
            ("free-rate", "not a model of `sinfonia compare` yet"),
            ("ostriker", "injection only"),
        ] {
            let e = ModelName::parse_list(bad).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("models"), "{bad}: {e}");
        }
    }
}
