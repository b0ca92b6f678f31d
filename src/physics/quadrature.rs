//! Gauss–Legendre quadrature on [0, 1] and its spectral integration matrix.
//!
//! Nodes by Newton on the Legendre recurrence (exact to rounding for any n); the integration
//! matrix `S[k][j] = int_0^{s_k} l_j(s) ds` (Lagrange basis on the nodes) gives the
//! partial-window integrals `int_0^{s_k} f` from the node values, exactly for polynomials of
//! degree < n. Rules are cached per n.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// A Gauss–Legendre rule on [0, 1].
#[derive(Clone, Debug)]
pub struct GaussRule {
    /// Nodes in (0, 1), increasing.
    pub nodes: Vec<f64>,
    /// Weights, summing to 1.
    pub weights: Vec<f64>,
    /// `integ[k * n + j] = int_0^{nodes[k]} l_j(s) ds`.
    pub integ: Vec<f64>,
}

impl GaussRule {
    pub fn n(&self) -> usize {
        self.nodes.len()
    }
    /// `int_0^{nodes[k]} l_j`.
    #[inline]
    pub fn s(&self, k: usize, j: usize) -> f64 {
        self.integ[k * self.nodes.len() + j]
    }
}

/// Legendre P_n and P_n' at x in [-1, 1].
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    let dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, dp)
}

fn build(n: usize) -> GaussRule {
    assert!(n >= 1 && n <= 512, "Gauss rule size {n} out of range");
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n {
        // Chebyshev-like initial guess, descending
        let mut t = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        for _ in 0..100 {
            let (p, dp) = legendre(n, t);
            let dt = p / dp;
            t -= dt;
            if dt.abs() < 1e-16 {
                break;
            }
        }
        let (_, dp) = legendre(n, t);
        x[i] = t;
        w[i] = 2.0 / ((1.0 - t * t) * dp * dp);
    }
    // map to [0, 1], increasing
    let mut nodes: Vec<f64> = x.iter().rev().map(|t| 0.5 * (t + 1.0)).collect();
    let weights: Vec<f64> = w.iter().rev().map(|v| 0.5 * v).collect();
    for v in nodes.iter_mut() {
        *v = v.clamp(0.0, 1.0);
    }
    // integration matrix: int_0^{s_k} l_j(s) ds, by an m-point Gauss rule on [0, s_k]
    // (exact: l_j has degree n-1).
    let m = n.div_ceil(2) + 1;
    let (sub_x, sub_w) = if m == n {
        (nodes.clone(), weights.clone())
    } else {
        let r = build_plain(m);
        (r.0, r.1)
    };
    let mut integ = vec![0.0; n * n];
    for k in 0..n {
        let sk = nodes[k];
        for (q, &u) in sub_x.iter().enumerate() {
            let s = u * sk;
            let wq = sub_w[q] * sk;
            for j in 0..n {
                let mut l = 1.0;
                for i in 0..n {
                    if i != j {
                        l *= (s - nodes[i]) / (nodes[j] - nodes[i]);
                    }
                }
                integ[k * n + j] += wq * l;
            }
        }
    }
    GaussRule {
        nodes,
        weights,
        integ,
    }
}

fn build_plain(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut xs = Vec::with_capacity(n);
    let mut ws = Vec::with_capacity(n);
    for i in 0..n {
        let mut t = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        for _ in 0..100 {
            let (p, dp) = legendre(n, t);
            let dt = p / dp;
            t -= dt;
            if dt.abs() < 1e-16 {
                break;
            }
        }
        let (_, dp) = legendre(n, t);
        xs.push(0.5 * (t + 1.0));
        ws.push(1.0 / ((1.0 - t * t) * dp * dp));
    }
    xs.reverse();
    ws.reverse();
    (xs, ws)
}

/// The cached n-point rule on [0, 1] (a per-thread cache in front of a shared one, so the
/// hot path takes no lock).
pub fn gauss(n: usize) -> Arc<GaussRule> {
    thread_local! {
        static LOCAL: std::cell::RefCell<HashMap<usize, Arc<GaussRule>>> = std::cell::RefCell::new(HashMap::new());
    }
    if let Some(r) = LOCAL.with(|c| c.borrow().get(&n).cloned()) {
        return r;
    }
    static CACHE: OnceLock<Mutex<HashMap<usize, Arc<GaussRule>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    let r = cache
        .lock()
        .unwrap()
        .entry(n)
        .or_insert_with(|| Arc::new(build(n)))
        .clone();
    LOCAL.with(|c| c.borrow_mut().insert(n, r.clone()));
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn integrates_polynomials_exactly() {
        for n in [1, 2, 5, 8, 16, 33] {
            let r = gauss(n);
            let sw: f64 = r.weights.iter().sum();
            assert!((sw - 1.0).abs() < 1e-14);
            // int_0^1 s^(2n-1) = 1/(2n)
            let d = 2 * n - 1;
            let q: f64 = r
                .nodes
                .iter()
                .zip(&r.weights)
                .map(|(s, w)| w * s.powi(d as i32))
                .sum();
            assert!((q - 1.0 / (2 * n) as f64).abs() < 1e-13, "n={n} q={q}");
            // partial integrals of s^(n-1): s_k^n / n
            for k in 0..n {
                let v: f64 = (0..n)
                    .map(|j| r.s(k, j) * r.nodes[j].powi(n as i32 - 1))
                    .sum();
                let exact = r.nodes[k].powi(n as i32) / n as f64;
                assert!((v - exact).abs() < 1e-13, "n={n} k={k}");
            }
        }
    }
}
