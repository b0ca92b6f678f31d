//! Secular rate models `Edot_theta(a)` for the freed secular scalar (SPEC 5).
//!
//! A rate model maps parameters `theta` and the semi-major axis `a` to the missing energy
//! rate (negative: a loss). Applied after every window along the circular flux lock
//! `dL/dE = 1/omega`. Generic over [`Real`] in both parameters and state, so fits get exact
//! derivatives by forward-mode AD through the chained map.

use crate::physics::real::{c, Real};
use serde::{Deserialize, Serialize};

/// A family of secular energy rates.
pub trait RateModel: Send + Sync {
    /// Number of parameters.
    fn n_params(&self) -> usize;
    /// Parameter names, in order.
    fn names(&self) -> Vec<String>;
    /// `Edot(a)` for parameters `theta` (internal parameterisation).
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T;
    /// `Edot(a)` and its exact gradient in `theta` (written into `grad`, length `n_params`).
    fn edot_grad(&self, theta: &[f64], a: f64, grad: &mut [f64]) -> f64;
}

/// Power law `Edot = -kappa a^-(p+1)`, parameterised as `theta = (ln kappa, p)`: the
/// circular-orbit energy rate of the drag force `-kappa r^-p v`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PowerLaw;

impl PowerLaw {
    /// `(ln kappa, p)` from `(kappa, p)`.
    pub fn theta(kappa: f64, p: f64) -> [f64; 2] {
        [kappa.ln(), p]
    }
    /// `(kappa, p)` from `theta = (ln kappa, p)`.
    pub fn kappa_p(theta: &[f64]) -> (f64, f64) {
        (theta[0].exp(), theta[1])
    }
}

/// The paper's injected drag amplitude (SPEC 5: `-kappa r^-p v`, kappa = 3e-8, p = 1), the
/// unit of rates in reports.
pub const PAPER_KAPPA: f64 = 3e-8;

impl RateModel for PowerLaw {
    fn n_params(&self) -> usize {
        2
    }
    fn names(&self) -> Vec<String> {
        vec!["ln_kappa".into(), "p".into()]
    }
    #[inline]
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T {
        -((theta[0] - (theta[1] + c::<T>(1.0)) * a.ln()).exp())
    }
    fn edot_grad(&self, theta: &[f64], a: f64, grad: &mut [f64]) -> f64 {
        let e = self.edot(theta, a);
        grad[0] = e;
        grad[1] = -e * a.ln();
        e
    }
}

/// The span of `ln a` a free rate is defined on, mapped affinely onto `x` in [-1, 1].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogSpan {
    pub a_min: f64,
    pub a_max: f64,
}

impl LogSpan {
    /// `(centre, half-width)` of the span in `ln a`.
    fn affine(&self) -> (f64, f64) {
        let (l0, l1) = (self.a_min.ln(), self.a_max.ln());
        (0.5 * (l0 + l1), 0.5 * (l1 - l0))
    }
    /// `x(a)`, clamped to [-1, 1] (the rate is held constant in x outside the span).
    #[inline]
    pub fn x<T: Real>(&self, a: T) -> T {
        let (m, h) = self.affine();
        let x = (a.ln() - m) / h;
        if x.re() > 1.0 {
            T::one()
        } else if x.re() < -1.0 {
            -T::one()
        } else {
            x
        }
    }
    /// `(g0, g1)` with `ln(-Edot) = g0 + g1 x` equal to the power law `-kappa a^-(p+1)`.
    pub fn line(&self, kappa: f64, p: f64) -> (f64, f64) {
        let (m, h) = self.affine();
        (kappa.ln() - (p + 1.0) * m, -(p + 1.0) * h)
    }
}

/// Chebyshev log-rate: `ln(-Edot) = sum_k c_k T_k(x)`, `x` the scaled `ln a` over `span`;
/// `theta = (c_0 .. c_{n-1})`. Any power law is exact with `n >= 2`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Chebyshev {
    pub n: usize,
    pub span: LogSpan,
}

impl Chebyshev {
    /// Coefficients of the power law `-kappa a^-(p+1)`.
    pub fn from_power_law(&self, kappa: f64, p: f64) -> Vec<f64> {
        let (g0, g1) = self.span.line(kappa, p);
        let mut th = vec![0.0; self.n];
        th[0] = g0;
        if self.n > 1 {
            th[1] = g1;
        }
        th
    }
}

