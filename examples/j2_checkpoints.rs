//! The unconstrained SINFONIA-J2's chained error is a lottery over checkpoints, the paper says
//! (Table 1: 0.81 rad with a 366x band over three checkpoints; Sec. 5: across nine
//! generators distilled against the exact one-window map the pointwise error is
//! anti-correlated with the chained outcome, and the radially integrated signed energy-rate
//! defect orders them). This trains the whole-generator arm `nn-j2@isco` (the shipped
//! configuration) for each seed, takes a checkpoint every `steps / N` distillation steps
//! (`maps::nn::train::train_observed`; the final weights are the shipped file's bits, checked
//! here by chaining the shipped seed beside the last checkpoint), and for every checkpoint
//! prints the held-out pointwise loss, the secular panel's predicted accumulated phase
//! `(dphi_E, dphi_L)`, and the chained phase error over the paper's span (0.9 t_coal, one
//! window per T_isco) unprojected and with the shell projection applied to the same weights.
//! Then the Spearman rank correlations of |chained| with the pointwise loss and with the
//! panel's |prediction|, and the median and band of the last checkpoints.
//!
//! `cargo run --release --example j2_checkpoints [-- SEEDS N [STEPS]]` (default `1,2,3 9`;
//! about 2 minutes on 2 cores: training, then two chains of 76,000 windows per checkpoint).
//! STEPS replaces the distillation's 6,000 Adam steps (the cosine schedule stretched to it):
//! the controlled experiment on training length (the shipped-file check is then skipped).

use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::{Arc as TargetArc, J2};
use sinfonia::maps::nn::train::{train_observed, Checkpoint};
use sinfonia::maps::nn::{NnId, NnJ2};
use sinfonia::maps::WindowMap;
use sinfonia::physics::system::System;

#[path = "support/mod.rs"]
mod support;

struct Row {
    seed: u64,
    step: usize,
    val_loss: f64,
    pred: (f64, f64),
    chained: Option<f64>,
    projected: Option<f64>,
}

/// Ranks (average ranks for ties), for Spearman's coefficient.
fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            r[idx[k]] = avg;
        }
        i = j + 1;
    }
    r
}

fn spearman(x: &[f64], y: &[f64]) -> f64 {
    let (rx, ry) = (ranks(x), ranks(y));
    let n = rx.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    sxy / (sxx * syy).sqrt()
}

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds = support::seeds(args.first());
    let n: usize = args.get(1).map(|s| s.parse().expect("N")).unwrap_or(9);
    let steps: Option<usize> = args.get(2).map(|s| s.parse().expect("STEPS"));
    let sys = System::paper();
    let law = sys.vacuum();
    let frac = 0.9;
    let t_end = sys.t_end(frac);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14)?;
    let rule = WindowRule::parse("isco", &sys)?;
    let chained = |m: &dyn WindowMap<f64>| -> Option<f64> {
        let ch = chain::run(m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w)).ok()?;
        let s = score(&sys, &ch.t, &ch.z, &truth, frac).ok()?;
        (s.trk >= 1.0).then_some(s.dphi_rad)
    };
    let projected = |m: &J2<f64>| -> Option<f64> {
        let mut p = m.clone();
        p.proj = Some(TargetArc::Own);
        chained(&p)
    };
    let fmt = |x: Option<f64>| x.map_or("lost".to_string(), |v| format!("{v:+.3e}"));
    println!(
        "{:>4} {:>6} {:>11} {:>11} {:>11} {:>11} {:>11}",
        "seed", "step", "pointwise", "pred dphi_E", "pred dphi_L", "chained", "projected"
    );
    let mut rows: Vec<Row> = Vec::new();
    for &seed in &seeds {
        let mut nn = NnId::parse(&format!("nn-j2:seed={seed}"), &sys, &rule)?;
        if let Some(k) = steps {
            nn.cfg.steps = k;
        }
        let every = (nn.cfg.steps / n).max(1);
        let t0 = std::time::Instant::now();
        let mut observe = |c: Checkpoint| -> sinfonia::error::Result<()> {
            let r = Row {
                seed,
                step: c.step,
                val_loss: c.val_loss,
                pred: c.secular,
                chained: chained(&c.map),
                projected: projected(&c.map),
            };
            println!(
                "{:>4} {:>6} {:>11.3e} {:>+11.3e} {:>+11.3e} {:>11} {:>11}",
                r.seed,
                r.step,
                r.val_loss,
                r.pred.0,
                r.pred.1,
                fmt(r.chained),
                fmt(r.projected)
            );
            rows.push(r);
            Ok(())
        };
        let (w, _) = train_observed(&sys, &law, &nn.cfg, &|_, _, _, _| {}, every, &mut observe)?;
        if steps.is_some() {
            println!(
                "seed {seed}: {:.0} s with checkpoints",
                t0.elapsed().as_secs_f64()
            );
            continue;
        }
        // the run is the shipped one: the same key and network as the shipped file
        let shipped = NnJ2::from_id(&format!("nn-j2:seed={seed}"), &sys, &law, &rule)?;
        let same = shipped
            .map
            .residual
            .as_ref()
            .is_some_and(|f| f.net.params() == w.net.params());
        println!(
            "seed {seed}: {:.0} s with checkpoints; final network {} the shipped file's",
            t0.elapsed().as_secs_f64(),
            if same {
                "bit-identical to"
            } else {
                "DIFFERS from"
            }
        );
    }
    let ok: Vec<&Row> = rows.iter().filter(|r| r.chained.is_some()).collect();
    let abs_c: Vec<f64> = ok.iter().map(|r| r.chained.unwrap().abs()).collect();
    let val: Vec<f64> = ok.iter().map(|r| r.val_loss).collect();
    let pe: Vec<f64> = ok.iter().map(|r| r.pred.0.abs()).collect();
    let pl: Vec<f64> = ok.iter().map(|r| r.pred.1.abs()).collect();
    println!(
        "{} checkpoints chained ({} lost); Spearman rank correlation of |chained| with: pointwise {:+.2}, |pred dphi_E| {:+.2}, |pred dphi_L| {:+.2}",
        ok.len(),
        rows.len() - ok.len(),
        spearman(&abs_c, &val),
        spearman(&abs_c, &pe),
        spearman(&abs_c, &pl)
    );
    let last = rows.iter().map(|r| r.step).max().unwrap_or(0);
    for (what, pick) in [
        (
            "unprojected",
            (|r: &Row| r.chained) as fn(&Row) -> Option<f64>,
        ),
        ("projected", |r: &Row| r.projected),
    ] {
        let fin: Vec<f64> = rows
            .iter()
            .filter(|r| r.step == last)
            .filter_map(|r| pick(r).map(f64::abs))
            .collect();
        let all: Vec<f64> = rows.iter().filter_map(|r| pick(r).map(f64::abs)).collect();
        if fin.is_empty() || all.is_empty() {
            continue;
        }
        let band = support::band;
        println!(
            "{what}: final checkpoints median {:.3e} rad, band {:.1}x; all checkpoints median {:.3e}, band {:.1}x",
            support::median(fin.clone()),
            band(&fin),
            support::median(all.clone()),
            band(&all)
        );
    }
    Ok(())
}
