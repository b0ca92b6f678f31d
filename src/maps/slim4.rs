//! Slim4: the 4th-order slimplectic integrator of Tsang et al. (2015), Galerkin–Gauss–Lobatto
//! with r = 1 (nodes 0, h/2, h; weights h (1/6, 4/6, 1/6); quadratic interpolant), as written
//! out in SPEC 4. Implicit in the interior and end positions `(Q1, Q2)`, solved by Newton
//! with a forward-mode AD Jacobian. For a conservative law it is variational (symplectic,
//! E conserved to O(h^4) with no secular drift); dissipative forces enter through the
//! doubled action at the physical limit.

use crate::error::{Error, Result};
use crate::maps::registry::{ArmContext, ArmFamily};
use crate::maps::WindowMap;
use crate::physics::real::{DualSVec64, Real};
use crate::physics::system::{ForceLaw, State};
use nalgebra::{Matrix4, Vector4};

/// Slim4 window map (id `slim4`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slim4 {
    pub law: ForceLaw<f64>,
}

/// Acceleration `g = -Q/|Q|^3 + a_pert(Q, V)` at a node.
#[inline(always)]
fn g<T: Real>(law: &ForceLaw<T>, q: [T; 2], v: [T; 2]) -> [T; 2] {
    let a = law.accel(&[q[0], q[1], v[0], v[1]]);
    let r2 = q[0] * q[0] + q[1] * q[1];
    let ri3 = (r2 * r2.sqrt()).recip();
    [a[0] - q[0] * ri3, a[1] - q[1] * ri3]
}

/// Residual of the two node equations in the unknowns `u = (Q1, Q2)` and the end momentum.
/// With `w_i D_ij` written out (the `h` cancels):
/// `R0 = w0 g0 + (-3 V0 - 4 V1 + V2)/6 + p_n`, `R1 = w1 g1 + (4 V0 - 4 V2)/6`,
/// `p_{n+1} = w2 g2 + (-V0 + 4 V1 + 3 V2)/6`.
#[inline(always)]
fn residual<T: Real>(
    law: &ForceLaw<T>,
    q0: [T; 2],
    p0: [T; 2],
    u: &[T; 4],
    h: T,
) -> ([T; 4], [T; 2]) {
    let q1 = [u[0], u[1]];
    let q2 = [u[2], u[3]];
    let hi = h.recip();
    let mut v0 = [T::zero(); 2];
    let mut v1 = [T::zero(); 2];
    let mut v2 = [T::zero(); 2];
    for k in 0..2 {
        v0[k] = (q0[k] * (-3.0) + q1[k] * 4.0 - q2[k]) * hi;
        v1[k] = (q2[k] - q0[k]) * hi;
        v2[k] = (q0[k] - q1[k] * 4.0 + q2[k] * 3.0) * hi;
    }
    let g0 = g(law, q0, v0);
    let g1 = g(law, q1, v1);
    let g2 = g(law, q2, v2);
    let w0 = h * (1.0 / 6.0);
    let w1 = h * (4.0 / 6.0);
    let mut r = [T::zero(); 4];
    let mut p2 = [T::zero(); 2];
    for k in 0..2 {
        r[k] = w0 * g0[k] + (v0[k] * (-3.0) - v1[k] * 4.0 + v2[k]) * (1.0 / 6.0) + p0[k];
        r[2 + k] = w1 * g1[k] + (v0[k] - v2[k]) * (4.0 / 6.0);
        p2[k] = w0 * g2[k] + (-v0[k] + v1[k] * 4.0 + v2[k] * 3.0) * (1.0 / 6.0);
    }
    (r, p2)
}

