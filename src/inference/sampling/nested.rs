//! Skilling's nested sampling (SPEC 6).
//!
//! `n` live points are drawn from the prior (uniform in the unit cube, mapped by
//! [`Target::from_unit`]). Iteration `i = 1, 2, ...` removes the live point of lowest likelihood
//! `L_i`, assigns it the prior volume `X_i = exp(-i/n)` and the trapezoid weight
//! `w_i = (L_{i-1} + L_i)/2 (X_{i-1} - X_i)` (`L_0 = 0`, `X_0 = 1`), and replaces it by a new
//! point with `L > L_i`, found by a constrained random walk (below). The run stops once the live
//! points can add at most `dlogz` to `ln Z`: `ln(Z + L_max X_i) - ln Z < dlogz`; the live points
//! are then added with weight `L_j X_final / n` each. `H = sum_i p_i ln L_i - ln Z` (`p_i =
//! w_i / Z`) is the information and `sigma(ln Z) = sqrt(H / n)`.
//!
//! A new point is found in the unit cube, starting at a uniformly chosen live point (other than
//! the one removed), by one of two moves ([`Moves`]), both shaped by `C`, the live points'
//! covariance in the cube (its Cholesky factor, recomputed every 10 iterations):
//!
//! - **Slice** (the default; PolyChord, Handley, Hobson & Lasenby 2015, MNRAS 453, 4384;
//!   dynesty's `rslice`, Speagle 2020, MNRAS 493, 3132): `slices` one-dimensional slice
//!   updates (Neal 2003, Ann. Stat. 31, 705), each along a direction `v = C^{1/2} e`, `e`
//!   uniform on the unit sphere. The interval `[-r, 1 - r] s v` (`r` uniform) is stepped out
//!   by `s v` at either end while the end lies inside the cube with `L > L_i`, then a point is
//!   drawn uniformly in it and the interval shrunk towards the start until the draw lies inside
//!   the contour. Each update leaves the prior restricted to `L > L_i` invariant whatever its
//!   shape, and it always moves: the acceptance of a random walk, which collapses on a narrow
//!   degenerate contour (every step of size `s` along a thin ridge leaves it), is replaced by
//!   the shrinking, whose cost grows only with the log of the contour's thinness. The width
//!   `s` is adapted as dynesty does, `s *= 2 n_expand / (n_expand + n_contract)` per new point,
//!   so that stepping out and shrinking balance.
//! - **Walk**: `walk_steps` Gaussian steps `u' = u + s C^{1/2} N(0, 1)`, a step accepted when
//!   `u'` stays inside the cube and `L(u') > L_i`; if none was accepted the walk goes on (up to
//!   20 x `walk_steps`). `ln s += (acceptance - 0.5)` after every walk keeps the acceptance near
//!   one half.
//!
//! Deterministic: one ChaCha8 stream from the seed; no parallelism.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Evidence, Posterior, Problem, Run, Sampler, Settings, Target, Tick};
use crate::inference::stats::rng::standard_normal;
use serde::Serialize;

/// Nested sampling as a registry [`Sampler`]: both models (the drag's and the vacuum-only)
/// with `live` live points, for their evidences and the Bayes factor; the posterior is the
/// drag run's dead points resampled by weight.
pub struct Nested;

