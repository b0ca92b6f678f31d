//! The accuracy–cost frontier (`sinfonia bench --frontier`): the phase error at the end of
//! the span against the wall time of one whole inspiral, for every arm and a direct DOP853
//! line, with the Pareto front.
//!
//! Scoring is the plain bench's own (`bench::scored_row`, SPEC 2): the same
//! trajectory, the same truth, the same `dphi_rad` and trk@10%.
//!
//! Cost is milliseconds per whole inspiral: the wall time of one run from z0 to
//! `frac * t_coal`, every window (no extrapolation from a subset), on one thread (each timed
//! run inside a one-thread rayon pool), the median of [`TIMING_RUNS`] runs; a point whose
//! first run takes more than [`SLOW_S`] seconds gets [`SLOW_RUNS`] runs instead. What is
//! timed:
//!
//! - window maps: the whole chain (`maps::chain::run`: the window rule, every map step, the
//!   plunge check of every endpoint, the stored endpoints); the first timed run is also the
//!   scored one (the chain is deterministic, so every run gives the same bits);
//! - RK45: the whole solve at its tolerance (every accepted step stored), the first run
//!   scored;
//! - DOP853: the bare solve at its tolerance (`atol = 1e-3 rtol` as the truth's, the same
//!   plunge check, no dense output). The scored run is the dense solve (as the plain bench's
//!   `dop853-floor` rows, read at its own accepted-step times); dense output does not change
//!   the steps, so it is the same inspiral, but its extra stages and the phase unwrap are not
//!   counted.
//!
//! A map's construction (J2K training or its cache, a learned arm's weights) is not timed:
//! it is paid once, not per inspiral.

use crate::bench::registry::{self, Arm};
use crate::bench::{dop853_grid, median, scored_row, BenchRow};
use crate::error::{Error, Result};
use crate::integrators::dop853::{self, Options};
use crate::integrators::rk45;
use crate::integrators::truth::Truth;
use crate::maps::chain;
use crate::physics::system::{ForceLaw, PhaseTrack, System};
use serde::Serialize;
use std::time::Instant;

/// The tolerances of the direct DOP853 line.
pub const DOP853_LINE: [f64; 6] = [1e-8, 1e-9, 1e-10, 1e-11, 1e-12, 1e-13];
/// Timing runs per point (the median is reported).
pub const TIMING_RUNS: usize = 5;
/// Timing runs of a point whose first run takes more than [`SLOW_S`].
pub const SLOW_RUNS: usize = 3;
/// A first timing run longer than this (s) makes the point slow.
pub const SLOW_S: f64 = 2.0;
/// One point of the frontier.
#[derive(Clone, Debug, Serialize)]
pub struct Point {
    /// The bench id that ran (`dop853-floor@1e-10` for the DOP853 line).
    pub id: String,
    pub arm: String,
    pub window: String,
    /// The arm's [`BenchFamily`](registry::BenchFamily) (`j2`, `rk4/slim4`, `dop853`, ...).
    pub family: &'static str,
    /// Signed phase error at the last endpoint at or before `frac * t_coal` (rad); `None`
    /// where the run failed.
    pub dphi_rad: Option<f64>,
    /// trk@10% (fraction of the span).
    pub trk: Option<f64>,
    pub windows: Option<usize>,
    /// Median wall time of one whole inspiral on one thread (ms).
    pub ms_per_inspiral: Option<f64>,
    /// Timing runs behind the median.
    pub runs: usize,
    /// `|dphi|` at or below the truth's own error.
    pub truth_limited: bool,
    /// The track was lost (trk < 1): listed, never on the front.
    pub lost: bool,
    pub pareto: bool,
    /// Why the point failed (a plunge, an escape, ...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl Point {
    /// A point that could not run.
    pub fn failed(id: &str, arm: &str, window: &str, why: String) -> Point {
        Point {
            id: id.to_string(),
            arm: arm.to_string(),
            window: window.to_string(),
            family: registry::bench_family(arm).name,
            dphi_rad: None,
            trk: None,
            windows: None,
            ms_per_inspiral: None,
            runs: 0,
            truth_limited: false,
            lost: false,
            pareto: false,
            error: Some(why),
        }
    }

