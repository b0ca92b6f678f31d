//! The J1 (Taylor) and J2K (Koopman/EDMD) rows of SPEC Table 1, scored by the bench protocol
//! against the DOP853 truth, with three J2K data draws per degree (median and band) and the
//! training cost. `cargo run --release --example j1_j2k_table`.

use sinfonia::bench::run_row;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::j2k::DEFAULT_SEED;
use sinfonia::physics::system::System;

fn main() {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14).expect("truth");
    let loose = Truth::solve(&sys, &law, t_end, 1e-13).expect("truth");
    let truth_err = (loose.phase_at(t_end).unwrap() - truth.phase_at(t_end).unwrap()).abs();
    println!("truth DOP853 rtol 1e-14, self-error {truth_err:.2e} rad\n");
    let row = |id: &str| run_row(id, &sys, &law, &truth, truth_err, 0.9);
    println!(
        "{:<24} {:>12} {:>7} {:>10}   reference",
        "arm", "dphi [rad]", "trk", "us/window"
    );
    for (id, spec) in [
        ("j1-taylor7+proj@isco", "SPEC 5.8e-8 (truth-limited)"),
        ("j1-taylor7@isco", "SPEC 6.63e-3"),
        ("j1-taylor5+proj@isco", "SPEC 1.34e-4"),
        (
            "j1-taylor5@isco",
            "SPEC 1.02 (= the continued value wrapped by 2 pi k)",
        ),
        ("j2k-identity@isco", "paper 2504 rad"),
        ("j2k-identity+proj@isco", "paper 2232 rad, trk 43%"),
        (
            "j2k-identity+proj-mid@isco",
            "SPEC's J2 V=0 check 4.1e-2, trk 100%",
        ),
    ] {
        match row(id) {
            Ok(r) => println!(
                "{:<24} {:>12.3e} {:>6.1}% {:>10.2}   {spec}",
                id,
                r.dphi_rad,
                100.0 * r.trk,
                r.us_per_window
            ),
            Err(e) => println!("{id}: {e}"),
        }
    }
    let raw = ["5.4", "1.04", "0.17", "1.07e-2", "9.8e-5"];
    let proj = ["3.4e-5", "2.4e-6", "1.1e-6", "6.1e-7", "7.2e-7"];
    for (i, d) in [2, 4, 6, 8, 10].into_iter().enumerate() {
        for (suffix, paper) in [("", raw[i]), ("+proj", proj[i]), ("+proj-mid", "-")] {
            let mut dphi = Vec::new();
            let mut trk: f64 = 1.0;
            let mut us = f64::NAN;
            for s in 0..3 {
                let id = format!("j2k-d{d}{suffix}:seed={}", DEFAULT_SEED + s);
                match row(&format!("{id}@isco")) {
                    Ok(r) => {
                        dphi.push(r.dphi_rad.abs());
                        trk = trk.min(r.trk);
                        if s == 0 {
                            us = r.us_per_window;
                        }
                    }
                    Err(e) => println!("{id}: {e}"),
                }
            }
            dphi.sort_by(f64::total_cmp);
            let med = dphi.get(dphi.len() / 2).copied().unwrap_or(f64::NAN);
            let band = dphi
                .last()
                .zip(dphi.first())
                .map(|(a, b)| a / b)
                .unwrap_or(f64::NAN);
            println!(
                "{:<24} {:>12.3e} {:>6.1}% {:>10.2}   paper {paper}; three draws, band {band:.2}x",
                format!("j2k-d{d}{suffix}"),
                med,
                100.0 * trk,
                us
            );
        }
    }
    // training cost (the cache makes repeated runs cheap: force a fresh seed for a cold figure)
    let mut cfg = sinfonia::maps::j2k::J2kConfig::new(&sys, 8);
    cfg.seed = DEFAULT_SEED + 1000 + std::process::id() as u64;
    cfg.cache_dir =
        Some(std::env::temp_dir().join(format!("sinfonia-j2k-timing-{}", std::process::id())));
    match sinfonia::maps::j2k::J2k::train(&sys, &law, &cfg) {
        Ok(m) => println!(
            "\nJ2K d = 8 training, cold: {:.2} s ({:.2} s for 32,768 W_true solves, {:.2} s least squares), residual {:.2e}",
            m.train_seconds, m.data_seconds, m.fit_seconds, m.residual
        ),
        Err(e) => println!("J2K training failed: {e}"),
    }
    if let Some(d) = cfg.cache_dir {
        let _ = std::fs::remove_dir_all(d);
    }
}
