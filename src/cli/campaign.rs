//! `sinfonia campaign`: injection–recovery campaigns (issue 18). `campaign SPEC` runs the
//! injections of one shard (or all) into a directory, one result file per injection,
//! skipping those already done; `campaign merge DIR` writes the PP plot, the KS p-values and
//! the bias table; `campaign sbatch SPEC` writes a Slurm job array (one task per shard) and
//! a merge job that depends on it. The statistics live in
//! [`crate::inference::analysis::campaign`].

use crate::cli::fit::{spec_dir, write_json};
use crate::cli::plot::{self, Band, LinePlot, Series};
use crate::error::{Error, Result};
use crate::inference::analysis::campaign::{
    self as camp, draw, injection_plan, injection_seed, shard_arg, sub_seed, InjectionResult,
    Manifest, Merged, Shard, FORMAT, PARAMS, STREAM_NOISE, STREAM_SAMPLER,
};
use crate::inference::config::plan::FitPlan;
use crate::inference::config::schema::Mode;
use crate::inference::data::noise::NoiseChoice;
use crate::outln;
use crate::output::{
    atomic_write, blob::fnv1a, check_output_dir, check_writable, path_identity,
    refuse_overwrite_inputs, write_new, FileSet,
};
use clap::Subcommand;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The most injections of one campaign.
pub const MAX_INJECTIONS: usize = 1_000_000;

fn injections_arg(s: &str) -> std::result::Result<usize, String> {
    let n: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("invalid injections = {s}: not a positive integer"))?;
    if n == 0 || n > MAX_INJECTIONS {
        return Err(format!(
            "invalid injections = {s}: a campaign needs 1 ..= {MAX_INJECTIONS} injections"
        ));
    }
    Ok(n)
}

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct CampaignArgs {
    #[command(subcommand)]
    pub action: Option<CampaignAction>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Running (a shard of) a campaign.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// A likelihood-mode fit spec with [noise] (a known sigma) and [prior] kappa and p to
    /// draw the injections from, e.g. fits/campaign.toml.
    #[arg(required = true)]
    pub spec: Option<PathBuf>,
    /// Number of injections of the whole campaign (every shard gives the same N).
    #[arg(long, required = true, value_parser = injections_arg)]
    pub injections: Option<usize>,
    /// The campaign's seed: injection k's seed is splitmix64-mixed from (S, k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run only shard i of n (0 <= i < n): the injections k with k mod n = i.
    #[arg(long, value_parser = shard_arg)]
    pub shard: Option<Shard>,
    /// Recovery mode (default: the spec's [campaign] mode, else fast).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// The campaign directory (campaign.json, injections/NNNNNN.json).
    #[arg(long, default_value = "sinfonia-campaign")]
    pub out: PathBuf,
}

