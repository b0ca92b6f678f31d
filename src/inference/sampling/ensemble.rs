//! Goodman & Weare's affine-invariant ensemble sampler, the stretch move (SPEC 6; emcee's
//! algorithm, `a = 2`).
//!
//! The walkers are split into two halves, `[0, W/2)` and `[W/2, W)`, updated in turn. Walker `j`
//! of one half proposes `y = x_k + z (x_j - x_k)` with `x_k` a uniformly chosen walker of the
//! other half (its current position: the second half sees the first half's new positions) and `z`
//! drawn from `g(z) ∝ 1/sqrt(z)` on `[1/a, a]`; it accepts with probability
//! `min(1, z^(d-1) p(y) / p(x_j))`, `p = exp(ln L + ln prior)` (the likelihood is not evaluated
//! where the prior is zero). This is Goodman & Weare's (and emcee's `q = c - z (c - s)`) form:
//! the stretch is about the partner `x_k`. (The issue's `x_j + z (x_k - x_j)` is the same line
//! but with `z` replaced by `1 - z`, which is not the move that the `z^(d-1)` factor makes
//! reversible; we use the published form.)
//!
//! Determinism. Walker `w`'s random numbers at step `s` (its partner, `z`, the acceptance
//! uniform) come from `ChaCha8Rng::seed_from_u64(mix(seed, s, w))`, a SplitMix64 hash of the
//! three, so the chain is a function of the seed and the start only: the half's proposals are
//! evaluated in parallel with rayon (`par_iter().map().collect()`, order kept) and the thread
//! count changes nothing (tested with 1 and 4 threads).
//!
//! Stopping. Every `check_every` steps (and at `max_steps`) the autocorrelation time is estimated
//! ([`super::autocorr`], emcee's ensemble convention, Sokal's window c = 5): first on the whole
//! chain, giving `tau0 = max_i tau_i`; the burn-in is then `burn = min(ceil(2 tau0), n/2)` steps,
//! and `tau_i` is re-estimated on steps `[burn, n)`. The run stops, converged, once
//! `(n - burn) >= min_tau_multiple * max(1, max_i tau_i)` with every `tau_i` read inside
//! Sokal's window and every `tau_i` within [`TAU_STABLE`] (relative) of its estimate at the
//! previous check (emcee's monitoring rule); otherwise it runs to `max_steps` and reports
//! `converged = false`. The floor of one step and the stability test exist because a chain
//! much shorter than its autocorrelation time underestimates it: a 5-step run once read tau
//! = 0.125 and called 3 kept steps "20 tau" (issue 29's fuzzing); such an estimate grows from
//! check to check, so it is never stable. ESS per parameter is `W (n - burn) / tau_i`.
//!
//! ## ganesh or our own: our own (measured)
//!
//! `ganesh` 0.29.1 (crates.io) builds and its AIES runs. The comparison example (commit
//! 2c8fd12, `examples/sampler_compare.rs`, removed afterwards with the dev-dependency: it
//! added rustfft, tabled and a second rand to every test build). Same correlated 5-D Gaussian (equicorrelated rho = 0.99, scales 0.5..3),
//! 32 walkers, 4000 steps (128,000 evaluations), both chains' tau measured by our
//! [`super::autocorr`] after 500 steps of burn-in, on the shared 2-core dev machine (load
//! average ~7 during the runs, so wall times are noisy and parallel speed-up was not observable):
//!
//! | likelihood | sampler | wall | max tau | ESS(min) / evaluation |
//! |---|---|---|---|---|
//! | Gaussian (~1 us) | ours | 0.51 s (0.37 s of it: the final two tau estimates) | 59.5 | 1.47e-2 |
//! | Gaussian (~1 us) | ganesh | 0.12 s (no tau estimate) | 53.8 | 1.63e-2 |
//! | + 20 us spin | ours | 4.47 s | 59.5 | 1.47e-2 |
//! | + 20 us spin | ganesh | 3.66 s | 53.8 | 1.63e-2 |
//!
//! Per evaluation the two mix alike (tau 54-60 steps; the estimate scatters by ~10% between
//! seeds). We keep our own because: (1) ganesh proposes every walker from a frozen snapshot of the
//! whole ensemble (partners from all walkers), not the two-half scheme that SPEC 6 and emcee use,
//! and for which the simultaneous update provably leaves the ensemble's target invariant; (2) it
//! evaluates the log-density serially, one walker after another: our likelihood is an ODE solve
//! (milliseconds), and evaluating each half in parallel is where the wall time goes; (3) its
//! generator is one `fastrand` stream: seeded runs are reproducible and, being serial,
//! thread-count independent, but our per-(seed, step, walker) ChaCha8 seeding cannot be plugged in
//! and it cannot be parallelised without changing its internals; (4) its autocorrelation time
//! concatenates the walkers into one series (Sokal c = 7 by default), not emcee's walker-averaged
//! function with c = 5 of SPEC 6, and it has no tau-based stopping; (5) it brings rustfft, tabled,
//! fastrand and a second rand (0.10) into the tree. Our overhead at cheap likelihoods is the
//! convergence check (two FFT tau estimates over 5 x 32 series per check), negligible against the
//! real likelihood.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::autocorr::{integrated_time_ensemble, TauEstimate};
use super::{Posterior, Problem, Run, Sampler, Settings, Target, Tick};
use crate::inference::stats::rng::{splitmix64, standard_normal};
use crate::inference::stats::special::truncated_normal_quantile;
use serde::Serialize;
use std::collections::BTreeMap;

