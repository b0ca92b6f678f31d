//! The statistics layer's properties, checked against known values, analytic evidences and
//! exact identities (issue 29): each test names the property it checks and where its
//! expected numbers and tolerances come from. Fast (each well under 2 s in release).
//!
//! Known values computed independently in Python (`math` only):
//! - the exact ACF `rho^k` of an AR(1) process integrated with Sokal's window (c = 5):
//!   `tau = 1 + 2 sum_{k<=M} rho^k`, the first `M >= 5 tau(M)`: rho = 0.9 gives M = 95,
//!   tau = 18.99919032467954; rho = 0.5 gives M = 15, tau = 2.99993896484375;
//! - `-2 ln erfc(z / sqrt 2)` = 11.829158081900808 (z = 3), 28.743702426857556 (z = 5);
//! - `G Msun / c^3 = 1.32712440018e20 / 299792458^3 s = 4.92549094830932e-6 s` (IAU
//!   heliocentric gravitational constant, the SI speed of light).

use sinfonia::inference::analysis::forecast::{lr_threshold, UnitForecast, ZS};
use sinfonia::inference::data::noise::white::White;
use sinfonia::inference::model::forward::{law_with, Entry, Forward};
use sinfonia::inference::model::likelihood::{Joint, Param, Samples};
use sinfonia::inference::model::priors::Prior;
use sinfonia::inference::model::rates::Rate;
use sinfonia::inference::report::bilby;
use sinfonia::inference::sampling::autocorr::{
    autocorr_function, integrate_with_window, integrated_time, integrated_time_ensemble,
};
use sinfonia::inference::sampling::ensemble::{gaussian_ball, run_ensemble, EnsembleOptions};
use sinfonia::inference::sampling::nested::{run_nested, Nested, NestedOptions};
use sinfonia::inference::sampling::posterior::{laplace, JointTarget};
use sinfonia::inference::sampling::{Problem, Sampler, Settings, Target};
use sinfonia::inference::solve::joint;
use sinfonia::inference::stats::pp::{ks_pvalue, ks_statistic};
use sinfonia::inference::stats::rng::{standard_normal, standard_normals};
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::j2::J2;
use sinfonia::maps::VacuumArm;
use sinfonia::physics::system::System;
use sinfonia::physics::units::{Physical, T_SUN_S};
use std::f64::consts::PI;

/// A 2-D Gaussian likelihood (normalised: it integrates to 1) of means `m`, sds `s` and
/// correlation `rho`, under the uniform prior `[lo, hi]^2`; the box is >= 10 sds from the
/// means, so `Z = 1 / V` to 1e-20.
struct Gauss2 {
    m: [f64; 2],
    s: [f64; 2],
    rho: f64,
    lo: f64,
    hi: f64,
}

impl Gauss2 {
    fn ln_z(&self) -> f64 {
        -2.0 * (self.hi - self.lo).ln()
    }
    /// The information `H = KL(posterior || prior) = ln V - ln(2 pi e) - ln det(Sigma) / 2`
    /// (the posterior is the normalised Gaussian itself).
    fn information(&self) -> f64 {
        let ln_det = 2.0 * (self.s[0] * self.s[1]).ln() + (1.0 - self.rho * self.rho).ln();
        2.0 * (self.hi - self.lo).ln() - (2.0 * PI * std::f64::consts::E).ln() - 0.5 * ln_det
    }
}

impl Target for Gauss2 {
    fn dim(&self) -> usize {
        2
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        let a = (x[0] - self.m[0]) / self.s[0];
        let b = (x[1] - self.m[1]) / self.s[1];
        let r2 = 1.0 - self.rho * self.rho;
        -(a * a - 2.0 * self.rho * a * b + b * b) / (2.0 * r2)
            - (2.0 * PI * self.s[0] * self.s[1] * r2.sqrt()).ln()
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        if x.iter().all(|v| (self.lo..=self.hi).contains(v)) {
            self.ln_z()
        } else {
            f64::NEG_INFINITY
        }
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .map(|u| self.lo + (self.hi - self.lo) * u)
            .collect()
    }
}

