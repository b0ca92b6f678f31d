//! Every evidence-computing sampler on the problems with known evidences
//! (`sampling::testbed`), over seeds (issue 32's "known evidences"): per (problem, sampler)
//! the mean of `ln Z - truth` in units of its standard error over the seeds, the RMS deviation
//! over the mean quoted error (a calibrated error gives ~1), the mean wall time, and how many
//! runs passed their own diagnostics.
//!
//! `cargo run --release --example known_evidences [-- SEEDS [SAMPLERS]]` (default 20 seeds;
//! SAMPLERS: comma-separated parts of the samplers' names, e.g. `nested`; default all).

use sinfonia::inference::sampling::importance::{weigh, StudentT, DOF, WIDEN};
use sinfonia::inference::sampling::nested::{run_nested, Moves, NestedOptions};
use sinfonia::inference::sampling::smc::{temper, Reference};
use sinfonia::inference::sampling::testbed::{Edge, Gaussian, Known, Mixture, TwoShells};
use std::time::Instant;

/// One run: (ln Z, quoted error, passed).
type Outcome = Result<(f64, f64, bool), String>;

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    // the samplers to run: names containing one of these (comma-separated; default all)
    let only: Vec<String> = std::env::args()
        .nth(2)
        .map(|s| s.split(',').map(str::to_string).collect())
        .unwrap_or_default();
    let problems: Vec<Box<dyn Known>> = vec![
        Box::new(Gaussian::narrow()),
        Box::new(Edge::default()),
        Box::new(Mixture::default()),
        Box::new(Gaussian::wide()),
        Box::new(TwoShells),
    ];
    println!(
        "{:<38} {:<16} {:>6} {:>10} {:>9} {:>10} {:>8} {:>7}",
        "problem", "sampler", "runs", "mean dev", "dev/se", "rms/quoted", "passed", "s/run"
    );
    for pb in &problems {
        let (c, cov) = pb.laplace();
        let q =
            StudentT::new(&c, &cov, WIDEN, DOF).expect("a positive definite Laplace covariance");
        let samplers: Vec<(&str, Box<dyn Fn(u64) -> Outcome>)> = vec![
            (
                "importance 20k",
                Box::new(|s| {
                    let w = weigh(&**pb, &q, 20_000, s).4;
                    Ok((w.ln_z, w.ln_z_err, w.passed))
                }),
            ),
            (
                "smc laplace 2k",
                Box::new(|s| {
                    let t = temper(&**pb, &Reference::Laplace(&q), 2000, s, false, &|_| {})?.3;
                    Ok((t.ln_z, t.ln_z_err, t.passed))
                }),
            ),
            (
                "auto 2k",
                Box::new(|s| {
                    let t = temper(&**pb, &Reference::Laplace(&q), 2000, s, true, &|_| {})?.3;
                    Ok((t.ln_z, t.ln_z_err, t.passed))
                }),
            ),
            (
                "smc prior 2k",
                Box::new(|s| {
                    let t = temper(&**pb, &Reference::Prior, 2000, s, false, &|_| {})?.3;
                    Ok((t.ln_z, t.ln_z_err, t.passed))
                }),
            ),
            (
                "nested slice 400",
                Box::new(|s| {
                    let o = NestedOptions {
                        live_points: 400,
                        seed: s,
                        ..Default::default()
                    };
                    let r = run_nested(&**pb, &o, None).map_err(|e| e.to_string())?;
                    Ok((r.ln_z, r.ln_z_err, r.converged && r.stuck_at.is_none()))
                }),
            ),
            (
                "nested walk 400",
                Box::new(|s| {
                    let o = NestedOptions {
                        live_points: 400,
                        moves: Moves::Walk,
                        seed: s,
                        ..Default::default()
                    };
                    let r = run_nested(&**pb, &o, None).map_err(|e| e.to_string())?;
                    Ok((r.ln_z, r.ln_z_err, r.converged && r.stuck_at.is_none()))
                }),
            ),
        ];
        for (name, f) in &samplers {
            if !only.is_empty() && !only.iter().any(|o| name.contains(o.as_str())) {
                continue;
            }
            let t0 = Instant::now();
            let (mut devs, mut errs, mut passed, mut failed) = (vec![], vec![], 0, 0);
            for s in 0..seeds {
                match f(1000 + s) {
                    Ok((lz, e, ok)) => {
                        devs.push(lz - pb.ln_z());
                        errs.push(e);
                        passed += ok as usize;
                    }
                    Err(_) => failed += 1,
                }
            }
            let n = devs.len() as f64;
            let mean = devs.iter().sum::<f64>() / n;
            let sd = (devs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let rms = (devs.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
            let quoted = errs.iter().sum::<f64>() / n;
            println!(
                "{:<38} {:<16} {:>6} {:>+10.4} {:>+9.2} {:>10.2} {:>5}/{:<2} {:>7.2}{}",
                pb.name(),
                name,
                devs.len(),
                mean,
                mean / (sd / n.sqrt()),
                rms / quoted,
                passed,
                devs.len(),
                t0.elapsed().as_secs_f64() / seeds as f64,
                if failed > 0 {
                    format!("  ({failed} runs stopped with an error)")
                } else {
                    String::new()
                }
            );
        }
    }
}
