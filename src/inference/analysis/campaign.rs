//! Injection–recovery campaigns (issue 18): many injections drawn from a spec's prior, each
//! with its own noise, each recovered; the credible level of the injected value per
//! parameter, the PP plot with its binomial band, one-sample KS p-values against
//! Uniform(0, 1), and a table of biases (bilby_pipe's `pp_test`).
//!
//! Reproducibility. Injection `k` of a campaign of seed `S` has the seed
//! [`injection_seed`]`(S, k)` (splitmix64 mixing, never the shard or the thread), from which
//! its prior draws, its noise and its sampler's seed follow ([`sub_seed`]); a campaign split
//! into any number of shards ([`Shard`]) computes every injection exactly as one process
//! does, and [`merge`] reads the results in index order, so the merged report is
//! bit-identical however the campaign ran.
//!
//! Recovery. Fast mode: the spec's joint fit (Levenberg–Marquardt from the spec's starts)
//! and its Fisher covariance, a Gaussian posterior in the fit's coordinates (ln kappa, p)
//! truncated to the priors' box; the credible level of the truth is each 1-D marginal's
//! CDF at the truth ([`truncated_bivariate_levels`]). Full mode: the ensemble sampler
//! of `sinfonia sample`, the level the fraction of posterior samples below the truth
//! ([`rank_level`]).

use crate::error::{Error, Result};
use crate::inference::analysis::auto_arm;
use crate::inference::analysis::noisy;
use crate::inference::analysis::prepare::Prepared;
use crate::inference::config::plan::{DataPlan, FitPlan, Injection};
use crate::inference::config::schema::Mode;
use crate::inference::data::noise::NoiseChoice;
use crate::inference::model::budget::{self, ModelBudget};
use crate::inference::model::likelihood::Param;
use crate::inference::model::priors::Prior;
use crate::inference::sampling::SamplerKind;
use crate::inference::solve::joint;
use crate::inference::stats::pp::{
    binomial_band, fisher_combined, ks_pvalue, ks_statistic, pp_curve, pp_grid, rank_level,
    truncated_bivariate_levels,
};
use crate::inference::stats::rng::splitmix64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The format tag of campaign files (manifest, results, merged report).
pub const FORMAT: &str = "sinfonia-campaign-1";

/// The parameters a campaign draws and calibrates, in the joint model's order.
pub const PARAMS: [&str; 2] = [Param::DRAG[0].name(), Param::DRAG[1].name()];

// ---------------------------------------------------------------------------------------
// seeds

/// The seed of injection `index` of a campaign of seed `seed`: a function of the pair alone
/// (never of the shard or the thread that runs it).
pub fn injection_seed(seed: u64, index: u64) -> u64 {
    splitmix64(splitmix64(seed) ^ splitmix64(index ^ 0x5EED_CA3A_16A1_0000))
}

/// The streams of one injection.
pub const STREAM_PRIOR: u64 = 1;
pub const STREAM_NOISE: u64 = 2;
pub const STREAM_SAMPLER: u64 = 3;

/// An injection's seed for one of its streams ([`STREAM_PRIOR`], ...).
pub fn sub_seed(injection_seed: u64, stream: u64) -> u64 {
    splitmix64(injection_seed ^ splitmix64(stream))
}

/// The injected parameters of one injection: one uniform per parameter from the prior
/// stream, through each prior's inverse CDF.
pub fn draw(priors: &[Prior], injection_seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(injection_seed, STREAM_PRIOR));
    priors
        .iter()
        .map(|p| p.from_unit(rng.random::<f64>()))
        .collect()
}

// ---------------------------------------------------------------------------------------
// shards

/// Shard `index` of `count` (`--shard i/n`, 0 <= i < n): the injections (or grid cells)
/// `k` with `k mod n = i`, so that every index belongs to exactly one shard.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// The most shards a campaign or landscape is split into.
pub const MAX_SHARDS: usize = 100_000;

