//! Physical environment forces (SPEC 7): gas dynamical friction, accretion, type-I
//! migration torques and a disc edge, each an acceleration per unit reduced mass in the code
//! units of SPEC 1 (lengths in r0, velocities in sqrt(M/r0), so a circular orbit at r has
//! `|v| = r^-1/2`). They enter the truth as the optional `env` term of the force law
//! (`system::ForceLaw`), hidden from the vacuum model, and are written once over [`Real`]
//! so that forward-mode AD differentiates them exactly (in the state and the parameters).
//!
//! The density profile of every gas model is `rho(r) = r^-alpha`, evaluated as
//! `exp(-alpha ln r)` (the same expression as the power-law drag, so that `alpha` is
//! differentiable and the bits agree with the drag's at equal exponent).
//!
//! # Gas dynamical friction (Ostriker 1999, ApJ 513, 252)
//!
//! `a = -A rho(r) I(M) v / |v|^3`, Mach number `M = |v| / c_s`, with
//! - subsonic, `M < 1`: `I = 1/2 ln((1 + M)/(1 - M)) - M = atanh(M) - M`;
//! - supersonic, `M > 1`: `I = 1/2 ln(1 - M^-2) + ln Lambda` (Coulomb logarithm ln Lambda).
//!
//! The steady linear-theory formula diverges with opposite signs on the two sides of M = 1;
//! here I is linear in M across `[1 - delta, 1 + delta]` between the two branch values at the
//! band's ends (delta default [`DELTA_DEFAULT`] = 0.05), and clamped to `I >= 0` (a
//! supersonic branch with a small ln Lambda is negative just above the band).
//!
//! Numerics. The code evaluates `J(M) = I(M) / M^3`, so that `a = -(A / c_s^3) rho J(M) v`
//! needs no division by `|v|^3` (finite at v = 0, exact in the M -> 0 limit). Below
//! [`SERIES_BELOW`] = 1/2 the subsonic J is the series `sum_k M^(2k) / (2k + 3)` (Horner in
//! `M^2`, [`SERIES_TERMS`] = 26 terms; the first term dropped is `M^52 / 55 < 1e-17` of the
//! sum at M = 1/2), which is `atanh(M) - M` without its cancellation: the direct difference
//! loses `~3 eps / M^2` relative (7e-14 at M = 0.1, everything at M = 1e-6). At and above
//! 1/2 the direct form `atanh(M) - M` loses at most `~12 eps`. Both are ordinary [`Real`]
//! arithmetic, so the AD derivatives are the exact derivatives of what is computed. The
//! supersonic `ln(1 - M^-2)` is `ln_1p(-M^-2)`, accurate as M -> infinity.
//!
//! Limits (SPEC 7). Subsonic: `J -> 1/3 + M^2/5`, so `a -> -(A / (3 c_s^3)) r^-alpha v`, the
//! power law with `kappa = A / (3 c_s^3)`, `p = alpha` (relative deviation `3/5 M^2`).
//! Supersonic on a circular orbit (`|v|^-3 = r^(3/2)`): `a -> -A ln Lambda r^-(alpha - 3/2) v`,
//! the power law with `kappa = A ln Lambda`, `p = alpha - 3/2` (relative deviation
//! `-M^-2 / (2 ln Lambda)`).
//!
//! # Accretion
//!
//! Gas accreted at rest carries no momentum: `a = -(mdot/m) v`. Eddington-limited
//! (mdot/m = `rate`, constant): exactly the p = 0 drag. Bondi–Hoyle (`mdot/m = B rho |v|^-3`):
//! `a = -B r^-alpha |v|^-3 v`, on a circle the power law with `p = alpha - 3/2` (the
//! supersonic friction's scaling). The mass growth itself is not modelled.
//!
//! # Type-I migration torque (Tanaka, Takeuchi & Ward 2002, ApJ 565, 1257)
//!
//! A torque `Gamma ~ -C q^2 Sigma r^4 Omega^2 / h^2`, `Sigma ~ r^-beta`, `h ~ r^gamma`, is a
//! tangential acceleration `~ r^(-beta - 2 gamma)` on a circular orbit. Here
//! `a = -K r^-p |v| t_hat`, `t_hat = (-y, x) / r` the unit prograde tangent; K is signed:
//! K > 0 removes angular momentum (inward migration), K < 0 adds it (outward, an anti-drag).
//! Its energy rate is `-K r^-p |v| L / r`, on a circular orbit (`L = r |v|`, `|v| t_hat = v`)
//! `-K r^-p v^2`: the power law with `kappa = K` and `p`. From the disc exponents
//! ([`Environment::torque_disc`]): `a_t = K r^-(p + 1/2)` on a circle equals `r^-(beta + 2 gamma)`
//! for `p = beta + 2 gamma - 1/2`, with `K = C` (the constants `q^2 Sigma_0 / h_0^2` folded
//! into C).
//!
//! # Disc edge or gap
//!
//! A density-carrying medium ([`Medium`]: the power-law drag or Ostriker friction) times
//! `S(r) = 1/2 (1 + tanh((r - r_edge) / w))`, evaluated as the logistic `1 / (1 + e^-2u)`,
//! `u = (r - r_edge) / w`, in the form whose exponential never overflows (`e^2u / (1 + e^2u)`
//! for u < 0): relative-accurate deep inside the edge, and its AD derivative finite there.

