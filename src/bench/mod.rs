//! The benchmark (SPEC 2 and Table 1): every arm chained from z0 to `frac * t_coal`, scored
//! on its own window-endpoint grid against the dense DOP853 truth, and timed.
//!
//! Cost is microseconds per window, the median of 5 single-threaded timing runs over the
//! first `min(windows, TIMING_WINDOWS)` windows (release build); adaptive arms report
//! wall time per accepted step and their force-evaluation count.

pub mod frontier;
pub mod registry;
pub mod scoring;

use crate::bench::scoring::{score, Score};
use crate::error::Result;
use crate::integrators::rk45;
use crate::integrators::truth::Truth;
use crate::maps::chain;
use crate::physics::system::{ForceLaw, State, System};
use registry::Arm;
use serde::Serialize;
use std::time::Instant;

/// Windows per timing run.
pub const TIMING_WINDOWS: usize = 4000;

/// One row of the bench table.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub arm: String,
    pub window: String,
    pub windows: usize,
    /// Signed phase error at the last endpoint at or before `frac * t_coal` (rad).
    pub dphi_rad: f64,
    /// trk@10% (fraction of the span).
    pub trk: f64,
    pub exponent: Option<f64>,
    pub us_per_window: f64,
    pub nfev: Option<u64>,
    /// `|dphi|` at or below the truth's own error: the arm is truth-limited.
    pub truth_limited: bool,
    pub lost: bool,
    pub wall_s: f64,
    pub score: Score,
    /// A learned arm's summary over its seeds (the row's figures are then the median
    /// seed's; see [`seed_summary`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seeds: Option<SeedBand>,
}

/// A learned arm over seeds: every seed's phase error, the band, and the network-off row.
#[derive(Clone, Debug, Serialize)]
pub struct SeedBand {
    pub seeds: Vec<u64>,
    pub dphi_rad: Vec<f64>,
    /// Median, smallest and largest `|dphi|` over the seeds; band = largest / smallest.
    pub median_abs_dphi_rad: f64,
    pub min_abs_dphi_rad: f64,
    pub max_abs_dphi_rad: f64,
    pub band: f64,
    /// Smallest trk@10% over the seeds.
    pub trk_min: f64,
    pub network_off_arm: String,
    pub network_off_dphi_rad: Option<f64>,
}

/// The summary row of a learned arm from its per-seed rows (the median seed's row, with
/// [`SeedBand`] attached; `off` is the network-off row when it ran).
pub fn seed_summary(
    arm: &str,
    seeds: &[u64],
    rows: &[&BenchRow],
    off_arm: &str,
    off: Option<&BenchRow>,
) -> BenchRow {
    let mut idx: Vec<usize> = (0..rows.len()).collect();
    idx.sort_by(|&a, &b| rows[a].dphi_rad.abs().total_cmp(&rows[b].dphi_rad.abs()));
    let med = rows[idx[idx.len() / 2]];
    let abs: Vec<f64> = idx.iter().map(|&i| rows[i].dphi_rad.abs()).collect();
    let (lo, hi) = (abs[0], abs[abs.len() - 1]);
    let mut us: Vec<f64> = rows.iter().map(|r| r.us_per_window).collect();
    us.sort_by(f64::total_cmp);
    let mut out = med.clone();
    out.arm = arm.to_string();
    out.us_per_window = us[us.len() / 2];
    out.lost = rows.iter().any(|r| r.lost);
    out.trk = rows.iter().map(|r| r.trk).fold(f64::INFINITY, f64::min);
    out.truth_limited = rows.iter().all(|r| r.truth_limited);
    out.seeds = Some(SeedBand {
        seeds: seeds.to_vec(),
        dphi_rad: rows.iter().map(|r| r.dphi_rad).collect(),
        median_abs_dphi_rad: abs[abs.len() / 2],
        min_abs_dphi_rad: lo,
        max_abs_dphi_rad: hi,
        band: if lo > 0.0 { hi / lo } else { f64::INFINITY },
        trk_min: out.trk,
        network_off_arm: off_arm.to_string(),
        network_off_dphi_rad: off.map(|r| r.dphi_rad),
    });
    out
}

/// The learned rows' table: median of the seeds, band, network-off figure.
pub fn seed_table(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:<40} {:>8} {:>7} {:>11} {:>21} {:>6} {:>11} {:>9} {:>10}\n",
        "learned arm (median of seeds)",
        "window",
        "trk",
        "|dphi|",
        "[min .. max]",
        "band",
        "net off",
        "gain",
        "us/window"
    );
    for r in rows {
        let Some(b) = &r.seeds else { continue };
        let off = b
            .network_off_dphi_rad
            .map(|d| format!("{:.3e}", d.abs()))
            .unwrap_or("-".into());
        let gain = b
            .network_off_dphi_rad
            .map(|d| format!("{:.1}x", d.abs() / b.median_abs_dphi_rad))
            .unwrap_or("-".into());
        let lost = if r.lost { " (track lost)" } else { "" };
        s.push_str(&format!(
            "{:<40} {:>8} {:>6.1}% {:>10.3e}{} [{:.2e} .. {:.2e}] {:>5.1}x {:>11} {:>9} {:>10.3}{lost}\n",
            r.arm,
            r.window,
            100.0 * b.trk_min,
            b.median_abs_dphi_rad,
            if r.truth_limited { "*" } else { " " },
            b.min_abs_dphi_rad,
            b.max_abs_dphi_rad,
            b.band,
            off,
            gain,
            r.us_per_window,
        ));
    }
    let seeds: Vec<String> = rows
        .iter()
        .find_map(|r| r.seeds.as_ref())
        .map(|b| b.seeds.iter().map(|s| s.to_string()).collect())
        .unwrap_or_default();
    s.push_str(&format!("seeds: {} (shipped weights); band = largest / smallest |dphi|; gain = net off / median; * every seed truth-limited\n", seeds.join(", ")));
    s
}

