//! The exact Kepler flow `PhiK_h` (mu = 1) by universal variables, and its Jacobian.
//!
//! One scalar universal Kepler equation per call, solved in `f64` by safeguarded Newton
//! (Laguerre–Conway fallback) to machine precision, then polished by two Newton steps in the
//! scalar type `T`, so that dual numbers carry the exact derivative of the flow (implicit
//! function theorem). Valid for any `h` (several orbits, negative h) and any bound or unbound
//! state. Conserves E and L to rounding; the Jacobian is symplectic.
//!
//! Cost (issue 16): a map spends most of its time here, a few dozen solves per window. Three
//! things keep a solve cheap. (1) Newton's step is completed to fourth order by the inverse
//! series (the universal variable gives F'' and F''' for free), so a warm or near-circular
//! start converges in one step. (2) The Stumpff functions' `sin`/`cos` are carried along the
//! iteration and from a warm start by the angle-addition series ([`Trig`]) instead of a libm
//! `sin_cos` per evaluation. (3) The pull-back's backward flow is not a second (dual-number)
//! flow: `tangent_back` differentiates the backward arc in closed form from the forward
//! flow's values. On j2-exp@orbit these took a chained inspiral from 48 to 31 ms (one core,
//! same machine), the end phase equal to 8e-13 rad.

use crate::error::{Error, Result};
use crate::physics::real::{lift, val, Dual, Real};
use nalgebra::Matrix4;

/// Stumpff functions `(c2(z), c3(z))`, series for small |z|.
#[inline]
pub fn stumpff<T: Real>(z: T) -> (T, T) {
    let zr = val(z);
    if zr.abs() < 0.5 {
        // c2 = sum (-z)^k/(2k+2)!, c3 = sum (-z)^k/(2k+3)!, Horner from the last term that
        // matters: |z|^k/(2k+2)! < 1e-18
        let az = zr.abs();
        let mut kmax = 1;
        let mut zk = az;
        while kmax < 10 && INV_FACT[2 * kmax + 2] * zk > 1e-18 {
            kmax += 1;
            zk *= az;
        }
        let mut c2 = T::zero();
        let mut c3 = T::zero();
        for k in (0..=kmax).rev() {
            c2 = c2 * (-z) + INV_FACT[2 * k + 2];
            c3 = c3 * (-z) + INV_FACT[2 * k + 3];
        }
        (c2, c3)
    } else if zr > 0.0 {
        let s = z.sqrt();
        let (sn, cs) = s.sin_cos();
        ((-cs + 1.0) / z, (s - sn) / (z * s))
    } else {
        let s = (-z).sqrt();
        let ch = s.cosh();
        let sh = s.sinh();
        ((-ch + 1.0) / z, (sh - s) / ((-z) * s))
    }
}

const fn fact_table() -> [f64; 24] {
    let mut t = [1.0; 24];
    let mut i = 1;
    while i < 24 {
        t[i] = t[i - 1] * i as f64;
        i += 1;
    }
    t
}
const FACT: [f64; 24] = fact_table();
/// `1 / n!`, each the correctly rounded quotient a run-time division would give.
const INV_FACT: [f64; 24] = {
    let mut t = [1.0; 24];
    let mut i = 0;
    while i < 24 {
        t[i] = 1.0 / FACT[i];
        i += 1;
    }
    t
};

/// Universal Kepler function `F(chi)` and its derivative `F'(chi) = r(chi)`.
#[inline]
fn kepler_fn<T: Real>(chi: T, r0: T, sigma0: T, alpha: T, h: T) -> (T, T) {
    let z = alpha * (chi * chi);
    let (c2, c3) = stumpff(z);
    kepler_at(chi, z, c2, c3, r0, sigma0, alpha, h)
}

/// `(F(chi), F'(chi))` from the Stumpff functions at `z = alpha chi^2`.
#[inline]
#[allow(clippy::too_many_arguments)]
fn kepler_at<T: Real>(chi: T, z: T, c2: T, c3: T, r0: T, sigma0: T, alpha: T, h: T) -> (T, T) {
    let chi2 = chi * chi;
    let f = sigma0 * chi2 * c2 + (-(alpha * r0) + 1.0) * chi2 * chi * c3 + r0 * chi - h;
    let fp = sigma0 * chi * (-(z * c3) + 1.0) + (-(alpha * r0) + 1.0) * chi2 * c2 + r0;
    (f, fp)
}

/// `sin` and `cos` of the Stumpff angle `sqrt(z)` (elliptic branch, `z >= 0.5`) at the
/// last point of a Newton iteration, carried to the next point by the angle-addition series
/// instead of a fresh `sin_cos`: Newton's steps are small (from a warm start, 1e-5 of chi and
/// below), and a libm `sin_cos` was a quarter of a map's time.
#[derive(Clone, Copy, Debug)]
pub struct Trig {
    /// The angle `sqrt(alpha chi^2)`.
    pub s: f64,
    pub sn: f64,
    pub cs: f64,
    /// Rotations since the last fresh `sin_cos` (each adds about an ulp of rounding).
    hops: u8,
}

