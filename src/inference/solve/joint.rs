//! The joint fit of a drag and the vacuum's nuisance parameters to a noisy phase history
//! (SPEC 6): bounded Levenberg–Marquardt on the weighted residuals of [`Joint`] with their
//! exact Jacobian (forward-mode AD), the vacuum-only fit over growing spans, the drag fit
//! from several starts, and the Fisher matrix and covariance at the optimum (the likelihood
//! ratio's significance is in `stats::special`, the verdict in `analysis::verdict`).
//!
//! The fit is the one bounded Levenberg–Marquardt of [`lm`](mod@crate::inference::solve::lm) (MINPACK's trust-region form:
//! the scaling by the largest column norms makes the step independent of each parameter's
//! units, ln kappa against a time scale known to 1e-7, and Gauss–Newton steps are taken
//! whenever they fit the trust region, whatever the correlations), with steps kept in the
//! bounds; the converged normal matrix is the Fisher matrix itself, so the errors cost
//! nothing extra. Convergence ([`lm::FisherStep`]): a step below 1e-2 of the parameters'
//! 1-sigma errors (`dx^T F dx < 1e-4`, F the Fisher matrix in units of the fitted sigma),
//! or no step that lowers chi^2 while the Newton decrement `g^T F^-1 g` (the chi^2 a Newton
//! step would still gain) is below 0.1: statistically nothing, and on noiseless data (sigma
//! fitted to the model's own ~5e-4 rad) the last digits of chi^2 are the forward model's
//! rounding. On paper-drag-noise the three starts take 4, 5 and 25 iterations (39, 25 and
//! 45 with the earlier `lambda diag(J^T J)` damping), sample-short 5 (60, unconverged).
//!
//! A time scale or eps off by 1e-4 dephases the whole span by radians, where chi^2 has
//! many local minima a turn apart. The fit therefore grows its span: the free vacuum
//! parameters are fitted first over the first ~10 orbits, then over spans three times
//! longer each, and only then, over the whole history, jointly with the drag from each of
//! the spec's starts (in parallel, the lowest chi^2 kept, ties to the first start).

use crate::error::{Error, Result};
use crate::inference::model::likelihood::{Joint, Param, NP};
use crate::inference::solve::{lm, multistart};
use crate::inference::stats::linalg::normal_equations;
use nalgebra::DMatrix;
use std::f64::consts::PI;

use crate::inference::solve::lm::LmRun;

/// Largest Newton decrement at which a fit that no step improves counts as converged.
pub const STALL_DECREMENT: f64 = 0.1;

/// The joint model's chi^2 over its first `n` samples as a [`lm::Problem`].
struct Chi2<'j, 'a> {
    j: &'j Joint<'a>,
    n: usize,
}

impl lm::Problem for Chi2<'_, '_> {
    fn cost(&self, x: &[f64]) -> Option<f64> {
        self.j.chi2(x, self.n).ok()
    }
    fn jacobian(&self, x: &[f64]) -> Result<lm::Jacobian> {
        self.j.jacobian(x, self.n)
    }
    fn bounds(&self) -> Vec<[f64; 2]> {
        self.j
            .free
            .iter()
            .map(|p| self.j.bounds[p.index()])
            .collect()
    }
}

/// Bounded Levenberg–Marquardt ([`lm::minimise`]) over the first `n` samples from `x0`
/// (fit order), converged by [`lm::FisherStep`]: a step below 1e-2 sigma, or no step
/// and a Newton decrement below [`STALL_DECREMENT`].
pub fn lm(j: &Joint<'_>, x0: &[f64], n: usize, max_iter: u64) -> Result<LmRun> {
    let n = n.min(j.n());
    let rule = lm::FisherStep {
        tol: 1e-2,
        stall_decrement: STALL_DECREMENT,
        sigma_fitted: j.data.noise.fitted_scale(),
        dof: n.saturating_sub(x0.len()).max(1) as f64,
    };
    let opt = lm::Options {
        max_iters: max_iter,
        floor: 0.0,
    };
    lm::minimise(&Chi2 { j, n }, x0, &rule, &opt)
}

