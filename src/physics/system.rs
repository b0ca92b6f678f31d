//! The physical system (SPEC 1): the 2.5PN toy binary of Tsang et al. (2015).
//!
//! Units: G = c = M = 1, lengths in units of r0, times in units of sqrt(r0^3/M); the state
//! `z = (x, y, px, py)` is per unit reduced mass, p = velocity. Forces are composable: the
//! radiation-reaction term `eps a_rr`, a power-law drag `-kappa r^-p v`, a radial term
//! `-beta r^-3/2 q/r`, and a physical environment (SPEC 7, [`Environment`]). All force
//! routines are generic over [`Real`] so that the same code
//! yields derivatives by forward-mode AD (in the state and in the force parameters).

use crate::error::{Error, Result};
use crate::physics::environment::Environment;
use crate::physics::real::{c, val, Real};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Planar phase-space state `(x, y, vx, vy)`.
pub type State = [f64; 4];

/// The binary: mass ratio parameter nu and initial separation r0 (in units of M).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct System {
    pub nu: f64,
    /// Initial separation in units of M.
    pub r0: f64,
    /// Radiation-reaction coupling `nu (M/r0)^(5/2)`.
    pub eps: f64,
    /// Leading-order coalescence time `5 / (256 eps)`.
    pub t_coal: f64,
    /// ISCO orbital period `2 pi (6M/r0)^(3/2)` (the benchmark step).
    pub t_isco: f64,
    /// ISCO radius `6M/r0` in units of r0.
    pub r_isco: f64,
}

impl System {
    /// The paper's default system: nu = 1/4, r0 = 100 M.
    pub fn paper() -> Self {
        Self::new(0.25, 100.0).expect("paper system is valid")
    }

    pub fn new(nu: f64, r0: f64) -> Result<Self> {
        if !nu.is_finite() || nu <= 0.0 || nu > 0.25 {
            return Err(Error::domain(
                "nu",
                nu,
                "the symmetric mass ratio must lie in (0, 1/4]",
            ));
        }
        if !r0.is_finite() || r0 <= 6.0 {
            return Err(Error::domain(
                "r0",
                r0,
                "r0/M must be finite and outside the ISCO (r0 > 6)",
            ));
        }
        let eps = nu * r0.powf(-2.5);
        Ok(Self {
            nu,
            r0,
            eps,
            t_coal: 5.0 / (256.0 * eps),
            t_isco: 2.0 * PI * (6.0 / r0).powf(1.5),
            r_isco: 6.0 / r0,
        })
    }

    /// Initial state `(1, 0, -64 eps / 5, 1)`: circular plus the leading radial infall.
    pub fn z0(&self) -> State {
        [1.0, 0.0, -64.0 * self.eps / 5.0, 1.0]
    }

    /// End of the scored span, `frac * t_coal`.
    pub fn t_end(&self, frac: f64) -> f64 {
        frac * self.t_coal
    }

    /// The vacuum force law of this system (2.5PN radiation reaction only).
    pub fn vacuum(&self) -> ForceLaw<f64> {
        ForceLaw {
            eps: self.eps,
            drag: None,
            radial: None,
            env: None,
        }
    }
}

/// A power-law drag `a = -kappa r^-p v` (dynamical-friction-like).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Drag<T = f64> {
    pub kappa: T,
    pub p: T,
}

/// The non-Kepler part of the acceleration, as a sum of terms. Generic in its parameters so
/// that derivatives with respect to them come from the same code.
///
/// Its `Debug` form is part of the learned arms' weight-file keys and the J2K cache keys
/// (`law=ForceLaw { .. }`): a law without an environment prints as it did before the field
/// existed, so that the shipped weights still match.
#[derive(Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForceLaw<T = f64> {
    /// Radiation-reaction coupling (0 switches the term off).
    pub eps: T,
    pub drag: Option<Drag<T>>,
    /// Radial term coefficient beta.
    pub radial: Option<T>,
    /// A physical environment force (SPEC 7), added to the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env: Option<Environment<T>>,
}

impl<T: std::fmt::Debug> std::fmt::Debug for ForceLaw<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("ForceLaw");
        d.field("eps", &self.eps)
            .field("drag", &self.drag)
            .field("radial", &self.radial);
        if let Some(e) = &self.env {
            d.field("env", e);
        }
        d.finish()
    }
}

impl ForceLaw<f64> {
    /// No perturbation at all (pure Kepler).
    pub fn none() -> Self {
        ForceLaw {
            eps: 0.0,
            drag: None,
            radial: None,
            env: None,
        }
    }
    pub fn with_drag(mut self, kappa: f64, p: f64) -> Self {
        self.drag = Some(Drag { kappa, p });
        self
    }
    pub fn with_radial(mut self, beta: f64) -> Self {
        self.radial = Some(beta);
        self
    }
    pub fn with_env(mut self, env: Environment<f64>) -> Self {
        self.env = Some(env);
        self
    }
    /// The same law with parameters of scalar type `T`.
    pub fn lift<T: Real>(&self) -> ForceLaw<T> {
        ForceLaw {
            eps: c(self.eps),
            drag: self.drag.map(|d| Drag {
                kappa: c(d.kappa),
                p: c(d.p),
            }),
            radial: self.radial.map(c),
            env: self.env.map(|e| e.lift()),
        }
    }
}

