//! A fully connected tanh network in f64: `x -> tanh(W1 x + b1) -> ... -> W_L h + b_L`
//! (tanh on every hidden layer, the output layer linear).
//!
//! Three evaluations of one set of weights:
//! - [`Mlp::forward`]: one sample over any [`Real`] scalar, so a map that calls it can be
//!   chained with dual numbers (derivatives with respect to the inputs, forward mode);
//! - [`Mlp::loss_grad`]: a batch of f64 samples, a per-sample loss on the outputs, and the
//!   gradient with respect to every weight by reverse mode (backpropagation), in chunks of
//!   [`CHUNK`] samples on rayon, summed in chunk order (the same bits at any thread count);
//! - [`Mlp::forward_batch`]: the batched forward pass alone.
//!
//! Weights are stored layer by layer, each as its `out x in` matrix (row-major) then its `out`
//! biases.
//!
//! Own implementation against candle, measured on this 2-core machine (one training step of
//! a 3x64 tanh MLP: batch 256, f64, forward + MSE + backward + Adam; median of 5 x 500 steps
//! after 50 warm-up; `examples/nn_step.rs` for ours, a scratch crate for candle, both
//! starting from the same weights and data and giving the same losses to 12 digits over the
//! first 20 steps): ours 1,640–1,980 us per step on one thread and 1,660 on two (machine
//! busy, load ~2–4); candle-core 0.11.1 with candle-nn's AdamW 3,102 us on one thread (quiet)
//! and 4,732 on two (its threading slows this small problem down); burn 0.22.1 did not finish
//! building in 12 minutes. Decisive beyond the 1.6x: the forward pass over any [`Real`]
//! scalar (fits differentiate through the network by num-dual, which no tensor crate
//! evaluates) and the one-sample call inside a map (7–10 us here, no dispatch overhead).

use crate::error::{Error, Result};
use crate::physics::real::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Samples per chunk of a batched pass (fixed: the reduction order depends on it alone).
pub const CHUNK: usize = 64;
/// Widest layer evaluated on the stack by [`Mlp::forward`].
pub const STACK_WIDTH: usize = 128;

/// `C = A B + beta C` for row/column-strided f64 matrices (A: m x k, B: k x n, C: m x n,
/// C row-major with row stride n), by `matrixmultiply`, with every slice's extent checked.
#[allow(clippy::too_many_arguments)]
fn gemm(
    (m, k, n): (usize, usize, usize),
    a: &[f64],
    (rsa, csa): (usize, usize),
    b: &[f64],
    (rsb, csb): (usize, usize),
    beta: f64,
    c: &mut [f64],
) {
    let extent = |rows: usize, cols: usize, rs: usize, cs: usize| {
        if rows == 0 || cols == 0 {
            0
        } else {
            (rows - 1) * rs + (cols - 1) * cs + 1
        }
    };
    assert!(a.len() >= extent(m, k, rsa, csa));
    assert!(b.len() >= extent(k, n, rsb, csb));
    assert!(c.len() >= extent(m, n, n, 1));
    // SAFETY: the extents above bound every element the kernel reads or writes.
    unsafe {
        matrixmultiply::dgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// The sum of per-chunk `(loss, gradient)` parts in chunk order (the same bits whatever the
/// thread count that produced them).
pub(crate) fn sum_in_order(parts: Vec<(f64, Vec<f64>)>, np: usize) -> (f64, Vec<f64>) {
    let mut grad = vec![0.0; np];
    let mut total = 0.0;
    for (l, g) in parts {
        total += l;
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += b;
        }
    }
    (total, grad)
}

/// A tanh MLP.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    params: Vec<f64>,
}

/// Parameters of a network with layer widths `sizes` (input first, output last).
pub fn n_params(sizes: &[usize]) -> usize {
    sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
}

fn check_sizes(sizes: &[usize]) -> Result<()> {
    if sizes.len() < 2 || sizes.iter().any(|&n| n == 0 || n > 4096) {
        return Err(Error::domain(
            "network sizes",
            format!("{sizes:?}"),
            "need at least an input and an output width, each in 1..=4096",
        ));
    }
    Ok(())
}

impl Mlp {
    /// All weights zero.
    pub fn zeros(sizes: &[usize]) -> Result<Self> {
        check_sizes(sizes)?;
        Ok(Mlp {
            sizes: sizes.to_vec(),
            params: vec![0.0; n_params(sizes)],
        })
    }