    /// `(|dphi|, ms)` where the point may stand on the front: it ran, its track was never
    /// lost, and both figures are finite.
    pub fn candidate(&self) -> Option<(f64, f64)> {
        match (self.dphi_rad, self.ms_per_inspiral) {
            (Some(d), Some(ms)) if !self.lost && d.is_finite() && ms.is_finite() => {
                Some((d.abs(), ms))
            }
            _ => None,
        }
    }
}

/// The Pareto front of `(error, cost)` candidates (`None`: excluded — lost or failed — and
/// never on the front; so is a candidate with a non-finite or negative figure).
///
/// Errors are first raised to `floor` (the truth's own error: below it the truth cannot
/// rank two arms; 0 compares the raw figures). Candidate `j` dominates `i` when it is no
/// worse in both figures and strictly better in at least one; `i` is on the front when no
/// candidate dominates it. Ties: of two points with the same error the cheaper dominates
/// (and of two with the same cost the more accurate); two points equal in both stand on the
/// front together.
pub fn pareto(points: &[Option<(f64, f64)>], floor: f64) -> Vec<bool> {
    let floor = if floor.is_finite() && floor > 0.0 {
        floor
    } else {
        0.0
    };
    let pts: Vec<Option<(f64, f64)>> = points
        .iter()
        .map(|p| {
            p.filter(|(e, c)| e.is_finite() && c.is_finite() && *e >= 0.0 && *c >= 0.0)
                .map(|(e, c)| (e.max(floor), c))
        })
        .collect();
    pts.iter()
        .enumerate()
        .map(|(i, p)| {
            let Some((ei, ci)) = *p else { return false };
            !pts.iter().enumerate().any(|(j, q)| match *q {
                Some((ej, cj)) if j != i => ej <= ei && cj <= ci && (ej < ei || cj < ci),
                _ => false,
            })
        })
        .collect()
}

/// Mark the front on `points` (see [`pareto`]).
pub fn mark_front(points: &mut [Point], floor: f64) {
    let c: Vec<Option<(f64, f64)>> = points.iter().map(Point::candidate).collect();
    for (p, on) in points.iter_mut().zip(pareto(&c, floor)) {
        p.pareto = on;
    }
}

/// The frontier's bench ids: `ids` with every `dop853-floor` id taken out and its tolerance
/// merged into the DOP853 line ([`DOP853_LINE`], then the merged tolerances, loose to
/// tight, each once). Returns `(arm ids, line tolerances)`.
pub fn split_ids(
    ids: &[String],
    sys: &System,
    law: &ForceLaw<f64>,
) -> Result<(Vec<String>, Vec<f64>)> {
    let mut arms = Vec::new();
    let mut line: Vec<f64> = DOP853_LINE.to_vec();
    for id in ids {
        match registry::parse(id, sys, law)?.built {
            Arm::Dop853 { rtol } => {
                if !line.contains(&rtol) {
                    line.push(rtol);
                }
            }
            _ => {
                if !arms.contains(id) {
                    arms.push(id.clone())
                }
            }
        }
    }
    line.sort_by(|a, b| b.total_cmp(a));
    Ok((arms, line))
}

/// The bench id of the DOP853 line's point at `rtol`.
pub fn dop853_id(rtol: f64) -> String {
    format!("dop853-floor@{rtol:e}")
}

/// Run `f` [`TIMING_RUNS`] times (or [`SLOW_RUNS`] when the first run is slow) inside
/// `pool`; returns the first run's result and every run's wall time (s).
fn timed<R: Send>(
    pool: &rayon::ThreadPool,
    mut f: impl FnMut() -> Result<R> + Send,
) -> Result<(R, Vec<f64>)> {
    pool.install(|| {
        let s = Instant::now();
        let first = f()?;
        let mut times = vec![s.elapsed().as_secs_f64()];
        let runs = if times[0] > SLOW_S {
            SLOW_RUNS
        } else {
            TIMING_RUNS
        };
        for _ in 1..runs {
            let s = Instant::now();
            std::hint::black_box(f()?);
            times.push(s.elapsed().as_secs_f64());
        }
        Ok((first, times))
    })
}

/// The one-thread pool every timed run runs in.
pub fn timing_pool() -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| Error::msg(format!("cannot build the one-thread timing pool: {e}")))
}

