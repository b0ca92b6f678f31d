//! The likelihood's data term by per-block moments (issue 31.1): a chi^2 whose cost does not
//! grow with the sample count.
//!
//! Inside window `n` the model phase is the cubic Hermite of `likelihood::dense_phase`: a cubic
//! polynomial in the sample time. With white noise (diagonal whitening `w_i`),
//! `chi^2 = sum_i w_i^2 (m(t_i) - d_i)^2` over the samples of one window is then a quadratic
//! form in the cubic's four coefficients, whose matrix and vector are moments of the sample
//! times and the data: `sum w^2 t^k` (k <= 6), `sum w^2 d t^k` (k <= 3) and `sum w^2 d^2`.
//! Computed once per data set, they make one evaluation cost O(windows), not O(samples).
//!
//! Two things make the plain moments unusable, and this module's layout answers both:
//!
//! - **Samples move across window edges.** The model's windows sit at model times; a sample
//!   sits at `s t_i` with the fitted time scale `s`, and the windows themselves move with the
//!   drag and the coupling. So the moments cannot be per window. They are per *block*: a fixed
//!   partition of the samples (the windows of the model at the joint's starting point, mapped
//!   to data time), with prefix sums inside each block. A window's samples are found by
//!   bisection on `s t_i` against its edges (the same comparison as `likelihood::dense_phase`'s, so
//!   every sample lands in the same window); a window then covers a few block pieces, each a
//!   difference of two prefix sums.
//! - **Cancellation.** The phase runs to ~1e4 rad while a residual is ~1e-2, so
//!   `sum d^2 - 2 sum d m + sum m^2` would lose twelve digits. Each block therefore carries
//!   a reference cubic `q_b` (the least-squares cubic of the data over the block), the moments
//!   are of the small remainder `e_i = d_i - q_b(u_i)`, and the model enters as the cubic
//!   `p = m - q_b` (its coefficients are differences of nearby numbers, computed once per
//!   piece). Times enter as the block's own coordinate `u = (t - c_b) / l_b` in [-1, 1], so
//!   the powers up to u^6 stay of order one. The terms of the quadratic form are then of the
//!   size of the chi^2 itself near a fit, and the sum agrees with the per-sample one to
//!   rounding (test `moments_chi2_equals_the_sample_sum`: 1e-12 relative measured on the
//!   paper's injection, at the injection, at a time scale that moves samples across edges,
//!   and far off).
//!
//! Everything is generic over [`Real`]: with dual parameters the same code gives the exact
//! gradient of chi^2 (issue 31.4), the moments being constants.
//!
//! Banded (correlated) whitening mixes neighbouring samples and has no such reduction, nor
//! has the direct DOP853 model (its dense output is not a per-window cubic): there the joint
//! keeps the per-sample sum.

use crate::error::{Error, Result};
use crate::maps::chain::Chain;
use crate::physics::real::{c, val, Real};

/// Moment slots per prefix entry: `w^2 u^k` (k = 0..=6), `w^2 e u^k` (k = 0..=3), `w^2 e^2`.
const SLOTS: usize = 12;
const E0: usize = 7;
const EE: usize = 11;

/// The moments of one data set over a fixed partition into blocks.
#[derive(Clone)]
pub struct Moments {
    /// Block `b` holds samples `start[b] .. start[b + 1]`.
    start: Vec<usize>,
    /// Block centre and half-length (data time): `u = (t - centre) / half`.
    centre: Vec<f64>,
    half: Vec<f64>,
    /// The reference cubic of each block, coefficients of `u^0 .. u^3`.
    q: Vec<[f64; 4]>,
    /// Prefix sums inside each block: block `b`'s entry `j` (0 ..= its size) at
    /// `start[b] + b + j` sums its first `j` samples.
    pre: Vec<[f64; SLOTS]>,
    /// The sample times (data time), for locating window edges.
    t: Vec<f64>,
}

impl std::fmt::Debug for Moments {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Moments")
            .field("samples", &self.t.len())
            .field("blocks", &self.q.len())
            .finish()
    }
}

