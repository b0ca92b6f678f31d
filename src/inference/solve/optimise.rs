//! Fitting the freed secular scalar: argmin problems and solvers, each run counting its own
//! evaluations in a [`Tally`] (runs from several starts go in parallel in the instrument).
//!
//! The problem (a [`CostFunction`] and a [`Gradient`]) is kept apart from the solvers, so any
//! solver runs on it: Nelder–Mead (one simplex per start), L-BFGS and steepest descent with
//! exact gradients
//! (forward-mode AD through the chained map with one dual direction per parameter, or the
//! adjoint sweep of [`Forward::adjoint_ms_grad`] for many parameters; no finite
//! differences), and Levenberg–Marquardt (any rate; for many parameters on the Jacobian
//! carried through the adjoint's stored window linearisations). Power-law parameters are
//! `theta = (ln kappa, p)`: kappa's scale is handled by the log. Bounds act as a wall (a
//! large cost outside), so every start inside the bounds stays there. A forward model that
//! loses the orbit gives a large cost and a counted warning, never a crash.

use crate::error::{Error, Result};
use crate::inference::model::forward::Forward;
use crate::inference::model::forward::MAX_FORWARD_PARAMS;
use crate::inference::solve::lm::{self, Jacobian, WeightPrior};
use crate::physics::lanes::Lanes;
use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::gradientdescent::SteepestDescent;
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::neldermead::NelderMead;
use argmin::solver::quasinewton::LBFGS;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

choice!(
    /// One optimiser.
    Optimiser {
        Lm = "lm",
        Lbfgs = "lbfgs",
        NelderMead = "nelder-mead",
        GradientDescent = "gradient-descent",
    }
);

/// Cost returned where the forward model fails (plunge, escape, no convergence) or the
/// parameters leave the bounds: far above any RMS a model that tracks the data can reach.
pub const FAIL_COST: f64 = 1e3;

/// Evaluation counts: of one optimiser run (each run owns its own, so a run's counts do not
/// depend on the runs beside it), or the totals of an objective.
#[derive(Debug, Default)]
pub struct Tally {
    pub evals: AtomicU64,
    pub grad_evals: AtomicU64,
    pub failures: AtomicU64,
    pub last_failure: Mutex<Option<String>>,
    /// The lowest RMS evaluated and the number of residuals it was taken over.
    best: Mutex<Option<(f64, usize)>>,
}

impl Tally {
    fn fail(&self, e: &Error) {
        self.failures.fetch_add(1, Ordering::Relaxed);
        *self.last_failure.lock().unwrap() = Some(e.to_string());
    }

    fn saw(&self, rms: f64, residuals: usize) {
        let mut b = self.best.lock().unwrap();
        if b.map_or(true, |(r, _)| rms < r) {
            *b = Some((rms, residuals));
        }
    }

    /// Cost and gradient evaluations together.
    pub fn all_evals(&self) -> u64 {
        self.evals.load(Ordering::Relaxed) + self.grad_evals.load(Ordering::Relaxed)
    }

    /// Add a run's counts.
    pub fn absorb_run(&self, run: &Run) {
        self.absorb(&run.tally);
    }

    /// Add another tally's counts (its last failure, if any, becomes this one's).
    fn absorb(&self, o: &Tally) {
        for (a, b) in [
            (&self.evals, &o.evals),
            (&self.grad_evals, &o.grad_evals),
            (&self.failures, &o.failures),
        ] {
            a.fetch_add(b.load(Ordering::Relaxed), Ordering::Relaxed);
        }
        if let Some(f) = o.last_failure.lock().unwrap().clone() {
            *self.last_failure.lock().unwrap() = Some(f);
        }
    }
}

/// Most dual directions in one forward-mode pass of [`Objective::jacobian`] (wider passes
/// cost more per direction).
pub const MAX_LANES: usize = 8;

