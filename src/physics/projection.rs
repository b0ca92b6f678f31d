//! The secular shell projection `Pi[w; E*, L*]` (paper Sec. 3.2, SPEC 4).
//!
//! Rescales the epicyclic excursion of `w` about the circular radius `rc = L*^2`:
//! `r' = rc + lambda (r - rc)`, `pr' = lambda pr`, tangential speed `L*/r'`, direction of q
//! kept; `lambda >= 0` solves `E(lambda) = E*` by Newton. The result has `E = E*` and
//! `L = L*` to rounding. Generic over [`Real`]: derivatives flow through lambda by the
//! implicit function theorem (two Newton steps in `T` after the `f64` solve).
//!
//! On the quasi-circular tube the energy above the circular orbit of the same L is only
//! ~1e-9, so E* is solved for as that *excess*, `E - E_min(L) = pr^2/2 + (r - L^2)^2 /
//! (2 r^2 L^2)`, which has no cancellation; [`project_delta`] builds the excess target from a
//! base state and flux increments without ever forming `E(z) + dE` (whose rounding, 1e-16
//! absolute, would fix lambda only to ~1e-7).

use crate::error::{Error, Result};
use crate::physics::real::{c, val, Real};
use crate::physics::system::ang_mom;

/// Relative margin (of `|E_min|`) below the circular minimum `-1/(2 L*^2)` that is taken as
/// rounding and projected onto the circular orbit (lambda = 0); larger deficits are an error.
pub const CIRCULAR_SNAP: f64 = 1e-13;

/// Energy above the circular orbit of the same angular momentum, `E - E_min(L) =
/// pr^2/2 + (r - L^2)^2 / (2 r^2 L^2)` (exact, no cancellation).
#[inline]
pub fn circular_excess<T: Real>(z: &[T; 4]) -> T {
    let r = (z[0] * z[0] + z[1] * z[1]).sqrt();
    let pr = (z[0] * z[2] + z[1] * z[3]) / r;
    let l = ang_mom(z);
    let d = r - l * l;
    pr * pr * 0.5 + d * d / (r * r * l * l * 2.0)
}

/// Excess after the rescale by `lambda` and its derivative:
/// `g = lambda^2 pr^2 / 2 + (lambda d)^2 / (2 r'^2 rc)`, `g' = lambda pr^2 + lambda d^2 / r'^3`.
#[inline]
fn g_of<T: Real>(lambda: T, d: T, pr: T, rc: T) -> (T, T) {
    let rp = rc + lambda * d;
    let ld = lambda * d;
    let g = lambda * lambda * pr * pr * 0.5 + ld * ld / (rp * rp * rc * 2.0);
    let dg = lambda * pr * pr + lambda * d * d / (rp * rp * rp);
    (g, dg)
}

/// Project `w` onto the shell `E = e_target`, `L = l_target`.
pub fn project<T: Real>(w: &[T; 4], e_target: T, l_target: T) -> Result<[T; 4]> {
    if !val(e_target).is_finite() || !val(l_target).is_finite() {
        return Err(Error::NonFiniteTarget {
            excess: val(e_target),
            l_target: val(l_target),
        });
    }
    if !(val(e_target) < 0.0) {
        let e_min = -(l_target * l_target * 2.0).recip();
        return Err(Error::Unreachable {
            e_target: val(e_target),
            e_min: val(e_min),
            l_target: val(l_target),
        });
    }
    let excess = e_target + (l_target * l_target * 2.0).recip();
    project_excess(w, excess, l_target)
}

/// Project `w` onto the shell `E = E(z) + de`, `L = L(z) + dl` of a base state `z` (the
/// window start), with the excess target formed without cancellation:
/// `E* - E_min(L*) = excess(z) + de - dl (L + L*) / (2 L^2 L*^2)`.
pub fn project_delta<T: Real>(z: &[T; 4], de: T, dl: T, w: &[T; 4]) -> Result<[T; 4]> {
    let lz = ang_mom(z);
    let ls = lz + dl;
    let excess = circular_excess(z) + de - dl * (lz + ls) / (lz * lz * ls * ls * 2.0);
    project_excess(w, excess, ls)
}

/// Set only the angular momentum of `w` to `L(z) + dl`: tangential speed `L*/r`, position
/// and radial speed kept (the `+lzproj` of the learned residual arm; the energy is left to
/// the map).
pub fn project_lz<T: Real>(z: &[T; 4], dl: T, w: &[T; 4]) -> [T; 4] {
    let ls = ang_mom(z) + dl;
    let r = (w[0] * w[0] + w[1] * w[1]).sqrt();
    let (ux, uy) = (w[0] / r, w[1] / r);
    let pr = ux * w[2] + uy * w[3];
    let pt = ls / r;
    [w[0], w[1], pr * ux - pt * uy, pr * uy + pt * ux]
}

