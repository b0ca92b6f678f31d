//! A symplectic neural flow on `R^{2N}` (canonical coordinates `(X, P)`, form `dX ^ dP`):
//! a composition of gradient modules, each the exact time-`t` flow of a learned separable,
//! time-dependent Hamiltonian, so the map is symplectic for every weight and every `t`
//! (SympNets' gradient modules, Jin et al. 2020, with the window time as an input).
//!
//! Layer `l` (even: "up", odd: "low") with weights `K` (`m x N`), `w`, `b`, `a` (each `m`):
//! - up:  `P <- P - tau grad_X N(X, t)`;  low: `X <- X + tau grad_P N(P, t)`;
//! - `N(y, t) = sum_k a_k ln cosh(K_k . y + w_k t + b_k)`, so
//!   `grad_y N = K^T (a . tanh(K y + w t + b))` (no second network: the gradient is explicit);
//! - `tau = amp t`, a fixed amplitude `amp` times the window time, so `Phi(0) = id`.
//!
//! Each layer is a shear `z <- z +- grad V(y)` of one half of the variables by a gradient of
//! the other half, hence symplectic; so is their composition. The window time enters `N` too
//! (a time-dependent Hamiltonian integrated exactly over `[0, t]`: its time integral is what
//! `tau N` represents).
//!
//! Three evaluations of one set of weights:
//! - [`SympNet::flow`]: one state over any [`Real`] scalar (maps chain it with dual numbers);
//! - [`SympNet::flow_rate`]: f64, the map and its time derivative `d Phi / dt` together
//!   (tangent propagated layer by layer), with a tape;
//! - [`SympNet::loss_grad`]: a batch of states and times, a loss on `(Phi, dPhi/dt)` and the
//!   gradient with respect to every weight by reverse mode through map and tangent (the
//!   loss of a physics residual `dPhi/dt - f(Phi)` needs derivatives of `grad N` with
//!   respect to the weights, written out below rather than by a second backpropagation),
//!   chunks of [`CHUNK`] samples on rayon summed in chunk order (the same
//!   bits at any thread count).
//!
//! Our own code: no Rust crate offers symplectic networks, and the maps need the one-state
//! pass over dual numbers (as [`Mlp`](super::Mlp)).

use super::mlp::CHUNK;
use crate::error::{Error, Result};
use crate::physics::real::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Widest module evaluated on the stack.
pub const MAX_WIDTH: usize = 128;

/// A composition of gradient modules on `R^{2N}`.
#[derive(Clone, Debug, PartialEq)]
pub struct SympNet {
    n: usize,
    width: usize,
    layers: usize,
    params: Vec<f64>,
}

/// The tape of one [`SympNet::flow_rate`]: each layer's input half `y` and its rate.
pub struct Tape {
    ys: Vec<f64>,
    yds: Vec<f64>,
}

impl SympNet {
    fn per_layer(n: usize, width: usize) -> usize {
        width * (n + 3)
    }

    fn check(n: usize, width: usize, layers: usize) -> Result<()> {
        if n == 0 || n > 16 || width == 0 || width > MAX_WIDTH || layers == 0 || layers > 256 {
            return Err(Error::domain(
                "symplectic network",
                format!("half-dimension {n}, width {width}, layers {layers}"),
                &format!("need 1..=16, 1..={MAX_WIDTH}, 1..=256"),
            ));
        }
        Ok(())
    }

    /// Random weights from `seed` (ChaCha8): `K` uniform with variance `1/N`, `w`, `b`
    /// uniform in `[-1, 1]`, `a` uniform in `[-a0, a0]` (`a0 = 0` starts at the identity).
    pub fn random(n: usize, width: usize, layers: usize, a0: f64, seed: u64) -> Result<Self> {
        Self::check(n, width, layers)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pl = Self::per_layer(n, width);
        let mut params = vec![0.0; pl * layers];
        let lim = (3.0 / n as f64).sqrt();
        for l in 0..layers {
            let p = &mut params[l * pl..(l + 1) * pl];
            let (k, rest) = p.split_at_mut(width * n);
            for x in k.iter_mut() {
                *x = lim * (2.0 * rng.random::<f64>() - 1.0);
            }
            for (i, x) in rest.iter_mut().enumerate() {
                let u = 2.0 * rng.random::<f64>() - 1.0;
                *x = if i < 2 * width { u } else { a0 * u };
            }
        }
        Ok(SympNet {
            n,
            width,
            layers,
            params,
        })
    }