impl Shard {
    /// The whole job as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parse `i/n` (0 <= i < n <= [`MAX_SHARDS`]).
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = |why: &str| Error::domain("shard", s, why);
        let (a, b) = s.split_once('/').ok_or_else(|| {
            bad("expected i/n with 0 <= i < n, e.g. 0/4 (Slurm's array index / the array size)")
        })?;
        let index: usize = a
            .trim()
            .parse()
            .map_err(|_| bad("the shard index i of i/n is not a non-negative integer"))?;
        let count: usize = b
            .trim()
            .parse()
            .map_err(|_| bad("the shard count n of i/n is not a positive integer"))?;
        if count == 0 || count > MAX_SHARDS {
            return Err(bad(&format!(
                "the shard count n must lie in 1 ..= {MAX_SHARDS}"
            )));
        }
        if index >= count {
            return Err(bad(&format!(
                "the shard index must be below the shard count (0 <= i < {count}; shards are numbered from 0)"
            )));
        }
        Ok(Shard { index, count })
    }

    /// Whether index `k` belongs to this shard.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// This shard's indices of `0 .. n`, ascending.
    pub fn indices(&self, n: usize) -> impl Iterator<Item = usize> + '_ {
        (self.index..n).step_by(self.count)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// `--shard` as clap parses it: a malformed shard is a usage error (exit 2).
pub fn shard_arg(s: &str) -> std::result::Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.to_string())
}

// ---------------------------------------------------------------------------------------
// statistics

// ---------------------------------------------------------------------------------------
// files

/// What every shard of a campaign agrees on (`DIR/campaign.json`): a shard that finds a
/// different manifest in its directory refuses to mix its results in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub spec: String,
    /// FNV-1a of the spec file's bytes, hex.
    pub spec_hash: String,
    pub injections: usize,
    pub seed: u64,
    pub mode: Mode,
    pub params: Vec<String>,
    pub priors: Vec<Prior>,
    /// The per-sample noise sigma (rad, orbital phase).
    pub sigma_rad: f64,
    /// The span (`system.frac` of t_coal) and the samples per injection.
    pub frac: f64,
}

/// One injection's result (`DIR/injections/NNNNNN.json`): deterministic (no wall time), so
/// that a shard's file is byte-identical to a one-process run's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InjectionResult {
    pub format: String,
    pub index: usize,
    pub seed: u64,
    pub noise_seed: u64,
    /// `ok`, or `failed` (with `error`): a failed recovery is reported by the merge, never
    /// dropped silently.
    pub status: String,
    #[serde(default)]
    pub error: Option<String>,
    /// The injected values (natural units, [`PARAMS`] order).
    pub truth: Vec<f64>,
    /// The posterior's centre (fast: the fit; full: the median), natural units.
    #[serde(default)]
    pub estimate: Vec<f64>,
    /// The posterior's standard deviation in the fit's coordinates (ln kappa, p).
    #[serde(default)]
    pub sd_internal: Vec<f64>,
    /// The credible level of the truth per parameter (the posterior CDF there).
    #[serde(default)]
    pub credible_level: Vec<f64>,
    /// The optimiser converged (fast), the chains did (full).
    #[serde(default)]
    pub converged: bool,
    /// chi^2 per degree of freedom of the fit (fast mode).
    #[serde(default)]
    pub chi2_dof: Option<f64>,
    /// The forward model's error budget at the fit (fast mode; model::budget): the shift of
    /// each drag parameter it causes, in Fisher errors ([`PARAMS`] order), the chi^2 it leaves
    /// after the fit, and whether that makes the injection model-limited.
    #[serde(default)]
    pub model_bias_sigma: Option<Vec<f64>>,
    #[serde(default)]
    pub model_error_chi2_fitted: Option<f64>,
    #[serde(default)]
    pub model_limited: Option<bool>,
    /// The forward model the recovery ran on, `arm@window` or `dop853@<rtol>` (with
    /// `model.arm = "auto"`: the ladder's choice for this injection).
    #[serde(default)]
    pub forward_model: Option<String>,
}

