//! `sinfonia bench`: the benchmark table (SPEC Table 1) on stdout, rows as JSON on request.

use crate::bench::registry::{
    bench_family_named, Arm, DEFAULT_BENCH, LEARNED_BENCH, LEARNED_SEEDS,
};
use crate::bench::{frontier, run_row, seed_summary, seed_table, table, BenchRow};
use crate::cli::plot;
use crate::error::{large, Error, Result};
use crate::integrators::dop853::MIN_RTOL;
use crate::integrators::truth::Truth;
use crate::maps::chain::WindowRule;
use crate::maps::nn::{network_off_id, NnId};
use crate::output::{atomic_write, check_writable, refuse_overwrite_inputs};
use crate::physics::system::{ForceLaw, System};
use crate::{out, outln};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

/// Most windows a bench row may need (an upper bound: no window shorter than the ISCO orbit).
const MAX_WINDOWS: f64 = 2e7;
/// Smallest tolerance RK45 accepts.
const RK45_MIN_RTOL: f64 = 1e-15;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Bench id `arm@window` (repeatable), e.g. `j2-exp1@isco`, `j2-exp@orbit`, `rk45@1e-12`.
    /// Without it: every default arm.
    #[arg(long = "arm")]
    pub arms: Vec<String>,
    /// Write the rows as a JSON array here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Truth tolerance (the reference every arm is scored against).
    #[arg(long, default_value_t = 1e-14, allow_hyphen_values = true)]
    pub rtol: f64,
    /// Span as a fraction of t_coal, in (0, 1).
    #[arg(long, default_value_t = 0.9, allow_hyphen_values = true)]
    pub frac: f64,
    /// List the default bench ids and exit.
    #[arg(long)]
    pub list: bool,
    /// The accuracy–cost frontier instead of the table: |dphi| at the span end against the
    /// wall time of one whole inspiral (one thread, median of 5 runs) for every default arm
    /// (or the `--arm` ids) and a DOP853 line at rtol 1e-8 .. 1e-13, with the Pareto front.
    #[arg(long)]
    pub frontier: bool,
    /// With `--frontier`: write the log-log frontier plot here (PNG).
    #[arg(long, requires = "frontier")]
    pub png: Option<PathBuf>,
    /// Measure the auto arm's ladder and write it here (TOML; the shipped one is
    /// `assets/ladder.toml`): every `--rung` (default: j2-exp on one orbit to an eighth,
    /// j2-omega2 on half an orbit to an eighth, the learned residual map per orbit, the
    /// direct model at rtol 1e-10 and 1e-11: auto_arm::CANDIDATES), its cost
    /// per likelihood and per Jacobian and its model-error budget at the spec's injection.
    #[arg(long, conflicts_with_all = ["frontier", "arms", "list"])]
    pub ladder: Option<PathBuf>,
    /// With `--ladder`: the likelihood spec to measure on (default: the shipped
    /// fits/paper-drag-noise.toml, the paper's injection with sigma 1e-2 and the vacuum free).
    #[arg(long, requires = "ladder")]
    pub spec: Option<PathBuf>,
    /// With `--ladder`: a candidate rung, `arm@window` or `dop853@<rtol>` (repeatable).
    #[arg(long = "rung", requires = "ladder")]
    pub rungs: Vec<String>,
    /// The likelihood's cost on a spec (issue 31's baseline): one row per forward model
    /// (`--arm arm@window` or `dop853@<rtol>`, repeatable; default: the shipped ladder's
    /// rungs) with its wall per chi^2 and per Jacobian on one core (median of 3), its
    /// model-error chi^2 at the spec's injection and the sample count.
    #[arg(long, value_name = "SPEC", conflicts_with_all = ["frontier", "ladder", "list"])]
    pub likelihood: Option<PathBuf>,
    /// With `--likelihood`: parameter points per call. Only K = 1 exists: batched
    /// evaluation (issue 31.2) is not built, and K > 1 is refused.
    #[arg(long = "batch", requires = "likelihood")]
    pub batch: Vec<usize>,
}

/// The spec the ladder is measured on by default.
const LADDER_SPEC: &str = include_str!("../../fits/paper-drag-noise.toml");