use crate::error::{Error, Result};
use crate::physics::real::{c, val, Real};
use serde::{Deserialize, Serialize};

/// Default half-width of the regularised Mach-1 band of Ostriker friction.
pub const DELTA_DEFAULT: f64 = 0.05;
/// Below this Mach number the subsonic `I / M^3` is summed as its series.
pub const SERIES_BELOW: f64 = 0.5;
/// Terms of that series (see the module doc for the truncation bound).
pub const SERIES_TERMS: usize = 26;

/// Ostriker (1999) gas dynamical friction `a = -A r^-alpha I(M) v / |v|^3`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ostriker<T = f64> {
    /// Amplitude A (>= 0), the `4 pi G^2 m rho_0` of the medium in code units.
    pub a: T,
    /// Density power: `rho = r^-alpha`.
    pub alpha: T,
    /// Sound speed (> 0), in units of sqrt(M/r0).
    pub c_s: T,
    /// Coulomb logarithm ln Lambda (> 0) of the supersonic branch.
    pub ln_lambda: T,
    /// Half-width of the regularised band around M = 1, in (0, 1).
    pub delta: T,
}

/// A density-carrying medium that a disc edge can truncate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Medium<T = f64> {
    /// The power-law drag `-kappa r^-p v`.
    PowerLaw { kappa: T, p: T },
    /// Ostriker friction.
    Ostriker(Ostriker<T>),
}

/// A physical environment force (SPEC 7); see the module doc for each formula.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Environment<T = f64> {
    /// Ostriker gas dynamical friction.
    Ostriker(Ostriker<T>),
    /// Eddington-limited accretion `-rate v` (a p = 0 drag).
    Eddington { rate: T },
    /// Bondi–Hoyle accretion `-b r^-alpha |v|^-3 v`.
    Bondi { b: T, alpha: T },
    /// Type-I migration torque `-k r^-p |v| t_hat` (k signed).
    Torque { k: T, p: T },
    /// A medium switched off inside `r_edge` over a width `w`.
    Edge { inner: Medium<T>, r_edge: T, w: T },
}

/// `I(M) / M^3` of the subsonic branch, `(atanh M - M) / M^3` (series below
/// [`SERIES_BELOW`]).
#[inline]
fn j_sub<T: Real>(m: T) -> T {
    if val(m) < SERIES_BELOW {
        let m2 = m * m;
        let mut s = c::<T>(1.0 / (2.0 * (SERIES_TERMS - 1) as f64 + 3.0));
        for k in (0..SERIES_TERMS - 1).rev() {
            s = s * m2 + 1.0 / (2.0 * k as f64 + 3.0);
        }
        s
    } else {
        (m.atanh() - m) / (m * m * m)
    }
}

/// `I(M)` of the supersonic branch, `1/2 ln(1 - M^-2) + ln Lambda`.
#[inline]
fn i_sup<T: Real>(m: T, ln_lambda: T) -> T {
    (-(m * m).recip()).ln_1p() * 0.5 + ln_lambda
}