/// The fit objective: RMS phase residual (rad) of the forward model against the data.
pub struct Objective<'a> {
    pub fwd: &'a Forward,
    pub data: &'a crate::inference::model::forward::DataFn<'a>,
    /// Bounds on each parameter (power law: theta = (ln kappa, p)).
    pub bounds: Vec<[f64; 2]>,
    /// Gradients by the adjoint sweep (otherwise forward-mode AD over the parameters).
    pub adjoint: bool,
    /// A weight prior (free rates), minimised with the residuals by L-BFGS and LM.
    pub prior: Option<WeightPrior>,
    /// Free rates: LM has converged when an accepted step moves the recovered function
    /// `ln(-Edot)` by less than this anywhere on the rate's span.
    pub rate_tol: Option<f64>,
    /// Every evaluation: each run's tally is added when it ends, calls made on the objective
    /// itself directly.
    pub totals: Tally,
}

/// One optimiser run's view of the objective: the same costs, counted in its own tally.
pub struct Probe<'o, 'a> {
    pub obj: &'o Objective<'a>,
    pub tally: Tally,
}

impl Probe<'_, '_> {
    /// RMS residual at theta (rad); `FAIL_COST` outside the bounds or where the model fails.
    pub fn rms(&self, th: &[f64]) -> f64 {
        self.obj.rms_in(th, &self.tally)
    }
    /// See [`Objective::residuals_and_jacobian`].
    pub fn residuals_and_jacobian(&self, th: &[f64]) -> Option<Jacobian> {
        self.obj.jacobian_in(th, &self.tally)
    }
    /// See [`Objective::ms_and_grad`].
    pub fn ms_and_grad(&self, th: &[f64]) -> (f64, Vec<f64>) {
        self.obj.ms_and_grad_in(th, &self.tally)
    }
}

impl<'a> Objective<'a> {
    pub fn new(
        fwd: &'a Forward,
        data: &'a crate::inference::model::forward::DataFn<'a>,
        kappa_bounds: [f64; 2],
        p_bounds: [f64; 2],
    ) -> Self {
        Objective {
            fwd,
            data,
            bounds: vec![[kappa_bounds[0].ln(), kappa_bounds[1].ln()], p_bounds],
            adjoint: false,
            prior: None,
            rate_tol: None,
            totals: Tally::default(),
        }
    }

    /// Objective for a free rate of `n` parameters, each within `[-bound, bound]`;
    /// `adjoint`: gradients by the adjoint sweep.
    pub fn free(
        fwd: &'a Forward,
        data: &'a crate::inference::model::forward::DataFn<'a>,
        n: usize,
        bound: f64,
        adjoint: bool,
    ) -> Self {
        Objective {
            fwd,
            data,
            bounds: vec![[-bound, bound]; n],
            adjoint,
            prior: None,
            rate_tol: None,
            totals: Tally::default(),
        }
    }

    /// A view for one optimiser run, with its own tally (see [`Objective::record`]).
    pub fn probe(&self) -> Probe<'_, 'a> {
        Probe {
            obj: self,
            tally: Tally::default(),
        }
    }

    /// Add a finished run's counts to the totals (in start order: the last failure
    /// reported is then the same whatever the thread count).
    pub fn record(&self, run: &Run) {
        self.totals.absorb(&run.tally);
    }

    fn inside(&self, th: &[f64]) -> bool {
        th.len() == self.bounds.len()
            && th
                .iter()
                .zip(&self.bounds)
                .all(|(x, b)| x.is_finite() && *x >= b[0] && *x <= b[1])
    }

    /// RMS residual at theta (rad); `FAIL_COST` outside the bounds or where the model fails.
    pub fn rms(&self, th: &[f64]) -> f64 {
        self.rms_in(th, &self.totals)
    }

    fn rms_in(&self, th: &[f64], t: &Tally) -> f64 {
        t.evals.fetch_add(1, Ordering::Relaxed);
        if !self.inside(th) {
            return FAIL_COST;
        }
        match self.fwd.residuals::<f64>(Some(th), self.data) {
            Ok(r) => {
                let rms = r.rms();
                t.saw(rms, r.r.len());
                rms
            }
            Err(e) => {
                t.fail(&e);
                FAIL_COST
            }
        }
    }

    /// Residual vector and its exact Jacobian in theta (see [`Objective::jacobian`]: forward
    /// mode up to [`MAX_LANES`] dual directions per pass, or in adjoint mode the window
    /// linearisations); `None` where the model fails or theta leaves the bounds.
    pub fn residuals_and_jacobian(&self, th: &[f64]) -> Option<Jacobian> {
        self.jacobian_in(th, &self.totals)
    }

