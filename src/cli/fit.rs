//! `sinfonia fit`: fit a hidden drag to a phase history, and the pieces the main job shares
//! (preparing under a spinner, the summary, the dephasing plots).

use crate::cli::plot::{self, Band, LinePlot, Series, Span};
use crate::error::{Error, Result};
use crate::inference::analysis::free_rate::injected_rate;
use crate::inference::analysis::instrument::{self};
use crate::inference::analysis::prepare::{data_fn, Prepared};
use crate::inference::config::plan::FitPlan;
use crate::inference::model::forward::continued_residuals;
use crate::inference::model::likelihood::Param;
use crate::inference::model::rates::{RateModel, PAPER_KAPPA};
use crate::inference::report::fit::{FitReport, FreeRateReport};
use crate::inference::report::likelihood::LikelihoodReport;
use crate::output::{atomic_write, check_output_dir, check_writable, refuse_overwrite_inputs};
use crate::physics::real::val;
use crate::{out, outln};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// Fit spec (TOML), e.g. fits/paper-drag.toml.
    pub spec: PathBuf,
    /// A phase history `t,phase[,sigma]` in the spec's units and phase (with the vacuum
    /// fixed: from t = 0 and z0 of the spec's system) that replaces the spec's data source.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Write the result JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the JSON and the dephasing plots into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub(crate) fn spinner(msg: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}").unwrap());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb.set_message(msg.to_string());
    pb
}

pub fn spec_dir(p: &Path) -> PathBuf {
    p.parent()
        .map(|d| d.to_path_buf())
        .unwrap_or_else(|| PathBuf::from("."))
}

pub(crate) fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| Error::msg(e.to_string()))?;
    atomic_write(path, s.as_bytes())
}

/// Refuse, before any work, outputs that would overwrite an input: the spec, a `--data`
/// file, or the spec's own data file.
pub(crate) fn guard_outputs(
    plan: &FitPlan,
    spec: &Path,
    data: Option<&Path>,
    outputs: &[PathBuf],
) -> Result<()> {
    let mut inputs = vec![spec.to_path_buf()];
    inputs.extend(data.map(Path::to_path_buf));
    if let Some(f) = plan.data_file(&spec_dir(spec)) {
        inputs.push(f);
    }
    refuse_overwrite_inputs(
        &outputs.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
        &inputs.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
    )
}

/// A `--json` file and an `--out` directory must be writable now, not after the work (the
/// directory is created; `name` is the spec's). A file, a device or a FIFO as `--out`, or a
/// read-only directory, is refused; a `--json` device or FIFO is written through.
pub(crate) fn writable(json: Option<&Path>, out: Option<&Path>, name: &str) -> Result<()> {
    if let Some(d) = out {
        check_output_dir(d)?;
        std::fs::create_dir_all(d)
            .map_err(|e| Error::msg(format!("cannot create {}: {e}", d.display())))?;
        check_writable(&d.join(format!("{name}.json")))?;
    }
    if let Some(p) = json {
        check_writable(p)?;
    }
    Ok(())
}

/// Prepare a plan's data and forward model under a spinner.
pub(crate) fn prepare(plan: &FitPlan, dir: &Path, data: Option<&Path>) -> Result<Prepared> {
    let pb = spinner(&format!(
        "{}: truth solves (DOP853, rtol {:e})",
        plan.name(),
        plan.spec.data.rtol
    ));
    for w in &plan.warnings {
        pb.suspend(|| errln!("sinfonia: warning: {w}"));
    }
    let r = crate::inference::analysis::prepare::prepare(plan, dir, data);
    pb.finish_and_clear();
    if let Ok(p) = &r {
        for w in &p.warnings {
            errln!("sinfonia: warning: {w}");
        }
    }
    r.map_err(|e| truth_failure(plan, e))
}

/// A preparation's error as `sinfonia fit` states it (a truth solve that lost the orbit
/// names the span and what to lower).
fn truth_failure(plan: &FitPlan, e: Error) -> Error {
    match e {
        Error::Plunge { .. } | Error::Escape { .. } | Error::NonFinite { .. } => {
            Error::msg(format!(
                "{}: a truth solve did not reach the span end (system.frac = {} t_coal): {e}; lower system.frac or the injected data.kappa / data.beta",
                plan.name(), plan.spec.system.frac
            ))
        }
        e => e,
    }
}