    /// From stored weights (checked against the shape).
    pub fn from_params(n: usize, width: usize, layers: usize, params: Vec<f64>) -> Result<Self> {
        Self::check(n, width, layers)?;
        if params.len() != Self::per_layer(n, width) * layers {
            return Err(Error::domain(
                "symplectic network weights",
                params.len(),
                &format!(
                    "a {layers} x {width} network on R^{} has {} weights",
                    2 * n,
                    Self::per_layer(n, width) * layers
                ),
            ));
        }
        if params.iter().any(|x| !x.is_finite()) {
            return Err(Error::msg("symplectic network weights: non-finite value"));
        }
        Ok(SympNet {
            n,
            width,
            layers,
            params,
        })
    }

    /// `(half-dimension, width, layers)`.
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.n, self.width, self.layers)
    }
    pub fn params(&self) -> &[f64] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }

    fn layer(&self, l: usize) -> (&[f64], &[f64], &[f64], &[f64]) {
        let (n, m) = (self.n, self.width);
        let p = &self.params[l * Self::per_layer(n, m)..(l + 1) * Self::per_layer(n, m)];
        let (k, r) = p.split_at(m * n);
        let (w, r) = r.split_at(m);
        let (b, a) = r.split_at(m);
        (k, w, b, a)
    }

    /// `Phi(t)` applied in place to `(x, p)` (each of length N), over any scalar.
    pub fn flow<T: Real>(&self, t: T, amp: f64, x: &mut [T], p: &mut [T]) {
        let (n, m) = (self.n, self.width);
        assert!(x.len() == n && p.len() == n);
        let tau = t * amp;
        let mut s = [T::zero(); MAX_WIDTH];
        for l in 0..self.layers {
            let (k, w, b, a) = self.layer(l);
            let (y, z, sign) = if l % 2 == 0 {
                (&*x, &mut *p, -1.0)
            } else {
                (&*p, &mut *x, 1.0)
            };
            for i in 0..m {
                let mut u = t * w[i] + b[i];
                for j in 0..n {
                    u += y[j] * k[i * n + j];
                }
                s[i] = u.tanh() * a[i];
            }
            let mut g = [T::zero(); 16];
            for i in 0..m {
                for j in 0..n {
                    g[j] += s[i] * k[i * n + j];
                }
            }
            for j in 0..n {
                z[j] += tau * g[j] * sign;
            }
        }
    }

    /// f64 map and rate: `(x, p) -> Phi(t)`, `(xd, pd) -> d Phi/dt` (both in place; the rate
    /// starts from the caller's `xd, pd`, zero for a map of fixed initial data), and the tape.
    pub fn flow_rate(
        &self,
        t: f64,
        amp: f64,
        x: &mut [f64],
        p: &mut [f64],
        xd: &mut [f64],
        pd: &mut [f64],
    ) -> Tape {
        let (n, m) = (self.n, self.width);
        let mut tape = Tape {
            ys: Vec::with_capacity(n * self.layers),
            yds: Vec::with_capacity(n * self.layers),
        };
        let tau = amp * t;
        for l in 0..self.layers {
            let (k, w, b, a) = self.layer(l);
            let (y, yd, z, zd, sign) = if l % 2 == 0 {
                (&*x, &*xd, &mut *p, &mut *pd, -1.0)
            } else {
                (&*p, &*pd, &mut *x, &mut *xd, 1.0)
            };
            tape.ys.extend_from_slice(y);
            tape.yds.extend_from_slice(yd);
            let mut g = [0.0; 16];
            let mut gd = [0.0; 16];
            for i in 0..m {
                let (mut u, mut v) = (t * w[i] + b[i], w[i]);
                for j in 0..n {
                    u += y[j] * k[i * n + j];
                    v += yd[j] * k[i * n + j];
                }
                let s = u.tanh();
                let e = (1.0 - s * s) * v;
                for j in 0..n {
                    g[j] += a[i] * s * k[i * n + j];
                    gd[j] += a[i] * e * k[i * n + j];
                }
            }
            for j in 0..n {
                z[j] += sign * tau * g[j];
                zd[j] += sign * (amp * g[j] + tau * gd[j]);
            }
        }
        tape
    }

    /// Reverse pass of [`SympNet::flow_rate`]: given the adjoints of `(x, p, xd, pd)` at the
    /// output, add the weight gradient into `grad` (the adjoints are overwritten by those of
    /// the input).
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        t: f64,
        amp: f64,
        tape: &Tape,
        xb: &mut [f64],
        pb: &mut [f64],
        xdb: &mut [f64],
        pdb: &mut [f64],
        grad: &mut [f64],
    ) {
        let (n, m) = (self.n, self.width);
        let pl = Self::per_layer(n, m);
        let tau = amp * t;
        for l in (0..self.layers).rev() {
            let (k, w, b, a) = self.layer(l);
            let y = &tape.ys[l * n..(l + 1) * n];
            let yd = &tape.yds[l * n..(l + 1) * n];
            let (yb, ydb, zb, zdb, sign) = if l % 2 == 0 {
                (&mut *xb, &mut *xdb, &*pb, &*pdb, -1.0)
            } else {
                (&mut *pb, &mut *pdb, &*xb, &*xdb, 1.0)
            };
            let gl = &mut grad[l * pl..(l + 1) * pl];
            let (gk, r) = gl.split_at_mut(m * n);
            let (gw, r) = r.split_at_mut(m);
            let (gb, ga) = r.split_at_mut(m);
            // adjoints of g and gd
            let mut g_b = [0.0; 16];
            let mut gd_b = [0.0; 16];
            for j in 0..n {
                g_b[j] = sign * (tau * zb[j] + amp * zdb[j]);
                gd_b[j] = sign * tau * zdb[j];
            }
            for i in 0..m {
                let ki = &k[i * n..(i + 1) * n];
                let (mut u, mut v) = (t * w[i] + b[i], w[i]);
                let (mut kg, mut kgd) = (0.0, 0.0);
                for j in 0..n {
                    u += y[j] * ki[j];
                    v += yd[j] * ki[j];
                    kg += ki[j] * g_b[j];
                    kgd += ki[j] * gd_b[j];
                }
                let s = u.tanh();
                let d = 1.0 - s * s;
                let e = d * v;
                ga[i] += s * kg + e * kgd;
                let mut s_b = a[i] * kg;
                let e_b = a[i] * kgd;
                let v_b = d * e_b;
                s_b += -2.0 * s * v * e_b;
                let u_b = d * s_b;
                for j in 0..n {
                    gk[i * n + j] +=
                        a[i] * s * g_b[j] + a[i] * e * gd_b[j] + v_b * yd[j] + u_b * y[j];
                    ydb[j] += ki[j] * v_b;
                    yb[j] += ki[j] * u_b;
                }
                gw[i] += v_b + t * u_b;
                gb[i] += u_b;
            }
        }
    }

    /// Batched loss and weight gradient. Sample `j` starts at `(x_j, p_j)` (rows of
    /// `states`, each `2N` long: `x` then `p`) at time `ts[j]` with zero rate; `loss(j, out,
    /// rate, d_out, d_rate)` returns the sample's loss and writes its adjoints with respect
    /// to `Phi` and `d Phi/dt` (each `2N`).
    pub fn loss_grad<F>(&self, states: &[f64], ts: &[f64], amp: f64, loss: F) -> (f64, Vec<f64>)
    where
        F: Fn(usize, &[f64], &[f64], &mut [f64], &mut [f64]) -> f64 + Sync,
    {
        let n = self.n;
        assert_eq!(states.len(), ts.len() * 2 * n);
        let np = self.params.len();
        let parts: Vec<(f64, Vec<f64>)> = states
            .par_chunks(CHUNK * 2 * n)
            .enumerate()
            .map(|(ci, c)| {
                let mut g = vec![0.0; np];
                let mut lsum = 0.0;
                for (r, s) in c.chunks(2 * n).enumerate() {
                    let j = ci * CHUNK + r;
                    let t = ts[j];
                    let (mut x, mut p) = (s[..n].to_vec(), s[n..].to_vec());
                    let (mut xd, mut pd) = (vec![0.0; n], vec![0.0; n]);
                    let tape = self.flow_rate(t, amp, &mut x, &mut p, &mut xd, &mut pd);
                    let out: Vec<f64> = x.iter().chain(&p).copied().collect();
                    let rate: Vec<f64> = xd.iter().chain(&pd).copied().collect();
                    let mut ob = vec![0.0; 2 * n];
                    let mut rb = vec![0.0; 2 * n];
                    lsum += loss(j, &out, &rate, &mut ob, &mut rb);
                    let (xb, pb) = ob.split_at_mut(n);
                    let (xdb, pdb) = rb.split_at_mut(n);
                    self.backward(t, amp, &tape, xb, pb, xdb, pdb, &mut g);
                }
                (lsum, g)
            })
            .collect();
        super::mlp::sum_in_order(parts, np)
    }
}

