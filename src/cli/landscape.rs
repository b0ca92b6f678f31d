//! `sinfonia landscape`: the RMS residual over a (kappa, p) grid, as CSV and a heatmap.

use crate::cli::fit::{check_data_file, prepare, spec_dir};
use crate::cli::plot::{self, LandscapePlot, Mark, MarkStyle};
use crate::error::{Error, Result};
use crate::inference::analysis::campaign::{shard_arg, Shard};
use crate::inference::analysis::landscape::Landscape;
use crate::inference::analysis::prepare::Prepared;
use crate::inference::config::plan::{grid_ok, FitPlan, GRID_SIZES};
use crate::inference::config::plan::{DataPlan, Injection};
use crate::inference::report::fit::FitReport;
use crate::outln;
use crate::output::{
    atomic_write, blob::fnv1a, check_output_dir, check_writable, refuse_overwrite_inputs, FileSet,
};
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
    /// Compute only shard i of n (0 <= i < n: the cells c = ip * n_kappa + ik with
    /// c mod n = i) and write its rows to --parts DIR; `--merge DIR` then renders the whole.
    #[arg(long, value_parser = shard_arg, requires = "parts", conflicts_with = "merge")]
    pub shard: Option<Shard>,
    /// The directory of the shards' partial rows (`<name>-landscape-part-I-of-N.csv`).
    #[arg(long, requires = "shard")]
    pub parts: Option<PathBuf>,
    /// Merge the partial rows in this directory into the CSV and PNG (identical to a
    /// one-process landscape); no forward model is run.
    #[arg(long)]
    pub merge: Option<PathBuf>,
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
    let l = crate::inference::analysis::landscape::landscape(
        &prep.forward,
        &prep.data,
        plan.spec.landscape.kappa,
        plan.spec.landscape.p,
        grid,
        &tick,
    );
    pb.finish_and_clear();
    draw(
        plan,
        prep.injection.as_ref(),
        prep.forward.entry.name(),
        l,
        png,
        csv,
        fitted,
    )
}

/// Write a landscape's CSV and heatmap (the injection, the starts and a fitted minimum
/// marked), as one set: both appear or neither (an error or a signal while the heatmap is
/// drawn leaves the previous CSV and PNG as they were).
pub(crate) fn draw(
    plan: &FitPlan,
    injection: Option<&Injection>,
    entry: &str,
    l: Landscape,
    png: &Path,
    csv: &Path,
    fitted: Option<&FitReport>,
) -> Result<Landscape> {
    let mut set = FileSet::new();
    set.write(csv, l.to_csv().as_bytes())?;
    let mut marks = Vec::new();
    if let Some(inj) = injection {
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
    set.write_with(png, ".png", |tmp| {
        plot::landscape(
            tmp,
            &LandscapePlot {
                xs: &l.kappa,
                ys: &l.p,
                values: &l.rms,
                x_label: "kappa",
                y_label: "p",
                title: &format!(
                    "{}: RMS phase residual, {}@{} ({})",
                    plan.name(),
                    plan.arm_label(),
                    plan.spec.model.window,
                    entry
                ),
                bar_label: "RMS [rad]",
                log_x: true,
                marks: &marks,
            },
        )
    })?;
    set.commit()?;
    Ok(l)
}

/// The hash that ties a shard's rows to the computation (issue 29.3: parts of two specs
/// with one name, grid and ranges merged into one landscape): FNV-1a of the resolved spec
/// (every field, defaults filled, as JSON: comments and layout do not count) and of the
/// bytes of the phase history read (`--data` or the spec's file; none for synthesised
/// data), as 16 hex digits.
fn spec_hash(plan: &FitPlan, spec: &Path, data: Option<&Path>) -> Result<String> {
    let mut bytes = serde_json::to_vec(&plan.spec)
        .map_err(|e| Error::msg(format!("cannot serialise the spec: {e}")))?;
    let file = data
        .map(Path::to_path_buf)
        .or_else(|| plan.data_file(&spec_dir(spec)));
    if let Some(f) = file {
        bytes.push(0);
        bytes.extend(
            std::fs::read(&f)
                .map_err(|e| Error::msg(format!("cannot read {}: {e}", f.display())))?,
        );
    }
    Ok(format!("{:016x}", fnv1a(&bytes)))
}

/// The header line of a shard's partial rows.
fn part_header(
    name: &str,
    hash: &str,
    shard: Shard,
    grid: [usize; 2],
    kappa: [f64; 2],
    p: [f64; 2],
) -> String {
    format!(
        "# sinfonia-landscape-part name={name} spec-hash={hash} shard={shard} grid={}x{} kappa={:e},{:e} p={:e},{:e}",
        grid[0], grid[1], kappa[0], kappa[1], p[0], p[1]
    )
}

fn part_name(name: &str, shard: Shard) -> String {
    format!(
        "{name}-landscape-part-{}-of-{}.csv",
        shard.index, shard.count
    )
}

/// Shard `shard` of the landscape: its cells' rows into `DIR/<name>-landscape-part-I-of-N.csv`.
fn run_part(
    plan: &FitPlan,
    prep: &Prepared,
    hash: &str,
    grid: [usize; 2],
    shard: Shard,
    dir: &Path,
) -> Result<PathBuf> {
    let spec = &plan.spec;
    let (ks, ps) = crate::inference::analysis::landscape::landscape_axes(
        spec.landscape.kappa,
        spec.landscape.p,
        grid,
    );
    let cells: Vec<usize> = shard.indices(grid[0] * grid[1]).collect();
    let pb = ProgressBar::new(cells.len() as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] landscape shard {bar:30} {pos}/{len} eta {eta}",
        )
        .unwrap(),
    );
    let tick = || pb.inc(1);
    let vals = crate::inference::analysis::landscape::landscape_cells(
        &prep.forward,
        &prep.data,
        &ks,
        &ps,
        &cells,
        &tick,
    );
    pb.finish_and_clear();
    let mut text = part_header(
        plan.name(),
        hash,
        shard,
        grid,
        spec.landscape.kappa,
        spec.landscape.p,
    );
    text.push_str("\ncell,rms_rad\n");
    for (c, v) in cells.iter().zip(&vals) {
        if v.is_finite() {
            text.push_str(&format!("{c},{v:e}\n"));
        } else {
            text.push_str(&format!("{c},\n"));
        }
    }
    let path = dir.join(part_name(plan.name(), shard));
    atomic_write(&path, text.as_bytes())?;
    Ok(path)
}

