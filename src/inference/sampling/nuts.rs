//! The No-U-Turn Sampler (Hoffman & Gelman 2014, JMLR 15, 1593) in its multinomial form
//! (Betancourt 2017, arXiv:1701.02434; Stan's), on the exact gradient of `ln(L pi)` that the
//! joint model's forward-mode derivatives give ([`Gradient`]).
//!
//! **Why hand-written.** Issue 32.4 asks for `nuts-rs` (nutpie's engine). It is not in this
//! build's offline crate registry, and nothing vendored provides NUTS; the algorithm is short
//! and its parts are textbook, so it is written here, one file, and measured against the other
//! samplers (below) as the issue asks.
//!
//! **Coordinates and metric.** The sampler moves in [`Gradient`]'s coordinates `z` (the
//! joint model's internal ones: ln kappa, p, phi0, ln time_scale, ln eps), with the density's
//! Jacobian. The Euclidean metric is dense: the inverse mass matrix `Sigma` starts at the
//! Laplace covariance mapped to `z` (what the toolkit knows and a generic NUTS does not; the
//! posterior's scales span 1e-2 .. 1e-11 and its correlations reach 0.99, so a unit or diagonal
//! metric would need trees of depth ~10) and is re-estimated in Stan's warm-up windows (a fast
//! buffer of 75 iterations, slow windows of 25, 50, 100, ... iterations doubling, a final
//! buffer of 50), regularised towards its own diagonal, `Sigma = n/(n+5) C + 1e-3 (5/(n+5))
//! diag C` (Stan regularises towards the identity, which here would be 1e8 times the
//! posterior's width in ln eps). The step size is tuned by dual averaging (Nesterov; Hoffman &
//! Gelman's constants `gamma = 0.05`, `t0 = 10`, `kappa = 0.75`) towards a mean acceptance
//! statistic of 0.8, restarted after every metric update.
//!
//! **The transition.** A momentum `r ~ N(0, Sigma^-1)`; the trajectory is doubled forwards or
//! backwards at random (leapfrog steps `r += e/2 grad`, `z += e Sigma r`, `r += e/2 grad`)
//! until the generalised no-U-turn criterion `rho . Sigma r_- > 0 and rho . Sigma r_+ > 0`
//! (`rho` the summed momenta) fails on the whole trajectory or a subtree, or the depth reaches
//! `max_depth`; a subtree whose energy error exceeds 1000 is a divergence and ends the
//! trajectory. The draw is chosen among the trajectory's points by multinomial weights
//! `exp(-H)`, biased towards the newer half at each doubling. A point where the model fails
//! (a plunge) or that leaves the prior's support has `H = +inf`: a divergence.
//!
//! **Chains and diagnostics.** `chains` independent chains (rayon, one seed each: bit-identical
//! for any thread count) start at the fit's optimum. Reported: the step sizes, the mean tree
//! depth and leapfrog steps per draw, divergences, trajectories that hit `max_depth`, the split
//! R-hat (Gelman et al. 2013) and the ESS per parameter (the chains' `n / tau`, Sokal's window),
//! and ESS per gradient. The run passes when there is no divergence, every R-hat is below 1.01
//! and the smallest ESS is at least 400 (Vehtari et al. 2021's bulk-ESS threshold for 4
//! chains). NUTS gives no evidence: the report's Bayes factor is then Laplace's.
//!
//! **Measured** (issue 32.4, `cargo run --release --example gradient_check -- SPEC|testbed
//! [WARMUP DRAWS]`, 2-core host with another job beside it):
//!
//! - the testbed's narrow 5-D Gaussian (correlations 0.999, widths 1e-4): step size 0.77,
//!   6.8 leapfrog steps per draw, ESS 2,900 of 2,000 draws, 0.080 ESS per gradient (12.5
//!   gradients per effective draw); importance sampling from the same Laplace approximation
//!   needs about 2 likelihoods per effective draw there and gives the evidence;
//! - the half-Gaussian on a prior's edge: 1,157 divergences in 2,000 draws (the trajectories
//!   leave the support), x0's mean 3.6% high, and the run FAILS its diagnostics, as it should;
//! - the paper's injection (`fits/paper-drag-posterior.toml`, j2c@orbit, 76,144 samples):
//!   step size 0.15, 29 leapfrog steps per draw, ESS 160-190 from 200 draws after 150
//!   warm-up, so about 32 gradients per effective draw; a gradient costs 3.3 likelihoods
//!   (10.7 ms against 3.2 ms on one idle core, the issue-31 bench), i.e. ~105 likelihoods per
//!   effective draw, against ~20 for `auto` (40,000 likelihoods for ESS 1,990, evidence
//!   included). The posterior is a curved valley that the Laplace metric does not whiten
//!   (hence the step of 0.15 where a Gaussian takes 0.8), and NUTS walks it serially;
//! - the vacuum data: the drag's posterior is a funnel (p free over [-60, 60] as ln kappa
//!   falls to its prior's edge) with plunging regions where the model fails, the shape on
//!   which the edge case above already diverges.
//!
//! So NUTS does not beat the other samplers per gradient-weighted evaluation on any of the
//! issue's cases and gives no evidence: it is a `--sampler nuts` cross-check (a posterior
//! from a different algorithm, with its own diagnostics), not `auto`'s choice.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::autocorr::integrated_time;
use super::{Gradient, Posterior, Problem, Run, Sampler, Settings, Tick};
use crate::inference::stats::linalg::cholesky_lower;
use crate::inference::stats::rng::standard_normal;
use crate::inference::stats::special::log_sum_exp;