#[derive(Subcommand, Debug)]
pub enum CampaignAction {
    /// Merge a campaign directory: PP plot, KS p-values, biases.
    Merge(MergeArgs),
    /// Write a Slurm job array (one task per shard) and a merge job depending on it.
    Sbatch(SbatchArgs),
}

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The campaign directory.
    pub dir: PathBuf,
    /// Write the merged report here (default: DIR/merged.json).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The PP plot (default: DIR/pp.png).
    #[arg(long)]
    pub png: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct SbatchArgs {
    /// The campaign's fit spec.
    pub spec: PathBuf,
    /// Number of shards (array tasks).
    #[arg(long)]
    pub shards: usize,
    /// The campaign directory (the scripts are written into it).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_parser = injections_arg)]
    pub injections: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Wall-time limit of each array task (Slurm's --time).
    #[arg(long, default_value = "01:00:00")]
    pub time: String,
    /// Memory of each task (Slurm's --mem).
    #[arg(long, default_value = "2G")]
    pub mem: String,
    /// Slurm partition (default: the cluster's default partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// CPUs per task (the fit's starts run in parallel on them).
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// The sinfonia binary the jobs run (default: this one).
    #[arg(long)]
    pub bin: Option<PathBuf>,
}

pub fn run(a: &CampaignArgs) -> Result<()> {
    match &a.action {
        Some(CampaignAction::Merge(m)) => merge(m),
        Some(CampaignAction::Sbatch(s)) => sbatch(s),
        None => run_shard(&a.run),
    }
}

/// The campaign's plan, priors, mode and manifest from a spec.
fn manifest_of(
    spec: &Path,
    injections: usize,
    seed: u64,
    mode: Option<Mode>,
) -> Result<(
    FitPlan,
    Vec<crate::inference::model::priors::Prior>,
    Manifest,
)> {
    let plan = FitPlan::read(spec)?;
    let priors = camp::campaign_priors(&plan)?;
    let mode = mode
        .or(plan.spec.campaign.and_then(|c| c.mode))
        .unwrap_or(Mode::Fast);
    let bytes = std::fs::read(spec)
        .map_err(|e| Error::msg(format!("cannot read fit spec {}: {e}", spec.display())))?;
    let sigma = match plan.likelihood.map(|l| l.sigma) {
        Some(NoiseChoice::Known(s)) => s,
        _ => f64::NAN,
    };
    let m = Manifest {
        format: FORMAT.into(),
        spec: plan.name().to_string(),
        spec_hash: format!("{:016x}", fnv1a(&bytes)),
        injections,
        seed,
        mode,
        params: PARAMS.iter().map(|s| s.to_string()).collect(),
        priors: priors.clone(),
        sigma_rad: sigma,
        frac: plan.spec.system.frac,
    };
    Ok((plan, priors, m))
}

fn manifest_path(dir: &Path) -> PathBuf {
    dir.join("campaign.json")
}

fn result_path(dir: &Path, k: usize) -> PathBuf {
    dir.join("injections").join(InjectionResult::file_name(k))
}

/// A JSON file of the campaign, parsed; a malformed one is an error naming the file and line.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::msg(format!("cannot read {what} {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Error::File {
        file: path.display().to_string(),
        line: e.line(),
        why: format!(
            "not a valid {what} ({e}); delete it to recompute it, or rerun the shard that wrote it"
        ),
    })
}

/// The fields in which two manifests differ (for the refusal's message).
fn manifest_diff(a: &Manifest, b: &Manifest) -> Vec<String> {
    let mut d = Vec::new();
    let mut f = |n: &str, x: String, y: String| {
        if x != y {
            d.push(format!("{n} {x} there, {y} here"));
        }
    };
    f("spec", a.spec.clone(), b.spec.clone());
    f("spec hash", a.spec_hash.clone(), b.spec_hash.clone());
    f(
        "injections",
        a.injections.to_string(),
        b.injections.to_string(),
    );
    f("seed", a.seed.to_string(), b.seed.to_string());
    f("mode", a.mode.name().into(), b.mode.name().into());
    f("format", a.format.clone(), b.format.clone());
    if d.is_empty() {
        d.push("priors or noise".into());
    }
    d
}