/// Largest angle step taken by the series; beyond it, a fresh `sin_cos`. The first omitted
/// terms are `d^9 / 9!` and `d^10 / 10!`: below 3e-24 here, far below an ulp of `sin`.
const ROTATE_MAX: f64 = 1e-2;
/// Most rotations before a fresh `sin_cos`: each adds about an ulp, so the carried values stay
/// within a few ulp of libm's.
const MAX_HOPS: u8 = 6;

impl Trig {
    #[inline]
    fn at(s: f64) -> Trig {
        let (sn, cs) = s.sin_cos();
        Trig { s, sn, cs, hops: 0 }
    }

    /// `(c2(z), c3(z))` for `z = s^2`, in one division: `1 / (z s) = s / z^2`.
    #[inline]
    fn stumpff<T: Real>(&self, z: T) -> (T, T) {
        let s = T::from(self.s);
        let iz = z.recip();
        (
            (-T::from(self.cs) + 1.0) * iz,
            (s - T::from(self.sn)) * (s * iz * iz),
        )
    }

    /// The same at angle `s`: rotated by `s - self.s` when that is small, else afresh.
    #[inline]
    fn moved(self, s: f64) -> Trig {
        let d = s - self.s;
        if d == 0.0 {
            return self;
        }
        if d.abs() >= ROTATE_MAX || self.hops >= MAX_HOPS {
            return Trig::at(s);
        }
        let d2 = d * d;
        // sin d and 1 - cos d by their Taylor series through d^7 and d^8, the divisions by the
        // factorial ratios as products with their reciprocals (a division's latency is about
        // four products'). The terms are below 2e-5 of the leading 1 (|d| < ROTATE_MAX), so
        // the reciprocal's rounding moves them by < 4e-21, under 2e-5 of an ulp of the sums
        // they enter: a last bit of a sum can flip with that chance at the largest step, 1e-10
        // at a warm solve's typical 1e-5. The chained end states of seven J2 arms (j2-exp,
        // j2-exp1 at T_isco and one orbit, j2-omega2, picard2+proj, exp+proj) are bit-equal.
        const I6: f64 = 1.0 / 6.0;
        const I20: f64 = 1.0 / 20.0;
        const I42: f64 = 1.0 / 42.0;
        const I12: f64 = 1.0 / 12.0;
        const I30: f64 = 1.0 / 30.0;
        const I56: f64 = 1.0 / 56.0;
        let sd = d * (1.0 - d2 * I6 * (1.0 - d2 * I20 * (1.0 - d2 * I42)));
        let cm = d2 * 0.5 * (1.0 - d2 * I12 * (1.0 - d2 * I30 * (1.0 - d2 * I56)));
        Trig {
            s,
            sn: self.sn - self.sn * cm + self.cs * sd,
            cs: self.cs - self.cs * cm - self.sn * sd,
            hops: self.hops + 1,
        }
    }
}

/// [`stumpff`] in `f64`, its trigonometric branch through a carried [`Trig`] (updated in
/// place; `None` off that branch).
#[inline]
fn stumpff_carried(z: f64, trig: &mut Option<Trig>) -> (f64, f64) {
    if z < 0.5 {
        *trig = None;
        return stumpff(z);
    }
    let s = z.sqrt();
    let t = match *trig {
        Some(t) => t.moved(s),
        None => Trig::at(s),
    };
    *trig = Some(t);
    t.stumpff(z)
}

/// [`kepler_fn`] in `f64` with the Stumpff angle's trig carried; also returns `(z, c2, c3)`.
#[inline]
fn kepler_fn_carried(
    chi: f64,
    r0: f64,
    sigma0: f64,
    alpha: f64,
    h: f64,
    trig: &mut Option<Trig>,
) -> (f64, f64, [f64; 3]) {
    let z = alpha * (chi * chi);
    let (c2, c3) = stumpff_carried(z, trig);
    let (f, fp) = kepler_at(chi, z, c2, c3, r0, sigma0, alpha, h);
    (f, fp, [z, c2, c3])
}

/// A warm start for the scalar solve: a nearby solve's chi, the trig of its Stumpff angle
/// when it had one, and the mean-motion part `h alpha` of that solve (NaN: unknown).
///
/// A solve from a nearby state starts from `chi + (h alpha - mean)`: the nearby chi with its
/// mean-motion part (chi = h alpha on a circle) moved to the new state's, so that only the
/// eccentric remainder is carried over. The states a J2 window solves from are a generator
/// apart (|V| ~ 1e-3 over an orbit, mostly in alpha): from the bare chi, 70% of those solves
/// took a second Newton step; from the corrected one, none does (j2-exp@orbit over 0.9
/// t_coal: 36,432 warm solves, each done in one fourth-order step).
#[derive(Clone, Copy, Debug)]
pub struct Warm {
    pub chi: f64,
    pub trig: Option<Trig>,
    pub mean: f64,
}

impl Warm {
    /// A warm start from a chi alone.
    pub fn chi(chi: f64) -> Warm {
        Warm {
            chi,
            trig: None,
            mean: f64::NAN,
        }
    }
}

