//! Does the secular-aware diagnostic order the seeds? For every shipped one-map-per-orbit
//! learned J2 file (and each network-off base): the panel-predicted accumulated phase
//! `(dphi_E, dphi_L)` (48 quasi-circular one-window solves, no chain; see
//! `maps::nn::secular`) beside the chained phase error over the paper's span against the
//! DOP853 truth, and the held-out pointwise loss stored in the file. Run with
//! `cargo run --release --example secular_order` (about a minute on 2 cores).

use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::J2;
use sinfonia::maps::nn::secular::Panel;
use sinfonia::maps::nn::train::{w_true, Base};
use sinfonia::maps::nn::{load_weights, NnId, NnJ2};
use sinfonia::maps::WindowMap;
use sinfonia::physics::system::{t_orb, State, System};

fn main() -> sinfonia::error::Result<()> {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14)?;
    let panel = Panel::new(&sys, 0.9, 48, t_orb, |z, h| w_true(&law, z, h))?;
    let rule = WindowRule::Orbits(1.0);
    let chained = |m: &dyn WindowMap<f64>| -> sinfonia::error::Result<f64> {
        let ch = chain::run(m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w))?;
        Ok(score(&sys, &ch.t, &ch.z, &truth, 0.9)?.dphi_rad)
    };
    let predict = |m: &J2<f64>| -> sinfonia::error::Result<(f64, f64)> {
        let u: Vec<State> = panel
            .z
            .iter()
            .zip(&panel.h)
            .map(|(z, &h)| m.ip_endpoint(z, h))
            .collect::<sinfonia::error::Result<_>>()?;
        Ok(panel.predicted(&u))
    };
    println!(
        "{:<44} {:>11} {:>11} {:>11} {:>12}",
        "arm @orbit", "pred dphi_E", "pred dphi_L", "chained", "pointwise"
    );
    for base in [Base::Exp1, Base::Omega21, Base::Exp, Base::Omega2] {
        let off = J2::from_id(&base.j2_id(), law)?;
        let (pe, pl) = predict(&off)?;
        println!(
            "{:<44} {pe:>11.3e} {pl:>11.3e} {:>11.3e} {:>12}",
            base.j2_id(),
            chained(&off)?,
            "-"
        );
        for secular in [false, true] {
            for seed in 1..=3 {
                let id = format!(
                    "nn-j2-res:base={}{},seed={seed}",
                    base.name(),
                    if secular { ",secular" } else { "" }
                );
                let arm = NnJ2::from_id(&id, &sys, &law, &rule)?;
                let nn = NnId::parse(&id, &sys, &rule)?;
                let w = load_weights(&sys, &law, &nn.cfg)?;
                // the stored held-out own-exponential loss (last side value)
                let pointwise = w.extra[w.extra.len() - 1];
                let (pe, pl) = predict(&arm.map)?;
                println!(
                    "{id:<44} {pe:>11.3e} {pl:>11.3e} {:>11.3e} {pointwise:>12.3e}",
                    chained(&arm)?
                );
            }
        }
    }
    Ok(())
}