    /// Glorot-uniform weights and zero biases from `seed` (ChaCha8); with `zero_last` the
    /// output layer starts at zero, so the network starts as the zero function.
    pub fn glorot(sizes: &[usize], seed: u64, zero_last: bool) -> Result<Self> {
        let mut m = Self::zeros(sizes)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nl = sizes.len() - 1;
        let mut off = 0;
        for l in 0..nl {
            let (ni, no) = (sizes[l], sizes[l + 1]);
            let lim = (6.0 / (ni + no) as f64).sqrt();
            for k in 0..ni * no {
                let u: f64 = rng.random::<f64>();
                m.params[off + k] = if zero_last && l == nl - 1 {
                    0.0
                } else {
                    lim * (2.0 * u - 1.0)
                };
            }
            off += ni * no + no;
        }
        Ok(m)
    }

    /// From stored weights (checked against the sizes).
    pub fn from_params(sizes: &[usize], params: Vec<f64>) -> Result<Self> {
        check_sizes(sizes)?;
        if params.len() != n_params(sizes) {
            return Err(Error::domain(
                "network weights",
                params.len(),
                &format!("a {sizes:?} network has {} weights", n_params(sizes)),
            ));
        }
        if let Some(i) = params.iter().position(|v| !v.is_finite()) {
            return Err(Error::domain(
                "network weights",
                format!("weight {i} = {}", params[i]),
                "weights must be finite",
            ));
        }
        Ok(Mlp {
            sizes: sizes.to_vec(),
            params,
        })
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    pub fn params(&self) -> &[f64] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }
    pub fn n_in(&self) -> usize {
        self.sizes[0]
    }
    pub fn n_out(&self) -> usize {
        *self.sizes.last().unwrap()
    }
    fn width_max(&self) -> usize {
        *self.sizes.iter().max().unwrap()
    }

    /// One sample over any scalar: `out = net(x)`. Widths up to [`STACK_WIDTH`] run on the
    /// stack (no allocation per call); wider networks allocate.
    pub fn forward<T: Real>(&self, x: &[T], out: &mut [T]) {
        assert_eq!(x.len(), self.n_in());
        assert_eq!(out.len(), self.n_out());
        #[cfg(target_arch = "x86_64")]
        if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f64>()
            && self.width_max() <= STACK_WIDTH
            && std::arch::is_x86_feature_detected!("avx2")
        {
            // the same code compiled for AVX2 (no FMA: the same operations in the same
            // order, so the same bits as the baseline build)
            // SAFETY: T is f64 (checked above), and AVX2 is present.
            unsafe {
                let x = &*(x as *const [T] as *const [f64]);
                let out = &mut *(out as *mut [T] as *mut [f64]);
                self.forward_avx2(x, out);
            }
            return;
        }
        if self.width_max() <= STACK_WIDTH {
            let mut a = [T::zero(); STACK_WIDTH];
            let mut z = [T::zero(); STACK_WIDTH];
            self.forward_in(x, out, &mut a, &mut z);
        } else {
            let wm = self.width_max();
            let mut a = vec![T::zero(); wm];
            let mut z = vec![T::zero(); wm];
            self.forward_in(x, out, &mut a, &mut z);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn forward_avx2(&self, x: &[f64], out: &mut [f64]) {
        let mut a = [0.0f64; STACK_WIDTH];
        let mut z = [0.0f64; STACK_WIDTH];
        self.forward_in(x, out, &mut a, &mut z);
    }

    #[inline(always)]
    fn forward_in<T: Real>(&self, x: &[T], out: &mut [T], a: &mut [T], z: &mut [T]) {
        a[..x.len()].copy_from_slice(x);
        let nl = self.sizes.len() - 1;
        let mut off = 0;
        for l in 0..nl {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let w = &self.params[off..off + ni * no];
            let b = &self.params[off + ni * no..off + ni * no + no];
            let chunks = ni / 4;
            let act = &a[..ni];
            for j in 0..no {
                let row = &w[j * ni..(j + 1) * ni];
                // four partial sums: vectorisable for f64, the same order for every scalar
                let mut s = [T::zero(); 4];
                for (ac, rc) in act.chunks_exact(4).zip(row.chunks_exact(4)) {
                    s[0] += ac[0] * rc[0];
                    s[1] += ac[1] * rc[1];
                    s[2] += ac[2] * rc[2];
                    s[3] += ac[3] * rc[3];
                }
                let mut acc = (s[0] + s[1]) + (s[2] + s[3]);
                for i in 4 * chunks..ni {
                    acc += act[i] * row[i];
                }
                acc += b[j];
                z[j] = if l + 1 < nl { acc.tanh() } else { acc };
            }
            a[..no].copy_from_slice(&z[..no]);
            off += ni * no + no;
        }
        out.copy_from_slice(&a[..self.n_out()]);
    }

    /// The f64 forward pass of one sample.
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.n_out()];
        self.forward(x, &mut out);
        out
    }

