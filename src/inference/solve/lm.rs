//! One bounded Levenberg–Marquardt for every least-squares fit: the endpoint RMS fits of
//! `optimise` beside this file (power laws and free rates, with their weight
//! prior) and the sample-time chi^2 of the noisy joint model of
//! `joint`. The problem ([`Problem`]: residuals, their Jacobian,
//! an optional quadratic weight prior, box bounds) is kept apart from the solver
//! ([`minimise`]) and from the stop rule ([`StopRule`]: [`FisherStep`] for the joint fit,
//! [`RelativeDecrease`] for the endpoint fits, which add their free-rate rules on top), and
//! every run keeps its own counts ([`LmRun`]).
//!
//! The solver is Moré's trust-region form of Levenberg–Marquardt (MINPACK's lmder, Moré
//! 1978), on the normal equations rather than a QR (the problems have at most a few dozen
//! parameters and thousands of residuals):
//! - scaling: `D = diag(d_k)`, `d_k^2` the largest diagonal `(J^T J + W)_kk` met so far
//!   (MINPACK's running column norms), so a step's size `||D dx||` does not depend on the
//!   parameters' units (ln kappa against a time scale known to 1e-7); an optional Levenberg
//!   floor ([`Options::floor`]) keeps a direction without curvature (an MLP unit's input
//!   weights while its output weight is zero) damped instead of singular;
//! - the step solves `(A + lambda D^2) dx = -g` (`A = J^T J + W`, `g = J^T r + W (x - m)`)
//!   with `lambda` the smallest damping whose step lies in the trust region `||D dx|| <=
//!   Delta` (to 10%): `lambda = 0`, the Gauss–Newton step, whenever that step lies inside.
//!   Damping `lambda diag(A)` with lambda adapted by the gain instead (what both fits did
//!   before) damps the weak directions of a correlated problem at every step: with the
//!   joint fit's correlations up to 0.998 the scaled normal matrix has eigenvalues of 2e-3
//!   and below, a step along them is cut by `e / (e + lambda)`, and lambda fell by at most 3
//!   per step, so the fit walked the kappa–p–eps ridge for 40 to 65 iterations. The region is
//!   about step length, not about curvature, so a well-modelled problem takes Gauss–Newton
//!   steps (quadratic convergence for small residual, linear at the rate of the residual
//!   curvature otherwise) whatever its conditioning;
//! - `Delta` starts at the Gauss–Newton step's length (the first step is Gauss–Newton's
//!   wherever it lowers the cost), doubles after a step whose gain ratio `rho` (actual over
//!   predicted decrease) is at least 0.75, and halves after a poor (`rho < 0.25`) or
//!   rejected step (MINPACK's interpolated factor in `[0.1, 0.5]` cut the region tenfold
//!   after most overshoots along the joint fit's curved kappa–p ridge: 35 iterations from
//!   the far start of paper-drag-noise against 25 with halving);
//! - bounds: a parameter on a bound whose descent direction points out of the box is held
//!   there for the iteration; a step that would cross a bound moves that parameter onto
//!   it and is re-solved for the others given the move (clamping alone can go uphill when
//!   the clamped part was compensating a correlated parameter). A fit whose optimum lies
//!   on a bound lands on it exactly and takes Gauss–Newton steps in the others;
//! - a step is accepted when it lowers the cost, every cost (the start's too) evaluated in
//!   plain f64 (a Jacobian's dual residuals differ from the plain ones in their last
//!   digits, 1e-9 relative in the joint fit's chi^2, which near the optimum is what is
//!   compared). When no step does at any of 40 trust radii, or the decrease the model
//!   predicts is below 1e-15 of the cost, the stop rule decides whether the point is a
//!   minimum.
//!
//! Geodesic acceleration (Transtrum & Sethna 2012: the step's second-order correction from
//! a finite difference of the residuals along it) was tried on the joint fit and dropped:
//! the accelerated steps gained more than the quadratic model predicted, the region grew
//! and the next step overshot, 60 iterations unconverged from paper-drag-noise's far start
//! (25 without), at two evaluations per trial.
//!
//! `J^T J` and `J^T r` are built in one place, [`normal_equations`], also behind the
//! instrument's Laplace covariance.

use crate::error::{Error, Result};
use crate::inference::stats::linalg::normal_equations;
use nalgebra::{DMatrix, DVector};

/// A residual vector and its Jacobian rows, `jac[i][k] = d r_i / d x_k`.
pub type Jacobian = (Vec<f64>, Vec<Vec<f64>>);

/// A least-squares problem: minimise `sum_i r_i(x)^2 + sum_k w_k (x_k - m_k)^2` within the
/// bounds.
pub trait Problem {
    /// `sum_i r_i(x)^2` (without the prior); `None` where the model fails.
    fn cost(&self, x: &[f64]) -> Option<f64>;
    /// The residuals and their Jacobian at `x`.
    fn jacobian(&self, x: &[f64]) -> Result<Jacobian>;
    /// Box bounds `[lo, hi]` of each parameter; empty: unbounded.
    fn bounds(&self) -> Vec<[f64; 2]> {
        Vec::new()
    }
    /// A quadratic weight prior added to the sum of squares.
    fn prior(&self) -> Option<&WeightPrior> {
        None
    }
}

