//! Importance sampling from the Laplace approximation, with Pareto-smoothed weights and
//! their k-hat diagnostic (issue 32.1).
//!
//! The posterior of a well-measured inspiral is close to Gaussian about the joint fit's
//! optimum, with the fit's covariance (the inverse Fisher matrix with the priors' pulls):
//! extremely narrow inside its prior and strongly correlated (|corr(kappa, eps)| ~ 0.99), the
//! shapes a random-walk sampler struggles with and a proposal built from the curvature fits
//! by construction. The proposal is a multivariate Student-t (`nu` = [`DOF`] degrees of
//! freedom, heavier tails than the Gaussian so that the weights stay bounded where the
//! posterior's tails are heavier than the Laplace estimate), centred on the optimum with the
//! covariance widened by [`WIDEN`]^2, drawn in the target's own (natural) parameters.
//! Each draw `x_i` gets the log weight `ln w_i = ln L(x_i) + ln pi(x_i) - ln q(x_i)`; then
//!
//! - `Z = mean(w)`, its error by the delta method, `sd(w) / (sqrt(N) mean(w))` (relative);
//! - the effective sample size `(sum w)^2 / sum w^2` (Kish);
//! - the weights' upper tail is fitted by a generalised Pareto distribution (Zhang &
//!   Stephens 2009, the estimator PSIS uses, with its weak prior on k) over the largest
//!   `min(N / 5, 3 sqrt(N))` weights, and replaced by the fitted distribution's quantiles
//!   (Vehtari, Simpson, Gelman, Yao & Gabry 2024, "Pareto smoothed importance sampling",
//!   JMLR 25). Its shape k-hat says whether the estimates stand: below
//!   `min(1 - 1 / log10 N, 0.7)` the importance-sampling estimates converge at their
//!   nominal rate; above it the variance of the weights is effectively infinite and the
//!   result is not to be trusted (the run says so and is not `converged`).
//!
//! The same is done for the vacuum-only model on its own fit, which makes the Bayes factor.
//! The equal-weight posterior rows are a systematic resample of the draws by the smoothed
//! weights (as many rows as the effective sample size). Every draw's likelihood is evaluated
//! in parallel, collected in draw order, from per-draw random streams (ChaCha8 seeded by the
//! run's seed and the draw's index): the same bits whatever the thread count.
//!
//! Written here: no crate does PSIS in Rust, and the estimator is fifty lines.

use crate::inference::sampling::{Evidence, Posterior, Problem, Run, Sampler, Settings, Tick};
use crate::inference::stats::linalg::cholesky_lower;
use crate::inference::stats::rng::{splitmix64, standard_normal};
use crate::inference::stats::special::{ln_gamma, log_sum_exp};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// Degrees of freedom of the Student-t proposal.
pub const DOF: f64 = 5.0;
/// The proposal's covariance is the fit's times this squared.
pub const WIDEN: f64 = 1.2;
/// Smallest effective sample size (Kish) at which a run stands: its 5% and 95% quantiles then
/// carry ~1% of probability of noise. On the paper's injection 4,000 draws gave an ESS of 386
/// with a k-hat of -0.67 from the tail fit and 90% intervals 25% narrower than the
/// ensemble's; 20,000 draws gave 2,167 and k-hat 0.68 (the weights' tail is heavy: the
/// posterior is a curved valley the Laplace ellipsoid does not follow), and intervals within
/// 10% of the ensemble's. A small ESS is the cheaper sign, so both are asked.
pub const MIN_ESS: f64 = 1000.0;
/// Largest k-hat at which the estimates stand (Vehtari et al. 2024; the sample-size rule
/// `1 - 1 / log10 N` is tighter below N = 2,154).
pub const K_HAT_MAX: f64 = 0.7;

/// Importance sampling (this module).
pub struct Importance;

