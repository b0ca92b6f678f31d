//! Cost of one chained inspiral of a map arm on the paper's system (issue 16, items 3 and
//! 5): the landscape's unit of work. Chains `arm@window` (default `j2-exp@orbit`, the
//! shipped fit's model, drag in the generator at the paper's kappa = 3e-8, p = 1) over 0.9
//! t_coal on one thread, and prints the median of `runs` timings, the per-window cost and
//! the end phase (so that a faster kernel can be checked against the old one to the bit).
//! `cargo run --release --example chain_cost [-- ARM@WINDOW [RUNS [KAPPA P]]]` (the drag of
//! one landscape cell; default the paper's).

use sinfonia::inference::model::forward::{Entry, Forward};
use sinfonia::inference::model::rates::{PowerLaw, Rate};
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::VacuumArm;
use sinfonia::physics::system::System;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let id = args.first().map(String::as_str).unwrap_or("j2-exp@orbit");
    let runs: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(9);
    let (arm_id, window) = id.split_once('@').expect("ARM@WINDOW");
    let sys = System::paper();
    let rule = WindowRule::parse(window, &sys).expect("window");
    let arm = VacuumArm::from_id(arm_id, &sys, sys.vacuum(), &rule).expect("arm");
    let fwd = Forward {
        sys,
        arm,
        rule,
        entry: Entry::Generator,
        rate: Rate::PowerLaw,
        t_end: sys.t_end(0.9),
        outward: false,
    };
    let kappa: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3e-8);
    let p: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let theta = PowerLaw::theta(kappa, p);
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let ch = fwd.chain::<f64>(Some(&theta)).expect("chain");
        times.push(t.elapsed().as_secs_f64());
        last = Some(ch);
    }
    times.sort_by(f64::total_cmp);
    let ch = last.unwrap();
    let n = ch.windows();
    let z = ch.z[n];
    let med = times[runs / 2];
    println!(
        "{id}: {n} windows, median {:.2} ms per inspiral ({:.3} us/window; min {:.2} ms) over {runs} runs; end state {:?}, angle {:.15e}",
        med * 1e3,
        med * 1e6 / n as f64,
        times[0] * 1e3,
        z,
        z[1].atan2(z[0])
    );
}