/// The median of timing runs (the upper one of an even count).
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Run one bench id against `truth` (the truth's self-error `truth_err` marks truth-limited
/// rows).
pub fn run_row(
    id: &str,
    sys: &System,
    law: &ForceLaw<f64>,
    truth: &Truth,
    truth_err: f64,
    frac: f64,
) -> Result<BenchRow> {
    let spec = registry::parse(id, sys, law)?;
    let t_end = sys.t_end(frac);
    let z0 = sys.z0();
    let t0 = Instant::now();
    let (t, z, nfev, us) = match &spec.built {
        Arm::Map { map, rule } => {
            let ch = chain::run(map.as_ref(), rule, sys, &z0, t_end, |_, w, _| Ok(*w))?;
            let n = ch.windows().min(TIMING_WINDOWS);
            let mut times = Vec::new();
            for _ in 0..5 {
                let s = Instant::now();
                let mut zz = z0;
                for i in 0..n {
                    let h = ch.t[i + 1] - ch.t[i];
                    zz = map.step(&zz, h)?;
                }
                std::hint::black_box(zz);
                times.push(s.elapsed().as_secs_f64() * 1e6 / n.max(1) as f64);
            }
            (ch.t, ch.z, map.nfev(), median(times))
        }
        Arm::Rk45 { rtol } => {
            let mut times = Vec::new();
            let mut sol = None;
            for _ in 0..3 {
                let s = Instant::now();
                let r = rk45::solve(law, sys, &z0, t_end, *rtol)?;
                times.push(s.elapsed().as_secs_f64() * 1e6 / r.steps.max(1) as f64);
                sol = Some(r);
            }
            let r = sol.unwrap();
            (r.t, r.z, Some(r.nfev), median(times))
        }
        Arm::Dop853 { rtol } => {
            let g = dop853_grid(sys, law, t_end, *rtol)?;
            let us = g.wall_s * 1e6 / g.steps.max(1) as f64;
            (g.t, g.z, Some(g.nfev), us)
        }
    };
    let wall_s = t0.elapsed().as_secs_f64();
    scored_row(spec, sys, &t, &z, nfev, us, wall_s, truth, truth_err, frac)
}

/// A DOP853 row's trajectory (see [`dop853_grid`]).
pub(crate) struct Dop853Grid {
    pub t: Vec<f64>,
    pub z: Vec<State>,
    pub nfev: u64,
    pub steps: u64,
    /// Wall time of the dense solve (s).
    pub wall_s: f64,
}

/// The DOP853 row's trajectory: the dense solve at `rtol` read at its own accepted-step
/// times.
pub(crate) fn dop853_grid(
    sys: &System,
    law: &ForceLaw<f64>,
    t_end: f64,
    rtol: f64,
) -> Result<Dop853Grid> {
    let tr = Truth::solve(sys, law, t_end, rtol)?;
    let t: Vec<f64> = tr.step_times().to_vec();
    let z = t
        .iter()
        .map(|&x| tr.state_at(x))
        .collect::<Result<Vec<_>>>()?;
    Ok(Dop853Grid {
        t,
        z,
        nfev: tr.nfev,
        steps: tr.steps,
        wall_s: tr.wall_s,
    })
}

/// Score an arm's trajectory `(t, z)` (SPEC 2) into its bench row: the one scorer of every
/// row, the plain bench's and the frontier's.
#[allow(clippy::too_many_arguments)]
pub(crate) fn scored_row(
    spec: registry::ArmSpec,
    sys: &System,
    t: &[f64],
    z: &[State],
    nfev: Option<u64>,
    us_per_window: f64,
    wall_s: f64,
    truth: &Truth,
    truth_err: f64,
    frac: f64,
) -> Result<BenchRow> {
    let mut sc = score(sys, t, z, truth, frac)?;
    sc.window_label = spec.window.clone();
    Ok(BenchRow {
        arm: spec.arm,
        window: spec.window,
        windows: sc.windows,
        dphi_rad: sc.dphi_rad,
        trk: sc.trk,
        exponent: sc.exponent,
        us_per_window,
        nfev,
        truth_limited: sc.abs_dphi_rad <= truth_err,
        lost: sc.lost,
        wall_s,
        score: sc,
        seeds: None,
    })
}

/// The table header and one formatted line per row (trk before the phase figure).
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:<22} {:>12} {:>8} {:>7} {:>13} {:>9} {:>11} {:>12}\n",
        "arm", "window", "windows", "trk", "dphi [rad]", "exponent", "us/window", "nfev"
    );
    for r in rows.iter().filter(|r| r.seeds.is_none()) {
        let phase = if r.lost {
            format!("({:.3e})", r.dphi_rad)
        } else if r.truth_limited {
            format!("{:.2e}*", r.dphi_rad)
        } else {
            format!("{:.3e}", r.dphi_rad)
        };
        s.push_str(&format!(
            "{:<22} {:>12} {:>8} {:>6.1}% {:>13} {:>9} {:>11.3} {:>12}\n",
            r.arm,
            r.window,
            r.windows,
            100.0 * r.trk,
            phase,
            r.exponent.map(|e| format!("{e:.2}")).unwrap_or("-".into()),
            r.us_per_window,
            r.nfev.map(|n| n.to_string()).unwrap_or("-".into()),
        ));
    }
    s.push_str(
        "* at or below the truth's own error (truth-limited); (..) track lost: not a result\n",
    );
    s
}
