use sinfonia::inference::forward::{law_with, Entry, Forward};
use sinfonia::inference::joint::{fit_drag, fit_vacuum};
use sinfonia::inference::likelihood::{Joint, Param, Samples};
use sinfonia::inference::rates::Rate;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::j2::J2;
use sinfonia::maps::VacuumArm;
use sinfonia::physics::system::System;
use std::time::Instant;

fn main() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let t0 = Instant::now();
    let truth = Truth::solve(&sys, &law_with(&sys, 3e-8, 1.0, 0.0), t_end, 1e-13).unwrap();
    let dt = sys.t_isco;
    let n = (t_end / dt).floor() as usize;
    let t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    let phase: Vec<f64> = t.iter().map(|&x| truth.phase_at(x).unwrap()).collect();
    eprintln!(
        "truth {:.2}s, {} samples",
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
    };
    let data = Samples {
        t: t.clone(),
        phase,
        inv_sigma: vec![1.0; t.len()],
        sigma_fitted: true,
    };
    let base = [3e-8f64.ln(), 1.0, 0.0, 0.0, sys.eps.ln()];
    let bounds = [
        [(1e-14f64).ln(), (1e-4f64).ln()],
        [-60.0, 60.0],
        [-7.0, 7.0],
        [(0.99f64).ln(), (1.01f64).ln()],
        [(0.5 * sys.eps).ln(), (2.0 * sys.eps).ln()],
    ];
    // the injection itself: residual of the model with the true params
    let j = Joint::new(
        &fwd,
        &data,
        true,
        vec![Param::LnKappa, Param::P],
        base,
        bounds,
    )
    .unwrap();
    let t1 = Instant::now();
    let r = j.raw_residuals(&j.start()).unwrap();
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    let mx = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    eprintln!(
        "model at injection: rms {rms:.3e} max {mx:.3e} ({:.3}s)",
        t1.elapsed().as_secs_f64()
    );
    let t1 = Instant::now();
    let _ = j.jacobian(&j.start(), j.n()).unwrap();
    eprintln!("jacobian D2 {:.3}s", t1.elapsed().as_secs_f64());
    let jv = Joint::new(
        &fwd,
        &data,
        true,
        vec![
            Param::LnKappa,
            Param::P,
            Param::Phi0,
            Param::LnTimeScale,
            Param::LnEps,
        ],
        base,
        bounds,
    )
    .unwrap();
    let t1 = Instant::now();
    let _ = jv.jacobian(&jv.start(), jv.n()).unwrap();
    eprintln!("jacobian D5 {:.3}s", t1.elapsed().as_secs_f64());
    let t1 = Instant::now();
    let v = fit_vacuum(&jv, 40).unwrap();
    eprintln!(
        "vacuum refit: rms {:.3e} max {:.3e} params {:?} status {} iters {} stages {} ({:.2}s)",
        v.rms_rad,
        v.max_abs_rad,
        v.free
            .iter()
            .map(|p| (p.name(), p.natural(v.full[p.index()])))
            .collect::<Vec<_>>(),
        v.run.status,
        v.run.iterations,
        v.stage_iterations,
        t1.elapsed().as_secs_f64()
    );
    eprintln!(
        "eps rel {:+.3e}, s-1 {:+.3e}",
        v.full[4].exp() / sys.eps - 1.0,
        v.full[3].exp() - 1.0
    );
    let t1 = Instant::now();
    let d = fit_drag(&jv, v.full, &[[2e-8, 0.5], [5e-8, 1.5], [1e-8, 2.0]], 40).unwrap();
    eprintln!(
        "joint: rms {:.3e} params {:?} errs {:?} status {} iters {} ({:.2}s)",
        d.rms_rad,
        d.free
            .iter()
            .map(|p| (p.name(), p.natural(d.full[p.index()])))
            .collect::<Vec<_>>(),
        d.errors(),
        d.run.status,
        d.run.iterations,
        t1.elapsed().as_secs_f64()
    );
}
