//! Integrator and truth tests: orders of convergence on Kepler, dense output, the SPEC 1
//! truth figures, the RK4 and Slim4 calibration checks, plunge detection.
//! Run with `cargo test --release --test integrators`.

mod common;
use common::maxdiff;
use sinfonia::bench::scoring::Reference;
use sinfonia::error::Error;
use sinfonia::integrators::dop853::{self, Options};
use sinfonia::integrators::rk45;
use sinfonia::integrators::truth::{one_window, Truth};
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::rk4::Rk4;
use sinfonia::maps::slim4::Slim4;
use sinfonia::maps::WindowMap;
use sinfonia::physics::kepler::flow_f64;
use sinfonia::physics::system::wrap;
use sinfonia::physics::system::{energy, ForceLaw, State, System};
use std::f64::consts::PI;

/// An eccentric Kepler orbit (e = 0.44, a = 1.786, period ~15.0).
fn ecc() -> (State, f64) {
    let z = [1.0, 0.0, 0.0, 1.2];
    let a = -0.5 / energy(&z);
    (z, 2.0 * PI * a.powf(1.5))
}

/// Robust phase difference along a grid: wrap(angle_arm - angle_truth), continued.
fn dphi_along(ts: &[f64], zs: &[State], truth: &Truth) -> Vec<f64> {
    let mut out = Vec::with_capacity(ts.len());
    let mut prev = 0.0;
    let mut acc = 0.0;
    for (k, (t, z)) in ts.iter().zip(zs).enumerate() {
        let d = wrap(z[1].atan2(z[0]) - truth.angle_at(*t).unwrap());
        acc = if k == 0 { d } else { acc + wrap(d - prev) };
        prev = d;
        out.push(acc);
    }
    out
}

fn kepler_rhs(_t: f64, z: &State) -> State {
    ForceLaw::none().rhs(z)
}

#[test]
fn dop853_kepler_convergence() {
    let (z0, t_orb) = ecc();
    let t_end = 100.0 * t_orb;
    let exact = flow_f64(&z0, t_end).unwrap();
    let mut pts = Vec::new();
    for rtol in [1e-7, 1e-8, 1e-9, 1e-10, 1e-11] {
        let sol = dop853::solve(
            kepler_rhs,
            0.0,
            &z0,
            t_end,
            &Options::new(rtol, 1e-3 * rtol),
            |_, _| Ok(()),
        )
        .unwrap();
        let err = maxdiff(&sol.z, &exact);
        println!(
            "dop853 rtol {rtol:.0e}: err {err:.3e}, nfev {}, steps {}, rejected {}",
            sol.nfev, sol.steps, sol.rejected
        );
        pts.push(((sol.nfev as f64).ln(), err.ln()));
    }
    for w in pts.windows(2) {
        assert!(w[1].1 < w[0].1, "error must fall with rtol");
    }
    // Least-squares slope of log err vs log nfev: about -8 for an 8th-order method.
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    println!("dop853 order (slope of log err vs log nfev): {:.2}", -slope);
    assert!(-slope > 6.5 && -slope < 10.0, "order {}", -slope);
}

#[test]
fn dop853_dense_output_off_grid() {
    let (z0, t_orb) = ecc();
    let t_end = 20.0 * t_orb;
    let sol = dop853::solve(
        kepler_rhs,
        0.0,
        &z0,
        t_end,
        &Options::new(1e-12, 1e-15).dense(true),
        |_, _| Ok(()),
    )
    .unwrap();
    let d = sol.dense.unwrap();
    let (mut worst, mut interp): (f64, f64) = (0.0, 0.0);
    for k in 0..2000 {
        // Irrational spacing: never on a step boundary.
        let t = t_end * ((k as f64 * 0.618_033_988_749_895) % 1.0);
        let zt = d.eval(t).unwrap();
        worst = worst.max(maxdiff(&zt, &flow_f64(&z0, t).unwrap()));
        // Interpolation alone: against the exact flow from the step's own start node.
        let (i, _) = d.locate(t).unwrap();
        let ti = d.times()[i];
        interp = interp.max(maxdiff(&zt, &flow_f64(&d.node(i), t - ti).unwrap()));
    }
    println!("dense output: {} steps, worst off-grid error {worst:.3e} (global), {interp:.3e} (interpolant)", d.len());
    assert!(worst < 1e-7, "dense error {worst}");
    assert!(interp < 1e-10, "interpolation error {interp}");
    // Exact at the ends, an error outside the range.
    assert_eq!(d.eval(0.0).unwrap(), z0);
    assert!(maxdiff(&d.eval(t_end).unwrap(), &sol.z) < 1e-15);
    assert!(d.eval(-1e-6).is_err());
    assert!(d.eval(t_end * (1.0 + 1e-9)).is_err());
    assert!(d.eval(f64::NAN).is_err());
}