/// Largest relative change of every tau_i between two checks for the chain to count as
/// converged (emcee's documented monitoring rule uses 1%).
pub const TAU_STABLE: f64 = 0.01;
/// The walkers the ensemble runs for a `[sampler] walkers` setting and `dim` sampled
/// parameters: the setting (0: four per parameter, at least 8), rounded up to even (the
/// two-half stretch move splits the ensemble in equal halves).
pub fn walker_count(setting: usize, dim: usize) -> usize {
    let w = if setting == 0 {
        (4 * dim).max(8)
    } else {
        setting
    };
    w + w % 2
}

/// Bytes stored per walker and step with `dim` parameters: the chain itself (`dim`
/// positions, ln L and ln prior, 8 bytes each), the posterior copied from it (a `Vec` per
/// sample: `dim` values, its 24-byte header and ~16 bytes of allocator overhead, ln L and
/// ln prior), and the autocorrelation estimate's copy of each parameter's series (all
/// parameters at once on a parallel pool).
pub fn storage_per_walker_step(dim: usize) -> usize {
    let d = dim.max(1);
    8 * (d + 2) + (8 * d + 24 + 16 + 16) + 8 * d
}

/// The most memory an ensemble run may plan to store ([`storage_per_walker_step`] x walkers x
/// steps), checked with the spec (issue 29.2): 8 GiB, a third of a 24 GiB workstation, so
/// that the run fails up front rather than after the fit or by the allocator's abort.
pub const STORAGE_LIMIT_BYTES: f64 = 8.0 * 1024.0 * 1024.0 * 1024.0;

/// The planned storage in bytes (as f64: the product may exceed `usize`).
pub fn storage_bytes(walkers: usize, steps: usize, dim: usize) -> f64 {
    walkers as f64 * steps as f64 * storage_per_walker_step(dim) as f64
}

/// The ensemble as a registry [`Sampler`]: walkers in a Gaussian ball around the joint
/// fit's optimum (`ball` Fisher errors wide), run until the chain is `tau_multiple`
/// autocorrelation times long or `max_steps`; the posterior is the chain after burn-in.
pub struct Ensemble;

