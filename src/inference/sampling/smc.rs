//! Sequential Monte Carlo with adaptive tempering (issue 32.2).
//!
//! `N` particles move along the path of densities
//! `gamma_beta(x) = r(x)^(1 - beta) (L(x) pi(x))^beta`, `beta` from 0 to 1, where the
//! reference `r` is either the prior (`r = pi`: the classic path `pi L^beta`, for problems
//! without a usable fit) or the Laplace approximation of the posterior: the importance
//! sampler's multivariate Student-t on the joint fit's optimum and covariance
//! ([`super::importance`]). Both references are normalised densities, so the path's
//! normalising constant runs from 1 to `Z`. Each stage
//!
//! 1. picks the next temperature by bisection so that the incremental weights
//!    `w_i = exp((beta' - beta) l_i)`, `l_i = ln(L pi / r)(x_i)`, keep a Kish effective sample
//!    size of [`ESS_KEEP`] of the particles (Jasra, Stephens, Doucet & Tsagaris 2011; with
//!    equal weights before each step this is Zhou, Johansen & Aston's 2016 conditional ESS), or
//!    1 when that already holds there;
//! 2. multiplies the running evidence by `mean(w)` (Del Moral, Doucet & Jasra 2006) and adds the
//!    stage's relative variance `(N sum W^2 - 1) / (N - 1)` (normalised `W`) to the error's;
//! 3. resamples systematically by `w`;
//! 4. moves every particle by a `gamma_beta'`-invariant Metropolis kernel until the particles
//!    have taken [`MOVES`] accepted moves on average and [`MOVED`] of them have left the point
//!    the resampling put them on. The kernel alternates an independence proposal (a Student-t
//!    on the particles' weighted mean and covariance, x [`super::importance::WIDEN`]^2: one
//!    accepted step is a fresh draw, and on the near-Gaussian posteriors of a well-measured
//!    inspiral most are accepted) with a random walk preconditioned by the particles'
//!    covariance (`x' = x + s L z`, `L L^T` the covariance; `s` starts at `2.38 / sqrt(d)` and
//!    is adapted after every sweep towards the acceptance 0.234 of Roberts, Gelman & Gilks
//!    1997), which follows what the ellipsoid does not: a curved valley, a density piled at a
//!    prior's edge, the modes of a mixture the independence proposal straddles.
//!
//! The run fails (not `converged`, with a warning) where a sweep's acceptance falls below
//! [`MIN_ACCEPTANCE`] (the walk has stopped moving: the particles are copies, and the evidence
//! and the posterior are not to be trusted) or the moves reach [`MAX_SWEEPS`] before the
//! particles have moved; it stops with an error after [`MAX_STAGES`] stages.
//!
//! The evidence's error is the sum of the stages' relative variances: exact for independent
//! particles at every stage, which the moves' stopping rule aims at; `examples/
//! known_evidences.rs` checks its calibration over seeds (the RMS deviation from the truth
//! against the quoted error).
//!
//! Every particle's sweep runs in parallel from its own stream (ChaCha8 seeded by the run's
//! seed, the stage, the sweep and the particle's index) and the results are collected in
//! particle order: the same bits whatever the thread count.
//!
//! Written here rather than bound from pocoMC or an SMC crate: the Rust crates found
//! (`smcrs`-style particle filters) filter state-space models, not tempered posteriors, and
//! the algorithm above is two hundred lines over the importance sampler's pieces.

use crate::inference::sampling::importance::{self, systematic, StudentT, Weights, DOF, WIDEN};
use crate::inference::sampling::{
    Evidence, Posterior, Problem, Run, Sampler, Settings, Target, Tick,
};
use crate::inference::stats::linalg::cholesky_lower;
use crate::inference::stats::rng::{splitmix64, standard_normal};
use crate::inference::stats::special::log_sum_exp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// The fraction of the particles' effective sample size each tempering step keeps.
pub const ESS_KEEP: f64 = 0.5;
/// Accepted moves per particle, on average, asked of each stage's moves. Measured on the
/// testbed (`examples/known_evidences.rs`, 20 seeds, the prior reference): with 3, the RMS
/// deviation of ln Z over its quoted error is 0.71-1.23 on all five problems; stopping
/// instead once the particles' memory of their resampled points falls below 0.2 (with 1.5
/// moves at least) gave 1.25-1.32 on the Gaussians and never stopped on the mixture (a
/// particle keeps its mode), so the memory is reported, not used.
pub const MOVES: f64 = 3.0;
/// The fraction of particles that must have left their resampled point.
pub const MOVED: f64 = 0.95;
/// The most sweeps of moves per stage.
pub const MAX_SWEEPS: usize = 80;
/// The most tempering stages.
pub const MAX_STAGES: usize = 500;
/// A positive coordinate whose particles' logs have a larger standard deviation than this
/// is moved in its log.
pub const LOG_SD: f64 = 2.0;
/// The least fraction of the Laplace approximation's draws inside the prior (with a finite
/// likelihood) at which the tempering starts from it rather than from the prior.
pub const MIN_INSIDE: f64 = 0.1;
/// A sweep accepting fewer than this fraction of its proposals has stopped moving.
pub const MIN_ACCEPTANCE: f64 = 0.01;
/// The last stage's memory above which the run warns that its ESS is an upper bound (on the
/// vacuum history of `tests/sample.rs`, p unconstrained over [-60, 60] as kappa goes to 0:
/// 0.97, with the evidence and kappa's quantiles still those of a brute-force grid).
pub const MEMORY_WARN: f64 = 0.9;
/// The random walk's target acceptance.
const RW_TARGET: f64 = 0.234;

