//! Validate the joint fit's Fisher errors against the scatter of its best fits over
//! independent noise draws, and calibrate the likelihood ratio's null distribution (SPEC 6).
//!
//! `cargo run --release --example noise_draws -- [--draws N] [--null-draws M]`
//!
//! fits/paper-drag-noise.toml's truth is solved once; each draw (seeds 1 ..= N) adds
//! `sigma * standard_normals(seed, n)` to its clean phase and runs the vacuum-only fit, then
//! the joint drag fit from the spec's first start only. Reported per parameter: the mean
//! estimate, the injection (kappa, p; for phi0, time_scale, eps the noiseless data's own best
//! fit), the sample standard deviation over draws, the mean Fisher error, their ratio, and
//! the mean bias in Fisher units (standard error ~ 1/sqrt(N)). The null calibration (seeds
//! 1001 ..= 1000 + M): the vacuum truth plus noise, both fits, and the distribution of
//! Delta chi^2 against Wilks' chi^2_2 (mean 2, 5% above 5.99), which SPEC 6 says need not
//! hold (kappa on its boundary, p undefined at kappa = 0).

use rayon::prelude::*;
use sinfonia::inference::analysis::noisy::{base_and_bounds, free_params};
use sinfonia::inference::config::plan::{FitPlan, LikelihoodPlan};
use sinfonia::inference::data::history::PhaseHistory;
use sinfonia::inference::data::noise::white::White;
use sinfonia::inference::data::noise::NoiseChoice;
use sinfonia::inference::model::likelihood::{Joint, Param, Samples};
use sinfonia::inference::solve::joint::{self, JointFit};
use sinfonia::inference::stats::rng::standard_normals;
use std::path::Path;
use std::time::Instant;

fn arg(name: &str, default: usize) -> usize {
    let a: Vec<String> = std::env::args().collect();
    a.iter()
        .position(|x| x == name)
        .and_then(|i| a.get(i + 1))
        .map(|v| {
            v.parse()
                .unwrap_or_else(|_| panic!("{name}: not a count: {v}"))
        })
        .unwrap_or(default)
}

/// Samples of a clean history plus `sigma * z` (known sigma).
fn noisy(h: &PhaseHistory, t_end: f64, sigma: f64, seed: Option<u64>) -> Samples {
    let n = h.t.partition_point(|&t| t <= t_end * (1.0 + 1e-12));
    let z = seed.map(|s| standard_normals(s, n));
    Samples {
        t: h.t[..n].to_vec(),
        phase: (0..n)
            .map(|i| h.phase[i] + z.as_ref().map_or(0.0, |z| sigma * z[i]))
            .collect(),
        noise: std::sync::Arc::new(White::known(sigma, n)),
    }
}

struct Draw {
    vac: JointFit,
    drag: JointFit,
    wall_s: f64,
}

fn fit_one(
    plan: &FitPlan,
    lp: &LikelihoodPlan,
    prep: &sinfonia::inference::analysis::prepare::Prepared,
    data: &Samples,
) -> Draw {
    let t0 = Instant::now();
    let (base, bounds) = base_and_bounds(plan, lp);
    let j = Joint::new(&prep.forward, data, true, free_params(lp), base, bounds).expect("joint");
    let it = plan.spec.fit.lm_iters;
    let vac = joint::fit_vacuum(&j, it).expect("vacuum fit");
    let drag = joint::fit_drag(&j, vac.full, &plan.starts[..1], it).expect("drag fit");
    Draw {
        vac,
        drag,
        wall_s: t0.elapsed().as_secs_f64(),
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn std(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0)).sqrt()
}