impl Sampler for Ensemble {
    type Diagnostics = EnsembleSummary;
    const ADVICE: &'static str = "another sampler";
    fn run(
        pb: &Problem<'_>,
        sm: &Settings,
        progress: &dyn Fn(&str),
        tick: Tick<'_>,
    ) -> Result<Run<EnsembleSummary>, String> {
        let dim = pb.drag.dim();
        let walkers = walker_count(sm.walkers, dim);
        // ball Fisher sigmas, but no wider than ball x the prior's width, nor, for a positive
        // parameter (kappa, time_scale, eps), than ball x its value: where the data constrain
        // a parameter less than that (a vacuum history's kappa and p: Fisher errors 1e4 times
        // the value), the linear error means nothing and the prior or the value is its scale
        // (issue 29.15)
        let scales: Vec<f64> = pb
            .errors
            .iter()
            .zip(pb.center)
            .zip(pb.supports)
            .map(|((e, c), [lo, hi])| {
                let e = e.unwrap_or(1e-6 * c.abs().max(1e-12)).min(hi - lo);
                sm.ball * if *lo >= 0.0 && *c > 0.0 { e.min(*c) } else { e }
            })
            .collect();
        // a spread below 1000 float steps of the centre starts every walker on one point
        // (issue 29.4): zero-width intervals, not a posterior
        for ((name, s), c) in pb.names.iter().zip(&scales).zip(pb.center) {
            let floor = 1e3 * f64::EPSILON * c.abs().max(f64::MIN_POSITIVE);
            if !(*s >= floor) {
                return Err(format!(
                    "the walkers' start ball for {name} is {s:e} wide (sampler.ball = {} Fisher sigmas) about {c:e}, under 1000 float steps of it: the walkers would start on one point; raise sampler.ball",
                    sm.ball
                ));
            }
        }
        let start = start_inside(pb, &scales, walkers, sm.seed)?;
        progress(&format!(
            "ensemble: {walkers} walkers, up to {} steps, until {} tau",
            sm.max_steps, sm.tau_multiple
        ));
        let opts = EnsembleOptions {
            walkers,
            max_steps: sm.max_steps,
            min_tau_multiple: sm.tau_multiple,
            check_every: 100.min(sm.max_steps),
            seed: sm.seed,
            a: 2.0,
        };
        let r = run_ensemble(&pb.drag, &start, &opts, tick).map_err(|e| e.to_string())?;
        let names = pb.names;
        let d = EnsembleSummary {
            walkers,
            steps: r.n_steps,
            burn: r.burn,
            tau: names.iter().cloned().zip(r.tau.iter().copied()).collect(),
            chain_in_tau: r.chain_in_tau,
            tau_multiple_target: sm.tau_multiple,
            converged: r.converged,
            ess: names.iter().cloned().zip(r.ess.iter().copied()).collect(),
            acceptance: r.acceptance,
            evaluations: r.evaluations,
        };
        let mut warnings = Vec::new();
        if sm.walkers != 0 && sm.walkers != walkers {
            // issue 29.13: the rounding used to be silent (walkers = 5 reported as 6)
            warnings.push(format!(
                "sampler.walkers = {} rounded up to {walkers}: the stretch move updates two equal halves of the ensemble",
                sm.walkers
            ));
        }
        if !d.converged {
            warnings.push(format!(
                "the chain is {:.1} autocorrelation times long, short of the {} asked: raise sampler.max_steps (intervals and ESS are rough)",
                d.chain_in_tau, d.tau_multiple_target
            ));
        }
        Ok(Run {
            posterior: r
                .try_posterior(r.burn, 1, names)
                .map_err(|e| e.to_string())?,
            converged: d.converged,
            diagnostics: d,
            evidence: None,
            warnings,
        })
    }
}

/// The ensemble run's diagnostics.
#[derive(Clone, Debug, Serialize)]
pub struct EnsembleSummary {
    pub walkers: usize,
    pub steps: usize,
    pub burn: usize,
    pub tau: BTreeMap<String, f64>,
    pub chain_in_tau: f64,
    pub tau_multiple_target: f64,
    pub converged: bool,
    pub ess: BTreeMap<String, f64>,
    pub acceptance: f64,
    pub evaluations: usize,
}

impl std::fmt::Display for EnsembleSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let e = self;
        let tau: Vec<String> = e.tau.iter().map(|(k, v)| format!("{k} {v:.1}")).collect();
        let ess: Vec<String> = e.ess.iter().map(|(k, v)| format!("{k} {v:.0}")).collect();
        writeln!(
            f,
            "  ensemble: {} walkers x {} steps (burn-in {}), acceptance {:.3}, {} evaluations\n    tau [steps]: {}\n    chain = {:.1} tau ({}: target {} tau); ESS: {}",
            e.walkers,
            e.steps,
            e.burn,
            e.acceptance,
            e.evaluations,
            tau.join(", "),
            e.chain_in_tau,
            if e.converged { "converged" } else { "NOT converged" },
            e.tau_multiple_target,
            ess.join(", ")
        )
    }
}

/// Options of [`run_ensemble`].
#[derive(Clone, Debug)]
pub struct EnsembleOptions {
    /// Number of walkers: even, at least `2 d` (and 4). The start must have this many rows.
    pub walkers: usize,
    /// The most steps (each step moves every walker once).
    pub max_steps: usize,
    /// Converged once the post-burn-in chain is this many (largest) autocorrelation times long.
    pub min_tau_multiple: f64,
    /// Steps between convergence checks (and progress callbacks).
    pub check_every: usize,
    /// The seed of every random number of the run.
    pub seed: u64,
    /// The stretch scale `a > 1`.
    pub a: f64,
}

impl Default for EnsembleOptions {
    fn default() -> Self {
        Self {
            walkers: 32,
            max_steps: 100_000,
            min_tau_multiple: 50.0,
            check_every: 500,
            seed: 0,
            a: 2.0,
        }
    }
}