    fn jacobian_in(&self, th: &[f64], t: &Tally) -> Option<Jacobian> {
        t.grad_evals.fetch_add(1, Ordering::Relaxed);
        if !self.inside(th) {
            return None;
        }
        match self.jacobian(th) {
            Ok((r, j)) => {
                if !r.is_empty() {
                    let rms = (r.iter().map(|x| x * x).sum::<f64>() / r.len() as f64).sqrt();
                    t.saw(rms, r.len());
                }
                Some((r, j))
            }
            Err(e) => {
                t.fail(&e);
                None
            }
        }
    }

    /// The residuals' Jacobian; not counted. In adjoint mode (many parameters), from the
    /// chain's linearisation ([`Forward::linearised_jacobian`]: one 6-lane sweep whatever
    /// the number of parameters); otherwise by forward mode over the parameters
    /// ([`Objective::forward_jacobian`]).
    pub fn jacobian(&self, th: &[f64]) -> Result<Jacobian> {
        if self.adjoint {
            self.fwd.linearised_jacobian(th, self.data)
        } else {
            self.forward_jacobian(th)
        }
    }

    /// The Jacobian by forward mode over the parameters, whatever the objective's gradient
    /// mode; not counted.
    pub fn forward_jacobian(&self, th: &[f64]) -> Result<Jacobian> {
        use rayon::prelude::*;
        let n = th.len();
        // ceil(n / 8) passes of equal width (26 parameters: four of 7; measured on the MLP
        // fit, 1.19 s per Jacobian against 1.60 s for two passes of 13), in parallel,
        // assembled in parameter order; the split depends on n alone, and each derivative
        // lane is computed on its own, so the bits do not depend on the thread count
        let passes_n = n.div_ceil(MAX_LANES).max(1);
        let width = n.div_ceil(passes_n);
        let offs: Vec<usize> = (0..n).step_by(width).collect();
        macro_rules! pass {
            ($off:expr, $($l:literal)+) => {
                match (n - $off).min(width) {
                    $($l => self.jac_pass::<$l>(th, $off),)+
                    w => Err(Error::msg(format!("a Jacobian pass of {w} lanes"))),
                }
            };
        }
        let passes: Vec<(Vec<f64>, Vec<Vec<f64>>)> = offs
            .par_iter()
            .map(|&off| pass!(off, 1 2 3 4 5 6 7 8))
            .collect::<Result<_>>()?;
        let mut it = passes.into_iter();
        let (r, mut jac) = it
            .next()
            .ok_or_else(|| Error::msg("a Jacobian of no parameters"))?;
        for (_, cols) in it {
            for (row, c) in jac.iter_mut().zip(cols) {
                row.extend_from_slice(&c);
            }
        }
        Ok((r, jac))
    }

    /// One forward-mode pass with `L` dual directions on parameters `off .. off + L`.
    fn jac_pass<const L: usize>(
        &self,
        th: &[f64],
        off: usize,
    ) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
        let td: Vec<Lanes<L>> = th
            .iter()
            .enumerate()
            .map(|(k, &x)| {
                let d = Lanes::<L>::constant(x);
                if k >= off && k < off + L {
                    d.derivative(k - off)
                } else {
                    d
                }
            })
            .collect();
        let res = self.fwd.residuals(Some(&td[..]), self.data)?;
        let w = L.min(th.len() - off);
        Ok(res.r.iter().map(|r| (r.re, r.eps[..w].to_vec())).unzip())
    }

    /// Mean square residual and its exact gradient in theta: forward-mode AD with one dual
    /// direction per parameter (2 ..= 6 parameters), or the adjoint sweep.
    pub fn ms_and_grad(&self, th: &[f64]) -> (f64, Vec<f64>) {
        self.ms_and_grad_in(th, &self.totals)
    }

    fn ms_and_grad_in(&self, th: &[f64], t: &Tally) -> (f64, Vec<f64>) {
        t.grad_evals.fetch_add(1, Ordering::Relaxed);
        let n = th.len();
        if !self.inside(th) {
            return (FAIL_COST * FAIL_COST, vec![0.0; n]);
        }
        let r = if self.adjoint {
            self.fwd
                .adjoint_ms_grad(th, self.data)
                .map(|g| (g.ms, g.grad))
        } else {
            self.forward_grad(th)
        };
        match r {
            Ok(v) => v,
            Err(e) => {
                t.fail(&e);
                (FAIL_COST * FAIL_COST, vec![0.0; n])
            }
        }
    }

    /// Forward-mode mean square and gradient whatever the objective's mode, one dual
    /// direction per parameter (2 ..= [`MAX_FORWARD_PARAMS`]); not counted.
    pub fn forward_grad(&self, th: &[f64]) -> Result<(f64, Vec<f64>)> {
        match th.len() {
            2 => self.forward_ms_grad::<2>(th),
            3 => self.forward_ms_grad::<3>(th),
            4 => self.forward_ms_grad::<4>(th),
            5 => self.forward_ms_grad::<5>(th),
            6 => self.forward_ms_grad::<6>(th),
            n => Err(Error::msg(format!(
                "forward-mode gradients take 2 ..= {MAX_FORWARD_PARAMS} parameters, not {n}: use the adjoint"
            ))),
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
        let td: Vec<Lanes<N>> = th
            .iter()
            .enumerate()
            .map(|(k, &x)| Lanes::<N>::constant(x).derivative(k))
            .collect();
        let res = self.fwd.residuals(Some(&td[..]), self.data)?;
        let n = res.r.len() as f64;
        let mut ms = 0.0;
        let mut g = vec![0.0; N];
        for r in &res.r {
            let rv = r.re;
            let d = r.eps;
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

struct NmProblem<'p, 'o, 'a>(&'p Probe<'o, 'a>);
impl CostFunction for NmProblem<'_, '_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.0.rms(p))
    }
}

