//! The learned field of SINFONIA-J2: `A(a, k) rho_theta(x)` assembled in the `(q^, theta^)`
//! frame of the state, from the rotational invariants `x = (r, sqrt(r) pr, sqrt(r) ptheta)`
//! (and, for a network trained across windows, `ln k` with `k = h / T_orb`).
//!
//! Exactly equivariant: inputs are invariants, the output's components multiply the frame
//! vectors, so a rotated state gets the rotated field. The amplitude prior is the measured
//! scaling of the residual content in the slow variable `a = -1/(2E)` (and `k`), a power law
//! per component fitted on the training set ([`Prior::fit`]), with `ln a` and `ln k` clipped
//! to the training range: no weights can move the map by more than O(1) prior units, and the
//! network emits an O(1) shape. Generic over [`Real`], so fits differentiate through it.

use crate::error::{Error, Result};
use crate::nn::Mlp;
use crate::physics::real::{c, val, Real};
use crate::physics::system::energy;
use nalgebra::{DMatrix, DVector};

/// The input box of the network: invariants scaled from `[lo, hi]` to `[-1, 1]`, and
/// `ln k` from `[lnk.0, lnk.1]` when the window is an input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputBox {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    pub lnk: Option<(f64, f64)>,
}

impl InputBox {
    /// The invariants `(r, sqrt(r) pr, sqrt(r) ptheta)` of `z` scaled from `[lo, hi]` to
    /// `[-1, 1]`, and the frame `(q^, theta^)` of `z`.
    #[inline]
    pub fn invariants<T: Real>(&self, z: &[T; 4]) -> ([T; 3], [T; 2], [T; 2]) {
        let (qh, th, r, pr, pt) = frame(z);
        let sr = r.sqrt();
        let x = [r, sr * pr, sr * pt];
        let mut u = [T::zero(); 3];
        for a in 0..3 {
            let (lo, hi) = (self.lo[a], self.hi[a]);
            u[a] = (x[a] - lo) * (2.0 / (hi - lo)) - 1.0;
        }
        (u, qh, th)
    }
}

/// Amplitude prior per output component k: `A_k = exp(c_k + s_k ln a + t_k ln k)`, `ln a`
/// clipped to `ln_a`, `ln k` to `ln_k`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior {
    pub c: [f64; 4],
    pub s: [f64; 4],
    pub t: [f64; 4],
    pub ln_a: (f64, f64),
    pub ln_k: (f64, f64),
}

/// The frame `(q^, theta^)` of a state and its radial and tangential momenta.
#[inline]
pub fn frame<T: Real>(z: &[T; 4]) -> ([T; 2], [T; 2], T, T, T) {
    let r = (z[0] * z[0] + z[1] * z[1]).sqrt();
    let qh = [z[0] / r, z[1] / r];
    let th = [-qh[1], qh[0]];
    let pr = qh[0] * z[2] + qh[1] * z[3];
    let pt = th[0] * z[2] + th[1] * z[3];
    (qh, th, r, pr, pt)
}

/// Frame components `(dq.q^, dq.theta^, dp.q^, dp.theta^)` of a displacement `d` at `z`.
pub fn to_frame(z: &[f64; 4], d: &[f64; 4]) -> [f64; 4] {
    let (qh, th, ..) = frame(z);
    [
        d[0] * qh[0] + d[1] * qh[1],
        d[0] * th[0] + d[1] * th[1],
        d[2] * qh[0] + d[3] * qh[1],
        d[2] * th[0] + d[3] * th[1],
    ]
}

/// The displacement of frame components `f` at `z` (inverse of [`to_frame`]).
#[inline]
pub fn from_frame<T: Real>(qh: &[T; 2], th: &[T; 2], f: &[T; 4]) -> [T; 4] {
    [
        f[0] * qh[0] + f[1] * th[0],
        f[0] * qh[1] + f[1] * th[1],
        f[2] * qh[0] + f[3] * th[0],
        f[2] * qh[1] + f[3] * th[1],
    ]
}

/// `ln k` of a window `h` at `z` (`k = h / T_orb(z)`), and `ln a`.
#[inline]
fn ln_a_k<T: Real>(z: &[T; 4], h: T) -> Result<(T, T)> {
    let e = energy(z);
    if !(val(e) < 0.0) {
        return Err(Error::Escape {
            t: None,
            r: val((z[0] * z[0] + z[1] * z[1]).sqrt()),
            energy: val(e),
        });
    }
    let a = -(e * 2.0).recip();
    let t_orb = (a * a * a).sqrt() * std::f64::consts::TAU;
    Ok((a.ln(), (h / t_orb).ln()))
}

fn clip<T: Real>(x: T, r: (f64, f64)) -> T {
    if val(x) < r.0 {
        c(r.0)
    } else if val(x) > r.1 {
        c(r.1)
    } else {
        x
    }
}

impl Prior {
    /// `A_k` at `(ln a, ln k)`.
    #[inline]
    pub fn amplitude<T: Real>(&self, la: T, lk: T) -> [T; 4] {
        let la = clip(la, self.ln_a);
        let lk = clip(lk, self.ln_k);
        let mut out = [T::zero(); 4];
        for k in 0..4 {
            out[k] = (la * self.s[k] + lk * self.t[k] + self.c[k]).exp();
        }
        out
    }

