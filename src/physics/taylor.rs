//! Truncated power-series (Taylor-series) arithmetic.
//!
//! A series is its coefficient slice `a[k]`, `a(t) = sum_k a[k] t^k`. The `*_k` functions
//! compute coefficient `k` of a result from coefficients `0..=k` of the operands and `0..k`
//! of the result itself, so that a Taylor integrator can build every series one order at a
//! time (`(k+1) z_{k+1} = [f(z(t))]_k`). Powers use J.C.P. Miller's recurrence:
//! `b = a^alpha`: `k a_0 b_k = sum_{j=1..k} (alpha j - (k - j)) a_j b_{k-j}`.
//! [`Series`] wraps the same recurrences for whole truncated `f64` series. Generic over
//! [`Real`], so dual numbers carry derivatives through every coefficient.

use crate::physics::real::Real;

/// Coefficient `k` of `a * b`.
#[inline(always)]
pub fn mul_k<T: Real>(a: &[T], b: &[T], k: usize) -> T {
    let mut s = a[0] * b[k];
    for j in 1..=k {
        s += a[j] * b[k - j];
    }
    s
}

/// Coefficient `k` of `c = a / b` (uses `c[0..k]`; `b[0] != 0`).
#[inline(always)]
pub fn div_k<T: Real>(a: &[T], b: &[T], c: &[T], k: usize) -> T {
    let mut s = a[k];
    for j in 1..=k {
        s -= b[j] * c[k - j];
    }
    s / b[0]
}

/// Coefficient `k` of `b = a^alpha` (Miller; uses `b[0..k]`; `a[0] > 0`).
#[inline(always)]
pub fn pow_k<T: Real>(a: &[T], alpha: f64, b: &[T], k: usize) -> T {
    if k == 0 {
        return a[0].powf(alpha);
    }
    let mut s = T::zero();
    for j in 1..=k {
        s += a[j] * b[k - j] * (alpha * j as f64 - (k - j) as f64);
    }
    s / (a[0] * k as f64)
}

/// [`pow_k`] with an exponent of type `T` (derivatives in the exponent).
#[inline(always)]
pub fn powt_k<T: Real>(a: &[T], alpha: T, b: &[T], k: usize) -> T {
    if k == 0 {
        return (alpha * a[0].ln()).exp();
    }
    let mut s = T::zero();
    for j in 1..=k {
        s += a[j] * b[k - j] * (alpha * j as f64 - (k - j) as f64);
    }
    s / (a[0] * k as f64)
}

/// Coefficient `k` of `b = exp(a)` (uses `b[0..k]`).
#[inline(always)]
pub fn exp_k<T: Real>(a: &[T], b: &[T], k: usize) -> T {
    if k == 0 {
        return a[0].exp();
    }
    let mut s = T::zero();
    for j in 1..=k {
        s += a[j] * b[k - j] * j as f64;
    }
    s / k as f64
}

/// Coefficient `k` of `b = ln(a)` (uses `b[0..k]`; `a[0] > 0`).
#[inline(always)]
pub fn ln_k<T: Real>(a: &[T], b: &[T], k: usize) -> T {
    if k == 0 {
        return a[0].ln();
    }
    let mut s = a[k] * k as f64;
    for j in 1..k {
        s -= b[j] * a[k - j] * j as f64;
    }
    s / (a[0] * k as f64)
}

/// Coefficients `k` of `(s, c) = (sin a, cos a)` (uses `s[0..k]`, `c[0..k]`).
#[inline(always)]
pub fn sin_cos_k<T: Real>(a: &[T], s: &[T], c: &[T], k: usize) -> (T, T) {
    if k == 0 {
        return a[0].sin_cos();
    }
    let (mut ss, mut cc) = (T::zero(), T::zero());
    for j in 1..=k {
        let ja = a[j] * j as f64;
        ss += ja * c[k - j];
        cc -= ja * s[k - j];
    }
    (ss / k as f64, cc / k as f64)
}

/// Horner evaluation of `sum_k a[k] t^k`.
#[inline(always)]
pub fn horner<T: Real>(a: &[T], t: T) -> T {
    let mut s = T::zero();
    for &v in a.iter().rev() {
        s = s * t + v;
    }
    s
}

/// A truncated power series with `n` coefficients (degree `n - 1`).
#[derive(Clone, Debug, PartialEq)]
pub struct Series(pub Vec<f64>);

impl Series {
    /// The constant `c`.
    pub fn constant(c: f64, n: usize) -> Self {
        let mut v = vec![0.0; n.max(1)];
        v[0] = c;
        Series(v)
    }
    /// The variable `t0 + t`.
    pub fn var(t0: f64, n: usize) -> Self {
        let mut s = Self::constant(t0, n);
        if n > 1 {
            s.0[1] = 1.0;
        }
        s
    }
    pub fn n(&self) -> usize {
        self.0.len()
    }
    pub fn eval(&self, t: f64) -> f64 {
        horner(&self.0, t)
    }
    pub fn add(&self, o: &Series) -> Series {
        Series(self.0.iter().zip(&o.0).map(|(a, b)| a + b).collect())
    }
    pub fn scale(&self, c: f64) -> Series {
        Series(self.0.iter().map(|a| a * c).collect())
    }
    pub fn mul(&self, o: &Series) -> Series {
        let n = self.n().min(o.n());
        Series((0..n).map(|k| mul_k(&self.0, &o.0, k)).collect())
    }
    /// `self / o`; `None` when `o[0] == 0`.
    pub fn div(&self, o: &Series) -> Option<Series> {
        if o.0[0] == 0.0 {
            return None;
        }
        let n = self.n().min(o.n());
        let mut c = vec![0.0; n];
        for k in 0..n {
            c[k] = div_k(&self.0, &o.0, &c, k);
        }
        Some(Series(c))
    }
    /// `self^alpha`; `None` unless `self[0] > 0`.
    pub fn powf(&self, alpha: f64) -> Option<Series> {
        if !(self.0[0] > 0.0) {
            return None;
        }
        let mut b = vec![0.0; self.n()];
        for k in 0..self.n() {
            b[k] = pow_k(&self.0, alpha, &b, k);
        }
        Some(Series(b))
    }
    pub fn exp(&self) -> Series {
        let mut b = vec![0.0; self.n()];
        for k in 0..self.n() {
            b[k] = exp_k(&self.0, &b, k);
        }
        Series(b)
    }
    /// `ln(self)`; `None` unless `self[0] > 0`.
    pub fn ln(&self) -> Option<Series> {
        if !(self.0[0] > 0.0) {
            return None;
        }
        let mut b = vec![0.0; self.n()];
        for k in 0..self.n() {
            b[k] = ln_k(&self.0, &b, k);
        }
        Some(Series(b))
    }
    pub fn sin_cos(&self) -> (Series, Series) {
        let n = self.n();
        let (mut s, mut c) = (vec![0.0; n], vec![0.0; n]);
        for k in 0..n {
            let (a, b) = sin_cos_k(&self.0, &s, &c, k);
            s[k] = a;
            c[k] = b;
        }
        (Series(s), Series(c))
    }
    /// Derivative in t (one coefficient fewer).
    pub fn deriv(&self) -> Series {
        Series((1..self.n()).map(|k| k as f64 * self.0[k]).collect())
    }
}