impl Sampler for Nested {
    type Diagnostics = NestedSummary;
    const ADVICE: &'static str = "more live points, sampler.live";
    fn run(
        pb: &Problem<'_>,
        sm: &Settings,
        progress: &dyn Fn(&str),
        tick: Tick<'_>,
    ) -> Result<Run<NestedSummary>, String> {
        let seed = sm.seed;
        let opts = NestedOptions {
            live_points: sm.live,
            moves: sm.nested_moves,
            seed,
            ..NestedOptions::default()
        };
        progress(&format!(
            "nested sampling, vacuum + drag ({} live points, {} moves)",
            sm.live,
            match sm.nested_moves {
                Moves::Slice => "slice",
                Moves::Walk => "walk",
            }
        ));
        let tick_n = |i: usize, lz: f64, rem: f64| {
            if let Some(t) = tick {
                t(i, 0, rem - lz);
            }
        };
        let r = run_nested(&pb.drag, &opts, Some(&tick_n)).map_err(|e| e.to_string())?;
        progress(&format!(
            "nested sampling, vacuum only ({} live points)",
            sm.live
        ));
        let v = run_nested(
            &pb.vacuum,
            &NestedOptions {
                seed: seed ^ 0x5eed,
                ..opts.clone()
            },
            Some(&tick_n),
        )
        .map_err(|e| e.to_string())?;
        let d = NestedSummary {
            live_points: sm.live,
            ln_z: r.ln_z,
            ln_z_err: r.ln_z_err,
            information: r.information,
            iterations: r.iterations,
            evaluations: r.evaluations,
            converged: r.converged,
            copies: r.copies,
            stuck_at: r.stuck_at,
            mobility: r.mobility,
            vacuum_mobility: v.mobility,
            vacuum_copies: v.copies,
            vacuum_stuck_at: v.stuck_at,
            vacuum_ln_z: v.ln_z,
            vacuum_ln_z_err: v.ln_z_err,
            vacuum_evaluations: v.evaluations,
            vacuum_converged: v.converged,
            ln_bayes_factor: r.ln_z - v.ln_z,
            ln_bayes_factor_err: (r.ln_z_err.powi(2) + v.ln_z_err.powi(2)).sqrt(),
        };
        let mut warnings = Vec::new();
        for (what, res) in [("drag", &r), ("vacuum", &v)] {
            if res.stuck_at.is_none() && res.mobility < MIN_MOBILITY {
                warnings.push(format!(
                    "nested sampling of the {what} model: the walks moved {:.2} of the live points' spread on average ({MIN_MOBILITY} asked): on a single peak the new live points then keep memory of their starts and ln Z comes out high; a posterior with several modes also lowers it; cross-check with --sampler smc",
                    res.mobility
                ));
            }
            if let Some(i) = res.stuck_at {
                warnings.push(format!(
                    "nested sampling of the {what} model: the constrained walk stopped moving at iteration {i} (ln X = {:.1}; {STUCK_COPIES} of {STUCK_WINDOW} consecutive replacements copied their start, {} in all): the live points are no longer draws inside the likelihood contour, so its ln Z and posterior are wrong, whatever the stop rule says; use --sampler auto or smc",
                    -(i as f64) / sm.live as f64,
                    res.copies
                ));
            }
        }
        Ok(Run {
            posterior: r.posterior(pb.names, seed),
            converged: d.converged
                && d.vacuum_converged
                && d.stuck_at.is_none()
                && d.vacuum_stuck_at.is_none(),
            evidence: Some(Evidence {
                ln_z: d.ln_z,
                ln_z_err: d.ln_z_err,
                vacuum_ln_z: d.vacuum_ln_z,
                vacuum_ln_z_err: d.vacuum_ln_z_err,
            }),
            diagnostics: d,
            warnings,
        })
    }
}

/// Nested sampling of both models.
#[derive(Clone, Debug, Serialize)]
pub struct NestedSummary {
    pub live_points: usize,
    pub ln_z: f64,
    pub ln_z_err: f64,
    pub information: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub converged: bool,
    /// Replacements that copied their start, and where the walk stopped moving.
    pub copies: usize,
    pub stuck_at: Option<usize>,
    /// How far the walks moved ([`NestedResult::mobility`]).
    pub mobility: f64,
    pub vacuum_mobility: f64,
    pub vacuum_copies: usize,
    pub vacuum_stuck_at: Option<usize>,
    pub vacuum_ln_z: f64,
    pub vacuum_ln_z_err: f64,
    pub vacuum_evaluations: usize,
    pub vacuum_converged: bool,
    pub ln_bayes_factor: f64,
    pub ln_bayes_factor_err: f64,
}