/// One shard (or all) of a campaign.
fn run_shard(a: &RunArgs) -> Result<()> {
    let spec = a.spec.as_deref().ok_or_else(|| Error::msg("no fit spec"))?;
    let n = a.injections.ok_or_else(|| Error::msg("no --injections"))?;
    let shard = a.shard.unwrap_or(Shard::ALL);
    let (plan, priors, manifest) = manifest_of(spec, n, a.seed, a.mode)?;
    for w in &plan.warnings {
        errln!("sinfonia: warning: {w}");
    }
    let dir = &a.out;
    claim_directory(dir, &manifest, spec)?;
    std::fs::create_dir_all(dir.join("injections")).map_err(|e| {
        Error::msg(format!(
            "cannot create campaign directory {}: {e}",
            dir.display()
        ))
    })?;
    let sdir = spec_dir(spec);
    let t0 = Instant::now();
    let mine: Vec<usize> = shard.indices(n).collect();
    progress(format_args!(
        "{}: campaign of {n} injections (seed {}, {} mode), shard {shard}: {} injections into {}",
        manifest.spec,
        a.seed,
        manifest.mode.name(),
        mine.len(),
        dir.display()
    ));
    let (mut done, mut skipped, mut failed) = (0usize, 0usize, 0usize);
    for (j, &k) in mine.iter().enumerate() {
        let path = result_path(dir, k);
        let seed = injection_seed(a.seed, k as u64);
        if path.exists() {
            let r: InjectionResult = read_json(&path, "injection result")?;
            if r.index != k || r.seed != seed || r.format != FORMAT {
                return Err(Error::File {
                    file: path.display().to_string(),
                    line: 0,
                    why: format!(
                        "holds injection {} of seed {}, not injection {k} of this campaign (seed {seed}): delete it",
                        r.index, r.seed
                    ),
                });
            }
            skipped += 1;
            continue;
        }
        let ti = Instant::now();
        let r = one_injection(&plan, &priors, &sdir, manifest.mode, k, seed);
        write_json(&path, &r)?;
        let levels = r
            .credible_level
            .iter()
            .zip(PARAMS)
            .map(|(l, n)| format!("{n} {l:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        let what = match &r.error {
            Some(e) => {
                failed += 1;
                format!("FAILED: {e}")
            }
            None => {
                done += 1;
                format!(
                    "fit kappa {:.4e}, p {:.4}; credible levels {levels}{}",
                    r.estimate[0],
                    r.estimate[1],
                    if r.converged { "" } else { " (not converged)" }
                )
            }
        };
        progress(format_args!(
            "  [{}/{}] injection {k}: kappa {:.4e}, p {:.4} -> {what} ({:.1} s)",
            j + 1,
            mine.len(),
            r.truth[0],
            r.truth[1],
            ti.elapsed().as_secs_f64()
        ));
    }
    // the one line on stdout, after every result file is written: a closed or full stdout
    // loses only this summary (exit 1, saying so), never a result
    outln!(
        "  shard {shard}: {done} recovered, {failed} failed, {skipped} already done (skipped) in {:.1} s",
        t0.elapsed().as_secs_f64()
    )
    .map_err(|e| match e {
        Error::Stdout(why) => Error::Stdout(format!(
            "{why} (the shard's {} result files are written; only this summary is lost)",
            mine.len()
        )),
        e => e,
    })?;
    Ok(())
}

/// A progress line on stderr. Progress is no result: a closed or full stderr does not stop
/// the campaign (the line is dropped), and stdout stays free for the summary.
fn progress(args: std::fmt::Arguments<'_>) {
    let _ = writeln!(std::io::stderr(), "{args}");
}

/// Make `dir` this campaign's, or refuse it before anything is written: an output directory
/// that is a file, a device or read-only is refused; where `dir/campaign.json` exists it must
/// be this campaign's manifest; where it does not, it is created exclusively (of two
/// campaigns started into one fresh directory at once, exactly one claims it and the other
/// is refused).
fn claim_directory(dir: &Path, manifest: &Manifest, spec: &Path) -> Result<()> {
    // a spec stored as the manifest's path would be read as a broken manifest (and the
    // advice to delete it would delete the spec): refused, naming both (issue 29.13)
    let mpath = manifest_path(dir);
    crate::output::refuse_overwrite_inputs(&[&mpath], &[spec]).map_err(|_| {
        Error::msg(format!(
            "the fit spec {} is where this campaign keeps its manifest ({}): move the spec out of the campaign directory, or choose another --out",
            spec.display(),
            mpath.display()
        ))
    })?;
    check_output_dir(dir)?;
    std::fs::create_dir_all(dir).map_err(|e| {
        Error::msg(format!(
            "cannot create campaign directory {}: {e}",
            dir.display()
        ))
    })?;
    let mpath = manifest_path(dir);
    let text = serde_json::to_string_pretty(manifest).map_err(|e| Error::msg(e.to_string()))?;
    if write_new(&mpath, text.as_bytes())? {
        return Ok(());
    }
    let old: Manifest = read_json(&mpath, "campaign manifest")?;
    if old != *manifest {
        return Err(Error::msg(format!(
            "{} holds a different campaign ({}): use another --out directory",
            dir.display(),
            manifest_diff(&old, manifest).join("; ")
        )));
    }
    Ok(())
}

/// Draw, synthesise and recover injection `k`; a failure (a truth that plunges, a fit
/// without a Fisher matrix) is a result of status `failed`, which the merge reports.
fn one_injection(
    base: &FitPlan,
    priors: &[crate::inference::model::priors::Prior],
    sdir: &Path,
    mode: Mode,
    k: usize,
    seed: u64,
) -> InjectionResult {
    let truth = draw(priors, seed);
    let noise_seed = sub_seed(seed, STREAM_NOISE);
    let plan = injection_plan(base, &truth, noise_seed);
    let rec =
        crate::inference::analysis::prepare::prepare(&plan, sdir, None).and_then(
            |prep| match mode {
                Mode::Fast => camp::recover_fast(&plan, &prep, priors, &truth),
                Mode::Full => {
                    camp::recover_full(&plan, &prep, &truth, sub_seed(seed, STREAM_SAMPLER))
                }
            },
        );
    let mut r = InjectionResult {
        format: FORMAT.into(),
        index: k,
        seed,
        noise_seed,
        status: "ok".into(),
        error: None,
        truth,
        estimate: Vec::new(),
        sd_internal: Vec::new(),
        credible_level: Vec::new(),
        converged: false,
        chi2_dof: None,
        model_bias_sigma: None,
        model_error_chi2_fitted: None,
        model_limited: None,
        forward_model: None,
    };
    match rec {
        Ok(x) => {
            r.estimate = x.estimate;
            r.sd_internal = x.sd_internal;
            r.credible_level = x.credible_level;
            r.converged = x.converged;
            r.chi2_dof = x.chi2_dof;
            r.forward_model = Some(x.forward_model);
            if let Some(b) = &x.budget {
                r.model_bias_sigma = PARAMS
                    .iter()
                    .map(|n| b.bias_sigma.get(*n).copied())
                    .collect::<Option<Vec<f64>>>();
                r.model_error_chi2_fitted = Some(b.model_error_chi2_fitted);
                r.model_limited = Some(b.limited);
            }
        }
        Err(e) => {
            r.status = "failed".into();
            r.error = Some(e.to_string());
        }
    }
    r
}

/// Read a campaign directory's manifest and all its results, in index order.
pub fn read_campaign(dir: &Path) -> Result<(Manifest, Vec<InjectionResult>)> {
    if !dir.is_dir() {
        return Err(Error::msg(format!(
            "campaign directory {} does not exist",
            dir.display()
        )));
    }
    let mpath = manifest_path(dir);
    if !mpath.is_file() {
        return Err(Error::msg(format!(
            "{} has no campaign.json: not a campaign directory (run `sinfonia campaign SPEC --out {}` first)",
            dir.display(),
            dir.display()
        )));
    }
    let m: Manifest = read_json(&mpath, "campaign manifest")?;
    // the manifest's values before any work (issue 29 fuzzing: `injections` =
    // 4294967296 aborted on allocating the results, 18446744073709551615 panicked)
    check_manifest(&m).map_err(|why| Error::File {
        file: mpath.display().to_string(),
        line: 0,
        why,
    })?;
    let mut results = Vec::with_capacity(m.injections);
    let mut missing = Vec::new();
    for k in 0..m.injections {
        let p = result_path(dir, k);
        if !p.exists() {
            missing.push(k);
            continue;
        }
        let r: InjectionResult = read_json(&p, "injection result")?;
        let seed = injection_seed(m.seed, k as u64);
        let bad = |why: String| Error::File {
            file: p.display().to_string(),
            line: 0,
            why,
        };
        if r.index != k || r.seed != seed {
            return Err(bad(format!(
                "holds injection {} of seed {}, not injection {k} of this campaign (seed {seed})",
                r.index, r.seed
            )));
        }
        let np = m.params.len();
        if r.truth.len() != np
            || (r.status == "ok"
                && (r.estimate.len() != np
                    || r.sd_internal.len() != np
                    || r.credible_level.len() != np))
        {
            return Err(bad(format!(
                "an injection result needs {np} values in truth, estimate, sd_internal and credible_level"
            )));
        }
        if r.status == "ok" && !r.credible_level.iter().all(|l| (0.0..=1.0).contains(l)) {
            return Err(bad("a credible level outside [0, 1]".into()));
        }
        check_result(&r, &m).map_err(bad)?;
        results.push(r);
    }
    if !missing.is_empty() {
        let show: Vec<String> = missing.iter().take(8).map(|k| k.to_string()).collect();
        return Err(Error::msg(format!(
            "{}: {} of {} injections have no result yet ({}{}): run (or rerun) their shards; a rerun skips the finished ones",
            dir.display(),
            missing.len(),
            m.injections,
            show.join(", "),
            if missing.len() > 8 { ", ..." } else { "" }
        )));
    }
    Ok((m, results))
}

/// A manifest's values (read from a file, so checked like a spec): the format, a count
/// within [`MAX_INJECTIONS`], the parameters of [`PARAMS`] with a usable prior each, a noise
/// sigma and a span.
fn check_manifest(m: &Manifest) -> std::result::Result<(), String> {
    if m.format != FORMAT {
        return Err(format!(
            "field `format` = {:?}: not a campaign manifest of this sinfonia (expected {FORMAT:?})",
            m.format
        ));
    }
    if m.injections == 0 || m.injections > MAX_INJECTIONS {
        return Err(format!(
            "field `injections` = {}: a campaign has 1 ..= {MAX_INJECTIONS} injections",
            m.injections
        ));
    }
    if m.params != PARAMS {
        return Err(format!(
            "field `params` = {:?}: a campaign draws {PARAMS:?}",
            m.params
        ));
    }
    if m.priors.len() != m.params.len() {
        return Err(format!(
            "field `priors`: {} priors for the {} parameters {PARAMS:?}",
            m.priors.len(),
            m.params.len()
        ));
    }
    for (name, p) in m.params.iter().zip(&m.priors) {
        p.check(name).map_err(|e| format!("field `priors`: {e}"))?;
        if p.fixed().is_some() {
            return Err(format!(
                "field `priors`: the prior of {name} is fixed: a campaign draws it"
            ));
        }
    }
    if m.priors[0].support()[0] <= 0.0 {
        return Err(format!(
            "field `priors`: the kappa prior {:?} reaches 0 or below (a campaign's kappa is > 0)",
            m.priors[0]
        ));
    }
    if !(m.sigma_rad.is_finite() && m.sigma_rad > 0.0) {
        return Err(format!(
            "field `sigma_rad` = {}: a noise sigma is finite and > 0",
            m.sigma_rad
        ));
    }
    if !(m.frac > 0.0 && m.frac < 1.0) {
        return Err(format!("field `frac` = {}: must lie in (0, 1)", m.frac));
    }
    Ok(())
}

/// An injection result's values against its manifest (the lengths and the credible levels
/// are checked by the caller): the format, the status, the truth inside the prior it was
/// drawn from, and for a recovered injection a finite estimate (kappa > 0), standard
/// deviations > 0 and a finite chi^2.
fn check_result(r: &InjectionResult, m: &Manifest) -> std::result::Result<(), String> {
    if r.format != FORMAT {
        return Err(format!(
            "field `format` = {:?}: not an injection result of this sinfonia (expected {FORMAT:?})",
            r.format
        ));
    }
    if r.noise_seed != sub_seed(r.seed, STREAM_NOISE) {
        return Err(format!(
            "field `noise_seed` = {}: not the noise seed of injection seed {} ({})",
            r.noise_seed,
            r.seed,
            sub_seed(r.seed, STREAM_NOISE)
        ));
    }
    match r.status.as_str() {
        "ok" => {}
        "failed" => {
            if r.error.as_deref().is_none_or(str::is_empty) {
                return Err("status \"failed\" without an `error`".into());
            }
        }
        s => {
            return Err(format!(
                "field `status` = {s:?}: expected \"ok\" or \"failed\""
            ))
        }
    }
    for ((name, p), &t) in m.params.iter().zip(&m.priors).zip(&r.truth) {
        // drawn from the prior: inside its support (to rounding: the draws of an earlier
        // sinfonia could land one float step outside a log-uniform's ends)
        let [lo, hi] = p.support();
        let tol = |v: f64| 1e-12 * v.abs();
        if !(t >= lo - tol(lo) && t <= hi + tol(hi)) {
            return Err(format!(
                "field `truth`: {name} = {t:e} lies outside the manifest's prior [{lo:e}, {hi:e}] it was drawn from"
            ));
        }
    }
    if r.status != "ok" {
        return Ok(());
    }
    for (k, name) in m.params.iter().enumerate() {
        let (e, sd) = (r.estimate[k], r.sd_internal[k]);
        if !(e.is_finite() && (k != 0 || e > 0.0)) {
            return Err(format!(
                "field `estimate`: {name} = {e}: {}",
                if k == 0 {
                    "kappa's estimate is finite and > 0"
                } else {
                    "an estimate is finite"
                }
            ));
        }
        if !(sd.is_finite() && sd > 0.0) {
            return Err(format!(
                "field `sd_internal`: {name} = {sd}: a posterior's standard deviation is finite and > 0"
            ));
        }
    }
    if let Some(c) = r.chi2_dof {
        if !(c.is_finite() && c >= 0.0) {
            return Err(format!(
                "field `chi2_dof` = {c}: a chi^2 per degree of freedom is finite and >= 0"
            ));
        }
    }
    if let Some(b) = &r.model_bias_sigma {
        if b.len() != m.params.len() || b.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "field `model_bias_sigma` = {b:?}: one finite shift per parameter ({})",
                m.params.join(", ")
            ));
        }
    }
    if let Some(f) = &r.forward_model {
        if f.is_empty() || f.len() > 200 || f.chars().any(|c| c.is_control()) {
            return Err(format!(
                "field `forward_model` = {f:?}: a forward model's id (arm@window), 1-200 printable characters"
            ));
        }
    }
    if let Some(c) = r.model_error_chi2_fitted {
        if !(c.is_finite() && c >= 0.0) {
            return Err(format!(
                "field `model_error_chi2_fitted` = {c}: a chi^2 is finite and >= 0"
            ));
        }
    }
    Ok(())
}

