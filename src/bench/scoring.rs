//! Scoring protocol (SPEC 2), the same for every arm.
//!
//! An arm is scored on its own full window-endpoint grid. The truth is evaluated at exactly
//! the arm's times through [`Reference::state_at`] (dense output), so nearest-neighbour
//! matching cannot happen; no time past [`Reference::t_max`] is ever asked for, so nothing is
//! extrapolated; every endpoint is used (no stride); the phase error is the wrapped
//! difference of arm and truth angles continued along the grid, so no phase is ever unwrapped
//! on a coarse grid; and a [`Score`] whose track was lost says so before its phase figure.

use crate::error::{Error, Result};
use crate::physics::system::{radius, State, System};
use serde::Serialize;
use std::f64::consts::PI;
use std::fmt;

impl Reference for crate::integrators::truth::Truth {
    fn state_at(&self, t: f64) -> Result<State> {
        crate::integrators::truth::Truth::state_at(self, t)
    }
    fn t_max(&self) -> f64 {
        self.t_end()
    }
}

/// A reference trajectory that can be evaluated at any time of its range (dense output).
pub trait Reference: Sync {
    /// State at time `t`; an error outside `[0, t_max]` (never extrapolated).
    fn state_at(&self, t: f64) -> Result<State>;
    /// End of the reference's range.
    fn t_max(&self) -> f64;
}

/// Tracking threshold of trk@10%: `|r_arm / r_truth - 1|`.
pub const TRK_THRESHOLD: f64 = 0.1;
/// Growth-exponent fit range, in units of `t_coal`.
pub const EXPONENT_RANGE: (f64, f64) = (0.02, 0.6);
/// Fewest points for a growth exponent.
pub const EXPONENT_MIN_POINTS: usize = 5;
/// A step of the continued difference above this (rad) makes the continuation ambiguous.
pub const MAX_SAFE_STEP: f64 = PI / 2.0;

/// The score of one arm (SPEC 2).
#[derive(Clone, Debug, Serialize)]
pub struct Score {
    /// Index of the last scored endpoint (= number of windows scored).
    pub windows: usize,
    /// Label of the window (filled by the caller).
    pub window_label: String,
    /// Time of the last scored endpoint (at or before `frac * t_coal` and `t_max`).
    pub t_final: f64,
    /// End of the scored span, `frac * t_coal`.
    pub t_span: f64,
    /// Signed phase error (arm - truth, rad) at `t_final`.
    pub dphi_rad: f64,
    /// `|dphi_rad|`.
    pub abs_dphi_rad: f64,
    /// trk@10%: fraction of `[0, t_span]` covered before `|dr/r|` first exceeds 10%.
    pub trk: f64,
    /// Time of the first endpoint with `|dr/r| > 10%` (or non-finite), if any.
    pub t_lost: Option<f64>,
    /// Least-squares slope of `log|dphi|` vs `log t` over 0.02..0.6 `t_coal` (tracked part).
    pub exponent: Option<f64>,
    /// Points used for `exponent`.
    pub exponent_points: usize,
    /// `trk < 1`: the phase figure is not a result.
    pub lost: bool,
    /// The grid and the reference reach within one window of `t_span`.
    pub complete: bool,
    /// Largest `|dr/r|` over the scored endpoints up to the loss (or all if never lost).
    pub max_dr_rel: f64,
    /// Largest step of the continued difference between consecutive endpoints (rad).
    pub max_step_rad: f64,
}

impl Score {
    /// The phase figure if it is a result (track never lost, span complete).
    pub fn phase_result(&self) -> Option<f64> {
        if self.lost {
            None
        } else {
            Some(self.dphi_rad)
        }
    }