impl std::fmt::Display for NestedSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self;
        writeln!(
            f,
            "  nested ({} live): ln Z(drag) = {:.3} +- {:.3} (H = {:.1} nats, {} evaluations{}); ln Z(vacuum) = {:.3} +- {:.3}{}\n  ln Bayes factor (drag vs vacuum, nested) = {:.3} +- {:.3}",
            n.live_points,
            n.ln_z,
            n.ln_z_err,
            n.information,
            n.evaluations,
            match (n.converged, n.stuck_at) {
                (_, Some(i)) => format!(", STUCK from iteration {i}"),
                (false, None) => ", NOT converged".to_string(),
                (true, None) => String::new(),
            },
            n.vacuum_ln_z,
            n.vacuum_ln_z_err,
            match (n.vacuum_converged, n.vacuum_stuck_at) {
                (_, Some(i)) => format!(" (STUCK from iteration {i})"),
                (false, None) => " (NOT converged)".to_string(),
                (true, None) => String::new(),
            },
            n.ln_bayes_factor,
            n.ln_bayes_factor_err
        )
    }
}

/// The window of replacements over which copies are counted.
pub const STUCK_WINDOW: usize = 100;
/// Copies in the window at which the walk has stopped moving.
pub const STUCK_COPIES: usize = 20;
/// The mobility below which a run is warned (not failed). Measured (5-D Gaussians, widths
/// 1e-4 .. 1e-8 of the box, correlations 0.999 .. 0.99999, 200 live points): 25 walk steps
/// gave mobility 0.92 and ln Z within 2 errors; 5 steps gave 0.43, no copies, and ln Z 2.6 ..
/// 7.5 nats high (5-10 quoted errors). But a posterior with several modes lowers it too (the
/// walks stay in their mode while the whitening is the whole cloud's: 0.40 on the testbed's
/// mixture, 0.27 on the two shells, with ln Z right), so a low mobility is a warning.
pub const MIN_MOBILITY: f64 = 0.6;

/// Options of [`run_nested`].
#[derive(Clone, Debug)]
pub struct NestedOptions {
    /// Live points `n`.
    pub live_points: usize,
    /// Stop once the live points could add less than this to `ln Z`.
    pub dlogz: f64,
    /// How a new live point is found.
    pub moves: Moves,
    /// Steps of each constrained random walk (at least; more if none is accepted).
    pub walk_steps: usize,
    /// Slice updates per new live point (0: `3 + 2 d`).
    pub slices: usize,
    /// Give up after this many iterations (`converged = false`).
    pub max_iterations: usize,
    pub seed: u64,
}

impl Default for NestedOptions {
    fn default() -> Self {
        Self {
            live_points: 400,
            dlogz: 0.1,
            moves: Moves::Slice,
            walk_steps: 25,
            slices: 0,
            max_iterations: 1_000_000,
            seed: 0,
        }
    }
}

/// How nested sampling finds a new live point inside the likelihood contour.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Moves {
    /// Slice updates along random directions of the live points' covariance (PolyChord,
    /// dynesty's `rslice`).
    #[default]
    Slice,
    /// A random walk shaped by the live points' covariance.
    Walk,
}

/// Why nested sampling could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NestedError {
    #[error("nested: bad option: {0}")]
    BadOption(String),
    #[error("nested: every one of the {0} initial prior draws has ln L = -inf")]
    NoSupport(usize),
}