/// The PP plot: each parameter's empirical CDF of credible levels, the diagonal and the
/// 90% binomial band (on a 1001-point grid).
fn pp_plot(path: &Path, m: &Merged, levels: &[Vec<f64>]) -> Result<()> {
    let xs: Vec<f64> = (0..=1000).map(|i| i as f64 / 1000.0).collect();
    let (lo, hi) = crate::inference::stats::pp::binomial_band(m.recovered, &xs, m.pp.band_level);
    let mut series = vec![Series {
        name: "diagonal (calibrated)".into(),
        x: vec![0.0, 1.0],
        y: vec![0.0, 1.0],
    }];
    for (k, p) in m.params.iter().enumerate() {
        series.push(Series {
            name: format!("{} (KS p = {:.3})", p.name, p.ks_pvalue),
            x: xs.clone(),
            y: crate::inference::stats::pp::pp_curve(&levels[k], &xs),
        });
    }
    let bands = [Band {
        name: format!(
            "{:.0}% binomial band (N = {})",
            100.0 * m.pp.band_level,
            m.recovered
        ),
        x: xs,
        lo,
        hi,
    }];
    plot::line_plot(
        path,
        &LinePlot {
            series: &series,
            bands: &bands,
            x_label: "credible level",
            y_label: "fraction of injections within it",
            title: &format!(
                "{}: PP plot, {} injections ({} mode); combined p = {:.3}",
                m.manifest.spec,
                m.recovered,
                m.manifest.mode.name(),
                m.combined_pvalue
            ),
            log_y: false,
            ..LinePlot::default()
        },
    )
}