/// A Gaussian weight prior on some parameters, as the penalty `sum_k w_k (theta_k - m_k)^2`
/// added to the sum of squared residuals (rad^2): `w_k = s^2 / tau_k^2` for a prior
/// `theta_k ~ N(m_k, tau_k^2)` under residuals of scale `s` (0 where a parameter is free).
#[derive(Clone, Debug, PartialEq)]
pub struct WeightPrior {
    pub w: Vec<f64>,
    /// The prior means (the anchors; 0 for a shrinkage prior).
    pub mean: Vec<f64>,
    /// The number of residuals (the penalty enters the mean square as `penalty / n_res`).
    pub n_res: usize,
}

impl WeightPrior {
    pub fn penalty(&self, th: &[f64]) -> f64 {
        self.w
            .iter()
            .zip(&self.mean)
            .zip(th)
            .map(|((w, m), x)| w * (x - m) * (x - m))
            .sum()
    }
    /// The penalty's gradient, `2 w_k (theta_k - m_k)`.
    pub fn gradient(&self, th: &[f64]) -> Vec<f64> {
        self.w
            .iter()
            .zip(&self.mean)
            .zip(th)
            .map(|((w, m), x)| 2.0 * w * (x - m))
            .collect()
    }
    /// The penalty's share of the mean square, and its gradient.
    pub fn ms_part(&self, th: &[f64]) -> (f64, Vec<f64>) {
        let n = self.n_res.max(1) as f64;
        (
            self.penalty(th) / n,
            self.gradient(th).into_iter().map(|g| g / n).collect(),
        )
    }
}

/// One Levenberg–Marquardt run.
#[derive(Clone, Debug)]
pub struct LmRun {
    /// The parameters at the end.
    pub x: Vec<f64>,
    /// The cost there: the sum of squares plus the prior's penalty.
    pub chi2: f64,
    pub iterations: u64,
    pub converged: bool,
    pub status: String,
    /// Cost evaluations (trial steps) and Jacobian evaluations.
    pub evals: u64,
    pub jacobians: u64,
}

impl LmRun {
    /// A run not yet started, at `x0`.
    fn start(x0: &[f64]) -> Self {
        LmRun {
            x: x0.to_vec(),
            chi2: f64::INFINITY,
            iterations: 0,
            converged: false,
            status: String::new(),
            evals: 0,
            jacobians: 0,
        }
    }
}

/// What a stop rule sees after an accepted step.
pub struct Accepted<'a> {
    /// The iteration that took the step (from 1).
    pub iteration: u64,
    pub x_old: &'a [f64],
    pub x: &'a [f64],
    /// `x - x_old` (after the projection onto the bounds).
    pub step: &'a [f64],
    /// The cost before and after (sum of squares plus the prior's penalty).
    pub cost_old: f64,
    pub cost: f64,
    /// The number of residuals.
    pub n_res: usize,
    /// `J^T J + W` at `x_old`.
    pub normal: &'a DMatrix<f64>,
    /// The damping of the step (`0`: Gauss–Newton).
    pub lambda: f64,
}

impl Accepted<'_> {
    /// `dx^T A dx`: the step's length on the normal matrix's metric (the chi^2 a step of
    /// that size is worth).
    pub fn metric(&self) -> f64 {
        let s = DVector::from_column_slice(self.step);
        (s.transpose() * self.normal * &s)[(0, 0)]
    }
}

/// What a stop rule sees when no step lowers the cost.
pub struct Stalled<'a> {
    pub iteration: u64,
    pub x: &'a [f64],
    pub cost: f64,
    pub n_res: usize,
    /// `J^T J + W` and the gradient's half `J^T r + W (x - m)` at `x`.
    pub normal: &'a DMatrix<f64>,
    pub gradient: &'a DVector<f64>,
    /// The parameters not held on a bound.
    pub free: &'a [bool],
}

impl Stalled<'_> {
    /// The Newton decrement `g^T A^-1 g` over the parameters not held on a bound (twice
    /// the decrease the quadratic model still promises); `None` where that part of `A` is
    /// singular.
    pub fn newton_decrement(&self) -> Option<f64> {
        let idx: Vec<usize> = (0..self.free.len()).filter(|&p| self.free[p]).collect();
        let a = self.normal.select_rows(&idx).select_columns(&idx);
        let g = self.gradient.select_rows(&idx);
        a.cholesky().map(|c| g.dot(&c.solve(&g)))
    }
}

/// When a run has converged.
pub trait StopRule {
    /// After an accepted step: `Some(status)` when the run has converged.
    fn accepted(&self, s: &Accepted) -> Option<String>;
    /// When no step lowers the cost: whether the point counts as converged, and the status.
    fn stalled(&self, s: &Stalled) -> (bool, String);
}