    /// Fit the prior to residuals `res` (frame components) at `(ln a, ln k)` of each sample:
    /// per component, the log of the RMS in cells of a grid over the sample's range (12 in
    /// `ln a` by 6 in `ln k` when `with_k`, else 12), least squares in `(1, ln a[, ln k])`.
    pub fn fit(la: &[f64], lk: &[f64], res: &[[f64; 4]], with_k: bool) -> Result<Prior> {
        let n = la.len();
        let range = |v: &[f64]| {
            v.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                })
        };
        let (ra, rk) = (range(la), range(lk));
        let (na, nk) = if with_k { (12, 6) } else { (12, 1) };
        let cell = |x: f64, r: (f64, f64), m: usize| {
            if r.1 > r.0 {
                (((x - r.0) / (r.1 - r.0) * m as f64) as usize).min(m - 1)
            } else {
                0
            }
        };
        let mut sums = vec![([0.0f64; 4], 0usize, 0.0f64, 0.0f64); na * nk];
        for i in 0..n {
            let j = cell(la[i], ra, na) * nk + if with_k { cell(lk[i], rk, nk) } else { 0 };
            let s = &mut sums[j];
            for k in 0..4 {
                s.0[k] += res[i][k] * res[i][k];
            }
            s.1 += 1;
            s.2 += la[i];
            s.3 += lk[i];
        }
        let cells: Vec<_> = sums.into_iter().filter(|s| s.1 >= 4).collect();
        let nv = if with_k { 3 } else { 2 };
        if cells.len() < nv + 1 {
            return Err(Error::msg("amplitude prior: too few filled cells to fit"));
        }
        let x = DMatrix::from_fn(cells.len(), nv, |i, j| match j {
            0 => 1.0,
            1 => cells[i].2 / cells[i].1 as f64,
            _ => cells[i].3 / cells[i].1 as f64,
        });
        let mut p = Prior {
            c: [0.0; 4],
            s: [0.0; 4],
            t: [0.0; 4],
            ln_a: ra,
            ln_k: if with_k { rk } else { (rk.0, rk.0.max(rk.1)) },
        };
        for k in 0..4 {
            let y = DVector::from_fn(cells.len(), |i, _| {
                let ms = cells[i].0[k] / cells[i].1 as f64;
                0.5 * ms.max(1e-300).ln()
            });
            let sol = x
                .clone()
                .svd(true, true)
                .solve(&y, 1e-12)
                .map_err(|e| Error::msg(format!("amplitude prior fit: {e}")))?;
            p.c[k] = sol[0];
            p.s[k] = sol[1];
            p.t[k] = if with_k { sol[2] } else { 0.0 };
        }
        Ok(p)
    }

    pub fn to_vec(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(16);
        v.extend_from_slice(&self.c);
        v.extend_from_slice(&self.s);
        v.extend_from_slice(&self.t);
        v.extend_from_slice(&[self.ln_a.0, self.ln_a.1, self.ln_k.0, self.ln_k.1]);
        v
    }

    pub fn from_slice(v: &[f64]) -> Result<Prior> {
        if v.len() != 16 || v.iter().any(|x| !x.is_finite()) {
            return Err(Error::msg("amplitude prior: expected 16 finite values"));
        }
        let a4 = |o: usize| [v[o], v[o + 1], v[o + 2], v[o + 3]];
        Ok(Prior {
            c: a4(0),
            s: a4(4),
            t: a4(8),
            ln_a: (v[12], v[13]),
            ln_k: (v[14], v[15]),
        })
    }
}

/// The learned field `A rho_theta` of a window.
#[derive(Debug)]
pub struct ResidualField {
    pub net: Mlp,
    pub input: InputBox,
    pub prior: Prior,
}

impl ResidualField {
    /// Scaled network inputs at `z` for window `h`, and the frame of `z`.
    #[inline]
    fn inputs<T: Real>(&self, z: &[T; 4], lk: T) -> ([T; 4], usize, [T; 2], [T; 2]) {
        let (u3, qh, th) = self.input.invariants(z);
        let u = [u3[0], u3[1], u3[2], T::zero()];
        self.with_lnk(u, lk, qh, th)
    }

    #[inline]
    fn with_lnk<T: Real>(
        &self,
        mut u: [T; 4],
        lk: T,
        qh: [T; 2],
        th: [T; 2],
    ) -> ([T; 4], usize, [T; 2], [T; 2]) {
        match self.input.lnk {
            Some((lo, hi)) => {
                u[3] = (lk - lo) * (2.0 / (hi - lo)) - 1.0;
                (u, 4, qh, th)
            }
            None => (u, 3, qh, th),
        }
    }

    /// Network inputs of a state (f64, for training).
    pub fn inputs_f64(&self, z: &[f64; 4], h: f64) -> Result<Vec<f64>> {
        let (_, lk) = ln_a_k(z, h)?;
        let (u, n, ..) = self.inputs(z, lk);
        Ok(u[..n].to_vec())
    }

    /// The prior amplitudes of a state (f64, for training).
    pub fn amplitudes_f64(&self, z: &[f64; 4], h: f64) -> Result<[f64; 4]> {
        let (la, lk) = ln_a_k(z, h)?;
        Ok(self.prior.amplitude(la, lk))
    }

    /// `A rho_theta(x(w))` in Cartesian components at `w`.
    pub fn eval<T: Real>(&self, w: &[T; 4], h: T) -> Result<[T; 4]> {
        let (la, lk) = ln_a_k(w, h)?;
        let (u, n, qh, th) = self.inputs(w, lk);
        let mut o = [T::zero(); 4];
        self.net.forward(&u[..n], &mut o);
        let amp = self.prior.amplitude(la, lk);
        let f = [o[0] * amp[0], o[1] * amp[1], o[2] * amp[2], o[3] * amp[3]];
        Ok(from_frame(&qh, &th, &f))
    }
}
