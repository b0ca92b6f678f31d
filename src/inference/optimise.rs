//! Fitting the freed secular scalar: argmin problems and solvers.
//!
//! The problem (a [`CostFunction`] and a [`Gradient`]) is kept apart from the solvers, so any
//! solver runs on it: Nelder–Mead from several starts (in parallel with rayon, one simplex
//! per start, results in start order), L-BFGS and steepest descent with exact gradients
//! (forward-mode AD through the chained map with one dual direction per parameter, or the
//! adjoint sweep of [`Forward::adjoint_ms_grad`] for many parameters; no finite
//! differences), and Levenberg–Marquardt (power law). Power-law parameters are
//! `theta = (ln kappa, p)`: kappa's scale is handled by the log. Bounds act as a wall (a
//! large cost outside), so every start inside the bounds stays there. A forward model that
//! loses the orbit gives a large cost and a counted warning, never a crash.

use crate::error::{Error, Result};
use crate::inference::forward::Forward;
use crate::physics::real::{val, DualSVec64};
use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::gradientdescent::SteepestDescent;
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::neldermead::NelderMead;
use argmin::solver::quasinewton::LBFGS;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// Cost returned where the forward model fails (plunge, escape, no convergence) or the
/// parameters leave the bounds: far above any RMS a model that tracks the data can reach.
pub const FAIL_COST: f64 = 1e3;

/// The fit objective: RMS phase residual (rad) of the forward model against the data.
pub struct Objective<'a> {
    pub fwd: &'a Forward,
    pub data: &'a crate::inference::forward::DataFn<'a>,
    /// Bounds on each parameter (power law: theta = (ln kappa, p)).
    pub bounds: Vec<[f64; 2]>,
    /// Gradients by the adjoint sweep (otherwise forward-mode AD over the parameters).
    pub adjoint: bool,
    pub evals: AtomicU64,
    pub grad_evals: AtomicU64,
    pub failures: AtomicU64,
    pub last_failure: Mutex<Option<String>>,
}

impl<'a> Objective<'a> {
    pub fn new(
        fwd: &'a Forward,
        data: &'a crate::inference::forward::DataFn<'a>,
        kappa_bounds: [f64; 2],
        p_bounds: [f64; 2],
    ) -> Self {
        Objective {
            fwd,
            data,
            bounds: vec![[kappa_bounds[0].ln(), kappa_bounds[1].ln()], p_bounds],
            adjoint: false,
            evals: AtomicU64::new(0),
            grad_evals: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            last_failure: Mutex::new(None),
        }
    }

    /// Objective for a free rate of `n` parameters, each within `[-bound, bound]`;
    /// `adjoint`: gradients by the adjoint sweep.
    pub fn free(
        fwd: &'a Forward,
        data: &'a crate::inference::forward::DataFn<'a>,
        n: usize,
        bound: f64,
        adjoint: bool,
    ) -> Self {
        Objective {
            fwd,
            data,
            bounds: vec![[-bound, bound]; n],
            adjoint,
            evals: AtomicU64::new(0),
            grad_evals: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            last_failure: Mutex::new(None),
        }
    }

    fn inside(&self, th: &[f64]) -> bool {
        th.len() == self.bounds.len()
            && th
                .iter()
                .zip(&self.bounds)
                .all(|(x, b)| x.is_finite() && *x >= b[0] && *x <= b[1])
    }

    fn fail(&self, e: &Error) {
        self.failures.fetch_add(1, Ordering::Relaxed);
        *self.last_failure.lock().unwrap() = Some(e.to_string());
    }

    /// RMS residual at theta (rad); `FAIL_COST` outside the bounds or where the model fails.
    pub fn rms(&self, th: &[f64]) -> f64 {
        self.evals.fetch_add(1, Ordering::Relaxed);
        if !self.inside(th) {
            return FAIL_COST;
        }
        match self.fwd.residuals::<f64>(Some(th), self.data) {
            Ok(r) => r.rms(),
            Err(e) => {
                self.fail(&e);
                FAIL_COST
            }
        }
    }