/// Solve the universal Kepler equation for `chi` in `f64` from an optional warm start; also returns the trig of the Stumpff angle at the
/// solution (when on the trigonometric branch), for the flow's evaluation and the next warm
/// start.
fn solve_chi_warm(r0: f64, sigma0: f64, alpha: f64, h: f64, guess: Option<Warm>) -> Result<Warm> {
    if h == 0.0 {
        return Ok(Warm::chi(0.0));
    }
    // initial guess: a nearby solve's chi if given, else mean motion for ellipses, else the
    // near-parabolic guess
    let mut chi = if alpha > 0.0 { h * alpha } else { h / r0 };
    let mut trig = None;
    if let Some(g) = guess.filter(|g| g.chi.is_finite() && g.chi.signum() == h.signum()) {
        chi = g.chi;
        trig = g.trig;
        let moved = g.chi + (h * alpha - g.mean);
        if moved.is_finite() && moved.signum() == h.signum() {
            chi = moved;
        }
    } else if alpha > 0.0 {
        // reduce whole periods: chi advances by 2 pi / sqrt(alpha) per period
        let period = 2.0 * std::f64::consts::PI / (alpha * alpha.sqrt());
        let n = (h / period).trunc();
        chi = n * 2.0 * std::f64::consts::PI / alpha.sqrt() + (h - n * period) * alpha;
    }
    let mut prev = f64::INFINITY;
    let beta = 1.0 - alpha * r0;
    for it in 0..80 {
        #[cfg(test)]
        tests::STEPS.with(|n| n.set(n.get() + 1));
        let (f, fp, [z, c2, c3]) = kepler_fn_carried(chi, r0, sigma0, alpha, h, &mut trig);
        let mut fourth = false;
        let step = if it < 30 {
            // Newton's step d0 = f / F', completed to fourth order by the inverse series
            // d = d0 (1 + a d0 + (2 a^2 - b) d0^2), a = F''/2F', b = F'''/6F', with
            // F'' = sigma(chi) and F''' = 1 - alpha F' (the universal variable's identities).
            // Where every scaled size q of the step (|d0/chi|, |a d0|, sqrt|b| |d0|, sqrt
            // |alpha| |d0|) is below 3e-5, the neglected terms are of order 10 q^4 |chi| <
            // 1e-17 |chi|: a warm or near-circular solve is done in one step.
            let inv = fp.recip();
            let d0 = f * inv;
            let fpp = sigma0 * (1.0 - z * c2) + beta * chi * (1.0 - z * c3);
            let a = 0.5 * fpp * inv;
            let b = (1.0 - alpha * fp) * inv * (1.0 / 6.0);
            let d2 = d0 * d0;
            const Q2: f64 = 9e-10;
            fourth = d2 <= Q2 * chi * chi
                && a * a * d2 <= Q2
                && (b * d2).abs() <= Q2
                && (alpha * d2).abs() <= Q2;
            if fourth {
                d0 * (1.0 + a * d0 + (2.0 * a * a - b) * d2)
            } else {
                d0
            }
        } else {
            // Laguerre–Conway step (n = 5), globally convergent for ellipses
            let fpp = sigma0 * (1.0 - z * c2) + (1.0 - alpha * r0) * chi * (1.0 - z * c3);
            let n = 5.0;
            let disc = ((n - 1.0) * (n - 1.0) * fp * fp - n * (n - 1.0) * f * fpp)
                .abs()
                .sqrt();
            n * f / (fp + fp.signum() * disc)
        };
        chi -= step;
        if !chi.is_finite() {
            break;
        }
        // Newton converges quadratically: once the step is below 1e-9 |chi| the next one
        // would be below rounding; also stop if it stalls at rounding level
        let (st, ac) = (step.abs(), chi.abs().max(1e-300));
        if fourth
            || (it < 30 && st <= 1e-9 * ac)
            || st <= 4.0 * f64::EPSILON * ac
            || (st >= prev && st <= 1e-12 * ac)
        {
            // the trig at the solution (the angle exactly as the flow's evaluation forms it)
            let z = alpha * (chi * chi);
            let trig = match trig {
                Some(t) if z >= 0.5 => Some(t.moved(z.sqrt())),
                _ => None,
            };
            return Ok(Warm {
                chi,
                trig,
                mean: h * alpha,
            });
        }
        prev = step.abs();
    }
    let (f, _) = kepler_fn(chi, r0, sigma0, alpha, h);
    Err(Error::Kepler {
        t: None,
        h,
        r0,
        alpha,
        residual: f,
    })
}

/// Kepler flow `PhiK_h(z)` (mu = 1) for any scalar type.
pub fn flow<T: Real>(z: &[T; 4], h: T) -> Result<[T; 4]> {
    Ok(flow_chi(z, h)?.0)
}

/// Kepler flow and the converged universal anomaly `chi` of the solve.
pub fn flow_chi<T: Real>(z: &[T; 4], h: T) -> Result<([T; 4], f64)> {
    flow_chi_from(z, h, None)
}

