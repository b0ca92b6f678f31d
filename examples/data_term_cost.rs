//! The likelihood's data term on its own (issue 31.1): one chi^2 by the data's moments and
//! by the per-sample sum, less the forward model's chain (timed alone), at the paper's
//! injection sampled every T_isco (76,143 samples, the shipped fits/paper-drag-noise.toml)
//! and every T_isco / 10 (761,424), for one-orbit and eighth-orbit windows of j2-exp. One
//! thread, medians of 15 timings.
//! `cargo run --release --example data_term_cost`.

use sinfonia::inference::analysis::noisy;
use sinfonia::inference::analysis::prepare::prepare;
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::maps::chain::WindowRule;
use std::time::Instant;

fn median(mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[7]
}

fn main() -> sinfonia::error::Result<()> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let text = std::fs::read_to_string(dir.join("paper-drag-noise.toml"))
        .map_err(|e| sinfonia::error::Error::msg(e.to_string()))?;
    println!(
        "{:>8} {:>10} {:>9} {:>10} {:>10} {:>11} {:>11} {:>11}",
        "samples", "window", "windows", "chain ms", "sum ms", "moments ms", "data sum", "data mom"
    );
    for dt in ["1.0", "0.1"] {
        let spec = text.replace("dt_isco = 1.0", &format!("dt_isco = {dt}"));
        let plan = FitPlan::parse(&spec, "paper-drag-noise.toml (dt_isco edited)")?;
        let prep0 = prepare(&plan, &dir, None)?;
        let lp = plan.likelihood.as_ref().unwrap();
        let data = noisy::samples(&prep0.data, lp, plan.t_end)?;
        for k in [1.0, 0.125] {
            let mut prep = prep0.clone();
            prep.forward.rule = WindowRule::Orbits(k);
            let mut j = noisy::joint_model(&plan, &prep, lp, &data)?;
            j.base[0] = (3e-8f64).ln();
            j.base[1] = 1.0;
            let x = j.start();
            let full = j.full(&x);
            let n = j.n();
            assert!(j.uses_moments());
            let windows = j.chain::<f64>(&full, n)?.windows();
            let (a, b) = (j.chi2(&x, n)?, j.chi2_per_sample(&x, n)?);
            let chain = median(|| {
                j.chain::<f64>(&full, n).unwrap();
            });
            let sum = median(|| {
                j.chi2_per_sample(&x, n).unwrap();
            });
            let mom = median(|| {
                j.chi2(&x, n).unwrap();
            });
            println!(
                "{n:>8} {:>10} {windows:>9} {chain:>10.2} {sum:>9.2} {mom:>11.2} {:>11.2} {:>11.2}   (chi2 {b:.4}, moments off by {:.1e})",
                format!("{k}orbit"),
                sum - chain,
                mom - chain,
                (a - b) / b
            );
        }
    }
    Ok(())
}