    /// One line: trk first, then the phase figure, flagged when it is not a result.
    pub fn summary(&self) -> String {
        let label = if self.window_label.is_empty() {
            String::new()
        } else {
            format!("[{}] ", self.window_label)
        };
        let trk = format!("trk@10% = {:.1}%", 100.0 * self.trk);
        let status = if let Some(tl) = self.t_lost {
            format!(" LOST at t = {tl:.4}")
        } else if !self.complete {
            format!(
                " INCOMPLETE (scored only to t = {:.4} of {:.4})",
                self.t_final, self.t_span
            )
        } else {
            String::new()
        };
        let phase = format!(
            "dphi = {:+.4e} rad (|dphi| = {:.3e}) at t = {:.4}",
            self.dphi_rad, self.abs_dphi_rad, self.t_final
        );
        let phase = if self.t_lost.is_some() {
            format!("{phase} [NOT A RESULT: track lost]")
        } else if self.lost {
            format!("{phase} [NOT A RESULT: scored span not covered]")
        } else {
            phase
        };
        let expo = match self.exponent {
            Some(e) => format!(", exponent {e:.2}"),
            None => ", exponent n/a".to_string(),
        };
        let warn = if self.max_step_rad > MAX_SAFE_STEP {
            format!(
                " [WARNING: difference stepped {:.2} rad in one window; continuation ambiguous]",
                self.max_step_rad
            )
        } else {
            String::new()
        };
        format!(
            "{label}{trk}{status}; {phase}{expo}; {} windows{warn}",
            self.windows
        )
    }
}

impl fmt::Display for Score {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.summary())
    }
}

use crate::physics::system::wrap;

/// The value congruent to `raw_wrapped` modulo 2 pi nearest to `prev` (continuation step).
pub fn unwrap_diff(prev: f64, raw_wrapped: f64) -> f64 {
    prev + wrap(raw_wrapped - prev)
}

fn angle(z: &State) -> f64 {
    z[1].atan2(z[0])
}

fn check_grid(t: &[f64], z: &[State]) -> Result<()> {
    if t.len() != z.len() {
        return Err(Error::msg(format!(
            "scoring: {} times but {} states",
            t.len(),
            z.len()
        )));
    }
    if t.len() < 2 {
        return Err(Error::msg(
            "scoring: the arm grid needs at least two endpoints",
        ));
    }
    if t[0] != 0.0 {
        return Err(Error::domain(
            "t[0]",
            t[0],
            "the arm grid must start at t = 0",
        ));
    }
    for n in 1..t.len() {
        if !t[n].is_finite() || t[n] <= t[n - 1] {
            return Err(Error::msg(format!(
                "scoring: arm times must increase strictly (t[{}] = {}, t[{}] = {})",
                n - 1,
                t[n - 1],
                n,
                t[n]
            )));
        }
    }
    Ok(())
}

/// Number of leading endpoints with `t_n <= t_max` (the only ones the truth may be asked for).
fn in_range(t: &[f64], t_max: f64) -> usize {
    t.partition_point(|&tn| tn <= t_max)
}

/// Continued phase difference `dphi_n = arm - truth` (rad), one value per endpoint with
/// `t_n <= reference.t_max()` (a prefix of `t`), the truth taken at exactly `t_n`.
pub fn dphi_series(t: &[f64], z: &[State], reference: &dyn Reference) -> Result<Vec<f64>> {
    check_grid(t, z)?;
    let m = in_range(t, reference.t_max());
    Ok(series(t, z, reference, m)?.0)
}

/// Continued phase difference and `|r_arm / r_truth - 1|` at the first `m` endpoints, one
/// truth evaluation each. A non-finite arm angle gives NaN there and leaves the
/// continuation where it was.
fn series(
    t: &[f64],
    z: &[State],
    reference: &dyn Reference,
    m: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let mut dphi = Vec::with_capacity(m);
    let mut drel = Vec::with_capacity(m);
    let mut prev = 0.0;
    for n in 0..m {
        let truth = reference.state_at(t[n])?;
        let raw = wrap(angle(&z[n]) - angle(&truth));
        let d = if n == 0 { raw } else { unwrap_diff(prev, raw) };
        if d.is_finite() {
            prev = d;
        }
        dphi.push(d);
        drel.push((radius(&z[n]) / radius(&truth) - 1.0).abs());
    }
    Ok((dphi, drel))
}