/// The partial-row files in `dir` (of any spec: `*-landscape-part-*.csv`), the inputs that
/// no output may overwrite.
fn part_files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    rd.flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.contains("-landscape-part-") && n.ends_with(".csv"))
        })
        .collect()
}

/// The landscape from its shards' partial rows in `dir` (every shard 0..n of one count,
/// every cell exactly once, the grid and ranges of the spec).
fn merge_parts(
    plan: &FitPlan,
    hash: &str,
    grid: [usize; 2],
    dir: &Path,
) -> Result<(Landscape, usize)> {
    if !dir.is_dir() {
        return Err(Error::msg(format!(
            "landscape parts directory {} does not exist",
            dir.display()
        )));
    }
    let spec = &plan.spec;
    let prefix = format!("{}-landscape-part-", plan.name());
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::msg(format!("cannot read {}: {e}", dir.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".csv"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::msg(format!(
            "{} holds no partial landscape rows of {} ({prefix}I-of-N.csv): run `sinfonia landscape SPEC --shard i/n --parts DIR` first",
            dir.display(),
            plan.name()
        )));
    }
    let n_cells = grid[0] * grid[1];
    let mut vals: Vec<Option<f64>> = vec![None; n_cells];
    let mut count: Option<usize> = None;
    let mut seen_shards = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f)
            .map_err(|e| Error::msg(format!("cannot read {}: {e}", f.display())))?;
        let bad = |line: usize, why: String| Error::File {
            file: f.display().to_string(),
            line,
            why,
        };
        let mut lines = text.lines();
        let head = lines.next().unwrap_or("");
        let shard_s = head
            .split_whitespace()
            .find_map(|w| w.strip_prefix("shard="))
            .ok_or_else(|| {
                bad(
                    1,
                    "not a landscape part (no `# sinfonia-landscape-part ... shard=i/n` header)"
                        .into(),
                )
            })?;
        let shard = Shard::parse(shard_s).map_err(|e| bad(1, e.to_string()))?;
        match head
            .split_whitespace()
            .find_map(|w| w.strip_prefix("spec-hash="))
        {
            None => {
                return Err(bad(
                    1,
                    "a part written without a spec hash (an older sinfonia): it cannot be tied to this spec; recompute it (`sinfonia landscape SPEC --shard i/n --parts DIR`)".into(),
                ))
            }
            Some(h) if h != hash => {
                return Err(bad(
                    1,
                    format!("computed from another spec or data (spec hash {h}, this spec's {hash}): a merge would mix two landscapes; recompute the shards with one spec"),
                ))
            }
            _ => {}
        }
        let want = part_header(
            plan.name(),
            hash,
            shard,
            grid,
            spec.landscape.kappa,
            spec.landscape.p,
        );
        if head != want {
            return Err(bad(
                1,
                format!("computed for another landscape: `{head}`, not `{want}` (the spec's grid and ranges, or --grid)"),
            ));
        }
        match count {
            None => count = Some(shard.count),
            Some(c) if c != shard.count => {
                return Err(bad(
                    1,
                    format!("a part of {} shards among parts of {c}", shard.count),
                ))
            }
            _ => {}
        }
        seen_shards.push(shard.index);
        if lines.next() != Some("cell,rms_rad") {
            return Err(bad(2, "expected the header `cell,rms_rad`".into()));
        }
        for (i, l) in lines.enumerate() {
            let ln = i + 3;
            let (c, v) = l
                .split_once(',')
                .ok_or_else(|| bad(ln, format!("expected `cell,rms_rad`, got `{l}`")))?;
            let c: usize = c
                .parse()
                .map_err(|_| bad(ln, format!("cell `{c}` is not an index")))?;
            if c >= n_cells || !shard.contains(c) {
                return Err(bad(
                    ln,
                    format!("cell {c} does not belong to shard {shard} of {n_cells} cells"),
                ));
            }
            // an RMS is finite and >= 0; a lost cell is written empty (issue 29.4: a
            // negative RMS was merged and became the grid minimum)
            let v: f64 = if v.is_empty() {
                f64::NAN
            } else {
                match v.parse::<f64>() {
                    Ok(x) if x.is_finite() && x >= 0.0 => x,
                    _ => {
                        return Err(bad(
                            ln,
                            format!("rms `{v}` of cell {c} is not a finite number >= 0 (an RMS; a lost cell is empty)"),
                        ))
                    }
                }
            };
            if vals[c].is_some() {
                return Err(bad(ln, format!("cell {c} appears twice")));
            }
            vals[c] = Some(v);
        }
    }
    let n = count.unwrap_or(1);
    seen_shards.sort();
    let missing: Vec<String> = (0..n)
        .filter(|i| seen_shards.binary_search(i).is_err())
        .map(|i| format!("{i}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(Error::msg(format!(
            "{}: missing landscape shard(s) {}",
            dir.display(),
            missing.join(", ")
        )));
    }
    if let Some(c) = vals.iter().position(|v| v.is_none()) {
        return Err(Error::msg(format!(
            "{}: cell {c} has no row (an incomplete part file?)",
            dir.display()
        )));
    }
    let (ks, ps) = crate::inference::analysis::landscape::landscape_axes(
        spec.landscape.kappa,
        spec.landscape.p,
        grid,
    );
    let nk = grid[0];
    let rms = (0..grid[1])
        .map(|ip| (0..nk).map(|ik| vals[ip * nk + ik].unwrap()).collect())
        .collect();
    Ok((
        Landscape {
            kappa: ks,
            p: ps,
            rms,
        },
        n,
    ))
}