/// [`flow_chi`] with Newton started from `guess` (the chi of a nearby solve), if given.
pub fn flow_chi_from<T: Real>(z: &[T; 4], h: T, guess: Option<f64>) -> Result<([T; 4], f64)> {
    let (w, warm) = flow_warm(z, h, guess.map(Warm::chi))?;
    Ok((w, warm.chi))
}

/// [`flow_chi_from`] from a [`Warm`] start; returns the solve's own, for the next.
pub fn flow_warm<T: Real>(z: &[T; 4], h: T, guess: Option<Warm>) -> Result<([T; 4], Warm)> {
    let el = Elements::of(z);
    let warm = solve_chi_warm(val(el.r0), val(el.sigma0), val(el.alpha), val(h), guess)?;
    Ok((eval_flow_parts(z, h, warm.chi, warm.trig, &el).w, warm))
}

/// Kepler flow when the universal anomaly is already known in `f64` (e.g. `-chi` of the
/// forward solve for the backward flow): no scalar solve, only the polish in `T`.
#[inline]
pub fn flow_known_chi<T: Real>(z: &[T; 4], h: T, chi: f64) -> [T; 4] {
    eval_flow_parts(z, h, chi, None, &Elements::of(z)).w
}

/// A start state's universal-variable elements `r0`, `sigma0 = x.v`, `alpha = 2/r0 - v^2`
/// (and `1/r0`), shared by every flow from that state (the nodes of a window).
#[derive(Clone, Copy, Debug)]
pub struct Elements<T> {
    r0: T,
    inv_r0: T,
    sigma0: T,
    alpha: T,
}

impl<T: Real> Elements<T> {
    #[inline]
    pub fn of(z: &[T; 4]) -> Self {
        let r0 = (z[0] * z[0] + z[1] * z[1]).sqrt();
        let inv_r0 = r0.recip();
        let sigma0 = z[0] * z[2] + z[1] * z[3]; // r0 vr0 / sqrt(mu)
        let v2 = z[2] * z[2] + z[3] * z[3];
        Elements {
            r0,
            inv_r0,
            sigma0,
            alpha: inv_r0 * 2.0 - v2,
        }
    }
}

/// One flow's endpoint with the values its tangent needs: the polished anomaly, the Stumpff
/// argument and functions, and the end radius.
struct Flowed<T> {
    w: [T; 4],
    chi: T,
    zz: T,
    c2: T,
    c3: T,
    r: T,
    inv_r: T,
}

/// The flow from the solved anomaly. In `f64` on the trigonometric branch, the Stumpff
/// functions come from the solve's carried trig at this very angle (no second `sin_cos`).
#[inline]
fn eval_flow_parts<T: Real>(
    z: &[T; 4],
    h: T,
    chi_f: f64,
    trig: Option<Trig>,
    el: &Elements<T>,
) -> Flowed<T> {
    let Elements {
        r0,
        inv_r0,
        sigma0,
        alpha,
    } = *el;
    let mut chi = T::from(chi_f);
    // Newton polish in T: exact derivatives of chi by the implicit function theorem
    for _ in 0..T::NDERIV {
        let (f, fp) = kepler_fn(chi, r0, sigma0, alpha, h);
        chi -= f / fp;
    }
    let chi2 = chi * chi;
    let zz = alpha * chi2;
    let (c2, c3) = match trig {
        Some(t) if T::NDERIV == 0 && val(zz) >= 0.5 && val(zz).sqrt() == t.s => t.stumpff(zz),
        _ => stumpff(zz),
    };
    let f = -(chi2 * c2 * inv_r0) + 1.0;
    let g = h - chi2 * chi * c3;
    let nx = f * z[0] + g * z[2];
    let ny = f * z[1] + g * z[3];
    let r = (nx * nx + ny * ny).sqrt();
    let inv_r = r.recip();
    let fdot = chi * (zz * c3 - 1.0) * (inv_r * inv_r0);
    let gdot = -(chi2 * c2 * inv_r) + 1.0;
    Flowed {
        w: [nx, ny, fdot * z[0] + gdot * z[2], fdot * z[1] + gdot * z[3]],
        chi,
        zz,
        c2,
        c3,
        r,
        inv_r,
    }
}

/// Derivatives `(c2'(z), c3'(z))` of the Stumpff functions, from their values: the
/// identities `c2' = (1 - z c3 - 2 c2) / 2z`, `c3' = (c2 - 3 c3) / 2z`, and the series
/// `c2' = -sum (j+1) (-z)^j / (2j+4)!`, `c3' = -sum (j+1) (-z)^j / (2j+5)!` below |z| = 0.5
/// (where the identities cancel; 10 terms leave below 1e-24).
#[inline]
fn stumpff_prime<T: Real>(z: T, c2: T, c3: T) -> (T, T) {
    if val(z).abs() < 0.5 {
        let mut d2 = T::zero();
        let mut d3 = T::zero();
        for j in (0..=9usize).rev() {
            d2 = d2 * (-z) - (j + 1) as f64 * INV_FACT[2 * j + 4];
            d3 = d3 * (-z) - (j + 1) as f64 * INV_FACT[2 * j + 5];
        }
        (d2, d3)
    } else {
        let i2z = (z * 2.0).recip();
        ((-(z * c3) - c2 * 2.0 + 1.0) * i2z, (c2 - c3 * 3.0) * i2z)
    }
}