impl InjectionResult {
    /// The file name of injection `index`.
    pub fn file_name(index: usize) -> String {
        format!("{index:06}.json")
    }
}

/// Per-parameter statistics of a merged campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamStats {
    pub name: String,
    pub ks_statistic: f64,
    pub ks_pvalue: f64,
    /// Mean of `estimate - truth` (natural units) and of `(estimate - truth) / truth`.
    pub mean_error: f64,
    pub mean_relative_error: f64,
    /// The standardised error `(estimate - truth) / sd` in the fit's coordinates: mean and
    /// standard deviation (0 and 1 for a calibrated Gaussian posterior); the standard
    /// deviation needs two injections (`None`, JSON null, with one: issue 29.13, it was 0).
    pub pull_mean: f64,
    pub pull_std: Option<f64>,
    /// The fraction of injections inside the central 68% and 90% credible intervals.
    pub coverage_68: f64,
    pub coverage_90: f64,
}

/// The PP plot's data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpData {
    pub x: Vec<f64>,
    /// The 90% binomial band of N recovered injections.
    pub band_level: f64,
    pub band_lo: Vec<f64>,
    pub band_hi: Vec<f64>,
    /// One curve per parameter ([`PARAMS`] order).
    pub curves: Vec<Vec<f64>>,
}

/// A failed injection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    pub index: usize,
    pub error: String,
}

/// The merged report (`sinfonia campaign merge`): no wall time, no shard id; the same bits
/// from one process or any number of shards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Merged {
    pub format: String,
    pub manifest: Manifest,
    /// Injections recovered (in the PP statistics), failed, and not converged among the
    /// recovered.
    pub recovered: usize,
    pub failed: Vec<Failure>,
    pub unconverged: Vec<usize>,
    /// The recovered injections whose model-error budget makes them model-limited, and how
    /// many recovered injections carry a budget at all.
    #[serde(default)]
    pub model_limited: Vec<usize>,
    #[serde(default)]
    pub budgeted: usize,
    /// How many recovered injections ran on each forward model (those that name one).
    #[serde(default)]
    pub forward_models: std::collections::BTreeMap<String, usize>,
    pub params: Vec<ParamStats>,
    /// Fisher's combination of the per-parameter KS p-values.
    pub combined_pvalue: f64,
    pub pp: PpData,
    /// Every recovered injection's credible levels, in index order (`[index, levels...]`).
    pub credible_levels: Vec<(usize, Vec<f64>)>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn std_dev(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)).sqrt()
}

/// The internal (fit) coordinate of parameter `k` of [`PARAMS`].
pub fn internal(k: usize, v: f64) -> f64 {
    if k == 0 {
        v.ln()
    } else {
        v
    }
}

