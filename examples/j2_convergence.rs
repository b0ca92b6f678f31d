//! Convergence study of the J2 bench rows (issue 3, deliverable 4): what limits each row.
//!
//! 1. The truth floor: DOP853 at rtol 1e-13 vs 1e-14, phase difference at 0.9 t_coal.
//! 2. `j2-exp@orbit` and `j2-omega2@orbit` over the full span, scored against the rtol-1e-14
//!    truth with `scoring::score`: nodes per orbit 8 / 16 / 32, exponential rk4 = 1, 2, 4,
//!    mid = 8, 16, tol = 1e-15.
//! 3. The exp1 window ladder (T_isco, 1/4, 1/2, 1, 2, 4 orbits), at 4 orbits with 16, 32, 48
//!    nodes per orbit and with K = 1, 2, 4 midpoint sub-steps; the converged exp beside it.
//! 4. The one-window energy error of exp1 (vs the converged exponential) at 1/2, 1, 2, 4 orbits
//!    from z0, and the chained dephasing that a per-window energy error implies (linear
//!    response along the chain), against the measured ladder.
//!
//! Run: `cargo run --release --example j2_convergence` (under a minute, single core).
//!
//! Measured on this build: truth floor 4.2e-8 rad. `j2-exp@orbit` 1.391e-3 and
//! `j2-omega2@orbit` 4.690e-4 rad, both unchanged to 2e-7 rad by nodes (8/16/32 per orbit)
//! and by the exponential (rk4 = 1/2/4, tol = 1e-15): neither limits them, the Magnus
//! truncation does (mid = 8/16 are limited by the midpoint sub-steps: 1.81e-3/1.50e-3 and
//! 8.9e-4/5.7e-4). The exp1 ladder: -2.22e-6, -1.41e-4, 2.15e-4, 2.85e-2, 0.441, 7.06 rad at
//! T_isco, 1/4, 1/2, 1, 2, 4 orbits; 7.06 at 16, 32 and 48 nodes per orbit; mid = 2/4 give
//! 1.77/0.457 (1/K^2). exp1's one-window energy error grows as h^5 (-1.56e-10, -5.06e-9,
//! -1.63e-7 at 1, 2, 4 orbits), and the linear response of the chain to it predicts 2.70e-2,
//! 0.434, 6.86 rad (measured 2.85e-2, 0.441, 7.06): the paper's 7.1 is right, 0.577 is not.

use sinfonia::bench::scoring::{score, Score};
use sinfonia::integrators::truth::{one_window, Truth};
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::J2;
use sinfonia::maps::WindowMap;
use sinfonia::physics::system::wrap;
use sinfonia::physics::system::{energy, t_orb, ForceLaw, State, System};
use std::io::Write;
use std::time::Instant;

const FRAC: f64 = 0.9;

struct Row {
    id: String,
    window: String,
    sc: Score,
    us: f64,
}

fn run(sys: &System, law: &ForceLaw<f64>, truth: &Truth, id: &str, rule: WindowRule) -> Row {
    let m = J2::from_id(id, *law).unwrap();
    let t0 = Instant::now();
    let ch = chain::run(&m, &rule, sys, &sys.z0(), sys.t_end(FRAC), |_, w, _| Ok(*w)).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let (t, z) = ch.values();
    let mut sc = score(sys, &t, &z, truth, FRAC).unwrap();
    sc.window_label = rule.label(sys);
    Row {
        id: id.to_string(),
        window: rule.label(sys),
        us: wall * 1e6 / ch.windows() as f64,
        sc,
    }
}

fn print_row(r: &Row, floor: f64, reference: Option<f64>) {
    let delta = match reference {
        Some(x) => format!("{:>10.2e}", r.sc.dphi_rad - x),
        None => format!("{:>10}", "-"),
    };
    println!(
        "| {:<34} | {:>9} | {:>6} | {:>5.3} | {:>11.4e} | {} | {:>8.3} | {:>9.0} | {}",
        r.id,
        r.window,
        r.sc.windows,
        r.sc.trk,
        r.sc.dphi_rad,
        delta,
        r.sc.max_step_rad,
        r.us,
        if r.sc.abs_dphi_rad <= floor {
            "truth-limited"
        } else {
            ""
        }
    );
    std::io::stdout().flush().ok();
}

fn header() {
    println!(
        "| {:<34} | {:>9} | {:>6} | {:>5} | {:>11} | {:>10} | {:>8} | {:>9} |",
        "arm", "window", "wins", "trk", "dphi (rad)", "- ref", "max step", "us/win"
    );
    println!("|{}|", "-".repeat(121));
}