/// Run one frontier point: bench id `id` scored against `truth` as the plain bench scores
/// it, and timed per whole inspiral (see the module's notes). `arm` renames the row (the
/// DOP853 line's points are `dop853`).
#[allow(clippy::too_many_arguments)]
pub fn run_point(
    id: &str,
    arm: Option<&str>,
    sys: &System,
    law: &ForceLaw<f64>,
    truth: &Truth,
    truth_err: f64,
    frac: f64,
    pool: &rayon::ThreadPool,
) -> Result<Point> {
    let spec = registry::parse(id, sys, law)?;
    let t_end = sys.t_end(frac);
    let z0 = sys.z0();
    let wall = Instant::now();
    let (t, z, nfev, times) = match &spec.built {
        Arm::Map { map, rule } => {
            let (ch, times) = timed(pool, || {
                chain::run(map.as_ref(), rule, sys, &z0, t_end, |_, w, _| Ok(*w))
            })?;
            (ch.t, ch.z, map.nfev(), times)
        }
        Arm::Rk45 { rtol } => {
            let (r, times) = timed(pool, || rk45::solve(law, sys, &z0, t_end, *rtol))?;
            (r.t, r.z, Some(r.nfev), times)
        }
        Arm::Dop853 { rtol } => {
            let opt = Options::new(*rtol, 1e-3 * rtol);
            let (_, times) = timed(pool, || {
                let mut track = PhaseTrack::new(&z0, 0.0);
                let s = dop853::solve(
                    |_t, z| law.rhs(z),
                    0.0,
                    &z0,
                    t_end,
                    &opt,
                    |t, z| track.check(sys, z, t),
                )?;
                Ok(s.z)
            })?;
            let g = dop853_grid(sys, law, t_end, *rtol)?;
            (g.t, g.z, Some(g.nfev), times)
        }
    };
    let wall_s = wall.elapsed().as_secs_f64();
    let runs = times.len();
    let ms = 1e3 * median(times);
    let us = 1e3 * ms / (t.len() - 1).max(1) as f64;
    let row: BenchRow = scored_row(spec, sys, &t, &z, nfev, us, wall_s, truth, truth_err, frac)?;
    let arm = arm.map(str::to_string).unwrap_or(row.arm);
    Ok(Point {
        id: id.to_string(),
        family: registry::bench_family(&arm).name,
        arm,
        window: row.window,
        dphi_rad: Some(row.dphi_rad),
        trk: Some(row.trk),
        windows: Some(row.windows),
        ms_per_inspiral: Some(ms),
        runs,
        truth_limited: row.truth_limited,
        lost: row.lost,
        pareto: false,
        error: None,
    })
}

