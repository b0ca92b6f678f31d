//! SINFONIA-J0 (issue 14): the learned symplectic flow on Galley's doubled phase space.
//! Symplecticity of the shipped maps on the doubled space (to rounding), the one-window
//! error against h (plain: zeroth-order consistency; the interaction-picture variant far
//! below it and below its own network-off map), derivatives for fits, and training that
//! gives the same bits on one thread and on two.
//! `cargo test --release --test j0 -- --nocapture` prints the measured numbers.

use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2k::{draw_states, Annulus};
use sinfonia::maps::nn::j0::{one_window_study, train, J0Config, NnJ0, Variant};
use sinfonia::maps::registry::FitArm;
use sinfonia::maps::WindowMap;
use sinfonia::physics::doubled;
use sinfonia::physics::real::{lift, Dual64, DualSVec64};
use sinfonia::physics::system::{Drag, System};

fn arm(id: &str) -> NnJ0 {
    let sys = System::paper();
    NnJ0::from_id(id, &sys, &sys.vacuum(), &WindowRule::Fixed(sys.t_isco)).unwrap()
}

/// `|M^T J M - J|_max` of the doubled-space window at `c` (M by 8-lane forward mode).
fn symplectic_defect(m: &NnJ0, c: &doubled::Doubled, h: f64) -> f64 {
    let m8: NnJ0<DualSVec64<8>> = NnJ0 {
        id: m.id.clone(),
        variant: m.variant,
        net: m.net.clone(),
        amp: m.amp,
        law: m.law,
        kick: None,
    };
    let cd: doubled::Doubled<DualSVec64<8>> =
        std::array::from_fn(|i| DualSVec64::<8>::from(c[i]).derivative(i));
    let out = m8.doubled_step(&cd, DualSVec64::<8>::from(h)).unwrap();
    let mut mm = [[0.0; 8]; 8];
    for (i, o) in out.iter().enumerate() {
        let d = o
            .eps
            .unwrap_generic(nalgebra::Const::<8>, nalgebra::Const::<1>);
        for j in 0..8 {
            mm[i][j] = d[j];
        }
    }
    sinfonia::nn::sympnet::symplectic_defect(&mm)
}

/// Both shipped J0 maps are symplectic on the doubled space at states on and off the PL
/// surface: the defect is rounding (entries of M are O(1) at T_isco; 1e-12 allows ~100 ulp
/// of accumulated products through 8 modules and, for IP, the Kepler solve).
#[test]
fn shipped_j0_maps_are_symplectic_on_the_doubled_space() {
    let sys = System::paper();
    let states = draw_states(&Annulus::default(), 6, 77);
    for id in ["nn-j0:seed=1", "nn-j0-ip:seed=2"] {
        let m = arm(id);
        let mut worst: f64 = 0.0;
        for (k, z) in states.iter().enumerate() {
            let mut c = doubled::lift(z);
            if k % 2 == 1 {
                for (i, x) in c.iter_mut().enumerate() {
                    *x += 1e-2 * ((i as f64) - 3.5) / 3.5;
                }
            }
            worst = worst.max(symplectic_defect(&m, &c, sys.t_isco));
        }
        println!("{id}: doubled-space symplecticity defect |M^T J M - J| = {worst:.2e}");
        assert!(worst < 1e-12, "{id}: {worst:e}");
    }
}

/// The one-window error against h on 128 fresh annulus states (truth: Taylor-20): the plain
/// map's error grows linearly with h (slope 1 +- 0.2: zeroth-order consistency, the paper's
/// finding), the IP map is at least 100x below it at T_isco and below its own network-off
/// map (the Kepler flow alone). Measured: see --nocapture.
#[test]
fn one_window_error_against_h() {
    let sys = System::paper();
    let law = sys.vacuum();
    let states = draw_states(&Annulus::default(), 128, 4242);
    let mut at_isco = Vec::new();
    for id in ["nn-j0:seed=1", "nn-j0-ip:seed=1", "nn-j0-ip:off"] {
        let m = arm(id);
        let s = one_window_study(&m, &law, &states, sys.t_isco).unwrap();
        let slope = sinfonia::maps::nn::j0::log_slope(&s);
        println!(
            "{id}: {} (slope {slope:.2})",
            s.iter()
                .map(|(h, e)| format!("{e:.3e}@{h:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if id == "nn-j0:seed=1" {
            assert!((slope - 1.0).abs() < 0.2, "plain slope {slope}");
        }
        at_isco.push(s.last().unwrap().1);
    }
    println!(
        "plain / IP at T_isco: {:.0}; IP network off / on: {:.2}",
        at_isco[0] / at_isco[1],
        at_isco[2] / at_isco[1]
    );
    assert!(at_isco[0] > 100.0 * at_isco[1]);
    assert!(at_isco[2] > at_isco[1]);
}

/// Fits: the chained state's derivative in a trial drag's kappa through the J0-IP map (the
/// drag enters by the Strang half kicks) against central differences (step 1e-3 kappa:
/// truncation ~1e-6 relative), to 1e-5.
#[test]
fn j0_differentiates_for_fits() {
    let sys = System::paper();
    let m = arm("nn-j0-ip:seed=1");
    let rule = WindowRule::Fixed(sys.t_isco);
    let kappa = 3e-8;
    let run = |k: Dual64| -> Dual64 {
        let a = m
            .lift_with(
                Some(Drag {
                    kappa: k,
                    p: Dual64::from(1.0),
                }),
                None,
            )
            .unwrap();
        let z0: [Dual64; 4] = lift(&sys.z0());
        let ch = chain::run(&a, &rule, &sys, &z0, 50.0, |_, w, _| Ok(*w)).unwrap();
        ch.z.last().unwrap()[1]
    };
    let d = run(Dual64::new(kappa, 1.0)).eps;
    let dk = 1e-3 * kappa;
    let fd = (run(Dual64::from(kappa + dk)).re - run(Dual64::from(kappa - dk)).re) / (2.0 * dk);
    println!("nn-j0-ip: d y / d kappa after 50 time units: dual {d:.6e}, central {fd:.6e}");
    assert!(d != 0.0 && (d - fd).abs() < 1e-5 * d.abs(), "{d} vs {fd}");
    // with no trial force the lifted map is the map itself, bit for bit
    let a = m.lift_with::<f64>(None, None).unwrap();
    let z = sys.z0();
    assert_eq!(
        a.step(&z, sys.t_isco).unwrap(),
        m.step(&z, sys.t_isco).unwrap()
    );
}

/// Training gives the same bits on one thread and on two (a 200-step run of each variant).
#[test]
fn training_is_thread_count_independent() {
    let sys = System::paper();
    let law = sys.vacuum();
    for v in [Variant::Plain, Variant::Ip] {
        let cfg = J0Config {
            steps: 200,
            ..J0Config::new(v, 5)
        };
        let run = |n: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
                .install(|| train(&sys, &law, &cfg, &|_, _, _| {}).unwrap().0)
        };
        let (a, b) = (run(1), run(2));
        assert!(a.net == b.net && a.extra == b.extra, "{v:?}");
    }
}
