//! `sinfonia sample`: the posterior of a likelihood-mode spec by the ensemble sampler or
//! nested sampling, with the Laplace evidence and the Bayes factor of drag against
//! vacuum; writes `NAME_result.json` (bilby's layout), `NAME-posterior.csv` and
//! `NAME-corner.png` into the output directory.

use crate::cli::fit::{check_data_file, guard_outputs, prepare, spec_dir, spinner, write_json};
use crate::cli::plot;
use crate::error::{Error, Result};
use crate::inference::analysis::sample::{sample, SampleRun};
use crate::inference::config::plan::FitPlan;
use crate::inference::report::bilby::{self, ResultMeta};
use crate::inference::sampling::{smc, Diagnostics, SamplerKind};
use crate::output::{atomic_write, StagedDir};
use crate::{out, outln};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct SampleArgs {
    /// A likelihood-mode fit spec (with [noise] and a known sigma), e.g.
    /// fits/paper-drag-noise.toml.
    pub spec: PathBuf,
    /// A phase history that replaces the spec's data source.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The sampler (`auto`: importance sampling where the Laplace approximation stands, SMC
    /// where it does not).
    #[arg(long, value_enum, default_value_t = SamplerKind::Auto)]
    pub sampler: SamplerKind,
    /// Seed of the sampler (default: the spec's [sampler] seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory (written whole or not at all).
    #[arg(long, default_value = "sinfonia-sample")]
    pub out: PathBuf,
}

/// The posterior CSV: one column per parameter, then `log_likelihood,log_prior`.
fn posterior_csv(r: &SampleRun) -> String {
    let p = &r.posterior;
    let mut s = format!("{},log_likelihood,log_prior\n", p.names.join(","));
    for (i, row) in p.samples.iter().enumerate() {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
        s.push_str(&format!(
            "{},{:e},{:e}\n",
            cells.join(","),
            p.ln_likelihood[i],
            p.ln_prior[i]
        ));
    }
    s
}

pub(crate) fn summary(r: &SampleRun) -> String {
    let rep = &r.report;
    let mut s = format!(
        "{}: {} posterior, {} samples (fit {:.1} s, sampling {:.1} s); joint fit verdict: {}\n",
        rep.spec,
        rep.sampler.name(),
        rep.samples,
        rep.fit_wall_s,
        rep.sample_wall_s,
        rep.fit_verdict
    );
    s.push_str(&format!("  forward model {}", rep.forward_model));
    if let Some(c) = &rep.arm_choice {
        s.push_str(&format!(" (arm = auto: {})", c.reason));
    }
    s.push('\n');
    s.push_str(
        "  param           median        5%            95%         90% half / Fisher   injection\n",
    );
    for p in &rep.params {
        s.push_str(&format!(
            "  {:<10} {:>14.8e} {:>14.8e} {:>14.8e}   {:>8}   {}\n",
            p.name,
            p.median,
            p.q05,
            p.q95,
            p.half90_over_fisher
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "-".into()),
            p.injection
                .map(|v| format!("{v:e}"))
                .unwrap_or_else(|| "-".into())
        ));
    }
    s.push_str("  (a Gaussian posterior matching the Fisher matrix has 90% half / Fisher = 1.645; phi0 in orbital rad)\n");
    s.push_str(&rep.diagnostics.to_string());
    if let (Some(e), Some([b, be])) = (&rep.evidence, rep.ln_bayes_factor_sampler) {
        s.push_str(&format!(
            "  {}: ln Z(drag) = {:.3} +- {:.3}, ln Z(vacuum) = {:.3} +- {:.3}, ln Bayes factor = {b:.3} +- {be:.3} ({})\n",
            rep.sampler.name(),
            e.ln_z,
            e.ln_z_err,
            e.vacuum_ln_z,
            e.vacuum_ln_z_err,
            if rep.converged {
                "diagnostics passed"
            } else {
                "diagnostics FAILED: see the warnings"
            }
        ));
    }
    match (
        &rep.laplace,
        &rep.vacuum_laplace,
        rep.ln_bayes_factor_laplace,
    ) {
        (Some(a), Some(b), Some(bf)) => s.push_str(&format!(
            "  Laplace: ln Z(drag) = {:.3}, ln Z(vacuum) = {:.3}, ln Bayes factor = {:.3}\n",
            a.ln_z, b.ln_z, bf
        )),
        // an evidence that is not finite: the Bayes factor is undefined (null in the JSON)
        (Some(a), Some(b), None) => s.push_str(&format!(
            "  Laplace: ln Z(drag) = {:.3}, ln Z(vacuum) = {:.3}, ln Bayes factor undefined (an evidence is not finite: see the warnings)\n",
            a.ln_z, b.ln_z
        )),
        _ => s.push_str(
            "  Laplace: not available (singular curvature, or a prior fixes a fitted parameter)\n",
        ),
    }
    let dp: Vec<String> = rep
        .drag_prior
        .iter()
        .map(|(k, p)| format!("{k} {p:?}"))
        .collect();
    s.push_str(&format!(
        "  drag priors (the Bayes factor's Occam scale): {}\n",
        dp.join("; ")
    ));
    for w in &rep.warnings {
        s.push_str(&format!("  warning: {w}\n"));
    }
    s
}