/// Why the ensemble sampler could not start.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnsembleError {
    #[error("ensemble: {walkers} walkers for {dim} parameters: need an even number >= max(4, 2 x {dim})")]
    WalkerCount { walkers: usize, dim: usize },
    #[error("ensemble: options say {expected} walkers but the start has {got} positions")]
    StartCount { expected: usize, got: usize },
    #[error("ensemble: walker {walker}'s start has {len} coordinates, the target {dim}")]
    StartDimension {
        walker: usize,
        len: usize,
        dim: usize,
    },
    #[error("ensemble: walker {walker} starts where ln p is not finite (ln L = {ln_likelihood}, ln prior = {ln_prior}) at {position:?}")]
    NonFiniteStart {
        walker: usize,
        ln_likelihood: f64,
        ln_prior: f64,
        position: Vec<f64>,
    },
    #[error("ensemble: bad option: {0}")]
    BadOption(String),
    #[error("ensemble: out of memory storing the chain of {walkers} walkers x {dim} parameters at step {step} (sampler.walkers x sampler.max_steps too large for this machine)")]
    OutOfMemory {
        walkers: usize,
        dim: usize,
        step: usize,
    },
}

/// The chain and its diagnostics.
#[derive(Clone, Debug)]
pub struct EnsembleResult {
    /// Steps run (rows of the chain).
    pub n_steps: usize,
    pub n_walkers: usize,
    pub dim: usize,
    /// Positions, step-major: `chain[(step * n_walkers + walker) * dim + i]`; see [`Self::position`].
    pub chain: Vec<f64>,
    /// `ln L` of each sample, `[step * n_walkers + walker]`.
    pub ln_likelihood: Vec<f64>,
    /// `ln prior` of each sample, same layout.
    pub ln_prior: Vec<f64>,
    /// Accepted proposals over all proposals.
    pub acceptance: f64,
    /// Each walker's acceptance fraction.
    pub acceptance_per_walker: Vec<f64>,
    /// Integrated autocorrelation time per parameter (steps), on steps `[burn, n_steps)`.
    pub tau: Vec<f64>,
    /// Whether each `tau` was read inside Sokal's window (false: chain too short to trust it).
    pub tau_windowed: Vec<bool>,
    /// The burn-in (steps) used for the final `tau`: `min(ceil(2 tau0), n_steps / 2)`.
    pub burn: usize,
    /// `(n_steps - burn) / max tau`.
    pub chain_in_tau: f64,
    /// Effective sample size per parameter, `n_walkers (n_steps - burn) / tau_i`.
    pub ess: Vec<f64>,
    /// Likelihood evaluations (the start's included).
    pub evaluations: usize,
    /// Whether `chain_in_tau >= min_tau_multiple` (with every tau windowed) was reached.
    pub converged: bool,
}

impl EnsembleResult {
    /// Walker `walker`'s position at step `step`.
    pub fn position(&self, step: usize, walker: usize) -> &[f64] {
        let o = (step * self.n_walkers + walker) * self.dim;
        &self.chain[o..o + self.dim]
    }

    /// Parameter `i`'s series for each walker over steps `[from, n_steps)`.
    pub fn series(&self, i: usize, from: usize) -> Vec<Vec<f64>> {
        (0..self.n_walkers)
            .map(|w| {
                (from..self.n_steps)
                    .map(|s| self.position(s, w)[i])
                    .collect()
            })
            .collect()
    }

    /// The chain after `burn` steps, every `thin`-th step (`thin >= 1`), all walkers, flattened
    /// step-major into equal-weight samples.
    pub fn posterior<S: AsRef<str>>(&self, burn: usize, thin: usize, names: &[S]) -> Posterior {
        self.try_posterior(burn, thin, names)
            .expect("memory for the posterior")
    }

    /// [`Self::posterior`], its storage reserved fallibly (an error, not the allocator's
    /// abort, where memory runs out).
    pub fn try_posterior<S: AsRef<str>>(
        &self,
        burn: usize,
        thin: usize,
        names: &[S],
    ) -> Result<Posterior, EnsembleError> {
        assert_eq!(names.len(), self.dim, "one name per parameter");
        let thin = thin.max(1);
        let mut p = Posterior {
            names: names.iter().map(|s| s.as_ref().to_string()).collect(),
            ..Default::default()
        };
        let rows = (burn.min(self.n_steps)..self.n_steps).step_by(thin).len() * self.n_walkers;
        let oom = |_| EnsembleError::OutOfMemory {
            walkers: self.n_walkers,
            dim: self.dim,
            step: self.n_steps,
        };
        p.samples.try_reserve_exact(rows).map_err(oom)?;
        p.ln_likelihood.try_reserve_exact(rows).map_err(oom)?;
        p.ln_prior.try_reserve_exact(rows).map_err(oom)?;
        for s in (burn.min(self.n_steps)..self.n_steps).step_by(thin) {
            for w in 0..self.n_walkers {
                p.samples.push(self.position(s, w).to_vec());
                p.ln_likelihood
                    .push(self.ln_likelihood[s * self.n_walkers + w]);
                p.ln_prior.push(self.ln_prior[s * self.n_walkers + w]);
            }
        }
        Ok(p)
    }
}

