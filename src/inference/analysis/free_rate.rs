//! A free rate's report (SPEC 5): the recovered rate tabulated over the swept span against the
//! injection, its credible band (Laplace), its effective power law and local exponent, the
//! output-weight prior by the evidence, the model-size scan by BIC, and its gradient's cost.

use crate::error::Result;
use crate::inference::analysis::prepare::{data_fn, Prepared};
use crate::inference::config::plan::{FitPlan, Injection};
use crate::inference::model::forward::MAX_FORWARD_PARAMS;
use crate::inference::model::forward::{DataFn, Forward};
use crate::inference::model::rates::{Rate, RateModel, PAPER_KAPPA};
use crate::inference::report::fit::{Band, FreeRateReport, RateRow};
use crate::inference::solve::lm;
use crate::inference::solve::optimise::Objective;
use crate::inference::stats::linalg::{covariance_of_normal, laplace_covariance, normal_matrix};
use crate::inference::stats::special::normal_quantile;
use crate::physics::real::Dual64;
use std::time::Instant;

/// Median wall time of `f` over `n` runs (s).
pub(crate) fn median_wall(n: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[n / 2]
}

/// The rate table, audits and cost of a fitted free rate.
pub(crate) fn free_rate_report(
    plan: &FitPlan,
    prep: &Prepared,
    obj: &Objective,
    theta: &[f64],
    start: &[f64],
    floor: f64,
) -> Result<FreeRateReport> {
    let fwd = &prep.forward;
    let rate = fwd.rate;
    let data = data_fn(&prep.data);
    let ch = fwd.chain::<f64>(Some(theta))?;
    let a_end: Vec<f64> =
        ch.z.iter()
            .map(crate::physics::system::semi_major)
            .collect();
    // within the rate's own domain (outside it a free rate is held constant)
    let [d0, d1] = plan.spec.model.a_span;
    let lo = a_end.iter().copied().fold(f64::INFINITY, f64::min).max(d0);
    let hi = a_end.iter().copied().fold(0.0, f64::max).min(d1);
    // the injected circular-orbit rate: the drag's and an environment force's (a
    // line-of-sight acceleration is not a force and has none); where it is non-zero
    let inj = prep
        .injection
        .filter(|i| i.kappa > 0.0 || i.force.is_some());
    let known = prep.injection.is_some();
    let grid = |i: usize| (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / 99.0).exp();
    // relative errors are judged where the injected rate is at least 1% of its largest (a
    // disc edge's rate falls to nothing inside its radius, where a ratio means nothing)
    let inj_max = inj.map_or(0.0, |j| {
        (0..100)
            .map(|i| injected_rate(&j, grid(i)).abs())
            .fold(0.0, f64::max)
    });
    // the Laplace covariance of theta
    let np = rate.n_params();
    let (r, jac) = obj.jacobian(theta)?;
    let rss: f64 = r.iter().map(|x| x * x).sum();
    let nres = r.len();
    let (scale, scale_from) = residual_scale(plan, floor);
    let (cov, dropped) = laplace_covariance(&jac, obj.prior.as_ref().map(|p| &p.w[..]), np, scale);
    let bic = information_criterion(rss, nres, np, scale);
    let level = BAND_LEVEL;
    let z = normal_quantile(0.5 + 0.5 * level);
    let n = 100;
    let mut table = Vec::with_capacity(n);
    let (mut pmin, mut pmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut worst: Option<f64> = None;
    let mut worst_inner: Option<f64> = None;
    let mut max_paper: f64 = 0.0;
    let (mut inside, mut counted) = (0usize, 0usize);
    let mut grad = vec![0.0; np];
    for i in 0..n {
        let a = grid(i);
        let e = rate.edot_grad(theta, a, &mut grad);
        // sd of ln(-Edot): d ln(-Edot) / d theta = grad / e
        let mut var = 0.0;
        for p in 0..np {
            for q in 0..np {
                var += grad[p] / e * cov[(p, q)] * grad[q] / e;
            }
        }
        let sd = var.max(0.0).sqrt();
        let (elo, ehi) = (e * (z * sd).exp(), e * (-z * sd).exp());
        let td: Vec<Dual64> = theta.iter().map(|&x| Dual64::from(x)).collect();
        let ed = rate.edot(&td, Dual64::new(a, 1.0));
        let p_eff = -a * ed.eps / ed.re - 1.0;
        pmin = pmin.min(p_eff);
        pmax = pmax.max(p_eff);
        max_paper = max_paper.max(e.abs() / (PAPER_KAPPA * a.powi(-2)));
        let ei = match (inj, known) {
            (Some(j), _) => Some(injected_rate(&j, a)),
            (None, true) => Some(0.0),
            _ => None,
        };
        let judged = ei.is_some_and(|x| inj.is_some() && x.abs() >= 1e-2 * inj_max);
        let ratio = ei.filter(|x| *x != 0.0 && inj.is_some()).map(|x| e / x);
        let central = (10..n - 10).contains(&i);
        if let (Some(r), true) = (ratio, judged) {
            worst = Some(worst.unwrap_or(0.0).max((r - 1.0).abs()));
            if central {
                worst_inner = Some(worst_inner.unwrap_or(0.0).max((r - 1.0).abs()));
            }
        }
        if let (Some(x), true, true) = (ei, central, judged) {
            counted += 1;
            if x >= elo && x <= ehi {
                inside += 1;
            }
        }
        table.push(RateRow {
            a,
            edot: e,
            edot_injected: ei,
            ratio,
            edot_lo: elo,
            edot_hi: ehi,
        });
    }
    let band = Band {
        level,
        scale_rad: scale,
        scale_from,
        unconstrained_directions: dropped,
        covers_injection_inner: (counted > 0).then(|| inside as f64 / counted as f64),
    };
    // cost: one forward model against one gradient, at the start
    let reps = 3;
    let fwd_s = median_wall(reps, || {
        let _ = fwd.residuals::<f64>(Some(start), &data);
    });
    let grad_s = median_wall(reps, || {
        let _ = obj.ms_and_grad(start);
    });
    let jac_s = median_wall(reps, || {
        let _ = obj.jacobian(start);
    });
    let mode = if obj.adjoint {
        "adjoint".to_string()
    } else {
        format!("forward({np})")
    };
    let alt = if obj.adjoint && np <= MAX_FORWARD_PARAMS {
        let s = median_wall(reps, || {
            let _ = obj.forward_grad(start);
        });
        Some((format!("forward({np})"), s / fwd_s))
    } else if !obj.adjoint {
        let s = median_wall(reps, || {
            let _ = fwd.adjoint_ms_grad(start, &data);
        });
        Some(("adjoint".to_string(), s / fwd_s))
    } else {
        None
    };
    Ok(FreeRateReport {
        family: rate.kind().into(),
        n_params: np,
        swept_a: [lo, hi],
        a_span: plan.spec.model.a_span,
        max_abs_ratio_err: worst,
        max_abs_ratio_err_inner: worst_inner,
        p_eff_range: [pmin, pmax],
        max_rate_over_paper: max_paper,
        gradient: mode,
        forward_wall_s: fwd_s,
        gradient_wall_s: grad_s,
        gradient_cost_ratio: grad_s / fwd_s,
        alt_gradient: alt,
        jacobian_wall_s: jac_s,
        jacobian_cost_ratio: jac_s / fwd_s,
        bic,
        band,
        model_choice: None,
        evidence: None,
        table,
        table_path: None,
    })
}

/// The injection's energy rate on the circular orbit of radius `a` (code units, `|v| =
/// a^-1/2`): the drag's `-kappa a^-(p+1)` plus an environment force's `F . v` there (the
/// radial term does no work on a circle).
pub fn injected_rate(inj: &Injection, a: f64) -> f64 {
    let mut e = 0.0;
    if inj.kappa > 0.0 {
        e -= inj.kappa * a.powf(-(inj.p + 1.0));
    }
    if let Some(env) = &inj.force {
        let v = a.powf(-0.5);
        let f = env.accel(&[a, 0.0, 0.0, v]);
        e += f[1] * v;
    }
    e
}

/// The credible band's level.
pub const BAND_LEVEL: f64 = 0.9;

/// The residual scale of a free-rate fit's band and information criterion, and where it
/// comes from: the known noise sigma, else the vacuum floor (the forward model's own error
/// against the vacuum truth: on noiseless data, differences below it are not evidence).
pub fn residual_scale(plan: &FitPlan, floor: f64) -> (f64, String) {
    match plan.free_noise {
        Some(nz) => (nz.sigma, "the known noise sigma".into()),
        None => (
            floor.max(1e-300),
            "the vacuum floor: noiseless data, the model's own error as the noise".into(),
        ),
    }
}

/// The BIC of a least-squares fit at residual scale `s`: `RSS / s^2 + k ln n`.
pub fn information_criterion(rss: f64, n: usize, k: usize, s: f64) -> f64 {
    rss / (s * s) + k as f64 * (n.max(1) as f64).ln()
}

/// Effective power law `(kappa, p)` of a rate: least squares of `ln(-Edot)` on `ln a`
/// over `[a0, a1]`.
pub fn effective_power_law(rate: &Rate, theta: &[f64], a0: f64, a1: f64) -> (f64, f64) {
    let n = 64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let x = a0.ln() + (a1.ln() - a0.ln()) * i as f64 / (n - 1) as f64;
        let y = (-rate.edot(theta, x.exp())).ln();
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let nf = n as f64;
    let slope = (nf * sxy - sx * sy) / (nf * sxx - sx * sx);
    let icpt = (sy - slope * sx) / nf;
    (icpt.exp(), -slope - 1.0)
}

/// The weight prior of the plan's rate ([`Rate::prior_groups`]): the MLP's output weights
/// `N(0, tau_v^2)` and its input weights and biases `N(theta_start, model.input_prior^2)`,
/// as `w_k = s^2 / tau_k^2` against the residual scale `s`, the known noise sigma or else
/// the vacuum floor (the model's own error, the noise level of noiseless data).
pub(crate) fn weight_prior(
    plan: &FitPlan,
    fwd: &Forward,
    data: &DataFn<'_>,
    floor: f64,
    tau_v: f64,
) -> Result<Option<lm::WeightPrior>> {
    use crate::inference::model::rates::PriorGroup;
    let tau_in = plan.spec.model.input_prior;
    let groups = fwd.rate.prior_groups();
    let s = plan.free_noise.map_or(floor, |n| n.sigma).max(1e-300);
    let prec = |tau: f64| if tau > 0.0 { (s / tau).powi(2) } else { 0.0 };
    let w: Vec<f64> = groups
        .iter()
        .map(|g| match g {
            PriorGroup::Free => 0.0,
            PriorGroup::Input => prec(tau_in),
            PriorGroup::Output => prec(tau_v),
        })
        .collect();
    if w.iter().all(|&x| x == 0.0) {
        return Ok(None);
    }
    // the anchors: the seeded draw of the first start (the same for every start)
    let anchor = plan.start_theta(plan.starts[0]);
    let mean = groups
        .iter()
        .zip(&anchor)
        .map(|(g, &a)| if *g == PriorGroup::Input { a } else { 0.0 })
        .collect();
    let n_res = fwd.residuals::<f64>(None, data)?.r.len();
    Ok(Some(lm::WeightPrior { w, mean, n_res }))
}

/// Most re-fits of the evidence's fixed point on the output-weight prior.
pub const EVIDENCE_REFITS: usize = 6;

/// MacKay's fixed point for the output weights' prior precision on the fit's local
/// linear model `r(theta) ~ r0 + J (theta - theta0)` (exact for a linear model): alternate
/// the linear model's MAP `theta(alpha)` with `alpha <- gamma / sum v_j^2`, `gamma = sum_j
/// (1 - alpha Sigma_jj)`, `Sigma = s^2 (J^T J + W)^-1`, to the evidence's stationary point.
/// Returns `(alpha, gamma)`.
pub(crate) fn evidence_alpha(
    (r0, jac): (&[f64], &[Vec<f64>]),
    prior: &lm::WeightPrior,
    groups: &[crate::inference::model::rates::PriorGroup],
    theta0: &[f64],
    s: f64,
    alpha0: f64,
) -> (f64, f64) {
    use crate::inference::model::rates::PriorGroup;
    let np = theta0.len();
    let out: Vec<usize> = (0..np)
        .filter(|&k| groups[k] == PriorGroup::Output)
        .collect();
    // J^T r0
    let mut jtr = vec![0.0; np];
    for (row, r) in jac.iter().zip(r0) {
        for k in 0..np {
            jtr[k] += row[k] * r;
        }
    }
    let jtj = normal_matrix(jac, np);
    let (mut alpha, mut gamma) = (alpha0, out.len() as f64);
    for _ in 0..500 {
        let mut w = prior.w.clone();
        for &k in &out {
            w[k] = alpha * s * s;
        }
        // (J^T J + W)^-1, and the Gauss–Newton MAP of the penalised local model
        let (cov, _) = covariance_of_normal(&jtj, Some(&w), 1.0);
        let g: Vec<f64> = (0..np)
            .map(|k| {
                let m = if groups[k] == PriorGroup::Output {
                    0.0
                } else {
                    prior.mean[k]
                };
                jtr[k] + w[k] * (theta0[k] - m)
            })
            .collect();
        let th: Vec<f64> = (0..np)
            .map(|p| theta0[p] - (0..np).map(|q| cov[(p, q)] * g[q]).sum::<f64>())
            .collect();
        let v2: f64 = out.iter().map(|&k| th[k] * th[k]).sum();
        gamma = out
            .iter()
            .map(|&k| 1.0 - alpha * s * s * cov[(k, k)])
            .sum::<f64>()
            .max(0.0);
        if gamma <= 1e-9 * out.len() as f64 {
            // the data see no output weight at all (a null: the rate is ~0, and so are its
            // derivatives): the evidence is flat in alpha, which stays where it is
            break;
        }
        let next = (gamma / v2.max(1e-300)).clamp(1e-6, 1e12);
        let done = (next / alpha).ln().abs() < 1e-9;
        alpha = next;
        if done {
            break;
        }
    }
    (alpha, gamma)
}

#[cfg(test)]
mod band_tests {
    use super::*;

    /// MacKay's fixed point, alternated with the MAP solve, on a linear model (where the
    /// Laplace evidence is exact): it lands on the maximum of the analytic log evidence
    /// `ln Z(alpha) = (k/2) ln alpha - (1/2) ln det A - E(theta_MAP)`, `A = J^T J / s^2 +
    /// alpha M`, found independently by golden section (to 1e-5 in ln alpha).
    #[test]
    fn evidence_fixed_point_maximises_the_linear_evidence() {
        use crate::inference::model::rates::PriorGroup;
        use nalgebra::{DMatrix, DVector};
        let (n, s) = (40usize, 0.3);
        // an intercept (free) and 4 shrunk weights on a polynomial basis, data from a
        // smooth function plus a fixed pseudo-noise
        let xs: Vec<f64> = (0..n)
            .map(|i| -1.0 + 2.0 * i as f64 / (n - 1) as f64)
            .collect();
        let jac: Vec<Vec<f64>> = xs
            .iter()
            .map(|&x| vec![1.0, x, x * x, x * x * x, (3.0 * x).sin()])
            .collect();
        let y: Vec<f64> = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| 0.5 + 0.8 * x - 0.3 * x * x + s * ((i as f64 * 2.7).sin()))
            .collect();
        let groups = [
            PriorGroup::Free,
            PriorGroup::Output,
            PriorGroup::Output,
            PriorGroup::Output,
            PriorGroup::Output,
        ];
        let np = 5;
        let xm = DMatrix::from_fn(n, np, |i, j| jac[i][j]);
        let yv = DVector::from_vec(y.clone());
        let mask = DMatrix::from_fn(np, np, |i, j| {
            if i == j && groups[i] == PriorGroup::Output {
                1.0
            } else {
                0.0
            }
        });
        let a_of = |alpha: f64| xm.transpose() * &xm / (s * s) + &mask * alpha;
        let map = |alpha: f64| -> Vec<f64> {
            let a = a_of(alpha);
            let t = a
                .cholesky()
                .unwrap()
                .solve(&(xm.transpose() * &yv / (s * s)));
            t.iter().copied().collect()
        };
        let log_z = |la: f64| {
            let alpha = la.exp();
            let th = map(alpha);
            let r = &xm * DVector::from_vec(th.clone()) - &yv;
            let e = 0.5 * r.norm_squared() / (s * s)
                + 0.5 * alpha * (1..np).map(|k| th[k] * th[k]).sum::<f64>();
            2.0 * alpha.ln() - 0.5 * a_of(alpha).determinant().ln() - e
        };
        // golden section on ln alpha
        let (mut lo, mut hi) = (-12.0f64, 12.0f64);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        while hi - lo > 1e-6 {
            let (c, d) = (hi - g * (hi - lo), lo + g * (hi - lo));
            if log_z(c) > log_z(d) {
                hi = d;
            } else {
                lo = c;
            }
        }
        let best = 0.5 * (lo + hi);
        // the fixed point on the local linear model, from the MAP at alpha = 1 (the model
        // is linear: one call reaches the evidence's maximum)
        let th = map(1.0);
        let r0: Vec<f64> = (&xm * DVector::from_vec(th.clone()) - &yv)
            .iter()
            .copied()
            .collect();
        let prior = lm::WeightPrior {
            w: groups
                .iter()
                .map(|g| if *g == PriorGroup::Output { s * s } else { 0.0 })
                .collect(),
            mean: vec![0.0; np],
            n_res: n,
        };
        let (alpha, gamma) = evidence_alpha((&r0, &jac), &prior, &groups, &th, s, 1.0);
        assert!(gamma > 0.0 && gamma < 4.0, "gamma {gamma}");
        assert!(
            (alpha.ln() - best).abs() < 1e-5,
            "fixed point ln alpha {} against the evidence's maximum {best}",
            alpha.ln()
        );
    }
}