pub fn run(a: &SampleArgs) -> Result<()> {
    check_data_file(a.data.as_deref())?;
    let plan = FitPlan::read(&a.spec)?;
    // refuse early: sampling needs the likelihood mode and a known sigma
    plan.priors()?;
    let name = plan.name().to_string();
    let files = output_names(&name, a.sampler);
    let outputs: Vec<PathBuf> = files.iter().map(|f| a.out.join(f)).collect();
    guard_outputs(&plan, &a.spec, a.data.as_deref(), &outputs)?;
    if !a.out.exists() {
        if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| {
                Error::msg(format!(
                    "cannot create output directory {}: {e}",
                    parent.display()
                ))
            })?;
        }
    }
    // the destination is checked, and the files' stage made, before any work: an existing
    // file, device or FIFO, a read-only directory or a missing parent is refused now, not
    // after the sampling; the directory appears whole or not at all (an existing one is
    // written into, its mode and other files kept)
    let staged = StagedDir::new(&a.out)?;
    let prep = prepare(&plan, &spec_dir(&a.spec), a.data.as_deref())?;
    let pb = spinner(&format!("{name}: sampling"));
    let bar = ProgressBar::hidden();
    let tick = |step: usize, max: usize, tau: f64| {
        if max > 0 {
            if bar.is_hidden() {
                bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                bar.set_style(
                    ProgressStyle::with_template("{bar:40} {pos}/{len} steps {msg}").unwrap(),
                );
                bar.set_length(max as u64);
            }
            bar.set_position(step as u64);
            bar.set_message(if tau.is_finite() {
                format!("tau ~ {tau:.1}, chain ~ {:.1} tau", step as f64 / tau)
            } else {
                "tau: not yet".into()
            });
        } else {
            pb.set_message(format!(
                "{name}: nested, iteration {step}, remaining ln Z ~ {tau:.2}"
            ));
        }
    };
    let r = sample(
        &plan,
        &prep,
        a.sampler,
        a.seed,
        &|m| pb.set_message(format!("{name}: {m}")),
        Some(&tick),
    );
    pb.finish_and_clear();
    bar.finish_and_clear();
    let r = r?;
    write_outputs(staged.path(), &a.out, &name, a.sampler, &r)?;
    staged.commit()?;
    out!("{}", summary(&r))?;
    for f in &files {
        outln!("  wrote {}", a.out.join(f).display())?;
    }
    Ok(())
}