/// The true one-window flow as a window map (DOP853 at rtol 1e-14).
struct TruthMap(ForceLaw<f64>);
impl WindowMap<f64> for TruthMap {
    fn id(&self) -> String {
        "dop853-window".into()
    }
    fn step(&self, z: &State, h: f64) -> sinfonia::error::Result<State> {
        one_window(&self.0, z, h, 1e-14)
    }
}

/// Linear-response dephasing from a per-window energy error b_n = E(map(z_n)) - E(exact(z_n))
/// along the exact chain (window h_n): the energy offset obeys
/// `dE_{n+1} = dE_n (1 + 5 DeltaE_n / E_n) + b_n` (circular RR flux ~ (-E)^5), and the phase
/// error at fixed time is `sum_n (3/2) omega_n h_n dE_n / E_n` (omega = (-2E)^{3/2}).
/// Also returned: the sum of the per-window angle offsets `wrap(angle(map) - angle(exact))`
/// (a phase offset made in one window is carried along unchanged), and the first b_n.
fn predicted_dephasing(
    sys: &System,
    map: &dyn WindowMap<f64>,
    exact: &dyn WindowMap<f64>,
    rule: WindowRule,
) -> (f64, f64, f64) {
    let ch = chain::run(exact, &rule, sys, &sys.z0(), sys.t_end(FRAC), |_, w, _| {
        Ok(*w)
    })
    .unwrap();
    let (t, z) = ch.values();
    let mut de = 0.0;
    let mut phi = 0.0;
    let mut ang = 0.0;
    let mut b0 = f64::NAN;
    for n in 0..ch.windows() {
        let h = t[n + 1] - t[n];
        let e = energy(&z[n]);
        let w = map.step(&z[n], h).unwrap();
        let b = energy(&w) - energy(&z[n + 1]);
        if n == 0 {
            b0 = b;
        }
        ang += wrap(w[1].atan2(w[0]) - z[n + 1][1].atan2(z[n + 1][0]));
        let omega = (-2.0 * e).powf(1.5);
        phi += 1.5 * omega * h * de / e;
        let de_window = energy(&z[n + 1]) - e;
        de = de * (1.0 + 5.0 * de_window / e) + b;
    }
    (phi, ang, b0)
}

