//! Adaptive Dormand–Prince 5(4) (the standard `dopri5` tableau, FSAL: 6 new force
//! evaluations per step), local extrapolation (the 5th-order solution is propagated), RMS
//! error norm with scale `atol + rtol max(|y|, |y_new|)`, and the standard controller
//! `h_new = h min(10, max(0.2, 0.9 err^(-1/5)))` (no growth right after a rejection).

use crate::error::{Error, Result};
use crate::integrators::dop853::initial_step;
use crate::physics::system::{check_state, ForceLaw, PhaseTrack, State, System};

const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// b - b_hat (5th minus embedded 4th order).
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// Every accepted step endpoint (start included) and the cost.
#[derive(Clone, Debug)]
pub struct Rk45Solution {
    pub t: Vec<f64>,
    pub z: Vec<State>,
    /// Force-law (right-hand-side) evaluations.
    pub nfev: u64,
    pub steps: u64,
    pub rejected: u64,
    pub rtol: f64,
    pub atol: f64,
}

/// Solve the full force law from `z0` at t = 0 to `t_end` at `rtol` with `atol = rtol`:
/// the paper's setting for its RK45 row (rtol 1e-12 gives 1.8e-4 rad with 3.1e6
/// evaluations here and in scipy's `solve_ivp(method='RK45', rtol=atol=1e-12)`).
pub fn solve(
    law: &ForceLaw<f64>,
    sys: &System,
    z0: &State,
    t_end: f64,
    rtol: f64,
) -> Result<Rk45Solution> {
    solve_with(law, sys, z0, t_end, rtol, rtol)
}

/// As [`solve`] with an explicit `atol`. Every accepted endpoint is checked for plunge,
/// escape and finiteness.
pub fn solve_with(
    law: &ForceLaw<f64>,
    sys: &System,
    z0: &State,
    t_end: f64,
    rtol: f64,
    atol: f64,
) -> Result<Rk45Solution> {
    if !(rtol.is_finite() && rtol > 1e-15 && rtol < 1.0) {
        return Err(Error::domain("rtol", rtol, "RK45 needs 1e-15 < rtol < 1"));
    }
    if !(atol.is_finite() && atol >= 0.0) {
        return Err(Error::domain("atol", atol, "must be finite and >= 0"));
    }
    if !(t_end.is_finite() && t_end > 0.0) {
        return Err(Error::domain("t_end", t_end, "must be finite and > 0"));
    }
    check_state(sys, z0, 0.0)?;
    let mut track = PhaseTrack::new(z0, 0.0);
    let f = |z: &State| law.rhs(z);
    let mut out = Rk45Solution {
        t: vec![0.0],
        z: vec![*z0],
        nfev: 0,
        steps: 0,
        rejected: 0,
        rtol,
        atol,
    };
    let mut x: f64 = 0.0;
    let mut y = *z0;
    let mut k1 = f(&y);
    let mut nfev = 1u64;
    let mut g = |_t: f64, z: &State| law.rhs(z);
    let mut h = initial_step(&mut g, 0.0, &y, &k1, 5, rtol, atol, t_end, &mut nfev);
    let mut reject = false;
    let mut attempts = 0u64;
    loop {
        attempts += 1;
        if attempts > 100_000_000 {
            return Err(Error::Msg(format!(
                "RK45: too many steps (stopped at t = {x:.6})"
            )));
        }
        if !(h > 0.0) || 0.1 * h <= x.abs() * 2.3e-16 {
            return Err(Error::Msg(format!(
                "RK45: step size too small (h = {h:.3e}) at t = {x:.6}"
            )));
        }
        let mut last = false;
        if x + 1.01 * h >= t_end {
            h = t_end - x;
            last = true;
        }
        let mut yt = [0.0; 4];
        for i in 0..4 {
            yt[i] = y[i] + h * A21 * k1[i];
        }
        let k2 = f(&yt);
        for i in 0..4 {
            yt[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i]);
        }
        let k3 = f(&yt);
        for i in 0..4 {
            yt[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        }
        let k4 = f(&yt);
        for i in 0..4 {
            yt[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        }
        let k5 = f(&yt);
        for i in 0..4 {
            yt[i] =
                y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
        }
        let k6 = f(&yt);
        let mut ynew = [0.0; 4];
        for i in 0..4 {
            ynew[i] = y[i] + h * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
        }
        let k7 = f(&ynew);
        nfev += 6;
        let mut err = 0.0;
        for i in 0..4 {
            let e =
                h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
            let sk = atol + rtol * y[i].abs().max(ynew[i].abs());
            err += (e / sk).powi(2);
        }
        let err = (err / 4.0).sqrt();
        if !err.is_finite() {
            out.rejected += 1;
            h *= 0.1;
            reject = true;
            continue;
        }
        if err <= 1.0 {
            let xn = if last { t_end } else { x + h };
            track.check(sys, &ynew, xn)?;
            out.steps += 1;
            out.t.push(xn);
            out.z.push(ynew);
            x = xn;
            y = ynew;
            k1 = k7;
            if last {
                break;
            }
            let mut fac = if err == 0.0 {
                10.0
            } else {
                (0.9 * err.powf(-0.2)).min(10.0)
            };
            if reject {
                fac = fac.min(1.0);
            }
            h *= fac;
            reject = false;
        } else {
            out.rejected += 1;
            h *= (0.9 * err.powf(-0.2)).max(0.2);
            reject = true;
        }
    }
    out.nfev = nfev;
    Ok(out)
}