#[test]
fn dop853_plunge_and_nonfinite_stop() {
    let sys = System::paper();
    // A strong drag makes the orbit plunge well before 0.9 t_coal.
    let law = sys.vacuum().with_drag(1e-3, 1.0);
    match Truth::solve(&sys, &law, sys.t_end(0.9), 1e-10) {
        Err(Error::Plunge { t, r, r_isco, .. }) => {
            println!("plunge at t = {t}, r = {r}");
            assert!(t > 0.0 && t < sys.t_end(0.9));
            assert!(r < r_isco && r > 0.5 * r_isco);
        }
        other => panic!("expected a plunge, got {other:?}"),
    }
    // A right-hand side that blows up is an error, not NaN output.
    let bad = dop853::solve(
        |t, z| {
            if t > 1.0 {
                [f64::NAN; 4]
            } else {
                kepler_rhs(t, z)
            }
        },
        0.0,
        &[1.0, 0.0, 0.0, 1.0],
        5.0,
        &Options::new(1e-10, 1e-13),
        |_, _| Ok(()),
    );
    assert!(bad.is_err());
}

/// Error of `n` orbits of the eccentric Kepler orbit with `m` fixed steps per orbit.
fn fixed_err(map: &dyn WindowMap<f64>, m: usize, n: usize) -> f64 {
    let (z0, t_orb) = ecc();
    let h = t_orb / m as f64;
    let mut z = z0;
    for _ in 0..m * n {
        z = map.step(&z, h).unwrap();
    }
    maxdiff(&z, &flow_f64(&z0, h * (m * n) as f64).unwrap())
}

#[test]
fn rk4_fourth_order() {
    let map = Rk4 {
        law: ForceLaw::none(),
    };
    let e1 = fixed_err(&map, 1500, 2);
    let e2 = fixed_err(&map, 3000, 2);
    println!("rk4: err {e1:.3e} -> {e2:.3e}, ratio {:.2}", e1 / e2);
    assert!((e1 / e2 - 16.0).abs() < 2.0);
    assert_eq!(map.id(), "rk4");
}

#[test]
fn slim4_fourth_order_and_energy() {
    let map = Slim4 {
        law: ForceLaw::none(),
    };
    let e1 = fixed_err(&map, 100, 5);
    let e2 = fixed_err(&map, 200, 5);
    println!("slim4: err {e1:.3e} -> {e2:.3e}, ratio {:.2}", e1 / e2);
    assert!((e1 / e2 - 16.0).abs() < 3.0);
    assert_eq!(map.id(), "slim4");
    // Pure Kepler: E oscillates at O(h^4) with no secular drift over 300 orbits.
    let (z0, t_orb) = ecc();
    let h = t_orb / 60.0;
    let e0 = energy(&z0);
    let mut z = z0;
    let (mut early, mut late): (f64, f64) = (0.0, 0.0);
    let n = 60 * 300;
    for k in 0..n {
        z = map.step(&z, h).unwrap();
        let de = (energy(&z) - e0).abs();
        if k < n / 10 {
            early = early.max(de);
        } else if k >= n - n / 10 {
            late = late.max(de);
        }
    }
    println!("slim4 |dE|: first 30 orbits {early:.3e}, last 30 orbits {late:.3e}");
    assert!(
        early < 1e-4 && late < 1.5 * early + 1e-13,
        "energy drift: {early} -> {late}"
    );
    // RK4 at the same step drifts secularly.
    let rk = Rk4 {
        law: ForceLaw::none(),
    };
    let mut z = z0;
    for _ in 0..n {
        z = rk.step(&z, h).unwrap();
    }
    let rk_de = (energy(&z) - e0).abs();
    println!("rk4 |dE| after 300 orbits: {rk_de:.3e}");
    // RK4 is not symplectic: its O(h^4) energy error per orbit accumulates over the 300
    // orbits (measured 1.19e-2, against slim4's bounded 4.6e-6: a factor ~2600), so it must
    // exceed slim4's late |dE| by 100x, and stay below 0.1 (8x the measured value).
    assert!(
        rk_de > 100.0 * late && rk_de < 0.1,
        "rk4 |dE| {rk_de} vs slim4 {late}"
    );
}