/// The evidence, its error, and the weighted samples (dead points then the final live points).
#[derive(Clone, Debug)]
pub struct NestedResult {
    /// `ln Z`.
    pub ln_z: f64,
    /// `sqrt(H / n)`.
    pub ln_z_err: f64,
    /// The information `H` (nats).
    pub information: f64,
    /// Iterations (dead points).
    pub iterations: usize,
    /// Likelihood evaluations.
    pub evaluations: usize,
    /// Whether the `dlogz` criterion was met (else `max_iterations` ran out).
    pub converged: bool,
    /// The moves' overall acceptance: of the random walk's steps, or the fraction of slice
    /// updates that moved.
    pub walk_acceptance: f64,
    /// Replacements whose walk accepted no move (the new live point a copy of its start).
    pub copies: usize,
    /// The first iteration at which the walk had stopped moving: [`STUCK_COPIES`] or more
    /// copies among the last [`STUCK_WINDOW`] replacements. From there on the live points
    /// are copies of each other and the prior volume assigned to each iteration is no longer
    /// shrinking with them: the evidence is not to be trusted (issue 32.3: on the paper's
    /// injection such a walk returned ln Z = -7.28e6 against Laplace's 26612.9, and the stop
    /// rule fired anyway).
    pub stuck_at: Option<usize>,
    /// How far the walks moved: the mean over replacements of the squared step from the start
    /// in the live points' whitened coordinates over `2 d` (1 for an end point independent of
    /// its start inside a Gaussian cloud; near 0 for a walk that hardly moved, whose point is a
    /// near-copy of its start).
    pub mobility: f64,

    /// Points: the dead points in order, then the final live points.
    pub samples: Vec<Vec<f64>>,
    pub ln_likelihood: Vec<f64>,
    pub ln_prior: Vec<f64>,
    /// Normalised log posterior weights `ln(w_i / Z)` of `samples`.
    pub ln_weight: Vec<f64>,
}

impl NestedResult {
    /// Kish's effective sample size of the weights, `1 / sum p_i^2`.
    pub fn ess(&self) -> f64 {
        1.0 / self.ln_weight.iter().map(|w| (2.0 * w).exp()).sum::<f64>()
    }

    /// Equal-weight posterior samples: systematic resampling (seeded) of the weighted points,
    /// `round(ESS)` of them.
    pub fn posterior<S: AsRef<str>>(&self, names: &[S], seed: u64) -> Posterior {
        let m = self.ess().round().max(1.0) as usize;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let off: f64 = rng.random();
        let mut p = Posterior {
            names: names.iter().map(|s| s.as_ref().to_string()).collect(),
            ..Default::default()
        };
        let mut cum = 0.0;
        let mut j = 0usize;
        for (i, w) in self.ln_weight.iter().enumerate() {
            cum += w.exp() * m as f64;
            while j < m && (j as f64 + off) < cum {
                p.samples.push(self.samples[i].clone());
                p.ln_likelihood.push(self.ln_likelihood[i]);
                p.ln_prior.push(self.ln_prior[i]);
                j += 1;
            }
        }
        p
    }
}

fn logaddexp(a: f64, b: f64) -> f64 {
    if a == f64::NEG_INFINITY {
        return b;
    }
    if b == f64::NEG_INFINITY {
        return a;
    }
    let m = a.max(b);
    m + ((a - m).exp() + (b - m).exp()).ln()
}

/// Lower Cholesky factor of the live points' covariance (row-major `d x d`); falls back to the
/// diagonal where the covariance is not positive definite.
fn live_cholesky(us: &[Vec<f64>], d: usize) -> Vec<f64> {
    let n = us.len() as f64;
    let mut mean = vec![0.0; d];
    for u in us {
        for i in 0..d {
            mean[i] += u[i] / n;
        }
    }
    let mut c = vec![0.0; d * d];
    for u in us {
        for i in 0..d {
            for j in 0..=i {
                c[i * d + j] += (u[i] - mean[i]) * (u[j] - mean[j]) / (n - 1.0).max(1.0);
            }
        }
    }
    let mut l = vec![0.0; d * d];
    let mut ok = true;
    'outer: for i in 0..d {
        for j in 0..=i {
            let mut s = c[i * d + j];
            for k in 0..j {
                s -= l[i * d + k] * l[j * d + k];
            }
            if i == j {
                if s.is_nan() || s <= 1e-300 {
                    ok = false;
                    break 'outer;
                }
                l[i * d + i] = s.sqrt();
            } else {
                l[i * d + j] = s / l[j * d + j];
            }
        }
    }
    if !ok {
        l.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..d {
            l[i * d + i] = c[i * d + i].max(1e-12).sqrt();
        }
    }
    l
}