/// The regularised Ostriker factor over `M^3`, `J(M) = I(M) / M^3` (I clamped to >= 0).
pub fn mach_j<T: Real>(m: T, ln_lambda: T, delta: T) -> T {
    let one = c::<T>(1.0);
    let (lo, hi) = (one - delta, one + delta);
    let mv = val(m);
    let j = if mv < val(lo) {
        j_sub(m)
    } else if mv > val(hi) {
        i_sup(m, ln_lambda) / (m * m * m)
    } else {
        let i_lo = j_sub(lo) * lo * lo * lo;
        let i_hi = i_sup(hi, ln_lambda);
        let i = i_lo + (i_hi - i_lo) * (m - lo) / (delta * 2.0);
        i / (m * m * m)
    };
    if val(j) < 0.0 {
        T::zero()
    } else {
        j
    }
}

/// The regularised Ostriker factor `I(M)` (clamped to >= 0).
pub fn mach_i<T: Real>(m: T, ln_lambda: T, delta: T) -> T {
    mach_j(m, ln_lambda, delta) * m * m * m
}

/// The smoothed step `S(r) = 1/2 (1 + tanh((r - r_edge) / w))`, as an overflow-free logistic.
pub fn edge_step<T: Real>(r: T, r_edge: T, w: T) -> T {
    let u2 = (r - r_edge) / w * 2.0;
    if val(u2) >= 0.0 {
        ((-u2).exp() + 1.0).recip()
    } else {
        let e = u2.exp();
        e / (e + 1.0)
    }
}

impl<T: Real> Ostriker<T> {
    /// `-A r^-alpha J(M) / c_s^3`: the acceleration over v, at `ln r` and `|v|`.
    #[inline]
    fn coeff(&self, ln_r: T, speed: T) -> T {
        let m = speed / self.c_s;
        let cs3 = self.c_s * self.c_s * self.c_s;
        -(self.a * (-(self.alpha) * ln_r).exp() * mach_j(m, self.ln_lambda, self.delta) / cs3)
    }

    pub fn map<S: Real>(&self, f: impl Fn(T) -> S) -> Ostriker<S> {
        Ostriker {
            a: f(self.a),
            alpha: f(self.alpha),
            c_s: f(self.c_s),
            ln_lambda: f(self.ln_lambda),
            delta: f(self.delta),
        }
    }
}

impl Ostriker<f64> {
    /// The subsonic limit's power law `(kappa, p) = (A / (3 c_s^3), alpha)`.
    pub fn subsonic_limit(&self) -> (f64, f64) {
        (self.a / (3.0 * self.c_s.powi(3)), self.alpha)
    }
    /// The supersonic limit's power law on circular orbits, `(A ln Lambda, alpha - 3/2)`.
    pub fn supersonic_limit(&self) -> (f64, f64) {
        (self.a * self.ln_lambda, self.alpha - 1.5)
    }

    fn validate(&self, pre: &str) -> Result<()> {
        let bad = |n: &str, v: f64, why: &str| Err(Error::domain(&format!("{pre}{n}"), v, why));
        if !(self.a.is_finite() && self.a >= 0.0) {
            return bad("A", self.a, "must be finite and >= 0");
        }
        if !self.alpha.is_finite() {
            return bad("alpha", self.alpha, "must be finite");
        }
        if !(self.c_s.is_finite() && self.c_s > 0.0) {
            return bad("c_s", self.c_s, "the sound speed must be finite and > 0");
        }
        if !(self.ln_lambda.is_finite() && self.ln_lambda > 0.0) {
            return bad(
                "ln_lambda",
                self.ln_lambda,
                "the Coulomb logarithm must be finite and > 0",
            );
        }
        if !(self.delta > 0.0 && self.delta < 1.0) {
            return bad(
                "delta",
                self.delta,
                "the Mach-1 band half-width must lie in (0, 1)",
            );
        }
        Ok(())
    }
}

impl<T: Real> Medium<T> {
    #[inline]
    fn coeff(&self, ln_r: T, speed: T) -> T {
        match self {
            Medium::PowerLaw { kappa, p } => -(*kappa * (-(*p) * ln_r).exp()),
            Medium::Ostriker(o) => o.coeff(ln_r, speed),
        }
    }

    pub fn map<S: Real>(&self, f: impl Fn(T) -> S) -> Medium<S> {
        match self {
            Medium::PowerLaw { kappa, p } => Medium::PowerLaw {
                kappa: f(*kappa),
                p: f(*p),
            },
            Medium::Ostriker(o) => Medium::Ostriker(o.map(f)),
        }
    }
}