/// Project `w` onto the shell of angular momentum `l_target` and energy `excess` above its
/// circular orbit.
pub fn project_excess<T: Real>(w: &[T; 4], excess: T, l_target: T) -> Result<[T; 4]> {
    let (x, y, vx, vy) = (w[0], w[1], w[2], w[3]);
    let r = (x * x + y * y).sqrt();
    let (ux, uy) = (x / r, y / r);
    let pr = ux * vx + uy * vy;
    let l = l_target;
    let rc = l * l;
    let e_min = -(rc * 2.0).recip();
    if !val(excess).is_finite() || !val(l).is_finite() {
        return Err(Error::NonFiniteTarget {
            excess: val(excess),
            l_target: val(l),
        });
    }
    let unreachable = || Error::Unreachable {
        e_target: val(e_min) + val(excess),
        e_min: val(e_min),
        l_target: val(l),
    };
    if !val(excess).is_finite()
        || !val(l).is_finite()
        || val(l) == 0.0
        || !(val(excess) < -val(e_min))
    {
        return Err(unreachable());
    }
    let d = r - rc;
    let (df, prf, rcf, xf) = (val(d), val(pr), val(rc), val(excess));
    if xf <= 0.0 || (df == 0.0 && prf == 0.0) {
        // Below the circular minimum: unreachable, unless by a rounding-level margin, where
        // the nearest state on the ray is the circular orbit itself (lambda = 0). A ray with
        // no excursion reaches only the circle.
        if -xf > CIRCULAR_SNAP * val(e_min).abs() || (xf > CIRCULAR_SNAP * val(e_min).abs()) {
            return Err(unreachable());
        }
        let vt = l / rc;
        return Ok([ux * rc, uy * rc, -(uy * vt), ux * vt]);
    }
    // Newton in f64; g grows like lambda^2, so start from sqrt(excess / g(1))
    let (g1, _) = g_of(1.0, df, prf, rcf);
    let mut lam = (xf / g1).sqrt().min(1e3);
    let mut ok = false;
    let mut resid = f64::NAN;
    for _ in 0..60 {
        let (g, dg) = g_of(lam, df, prf, rcf);
        resid = g - xf;
        if dg == 0.0 || !dg.is_finite() {
            break;
        }
        let mut step = resid / dg;
        // keep lambda >= 0 and r' > 0: halve the step when it would cross either
        while lam - step < 0.0 || rcf + (lam - step) * df <= 0.0 {
            step *= 0.5;
        }
        lam -= step;
        if step.abs() <= 4.0 * f64::EPSILON * lam || resid.abs() <= 2.0 * f64::EPSILON * xf {
            ok = true;
            break;
        }
    }
    if !ok {
        return Err(Error::NoConvergence {
            what: "shell projection Newton".into(),
            iters: 60,
            residual: resid,
        });
    }
    let mut lam_t: T = c(lam);
    for _ in 0..T::NDERIV.min(2) {
        let (g, dg) = g_of(lam_t, d, pr, rc);
        lam_t -= (g - excess) / dg;
    }
    let rp = rc + lam_t * d;
    let ppr = lam_t * pr;
    let vt = l / rp;
    // tangential unit vector (-uy, ux): L = r v_t
    Ok([ux * rp, uy * rp, ux * ppr - uy * vt, uy * ppr + ux * vt])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::system::{ang_mom, energy};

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

    /// On the quasi-circular tube the excess above the circle (~1e-10 here) is resolved to
    /// ~1e-12 relative by `project_delta`; through `E(z) + dE` it is known only to
    /// ~1e-16 / 1e-10 = 1e-6 relative.
    #[test]
    fn delta_targets_resolve_the_excess_above_the_circle() {
        // nearly circular: r = 1, tiny radial speed, tangential speed slightly off circular
        let z: [f64; 4] = [1.0, 0.0, 1.0e-5, 1.0 + 3.0e-6];
        let ex = circular_excess(&z);
        assert!(ex > 1e-11 && ex < 1e-9, "excess {ex:e}");
        let lz: f64 = ang_mom(&z);
        let e_check: f64 = energy(&z) + 0.5 / lz.powi(2);
        assert!((ex - e_check).abs() < 1e-15, "excess is E - E_min");
        let w: [f64; 4] = [0.99, 0.14, -0.14, 1.0];
        // increments along the flux lock dL = dE / omega (omega ~ 1 here), off it by 5e-11
        let (de, dl): (f64, f64) = (-1.0e-7, -1.0e-7 - 5.0e-11);
        let p = project_delta(&z, de, dl, &w).unwrap();
        let l_target = lz + dl;
        let ex_target = ex + de - dl * (lz + l_target) / (2.0 * lz.powi(2) * l_target.powi(2));
        assert!((ang_mom::<f64>(&p) - l_target).abs() < 1e-15);
        assert!(
            (circular_excess(&p) / ex_target - 1.0).abs() < 1e-10,
            "{} vs {}",
            circular_excess(&p),
            ex_target
        );
        assert!((energy::<f64>(&p) - (energy::<f64>(&z) + de)).abs() < 1e-15);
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