/// Score an arm `(t, z)` (its full endpoint grid from `t = 0`) against `reference` over
/// `[0, frac * t_coal]` (SPEC 2).
pub fn score(
    sys: &System,
    t: &[f64],
    z: &[State],
    reference: &dyn Reference,
    frac: f64,
) -> Result<Score> {
    if !(frac > 0.0 && frac <= 1.0) {
        return Err(Error::domain(
            "frac",
            frac,
            "the scored fraction of t_coal must lie in (0, 1]",
        ));
    }
    check_grid(t, z)?;
    let t_span = frac * sys.t_coal;
    // Last endpoint at or before t_span (a relative 1e-12 allows for roundoff in sum of
    // windows) and within the reference's range (no tolerance there: never past t_max).
    let n_span = t.partition_point(|&tn| tn <= t_span * (1.0 + 1e-12));
    let m = n_span.min(in_range(t, reference.t_max()));
    if m < 2 {
        return Err(Error::msg(format!(
            "scoring: fewer than two arm endpoints lie in [0, min({t_span}, t_max = {})]",
            reference.t_max()
        )));
    }
    let last = m - 1;
    let (dphi, drel) = series(t, z, reference, m)?;
    let h_last = t[last] - t[last - 1];
    let complete = t[last] + h_last > t_span;

    // trk: every endpoint is checked; the first with |dr/r| > 0.1 (or non-finite) ends tracking.
    let n_lost = drel
        .iter()
        .position(|&x| x.is_nan() || x > TRK_THRESHOLD)
        .unwrap_or(m);
    let t_lost = (n_lost < m).then(|| t[n_lost]);
    let max_dr_rel = drel[..(n_lost + 1).min(m)]
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max);
    let trk = if n_lost < m {
        if n_lost == 0 {
            0.0
        } else {
            (t[n_lost - 1] / t_span).min(1.0)
        }
    } else if complete {
        1.0
    } else {
        (t[last] / t_span).min(1.0)
    };

    let mut max_step_rad: f64 = 0.0;
    for n in 1..n_lost.min(m) {
        let s = (dphi[n] - dphi[n - 1]).abs();
        if s.is_finite() {
            max_step_rad = max_step_rad.max(s);
        }
    }

    // Growth exponent over the tracked endpoints in 0.02..0.6 t_coal.
    let (lo, hi) = (EXPONENT_RANGE.0 * sys.t_coal, EXPONENT_RANGE.1 * sys.t_coal);
    let pts: Vec<(f64, f64)> = (1..n_lost.min(m))
        .filter(|&n| t[n] >= lo && t[n] <= hi && dphi[n] != 0.0 && dphi[n].is_finite())
        .map(|n| (t[n].ln(), dphi[n].abs().ln()))
        .collect();
    let exponent = slope(&pts);

    let d = dphi[last];
    Ok(Score {
        windows: last,
        window_label: String::new(),
        t_final: t[last],
        t_span,
        dphi_rad: d,
        abs_dphi_rad: d.abs(),
        trk,
        t_lost,
        exponent,
        exponent_points: pts.len(),
        lost: trk < 1.0,
        complete,
        max_dr_rel,
        max_step_rad,
    })
}

/// Least-squares slope of y vs x; None with fewer than [`EXPONENT_MIN_POINTS`] points.
fn slope(pts: &[(f64, f64)]) -> Option<f64> {
    if pts.len() < EXPONENT_MIN_POINTS {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 {
        Some(sxy / sxx)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_and_unwrap_diff() {
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!((wrap(0.1 - 4.0 * PI) - 0.1).abs() < 1e-12);
        // Continued through many turns.
        let mut prev = 0.0;
        for k in 1..=100 {
            let truth = 0.3 * k as f64;
            prev = unwrap_diff(prev, wrap(truth));
            assert!((prev - truth).abs() < 1e-9);
        }
        assert!((unwrap_diff(10.0, wrap(10.5)) - 10.5).abs() < 1e-12);
        assert!((unwrap_diff(-10.0, wrap(-10.5)) + 10.5).abs() < 1e-12);
    }
}