fn g2() -> Gauss2 {
    Gauss2 {
        m: [1.0, -2.0],
        s: [1.0, 2.0],
        rho: 0.8,
        lo: -30.0,
        hi: 30.0,
    }
}

// ---------------------------------------------------------------------------------------
// KS statistic

/// `D = max_i max(i/n - x_(i), x_(i) - (i-1)/n)` worked by hand on two samples of four:
/// one where `D+` (the ECDF above the CDF) is largest, one where `D-` is; and a grid moved
/// up by 0.2 (`D-` = 0.2 + 0.8 x 0.5/n at the first point) whose p-value is tiny.
#[test]
fn ks_statistic_is_two_sided() {
    // D+ = max(.15, .10, .30, .10) = .30; D- = max(.10, .15, -.05, .15) = .15
    assert!((ks_statistic(&[0.9, 0.1, 0.45, 0.4]) - 0.30).abs() < 1e-15);
    // D+ = max(-.05, -.10, .05, .05) = .05; D- = max(.30, .35, .20, .20) = .35
    assert!((ks_statistic(&[0.3, 0.6, 0.7, 0.95]) - 0.35).abs() < 1e-15);
    let n = 100;
    let up: Vec<f64> = (0..n)
        .map(|i| 0.2 + 0.8 * (i as f64 + 0.5) / n as f64)
        .collect();
    assert!((ks_statistic(&up) - 0.204).abs() < 1e-12);
    assert!(ks_pvalue(ks_statistic(&up), n) < 1e-3);
}

// ---------------------------------------------------------------------------------------
// autocorrelation

/// Sokal's window on the exact AR(1) ACF `rho^k` (known values in the module doc: window
/// and tau exactly, to rounding).
#[test]
fn tau_of_the_exact_ar1_acf_and_its_window() {
    for (rho, window, tau) in [(0.9, 95, 18.99919032467954), (0.5, 15, 2.99993896484375)] {
        let acf: Vec<f64> = (0..2000).map(|k| f64::powi(rho, k)).collect();
        let t = integrate_with_window(&acf, 5.0);
        assert!(t.windowed);
        assert_eq!(t.window, window, "rho {rho}");
        assert!((t.tau - tau).abs() < 1e-12, "rho {rho}: tau {}", t.tau);
    }
}

/// The documented estimator: `integrated_time` is Sokal's window with c = 5 on the series'
/// own ACF; the ensemble's of identical walkers is the one walker's (the walkers' ACFs are
/// averaged: mean of equal functions); of two walkers the mean of their ACFs.
#[test]
fn tau_estimators_are_the_documented_ones() {
    let z = standard_normals(21, 20_000);
    let mut x = vec![0.0; z.len()];
    let rho: f64 = 0.8;
    let s = (1.0 - rho * rho).sqrt();
    for i in 1..z.len() {
        x[i] = rho * x[i - 1] + s * z[i];
    }
    let one = integrated_time(&x);
    let by_hand = integrate_with_window(&autocorr_function(&x), 5.0);
    assert_eq!(one.window, by_hand.window);
    assert!((one.tau - by_hand.tau).abs() < 1e-12);
    let same = integrated_time_ensemble(&[x.clone(), x.clone(), x.clone(), x.clone()]);
    assert_eq!(same.window, one.window);
    assert!(
        (same.tau - one.tau).abs() < 1e-9,
        "{} vs {}",
        same.tau,
        one.tau
    );
    let y: Vec<f64> = x.iter().rev().copied().collect();
    let w = [x[..10_000].to_vec(), y[..10_000].to_vec()];
    let (a, b) = (autocorr_function(&w[0]), autocorr_function(&w[1]));
    let mean: Vec<f64> = a.iter().zip(&b).map(|(p, q)| 0.5 * (p + q)).collect();
    let want = integrate_with_window(&mean, 5.0);
    let got = integrated_time_ensemble(&w);
    assert_eq!(got.window, want.window);
    assert!((got.tau - want.tau).abs() < 1e-12);
}