/// One model's weighted draws, summarised.
#[derive(Clone, Debug, Serialize)]
pub struct Weights {
    pub draws: usize,
    /// Draws inside the prior's support with a finite likelihood.
    pub finite: usize,
    pub ln_z: f64,
    pub ln_z_err: f64,
    /// Kish's effective sample size of the raw weights, and as a fraction of the draws.
    pub ess: f64,
    pub ess_fraction: f64,
    /// The Pareto shape of the weights' upper tail.
    pub k_hat: f64,
    /// The k-hat bound the run is held to at this many draws.
    pub k_hat_max: f64,
    pub passed: bool,
}

/// The run's diagnostics: the drag model's weights and the vacuum model's.
#[derive(Clone, Debug, Serialize)]
pub struct Diagnostics {
    pub drag: Weights,
    pub vacuum: Option<Weights>,
    pub proposal: String,
}

impl std::fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let line = |f: &mut std::fmt::Formatter<'_>, what: &str, w: &Weights| {
            writeln!(
                f,
                "importance ({what}): {} draws ({} finite), ESS {:.0} ({:.1}%, at least {MIN_ESS} asked), k-hat {:.3} (bound {:.3}): {}, ln Z {:.4} +- {:.4}",
                w.draws,
                w.finite,
                w.ess,
                100.0 * w.ess_fraction,
                w.k_hat,
                w.k_hat_max,
                if w.passed { "passed" } else { "FAILED" },
                w.ln_z,
                w.ln_z_err
            )
        };
        writeln!(f, "proposal: {}", self.proposal)?;
        line(f, "drag", &self.drag)?;
        if let Some(v) = &self.vacuum {
            line(f, "vacuum", v)?;
        }
        Ok(())
    }
}

/// A Student-t proposal: centre, Cholesky factor of the scale matrix, degrees of freedom.
pub struct StudentT {
    mu: Vec<f64>,
    l: Vec<Vec<f64>>,
    ln_norm: f64,
    nu: f64,
}

impl StudentT {
    /// `None` where the covariance is not positive definite.
    pub fn new(mu: &[f64], cov: &[Vec<f64>], widen: f64, nu: f64) -> Option<StudentT> {
        let d = mu.len();
        let l = cholesky_lower(cov, widen)?;
        let ln_det: f64 = (0..d).map(|i| 2.0 * l[i][i].ln()).sum();
        let df = d as f64;
        let ln_norm = ln_gamma(0.5 * (nu + df))
            - ln_gamma(0.5 * nu)
            - 0.5 * df * (nu * std::f64::consts::PI).ln()
            - 0.5 * ln_det;
        Some(StudentT {
            mu: mu.to_vec(),
            l,
            ln_norm,
            nu,
        })
    }

    /// A draw and its log density.
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> (Vec<f64>, f64) {
        let d = self.mu.len();
        let z: Vec<f64> = (0..d).map(|_| standard_normal(rng)).collect();
        // chi^2_nu as a sum of nu squared normals ([`DOF`] is an integer)
        let chi2: f64 = (0..self.nu as usize)
            .map(|_| {
                let g = standard_normal(rng);
                g * g
            })
            .sum();
        let s = (self.nu / chi2).sqrt();
        let x: Vec<f64> = (0..d)
            .map(|i| self.mu[i] + s * (0..=i).map(|k| self.l[i][k] * z[k]).sum::<f64>())
            .collect();
        let ln_q = self.ln_pdf(&x);
        (x, ln_q)
    }

    /// The log density at `x`.
    pub fn ln_pdf(&self, x: &[f64]) -> f64 {
        let d = self.mu.len();
        // solve L y = x - mu
        let mut y = vec![0.0; d];
        for i in 0..d {
            let mut s = x[i] - self.mu[i];
            for k in 0..i {
                s -= self.l[i][k] * y[k];
            }
            y[i] = s / self.l[i][i];
        }
        let m: f64 = y.iter().map(|v| v * v).sum();
        self.ln_norm - 0.5 * (self.nu + d as f64) * (m / self.nu).ln_1p()
    }
}

