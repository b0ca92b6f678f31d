//! The samplers of SPEC 6 on problems with known answers: the ensemble sampler on a correlated
//! 5-D Gaussian (moments within Monte-Carlo errors from its own ESS), nested sampling on
//! Gaussians and on Feroz & Hobson's two Gaussian shells (ln Z within twice its reported error).

use sinfonia::inference::sampling::autocorr::integrated_time_ensemble;
use sinfonia::inference::sampling::ensemble::{
    gaussian_ball, run_ensemble, EnsembleError, EnsembleOptions,
};
use sinfonia::inference::sampling::nested::{run_nested, NestedOptions};
use sinfonia::inference::sampling::testbed::{Gaussian, Known, TwoShells};
use sinfonia::inference::sampling::Target;

// The problems (a normalised Gaussian under a uniform box, `ln Z = -d ln(hi - lo)`; Feroz &
// Hobson's two shells, `ln Z = ln(pi / 18)`, derived in `sampling::testbed`) are the library's
// testbed, shared with `examples/known_evidences.rs`.

fn target5() -> Gaussian {
    Gaussian::wide()
}

fn ens_opts() -> EnsembleOptions {
    EnsembleOptions {
        walkers: 32,
        max_steps: 20_000,
        min_tau_multiple: 50.0,
        check_every: 250,
        seed: 42,
        a: 2.0,
    }
}

#[test]
fn ensemble_correlated_5d_gaussian_moments_within_mc_errors() {
    let t = target5();
    let d = 5;
    let opts = ens_opts();
    let start = gaussian_ball(t.mean.as_slice(), &[1e-3; 5], opts.walkers, 7);
    let calls = std::cell::Cell::new(0usize);
    let cb = |_s: usize, _m: usize, _tau: f64| calls.set(calls.get() + 1);
    let res = run_ensemble(&t, &start, &opts, Some(&cb)).unwrap();
    eprintln!(
        "ensemble 5-D rho 0.99: steps {}, burn {}, tau {:?}, chain/tau {:.1}, ESS {:?}, acc {:.3}, evals {}, converged {}",
        res.n_steps, res.burn, res.tau, res.chain_in_tau, res.ess, res.acceptance, res.evaluations, res.converged
    );
    assert!(res.converged);
    assert!(calls.get() >= 1);
    assert!(res.tau.iter().all(|t| t.is_finite() && *t >= 1.0));
    assert!(res.tau_windowed.iter().all(|w| *w));
    assert!(res.chain_in_tau >= 50.0);
    assert!(
        res.acceptance > 0.2 && res.acceptance < 0.7,
        "acceptance {}",
        res.acceptance
    );
    assert!(res
        .acceptance_per_walker
        .iter()
        .all(|a| *a > 0.1 && *a < 0.8));

    let post = res.posterior(res.burn, 1, &["a", "b", "c", "d", "e"]);
    assert_eq!(post.samples.len(), (res.n_steps - res.burn) * opts.walkers);
    assert_eq!(post.ln_likelihood.len(), post.samples.len());
    let n = post.samples.len() as f64;
    let mean: Vec<f64> = (0..d)
        .map(|i| post.samples.iter().map(|s| s[i]).sum::<f64>() / n)
        .collect();
    let ess_min = res.ess.iter().copied().fold(f64::INFINITY, f64::min);
    // Means: the MC error of parameter i's mean is sqrt(Sigma_ii / ESS_i); tolerance 4 sigma.
    for (i, m) in mean.iter().enumerate() {
        let se = (t.cov[(i, i)] / res.ess[i]).sqrt();
        assert!(
            (m - t.mean[i]).abs() < 4.0 * se,
            "mean {i}: {m} vs {} (se {se})",
            t.mean[i]
        );
    }
    // Covariances: a Gaussian's sample covariance has variance (S_ii S_jj + S_ij^2) / N_eff; the
    // second moments' tau is not the first moments', so N_eff is taken as ESS_min / 2 (a
    // conservative guess, stated), tolerance 4 sigma.
    let mut worst: f64 = 0.0;
    for i in 0..d {
        for j in 0..=i {
            let c = post
                .samples
                .iter()
                .map(|s| (s[i] - mean[i]) * (s[j] - mean[j]))
                .sum::<f64>()
                / (n - 1.0);
            let ex = t.cov[(i, j)];
            let se = ((t.cov[(i, i)] * t.cov[(j, j)] + ex * ex) / (ess_min / 2.0)).sqrt();
            worst = worst.max((c - ex).abs() / se);
            assert!(
                (c - ex).abs() < 4.0 * se,
                "cov {i}{j}: {c} vs {ex} (se {se})"
            );
        }
    }
    eprintln!("ensemble: worst covariance deviation {worst:.2} sigma");
    // The reported tau is the walker-averaged estimate over the kept steps [burn, n) (not
    // over the whole chain), and ESS and the chain's length in tau are the documented
    // identities `W (n - burn) / tau_i` and `(n - burn) / max tau`, the stop rule's
    // `n - burn >= 50 max tau`.
    let kept = res.n_steps - res.burn;
    let again = integrated_time_ensemble(&res.series(0, res.burn));
    assert_eq!(again.tau, res.tau[0]);
    let whole = integrated_time_ensemble(&res.series(0, 0));
    assert_ne!(whole.tau, res.tau[0]);
    let tmax = res.tau.iter().copied().fold(0.0, f64::max);
    for i in 0..d {
        let want = (opts.walkers * kept) as f64 / res.tau[i];
        assert!((res.ess[i] - want).abs() < 1e-9 * want, "ESS {i}");
    }
    assert!((res.chain_in_tau - kept as f64 / tmax).abs() < 1e-9);
    assert!(kept as f64 >= 50.0 * tmax);
}