/// The frontier table, cheapest first (failed points last, in their given order).
pub fn table(points: &[Point]) -> String {
    let mut idx: Vec<usize> = (0..points.len()).collect();
    idx.sort_by(|&a, &b| {
        let key = |p: &Point| p.ms_per_inspiral.unwrap_or(f64::INFINITY);
        key(&points[a]).total_cmp(&key(&points[b]))
    });
    let w = points
        .iter()
        .map(|p| p.arm.len())
        .max()
        .unwrap_or(0)
        .max(22);
    let mut s = format!(
        "{:<w$} {:>12} {:>7} {:>13} {:>13} {:>5} {:>6}\n",
        "arm", "window", "trk", "|dphi| [rad]", "ms/inspiral", "runs", "pareto"
    );
    for &i in &idx {
        let p = &points[i];
        let trk = p
            .trk
            .map(|t| format!("{:.1}%", 100.0 * t))
            .unwrap_or("-".into());
        let phase = match p.dphi_rad {
            None => "failed".to_string(),
            Some(d) if p.lost => format!("({:.3e})", d.abs()),
            Some(d) if p.truth_limited => format!("{:.2e}*", d.abs()),
            Some(d) => format!("{:.3e}", d.abs()),
        };
        let ms = p
            .ms_per_inspiral
            .map(|m| format!("{m:.3}"))
            .unwrap_or("-".into());
        s.push_str(&format!(
            "{:<w$} {:>12} {:>7} {:>13} {:>13} {:>5} {:>6}\n",
            p.arm,
            p.window,
            trk,
            phase,
            ms,
            p.runs,
            if p.pareto { "<==" } else { "" },
        ));
    }
    s.push_str(&format!(
        "ms/inspiral: median wall time of one whole inspiral on one thread ({TIMING_RUNS} runs; {SLOW_RUNS} for a point whose first run exceeds {SLOW_S} s)\n\
         * at or below the truth's own error (truth-limited: ranked at that error on the front); (..) track lost: not a result, never on the front\n"
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[Option<(f64, f64)>], floor: f64) -> Vec<bool> {
        pareto(v, floor)
    }

    #[test]
    fn pareto_known_sets() {
        // a clean front of three, two dominated points
        let v = [
            Some((1e-2, 1.0)),   // front (cheapest)
            Some((1e-4, 10.0)),  // front
            Some((1e-6, 100.0)), // front (most accurate)
            Some((1e-3, 20.0)),  // dominated by (1e-4, 10)
            Some((1e-1, 2.0)),   // dominated by (1e-2, 1)
        ];
        assert_eq!(s(&v, 0.0), [true, true, true, false, false]);
        // nothing, one point, excluded points
        assert!(s(&[], 0.0).is_empty());
        assert_eq!(s(&[Some((1.0, 1.0))], 0.0), [true]);
        assert_eq!(s(&[None], 0.0), [false]);
    }

    #[test]
    fn pareto_ties() {
        // the same error: the cheaper dominates
        assert_eq!(
            s(&[Some((1e-3, 1.0)), Some((1e-3, 2.0))], 0.0),
            [true, false]
        );
        // the same cost: the more accurate dominates
        assert_eq!(
            s(&[Some((1e-3, 1.0)), Some((1e-4, 1.0))], 0.0),
            [false, true]
        );
        // equal in both: both stay
        assert_eq!(
            s(&[Some((1e-3, 1.0)), Some((1e-3, 1.0))], 0.0),
            [true, true]
        );
        // below the truth's floor two errors tie: the cheaper wins
        let v = [Some((1e-9, 5.0)), Some((4e-8, 1.0)), Some((1e-6, 0.5))];
        assert_eq!(s(&v, 0.0), [true, true, true]);
        assert_eq!(s(&v, 4.17e-8), [false, true, true]);
        // a non-finite or negative floor is no floor
        assert_eq!(s(&v, f64::NAN), [true, true, true]);
        assert_eq!(s(&v, -1.0), [true, true, true]);
    }

    #[test]
    fn pareto_excludes_lost_and_non_finite() {
        // a lost point (None) that would dominate everything is not on the front and
        // removes nobody
        let v = [
            None,
            Some((1e-2, 1.0)),
            Some((f64::NAN, 0.1)),
            Some((1e-3, f64::INFINITY)),
            Some((1e-4, 10.0)),
        ];
        assert_eq!(s(&v, 0.0), [false, true, false, false, true]);
        // through Point: a lost track and a failed run are listed but not on the front
        let mut pts = vec![
            Point::failed("a@isco", "a", "isco", "plunge".into()),
            Point {
                dphi_rad: Some(1e-9),
                ms_per_inspiral: Some(0.1),
                lost: true,
                error: None,
                ..Point::failed("j2k-identity@isco", "j2k-identity", "isco", String::new())
            },
            Point {
                dphi_rad: Some(-1e-2),
                ms_per_inspiral: Some(1.0),
                error: None,
                ..Point::failed("rk4@isco", "rk4", "isco", String::new())
            },
        ];
        mark_front(&mut pts, 0.0);
        assert_eq!(
            pts.iter().map(|p| p.pareto).collect::<Vec<_>>(),
            [false, false, true]
        );
        let t = table(&pts);
        // cheapest first, the failed point last
        let rows: Vec<&str> = t.lines().skip(1).take(3).collect();
        assert!(rows[0].starts_with("j2k-identity") && rows[0].contains("(1.000e-9)"));
        assert!(rows[1].starts_with("rk4") && rows[1].contains("<=="), "{t}");
        assert!(
            rows[2].starts_with("a ") && rows[2].contains("failed"),
            "{t}"
        );
    }
}