struct LbfgsProblem<'p, 'o, 'a>(&'p Probe<'o, 'a>);
impl CostFunction for LbfgsProblem<'_, '_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let r = self.0.rms(p);
        let pen = self.0.obj.prior.as_ref().map_or(0.0, |w| w.ms_part(p).0);
        Ok((r * r + pen) / LBFGS_SCALE)
    }
}
impl Gradient for LbfgsProblem<'_, '_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        let (_, mut g) = self.0.ms_and_grad(p);
        if let Some(w) = &self.0.obj.prior {
            for (a, b) in g.iter_mut().zip(w.ms_part(p).1) {
                *a += b;
            }
        }
        Ok(g.iter().map(|x| x / LBFGS_SCALE).collect())
    }
}

/// One optimiser run, in the rate's own parameters.
#[derive(Debug)]
pub struct Run {
    pub method: Optimiser,
    /// The start.
    pub theta0: Vec<f64>,
    /// The best parameters found.
    pub theta: Vec<f64>,
    pub rms_rad: f64,
    /// Residuals the best RMS was taken over (0 if no evaluation succeeded).
    pub residuals: usize,
    pub iterations: u64,
    /// This run's own cost and gradient evaluations.
    pub evaluations: u64,
    pub status: String,
    /// Whether the run stopped by its own convergence test (not at its iteration limit,
    /// nor at a failed forward model).
    pub converged: bool,
    /// This run's counts (see [`Objective::record`]).
    pub tally: Tally,
}

impl Probe<'_, '_> {
    fn finish(
        self,
        method: Optimiser,
        theta0: &[f64],
        theta: Vec<f64>,
        rms_rad: f64,
        iterations: u64,
        (status, converged): (String, bool),
    ) -> Run {
        let residuals = self.tally.best.lock().unwrap().map_or(0, |b| b.1);
        Run {
            method,
            theta0: theta0.to_vec(),
            theta,
            rms_rad,
            residuals,
            iterations,
            evaluations: self.tally.all_evals(),
            status,
            converged,
            tally: self.tally,
        }
    }
}

