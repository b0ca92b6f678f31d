//! `sinfonia fit`, `sinfonia landscape` and `sinfonia run` (the main job).

use crate::cli::plot::{self, Mark, MarkStyle, Series};
use crate::error::{Error, Result};
use crate::inference::forward::continued_residuals;
use crate::inference::instrument::{self, data_fn, FitReport, Landscape, Prepared};
use crate::inference::rates::RateModel;
use crate::inference::spec::FitSpec;
use crate::output::{atomic_write, check_writable};
use crate::physics::real::val;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

/// The paper's injection, embedded so the main job runs from any directory.
pub const PAPER_DRAG: &str = include_str!("../../fits/paper-drag.toml");
/// The vacuum null, embedded.
pub const VACUUM_NULL: &str = include_str!("../../fits/vacuum-null.toml");

#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// Fit spec (TOML), e.g. fits/paper-drag.toml.
    pub spec: PathBuf,
    /// A phase history `t,phase` (SPEC units, from t = 0 and z0 of the spec's system) that
    /// replaces the spec's data source.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Write the result JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the JSON and the dephasing plots into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct LandscapeArgs {
    /// Fit spec (TOML).
    pub spec: PathBuf,
    /// A phase history replacing the spec's data source.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Grid `NxM` (kappa x p), overriding the spec's.
    #[arg(long, allow_hyphen_values = true)]
    pub grid: Option<String>,
    /// PNG heatmap path (default: <name>-landscape.png).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// CSV path (default: <name>-landscape.csv beside the PNG).
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Output directory (created if missing).
    #[arg(long, default_value = "sinfonia-out")]
    pub out: PathBuf,
    /// Landscape grid `NxM` (kappa x p), overriding the spec's.
    #[arg(long, allow_hyphen_values = true)]
    pub grid: Option<String>,
    /// Skip the landscape.
    #[arg(long)]
    pub no_landscape: bool,
}

fn spinner(msg: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}").unwrap());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb.set_message(msg.to_string());
    pb
}

fn parse_grid(s: &str) -> Result<[usize; 2]> {
    let bad = || Error::domain("grid", s, "expected NxM with 2 <= N, M <= 400, e.g. 21x21");
    let (a, b) = s.split_once('x').ok_or_else(bad)?;
    let n: usize = a.trim().parse().map_err(|_| bad())?;
    let m: usize = b.trim().parse().map_err(|_| bad())?;
    if !(2..=400).contains(&n) || !(2..=400).contains(&m) {
        return Err(bad());
    }
    Ok([n, m])
}

fn spec_dir(p: &Path) -> PathBuf {
    p.parent()
        .map(|d| d.to_path_buf())
        .unwrap_or_else(|| PathBuf::from("."))
}

fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| Error::msg(e.to_string()))?;
    atomic_write(path, s.as_bytes())
}

fn prepare(spec: &FitSpec, dir: &Path, data: Option<&Path>) -> Result<Prepared> {
    let pb = spinner(&format!(
        "{}: truth solves (DOP853, rtol {:e})",
        spec.name, spec.data.rtol
    ));
    let r = instrument::prepare(spec, dir, data);
    pb.finish_and_clear();
    r.map_err(|e| match e {
        Error::Plunge { .. } | Error::Escape { .. } | Error::NonFinite { .. } => {
            Error::msg(format!(
                "{}: a truth solve did not reach the span end (system.frac = {} t_coal): {e}; lower system.frac or the injected data.kappa / data.beta",
                spec.name, spec.system.frac
            ))
        }
        e => e,
    })
}

fn check_data_file(d: Option<&Path>) -> Result<()> {
    match d {
        Some(d) if !d.is_file() => Err(Error::msg(format!(
            "data file {} does not exist",
            d.display()
        ))),
        _ => Ok(()),
    }
}

fn fit(spec: &FitSpec, prep: &Prepared) -> Result<FitReport> {
    let pb = spinner(&format!("{}: fitting", spec.name));
    let r = instrument::run_fit(spec, prep, &|m| {
        pb.set_message(format!("{}: {m}", spec.name))
    });
    pb.finish_and_clear();
    r
}

