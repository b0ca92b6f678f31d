//! Cost of the likelihood mode on the paper's system (issue 11): one chi^2 evaluation over
//! the 76,143 samples of a history sampled every T_isco, one Jacobian by forward-mode AD
//! with 2 and with 5 free parameters, and the joint fits (vacuum-only over growing spans,
//! then drag + vacuum from one start), on noiseless truth data (medians of 5 timings; one
//! start, so the fit runs on one thread), and the noise model's whitening on its own.
//! `cargo run --release --example likelihood_cost`.

use sinfonia::inference::data::noise::white::White;
use sinfonia::inference::model::forward::{law_with, Entry, Forward};
use sinfonia::inference::model::likelihood::{Joint, Param, Samples};
use sinfonia::inference::model::rates::Rate;
use sinfonia::inference::solve::joint::{fit_drag, fit_vacuum};
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::j2::J2;
use sinfonia::maps::VacuumArm;
use sinfonia::physics::system::System;
use std::time::Instant;

fn median5(mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[2]
}

fn main() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let t0 = Instant::now();
    let truth = Truth::solve(&sys, &law_with(&sys, 3e-8, 1.0, 0.0), t_end, 1e-13).unwrap();
    let dt = sys.t_isco;
    let n = (t_end / dt).floor() as usize;
    let t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    let phase: Vec<f64> = t.iter().map(|&x| truth.phase_at(x).unwrap()).collect();
    println!(
        "truth (DOP853, rtol 1e-13) {:.2} s; {} samples every T_isco",
        t0.elapsed().as_secs_f64(),
        t.len()
    );
    let fwd = Forward {
        sys,
        arm: VacuumArm::J2(J2::from_id("j2-exp", sys.vacuum()).unwrap()),
        rule: WindowRule::Orbits(1.0),
        entry: Entry::Generator,
        rate: Rate::PowerLaw,
        t_end,
        outward: false,
    };
    let data = Samples {
        noise: std::sync::Arc::new(White::known(1e-2, t.len())),
        t,
        phase,
    };
    let base = [3e-8f64.ln(), 1.0, 0.0, 0.0, sys.eps.ln(), 0.0];
    let bounds = [
        [(1e-14f64).ln(), (1e-4f64).ln()],
        [-60.0, 60.0],
        [-7.0, 7.0],
        [(0.99f64).ln(), (1.01f64).ln()],
        [(0.5 * sys.eps).ln(), (2.0 * sys.eps).ln()],
        [-1e-6, 1e-6],
    ];
    let two = vec![Param::LnKappa, Param::P];
    let j2 = Joint::new(&fwd, &data, true, two, base, bounds).unwrap();
    let j5 = Joint::new(&fwd, &data, true, Param::ALL[..5].to_vec(), base, bounds).unwrap();
    let x2 = j2.start();
    let x5 = j5.start();
    let c = median5(|| {
        j5.chi2(&x5, j5.n()).unwrap();
    });
    let g2 = median5(|| {
        j2.jacobian(&x2, j2.n()).unwrap();
    });
    let g5 = median5(|| {
        j5.jacobian(&x5, j5.n()).unwrap();
    });
    println!("one chi^2 (f64, j2-exp@orbit, 1,517 windows + dense output): {c:.4} s");
    // the noise model's share: its whitening of every residual (f64) and of the residuals
    // with 5 dual directions (the 5-parameter Jacobian's), medians of 5 x 100 passes
    let w = data.noise.whitening();
    let mut r = vec![1.0f64; data.t.len()];
    let wf = median5(|| {
        for _ in 0..100 {
            w.whiten(std::hint::black_box(&mut r));
        }
    }) / 100.0;
    let mut rd = vec![num_dual::DualSVec64::<5>::from_re(1.0); data.t.len()];
    let wd = median5(|| {
        for _ in 0..100 {
            w.whiten(std::hint::black_box(&mut rd));
        }
    }) / 100.0;
    println!(
        "the noise model's whitening ({}): {:.2e} s per chi^2 ({:.2e} of it), {:.2e} s per 5-parameter Jacobian",
        data.noise.name(),
        wf,
        wf / c,
        wd
    );
    println!(
        "one Jacobian, 2 free parameters (kappa, p): {g2:.4} s ({:.1} x chi^2)",
        g2 / c
    );
    println!(
        "one Jacobian, 5 free parameters (+ phi0, time_scale, eps): {g5:.4} s ({:.1} x chi^2)",
        g5 / c
    );
    let t1 = Instant::now();
    let v = fit_vacuum(&j5, 60).unwrap();
    let tv = t1.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let d = fit_drag(&j5, v.full, &[[2e-8, 0.5]], 60).unwrap();
    let td = t1.elapsed().as_secs_f64();
    println!(
        "vacuum-only joint fit: {tv:.2} s ({} stage + {} final iterations, {} Jacobians)",
        v.stage_iterations, v.run.iterations, v.jacobians
    );
    println!(
        "drag + vacuum joint fit from (2e-8, 0.5): {td:.2} s ({} iterations, {} Jacobians, {} trial chi^2), kappa {:.6e}, p {:.6}, {}",
        d.run.iterations,
        d.jacobians,
        d.evals,
        d.full[0].exp(),
        d.full[1],
        d.run.status
    );
}