/// `|L^-1 (b - a)|^2` for the lower Cholesky factor `chol` (row-major `d x d`).
fn whitened_step(chol: &[f64], d: usize, a: &[f64], b: &[f64]) -> f64 {
    let mut y = vec![0.0; d];
    let mut s2 = 0.0;
    for i in 0..d {
        let mut v = b[i] - a[i];
        for k in 0..i {
            v -= chol[i * d + k] * y[k];
        }
        y[i] = v / chol[i * d + i];
        s2 += y[i] * y[i];
    }
    s2
}

fn eval<T: Target + ?Sized>(target: &T, u: &[f64]) -> (Vec<f64>, f64) {
    let x = target.from_unit(u);
    let l = target.ln_likelihood(&x);
    (x, if l.is_nan() { f64::NEG_INFINITY } else { l })
}

/// One constrained random walk: `steps` Gaussian proposals in the unit cube (shaped by the
/// live points' Cholesky factor `chol`, scaled by `scale`), a move accepted where the
/// likelihood exceeds `l_star`; up to 20 x `steps` proposals while none is accepted.
struct Walk<'c> {
    chol: &'c [f64],
    d: usize,
    scale: f64,
    l_star: f64,
    steps: usize,
}

impl Walk<'_> {
    /// The walk from `(u, x, l)`: the end point, accepted and tried proposals, and the
    /// likelihood evaluations made.
    fn run<T: Target + ?Sized>(
        &self,
        target: &T,
        rng: &mut ChaCha8Rng,
        (mut u, mut x, mut l): (Vec<f64>, Vec<f64>, f64),
    ) -> (Vec<f64>, Vec<f64>, f64, usize, usize, usize) {
        let d = self.d;
        let (mut acc, mut tried, mut evals) = (0usize, 0usize, 0usize);
        let mut prop = vec![0.0; d];
        let mut z = vec![0.0; d];
        while tried < self.steps || (acc == 0 && tried < 20 * self.steps) {
            tried += 1;
            let s = self.scale;
            z.iter_mut().for_each(|v| *v = standard_normal(rng));
            let mut inside = true;
            for i in 0..d {
                let step: f64 = (0..=i).map(|k| self.chol[i * d + k] * z[k]).sum();
                prop[i] = u[i] + s * step;
                inside &= (0.0..=1.0).contains(&prop[i]);
            }
            if !inside {
                continue;
            }
            let (px, pl) = eval(target, &prop);
            evals += 1;
            if pl > self.l_star {
                acc += 1;
                u.copy_from_slice(&prop);
                x = px;
                l = pl;
            }
        }
        (u, x, l, acc, tried, evals)
    }
}

/// Slice updates inside the contour `L > l_star`: `slices` of them, each along `chol e` (`e`
/// uniform on the unit sphere) with the interval's unit `scale chol e`.
struct Slice<'c> {
    chol: &'c [f64],
    d: usize,
    scale: f64,
    l_star: f64,
    slices: usize,
}

/// Stepping out stops after this many steps on either side (an interval that keeps growing
/// is a contour much wider than the width: the width is adapted up meanwhile).
const MAX_EXPAND: usize = 100;
/// A slice update gives up (no move along that direction) after this many shrinks: the
/// interval is then ~2^-100 of its start, a contour thinner than rounding along it.
const MAX_CONTRACT: usize = 100;

