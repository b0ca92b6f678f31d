//! The residual ladder's controlled experiment on training length (issue 34): the paper's
//! window ladder (its Fig. "ladder", Sec. 4.3) trains one residual generator on the
//! `exp(chi1)` base with the window drawn log-uniformly from T_isco to 4 orbits and chains it
//! at T_isco, 1/4, 1/2, 1, 2 and 4 orbits per window (0.126 rad at 4 orbits, median of three
//! seeds, band 1.06x; 1.0e-2 at one orbit, 3.3e-2 at two). This trains `nn-j2-ladder` (the
//! shipped configuration, or with its distillation's Adam steps replaced by STEPS, the cosine
//! schedule stretched to it) for each seed and prints, per rung, the chained phase error over
//! the paper's span (0.9 t_coal) of the trained network and of the network-off map
//! (the id's base, `j2-exp1` unless `base=...`), with the held-out pointwise loss; then the median and band over the seeds per
//! rung. With the shipped step count the final networks are checked bit for bit against the
//! shipped files.
//!
//! `cargo run --release --example ladder_steps [-- ID [SEEDS [STEPS [N_TRAIN]]]]` (default
//! `nn-j2-ladder 1,2,3`, the shipped step count on 8,192 training states; ID any ladder id
//! without window or seed, e.g. `nn-j2-ladder:base=exp,secular`, whose final network, after
//! the secular fine-tune where it has one, is chained; about a minute per seed on 2 cores, most of it the T_isco rung's
//! 76,000 windows and the training data's 4-orbit truth solves).

use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::nn::train::train;
use sinfonia::maps::nn::{NnId, NnJ2, ResidualField};
use sinfonia::maps::WindowMap;
use sinfonia::physics::system::System;
use std::sync::Arc;

#[path = "support/mod.rs"]
mod support;

const RUNGS: [&str; 6] = ["isco", "0.25orbit", "0.5orbit", "orbit", "2orbit", "4orbit"];

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let id = args
        .first()
        .cloned()
        .unwrap_or_else(|| "nn-j2-ladder".to_string());
    let args = &args[args.len().min(1)..];
    let seeds = support::seeds(args.first());
    let steps: Option<usize> = args.get(1).map(|s| s.parse().expect("STEPS"));
    let n_train: Option<usize> = args.get(2).map(|s| s.parse().expect("N_TRAIN"));
    let sys = System::paper();
    let law = sys.vacuum();
    let frac = 0.9;
    let t_end = sys.t_end(frac);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14)?;
    let rules: Vec<WindowRule> = RUNGS
        .iter()
        .map(|r| WindowRule::parse(r, &sys))
        .collect::<sinfonia::error::Result<_>>()?;
    let chained = |m: &dyn WindowMap<f64>, rule: &WindowRule| -> Option<f64> {
        let ch = chain::run(m, rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w)).ok()?;
        let s = score(&sys, &ch.t, &ch.z, &truth, frac).ok()?;
        (s.trk >= 1.0).then_some(s.dphi_rad)
    };
    let fmt = |x: Option<f64>| x.map_or("lost".to_string(), |v| format!("{v:+.3e}"));
    // the network-off map: the id's base (exp1, the paper's, unless base=...)
    let off = NnId::parse(&NnId::with_seed(&id, 1), &sys, &WindowRule::Orbits(1.0))?
        .cfg
        .base_map(&law)?;
    let off_name = off.id();
    let off_row: Vec<Option<f64>> = rules.iter().map(|r| chained(&off, r)).collect();
    print!("{:>10} {:>6} {:>10}", "map", "steps", "pointwise");
    for r in RUNGS {
        print!(" {r:>11}");
    }
    println!();
    print!("{:>10} {:>6} {:>10}", off_name, "-", "-");
    for x in &off_row {
        print!(" {:>11}", fmt(*x));
    }
    println!();
    let mut per_rung: Vec<Vec<f64>> = vec![Vec::new(); RUNGS.len()];
    for &seed in &seeds {
        // the ladder's id needs a window it covers; its network serves every rung
        let seeded = NnId::with_seed(&id, seed);
        let mut nn = NnId::parse(&seeded, &sys, &WindowRule::Orbits(1.0))?;
        if let Some(k) = steps {
            nn.cfg.steps = k;
        }
        if let Some(n) = n_train {
            nn.cfg.n_train = n;
        }
        let t0 = std::time::Instant::now();
        let (w, rep) = train(&sys, &law, &nn.cfg, &|_, _, _, _| {})?;
        let wall = t0.elapsed().as_secs_f64();
        let mut map = nn.cfg.base_map(&law)?;
        map.residual = Some(Arc::new(ResidualField::from_weights(&w)?));
        print!(
            "{:>10} {:>6} {:>10.3e}",
            format!("seed {seed}"),
            nn.cfg.steps,
            rep.val_loss
        );
        for (k, r) in rules.iter().enumerate() {
            let x = chained(&map, r);
            if let Some(v) = x {
                per_rung[k].push(v.abs());
            }
            print!(" {:>11}", fmt(x));
        }
        println!();
        let check = if steps.is_none() && n_train.is_none() {
            let shipped = NnJ2::from_id(&seeded, &sys, &law, &WindowRule::Orbits(1.0))?;
            let same = shipped
                .map
                .residual
                .as_ref()
                .is_some_and(|f| f.net.params() == w.net.params());
            if same {
                "; bit-identical to the shipped file"
            } else {
                "; DIFFERS from the shipped file"
            }
        } else {
            ""
        };
        println!("seed {seed}: trained in {wall:.0} s{check}");
    }
    print!("{:>10} {:>6} {:>10}", "median", "", "");
    for v in &per_rung {
        if v.is_empty() {
            print!(" {:>11}", "lost");
        } else {
            print!(" {:>11.3e}", support::median(v.clone()));
        }
    }
    println!();
    print!("{:>10} {:>6} {:>10}", "band", "", "");
    for v in &per_rung {
        if v.is_empty() {
            print!(" {:>11}", "-");
        } else {
            print!(" {:>10.2}x", support::band(v));
        }
    }
    println!();
    Ok(())
}