/// Residual and its Jacobian in `u` by forward-mode AD.
fn residual_jac(
    law: &ForceLaw<f64>,
    q0: [f64; 2],
    p0: [f64; 2],
    u: &[f64; 4],
    h: f64,
) -> ([f64; 4], Matrix4<f64>) {
    type D4 = DualSVec64<4>;
    let lawd: ForceLaw<D4> = law.lift();
    let mut ud = [D4::from(0.0); 4];
    for i in 0..4 {
        ud[i] = D4::from(u[i]).derivative(i);
    }
    let q0d = [D4::from(q0[0]), D4::from(q0[1])];
    let p0d = [D4::from(p0[0]), D4::from(p0[1])];
    let (rd, _) = residual(&lawd, q0d, p0d, &ud, D4::from(h));
    let mut r = [0.0; 4];
    let mut j = Matrix4::zeros();
    for i in 0..4 {
        r[i] = rd[i].re;
        let d = rd[i]
            .eps
            .unwrap_generic(nalgebra::Const::<4>, nalgebra::Const::<1>);
        for k in 0..4 {
            j[(i, k)] = d[k];
        }
    }
    (r, j)
}

/// One Slim4 step of length `h` from `z = (q, p)`, p = velocity per unit reduced mass.
/// Predictor: two RK4 half steps; corrector: Newton (AD Jacobian at the predictor, reused
/// while it contracts), converged to `|dQ| <= 1e-15 max|Q|`.
pub fn slim4_step(law: &ForceLaw<f64>, z: &State, h: f64) -> Result<State> {
    let half = super::rk4::rk4_step(law, z, 0.5 * h);
    let full = super::rk4::rk4_step(law, &half, 0.5 * h);
    let q0 = [z[0], z[1]];
    let p0 = [z[2], z[3]];
    let mut u = [half[0], half[1], full[0], full[1]];
    let mut lu = None;
    let mut last_du = f64::INFINITY;
    let mut chord = 0;
    for _ in 0..40 {
        let r = if lu.is_none() || chord >= 6 {
            let (r, j) = residual_jac(law, q0, p0, &u, h);
            lu = Some(j.lu());
            chord = 0;
            r
        } else {
            residual(law, q0, p0, &u, h).0
        };
        chord += 1;
        if r.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                t: None,
                what: format!("slim4 residual from {z:?}"),
            });
        }
        let Some(du) = lu
            .as_ref()
            .and_then(|l| l.solve(&Vector4::new(-r[0], -r[1], -r[2], -r[3])))
        else {
            return Err(Error::NoConvergence {
                what: "slim4 Newton (singular Jacobian)".into(),
                iters: 0,
                residual: f64::NAN,
            });
        };
        let mut dmax: f64 = 0.0;
        let mut umax: f64 = 0.0;
        for i in 0..4 {
            u[i] += du[i];
            dmax = dmax.max(du[i].abs());
            umax = umax.max(u[i].abs());
        }
        if dmax <= 1e-15 * umax || (dmax <= 1e-13 * umax && dmax >= 0.5 * last_du) {
            let (_, p2) = residual(law, q0, p0, &u, h);
            let w = [u[2], u[3], p2[0], p2[1]];
            if w.iter().any(|v| !v.is_finite()) {
                return Err(Error::NonFinite {
                    t: None,
                    what: format!("slim4 step from {z:?}"),
                });
            }
            return Ok(w);
        }
        if dmax >= last_du {
            // Not contracting with the frozen Jacobian: refresh it.
            chord = 6;
        }
        last_du = dmax;
    }
    Err(Error::NoConvergence {
        what: "slim4 Newton".into(),
        iters: 40,
        residual: last_du,
    })
}

impl WindowMap<f64> for Slim4 {
    fn id(&self) -> String {
        "slim4".into()
    }
    fn step(&self, z: &State, h: f64) -> Result<State> {
        slim4_step(&self.law, z, h)
    }
}

impl ArmFamily for Slim4 {
    const PREFIX: &'static str = "slim4";
    const IDS: &'static str = "slim4";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        if id != Self::IDS {
            return Err(Error::domain("arm", id, "unknown arm; did you mean slim4?"));
        }
        Ok(Slim4 { law: *cx.law })
    }
}