impl<T: Real> ForceLaw<T> {
    /// The same law with every parameter mapped (e.g. lifted into a nested dual type).
    pub fn map<S: Real>(&self, f: impl Fn(T) -> S) -> ForceLaw<S> {
        ForceLaw {
            eps: f(self.eps),
            drag: self.drag.map(|d| Drag {
                kappa: f(d.kappa),
                p: f(d.p),
            }),
            radial: self.radial.map(&f),
            env: self.env.map(|e| e.map(&f)),
        }
    }

    /// Non-Kepler acceleration at state `z` (any scalar `S` that accepts `T` parameters).
    #[inline]
    pub fn accel(&self, z: &[T; 4]) -> [T; 2] {
        let (x, y, vx, vy) = (z[0], z[1], z[2], z[3]);
        let r2 = x * x + y * y;
        let r = r2.sqrt();
        let ri = r.recip();
        let mut ax = T::zero();
        let mut ay = T::zero();
        if val(self.eps) != 0.0 {
            let v2 = vx * vx + vy * vy;
            let qv = x * vx + y * vy;
            let ri2 = ri * ri;
            let ri3 = ri2 * ri;
            let ri4 = ri2 * ri2;
            let ri5 = ri4 * ri;
            // (16/5 r^-4 - 48/5 v^2 r^-3 + 24 (q.v)^2 r^-5) v
            let cv = ri4 * 3.2 - v2 * ri3 * 9.6 + qv * qv * ri5 * 24.0;
            // (16/15 (q.v) r^-6 + 144/5 v^2 (q.v) r^-5 - 40 (q.v)^3 r^-7) q
            let cq =
                qv * (ri4 * ri2 * (16.0 / 15.0) + v2 * ri5 * 28.8 - qv * qv * ri5 * ri2 * 40.0);
            ax += self.eps * (cv * vx + cq * x);
            ay += self.eps * (cv * vy + cq * y);
        }
        if let Some(d) = &self.drag {
            // -kappa r^-p v
            let f = -(d.kappa * (-(d.p) * r.ln()).exp());
            ax += f * vx;
            ay += f * vy;
        }
        if let Some(beta) = self.radial {
            // -beta r^(-3/2) q / r
            let f = -(beta * ri * ri.sqrt() * ri);
            ax += f * x;
            ay += f * y;
        }
        if let Some(env) = &self.env {
            let a = env.accel(z);
            ax += a[0];
            ay += a[1];
        }
        [ax, ay]
    }

    /// Full right-hand side `z' = (v, -q/r^3 + a_pert)`.
    #[inline]
    pub fn rhs(&self, z: &[T; 4]) -> [T; 4] {
        let a = self.accel(z);
        let r2 = z[0] * z[0] + z[1] * z[1];
        let ri3 = (r2 * r2.sqrt()).recip();
        [z[2], z[3], a[0] - z[0] * ri3, a[1] - z[1] * ri3]
    }

    /// Perturbation vector field `F(z) = (0, 0, a_pert(z))`.
    #[inline]
    pub fn field(&self, z: &[T; 4]) -> [T; 4] {
        let a = self.accel(z);
        [T::zero(), T::zero(), a[0], a[1]]
    }

    /// Force-law fluxes `(Edot, Ldot) = (F.v, x Fy - y Fx)` of the non-Kepler part.
    #[inline]
    pub fn fluxes(&self, z: &[T; 4]) -> (T, T) {
        let a = self.accel(z);
        (a[0] * z[2] + a[1] * z[3], z[0] * a[1] - z[1] * a[0])
    }
}

/// An angle wrapped to `(-pi, pi]`.
pub fn wrap(x: f64) -> f64 {
    let y = x - 2.0 * PI * (x / (2.0 * PI)).round();
    if y <= -PI {
        y + 2.0 * PI
    } else if y > PI {
        y - 2.0 * PI
    } else {
        y
    }
}

/// Kepler energy `v^2/2 - 1/r`.
#[inline]
pub fn energy<T: Real>(z: &[T; 4]) -> T {
    (z[2] * z[2] + z[3] * z[3]) * 0.5 - (z[0] * z[0] + z[1] * z[1]).sqrt().recip()
}

/// Angular momentum `x py - y px`.
#[inline]
pub fn ang_mom<T: Real>(z: &[T; 4]) -> T {
    z[0] * z[3] - z[1] * z[2]
}

/// Separation `|q|`.
#[inline]
pub fn radius<T: Real>(z: &[T; 4]) -> T {
    (z[0] * z[0] + z[1] * z[1]).sqrt()
}