/// The pull-back `DPhiK_{-s}(w) d` of a tangent vector `d` at `w = PhiK_s(z)` to `z`, in closed
/// form from the forward flow's values (the backward arc has anomaly `-chi`, the same
/// Stumpff argument, and ends at `z`): the chain rule through the elements, the anomaly (by
/// the implicit function theorem, `dchi = -dF / r`), the Stumpff functions and the
/// Lagrange coefficients. Replaces a dual-number backward flow (its second scalar solve's
/// polish and two Stumpff evaluations); equal to it to rounding (tested).
#[inline]
fn tangent_back<T: Real>(z: &[T; 4], fl: &Flowed<T>, s: T, el: &Elements<T>, d: &[T; 4]) -> [T; 4] {
    let w = &fl.w;
    let (x0, y0, vx0, vy0) = (w[0], w[1], w[2], w[3]);
    let (p0, p1, q0, q1) = (d[0], d[1], d[2], d[3]);
    // the backward arc starts at radius |w| and ends at z, radius r0
    let (rb, irb) = (fl.r, fl.inv_r);
    let ire = el.inv_r0;
    let alpha = el.alpha;
    let sigb = x0 * vx0 + y0 * vy0;
    let beta = -(alpha * rb) + 1.0;
    let chi = -fl.chi;
    let chi2 = chi * chi;
    let chi3 = chi2 * chi;
    let (zz, c2, c3) = (fl.zz, fl.c2, fl.c3);
    let (c2p, c3p) = stumpff_prime(zz, c2, c3);
    // the elements' variations
    let drb = (x0 * p0 + y0 * p1) * irb;
    let dsig = p0 * vx0 + p1 * vy0 + x0 * q0 + y0 * q1;
    let dalpha = -(drb * irb * irb) * 2.0 - (vx0 * q0 + vy0 * q1) * 2.0;
    let dbeta = -(dalpha * rb + alpha * drb);
    // the anomaly's: F(chi) = sig chi^2 c2 + beta chi^3 c3 + r chi - tau at fixed tau, and
    // F'(chi) is the end radius
    let dz_a = dalpha * chi2;
    let df = dsig * chi2 * c2
        + sigb * chi2 * c2p * dz_a
        + dbeta * chi3 * c3
        + beta * chi3 * c3p * dz_a
        + drb * chi;
    let dchi = -(df * ire);
    let dz = dz_a + alpha * chi * dchi * 2.0;
    let dc2 = c2p * dz;
    let dc3 = c3p * dz;
    // Lagrange coefficients of the backward arc and their variations
    let f = -(chi2 * c2 * irb) + 1.0;
    let g = -s - chi3 * c3;
    let dfl = -((chi * dchi * c2 * 2.0 + chi2 * dc2) * irb) + chi2 * c2 * drb * irb * irb;
    let dg = -(chi2 * dchi * c3 * 3.0 + chi3 * dc3);
    let dx = dfl * x0 + f * p0 + dg * vx0 + g * q0;
    let dy = dfl * y0 + f * p1 + dg * vy0 + g * q1;
    // the end point is z itself
    let dr = (z[0] * dx + z[1] * dy) * ire;
    let fdot = chi * (zz * c3 - 1.0) * (ire * irb);
    let gdot = -(chi2 * c2 * ire) + 1.0;
    let dfdot = (dchi * (zz * c3 - 1.0) + chi * (dz * c3 + zz * dc3)) * (ire * irb)
        - fdot * (dr * ire + drb * irb);
    let dgdot = -((chi * dchi * c2 * 2.0 + chi2 * dc2) * ire) + chi2 * c2 * dr * ire * ire;
    [
        dx,
        dy,
        dfdot * x0 + fdot * p0 + dgdot * vx0 + gdot * q0,
        dfdot * y0 + fdot * p1 + dgdot * vy0 + gdot * q1,
    ]
}

/// Kepler flow of an `f64` state.
#[inline]
pub fn flow_f64(z: &[f64; 4], h: f64) -> Result<[f64; 4]> {
    flow(z, h)
}

/// Directional derivative of the flow: `(PhiK_h(z), DPhiK_h(z) v)`.
pub fn flow_dir<T: Real>(z: &[T; 4], v: &[T; 4], h: T) -> Result<([T; 4], [T; 4])> {
    let zd = dual_state(z, v);
    let out = flow(&zd, Dual::from_re(h))?;
    Ok(split(&out))
}

#[inline]
fn dual_state<T: Real>(z: &[T; 4], v: &[T; 4]) -> [Dual<T>; 4] {
    [
        Dual::new(z[0], v[0]),
        Dual::new(z[1], v[1]),
        Dual::new(z[2], v[2]),
        Dual::new(z[3], v[3]),
    ]
}