/// Refuse merge outputs that name a file of the campaign itself (its manifest, its Slurm
/// scripts, anything in `injections/`) or each other, before anything is read or written.
fn refuse_campaign_files(dir: &Path, outputs: &[&Path]) -> Result<()> {
    let own = [
        ("campaign.json", "the campaign's manifest"),
        ("campaign.sbatch", "the campaign's Slurm array script"),
        ("merge.sbatch", "the campaign's Slurm merge script"),
        ("submit.sh", "the campaign's Slurm submit script"),
    ];
    let results = path_identity(&dir.join("injections"));
    for o in outputs {
        let id = path_identity(o);
        for (f, what) in own {
            if id == path_identity(&dir.join(f)) {
                return Err(Error::msg(format!(
                    "refusing to write {}: it is {what} ({}); name another --json / --png",
                    o.display(),
                    dir.join(f).display()
                )));
            }
        }
        if id.starts_with(&results) {
            return Err(Error::msg(format!(
                "refusing to write {}: it is in the campaign's results folder {}; name another --json / --png",
                o.display(),
                dir.join("injections").display()
            )));
        }
    }
    refuse_overwrite_inputs(outputs, &[])
}

fn merge(a: &MergeArgs) -> Result<()> {
    let json = a.json.clone().unwrap_or_else(|| a.dir.join("merged.json"));
    let png = a.png.clone().unwrap_or_else(|| a.dir.join("pp.png"));
    refuse_campaign_files(&a.dir, &[&json, &png])?;
    let (m, results) = read_campaign(&a.dir)?;
    check_writable(&json)?;
    check_writable(&png)?;
    let merged = camp::merge(&m, &results)?;
    let levels: Vec<Vec<f64>> = (0..m.params.len())
        .map(|k| merged.credible_levels.iter().map(|(_, l)| l[k]).collect())
        .collect();
    // the report and the plot as one set: both or neither
    let mut set = FileSet::new();
    let text = serde_json::to_string_pretty(&merged).map_err(|e| Error::msg(e.to_string()))?;
    set.write(&json, text.as_bytes())?;
    set.write_with(&png, ".png", |tmp| pp_plot(tmp, &merged, &levels))?;
    set.commit()?;
    outln!(
        "{}: {} of {} injections recovered ({} mode, seed {}){}{}",
        m.spec,
        merged.recovered,
        m.injections,
        m.mode.name(),
        m.seed,
        if merged.failed.is_empty() {
            String::new()
        } else {
            format!(
                "; {} failed (first: injection {}: {})",
                merged.failed.len(),
                merged.failed[0].index,
                merged.failed[0].error
            )
        },
        if merged.unconverged.is_empty() {
            String::new()
        } else {
            format!("; {} not converged", merged.unconverged.len())
        }
    )?;
    if merged.budgeted > 0 {
        outln!(
            "  model-error budget: {} of {} budgeted injections model-limited (a drag parameter shifted beyond 0.3 Fisher errors by the forward model's own error, or chi^2 > 1 left after the fit){}",
            merged.model_limited.len(),
            merged.budgeted,
            if merged.model_limited.is_empty() { String::new() } else { format!(": the PP statistics measure the model's bias as much as the posterior's calibration (first: injection {})", merged.model_limited[0]) }
        )?;
    }
    if !merged.forward_models.is_empty() {
        outln!(
            "  forward models: {}",
            merged
                .forward_models
                .iter()
                .map(|(f, n)| format!("{f} x{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        )?;
    }
    outln!("  param    KS D     KS p     mean err       mean rel err   pull mean  pull std  in 68%   in 90%")?;
    for p in &merged.params {
        outln!(
            // (the pull std is a string: a precision there would cut it to 3 characters)
            "  {:<6} {:>7.4}  {:>7.4}  {:>+13.4e}  {:>+13.4e}  {:>+8.3}  {:>8}  {:>6.3}  {:>6.3}",
            p.name,
            p.ks_statistic,
            p.ks_pvalue,
            p.mean_error,
            p.mean_relative_error,
            p.pull_mean,
            // undefined for one injection
            p.pull_std.map_or("-".to_string(), |v| format!("{v:.3}")),
            p.coverage_68,
            p.coverage_90
        )?;
    }
    outln!(
        "  combined p-value (Fisher's method over the parameters): {:.4}",
        merged.combined_pvalue
    )?;
    outln!("  wrote {}, {}", json.display(), png.display())?;
    Ok(())
}

/// A word for a POSIX shell, single-quoted.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn absolute(p: &Path) -> Result<PathBuf> {
    if p.exists() {
        return p
            .canonicalize()
            .map_err(|e| Error::msg(format!("cannot resolve {}: {e}", p.display())));
    }
    let cwd =
        std::env::current_dir().map_err(|e| Error::msg(format!("no current directory: {e}")))?;
    Ok(cwd.join(p))
}

/// A Slurm value that goes into a `#SBATCH` line: no newline, no space.
fn slurm_word(name: &str, v: &str) -> Result<()> {
    if v.is_empty()
        || v.chars()
            .any(|c| c.is_whitespace() || c == '\'' || c == '"')
    {
        return Err(Error::domain(
            name,
            format!("{v:?}"),
            "a Slurm value without spaces or quotes, e.g. --time 01:00:00, --mem 2G",
        ));
    }
    Ok(())
}

fn sbatch(a: &SbatchArgs) -> Result<()> {
    if a.shards == 0 || a.shards > camp::MAX_SHARDS {
        return Err(Error::domain(
            "shards",
            a.shards,
            &format!("an array of 1 ..= {} tasks", camp::MAX_SHARDS),
        ));
    }
    if a.cpus_per_task == 0 || a.cpus_per_task > 1024 {
        return Err(Error::domain(
            "cpus-per-task",
            a.cpus_per_task,
            "1 ..= 1024",
        ));
    }
    slurm_word("time", &a.time)?;
    slurm_word("mem", &a.mem)?;
    if let Some(p) = &a.partition {
        slurm_word("partition", p)?;
    }
    // the spec must be a campaign's before anything is written
    let (_, _, m) = manifest_of(&a.spec, a.injections, a.seed, a.mode)?;
    let spec = absolute(&a.spec)?;
    let bin = match &a.bin {
        Some(b) => absolute(b)?,
        None => std::env::current_exe()
            .map_err(|e| Error::msg(format!("cannot find this binary: {e}")))?,
    };
    // the directory must be free or this campaign's: its tasks would all refuse another's
    claim_directory(&a.out, &m, &a.spec)?;
    std::fs::create_dir_all(a.out.join("slurm"))
        .map_err(|e| Error::msg(format!("cannot create {}: {e}", a.out.display())))?;
    let dir = absolute(&a.out)?;
    let q = |p: &Path| sh_quote(&p.display().to_string());
    let name = format!("sinfonia-{}", m.spec);
    let partition = a
        .partition
        .as_ref()
        .map(|p| format!("#SBATCH --partition={p}\n"))
        .unwrap_or_default();
    let n = a.shards;
    let array = format!(
        "#!/bin/bash\n\
         # sinfonia campaign: {inj} injections of {spec_name} (seed {seed}, {mode} mode) as {n} array tasks;\n\
         # task i runs shard i/{n} (injections k with k mod {n} = i) and skips those already done.\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --time={time}\n\
         #SBATCH --mem={mem}\n\
         {partition}\
         #SBATCH --output={out}/slurm/shard-%a.out\n\
         set -euo pipefail\n\
         export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{cpus}}}\"\n\
         exec {bin} campaign {spec} --injections {inj} --seed {seed} --mode {mode} \\\n    --shard \"${{SLURM_ARRAY_TASK_ID}}/{n}\" --out {dirq}\n",
        inj = a.injections,
        spec_name = m.spec,
        seed = a.seed,
        mode = m.mode.name(),
        last = n - 1,
        cpus = a.cpus_per_task,
        time = a.time,
        mem = a.mem,
        out = dir.display(),
        bin = q(&bin),
        spec = q(&spec),
        dirq = q(&dir),
    );
    let merge = format!(
        "#!/bin/bash\n\
         # sinfonia campaign merge: submitted with --dependency=afterok:<array job> (submit.sh)\n\
         #SBATCH --job-name={name}-merge\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --time={time}\n\
         #SBATCH --mem={mem}\n\
         {partition}\
         #SBATCH --output={out}/slurm/merge.out\n\
         set -euo pipefail\n\
         exec {bin} campaign merge {dirq}\n",
        time = a.time,
        mem = a.mem,
        out = dir.display(),
        bin = q(&bin),
        dirq = q(&dir),
    );
    let submit = format!(
        "#!/bin/sh\n\
         # Submit the array, then the merge job that runs once every array task has succeeded.\n\
         set -eu\n\
         array=$(sbatch --parsable {arr})\n\
         array=${{array%%;*}}\n\
         merge=$(sbatch --parsable --dependency=afterok:\"$array\" {mrg})\n\
         merge=${{merge%%;*}}\n\
         echo \"array job $array ({n} tasks), merge job $merge (afterok:$array)\"\n",
        arr = q(&dir.join("campaign.sbatch")),
        mrg = q(&dir.join("merge.sbatch")),
    );
    let files = [
        ("campaign.sbatch", array),
        ("merge.sbatch", merge),
        ("submit.sh", submit),
    ];
    for (f, text) in &files {
        let p = dir.join(f);
        atomic_write(&p, text.as_bytes())?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755));
        }
    }
    outln!(
        "{}: Slurm scripts for {} injections in {n} array tasks ({} mode)",
        m.spec,
        a.injections,
        m.mode.name()
    )?;
    for (f, _) in &files {
        outln!("  wrote {}", dir.join(f).display())?;
    }
    outln!(
        "  submit: sh {}   (or: sbatch campaign.sbatch, then sbatch --dependency=afterok:<its job id> merge.sbatch)",
        dir.join("submit.sh").display()
    )?;
    Ok(())
}