#[test]
fn ensemble_is_thread_count_deterministic() {
    let t = target5();
    let opts = EnsembleOptions {
        max_steps: 300,
        check_every: 100,
        ..ens_opts()
    };
    let start = gaussian_ball(t.mean.as_slice(), &[1e-2; 5], opts.walkers, 3);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| run_ensemble(&t, &start, &opts, None).unwrap())
    };
    let (a, b) = (run(1), run(4));
    assert_eq!(a.n_steps, 300);
    assert!(!a.converged);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.chain), bits(&b.chain));
    assert_eq!(bits(&a.ln_likelihood), bits(&b.ln_likelihood));
    assert_eq!(a.evaluations, b.evaluations);
    // A different seed gives a different chain.
    let c = run_ensemble(
        &t,
        &start,
        &EnsembleOptions {
            seed: 43,
            ..opts.clone()
        },
        None,
    )
    .unwrap();
    assert_ne!(bits(&a.chain), bits(&c.chain));
}

#[test]
fn ensemble_rejects_bad_starts() {
    let t = target5();
    let opts = ens_opts();
    let mut start = gaussian_ball(t.mean.as_slice(), &[1e-3; 5], opts.walkers, 7);
    start[5][2] = 100.0; // outside the prior box
    match run_ensemble(&t, &start, &opts, None) {
        Err(EnsembleError::NonFiniteStart { walker, .. }) => assert_eq!(walker, 5),
        other => panic!("expected NonFiniteStart, got {other:?}"),
    }
    let err = run_ensemble(
        &t,
        &start[..6],
        &EnsembleOptions { walkers: 6, ..opts },
        None,
    );
    assert!(matches!(
        err,
        Err(EnsembleError::WalkerCount { walkers: 6, dim: 5 })
    ));
}

fn check_nested<T: Target>(name: &str, t: &T, exact: f64, opts: &NestedOptions) -> f64 {
    let r = run_nested(t, opts, None).unwrap();
    let dev = r.ln_z - exact;
    eprintln!(
        "nested {name}: ln Z = {:.4} +- {:.4} (exact {exact:.4}, deviation {:.2} sigma), H = {:.3}, iterations {}, evaluations {}, walk acceptance {:.3}",
        r.ln_z,
        r.ln_z_err,
        dev / r.ln_z_err,
        r.information,
        r.iterations,
        r.evaluations,
        r.walk_acceptance
    );
    assert!(r.converged);
    // Pass criterion: within twice the reported error sqrt(H / n).
    assert!(
        dev.abs() < 2.0 * r.ln_z_err,
        "{name}: ln Z {} vs {exact}",
        r.ln_z
    );
    let w: f64 = r.ln_weight.iter().map(|w| w.exp()).sum();
    assert!((w - 1.0).abs() < 1e-9);
    r.ln_z
}