impl RateModel for Chebyshev {
    fn n_params(&self) -> usize {
        self.n
    }
    fn names(&self) -> Vec<String> {
        (0..self.n).map(|k| format!("c{k}")).collect()
    }
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T {
        let x = self.span.x(a);
        let (mut t0, mut t1) = (T::one(), x);
        let mut g = theta[0];
        for (k, &ck) in theta.iter().enumerate().skip(1) {
            if k > 1 {
                let t2 = x * t1 * 2.0 - t0;
                t0 = t1;
                t1 = t2;
            }
            g += ck * t1;
        }
        -g.exp()
    }
    fn edot_grad(&self, theta: &[f64], a: f64, grad: &mut [f64]) -> f64 {
        let e = self.edot(theta, a);
        let x = self.span.x(a);
        let (mut t0, mut t1) = (1.0, x);
        for (k, g) in grad.iter_mut().enumerate().take(self.n) {
            *g = match k {
                0 => e,
                1 => e * x,
                _ => {
                    let t2 = 2.0 * x * t1 - t0;
                    t0 = t1;
                    t1 = t2;
                    e * t2
                }
            };
        }
        e
    }
}

/// Scale of the MLP's initial input weights (x spans [-1, 1]).
pub const INPUT_SCALE: f64 = 2.5;

/// Tanh MLP log-rate with a linear skip: `ln(-Edot) = b2 + s x + sum_j v_j tanh(w_j x + b_j)`,
/// `x` the scaled `ln a`; `theta = (b2, s, w_1..w_H, b_1..b_H, v_1..v_H)`, `2 + 3H` weights.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    pub hidden: usize,
    pub span: LogSpan,
}

impl Mlp {
    /// Weights whose skip is the power law `-kappa a^-(p+1)` and whose hidden layer is a
    /// seeded draw (`w, b ~ N(0, 1)`, `v ~ N(0, init_scale^2)`): deterministic for a seed.
    pub fn init(&self, kappa: f64, p: f64, seed: u64, init_scale: f64) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // Box–Muller from uniform draws (no extra distribution crate)
        let mut normal = || {
            let u1: f64 = rng.random::<f64>().max(1e-300);
            let u2: f64 = rng.random::<f64>();
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        };
        let (g0, g1) = self.span.line(kappa, p);
        let h = self.hidden;
        let mut th = vec![0.0; 2 + 3 * h];
        th[0] = g0;
        th[1] = g1;
        // input weights ~ N(0, 2.5^2) (each tanh bends within x in [-1, 1]) and each unit's
        // bend at a point c = tanh(N(0, 1) / 1.5) spread over the span (b = -w c), so the
        // units are not near-collinear lines (which leaves J^T J ill-conditioned)
        for j in 0..h {
            let w = INPUT_SCALE * normal();
            let c: f64 = (normal() / 1.5).tanh();
            th[2 + j] = w;
            th[2 + h + j] = -w * c;
        }
        for j in 0..h {
            th[2 + 2 * h + j] = init_scale * normal();
        }
        // keep the initial rate equal to the power law at the span's centre
        let mut bias = 0.0;
        for j in 0..h {
            bias += th[2 + 2 * h + j] * th[2 + h + j].tanh();
        }
        th[0] -= bias;
        th
    }
}

impl RateModel for Mlp {
    fn n_params(&self) -> usize {
        2 + 3 * self.hidden
    }
    fn names(&self) -> Vec<String> {
        let h = self.hidden;
        let mut v = vec!["b_out".to_string(), "skip".to_string()];
        v.extend((0..h).map(|j| format!("w{j}")));
        v.extend((0..h).map(|j| format!("b{j}")));
        v.extend((0..h).map(|j| format!("v{j}")));
        v
    }
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T {
        let h = self.hidden;
        let x = self.span.x(a);
        let mut g = theta[0] + theta[1] * x;
        for j in 0..h {
            g += theta[2 + 2 * h + j] * (theta[2 + j] * x + theta[2 + h + j]).tanh();
        }
        -g.exp()
    }
    fn edot_grad(&self, theta: &[f64], a: f64, grad: &mut [f64]) -> f64 {
        let h = self.hidden;
        let x = self.span.x(a);
        let mut g = theta[0] + theta[1] * x;
        for j in 0..h {
            let t = (theta[2 + j] * x + theta[2 + h + j]).tanh();
            let v = theta[2 + 2 * h + j];
            g += v * t;
            let dpre = v * (1.0 - t * t);
            grad[2 + j] = dpre * x;
            grad[2 + h + j] = dpre;
            grad[2 + 2 * h + j] = t;
        }
        grad[0] = 1.0;
        grad[1] = x;
        let e = -g.exp();
        for gk in grad.iter_mut().take(2 + 3 * h) {
            *gk *= e;
        }
        e
    }
}