/// The seed of the generator of `(seed, step, walker)`.
pub(crate) fn stream_seed(seed: u64, step: u64, walker: u64) -> u64 {
    let h = splitmix64(seed);
    let h = splitmix64(h ^ step.wrapping_mul(0xD6E8_FEB8_6659_FD93));
    splitmix64(h ^ walker.wrapping_mul(0xA076_1D64_78BD_642F))
}

/// `walkers` starting positions in a Gaussian ball `center + scales * N(0, 1)` (seeded), for
/// callers that start around an optimum.
pub fn gaussian_ball(center: &[f64], scales: &[f64], walkers: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..walkers)
        .map(|_| {
            center
                .iter()
                .zip(scales)
                .map(|(c, s)| c + s * standard_normal(&mut rng))
                .collect()
        })
        .collect()
}

/// [`gaussian_ball`] with each coordinate inside its support `[lo, hi]` (the prior's: a
/// walker must start where the prior is not 0; issue 29.15): a draw outside is redrawn from
/// the same stream (up to 64 times), then taken from the normal truncated to the support by
/// its quantile; where every draw falls inside, the walkers are exactly [`gaussian_ball`]'s.
/// A centre outside the support is first moved onto it.
pub fn gaussian_ball_within(
    center: &[f64],
    scales: &[f64],
    supports: &[[f64; 2]],
    walkers: usize,
    seed: u64,
) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..walkers)
        .map(|_| {
            center
                .iter()
                .zip(scales)
                .zip(supports)
                .map(|((c, s), &[lo, hi])| {
                    let c = c.clamp(lo, hi);
                    for _ in 0..64 {
                        let x = c + s * standard_normal(&mut rng);
                        if x >= lo && x <= hi {
                            return x;
                        }
                    }
                    let u: f64 = rng.random();
                    let z = truncated_normal_quantile(u, (lo - c) / s, (hi - c) / s);
                    (c + s * z).clamp(lo, hi)
                })
                .collect()
        })
        .collect()
}

/// The walkers' start: [`gaussian_ball_within`] the prior's support; a walker where the
/// model fails (ln L = -inf: e.g. a drag strong enough to plunge the orbit) is redrawn in a
/// ball half as wide about the centre, up to 30 times (the centre itself must hold).
fn start_inside(
    pb: &Problem<'_>,
    scales: &[f64],
    walkers: usize,
    seed: u64,
) -> Result<Vec<Vec<f64>>, String> {
    let mut start = gaussian_ball_within(pb.center, scales, pb.supports, walkers, seed);
    let finite = |x: &[f64]| {
        let lp = pb.drag.ln_prior(x);
        lp.is_finite() && (lp + pb.drag.ln_likelihood(x)).is_finite()
    };
    let mut bad: Vec<usize> = (0..walkers)
        .into_par_iter()
        .filter(|&w| !finite(&start[w]))
        .collect();
    let mut s: Vec<f64> = scales.to_vec();
    for round in 1..=30u64 {
        if bad.is_empty() {
            break;
        }
        s.iter_mut().for_each(|v| *v *= 0.5);
        let redraw = gaussian_ball_within(
            pb.center,
            &s,
            pb.supports,
            walkers,
            splitmix64(seed ^ round.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        );
        for &w in &bad {
            start[w] = redraw[w].clone();
        }
        bad = bad
            .into_par_iter()
            .filter(|&w| !finite(&start[w]))
            .collect();
    }
    Ok(start)
}

/// An accepted proposal: position, ln L, ln prior.
type Accepted = (Vec<f64>, f64, f64);

fn ln_posterior<T: Target + ?Sized>(target: &T, x: &[f64]) -> (f64, f64, bool) {
    let lp = target.ln_prior(x);
    if !lp.is_finite() {
        return (f64::NEG_INFINITY, lp, false);
    }
    (target.ln_likelihood(x), lp, true)
}

/// Per-parameter tau with the burn-in procedure of the module doc; returns `(burn, taus)`.
fn estimate_tau(chain: &[f64], n: usize, walkers: usize, dim: usize) -> (usize, Vec<TauEstimate>) {
    let taus_from = |from: usize| -> Vec<TauEstimate> {
        (0..dim)
            .into_par_iter()
            .map(|i| {
                let series: Vec<Vec<f64>> = (0..walkers)
                    .map(|w| {
                        (from..n)
                            .map(|s| chain[(s * walkers + w) * dim + i])
                            .collect()
                    })
                    .collect();
                integrated_time_ensemble(&series)
            })
            .collect()
    };
    let tau0 = taus_from(0).iter().map(|t| t.tau).fold(1.0, f64::max);
    let burn = ((2.0 * tau0).ceil() as usize).min(n / 2);
    (burn, taus_from(burn))
}

/// The run's options and starts checked: an even walker count of at least 4 and 2 d, one
/// start of dimension d per walker, a > 1, check_every > 0, min_tau_multiple > 0.
fn check_run(d: usize, start: &[Vec<f64>], opts: &EnsembleOptions) -> Result<(), EnsembleError> {
    let nw = opts.walkers;
    if !nw.is_multiple_of(2) || nw < 4 || nw < 2 * d {
        return Err(EnsembleError::WalkerCount {
            walkers: nw,
            dim: d,
        });
    }
    if start.len() != nw {
        return Err(EnsembleError::StartCount {
            expected: nw,
            got: start.len(),
        });
    }
    if opts.a.is_nan()
        || opts.a <= 1.0
        || opts.check_every == 0
        || opts.min_tau_multiple.is_nan()
        || opts.min_tau_multiple <= 0.0
    {
        return Err(EnsembleError::BadOption(format!(
            "need a > 1, check_every > 0, min_tau_multiple > 0 (a = {}, check_every = {}, min_tau_multiple = {})",
            opts.a, opts.check_every, opts.min_tau_multiple
        )));
    }
    for (w, x) in start.iter().enumerate() {
        if x.len() != d {
            return Err(EnsembleError::StartDimension {
                walker: w,
                len: x.len(),
                dim: d,
            });
        }
    }
    Ok(())
}

/// The walkers' state as one half of the ensemble sees it while the other half moves.
struct Walkers<'w> {
    pos: &'w [f64],
    ll: &'w [f64],
    lp: &'w [f64],
    d: usize,
}

