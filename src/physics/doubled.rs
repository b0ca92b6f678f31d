//! Galley's doubled phase space (paper Sec. 2.1; Galley 2013, Galley, Tsang & Stein 2014)
//! for the planar binary: eight canonical coordinates `c = (X, P)`, `X = (q1, q2)`,
//! `P = (pi1, pi2)`, with the standard form `dX ^ dP`. The momentum conjugate to `q2` in
//! `L(q1) - L(q2) + K` is `pi2 = -p2` (the paper's convention), so the physical limit (PL)
//! is `q1 = q2 = q`, `pi1 = -pi2 = p`.
//!
//! Doubled Hamiltonian `Lambda = H(q1, pi1) - H(q2, -pi2) - K`, `H = p^2/2 - 1/r`, with the
//! nonconservative potential linear in `q- = q1 - q2` (SPEC 4, as for Slim4):
//! `K = q- . F(q+, p+)`, `q+ = (q1 + q2)/2`, `p+ = (pi1 - pi2)/2`, `F` the non-Kepler
//! acceleration of the force law (order-reduced radiation reaction, drags). Its derivatives
//! off the PL use the Jacobian of `F` (dual numbers through [`ForceLaw::accel`]):
//! `dK/dq1 = F + Fq^T q- / 2`, `dK/dq2 = -F + Fq^T q- / 2`, `dK/dpi1 = Fv^T q- / 2 =
//! -dK/dpi2`. At the PL every `q-` term vanishes and both copies follow the physical forced
//! motion, so the PL surface is invariant.
//!
//! The field splits as `f = f_cons + f_K`: `f_cons` is the Hamiltonian field of
//! `H(q1, pi1) - H(q2, -pi2)`, whose exact flow is the Kepler flow of each copy
//! ([`kepler_flow`]); `f_K` is the nonconservative part, and [`ip_field`] its pull-back to
//! the start of a window along that flow (the interaction-picture field).

use crate::error::Result;
use crate::physics::kepler;
use crate::physics::real::{Dual, Real};
use crate::physics::system::ForceLaw;

/// A doubled state `(q1x, q1y, q2x, q2y, pi1x, pi1y, pi2x, pi2y)`.
pub type Doubled<T = f64> = [T; 8];

/// The physical-limit lift of a physical state `(q, v)` (unit reduced mass, `p = v`).
pub fn lift<T: Real>(z: &[T; 4]) -> Doubled<T> {
    [z[0], z[1], z[0], z[1], z[2], z[3], -z[2], -z[3]]
}

/// The lift of a physical tangent vector (the PL's tangent space).
pub fn lift_tangent<T: Real>(v: &[T; 4]) -> Doubled<T> {
    lift(v)
}

/// The physical limit `(q+, p+)` of a doubled state.
pub fn physical<T: Real>(c: &Doubled<T>) -> [T; 4] {
    [
        (c[0] + c[2]) * 0.5,
        (c[1] + c[3]) * 0.5,
        (c[4] - c[6]) * 0.5,
        (c[5] - c[7]) * 0.5,
    ]
}

/// `(F, dF/dz)` at `z = (q, v)`: the acceleration and its 2 x 4 Jacobian (columns by
/// forward-mode dual numbers).
fn accel_jac<T: Real>(law: &ForceLaw<T>, z: &[T; 4]) -> ([T; 2], [[T; 4]; 2]) {
    let lawd: ForceLaw<Dual<T>> = law.map(Dual::from_re);
    let mut jac = [[T::zero(); 4]; 2];
    let mut f = [T::zero(); 2];
    for k in 0..4 {
        let zd: [Dual<T>; 4] =
            std::array::from_fn(|i| Dual::new(z[i], if i == k { T::one() } else { T::zero() }));
        let a = lawd.accel(&zd);
        for i in 0..2 {
            jac[i][k] = a[i].eps;
            f[i] = a[i].re;
        }
    }
    (f, jac)
}