impl Slice<'_> {
    /// The updates from `(u, x, l)`: the end point, the updates that moved, the updates made,
    /// the likelihood evaluations, and the expansions and contractions (for the width's
    /// adaptation).
    #[allow(clippy::type_complexity)]
    fn run<T: Target + ?Sized>(
        &self,
        target: &T,
        rng: &mut ChaCha8Rng,
        (mut u, mut x, mut l): (Vec<f64>, Vec<f64>, f64),
    ) -> (Vec<f64>, Vec<f64>, f64, usize, usize, usize, usize, usize) {
        let d = self.d;
        let (mut moved, mut evals, mut nexp, mut ncon) = (0usize, 0usize, 0usize, 0usize);
        let mut v = vec![0.0; d];
        let mut y = vec![0.0; d];
        for _ in 0..self.slices {
            let z: Vec<f64> = (0..d).map(|_| standard_normal(rng)).collect();
            let norm = z.iter().map(|a| a * a).sum::<f64>().sqrt();
            if norm == 0.0 {
                continue;
            }
            for i in 0..d {
                v[i] =
                    self.scale * (0..=i).map(|k| self.chol[i * d + k] * z[k]).sum::<f64>() / norm;
            }
            // whether u + t v is inside the cube and the contour (its point and ln L if so)
            let mut probe = |t: f64, evals: &mut usize| -> Option<(Vec<f64>, f64)> {
                for i in 0..d {
                    y[i] = u[i] + t * v[i];
                    if !(0.0..=1.0).contains(&y[i]) {
                        return None;
                    }
                }
                let (px, pl) = eval(target, &y);
                *evals += 1;
                (pl > self.l_star).then_some((px, pl))
            };
            let r: f64 = rng.random();
            let (mut lo, mut hi) = (-r, 1.0 - r);
            for _ in 0..MAX_EXPAND {
                if probe(lo, &mut evals).is_none() {
                    break;
                }
                lo -= 1.0;
                nexp += 1;
            }
            for _ in 0..MAX_EXPAND {
                if probe(hi, &mut evals).is_none() {
                    break;
                }
                hi += 1.0;
                nexp += 1;
            }
            for _ in 0..MAX_CONTRACT {
                let t = lo + (hi - lo) * rng.random::<f64>();
                if let Some((px, pl)) = probe(t, &mut evals) {
                    for i in 0..d {
                        u[i] += t * v[i];
                    }
                    x = px;
                    l = pl;
                    moved += 1;
                    break;
                }
                ncon += 1;
                if t < 0.0 {
                    lo = t;
                } else {
                    hi = t;
                }
            }
        }
        (u, x, l, moved, self.slices, evals, nexp, ncon)
    }
}