/// Human summary of a fit.
pub fn summary(r: &FitReport) -> String {
    let mut s = format!(
        "{}: forward model {}@{} (trial rate: {}), {} windows, data: {}\n",
        r.spec, r.arm, r.window, r.entry, r.windows, r.data_source
    );
    match &r.free_rate {
        None => s.push_str(&format!("  kappa = {:.6e}   p = {:.6}\n", r.kappa, r.p)),
        Some(f) => {
            s.push_str(&format!(
                "  free rate: {} ({} parameters) over a in [{}, {}]; swept a = {:.4} .. {:.4}\n",
                f.family, f.n_params, f.a_span[0], f.a_span[1], f.swept_a[0], f.swept_a[1]
            ));
            s.push_str(&format!(
                "  effective power law over the swept span: kappa = {:.6e}   p = {:.6}; local p_eff in [{:.4}, {:.4}]\n",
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
                "  max |Edot| / (3e-8 a^-2) over the swept span = {:.3e}\n",
                f.max_rate_over_paper
            ));
            s.push_str(&format!(
                "  gradient: {}, {:.3} s against {:.3} s for one forward model: cost ratio {:.2}{}\n",
                f.gradient,
                f.gradient_wall_s,
                f.forward_wall_s,
                f.gradient_cost_ratio,
                f.alt_gradient
                    .as_ref()
                    .map(|(m, x)| format!(" ({m}: {x:.2})"))
                    .unwrap_or_default()
            ));
        }
    }
    if let Some(inj) = &r.injection {
        if inj.kappa > 0.0 {
            s.push_str(&format!(
                "  injection kappa = {:e}, p = {}{}: kappa {:+.4}%, p {:+.4}%\n",
                inj.kappa,
                inj.p,
                if inj.beta > 0.0 {
                    format!(", beta = {:e} (out of class)", inj.beta)
                } else {
                    String::new()
                },
                100.0 * r.kappa_rel_err.unwrap_or(f64::NAN),
                100.0 * r.p_rel_err.unwrap_or(f64::NAN)
            ));
        } else {
            s.push_str(&format!(
                "  vacuum data: kappa / 3e-8 = {:.3e}\n",
                r.kappa / 3e-8
            ));
        }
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

/// Dephasing against the vacuum truth of the data, the vacuum model and the fitted model,
/// and the fitted model's residual, as two PNGs in `dir`.
fn dephasing_plots(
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
    let inj = prep.injection.filter(|i| i.kappa > 0.0);
    let (ys, ylab, log_y, title) = match inj {
        Some(j) => (
            xs.iter()
                .map(|&a| rate.edot(&r.theta, a) / (-j.kappa * a.powf(-(j.p + 1.0))))
                .collect::<Vec<_>>(),
            "recovered / injected Edot",
            false,
            format!(
                "{name}: recovered rate ({}) / injected -{:e} a^-{}",
                f.family,
                j.kappa,
                j.p + 1.0
            ),
        ),
        None => (
            xs.iter().map(|&a| rate.edot(&r.theta, a).abs()).collect(),
            "|Edot| recovered",
            true,
            format!("{name}: recovered |Edot| ({})", f.family),
        ),
    };
    let png = dir.join(format!("{name}-rate.png"));
    plot::lines_with_span(
        &png,
        &[Series {
            name: format!("{} rate", f.family),
            x: xs,
            y: ys,
        }],
        "a [r0]",
        ylab,
        &title,
        log_y,
        Some((f.swept_a[0], f.swept_a[1], "swept by the inspiral".into())),
    )?;
    Ok(vec![csv, png])
}

/// Landscape of a prepared fit, written as CSV and PNG.
fn landscape(
    spec: &FitSpec,
    prep: &Prepared,
    grid: [usize; 2],
    png: &Path,
    csv: &Path,
    fitted: Option<&FitReport>,
) -> Result<Landscape> {
    let n = (grid[0] * grid[1]) as u64;
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] landscape {bar:30} {pos}/{len} eta {eta}",
        )
        .unwrap(),
    );
    let tick = || pb.inc(1);
    let l = instrument::landscape(
        &prep.forward,
        &prep.data,
        spec.landscape.kappa,
        spec.landscape.p,
        grid,
        &tick,
    );
    pb.finish_and_clear();
    atomic_write(csv, l.to_csv().as_bytes())?;
    let mut marks = Vec::new();
    if let Some(inj) = &prep.injection {
        if inj.kappa > 0.0 {
            marks.push(Mark {
                x: inj.kappa,
                y: inj.p,
                label: "injection".into(),
                style: MarkStyle::Injection,
            });
        }
    }
    for s in &spec.fit.starts {
        marks.push(Mark {
            x: s[0],
            y: s[1],
            label: "start".into(),
            style: MarkStyle::Start,
        });
    }
    if let Some(r) = fitted {
        marks.push(Mark {
            x: r.kappa,
            y: r.p,
            label: "fitted minimum".into(),
            style: MarkStyle::Minimum,
        });
    }
    plot::heatmap(
        png,
        &l.kappa,
        &l.p,
        &l.rms,
        "kappa",
        "p",
        &format!(
            "{}: RMS phase residual, {}@{} ({})",
            spec.name,
            spec.model.arm,
            spec.model.window,
            prep.forward.entry.name()
        ),
        "RMS [rad]",
        true,
        &marks,
    )?;
    Ok(l)
}

