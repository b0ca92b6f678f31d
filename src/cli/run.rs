//! `sinfonia run`: the main job (the paper's injection and the vacuum null, with the
//! landscape and the plots).

use crate::cli::fit::{dephasing_plots, fit_with_progress, prepare, summary, write_json};
use crate::cli::landscape::{self, parse_grid};
use crate::error::{Error, Result};
use crate::inference::spec::FitPlan;
use crate::output::check_writable;
use std::path::PathBuf;

/// The paper's injection, embedded so the main job runs from any directory.
pub const PAPER_DRAG: &str = include_str!("../../fits/paper-drag.toml");
/// The vacuum null, embedded.
pub const VACUUM_NULL: &str = include_str!("../../fits/vacuum-null.toml");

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

/// The main job: the paper's injection and the vacuum null, with the landscape and plots.
pub fn run(a: &RunArgs) -> Result<()> {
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
        let plan = FitPlan::parse(text, src)?;
        let name = plan.name();
        let prep = prepare(&plan, &here, None)?;
        let r = fit_with_progress(&plan, &prep)?;
        print!("{}", summary(&r));
        let j = a.out.join(format!("{}.json", name));
        write_json(&j, &r)?;
        let (p1, p2) = dephasing_plots(&a.out, name, &prep, &r)?;
        println!(
            "  wrote {}, {}, {}",
            j.display(),
            p1.display(),
            p2.display()
        );
        if name == "paper-drag" && !a.no_landscape {
            let grid = grid_override.unwrap_or(plan.spec.landscape.grid);
            let png = a.out.join("paper-drag-landscape.png");
            let csv = a.out.join("paper-drag-landscape.csv");
            let l = landscape::render(&plan, &prep, grid, &png, &csv, Some(&r))?;
            let (k, p, rms) = l.minimum();
            println!("  landscape {}x{}: grid minimum kappa = {k:.4e}, p = {p:.4}, RMS {rms:.3e} rad; wrote {}, {}", grid[0], grid[1], csv.display(), png.display());
        }
        reports.push(r);
    }
    write_json(&a.out.join("run.json"), &reports)?;
    println!("wrote {}", a.out.join("run.json").display());
    Ok(())
}