/// The gradient `dK/dc` of the nonconservative potential.
pub fn k_grad<T: Real>(law: &ForceLaw<T>, c: &Doubled<T>) -> Doubled<T> {
    let zp = physical(c);
    let qm = [c[0] - c[2], c[1] - c[3]];
    let (f, jac) = accel_jac(law, &zp);
    // Fq^T q- and Fv^T q-
    let mut fq = [T::zero(); 2];
    let mut fv = [T::zero(); 2];
    for j in 0..2 {
        fq[j] = jac[0][j] * qm[0] + jac[1][j] * qm[1];
        fv[j] = jac[0][j + 2] * qm[0] + jac[1][j + 2] * qm[1];
    }
    [
        f[0] + fq[0] * 0.5,
        f[1] + fq[1] * 0.5,
        -f[0] + fq[0] * 0.5,
        -f[1] + fq[1] * 0.5,
        fv[0] * 0.5,
        fv[1] * 0.5,
        -fv[0] * 0.5,
        -fv[1] * 0.5,
    ]
}

/// The nonconservative part `f_K = (-dK/dP, dK/dX)` of the doubled field.
pub fn field_k<T: Real>(law: &ForceLaw<T>, c: &Doubled<T>) -> Doubled<T> {
    let g = k_grad(law, c);
    [-g[4], -g[5], -g[6], -g[7], g[0], g[1], g[2], g[3]]
}

/// The conservative part: the two Kepler copies (`q2' = -pi2`, `pi2' = q2 / r2^3`).
pub fn field_cons<T: Real>(c: &Doubled<T>) -> Doubled<T> {
    let ri3 = |x: T, y: T| {
        let r2 = x * x + y * y;
        (r2 * r2.sqrt()).recip()
    };
    let (a, b) = (ri3(c[0], c[1]), ri3(c[2], c[3]));
    [
        c[4],
        c[5],
        -c[6],
        -c[7],
        -(c[0] * a),
        -(c[1] * a),
        c[2] * b,
        c[3] * b,
    ]
}

/// The full doubled field `f = f_cons + f_K`.
pub fn field<T: Real>(law: &ForceLaw<T>, c: &Doubled<T>) -> Doubled<T> {
    let a = field_cons(c);
    let b = field_k(law, c);
    std::array::from_fn(|i| a[i] + b[i])
}

fn copies<T: Real>(c: &Doubled<T>) -> ([T; 4], [T; 4]) {
    ([c[0], c[1], c[4], c[5]], [c[2], c[3], -c[6], -c[7]])
}

fn join<T: Real>(a: &[T; 4], b: &[T; 4]) -> Doubled<T> {
    [a[0], a[1], b[0], b[1], a[2], a[3], -b[2], -b[3]]
}

/// The exact flow of `f_cons` for time `t`: each copy's Kepler flow (copy 2 in its physical
/// coordinates `(q2, -pi2)`). Returns the state and the two solves' universal anomalies.
pub fn kepler_flow<T: Real>(c: &Doubled<T>, t: T) -> Result<(Doubled<T>, [f64; 2])> {
    let (a, b) = copies(c);
    let (wa, ca) = kepler::flow_chi(&a, t)?;
    let (wb, cb) = kepler::flow_chi(&b, t)?;
    Ok((join(&wa, &wb), [ca, cb]))
}

/// The interaction-picture field at `c`, time `t` into the window:
/// `DPhi_cons_t(c)^-1 f_K(Phi_cons_t(c))` (block by block: the conservative flow acts on
/// each copy alone).
pub fn ip_field<T: Real>(law: &ForceLaw<T>, c: &Doubled<T>, t: T) -> Result<Doubled<T>> {
    let (w, chi) = kepler_flow(c, t)?;
    let fk = field_k(law, &w);
    let (wa, wb) = copies(&w);
    let (va, vb) = copies(&fk);
    let ba = kepler::pull_back_known(&wa, &va, t, chi[0]);
    let bb = kepler::pull_back_known(&wb, &vb, t, chi[1]);
    Ok(join(&ba, &bb))
}