/// `prepare` without the terminal, for library callers (the Python package, `python/`):
/// checks a `data` file as `--data` is checked, and returns the warnings (the plan's, then
/// the preparation's) instead of printing them. The errors are `sinfonia fit`'s.
pub fn prepare_quiet(
    plan: &FitPlan,
    spec_dir: &Path,
    data: Option<&Path>,
) -> Result<(Prepared, Vec<String>)> {
    check_data_file(data)?;
    let prep = crate::inference::analysis::prepare::prepare(plan, spec_dir, data)
        .map_err(|e| truth_failure(plan, e))?;
    let warnings = plan
        .warnings
        .iter()
        .chain(&prep.warnings)
        .cloned()
        .collect();
    Ok((prep, warnings))
}

/// `sinfonia fit` without the terminal or files: [`prepare_quiet`], then the fit and its
/// audit. The report is what `--json` writes.
pub fn fit_quiet(
    plan: &FitPlan,
    spec_dir: &Path,
    data: Option<&Path>,
) -> Result<(FitReport, Vec<String>)> {
    let (prep, warnings) = prepare_quiet(plan, spec_dir, data)?;
    let r = instrument::fit_and_audit(plan, &prep, &|_| {})?;
    Ok((r, warnings))
}

pub(crate) fn check_data_file(d: Option<&Path>) -> Result<()> {
    match d {
        Some(d) if !d.is_file() => Err(Error::msg(format!(
            "data file {} does not exist",
            d.display()
        ))),
        _ => Ok(()),
    }
}

/// Fit and audit under a spinner that shows the instrument's progress.
pub(crate) fn fit_with_progress(plan: &FitPlan, prep: &Prepared) -> Result<FitReport> {
    let pb = spinner(&format!("{}: fitting", plan.name()));
    let r = instrument::fit_and_audit(plan, prep, &|m| {
        pb.set_message(format!("{}: {m}", plan.name()))
    });
    pb.finish_and_clear();
    r
}

/// Human summary of a fit.
pub fn summary(r: &FitReport) -> String {
    let mut s = format!(
        "{}: forward model {}@{} (trial rate: {}), {} residuals, data: {}\n",
        r.spec, r.arm, r.window, r.entry, r.residuals, r.data_source
    );
    // every estimate comes with its optimiser's status
    let status = if r.converged {
        "optimiser converged"
    } else {
        "optimiser stopped at its iteration limit: not converged"
    };
    match &r.free_rate {
        None => s.push_str(&format!(
            "  kappa = {:.6e}   p = {:.6}   ({status})\n",
            r.kappa, r.p
        )),
        Some(f) => s.push_str(&free_rate_summary(r, f, status)),
    }
    if let Some(inj) = &r.injection {
        if let Some(f) = &inj.force {
            s.push_str(&format!(
                "  injection: environment force `{}` (SPEC 7) with kappa = {:e}, p = {}, beta = {:e}: not compared with the fitted power law\n",
                f.kind(),
                inj.kappa,
                inj.p,
                inj.beta
            ));
        } else if inj.kappa > 0.0 {
            s.push_str(&format!(
                "  injection kappa = {:e}, p = {}{}: kappa {}, p {}\n",
                inj.kappa,
                inj.p,
                if inj.beta > 0.0 {
                    format!(", beta = {:e} (out of class)", inj.beta)
                } else {
                    String::new()
                },
                percent(r.kappa_rel_err.unwrap_or(f64::NAN)),
                percent(r.p_rel_err.unwrap_or(f64::NAN))
            ));
        } else if inj.beta > 0.0 {
            s.push_str(&format!(
                "  radial-only data (kappa = 0, beta = {:e}: out of class): kappa / {PAPER_KAPPA:e} = {:.3e}\n",
                inj.beta,
                r.kappa / PAPER_KAPPA
            ));
        } else {
            s.push_str(&format!(
                "  vacuum data: kappa / {PAPER_KAPPA:e} = {:.3e}\n",
                r.kappa / PAPER_KAPPA
            ));
        }
    }
    if let Some(l) = &r.likelihood {
        s.push_str(&likelihood_summary(l));
    }
    s.push_str(&format!(
        "  residual RMS {:.3e} rad | floor {:.3e} rad (vacuum model vs vacuum truth){} | ratio {:.3} | signal {:.3e} rad\n",
        r.residual_rms_rad,
        r.floor_rms_rad,
        r.floor_at_fit_rms_rad.map(|f| format!(", {f:.3e} rad at the fit")).unwrap_or_default(),
        r.ratio,
        r.signal_rms_rad
    ));
    s.push_str(&format!(
        "  verdict: {} ({})\n",
        r.verdict,
        r.reasons.join("; ")
    ));
    s.push_str(&format!(
        "  {} evaluations + {} gradients ({} failed) in {:.2} s (+ {:.2} s truth)\n",
        r.evaluations, r.gradient_evaluations, r.failed_evaluations, r.wall_s, r.wall_truth_s
    ));
    if let Some(f) = &r.last_failure {
        s.push_str(&format!(
            "  warning: the forward model failed on {} trial(s), last: {f}\n",
            r.failed_evaluations
        ));
    }
    s
}