impl<T: Real> Environment<T> {
    /// The same environment with every parameter mapped (e.g. lifted into a dual type).
    pub fn map<S: Real>(&self, f: impl Fn(T) -> S) -> Environment<S> {
        match self {
            Environment::Ostriker(o) => Environment::Ostriker(o.map(f)),
            Environment::Eddington { rate } => Environment::Eddington { rate: f(*rate) },
            Environment::Bondi { b, alpha } => Environment::Bondi {
                b: f(*b),
                alpha: f(*alpha),
            },
            Environment::Torque { k, p } => Environment::Torque { k: f(*k), p: f(*p) },
            Environment::Edge { inner, r_edge, w } => Environment::Edge {
                inner: inner.map(&f),
                r_edge: f(*r_edge),
                w: f(*w),
            },
        }
    }

    /// The environment's acceleration at state `z = (x, y, vx, vy)` (r > 0).
    #[inline]
    pub fn accel(&self, z: &[T; 4]) -> [T; 2] {
        let (x, y, vx, vy) = (z[0], z[1], z[2], z[3]);
        // r and ln r as the power-law drag of `ForceLaw::accel` computes them (same bits)
        let r = (x * x + y * y).sqrt();
        let ln_r = r.ln();
        let v2 = vx * vx + vy * vy;
        let f = match self {
            Environment::Ostriker(o) => o.coeff(ln_r, v2.sqrt()),
            Environment::Eddington { rate } => -*rate,
            Environment::Bondi { b, alpha } => {
                -(*b * (-(*alpha) * ln_r).exp() * (v2 * v2.sqrt()).recip())
            }
            Environment::Torque { k, p } => {
                // -k r^-p |v| (-y, x) / r
                let g = -(*k * (-(*p + 1.0) * ln_r).exp() * v2.sqrt());
                return [-(g * y), g * x];
            }
            Environment::Edge { inner, r_edge, w } => {
                inner.coeff(ln_r, v2.sqrt()) * edge_step(r, *r_edge, *w)
            }
        };
        [f * vx, f * vy]
    }
}

impl Environment<f64> {
    /// The same environment with parameters of scalar type `T`.
    pub fn lift<T: Real>(&self) -> Environment<T> {
        self.map(c::<T>)
    }

    /// Ostriker friction with the default band half-width [`DELTA_DEFAULT`].
    pub fn ostriker(a: f64, alpha: f64, c_s: f64, ln_lambda: f64) -> Self {
        Environment::Ostriker(Ostriker {
            a,
            alpha,
            c_s,
            ln_lambda,
            delta: DELTA_DEFAULT,
        })
    }

    /// The type-I torque from the disc's exponents: `Sigma ~ r^-beta`, `h ~ r^gamma`, signed
    /// amplitude `c` (> 0: inward migration): `k = c`, `p = beta + 2 gamma - 1/2`.
    pub fn torque_disc(c: f64, beta: f64, gamma: f64) -> Self {
        Environment::Torque {
            k: c,
            p: beta + 2.0 * gamma - 0.5,
        }
    }