/// Merge a campaign's results (all `manifest.injections` of them, in index order).
pub fn merge(manifest: &Manifest, results: &[InjectionResult]) -> Result<Merged> {
    let np = manifest.params.len();
    let ok: Vec<&InjectionResult> = results.iter().filter(|r| r.status == "ok").collect();
    let failed: Vec<Failure> = results
        .iter()
        .filter(|r| r.status != "ok")
        .map(|r| Failure {
            index: r.index,
            error: r.error.clone().unwrap_or_default(),
        })
        .collect();
    if ok.is_empty() {
        return Err(Error::msg(format!(
            "campaign {}: none of its {} injections was recovered (first failure: {})",
            manifest.spec,
            results.len(),
            failed.first().map(|f| f.error.as_str()).unwrap_or("-")
        )));
    }
    // the values of every recovered injection, one per parameter (read_campaign checks
    // the files; this is a public function)
    if let Some(r) = ok.iter().find(|r| {
        r.truth.len() != np
            || r.estimate.len() != np
            || r.sd_internal.len() != np
            || r.credible_level.len() != np
    }) {
        return Err(Error::msg(format!(
            "campaign {}: injection {} needs {np} values in truth, estimate, sd_internal and credible_level",
            manifest.spec, r.index
        )));
    }
    let n = ok.len();
    let xs = pp_grid();
    let level = 0.9;
    let (band_lo, band_hi) = binomial_band(n, &xs, level);
    let mut params = Vec::new();
    let mut curves = Vec::new();
    for k in 0..np {
        let lv: Vec<f64> = ok.iter().map(|r| r.credible_level[k]).collect();
        let d = ks_statistic(&lv);
        let err: Vec<f64> = ok.iter().map(|r| r.estimate[k] - r.truth[k]).collect();
        let rel: Vec<f64> = ok
            .iter()
            .map(|r| (r.estimate[k] - r.truth[k]) / r.truth[k])
            .collect();
        let pulls: Vec<f64> = ok
            .iter()
            .map(|r| (internal(k, r.estimate[k]) - internal(k, r.truth[k])) / r.sd_internal[k])
            .collect();
        // every injection's error and pull is a number (issue 29 fuzzing: a result file's
        // estimate of 1e308 merged into `pull_mean: null`, a NaN or infinity in the report)
        for (i, r) in ok.iter().enumerate() {
            for (what, v) in [
                ("error", err[i]),
                ("relative error", rel[i]),
                ("pull", pulls[i]),
            ] {
                if !v.is_finite() {
                    return Err(Error::msg(format!(
                        "campaign {}: injection {}: the {what} of {} overflows f64 (estimate {:e}, truth {:e}, sd {:e}): not a number the statistics can use; delete its result file to recompute it",
                        manifest.spec,
                        r.index,
                        manifest.params[k],
                        r.estimate[k],
                        r.truth[k],
                        r.sd_internal[k]
                    )));
                }
            }
        }
        let inside =
            |w: f64| lv.iter().filter(|&&l| (l - 0.5).abs() < 0.5 * w).count() as f64 / n as f64;
        let (mean_error, mean_relative_error, pull_mean) = (mean(&err), mean(&rel), mean(&pulls));
        let pull_std = (pulls.len() >= 2).then(|| std_dev(&pulls));
        for (what, v) in [
            ("mean error", mean_error),
            ("mean relative error", mean_relative_error),
            ("mean pull", pull_mean),
            ("pull standard deviation", pull_std.unwrap_or(0.0)),
        ] {
            if !v.is_finite() {
                return Err(Error::msg(format!(
                    "campaign {}: the {what} of {} overflows f64: the estimates or truths of its injections are extreme",
                    manifest.spec, manifest.params[k]
                )));
            }
        }
        params.push(ParamStats {
            name: manifest.params[k].clone(),
            ks_statistic: d,
            ks_pvalue: ks_pvalue(d, n),
            mean_error,
            mean_relative_error,
            pull_mean,
            pull_std,
            coverage_68: inside(0.6827),
            coverage_90: inside(0.9),
        });
        curves.push(pp_curve(&lv, &xs));
    }
    let combined_pvalue = fisher_combined(&params.iter().map(|p| p.ks_pvalue).collect::<Vec<_>>());
    Ok(Merged {
        format: FORMAT.into(),
        manifest: manifest.clone(),
        recovered: n,
        failed,
        unconverged: ok
            .iter()
            .filter(|r| !r.converged)
            .map(|r| r.index)
            .collect(),
        model_limited: ok
            .iter()
            .filter(|r| r.model_limited == Some(true))
            .map(|r| r.index)
            .collect(),
        budgeted: ok.iter().filter(|r| r.model_limited.is_some()).count(),
        forward_models: ok.iter().filter_map(|r| r.forward_model.clone()).fold(
            std::collections::BTreeMap::new(),
            |mut m, f| {
                *m.entry(f).or_insert(0) += 1;
                m
            },
        ),
        params,
        combined_pvalue,
        pp: PpData {
            x: xs,
            band_level: level,
            band_lo,
            band_hi,
            curves,
        },
        credible_levels: ok
            .iter()
            .map(|r| (r.index, r.credible_level.clone()))
            .collect(),
    })
}