/// `max |M^T J M - J|` for an `8 x 8` Jacobian `m` (`m[i][j] = d out_i / d in_j`) of a map on
/// `R^8` in canonical coordinates `(X, P)`, `J = [[0, I], [-I, 0]]`: zero to rounding for a
/// symplectic map.
pub fn symplectic_defect(m: &[[f64; 8]; 8]) -> f64 {
    let mut worst: f64 = 0.0;
    for a in 0..8 {
        for b in 0..8 {
            // (M^T J M)_ab = sum_i M_ia M_{i+4,b} - M_{i+4,a} M_ib
            let mut v = 0.0;
            for i in 0..4 {
                v += m[i][a] * m[i + 4][b] - m[i + 4][a] * m[i][b];
            }
            let j = if b == a + 4 {
                1.0
            } else if a == b + 4 {
                -1.0
            } else {
                0.0
            };
            worst = worst.max((v - j).abs());
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::real::{Dual64, DualSVec64};

    fn net() -> SympNet {
        SympNet::random(4, 7, 5, 0.5, 3).unwrap()
    }

    #[test]
    fn generic_flow_matches_the_taped_one_and_the_rate_is_the_time_derivative() {
        let s = net();
        let (t, amp) = (0.37, 0.8);
        let x0 = [0.3, -0.2, 0.9, 0.1];
        let p0 = [0.5, 0.4, -0.7, 0.2];
        let (mut x, mut p) = (x0, p0);
        s.flow(t, amp, &mut x, &mut p);
        let (mut x2, mut p2, mut xd, mut pd) = (x0, p0, [0.0; 4], [0.0; 4]);
        s.flow_rate(t, amp, &mut x2, &mut p2, &mut xd, &mut pd);
        for j in 0..4 {
            assert!((x[j] - x2[j]).abs() < 1e-15 && (p[j] - p2[j]).abs() < 1e-15);
        }
        // d/dt by a dual number through the generic pass (exact)
        let mut xt: [Dual64; 4] = std::array::from_fn(|j| Dual64::from(x0[j]));
        let mut pt: [Dual64; 4] = std::array::from_fn(|j| Dual64::from(p0[j]));
        s.flow(Dual64::new(t, 1.0), amp, &mut xt, &mut pt);
        for j in 0..4 {
            assert!((xt[j].eps - xd[j]).abs() < 1e-14, "{j}");
            assert!((pt[j].eps - pd[j]).abs() < 1e-14, "{j}");
        }
    }

    #[test]
    fn symplectic_for_random_weights() {
        // M^T J M = J to rounding, J = [[0, I], [-I, 0]], M by 8-lane forward mode
        for seed in 1..4 {
            let s = SympNet::random(4, 9, 6, 2.0, seed).unwrap();
            let z0 = [0.3, -0.2, 0.9, 0.1, 0.5, 0.4, -0.7, 0.2];
            let mut zd: [DualSVec64<8>; 8] =
                std::array::from_fn(|i| DualSVec64::<8>::from(z0[i]).derivative(i));
            let (x, p) = zd.split_at_mut(4);
            s.flow(DualSVec64::<8>::from(0.9), 1.3, x, p);
            let mut mm = [[0.0; 8]; 8];
            for i in 0..8 {
                let d = zd[i]
                    .eps
                    .unwrap_generic(nalgebra::Const::<8>, nalgebra::Const::<1>);
                for j in 0..8 {
                    mm[i][j] = d[j];
                }
            }
            let worst = symplectic_defect(&mm);
            assert!(worst < 1e-12, "seed {seed}: |M^T J M - J| = {worst:e}");
        }
    }

    #[test]
    fn weight_gradient_matches_central_differences() {
        // loss = c . Phi + e . dPhi/dt (linear, so the adjoints are the coefficients)
        let s = net();
        let st = [
            0.3, -0.2, 0.9, 0.1, 0.5, 0.4, -0.7, 0.2, 0.1, 0.2, 0.3, -0.4, 0.6, -0.1, 0.0, 0.5,
        ];
        let ts = [0.4, 0.9];
        let c = [0.3, -1.0, 0.2, 0.7, -0.4, 0.1, 0.9, -0.6];
        let e = [0.5, 0.2, -0.8, 0.1, 0.3, -0.9, 0.4, 0.6];
        let f = |net: &SympNet| {
            net.loss_grad(&st, &ts, 0.7, |_, o, r, ob, rb| {
                ob.copy_from_slice(&c);
                rb.copy_from_slice(&e);
                (0..8).map(|i| c[i] * o[i] + e[i] * r[i]).sum()
            })
        };
        let (_, g) = f(&s);
        let mut worst: f64 = 0.0;
        for i in (0..s.params.len()).step_by(3) {
            let h = 1e-6;
            let mut a = s.clone();
            a.params[i] += h;
            let mut b = s.clone();
            b.params[i] -= h;
            let fd = (f(&a).0 - f(&b).0) / (2.0 * h);
            worst = worst.max((fd - g[i]).abs() / (1.0 + g[i].abs()));
        }
        // central differences at h = 1e-6 carry ~1e-10 truncation and rounding
        assert!(worst < 1e-7, "worst relative gradient error {worst:e}");
    }
}