#[test]
fn rk45_error_scaling() {
    let (z0, t_orb) = ecc();
    let sys = System::new(0.25, 100.0).unwrap();
    let t_end = 10.0 * t_orb;
    let exact = flow_f64(&z0, t_end).unwrap();
    let mut prev = f64::INFINITY;
    let mut errs = Vec::new();
    for rtol in [1e-7, 1e-9, 1e-11] {
        let s = rk45::solve_with(&ForceLaw::none(), &sys, &z0, t_end, rtol, 1e-3 * rtol).unwrap();
        let err = maxdiff(s.z.last().unwrap(), &exact);
        println!(
            "rk45 rtol {rtol:.0e}: err {err:.3e}, nfev {}, steps {}",
            s.nfev, s.steps
        );
        assert_eq!(s.t.len(), s.z.len());
        assert_eq!(*s.t.last().unwrap(), t_end);
        assert!(s.t.windows(2).all(|w| w[1] > w[0]));
        assert!(err < prev);
        prev = err;
        errs.push((err, s.nfev as f64));
    }
    // 5th order: 100x tighter rtol costs about 100^(1/5) = 2.5x the evaluations.
    let cost = errs[2].1 / errs[0].1;
    assert!(cost > 4.0 && cost < 9.0, "cost ratio {cost}");
    // Tolerance proportionality: 100x tighter rtol, about 100x smaller error.
    for w in errs.windows(2) {
        let r = w[0].0 / w[1].0;
        assert!(r > 20.0 && r < 500.0, "error ratio {r}");
    }
}

#[test]
fn truth_vacuum_figures() {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let tr = Truth::solve(&sys, &law, t_end, 1e-13).unwrap();
    let phi = tr.phase_at(t_end).unwrap();
    let r = tr.r_at(t_end).unwrap();
    println!(
        "vacuum truth: phi {phi:.8}, r {r:.8}, nfev {}, steps {}, wall {:.3} s",
        tr.nfev, tr.steps, tr.wall_s
    );
    assert!((phi - 9535.7826).abs() < 1e-4, "phi {phi}");
    assert!((r - 0.56234).abs() < 5e-6, "r {r}");
    assert!(((phi / (2.0 * PI)).floor() - 1517.0).abs() < 1.0);
    // Self-error against rtol 1e-12 (SPEC: ~5e-7 rad).
    let t12 = Truth::solve(&sys, &law, t_end, 1e-12).unwrap();
    let d12 = (t12.phase_at(t_end).unwrap() - phi).abs();
    println!("|phi(1e-12) - phi(1e-13)| = {d12:.3e}");
    assert!(d12 < 2e-6);
    // Reference trait, ranges, consistency of phase and angle.
    assert_eq!(tr.t_max(), t_end);
    assert!(tr.state_at(t_end + 1.0).is_err() && tr.state_at(-1.0).is_err());
    assert_eq!(tr.step_times().len() as u64, tr.steps + 1);
    for k in 0..500 {
        let t = t_end * ((k as f64 * 0.7548776662466927) % 1.0);
        let d = wrap(tr.phase_at(t).unwrap() - tr.angle_at(t).unwrap());
        assert!(d.abs() < 1e-11, "phase - angle = {d}");
    }
    // Phase is monotone on a fine off-grid sampling.
    let mut p = tr.phase_at(0.0).unwrap();
    for k in 1..20000 {
        let q = tr.phase_at(t_end * k as f64 / 20000.0).unwrap();
        assert!(q > p);
        p = q;
    }
}

