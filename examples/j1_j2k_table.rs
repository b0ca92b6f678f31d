//! SPEC Table 1 rows for SIMFONIA-J1 and SIMFONIA-J2K: each arm chained from z0 over
//! 0.9 t_coal at T_isco (76,143 windows), phase error at the last endpoint against a
//! reference on the same grid, trk@10%, and us/window (median of 5 runs of 2000 windows).
//!
//! Reference: the Taylor flow of the full field, order 20 with 2 substeps per window (the
//! DOP853 truth is not merged yet); its floor is its difference from order 24 x 3 substeps.
//! J2K rows: median of three data draws (seeds DEFAULT_SEED + 0, 1, 2) and their band
//! (max/min); `+proj` targets on the order-7 Taylor arc, `+proj-mid` on the Kepler arc of
//! the interaction-picture midpoint (for the identity control: the Kepler arc of z).
//! Run: `cargo run --release --example j1_j2k_table [--quick]` (`--quick`: 0.1 t_coal).

use sinfonia::chain::{self, Chain, WindowRule};
use sinfonia::maps::j1::{self, Taylor};
use sinfonia::maps::j2k::{J2k, J2kConfig, TargetArc, DEFAULT_SEED};
use sinfonia::maps::WindowMap;
use sinfonia::system::{radius, ForceLaw, State, System};
use std::f64::consts::{PI, TAU};
use std::time::Instant;