/// The free-rate block of the summary: the family, the effective power law, the
/// recovered rate against the injected one, the band, the evidence, the model choice and
/// the gradient's cost.
fn free_rate_summary(r: &FitReport, f: &FreeRateReport, status: &str) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "  free rate: {} ({} parameters) over a in [{}, {}]; swept a = {:.4} .. {:.4}\n",
        f.family, f.n_params, f.a_span[0], f.a_span[1], f.swept_a[0], f.swept_a[1]
    ));
    s.push_str(&format!(
        "  effective power law over the swept span: kappa = {:.6e}   p = {:.6}; local p_eff in [{:.4}, {:.4}] ({status})\n",
        r.kappa, r.p, f.p_eff_range[0], f.p_eff_range[1]
    ));
    if let Some(w) = f.max_abs_ratio_err {
        s.push_str(&format!(
            "  recovered / injected rate: max |ratio - 1| = {:.4}% over the swept span, {:.4}% over its central 80% in ln a\n",
            100.0 * w,
            100.0 * f.max_abs_ratio_err_inner.unwrap_or(f64::NAN)
        ));
    }
    s.push_str(&format!(
        "  max |Edot| / ({PAPER_KAPPA:e} a^-2) over the swept span = {:.3e}\n",
        f.max_rate_over_paper
    ));
    let b = &f.band;
    s.push_str(&format!(
        "  {:.0}% credible band (Laplace, residual scale {:.3e} rad: {}){}; BIC {:.1}\n",
        100.0 * b.level,
        b.scale_rad,
        b.scale_from,
        b.covers_injection_inner
            .map(|c| format!(
                "; covers the injected rate at {:.0}% of the central points",
                100.0 * c
            ))
            .unwrap_or_default(),
        f.bic
    ));
    if let Some(e) = &f.evidence {
        s.push_str(&format!(
            "  output-weight prior by the evidence: tau = {:.3e} ({:.2} of {} output weights determined by the data; tau after each re-fit: {}){}\n",
            e.tau,
            e.gamma,
            e.n_output,
            e.tau_history
                .iter()
                .map(|t| format!("{t:.3e}"))
                .collect::<Vec<_>>()
                .join(" -> "),
            if e.converged { "" } else { " (not converged)" }
        ));
    }
    if let Some(mc) = &f.model_choice {
        s.push_str(&format!(
            "  model choice ({}): {}; preferred size {}\n",
            mc.criterion,
            mc.rows
                .iter()
                .map(|r| format!(
                    "{} -> rms {:.3e}, BIC {:.1}{}{}",
                    r.size,
                    r.residual_rms_rad,
                    r.bic,
                    r.max_abs_ratio_err_inner
                        .map(|e| format!(", central err {:.3}%", 100.0 * e))
                        .unwrap_or_default(),
                    if r.converged { "" } else { " (not converged)" }
                ))
                .collect::<Vec<_>>()
                .join("; "),
            mc.preferred
        ));
    }
    s.push_str(&format!(
        "  gradient: {}, {:.3} s against {:.3} s for one forward model: cost ratio {:.2}{}; full Jacobian ({} directions, LM) {:.3} s: {:.2}\n",
        f.gradient,
        f.gradient_wall_s,
        f.forward_wall_s,
        f.gradient_cost_ratio,
        f.alt_gradient
            .as_ref()
            .map(|(m, x)| format!(" ({m}: {x:.2})"))
            .unwrap_or_default(),
        f.n_params,
        f.jacobian_wall_s,
        f.jacobian_cost_ratio
    ));
    s
}