#[inline]
fn split<T: Real>(out: &[Dual<T>; 4]) -> ([T; 4], [T; 4]) {
    (
        [out[0].re, out[1].re, out[2].re, out[3].re],
        [out[0].eps, out[1].eps, out[2].eps, out[3].eps],
    )
}

/// Pull-back of a vector field to `z` along the Kepler flow:
/// `M(s; z)^-1 F(PhiK_s(z)) = DPhiK_{-s}(w) F(w)` with `w = PhiK_s(z)`.
/// One scalar solve: the backward tangent is `tangent_back`, in closed form from the
/// forward flow's values. Returns `(w, pulled-back vector)`.
#[inline]
pub fn pullback<T: Real>(
    z: &[T; 4],
    s: T,
    field: impl Fn(&[T; 4]) -> [T; 4],
) -> Result<([T; 4], [T; 4])> {
    let (w, v, _) = pullback_warm(z, s, None, field)?;
    Ok((w, v))
}

/// [`pullback`] from a [`Warm`] start; returns the solve's own. One scalar solve: the
/// backward tangent is `tangent_back`, in closed form from the forward flow.
#[inline]
pub fn pullback_warm<T: Real>(
    z: &[T; 4],
    s: T,
    guess: Option<Warm>,
    field: impl Fn(&[T; 4]) -> [T; 4],
) -> Result<([T; 4], [T; 4], Warm)> {
    pullback_with(z, &Elements::of(z), s, guess, field)
}

/// [`pullback_warm`] with the start's elements given (computed once for all the nodes of a
/// window).
#[inline]
pub fn pullback_with<T: Real>(
    z: &[T; 4],
    el: &Elements<T>,
    s: T,
    guess: Option<Warm>,
    field: impl Fn(&[T; 4]) -> [T; 4],
) -> Result<([T; 4], [T; 4], Warm)> {
    let warm = solve_chi_warm(val(el.r0), val(el.sigma0), val(el.alpha), val(s), guess)?;
    let fl = eval_flow_parts(z, s, warm.chi, warm.trig, el);
    let fw = field(&fl.w);
    let v = tangent_back(z, &fl, s, el, &fw);
    Ok((fl.w, v, warm))
}

/// `DPhiK_{-s}(w) v` for `w = PhiK_s(z)` reached by a solve with universal anomaly `chi`:
/// a tangent vector at the end of a window carried back to its start (no scalar solve).
#[inline]
pub fn pull_back_known<T: Real>(w: &[T; 4], v: &[T; 4], s: T, chi: f64) -> [T; 4] {
    let back = flow_known_chi(&dual_state(w, v), Dual::from_re(-s), -chi);
    split(&back).1
}

/// The 4x4 Jacobian `M(h; z) = dPhiK_h(z)/dz` by forward-mode AD, with the endpoint.
pub fn jacobian(z: &[f64; 4], h: f64) -> Result<([f64; 4], Matrix4<f64>)> {
    use crate::physics::real::DualSVec64;
    let mut zd: [DualSVec64<4>; 4] = lift(z);
    for (i, zi) in zd.iter_mut().enumerate() {
        *zi = zi.derivative(i);
    }
    let out = flow(&zd, DualSVec64::<4>::from(h))?;
    let mut m = Matrix4::zeros();
    let mut w = [0.0; 4];
    for i in 0..4 {
        w[i] = out[i].re;
        let d = out[i]
            .eps
            .unwrap_generic(nalgebra::Const::<4>, nalgebra::Const::<1>);
        for j in 0..4 {
            m[(i, j)] = d[j];
        }
    }
    Ok((w, m))
}