/// An energy error above this is a divergence.
const MAX_ENERGY_ERROR: f64 = 1000.0;
/// Dual averaging's constants (Hoffman & Gelman 2014, section 3.2).
const DA_GAMMA: f64 = 0.05;
const DA_T0: f64 = 10.0;
const DA_KAPPA: f64 = 0.75;
/// Stan's warm-up windows: the first fast buffer, the first slow window, the last buffer.
const INIT_BUFFER: usize = 75;
const FIRST_WINDOW: usize = 25;
const TERM_BUFFER: usize = 50;
/// The pass thresholds.
pub const MAX_RHAT: f64 = 1.01;
pub const MIN_ESS: f64 = 400.0;

/// Options of [`run_nuts`].
#[derive(Clone, Debug)]
pub struct NutsOptions {
    pub chains: usize,
    /// Warm-up iterations per chain (at least `75 + 25 + 50`).
    pub warmup: usize,
    /// Draws kept per chain.
    pub draws: usize,
    pub max_depth: usize,
    /// The dual averaging's target mean acceptance statistic.
    pub target_accept: f64,
    pub seed: u64,
}

impl Default for NutsOptions {
    fn default() -> Self {
        NutsOptions {
            chains: 4,
            warmup: 500,
            draws: 500,
            max_depth: 10,
            target_accept: 0.8,
            seed: 1,
        }
    }
}

/// A chain's summary.
#[derive(Clone, Debug, Serialize)]
pub struct ChainStats {
    pub step_size: f64,
    pub mean_tree_depth: f64,
    pub mean_leapfrog: f64,
    pub mean_accept: f64,
    pub divergences: usize,
    pub max_depth_hits: usize,
    /// Gradient evaluations, warm-up included.
    pub gradients: usize,
}

/// A NUTS run's diagnostics.
#[derive(Clone, Debug, Serialize)]
pub struct NutsSummary {
    pub chains: usize,
    pub warmup: usize,
    pub draws: usize,
    pub per_chain: Vec<ChainStats>,
    pub names: Vec<String>,
    /// Split R-hat per parameter (in `z`).
    pub rhat: Vec<f64>,
    /// ESS per parameter: the chains' `draws / tau` summed.
    pub ess: Vec<f64>,
    pub ess_min: f64,
    pub gradients: usize,
    /// `ess_min` per gradient evaluation (warm-up included).
    pub ess_per_gradient: f64,
    pub divergences: usize,
    pub passed: bool,
}