    /// Residual vector and its exact Jacobian in theta (forward-mode AD); `None` where the
    /// model fails or theta leaves the bounds.
    pub fn residuals_and_jacobian(&self, th: &[f64]) -> Option<(Vec<f64>, Vec<[f64; 2]>)> {
        self.grad_evals.fetch_add(1, Ordering::Relaxed);
        if !self.inside(th) {
            return None;
        }
        let td = [
            DualSVec64::<2>::from(th[0]).derivative(0),
            DualSVec64::<2>::from(th[1]).derivative(1),
        ];
        match self.fwd.residuals(Some(&td[..]), self.data) {
            Ok(res) => Some(
                res.r
                    .iter()
                    .map(|r| {
                        let d = r
                            .eps
                            .unwrap_generic(nalgebra::Const::<2>, nalgebra::Const::<1>);
                        (val(*r), [d[0], d[1]])
                    })
                    .unzip(),
            ),
            Err(e) => {
                self.fail(&e);
                None
            }
        }
    }

    /// Mean square residual and its exact gradient in theta: forward-mode AD with one dual
    /// direction per parameter (2 ..= 6 parameters), or the adjoint sweep.
    pub fn ms_and_grad(&self, th: &[f64]) -> (f64, Vec<f64>) {
        self.grad_evals.fetch_add(1, Ordering::Relaxed);
        let n = th.len();
        if !self.inside(th) {
            return (FAIL_COST * FAIL_COST, vec![0.0; n]);
        }
        let r = if self.adjoint {
            self.fwd
                .adjoint_ms_grad(th, self.data)
                .map(|g| (g.ms, g.grad))
        } else {
            match n {
                2 => self.forward_ms_grad::<2>(th),
                3 => self.forward_ms_grad::<3>(th),
                4 => self.forward_ms_grad::<4>(th),
                5 => self.forward_ms_grad::<5>(th),
                6 => self.forward_ms_grad::<6>(th),
                _ => Err(Error::msg(format!(
                    "forward-mode gradients take 2 ..= 6 parameters, not {n}: use the adjoint"
                ))),
            }
        };
        match r {
            Ok(v) => v,
            Err(e) => {
                self.fail(&e);
                (FAIL_COST * FAIL_COST, vec![0.0; n])
            }
        }
    }

    /// Forward-mode mean square and gradient with `N` dual directions.
    pub fn forward_ms_grad<const N: usize>(&self, th: &[f64]) -> Result<(f64, Vec<f64>)> {
        if th.len() != N {
            return Err(Error::msg(format!(
                "{} parameters given to a {N}-direction gradient",
                th.len()
            )));
        }
        let td: Vec<DualSVec64<N>> = th
            .iter()
            .enumerate()
            .map(|(k, &x)| DualSVec64::<N>::from(x).derivative(k))
            .collect();
        let res = self.fwd.residuals(Some(&td[..]), self.data)?;
        let n = res.r.len() as f64;
        let mut ms = 0.0;
        let mut g = vec![0.0; N];
        for r in &res.r {
            let rv = val(*r);
            let d = r
                .eps
                .unwrap_generic(nalgebra::Const::<N>, nalgebra::Const::<1>);
            ms += rv * rv / n;
            for k in 0..N {
                g[k] += 2.0 * rv * d[k] / n;
            }
        }
        Ok((ms, g))
    }
}

/// Scale of the L-BFGS cost (rad^2): the cost is `mean(r^2) / SCALE` so that it is O(1) near
/// a good fit and the line search's absolute tolerances are meaningful.
const LBFGS_SCALE: f64 = 1e-6;

struct NmProblem<'o, 'a>(&'o Objective<'a>);
impl CostFunction for NmProblem<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.0.rms(p))
    }
}