#[test]
fn nested_correlated_2d_gaussian_evidence() {
    let t = Gaussian::equicorrelated(vec![0.5, -1.0], &[1.0, 0.5], 0.9, -10.0, 10.0);
    let opts = NestedOptions {
        live_points: 400,
        seed: 1,
        ..Default::default()
    };
    check_nested("2-D Gaussian rho 0.9", &t, t.ln_z(), &opts);
    // Equal-weight posterior: mean and correlation of the Gaussian (loose: ~ 5 sigma of ESS).
    let r = run_nested(&t, &opts, None).unwrap();
    let p = r.posterior(&["x", "y"], 9);
    let n = p.samples.len() as f64;
    assert!(n > 300.0, "ESS {n}");
    let m0 = p.samples.iter().map(|s| s[0]).sum::<f64>() / n;
    let m1 = p.samples.iter().map(|s| s[1]).sum::<f64>() / n;
    assert!((m0 - 0.5).abs() < 5.0 / n.sqrt() && (m1 + 1.0).abs() < 2.5 / n.sqrt());
    let c01 = p
        .samples
        .iter()
        .map(|s| (s[0] - m0) * (s[1] - m1))
        .sum::<f64>()
        / n;
    assert!((c01 - 0.45).abs() < 0.1, "cov {c01}");
}

#[test]
fn nested_correlated_5d_gaussian_evidence() {
    let t = Gaussian::equicorrelated(
        vec![1.0, -1.0, 0.5, 0.0, 2.0],
        &[1.0, 0.7, 1.3, 0.5, 1.0],
        0.9,
        -10.0,
        10.0,
    );
    let opts = NestedOptions {
        live_points: 400,
        seed: 2,
        walk_steps: 40,
        ..Default::default()
    };
    check_nested("5-D Gaussian rho 0.9", &t, t.ln_z(), &opts);
}

#[test]
fn nested_two_gaussian_shells_evidence() {
    let t = TwoShells;
    let opts = NestedOptions {
        live_points: 400,
        seed: 3,
        ..Default::default()
    };
    check_nested("two shells 2-D", &t, t.ln_z(), &opts);
}

#[test]
fn nested_is_deterministic() {
    let t = Gaussian::equicorrelated(vec![0.0, 0.0], &[1.0, 1.0], 0.5, -10.0, 10.0);
    let opts = NestedOptions {
        live_points: 100,
        seed: 5,
        ..Default::default()
    };
    let a = run_nested(&t, &opts, None).unwrap();
    let b = run_nested(&t, &opts, None).unwrap();
    assert_eq!(a.ln_z.to_bits(), b.ln_z.to_bits());
    assert_eq!(a.samples, b.samples);
}

/// Bias check over seeds (slow; `cargo test --release --test samplers -- --ignored --nocapture`):
/// the mean of (ln Z - exact) / sigma over 24 seeds should be within ~3 / sqrt(24) of 0, and its
/// RMS near 1 if sqrt(H / n) is an honest error.
#[test]
#[ignore]
fn nested_bias_over_seeds() {
    const K: u64 = 24;
    let g2 = Gaussian::equicorrelated(vec![0.5, -1.0], &[1.0, 0.5], 0.9, -10.0, 10.0);
    let g5 = Gaussian::equicorrelated(
        vec![1.0, -1.0, 0.5, 0.0, 2.0],
        &[1.0, 0.7, 1.3, 0.5, 1.0],
        0.9,
        -10.0,
        10.0,
    );
    let sh = TwoShells;
    let probs: [(&str, &dyn Target, f64, usize); 4] = [
        ("2-D Gaussian", &g2, g2.ln_z(), 25),
        ("5-D Gaussian", &g5, g5.ln_z(), 40),
        ("two shells", &sh, sh.ln_z(), 25),
        ("two shells, walk 50", &sh, sh.ln_z(), 50),
    ];
    for (name, t, exact, walk) in probs {
        let z: Vec<f64> = (0..K)
            .map(|s| {
                let o = NestedOptions {
                    live_points: 400,
                    seed: 100 + s,
                    walk_steps: walk,
                    ..Default::default()
                };
                let r = run_nested(t, &o, None).unwrap();
                (r.ln_z - exact) / r.ln_z_err
            })
            .collect();
        let m = z.iter().sum::<f64>() / K as f64;
        let rms = (z.iter().map(|v| v * v).sum::<f64>() / K as f64).sqrt();
        eprintln!("bias {name}: mean deviation {m:.2} sigma, RMS {rms:.2} sigma");
        assert!(m.abs() < 1.0);
    }
}