// ---------------------------------------------------------------------------------------
// the campaign's plan and one injection

/// A campaign's base plan, checked: synthesised data, a known noise sigma, and explicit
/// `[prior]` kappa and p to draw from. Returns the priors ([`PARAMS`] order).
pub fn campaign_priors(plan: &FitPlan) -> Result<Vec<Prior>> {
    let name = plan.name();
    if !matches!(plan.data, DataPlan::Truth(_)) {
        return Err(Error::msg(format!(
            "{name}: a campaign synthesises its data: data.source = \"truth\" (the injected kappa, p are drawn from [prior])"
        )));
    }
    let lp = plan.likelihood.ok_or_else(|| {
        Error::msg(format!(
            "{name}: a campaign needs the likelihood mode: add [noise] with a known sigma"
        ))
    })?;
    if !matches!(lp.sigma, NoiseChoice::Known(_)) || !lp.noisy {
        return Err(Error::msg(format!(
            "{name}: a campaign needs a known noise sigma: [noise] sigma = a number"
        )));
    }
    let given = plan.spec.prior.unwrap_or_default();
    let (Some(_), Some(_)) = (given.kappa, given.p) else {
        return Err(Error::msg(format!(
            "{name}: a campaign draws its injections from the spec's prior: give both [prior] kappa and p"
        )));
    };
    let pr = plan.priors()?;
    let (Some(k), Some(p)) = (pr[0], pr[1]) else {
        return Err(Error::msg(format!(
            "{name}: a campaign draws kappa and p: their priors must not be `fixed`"
        )));
    };
    if k.support()[0] <= 0.0 {
        return Err(Error::msg(format!(
            "{name}: field `prior.kappa`: a campaign's kappa prior must lie above 0"
        )));
    }
    Ok(vec![k, p])
}

/// The plan of one injection: the base plan with the drawn `(kappa, p)` as the truth and
/// the injection's noise seed.
pub fn injection_plan(base: &FitPlan, truth: &[f64], noise_seed: u64) -> FitPlan {
    let mut plan = base.clone();
    let inj = Injection {
        kappa: truth[0],
        p: truth[1],
        beta: 0.0,
        a_los: base.spec.data.a_los,
        force: None,
    };
    plan.data = DataPlan::Truth(inj);
    plan.spec.data.kappa = truth[0];
    plan.spec.data.p = truth[1];
    plan.spec.data.force = None;
    if let Some(lp) = plan.likelihood.as_mut() {
        lp.seed = noise_seed;
    }
    if let Some(n) = plan.spec.noise.as_mut() {
        n.seed = noise_seed;
    }
    plan
}

/// The recovery of one injection (before it is written).
pub struct Recovery {
    pub estimate: Vec<f64>,
    pub sd_internal: Vec<f64>,
    pub credible_level: Vec<f64>,
    pub converged: bool,
    pub chi2_dof: Option<f64>,
    /// The model-error budget at the fit (fast mode) or at the fit that starts the sampler
    /// (full mode); `None` where it could not be made.
    pub budget: Option<ModelBudget>,
    /// The forward model the recovery ran on.
    pub forward_model: String,
}

/// The prior's support in the fit's coordinate.
fn internal_support(k: usize, p: &Prior) -> [f64; 2] {
    let [lo, hi] = p.support();
    [internal(k, lo), internal(k, hi)]
}