/// The joint fit's rule: converged when an accepted step is below `tol` of the
/// parameters' 1-sigma errors on the Fisher metric (`dx^T F dx < tol^2`, F the normal matrix in units of the
/// residuals' sigma: of the fitted sigma `chi^2 / dof` where sigma is fitted), or when no
/// step lowers chi^2 while the Newton decrement (in the same units) is below
/// `stall_decrement`.
#[derive(Clone, Debug)]
pub struct FisherStep {
    pub tol: f64,
    pub stall_decrement: f64,
    /// Whether the residuals' scale is fitted (the metric's unit is then `chi^2 / dof`).
    pub sigma_fitted: bool,
    /// Degrees of freedom of the fitted sigma.
    pub dof: f64,
}

impl FisherStep {
    fn unit(&self, cost: f64) -> f64 {
        if self.sigma_fitted {
            (cost / self.dof.max(1.0)).max(1e-300)
        } else {
            1.0
        }
    }
}

impl StopRule for FisherStep {
    fn accepted(&self, s: &Accepted) -> Option<String> {
        let m = s.metric() / self.unit(s.cost_old);
        (m < self.tol * self.tol)
            .then(|| format!("converged: the last step was {:.1e} sigma", m.sqrt()))
    }
    fn stalled(&self, s: &Stalled) -> (bool, String) {
        match s.newton_decrement().map(|d| d / self.unit(s.cost)) {
            Some(d) if d < self.stall_decrement => (
                true,
                format!("converged: no step lowers chi^2 (Newton decrement {d:.1e})"),
            ),
            Some(d) => (
                false,
                format!("stalled: no step lowers chi^2, Newton decrement {d:.1e}"),
            ),
            None => (false, "stalled: singular normal matrix".into()),
        }
    }
}

/// The endpoint fits' rule: converged when an accepted step lowers the cost by less than
/// `ftol` relative or moves no parameter by more than `xtol`, or when no step lowers it.
#[derive(Clone, Debug)]
pub struct RelativeDecrease {
    pub ftol: f64,
    pub xtol: f64,
}

impl StopRule for RelativeDecrease {
    fn accepted(&self, s: &Accepted) -> Option<String> {
        let step = s.step.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let rel = (s.cost_old - s.cost) / s.cost_old;
        (step < self.xtol || rel < self.ftol)
            .then(|| format!("converged (step {step:.1e}, relative decrease {rel:.1e})"))
    }
    fn stalled(&self, _: &Stalled) -> (bool, String) {
        (true, "converged (no decrease at any damping)".into())
    }
}

/// Solver settings.
#[derive(Clone, Debug)]
pub struct Options {
    pub max_iters: u64,
    /// Levenberg floor: every `d_k^2` is at least this fraction of the normal matrix's mean
    /// diagonal (0: none).
    pub floor: f64,
}

/// A predicted decrease below this fraction of the cost is rounding: the point is a
/// minimum to the cost's precision (the stop rule decides what that means).
const ROUNDING: f64 = 1e-15;

/// Most trust radii tried on one Jacobian before the stop rule is asked about a stall.
const MAX_TRIALS: usize = 40;

/// The step `dx` of `(A + lambda D^2) dx = -g` on the free parameters (zero on the others);
/// `None` where the matrix is not positive definite.
fn damped_step(
    a: &DMatrix<f64>,
    g: &DVector<f64>,
    d2: &[f64],
    idx: &[usize],
    lambda: f64,
) -> Option<DVector<f64>> {
    let nf = idx.len();
    let mut m = DMatrix::<f64>::zeros(nf, nf);
    let mut b = DVector::<f64>::zeros(nf);
    for (i, &p) in idx.iter().enumerate() {
        b[i] = -g[p];
        for (j, &q) in idx.iter().enumerate() {
            m[(i, j)] = a[(p, q)];
        }
        m[(i, i)] += lambda * d2[p];
    }
    let s = m.cholesky()?.solve(&b);
    if !s.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut out = DVector::<f64>::zeros(a.nrows());
    for (i, &p) in idx.iter().enumerate() {
        out[p] = s[i];
    }
    Some(out)
}

/// The damped step at `lambda` kept inside the box: a parameter whose step would cross its
/// bound is moved onto it and the step re-solved for the others given that move (the
/// damped quadratic model's minimum on that face), until no step crosses. Clamping the
/// free step alone can go uphill where parameters are correlated (the clamped part of the
/// step was compensating the others); `None` where a system is not positive definite.
fn boxed_step(
    (a, g, d2, idx): (&DMatrix<f64>, &DVector<f64>, &[f64], &[usize]),
    lambda: f64,
    x: &[f64],
    bound: &dyn Fn(usize) -> [f64; 2],
) -> Option<DVector<f64>> {
    let k = x.len();
    let mut fixed = DVector::<f64>::zeros(k);
    let mut on_face = vec![false; k];
    loop {
        let free: Vec<usize> = idx.iter().copied().filter(|&q| !on_face[q]).collect();
        // the gradient of the model with the moved parameters' steps in it
        let gf = g + a * &fixed;
        let mut s = if free.is_empty() {
            DVector::<f64>::zeros(k)
        } else {
            damped_step(a, &gf, d2, &free, lambda)?
        };
        let mut crossed = false;
        for &q in &free {
            let [lo, hi] = bound(q);
            let t = x[q] + s[q];
            if t < lo || t > hi {
                fixed[q] = t.clamp(lo, hi) - x[q];
                on_face[q] = true;
                crossed = true;
            }
        }
        if !crossed {
            for q in 0..k {
                if on_face[q] {
                    s[q] = fixed[q];
                }
            }
            return Some(s);
        }
    }
}