/// Sequential Monte Carlo (this module).
pub struct Smc;

/// Where the tempering starts.
pub enum Reference<'a> {
    /// The prior (`gamma_0 = pi`).
    Prior,
    /// A normalised proposal density over `R^d` (the Laplace approximation's Student-t).
    Laplace(&'a StudentT),
}

impl Reference<'_> {
    fn name(&self) -> &'static str {
        match self {
            Reference::Prior => "prior",
            Reference::Laplace(_) => "laplace",
        }
    }
}

/// One tempering stage.
#[derive(Clone, Debug, Serialize)]
pub struct Stage {
    /// The temperature reached.
    pub beta: f64,
    /// The incremental weights' Kish ESS, as a fraction of the particles with finite weight.
    pub ess_fraction: f64,
    /// Sweeps of moves, and their acceptance (independence proposal, random walk).
    pub sweeps: usize,
    pub accept_independence: f64,
    pub accept_walk: f64,
    /// Accepted moves per particle, on average, and the fraction that left their point.
    pub moves: f64,
    pub moved: f64,
    /// The largest over the parameters of `|corr(x before the moves, x after)|` across the
    /// particles: what the moves left of the resampling's duplicates.
    pub memory: f64,
    /// The effective sample size this implies for the particles' means,
    /// `min_k N / (r_k^2 N / E + 1 - r_k^2)` (`E` the weights' Kish ESS: each moved particle
    /// is `r` of its resampled origin plus fresh noise).
    pub ess: f64,
}

/// One model's tempered run.
#[derive(Clone, Debug, Serialize)]
pub struct Tempering {
    pub reference: String,
    pub particles: usize,
    pub stages: Vec<Stage>,
    pub ln_z: f64,
    pub ln_z_err: f64,
    /// Likelihood evaluations.
    pub evaluations: usize,
    /// The effective sample size of the posterior rows: the last stage's (the importance
    /// weights' Kish ESS where importance sampling stood).
    pub ess: f64,
    /// The reference draws weighed as an importance sample (PSIS k-hat, ESS), where the run
    /// was asked to stop at them when they pass (`--sampler auto`), and whether it did.
    pub importance: Option<Weights>,
    pub passed: bool,
    /// Why it did not pass.
    pub failure: Option<String>,
}

/// The run's diagnostics: the drag model's tempering and the vacuum model's.
#[derive(Clone, Debug, Serialize)]
pub struct Diagnostics {
    pub drag: Tempering,
    pub vacuum: Option<Tempering>,
}

impl std::fmt::Display for Tempering {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ladder: Vec<String> = self
            .stages
            .iter()
            .map(|s| format!("{:.3e}", s.beta))
            .collect();
        let ladder = if ladder.len() > 10 {
            format!(
                "{} .. {} ({} stages)",
                ladder[..4].join(", "),
                ladder[ladder.len() - 2..].join(", "),
                ladder.len()
            )
        } else {
            ladder.join(", ")
        };
        let last = self.stages.last();
        if let (Some(w), None) = (&self.importance, last) {
            return write!(
                f,
                "{} draws from the {}: importance sampling stands (k-hat {:.3}, bound {:.3}; ESS {:.0}, {:.1}%, at least {} asked), no tempering needed; ln Z {:.4} +- {:.4}",
                self.particles,
                self.reference,
                w.k_hat,
                w.k_hat_max,
                w.ess,
                100.0 * w.ess_fraction,
                importance::MIN_ESS,
                self.ln_z,
                self.ln_z_err
            );
        }
        write!(
            f,
            "{}{} particles from the {}, beta {ladder}; {} evaluations; last stage: {} sweeps, acceptance {:.2} (independence) / {:.2} (walk), {:.1} moves per particle, {:.0}% moved, memory {:.2}, ESS {:.0}: {}; ln Z {:.4} +- {:.4}",
            match &self.importance {
                Some(w) => format!(
                    "importance sampling first: k-hat {:.3} (bound {:.3}), ESS {:.0} ({:.1}%): {}; ",
                    w.k_hat,
                    w.k_hat_max,
                    w.ess,
                    100.0 * w.ess_fraction,
                    if w.passed { "too few effective draws, tempered" } else { "failed, tempered" }
                ),
                None => String::new(),
            },
            self.particles,
            self.reference,
            self.evaluations,
            last.map_or(0, |s| s.sweeps),
            last.map_or(f64::NAN, |s| s.accept_independence),
            last.map_or(f64::NAN, |s| s.accept_walk),
            last.map_or(f64::NAN, |s| s.moves),
            100.0 * last.map_or(f64::NAN, |s| s.moved),
            last.map_or(f64::NAN, |s| s.memory),
            last.map_or(f64::NAN, |s| s.ess),
            match &self.failure {
                None => "passed".to_string(),
                Some(w) => format!("FAILED ({w})"),
            },
            self.ln_z,
            self.ln_z_err
        )
    }
}