impl std::fmt::Display for NutsSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = &self.per_chain;
        let m = |g: &dyn Fn(&ChainStats) -> f64| c.iter().map(g).sum::<f64>() / c.len() as f64;
        writeln!(
            f,
            "  nuts ({} chains x {} draws after {} warm-up): step size {:.3}, tree depth {:.2}, {:.1} leapfrog steps per draw, acceptance {:.2}, {} divergences, {} at max depth",
            self.chains,
            self.draws,
            self.warmup,
            m(&|s| s.step_size),
            m(&|s| s.mean_tree_depth),
            m(&|s| s.mean_leapfrog),
            m(&|s| s.mean_accept),
            self.divergences,
            c.iter().map(|s| s.max_depth_hits).sum::<usize>()
        )?;
        let rh: Vec<String> = self
            .names
            .iter()
            .zip(self.rhat.iter().zip(&self.ess))
            .map(|(n, (r, e))| format!("{n} {r:.3}/{e:.0}"))
            .collect();
        writeln!(
            f,
            "  nuts R-hat/ESS: {}; {} gradients, {:.4} ESS per gradient ({})",
            rh.join(", "),
            self.gradients,
            self.ess_per_gradient,
            if self.passed { "passed" } else { "FAILED" }
        )
    }
}

/// The run: posterior draws (natural units) and diagnostics.
pub struct NutsResult {
    pub samples: Vec<Vec<f64>>,
    pub ln_likelihood: Vec<f64>,
    pub summary: NutsSummary,
}

/// A point of a trajectory.
#[derive(Clone)]
struct Point {
    z: Vec<f64>,
    r: Vec<f64>,
    /// `Sigma r`.
    v: Vec<f64>,
    ln_l: f64,
    lp: f64,
    grad: Vec<f64>,
}

impl Point {
    fn energy(&self) -> f64 {
        -self.lp + 0.5 * dot(&self.r, &self.v)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `Sigma x` with `Sigma = L L^T`.
fn sigma_mul(l: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
    let d = x.len();
    let t: Vec<f64> = (0..d)
        .map(|j| (j..d).map(|i| l[i][j] * x[i]).sum())
        .collect();
    (0..d)
        .map(|i| (0..=i).map(|j| l[i][j] * t[j]).sum())
        .collect()
}

/// A (sub)trajectory.
struct Tree {
    left: Point,
    right: Point,
    proposal: Point,
    log_w: f64,
    rho: Vec<f64>,
    leapfrogs: usize,
    sum_accept: f64,
    divergent: bool,
    turning: bool,
}

struct Integrator<'a> {
    target: &'a dyn Gradient,
    chol: Vec<Vec<f64>>,
    eps: f64,
    h0: f64,
    gradients: usize,
}

impl Integrator<'_> {
    /// ln L, the log density and its gradient at `z`, where they are finite (one gradient
    /// evaluation, counted).
    fn density(&mut self, z: &[f64]) -> Option<(f64, f64, Vec<f64>)> {
        self.gradients += 1;
        let (ln_l, lp, grad) = self.target.ln_density_grad(z)?;
        (lp.is_finite() && grad.iter().all(|g| g.is_finite())).then_some((ln_l, lp, grad))
    }

    /// The point at `z` with momentum `r` (its `Sigma r` computed here), where the density
    /// and its gradient are finite.
    fn point(&mut self, z: Vec<f64>, r: Vec<f64>) -> Option<Point> {
        let (ln_l, lp, grad) = self.density(&z)?;
        let v = sigma_mul(&self.chol, &r);
        Some(Point {
            z,
            r,
            v,
            ln_l,
            lp,
            grad,
        })
    }

