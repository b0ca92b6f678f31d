//! The exact Kepler flow `PhiK_h` (mu = 1) by universal variables, and its Jacobian.
//!
//! One scalar universal Kepler equation per call, solved in `f64` by safeguarded Newton
//! (Laguerre–Conway fallback) to machine precision, then polished by two Newton steps in the
//! scalar type `T`, so that dual numbers carry the exact derivative of the flow (implicit
//! function theorem). Valid for any `h` (several orbits, negative h) and any bound or unbound
//! state. Conserves E and L to rounding; the Jacobian is symplectic.

use crate::error::{Error, Result};
use crate::real::{lift, val, Dual, Real};
use nalgebra::Matrix4;

/// Stumpff functions `(c2(z), c3(z))`, series for small |z|.
#[inline]
pub fn stumpff<T: Real>(z: T) -> (T, T) {
    let zr = val(z);
    if zr.abs() < 0.5 {
        // c2 = sum (-z)^k/(2k+2)!, c3 = sum (-z)^k/(2k+3)!
        let mut c2 = T::zero();
        let mut c3 = T::zero();
        // Horner from k = 10 down (|z| < 0.5: term 11 < 1e-26)
        for k in (0..=10).rev() {
            let a2 = 1.0 / fact(2 * k + 2);
            let a3 = 1.0 / fact(2 * k + 3);
            c2 = c2 * (-z) + a2;
            c3 = c3 * (-z) + a3;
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
fn solve_chi(r0: f64, sigma0: f64, alpha: f64, h: f64) -> Result<f64> {
    if h == 0.0 {
        return Ok(0.0);
    }
    // initial guess: mean motion for ellipses, otherwise the near-parabolic guess
    let mut chi = if alpha > 0.0 { h * alpha } else { h / r0 };
    if alpha > 0.0 {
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
            let disc = ((n - 1.0) * (n - 1.0) * fp * fp - n * (n - 1.0) * f * fpp).abs().sqrt();
            n * f / (fp + fp.signum() * disc)
        };
        chi -= step;
        if !chi.is_finite() {
            break;
        }
        let tol = 4.0 * f64::EPSILON * chi.abs();
        // converged, or stalled at rounding level after quadratic convergence
        if step.abs() <= tol || (step.abs() >= prev && step.abs() <= 1e-12 * chi.abs()) {
            return Ok(chi);
        }
        prev = step.abs();
    }
    let (f, _) = kepler_fn(chi, r0, sigma0, alpha, h);
    Err(Error::Kepler { h, r0, alpha, residual: f })
}

/// Kepler flow `PhiK_h(z)` (mu = 1) for any scalar type.
pub fn flow<T: Real>(z: &[T; 4], h: T) -> Result<[T; 4]> {
    let (x, y, vx, vy) = (z[0], z[1], z[2], z[3]);
    let r0 = (x * x + y * y).sqrt();
    let sigma0 = x * vx + y * vy; // r0 vr0 / sqrt(mu)
    let v2 = vx * vx + vy * vy;
    let alpha = r0.recip() * 2.0 - v2;
    let chi_f = solve_chi(val(r0), val(sigma0), val(alpha), val(h))?;
    let mut chi = T::from(chi_f);
    if T::NDERIV > 0 {
        for _ in 0..2 {
            let (f, fp) = kepler_fn(chi, r0, sigma0, alpha, h);
            chi -= f / fp;
        }
    }
    let chi2 = chi * chi;
    let zz = alpha * chi2;
    let (c2, c3) = stumpff(zz);
    let f = -(chi2 * c2 / r0) + 1.0;
    let g = h - chi2 * chi * c3;
    let nx = f * x + g * vx;
    let ny = f * y + g * vy;
    let r = (nx * nx + ny * ny).sqrt();
    let fdot = chi * (zz * c3 - 1.0) / (r * r0);
    let gdot = -(chi2 * c2 / r) + 1.0;
    Ok([nx, ny, fdot * x + gdot * vx, fdot * y + gdot * vy])
}

/// Kepler flow of an `f64` state.
#[inline]
pub fn flow_f64(z: &[f64; 4], h: f64) -> Result<[f64; 4]> {
    flow(z, h)
}

/// Directional derivative of the flow: `(PhiK_h(z), DPhiK_h(z) v)`.
pub fn flow_dir<T: Real>(z: &[T; 4], v: &[T; 4], h: T) -> Result<([T; 4], [T; 4])> {
    let mut zd = [Dual::<T>::from_re(T::zero()); 4];
    for i in 0..4 {
        zd[i] = Dual::new(z[i], v[i]);
    }
    let out = flow(&zd, Dual::from_re(h))?;
    let mut a = [T::zero(); 4];
    let mut b = [T::zero(); 4];
    for i in 0..4 {
        a[i] = out[i].re;
        b[i] = out[i].eps;
    }
    Ok((a, b))
}

/// Pull-back of a vector field value `F` at `PhiK_s(z)` to `z`:
/// `M(s; z)^-1 F(PhiK_s(z)) = DPhiK_{-s}(w) F(w)`, `w = PhiK_s(z)`.
/// Returns `(w, pulled-back vector)`.
pub fn pullback<T: Real>(z: &[T; 4], s: T, field: impl Fn(&[T; 4]) -> [T; 4]) -> Result<([T; 4], [T; 4])> {
    let w = flow(z, s)?;
    let fw = field(&w);
    let (_, v) = flow_dir(&w, &fw, -s)?;
    Ok((w, v))
}

/// The 4x4 Jacobian `M(h; z) = dPhiK_h(z)/dz` by forward-mode AD, with the endpoint.
pub fn jacobian(z: &[f64; 4], h: f64) -> Result<([f64; 4], Matrix4<f64>)> {
    use crate::real::DualSVec64;
    let mut zd: [DualSVec64<4>; 4] = lift(z);
    for (i, zi) in zd.iter_mut().enumerate() {
        *zi = zi.derivative(i);
    }
    let out = flow(&zd, DualSVec64::<4>::from(h))?;
    let mut m = Matrix4::zeros();
    let mut w = [0.0; 4];
    for i in 0..4 {
        w[i] = out[i].re;
        let d = out[i].eps.unwrap_generic(nalgebra::Const::<4>, nalgebra::Const::<1>);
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
    use crate::system::{ang_mom, energy};

    fn states() -> Vec<[f64; 4]> {
        vec![
            [1.0, 0.0, -3.2e-5, 1.0],               // the paper's z0 (near-circular)
            [0.7, 0.4, 0.3, 0.9],                   // eccentric
            [1.0, 0.0, 0.0, 1.3],                   // e = 0.69
            [1.0, 0.0, 0.2, 1.5],                   // hyperbolic
        ]
    }

    #[test]
    fn conserves_energy_and_angular_momentum_and_reverses() {
        for z in states() {
            for h in [0.09, 1.0, -2.5, 6.283, 25.0, 80.0] {
                let w = flow_f64(&z, h).unwrap();
                let de = (energy(&w) - energy(&z)).abs();
                let dl = (ang_mom(&w) - ang_mom(&z)).abs();
                assert!(de < 1e-13 && dl < 1e-13, "z={z:?} h={h} dE={de:e} dL={dl:e}");
                let back = flow_f64(&w, -h).unwrap();
                for i in 0..4 {
                    assert!((back[i] - z[i]).abs() < 1e-11, "reversibility z={z:?} h={h}: {back:?}");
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
                assert!(err < 1e-9 * (1.0 + m.abs().max().powi(2)), "symplectic err {err:e} h={h}");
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
                        assert!((fd - m[(i, k)]).abs() < tol, "J[{i},{k}] fd {fd} ad {} h={h}", m[(i, k)]);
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
