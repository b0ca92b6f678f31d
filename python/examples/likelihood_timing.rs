//! One likelihood evaluation in Rust, for the Python package's per-call overhead (issue 17):
//! the target `sinfonia.Likelihood` evaluates (the spec's data prepared as
//! `sinfonia sample` prepares them, the spec's values for parameters not sampled), timed
//! call by call. Compare with `python/examples/likelihood_timing.py` on the same spec, point
//! and machine.
//!
//!     cargo run --release --manifest-path python/Cargo.toml --example likelihood_timing -- \
//!         [SPEC] [N]
//!
//! Prints ln L (to compare bit for bit with Python's), the median, minimum and maximum of N
//! (default 21) single evaluations at the injection (kappa = 3e-8, p = 1, the nominal
//! vacuum parameters).

use sinfonia::inference::analysis::noisy;
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::model::likelihood::Param;
use sinfonia::inference::sampling::posterior::JointTarget;
use sinfonia::inference::sampling::Target;
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let spec = PathBuf::from(args.first().map_or("fits/paper-drag-noise.toml", |s| s));
    let n: usize = args.get(1).map_or(Ok(21), |s| s.parse())?;
    let plan = FitPlan::read(&spec)?;
    let priors = plan.priors()?;
    let lp = plan.likelihood.ok_or("no likelihood mode")?;
    let fixed = plan.fixed_by_prior();
    let (prep, _) =
        sinfonia::cli::fit::prepare_quiet(&plan, &sinfonia::cli::fit::spec_dir(&spec), None)?;
    let samples = noisy::samples(&prep.data, &lp, plan.t_end)?;
    let j = noisy::joint_model(&plan, &prep, &lp, &samples)?;
    let mut base = j.base;
    for (k, v) in fixed.iter().enumerate() {
        if let Some(v) = v {
            base[k] = Param::ALL[k].internal(*v);
        }
    }
    let target = JointTarget::new(&j.with(true, j.free.clone(), base), &priors);
    let nominal = [3e-8, 1.0, 0.0, 1.0, plan.sys.eps];
    let x: Vec<f64> = target
        .joint
        .free
        .iter()
        .map(|p| nominal[p.index()])
        .collect();
    let value = target.ln_likelihood(&x);
    let mut times: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(target.ln_likelihood(std::hint::black_box(&x)));
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    println!(
        "{}: {} samples, parameters {:?} at {:?}",
        plan.name(),
        target.joint.n(),
        target.names(),
        x
    );
    println!("ln L = {value:?}");
    println!(
        "rust: one ln L evaluation: median {:.6} s, min {:.6} s, max {:.6} s over {n}",
        times[n / 2],
        times[0],
        times[n - 1]
    );
    Ok(())
}