    /// One leapfrog step from `p` in direction `dir` (None: the model failed there).
    fn leapfrog(&mut self, p: &Point, dir: f64) -> Option<Point> {
        let e = dir * self.eps;
        let half: Vec<f64> =
            p.r.iter()
                .zip(&p.grad)
                .map(|(r, g)| r + 0.5 * e * g)
                .collect();
        let v = sigma_mul(&self.chol, &half);
        let z: Vec<f64> = p.z.iter().zip(&v).map(|(z, v)| z + e * v).collect();
        let (ln_l, lp, grad) = self.density(&z)?;
        let r: Vec<f64> = half
            .iter()
            .zip(&grad)
            .map(|(r, g)| r + 0.5 * e * g)
            .collect();
        let v = sigma_mul(&self.chol, &r);
        Some(Point {
            z,
            r,
            v,
            ln_l,
            lp,
            grad,
        })
    }

    fn build(&mut self, from: &Point, dir: f64, depth: usize, rng: &mut ChaCha8Rng) -> Tree {
        if depth == 0 {
            let q = self.leapfrog(from, dir);
            let (q, h) = match q {
                Some(q) => {
                    let h = q.energy();
                    (q, h)
                }
                None => (from.clone(), f64::INFINITY),
            };
            let dh = h - self.h0;
            let divergent = !(dh <= MAX_ENERGY_ERROR);
            let log_w = if dh.is_finite() {
                -dh
            } else {
                f64::NEG_INFINITY
            };
            return Tree {
                rho: q.r.clone(),
                left: q.clone(),
                right: q.clone(),
                proposal: q,
                log_w,
                leapfrogs: 1,
                sum_accept: if dh.is_finite() {
                    (-dh).exp().min(1.0)
                } else {
                    0.0
                },
                divergent,
                turning: false,
            };
        }
        let t1 = self.build(from, dir, depth - 1, rng);
        if t1.divergent || t1.turning {
            return t1;
        }
        let edge = if dir > 0.0 { &t1.right } else { &t1.left };
        let edge = edge.clone();
        let t2 = self.build(&edge, dir, depth - 1, rng);
        let leapfrogs = t1.leapfrogs + t2.leapfrogs;
        let sum_accept = t1.sum_accept + t2.sum_accept;
        if t2.divergent || t2.turning {
            return Tree {
                leapfrogs,
                sum_accept,
                ..t2
            };
        }
        let log_w = log_sum_exp(&[t1.log_w, t2.log_w]);
        let take2 = rng.random::<f64>() < (t2.log_w - log_w).exp();
        let rho: Vec<f64> = t1.rho.iter().zip(&t2.rho).map(|(a, b)| a + b).collect();
        let (left, right) = if dir > 0.0 {
            (t1.left, t2.right)
        } else {
            (t2.left, t1.right)
        };
        let turning = u_turn(&rho, &left, &right);
        Tree {
            left,
            right,
            proposal: if take2 { t2.proposal } else { t1.proposal },
            log_w,
            rho,
            leapfrogs,
            sum_accept,
            divergent: false,
            turning,
        }
    }
}

fn u_turn(rho: &[f64], left: &Point, right: &Point) -> bool {
    !(dot(rho, &left.v) > 0.0 && dot(rho, &right.v) > 0.0)
}

/// `p` with a fresh momentum `r = L^-T xi`, `xi ~ N(0, I)`: `r ~ N(0, Sigma^-1)` for
/// `Sigma = L L^T`.
fn with_momentum(l: &[Vec<f64>], p: &Point, rng: &mut ChaCha8Rng) -> Point {
    let d = p.z.len();
    let xi: Vec<f64> = (0..d).map(|_| standard_normal(rng)).collect();
    let mut r = vec![0.0; d];
    for i in (0..d).rev() {
        let s: f64 = ((i + 1)..d).map(|k| l[k][i] * r[k]).sum();
        r[i] = (xi[i] - s) / l[i][i];
    }
    let mut q = p.clone();
    q.v = sigma_mul(l, &r);
    q.r = r;
    q
}