/// The rate families a fit spec can choose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Rate {
    PowerLaw,
    Chebyshev(Chebyshev),
    Mlp(Mlp),
}

impl Rate {
    /// Spec name: `power-law`, `chebyshev`, `mlp`.
    pub fn kind(&self) -> &'static str {
        match self {
            Rate::PowerLaw => "power-law",
            Rate::Chebyshev(_) => "chebyshev",
            Rate::Mlp(_) => "mlp",
        }
    }
    /// Whether the rate is a free function of a (not a force law).
    pub fn is_free(&self) -> bool {
        !matches!(self, Rate::PowerLaw)
    }
    /// The family's size: Chebyshev coefficients or MLP hidden units (power law: 2).
    pub fn size(&self) -> usize {
        match self {
            Rate::PowerLaw => 2,
            Rate::Chebyshev(m) => m.n,
            Rate::Mlp(m) => m.hidden,
        }
    }
    /// The same family at another size (coefficients or hidden units).
    pub fn with_size(&self, n: usize) -> Rate {
        match *self {
            Rate::PowerLaw => Rate::PowerLaw,
            Rate::Chebyshev(m) => Rate::Chebyshev(Chebyshev { n, ..m }),
            Rate::Mlp(m) => Rate::Mlp(Mlp { hidden: n, ..m }),
        }
    }
    /// Max `|ln(Edot_a / Edot_b)|` over 64 points of the rate's own span (0 for the power
    /// law, which is not a free function): how far a step moved the recovered function.
    pub fn max_log_change(&self, a: &[f64], b: &[f64]) -> f64 {
        let span = match self {
            Rate::PowerLaw => return 0.0,
            Rate::Chebyshev(m) => m.span,
            Rate::Mlp(m) => m.span,
        };
        let (l0, l1) = (span.a_min.ln(), span.a_max.ln());
        (0..64)
            .map(|i| {
                let x = (l0 + (l1 - l0) * i as f64 / 63.0).exp();
                (self.edot(a, x) / self.edot(b, x)).ln().abs()
            })
            .fold(0.0, f64::max)
    }
    /// The prior group of each parameter. The MLP's output weights `v` are shrunk to 0
    /// (which holds the network at its power-law skip); its input weights and biases are
    /// anchored at their seeded draw (a prior centred at 0 there, the only curvature while
    /// `v = 0`, collapsed every unit: measured on a noisy fit, where the network then never
    /// left the line; without any, the Laplace band of a unit with small `v` is set by its
    /// near-flat input directions, whatever `v`). The output bias and skip, and every
    /// other family's parameters, are free.
    pub fn prior_groups(&self) -> Vec<PriorGroup> {
        match self {
            Rate::PowerLaw => vec![PriorGroup::Free; 2],
            Rate::Chebyshev(m) => vec![PriorGroup::Free; m.n],
            Rate::Mlp(m) => (0..2 + 3 * m.hidden)
                .map(|k| {
                    if k < 2 {
                        PriorGroup::Free
                    } else if k < 2 + 2 * m.hidden {
                        PriorGroup::Input
                    } else {
                        PriorGroup::Output
                    }
                })
                .collect(),
        }
    }
}

/// What a free rate's weight prior does with a parameter ([`Rate::prior_groups`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PriorGroup {
    /// No prior (flat).
    Free,
    /// `N(theta_start, model.input_prior^2)`: anchored at the seeded draw.
    Input,
    /// `N(0, tau^2)`, `tau` the spec's `model.weight_prior` or chosen by the evidence.
    Output,
}