/// The likelihood block of the summary: estimates with errors, the correlation matrix,
/// chi^2/dof, the likelihood ratio and the dephasing that survives the vacuum re-fit.
fn likelihood_summary(l: &LikelihoodReport) -> String {
    let mut s = format!(
        "  joint likelihood fit over {} samples, sigma {} {:.4e} rad{} (code units, orbital phase):\n",
        l.samples,
        l.sigma_mode,
        l.sigma_rad,
        l.sigma_err_rad
            .map(|e| format!(" +- {e:.2e}"))
            .unwrap_or_default()
    );
    for name in Param::NAMES {
        let Some(v) = l.params.get(name) else {
            continue;
        };
        let free = l.param_names.iter().any(|n| n == name);
        match (free, l.errors.get(name)) {
            (true, Some(e)) => s.push_str(&format!(
                "    {name:<10} = {v:>16.9e} +- {e:.3e}  ({:.3e} relative)\n",
                e / v.abs()
            )),
            (true, None) => s.push_str(&format!(
                "    {name:<10} = {v:>16.9e} (no error: singular Fisher matrix)\n"
            )),
            (false, _) => s.push_str(&format!("    {name:<10} = {v:>16.9e} (fixed)\n")),
        }
    }
    if !l.correlation.is_empty() {
        s.push_str(&format!(
            "    correlation ({}):\n",
            l.param_names.join(", ")
        ));
        for row in &l.correlation {
            let cells: Vec<String> = row.iter().map(|c| format!("{c:+.3}")).collect();
            s.push_str(&format!("      [{}]\n", cells.join(" ")));
        }
    }
    s.push_str(&format!(
        "    chi^2/dof = {:.5} ({:.1} / {}), ln L = {:.3}\n",
        l.chi2_dof, l.chi2, l.dof, l.ln_likelihood
    ));
    if !l.prior_pulls.is_empty() {
        let show = |m: &std::collections::BTreeMap<String, f64>| {
            m.iter()
                .map(|(k, u)| format!("{k} {u:+.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        s.push_str(&format!(
            "    vacuum prior pulls (prior sigmas): {}; vacuum-only fit: {}\n",
            show(&l.prior_pulls),
            show(&l.vacuum_only_prior_pulls)
        ));
    }
    s.push_str(&format!(
        "    vacuum-only fit (same free vacuum parameters): Delta chi^2 = {:.4e}, significance {:.1} sigma ({})\n",
        l.delta_chi2_vs_vacuum,
        l.significance_sigma,
        "Wilks chi^2_2, approximate"
    ));
    s.push_str(&format!(
        "    dephasing surviving the vacuum re-fit: RMS {:.3e} rad, largest {:.3e} rad (raw dephasing at the end: {:.3} rad)\n",
        l.vacuum_only_rms_rad, l.vacuum_only_max_abs_rad, l.raw_dephasing_rad
    ));
    if let Some(p) = &l.physical {
        s.push_str(&format!(
            "    physical units ({} phase): M = {} Msun, nu = {}, T_u = {:.6e} s, span {:.3} s\n",
            p.phase, p.mass_msun, p.nu, p.t_unit_s, p.span_s
        ));
        s.push_str(&format!(
            "      f_GW0 = {:.9} +- {:.2e} Hz, chirp mass = {:.9} +- {:.2e} Msun, phi0 = {:.3e}{} rad\n",
            p.f_gw0_hz,
            p.f_gw0_err_hz,
            p.chirp_mass_msun,
            p.chirp_mass_err_msun,
            p.phi0_rad,
            p.phi0_err_rad.map(|e| format!(" +- {e:.2e}")).unwrap_or_default()
        ));
        s.push_str(&format!(
            "      residual RMS {:.3e} rad, surviving dephasing RMS {:.3e} rad, raw dephasing {:.3} rad, sigma {:.3e} rad\n",
            p.residual_rms_rad, p.vacuum_only_rms_rad, p.raw_dephasing_rad, p.sigma_rad
        ));
    }
    s.push_str(&format!(
        "    cost: {:.3} s per likelihood, {:.3} s per Jacobian; {} iterations (vacuum-only: {})\n",
        l.likelihood_eval_s, l.jacobian_eval_s, l.fit_iterations, l.vacuum_fit_iterations
    ));
    s.push_str(&budget_lines(l));
    s
}

/// The model-error budget's lines of the summary (or why there is none), and the auto arm's
/// ladder.
fn budget_lines(l: &LikelihoodReport) -> String {
    let mut s = String::new();
    if let Some(c) = &l.arm_choice {
        s.push_str(&format!(
            "    arm = auto: {} chosen, {}; the rungs at the pilot estimate {}:\n",
            c.chosen, c.reason, c.pilot
        ));
        for r in &c.rungs {
            match &r.budget {
                Some(b) => s.push_str(&format!(
                    "      {:<22} largest shift {} {:+.3} sigma, chi^2 {:.3e} after the fit ({:.3e} raw), {:.3} s per likelihood\n",
                    r.id, b.worst, b.worst_bias_sigma, b.model_error_chi2_fitted, b.model_error_chi2, r.likelihood_eval_s
                )),
                None => s.push_str(&format!(
                    "      {:<22} no budget: {}\n",
                    r.id,
                    r.error.as_deref().unwrap_or("?")
                )),
            }
        }
    }
    s.push_str(&budget_block(l));
    s
}

fn budget_block(l: &LikelihoodReport) -> String {
    let Some(b) = &l.model_budget else {
        return l
            .model_budget_missing
            .as_ref()
            .map(|w| format!("    {w}\n"))
            .unwrap_or_default();
    };
    let shifts: Vec<String> = l
        .param_names
        .iter()
        .filter_map(|n| b.bias_sigma.get(n).map(|v| format!("{n} {v:+.3}")))
        .collect();
    format!(
        "    model-error budget (this arm against {}): chi^2 {:.4} after the fit ({:.4} raw), largest phase error {:.3e} rad; shifts in sigma: {}{}\n      the reference against rtol {:e}: chi^2 {:.1e}, largest shift {:.1e} sigma{}\n",
        b.reference,
        b.model_error_chi2_fitted,
        b.model_error_chi2,
        b.model_error_max_abs_rad,
        shifts.join(", "),
        if b.limited { "  (MODEL-LIMITED)" } else { "" },
        b.reference_check_rtol,
        b.reference_error_chi2,
        b.reference_bias_sigma_max,
        if b.reference_ok() { "" } else { "  (the reference itself is not converged: the budget is an estimate)" }
    )
}

/// The likelihood fits' residuals in bins (the mean of each bin of samples, so that the
/// structure shows through the noise): the vacuum-only fit (the dephasing that survives
/// the vacuum re-fit) and the drag fit, as `DIR/<name>-likelihood-residuals.png`.
pub(crate) fn likelihood_plot(dir: &Path, name: &str, r: &FitReport) -> Result<Option<PathBuf>> {
    let Some(s) = &r.series else { return Ok(None) };
    let bin = (s.t.len() / 1500).max(1);
    let binned = |y: &[f64]| -> (Vec<f64>, Vec<f64>) {
        s.t.chunks(bin)
            .zip(y.chunks(bin))
            .map(|(t, v)| {
                (
                    t.iter().sum::<f64>() / t.len() as f64,
                    v.iter().sum::<f64>() / v.len() as f64,
                )
            })
            .unzip()
    };
    let (tv, yv) = binned(&s.vacuum);
    let (td, yd) = binned(&s.drag);
    let path = dir.join(format!("{name}-likelihood-residuals.png"));
    plot::lines(
        &path,
        &[
            Series {
                name: "data - vacuum-only fit (vacuum re-fitted)".into(),
                x: tv,
                y: yv,
            },
            Series {
                name: "data - drag + vacuum fit".into(),
                x: td,
                y: yd,
            },
        ],
        "t (code units)",
        &format!("residual, mean of {bin} samples (rad, orbital)"),
        &format!("{name}: what the vacuum re-fit leaves, and the drag fit"),
        false,
    )?;
    Ok(Some(path))
}

/// Dephasing against the vacuum truth of the data, the vacuum model and the fitted model,
/// and the fitted model's residual, as two PNGs in `dir`.
pub(crate) fn dephasing_plots(
    dir: &Path,
    name: &str,
    prep: &Prepared,
    r: &FitReport,
) -> Result<(PathBuf, PathBuf)> {
    let vac = data_fn(&prep.vacuum);
    let fwd = &prep.forward;
    let th = r.theta.clone();
    let model = |theta: Option<&[f64]>| -> Result<(Vec<f64>, Vec<f64>)> {
        let res = fwd.residuals::<f64>(theta, &vac)?;
        Ok((res.t, res.r.iter().map(|x| val(*x)).collect()))
    };
    let (tv, dv) = model(None)?;
    let (tf, df) = model(Some(&th))?;
    // data against the vacuum truth on the data's own samples (decimated for the plot)
    let step = (prep.data.t.len() / 4000).max(1);
    let td: Vec<f64> = prep.data.t.iter().step_by(step).copied().collect();
    let ang: Vec<f64> = td
        .iter()
        .map(|&t| prep.data.phase_at(t).unwrap_or(f64::NAN))
        .collect();
    let dd = continued_residuals(&td, &ang, &vac).map(|r| (r.t, r.r))?;
    let p1 = dir.join(format!("{name}-dephasing.png"));
    plot::lines(
        &p1,
        &[
            Series {
                name: "vacuum model - vacuum truth".into(),
                x: tv,
                y: dv,
            },
            Series {
                name: match &r.free_rate {
                    None => format!(
                        "fitted model - vacuum truth (kappa {:.4e}, p {:.4})",
                        r.kappa, r.p
                    ),
                    Some(f) => format!("fitted model - vacuum truth ({} rate)", f.family),
                },
                x: tf.clone(),
                y: df.clone(),
            },
            // drawn last, on top of the fitted model that it should hide
            Series {
                name: "data - vacuum truth".into(),
                x: dd.0.clone(),
                y: dd.1.clone(),
            },
        ],
        "t [sqrt(r0^3/M)]",
        "dephasing [rad]",
        &format!("{name}: dephasing against the vacuum"),
        false,
    )?;
    let data = data_fn(&prep.data);
    let res = fwd.residuals::<f64>(Some(&th), &data)?;
    let p2 = dir.join(format!("{name}-residual.png"));
    plot::lines(
        &p2,
        &[Series {
            name: format!("|fitted model - data| ({}@{})", r.arm, r.window),
            x: res.t.clone(),
            y: res.r.iter().map(|x| x.abs()).collect(),
        }],
        "t [sqrt(r0^3/M)]",
        "|residual| [rad]",
        &format!(
            "{name}: residual of the fit (RMS {:.2e} rad, floor {:.2e})",
            r.residual_rms_rad, r.floor_rms_rad
        ),
        true,
    )?;
    Ok((p1, p2))
}

/// A free rate's table as CSV and its plot (recovered / injected rate against a, or the
/// recovered |Edot| where no injection is known), the swept span shaded.
fn rate_outputs(
    dir: &Path,
    name: &str,
    prep: &Prepared,
    r: &mut FitReport,
) -> Result<Vec<PathBuf>> {
    let Some(f) = r.free_rate.as_mut() else {
        return Ok(Vec::new());
    };
    let csv = dir.join(format!("{name}-rate.csv"));
    atomic_write(&csv, f.to_csv().as_bytes())?;
    f.table_path = Some(csv.display().to_string());
    // the rate over its whole domain, the swept span marked
    let rate = prep.forward.rate;
    let [a0, a1] = f.a_span;
    let n = 200;
    let xs: Vec<f64> = (0..n)
        .map(|i| (a0.ln() + (a1.ln() - a0.ln()) * i as f64 / (n - 1) as f64).exp())
        .collect();
    // a drag alone: recovered / injected; otherwise (an environment, or no injection known)
    // |Edot| on a log axis, with the injection's own circular-orbit rate where there is one
    let drag_only = prep
        .injection
        .filter(|i| i.kappa > 0.0 && i.force.is_none());
    let env = prep.injection.filter(|i| i.force.is_some());
    // the credible band at the table's points, in the plot's units
    let bx: Vec<f64> = f.table.iter().map(|row| row.a).collect();
    let unit = |a: f64| match drag_only {
        Some(j) => -j.kappa * a.powf(-(j.p + 1.0)),
        None => -1.0,
    };
    // Edot < 0: edot_lo / unit is the upper end in units of a negative unit
    let (mut blo, mut bhi): (Vec<f64>, Vec<f64>) = f
        .table
        .iter()
        .map(|row| {
            let u = unit(row.a);
            let (x, y) = (row.edot_lo / u, row.edot_hi / u);
            (x.min(y), x.max(y))
        })
        .unzip();
    let mut series = Vec::new();
    let (ylab, log_y, mut title) = match drag_only {
        Some(j) => {
            series.push(Series {
                name: format!("{} rate", f.family),
                x: xs.clone(),
                y: xs
                    .iter()
                    .map(|&a| rate.edot(&r.theta, a) / (-j.kappa * a.powf(-(j.p + 1.0))))
                    .collect(),
            });
            (
                "recovered / injected Edot",
                false,
                format!(
                    "{name}: recovered rate ({}) / injected -{:e} a^-{}",
                    f.family,
                    j.kappa,
                    j.p + 1.0
                ),
            )
        }
        None => {
            series.push(Series {
                name: format!("{} rate", f.family),
                x: xs.clone(),
                y: xs.iter().map(|&a| rate.edot(&r.theta, a).abs()).collect(),
            });
            if let Some(j) = env {
                series.push(Series {
                    name: format!(
                        "injected ({} on circles)",
                        j.force.as_ref().map_or("", |e| e.kind())
                    ),
                    x: xs.clone(),
                    y: xs.iter().map(|&a| injected_rate(&j, a).abs()).collect(),
                });
            }
            (
                "|Edot| recovered",
                true,
                format!("{name}: recovered |Edot| ({})", f.family),
            )
        }
    };
    if log_y {
        // a rate that falls to nothing (a disc edge) would stretch the axis over tens of
        // decades: below 1e-6 of the peak is drawn at that floor, and the title says so
        let peak = series
            .iter()
            .flat_map(|s| s.y.iter())
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let floor = 1e-6 * peak;
        let mut clipped = false;
        for v in series
            .iter_mut()
            .flat_map(|s| s.y.iter_mut())
            .chain(blo.iter_mut())
            .chain(bhi.iter_mut())
        {
            if *v < floor {
                *v = floor;
                clipped = true;
            }
        }
        if clipped {
            title.push_str(", below 1e-6 of its peak at that floor");
        }
    }
    let band = Band {
        name: format!("{:.0}% credible band (Laplace)", 100.0 * f.band.level),
        x: bx,
        lo: blo,
        hi: bhi,
    };
    let png = dir.join(format!("{name}-rate.png"));
    plot::line_plot(
        &png,
        &LinePlot {
            series: &series,
            bands: &[band],
            x_label: "a [r0]",
            y_label: ylab,
            title: &title,
            log_y,
            span: Some(Span {
                x0: f.swept_a[0],
                x1: f.swept_a[1],
                label: "swept by the inspiral".into(),
            }),
            ..LinePlot::default()
        },
    )?;
    Ok(vec![csv, png])
}

/// `sinfonia fit`.
pub fn run(a: &FitArgs) -> Result<()> {
    let plan = FitPlan::read(&a.spec)?;
    let name = plan.name();
    check_data_file(a.data.as_deref())?;
    let mut outputs: Vec<PathBuf> = a.json.iter().cloned().collect();
    if let Some(d) = &a.out {
        outputs.push(d.join(format!("{name}.json")));
    }
    guard_outputs(&plan, &a.spec, a.data.as_deref(), &outputs)?;
    writable(a.json.as_deref(), a.out.as_deref(), name)?;
    let prep = prepare(&plan, &spec_dir(&a.spec), a.data.as_deref())?;
    let mut r = fit_with_progress(&plan, &prep)?;
    // the files first: a closed or full stdout must not lose them
    let mut wrote = Vec::new();
    let mut rate_files = Vec::new();
    if let Some(d) = &a.out {
        rate_files = rate_outputs(d, name, &prep, &mut r)?;
    }
    if let Some(p) = &a.json {
        write_json(p, &r)?;
        wrote.push(format!("  wrote {}", p.display()));
    }
    if let Some(d) = &a.out {
        let j = d.join(format!("{}.json", name));
        write_json(&j, &r)?;
        let (p1, p2) = dephasing_plots(d, name, &prep, &r)?;
        wrote.push(format!(
            "  wrote {}, {}, {}",
            j.display(),
            p1.display(),
            p2.display()
        ));
        for f in &rate_files {
            wrote.push(format!("  wrote {}", f.display()));
        }
        if let Some(p) = likelihood_plot(d, name, &r)? {
            wrote.push(format!("  wrote {}", p.display()));
        }
    }
    out!("{}", summary(&r))?;
    for w in wrote {
        outln!("{w}")?;
    }
    Ok(())
}

/// A relative error in percent: 4 decimals, or 3 significant digits where those would all
/// be zero (the exact-model and learned-model fits recover the injection to ~1e-8).
fn percent(rel: f64) -> String {
    let x = 100.0 * rel;
    if x != 0.0 && x.abs() < 5e-5 {
        format!("{x:+.2e}%")
    } else {
        format!("{x:+.4}%")
    }
}