/// Run nested sampling on `target`. `progress`, if given, is called every 100 iterations with
/// `(iteration, ln Z so far, the live points' possible remaining contribution to ln Z)`.
pub fn run_nested<T: Target + ?Sized>(
    target: &T,
    opts: &NestedOptions,
    progress: Option<&dyn Fn(usize, f64, f64)>,
) -> Result<NestedResult, NestedError> {
    let d = target.dim();
    let n = opts.live_points;
    if n < 2 || d == 0 || opts.dlogz.is_nan() || opts.dlogz <= 0.0 || opts.walk_steps == 0 {
        return Err(NestedError::BadOption(format!(
            "need live_points >= 2, dim >= 1, dlogz > 0, walk_steps >= 1 (got {n}, {d}, {}, {})",
            opts.dlogz, opts.walk_steps
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut live_u: Vec<Vec<f64>> = Vec::with_capacity(n);
    let mut live_x: Vec<Vec<f64>> = Vec::with_capacity(n);
    let mut live_l: Vec<f64> = Vec::with_capacity(n);
    for _ in 0..n {
        let u: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
        let (x, l) = eval(target, &u);
        live_u.push(u);
        live_x.push(x);
        live_l.push(l);
    }
    let mut evaluations = n;
    if live_l.iter().all(|l| *l == f64::NEG_INFINITY) {
        return Err(NestedError::NoSupport(n));
    }

    let mut samples = Vec::new();
    let mut lls = Vec::new();
    let mut ln_w = Vec::new(); // unnormalised
    let mut ln_z = f64::NEG_INFINITY;
    let mut ln_l_prev = f64::NEG_INFINITY;
    let mut ln_x_prev = 0.0f64;
    let mut ln_scale = 0.0f64;
    // the slice width in whitened units: a uniform d-ball of radius R has a standard
    // deviation R / sqrt(d + 2) per axis, so the contour spans about 2 sqrt(d + 2) of them
    let mut slice_scale = 2.0 * ((d + 2) as f64).sqrt();
    let slices = if opts.slices == 0 {
        3 + 2 * d
    } else {
        opts.slices
    };
    let mut chol = live_cholesky(&live_u, d);
    let (mut acc_total, mut tried_total) = (0usize, 0usize);
    let mut converged = false;
    let mut it = 0usize;
    let (mut copies, mut stuck_at) = (0usize, None);
    let (mut mob_sum, mut walks) = (0.0f64, 0usize);

    let mut recent: std::collections::VecDeque<bool> = std::collections::VecDeque::new();
    let ln_half = std::f64::consts::LN_2;

    while it < opts.max_iterations {
        it += 1;
        let worst = (0..n)
            .min_by(|&a, &b| live_l[a].total_cmp(&live_l[b]))
            .expect("n >= 2");
        let l_star = live_l[worst];
        let ln_x = -(it as f64) / n as f64;
        // ln(X_{i-1} - X_i)
        let ln_dx = ln_x_prev + (-(-1.0 / n as f64).exp_m1()).ln();
        let ln_wi = logaddexp(ln_l_prev, l_star) - ln_half + ln_dx;
        ln_z = logaddexp(ln_z, ln_wi);
        samples.push(live_x[worst].clone());
        lls.push(l_star);
        ln_w.push(ln_wi);
        ln_l_prev = l_star;
        ln_x_prev = ln_x;

        let l_max = live_l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let remain = logaddexp(ln_z, l_max + ln_x) - ln_z;
        if let Some(cb) = progress {
            if it.is_multiple_of(100) {
                cb(it, ln_z, remain);
            }
        }
        if remain < opts.dlogz {
            converged = true;
            // The removed point is not replaced: drop it from the live set.
            live_u.swap_remove(worst);
            live_x.swap_remove(worst);
            live_l.swap_remove(worst);
            break;
        }

        // Replace the worst by a constrained random walk from another live point.
        if it.is_multiple_of(10) {
            chol = live_cholesky(&live_u, d);
        }
        let mut start = rng.random_range(0..n - 1);
        if start >= worst {
            start += 1;
        }
        let from = (live_u[start].clone(), live_x[start].clone(), live_l[start]);
        let (u, x, l, acc, tried, evals) = match opts.moves {
            Moves::Walk => {
                let walk = Walk {
                    chol: &chol,
                    d,
                    scale: ln_scale.exp(),
                    l_star,
                    steps: opts.walk_steps,
                };
                let r = walk.run(target, &mut rng, from);
                let rate = r.3 as f64 / r.4 as f64;
                ln_scale = (ln_scale + (rate - 0.5)).min(3.0);
                r
            }
            Moves::Slice => {
                let slice = Slice {
                    chol: &chol,
                    d,
                    scale: slice_scale,
                    l_star,
                    slices,
                };
                let (u, x, l, moved, made, evals, nexp, ncon) = slice.run(target, &mut rng, from);
                let mult = 2.0 * nexp.max(1) as f64 / (nexp.max(1) + ncon) as f64;
                slice_scale = (slice_scale * mult).min(1e3);
                (u, x, l, moved, made, evals)
            }
        };
        let m = whitened_step(&chol, d, &live_u[start], &u) / (2.0 * d as f64);
        mob_sum += m;
        walks += 1;
        evaluations += evals;
        acc_total += acc;
        tried_total += tried;
        copies += (acc == 0) as usize;
        recent.push_back(acc == 0);
        if recent.len() > STUCK_WINDOW {
            recent.pop_front();
        }
        if stuck_at.is_none() && recent.iter().filter(|&&c| c).count() >= STUCK_COPIES {
            stuck_at = Some(it);
        }
        live_u[worst] = u;
        live_x[worst] = x;
        live_l[worst] = l;
    }

    // The live remainder: each of the remaining points with volume X_final / n_remaining.
    let m = live_l.len() as f64;
    for (x, l) in live_x.into_iter().zip(live_l) {
        let w = l + ln_x_prev - m.ln();
        ln_z = logaddexp(ln_z, w);
        samples.push(x);
        lls.push(l);
        ln_w.push(w);
    }
    let ln_weight: Vec<f64> = ln_w.iter().map(|w| w - ln_z).collect();
    let information = ln_weight
        .iter()
        .zip(&lls)
        .filter(|(w, _)| w.is_finite())
        .map(|(w, l)| w.exp() * l)
        .sum::<f64>()
        - ln_z;
    let information = information.max(0.0);
    let ln_prior = samples.iter().map(|x| target.ln_prior(x)).collect();
    Ok(NestedResult {
        ln_z,
        ln_z_err: (information / n as f64).sqrt(),
        information,
        iterations: it,
        evaluations,
        converged,
        walk_acceptance: acc_total as f64 / tried_total.max(1) as f64,
        copies,
        stuck_at,
        mobility: mob_sum / walks.max(1) as f64,
        samples,
        ln_likelihood: lls,
        ln_prior,
        ln_weight,
    })
}

#[cfg(test)]
mod stuck_tests {
    use super::*;

    /// A likelihood flat over a plateau and a mild slope elsewhere: once every live point is
    /// on the plateau no proposal has `L > L*`, every replacement copies its start, and the run
    /// says so (`stuck_at`), where the old run stopped "converged". A correlated 5-D Gaussian
    /// with the default walk is not flagged and moves (mobility above [`MIN_MOBILITY`]).
    #[test]
    fn a_walk_that_stops_moving_is_flagged() {
        struct Plateau;
        impl Target for Plateau {
            fn dim(&self) -> usize {
                2
            }
            fn ln_likelihood(&self, x: &[f64]) -> f64 {
                let r2 = x[0] * x[0] + x[1] * x[1];
                if r2 < 0.25 {
                    0.0
                } else {
                    -r2
                }
            }
            fn ln_prior(&self, _: &[f64]) -> f64 {
                0.0
            }
            fn from_unit(&self, u: &[f64]) -> Vec<f64> {
                u.iter().map(|v| 2.0 * v - 1.0).collect()
            }
        }
        let o = NestedOptions {
            live_points: 100,
            seed: 2,
            ..Default::default()
        };
        let r = run_nested(&Plateau, &o, None).unwrap();
        assert!(
            r.stuck_at.is_some() && r.copies >= STUCK_COPIES,
            "{:?} {}",
            r.stuck_at,
            r.copies
        );
        let g = crate::inference::sampling::testbed::Gaussian::narrow();
        let r = run_nested(&g, &o, None).unwrap();
        assert!(
            r.stuck_at.is_none() && r.copies == 0,
            "{:?} {}",
            r.stuck_at,
            r.copies
        );
        assert!(r.mobility > MIN_MOBILITY, "mobility {}", r.mobility);
    }

    /// Slice moves on a ridge 1e-8 of the box wide with correlations 0.99999 (condition number
    /// ~5e5 on top of the width): the evidence within 3 quoted errors of the exact one, every
    /// replacement moved, mobility above [`MIN_MOBILITY`]. A random walk of 5 steps per point
    /// (the same order of evaluations) measured 2.6-7.5 nats high there (5-10 errors), without
    /// a copy to flag it (session 7's mobility study).
    #[test]
    fn slice_moves_hold_a_thin_degenerate_ridge() {
        use crate::inference::sampling::testbed::{Gaussian, Known};
        let g =
            Gaussian::equicorrelated(vec![0.3, 0.4, 0.5, 0.6, 0.7], &[1e-8; 5], 0.99999, 0.0, 1.0);
        for seed in [1, 2] {
            let o = NestedOptions {
                live_points: 200,
                seed,
                ..Default::default()
            };
            let r = run_nested(&g, &o, None).unwrap();
            let dev = (r.ln_z - g.ln_z()) / r.ln_z_err;
            assert!(
                dev.abs() < 3.0 && r.copies == 0 && r.mobility > MIN_MOBILITY && r.converged,
                "seed {seed}: ln Z {} vs {} ({dev:.1} errors), copies {}, mobility {:.2}",
                r.ln_z,
                g.ln_z(),
                r.copies,
                r.mobility
            );
        }
    }
}
