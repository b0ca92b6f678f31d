//! Chaining window maps from z0 to the end of the span, with domain checks.
//!
//! A chain never re-initialises: `z_{n+1} = map(z_n, h_n)`, `t_{n+1} = t_n + h_n`. Windows
//! are chained while `t_n + h_n <= t_end`, so the last endpoint lies at or before `t_end`.
//! Every endpoint is checked for finiteness, plunge (r < r_isco) and escape.

use crate::error::{Error, Result};
use crate::maps::WindowMap;
use crate::physics::real::{c, val, vals, Real};
use crate::physics::system::{check_state, semi_major, PhaseTrack, State, System};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Most orbits one window may span.
pub const MAX_ORBITS: f64 = 1e12;

/// How long each window is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum WindowRule {
    /// Fixed length (time units of SPEC 1).
    Fixed(f64),
    /// `k` Kepler periods of the window's start state: `h = k 2 pi a^(3/2)`.
    Orbits(f64),
}

impl WindowRule {
    /// Window length from state `z`.
    pub fn h<T: Real>(&self, z: &[T; 4]) -> Result<T> {
        match *self {
            WindowRule::Fixed(h) => Ok(c(h)),
            WindowRule::Orbits(k) => {
                let a = semi_major(z);
                if !(val(a) > 0.0) || !val(a).is_finite() {
                    return Err(Error::Escape {
                        t: None,
                        r: val(crate::physics::system::radius(z)),
                        energy: val(crate::physics::system::energy(z)),
                    });
                }
                Ok((a * a * a).sqrt() * (2.0 * PI * k))
            }
        }
    }

    /// A lower bound on the window length over the span (an `Orbits` window is never
    /// shorter than that many ISCO orbits), for bounding the number of windows.
    pub fn h_min(&self, sys: &System) -> f64 {
        match *self {
            WindowRule::Fixed(h) => h,
            WindowRule::Orbits(k) => k * sys.t_isco,
        }
    }

    /// Bench label: `isco` for T_isco, `orbit`, `2orbit`, `0.25orbit`, or the number.
    pub fn label(&self, sys: &System) -> String {
        match *self {
            WindowRule::Fixed(h) if (h - sys.t_isco).abs() <= 1e-12 * sys.t_isco => "isco".into(),
            WindowRule::Fixed(h) => format!("{h}"),
            WindowRule::Orbits(k) if k == 1.0 => "orbit".into(),
            WindowRule::Orbits(k) => format!("{k}orbit"),
        }
    }

    /// Parse a bench label (`isco`, `orbit`, `2orbit`, `0.25orbit`, or a number).
    pub fn parse(s: &str, sys: &System) -> Result<Self> {
        let bad = || {
            Error::domain(
                "window",
                s,
                "expected isco, orbit, <k>orbit or a positive number",
            )
        };
        let rule = if s == "isco" {
            WindowRule::Fixed(sys.t_isco)
        } else if s == "orbit" {
            WindowRule::Orbits(1.0)
        } else if let Some(k) = s.strip_suffix("orbit") {
            WindowRule::Orbits(k.parse::<f64>().map_err(|_| bad())?)
        } else {
            WindowRule::Fixed(s.parse::<f64>().map_err(|_| bad())?)
        };
        let v = match rule {
            WindowRule::Fixed(h) | WindowRule::Orbits(h) => h,
        };
        if !(v.is_finite() && v > 0.0) {
            return Err(bad());
        }
        // k orbits of length 2 pi a^1.5 must stay a number: no span holds 1e12 orbits
        if matches!(rule, WindowRule::Orbits(k) if k > MAX_ORBITS) {
            return Err(Error::domain(
                "window",
                s,
                &format!("at most {MAX_ORBITS:e} orbits per window"),
            ));
        }
        Ok(rule)
    }
}

/// A chained trajectory: window endpoints including the start.
#[derive(Clone, Debug)]
pub struct Chain<T = f64> {
    pub t: Vec<T>,
    pub z: Vec<[T; 4]>,
}

impl<T: Real> Chain<T> {
    pub fn windows(&self) -> usize {
        self.t.len() - 1
    }
    /// The `f64` grid and states.
    pub fn values(&self) -> (Vec<f64>, Vec<State>) {
        (
            self.t.iter().map(|&t| val(t)).collect(),
            self.z.iter().map(vals).collect(),
        )
    }
}

/// Chain `map` from `z0` at t = 0 while the next endpoint stays at or before `t_end`.
/// `after` runs on every endpoint (e.g. a secular shift) before the domain check.
///
/// The converged second-order Magnusian, one window per orbit over the first 20% of the
/// paper's inspiral, against the exact solution (SPEC 2's score):
///
/// ```
/// use sinfonia::bench::scoring::score;
/// use sinfonia::integrators::truth::Truth;
/// use sinfonia::maps::chain::{run, WindowRule};
/// use sinfonia::maps::j2::J2;
/// use sinfonia::physics::system::System;
///
/// let sys = System::paper();
/// let (frac, law) = (0.2, sys.vacuum());
/// let t_end = sys.t_end(frac);
/// let map = J2::from_id("j2-omega2", law)?;
/// let ch = run(&map, &WindowRule::Orbits(1.0), &sys, &sys.z0(), t_end, |_, w, _| Ok(*w))?;
/// assert!(ch.windows() > 100); // ~2 pi r^1.5 each, r from 100 M down
/// let truth = Truth::solve(&sys, &law, t_end, 1e-13)?;
/// let s = score(&sys, &ch.t, &ch.z, &truth, frac)?;
/// assert!(s.trk == 1.0 && s.abs_dphi_rad < 1e-3, "{} rad", s.dphi_rad);
/// # Ok::<(), sinfonia::error::Error>(())
/// ```
pub fn run<T: Real, M: WindowMap<T> + ?Sized>(
    map: &M,
    rule: &WindowRule,
    sys: &System,
    z0: &[T; 4],
    t_end: f64,
    after: impl FnMut(&[T; 4], &[T; 4], T) -> Result<[T; 4]>,
) -> Result<Chain<T>> {
    run_hooked(map, rule, sys, z0, t_end, |z, _| Ok(*z), after)
}

