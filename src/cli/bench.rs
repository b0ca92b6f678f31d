//! `sinfonia bench`: the benchmark table (SPEC Table 1) on stdout, rows as JSON on request.

use crate::bench::registry::{Arm, DEFAULT_BENCH, LEARNED_BENCH, LEARNED_SEEDS};
use crate::bench::{run_row, seed_summary, seed_table, table, BenchRow};
use crate::error::{large, Error, Result};
use crate::integrators::dop853::MIN_RTOL;
use crate::integrators::truth::Truth;
use crate::maps::chain::WindowRule;
use crate::maps::nn::{network_off_id, NnId};
use crate::output::{atomic_write, check_writable};
use crate::physics::system::System;
use crate::{out, outln};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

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
}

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
    if !(a.frac > 0.0 && a.frac < 1.0) {
        return Err(Error::domain("frac", a.frac, "must lie in (0, 1)"));
    }
    if !(a.rtol > MIN_RTOL && a.rtol < 1e-6) {
        return Err(Error::domain(
            "rtol",
            format!("{:e}", a.rtol),
            &format!("the truth tolerance must lie in ({MIN_RTOL:.2e}, 1e-6) (DOP853 in f64)"),
        ));
    }
    if let Some(p) = &a.json {
        check_writable(p)?;
    }
    let sys = System::paper();
    let law = sys.vacuum();
    let ids: Vec<String> = if a.arms.is_empty() {
        DEFAULT_BENCH
            .iter()
            .chain(LEARNED_BENCH)
            .map(|s| s.to_string())
            .collect()
    } else {
        a.arms.clone()
    };
    let (ids, groups) = expand_learned(&ids, &sys)?;
    let t_end = sys.t_end(a.frac);
    // validate every id before the long work
    for id in &ids {
        match crate::bench::registry::parse(id, &sys, &law)?.built {
            Arm::Map { rule, .. } => {
                let n = t_end / rule.h_min(&sys);
                if !(n <= MAX_WINDOWS) {
                    let n = large(n);
                    return Err(Error::domain(
                        "window",
                        id,
                        &format!("the span 0 .. {} t_coal could take up to {n} windows (limit {MAX_WINDOWS:.0e}); use a longer window or a smaller --frac", a.frac),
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
    let pb = ProgressBar::new(ids.len() as u64 + 2);
    pb.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
            .unwrap(),
    );
    pb.set_message(format!("truth (DOP853, rtol {:e})", a.rtol));
    let truth = Truth::solve(&sys, &law, t_end, a.rtol)?;
    pb.inc(1);
    pb.set_message("truth self-error (rtol 10x looser)");
    let loose = Truth::solve(&sys, &law, t_end, a.rtol * 10.0)?;
    let truth_err = (loose.phase_at(t_end)? - truth.phase_at(t_end)?).abs();
    pb.inc(1);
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
        eprintln!("sinfonia: bench row failed: {f}");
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
