//! The posterior's gradient against central differences, and a short NUTS run with its
//! per-chain statistics (issue 32.4's measurement aid).
//!
//! `cargo run --release --example gradient_check -- SPEC.toml [WARMUP DRAWS]`; with `testbed`
//! for SPEC, NUTS on the testbed's narrow degenerate Gaussian and its prior-edge half-Gaussian.

use sinfonia::inference::analysis::{noisy, prepare::prepare};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::sampling::nuts::{run_nuts, NutsOptions};
use sinfonia::inference::sampling::posterior::JointTarget;
use sinfonia::inference::sampling::Gradient;
use sinfonia::inference::solve::joint;

fn main() -> sinfonia::error::Result<()> {
    use sinfonia::error::Error;
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::PathBuf::from(
        args.get(1)
            .ok_or_else(|| Error::msg("usage: gradient_check SPEC.toml [WARMUP DRAWS]"))?,
    );
    let warmup: usize = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(300);
    let draws: usize = args.get(3).and_then(|v| v.parse().ok()).unwrap_or(200);
    if args[1] == "testbed" {
        return testbed(warmup, draws);
    }
    let plan = FitPlan::read(&path)?;
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    let prep = prepare(&plan, dir, None)?;
    let lp = plan
        .likelihood
        .as_ref()
        .ok_or_else(|| Error::msg("needs the likelihood mode ([noise] with a known sigma)"))?;
    let data = noisy::samples(&prep.data, lp, plan.t_end)?;
    let j = noisy::joint_model(&plan, &prep, lp, &data)?;
    let priors = plan.priors()?;
    let iters = plan.spec.fit.lm_iters;
    let vac = joint::fit_vacuum(&j, iters)?;
    let starts = plan.spec.fit.starts.clone();
    let fit = joint::fit_drag(&j, vac.full, &starts, iters)?;
    let t = JointTarget::new(&j.with(true, j.free.clone(), fit.full), &priors);
    let z0: Vec<f64> = t.joint.free.iter().map(|p| fit.full[p.index()]).collect();
    let (_, lp0, g) = t
        .ln_density_grad(&z0)
        .ok_or_else(|| Error::msg("no density at the fit"))?;
    let c = fit.cov.as_ref().ok_or_else(|| Error::msg("singular fit"))?;
    let d = z0.len();
    let cov: Vec<Vec<f64>> = (0..d)
        .map(|i| (0..d).map(|k| c[(i, k)]).collect())
        .collect();
    println!("ln density at the fit {lp0}");
    // central differences at 1e-2, 1e-3 and 1e-4 of each coordinate's conditional sd (the
    // others held: 1 / sqrt(precision), up to ~1e3 times narrower than the marginal sd at
    // correlations of 0.99): the difference's cubic term falls 100 x per step, the chi^2's
    // rounding (~1e-11 relative) stays below it
    let prec = c
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::msg("singular covariance"))?;
    for k in 0..z0.len() {
        let fd: Vec<String> = [1e-2, 1e-3, 1e-4]
            .iter()
            .map(|f| {
                let h = f / prec[(k, k)].sqrt();
                let mut a = z0.clone();
                let mut b = z0.clone();
                a[k] += h;
                b[k] -= h;
                let fa = t.ln_density_grad(&a).map_or(f64::NAN, |v| v.1);
                let fb = t.ln_density_grad(&b).map_or(f64::NAN, |v| v.1);
                format!("{:+.6e}", (fa - fb) / (2.0 * h))
            })
            .collect();
        println!(
            "{:<10} grad {:+.6e}  central differences {}  (conditional sd {:.3e})",
            t.names()[k],
            g[k],
            fd.join(" "),
            1.0 / prec[(k, k)].sqrt()
        );
    }
    let o = NutsOptions {
        warmup,
        draws,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let r = run_nuts(&t, &t.names(), &z0, &cov, &o).map_err(Error::msg)?;
    print!("{}", r.summary);
    for (c, s) in r.summary.per_chain.iter().enumerate() {
        println!("chain {c}: {s:?}");
    }
    println!("wall {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// A testbed problem's start, metric and target.
type Maker = dyn Fn() -> (Vec<f64>, Vec<Vec<f64>>, Box<dyn Gradient>);

/// NUTS on two testbed problems, from their Laplace approximations.
fn testbed(warmup: usize, draws: usize) -> sinfonia::error::Result<()> {
    use sinfonia::inference::sampling::testbed::{Edge, Gaussian, Known};
    let problems: Vec<(&str, Box<Maker>)> = vec![
        (
            "gaussian 5-D, rho 0.999, widths 1e-4",
            Box::new(|| {
                let g = Gaussian::narrow();
                let (c, v) = g.laplace();
                (c, v, Box::new(g) as Box<dyn Gradient>)
            }),
        ),
        (
            "half-gaussian on the prior's edge",
            Box::new(|| {
                let g = Edge::default();
                // start inside the support (the Laplace centre is on its edge)
                let (mut c, v) = g.laplace();
                c[0] = g.s0;
                (c, v, Box::new(g) as Box<dyn Gradient>)
            }),
        ),
    ];
    for (name, make) in &problems {
        let (c, v, g) = make();
        let names: Vec<String> = (0..c.len()).map(|i| format!("x{i}")).collect();
        let o = NutsOptions {
            warmup,
            draws,
            ..Default::default()
        };
        let r = run_nuts(&*g, &names, &c, &v, &o).map_err(sinfonia::error::Error::msg)?;
        println!("{name}");
        print!("{}", r.summary);
        let n = r.samples.len() as f64;
        let m0 = r.samples.iter().map(|x| x[0]).sum::<f64>() / n;
        println!("  mean of x0 {m0:.6e}");
    }
    Ok(())
}
