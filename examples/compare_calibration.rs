//! Is `sinfonia compare`'s model choice calibrated? (issue 33: a PP calibration of compare.)
//! Injections drawn from the models' own priors: with probability 1/2 the vacuum, else the
//! power law with kappa log-uniform on [1e-9, 1e-5] and p uniform on [-2, 6] (the priors of
//! `tests/fixtures/sample-short.toml`, 10% of t_coal, sigma = 1e-2 rad, the vacuum's phi0,
//! time scale and eps free with its priors), each with its own noise draw; `compare` (vacuum
//! against power-law, Laplace's evidences) on each. If the evidences are right, the posterior
//! probability of the drag, `P = 1 / (1 + exp(-ln BF))` with equal prior odds, is calibrated:
//! among the draws given P in a bin, the fraction that truly carry a drag is P. Printed: the
//! reliability table (bins of P, the mean P, the fraction with a drag, the count and the
//! binomial error of that fraction), over every draw and over the draws where both evidences
//! passed their checks; and the confusion of truth against the model named best (a row that
//! failed its checks is never named best; a draw with neither passing has no choice).
//!
//! `cargo run --release --example compare_calibration [-- N [SEED [auto]]]` (default 100
//! draws, seed 1, Laplace's evidences: about 0.1 s per draw on 2 cores; `auto`: the evidences
//! by `--sampler auto`, 10-60 s per draw).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sinfonia::inference::analysis::compare::{compare, Method, ModelName};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::sampling::SamplerKind;
use std::path::Path;

struct Draw {
    drag: bool,
    ln_bf: Option<f64>,
    trusted: bool,
    best: Option<String>,
}

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args.first().map_or(100, |s| s.parse().expect("N"));
    let seed: u64 = args.get(1).map_or(1, |s| s.parse().expect("SEED"));
    let method = match args.get(2).map(String::as_str) {
        None | Some("laplace") => Method::Laplace,
        Some("auto") => Method::Sampler(SamplerKind::Auto),
        Some(m) => panic!("METHOD: laplace or auto, not {m}"),
    };
    let fixture = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sample-short.toml"),
    )
    .expect("tests/fixtures/sample-short.toml");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws = Vec::with_capacity(n);
    let mut failed = 0usize;
    let t0 = std::time::Instant::now();
    for i in 0..n {
        let drag = rng.random::<f64>() < 0.5;
        let kappa = (1e-9f64.ln() + (1e-5f64.ln() - 1e-9f64.ln()) * rng.random::<f64>()).exp();
        let p = -2.0 + 8.0 * rng.random::<f64>();
        let (k, pp) = if drag { (kappa, p) } else { (0.0, 1.0) };
        let spec = fixture
            .replace(
                "kappa = 3e-6\np = 1.0\n",
                &format!("kappa = {k:e}\np = {pp}\n"),
            )
            .replace(
                "[noise]\nsigma = 1e-2\n",
                &format!("[noise]\nsigma = 1e-2\nseed = {}\n", 1000 * seed + i as u64),
            );
        assert!(spec.contains("seed = "), "the fixture changed");
        let plan = FitPlan::parse(&spec, &format!("<draw {i}>"))?;
        let run =
            sinfonia::cli::fit::prepare_quiet(&plan, Path::new("."), None).and_then(|(prep, _)| {
                compare(
                    &plan,
                    &prep,
                    &[ModelName::Vacuum, ModelName::PowerLaw],
                    method,
                    Some(seed + i as u64),
                    &|_| {},
                )
            });
        // a drag that plunges the binary inside the span is no history to compare
        let run = match run {
            Ok(r) => r,
            Err(e) => {
                println!("draw {i:>3}: kappa {k:.3e} p {pp:+.2}: not compared: {e}");
                failed += 1;
                continue;
            }
        };
        let r = &run.report;
        let (v, d) = (&r.models[0], &r.models[1]);
        let ln_bf = match (d.ln_evidence, v.ln_evidence) {
            (Some(a), Some(b)) => Some(a - b),
            _ => None,
        };
        println!(
            "draw {i:>3}: {} kappa {:.3e} p {:+.2}: ln BF {} (drag {}, vacuum {}), best {}",
            if drag { "drag  " } else { "vacuum" },
            k,
            pp,
            ln_bf.map_or("-".into(), |x| format!("{x:+.2}")),
            if d.converged { "passed" } else { "FAILED" },
            if v.converged { "passed" } else { "FAILED" },
            r.best.as_deref().unwrap_or("none")
        );
        draws.push(Draw {
            drag,
            ln_bf,
            trusted: d.converged && v.converged,
            best: r.best.clone(),
        });
    }
    let wall = t0.elapsed().as_secs_f64();
    let edges = [0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0 + 1e-12];
    for (what, pick) in [
        (
            "every draw with both evidences",
            (|d: &Draw| d.ln_bf.is_some()) as fn(&Draw) -> bool,
        ),
        ("draws where both passed their checks", |d: &Draw| {
            d.trusted && d.ln_bf.is_some()
        }),
    ] {
        println!("\nreliability, {what}:");
        println!(
            "{:>13} {:>8} {:>10} {:>6} {:>8}",
            "P(drag) bin", "mean P", "drag frac", "count", "+-"
        );
        for w in edges.windows(2) {
            let sel: Vec<(f64, bool)> = draws
                .iter()
                .filter(|d| pick(d))
                .map(|d| (1.0 / (1.0 + (-d.ln_bf.unwrap()).exp()), d.drag))
                .filter(|(pr, _)| *pr >= w[0] && *pr < w[1])
                .collect();
            if sel.is_empty() {
                continue;
            }
            let m = sel.len() as f64;
            let mean_p = sel.iter().map(|x| x.0).sum::<f64>() / m;
            let frac = sel.iter().filter(|x| x.1).count() as f64 / m;
            let err = (mean_p * (1.0 - mean_p) / m).sqrt();
            println!(
                "{:>5.2} .. {:<5.2} {:>8.3} {:>10.3} {:>6} {:>8.3}",
                w[0],
                w[1].min(1.0),
                mean_p,
                frac,
                sel.len(),
                err
            );
        }
    }
    let count = |drag: bool, best: Option<&str>| {
        draws
            .iter()
            .filter(|d| d.drag == drag && d.best.as_deref() == best)
            .count()
    };
    println!("\nconfusion (truth: best power-law / vacuum / none):");
    for (name, drag) in [("drag", true), ("vacuum", false)] {
        println!(
            "  {name:>6}: {} / {} / {}",
            count(drag, Some("power-law")),
            count(drag, Some("vacuum")),
            count(drag, None)
        );
    }
    println!("\n{n} draws ({failed} not compared) in {wall:.0} s");
    Ok(())
}