pub fn run_fit(a: &FitArgs) -> Result<()> {
    let spec = FitSpec::read(&a.spec)?;
    if let Some(d) = &a.data {
        if !d.is_file() {
            return Err(Error::msg(format!(
                "data file {} does not exist",
                d.display()
            )));
        }
    }
    if let Some(p) = &a.json {
        check_writable(p)?;
    }
    if let Some(d) = &a.out {
        std::fs::create_dir_all(d)
            .map_err(|e| Error::msg(format!("cannot create {}: {e}", d.display())))?;
    }
    let prep = prepare(&spec, &spec_dir(&a.spec), a.data.as_deref())?;
    let mut r = fit(&spec, &prep)?;
    print!("{}", summary(&r));
    let mut rate_files = Vec::new();
    if let Some(d) = &a.out {
        rate_files = rate_outputs(d, &spec.name, &prep, &mut r)?;
    }
    if let Some(p) = &a.json {
        write_json(p, &r)?;
        println!("  wrote {}", p.display());
    }
    if let Some(d) = &a.out {
        let j = d.join(format!("{}.json", spec.name));
        write_json(&j, &r)?;
        let (p1, p2) = dephasing_plots(d, &spec.name, &prep, &r)?;
        println!(
            "  wrote {}, {}, {}",
            j.display(),
            p1.display(),
            p2.display()
        );
        for f in &rate_files {
            println!("  wrote {}", f.display());
        }
    }
    Ok(())
}

pub fn run_landscape(a: &LandscapeArgs) -> Result<()> {
    let spec = FitSpec::read(&a.spec)?;
    check_data_file(a.data.as_deref())?;
    let grid = match &a.grid {
        Some(g) => parse_grid(g)?,
        None => spec.landscape.grid,
    };
    let png = a
        .png
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}-landscape.png", spec.name)));
    let csv = a.csv.clone().unwrap_or_else(|| png.with_extension("csv"));
    check_writable(&png)?;
    check_writable(&csv)?;
    let prep = prepare(&spec, &spec_dir(&a.spec), a.data.as_deref())?;
    let l = landscape(&spec, &prep, grid, &png, &csv, None)?;
    let (k, p, rms) = l.minimum();
    println!(
        "{}: landscape {}x{} over kappa [{:e}, {:e}] x p [{}, {}]",
        spec.name,
        grid[0],
        grid[1],
        spec.landscape.kappa[0],
        spec.landscape.kappa[1],
        spec.landscape.p[0],
        spec.landscape.p[1]
    );
    let failed = l.rms.iter().flatten().filter(|x| !x.is_finite()).count();
    if failed == grid[0] * grid[1] {
        println!("  no grid minimum: the forward model lost the orbit at every grid point");
    } else {
        println!("  grid minimum: kappa = {k:.4e}, p = {p:.4}, RMS {rms:.3e} rad");
    }
    if failed > 0 {
        eprintln!(
            "sinfonia: warning: the forward model lost the orbit at {failed} of {} grid points (NaN in the CSV)",
            grid[0] * grid[1]
        );
    }
    println!("  wrote {}, {}", csv.display(), png.display());
    Ok(())
}

/// The main job: the paper's injection and the vacuum null, with the landscape and plots.
pub fn run_main(a: &RunArgs) -> Result<()> {
    let grid_override = a.grid.as_deref().map(parse_grid).transpose()?;
    std::fs::create_dir_all(&a.out).map_err(|e| {
        Error::msg(format!(
            "cannot create output directory {}: {e}",
            a.out.display()
        ))
    })?;
    check_writable(&a.out.join("probe.json"))?;
    let here = PathBuf::from(".");
    let mut reports = Vec::new();
    for (text, src) in [
        (PAPER_DRAG, "fits/paper-drag.toml (embedded)"),
        (VACUUM_NULL, "fits/vacuum-null.toml (embedded)"),
    ] {
        let spec = FitSpec::parse(text, src)?;
        let prep = prepare(&spec, &here, None)?;
        let r = fit(&spec, &prep)?;
        print!("{}", summary(&r));
        let j = a.out.join(format!("{}.json", spec.name));
        write_json(&j, &r)?;
        let (p1, p2) = dephasing_plots(&a.out, &spec.name, &prep, &r)?;
        println!(
            "  wrote {}, {}, {}",
            j.display(),
            p1.display(),
            p2.display()
        );
        if spec.name == "paper-drag" && !a.no_landscape {
            let grid = grid_override.unwrap_or(spec.landscape.grid);
            let png = a.out.join("paper-drag-landscape.png");
            let csv = a.out.join("paper-drag-landscape.csv");
            let l = landscape(&spec, &prep, grid, &png, &csv, Some(&r))?;
            let (k, p, rms) = l.minimum();
            println!("  landscape {}x{}: grid minimum kappa = {k:.4e}, p = {p:.4}, RMS {rms:.3e} rad; wrote {}, {}", grid[0], grid[1], csv.display(), png.display());
        }
        reports.push(r);
    }
    write_json(&a.out.join("run.json"), &reports)?;
    println!("wrote {}", a.out.join("run.json").display());
    Ok(())
}