/// The Jacobian of `f` at `c` (8 x 8, row `i` = d f_i / d c) by 8-lane forward mode, with
/// the value.
pub fn jacobian8(
    f: impl Fn(
        &Doubled<crate::physics::real::DualSVec64<8>>,
    ) -> Result<Doubled<crate::physics::real::DualSVec64<8>>>,
    c: &Doubled<f64>,
) -> Result<(Doubled<f64>, [[f64; 8]; 8])> {
    use crate::physics::real::DualSVec64;
    let cd: Doubled<DualSVec64<8>> =
        std::array::from_fn(|i| DualSVec64::<8>::from(c[i]).derivative(i));
    let out = f(&cd)?;
    let mut jac = [[0.0; 8]; 8];
    let mut v = [0.0; 8];
    for i in 0..8 {
        v[i] = out[i].re;
        let d = out[i]
            .eps
            .unwrap_generic(nalgebra::Const::<8>, nalgebra::Const::<1>);
        for j in 0..8 {
            jac[i][j] = d[j];
        }
    }
    Ok((v, jac))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::system::System;

    fn law() -> ForceLaw<f64> {
        // radiation reaction and a drag, both ~1e3 x the paper's so the checks bite
        let mut l = System::paper().vacuum().with_drag(3e-3, 1.0);
        l.eps *= 1e3;
        l
    }

    fn state() -> [f64; 4] {
        [0.8, 0.3, -0.35, 0.95]
    }

    #[test]
    fn physical_limit_gives_the_forced_motion_and_is_invariant() {
        let (l, z) = (law(), state());
        let f = field(&l, &lift(&z));
        let want = lift_tangent(&l.rhs(&z));
        for i in 0..8 {
            assert!(
                (f[i] - want[i]).abs() < 1e-15,
                "{i}: {} vs {}",
                f[i],
                want[i]
            );
        }
    }

    #[test]
    fn the_field_is_hamiltonian_off_the_physical_limit() {
        // J^-1 Df = Hess(Lambda) must be symmetric (J = [[0, I], [-I, 0]])
        let l = law();
        let mut c = lift(&state());
        for (i, d) in [1e-2, -2e-2, 3e-2, 1e-2, -1e-2, 2e-2, 1e-2, -3e-2]
            .iter()
            .enumerate()
        {
            c[i] += d;
        }
        let (_, jf) = jacobian8(|c| Ok(field(&l.lift(), c)), &c).unwrap();
        // J^-1 = -J: rows 0..4 of Hess = -(Df rows 4..8), rows 4..8 = Df rows 0..4
        let hess = |i: usize, j: usize| if i < 4 { -jf[i + 4][j] } else { jf[i - 4][j] };
        let mut worst: f64 = 0.0;
        for i in 0..8 {
            for j in 0..8 {
                worst = worst.max((hess(i, j) - hess(j, i)).abs());
            }
        }
        assert!(worst < 1e-12, "asymmetry {worst:e}");
        // and the K part alone is not zero off the PL in its q- terms
        let g = k_grad(&l, &c);
        assert!(g[4].abs() > 0.0);
    }

    #[test]
    fn ip_field_transports_the_nonconservative_field() {
        // d/dt [Phi_cons_t(W)] with W' = g(t, W) equals f(Phi_cons_t(W)): check at one point
        // by a central difference of the composed flow along the IP field
        let l = law();
        let mut c = lift(&state());
        c[1] += 1e-3;
        c[6] -= 2e-3;
        let t = 0.3;
        let g = ip_field(&l, &c, t).unwrap();
        let d = 1e-5;
        let plus: Doubled = std::array::from_fn(|i| c[i] + d * g[i]);
        let minus: Doubled = std::array::from_fn(|i| c[i] - d * g[i]);
        let (wp, _) = kepler_flow(&plus, t).unwrap();
        let (wm, _) = kepler_flow(&minus, t).unwrap();
        let (w, _) = kepler_flow(&c, t).unwrap();
        let fk = field_k(&l, &w);
        for i in 0..8 {
            let dd = (wp[i] - wm[i]) / (2.0 * d);
            assert!(
                (dd - fk[i]).abs() < 1e-8 * (1.0 + fk[i].abs()),
                "{i}: {dd} vs {}",
                fk[i]
            );
        }
    }
}