#[test]
fn truth_environment_dephasing() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let vac = Truth::solve(&sys, &sys.vacuum(), t_end, 1e-13)
        .unwrap()
        .phase_at(t_end)
        .unwrap();
    let drag = sys.vacuum().with_drag(3e-8, 1.0);
    let pd = Truth::solve(&sys, &drag, t_end, 1e-13)
        .unwrap()
        .phase_at(t_end)
        .unwrap();
    let both = drag.with_radial(5e-4);
    let pb = Truth::solve(&sys, &both, t_end, 1e-13)
        .unwrap()
        .phase_at(t_end)
        .unwrap();
    println!(
        "dephasing: drag {:.5} rad, drag + radial {:.5} rad",
        pd - vac,
        pb - vac
    );
    assert!(((pd - vac).abs() - 9.32).abs() < 0.005);
    assert!(((pb - vac).abs() - 36.5).abs() < 0.05);
}

#[test]
fn rk4_chain_at_t_isco_113_rad() {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let tr = Truth::solve(&sys, &law, t_end, 1e-13).unwrap();
    let ch = chain::run(
        &Rk4 { law },
        &WindowRule::Fixed(sys.t_isco),
        &sys,
        &sys.z0(),
        t_end,
        |_, w, _| Ok(*w),
    )
    .unwrap();
    let (ts, zs) = ch.values();
    let d = dphi_along(&ts, &zs, &tr);
    let end = *d.last().unwrap();
    println!(
        "rk4 at T_isco: {} windows, dphi(0.9 t_coal) = {end:.4} rad",
        ch.windows()
    );
    assert_eq!(ch.windows(), 76_142);
    assert!((end.abs() - 113.16).abs() < 0.01, "dphi {end}");
}

#[test]
fn slim4_spec_check_2000_steps() {
    let sys = System::paper();
    let law = sys.vacuum();
    let h = sys.t_isco;
    let tr = Truth::solve(&sys, &law, 2000.0 * h * (1.0 + 1e-12), 1e-13).unwrap();
    let map = Slim4 { law };
    let mut ts = vec![0.0];
    let mut zs = vec![sys.z0()];
    let mut z = sys.z0();
    for n in 1..=2000 {
        z = map.step(&z, h).unwrap();
        ts.push(n as f64 * h);
        zs.push(z);
    }
    let d = dphi_along(&ts, &zs, &tr);
    let end = d.last().unwrap().abs();
    println!("slim4 after 2000 T_isco steps: dphi = {end:.6e} rad (SPEC 6.70413e-5)");
    // SPEC quotes 6 significant digits of the authors' code; our truth error at t = 185 is
    // ~1e-10 rad, so 1e-4 relative leaves room only for round-off in the Newton solves.
    assert!((end / 6.70413e-5 - 1.0).abs() < 1e-4, "dphi {end}");
}

#[test]
fn one_window_matches_truth() {
    let sys = System::paper();
    let law = sys.vacuum().with_drag(3e-8, 1.0);
    let tr = Truth::solve(&sys, &law, 10.0, 1e-13).unwrap();
    let z = tr.state_at(3.0).unwrap();
    let w = one_window(&law, &z, sys.t_isco, 1e-13).unwrap();
    let e = maxdiff(&w, &tr.state_at(3.0 + sys.t_isco).unwrap());
    println!("one_window vs dense truth: {e:.3e}");
    assert!(e < 1e-12);
    assert!(one_window(&law, &z, -1.0, 1e-13).is_err());
    // A zero-length solve is the identity with an empty dense output.
    let s = dop853::solve(
        kepler_rhs,
        0.0,
        &z,
        0.0,
        &Options::new(1e-10, 1e-13).dense(true),
        |_, _| Ok(()),
    )
    .unwrap();
    assert_eq!(s.z, z);
    assert!(s.dense.unwrap().eval(0.0).is_err());
}