impl RateModel for Rate {
    fn n_params(&self) -> usize {
        match self {
            Rate::PowerLaw => 2,
            Rate::Chebyshev(m) => m.n_params(),
            Rate::Mlp(m) => m.n_params(),
        }
    }
    fn names(&self) -> Vec<String> {
        match self {
            Rate::PowerLaw => PowerLaw.names(),
            Rate::Chebyshev(m) => m.names(),
            Rate::Mlp(m) => m.names(),
        }
    }
    #[inline]
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T {
        match self {
            Rate::PowerLaw => PowerLaw.edot(theta, a),
            Rate::Chebyshev(m) => m.edot(theta, a),
            Rate::Mlp(m) => m.edot(theta, a),
        }
    }
    fn edot_grad(&self, theta: &[f64], a: f64, grad: &mut [f64]) -> f64 {
        match self {
            Rate::PowerLaw => PowerLaw.edot_grad(theta, a, grad),
            Rate::Chebyshev(m) => m.edot_grad(theta, a, grad),
            Rate::Mlp(m) => m.edot_grad(theta, a, grad),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::system::{energy, ForceLaw};

    #[test]
    fn power_law_is_the_circular_energy_rate_of_the_drag_force() {
        // On a circle of radius a, F.v = -kappa a^-p v^2 = -kappa a^-(p+1).
        for (kappa, p) in [(3e-8, 1.0), (1e-6, -0.5), (2e-9, 3.0)] {
            let law = ForceLaw::none().with_drag(kappa, p);
            for a in [0.6, 0.8, 1.0] {
                let v = (1.0f64 / a).sqrt();
                let z = [a, 0.0, 0.0, v];
                let (edot, _) = law.fluxes(&z);
                let model = PowerLaw.edot(&PowerLaw::theta(kappa, p), a);
                assert!(
                    (edot - model).abs() < 1e-13 * edot.abs(),
                    "{edot} vs {model}"
                );
                assert!((energy(&z) + 0.5 / a).abs() < 1e-15);
            }
        }
    }

    /// `edot_grad` against forward-mode AD of `edot` for every family, and power laws exact.
    #[test]
    fn rate_gradients_match_ad_and_power_laws_are_exact() {
        use crate::physics::real::Dual64;
        let span = LogSpan {
            a_min: 0.55,
            a_max: 1.0,
        };
        let cheb = Chebyshev { n: 5, span };
        let mlp = Mlp { hidden: 4, span };
        let models = [
            (Rate::PowerLaw, PowerLaw::theta(3e-8, 1.0).to_vec()),
            (Rate::Chebyshev(cheb), vec![-17.0, -0.6, 0.1, -0.05, 0.02]),
            (Rate::Mlp(mlp), mlp.init(3e-8, 1.0, 7, 0.3)),
        ];
        for (m, th) in &models {
            for a in [0.56, 0.7, 0.93] {
                let mut g = vec![0.0; m.n_params()];
                let e = m.edot_grad(th, a, &mut g);
                assert!((e - m.edot(th, a)).abs() <= 1e-15 * e.abs());
                for k in 0..th.len() {
                    let td: Vec<Dual64> = th
                        .iter()
                        .enumerate()
                        .map(|(i, &x)| {
                            if i == k {
                                Dual64::new(x, 1.0)
                            } else {
                                Dual64::from(x)
                            }
                        })
                        .collect();
                    let d = m.edot(&td, Dual64::from(a)).eps;
                    assert!(
                        (d - g[k]).abs() <= 1e-12 * e.abs(),
                        "{} k={k}: {d:e} vs {:e}",
                        m.kind(),
                        g[k]
                    );
                }
            }
        }
        for (kappa, p) in [(3e-8, 1.0), (1e-7, 2.5)] {
            let th = cheb.from_power_law(kappa, p);
            let tm = mlp.init(kappa, p, 3, 0.0);
            for a in [0.56f64, 0.8, 1.0] {
                let want = -kappa * a.powf(-(p + 1.0));
                assert!((cheb.edot(&th, a) / want - 1.0).abs() < 1e-12);
                assert!((mlp.edot(&tm, a) / want - 1.0).abs() < 1e-12);
            }
        }
    }
}