impl std::fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "smc (drag): {}", self.drag)?;
        if let Some(v) = &self.vacuum {
            writeln!(f, "smc (vacuum): {v}")?;
        }
        Ok(())
    }
}

/// A particle: its point and the densities there.
#[derive(Clone, Debug)]
struct Particle {
    x: Vec<f64>,
    ln_l: f64,
    ln_prior: f64,
    ln_ref: f64,
    /// `ln(L pi / r)`; `-inf` outside the prior's support or where the model fails.
    ell: f64,
}

impl Particle {
    fn at(target: &dyn Target, reference: &Reference<'_>, x: Vec<f64>) -> Particle {
        let ln_prior = target.ln_prior(&x);
        let ln_l = if ln_prior.is_finite() {
            target.ln_likelihood(&x)
        } else {
            f64::NEG_INFINITY
        };
        let ok = ln_prior.is_finite() && ln_l.is_finite();
        let (ln_ref, ell) = match reference {
            Reference::Prior => (ln_prior, if ok { ln_l } else { f64::NEG_INFINITY }),
            Reference::Laplace(q) => {
                let r = q.ln_pdf(&x);
                (
                    r,
                    if ok {
                        ln_l + ln_prior - r
                    } else {
                        f64::NEG_INFINITY
                    },
                )
            }
        };
        Particle {
            x,
            ln_l,
            ln_prior,
            ln_ref,
            ell,
        }
    }

    /// `ln gamma_beta` at this particle.
    fn ln_gamma(&self, beta: f64) -> f64 {
        if beta == 0.0 {
            self.ln_ref
        } else if self.ell == f64::NEG_INFINITY || self.ln_ref == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            self.ln_ref + beta * self.ell
        }
    }
}

/// The log weights `d l_i` of a tempering step `d` (`-inf` stays `-inf`: `0 x -inf` would be
/// NaN).
fn step_weights(ell: &[f64], d: f64) -> Vec<f64> {
    ell.iter()
        .map(|&e| if e == f64::NEG_INFINITY { e } else { d * e })
        .collect()
}

/// Kish's ESS of the weights `exp(d l_i)` (`-inf` terms weigh 0).
fn kish(ell: &[f64], d: f64) -> f64 {
    let lw = step_weights(ell, d);
    let a = log_sum_exp(&lw);
    let b = log_sum_exp(&lw.iter().map(|v| 2.0 * v).collect::<Vec<f64>>());
    if a.is_finite() {
        (2.0 * a - b).exp()
    } else {
        0.0
    }
}

/// The next temperature from `beta`: the largest step whose weights keep [`ESS_KEEP`] of the
/// finite particles (bisection; the ESS falls with the step).
fn next_beta(ell: &[f64], beta: f64) -> f64 {
    let finite = ell.iter().filter(|e| e.is_finite()).count() as f64;
    let want = ESS_KEEP * finite;
    let room = 1.0 - beta;
    if kish(ell, room) >= want {
        return 1.0;
    }
    let (mut lo, mut hi) = (0.0, room);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if kish(ell, mid) >= want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    // the step is positive: the ESS at an infinitesimal step is the finite count
    beta + if lo > 0.0 { lo } else { hi }
}

/// The coordinates the moves take in log: those positive on every weighted particle whose
/// logs spread by more than [`LOG_SD`] (a log-uniform prior's parameter early in the
/// tempering, where a random walk in the natural unit, shaped by the largest values,
/// proposes negative ones for the smallest; a uniform one on `[0, 1]` has `sd(ln x) = 1`
/// and stays natural).
fn log_coordinates(ps: &[Particle], lw: &[f64]) -> Vec<bool> {
    let d = ps[0].x.len();
    (0..d)
        .map(|k| {
            let vals: Vec<f64> = ps
                .iter()
                .zip(lw)
                .filter(|(_, w)| w.is_finite())
                .map(|(p, _)| p.x[k])
                .collect();
            if vals.is_empty() || vals.iter().any(|v| !(*v > 0.0)) {
                return false;
            }
            let n = vals.len() as f64;
            let m = vals.iter().map(|v| v.ln()).sum::<f64>() / n;
            let var = vals.iter().map(|v| (v.ln() - m).powi(2)).sum::<f64>() / n;
            var.sqrt() > LOG_SD
        })
        .collect()
}