/// A fitted joint model with its uncertainties.
#[derive(Clone, Debug)]
pub struct JointFit {
    pub free: Vec<Param>,
    /// Every parameter at the optimum (internal form).
    pub full: [f64; NP],
    /// chi^2 of the samples and the priors' pulls together (what the fit minimises).
    pub chi2: f64,
    /// chi^2 of the samples alone.
    pub chi2_data: f64,
    /// The prior pulls at the optimum.
    pub pulls: Vec<(Param, f64)>,
    /// The priors' widths (internal form) behind those pulls.
    pub pull_widths: Vec<(Param, f64)>,
    pub n: usize,
    pub dof: usize,
    /// The fitted sigma (orbital rad; sigma fitted only): `sqrt(chi^2_unweighted / dof)`.
    pub sigma_hat: Option<f64>,
    /// Covariance of the free parameters (internal form, fit order); `None` where the
    /// Fisher matrix is singular (a parameter the data do not constrain).
    pub cov: Option<DMatrix<f64>>,
    /// The Fisher matrix (internal form), in units of the fitted sigma when fitted.
    pub fisher: DMatrix<f64>,
    pub run: LmRun,
    /// Iterations of the span-growing stages before the final run.
    pub stage_iterations: u64,
    pub evals: u64,
    pub jacobians: u64,
    /// Unweighted residuals (orbital rad): RMS and largest magnitude.
    pub rms_rad: f64,
    pub max_abs_rad: f64,
}

impl JointFit {
    /// The natural value of every free parameter (kappa, p, phi0, time_scale, eps, accel).
    pub fn natural(&self) -> Vec<f64> {
        self.free
            .iter()
            .map(|p| p.natural(self.full[p.index()]))
            .collect()
    }

    /// 1-sigma errors of the natural parameters (a log parameter's error times its value).
    pub fn errors(&self) -> Option<Vec<f64>> {
        let c = self.cov.as_ref()?;
        Some(
            self.free
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let e = c[(k, k)].max(0.0).sqrt();
                    if p.is_log() {
                        e * p.natural(self.full[p.index()])
                    } else {
                        e
                    }
                })
                .collect(),
        )
    }

    /// The correlation matrix (fit order).
    pub fn correlation(&self) -> Option<Vec<Vec<f64>>> {
        let c = self.cov.as_ref()?;
        let k = self.free.len();
        Some(
            (0..k)
                .map(|a| {
                    (0..k)
                        .map(|b| c[(a, b)] / (c[(a, a)] * c[(b, b)]).sqrt())
                        .collect()
                })
                .collect(),
        )
    }

    /// The internal covariance of two parameters (0 where either is fixed).
    pub fn cov_of(&self, a: Param, b: Param) -> f64 {
        let (Some(c), Some(i), Some(j)) = (
            self.cov.as_ref(),
            self.free.iter().position(|p| *p == a),
            self.free.iter().position(|p| *p == b),
        ) else {
            return 0.0;
        };
        c[(i, j)]
    }
}

/// The spans of the growing-span stages: ~10 orbits, then x3, strictly below the whole.
fn stage_samples(j: &Joint<'_>) -> Vec<usize> {
    let t = &j.data.t;
    let t0 = t[0];
    let total = t[t.len() - 1] - t0;
    let mut out = Vec::new();
    let mut span = 20.0 * PI;
    while span < 0.6 * total {
        let n = t.partition_point(|&x| x <= t0 + span);
        if n >= 8 && out.last().is_none_or(|&m| n > m) {
            out.push(n);
        }
        span *= 3.0;
    }
    out
}

/// Fit the vacuum parameters of `j` (those free) over growing spans; returns every
/// parameter afterwards and the iterations spent.
fn vacuum_stages(j: &Joint<'_>, max_iter: u64) -> Result<([f64; NP], u64)> {
    let vac: Vec<Param> = j.free.iter().copied().filter(|p| !p.is_drag()).collect();
    let mut base = j.base;
    let mut iters = 0;
    if vac.is_empty() {
        return Ok((base, 0));
    }
    for n in stage_samples(j) {
        let sub = j.with(j.drag, vac.clone(), base);
        let r = lm(&sub, &sub.start(), n, max_iter.min(25))?;
        iters += r.iterations;
        base = sub.full(&r.x);
    }
    Ok((base, iters))
}

