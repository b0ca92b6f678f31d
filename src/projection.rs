//! The secular shell projection `Pi[w; E*, L*]` (paper Sec. 3.2, SPEC 4).
//!
//! Rescales the epicyclic excursion of `w` about the circular radius `rc = L*^2`:
//! `r' = rc + lambda (r - rc)`, `pr' = lambda pr`, tangential speed `L*/r'`, direction of q
//! kept; `lambda >= 0` solves `E(lambda) = E*` by Newton. The result has `E = E*` and
//! `L = L*` to rounding. Generic over [`Real`]: derivatives flow through lambda by the
//! implicit function theorem (two Newton steps in `T` after the `f64` solve).

use crate::error::{Error, Result};
use crate::real::{c, val, Real};

/// Relative margin below the circular minimum `-1/(2 L*^2)` that is taken as rounding and
/// projected onto the circular orbit (lambda = 0); larger deficits are an error.
pub const CIRCULAR_SNAP: f64 = 1e-13;

/// Energy after the rescale by `lambda`, and its derivative in `lambda`.
#[inline]
fn e_of<T: Real>(lambda: T, r: T, pr: T, rc: T, l: T) -> (T, T) {
    let rp = rc + lambda * (r - rc);
    let pp = lambda * pr;
    let e = pp * pp * 0.5 + l * l / (rp * rp * 2.0) - rp.recip();
    // dE/dlambda = lambda pr^2 + (r - rc) (-L^2/r'^3 + 1/r'^2)
    let de = lambda * pr * pr + (r - rc) * (-(l * l) / (rp * rp * rp) + (rp * rp).recip());
    (e, de)
}

/// Project `w` onto the shell `E = e_target`, `L = l_target`.
pub fn project<T: Real>(w: &[T; 4], e_target: T, l_target: T) -> Result<[T; 4]> {
    let (x, y, vx, vy) = (w[0], w[1], w[2], w[3]);
    let r = (x * x + y * y).sqrt();
    let (ux, uy) = (x / r, y / r);
    let pr = ux * vx + uy * vy;
    let l = l_target;
    let rc = l * l;
    let e_min = -(rc * 2.0).recip();
    if !val(e_target).is_finite() || !(val(e_target) < 0.0) || !val(l).is_finite() {
        return Err(Error::Unreachable {
            e_target: val(e_target),
            e_min: val(e_min),
            l_target: val(l),
        });
    }
    if val(e_target) <= val(e_min) {
        // Below the circular minimum: unreachable, unless by a rounding-level margin, where
        // the nearest state on the ray is the circular orbit itself (lambda = 0).
        if val(e_min) - val(e_target) > CIRCULAR_SNAP * val(e_min).abs() {
            return Err(Error::Unreachable {
                e_target: val(e_target),
                e_min: val(e_min),
                l_target: val(l),
            });
        }
        let vt = l / rc;
        return Ok([ux * rc, uy * rc, -(uy * vt), ux * vt]);
    }
    // Newton in f64 from lambda = 1
    let (rf, prf, rcf, lf, ef) = (val(r), val(pr), val(rc), val(l), val(e_target));
    let mut lam = 1.0_f64;
    let mut ok = false;
    for _ in 0..60 {
        let (e, de) = e_of(lam, rf, prf, rcf, lf);
        let resid = e - ef;
        if de == 0.0 {
            break;
        }
        let mut step = resid / de;
        // keep lambda >= 0: halve the step when it would cross zero
        while lam - step < 0.0 {
            step *= 0.5;
        }
        lam -= step;
        if step.abs() <= 1e-15 * lam.max(1e-3) {
            ok = true;
            break;
        }
    }
    if !ok {
        // accept only a rounding-level residual
        let (e, _) = e_of(lam, rf, prf, rcf, lf);
        let resid = e - ef;
        if !(resid.abs() <= 1e-15 * ef.abs()) {
            return Err(Error::NoConvergence {
                what: "shell projection Newton".into(),
                iters: 60,
                residual: resid,
            });
        }
    }
    let mut lam_t: T = c(lam);
    if T::NDERIV > 0 {
        for _ in 0..2 {
            let (e, de) = e_of(lam_t, r, pr, rc, l);
            lam_t -= (e - e_target) / de;
        }
    }
    let rp = rc + lam_t * (r - rc);
    let ppr = lam_t * pr;
    let vt = l / rp;
    // tangential unit vector (-uy, ux): L = r v_t
    Ok([ux * rp, uy * rp, ux * ppr - uy * vt, uy * ppr + ux * vt])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::{ang_mom, energy};

    #[test]
    fn lands_on_both_targets() {
        let w = [0.9, 0.3, -0.01, 1.02];
        let (e0, l0): (f64, f64) = (energy(&w), ang_mom(&w));
        for (de, dl) in [(0.0, 0.0), (-1e-6, -5e-7), (1e-7, 2e-7), (-3e-4, -1e-4)] {
            let p = project(&w, e0 + de, l0 + dl).unwrap();
            assert!((energy(&p) - (e0 + de)).abs() < 1e-15, "E");
            assert!((ang_mom(&p) - (l0 + dl)).abs() < 1e-15, "L");
            // direction of q kept
            let a0 = w[1].atan2(w[0]);
            let a1 = p[1].atan2(p[0]);
            assert!((a0 - a1).abs() < 1e-15);
        }
    }

    #[test]
    fn unreachable_shell_is_an_error() {
        let w = [1.0, 0.0, 0.0, 1.0];
        // below the circular minimum -1/(2 L^2)
        let err = project(&w, -0.5 - 1e-6, 1.0).unwrap_err();
        assert!(matches!(err, Error::Unreachable { .. }), "{err}");
        assert!(project(&w, 0.1, 1.0).is_err());
    }
}
