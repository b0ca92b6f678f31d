//! Why the shell projection fails on per-orbit windows (issue 16): a convergence study on
//! the paper's system. For windows of k orbits, the J2 map (`j2-exp`) is chained three ways
//! from z0 to 0.9 t_coal: unprojected, projected on its own flux targets (`+proj`), and
//! projected on the *true* targets (the window's energy and angular-momentum change along
//! the exact solution from the same start, DOP853 at rtol 1e-13: the oracle), and projected
//! on the targets of the Picard arc (`arc=picard`, one Picard iteration on the own arc). The phase
//! error of each chain against the truth, and the median relative error of the map's own
//! targets against the true ones, separate the targets from the projection's geometry.
//!
//! `cargo run --release --example projection_study [-- ARM [PICARD]]` (default `j2-exp`,
//! `picard`; `picard2` for two iterations).
use sinfonia::bench::registry::{self, Arm};
use sinfonia::error::Result;
use sinfonia::integrators::truth::{one_window, Truth};
use sinfonia::maps::chain::WindowRule;
use sinfonia::physics::projection::project_delta;
use sinfonia::physics::system::{ang_mom, energy, System};
use std::f64::consts::PI;

fn wrap(x: f64) -> f64 {
    x - 2.0 * PI * (x / (2.0 * PI)).round()
}

fn main() -> Result<()> {
    let arm = std::env::args().nth(1).unwrap_or_else(|| "j2-exp".into());
    // the Picard column's arc: picard (one iteration, default), picard2, picard3
    let pic = std::env::args().nth(2).unwrap_or_else(|| "picard".into());
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14)?;
    println!(
        "{arm}: phase error at the span's end (rad) and the own targets' median relative error"
    );
    println!("window    unprojected     +proj(own)   +proj(true)  +proj(picard)  own |ddE|/|dE|  |ddL|/|dL|  picard |ddE|/|dE|  |ddL|/|dL|");
    for k in [0.125, 0.25, 0.5, 1.0, 2.0] {
        let spec = |id: &str| registry::parse(&format!("{id}@{k}orbit"), &sys, &law);
        let (Arm::Map { map: plain, .. }, Arm::Map { map: proj, .. }, Arm::Map { map: picard, .. }) = (
            spec(&arm)?.built,
            spec(&format!("{arm}+proj"))?.built,
            spec(&format!("{arm}:arc={pic}+proj"))?.built,
        ) else {
            unreachable!("window maps")
        };
        let rule = WindowRule::Orbits(k);
        let mut out = Vec::new();
        let (mut rel_e, mut rel_l) = (Vec::new(), Vec::new());
        let (mut pic_e, mut pic_l) = (Vec::new(), Vec::new());
        for variant in 0..4 {
            let (mut z, mut t) = (sys.z0(), 0.0);
            loop {
                let h = rule.h(&z)?;
                if t + h > t_end {
                    break;
                }
                let w = plain.step(&z, h)?;
                z = match variant {
                    0 => w,
                    1 => {
                        let wp = proj.step(&z, h)?;
                        if k <= 2.0 {
                            // the own targets against the true ones (on the own chain)
                            let zt = one_window(&law, &z, h, 1e-13)?;
                            let (de_t, dl_t) =
                                (energy(&zt) - energy(&z), ang_mom(&zt) - ang_mom(&z));
                            let (de_m, dl_m) =
                                (energy(&wp) - energy(&z), ang_mom(&wp) - ang_mom(&z));
                            rel_e.push(((de_m - de_t) / de_t).abs());
                            rel_l.push(((dl_m - dl_t) / dl_t).abs());
                        }
                        wp
                    }
                    3 => {
                        let wp = picard.step(&z, h)?;
                        let zt = one_window(&law, &z, h, 1e-13)?;
                        let (de_t, dl_t) = (energy(&zt) - energy(&z), ang_mom(&zt) - ang_mom(&z));
                        let (de_m, dl_m) = (energy(&wp) - energy(&z), ang_mom(&wp) - ang_mom(&z));
                        pic_e.push(((de_m - de_t) / de_t).abs());
                        pic_l.push(((dl_m - dl_t) / dl_t).abs());
                        wp
                    }
                    _ => {
                        let zt = one_window(&law, &z, h, 1e-13)?;
                        let (de_t, dl_t) = (energy(&zt) - energy(&z), ang_mom(&zt) - ang_mom(&z));
                        project_delta(&z, de_t, dl_t, &w)?
                    }
                };
                t += h;
            }
            let err = wrap(z[1].atan2(z[0]) - truth.angle_at(t)?);
            out.push(err);
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        println!(
            "{k:>5} orb  {:>12.3e}  {:>12.3e}  {:>12.3e}  {:>12.3e}  {:>14.2e}  {:>10.2e}  {:>17.2e}  {:>10.2e}",
            out[0],
            out[1],
            out[2],
            out[3],
            med(&mut rel_e),
            med(&mut rel_l),
            med(&mut pic_e),
            med(&mut pic_l)
        );
    }
    Ok(())
}