/// Nelder–Mead from one start theta0, initial simplex steps 0.3 in each parameter (power
/// law: in ln kappa and p).
pub fn nelder_mead(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<Run> {
    let probe = obj.probe();
    let mut simplex = vec![theta0.to_vec()];
    for k in 0..theta0.len() {
        let mut v = theta0.to_vec();
        v[k] += 0.3;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-12)
        .map_err(|e| Error::msg(e.to_string()))?;
    let res = Executor::new(NmProblem(&probe), solver)
        .configure(|s| s.max_iters(max_iters))
        .run()
        .map_err(|e| Error::msg(format!("Nelder–Mead: {e}")))?;
    let st = res.state();
    let best = st.get_best_param().cloned().unwrap_or(theta0.to_vec());
    let (cost, iters) = (st.get_best_cost(), st.get_iter());
    let status = (
        format!("{:?}", st.get_termination_status()),
        argmin_converged(st.get_termination_reason()),
    );
    drop(res);
    Ok(probe.finish(Optimiser::NelderMead, theta0, best, cost, iters, status))
}

/// Whether an argmin run stopped by its own convergence test (not at its iteration limit).
fn argmin_converged(reason: Option<&argmin::core::TerminationReason>) -> bool {
    use argmin::core::TerminationReason as R;
    matches!(reason, Some(R::SolverConverged | R::TargetCostReached))
}

/// Levenberg–Marquardt ([`lm::minimise`]) on the residual vector with its exact AD
/// Jacobian (any number of parameters: forward mode in passes of up to [`MAX_LANES`]
/// directions, or the adjoint's linearisation), minimising `sum r^2` plus the objective's
/// weight prior within its bounds, from theta0, with a Levenberg floor of 1e-6 of the
/// normal matrix's mean diagonal on the scaling (so a direction without curvature, an MLP
/// unit's input weights while its output weight is zero, is damped, not left singular or
/// handed to the prior alone). Stops when a step changes theta by less than 1e-9 or the
/// objective by less than 1e-12 relative; free rates also when a step moves the rate by
/// less than the objective's `rate_tol`, or lowers chi^2 at the current residual scale by
/// less than 0.01 (`EndpointStop`).
pub fn levenberg_marquardt(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<Run> {
    levenberg_marquardt_tol(obj, theta0, max_iters, 1e-12)
}

/// The endpoint objective of one run as a least-squares problem: the sum of squares from
/// the RMS (none outside the bounds or where the model fails), the objective's weight
/// prior and bounds.
struct EndpointLs<'p, 'o, 'a> {
    probe: &'p Probe<'o, 'a>,
    /// The number of residuals (from the last Jacobian).
    n_res: std::cell::Cell<usize>,
}

impl lm::Problem for EndpointLs<'_, '_, '_> {
    fn cost(&self, th: &[f64]) -> Option<f64> {
        let rms = self.probe.rms(th);
        (rms < FAIL_COST).then(|| rms * rms * self.n_res.get() as f64)
    }
    fn jacobian(&self, th: &[f64]) -> Result<Jacobian> {
        let Some((r, j)) = self.probe.residuals_and_jacobian(th) else {
            // the model's own error, or the bounds theta lies outside
            let why = self.probe.tally.last_failure.lock().unwrap().clone();
            return Err(Error::msg(why.unwrap_or_else(|| {
                format!(
                    "the start lies outside the bounds {:?} (ln kappa and p for the power law)",
                    self.probe.obj.bounds
                )
            })));
        };
        self.n_res.set(r.len().max(1));
        Ok((r, j))
    }
    fn bounds(&self) -> Vec<[f64; 2]> {
        self.probe.obj.bounds.clone()
    }
    fn prior(&self) -> Option<&WeightPrior> {
        self.probe.obj.prior.as_ref()
    }
}

/// The endpoint fits' stop rule: [`lm::RelativeDecrease`], and for free rates (the
/// objective's `rate_tol`) an accepted step after the second that moves the recovered
/// `ln(-Edot)` by less than `rate_tol` anywhere on the rate's span, or that lowers chi^2 at
/// the current residual scale by less than 0.01 as a near-Gauss–Newton step (damping at
/// most 1e-3): an over-complete MLP crawling along a valley the data leave flat. (From an
/// exact power law the first steps move the rate little, hence not the first two.)
struct EndpointStop<'r> {
    base: lm::RelativeDecrease,
    rate: &'r crate::inference::model::rates::Rate,
    rate_tol: Option<f64>,
}

impl lm::StopRule for EndpointStop<'_> {
    fn accepted(&self, s: &lm::Accepted) -> Option<String> {
        if let Some(st) = self.base.accepted(s) {
            return Some(st);
        }
        let tol = self.rate_tol?;
        let m = self.rate.max_log_change(s.x, s.x_old);
        let dchi2 = (s.cost_old - s.cost) / (s.cost_old / s.n_res as f64);
        ((m < tol || (dchi2 < 1e-2 && s.lambda <= 1e-3)) && s.iteration > 2).then(|| {
            format!(
                "converged (the rate moved by {m:.1e} in ln on its span, tolerance {tol:.0e}; the step lowered chi^2 by {dchi2:.1e} at the residual scale)"
            )
        })
    }
    fn stalled(&self, s: &lm::Stalled) -> (bool, String) {
        self.base.stalled(s)
    }
}

