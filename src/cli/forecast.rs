//! `sinfonia forecast`: the minimum detectable drag amplitude against the per-sample phase
//! noise, by the Fisher matrix and by the Asimov likelihood ratio
//! ([`crate::inference::analysis::forecast`]).

use crate::cli::fit::{spec_dir, spinner, write_json};
use crate::cli::plot::{self, Series};
use crate::error::{Error, Result};
use crate::inference::analysis::forecast::{self, Forecast, ZS};
use crate::inference::config::plan::FitPlan;
use crate::outln;
use crate::output::refuse_overwrite_inputs;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct ForecastArgs {
    /// A likelihood-mode fit spec (TOML with [noise] or free [vacuum] parameters), e.g.
    /// fits/paper-drag-noise.toml.
    pub spec: PathBuf,
    /// Per-sample noise sigmas (rad of the spec's history phase), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1e-3,1e-2,1e-1")]
    pub sigma: Vec<f64>,
    /// Write the forecast JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the JSON and the kappa_min plot (PNG) into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Check the `--sigma` values: at least one, each finite and > 0.
pub fn check_sigmas(s: &[f64]) -> Result<()> {
    if s.is_empty() {
        return Err(Error::msg(
            "--sigma: give at least one value (rad), e.g. --sigma 1e-2",
        ));
    }
    if let Some(v) = s.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        return Err(Error::msg(format!(
            "--sigma {v}: every per-sample sigma must be finite and > 0 (rad of the history's phase)"
        )));
    }
    Ok(())
}

/// The human table.
pub fn table(f: &Forecast) -> String {
    let mut s = format!(
        "{}: forecast for kappa (p = {} known), forward model {}, {} samples (dt = {} T_isco, frac {}), free: {}\n",
        f.spec,
        f.p,
        f.model,
        f.samples,
        f.dt_isco,
        f.span_frac,
        f.free.join(", ")
    );
    s.push_str(&format!(
        "  Asimov at kappa_ref = {:.3e}: Delta chi^2 = {:.6e} at sigma = 1 rad (orbital); at kappa_ref/10: {:.6e}; ratio {:.3} (linear: 100)\n",
        f.kappa_ref, f.asimov_ref.delta_chi2, f.asimov_tenth.delta_chi2, f.linearity_ratio
    ));
    s.push_str(&format!(
        "  thresholds: LR (Wilks chi^2_2) Delta chi^2 = {:.3} (3 sigma), {:.3} (5 sigma); Fisher Z^2 = 9, 25\n",
        f.delta_chi2_threshold_lr[0], f.delta_chi2_threshold_lr[1]
    ));
    s.push_str(&format!(
        "  {:>10}  {:>12}  {:>12}  {:>12}  {:>12}  {:>14}  {:>16}\n",
        format!("sigma[{}]", f.phase),
        "Fisher 3sig",
        "Fisher 5sig",
        "LR 3sig",
        "LR 5sig",
        "sig_kappa(p)",
        "model shift"
    ));
    for r in &f.rows {
        let shift = match (r.model_bias_sigma_max, r.model_limited) {
            (Some(b), Some(l)) => format!("{b:.3}{}", if l { " LIMITED" } else { "" }),
            _ => "-".into(),
        };
        s.push_str(&format!(
            "  {:>10.3e}  {:>12.4e}  {:>12.4e}  {:>12.4e}  {:>12.4e}  {:>14.4e}  {:>16}\n",
            r.sigma_rad,
            r.kappa_min_fisher[0],
            r.kappa_min_fisher[1],
            r.kappa_min_lr[0],
            r.kappa_min_lr[1],
            r.sigma_kappa_p_free,
            shift
        ));
    }
    s.push_str(
        "  (kappa_min in code units; Fisher with p fixed at its injected value; sig_kappa(p): Fisher sigma_kappa with p free; model shift: the forward model's largest bias at the injection in Fisher errors, LIMITED beyond 0.3 sigma or chi^2 1 left after the fit)\n",
    );
    for n in &f.notes {
        s.push_str(&format!("  note: {n}\n"));
    }
    s
}

/// The log-log plot of kappa_min against sigma (x is log10 sigma: the plotting module's
/// line plot has a log y axis only).
fn plot_forecast(path: &Path, f: &Forecast) -> Result<()> {
    let x: Vec<f64> = f.rows.iter().map(|r| r.sigma_rad.log10()).collect();
    let mut series = Vec::new();
    for (k, z) in ZS.iter().enumerate() {
        series.push(Series {
            name: format!("Fisher (p fixed), {z} sigma"),
            x: x.clone(),
            y: f.rows.iter().map(|r| r.kappa_min_fisher[k]).collect(),
        });
        series.push(Series {
            name: format!("likelihood ratio (Asimov), {z} sigma"),
            x: x.clone(),
            y: f.rows.iter().map(|r| r.kappa_min_lr[k]).collect(),
        });
    }
    plot::lines(
        path,
        &series,
        &format!("log10 sigma [rad, {} phase]", f.phase),
        "minimum detectable kappa",
        &format!("{}: minimum detectable kappa (p = {})", f.spec, f.p),
        true,
    )
}

/// `sinfonia forecast`.
pub fn run(a: &ForecastArgs) -> Result<()> {
    check_sigmas(&a.sigma)?;
    let plan = FitPlan::read(&a.spec)?;
    forecast::likelihood_plan(&plan)?;
    let name = format!("{}-forecast", plan.name());
    let mut outputs: Vec<PathBuf> = a.json.iter().cloned().collect();
    if let Some(d) = &a.out {
        outputs.push(d.join(format!("{name}.json")));
        outputs.push(d.join(format!("{name}.png")));
    }
    refuse_overwrite_inputs(
        &outputs.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
        &[a.spec.as_path()],
    )?;
    crate::cli::fit::writable(a.json.as_deref(), a.out.as_deref(), &name)?;
    let pb = spinner(&format!("{}: forecast", plan.name()));
    let r = forecast::forecast(&plan, &spec_dir(&a.spec), &a.sigma, &|m| {
        pb.set_message(format!("{}: {m}", plan.name()))
    });
    pb.finish_and_clear();
    let f = r?;
    let mut wrote = Vec::new();
    if let Some(p) = &a.json {
        write_json(p, &f)?;
        wrote.push(format!("  wrote {}", p.display()));
    }
    if let Some(d) = &a.out {
        let j = d.join(format!("{name}.json"));
        write_json(&j, &f)?;
        let png = d.join(format!("{name}.png"));
        plot_forecast(&png, &f)?;
        wrote.push(format!("  wrote {}, {}", j.display(), png.display()));
    }
    crate::out!("{}", table(&f))?;
    for w in wrote {
        outln!("{w}")?;
    }
    Ok(())
}
