//! `sinfonia run`: the main job (the paper's injection and the vacuum null, with the
//! landscape and the plots; then the posterior of the noisy injection, issue 32.6).

use crate::cli::fit::{dephasing_plots, fit_with_progress, prepare, spinner, summary, write_json};
use crate::cli::landscape::{self, grid_arg};
use crate::cli::sample::{summary as sample_summary, write_outputs};
use crate::error::{Error, Result};
use crate::inference::analysis::sample::sample;
use crate::inference::config::plan::FitPlan;
use crate::inference::sampling::SamplerKind;
use crate::output::StagedDir;
use crate::{out, outln};
use std::path::{Path, PathBuf};

/// The paper's injection, embedded so the main job runs from any directory.
pub const PAPER_DRAG: &str = include_str!("../../fits/paper-drag.toml");
/// The vacuum null, embedded.
pub const VACUUM_NULL: &str = include_str!("../../fits/vacuum-null.toml");
/// The paper's injection with noise and the vacuum free, for the posterior, embedded.
pub const PAPER_POSTERIOR: &str = include_str!("../../fits/paper-drag-posterior.toml");

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Output directory (created if missing).
    #[arg(long, default_value = "sinfonia-out")]
    pub out: PathBuf,
    /// Landscape grid `NxM` (kappa x p), overriding the spec's.
    #[arg(long, allow_hyphen_values = true, value_parser = grid_arg)]
    pub grid: Option<[usize; 2]>,
    /// Skip the landscape.
    #[arg(long)]
    pub no_landscape: bool,
    /// Skip the posterior of the noisy injection (`sinfonia sample --sampler auto` on
    /// fits/paper-drag-posterior.toml, about 50 s on 2 cores).
    #[arg(long)]
    pub no_posterior: bool,
}

/// The main job: the paper's injection and the vacuum null, with the landscape and plots.
///
/// The output directory appears whole or not at all: every file is written into a staged
/// directory (a sibling `.DIR.tmpPID` renamed onto a new `--out`, or `DIR/.sinfonia-stage.tmpPID`
/// inside an existing one, whose files are then renamed into it as a set) only when the whole
/// job has succeeded; an error or a signal leaves `--out` as it was, and an existing `--out`
/// keeps its mode and the files the job does not write ([`StagedDir`]). The destination is
/// checked before any work (a file, a device, a FIFO or a read-only directory is refused).
/// Standard output comes last, so a closed stdout loses no file.
pub fn run(a: &RunArgs) -> Result<()> {
    let grid_override = a.grid;
    if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| {
            Error::msg(format!(
                "cannot create output directory {}: {e}",
                parent.display()
            ))
        })?;
    }
    let staged = StagedDir::new(&a.out)?;
    let dir = staged.path().to_path_buf();
    // the paths as they will be once the set is in place
    let shown = |p: &Path| match p.file_name() {
        Some(n) => a.out.join(n).display().to_string(),
        None => p.display().to_string(),
    };
    let here = PathBuf::from(".");
    let mut text = String::new();
    let mut reports = Vec::new();
    for (spec_text, src) in [
        (PAPER_DRAG, "fits/paper-drag.toml (embedded)"),
        (VACUUM_NULL, "fits/vacuum-null.toml (embedded)"),
    ] {
        let plan = FitPlan::parse(spec_text, src)?;
        let name = plan.name();
        let prep = prepare(&plan, &here, None)?;
        let r = fit_with_progress(&plan, &prep)?;
        text += &summary(&r);
        let j = dir.join(format!("{}.json", name));
        write_json(&j, &r)?;
        let (p1, p2) = dephasing_plots(&dir, name, &prep, &r)?;
        text += &format!("  wrote {}, {}, {}\n", shown(&j), shown(&p1), shown(&p2));
        if name == "paper-drag" && !a.no_landscape {
            let grid = grid_override.unwrap_or(plan.spec.landscape.grid);
            let png = dir.join("paper-drag-landscape.png");
            let csv = dir.join("paper-drag-landscape.csv");
            let l = landscape::render(&plan, &prep, grid, &png, &csv, Some(&r))?;
            let (k, p, rms) = l.minimum();
            text += &format!("  landscape {}x{}: grid minimum kappa = {k:.4e}, p = {p:.4}, RMS {rms:.3e} rad; wrote {}, {}\n", grid[0], grid[1], shown(&csv), shown(&png));
        }
        reports.push(r);
    }
    if !a.no_posterior {
        let src = "fits/paper-drag-posterior.toml (embedded)";
        let plan = FitPlan::parse(PAPER_POSTERIOR, src)?;
        let name = plan.name().to_string();
        let prep = prepare(&plan, &here, None)?;
        let pb = spinner(&format!("{name}: sampling"));
        let r = sample(
            &plan,
            &prep,
            SamplerKind::Auto,
            None,
            &|m| pb.set_message(format!("{name}: {m}")),
            None,
        );
        pb.finish_and_clear();
        let r = r?;
        let files = write_outputs(&dir, &a.out, &name, SamplerKind::Auto, &r)?;
        text += &sample_summary(&r);
        let shown_files: Vec<String> = files.iter().map(|f| shown(&dir.join(f))).collect();
        text += &format!("  wrote {}\n", shown_files.join(", "));
    }
    write_json(&dir.join("run.json"), &reports)?;
    staged.commit()?;
    out!("{text}")?;
    outln!("wrote {}", a.out.join("run.json").display())?;
    Ok(())
}