/// The generalised Pareto fit of exceedances `x` (ascending, > 0) by Zhang & Stephens'
/// empirical-Bayes estimator with PSIS's weak prior on k (Vehtari et al. 2024, appendix):
/// `(k, sigma)`.
pub fn gpd_fit(x: &[f64]) -> (f64, f64) {
    let n = x.len();
    if n < 5 {
        return (f64::INFINITY, f64::NAN);
    }
    let m = 30 + (n as f64).sqrt() as usize;
    let x_max = x[n - 1];
    let q1 = x[((n as f64 / 4.0 + 0.5) as usize)
        .saturating_sub(1)
        .min(n - 1)];
    let b: Vec<f64> = (1..=m)
        .map(|j| 1.0 / x_max + (1.0 - (m as f64 / (j as f64 - 0.5)).sqrt()) / (3.0 * q1))
        .collect();
    let k_of = |bj: f64| x.iter().map(|&xi| (-bj * xi).ln_1p()).sum::<f64>() / n as f64;
    let ks: Vec<f64> = b.iter().map(|&bj| k_of(bj)).collect();
    let len: Vec<f64> = b
        .iter()
        .zip(&ks)
        .map(|(&bj, &kj)| n as f64 * ((-bj / kj).ln() - kj - 1.0))
        .collect();
    let w: Vec<f64> = len
        .iter()
        .map(|li| 1.0 / len.iter().map(|lj| (lj - li).exp()).sum::<f64>())
        .collect();
    let (mut b_post, mut wsum) = (0.0, 0.0);
    for (bj, wj) in b.iter().zip(&w) {
        if wj.is_finite() && *wj >= 10.0 * f64::EPSILON {
            b_post += bj * wj;
            wsum += wj;
        }
    }
    if !(wsum > 0.0) {
        return (f64::INFINITY, f64::NAN);
    }
    b_post /= wsum;
    let k = k_of(b_post);
    let sigma = -k / b_post;
    // the weak prior: k shrunk towards 0.5 with the weight of 10 observations (mean(log1p(-b
    // x)) is already the usual shape, positive for a heavy tail)
    let k = (n as f64 * k + 10.0 * 0.5) / (n as f64 + 10.0);
    (k, sigma)
}

/// The generalised Pareto quantile at `p` for shape `k`, scale `sigma`.
fn gpd_quantile(p: f64, k: f64, sigma: f64) -> f64 {
    if k.abs() < 1e-12 {
        -sigma * (-p).ln_1p()
    } else {
        sigma * ((-k * (-p).ln_1p()).exp_m1()) / k
    }
}

/// Pareto-smoothed log weights (normalised to log-sum 0) and k-hat.
pub fn psis(ln_w: &[f64]) -> (Vec<f64>, f64) {
    let n = ln_w.len();
    let max = ln_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut x: Vec<f64> = ln_w.iter().map(|v| v - max).collect();
    let finite: Vec<usize> = (0..n).filter(|&i| x[i].is_finite()).collect();
    let nf = finite.len();
    let tail = ((0.2 * nf as f64).min(3.0 * (nf as f64).sqrt())).ceil() as usize;
    let mut k_hat = f64::INFINITY;
    if tail >= 5 && nf > tail + 1 {
        let mut order = finite.clone();
        order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
        let cutoff = x[order[nf - tail - 1]];
        let ecut = cutoff.exp();
        let tail_idx = &order[nf - tail..];
        let exc: Vec<f64> = tail_idx.iter().map(|&i| x[i].exp() - ecut).collect();
        let (k, sigma) = gpd_fit(&exc);
        k_hat = k;
        if k.is_finite() && sigma.is_finite() {
            for (j, &i) in tail_idx.iter().enumerate() {
                let p = (j as f64 + 0.5) / tail as f64;
                x[i] = (gpd_quantile(p, k, sigma) + ecut).ln().min(0.0);
            }
        }
    }
    let lse = log_sum_exp(&x);
    for v in &mut x {
        *v -= lse;
    }
    (x, k_hat)
}