impl Walkers<'_> {
    /// Goodman & Weare's stretch move of walker `j` about a partner drawn from the other
    /// half (`other_start..other_start + half`), from its own stream `stream`: `z` from
    /// `g(z) ~ 1 / sqrt(z)` on `[1/a, a]`, accepted with probability
    /// `min(1, z^(d-1) p(y) / p(x_j))`. Returns the accepted move and whether the model was
    /// evaluated.
    fn stretch<T: Target + ?Sized>(
        &self,
        target: &T,
        j: usize,
        other_start: usize,
        half: usize,
        a: f64,
        stream: u64,
    ) -> (Option<Accepted>, bool) {
        let d = self.d;
        let mut rng = ChaCha8Rng::seed_from_u64(stream);
        let k = other_start + rng.random_range(0..half);
        let u: f64 = rng.random();
        let z = ((a - 1.0) * u + 1.0).powi(2) / a;
        let xj = &self.pos[j * d..(j + 1) * d];
        let xk = &self.pos[k * d..(k + 1) * d];
        let y: Vec<f64> = xj
            .iter()
            .zip(xk)
            .map(|(xj, xk)| xk + z * (xj - xk))
            .collect();
        let (ly, py, evaluated) = ln_posterior(target, &y);
        let ln_q = (d as f64 - 1.0) * z.ln() + (ly + py) - (self.ll[j] + self.lp[j]);
        let r: f64 = rng.random();
        let accept = (ly + py).is_finite() && r.ln() < ln_q;
        (accept.then_some((y, ly, py)), evaluated)
    }
}