    /// The kind's name as a fit spec writes it.
    pub fn kind(&self) -> &'static str {
        match self {
            Environment::Ostriker(_) => "ostriker",
            Environment::Eddington { .. } => "eddington",
            Environment::Bondi { .. } => "bondi",
            Environment::Torque { .. } => "torque",
            Environment::Edge { .. } => "edge",
        }
    }

    /// Check every parameter's domain; the error names the field as a fit spec writes it
    /// (`A`, `c_s`, `inner.kappa`, ...).
    pub fn validate(&self) -> Result<()> {
        let bad = |n: &str, v: f64, why: &str| Err(Error::domain(n, v, why));
        match self {
            Environment::Ostriker(o) => o.validate(""),
            Environment::Eddington { rate } => {
                if rate.is_finite() && *rate >= 0.0 {
                    Ok(())
                } else {
                    bad(
                        "rate",
                        *rate,
                        "the accretion rate mdot/m must be finite and >= 0",
                    )
                }
            }
            Environment::Bondi { b, alpha } => {
                if !(b.is_finite() && *b >= 0.0) {
                    return bad("B", *b, "must be finite and >= 0");
                }
                if !alpha.is_finite() {
                    return bad("alpha", *alpha, "must be finite");
                }
                Ok(())
            }
            Environment::Torque { k, p } => {
                if !k.is_finite() {
                    return bad("K", *k, "must be finite (either sign)");
                }
                if !p.is_finite() {
                    return bad("p", *p, "must be finite");
                }
                Ok(())
            }
            Environment::Edge { inner, r_edge, w } => {
                match inner {
                    Medium::PowerLaw { kappa, p } => {
                        if !(kappa.is_finite() && *kappa >= 0.0) {
                            return bad("inner.kappa", *kappa, "must be finite and >= 0");
                        }
                        if !p.is_finite() {
                            return bad("inner.p", *p, "must be finite");
                        }
                    }
                    Medium::Ostriker(o) => o.validate("inner.")?,
                }
                if !(r_edge.is_finite() && *r_edge > 0.0) {
                    return bad("r_edge", *r_edge, "must be finite and > 0 (in units of r0)");
                }
                if !(w.is_finite() && *w > 0.0) {
                    return bad("w", *w, "the edge width must be finite and > 0");
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::real::{Dual64, DualNum};

    /// The series branch against a reference sum in the (exact-enough) long form: at
    /// M = 0.3 the direct `atanh(M) - M` loses `3 eps / M^2 ~ 7e-15`, so they agree to 1e-14.
    #[test]
    fn series_matches_direct_where_direct_is_accurate() {
        for m in [0.3f64, 0.45, 0.4999] {
            let s = j_sub(m);
            let d = (m.atanh() - m) / m.powi(3);
            assert!((s / d - 1.0).abs() < 1e-14, "M = {m}: {s} vs {d}");
        }
        // across the switch at 1/2: the two forms agree to the direct form's ~12 eps
        let (a, b): (f64, f64) = (j_sub(0.5 - 1e-15), j_sub(0.5));
        assert!((a / b - 1.0).abs() < 1e-14, "{a} vs {b}");
    }

    /// M -> 0: J = 1/3 exactly at M = 0 and 1/3 + M^2/5 to rounding at M = 1e-6 (where the
    /// direct difference would have lost every digit).
    #[test]
    fn small_mach_limit_is_exact() {
        assert_eq!(j_sub(0.0f64), 1.0 / 3.0);
        let m = 1e-6f64;
        let want = 1.0 / 3.0 + m * m / 5.0;
        assert!((j_sub(m) / want - 1.0).abs() < 2.0 * f64::EPSILON);
    }

    /// The AD derivative of the series is the derivative of the function: dJ/dM = 2M/5 +
    /// 4M^3/7 + ..., compared with the direct form's derivative where that is accurate.
    #[test]
    fn series_derivative() {
        let m = 0.3;
        let d = j_sub(Dual64::new(m, 1.0)).eps;
        let dd = {
            let x = Dual64::new(m, 1.0);
            ((x.atanh() - x) / (x * x * x)).eps
        };
        assert!((d / dd - 1.0).abs() < 1e-12, "{d} vs {dd}");
    }

    /// Exactly M = 1 and the band's ends give finite values and I >= 0, and the step is
    /// 1/2 at the edge and never NaN far away.
    #[test]
    fn no_nan_at_special_points() {
        for ll in [0.1, 3.0, 20.0] {
            for m in [1.0f64, 0.95, 1.05, 1e-300, 1e300] {
                let i = mach_i(m, ll, 0.05);
                assert!(i.is_finite() && i >= 0.0, "M = {m}, lnL = {ll}: {i}");
            }
        }
        assert_eq!(edge_step(0.5f64, 0.5, 0.1), 0.5);
        for r in [1e-300f64, 1e300] {
            let s = edge_step(Dual64::new(r, 1.0), Dual64::from(0.5), Dual64::from(1e-3));
            assert!(s.re.is_finite() && s.eps.is_finite());
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut o = Environment::ostriker(1.0, 1.0, 0.0, 3.0);
        let e = o.validate().unwrap_err().to_string();
        assert!(e.contains("c_s"), "{e}");
        o = Environment::Edge {
            inner: Medium::PowerLaw { kappa: 1.0, p: 1.0 },
            r_edge: 0.5,
            w: -1.0,
        };
        let e = o.validate().unwrap_err().to_string();
        assert!(e.contains('w') && e.contains("-1"), "{e}");
    }
}