/// Fast mode: the joint fit (the spec's starts, LM) and its Fisher covariance; the credible
/// levels of the truth by the marginals of the Gaussian in (ln kappa, p) truncated to the
/// priors' box (free vacuum parameters marginalised: the (ln kappa, p) block).
pub fn recover_fast(
    plan: &FitPlan,
    prep: &Prepared,
    priors: &[Prior],
    truth: &[f64],
) -> Result<Recovery> {
    let lp = plan
        .likelihood
        .ok_or_else(|| Error::msg("a campaign needs the likelihood mode"))?;
    let data = noisy::samples(&prep.data, &lp, plan.t_end)?;
    let j = noisy::joint_model(plan, prep, &lp, &data)?;
    let mut fit = joint::fit_drag(&j, j.base, &plan.starts, plan.spec.fit.lm_iters)?;
    // model.arm = "auto": the ladder at this injection's pilot fit, refitted on its choice
    let chosen = if plan.auto_arm {
        let scale = fit.sigma_hat.map_or(1.0, |s| s * s);
        let (pilot_i, _) =
            crate::inference::config::ladder::Ladder::shipped()?.pilot(&prep.forward)?;
        auto_arm::choose(
            plan,
            prep,
            &lp,
            &data,
            &fit.free,
            fit.full,
            scale,
            pilot_i,
            &|_| {},
        )?
        .prepared
    } else {
        None
    };
    let prep_c;
    let j = match &chosen {
        Some(pr) => {
            prep_c = pr;
            let jc = noisy::joint_model(plan, prep_c, &lp, &data)?;
            fit = joint::fit_drag(&jc, jc.base, &plan.starts, plan.spec.fit.lm_iters)?;
            jc
        }
        None => j,
    };
    let cov = fit.cov.as_ref().ok_or_else(|| {
        Error::msg("the Fisher matrix is singular at the fit: no Gaussian posterior")
    })?;
    let mut idx = [0usize; 2];
    for (k, par) in [Param::LnKappa, Param::P].into_iter().enumerate() {
        idx[k] = fit
            .free
            .iter()
            .position(|p| *p == par)
            .ok_or_else(|| Error::msg("the drag parameters are not free"))?;
        let v = cov[(idx[k], idx[k])];
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::msg(format!(
                "the Fisher variance of {} is {v}: no Gaussian posterior",
                PARAMS[k]
            )));
        }
    }
    let m = [fit.full[Param::LnKappa.index()], fit.full[Param::P.index()]];
    let c = [
        [cov[(idx[0], idx[0])], cov[(idx[0], idx[1])]],
        [cov[(idx[1], idx[0])], cov[(idx[1], idx[1])]],
    ];
    let [lo0, hi0] = internal_support(0, &priors[0]);
    let [lo1, hi1] = internal_support(1, &priors[1]);
    let level = truncated_bivariate_levels(
        m,
        c,
        [lo0, lo1],
        [hi0, hi1],
        [internal(0, truth[0]), internal(1, truth[1])],
    )
    .to_vec();
    let estimate = vec![Param::LnKappa.natural(m[0]), Param::P.natural(m[1])];
    let sd = vec![c[0][0].sqrt(), c[1][1].sqrt()];
    let jb = j.with(true, fit.free.clone(), fit.full);
    let scale = fit.sigma_hat.map_or(1.0, |s| s * s);
    let forward_model = auto_arm::model_id(plan, chosen.as_ref().unwrap_or(prep));
    Ok(Recovery {
        estimate,
        sd_internal: sd,
        credible_level: level,
        converged: fit.run.converged,
        chi2_dof: Some(fit.chi2_data / fit.dof as f64),
        budget: budget::budget(&jb, &jb.start(), scale).ok(),
        forward_model,
    })
}