/// One NUTS transition from `p0` (its momentum is redrawn): the new point, tree depth,
/// leapfrog steps, mean acceptance statistic, divergence.
fn transition(
    it: &mut Integrator<'_>,
    p0: &Point,
    max_depth: usize,
    rng: &mut ChaCha8Rng,
) -> (Point, usize, usize, f64, bool) {
    let start = with_momentum(&it.chol, p0, rng);
    it.h0 = start.energy();
    let mut tree = Tree {
        left: start.clone(),
        right: start.clone(),
        proposal: start.clone(),
        log_w: 0.0,
        rho: start.r.clone(),
        leapfrogs: 0,
        sum_accept: 0.0,
        divergent: false,
        turning: false,
    };
    let mut depth = 0;
    let mut divergent = false;
    while depth < max_depth {
        let dir = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let edge = if dir > 0.0 {
            tree.right.clone()
        } else {
            tree.left.clone()
        };
        let sub = it.build(&edge, dir, depth, rng);
        tree.leapfrogs += sub.leapfrogs;
        tree.sum_accept += sub.sum_accept;
        depth += 1;
        if sub.divergent {
            divergent = true;
            break;
        }
        if sub.turning {
            break;
        }
        if rng.random::<f64>() < (sub.log_w - tree.log_w).exp() {
            tree.proposal = sub.proposal.clone();
        }
        tree.log_w = log_sum_exp(&[tree.log_w, sub.log_w]);
        for (a, b) in tree.rho.iter_mut().zip(&sub.rho) {
            *a += b;
        }
        if dir > 0.0 {
            tree.right = sub.right;
        } else {
            tree.left = sub.left;
        }
        if u_turn(&tree.rho, &tree.left, &tree.right) {
            break;
        }
    }
    let acc = tree.sum_accept / tree.leapfrogs.max(1) as f64;
    (tree.proposal, depth, tree.leapfrogs, acc, divergent)
}

/// Dual averaging of `ln eps` towards a target acceptance statistic.
struct DualAverage {
    mu: f64,
    h_bar: f64,
    x_bar: f64,
    m: f64,
    target: f64,
}

impl DualAverage {
    fn new(eps: f64, target: f64) -> Self {
        DualAverage {
            mu: (10.0 * eps).ln(),
            h_bar: 0.0,
            x_bar: eps.ln(),
            m: 0.0,
            target,
        }
    }
    /// Update with an acceptance statistic; the next step size.
    fn update(&mut self, accept: f64) -> f64 {
        self.m += 1.0;
        let w = 1.0 / (self.m + DA_T0);
        self.h_bar = (1.0 - w) * self.h_bar + w * (self.target - accept);
        let x = self.mu - self.m.sqrt() / DA_GAMMA * self.h_bar;
        let mk = self.m.powf(-DA_KAPPA);
        self.x_bar = mk * x + (1.0 - mk) * self.x_bar;
        x.exp()
    }
    fn final_eps(&self) -> f64 {
        self.x_bar.exp()
    }
}

/// The ends of Stan's slow windows (iterations after which the metric is re-estimated).
fn window_ends(warmup: usize) -> Vec<usize> {
    let mut ends = Vec::new();
    let last = warmup.saturating_sub(TERM_BUFFER);
    let mut start = INIT_BUFFER;
    let mut size = FIRST_WINDOW;
    while start + size <= last {
        // the last slow window absorbs what would not fit a doubled one
        let end = if start + 3 * size > last {
            last
        } else {
            start + size
        };
        ends.push(end);
        start = end;
        size *= 2;
    }
    ends
}

/// The regularised covariance of `zs` (Stan's shrinkage, towards the diagonal) and its
/// Cholesky factor.
fn window_metric(zs: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = zs.len() as f64;
    let d = zs[0].len();
    let mean: Vec<f64> = (0..d)
        .map(|i| zs.iter().map(|z| z[i]).sum::<f64>() / n)
        .collect();
    let mut c = vec![vec![0.0; d]; d];
    for z in zs {
        for i in 0..d {
            for j in 0..d {
                c[i][j] += (z[i] - mean[i]) * (z[j] - mean[j]) / (n - 1.0);
            }
        }
    }
    let a = n / (n + 5.0);
    let b = 1e-3 * 5.0 / (n + 5.0);
    for i in 0..d {
        for j in 0..d {
            c[i][j] = a * c[i][j] + if i == j { b * c[i][i] } else { 0.0 };
        }
    }
    cholesky_lower(&c, 1.0)
}