struct RefMap {
    law: ForceLaw,
    order: usize,
    sub: usize,
}
impl WindowMap<f64> for RefMap {
    fn id(&self) -> String {
        format!("taylor{}x{}", self.order, self.sub)
    }
    fn step(&self, z: &State, h: f64) -> sinfonia::error::Result<State> {
        j1::taylor_flow(&self.law, z, h, self.order, self.sub)
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// (|dphi| at the last endpoint, continued along the grid; trk@10% fraction).
fn score(arm: &Chain, reference: &Chain, t_end: f64) -> (f64, f64) {
    let n = arm.z.len().min(reference.z.len());
    let mut d = 0.0;
    let mut prev = 0.0;
    let mut trk = 1.0;
    for i in 0..n {
        assert_eq!(arm.t[i], reference.t[i], "grids differ");
        let (a, r) = (&arm.z[i], &reference.z[i]);
        let w = wrap(a[1].atan2(a[0]) - r[1].atan2(r[0]));
        d += wrap(w - prev);
        prev = w;
        let rr = radius(r);
        if trk == 1.0 && ((radius(a) - rr) / rr).abs() > 0.1 {
            trk = reference.t[i] / t_end;
        }
    }
    if arm.z.len() < reference.z.len() && trk == 1.0 {
        trk = arm.t.last().unwrap() / t_end;
    }
    (d.abs(), trk)
}

fn us_per_window(map: &dyn WindowMap<f64>, sys: &System) -> f64 {
    let rule = WindowRule::Fixed(sys.t_isco);
    let mut v: Vec<f64> = (0..5)
        .map(|_| {
            let t0 = Instant::now();
            let c = chain::run(
                map,
                &rule,
                sys,
                &sys.z0(),
                2000.0 * sys.t_isco * (1.0 + 1e-12),
                |_, w, _| Ok(*w),
            );
            let el = t0.elapsed().as_secs_f64();
            let n = c.map(|c| c.windows()).unwrap_or(1).max(1);
            1e6 * el / n as f64
        })
        .collect();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[2]
}

/// (printed row, dphi).
fn run_arm(map: &dyn WindowMap<f64>, sys: &System, t_end: f64, reference: &Chain) -> (String, f64) {
    let rule = WindowRule::Fixed(sys.t_isco);
    match chain::run(map, &rule, sys, &sys.z0(), t_end, |_, w, _| Ok(*w)) {
        Ok(c) => {
            let (d, trk) = score(&c, reference, t_end);
            (format!("{:.3e} rad  trk {:.0}%", d, 100.0 * trk), d)
        }
        Err(e) => (format!("FAILED: {e}"), f64::NAN),
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = if quick {
        0.1 * sys.t_coal
    } else {
        0.9 * sys.t_coal
    };
    let rule = WindowRule::Fixed(sys.t_isco);
    let t0 = Instant::now();
    let reference = chain::run(
        &RefMap {
            law,
            order: 20,
            sub: 2,
        },
        &rule,
        &sys,
        &sys.z0(),
        t_end,
        |_, w, _| Ok(*w),
    )
    .unwrap();
    let ref_s = t0.elapsed().as_secs_f64();
    let check = chain::run(
        &RefMap {
            law,
            order: 24,
            sub: 3,
        },
        &rule,
        &sys,
        &sys.z0(),
        t_end,
        |_, w, _| Ok(*w),
    )
    .unwrap();
    let (floor, _) = score(&check, &reference, t_end);
    // unwrapped reference phase
    let mut phi = 0.0;
    let mut prev = 0.0;
    for z in &reference.z {
        let a = z[1].atan2(z[0]);
        phi += wrap(a - prev);
        prev = a;
    }
    let zl = reference.z.last().unwrap();
    println!(
        "reference taylor20x2: {} windows to t = {:.4}, r = {:.5}, phi = {:.4} rad (SPEC DOP853: r 0.56234, phi 9535.7826 at 0.9 t_coal); {:.1}s",
        reference.windows(),
        reference.t.last().unwrap(),
        radius(zl),
        phi,
        ref_s
    );
    println!("reference floor |taylor24x3 - taylor20x2| at the end: {floor:.2e} rad\n");

    println!(
        "{:<22} {:>34} {:>10}",
        "arm", "dphi at last endpoint", "us/window"
    );
    for (p, proj, spec) in [
        (7, true, "5.8e-8"),
        (7, false, "6.63e-3"),
        (5, true, "1.34e-4"),
        (5, false, "1.02"),
    ] {
        let m = Taylor::new(law, p, proj);
        let row = run_arm(&m, &sys, t_end, &reference);
        println!(
            "{:<22} {:>34} {:>10.2}   SPEC {spec}",
            m.id(),
            row.0,
            us_per_window(&m, &sys)
        );
        if !proj && p == 5 {
            println!(
                "{:<22} (continued dphi {:.5} rad; the same wrapped to (-pi, pi]: {:.5})",
                "",
                row.1,
                wrap(row.1)
            );
        }
    }
    {
        let mut m = J2k::identity(&law, true);
        m.arc = TargetArc::Midpoint;
        println!(
            "{:<22} {:>34} {:>10.2}   (targets on the Kepler arc of z: SPEC's J2 V=0 check 4.1e-2, trk 100%)",
            m.id(),
            run_arm(&m, &sys, t_end, &reference).0,
            us_per_window(&m, &sys)
        );
    }
    for proj in [false, true] {
        let m = J2k::identity(&law, proj);
        let spec = if proj {
            "paper 2232 rad, trk 43%"
        } else {
            "paper 2504 rad"
        };
        println!(
            "{:<22} {:>34} {:>10.2}   {spec}",
            m.id(),
            run_arm(&m, &sys, t_end, &reference).0,
            us_per_window(&m, &sys)
        );
    }
    let spec_raw = [
        (2, "5.4"),
        (4, "1.04"),
        (6, "0.17"),
        (8, "1.07e-2"),
        (10, "9.8e-5"),
    ];
    let spec_proj = ["3.4e-5", "2.4e-6", "1.1e-6", "6.1e-7", "7.2e-7"];
    for (i, (d, sraw)) in spec_raw.iter().enumerate() {
        for (proj, mid) in [(false, false), (true, false), (true, true)] {
            let mut rows = vec![];
            let mut cost = 0.0;
            let mut info = String::new();
            for s in 0..3u64 {
                let mut cfg = J2kConfig::new(&sys, *d);
                cfg.seed = DEFAULT_SEED + s;
                cfg.proj = proj;
                let m = match J2k::train(&sys, &law, &cfg) {
                    Ok(mut m) => {
                        if mid {
                            m.arc = TargetArc::Midpoint;
                        }
                        m
                    }
                    Err(e) => {
                        println!("j2k-d{d}: training failed: {e}");
                        continue;
                    }
                };
                if s == 0 {
                    cost = us_per_window(&m, &sys);
                    info = format!(
                        "residual {:.2e}, train {:.2}s (data {:.2}s{}, fit {:.2}s{})",
                        m.residual,
                        m.train_seconds,
                        m.data_seconds,
                        if m.data_from_cache { " cached" } else { "" },
                        m.fit_seconds,
                        if m.fit_from_cache { " cached" } else { "" }
                    );
                }
                let c = chain::run(&m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w));
                rows.push(match c {
                    Ok(c) => score(&c, &reference, t_end),
                    Err(_) => (f64::NAN, 0.0),
                });
            }
            let mut ds: Vec<f64> = rows.iter().map(|r| r.0).collect();
            ds.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Greater));
            let trk = rows.iter().map(|r| r.1).fold(1.0, f64::min);
            let med = ds.get(ds.len() / 2).copied().unwrap_or(f64::NAN);
            let band = ds.last().unwrap_or(&f64::NAN) / ds.first().unwrap_or(&f64::NAN);
            let id = format!(
                "j2k-d{d}{}",
                if mid {
                    "+proj-mid"
                } else if proj {
                    "+proj"
                } else {
                    ""
                }
            );
            let spec = if mid {
                "(targets on the midpoint Kepler arc)"
            } else if proj {
                spec_proj[i]
            } else {
                sraw
            };
            println!(
                "{:<22} {:>34} {:>10.2}   SPEC {spec}; seeds {:?}; {}",
                id,
                format!("{med:.3e} rad (band {band:.2}x) trk {:.0}%", 100.0 * trk),
                cost,
                ds.iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>(),
                if mid { "" } else { info.as_str() }
            );
        }
    }
}
