//! `sinfonia compare`: the competing models of one phase history, each fitted on the same
//! samples, with their evidences (Laplace, or a sampler's), Bayes factors against the best,
//! chi^2/dof, verdicts and correlations; `--json` writes the table, `--out` the table and a
//! plot of each model's binned residual.

use crate::cli::fit::{check_data_file, guard_outputs, prepare, spec_dir, spinner, write_json};
use crate::cli::plot;
use crate::error::Result;
use crate::inference::analysis::compare::{
    compare, variant, CompareReport, CompareRun, Method, ModelName, Residuals,
};
use crate::inference::config::plan::FitPlan;
use crate::inference::sampling::SamplerKind;
use crate::output::StagedDir;
use crate::{out, outln};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// A likelihood-mode fit spec (with [noise], a known sigma and [vacuum] free = [...]),
    /// e.g. fits/paper-drag-noise.toml.
    pub spec: PathBuf,
    /// A phase history that replaces the spec's data source.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The models, comma-separated, from vacuum, accel, power-law, power-law+accel, thrust
    /// (the power law of the other sign: a force that adds energy).
    #[arg(long, default_value = "vacuum,accel,power-law,power-law+accel")]
    pub models: String,
    /// Take the evidences by this sampler (auto, smc, importance, nested) instead of
    /// Laplace's approximation at each fit.
    #[arg(long, value_enum)]
    pub sampler: Option<SamplerKind>,
    /// Seed of the sampler (default: the spec's [sampler] seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Output directory: NAME-compare.json and NAME-compare-residuals.png (written whole or
    /// not at all).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map(|x| format!("{x:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

/// The table as the terminal shows it.
pub fn summary(r: &CompareReport) -> String {
    let mut s = format!(
        "{}: {} models on {} samples (forward model {}; evidence by {}; {:.1} s)\n",
        r.spec,
        r.models.len(),
        r.samples,
        r.forward_model,
        r.method,
        r.wall_s
    );
    s.push_str("  model                        ln Z        +-  ln BF vs best    chi2/dof  excess/sd  verdict\n");
    for m in &r.models {
        s.push_str(&format!(
            "  {:<16} {:>16} {:>9} {:>14} {:>11.6} {:>10.2}  {}{}\n",
            m.name.name(),
            opt(m.ln_evidence, 3),
            opt(m.ln_evidence_err, 3),
            opt(m.ln_bayes_factor_vs_best, 3),
            m.chi2_dof,
            m.chi2_excess_sigma,
            m.verdict,
            if m.converged { "" } else { " (checks FAILED)" }
        ));
    }
    match &r.best {
        Some(b) => s.push_str(&format!("  best: {b}\n")),
        None => s.push_str(
            "  best: none (no model passed its checks and fits the data; see the notes)\n",
        ),
    }
    for m in &r.models {
        let ps: Vec<String> = m
            .params
            .iter()
            .filter(|(k, _)| matches!(k.as_str(), "kappa" | "p" | "accel"))
            .map(|(k, v)| match m.errors.get(k) {
                Some(e) => format!("{k} = {v:.4e} +- {e:.2e}"),
                None => format!("{k} = {v:.4e}"),
            })
            .collect();
        let strongest = m
            .correlations
            .iter()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        if !ps.is_empty() || strongest.is_some() {
            s.push_str(&format!(
                "  {}: {}{}\n",
                m.name.name(),
                ps.join(", "),
                strongest
                    .map(|(k, c)| format!(
                        "{}largest |corr| ({k}) = {c:+.4}",
                        if ps.is_empty() { "" } else { "; " }
                    ))
                    .unwrap_or_default()
            ));
        }
        for w in &m.reasons {
            s.push_str(&format!("    {w}\n"));
        }
        for w in &m.warnings {
            s.push_str(&format!("    warning: {w}\n"));
        }
    }
    let pr: Vec<String> = r.priors.iter().map(|(k, p)| format!("{k} {p:?}")).collect();
    s.push_str(&format!(
        "  priors (the Occam factors' scale): {}\n",
        pr.join("; ")
    ));
    for n in &r.notes {
        s.push_str(&format!("  note: {n}\n"));
    }
    s
}

/// The binned mean of each model's residual (about 300 bins): the noise averages down and
/// the dephasing a model leaves shows.
fn residual_plot(path: &Path, name: &str, res: &[Residuals]) -> Result<()> {
    let series: Vec<plot::Series> = res
        .iter()
        .map(|r| {
            let n = r.t.len();
            let per = (n / 300).max(1);
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for (tc, rc) in r.t.chunks(per).zip(r.r.chunks(per)) {
                x.push(tc.iter().sum::<f64>() / tc.len() as f64);
                y.push(rc.iter().sum::<f64>() / rc.len() as f64);
            }
            plot::Series {
                name: r.name.name().to_string(),
                x,
                y,
            }
        })
        .collect();
    plot::lines(
        path,
        &series,
        "t (code units)",
        "binned mean residual, data - model (orbital rad)",
        &format!("{name}: residuals of the competing models"),
        false,
    )
}

pub fn run(a: &CompareArgs) -> Result<()> {
    check_data_file(a.data.as_deref())?;
    let models = ModelName::parse_list(&a.models)?;
    let plan = FitPlan::read(&a.spec)?;
    // refuse early: the likelihood mode, a known sigma, and each variant's priors
    for accel in [false, true] {
        if models.iter().any(|m| m.accel() == accel) {
            variant(&plan, accel)?.0.priors()?;
        }
    }
    let name = plan.name().to_string();
    let files = [
        format!("{name}-compare.json"),
        format!("{name}-compare-residuals.png"),
    ];
    let mut outputs: Vec<PathBuf> = a.json.iter().cloned().collect();
    if let Some(d) = &a.out {
        outputs.extend(files.iter().map(|f| d.join(f)));
    }
    guard_outputs(&plan, &a.spec, a.data.as_deref(), &outputs)?;
    if let Some(p) = &a.json {
        crate::cli::fit::writable(Some(p), None, &name)?;
    }
    let staged = match &a.out {
        Some(d) => Some(StagedDir::new(d)?),
        None => None,
    };
    let prep = prepare(&plan, &spec_dir(&a.spec), a.data.as_deref())?;
    let method = match a.sampler {
        Some(k) => Method::Sampler(k),
        None => Method::Laplace,
    };
    let pb = spinner(&format!("{name}: comparing"));
    let r: Result<CompareRun> = compare(&plan, &prep, &models, method, a.seed, &|m| {
        pb.set_message(format!("{name}: {m}"))
    });
    pb.finish_and_clear();
    let r = r?;
    // the files first: a closed or full stdout must not lose them
    let mut wrote = Vec::new();
    if let Some(p) = &a.json {
        write_json(p, &r.report)?;
        wrote.push(p.display().to_string());
    }
    if let (Some(st), Some(d)) = (staged, &a.out) {
        write_json(&st.path().join(&files[0]), &r.report)?;
        residual_plot(&st.path().join(&files[1]), &name, &r.residuals)?;
        st.commit()?;
        wrote.extend(files.iter().map(|f| d.join(f).display().to_string()));
    }
    out!("{}", summary(&r.report))?;
    for w in wrote {
        outln!("  wrote {w}")?;
    }
    Ok(())
}