fn dnorm(d2: &[f64], s: &DVector<f64>) -> f64 {
    s.iter().zip(d2).map(|(v, d)| d * v * v).sum::<f64>().sqrt()
}

/// Moré's `lmpar` on the normal equations: the smallest `lambda >= 0` whose step has
/// `||D dx|| <= delta` to 10% (`lambda = 0` where the Gauss–Newton step lies inside), by
/// Newton's iteration on `1 / ||D dx(lambda)||` within safeguarding bounds. Returns the
/// damping and its step.
fn trust_step(
    a: &DMatrix<f64>,
    g: &DVector<f64>,
    d2: &[f64],
    idx: &[usize],
    delta: f64,
    lambda_prev: f64,
) -> Option<(f64, DVector<f64>)> {
    let mut lo = 0.0f64;
    if let Some(s) = damped_step(a, g, d2, idx, 0.0) {
        let n = dnorm(d2, &s);
        if n <= 1.1 * delta {
            return Some((0.0, s));
        }
    }
    // at lambda = ||D^-1 g|| / delta the step is inside: ||D dx|| <= ||D^-1 g|| / lambda
    let gn = idx.iter().map(|&p| g[p] * g[p] / d2[p]).sum::<f64>().sqrt();
    let mut hi = gn / delta;
    if !(hi > 0.0 && hi.is_finite()) {
        return None;
    }
    let mut lambda = lambda_prev.clamp(lo, hi);
    if lambda <= 0.0 {
        lambda = 1e-3 * hi;
    }
    let mut best: Option<(f64, DVector<f64>)> = None;
    for _ in 0..12 {
        if !(lambda > lo && lambda < hi) {
            lambda = (1e-3 * hi).max((lo * hi).sqrt());
        }
        let Some(s) = damped_step(a, g, d2, idx, lambda) else {
            lo = lambda;
            lambda = 0.0;
            continue;
        };
        let n = dnorm(d2, &s);
        let phi = n - delta;
        if phi <= 0.0 {
            hi = lambda;
        } else {
            lo = lambda;
        }
        let inside = phi <= 0.1 * delta;
        if inside && best.as_ref().is_none_or(|b| lambda < b.0) {
            best = Some((lambda, s.clone()));
        }
        if phi.abs() <= 0.1 * delta {
            break;
        }
        // Newton on 1/||D dx||: d||D dx||/dlambda = -z^T M^-1 z / ||D dx||, z = D^2 dx
        let z = DVector::from_iterator(s.len(), s.iter().zip(d2).map(|(v, d)| d * v));
        let Some(y) = damped_step(a, &(-&z), d2, idx, lambda) else {
            break;
        };
        let zy = z.dot(&y);
        if !(zy > 0.0) {
            break;
        }
        lambda += (phi / delta) * (n * n / zy);
    }
    match best {
        Some(b) => Some(b),
        // the bracket's upper end lies inside the region
        None => damped_step(a, g, d2, idx, hi).map(|s| (hi, s)),
    }
}

/// The normal equations `(J^T J + W, J^T r + W (x - mean))` with the weight prior `W`.
fn prior_normal_equations(
    jac: &[Vec<f64>],
    r: &[f64],
    prior: Option<&WeightPrior>,
    x: &[f64],
) -> (DMatrix<f64>, DVector<f64>) {
    let k = x.len();
    let (mut a, mut g) = normal_equations(jac, Some(r), k);
    if let Some(w) = prior {
        for q in 0..k {
            a[(q, q)] += w.w[q];
            g[q] += w.w[q] * (x[q] - w.mean[q]);
        }
    }
    (a, g)
}

/// MINPACK's scaling: each parameter's largest curvature so far (at least `floor` of the
/// mean curvature; 1 where none is finite and positive).
fn update_scaling(d2: &mut [f64], a: &DMatrix<f64>, floor: f64) {
    let k = d2.len();
    let floor = floor * (0..k).map(|q| a[(q, q)]).sum::<f64>() / k as f64;
    for q in 0..k {
        d2[q] = d2[q].max(a[(q, q)]).max(floor);
        if !(d2[q] > 0.0 && d2[q].is_finite()) {
            d2[q] = 1.0;
        }
    }
}