struct LbfgsProblem<'o, 'a>(&'o Objective<'a>);
impl CostFunction for LbfgsProblem<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let r = self.0.rms(p);
        Ok(r * r / LBFGS_SCALE)
    }
}
impl Gradient for LbfgsProblem<'_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        let (_, g) = self.0.ms_and_grad(p);
        Ok(g.iter().map(|x| x / LBFGS_SCALE).collect())
    }
}

/// One optimiser run.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub method: String,
    pub start_kappa: f64,
    pub start_p: f64,
    pub kappa: f64,
    pub p: f64,
    pub rms_rad: f64,
    pub iterations: u64,
    pub evaluations: u64,
    pub status: String,
    /// The final parameters (internal parameterisation).
    pub theta: Vec<f64>,
}

fn to_result(
    method: &str,
    start: &[f64],
    th: &[f64],
    rms: f64,
    iters: u64,
    evals: u64,
    status: String,
) -> RunResult {
    RunResult {
        method: method.into(),
        start_kappa: start[0].exp(),
        start_p: start[1],
        kappa: th[0].exp(),
        p: th[1],
        rms_rad: rms,
        iterations: iters,
        evaluations: evals,
        status,
        theta: th.to_vec(),
    }
}

/// Nelder–Mead from one start theta0, initial simplex steps 0.3 in each parameter (power
/// law: in ln kappa and p).
pub fn nelder_mead(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<RunResult> {
    let before = obj.evals.load(Ordering::Relaxed);
    let mut simplex = vec![theta0.to_vec()];
    for k in 0..theta0.len() {
        let mut v = theta0.to_vec();
        v[k] += 0.3;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-12)
        .map_err(|e| Error::msg(e.to_string()))?;
    let res = Executor::new(NmProblem(obj), solver)
        .configure(|s| s.max_iters(max_iters))
        .run()
        .map_err(|e| Error::msg(format!("Nelder–Mead: {e}")))?;
    let st = res.state();
    let best = st.get_best_param().cloned().unwrap_or(theta0.to_vec());
    let evals = obj.evals.load(Ordering::Relaxed) - before;
    Ok(to_result(
        "nelder-mead",
        theta0,
        &best,
        st.get_best_cost(),
        st.get_iter(),
        evals,
        format!("{:?}", st.get_termination_status()),
    ))
}

/// Nelder–Mead from every start, in parallel; results in start order.
pub fn multi_start(obj: &Objective, starts: &[Vec<f64>], max_iters: u64) -> Vec<Result<RunResult>> {
    starts
        .par_iter()
        .map(|s| nelder_mead(obj, s, max_iters))
        .collect()
}

/// Levenberg–Marquardt on the residual vector with its exact AD Jacobian (Gauss–Newton
/// steps `(J^T J + lambda diag(J^T J)) delta = -J^T r`, lambda adapted by the gain), from
/// theta0. Stops when a step changes theta by less than 1e-9 (in ln kappa and p) or the
/// mean square by less than 1e-12 relative.
pub fn levenberg_marquardt(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<RunResult> {
    let theta0: [f64; 2] = theta0
        .try_into()
        .map_err(|_| Error::msg("Levenberg–Marquardt takes the power law's two parameters"))?;
    let before = obj.evals.load(Ordering::Relaxed) + obj.grad_evals.load(Ordering::Relaxed);
    let mut th = theta0;
    let ms = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>() / r.len().max(1) as f64;
    let (mut r, mut jac) = obj.residuals_and_jacobian(&th).ok_or_else(|| {
        Error::msg(format!(
            "Levenberg–Marquardt: the forward model fails at the start kappa = {:.3e}, p = {}",
            th[0].exp(),
            th[1]
        ))
    })?;
    let mut cost = ms(&r);
    let mut lambda = 1e-3;
    let mut iters = 0;
    let mut status = "max iterations".to_string();
    while iters < max_iters {
        iters += 1;
        let mut a = nalgebra::Matrix2::<f64>::zeros();
        let mut g = nalgebra::Vector2::<f64>::zeros();
        for (ri, ji) in r.iter().zip(&jac) {
            for p in 0..2 {
                g[p] += ji[p] * ri;
                for q in 0..2 {
                    a[(p, q)] += ji[p] * ji[q];
                }
            }
        }
        let mut accepted = false;
        let mut done = false;
        for _ in 0..30 {
            let mut m = a;
            for p in 0..2 {
                m[(p, p)] += lambda * a[(p, p)].max(1e-300);
            }
            let Some(delta) = m.lu().solve(&(-g)) else {
                lambda *= 10.0;
                continue;
            };
            let trial = [th[0] + delta[0], th[1] + delta[1]];
            let rms = obj.rms(&trial);
            let tcost = rms * rms;
            if tcost < cost {
                let step = delta.abs().max();
                let rel = (cost - tcost) / cost;
                th = trial;
                lambda = (lambda / 3.0).max(1e-12);
                accepted = true;
                cost = tcost;
                if step < 1e-9 || rel < 1e-12 {
                    status = format!("converged (step {step:.1e}, relative decrease {rel:.1e})");
                    done = true;
                }
                break;
            }
            lambda *= 4.0;
        }
        if !accepted {
            status = "converged (no decrease at any damping)".into();
            break;
        }
        if done {
            break;
        }
        match obj.residuals_and_jacobian(&th) {
            Some((r2, j2)) => {
                r = r2;
                jac = j2;
                cost = ms(&r);
            }
            None => {
                status = "forward model failed at an accepted point".into();
                break;
            }
        }
    }
    let evals = obj.evals.load(Ordering::Relaxed) + obj.grad_evals.load(Ordering::Relaxed) - before;
    Ok(to_result(
        "lm",
        &theta0,
        &th,
        cost.sqrt(),
        iters,
        evals,
        status,
    ))
}

/// L-BFGS with exact gradients (forward-mode AD or the adjoint) from theta0.
pub fn lbfgs(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<RunResult> {
    let ls = MoreThuenteLineSearch::new();
    let solver = LBFGS::new(ls, 7)
        .with_tolerance_grad(1e-10)
        .and_then(|s| s.with_tolerance_cost(1e-14))
        .map_err(|e| Error::msg(e.to_string()))?;
    run_gradient_solver(obj, solver, "lbfgs", theta0, max_iters)
}

/// Steepest descent (first order: the step along `-grad` by a More–Thuente line search)
/// with the same exact gradients, from theta0.
pub fn gradient_descent(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<RunResult> {
    let solver = SteepestDescent::new(MoreThuenteLineSearch::new());
    run_gradient_solver(obj, solver, "gradient-descent", theta0, max_iters)
}

fn run_gradient_solver<'o, 'a, S>(
    obj: &'o Objective<'a>,
    solver: S,
    name: &str,
    theta0: &[f64],
    max_iters: u64,
) -> Result<RunResult>
where
    S: argmin::core::Solver<
        LbfgsProblem<'o, 'a>,
        argmin::core::IterState<Vec<f64>, Vec<f64>, (), (), (), f64>,
    >,
{
    let before = obj.evals.load(Ordering::Relaxed) + obj.grad_evals.load(Ordering::Relaxed);
    let res = Executor::new(LbfgsProblem(obj), solver)
        .configure(|s| s.param(theta0.to_vec()).max_iters(max_iters))
        .run()
        .map_err(|e| Error::msg(format!("{name}: {e}")))?;
    let st = res.state();
    let best = st.get_best_param().cloned().unwrap_or(theta0.to_vec());
    let rms = (st.get_best_cost() * LBFGS_SCALE).sqrt();
    let evals = obj.evals.load(Ordering::Relaxed) + obj.grad_evals.load(Ordering::Relaxed) - before;
    Ok(to_result(
        name,
        theta0,
        &best,
        rms,
        st.get_iter(),
        evals,
        format!("{:?}", st.get_termination_status()),
    ))
}