// ---------------------------------------------------------------------------------------
// ensemble sampler

/// The stretch move on a correlated 2-D Gaussian (rho 0.8, sds 1 and 2): the stationary
/// law's means and variances within 4 Monte-Carlo standard errors (mean: sqrt(S_ii /
/// ESS_i); variance: S_ii sqrt(2 / (ESS_i / 2)), half the ESS for a second moment, as in
/// tests/samplers.rs); the stop rule and the ESS are the documented identities: converged
/// means `n - burn >= 50 max tau`, `ESS_i = W (n - burn) / tau_i`.
#[test]
fn ensemble_samples_the_gaussian_and_reports_its_own_rule() {
    let t = g2();
    let opts = EnsembleOptions {
        walkers: 16,
        max_steps: 20_000,
        min_tau_multiple: 50.0,
        check_every: 200,
        seed: 17,
        a: 2.0,
    };
    let start = gaussian_ball(&t.m, &[0.1, 0.1], opts.walkers, 5);
    let r = run_ensemble(&t, &start, &opts, None).unwrap();
    assert!(r.converged);
    let kept = r.n_steps - r.burn;
    let tmax = r.tau.iter().copied().fold(0.0, f64::max);
    assert!(kept as f64 >= 50.0 * tmax, "{kept} steps vs tau {tmax}");
    assert!(((kept as f64 / tmax) - r.chain_in_tau).abs() < 1e-12);
    for i in 0..2 {
        let want = (opts.walkers * kept) as f64 / r.tau[i];
        assert!((r.ess[i] - want).abs() < 1e-9 * want, "ESS {i}");
    }
    let post = r.posterior(r.burn, 1, &["a", "b"]);
    let n = post.samples.len() as f64;
    for i in 0..2 {
        let m = post.samples.iter().map(|s| s[i]).sum::<f64>() / n;
        let v = post.samples.iter().map(|s| (s[i] - m).powi(2)).sum::<f64>() / (n - 1.0);
        let var = t.s[i] * t.s[i];
        let se_m = (var / r.ess[i]).sqrt();
        let se_v = var * (2.0 / (r.ess[i] / 2.0)).sqrt();
        assert!((m - t.m[i]).abs() < 4.0 * se_m, "mean {i}: {m} (se {se_m})");
        assert!(
            (v - var).abs() < 4.0 * se_v,
            "var {i}: {v} vs {var} (se {se_v})"
        );
    }
}

/// The stop rule read often (check_every = 10, burn ~ 2 tau ~ 55 steps): the run stops at
/// the first check where the kept chain, `n - burn`, reaches 50 max tau and every tau is
/// stable to 1% since the previous check, so the rule holds at the end and the chain is a few
/// check intervals longer than the length rule alone needed.
/// (With checks every 200 steps the stop can lie up to 199 steps past the first step the
/// rule allows, which hides a rule that counts the burn-in as chain.) A rule that counts the
/// burn-in stops where `n >= 50 tau` but `n - burn < 50 tau`. Measured: 1435 steps, burn
/// 55, max tau 27.5 at check_every = 1 (seed 3).
#[test]
fn ensemble_stops_at_the_first_check_its_rule_allows() {
    let t = g2();
    let opts = EnsembleOptions {
        walkers: 16,
        max_steps: 5_000,
        min_tau_multiple: 50.0,
        check_every: 10,
        seed: 3,
        a: 2.0,
    };
    let start = gaussian_ball(&t.m, &[0.1, 0.1], opts.walkers, 9);
    let r = run_ensemble(&t, &start, &opts, None).unwrap();
    assert!(r.converged);
    let kept = (r.n_steps - r.burn) as f64;
    let tmax = r.tau.iter().copied().fold(0.0, f64::max);
    assert!(
        kept >= 50.0 * tmax,
        "{kept} kept steps vs 50 tau = {}",
        50.0 * tmax
    );
    // a few check intervals (10 steps each): the length rule, then every tau stable to 1%
    // between two checks (measured: kept - 50 tau = 16.2 steps with the length rule alone,
    // 31.9 with the stability test)
    assert!(
        kept < 50.0 * tmax + 60.0,
        "{kept} kept steps vs 50 tau = {}",
        50.0 * tmax
    );
}