fn to_moves(x: &[f64], logs: &[bool]) -> Vec<f64> {
    x.iter()
        .zip(logs)
        .map(|(v, &l)| if l { v.ln() } else { *v })
        .collect()
}

fn from_moves(v: &[f64], logs: &[bool]) -> Vec<f64> {
    v.iter()
        .zip(logs)
        .map(|(v, &l)| if l { v.exp() } else { *v })
        .collect()
}

/// Weighted mean and covariance of the finite particles, in the moves' coordinates.
fn moments(ps: &[Particle], lw: &[f64], logs: &[bool]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let d = ps[0].x.len();
    let xs: Vec<Vec<f64>> = ps.iter().map(|p| to_moves(&p.x, logs)).collect();
    let lse = log_sum_exp(lw);
    let w: Vec<f64> = lw.iter().map(|v| (v - lse).exp()).collect();
    let mut mu = vec![0.0; d];
    for (x, wi) in xs.iter().zip(&w) {
        if *wi > 0.0 {
            for k in 0..d {
                mu[k] += wi * x[k];
            }
        }
    }
    let mut cov = vec![vec![0.0; d]; d];
    for (x, wi) in xs.iter().zip(&w) {
        if *wi > 0.0 {
            for a in 0..d {
                for b in 0..=a {
                    cov[a][b] += wi * (x[a] - mu[a]) * (x[b] - mu[b]);
                }
            }
        }
    }
    for a in 0..d {
        for b in 0..a {
            cov[b][a] = cov[a][b];
        }
    }
    (mu, cov)
}

/// Lower Cholesky factor of `cov`, with a relative jitter on the diagonal where it is needed
/// (particles that have collapsed onto a line in one direction).
fn cholesky(cov: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    [0.0, 1e-12, 1e-9, 1e-6].iter().find_map(|&jitter| {
        let mut c = cov.to_vec();
        for (i, row) in c.iter_mut().enumerate() {
            row[i] += jitter * row[i].abs();
        }
        cholesky_lower(&c, 1.0)
    })
}

fn stream(seed: u64, stage: usize, sweep: usize, i: usize) -> ChaCha8Rng {
    let s = splitmix64(seed ^ splitmix64(stage as u64 + 1));
    let s = splitmix64(s ^ splitmix64((sweep as u64) << 32 | 0x5eed));
    ChaCha8Rng::seed_from_u64(splitmix64(s ^ splitmix64(i as u64 + 1)))
}

