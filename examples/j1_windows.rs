//! Issue 34's controlled experiment on the learned J1 remainder's training windows. The
//! explanation on record for the J1 rows trailing the paper (ours 2.5e-5 rad projected against
//! 3.1e-6): the remainder `T_true - T5` of a window of length h is `h^6 z_6 + h^7 z_7 + ...`,
//! so its shape changes with h through the h^7 term, which a network with no time input cannot
//! follow over the paper's windows `h in [T_isco/4, T_isco]`. Switching that one thing, every
//! training window is T_isco (the deployment window: `h_lo_frac = 1`, so the shape has one h
//! to fit), and everything else kept (states, objective, 20,000 Adam steps, schedule, network,
//! seeds), this trains both variants for each seed and objective and chains each over the
//! paper's span at T_isco, with and without the shell projection, beside the held-out
//! one-window error (relative to the Taylor-5 remainder, on the variant's own windows). A
//! second switch, where the projection takes its flux targets: on the Taylor-5 arc (`arc=t5`,
//! the row before this experiment) or on the learned map's own arc (the paper's wording,
//! "along the map's own window arc"; `arc=own`, now the default): column `own arc`.
//!
//! `cargo run --release --example j1_windows [-- SEEDS OBJ]` (default `1,2,3 ode`; OBJ `ode`
//! or `distill`; about a minute per training on 2 cores).

use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::nn::field::InputBox;
use sinfonia::maps::nn::j1::{train, J1NnConfig, NnJ1, Objective};
use sinfonia::physics::system::System;
use std::sync::Arc;

#[path = "support/mod.rs"]
mod support;

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds = support::seeds(args.first());
    let obj = match args.get(1).map(String::as_str).unwrap_or("ode") {
        "ode" => Objective::Ode,
        "distill" => Objective::Distill,
        o => panic!("OBJ: ode or distill, not {o}"),
    };
    let sys = System::paper();
    let law = sys.vacuum();
    let frac = 0.9;
    let t_end = sys.t_end(frac);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14)?;
    let rule = WindowRule::parse("isco", &sys)?;
    let chained = |m: &NnJ1| -> String {
        let run = chain::run(m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w))
            .and_then(|ch| score(&sys, &ch.t, &ch.z, &truth, frac));
        match run {
            Ok(s) if s.trk >= 1.0 => format!("{:+.3e}", s.dphi_rad),
            Ok(s) => format!("lost ({:.0}%)", 100.0 * s.trk),
            Err(e) => format!("failed: {e}"),
        }
    };
    println!(
        "{:>4} {:>22} {:>9} {:>12} {:>12} {:>12} {:>12}",
        "seed", "training windows", "train s", "held-out", "chained", "projected", "own arc"
    );
    for &seed in &seeds {
        for (what, lo) in [("[T_isco/4, T_isco]", 0.25), ("T_isco only", 1.0)] {
            let mut cfg = J1NnConfig::new(obj, seed);
            cfg.h_lo_frac = lo;
            let (w, rep) = train(&sys, &law, &cfg, &|_, _, _| {})?;
            let e = &w.extra;
            let mut m = NnJ1 {
                id: format!("nn-j1-rem h_lo_frac={lo} seed={seed}"),
                law,
                net: Arc::new(w.net.clone()),
                input: InputBox {
                    lo: [e[0], e[1], e[2]],
                    hi: [e[3], e[4], e[5]],
                    lnk: None,
                },
                proj: false,
                own_arc: false,
            };
            let plain = chained(&m);
            m.proj = true;
            let proj = chained(&m);
            m.own_arc = true;
            let own = chained(&m);
            println!(
                "{seed:>4} {what:>22} {:>9.1} {:>12.3e} {plain:>12} {proj:>12} {own:>12}",
                rep.wall_s, rep.val_rel_error
            );
        }
    }
    Ok(())
}