fn main() {
    let sys = System::paper();
    let law = sys.vacuum();
    let z0: State = sys.z0();
    let t_end = sys.t_end(FRAC);
    let t0 = Instant::now();

    // 1. truth floor
    let truth = Truth::solve(&sys, &law, t_end, 1e-14).unwrap();
    let truth13 = Truth::solve(&sys, &law, t_end, 1e-13).unwrap();
    let floor = (truth.phase_at(t_end).unwrap() - truth13.phase_at(t_end).unwrap()).abs();
    println!(
        "# J2 convergence study (vacuum, 0.9 t_coal = {t_end}), truth DOP853 rtol 1e-14: phase {:.7} rad, {} steps, {:.1} s",
        truth.phase_at(t_end).unwrap(),
        truth.steps,
        truth.wall_s
    );
    println!("truth floor |phase(rtol 1e-13) - phase(rtol 1e-14)| at 0.9 t_coal = {floor:.2e} rad");
    println!();

    // 2. the one-orbit rows
    println!("## j2-exp@orbit and j2-omega2@orbit: nodes and exponential (- ref: minus the most converged row)");
    header();
    for base in ["j2-exp", "j2-omega2"] {
        let reference = run(
            &sys,
            &law,
            &truth,
            &format!("{base}:per-orbit=32,tol=1e-15"),
            WindowRule::Orbits(1.0),
        );
        let r = reference.sc.dphi_rad;
        print_row(&reference, floor, None);
        for opts in [
            "",
            "per-orbit=8",
            "per-orbit=32",
            "rk4=1",
            "rk4=2",
            "rk4=4",
            "mid=8",
            "mid=16",
            "tol=1e-15",
        ] {
            let id = if opts.is_empty() {
                base.to_string()
            } else {
                format!("{base}:{opts}")
            };
            print_row(
                &run(&sys, &law, &truth, &id, WindowRule::Orbits(1.0)),
                floor,
                Some(r),
            );
        }
    }
    println!("[{:.0} s]", t0.elapsed().as_secs_f64());
    println!();

    // 3. the exp1 ladder
    println!("## exp1(chi1) window ladder (paper 2.3e-6, 1.4e-4, 0.15, 0.028, 0.44, 7.1; SPEC check 2.26e-6, 1.41e-4, 2.15e-4, 2.85e-2, 0.440, 0.577)");
    header();
    let ladder = [
        WindowRule::Fixed(sys.t_isco),
        WindowRule::Orbits(0.25),
        WindowRule::Orbits(0.5),
        WindowRule::Orbits(1.0),
        WindowRule::Orbits(2.0),
        WindowRule::Orbits(4.0),
    ];
    let mut exp1_ladder = Vec::new();
    for rule in ladder {
        let row = run(&sys, &law, &truth, "j2-exp1", rule);
        exp1_ladder.push(row.sc.dphi_rad);
        print_row(&row, floor, None);
    }
    for id in [
        "j2-exp1:per-orbit=32",
        "j2-exp1:per-orbit=48",
        "j2-exp:mid=1",
        "j2-exp:mid=2",
        "j2-exp:mid=4",
        "j2-exp",
        "j2-exp:rk4=16",
        "j2-exp:rk4=64",
    ] {
        // (tol=1e-15 is not reachable at 4 orbits within Converged's 64 sub-steps: rk4=64)
        print_row(
            &run(&sys, &law, &truth, id, WindowRule::Orbits(4.0)),
            floor,
            None,
        );
    }
    for rule in [WindowRule::Orbits(0.5), WindowRule::Orbits(2.0)] {
        print_row(&run(&sys, &law, &truth, "j2-exp", rule), floor, None);
    }
    println!("[{:.0} s]", t0.elapsed().as_secs_f64());
    println!();

    // 4. one-window energy error from z0 and the chained dephasing it implies
    println!("## one-window energy error from z0, E(map) - E(converged exp, rk4=64)");
    println!(
        "| {:>8} | {:>11} | {:>11} | {:>11} | {:>11} | {:>13} |",
        "window", "exp1", "mid=2", "mid=4", "exp1/h", "growth (h^p)"
    );
    let t = t_orb(&z0).unwrap();
    let conv = J2::from_id("j2-exp:rk4=64", law).unwrap();
    let mut prev: Option<f64> = None;
    for k in [0.5, 1.0, 2.0, 4.0] {
        let h = k * t;
        let ec = energy(&conv.step(&z0, h).unwrap());
        let d: Vec<f64> = ["j2-exp1", "j2-exp:mid=2", "j2-exp:mid=4"]
            .iter()
            .map(|id| energy(&J2::from_id(id, law).unwrap().step(&z0, h).unwrap()) - ec)
            .collect();
        let p = prev.map(|x| (d[0] / x).abs().log2()).unwrap_or(f64::NAN);
        println!(
            "| {:>8} | {:>11.3e} | {:>11.3e} | {:>11.3e} | {:>11.3e} | {:>13.2} |",
            format!("{k} orb"),
            d[0],
            d[1],
            d[2],
            d[0] / h,
            p
        );
        prev = Some(d[0]);
    }
    println!();
    println!("## chained dephasing predicted from the per-window errors (linear response along the exact chain) vs measured");
    println!("(exact = the converged exponential rk4=64 of the same generator, or the DOP853 window; energy: the accumulated energy offset; angle: the summed per-window angle offsets)");
    println!(
        "| {:<14} | {:>9} | {:>9} | {:>12} | {:>12} | {:>12} | {:>12} | {:>11} |",
        "map", "window", "exact", "energy", "angle", "sum", "measured", "b_0"
    );
    let dop = TruthMap(law);
    let cases: [(&str, f64, Option<f64>, bool); 8] = [
        ("j2-exp1", 1.0, Some(exp1_ladder[3]), false),
        ("j2-exp1", 2.0, Some(exp1_ladder[4]), false),
        ("j2-exp1", 4.0, Some(exp1_ladder[5]), false),
        ("j2-exp:mid=2", 4.0, None, false),
        ("j2-exp:mid=4", 4.0, None, false),
        ("j2-exp1", 1.0, Some(exp1_ladder[3]), true),
        ("j2-exp", 1.0, None, true),
        ("j2-omega2", 1.0, None, true),
    ];
    for (id, k, measured, vs_truth) in cases {
        let map = J2::from_id(id, law).unwrap();
        let rule = WindowRule::Orbits(k);
        let exact: &dyn WindowMap<f64> = if vs_truth { &dop } else { &conv };
        let (pred, ang, b0) = predicted_dephasing(&sys, &map, exact, rule);
        let measured = measured.unwrap_or_else(|| run(&sys, &law, &truth, id, rule).sc.dphi_rad);
        println!(
            "| {:<14} | {:>9} | {:>9} | {:>12.4e} | {:>12.4e} | {:>12.4e} | {:>12.4e} | {:>11.3e} |",
            id,
            rule.label(&sys),
            if vs_truth { "DOP853" } else { "rk4=64" },
            pred,
            ang,
            pred + ang,
            measured,
            b0
        );
        std::io::stdout().flush().ok();
    }
    println!("[total {:.0} s]", t0.elapsed().as_secs_f64());
}