/// Run the stretch-move sampler on `target` from `start` (one position per walker; the caller
/// places them, e.g. with [`gaussian_ball`] around an optimum). `progress`, if given, is called
/// every `check_every` steps and at the end with `(step, max_steps, max tau estimate)` (NaN
/// before the first estimate).
pub fn run_ensemble<T: Target + ?Sized>(
    target: &T,
    start: &[Vec<f64>],
    opts: &EnsembleOptions,
    progress: Option<&dyn Fn(usize, usize, f64)>,
) -> Result<EnsembleResult, EnsembleError> {
    let d = target.dim();
    let nw = opts.walkers;
    check_run(d, start, opts)?;
    let init: Vec<(f64, f64, bool)> = start.par_iter().map(|x| ln_posterior(target, x)).collect();
    let mut evaluations = init.iter().filter(|e| e.2).count();
    for (w, &(ll, lp, _)) in init.iter().enumerate() {
        if !(ll + lp).is_finite() {
            return Err(EnsembleError::NonFiniteStart {
                walker: w,
                ln_likelihood: ll,
                ln_prior: lp,
                position: start[w].clone(),
            });
        }
    }

    let mut pos: Vec<f64> = start.iter().flatten().copied().collect();
    let mut ll: Vec<f64> = init.iter().map(|e| e.0).collect();
    let mut lp: Vec<f64> = init.iter().map(|e| e.1).collect();
    let mut accepted = vec![0usize; nw];
    // the chain grows by amortised doubling through try_reserve: a machine short of memory
    // gets an error, never the allocator's abort (issue 29.2; the spec's check bounds the
    // plan by STORAGE_LIMIT_BYTES up front)
    let oom = |step: usize| EnsembleError::OutOfMemory {
        walkers: nw,
        dim: d,
        step,
    };
    let mut chain: Vec<f64> = Vec::new();
    let mut chain_ll: Vec<f64> = Vec::new();
    let mut chain_lp: Vec<f64> = Vec::new();
    let half = nw / 2;
    let (a, seed) = (opts.a, opts.seed);
    let mut n = 0usize;
    let mut last: Option<(usize, Vec<TauEstimate>)> = None;
    let mut converged = false;
    let mut previous: Option<Vec<f64>> = None;

    while n < opts.max_steps {
        for h in 0..2 {
            let (mine, other) = if h == 0 {
                (0..half, half..nw)
            } else {
                (half..nw, 0..half)
            };
            let pos_ref = &pos;
            let (ll_ref, lp_ref) = (&ll, &lp);
            let other_start = other.start;
            let moves: Vec<(Option<Accepted>, bool)> = mine
                .clone()
                .into_par_iter()
                .map(|j| {
                    let walkers = Walkers {
                        pos: pos_ref,
                        ll: ll_ref,
                        lp: lp_ref,
                        d,
                    };
                    walkers.stretch(
                        target,
                        j,
                        other_start,
                        half,
                        a,
                        stream_seed(seed, n as u64, j as u64),
                    )
                })
                .collect();
            for (j, (m, evaluated)) in mine.zip(moves) {
                evaluations += evaluated as usize;
                if let Some((y, ly, py)) = m {
                    pos[j * d..(j + 1) * d].copy_from_slice(&y);
                    ll[j] = ly;
                    lp[j] = py;
                    accepted[j] += 1;
                }
            }
        }
        chain.try_reserve(nw * d).map_err(|_| oom(n))?;
        chain_ll.try_reserve(nw).map_err(|_| oom(n))?;
        chain_lp.try_reserve(nw).map_err(|_| oom(n))?;
        chain.extend_from_slice(&pos);
        chain_ll.extend_from_slice(&ll);
        chain_lp.extend_from_slice(&lp);
        n += 1;
        if n.is_multiple_of(opts.check_every) || n == opts.max_steps {
            let (burn, taus) = estimate_tau(&chain, n, nw, d);
            let tmax = taus.iter().map(|t| t.tau).fold(f64::NAN, f64::max);
            let stable = previous.as_ref().is_some_and(|p| {
                p.iter()
                    .zip(&taus)
                    .all(|(a, t)| (t.tau - a).abs() <= TAU_STABLE * t.tau)
            });
            let ok = taus.iter().all(|t| t.windowed && t.tau.is_finite())
                && (n - burn) as f64 >= opts.min_tau_multiple * tmax.max(1.0)
                && stable;
            previous = Some(taus.iter().map(|t| t.tau).collect());
            if let Some(cb) = progress {
                cb(n, opts.max_steps, tmax);
            }
            last = Some((burn, taus));
            if ok {
                converged = true;
                break;
            }
        }
    }
    let (burn, taus) = match last {
        Some(l) => l,
        None => (
            0,
            vec![
                TauEstimate {
                    tau: f64::NAN,
                    window: 0,
                    windowed: false
                };
                d
            ],
        ),
    };
    let tau: Vec<f64> = taus.iter().map(|t| t.tau).collect();
    let tmax = tau.iter().copied().fold(f64::NAN, f64::max);
    let kept = n.saturating_sub(burn);
    Ok(EnsembleResult {
        n_steps: n,
        n_walkers: nw,
        dim: d,
        chain,
        ln_likelihood: chain_ll,
        ln_prior: chain_lp,
        acceptance: accepted.iter().sum::<usize>() as f64 / (n * nw).max(1) as f64,
        acceptance_per_walker: accepted
            .iter()
            .map(|&c| c as f64 / n.max(1) as f64)
            .collect(),
        tau_windowed: taus.iter().map(|t| t.windowed).collect(),
        ess: tau.iter().map(|t| (nw * kept) as f64 / t).collect(),
        tau,
        burn,
        chain_in_tau: kept as f64 / tmax,
        evaluations,
        converged,
    })
}

#[cfg(test)]
mod stream_tests {
    use super::stream_seed;