/// A reasonable first step size (Hoffman & Gelman's heuristic): double or halve until one
/// leapfrog step's acceptance crosses one half.
fn first_step(it: &mut Integrator<'_>, p: &Point, rng: &mut ChaCha8Rng) -> f64 {
    let q = with_momentum(&it.chol, p, rng);
    let h0 = q.energy();
    let accept = |it: &mut Integrator<'_>| {
        it.leapfrog(&q, 1.0)
            .map(|s| (h0 - s.energy()).exp())
            .unwrap_or(0.0)
    };
    it.eps = 1.0;
    let a0 = accept(it);
    let up = a0 > 0.5;
    for _ in 0..50 {
        let a = accept(it);
        if up != (a > 0.5) {
            break;
        }
        it.eps *= if up { 2.0 } else { 0.5 };
    }
    it.eps
}

struct ChainOut {
    draws: Vec<Vec<f64>>,
    ln_l: Vec<f64>,
    stats: ChainStats,
}

fn run_chain(
    target: &dyn Gradient,
    z0: &[f64],
    chol0: &[Vec<f64>],
    o: &NutsOptions,
    seed: u64,
) -> Result<ChainOut, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut it = Integrator {
        target,
        chol: chol0.to_vec(),
        eps: 1.0,
        h0: 0.0,
        gradients: 0,
    };
    let d = z0.len();
    let mut p = it
        .point(z0.to_vec(), vec![0.0; d])
        .ok_or("nuts: the start (the fit's optimum) has no finite density or gradient")?;
    let mut eps = first_step(&mut it, &p, &mut rng);
    let mut da = DualAverage::new(eps, o.target_accept);
    let ends = window_ends(o.warmup);
    let mut window: Vec<Vec<f64>> = Vec::new();
    let mut stats = ChainStats {
        step_size: 0.0,
        mean_tree_depth: 0.0,
        mean_leapfrog: 0.0,
        mean_accept: 0.0,
        divergences: 0,
        max_depth_hits: 0,
        gradients: 0,
    };
    let (mut draws, mut ln_l) = (Vec::with_capacity(o.draws), Vec::with_capacity(o.draws));
    for i in 0..o.warmup + o.draws {
        it.eps = eps;
        let (q, depth, leaps, acc, div) = transition(&mut it, &p, o.max_depth, &mut rng);
        p = q;
        if i < o.warmup {
            eps = da.update(acc);
            if i >= INIT_BUFFER && i < o.warmup.saturating_sub(TERM_BUFFER) {
                window.push(p.z.clone());
            }
            if ends.contains(&(i + 1)) && window.len() > d + 5 {
                if let Some(l) = window_metric(&window) {
                    it.chol = l;
                    eps = first_step(&mut it, &p, &mut rng);
                    da = DualAverage::new(eps, o.target_accept);
                }
                window.clear();
            }
            if i + 1 == o.warmup {
                eps = da.final_eps();
            }
        } else {
            let k = draws.len() as f64;
            let w = 1.0 / (k + 1.0);
            stats.mean_tree_depth += w * (depth as f64 - stats.mean_tree_depth);
            stats.mean_leapfrog += w * (leaps as f64 - stats.mean_leapfrog);
            stats.mean_accept += w * (acc - stats.mean_accept);
            stats.divergences += div as usize;
            stats.max_depth_hits += (depth >= o.max_depth) as usize;
            draws.push(p.z.clone());
            ln_l.push(p.ln_l);
        }
    }
    stats.step_size = eps;
    stats.gradients = it.gradients;
    Ok(ChainOut { draws, ln_l, stats })
}

