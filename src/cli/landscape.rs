//! `sinfonia landscape`: the RMS residual over a (kappa, p) grid, as CSV and a heatmap.

use crate::cli::fit::{check_data_file, prepare, spec_dir};
use crate::cli::plot::{self, Mark, MarkStyle};
use crate::error::{Error, Result};
use crate::inference::instrument::{self, FitReport, Landscape, Prepared};
use crate::inference::spec::{grid_ok, FitPlan, GRID_SIZES};
use crate::outln;
use crate::output::{atomic_write, check_writable, refuse_overwrite_inputs};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct LandscapeArgs {
    /// Fit spec (TOML).
    pub spec: PathBuf,
    /// A phase history replacing the spec's data source.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Grid `NxM` (kappa x p), overriding the spec's.
    #[arg(long, allow_hyphen_values = true, value_parser = grid_arg)]
    pub grid: Option<[usize; 2]>,
    /// PNG heatmap path (default: <name>-landscape.png).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// CSV path (default: <name>-landscape.csv beside the PNG).
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// A grid `NxM` (each within the spec's grid sizes).
pub(crate) fn parse_grid(s: &str) -> Result<[usize; 2]> {
    let bad = || {
        Error::domain(
            "grid",
            s,
            &format!(
                "expected NxM with {} <= N, M <= {}, e.g. 21x21",
                GRID_SIZES.start(),
                GRID_SIZES.end()
            ),
        )
    };
    let (a, b) = s.split_once('x').ok_or_else(bad)?;
    let n: usize = a.trim().parse().map_err(|_| bad())?;
    let m: usize = b.trim().parse().map_err(|_| bad())?;
    if !grid_ok([n, m]) {
        return Err(bad());
    }
    Ok([n, m])
}

/// `--grid` as clap parses it: a malformed grid is a usage error (exit 2).
pub(crate) fn grid_arg(s: &str) -> std::result::Result<[usize; 2], String> {
    parse_grid(s).map_err(|e| e.to_string())
}

/// Landscape of a prepared fit, written as CSV and PNG.
pub(crate) fn render(
    plan: &FitPlan,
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
        plan.spec.landscape.kappa,
        plan.spec.landscape.p,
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
    for s in &plan.spec.fit.starts {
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
            plan.name(),
            plan.spec.model.arm,
            plan.spec.model.window,
            prep.forward.entry.name()
        ),
        "RMS [rad]",
        true,
        &marks,
    )?;
    Ok(l)
}

/// `sinfonia landscape`.
pub fn run(a: &LandscapeArgs) -> Result<()> {
    let plan = FitPlan::read(&a.spec)?;
    let spec = &plan.spec;
    check_data_file(a.data.as_deref())?;
    let grid = a.grid.unwrap_or(spec.landscape.grid);
    let png = a
        .png
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}-landscape.png", spec.name)));
    let csv = a.csv.clone().unwrap_or_else(|| png.with_extension("csv"));
    let mut inputs = vec![a.spec.clone()];
    inputs.extend(a.data.iter().cloned());
    if let Some(f) = plan.data_file(&spec_dir(&a.spec)) {
        inputs.push(f);
    }
    refuse_overwrite_inputs(
        &[png.as_path(), csv.as_path()],
        &inputs.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
    )?;
    check_writable(&png)?;
    check_writable(&csv)?;
    let prep = prepare(&plan, &spec_dir(&a.spec), a.data.as_deref())?;
    let l = render(&plan, &prep, grid, &png, &csv, None)?;
    let (k, p, rms) = l.minimum();
    outln!(
        "{}: landscape {}x{} over kappa [{:e}, {:e}] x p [{}, {}]",
        spec.name,
        grid[0],
        grid[1],
        spec.landscape.kappa[0],
        spec.landscape.kappa[1],
        spec.landscape.p[0],
        spec.landscape.p[1]
    )?;
    let failed = l.rms.iter().flatten().filter(|x| !x.is_finite()).count();
    if failed == grid[0] * grid[1] {
        outln!("  no grid minimum: the forward model lost the orbit at every grid point")?;
    } else {
        outln!("  grid minimum: kappa = {k:.4e}, p = {p:.4}, RMS {rms:.3e} rad")?;
    }
    if failed > 0 {
        eprintln!(
            "sinfonia: warning: the forward model lost the orbit at {failed} of {} grid points (status `lost` in the CSV)",
            grid[0] * grid[1]
        );
    }
    outln!("  wrote {}, {}", csv.display(), png.display())?;
    Ok(())
}