    /// Activations of one chunk (`m` samples, row-major): `acts[l]` is the input of layer l
    /// (`acts[0]` the samples, the last entry the outputs).
    fn chunk_forward(&self, xs: &[f64], m: usize) -> Vec<Vec<f64>> {
        let nl = self.sizes.len() - 1;
        let mut acts = Vec::with_capacity(nl + 1);
        acts.push(xs.to_vec());
        let mut off = 0;
        for l in 0..nl {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let w = &self.params[off..off + ni * no];
            let b = &self.params[off + ni * no..off + ni * no + no];
            let mut z = vec![0.0; m * no];
            for r in 0..m {
                z[r * no..(r + 1) * no].copy_from_slice(b);
            }
            // Z (m x no) += A (m x ni) W^T
            gemm((m, ni, no), &acts[l], (ni, 1), w, (1, ni), 1.0, &mut z);
            if l + 1 < nl {
                for v in z.iter_mut() {
                    *v = v.tanh();
                }
            }
            acts.push(z);
            off += ni * no + no;
        }
        acts
    }

    /// Outputs of `n` samples (`xs` row-major, `n x n_in`), row-major `n x n_out`.
    pub fn forward_batch(&self, xs: &[f64]) -> Vec<f64> {
        let ni = self.n_in();
        assert_eq!(xs.len() % ni, 0);
        let parts: Vec<Vec<f64>> = xs
            .par_chunks(CHUNK * ni)
            .map(|c| self.chunk_forward(c, c.len() / ni).pop().unwrap())
            .collect();
        parts.concat()
    }

    /// Sum of a per-sample loss over a batch and its gradient with respect to every weight.
    ///
    /// `xs` holds the samples row-major (`n x n_in`); `loss(i, out, dout)` gets sample i's
    /// output, returns its loss and writes d loss / d out into `dout`.
    pub fn loss_grad<F>(&self, xs: &[f64], loss: F) -> (f64, Vec<f64>)
    where
        F: Fn(usize, &[f64], &mut [f64]) -> f64 + Sync,
    {
        let ni = self.n_in();
        let no_out = self.n_out();
        assert_eq!(xs.len() % ni, 0);
        let np = self.params.len();
        let parts: Vec<(f64, Vec<f64>)> = xs
            .par_chunks(CHUNK * ni)
            .enumerate()
            .map(|(ci, c)| {
                let m = c.len() / ni;
                let acts = self.chunk_forward(c, m);
                let out = acts.last().unwrap();
                let mut d = vec![0.0; m * no_out];
                let mut lsum = 0.0;
                for r in 0..m {
                    lsum += loss(
                        ci * CHUNK + r,
                        &out[r * no_out..(r + 1) * no_out],
                        &mut d[r * no_out..(r + 1) * no_out],
                    );
                }
                let mut g = vec![0.0; np];
                self.chunk_backward(&acts, d, m, &mut g);
                (lsum, g)
            })
            .collect();
        sum_in_order(parts, np)
    }