/// Split R-hat of one parameter over chains (each chain halved).
fn split_rhat(chains: &[Vec<f64>]) -> f64 {
    let halves: Vec<&[f64]> = chains
        .iter()
        .flat_map(|c| {
            let h = c.len() / 2;
            [&c[..h], &c[h..2 * h]]
        })
        .collect();
    let m = halves.len() as f64;
    let n = halves[0].len() as f64;
    if n < 2.0 {
        return f64::NAN;
    }
    let means: Vec<f64> = halves.iter().map(|h| h.iter().sum::<f64>() / n).collect();
    let grand = means.iter().sum::<f64>() / m;
    let b = n / (m - 1.0) * means.iter().map(|x| (x - grand).powi(2)).sum::<f64>();
    let w = halves
        .iter()
        .zip(&means)
        .map(|(h, mu)| h.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (n - 1.0))
        .sum::<f64>()
        / m;
    (((n - 1.0) / n * w + b / n) / w).sqrt()
}

/// Run NUTS on `target` from `z0` with the inverse metric `cov_z` (both in the target's `z`).
pub fn run_nuts(
    target: &dyn Gradient,
    names: &[String],
    z0: &[f64],
    cov_z: &[Vec<f64>],
    o: &NutsOptions,
) -> Result<NutsResult, String> {
    let d = z0.len();
    if o.chains < 2 || o.draws < 4 || o.warmup < INIT_BUFFER + FIRST_WINDOW + TERM_BUFFER {
        return Err(format!(
            "nuts: need chains >= 2, draws >= 4, warmup >= {} (got {}, {}, {})",
            INIT_BUFFER + FIRST_WINDOW + TERM_BUFFER,
            o.chains,
            o.draws,
            o.warmup
        ));
    }
    let chol = cholesky_lower(cov_z, 1.0)
        .ok_or("nuts: the starting metric (the Laplace covariance) is not positive definite")?;
    let outs: Vec<Result<ChainOut, String>> = (0..o.chains)
        .into_par_iter()
        .map(|c| run_chain(target, z0, &chol, o, o.seed.wrapping_add(c as u64 * 0x9e37)))
        .collect();
    let outs: Vec<ChainOut> = outs.into_iter().collect::<Result<_, _>>()?;
    let mut rhat = Vec::with_capacity(d);
    let mut ess = Vec::with_capacity(d);
    for k in 0..d {
        let series: Vec<Vec<f64>> = outs
            .iter()
            .map(|c| c.draws.iter().map(|z| z[k]).collect())
            .collect();
        rhat.push(split_rhat(&series));
        ess.push(
            series
                .iter()
                .map(|s| s.len() as f64 / integrated_time(s).tau)
                .sum::<f64>(),
        );
    }
    let ess_min = ess.iter().copied().fold(f64::INFINITY, f64::min);
    let gradients: usize = outs.iter().map(|c| c.stats.gradients).sum();
    let divergences: usize = outs.iter().map(|c| c.stats.divergences).sum();
    let passed = divergences == 0 && rhat.iter().all(|r| *r < MAX_RHAT) && ess_min >= MIN_ESS;
    let mut samples = Vec::new();
    let mut ln_likelihood = Vec::new();
    for c in &outs {
        for (z, l) in c.draws.iter().zip(&c.ln_l) {
            samples.push(target.from_z(z));
            ln_likelihood.push(*l);
        }
    }
    Ok(NutsResult {
        samples,
        ln_likelihood,
        summary: NutsSummary {
            chains: o.chains,
            warmup: o.warmup,
            draws: o.draws,
            per_chain: outs.iter().map(|c| c.stats.clone()).collect(),
            names: names.to_vec(),
            rhat,
            ess,
            ess_min,
            gradients,
            ess_per_gradient: ess_min / gradients as f64,
            divergences,
            passed,
        },
    })
}

/// NUTS as a registry [`Sampler`]: the drag model's posterior only (no evidence).
pub struct Nuts;