/// The estimates from log weights (`-inf`: outside the prior or a failed model): `ln Z` and
/// its error, Kish's ESS, PSIS k-hat, and whether they pass.
pub fn summarize(lws: &[f64]) -> Weights {
    let draws = lws.len();
    let finite = lws.iter().filter(|v| v.is_finite()).count();
    let n = draws as f64;
    let lse = log_sum_exp(lws);
    let ln_z = lse - n.ln();
    // relative error of mean(w): sd(w) / (sqrt(N) mean(w)), from normalised weights
    let wn: Vec<f64> = lws.iter().map(|v| (v - lse).exp()).collect();
    let sum_sq: f64 = wn.iter().map(|w| w * w).sum();
    let ess = if sum_sq > 0.0 { 1.0 / sum_sq } else { 0.0 };
    let rel_var = (n * sum_sq - 1.0).max(0.0) / (n - 1.0).max(1.0);
    let ln_z_err = rel_var.sqrt();
    let (_, k_hat) = psis(lws);
    let k_hat_max = K_HAT_MAX.min(1.0 - 1.0 / n.log10());
    let w = Weights {
        draws,
        finite,
        ln_z,
        ln_z_err,
        ess,
        ess_fraction: ess / n,
        k_hat,
        k_hat_max,
        passed: k_hat < k_hat_max && finite > 0 && ess >= MIN_ESS.min(0.25 * n),
    };
    w
}

/// An equal-weight resample (systematic, `rows` rows) of draws by their Pareto-smoothed log
/// weights.
pub fn resample(
    names: &[String],
    xs: &[Vec<f64>],
    lls: &[f64],
    lps: &[f64],
    lws: &[f64],
    rows: usize,
    seed: u64,
) -> Posterior {
    let (sw, _) = psis(lws);
    let w: Vec<f64> = sw.iter().map(|v| v.exp()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ 0x1b5));
    let mut post = Posterior {
        names: names.to_vec(),
        ..Default::default()
    };
    for i in systematic(&w, rows.clamp(1, xs.len()), rng.random::<f64>()) {
        post.samples.push(xs[i].clone());
        post.ln_likelihood.push(lls[i]);
        post.ln_prior.push(lps[i]);
    }
    post
}

/// Systematic resampling: the indices of `rows` draws by the normalised weights `w`, from
/// one uniform `u` in [0, 1) (the points `u / rows + r / rows`, r = 0 .. rows - 1, located
/// in the weights' cumulative sum).
pub fn systematic(w: &[f64], rows: usize, u: f64) -> Vec<usize> {
    let mut out = Vec::with_capacity(rows);
    let (mut cum, mut i) = (w[0], 0usize);
    for r in 0..rows {
        let at = u / rows as f64 + r as f64 / rows as f64;
        while cum < at && i + 1 < w.len() {
            i += 1;
            cum += w[i];
        }
        out.push(i);
    }
    out
}

/// Draws from `q`, their log weights under `target`, the estimates: the draws, their
/// log-likelihoods, log-priors and log weights, and the summary.
#[allow(clippy::type_complexity)]
pub fn weigh(
    target: &dyn crate::inference::sampling::Target,
    q: &StudentT,
    draws: usize,
    seed: u64,
) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>, Vec<f64>, Weights) {
    let rows: Vec<(Vec<f64>, f64, f64, f64)> = (0..draws)
        .into_par_iter()
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ splitmix64(i as u64 + 1)));
            let (x, ln_q) = q.draw(&mut rng);
            let lp = target.ln_prior(&x);
            let ll = if lp.is_finite() {
                target.ln_likelihood(&x)
            } else {
                f64::NEG_INFINITY
            };
            let lw = if lp.is_finite() && ll.is_finite() {
                ll + lp - ln_q
            } else {
                f64::NEG_INFINITY
            };
            (x, ll, lp, lw)
        })
        .collect();
    let mut xs = Vec::with_capacity(draws);
    let (mut lls, mut lps, mut lws) = (Vec::new(), Vec::new(), Vec::new());
    for (x, ll, lp, lw) in rows {
        xs.push(x);
        lls.push(ll);
        lps.push(lp);
        lws.push(lw);
    }
    let w = summarize(&lws);
    (xs, lls, lps, lws, w)
}

impl Sampler for Importance {
    type Diagnostics = Diagnostics;
    const ADVICE: &'static str = "more sampler.draws, or --sampler smc";