/// The tempered run of one model: its particles at `beta = 1` and their tempering.
pub fn temper(
    target: &dyn Target,
    reference: &Reference<'_>,
    particles: usize,
    seed: u64,
    importance_first: bool,
    progress: &dyn Fn(&str),
) -> Result<(Vec<Vec<f64>>, Vec<f64>, Vec<f64>, Tempering), String> {
    let n = particles.max(20);
    let d = target.dim();
    let draw = |reference: &Reference<'_>| -> Vec<Particle> {
        (0..n)
            .into_par_iter()
            .map(|i| {
                let mut rng = stream(seed, 0, 0, i);
                let x = match reference {
                    Reference::Prior => {
                        let u: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
                        target.from_unit(&u)
                    }
                    Reference::Laplace(q) => q.draw(&mut rng).0,
                };
                Particle::at(target, reference, x)
            })
            .collect()
    };
    // stage 0: draws from the reference; a Laplace approximation that puts fewer than
    // MIN_INSIDE of its draws inside the prior with a finite likelihood (a fit at a prior's
    // edge whose error spans decades of a log prior) hands over to the prior
    let mut ps = draw(reference);
    let mut evaluations = n;
    let mut label = reference.name().to_string();
    let inside = ps.iter().filter(|p| p.ell.is_finite()).count() as f64 / n as f64;
    let reference = if matches!(reference, Reference::Laplace(_)) && inside < MIN_INSIDE {
        progress(&format!(
            "smc: the Laplace approximation put {:.1}% of its draws inside the prior: tempering from the prior",
            100.0 * inside
        ));
        label = format!(
            "prior (the Laplace approximation put {:.1}% of its draws inside the prior)",
            100.0 * inside
        );
        ps = draw(&Reference::Prior);
        evaluations += n;
        &Reference::Prior
    } else {
        reference
    };
    let mut imp = None;
    if importance_first && matches!(reference, Reference::Laplace(_)) {
        let ell: Vec<f64> = ps.iter().map(|p| p.ell).collect();
        let w = importance::summarize(&ell);
        // stricter than the importance sampler's own floor (min(1000, N / 4)): at 1,000 draws
        // of the paper's injection the weights passed with ESS 306 and k-hat 0.64 and gave
        // 90% intervals 1.25-1.29 x Fisher against the tempered run's 1.53-1.63
        if w.passed && w.ess >= importance::MIN_ESS {
            let xs: Vec<Vec<f64>> = ps.iter().map(|p| p.x.clone()).collect();
            let lls: Vec<f64> = ps.iter().map(|p| p.ln_l).collect();
            let lps: Vec<f64> = ps.iter().map(|p| p.ln_prior).collect();
            let post =
                importance::resample(&[], &xs, &lls, &lps, &ell, w.ess.round() as usize, seed);
            progress(&format!(
                "importance sampling stands: k-hat {:.3}, ESS {:.0}",
                w.k_hat, w.ess
            ));
            let t = Tempering {
                reference: label.clone(),
                particles: n,
                stages: Vec::new(),
                ln_z: w.ln_z,
                ln_z_err: w.ln_z_err,
                evaluations,
                ess: w.ess,
                importance: Some(w),
                passed: true,
                failure: None,
            };
            return Ok((post.samples, post.ln_likelihood, post.ln_prior, t));
        }
        imp = Some(w);
    }
    let (mut beta, mut ln_z, mut var) = (0.0f64, 0.0f64, 0.0f64);
    let mut stages: Vec<Stage> = Vec::new();
    let mut scale = 2.38 / (d as f64).sqrt();
    let mut failure: Option<String> = None;
    while beta < 1.0 {
        if stages.len() >= MAX_STAGES {
            return Err(format!(
                "smc: the tempering took more than {MAX_STAGES} stages and stopped at beta = {beta:.3e} (the posterior is too far from the {} for {n} particles: more sampler.particles)",
                reference.name()
            ));
        }
        let ell: Vec<f64> = ps.iter().map(|p| p.ell).collect();
        if !ell.iter().any(|e| e.is_finite()) {
            return Err(format!(
                "smc: no particle has a finite likelihood inside the prior at beta = {beta:.3e} ({n} particles from the {})",
                reference.name()
            ));
        }
        let next = next_beta(&ell, beta);
        let db = next - beta;
        let lw = step_weights(&ell, db);
        let lse = log_sum_exp(&lw);
        ln_z += lse - (n as f64).ln();
        let sum_sq: f64 = lw.iter().map(|v| (2.0 * (v - lse)).exp()).sum();
        var += (n as f64 * sum_sq - 1.0).max(0.0) / (n as f64 - 1.0);
        let finite = ell.iter().filter(|e| e.is_finite()).count() as f64;
        let ess_fraction = 1.0 / sum_sq / finite;
        beta = next;
        // the kernels' shapes, from the weighted particles before resampling
        let logs = log_coordinates(&ps, &lw);
        let (mu, cov) = moments(&ps, &lw, &logs);
        let l = cholesky(&cov).ok_or_else(|| {
            format!("smc: the particles' covariance at beta = {beta:.3e} is not positive definite (every particle on one point?)")
        })?;
        let q = StudentT::new(&mu, &cov, WIDEN, DOF);
        let stage = stages.len() + 1;
        // systematic resampling (its stream's sweep index is one no sweep reaches)
        let mut rng = stream(seed, stage, usize::MAX >> 1, 0);
        let w: Vec<f64> = lw.iter().map(|v| (v - lse).exp()).collect();
        let picked: Vec<Particle> = systematic(&w, n, rng.random::<f64>())
            .into_iter()
            .map(|i| ps[i].clone())
            .collect();
        ps = picked;
        let before: Vec<Vec<f64>> = ps.iter().map(|p| p.x.clone()).collect();
        // the moves
        let mut moved = vec![false; n];
        let (mut total, mut sweeps) = (0.0, 0usize);
        let (mut acc_ind, mut n_ind, mut acc_rw, mut n_rw) = (0.0, 0usize, 0.0, 0usize);
        loop {
            let independence = sweeps % 2 == 0 && q.is_some();
            let cur_scale = scale;
            let out: Vec<(Particle, bool)> = ps
                .par_iter()
                .enumerate()
                .map(|(i, p)| {
                    // sweep 0 is the reference's draws' stream
                    let mut rng = stream(seed, stage, sweeps + 1, i);
                    // proposals in the moves' coordinates v = T(x) (ln x for the `logs`),
                    // with T's Jacobian in the ratio: ln |dx/dv| = sum of the logs' ln x
                    let v = to_moves(&p.x, &logs);
                    let (vy, ln_ratio) = if independence {
                        let q = q.as_ref().unwrap();
                        let (vy, lq_y) = q.draw(&mut rng);
                        (vy, q.ln_pdf(&v) - lq_y)
                    } else {
                        let z: Vec<f64> = (0..d).map(|_| standard_normal(&mut rng)).collect();
                        let vy: Vec<f64> = (0..d)
                            .map(|a| {
                                v[a] + cur_scale * (0..=a).map(|k| l[a][k] * z[k]).sum::<f64>()
                            })
                            .collect();
                        (vy, 0.0)
                    };
                    let jac: f64 = (0..d).filter(|&k| logs[k]).map(|k| vy[k] - v[k]).sum();
                    let ln_ratio = ln_ratio + jac;
                    let y = from_moves(&vy, &logs);
                    let u: f64 = rng.random::<f64>();
                    let py = Particle::at(target, reference, y);
                    let a = py.ln_gamma(beta) - p.ln_gamma(beta) + ln_ratio;
                    if u.ln() < a {
                        (py, true)
                    } else {
                        (p.clone(), false)
                    }
                })
                .collect();
            evaluations += n;
            let mut acc = 0usize;
            for (i, (p, ok)) in out.into_iter().enumerate() {
                if ok {
                    acc += 1;
                    moved[i] = true;
                }
                ps[i] = p;
            }
            let rate = acc as f64 / n as f64;
            total += rate;
            sweeps += 1;
            if independence {
                acc_ind += rate;
                n_ind += 1;
            } else {
                acc_rw += rate;
                n_rw += 1;
                scale = (scale * (rate - RW_TARGET).exp()).clamp(1e-3, 10.0);
            }
            if rate < MIN_ACCEPTANCE && failure.is_none() && !independence {
                failure = Some(format!(
                    "the random walk accepted {:.2}% of its moves at beta = {beta:.3e}: the particles have stopped moving",
                    100.0 * rate
                ));
            }
            let moved_fraction = moved.iter().filter(|&&m| m).count() as f64 / n as f64;
            if total >= MOVES && moved_fraction >= MOVED {
                break;
            }
            if sweeps >= MAX_SWEEPS {
                if failure.is_none() {
                    failure = Some(format!(
                        "after {MAX_SWEEPS} sweeps at beta = {beta:.3e} the particles took {total:.1} accepted moves on average and {:.0}% left their point ({MOVES} and {:.0}% asked)",
                        100.0 * moved_fraction,
                        100.0 * MOVED
                    ));
                }
                break;
            }
        }
        let moved_fraction = moved.iter().filter(|&&m| m).count() as f64 / n as f64;
        let e = ess_fraction * finite;
        let memory = memory_of(&before, &ps);
        let r2 = memory * memory;
        let ess = n as f64 / (r2 * n as f64 / e + 1.0 - r2);
        stages.push(Stage {
            beta,
            ess_fraction,
            sweeps,
            accept_independence: if n_ind > 0 {
                acc_ind / n_ind as f64
            } else {
                f64::NAN
            },
            accept_walk: if n_rw > 0 {
                acc_rw / n_rw as f64
            } else {
                f64::NAN
            },
            moves: total,
            moved: moved_fraction,
            memory,
            ess,
        });
        progress(&format!(
            "smc: stage {} at beta {beta:.4e}, ln Z so far {ln_z:.4}, {sweeps} sweeps",
            stages.len()
        ));
    }
    let ess = stages.last().map_or(0.0, |s| s.ess);
    let tempering = Tempering {
        reference: label.clone(),
        particles: n,
        stages,
        ln_z,
        ln_z_err: var.sqrt(),
        evaluations,
        ess,
        importance: imp,
        passed: failure.is_none(),
        failure,
    };
    let lls = ps.iter().map(|p| p.ln_l).collect();
    let lps = ps.iter().map(|p| p.ln_prior).collect();
    let xs = ps.into_iter().map(|p| p.x).collect();
    Ok((xs, lls, lps, tempering))
}