impl Sampler for Nuts {
    type Diagnostics = NutsSummary;
    const ADVICE: &'static str = "another sampler";
    fn run(
        pb: &Problem<'_>,
        sm: &Settings,
        progress: &dyn Fn(&str),
        _tick: Tick<'_>,
    ) -> Result<Run<NutsSummary>, String> {
        let g = pb
            .gradient
            .ok_or("nuts needs the drag model's gradient, which this problem does not give")?;
        let cov = pb.covariance.ok_or(
            "nuts starts its metric at the joint fit's covariance, and the fit's is singular; use --sampler smc",
        )?;
        let z0 = g.to_z(pb.center);
        let jac = g.dz_dx(pb.center);
        let d = z0.len();
        let cov_z: Vec<Vec<f64>> = (0..d)
            .map(|i| (0..d).map(|j| jac[i] * cov[i][j] * jac[j]).collect())
            .collect();
        let o = NutsOptions {
            seed: sm.seed,
            ..NutsOptions::default()
        };
        progress(&format!(
            "nuts: {} chains x ({} warm-up + {} draws), metric from the fit's covariance",
            o.chains, o.warmup, o.draws
        ));
        let r = run_nuts(g, pb.names, &z0, &cov_z, &o)?;
        let s = &r.summary;
        let mut warnings = Vec::new();
        if s.divergences > 0 {
            warnings.push(format!(
                "nuts: {} divergent transitions (a trajectory met a plunge, a prior's edge or curvature its step could not follow): the draws near there are biased; use --sampler smc",
                s.divergences
            ));
        }
        if let Some((n, r)) = pb
            .names
            .iter()
            .zip(&s.rhat)
            .find(|(_, r)| !(**r < MAX_RHAT))
        {
            warnings.push(format!(
                "nuts: split R-hat of {n} is {r:.3} (>= {MAX_RHAT}): the chains disagree"
            ));
        }
        if !(s.ess_min >= MIN_ESS) {
            warnings.push(format!("nuts: smallest ESS {:.0} < {MIN_ESS}", s.ess_min));
        }
        let posterior = Posterior {
            names: pb.names.to_vec(),
            ln_prior: r.samples.iter().map(|x| g.ln_prior(x)).collect(),
            samples: r.samples,
            ln_likelihood: r.ln_likelihood,
        };
        Ok(Run {
            posterior,
            converged: s.passed,
            evidence: None,
            diagnostics: r.summary,
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::sampling::testbed::{Gaussian, Known};

    /// On the narrow degenerate 5-D Gaussian (correlations 0.999, widths 1e-4), started at the
    /// Laplace covariance: the draws' means within 5 Monte Carlo errors (`sd / sqrt(ESS)`) of
    /// the truth, their standard deviations within 10%, no divergence, and the same bits on
    /// one thread as on several.
    #[test]
    fn nuts_recovers_a_narrow_degenerate_gaussian() {
        let g = Gaussian::narrow();
        let (c, cov) = g.laplace();
        let names: Vec<String> = (0..5).map(|i| format!("x{i}")).collect();
        let o = NutsOptions {
            warmup: 300,
            ..Default::default()
        };
        let r = run_nuts(&g, &names, &c, &cov, &o).unwrap();
        let s = &r.summary;
        assert!(s.passed && s.divergences == 0, "{s}");
        for k in 0..5 {
            let n = r.samples.len() as f64;
            let m = r.samples.iter().map(|x| x[k]).sum::<f64>() / n;
            let sd = (r.samples.iter().map(|x| (x[k] - m).powi(2)).sum::<f64>() / n).sqrt();
            let truth_sd = cov[k][k].sqrt();
            assert!(
                (m - c[k]).abs() < 5.0 * truth_sd / s.ess[k].sqrt(),
                "x{k}: mean {m} vs {} (ESS {})",
                c[k],
                s.ess[k]
            );
            assert!(
                (sd / truth_sd - 1.0).abs() < 0.1,
                "x{k}: sd {sd} vs {truth_sd}"
            );
        }
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| run_nuts(&g, &names, &c, &cov, &o).unwrap());
        assert_eq!(one.samples, r.samples);
    }

    #[test]
    fn window_ends_follow_stans_schedule() {
        assert_eq!(window_ends(1000), vec![100, 150, 250, 450, 950]);
        assert_eq!(window_ends(500), vec![100, 150, 250, 450]);
    }
}