    /// Every (step, walker) of a run, and of the neighbouring seeds, has its own stream:
    /// no two of 3 seeds x 500 steps x 64 walkers share a generator seed (a collision of
    /// 96,000 random 64-bit values has probability ~2.5e-10).
    #[test]
    fn walker_streams_do_not_collide() {
        let mut seen = std::collections::HashSet::new();
        for seed in [0u64, 1, 2] {
            for step in 0..500u64 {
                for walker in 0..64u64 {
                    assert!(
                        seen.insert(stream_seed(seed, step, walker)),
                        "collision at ({seed}, {step}, {walker})"
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit normal in each coordinate, flat prior on [-1e6, 1e6].
    struct Normal(usize);
    impl Target for Normal {
        fn dim(&self) -> usize {
            self.0
        }
        fn ln_likelihood(&self, x: &[f64]) -> f64 {
            -0.5 * x.iter().map(|v| (v - 1.0) * (v - 1.0)).sum::<f64>()
        }
        fn ln_prior(&self, x: &[f64]) -> f64 {
            if x.iter().all(|v| v.abs() <= 1e6) {
                0.0
            } else {
                f64::NEG_INFINITY
            }
        }
        fn from_unit(&self, u: &[f64]) -> Vec<f64> {
            u.iter().map(|u| -1e6 + 2e6 * u).collect()
        }
    }

    fn run(walkers: usize, errors: &[Option<f64>]) -> Result<Run<EnsembleSummary>, String> {
        let t = Normal(2);
        let names = ["a".to_string(), "b".to_string()];
        let pb = Problem {
            drag: &t,
            vacuum: &t,
            gradient: None,
            names: &names,
            center: &[1.0, 1.0],
            errors,
            supports: &[[-1e6, 1e6]; 2],
            covariance: None,
            vacuum_center: None,
            vacuum_covariance: None,
        };
        let sm = Settings {
            walkers,
            max_steps: 200,
            tau_multiple: 50.0,
            ball: 0.1,
            live: 50,
            draws: 4000,
            particles: 1000,
            nested_moves: Default::default(),
            prior_reference: false,
            seed: 3,
        };
        Ensemble::run(&pb, &sm, &|_| {}, None)
    }

    /// Issue 29.4 and 29.13: a start ball under 1000 float steps of its centre (every walker
    /// on one point: zero-width intervals) is refused naming the parameter; an odd walker
    /// count is rounded up with a warning that says so, not silently.
    #[test]
    fn a_collapsed_ball_is_refused_and_rounding_is_reported() {
        let e = run(8, &[Some(1.0), Some(1e-16)])
            .err()
            .expect("collapsed ball");
        assert!(e.contains("for b") && e.contains("sampler.ball"), "{e}");
        let r = run(5, &[Some(1.0), Some(1.0)]).unwrap();
        assert_eq!(r.diagnostics.walkers, 6);
        assert!(
            r.warnings
                .iter()
                .any(|w| w.contains("sampler.walkers = 5 rounded up to 6")),
            "{:?}",
            r.warnings
        );
        // a spread posterior: the interval is not a point
        let xs: Vec<f64> = r.posterior.samples.iter().map(|s| s[1]).collect();
        let (lo, hi) = xs
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(hi - lo > 0.5, "{lo} .. {hi}");
        let r = run(6, &[Some(1.0), Some(1.0)]).unwrap();
        assert!(
            r.warnings.iter().all(|w| !w.contains("rounded")),
            "{:?}",
            r.warnings
        );
    }

    /// Issue 29.15: a ball about a centre on its support's edge starts every walker inside
    /// the support, and one that fits inside is exactly the plain ball.
    #[test]
    fn the_ball_stays_inside_the_support() {
        let (c, sc) = ([1e-9, 0.0], [1e-6, 10.0]);
        let sup = [[1e-9, 1e-5], [-2.0, 6.0]];
        let w = gaussian_ball_within(&c, &sc, &sup, 400, 7);
        for x in &w {
            for (v, [lo, hi]) in x.iter().zip(sup) {
                assert!(*v >= lo && *v <= hi, "{x:?}");
            }
        }
        // both sides of p's centre are reached, kappa spreads off its edge
        assert!(w.iter().any(|x| x[1] < -1.0) && w.iter().any(|x| x[1] > 5.0));
        assert!(w.iter().filter(|x| x[0] > 1e-7).count() > 100);
        let wide = [[-1e3, 1e3], [-1e3, 1e3]];
        assert_eq!(
            gaussian_ball_within(&[0.5, 0.5], &[0.1, 0.1], &wide, 20, 3),
            gaussian_ball(&[0.5, 0.5], &[0.1, 0.1], 20, 3)
        );
    }
}