pub fn run(a: &BenchArgs) -> Result<()> {
    if a.list {
        for id in DEFAULT_BENCH {
            outln!("{id}")?;
        }
        for id in LEARNED_BENCH {
            outln!("{id}  (learned: seeds 1, 2, 3 and the network-off row)")?;
        }
        return Ok(());
    }
    if let Some(out) = &a.ladder {
        return run_ladder(a, out);
    }
    if let Some(spec) = &a.likelihood {
        return run_likelihood(a, spec);
    }
    check_span(a.frac, a.rtol)?;
    let outputs: Vec<&Path> = a.json.iter().chain(&a.png).map(|p| p.as_path()).collect();
    refuse_overwrite_inputs(&outputs, &[])?;
    for p in &outputs {
        check_writable(p)?;
    }
    let sys = System::paper();
    let law = sys.vacuum();
    let ids: Vec<String> = if a.arms.is_empty() {
        // the frontier's default points are the paper's table; learned ids join by --arm
        let learned: &[&str] = if a.frontier { &[] } else { LEARNED_BENCH };
        DEFAULT_BENCH
            .iter()
            .chain(learned)
            .map(|s| s.to_string())
            .collect()
    } else {
        a.arms.clone()
    };
    let (ids, groups) = expand_learned(&ids, &sys)?;
    validate_ids(&ids, &sys, &law, a.frac)?;
    if a.frontier {
        return run_frontier(a, &ids, &sys, &law);
    }
    let t_end = sys.t_end(a.frac);
    let pb = progress(ids.len() as u64 + 2);
    let (truth, truth_err) = reference(&sys, &law, t_end, a.rtol, &pb)?;
    let mut rows: Vec<BenchRow> = Vec::new();
    let mut by_id: Vec<(String, usize)> = Vec::new();
    let mut failures = Vec::new();
    for id in &ids {
        pb.set_message(id.clone());
        match run_row(id, &sys, &law, &truth, truth_err, a.frac) {
            Ok(r) => {
                by_id.push((id.clone(), rows.len()));
                rows.push(r)
            }
            Err(e) => failures.push(format!("{id}: {e}")),
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let find = |id: &str| by_id.iter().find(|(i, _)| i == id).map(|(_, k)| &rows[*k]);
    let mut summaries = Vec::new();
    for g in &groups {
        let seeded: Vec<&BenchRow> = g.seeded.iter().filter_map(|id| find(id)).collect();
        if seeded.len() == g.seeded.len() {
            let arm = g.id.split_once('@').map(|(a, _)| a).unwrap_or(&g.id);
            let off_arm = g.off.split_once('@').map(|(a, _)| a).unwrap_or(&g.off);
            summaries.push(seed_summary(
                arm,
                &LEARNED_SEEDS,
                &seeded,
                off_arm,
                find(&g.off),
            ));
        }
    }
    rows.extend(summaries);
    // the file first: a closed stdout must not lose it
    if let Some(p) = &a.json {
        let v = serde_json::to_string_pretty(&rows).map_err(|e| Error::msg(e.to_string()))?;
        atomic_write(p, v.as_bytes())?;
    }
    for f in &failures {
        errln!("sinfonia: bench row failed: {f}");
    }
    outln!(
        "SINFONIA bench: nu = {}, r0 = {} M, span 0 .. {} t_coal = {:.2}; truth DOP853 rtol {:e}: phase {:.7} rad, self-error {:.2e} rad (vs rtol {:e}), {} steps, {:.3} s",
        sys.nu,
        sys.r0,
        a.frac,
        t_end,
        a.rtol,
        truth.phase_at(t_end)?,
        truth_err,
        a.rtol * 10.0,
        truth.steps,
        truth.wall_s
    )?;
    out!("{}", table(&rows))?;
    if rows.iter().any(|r| r.seeds.is_some()) {
        out!("{}", seed_table(&rows))?;
    }
    if !failures.is_empty() {
        return Err(Error::msg(format!(
            "{} bench row(s) failed",
            failures.len()
        )));
    }
    Ok(())
}

/// The span fraction and the truth tolerance a bench takes.
fn check_span(frac: f64, rtol: f64) -> Result<()> {
    if !(frac > 0.0 && frac < 1.0) {
        return Err(Error::domain("frac", frac, "must lie in (0, 1)"));
    }
    if !(rtol > MIN_RTOL && rtol < 1e-6) {
        return Err(Error::domain(
            "rtol",
            format!("{:e}", rtol),
            &format!("the truth tolerance must lie in ({MIN_RTOL:.2e}, 1e-6) (DOP853 in f64)"),
        ));
    }
    Ok(())
}

/// One bench id's row as `sinfonia bench --arm ID --rtol R --frac F` scores it (the same
/// checks, truth and self-error), without the terminal: for library callers (the Python
/// package, `python/`). A learned id needs its `seed=`.
///
/// The paper's one-step exponential per orbit against the corrected map `j2c` per orbit,
/// over 5% of t_coal (62 windows; the truth at rtol 1e-13): 2.3e-5 rad against 4e-11, at the
/// truth's own error:
///
/// ```
/// let exp1 = sinfonia::cli::bench::one_row("j2-exp1@orbit", 1e-13, 0.05)?;
/// let j2c = sinfonia::cli::bench::one_row("j2c@orbit", 1e-13, 0.05)?;
/// assert_eq!(j2c.windows, exp1.windows);
/// assert!(j2c.dphi_rad.abs() < exp1.dphi_rad.abs() / 1000.0);
/// # Ok::<(), sinfonia::error::Error>(())
/// ```
pub fn one_row(id: &str, rtol: f64, frac: f64) -> Result<BenchRow> {
    check_span(frac, rtol)?;
    let sys = System::paper();
    let law = sys.vacuum();
    let (ids, groups) = expand_learned(&[id.to_string()], &sys)?;
    if !groups.is_empty() || ids.len() != 1 {
        return Err(Error::domain(
            "arm",
            id,
            "a learned id runs several seeds: give one with seed=N (e.g. nn-j2:seed=1@isco)",
        ));
    }
    validate_ids(&ids, &sys, &law, frac)?;
    let (truth, truth_err) = reference(&sys, &law, sys.t_end(frac), rtol, &ProgressBar::hidden())?;
    run_row(&ids[0], &sys, &law, &truth, truth_err, frac)
}

/// Check every id before the long work: it parses, its window count is bounded, it leaves
/// at least two windows in the span, its tolerance is one the integrator takes.
fn validate_ids(ids: &[String], sys: &System, law: &ForceLaw<f64>, frac: f64) -> Result<()> {
    let t_end = sys.t_end(frac);
    for id in ids {
        match crate::bench::registry::parse(id, sys, law)?.built {
            Arm::Map { rule, .. } => {
                let n = t_end / rule.h_min(sys);
                if !(n <= MAX_WINDOWS) {
                    let n = large(n);
                    return Err(Error::domain(
                        "window",
                        id,
                        &format!("the span 0 .. {} t_coal could take up to {n} windows (limit {MAX_WINDOWS:.0e}); use a longer window or a smaller --frac", frac),
                    ));
                }
                // scoring needs at least two windows (a growth exponent, a track fraction)
                let h0 = rule.h(&sys.z0())?;
                if !(2.0 * h0 <= t_end) {
                    let h0 = large(h0);
                    return Err(Error::domain(
                        "window",
                        id,
                        &format!("one window from z0 is {h0} long, more than half the span 0 .. {t_end:.2}: scoring needs at least two windows; use a shorter window or a larger --frac"),
                    ));
                }
            }
            Arm::Rk45 { rtol } if rtol <= RK45_MIN_RTOL => {
                return Err(Error::domain(
                    "tolerance",
                    format!("{id} ({rtol:e})"),
                    &format!("RK45 needs rtol > {RK45_MIN_RTOL:e}"),
                ))
            }
            Arm::Dop853 { rtol } if rtol <= MIN_RTOL => {
                return Err(Error::domain(
                    "tolerance",
                    format!("{id} ({rtol:e})"),
                    &format!("DOP853 needs rtol > {MIN_RTOL:.2e}"),
                ))
            }
            _ => {}
        }
    }
    Ok(())
}

/// A progress bar of `n` steps on stderr.
fn progress(n: u64) -> ProgressBar {
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
            .unwrap(),
    );
    pb
}

/// The truth at `rtol` and its own error (the phase difference at `t_end` from the solve at
/// a 10x looser tolerance); two steps of `pb`.
fn reference(
    sys: &System,
    law: &ForceLaw<f64>,
    t_end: f64,
    rtol: f64,
    pb: &ProgressBar,
) -> Result<(Truth, f64)> {
    pb.set_message(format!("truth (DOP853, rtol {rtol:e})"));
    let truth = Truth::solve(sys, law, t_end, rtol)?;
    pb.inc(1);
    pb.set_message("truth self-error (rtol 10x looser)");
    let loose = Truth::solve(sys, law, t_end, rtol * 10.0)?;
    let truth_err = (loose.phase_at(t_end)? - truth.phase_at(t_end)?).abs();
    pb.inc(1);
    Ok((truth, truth_err))
}

/// `sinfonia bench --frontier`: every point scored as the plain bench scores it and timed
/// per whole inspiral on one thread (`bench::frontier`); the files first, then the table.
fn run_frontier(a: &BenchArgs, ids: &[String], sys: &System, law: &ForceLaw<f64>) -> Result<()> {
    let t_end = sys.t_end(a.frac);
    let (arms, line) = frontier::split_ids(ids, sys, law)?;
    let mut jobs: Vec<(String, Option<&str>)> = arms.into_iter().map(|id| (id, None)).collect();
    jobs.extend(line.iter().map(|&r| {
        (
            frontier::dop853_id(r),
            Some(crate::bench::registry::DOP853_ARM),
        )
    }));
    let pool = frontier::timing_pool()?;
    let pb = progress(jobs.len() as u64 + 2);
    let (truth, truth_err) = reference(sys, law, t_end, a.rtol, &pb)?;
    let mut points = Vec::with_capacity(jobs.len());
    let mut failures = Vec::new();
    for (id, arm) in &jobs {
        pb.set_message(id.clone());
        match frontier::run_point(id, *arm, sys, law, &truth, truth_err, a.frac, &pool) {
            Ok(p) => points.push(p),
            Err(e) => {
                let (name, window) = match crate::bench::registry::parse(id, sys, law) {
                    Ok(s) => (arm.map(str::to_string).unwrap_or(s.arm), s.window),
                    Err(_) => (id.clone(), String::new()),
                };
                failures.push(format!("{id}: {e}"));
                points.push(frontier::Point::failed(id, &name, &window, e.to_string()));
            }
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    frontier::mark_front(&mut points, truth_err);
    // the files first: a closed stdout must not lose them
    if let Some(p) = &a.json {
        let v = serde_json::to_string_pretty(&points).map_err(|e| Error::msg(e.to_string()))?;
        atomic_write(p, v.as_bytes())?;
    }
    if let Some(p) = &a.png {
        plot_frontier(p, &points, truth_err, a.frac)?;
    }
    for f in &failures {
        errln!("sinfonia: frontier point failed: {f}");
    }
    outln!(
        "SINFONIA frontier: nu = {}, r0 = {} M, span 0 .. {} t_coal = {:.2}; truth DOP853 rtol {:e}, self-error {:.2e} rad; {} points",
        sys.nu,
        sys.r0,
        a.frac,
        t_end,
        a.rtol,
        truth_err,
        points.len()
    )?;
    out!("{}", frontier::table(&points))?;
    let mut front: Vec<&frontier::Point> = points.iter().filter(|p| p.pareto).collect();
    front.sort_by(|x, y| {
        let k = |p: &frontier::Point| p.ms_per_inspiral.unwrap_or(f64::INFINITY);
        k(x).total_cmp(&k(y))
    });
    let list: Vec<String> = front
        .iter()
        .map(|p| format!("{}@{}", p.arm, p.window))
        .collect();
    outln!("Pareto front, cheapest first: {}", list.join(", "))?;
    if !failures.is_empty() {
        return Err(Error::msg(format!(
            "{} frontier point(s) failed",
            failures.len()
        )));
    }
    Ok(())
}

/// The frontier's figure: every point that ran, the DOP853 line, the front, the truth's
/// own error.
fn plot_frontier(path: &Path, points: &[frontier::Point], truth_err: f64, frac: f64) -> Result<()> {
    let marks: Vec<plot::FrontierMark> = points
        .iter()
        .filter_map(|p| {
            let (d, ms) = (p.dphi_rad?, p.ms_per_inspiral?);
            // the line family's points (the DOP853 line) are labelled by their tolerance
            let label = if bench_family_named(p.family).line {
                p.window.trim_start_matches("rtol ").to_string()
            } else {
                format!("{}@{}", p.arm, p.window)
            };
            Some(plot::FrontierMark {
                label,
                family: p.family.to_string(),
                ms,
                abs_dphi: d.abs(),
                pareto: p.pareto,
                lost: p.lost,
            })
        })
        .collect();
    plot::frontier(
        path,
        &plot::FrontierPlot {
            marks: &marks,
            floor: truth_err,
            title: &format!("Accuracy vs cost over 0 .. {frac} t_coal (one thread)"),
        },
    )
}

/// A learned bench id run over its seeds, with its network-off row.
struct LearnedGroup {
    id: String,
    seeded: Vec<String>,
    off: String,
}

/// Expand every learned id without `seed=` into its seeds, adding the network-off id after
/// them (once); other ids pass unchanged. Duplicates are dropped, order kept.
fn expand_learned(ids: &[String], sys: &System) -> Result<(Vec<String>, Vec<LearnedGroup>)> {
    let mut out: Vec<String> = Vec::new();
    let mut groups = Vec::new();
    let push = |out: &mut Vec<String>, id: String| {
        if !out.contains(&id) {
            out.push(id);
        }
    };
    for id in ids {
        let learned = id.split_once('@').filter(|(a, _)| a.starts_with("nn-"));
        match learned {
            // a network-off id (`nn-j0:off`) runs once, as it is
            Some((arm, w))
                if !arm.contains("seed=") && !crate::maps::nn::id_parts(arm).1.contains(&"off") =>
            {
                let rule = WindowRule::parse(w, sys)?;
                let seeded: Vec<String> = LEARNED_SEEDS
                    .iter()
                    .map(|&s| format!("{}@{w}", NnId::with_seed(arm, s)))
                    .collect();
                let off = format!("{}@{w}", network_off_id(arm, sys, &rule)?);
                for s in &seeded {
                    push(&mut out, s.clone());
                }
                push(&mut out, off.clone());
                groups.push(LearnedGroup {
                    id: id.clone(),
                    seeded,
                    off,
                });
            }
            _ => push(&mut out, id.clone()),
        }
    }
    Ok((out, groups))
}

/// `sinfonia bench --ladder FILE`: measure the candidate rungs (analysis::auto_arm::measure)
/// and write the ladder file; the table on stdout.
fn run_ladder(a: &BenchArgs, out: &Path) -> Result<()> {
    use crate::inference::analysis::auto_arm::CANDIDATES;
    use crate::inference::config::ladder::{Ladder, RungModel};
    use crate::inference::config::schema::SigmaSpec;
    let inputs: Vec<&Path> = a.spec.iter().map(|p| p.as_path()).collect();
    let outputs: Vec<&Path> = std::iter::once(out).chain(a.json.as_deref()).collect();
    refuse_overwrite_inputs(&outputs, &inputs)?;
    for p in &outputs {
        check_writable(p)?;
    }
    let ids: Vec<String> = if a.rungs.is_empty() {
        CANDIDATES.iter().map(|s| s.to_string()).collect()
    } else {
        a.rungs.clone()
    };
    let models = ids
        .iter()
        .map(|id| RungModel::parse(id))
        .collect::<Result<Vec<_>>>()?;
    let (plan, prep, rows) = measured(a.spec.as_deref(), &models)?;
    let what = a.spec.as_ref().map_or_else(
        || "fits/paper-drag-noise.toml".to_string(),
        |p| p.display().to_string(),
    );
    let lp = plan
        .likelihood
        .as_ref()
        .expect("measure checked the likelihood mode");
    let measured_on = format!(
        "{what}: span 0 .. {:.2} ({} t_coal), {} samples, sigma {}, free {}; at the injection",
        plan.t_end,
        plan.spec.system.frac,
        prep.data.t.len(),
        match plan.spec.noise.as_ref().map(|n| &n.sigma) {
            Some(SigmaSpec::Value(s)) => format!("{s:e} rad"),
            Some(SigmaSpec::Column) => "from the data's column".to_string(),
            Some(SigmaSpec::Fit) | None => "fitted".to_string(),
        },
        crate::inference::analysis::noisy::free_params(lp)
            .iter()
            .map(|p| p.name())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let records: Vec<_> = rows.iter().filter_map(|r| r.record.clone()).collect();
    if records.is_empty() {
        return Err(Error::msg(format!(
            "no candidate rung could be measured: {}",
            rows.iter()
                .filter_map(|r| r.error.as_ref().map(|e| format!("{}: {e}", r.model.id())))
                .collect::<Vec<_>>()
                .join("; ")
        )));
    }
    let command = format!(
        "sinfonia bench --ladder FILE{}{}",
        a.spec
            .as_ref()
            .map_or(String::new(), |p| format!(" --spec {}", p.display())),
        a.rungs
            .iter()
            .map(|r| format!(" --rung {r}"))
            .collect::<String>()
    );
    let text = Ladder::to_toml(&measured_on, &command, &records)?;
    // it must read back as a ladder (the auto arm's parser)
    Ladder::parse(&text, &out.display().to_string())?;
    atomic_write(out, text.as_bytes())?;
    if let Some(j) = &a.json {
        let v: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "rung": r.model.id(),
                    "record": r.record,
                    "budget": r.budget,
                    "error": r.error,
                })
            })
            .collect();
        let s = serde_json::to_string_pretty(&v).map_err(|e| Error::msg(e.to_string()))?;
        atomic_write(j, s.as_bytes())?;
    }
    outln!("SINFONIA ladder on {measured_on}")?;
    outln!(
        "{:<46} {:>10} {:>10} {:>11} {:>11} {:>10}  shifts (sigma)",
        "rung",
        "chi2 s",
        "jac s",
        "max|dphi|",
        "chi2 raw",
        "chi2 fit"
    )?;
    for r in &rows {
        match (&r.record, &r.budget) {
            (Some(rec), Some(b)) => outln!(
                "{:<46} {:>10.4} {:>10.4} {:>11.3e} {:>11.4} {:>10.4}  {}",
                r.model.id(),
                rec.likelihood_s,
                rec.jacobian_s,
                rec.largest_phase_error_rad,
                b.model_error_chi2,
                b.model_error_chi2_fitted,
                b.bias_sigma
                    .iter()
                    .map(|(k, v)| format!("{k} {v:+.3}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )?,
            _ => outln!(
                "{:<46} failed: {}",
                r.model.id(),
                r.error.as_deref().unwrap_or("?")
            )?,
        }
    }
    if let Some(b) = rows.iter().find_map(|r| r.budget.as_ref()) {
        outln!(
            "reference dop853 rtol {:e} against rtol {:e}: chi2 {:.2e}, largest shift {:.2e} sigma",
            b.reference_rtol,
            b.reference_check_rtol,
            b.reference_error_chi2,
            b.reference_bias_sigma_max
        )?;
    }
    outln!("wrote {}", out.display())?;
    Ok(())
}

/// `sinfonia bench --likelihood SPEC`: the likelihood's cost per forward model on one core
/// (analysis::auto_arm::measure in the one-thread timing pool), as a table and `--json` rows.
fn run_likelihood(a: &BenchArgs, spec: &Path) -> Result<()> {
    use crate::inference::config::ladder::{Ladder, RungModel};
    if let Some(k) = a.batch.iter().find(|&&k| k != 1) {
        return Err(Error::domain(
            "--batch",
            k,
            "only K = 1 exists: batched evaluation of K parameter points (issue 31.2) is not built yet",
        ));
    }
    let outputs: Vec<&Path> = a.json.iter().map(|p| p.as_path()).collect();
    refuse_overwrite_inputs(&outputs, &[spec])?;
    for p in &outputs {
        check_writable(p)?;
    }
    let models = if a.arms.is_empty() {
        Ladder::shipped()?
            .rungs
            .iter()
            .map(|r| r.model.clone())
            .collect::<Vec<_>>()
    } else {
        a.arms
            .iter()
            .map(|id| RungModel::parse(id))
            .collect::<Result<Vec<_>>>()?
    };
    let (_, prep, rows) = measured(Some(spec), &models)?;
    let samples = prep.data.t.len();
    let json: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            let (arm, window) = match &r.model {
                RungModel::Map { arm, window } => (arm.clone(), window.clone()),
                RungModel::Direct { rtol } => (format!("dop853@{rtol:e}"), "direct".to_string()),
            };
            serde_json::json!({
                "arm": arm,
                "window": window,
                "batch": 1,
                "ms_per_eval": r.record.as_ref().map(|x| 1e3 * x.likelihood_s),
                "ms_per_gradient": r.costs.as_ref().map(|x| 1e3 * x.gradient_s),
                "ms_per_jacobian": r.record.as_ref().map(|x| 1e3 * x.jacobian_s),
                "ms_per_eval_per_sample_sum": r.costs.as_ref().map(|x| 1e3 * x.per_sample_s),
                "data_term": r.costs.as_ref().map(|x| if x.moments { "moments" } else { "per-sample" }),
                "moments_rel_diff": r.costs.as_ref().map(|x| x.moments_rel_diff),
                "model_error_chi2": r.budget.as_ref().map(|b| b.model_error_chi2),
                "model_error_chi2_fitted": r.budget.as_ref().map(|b| b.model_error_chi2_fitted),
                "samples": samples,
                "error": r.error,
            })
        })
        .collect();
    if let Some(j) = &a.json {
        let s = serde_json::to_string_pretty(&json).map_err(|e| Error::msg(e.to_string()))?;
        atomic_write(j, s.as_bytes())?;
    }
    outln!(
        "SINFONIA likelihood cost on {} ({samples} samples, one core, batch 1, median of 3)",
        spec.display()
    )?;
    outln!(
        "{:<46} {:>8} {:>9} {:>9} {:>9} {:>10} {:>10} {:>9}",
        "forward model",
        "ms eval",
        "ms grad",
        "ms jac",
        "ms sum",
        "data term",
        "chi2 model",
        "chi2 fit"
    )?;
    for r in &rows {
        match (&r.record, &r.budget, &r.costs) {
            (Some(x), Some(b), Some(c)) => outln!(
                "{:<46} {:>8.2} {:>9.2} {:>9.2} {:>9.2} {:>10} {:>10.4} {:>9.4}",
                r.model.id(),
                1e3 * x.likelihood_s,
                1e3 * c.gradient_s,
                1e3 * x.jacobian_s,
                1e3 * c.per_sample_s,
                if c.moments { "moments" } else { "per-sample" },
                b.model_error_chi2,
                b.model_error_chi2_fitted
            )?,
            _ => outln!(
                "{:<46} failed: {}",
                r.model.id(),
                r.error.as_deref().unwrap_or("?")
            )?,
        }
    }
    outln!("ms eval: one chi^2 (the data term by moments where the model is a chain of windows and the noise white, issue 31.1); ms grad: chi^2 and its gradient (forward-mode AD); ms jac: every whitened residual and its Jacobian row (the fits' LM); ms sum: one chi^2 by the per-sample sum")?;
    Ok(())
}

/// The spec (`None`: the embedded fits/paper-drag-noise.toml) prepared and `models` measured
/// on it (analysis::auto_arm::measure) in the one-thread timing pool, with a progress bar.
fn measured(
    spec: Option<&Path>,
    models: &[crate::inference::config::ladder::RungModel],
) -> Result<(
    crate::inference::config::plan::FitPlan,
    crate::inference::analysis::prepare::Prepared,
    Vec<crate::inference::analysis::auto_arm::Measured>,
)> {
    use crate::inference::analysis::auto_arm::measure;
    use crate::inference::analysis::prepare::prepare;
    use crate::inference::config::plan::FitPlan;
    let (plan, dir) = match spec {
        Some(p) => (
            FitPlan::read(p)?,
            p.parent().map(Path::to_path_buf).unwrap_or_default(),
        ),
        None => (
            FitPlan::parse(LADDER_SPEC, "fits/paper-drag-noise.toml (embedded)")?,
            PathBuf::from("."),
        ),
    };
    let pb = progress(models.len() as u64 + 2);
    pb.set_message("the spec's data");
    let prep = prepare(&plan, &dir, None)?;
    pb.inc(1);
    let rows = frontier::timing_pool()?.install(|| {
        measure(&plan, &prep, models, &|m: &str| {
            pb.set_message(m.to_string());
            pb.inc(1);
        })
    })?;
    pb.finish_and_clear();
    Ok((plan, prep, rows))
}