/// The largest `|corr|` over the parameters between the particles' points before the moves
/// and now (1 where it is undefined: every particle on one point).
fn memory_of(before: &[Vec<f64>], ps: &[Particle]) -> f64 {
    (0..before[0].len())
        .map(|k| {
            let r = pearson(before.iter().map(|x| x[k]), ps.iter().map(|p| p.x[k]));
            if r.is_finite() {
                r.abs()
            } else {
                1.0
            }
        })
        .fold(0.0, f64::max)
}

/// Pearson's correlation of two equally long series.
fn pearson(a: impl Iterator<Item = f64> + Clone, b: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = a.clone().count() as f64;
    let (ma, mb) = (a.clone().sum::<f64>() / n, b.clone().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

impl Sampler for Smc {
    type Diagnostics = Diagnostics;
    const ADVICE: &'static str = "more sampler.particles, or sampler.reference = \"prior\"";

    fn run(
        problem: &Problem<'_>,
        settings: &Settings,
        progress: &dyn Fn(&str),
        _tick: Tick<'_>,
    ) -> Result<Run<Diagnostics>, String> {
        run_models(problem, settings, false, progress)
    }
}

/// Both models tempered (the drag's and, where it has parameters, the vacuum's), each from
/// the Laplace approximation where the fit gave a covariance and from the prior otherwise;
/// with `importance_first`, a model whose reference draws pass as an importance sample
/// stops there (`--sampler auto`).
pub fn run_models(
    problem: &Problem<'_>,
    settings: &Settings,
    importance_first: bool,
    progress: &dyn Fn(&str),
) -> Result<Run<Diagnostics>, String> {
    let n = settings.particles;
    let laplace = !settings.prior_reference;
    let q = problem
        .covariance
        .filter(|_| laplace)
        .and_then(|c| StudentT::new(problem.center, c, WIDEN, DOF));
    let reference = match &q {
        Some(q) => Reference::Laplace(q),
        None => Reference::Prior,
    };
    progress(&format!(
        "smc: {n} particles of the drag model from the {}",
        reference.name()
    ));
    let (xs, lls, lps, drag) = temper(
        problem.drag,
        &reference,
        n,
        settings.seed,
        importance_first,
        progress,
    )?;
    let qv = match (problem.vacuum_center, problem.vacuum_covariance) {
        (Some(c), Some(v)) if !c.is_empty() && laplace => StudentT::new(c, v, WIDEN, DOF),
        _ => None,
    };
    let vref = match &qv {
        Some(q) => Reference::Laplace(q),
        None => Reference::Prior,
    };
    progress(&format!(
        "smc: {n} particles of the vacuum model from the {}",
        vref.name()
    ));
    let vacuum = if problem.vacuum.dim() > 0 {
        Some(
            temper(
                problem.vacuum,
                &vref,
                n,
                splitmix64(settings.seed ^ 0x5ac0),
                importance_first,
                progress,
            )?
            .3,
        )
    } else {
        None
    };
    let mut warnings = Vec::new();
    for (what, t) in [("drag", Some(&drag)), ("vacuum", vacuum.as_ref())] {
        if let Some(w) = t.and_then(|t| t.failure.as_ref()) {
            warnings.push(format!(
                    "smc of the {what} model: {w}; its posterior and ln Z are not to be trusted: more sampler.particles, or another sampler"
                ));
        }
    }
    for (what, t) in [("drag", Some(&drag)), ("vacuum", vacuum.as_ref())] {
        if let Some(s) = t
            .and_then(|t| t.stages.last())
            .filter(|s| s.memory > MEMORY_WARN)
        {
            warnings.push(format!(
                "smc of the {what} model: at the last stage the particles keep a correlation of {:.2} with their resampled points (above {MEMORY_WARN}): the moves hardly decorrelate some parameter (one the data leave unconstrained over a wide prior, as p where kappa goes to 0), so the ESS of {:.0} is an upper bound; the evidence is not affected by this alone",
                s.memory, s.ess
            ));
        }
    }
    let converged = drag.passed && vacuum.as_ref().is_none_or(|v| v.passed);
    let evidence = vacuum.as_ref().map(|v| Evidence {
        ln_z: drag.ln_z,
        ln_z_err: drag.ln_z_err,
        vacuum_ln_z: v.ln_z,
        vacuum_ln_z_err: v.ln_z_err,
    });
    Ok(Run {
        posterior: Posterior {
            names: problem.names.to_vec(),
            samples: xs,
            ln_likelihood: lls,
            ln_prior: lps,
        },
        diagnostics: Diagnostics { drag, vacuum },
        converged,
        evidence,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::sampling::testbed::{Edge, Gaussian, Known, Mixture};

    fn laplace_q(k: &dyn Known) -> StudentT {
        let (c, cov) = k.laplace();
        StudentT::new(&c, &cov, WIDEN, DOF).unwrap()
    }

    /// ln Z within 4 of its quoted errors of the truth (the quoted error's calibration over 20
    /// seeds is examples/known_evidences.rs's: RMS / quoted 0.71-1.23), the run passes, and
    /// the rows' means within 5 standard errors (from the run's own ESS) of the posterior's.
    fn check(k: &dyn Known, reference: &Reference<'_>, seed: u64, mean: &[f64], sd: &[f64]) {
        let (xs, _, _, t) = temper(k, reference, 2000, seed, false, &|_| {}).unwrap();
        assert!(t.passed, "{}: {t}", k.name());
        assert!(
            (t.ln_z - k.ln_z()).abs() < 4.0 * t.ln_z_err,
            "{}: ln Z {} +- {} vs {}",
            k.name(),
            t.ln_z,
            t.ln_z_err,
            k.ln_z()
        );
        let n = xs.len() as f64;
        for (j, (m, s)) in mean.iter().zip(sd).enumerate() {
            let got = xs.iter().map(|x| x[j]).sum::<f64>() / n;
            assert!(
                (got - m).abs() < 5.0 * s / t.ess.sqrt(),
                "{}: mean {j} {got} vs {m} (sd {s}, ESS {})",
                k.name(),
                t.ess
            );
        }
    }

    /// The paper's posterior's shape (5-D, correlations 0.999, widths 1e-4 of the prior box)
    /// tempered from the prior (~30 stages) and from the Laplace approximation (one or two).
    #[test]
    fn a_narrow_degenerate_gaussian_from_the_prior_and_from_laplace() {
        let g = Gaussian::narrow();
        let m: Vec<f64> = g.mean.iter().copied().collect();
        let q = laplace_q(&g);
        check(&g, &Reference::Prior, 3, &m, &[1e-4; 5]);
        check(&g, &Reference::Laplace(&q), 4, &m, &[1e-4; 5]);
    }

    /// A half-Gaussian piled on the prior's lower edge (the drag's posterior on vacuum data):
    /// its mean is `s0 sqrt(2 / pi)`, its sd `s0 sqrt(1 - 2 / pi)`.
    #[test]
    fn a_posterior_piled_at_a_prior_edge() {
        let e = Edge::default();
        let pi = std::f64::consts::PI;
        let m = [e.s0 * (2.0 / pi).sqrt(), e.m1];
        let sd = [e.s0 * (1.0 - 2.0 / pi).sqrt(), e.s1];
        let q = laplace_q(&e);
        check(&e, &Reference::Prior, 5, &m, &sd);
        check(&e, &Reference::Laplace(&q), 6, &m, &sd);
    }

    /// Two modes of weights 0.7 and 0.3 from the prior: ln Z, and the share of rows in the
    /// second mode within 5 binomial errors (at the run's ESS) of 0.3.
    #[test]
    fn a_bimodal_mixture_from_the_prior() {
        let mx = Mixture::default();
        let (xs, _, _, t) = temper(&mx, &Reference::Prior, 2000, 7, false, &|_| {}).unwrap();
        assert!((t.ln_z - mx.ln_z()).abs() < 4.0 * t.ln_z_err, "{t}");
        let share = xs.iter().filter(|x| x[0] > 0.0).count() as f64 / xs.len() as f64;
        let se = (0.3f64 * 0.7 / xs.len() as f64).sqrt();
        // the modes do not exchange particles, so the share is fixed by the tempering's early
        // weights: its error is that of the particles' count, not the moves' ESS
        assert!((share - 0.3).abs() < 5.0 * se.max(0.01), "share {share}");
    }

    /// `importance_first`: from the exact Laplace approximation of a Gaussian with enough
    /// draws the weights pass and nothing is tempered; from one 5x too narrow per axis they
    /// fail and the tempering takes over, and still finds ln Z.
    #[test]
    fn importance_first_stands_or_hands_over() {
        let g = Gaussian::wide();
        let q = laplace_q(&g);
        let (_, _, _, t) = temper(&g, &Reference::Laplace(&q), 8000, 8, true, &|_| {}).unwrap();
        let w = t.importance.as_ref().unwrap();
        assert!(
            w.passed && t.stages.is_empty() && t.evaluations == 8000,
            "{t}"
        );
        assert!((t.ln_z - g.ln_z()).abs() < 4.0 * t.ln_z_err, "{t}");
        let (c, cov) = g.laplace();
        let narrow: Vec<Vec<f64>> = cov
            .iter()
            .map(|r| r.iter().map(|v| v / 25.0).collect())
            .collect();
        let qn = StudentT::new(&c, &narrow, WIDEN, DOF).unwrap();
        let (_, _, _, t) = temper(&g, &Reference::Laplace(&qn), 2000, 9, true, &|_| {}).unwrap();
        assert!(!t.stages.is_empty() && t.passed, "{t}");
        assert!((t.ln_z - g.ln_z()).abs() < 4.0 * t.ln_z_err, "{t}");
    }

    /// The same bits on one thread and on four.
    #[test]
    fn bit_identical_across_thread_counts() {
        let e = Edge::default();
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| temper(&e, &Reference::Prior, 500, 11, false, &|_| {}).unwrap())
        };
        let (a, b) = (run(1), run(4));
        assert_eq!(a.3.ln_z.to_bits(), b.3.ln_z.to_bits());
        assert_eq!(a.0, b.0);
    }
}
