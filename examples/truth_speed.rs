//! Times the vacuum truth (DOP853, rtol 1e-13, dense output) over 0 .. 0.9 t_coal, median
//! of 5 runs, and reports its self-error against rtol 1e-14 (SPEC 2: ~1e-7 rad).
//!
//! `cargo run --release --example truth_speed`

use sinfonia::integrators::truth::Truth;
use sinfonia::physics::system::System;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let mut walls = Vec::new();
    let mut last = None;
    for _ in 0..5 {
        let tr = Truth::solve(&sys, &law, t_end, 1e-13)?;
        walls.push(tr.wall_s);
        last = Some(tr);
    }
    walls.sort_by(|a, b| a.total_cmp(b));
    let tr = last.expect("five runs");
    let phi13 = tr.phase_at(t_end)?;
    println!(
        "vacuum truth, DOP853 rtol 1e-13 (atol {:.0e}), t_end = {t_end}",
        tr.atol
    );
    println!(
        "  wall (median of 5): {:.4} s   (runs: {:?})",
        walls[2], walls
    );
    println!(
        "  nfev {}   steps {}   rejected {}",
        tr.nfev, tr.steps, tr.rejected
    );
    println!(
        "  phase(t_end) = {phi13:.10} rad   r(t_end) = {:.8}",
        tr.r_at(t_end)?
    );
    let t14 = Truth::solve(&sys, &law, t_end, 1e-14)?;
    let phi14 = t14.phase_at(t_end)?;
    println!(
        "  rtol 1e-14: phase {phi14:.10}, nfev {}, steps {}, wall {:.4} s",
        t14.nfev, t14.steps, t14.wall_s
    );
    println!(
        "  self-error |phi(1e-13) - phi(1e-14)| = {:.3e} rad",
        (phi13 - phi14).abs()
    );
    let t12 = Truth::solve(&sys, &law, t_end, 1e-12)?;
    println!(
        "  |phi(1e-12) - phi(1e-14)| = {:.3e} rad",
        (t12.phase_at(t_end)? - phi14).abs()
    );
    Ok(())
}