/// Covariance, Fisher matrix and residual summary at the end of a run.
fn finish(j: &Joint<'_>, run: LmRun, stage_iterations: u64) -> Result<JointFit> {
    let n = j.n();
    let k = run.x.len();
    let dof = n.saturating_sub(k).max(1);
    let (fisher, jacobians) = if k == 0 {
        (DMatrix::zeros(0, 0), 0)
    } else {
        let (r, jac) = j.jacobian(&run.x, n)?;
        (normal_equations(&jac, Some(&r), k).0, 1)
    };
    let raw = j.raw_residuals(&run.x)?;
    let rms_rad = (raw.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    let max_abs_rad = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let full = j.full(&run.x);
    let pulls = j.pulls(&full);
    let chi2_data = run.chi2 - pulls.iter().map(|(_, u)| u * u).sum::<f64>();
    let sigma_hat = j
        .data
        .noise
        .fitted_scale()
        .then(|| (chi2_data / dof as f64).sqrt());
    let scale = sigma_hat.map_or(1.0, |s| s * s);
    let cov = if k == 0 {
        Some(DMatrix::zeros(0, 0))
    } else {
        fisher.clone().cholesky().map(|c| c.inverse() * scale)
    };
    Ok(JointFit {
        free: j.free.clone(),
        full,
        chi2: run.chi2,
        chi2_data,
        pulls,
        pull_widths: j
            .free
            .iter()
            .filter_map(|p| j.prior[p.index()].map(|[_, w]| (*p, w)))
            .collect(),
        n,
        dof,
        sigma_hat,
        cov,
        fisher,
        evals: run.evals,
        jacobians: run.jacobians + jacobians,
        stage_iterations,
        run,
        rms_rad,
        max_abs_rad,
    })
}

/// The vacuum-only fit of a joint model (its vacuum parameters over growing spans, then the
/// whole history).
pub fn fit_vacuum(j: &Joint<'_>, max_iter: u64) -> Result<JointFit> {
    let vac: Vec<Param> = j.free.iter().copied().filter(|p| !p.is_drag()).collect();
    let v = j.with(false, vac, j.base);
    let (base, it) = vacuum_stages(&v, max_iter)?;
    let v = v.with(false, v.free.clone(), base);
    let run = lm(&v, &v.start(), v.n(), max_iter)?;
    finish(&v, run, it)
}

/// The vacuum parameters of a joint model fitted with the drag on and held at `base`'s
/// `(kappa, p)` (a conditional fit: a profile likelihood's point, or a grid cell's
/// Laplace-marginalised vacuum); its `free` are the vacuum parameters.
pub fn fit_conditional(j: &Joint<'_>, base: [f64; NP], max_iter: u64) -> Result<JointFit> {
    let vac: Vec<Param> = j.free.iter().copied().filter(|p| !p.is_drag()).collect();
    let s = j.with(true, vac, base);
    let run = lm(&s, &s.start(), s.n(), max_iter)?;
    finish(&s, run, 0)
}

/// The joint fit with the drag from each start `(kappa, p)` (the vacuum parameters from
/// `vacuum_base`, e.g. the vacuum-only fit's), in parallel; every start's fit, in start
/// order.
pub fn fit_drag_all(
    j: &Joint<'_>,
    vacuum_base: [f64; NP],
    starts: &[[f64; 2]],
    max_iter: u64,
) -> Result<Vec<([f64; 2], JointFit)>> {
    if starts.is_empty() {
        return Err(Error::msg("no start for the joint fit"));
    }
    multistart::from_starts(starts, |[kappa, p]| {
        let mut base = vacuum_base;
        let kb = j.bounds[Param::LnKappa.index()];
        let pb = j.bounds[Param::P.index()];
        base[Param::LnKappa.index()] = kappa.ln().clamp(kb[0], kb[1]);
        base[Param::P.index()] = p.clamp(pb[0], pb[1]);
        let s = j.with(true, j.free.clone(), base);
        let r = lm(&s, &s.start(), s.n(), max_iter)?;
        finish(&s, r, 0)
    })
}

/// [`fit_drag_all`]'s lowest chi^2 (ties to the first start).
pub fn fit_drag(
    j: &Joint<'_>,
    vacuum_base: [f64; NP],
    starts: &[[f64; 2]],
    max_iter: u64,
) -> Result<JointFit> {
    let mut all = fit_drag_all(j, vacuum_base, starts, max_iter)?;
    let best =
        multistart::best(&all, |r| r.1.chi2).ok_or_else(|| Error::msg("no joint fit ran"))?;
    Ok(all.swap_remove(best).1)
}