/// The sample's four files (`NAME_result.json` in bilby's layout, `NAME-posterior.csv`,
/// `NAME-corner.png`, `NAME-sample.json`) written into `dir` (a stage); `outdir` is the
/// directory they will be in, for bilby's `outdir` field. Returns the file names.
pub fn write_outputs(
    dir: &Path,
    outdir: &Path,
    name: &str,
    sampler: SamplerKind,
    r: &SampleRun,
) -> Result<Vec<String>> {
    let files = output_names(name, sampler);
    let mut meta = ResultMeta::new(name, sampler.bilby_name());
    meta.outdir = outdir.display().to_string();
    if let Some((z, e)) = r.ln_evidence {
        meta.log_evidence = Some(z);
        meta.log_evidence_err = e;
    }
    meta.log_bayes_factor = r.ln_bayes_factor;
    let inj: std::collections::BTreeMap<String, f64> = r
        .posterior
        .names
        .iter()
        .zip(&r.truths)
        .filter_map(|(n, t)| t.map(|v| (n.clone(), v)))
        .collect();
    if !inj.is_empty() {
        meta.injection_parameters = Some(inj);
    }
    for (n, p) in &r.priors {
        meta.priors.insert(n.clone(), bilby::Prior::from(p));
    }
    for (n, v) in &r.fixed {
        meta.priors
            .insert(n.clone(), bilby::Prior::DeltaFunction { peak: *v });
        meta.fixed_parameter_keys.push(n.clone());
    }
    meta.sampling_time = Some(r.report.sample_wall_s);
    meta.meta_data.insert(
        "sinfonia".into(),
        serde_json::to_value(&r.report).map_err(|e| Error::msg(e.to_string()))?,
    );
    bilby::write_result(&dir.join(&files[0]), &meta, &r.posterior)?;
    atomic_write(&dir.join(&files[1]), posterior_csv(r).as_bytes())?;
    plot::corner(
        &dir.join(&files[2]),
        &r.posterior.names,
        &r.posterior.samples,
        Some(&r.truths),
        &format!("{name}: posterior ({} samples)", r.posterior.samples.len()),
    )?;
    write_json(&dir.join(&files[3]), &r.report)?;
    if let (Some(f), Diagnostics::Smc(d) | Diagnostics::Auto(d)) =
        (files.get(4), &r.report.diagnostics)
    {
        tempering_plot(&dir.join(f), name, d)?;
    }
    Ok(files)
}

/// The sample's file names: with SMC or auto, the tempering plot too.
pub fn output_names(name: &str, sampler: SamplerKind) -> Vec<String> {
    let mut v = vec![
        format!("{name}_result.json"),
        format!("{name}-posterior.csv"),
        format!("{name}-corner.png"),
        format!("{name}-sample.json"),
    ];
    if matches!(sampler, SamplerKind::Smc | SamplerKind::Auto) {
        v.push(format!("{name}-tempering.png"));
    }
    v
}

/// The tempering's diagnostic plot: per stage (x), on a log axis, each model's temperature
/// beta, the incremental weights' ESS fraction, the random walk's acceptance and the
/// particles' memory of their resampled points; a model whose importance draws stood has no
/// stages and is named in the title.
fn tempering_plot(path: &Path, name: &str, d: &smc::Diagnostics) -> Result<()> {
    let mut series = Vec::new();
    let mut stood = Vec::new();
    for (what, t) in [("drag", Some(&d.drag)), ("vacuum", d.vacuum.as_ref())] {
        let Some(t) = t else { continue };
        if t.stages.is_empty() {
            stood.push(what);
            continue;
        }
        let x: Vec<f64> = (1..=t.stages.len()).map(|i| i as f64).collect();
        let col = |f: &dyn Fn(&smc::Stage) -> f64| t.stages.iter().map(f).collect::<Vec<f64>>();
        for (label, y) in [
            ("beta", col(&|s| s.beta)),
            ("ESS fraction", col(&|s| s.ess_fraction)),
            ("walk acceptance", col(&|s| s.accept_walk)),
            ("memory", col(&|s| s.memory)),
        ] {
            series.push(plot::Series {
                name: format!("{label} ({what})"),
                x: x.clone(),
                y,
            });
        }
    }
    let title = if stood.is_empty() {
        format!("{name}: tempering")
    } else {
        format!(
            "{name}: tempering ({}: importance sampling stood, no stages)",
            stood.join(", ")
        )
    };
    // the legend lower right: every tempering ends at beta = 1 (upper right) and starts at
    // its smallest beta (lower left), and a model that stood on importance sampling is drawn
    // at stage 1 (upper left)
    plot::line_plot(
        path,
        &plot::LinePlot {
            series: &series,
            x_label: "stage",
            y_label: "beta, ESS fraction, acceptance, memory",
            title: &title,
            log_y: true,
            legend: plot::Legend::LowerRight,
            integer_x: true,
            ..plot::LinePlot::default()
        },
    )
}