/// A run far shorter than its autocorrelation time is never called converged: 5 steps
/// checked at every step with a 20-tau target once read tau = 0.125 and stopped "converged"
/// (issue 29's fuzzing). The rule floors tau at one step and asks every tau to be stable to
/// 1% between checks, so here it runs on until the chain really is 20 of its (long-run) tau
/// long. Long-run max tau of this target: 27.5 steps (the test above, seed 3).
#[test]
fn a_short_chain_is_not_called_converged() {
    let t = g2();
    let short = EnsembleOptions {
        walkers: 16,
        max_steps: 5,
        min_tau_multiple: 20.0,
        check_every: 1,
        seed: 3,
        a: 2.0,
    };
    let start = gaussian_ball(&t.m, &[0.1, 0.1], short.walkers, 9);
    let r = run_ensemble(&t, &start, &short, None).unwrap();
    assert!(!r.converged, "5 steps called converged: tau {:?}", r.tau);
    let long = EnsembleOptions {
        max_steps: 20_000,
        ..short
    };
    let r = run_ensemble(&t, &start, &long, None).unwrap();
    assert!(r.converged);
    let tmax = r.tau.iter().copied().fold(0.0, f64::max);
    // the stop happens where tau is no longer underestimated: within 30% of the long-run
    // 27.5 (a tau estimate from a 20-tau chain has a relative error of about 25%)
    assert!(
        (tmax - 27.5).abs() < 0.3 * 27.5,
        "stopped after {} steps with max tau {tmax}",
        r.n_steps
    );
    assert!((r.n_steps - r.burn) as f64 >= 20.0 * tmax);
}

// ---------------------------------------------------------------------------------------
// nested sampling

fn nested_run(live: usize, seed: u64) -> sinfonia::inference::sampling::nested::NestedResult {
    let opts = NestedOptions {
        live_points: live,
        seed,
        ..Default::default()
    };
    run_nested(&g2(), &opts, None).unwrap()
}

/// Nested sampling on the 2-D Gaussian: ln Z within 3 reported errors of the analytic
/// `-ln V`; the error is `sqrt(H / n)` (identity); H itself within 3 of those errors of the
/// Gaussian's analytic information plus 0.1 nat (the run's estimate of H scatters by about
/// `sqrt(H / n)` too); the stop rule: the live points, added at the end, hold less than
/// `1 - exp(-dlogz)` of Z (since `ln(Z + L_max X) - ln Z < dlogz` at the stop and their mean
/// likelihood is at most `L_max`).
#[test]
fn nested_evidence_error_information_and_stop_rule() {
    let t = g2();
    let n = 300;
    let r = nested_run(n, 4);
    assert!(r.converged);
    assert!(
        (r.ln_z - t.ln_z()).abs() < 3.0 * r.ln_z_err,
        "ln Z {} +- {} vs {}",
        r.ln_z,
        r.ln_z_err,
        t.ln_z()
    );
    assert!((r.ln_z_err * r.ln_z_err * n as f64 - r.information).abs() < 1e-12 * r.information);
    assert!(
        (r.information - t.information()).abs() < 3.0 * r.ln_z_err + 0.1,
        "H {} vs {}",
        r.information,
        t.information()
    );
    let live = n - 1;
    let total = r.ln_weight.len();
    assert_eq!(total, r.iterations + live);
    let live_mass: f64 = r.ln_weight[total - live..].iter().map(|w| w.exp()).sum();
    assert!(live_mass < 1.0 - (-0.1f64).exp(), "live mass {live_mass}");
}