/// `x + dx` projected onto the box, and the step actually taken.
fn project(
    x: &[f64],
    dx: &DVector<f64>,
    bound: &dyn Fn(usize) -> [f64; 2],
) -> (Vec<f64>, DVector<f64>) {
    let k = x.len();
    let xn: Vec<f64> = (0..k)
        .map(|q| {
            let [lo, hi] = bound(q);
            (x[q] + dx[q]).clamp(lo, hi)
        })
        .collect();
    let s = DVector::from_iterator(k, (0..k).map(|q| xn[q] - x[q]));
    (xn, s)
}

/// The first trust radius: the Gauss–Newton step's scaled length (1 where there is none).
fn first_radius(a: &DMatrix<f64>, g: &DVector<f64>, d2: &[f64], idx: &[usize]) -> f64 {
    let delta = damped_step(a, g, d2, idx, 0.0)
        .or_else(|| damped_step(a, g, d2, idx, 1e-3))
        .map_or(1.0, |s| dnorm(d2, &s));
    if delta > 0.0 && delta.is_finite() {
        delta
    } else {
        1.0
    }
}

/// The trust region and the next damping after a trial of gain ratio `rho` (damping `lam`,
/// scaled length `pnorm`): `(delta, lambda)`.
fn update_region(rho: f64, lam: f64, pnorm: f64, delta: f64) -> (f64, f64) {
    if rho < 0.25 {
        // a poor or rejected step: halve the region (MINPACK's factor, the minimiser of the
        // quadratic through the cost, its slope and the trial, clamped to [0.1, 0.5], cut the
        // region tenfold after most overshoots along the joint fit's curved kappa–p ridge,
        // which the next steps then regrew: 35 iterations from the far start of
        // paper-drag-noise against 25 with halving)
        (
            0.5 * delta.min(10.0 * pnorm.max(f64::MIN_POSITIVE)),
            2.0 * lam,
        )
    } else if rho >= 0.75 || lam == 0.0 {
        (delta.max(2.0 * pnorm), 0.5 * lam)
    } else {
        (delta, lam)
    }
}

/// Which parameters may move: not held on a bound with the descent direction `-g` pointing
/// out of the box.
fn movable(x: &[f64], g: &DVector<f64>, bound: &dyn Fn(usize) -> [f64; 2]) -> Vec<bool> {
    (0..x.len())
        .map(|q| {
            let [lo, hi] = bound(q);
            !((x[q] <= lo && g[q] > 0.0) || (x[q] >= hi && g[q] < 0.0))
        })
        .collect()
}