/// Full mode: a sampler of `sinfonia sample` (`[campaign] sampler`, default the ensemble;
/// seeded by the injection's sampler stream); the level the truth's rank among the
/// equal-weight samples.
pub fn recover_full(
    plan: &FitPlan,
    prep: &Prepared,
    truth: &[f64],
    sampler_seed: u64,
) -> Result<Recovery> {
    use crate::inference::analysis::sample::sample;
    let kind = plan
        .spec
        .campaign
        .and_then(|c| c.sampler)
        .unwrap_or(SamplerKind::Ensemble);
    let r = sample(plan, prep, kind, Some(sampler_seed), &|_| {}, None)?;
    let post = &r.posterior;
    let mut estimate = Vec::new();
    let mut sd = Vec::new();
    let mut level = Vec::new();
    for (k, name) in PARAMS.iter().enumerate() {
        let c = post
            .names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| Error::msg(format!("the posterior has no column {name}")))?;
        let col: Vec<f64> = post.samples.iter().map(|row| row[c]).collect();
        let mut s = col.clone();
        s.sort_by(f64::total_cmp);
        estimate.push(s[s.len() / 2]);
        let ic: Vec<f64> = col.iter().map(|&v| internal(k, v)).collect();
        sd.push(std_dev(&ic));
        level.push(rank_level(&col, truth[k]));
    }
    let converged = r.report.converged;
    Ok(Recovery {
        estimate,
        sd_internal: sd,
        credible_level: level,
        converged,
        chi2_dof: None,
        budget: r.report.model_budget.clone(),
        forward_model: r.report.forward_model.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seeds depend on (S, index) only, differ across indices and seeds, and the draws are
    /// reproducible and within the priors.
    #[test]
    fn injection_seeds_are_a_function_of_seed_and_index() {
        let mut seen = std::collections::HashSet::new();
        for s in [0u64, 1, 42] {
            for k in 0..1000u64 {
                assert!(seen.insert(injection_seed(s, k)), "collision at ({s}, {k})");
            }
        }
        assert_eq!(injection_seed(7, 3), injection_seed(7, 3));
        let pr = [
            Prior::LogUniform {
                min: 1e-6,
                max: 1e-5,
            },
            Prior::Uniform { min: 0.5, max: 1.5 },
        ];
        let a = draw(&pr, injection_seed(7, 3));
        assert_eq!(a, draw(&pr, injection_seed(7, 3)));
        assert!(a[0] >= 1e-6 && a[0] <= 1e-5 && a[1] >= 0.5 && a[1] <= 1.5);
        assert_ne!(a, draw(&pr, injection_seed(7, 4)));
        assert_ne!(
            sub_seed(injection_seed(7, 3), STREAM_NOISE),
            sub_seed(injection_seed(7, 3), STREAM_SAMPLER)
        );
        // the draws of many injections are uniform in the prior's CDF (KS against U(0,1))
        let u: Vec<f64> = (0..2000)
            .map(|k| {
                let x = draw(&pr, injection_seed(11, k))[1];
                x - 0.5
            })
            .collect();
        assert!(ks_pvalue(ks_statistic(&u), u.len()) > 1e-3);
    }

    /// Every index belongs to exactly one shard, for many (N, n).
    #[test]
    fn shards_partition_the_indices() {
        for n_inj in [0usize, 1, 7, 8, 100, 101] {
            for count in [1usize, 2, 3, 4, 7, 16, 200] {
                let mut hits = vec![0usize; n_inj];
                for i in 0..count {
                    let s = Shard { index: i, count };
                    for k in s.indices(n_inj) {
                        assert!(s.contains(k));
                        hits[k] += 1;
                    }
                }
                assert!(hits.iter().all(|&h| h == 1), "N {n_inj}, n {count}");
            }
        }
    }

    #[test]
    fn shard_syntax() {
        assert_eq!(Shard::parse("0/4").unwrap(), Shard { index: 0, count: 4 });
        assert_eq!(Shard::parse("3/4").unwrap(), Shard { index: 3, count: 4 });
        for bad in [
            "3/2", "2/2", "0/0", "1", "a/4", "-1/4", "1/-4", "", "1/2/3", "0/100001",
        ] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("shard"), "{bad}: {e}");
        }
        assert!(Shard::parse("3/2")
            .unwrap_err()
            .to_string()
            .contains("below the shard count"));
    }
}
