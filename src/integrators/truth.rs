//! The truth (SPEC 2): a DOP853 solve of the full force law from z0 with dense output of
//! every accepted step, evaluable at any t in `[0, t_end]` and never outside.
//!
//! Tolerances: `atol = 1e-3 rtol`. Every state component is O(1) on the scored span
//! (|q| in (0.06, 1], |v| of order 1), so the atol only guards the component zero crossings
//! and the solve is effectively relative; it never sets the accuracy. The phase is unwrapped
//! on sub-pieces of every step: `m >= 2` pieces, with `m` chosen from the angular rate
//! `L / r^2` at the step midpoint so that each piece advances by about pi / 4 or less; so
//! the unwrap is safe at any tolerance and step size.

use crate::error::{Error, Result};
use crate::integrators::dop853::{self, Dense, Options};
use crate::physics::system::{ang_mom, check_state, radius, ForceLaw, PhaseTrack, State, System};
use std::f64::consts::PI;

use crate::physics::system::wrap;

/// A dense DOP853 truth trajectory.
#[derive(Clone, Debug)]
pub struct Truth {
    pub sys: System,
    pub law: ForceLaw<f64>,
    pub rtol: f64,
    pub atol: f64,
    /// Force-law evaluations (including the 3 dense-output stages per step).
    pub nfev: u64,
    /// Accepted steps.
    pub steps: u64,
    pub rejected: u64,
    /// Wall time of the solve, seconds.
    pub wall_s: f64,
    dense: Dense,
    /// Unwrapped phase at every step boundary.
    phase: Vec<f64>,
    /// Unwrap sub-pieces per step.
    pieces: Vec<u32>,
}

/// The value `a + 2 pi k` (integer k) nearest to `est`: the unwrapped phase is always the
/// atan2 angle plus whole turns, so round-off never accumulates along the steps.
#[inline]
fn snap(est: f64, a: f64) -> f64 {
    a + 2.0 * PI * ((est - a) / (2.0 * PI)).round()
}

/// Phase advance from the start of step `i` to `t` in `m` equal pieces (wrapped differences).
fn sub_advance(d: &Dense, i: usize, t: f64, m: u32) -> f64 {
    let t0 = d.times()[i];
    let mut a_prev = {
        let z = d.node(i);
        z[1].atan2(z[0])
    };
    let mut acc = 0.0;
    for k in 1..=m {
        let tk = if k == m {
            t
        } else {
            t0 + (t - t0) * (k as f64 / m as f64)
        };
        let z = d.eval_in(i, tk);
        let a = z[1].atan2(z[0]);
        acc += wrap(a - a_prev);
        a_prev = a;
    }
    acc
}

impl Truth {
    /// Solve from `sys.z0()` at t = 0 to `t_end` at `rtol` (atol = 1e-3 rtol). A plunge
    /// (r < r_isco), escape (E >= 0) or non-finite state before `t_end` is an error naming
    /// t and r.
    ///
    /// The dephasing of the paper's drag (kappa = 3e-8, p = 1) against the vacuum over the
    /// first 10% of t_coal; a drag takes energy, so the orbit shrinks faster and gains phase:
    ///
    /// ```
    /// use sinfonia::integrators::truth::Truth;
    /// use sinfonia::physics::system::System;
    ///
    /// let sys = System::paper(); // nu = 1/4, r0 = 100 M
    /// assert!((sys.t_coal - 7812.5).abs() < 1e-9); // 5 / (256 eps), eps = nu r0^-5/2
    /// let t_end = sys.t_end(0.1);
    /// let vacuum = Truth::solve(&sys, &sys.vacuum(), t_end, 1e-12)?;
    /// let drag = Truth::solve(&sys, &sys.vacuum().with_drag(3e-8, 1.0), t_end, 1e-12)?;
    /// let dphi = drag.phase_at(t_end)? - vacuum.phase_at(t_end)?;
    /// assert!(dphi > 0.0 && dphi < 1.0, "dephasing {dphi} rad");
    /// # Ok::<(), sinfonia::error::Error>(())
    /// ```
    pub fn solve(sys: &System, law: &ForceLaw<f64>, t_end: f64, rtol: f64) -> Result<Truth> {
        Self::solve_from(sys, law, &sys.z0(), t_end, rtol)
    }