/// The symplectic form `J = [[0, I], [-I, 0]]`.
pub fn symplectic_j() -> Matrix4<f64> {
    let mut j = Matrix4::zeros();
    j[(0, 2)] = 1.0;
    j[(1, 3)] = 1.0;
    j[(2, 0)] = -1.0;
    j[(3, 1)] = -1.0;
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::system::{ang_mom, energy};

    thread_local! {
        /// Newton steps taken by this thread's solves.
        pub(super) static STEPS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }

    /// Warm starts as a J2 window takes them: each node's solve (offsets over one orbit)
    /// from the previous stage's, the states a generator apart (|dz| ~ 1e-3, as the RK4
    /// stages of one orbit's chi1, which moves the energy and keeps the shape). With the
    /// mean-motion part moved, every warm solve is one Newton step; from the bare chi most
    /// take two; and either start gives the cold solve's chi to rounding. On an eccentric
    /// orbit the moved start is no worse than the bare one.
    #[test]
    fn moved_warm_starts_take_one_newton_step() {
        for (z, e) in [
            ([1.0, 0.0, -3.2e-5, 1.0], "quasi-circular"),
            ([0.7, 0.4, 0.3, 0.9], "eccentric"),
        ] {
            // a secular generator (a drag's or radiation reaction's over an orbit): the orbit
            // moved to a radius 1e-3 smaller, its shape kept
            let (q, u) = (1.0 - 1e-3, (1.0f64 - 1e-3).powf(-0.5));
            let dz = [
                (q - 1.0) * z[0],
                (q - 1.0) * z[1],
                (u - 1.0) * z[2],
                (u - 1.0) * z[3],
            ];
            let z2 = [z[0] + dz[0], z[1] + dz[1], z[2] + dz[2], z[3] + dz[3]];
            let (el, el2) = (Elements::of(&z), Elements::of(&z2));
            let period = crate::physics::system::period_of_energy(energy(&z)).unwrap();
            let steps = |f: &dyn Fn() -> Warm| {
                STEPS.with(|n| n.set(0));
                let w = f();
                (w, STEPS.with(|n| n.get()))
            };
            let (mut moved, mut bare) = (0, 0);
            let nodes = 16;
            for k in 0..nodes {
                let h = period * (k as f64 + 0.5) / nodes as f64;
                let w1 = solve_chi_warm(el.r0, el.sigma0, el.alpha, h, None).unwrap();
                let (cold, _) =
                    steps(&|| solve_chi_warm(el2.r0, el2.sigma0, el2.alpha, h, None).unwrap());
                let (wm, nm) =
                    steps(&|| solve_chi_warm(el2.r0, el2.sigma0, el2.alpha, h, Some(w1)).unwrap());
                let bare_start = Warm {
                    chi: w1.chi,
                    trig: w1.trig,
                    mean: f64::NAN,
                };
                let (wb, nb) = steps(&|| {
                    solve_chi_warm(el2.r0, el2.sigma0, el2.alpha, h, Some(bare_start)).unwrap()
                });
                for (w, what) in [(wm, "moved"), (wb, "bare")] {
                    assert!(
                        (w.chi - cold.chi).abs() <= 8.0 * f64::EPSILON * cold.chi.abs(),
                        "{e} node {k}: {what} chi {} vs cold {}",
                        w.chi,
                        cold.chi
                    );
                }
                moved += nm;
                bare += nb;
                if e == "quasi-circular" {
                    assert_eq!(nm, 1, "node {k}: the moved start took {nm} steps");
                }
            }
            assert!(moved <= bare, "{e}: {moved} steps moved, {bare} bare");
            if e == "quasi-circular" {
                assert!(bare >= nodes * 3 / 2, "bare starts took only {bare} steps");
            }
            eprintln!("{e}: {moved} Newton steps from moved starts, {bare} from bare ones over {nodes} nodes");
        }
    }

    fn states() -> Vec<[f64; 4]> {
        vec![
            [1.0, 0.0, -3.2e-5, 1.0], // the paper's z0 (near-circular)
            [0.7, 0.4, 0.3, 0.9],     // eccentric
            [1.0, 0.0, 0.0, 1.3],     // e = 0.69
            [1.0, 0.0, 0.2, 1.5],     // hyperbolic
        ]
    }

    #[test]
    fn conserves_energy_and_angular_momentum_and_reverses() {
        for z in states() {
            for h in [0.09, 1.0, -2.5, std::f64::consts::TAU, 25.0, 80.0] {
                let w = flow_f64(&z, h).unwrap();
                let de = (energy(&w) - energy(&z)).abs();
                let dl = (ang_mom(&w) - ang_mom(&z)).abs();
                assert!(
                    de < 1e-13 && dl < 1e-13,
                    "z={z:?} h={h} dE={de:e} dL={dl:e}"
                );
                let back = flow_f64(&w, -h).unwrap();
                for i in 0..4 {
                    assert!(
                        (back[i] - z[i]).abs() < 1e-11,
                        "reversibility z={z:?} h={h}: {back:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences_and_is_symplectic() {
        let j = symplectic_j();
        for z in states() {
            for h in [0.09, 3.0, -7.0, 40.0] {
                let (_, m) = jacobian(&z, h).unwrap();
                // symplecticity: M^T J M = J
                let err = (m.transpose() * j * m - j).abs().max();
                assert!(
                    err < 1e-9 * (1.0 + m.abs().max().powi(2)),
                    "symplectic err {err:e} h={h}"
                );
                for k in 0..4 {
                    let d = 1e-6;
                    let mut zp = z;
                    zp[k] += d;
                    let mut zm = z;
                    zm[k] -= d;
                    let fp = flow_f64(&zp, h).unwrap();
                    let fm = flow_f64(&zm, h).unwrap();
                    for i in 0..4 {
                        let fd = (fp[i] - fm[i]) / (2.0 * d);
                        let tol = 1e-6 * (1.0 + m.abs().max());
                        assert!(
                            (fd - m[(i, k)]).abs() < tol,
                            "J[{i},{k}] fd {fd} ad {} h={h}",
                            m[(i, k)]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn composes_over_many_orbits() {
        // PhiK_{a+b} = PhiK_a o PhiK_b, here 100 orbits in one call vs 100 calls
        let z = [0.7, 0.4, 0.3, 0.9];
        let e: f64 = energy(&z);
        let t = 2.0 * std::f64::consts::PI * (-0.5 / e).powf(1.5);
        let one = flow_f64(&z, 100.0 * t + 0.3).unwrap();
        let mut w = z;
        for _ in 0..100 {
            w = flow_f64(&w, t).unwrap();
        }
        w = flow_f64(&w, 0.3).unwrap();
        for i in 0..4 {
            assert!((one[i] - w[i]).abs() < 1e-10, "{one:?} vs {w:?}");
        }
    }
}

#[cfg(test)]
mod pullback_tests {
    use super::*;
    use crate::physics::real::{Dual64, DualNum};

    /// The pull-back by a dual-number backward flow (the closed form's reference).
    fn pullback_by_duals<T: Real>(
        z: &[T; 4],
        s: T,
        field: impl Fn(&[T; 4]) -> [T; 4],
    ) -> ([T; 4], [T; 4]) {
        let (w, chi) = flow_chi(z, s).unwrap();
        let fw = field(&w);
        let back = flow_known_chi(&dual_state(&w, &fw), Dual::from_re(-s), -chi);
        (w, split(&back).1)
    }

    /// The closed-form tangent equals the dual backward flow to rounding, on near-circular,
    /// eccentric and hyperbolic states, short (series branch of the Stumpff derivatives) and
    /// multi-orbit arcs, forward and backward, with a field that has a position part too;
    /// and the derivative of the pull-back in a dual direction (what Omega2 takes) agrees.
    #[test]
    fn closed_form_tangent_matches_the_dual_backward_flow() {
        let states = [
            [1.0, 0.0, -3.2e-5, 1.0],
            [0.9, 0.2, -0.1, 1.05],
            [0.7, 0.4, 0.3, 0.9],
            [1.0, 0.0, 0.2, 1.5],
            [100.0, 0.0, -3.2e-5, 0.1],
        ];
        let field = |w: &[f64; 4]| [2e-5 * w[1], -1e-5, 1e-3 * w[2] + 2e-4, -3e-4 * w[0]];
        let mut worst: f64 = 0.0;
        for z in states {
            // arcs in units of the orbit's period (of r^1.5 for the hyperbolic state)
            let e = crate::physics::system::energy(&z);
            let unit =
                2.0 * std::f64::consts::PI * if e < 0.0 { (-0.5 / e).powf(1.5) } else { 1.0 };
            for k in [1e-4, 1e-2, 0.1, 0.5, 1.0, -1.3, 3.0] {
                let s = k * unit;
                let (w0, v0) = pullback_by_duals(&z, s, field);
                let (w1, v1) = pullback(&z, s, field).unwrap();
                let scale = 1.0 + v0.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                for i in 0..4 {
                    let e = (v1[i] - v0[i]).abs() / scale;
                    worst = worst.max(e);
                    // rounding of two computations whose condition grows with the arc (about
                    // 6 pi per orbit): 4e-15 worst measured, 1e-12 allowed
                    assert!(e < 1e-12, "z={z:?} s={s}: {v1:?} vs {v0:?}");
                    assert!((w1[i] - w0[i]).abs() < 1e-12 * (1.0 + w0[i].abs()));
                }
            }
        }
        // nested duals: the directional derivative of A in w, both ways
        let z = [0.9, 0.2, -0.1, 1.05];
        let u = [1e-3, -2e-3, 5e-4, 1e-3];
        let zd: [Dual64; 4] = std::array::from_fn(|i| Dual64::new(z[i], u[i]));
        let fd = |w: &[Dual64; 4]| {
            let r = (w[0] * w[0] + w[1] * w[1]).sqrt();
            [
                Dual64::from(0.0),
                Dual64::from(0.0),
                w[2] * r.recip() * 1e-3,
                -w[3] * 2e-4,
            ]
        };
        for s in [0.3, 5.0] {
            let (_, a) = pullback_by_duals(&zd, Dual64::from(s), fd);
            let (_, b) = pullback(&zd, Dual64::from(s), fd).unwrap();
            for i in 0..4 {
                assert!((a[i].re - b[i].re).abs() < 1e-13, "{a:?} vs {b:?}");
                assert!(
                    (a[i].eps - b[i].eps).abs() < 1e-11 * (1.0 + a[i].eps.abs()),
                    "{a:?} vs {b:?}"
                );
            }
        }
        eprintln!("closed-form tangent against the dual backward flow: worst {worst:.2e}");
    }
    #[test]
    fn pullback_equals_inverse_jacobian_times_field() {
        let z = [0.9, 0.2, -0.1, 1.05];
        let field = |w: &[f64; 4]| [0.0, 0.0, 1e-3 * w[2] + 2e-4, -3e-4 * w[0]];
        for s in [0.05, 1.7, -4.0, 20.0] {
            let (w, m) = jacobian(&z, s).unwrap();
            let fw = nalgebra::Vector4::from(field(&w));
            let expect = m.try_inverse().unwrap() * fw;
            let (_, v) = pullback(&z, s, field).unwrap();
            for i in 0..4 {
                assert!(
                    (v[i] - expect[i]).abs() < 1e-11 * (1.0 + expect.abs().max()),
                    "s={s} {v:?} vs {expect:?}"
                );
            }
        }
    }
}