    /// Backpropagate `d` (d loss / d outputs, `m x n_out`) through one chunk, adding the
    /// weight gradient into `g`.
    fn chunk_backward(&self, acts: &[Vec<f64>], mut d: Vec<f64>, m: usize, g: &mut [f64]) {
        let nl = self.sizes.len() - 1;
        let offs: Vec<usize> = (0..nl)
            .scan(0, |o, l| {
                let cur = *o;
                *o += self.sizes[l] * self.sizes[l + 1] + self.sizes[l + 1];
                Some(cur)
            })
            .collect();
        for l in (0..nl).rev() {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let off = offs[l];
            // d is d loss / d z_l (pre-activation of layer l's output)
            {
                let (gw, gb) = g[off..off + ni * no + no].split_at_mut(ni * no);
                // dW (no x ni) += D^T (no x m) A (m x ni)
                gemm((no, m, ni), &d, (1, no), &acts[l], (ni, 1), 1.0, gw);
                for r in 0..m {
                    for j in 0..no {
                        gb[j] += d[r * no + j];
                    }
                }
            }
            if l == 0 {
                break;
            }
            // dA (m x ni) = D (m x no) W (no x ni), then through tanh: (1 - a^2)
            let w = &self.params[off..off + ni * no];
            let mut da = vec![0.0; m * ni];
            gemm((m, no, ni), &d, (no, 1), w, (ni, 1), 0.0, &mut da);
            let a = &acts[l];
            for k in 0..m * ni {
                da[k] *= 1.0 - a[k] * a[k];
            }
            d = da;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::real::Dual64;

    /// The backpropagated gradient against central differences of the loss (each weight's
    /// finite difference carries O(h^2) ~ 1e-10 relative error: tolerance 1e-6).
    #[test]
    fn gradient_matches_finite_differences() {
        let net = Mlp::glorot(&[3, 7, 5, 2], 7, false).unwrap();
        let xs: Vec<f64> = (0..3 * 150)
            .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
            .collect();
        let target = |i: usize, k: usize| ((i + 3 * k) as f64 * 0.1).sin();
        let loss = |i: usize, o: &[f64], d: &mut [f64]| {
            let mut l = 0.0;
            for k in 0..o.len() {
                let e = o[k] - target(i, k);
                l += e * e;
                d[k] = 2.0 * e;
            }
            l
        };
        let (l0, g) = net.loss_grad(&xs, loss);
        let h = 1e-5;
        for p in (0..net.params.len()).step_by(3) {
            let mut a = net.clone();
            a.params[p] += h;
            let mut b = net.clone();
            b.params[p] -= h;
            let fd = (a.loss_grad(&xs, loss).0 - b.loss_grad(&xs, loss).0) / (2.0 * h);
            assert!(
                (fd - g[p]).abs() <= 1e-6 * (1.0 + g[p].abs()),
                "weight {p}: fd {fd} vs backprop {}",
                g[p]
            );
        }
        assert!(l0 > 0.0);
    }

    /// The batched forward pass and the one-sample pass agree (to rounding: different
    /// summation order), and the dual-number pass gives the input derivative.
    #[test]
    fn forward_paths_agree_and_differentiate() {
        let net = Mlp::glorot(&[3, 64, 64, 64, 4], 1, false).unwrap();
        let xs: Vec<f64> = (0..3 * 70)
            .map(|i| ((i * 13 % 29) as f64 / 14.0) - 1.0)
            .collect();
        let b = net.forward_batch(&xs);
        for s in 0..70 {
            let o = net.eval(&xs[3 * s..3 * s + 3]);
            for k in 0..4 {
                assert!((o[k] - b[4 * s + k]).abs() < 1e-13, "{s} {k}");
            }
        }
        let x = [0.1, -0.3, 0.7];
        let xd = [
            Dual64::new(x[0], 1.0),
            Dual64::from(x[1]),
            Dual64::from(x[2]),
        ];
        let mut od = [Dual64::from(0.0); 4];
        net.forward(&xd, &mut od);
        let h = 1e-6;
        let up = net.eval(&[x[0] + h, x[1], x[2]]);
        let dn = net.eval(&[x[0] - h, x[1], x[2]]);
        for k in 0..4 {
            let fd = (up[k] - dn[k]) / (2.0 * h);
            assert!((fd - od[k].eps).abs() < 1e-8, "{fd} vs {}", od[k].eps);
        }
    }

    /// Same gradient bits with one thread and with several.
    #[test]
    fn gradient_is_thread_count_independent() {
        let net = Mlp::glorot(&[3, 16, 16, 4], 3, false).unwrap();
        let xs: Vec<f64> = (0..3 * 300)
            .map(|i| ((i * 7 % 23) as f64 / 11.0) - 1.0)
            .collect();
        let loss = |_: usize, o: &[f64], d: &mut [f64]| {
            d.iter_mut().zip(o).for_each(|(d, o)| *d = 2.0 * o);
            o.iter().map(|o| o * o).sum()
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let four = rayon::ThreadPoolBuilder::new()
            .num_threads(4)
            .build()
            .unwrap();
        let a = one.install(|| net.loss_grad(&xs, loss));
        let b = four.install(|| net.loss_grad(&xs, loss));
        assert_eq!(a.0.to_bits(), b.0.to_bits());
        assert!(a
            .1
            .iter()
            .zip(&b.1)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}