/// [`levenberg_marquardt`] stopping when an accepted step lowers the objective by less than
/// `ftol` relative (or moves theta by less than 1e-9).
pub fn levenberg_marquardt_tol(
    obj: &Objective,
    theta0: &[f64],
    max_iters: u64,
    ftol: f64,
) -> Result<Run> {
    let probe = obj.probe();
    let ls = EndpointLs {
        probe: &probe,
        n_res: std::cell::Cell::new(1),
    };
    let rule = EndpointStop {
        base: lm::RelativeDecrease { ftol, xtol: 1e-9 },
        rate: &obj.fwd.rate,
        rate_tol: obj.rate_tol,
    };
    let opt = lm::Options {
        max_iters,
        floor: 1e-6,
    };
    let run = lm::minimise(&ls, theta0, &rule, &opt).map_err(|e| {
        Error::msg(format!(
            "Levenberg–Marquardt: the forward model fails at the start theta = {theta0:?}: {e}"
        ))
    })?;
    let penalty = obj.prior.as_ref().map_or(0.0, |w| w.penalty(&run.x));
    let rms = ((run.chi2 - penalty).max(0.0) / ls.n_res.get() as f64).sqrt();
    let status = (run.status, run.converged);
    Ok(probe.finish(Optimiser::Lm, theta0, run.x, rms, run.iterations, status))
}

/// L-BFGS with exact gradients (forward-mode AD or the adjoint) from theta0.
pub fn lbfgs(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<Run> {
    let ls = MoreThuenteLineSearch::new();
    let solver = LBFGS::new(ls, 7)
        .with_tolerance_grad(1e-10)
        .and_then(|s| s.with_tolerance_cost(1e-14))
        .map_err(|e| Error::msg(e.to_string()))?;
    let probe = obj.probe();
    let (best, rms, iters, status) =
        run_gradient_solver(&probe, solver, Optimiser::Lbfgs, theta0, max_iters)?;
    Ok(probe.finish(Optimiser::Lbfgs, theta0, best, rms, iters, status))
}

/// Steepest descent (first order: the step along `-grad` by a More–Thuente line search)
/// with the same exact gradients, from theta0.
pub fn gradient_descent(obj: &Objective, theta0: &[f64], max_iters: u64) -> Result<Run> {
    let solver = SteepestDescent::new(MoreThuenteLineSearch::new());
    let probe = obj.probe();
    let m = Optimiser::GradientDescent;
    let (best, rms, iters, status) = run_gradient_solver(&probe, solver, m, theta0, max_iters)?;
    Ok(probe.finish(m, theta0, best, rms, iters, status))
}

/// The best parameters, RMS, iterations, and status and convergence of a gradient solver's
/// run.
type Outcome = (Vec<f64>, f64, u64, (String, bool));

fn run_gradient_solver<'p, 'o, 'a, S>(
    probe: &'p Probe<'o, 'a>,
    solver: S,
    method: Optimiser,
    theta0: &[f64],
    max_iters: u64,
) -> Result<Outcome>
where
    S: argmin::core::Solver<
        LbfgsProblem<'p, 'o, 'a>,
        argmin::core::IterState<Vec<f64>, Vec<f64>, (), (), (), f64>,
    >,
{
    let res = Executor::new(LbfgsProblem(probe), solver)
        .configure(|s| s.param(theta0.to_vec()).max_iters(max_iters))
        .run()
        .map_err(|e| Error::msg(format!("{}: {e}", method.name())))?;
    let st = res.state();
    let best = st.get_best_param().cloned().unwrap_or(theta0.to_vec());
    let rms = (st.get_best_cost() * LBFGS_SCALE).sqrt();
    Ok((
        best,
        rms,
        st.get_iter(),
        (
            format!("{:?}", st.get_termination_status()),
            argmin_converged(st.get_termination_reason()),
        ),
    ))
}