/// The registry's nested run: the vacuum model's run is independent of the drag model's
/// (its own stream): with both the same target, two runs give different ln Z whose
/// difference lies within 3 of the quoted Bayes-factor errors of 0.
#[test]
fn nested_runs_of_the_two_models_are_independent() {
    let t = g2();
    let names = vec!["a".to_string(), "b".to_string()];
    let pb = Problem {
        drag: &t,
        vacuum: &t,
        gradient: None,
        names: &names,
        center: &t.m,
        errors: &[Some(1.0), Some(2.0)],
        supports: &[[-30.0, 30.0]; 2],
        covariance: None,
        vacuum_center: None,
        vacuum_covariance: None,
    };
    let sm = Settings {
        walkers: 0,
        max_steps: 0,
        tau_multiple: 0.0,
        ball: 0.0,
        live: 150,
        draws: 4000,
        particles: 1000,
        nested_moves: Default::default(),
        prior_reference: false,
        seed: 8,
    };
    let r = Nested::run(&pb, &sm, &|_| {}, None).unwrap();
    let e = r.evidence.unwrap();
    assert_ne!(
        e.ln_z.to_bits(),
        e.vacuum_ln_z.to_bits(),
        "the two runs share a stream"
    );
    let (bf, err) = e.ln_bayes_factor();
    assert!(bf.abs() < 3.0 * err, "ln B {bf} +- {err} for equal models");
}

// ---------------------------------------------------------------------------------------
// Laplace evidence and the joint target's normalisation