    /// As [`Truth::solve`] from an arbitrary start state at t = 0.
    pub fn solve_from(
        sys: &System,
        law: &ForceLaw<f64>,
        z0: &State,
        t_end: f64,
        rtol: f64,
    ) -> Result<Truth> {
        if !(t_end.is_finite() && t_end > 0.0) {
            return Err(Error::domain("t_end", t_end, "must be finite and > 0"));
        }
        if !(rtol.is_finite() && rtol > 0.0 && rtol < 1.0) {
            return Err(Error::domain("rtol", rtol, "must lie in (0, 1)"));
        }
        check_state(sys, z0, 0.0)?;
        let atol = 1e-3 * rtol;
        let opt = Options::new(rtol, atol).dense(true);
        let t_start = std::time::Instant::now();
        let mut track = PhaseTrack::new(z0, 0.0);
        let sol = dop853::solve(
            |_t, z| law.rhs(z),
            0.0,
            z0,
            t_end,
            &opt,
            |t, z| track.check(sys, z, t),
        )?;
        let dense = sol.dense.expect("dense output requested");
        // Unwrapped phase at the step boundaries, summed over sub-pieces of each step.
        let n = dense.len();
        let mut phase = Vec::with_capacity(n + 1);
        let mut pieces = Vec::with_capacity(n);
        let mut phi = z0[1].atan2(z0[0]);
        phase.push(phi);
        let tt = dense.times();
        for i in 0..n {
            let (t0, t1) = (tt[i], tt[i + 1]);
            let zm = dense.eval_in(i, 0.5 * (t0 + t1));
            let rate = ang_mom(&zm).abs() / (zm[0] * zm[0] + zm[1] * zm[1]);
            let est = rate * (t1 - t0) / (PI / 4.0);
            let m = if est.is_finite() {
                (est.ceil() as u32).clamp(2, 1 << 20)
            } else {
                2
            };
            pieces.push(m);
            let z1 = dense.node(i + 1);
            phi = snap(phi + sub_advance(&dense, i, t1, m), z1[1].atan2(z1[0]));
            phase.push(phi);
        }
        let wall_s = t_start.elapsed().as_secs_f64();
        Ok(Truth {
            sys: *sys,
            law: *law,
            rtol,
            atol,
            nfev: sol.nfev,
            steps: sol.steps,
            rejected: sol.rejected,
            wall_s,
            dense,
            phase,
            pieces,
        })
    }

    /// State at any `t` in `[0, t_end]` (dense output); an error outside.
    pub fn state_at(&self, t: f64) -> Result<State> {
        self.dense.eval(t)
    }

    /// `atan2(y, x)` at `t`, in `(-pi, pi]`.
    pub fn angle_at(&self, t: f64) -> Result<f64> {
        let z = self.state_at(t)?;
        Ok(z[1].atan2(z[0]))
    }

    /// Continuously unwrapped orbital phase at `t` (phase(0) = atan2 of z0).
    pub fn phase_at(&self, t: f64) -> Result<f64> {
        let (i, t) = self.dense.locate(t)?;
        let z = self.dense.eval_in(i, t);
        Ok(snap(
            self.phase[i] + sub_advance(&self.dense, i, t, self.pieces[i]),
            z[1].atan2(z[0]),
        ))
    }

    /// Separation at `t`.
    pub fn r_at(&self, t: f64) -> Result<f64> {
        Ok(radius(&self.state_at(t)?))
    }

    /// Accepted step boundaries, 0 and t_end included.
    pub fn step_times(&self) -> &[f64] {
        self.dense.times()
    }

    pub fn t_end(&self) -> f64 {
        self.dense.t_end()
    }

    /// Final state (exact step value).
    pub fn z_end(&self) -> State {
        self.dense.node(self.dense.len())
    }
}

/// One converged DOP853 solve of length `h > 0` from `z` (no dense storage, no plunge check;
/// non-finite states are errors), at `rtol` with `atol = 1e-3 rtol`. Used for `W_true`.
pub fn one_window(law: &ForceLaw<f64>, z: &State, h: f64, rtol: f64) -> Result<State> {
    if !(h.is_finite() && h > 0.0) {
        return Err(Error::domain(
            "h",
            h,
            "window length must be finite and > 0",
        ));
    }
    let opt = Options::new(rtol, 1e-3 * rtol);
    let sol = dop853::solve(|_t, z| law.rhs(z), 0.0, z, h, &opt, |_, _| Ok(()))?;
    Ok(sol.z)
}