fn main() {
    let n_draws = arg("--draws", 50);
    let n_null = arg("--null-draws", 20);
    let t_all = Instant::now();
    let spec = Path::new("fits/paper-drag-noise.toml");
    let plan = FitPlan::read(spec).expect("spec");
    let lp = plan.likelihood.expect("a likelihood-mode spec");
    let NoiseChoice::Known(sigma) = lp.sigma else {
        panic!("the spec's sigma is not known");
    };
    // the clean truth: the same plan with sigma fitted adds no noise
    let mut clean_plan = plan.clone();
    clean_plan.likelihood = Some(LikelihoodPlan {
        sigma: NoiseChoice::Fitted,
        ..lp
    });
    let t0 = Instant::now();
    let prep =
        sinfonia::inference::analysis::prepare::prepare(&clean_plan, Path::new("fits"), None)
            .expect("prepare");
    let inj = prep.injection.expect("a synthesised injection");
    println!(
        "noise_draws: {} ({} samples, sigma {sigma:e} rad orbital, injection kappa {:e}, p {}), free: {:?}; start {:?}; truth solves {:.1} s; {} threads",
        plan.name(),
        noisy(&prep.data, plan.t_end, sigma, None).t.len(),
        inj.kappa,
        inj.p,
        free_params(&lp).iter().map(|p| p.name()).collect::<Vec<_>>(),
        plan.starts[0],
        t0.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );

    // the noiseless best fit: the vacuum parameters' reference values
    let clean = noisy(&prep.data, plan.t_end, sigma, None);
    let c = fit_one(&plan, &lp, &prep, &clean);
    println!(
        "noiseless fit: chi2 {:.4e} (vacuum-only {:.4e}), converged {}, {:.1} s",
        c.drag.chi2, c.vac.chi2, c.drag.run.converged, c.wall_s
    );
    let free = c.drag.free.clone();
    let reference: Vec<f64> = free
        .iter()
        .map(|p| match p {
            Param::LnKappa => inj.kappa,
            Param::P => inj.p,
            q => q.natural(c.drag.full[q.index()]),
        })
        .collect();

    // the draws
    let t1 = Instant::now();
    let draws: Vec<Draw> = (1..=n_draws as u64)
        .into_par_iter()
        .map(|seed| {
            fit_one(
                &plan,
                &lp,
                &prep,
                &noisy(&prep.data, plan.t_end, sigma, Some(seed)),
            )
        })
        .collect();
    let wall_draws = t1.elapsed().as_secs_f64();
    let ok: Vec<&Draw> = draws
        .iter()
        .filter(|d| d.drag.run.converged && d.drag.errors().is_some())
        .collect();
    let nk = ok.len();
    println!(
        "\n{n_draws} noise draws (seeds 1..={n_draws}): {nk} converged with a regular Fisher matrix; {:.1} s wall, {:.1} s per draw (vacuum + drag fit, summed over threads)",
        wall_draws,
        draws.iter().map(|d| d.wall_s).sum::<f64>() / n_draws.max(1) as f64
    );
    println!(
        "  {:>10}  {:>14}  {:>14}  {:>11}  {:>11}  {:>9}  {:>15}",
        "param", "mean est", "injection", "std(draws)", "Fisher err", "std/Fish", "bias/Fisher"
    );
    let se = 1.0 / (nk as f64).sqrt();
    for (k, p) in free.iter().enumerate() {
        let est: Vec<f64> = ok.iter().map(|d| d.drag.natural()[k]).collect();
        let err: Vec<f64> = ok.iter().map(|d| d.drag.errors().unwrap()[k]).collect();
        let (m, s, e) = (mean(&est), std(&est), mean(&err));
        let bias = (m - reference[k]) / e;
        println!(
            "  {:>10}  {:>14.8e}  {:>14.8e}  {:>11.4e}  {:>11.4e}  {:>9.4}  {:>+8.3} +- {:.3}",
            p.name(),
            m,
            reference[k],
            s,
            e,
            s / e,
            bias,
            se * s / e
        );
    }
    println!(
        "  (bias/Fisher: (mean - injection) / mean Fisher error, +- its standard error (std/Fisher)/sqrt(N); 1/sqrt(N) = {se:.3}. std/Fisher's own relative standard error ~ 1/sqrt(2(N-1)) = {:.3})",
        1.0 / (2.0 * (nk as f64 - 1.0)).sqrt()
    );
    let z: Vec<f64> = ok
        .iter()
        .map(|d| sinfonia::inference::stats::special::significance(d.vac.chi2 - d.drag.chi2, 2))
        .collect();
    let chi2dof: Vec<f64> = ok.iter().map(|d| d.drag.chi2 / d.drag.dof as f64).collect();
    println!(
        "  chi^2/dof: mean {:.5} (std {:.5}, expected 1 +- {:.5}); significance mean {:.1} sigma (min {:.1})",
        mean(&chi2dof),
        std(&chi2dof),
        (2.0 / ok[0].drag.dof as f64).sqrt(),
        mean(&z),
        z.iter().cloned().fold(f64::INFINITY, f64::min)
    );

    // null calibration
    if n_null > 0 {
        let t2 = Instant::now();
        let null: Vec<Draw> = (1001..=1000 + n_null as u64)
            .into_par_iter()
            .map(|seed| {
                fit_one(
                    &plan,
                    &lp,
                    &prep,
                    &noisy(&prep.vacuum, plan.t_end, sigma, Some(seed)),
                )
            })
            .collect();
        let wall_null = t2.elapsed().as_secs_f64();
        let mut dchi2: Vec<f64> = null.iter().map(|d| d.vac.chi2 - d.drag.chi2).collect();
        dchi2.sort_by(f64::total_cmp);
        let conv = null
            .iter()
            .filter(|d| d.drag.run.converged && d.vac.run.converged)
            .count();
        let above = dchi2.iter().filter(|&&x| x > 5.991).count();
        let nn = dchi2.len();
        let median = if nn % 2 == 1 {
            dchi2[nn / 2]
        } else {
            0.5 * (dchi2[nn / 2 - 1] + dchi2[nn / 2])
        };
        println!(
            "\nnull calibration: {n_null} vacuum + noise draws (seeds 1001..={}), {conv} with both fits converged; {:.1} s wall, {:.1} s per draw",
            1000 + n_null,
            wall_null,
            null.iter().map(|d| d.wall_s).sum::<f64>() / n_null as f64
        );
        println!(
            "  Delta chi^2 (vacuum-only - drag): mean {:.3} (chi^2_2: 2, standard error of the mean here {:.2}), median {:.3} (chi^2_2: 1.386), max {:.3}, min {:.3e}; {above}/{nn} = {:.2} above 5.99 (chi^2_2: 0.05)",
            mean(&dchi2),
            2.0 / (nn as f64).sqrt(),
            median,
            dchi2[nn - 1],
            dchi2[0],
            above as f64 / nn as f64
        );
        let kap: Vec<f64> = null.iter().map(|d| d.drag.natural()[0]).collect();
        let ps: Vec<f64> = null.iter().map(|d| d.drag.natural()[1]).collect();
        println!(
            "  all Delta chi^2: {}",
            dchi2
                .iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
        println!(
            "  null drag fits: kappa median {:.3e} (range {:.3e} .. {:.3e}), p range {:.2} .. {:.2}",
            {
                let mut k = kap.clone();
                k.sort_by(f64::total_cmp);
                k[k.len() / 2]
            },
            kap.iter().cloned().fold(f64::INFINITY, f64::min),
            kap.iter().cloned().fold(0.0, f64::max),
            ps.iter().cloned().fold(f64::INFINITY, f64::min),
            ps.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        );
    }
    println!("\ntotal wall {:.1} s", t_all.elapsed().as_secs_f64());
}