/// The joint model with eps alone free on 125 code units of a noiseless truth, white noise
/// of known sigma 1e-2 rad, and a normal prior on eps centred on the fit with the fit's own
/// width: the likelihood is Gaussian in eps to ~1e-5 of its width (its error relative to
/// eps), so the Laplace evidence is exact up to that and equals the evidence integrated
/// numerically (Simpson on +-10 posterior sds, 400 cells: error << 1e-6); tolerance 1e-3 nat.
/// The target's ln L is `-chi^2 / 2 - n ln(sqrt(2 pi) sigma)` (the white noise's Gaussian
/// normalisation).
#[test]
fn laplace_evidence_is_the_gaussian_integral() {
    let sys = System::paper();
    let t_end = 125.0;
    let truth = Truth::solve(&sys, &law_with(&sys, 0.0, 1.0, 0.0), t_end, 1e-13).unwrap();
    let dt = sys.t_isco;
    let n = (t_end / dt).floor() as usize;
    let t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    let phase = t.iter().map(|&x| truth.phase_at(x).unwrap()).collect();
    let sigma = 1e-2;
    let data = Samples {
        noise: std::sync::Arc::new(White::known(sigma, t.len())),
        t,
        phase,
    };
    let fwd = Forward {
        sys,
        arm: VacuumArm::J2(J2::from_id("j2-exp", sys.vacuum()).unwrap()),
        rule: WindowRule::Orbits(1.0),
        entry: Entry::Generator,
        rate: Rate::PowerLaw,
        t_end,
        outward: false,
    };
    let bounds = [
        [(1e-14f64).ln(), (1e-4f64).ln()],
        [-60.0, 60.0],
        [-7.0, 7.0],
        [(0.99f64).ln(), (1.01f64).ln()],
        [(0.5 * sys.eps).ln(), (2.0 * sys.eps).ln()],
        [-1e-6, 1e-6],
    ];
    let base = [(3e-8f64).ln(), 1.0, 0.0, 0.0, sys.eps.ln() + 1e-4, 0.0];
    let j = Joint::new(&fwd, &data, false, vec![Param::LnEps], base, bounds).unwrap();
    let fit = joint::fit_vacuum(&j, 40).unwrap();
    assert!(fit.run.converged, "{}", fit.run.status);
    let (x, e) = (fit.natural()[0], fit.errors().unwrap()[0]);
    let prior = Prior::Normal {
        mean: x,
        sigma: e,
        min: None,
        max: None,
    };
    let tg = JointTarget::new(&j, &[None, None, None, None, Some(prior), None]);
    assert_eq!(tg.dim(), 1);
    // the normalisation
    let nd = data.t.len() as f64;
    let chi2 = tg.joint.chi2(&tg.internal(&[x]), tg.joint.n()).unwrap();
    let want = -0.5 * chi2 - nd * ((2.0 * PI).sqrt() * sigma).ln();
    let got = tg.ln_likelihood(&[x]);
    assert!(
        (got - want).abs() < 1e-9 * want.abs(),
        "ln L {got} vs {want}"
    );
    // the evidence
    let lap = laplace(&tg, &fit).unwrap();
    let ref_ = lap.ln_l_max + lap.ln_prior_at_max;
    let sd = e / 2f64.sqrt();
    let cells = 400;
    let h = 20.0 * sd / cells as f64;
    let mut s = 0.0;
    for i in 0..=cells {
        let v = x - 10.0 * sd + h * i as f64;
        let w = if i == 0 || i == cells {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        s += w * (tg.ln_likelihood(&[v]) + tg.ln_prior(&[v]) - ref_).exp();
    }
    let ln_z = ref_ + (s * h / 3.0).ln();
    assert!(
        (lap.ln_z - ln_z).abs() < 1e-3,
        "Laplace ln Z {} vs numerical {ln_z}",
        lap.ln_z
    );
}

// ---------------------------------------------------------------------------------------
// normal draws

/// Box-Muller's two draws of a pair are independent, and so are consecutive draws of the
/// single-draw generator: correlations of 100,000 pairs within 5 standard errors
/// (`1 / sqrt(pairs)`) of 0, and the squares' correlation too (independence, not only
/// decorrelation: for a pair `(r cos, r sin)` of a bad radius the squares correlate).
#[test]
fn normal_draws_are_independent() {
    let n = 200_000;
    let x = standard_normals(13, n);
    let pairs = n / 2;
    let se = 1.0 / (pairs as f64).sqrt();
    let c = (0..pairs).map(|i| x[2 * i] * x[2 * i + 1]).sum::<f64>() / pairs as f64;
    assert!(c.abs() < 5.0 * se, "pair correlation {c}");
    let c1 = (0..n - 1).map(|i| x[i] * x[i + 1]).sum::<f64>() / (n - 1) as f64;
    assert!(c1.abs() < 5.0 / (n as f64).sqrt(), "lag-1 correlation {c1}");
    // squares: var(x^2) = 2, so corr = cov / 2; se of the product's mean ~ sqrt(var(x^2)^2)/sqrt
    let c2 = (0..pairs)
        .map(|i| (x[2 * i].powi(2) - 1.0) * (x[2 * i + 1].powi(2) - 1.0))
        .sum::<f64>()
        / pairs as f64
        / 2.0;
    assert!(c2.abs() < 5.0 * se, "pair correlation of squares {c2}");
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
    let y: Vec<f64> = (0..n).map(|_| standard_normal(&mut rng)).collect();
    let c3 = (0..n - 1).map(|i| y[i] * y[i + 1]).sum::<f64>() / (n - 1) as f64;
    assert!(
        c3.abs() < 5.0 / (n as f64).sqrt(),
        "single draws' lag-1 {c3}"
    );
}

// ---------------------------------------------------------------------------------------
// forecast, units, bilby

/// A forecast row from its unit-sigma numbers: sigma in GW phase (2 rad per orbital rad),
/// so the orbital sigma is half; every row entry is the documented formula; the LR
/// thresholds are the known chi^2_2 values (module doc).
#[test]
fn forecast_rows_and_thresholds_are_the_documented_formulas() {
    assert!((lr_threshold(3.0) - 11.829158081900808).abs() < 1e-5);
    assert!((lr_threshold(5.0) - 28.743702426857556).abs() < 1e-5);
    let u = UnitForecast {
        kappa_ref: 3e-7,
        per_orbital: 2.0,
        sigma_kappa_p_free: 5e-9,
        sigma_kappa_p_fixed: 2e-9,
        sigma_p: 0.3,
        delta_chi2_ref: 4.0e4,
        model_bias_unit: Some(1.2e-3),
        model_chi2_fitted_unit: Some(2e-6),
    };
    let r = u.row(2e-3);
    // the budget scales as 1 / sigma (a shift in Fisher errors) and 1 / sigma^2 (chi^2), in
    // orbital sigma (2e-3 GW = 1e-3 orbital): 1.2 sigma and chi^2 2, model-limited
    assert!((r.model_bias_sigma_max.unwrap() - 1.2).abs() < 1e-12);
    assert!((r.model_error_chi2_fitted.unwrap() - 2.0).abs() < 1e-12);
    assert_eq!(r.model_limited, Some(true));
    let r2 = u.row(2e-1);
    assert!((r2.model_bias_sigma_max.unwrap() - 0.012).abs() < 1e-15);
    assert_eq!(r2.model_limited, Some(false));
    let s = 1e-3;
    assert!((r.sigma_orbital_rad - s).abs() < 1e-18);
    let close = |a: f64, b: f64| (a / b - 1.0).abs() < 1e-12;
    assert!(close(r.sigma_kappa_p_free, 5e-12));
    assert!(close(r.sigma_kappa_p_fixed, 2e-12));
    assert!(close(r.sigma_p, 3e-4));
    assert!(close(r.delta_chi2_ref, 4.0e10));
    for (k, z) in ZS.iter().enumerate() {
        assert!(close(r.kappa_min_fisher[k], z * 2e-12), "Fisher {z}");
        let thr = if *z == 3.0 {
            11.829158081900808
        } else {
            28.743702426857556
        };
        let want = 3e-7 * (thr / 4.0e10f64).sqrt();
        assert!((r.kappa_min_lr[k] / want - 1.0).abs() < 1e-6, "LR {z}");
    }
}

/// `G Msun / c^3` from the IAU heliocentric gravitational constant and c (module doc), to
/// 1e-9 (the constant's own 10 digits).
#[test]
fn units_solar_time_is_g_msun_over_c_cubed() {
    let want = 1.32712440018e20 / 299_792_458f64.powi(3);
    assert!((T_SUN_S / want - 1.0).abs() < 1e-9, "{T_SUN_S} vs {want}");
    let b = Physical::new(2.8, 0.25, 100.0).unwrap();
    assert!((b.t_unit_s() / (1000.0 * 2.8 * want) - 1.0).abs() < 1e-9);
}

/// Our priors in bilby's names: every keyword argument is the prior's own value, a normal
/// prior's truncation included (default: 10 sigma about the mean).
#[test]
fn bilby_priors_carry_their_arguments() {
    let cases = [
        (
            Prior::Uniform {
                min: -2.0,
                max: 6.0,
            },
            "Uniform",
            vec![("minimum", -2.0), ("maximum", 6.0)],
        ),
        (
            Prior::LogUniform {
                min: 1e-9,
                max: 1e-6,
            },
            "LogUniform",
            vec![("minimum", 1e-9), ("maximum", 1e-6)],
        ),
        (
            Prior::Normal {
                mean: 1.0,
                sigma: 0.1,
                min: Some(0.95),
                max: Some(1.5),
            },
            "TruncatedGaussian",
            vec![
                ("mu", 1.0),
                ("sigma", 0.1),
                ("minimum", 0.95),
                ("maximum", 1.5),
            ],
        ),
        (
            Prior::Normal {
                mean: 1.0,
                sigma: 0.1,
                min: None,
                max: None,
            },
            "TruncatedGaussian",
            vec![
                ("mu", 1.0),
                ("sigma", 0.1),
                ("minimum", 1.0 - 10.0 * 0.1),
                ("maximum", 1.0 + 10.0 * 0.1),
            ],
        ),
        (
            Prior::Fixed { value: 0.5 },
            "DeltaFunction",
            vec![("peak", 0.5)],
        ),
    ];
    for (p, class, kw) in cases {
        let b = bilby::Prior::from(&p);
        let v = b.to_json("x");
        assert_eq!(v["__name__"], class);
        for (k, want) in kw {
            assert_eq!(v["kwargs"][k].as_f64(), Some(want), "{class} {k}");
        }
    }
}