/// Semi-major axis `-1/(2E)` (positive for bound orbits).
#[inline]
pub fn semi_major<T: Real>(z: &[T; 4]) -> T {
    -(energy(z) * 2.0).recip()
}

/// Kepler period `2 pi a^(3/2)`; an error for unbound states.
pub fn t_orb(z: &State) -> Result<f64> {
    let e = energy(z);
    period_of_energy(e).ok_or(Error::Escape {
        t: None,
        r: radius(z),
        energy: e,
    })
}

/// Kepler period `2 pi a^(3/2)`, `a = -1/(2E)`, of specific energy `e`; `None` unless bound.
pub fn period_of_energy(e: f64) -> Option<f64> {
    if !(e < 0.0) {
        return None;
    }
    let a = -0.5 / e;
    Some(2.0 * PI * a.powf(1.5))
}

/// Circular orbital frequency `a^(-3/2)`.
#[inline]
pub fn omega<T: Real>(z: &[T; 4]) -> T {
    let a = semi_major(z);
    (a * a * a).sqrt().recip()
}

/// Eccentricity from E and L: `sqrt(1 + 2 E L^2)`.
pub fn eccentricity(z: &State) -> f64 {
    let e = energy(z);
    let l = ang_mom(z);
    (1.0 + 2.0 * e * l * l).max(0.0).sqrt()
}

/// Check a state for finiteness, plunge and escape, naming time and place on failure (a
/// plunge names the atan2 angle: use [`PhaseTrack::check`] along a trajectory to name the
/// accumulated phase).
pub fn check_state(sys: &System, z: &State, t: f64) -> Result<()> {
    check_state_at(sys, z, t, z[1].atan2(z[0]))
}

/// [`check_state`] with the accumulated phase `phase` of `z` for the plunge message.
fn check_state_at(sys: &System, z: &State, t: f64, phase: f64) -> Result<()> {
    if z.iter().any(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            t: Some(t),
            what: format!("z = {:?}", z),
        });
    }
    let r = radius(z);
    if r < sys.r_isco {
        return Err(Error::Plunge {
            t,
            r,
            r_isco: sys.r_isco,
            phase,
        });
    }
    let e = energy(z);
    if e >= 0.0 || r > 1e3 {
        return Err(Error::Escape {
            t: Some(t),
            r,
            energy: e,
        });
    }
    Ok(())
}

/// The accumulated (unwrapped) phase along a sequence of checked states, for messages: each
/// new state's atan2 angle plus the whole turns that the trapezoid estimate of the angular
/// rate `L / r^2` over the interval predicts (exact for a near-circular orbit whose phase
/// step the estimate gets to within pi).
#[derive(Clone, Copy, Debug)]
pub struct PhaseTrack {
    t: f64,
    phase: f64,
    rate: f64,
}

impl PhaseTrack {
    /// Start at state `z` at time `t` (phase: its atan2 angle).
    pub fn new(z: &State, t: f64) -> Self {
        PhaseTrack {
            t,
            phase: z[1].atan2(z[0]),
            rate: ang_rate(z),
        }
    }

    /// The accumulated phase so far.
    pub fn phase(&self) -> f64 {
        self.phase
    }

    /// Advance to state `z` at time `t` and return its accumulated phase.
    pub fn advance(&mut self, z: &State, t: f64) -> f64 {
        let rate = ang_rate(z);
        let a = z[1].atan2(z[0]);
        let est = self.phase + 0.5 * (self.rate + rate) * (t - self.t);
        let phase = if est.is_finite() && a.is_finite() {
            a + 2.0 * PI * ((est - a) / (2.0 * PI)).round()
        } else {
            a
        };
        if phase.is_finite() {
            *self = PhaseTrack { t, phase, rate };
        }
        phase
    }

    /// Advance to `z` at `t` and [`check_state`] it, a plunge naming the accumulated phase.
    pub fn check(&mut self, sys: &System, z: &State, t: f64) -> Result<()> {
        let phase = self.advance(z, t);
        check_state_at(sys, z, t, phase)
    }
}

/// Angular rate `L / r^2`.
fn ang_rate(z: &State) -> f64 {
    ang_mom(z) / (z[0] * z[0] + z[1] * z[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The weight-file keys print the law: one without an environment prints exactly as
    /// before the field existed (the shipped weights' keys), one with it names it.
    #[test]
    fn a_law_without_an_environment_prints_as_before() {
        let law = ForceLaw {
            eps: 2.5e-6,
            drag: None,
            radial: None,
            env: None,
        };
        assert_eq!(
            format!("{law:?}"),
            "ForceLaw { eps: 2.5e-6, drag: None, radial: None }"
        );
        let with = ForceLaw {
            env: Some(Environment::Eddington { rate: 1e-8 }),
            ..law
        };
        assert!(format!("{with:?}").contains("env: Eddington"), "{with:?}");
    }
}