impl Moments {
    /// Moments of data `d` at times `t` with whitening weights `w` over the blocks whose
    /// first samples are `starts` (ascending, starting at 0; each block non-empty).
    pub fn new(t: &[f64], d: &[f64], w: &[f64], starts: &[usize]) -> Result<Moments> {
        let n = t.len();
        if d.len() != n || w.len() != n {
            return Err(Error::msg(
                "moments: times, data and weights differ in length",
            ));
        }
        let mut start: Vec<usize> = starts.to_vec();
        if start.first() != Some(&0) || start.windows(2).any(|p| p[1] <= p[0]) {
            return Err(Error::msg("moments: block starts must ascend from 0"));
        }
        if *start.last().unwrap() >= n {
            return Err(Error::msg("moments: a block starts past the last sample"));
        }
        start.push(n);
        let nb = start.len() - 1;
        let mut m = Moments {
            centre: Vec::with_capacity(nb),
            half: Vec::with_capacity(nb),
            q: Vec::with_capacity(nb),
            pre: Vec::with_capacity(n + nb),
            t: t.to_vec(),
            start,
        };
        for b in 0..nb {
            let (lo, hi) = (m.start[b], m.start[b + 1]);
            let (t0, t1) = (t[lo], t[hi - 1]);
            let centre = 0.5 * (t0 + t1);
            let half = (0.5 * (t1 - t0)).max(f64::MIN_POSITIVE);
            let u: Vec<f64> = t[lo..hi].iter().map(|&ti| (ti - centre) / half).collect();
            let q = ref_cubic(&u, &d[lo..hi]);
            let mut acc = [0.0; SLOTS];
            m.pre.push(acc);
            for (k, &uk) in u.iter().enumerate() {
                let i = lo + k;
                let w2 = w[i] * w[i];
                let e = d[i] - horner(&q, uk);
                let mut pw = w2;
                for slot in acc.iter_mut().take(E0) {
                    *slot += pw;
                    pw *= uk;
                }
                let mut pe = w2 * e;
                for slot in acc.iter_mut().skip(E0).take(4) {
                    *slot += pe;
                    pe *= uk;
                }
                acc[EE] += w2 * e * e;
                m.pre.push(acc);
            }
            m.centre.push(centre);
            m.half.push(half);
            m.q.push(q);
        }
        Ok(m)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// `sum_i w_i^2 (m(t_i) - d_i)^2` over the first `n` samples, the model being the
    /// chain's cubic Hermite (endpoint phases `phi`, angular velocities `rate`, from
    /// the likelihood's `endpoint_phases`) at model
    /// times `s t_i`, plus `phi0`. The windows hold the samples exactly as
    /// the likelihood's `dense_phase` assigns them.
    pub fn chi2<T: Real>(
        &self,
        ch: &Chain<T>,
        phi: &[T],
        rate: &[T],
        s: T,
        phi0: T,
        n: usize,
    ) -> Result<T> {
        let n = n.min(self.len());
        let nw = ch.windows();
        if n == 0 {
            return Ok(T::zero());
        }
        let sv = val(s);
        let t_last = val(ch.t[nw]);
        let last = sv * self.t[n - 1];
        if !(last <= t_last * (1.0 + 1e-14)) || !last.is_finite() {
            return Err(Error::msg(format!(
                "a sample's model time {last:.6} lies past the model chain's end {t_last:.6}"
            )));
        }
        // the first sample index at model time >= edge (dense_phase's `t[n+1] <= tv` moves a
        // sample on, so an edge belongs to the later window), by a galloping search from the
        // previous edge: a window holds tens to hundreds of samples, and a bisection over
        // the whole tail would miss the cache ~20 times per window (measured: 4 ms of 14 at
        // 761k samples on one-orbit windows)
        let index_at = |edge: f64, from: usize| -> usize {
            let below = |i: usize| sv * self.t[i] < edge;
            let mut step = 1usize;
            let mut lo_i = from;
            loop {
                let probe = lo_i + step;
                if probe >= n || !below(probe) {
                    let hi_i = probe.min(n);
                    return lo_i + self.t[lo_i..hi_i].partition_point(|&ti| sv * ti < edge);
                }
                lo_i = probe;
                step *= 2;
            }
        };
        let mut total = T::zero();
        let mut lo = 0usize;
        let mut b = 0usize;
        for w in 0..nw {
            if lo >= n {
                break;
            }
            let hi = if w + 1 == nw {
                n
            } else {
                index_at(val(ch.t[w + 1]), lo)
            };
            if hi == lo {
                continue;
            }
            let h = ch.t[w + 1] - ch.t[w];
            let dphi = phi[w + 1] - phi[w];
            let (hr0, hr1) = (h * rate[w], h * rate[w + 1]);
            // the Hermite cubic in sigma = (s t - t_w) / h
            let a = [
                phi[w] + phi0,
                hr0,
                dphi * 3.0 - hr0 * 2.0 - hr1,
                hr0 + hr1 - dphi * 2.0,
            ];
            let inv_h = h.recip();
            let mut i = lo;
            while i < hi {
                while self.start[b + 1] <= i {
                    b += 1;
                }
                let j = hi.min(self.start[b + 1]);
                // sigma = alpha + beta u over this block
                let alpha = (s * self.centre[b] - ch.t[w]) * inv_h;
                let beta = s * (self.half[b]) * inv_h;
                let (a2, a3) = (alpha * alpha, alpha * alpha * alpha);
                let q = &self.q[b];
                let p0 = a[0] + a[1] * alpha + a[2] * a2 + a[3] * a3 - q[0];
                let p1 = (a[1] + a[2] * alpha * 2.0 + a[3] * a2 * 3.0) * beta - q[1];
                let p2 = (a[2] + a[3] * alpha * 3.0) * (beta * beta) - q[2];
                let p3 = a[3] * (beta * beta * beta) - q[3];
                let p = [p0, p1, p2, p3];
                let (m_lo, m_hi) = (&self.pre[i + b], &self.pre[j + b]);
                let mom = |k: usize| m_hi[k] - m_lo[k];
                // p^T M p - 2 p . E + E2, M_jk = sum w^2 u^(j+k)
                let mut quad = T::zero();
                for (jj, pj) in p.iter().enumerate() {
                    let mut row = *pj * mom(2 * jj);
                    for (kk, pk) in p.iter().enumerate().skip(jj + 1) {
                        row += *pk * (mom(jj + kk) * 2.0);
                    }
                    quad += *pj * row;
                }
                let lin = p0 * mom(E0) + p1 * mom(E0 + 1) + p2 * mom(E0 + 2) + p3 * mom(E0 + 3);
                total += quad - lin * 2.0 + c::<T>(mom(EE));
                i = j;
            }
            lo = hi;
        }
        Ok(total)
    }
}

#[inline]
fn horner(q: &[f64; 4], u: f64) -> f64 {
    ((q[3] * u + q[2]) * u + q[1]) * u + q[0]
}

/// The unweighted least-squares cubic of `y` over `u` (fewer coefficients for fewer
/// samples). Only a reference for the remainders: any cubic near the data gives the same
/// chi^2; this one keeps the remainders at the data's own scatter.
fn ref_cubic(u: &[f64], y: &[f64]) -> [f64; 4] {
    let k = u.len().min(4);
    let mut out = [0.0; 4];
    if k == 0 {
        return out;
    }
    // normal equations on the (well-conditioned, |u| <= 1) monomials, solved by Gaussian
    // elimination with partial pivoting; a singular system falls back to the mean
    let mut a = [[0.0f64; 5]; 4];
    for (&ui, &yi) in u.iter().zip(y) {
        let mut pw = [1.0f64; 4];
        for j in 1..4 {
            pw[j] = pw[j - 1] * ui;
        }
        for r in 0..k {
            for cc in 0..k {
                a[r][cc] += pw[r] * pw[cc];
            }
            a[r][4] += pw[r] * yi;
        }
    }
    for col in 0..k {
        let piv = (col..k)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap();
        a.swap(col, piv);
        if !(a[col][col].abs() > 1e-12 * a[0][0].abs().max(f64::MIN_POSITIVE)) {
            let mean = y.iter().sum::<f64>() / y.len() as f64;
            return [mean, 0.0, 0.0, 0.0];
        }
        for r in col + 1..k {
            let f = a[r][col] / a[col][col];
            for cc in col..5 {
                a[r][cc] -= f * a[col][cc];
            }
        }
    }
    for r in (0..k).rev() {
        let mut v = a[r][4];
        for cc in r + 1..k {
            v -= a[r][cc] * out[cc];
        }
        out[r] = v / a[r][r];
    }
    if out.iter().all(|x| x.is_finite()) {
        out
    } else {
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        [mean, 0.0, 0.0, 0.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_cubic_fits_a_cubic_exactly() {
        let u: Vec<f64> = (0..9).map(|i| -1.0 + 0.25 * i as f64).collect();
        let y: Vec<f64> = u
            .iter()
            .map(|x| 3.0 - 2.0 * x + 0.5 * x * x + 0.25 * x * x * x)
            .collect();
        let q = ref_cubic(&u, &y);
        for (got, want) in q.iter().zip([3.0, -2.0, 0.5, 0.25]) {
            assert!((got - want).abs() < 1e-13, "{q:?}");
        }
        // two samples: a line through both
        let q = ref_cubic(&[-1.0, 1.0], &[1.0, 3.0]);
        assert!((horner(&q, -1.0) - 1.0).abs() < 1e-14 && (horner(&q, 1.0) - 3.0).abs() < 1e-14);
    }
}
