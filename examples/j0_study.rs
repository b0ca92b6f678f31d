//! SINFONIA-J0 training probe: trains the plain and interaction-picture doubled-space flows
//! for a given number of Adam steps and prints the held-out one-window error against h
//! (slope and the plain-to-IP ratio). `cargo run --release --example j0_study -- [steps]
//! [seed] [width] [layers] [lr0]`; the shipped networks are `sinfonia train nn-j0@isco` / `nn-j0-ip@isco`.
use sinfonia::maps::nn::j0::{train, J0Config, Variant};
use sinfonia::physics::system::System;

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(600);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let width: Option<usize> = args.get(3).and_then(|s| s.parse().ok());
    let layers: Option<usize> = args.get(4).and_then(|s| s.parse().ok());
    let lr0: Option<f64> = args.get(5).and_then(|s| s.parse().ok());
    let sys = System::paper();
    let law = sys.vacuum();
    let mut errs = Vec::new();
    for v in [Variant::Plain, Variant::Ip] {
        let d = J0Config::new(v, seed);
        let cfg = J0Config {
            steps,
            width: width.unwrap_or(d.width),
            layers: layers.unwrap_or(d.layers),
            lr0: lr0.unwrap_or(d.lr0),
            ..d
        };
        let (_, r) = train(&sys, &law, &cfg, &|s, n, l| {
            eprintln!("  {v:?} {s}/{n} loss {l:.3e}")
        })?;
        println!(
            "{v:?}: {:.1} s, residual {:.3e}, slope {:.2}, field error {:.2e}",
            r.wall_s, r.val_residual, r.slope, r.field_error
        );
        for (h, e) in &r.one_window {
            println!("    h = {h:.5}: one-window error {e:.3e}");
        }
        errs.push(r.one_window.last().unwrap().1);
    }
    println!("plain / IP at T_isco: {:.1}", errs[0] / errs[1]);
    Ok(())
}