/// `sinfonia landscape`.
pub fn run(a: &LandscapeArgs) -> Result<()> {
    let plan = FitPlan::read(&a.spec)?;
    let spec = &plan.spec;
    check_data_file(a.data.as_deref())?;
    let grid = a.grid.unwrap_or(spec.landscape.grid);
    let mut inputs = vec![a.spec.clone()];
    inputs.extend(a.data.iter().cloned());
    if let Some(f) = plan.data_file(&spec_dir(&a.spec)) {
        inputs.push(f);
    }
    if let (Some(shard), Some(dir)) = (a.shard, &a.parts) {
        let part = dir.join(part_name(plan.name(), shard));
        refuse_overwrite_inputs(
            &[part.as_path()],
            &inputs.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
        )?;
        check_output_dir(dir)?;
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::msg(format!("cannot create {}: {e}", dir.display())))?;
        check_writable(&part)?;
        let prep = prepare(&plan, &spec_dir(&a.spec), a.data.as_deref())?;
        let hash = spec_hash(&plan, &a.spec, a.data.as_deref())?;
        let path = run_part(&plan, &prep, &hash, grid, shard, dir)?;
        outln!(
            "{}: landscape {}x{} shard {shard}: {} of {} cells",
            spec.name,
            grid[0],
            grid[1],
            shard.indices(grid[0] * grid[1]).count(),
            grid[0] * grid[1]
        )?;
        outln!("  wrote {}", path.display())?;
        return Ok(());
    }
    let png = a
        .png
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}-landscape.png", spec.name)));
    let csv = a.csv.clone().unwrap_or_else(|| png.with_extension("csv"));
    // a merge reads every part file in its directory: none may be overwritten
    if let Some(dir) = &a.merge {
        inputs.extend(part_files(dir));
    }
    refuse_overwrite_inputs(
        &[png.as_path(), csv.as_path()],
        &inputs.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
    )?;
    check_writable(&png)?;
    check_writable(&csv)?;
    let l = match &a.merge {
        Some(dir) => {
            let hash = spec_hash(&plan, &a.spec, a.data.as_deref())?;
            let (l, n) = merge_parts(&plan, &hash, grid, dir)?;
            // the injection prepare() would mark: synthesised data only
            let inj = match (&plan.data, &a.data) {
                (DataPlan::Truth(i), None) => Some(*i),
                _ => None,
            };
            outln!(
                "{}: merged {n} landscape shard(s) from {}",
                spec.name,
                dir.display()
            )?;
            draw(&plan, inj.as_ref(), plan.entry.name(), l, &png, &csv, None)?
        }
        None => {
            let prep = prepare(&plan, &spec_dir(&a.spec), a.data.as_deref())?;
            render(&plan, &prep, grid, &png, &csv, None)?
        }
    };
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
        errln!(
            "sinfonia: warning: the forward model lost the orbit at {failed} of {} grid points (status `lost` in the CSV)",
            grid[0] * grid[1]
        );
    }
    outln!("  wrote {}, {}", csv.display(), png.display())?;
    Ok(())
}