/// [`run`] with a hook `before(z, h)` applied to each window's start state before the map
/// (the window length `h` is taken from the unhooked state).
pub fn run_hooked<T: Real, M: WindowMap<T> + ?Sized>(
    map: &M,
    rule: &WindowRule,
    sys: &System,
    z0: &[T; 4],
    t_end: f64,
    mut before: impl FnMut(&[T; 4], T) -> Result<[T; 4]>,
    mut after: impl FnMut(&[T; 4], &[T; 4], T) -> Result<[T; 4]>,
) -> Result<Chain<T>> {
    let mut t = T::zero();
    let mut z = *z0;
    let cap = match *rule {
        WindowRule::Fixed(h) => (t_end / h) as usize + 2,
        WindowRule::Orbits(k) => (t_end / (2.0 * PI * k * 0.3)) as usize + 2,
    };
    let mut out = Chain {
        t: Vec::with_capacity(cap),
        z: Vec::with_capacity(cap),
    };
    out.t.push(t);
    out.z.push(z);
    loop {
        let h = rule.h(&z).map_err(|e| at_time(e, val(t)))?;
        if val(t) + val(h) > t_end * (1.0 + 1e-14) {
            break;
        }
        let zs = before(&z, h).map_err(|e| at_time(e, val(t)))?;
        let w = map.step(&zs, h).map_err(|e| at_time(e, val(t)))?;
        let w = after(&z, &w, h).map_err(|e| at_time(e, val(t)))?;
        t += h;
        if let Err(e) = check_state(sys, &vals(&w), val(t)) {
            return Err(with_accumulated_phase(e, &out, &vals(&w), val(t)));
        }
        z = w;
        out.t.push(t);
        out.z.push(z);
    }
    Ok(out)
}

/// A plunge names the accumulated phase, not the atan2 angle: walk the stored endpoints
/// with [`PhaseTrack`] (only on failure, so the window loop pays nothing for it).
fn with_accumulated_phase<T: Real>(e: Error, out: &Chain<T>, w: &State, t: f64) -> Error {
    let Error::Plunge {
        t: t_plunge,
        r,
        r_isco,
        ..
    } = e
    else {
        return e;
    };
    let mut track = PhaseTrack::new(&vals(&out.z[0]), val(out.t[0]));
    for (ti, zi) in out.t.iter().zip(&out.z).skip(1) {
        track.advance(&vals(zi), val(*ti));
    }
    Error::Plunge {
        t: t_plunge,
        r,
        r_isco,
        phase: track.advance(w, t),
    }
}

/// Stamp a window start time onto errors that lack one.
fn at_time(e: Error, t: f64) -> Error {
    match e {
        Error::Escape { t: None, r, energy } => Error::Escape {
            t: Some(t),
            r,
            energy,
        },
        Error::NonFinite { t: None, what } => Error::NonFinite { t: Some(t), what },
        Error::Kepler {
            t: None,
            h,
            r0,
            alpha,
            residual,
        } => Error::Kepler {
            t: Some(t),
            h,
            r0,
            alpha,
            residual,
        },
        Error::Msg(m) => Error::Msg(format!("at t = {t:.6}: {m}")),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A circular orbit advanced each window by its Kepler rate `r^-1.5` times `h`, then
    /// shrunk by a fixed factor: it plunges after a known number of windows, having turned
    /// through a known, many-turn angle that the atan2 alone would report wrapped.
    struct Spiral {
        shrink: f64,
    }

    impl WindowMap<f64> for Spiral {
        fn id(&self) -> String {
            "spiral".into()
        }
        fn step(&self, z: &[f64; 4], h: f64) -> Result<[f64; 4]> {
            let r0 = (z[0] * z[0] + z[1] * z[1]).sqrt();
            let phi = z[1].atan2(z[0]) + h * r0.powf(-1.5);
            let r = r0 * self.shrink;
            let v = r.recip().sqrt();
            Ok([r * phi.cos(), r * phi.sin(), -v * phi.sin(), v * phi.cos()])
        }
    }

    #[test]
    fn a_plunge_names_the_accumulated_phase() {
        let sys = System::paper();
        let (shrink, h) = (0.98, 0.02);
        let z0 = sys.z0();
        let err = run(
            &Spiral { shrink },
            &WindowRule::Fixed(h),
            &sys,
            &z0,
            1e3,
            |_, w, _| Ok(*w),
        )
        .unwrap_err();
        // r = 0.98^n falls below r_isco = 0.06 first at n = ceil(ln 0.06 / ln 0.98) = 140
        let n = (sys.r_isco.ln() / shrink.ln()).ceil() as i32;
        let want: f64 = (0..n).map(|k| h * shrink.powi(k).powf(-1.5)).sum();
        match err {
            Error::Plunge { t, phase, .. } => {
                assert!((t - n as f64 * h).abs() < 1e-9, "t {t}");
                // the turn count is exact; the angle itself carries the sum's rounding
                assert!(
                    (phase - want).abs() < 1e-9 * want,
                    "phase {phase} vs {want}"
                );
                assert!(want > 4.0 * PI, "the test needs several turns: {want}");
            }
            other => panic!("expected a plunge, got {other}"),
        }
    }
}