    fn run(
        problem: &Problem<'_>,
        settings: &Settings,
        progress: &dyn Fn(&str),
        _tick: Tick<'_>,
    ) -> Result<Run<Diagnostics>, String> {
        let draws = settings.draws.max(100);
        let cov = problem
            .covariance
            .ok_or("importance sampling needs the fit's covariance (the Fisher matrix is singular here): use the ensemble or nested sampler")?;
        let q = StudentT::new(problem.center, cov, WIDEN, DOF)
            .ok_or("importance sampling: the fit's covariance is not positive definite")?;
        progress(&format!(
            "importance sampling: {draws} draws of the drag model"
        ));
        let (xs, lls, lps, lws, dw) = weigh(problem.drag, &q, draws, settings.seed);
        let vacuum = match (problem.vacuum_center, problem.vacuum_covariance) {
            (Some(c), Some(v)) if !c.is_empty() => StudentT::new(c, v, WIDEN, DOF).map(|qv| {
                progress(&format!(
                    "importance sampling: {draws} draws of the vacuum model"
                ));
                weigh(
                    problem.vacuum,
                    &qv,
                    draws,
                    splitmix64(settings.seed ^ 0x5ac0),
                )
                .4
            }),
            _ => None,
        };
        // the equal-weight rows: a systematic resample by the smoothed weights
        let post = resample(
            problem.names,
            &xs,
            &lls,
            &lps,
            &lws,
            dw.ess.round() as usize,
            settings.seed,
        );
        let mut warnings = Vec::new();
        for (what, w) in [("drag", Some(&dw)), ("vacuum", vacuum.as_ref())] {
            if let Some(w) = w.filter(|w| !w.passed) {
                warnings.push(format!(
                    "importance sampling of the {what} model: k-hat {:.3} (bound {:.3}) and ESS {:.0} of {} draws (at least {MIN_ESS} asked): the proposal from the fit's curvature misses the posterior (a curved valley, or one piled at a prior's edge); its posterior and ln Z are not to be trusted: more sampler.draws, or the ensemble sampler",
                    w.k_hat, w.k_hat_max, w.ess, w.draws
                ));
            }
        }
        let converged = dw.passed && vacuum.as_ref().is_none_or(|v| v.passed);
        let evidence = vacuum.as_ref().map(|v| Evidence {
            ln_z: dw.ln_z,
            ln_z_err: dw.ln_z_err,
            vacuum_ln_z: v.ln_z,
            vacuum_ln_z_err: v.ln_z_err,
        });
        Ok(Run {
            posterior: post,
            diagnostics: Diagnostics {
                drag: dw,
                vacuum,
                proposal: format!(
                    "multivariate Student-t, nu = {DOF}, on the joint fit's optimum and covariance x {WIDEN}^2"
                ),
            },
            converged,
            evidence,
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// k-hat of exact Pareto draws recovers the shape: weights `U^-k` are Pareto with shape
    /// k, for k = 0.3 (finite variance) and 0.9 (infinite), 4,000 draws; the estimator's
    /// error at this tail size (~190 exceedances) is ~0.1.
    #[test]
    fn k_hat_recovers_a_pareto_tail() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for k in [0.3, 0.9] {
            let lw: Vec<f64> = (0..4000)
                .map(|_| -k * (1.0 - rng.random::<f64>()).ln())
                .collect();
            let (sw, kh) = psis(&lw);
            assert!((kh - k).abs() < 0.15, "k {k}: k-hat {kh}");
            assert!((log_sum_exp(&sw)).abs() < 1e-12);
        }
    }

    /// A correlated 2-D Gaussian likelihood (corr 0.99, the kappa-eps degeneracy's size)
    /// under a uniform box prior: Z = 2 pi sqrt(det S) / area. With the proposal from the
    /// exact covariance, ln Z is within 4 of its reported errors of the truth, k-hat passes,
    /// and the resampled rows have the posterior's mean and correlation (to 5 standard
    /// errors); with a covariance 10x too narrow per axis the weights' tail is heavy, k-hat
    /// fails and the run says so.
    #[test]
    fn a_gaussian_evidence_is_recovered_and_a_bad_proposal_flagged() {
        use crate::inference::sampling::{Problem, Settings, Target};
        struct G;
        const S: [[f64; 2]; 2] = [[1.0, 0.99 * 2.0], [0.99 * 2.0, 4.0]];
        impl Target for G {
            fn dim(&self) -> usize {
                2
            }
            fn ln_likelihood(&self, x: &[f64]) -> f64 {
                let det = S[0][0] * S[1][1] - S[0][1] * S[1][0];
                let (a, b) = (x[0] - 1.0, x[1] + 2.0);
                let m = (S[1][1] * a * a - 2.0 * S[0][1] * a * b + S[0][0] * b * b) / det;
                -0.5 * m
            }
            fn ln_prior(&self, x: &[f64]) -> f64 {
                if x.iter().all(|v| v.abs() <= 50.0) {
                    -(100.0f64 * 100.0).ln()
                } else {
                    f64::NEG_INFINITY
                }
            }
            fn from_unit(&self, u: &[f64]) -> Vec<f64> {
                u.iter().map(|v| -50.0 + 100.0 * v).collect()
            }
        }
        let det: f64 = S[0][0] * S[1][1] - S[0][1] * S[1][0];
        let want = (2.0 * std::f64::consts::PI).ln() + 0.5 * det.ln() - (1e4f64).ln();
        let names = ["a".to_string(), "b".to_string()];
        let run = |cov: Vec<Vec<f64>>| {
            let pb = Problem {
                drag: &G,
                vacuum: &G,
                gradient: None,
                names: &names,
                center: &[1.0, -2.0],
                errors: &[Some(1.0), Some(2.0)],
                supports: &[[-50.0, 50.0]; 2],
                covariance: Some(&cov),
                vacuum_center: None,
                vacuum_covariance: None,
            };
            let st = Settings {
                walkers: 0,
                max_steps: 1,
                tau_multiple: 1.0,
                ball: 0.1,
                live: 10,
                draws: 4000,
                particles: 1000,
                nested_moves: Default::default(),
                prior_reference: false,
                seed: 3,
            };
            Importance::run(&pb, &st, &|_| {}, None).unwrap()
        };
        let good = run(vec![S[0].to_vec(), S[1].to_vec()]);
        let d = &good.diagnostics.drag;
        assert!(good.converged && d.passed, "{d:?}");
        assert!(
            (d.ln_z - want).abs() < 4.0 * d.ln_z_err.max(1e-3),
            "{} vs {want} ({d:?})",
            d.ln_z
        );
        let rows = &good.posterior.samples;
        let n = rows.len() as f64;
        let mean: Vec<f64> = (0..2)
            .map(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n)
            .collect();
        assert!(
            (mean[0] - 1.0).abs() < 5.0 / n.sqrt() && (mean[1] + 2.0).abs() < 10.0 / n.sqrt(),
            "{mean:?}"
        );
        let cv = |a: usize, b: usize| {
            rows.iter()
                .map(|r| (r[a] - mean[a]) * (r[b] - mean[b]))
                .sum::<f64>()
                / n
        };
        let corr = cv(0, 1) / (cv(0, 0) * cv(1, 1)).sqrt();
        assert!((corr - 0.99).abs() < 0.01, "corr {corr}");
        let narrow = run(vec![
            vec![S[0][0] / 100.0, S[0][1] / 100.0],
            vec![S[1][0] / 100.0, S[1][1] / 100.0],
        ]);
        let dn = &narrow.diagnostics.drag;
        assert!(
            !narrow.converged && !dn.passed && dn.k_hat > dn.k_hat_max,
            "{dn:?}"
        );
        assert!(!narrow.warnings.is_empty());
        eprintln!(
            "gaussian: ln Z {:.4} +- {:.4} (truth {want:.4}), k-hat {:.3}, ESS {:.0}; narrow proposal k-hat {:.3}",
            d.ln_z, d.ln_z_err, d.k_hat, d.ess, dn.k_hat
        );
    }
}