/// Minimise `p`'s cost from `x0` (inside its bounds) under `rule`. Errors where the model
/// fails at the start; a failure later ends the run unconverged.
pub fn minimise<P: Problem + ?Sized, S: StopRule + ?Sized>(
    p: &P,
    x0: &[f64],
    rule: &S,
    opt: &Options,
) -> Result<LmRun> {
    let k = x0.len();
    let prior = p.prior();
    let penalty = |x: &[f64]| prior.map_or(0.0, |w| w.penalty(x));
    // a trial's cost with the prior (a non-finite one as a failure)
    let evaluate = |x: &[f64]| -> Option<f64> {
        let c = p.cost(x)? + penalty(x);
        c.is_finite().then_some(c)
    };
    let mut run = LmRun::start(x0);
    if k == 0 {
        run.evals = 1;
        run.chi2 =
            evaluate(x0).ok_or_else(|| Error::msg("the model fails with no free parameter"))?;
        (run.converged, run.status) = (true, "no free parameter".into());
        return Ok(run);
    }
    let bounds = p.bounds();
    let bound = |q: usize| {
        bounds
            .get(q)
            .copied()
            .unwrap_or([f64::NEG_INFINITY, f64::INFINITY])
    };
    let mut x = x0.to_vec();
    let (mut r, mut jac) = p.jacobian(&x)?;
    run.jacobians += 1;
    let n_res = r.len().max(1);
    // the cost in the trials' own arithmetic (a Jacobian's dual residuals may differ from
    // the plain ones in their last digits, and near the optimum those digits are compared)
    run.evals += 1;
    let mut cost = evaluate(&x).ok_or_else(|| {
        Error::msg(format!(
            "the model fails at the start {x:?} (where its Jacobian did not)"
        ))
    })?;
    let mut d2 = vec![0.0f64; k];
    let mut delta = f64::NAN;
    let mut lambda = 0.0f64;
    while run.iterations < opt.max_iters {
        run.iterations += 1;
        run.chi2 = cost;
        let (a, g) = prior_normal_equations(&jac, &r, prior, &x);
        update_scaling(&mut d2, &a, opt.floor);
        let free = movable(&x, &g, &bound);
        let idx: Vec<usize> = (0..k).filter(|&q| free[q]).collect();
        if idx.is_empty() {
            run.converged = true;
            run.status = "converged: every parameter on a bound the gradient points out of".into();
            break;
        }
        if !delta.is_finite() {
            delta = first_radius(&a, &g, &d2, &idx);
        }
        let mut accepted = false;
        for _ in 0..MAX_TRIALS {
            let Some((lam, dx)) = trust_step(&a, &g, &d2, &idx, delta, lambda) else {
                delta *= 0.25;
                continue;
            };
            let dx = boxed_step((&a, &g, &d2, &idx), lam, &x, &bound).unwrap_or(dx);
            let (xn, s) = project(&x, &dx, &bound);
            let pnorm = dnorm(&d2, &s);
            if pnorm == 0.0 {
                // no representable move (held or clamped everywhere, or a zero gradient)
                break;
            }
            // the decrease the quadratic model predicts along the (projected) step
            let pred = -(2.0 * s.dot(&g) + (s.transpose() * &a * &s)[(0, 0)]);
            if pred > 0.0 && pred <= ROUNDING * cost {
                // below the cost's last digits: no trial can show a decrease
                break;
            }
            let trial = if pred > 0.0 {
                run.evals += 1;
                evaluate(&xn)
            } else {
                None
            };
            let c2 = trial.unwrap_or(f64::INFINITY);
            let actual = cost - c2;
            let rho = if pred > 0.0 && actual.is_finite() {
                actual / pred
            } else {
                -1.0
            };
            (delta, lambda) = update_region(rho, lam, pnorm, delta);
            if let Some(c2) = trial.filter(|&c2| c2 < cost) {
                accepted = true;
                let xs = std::mem::replace(&mut x, xn);
                let st = Accepted {
                    iteration: run.iterations,
                    x_old: &xs,
                    x: &x,
                    step: s.as_slice(),
                    cost_old: cost,
                    cost: c2,
                    n_res,
                    normal: &a,
                    lambda: lam,
                };
                if let Some(status) = rule.accepted(&st) {
                    run.converged = true;
                    run.status = status;
                }
                cost = c2;
                run.chi2 = cost;
                break;
            }
        }
        if !accepted {
            let st = Stalled {
                iteration: run.iterations,
                x: &x,
                cost,
                n_res,
                normal: &a,
                gradient: &g,
                free: &free,
            };
            (run.converged, run.status) = rule.stalled(&st);
            break;
        }
        if run.converged || run.iterations >= opt.max_iters {
            break;
        }
        match p.jacobian(&x) {
            Ok((r2, j2)) => {
                r = r2;
                jac = j2;
                run.jacobians += 1;
            }
            Err(e) => {
                run.status = format!("the model failed at an accepted point: {e}");
                break;
            }
        }
    }
    if !run.converged && run.status.is_empty() {
        run.status = format!("stopped at the iteration limit ({})", opt.max_iters);
    }
    run.x = x;
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear problem `r = J x - y` (the bounds optional).
    struct Linear {
        jac: Vec<Vec<f64>>,
        y: Vec<f64>,
        bounds: Vec<[f64; 2]>,
    }

    impl Linear {
        fn residuals(&self, x: &[f64]) -> Vec<f64> {
            self.jac
                .iter()
                .zip(&self.y)
                .map(|(row, y)| row.iter().zip(x).map(|(j, x)| j * x).sum::<f64>() - y)
                .collect()
        }
    }

    impl Problem for Linear {
        fn cost(&self, x: &[f64]) -> Option<f64> {
            Some(self.residuals(x).iter().map(|r| r * r).sum())
        }
        fn jacobian(&self, x: &[f64]) -> Result<Jacobian> {
            Ok((self.residuals(x), self.jac.clone()))
        }
        fn bounds(&self) -> Vec<[f64; 2]> {
            self.bounds.clone()
        }
    }

    /// Two columns at correlation 0.999 (`v = 0.999 u + sqrt(1 - 0.999^2) w`, u and w
    /// orthonormal), the second in units a million times smaller, and data `J x* + e` with
    /// `e` orthogonal to both columns (a residual of 1 at the optimum), so `x*` is the exact
    /// least-squares solution. The parameters' correlation is -0.999.
    fn correlated(x_true: [f64; 2]) -> Linear {
        let n = 41;
        let t: Vec<f64> = (0..n)
            .map(|i| -1.0 + 2.0 * i as f64 / (n - 1) as f64)
            .collect();
        let unit = |v: Vec<f64>| {
            let s = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            v.into_iter().map(|x| x / s).collect::<Vec<f64>>()
        };
        let u = unit(vec![1.0; n]);
        let w = unit(t.clone());
        // the Legendre P2 of the grid, less its mean: orthogonal to u and (by symmetry) w
        let p2: Vec<f64> = t.iter().map(|x| 1.5 * x * x).collect();
        let m = p2.iter().sum::<f64>() / n as f64;
        let e = unit(p2.iter().map(|x| x - m).collect());
        let c = 0.999f64;
        let jac: Vec<Vec<f64>> = (0..n)
            .map(|i| vec![u[i], 1e6 * (c * u[i] + (1.0 - c * c).sqrt() * w[i])])
            .collect();
        let y = (0..n)
            .map(|i| jac[i][0] * x_true[0] + jac[i][1] * x_true[1] + e[i])
            .collect();
        Linear {
            jac,
            y,
            bounds: Vec::new(),
        }
    }

    fn known_sigma() -> FisherStep {
        FisherStep {
            tol: 1e-2,
            stall_decrement: 0.1,
            sigma_fitted: false,
            dof: 1.0,
        }
    }

    fn opt(max_iters: u64) -> Options {
        Options {
            max_iters,
            floor: 0.0,
        }
    }

    #[test]
    fn normal_equations_are_jt_j_and_jt_r() {
        let jac = vec![vec![1.0, 2.0], vec![3.0, -1.0], vec![0.5, 4.0]];
        let r = [1.0, -2.0, 0.25];
        let (a, g) = normal_equations(&jac, Some(&r), 2);
        assert_eq!(a[(0, 0)], 1.0 + 9.0 + 0.25);
        assert_eq!(a[(0, 1)], 2.0 - 3.0 + 2.0);
        assert_eq!(a[(1, 0)], a[(0, 1)]);
        assert_eq!(a[(1, 1)], 4.0 + 1.0 + 16.0);
        assert_eq!((g[0], g[1]), (1.0 - 6.0 + 0.125, 2.0 + 2.0 + 1.0));
        let (a2, g2) = normal_equations(&jac, None, 2);
        assert_eq!(a2, a);
        assert_eq!((g2[0], g2[1]), (0.0, 0.0));
    }

    /// Gauss–Newton's convergence on a linear problem whatever its conditioning: the first
    /// step is the exact solution (to rounding, 1e-9 relative at a condition number of
    /// ~2000 in the scaled parameters), the second finds nothing left to gain; the damping
    /// of the old `lambda diag(A)` form (lambda from 1e-3, down by at most 3 per step) would
    /// still be cutting the weak direction's step by `e / (e + lambda)`, e = 1e-3 here.
    #[test]
    fn gauss_newton_on_a_correlated_linear_problem() {
        let truth = [3.0, -2e-6];
        let lin = correlated(truth);
        let (_, jac) = lin.jacobian(&[0.0, 0.0]).unwrap();
        let (a, _) = normal_equations(&jac, None, 2);
        let corr = a[(0, 1)] / (a[(0, 0)] * a[(1, 1)]).sqrt();
        assert!((corr - 0.999).abs() < 1e-12, "{corr}");
        let run = minimise(&lin, &[-5.0, 4e-6], &known_sigma(), &opt(20)).unwrap();
        assert!(run.converged, "{}", run.status);
        assert!(
            run.iterations <= 3,
            "{} iterations: {}",
            run.iterations,
            run.status
        );
        assert!((run.x[0] - truth[0]).abs() < 1e-9 * 3.0, "{:?}", run.x);
        assert!((run.x[1] - truth[1]).abs() < 1e-9 * 2e-6, "{:?}", run.x);
        // the optimum's chi^2 is the orthogonal residual's, 1
        assert!((run.chi2 - 1.0).abs() < 1e-9, "{}", run.chi2);
        // one Jacobian per iteration; the start's cost and one trial per accepted step
        assert_eq!(run.jacobians, run.iterations);
        assert!(run.evals <= run.iterations + 1, "{} evals", run.evals);
    }

    /// An optimum on a bound: with the second parameter kept at or above 0 (its free
    /// optimum is -2e-6), the fit ends exactly on the bound with the first parameter at its
    /// conditional optimum `u.(y - 0) / u.u` given there, converged.
    #[test]
    fn optimum_on_a_bound() {
        let mut lin = correlated([3.0, -2e-6]);
        lin.bounds = vec![[-100.0, 100.0], [0.0, 1.0]];
        let run = minimise(&lin, &[0.0, 5e-7], &known_sigma(), &opt(20)).unwrap();
        assert!(run.converged, "{}", run.status);
        assert!(
            run.iterations <= 5,
            "{} iterations: {}",
            run.iterations,
            run.status
        );
        assert_eq!(run.x[1], 0.0, "{run:?}");
        let uu: f64 = lin.jac.iter().map(|r| r[0] * r[0]).sum();
        let uy: f64 = lin.jac.iter().zip(&lin.y).map(|(r, y)| r[0] * y).sum();
        assert!(
            (run.x[0] - uy / uu).abs() < 1e-9,
            "{:?} vs {}",
            run.x,
            uy / uu
        );
        // the constrained cost lies above the free optimum's 1
        assert!(run.chi2 > 1.0);
    }

    /// Rosenbrock's residuals `(10 (y - x^2), 1 - x)` from the standard start (-1.2, 1):
    /// the curved valley to the zero-residual minimum at (1, 1).
    struct Rosenbrock;

    impl Problem for Rosenbrock {
        fn cost(&self, x: &[f64]) -> Option<f64> {
            let (a, b) = (10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]);
            Some(a * a + b * b)
        }
        fn jacobian(&self, x: &[f64]) -> Result<Jacobian> {
            Ok((
                vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]],
                vec![vec![-20.0 * x[0], 10.0], vec![-1.0, 0.0]],
            ))
        }
    }

    #[test]
    fn rosenbrock_reaches_its_minimum() {
        let rule = RelativeDecrease {
            ftol: 0.0,
            xtol: 1e-12,
        };
        let run = minimise(&Rosenbrock, &[-1.2, 1.0], &rule, &opt(100)).unwrap();
        assert!(run.converged, "{}", run.status);
        assert!(
            (run.x[0] - 1.0).abs() < 1e-10 && (run.x[1] - 1.0).abs() < 1e-10,
            "{:?} after {} iterations",
            run.x,
            run.iterations
        );
        assert!(run.chi2 < 1e-20, "{}", run.chi2);
        assert!(run.iterations <= 30, "{} iterations", run.iterations);
    }

    /// The stop rules on hand-made steps: the Fisher step rule at 1e-2 sigma (known sigma,
    /// and fitted sigma, whose metric is in units of chi^2 / dof), its stall by the Newton
    /// decrement, and the relative decrease.
    #[test]
    fn stop_rules() {
        let normal = DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 1.0]);
        let step_of = |s: f64| [s / 2.0, 0.0];
        let acc = |step: &[f64; 2], cost_old: f64, cost: f64| {
            let (x_old, x) = ([0.0; 2], *step);
            let m = DVector::from_column_slice(step);
            let metric = (m.transpose() * &normal * &m)[(0, 0)];
            (x_old, x, metric, cost_old, cost)
        };
        let rule = known_sigma();
        for (sigmas, conv) in [(0.5e-2, true), (2e-2, false)] {
            let step = step_of(sigmas);
            let (x_old, x, metric, cost_old, cost) = acc(&step, 100.0, 99.0);
            assert!((metric.sqrt() - sigmas).abs() < 1e-15);
            let a = Accepted {
                iteration: 3,
                x_old: &x_old,
                x: &x,
                step: &step,
                cost_old,
                cost,
                n_res: 100,
                normal: &normal,
                lambda: 0.0,
            };
            assert_eq!(rule.accepted(&a).is_some(), conv, "{sigmas}");
        }
        // fitted sigma: chi^2 / dof = 4, so a step of 1.5e-2 on the raw metric is 0.75e-2
        let fitted = FisherStep {
            sigma_fitted: true,
            dof: 25.0,
            ..known_sigma()
        };
        let step = step_of(1.5e-2);
        let a = Accepted {
            iteration: 3,
            x_old: &[0.0; 2],
            x: &step,
            step: &step,
            cost_old: 100.0,
            cost: 99.0,
            n_res: 27,
            normal: &normal,
            lambda: 0.0,
        };
        assert!(rule.accepted(&a).is_none() && fitted.accepted(&a).is_some());
        // stalls: the Newton decrement g^T A^-1 g = 0.4^2 / 4 + 0.2^2 / 1 = 0.08
        let g = DVector::from_column_slice(&[0.4, 0.2]);
        let free = [true, true];
        let st = Stalled {
            iteration: 5,
            x: &[0.0; 2],
            cost: 100.0,
            n_res: 100,
            normal: &normal,
            gradient: &g,
            free: &free,
        };
        let d = st.newton_decrement().unwrap();
        assert!((d - 0.08).abs() < 1e-15, "{d}");
        assert!(rule.stalled(&st).0, "{}", rule.stalled(&st).1);
        // 2^2 / 4 + 0.09 = 1.09: stalled, not converged
        let big = DVector::from_column_slice(&[2.0, 0.3]);
        let st_big = Stalled {
            gradient: &big,
            ..st
        };
        assert!(!rule.stalled(&st_big).0, "{}", rule.stalled(&st_big).1);
        // a parameter held on its bound leaves the decrement: 0.09 from the second alone
        let held = [false, true];
        let st_held = Stalled {
            gradient: &big,
            free: &held,
            ..st_big
        };
        assert!((st_held.newton_decrement().unwrap() - 0.09).abs() < 1e-15);
        // relative decrease
        let rel = RelativeDecrease {
            ftol: 1e-6,
            xtol: 1e-9,
        };
        let big_step = [1.0, 0.0];
        let mk = |cost: f64| Accepted {
            iteration: 2,
            x_old: &[0.0; 2],
            x: &big_step,
            step: &big_step,
            cost_old: 1.0,
            cost,
            n_res: 10,
            normal: &normal,
            lambda: 0.0,
        };
        assert!(rel.accepted(&mk(1.0 - 1e-7)).is_some());
        assert!(rel.accepted(&mk(1.0 - 1e-5)).is_none());
        let tiny = [1e-10, 0.0];
        let a = Accepted {
            step: &tiny,
            ..mk(0.5)
        };
        assert!(rel.accepted(&a).is_some());
        assert!(rel.stalled(&st).0);
    }
}
