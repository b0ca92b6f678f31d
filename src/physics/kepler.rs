//! The exact Kepler flow `PhiK_h` (mu = 1) by universal variables, and its Jacobian.
//!
//! One scalar universal Kepler equation per call, solved in `f64` by safeguarded Newton
//! (Laguerre–Conway fallback) to machine precision, then polished by two Newton steps in the
//! scalar type `T`, so that dual numbers carry the exact derivative of the flow (implicit
//! function theorem). Valid for any `h` (several orbits, negative h) and any bound or unbound
//! state. Conserves E and L to rounding; the Jacobian is symplectic.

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
        let mut term = 1.0 / fact(4);
        while kmax < 10 && term * az.powi(kmax as i32) > 1e-18 {
            kmax += 1;
            term = 1.0 / fact(2 * kmax + 2);
        }
        let mut c2 = T::zero();
        let mut c3 = T::zero();
        for k in (0..=kmax).rev() {
            c2 = c2 * (-z) + 1.0 / fact(2 * k + 2);
            c3 = c3 * (-z) + 1.0 / fact(2 * k + 3);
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
#[inline(always)]
fn fact(n: usize) -> f64 {
    FACT[n]
}

/// Universal Kepler function `F(chi)` and its derivative `F'(chi) = r(chi)`.
#[inline]
fn kepler_fn<T: Real>(chi: T, r0: T, sigma0: T, alpha: T, h: T) -> (T, T) {
    let chi2 = chi * chi;
    let z = alpha * chi2;
    let (c2, c3) = stumpff(z);
    let f = sigma0 * chi2 * c2 + (-(alpha * r0) + 1.0) * chi2 * chi * c3 + r0 * chi - h;
    let fp = sigma0 * chi * (-(z * c3) + 1.0) + (-(alpha * r0) + 1.0) * chi2 * c2 + r0;
    (f, fp)
}

/// Solve the universal Kepler equation for `chi` in `f64`.
fn solve_chi(r0: f64, sigma0: f64, alpha: f64, h: f64, guess: Option<f64>) -> Result<f64> {
    if h == 0.0 {
        return Ok(0.0);
    }
    // initial guess: a nearby solve's chi if given, else mean motion for ellipses, else the
    // near-parabolic guess
    let mut chi = if alpha > 0.0 { h * alpha } else { h / r0 };
    if let Some(g) = guess.filter(|g| g.is_finite() && g.signum() == h.signum()) {
        chi = g;
    } else if alpha > 0.0 {
        // reduce whole periods: chi advances by 2 pi / sqrt(alpha) per period
        let period = 2.0 * std::f64::consts::PI / (alpha * alpha.sqrt());
        let n = (h / period).trunc();
        chi = n * 2.0 * std::f64::consts::PI / alpha.sqrt() + (h - n * period) * alpha;
    }
    let mut prev = f64::INFINITY;
    for it in 0..80 {
        let (f, fp) = kepler_fn(chi, r0, sigma0, alpha, h);
        let step = if it < 30 {
            f / fp
        } else {
            // Laguerre–Conway step (n = 5), globally convergent for ellipses
            let z = alpha * chi * chi;
            let (c2, c3) = stumpff(z);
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
        let rel = step.abs() / chi.abs().max(1e-300);
        if (it < 30 && rel <= 1e-9)
            || rel <= 4.0 * f64::EPSILON
            || (step.abs() >= prev && rel <= 1e-12)
        {
            return Ok(chi);
        }
        prev = step.abs();
    }
    let (f, _) = kepler_fn(chi, r0, sigma0, alpha, h);
    Err(Error::Kepler {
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
    let (r0, sigma0, alpha) = elements(z);
    let chi = solve_chi(val(r0), val(sigma0), val(alpha), val(h), guess)?;
    Ok((eval_flow(z, h, chi, r0, sigma0, alpha), chi))
}

/// Kepler flow when the universal anomaly is already known in `f64` (e.g. `-chi` of the
/// forward solve for the backward flow): no scalar solve, only the polish in `T`.
#[inline]
pub fn flow_known_chi<T: Real>(z: &[T; 4], h: T, chi: f64) -> [T; 4] {
    let (r0, sigma0, alpha) = elements(z);
    eval_flow(z, h, chi, r0, sigma0, alpha)
}

#[inline]
fn elements<T: Real>(z: &[T; 4]) -> (T, T, T) {
    let r0 = (z[0] * z[0] + z[1] * z[1]).sqrt();
    let sigma0 = z[0] * z[2] + z[1] * z[3]; // r0 vr0 / sqrt(mu)
    let v2 = z[2] * z[2] + z[3] * z[3];
    (r0, sigma0, r0.recip() * 2.0 - v2)
}

#[inline]
fn eval_flow<T: Real>(z: &[T; 4], h: T, chi_f: f64, r0: T, sigma0: T, alpha: T) -> [T; 4] {
    let mut chi = T::from(chi_f);
    // Newton polish in T: exact derivatives of chi by the implicit function theorem
    for _ in 0..T::NDERIV {
        let (f, fp) = kepler_fn(chi, r0, sigma0, alpha, h);
        chi -= f / fp;
    }
    let chi2 = chi * chi;
    let zz = alpha * chi2;
    let (c2, c3) = stumpff(zz);
    let f = -(chi2 * c2 / r0) + 1.0;
    let g = h - chi2 * chi * c3;
    let nx = f * z[0] + g * z[2];
    let ny = f * z[1] + g * z[3];
    let r = (nx * nx + ny * ny).sqrt();
    let fdot = chi * (zz * c3 - 1.0) / (r * r0);
    let gdot = -(chi2 * c2 / r) + 1.0;
    [nx, ny, fdot * z[0] + gdot * z[2], fdot * z[1] + gdot * z[3]]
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
/// One scalar solve: the backward flow reuses `-chi` of the forward one.
/// Returns `(w, pulled-back vector)`.
#[inline]
pub fn pullback<T: Real>(
    z: &[T; 4],
    s: T,
    field: impl Fn(&[T; 4]) -> [T; 4],
) -> Result<([T; 4], [T; 4])> {
    let (w, v, _) = pullback_from(z, s, None, field)?;
    Ok((w, v))
}

/// [`pullback`] with the scalar solve started from `guess`; also returns the solve's chi.
#[inline]
pub fn pullback_from<T: Real>(
    z: &[T; 4],
    s: T,
    guess: Option<f64>,
    field: impl Fn(&[T; 4]) -> [T; 4],
) -> Result<([T; 4], [T; 4], f64)> {
    let (w, chi) = flow_chi_from(z, s, guess)?;
    let fw = field(&w);
    let back = flow_known_chi(&dual_state(&w, &fw), Dual::from_re(-s), -chi);
    Ok((w, split(&back).1, chi))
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
            for h in [0.09, 1.0, -2.5, 6.283, 25.0, 80.0] {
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