fn sim(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_sinfonia"))
        .arg("simulate")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cli_simulate_json_csv_and_errors() {
    let o = sim(&["--json", "--frac", "0.05", "--rtol", "1e-12"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "phase_end",
        "r_end",
        "t_end",
        "nfev",
        "wall_s",
        "steps",
        "rtol",
        "system",
    ] {
        assert!(j.get(k).is_some(), "missing {k}");
    }
    assert_eq!(j["rtol_clamped"], false);
    // CSV: header, rows every dt, then the end point; phases increasing.
    let dir = std::env::temp_dir().join(format!("sinfonia-integ-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("phase.csv");
    let o = sim(&[
        "--frac",
        "0.05",
        "--dt",
        "10",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,phase"));
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let (a, b) = l.split_once(',').unwrap();
            (a.parse().unwrap(), b.parse().unwrap())
        })
        .collect();
    let t_end = 0.05 * System::paper().t_coal;
    assert_eq!(rows.len(), 41);
    assert_eq!(rows[1].0, 10.0);
    assert!((rows.last().unwrap().0 - t_end).abs() < 1e-9);
    assert!(rows.windows(2).all(|w| w[1].1 > w[0].1));
    let _ = std::fs::remove_dir_all(&dir);
    // A tolerance below what f64 holds is raised and reported.
    let o = sim(&["--json", "--frac", "0.01", "--rtol", "1e-17"]);
    assert!(o.status.success());
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["rtol_clamped"], true);
    assert!(j["rtol"].as_f64().unwrap() > 2.3e-15);
    // Validation: exit 1 with a named message; clap errors exit 2.
    for (args, needle) in [
        (vec!["--nu", "0.3"], "nu"),
        (vec!["--r0", "6"], "r0"),
        (vec!["--frac", "1"], "frac"),
        (vec!["--rtol", "-1"], "rtol"),
        (vec!["--rtol", "nan"], "rtol"),
        (vec!["--dt", "0"], "dt"),
        (vec!["--kappa", "1e-3", "--p", "1"], "plunge"),
        (vec!["--out", "/nonexistent-dir/x.csv"], "cannot write"),
    ] {
        let o = sim(&[args.as_slice(), &["--json"]].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.starts_with("sinfonia: error:") && err.contains(needle),
            "{args:?}: {err}"
        );
    }
    assert_eq!(sim(&["--bogus"]).status.code(), Some(2));
    // --kappa and --p come together: one alone is a usage error naming the other
    for (args, needle) in [(["--kappa", "3e-8"], "--p"), (["--p", "1"], "--kappa")] {
        let o = sim(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}"
        );
    }
}

#[test]
fn rk45_full_span_figure() {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let tr = Truth::solve(&sys, &law, t_end, 1e-13).unwrap();
    let s = rk45::solve(&law, &sys, &sys.z0(), t_end, 1e-12).unwrap();
    let d = dphi_along(&s.t, &s.z, &tr);
    let end = d.last().unwrap().abs();
    println!(
        "rk45 rtol 1e-12 (atol 1e-12): dphi(0.9 t_coal) = {end:.4e} rad, nfev {}, steps {}",
        s.nfev, s.steps
    );
    // Paper Table 1: 1.8e-4 rad, 3e6 evaluations; scipy RK45 at rtol = atol = 1e-12 gives
    // 1.8135e-4 rad with 3,112,586 evaluations.
    assert!((end - 1.81e-4).abs() < 0.05e-4, "dphi {end}");
    assert!(s.nfev > 2_900_000 && s.nfev < 3_300_000);
    let s = rk45::solve_with(&law, &sys, &sys.z0(), t_end, 1e-12, 1e-15).unwrap();
    let end = dphi_along(&s.t, &s.z, &tr).last().unwrap().abs();
    println!(
        "rk45 rtol 1e-12 (atol 1e-15): dphi(0.9 t_coal) = {end:.4e} rad, nfev {}",
        s.nfev
    );
}

#[test]
fn dop853_classical_order_8_at_fixed_step() {
    // A tolerance that accepts every step and h_max = h0 = h: DOP853 at a fixed step, on a
    // mildly eccentric orbit (e = 0.1) where the asymptotic regime starts early.
    let z0: State = [1.0, 0.0, 0.0, 1.05];
    let t_orb = 2.0 * PI * (-0.5 / energy(&z0)).powf(1.5);
    let err = |m: usize| {
        let h = t_orb / m as f64;
        let mut opt = Options::new(0.5, 1e6).h_max(h);
        opt.h0 = Some(h);
        let s = dop853::solve(kepler_rhs, 0.0, &z0, 2.0 * t_orb, &opt, |_, _| Ok(())).unwrap();
        assert_eq!(s.rejected, 0);
        maxdiff(&s.z, &flow_f64(&z0, 2.0 * t_orb).unwrap())
    };
    let (e1, e2) = (err(40), err(80));
    println!(
        "dop853 fixed step: err {e1:.3e} -> {e2:.3e}, ratio {:.1} (2^8 = 256)",
        e1 / e2
    );
    let order = (e1 / e2).log2();
    assert!(order > 7.3 && order < 8.7, "order {order}");
}
