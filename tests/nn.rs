//! The learned SINFONIA-J2 arms (issue 13): the teacher against an independent solve, the
//! network-off limit, equivariance, the secular panel's prediction against a chained run,
//! the shipped weight files (keys, refusals, bit-for-bit retraining) and derivatives
//! through a network for fits.
//! Run with `cargo test --release --test nn -- --nocapture` to see the measured numbers.

use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::{one_window, Truth};
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2::J2;
use sinfonia::maps::j2k::{draw_states, Annulus};
use sinfonia::maps::nn::field::{InputBox, Prior, ResidualField};
use sinfonia::maps::nn::secular::Panel;
use sinfonia::maps::nn::train::w_true;
use sinfonia::maps::nn::{load_weights, shipped_names, NnId, NnJ2};
use sinfonia::maps::registry::FitArm;
use sinfonia::maps::WindowMap;
use sinfonia::nn::Mlp;
use sinfonia::physics::kepler::flow_f64;
use sinfonia::physics::real::Dual64;
use sinfonia::physics::system::{t_orb, Drag, State, System};
use std::sync::Arc;

fn maxdiff(a: &State, b: &State) -> f64 {
    (0..4).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

/// The Taylor-20 teacher against an independent DOP853 solve at rtol 1e-13 (whose own error
/// over one orbit is ~1e-13 per unit state): one and four orbits from annulus states.
#[test]
fn teacher_matches_dop853_over_one_and_four_orbits() {
    let sys = System::paper();
    let law = sys.vacuum();
    for z in draw_states(&Annulus::default(), 4, 99) {
        for k in [1.0, 4.0] {
            let h = k * t_orb(&z).unwrap();
            let a = w_true(&law, &z, h).unwrap();
            let b = flow_f64(&one_window(&law, &z, h, 1e-13).unwrap(), -h).unwrap();
            let d = maxdiff(&a, &b);
            println!("k = {k}: |W_taylor - W_dop853| = {d:.2e}");
            assert!(d < 5e-12 * k, "{d:e}");
        }
    }
}

fn field(n_in: usize, seed: u64, zero_last: bool) -> ResidualField {
    let ann = Annulus::default();
    ResidualField {
        net: Mlp::glorot(&[n_in, 16, 16, 4], seed, zero_last).unwrap(),
        input: InputBox {
            lo: ann.lo(),
            hi: ann.hi(),
            lnk: if n_in == 4 { Some((-4.0, 1.4)) } else { None },
        },
        prior: Prior {
            c: [-20.0, -19.0, -21.0, -20.5],
            s: [1.0, -0.5, 2.0, 0.3],
            t: [0.0, 0.2, 0.0, 0.1],
            ln_a: (-0.7, 0.05),
            ln_k: (-4.0, 1.4),
        },
    }
}

/// A network whose output layer is zero leaves the map exactly the network-free one (the
/// analytic map is in the family), bit for bit, for every base.
#[test]
fn zero_network_is_the_base_map_bitwise() {
    let sys = System::paper();
    let law = sys.vacuum();
    let z = sys.z0();
    for id in ["j2-exp1", "j2-exp", "j2-omega2", "j2-exp1+proj"] {
        let base = J2::from_id(id, law).unwrap();
        let mut m = base.clone();
        m.residual = Some(Arc::new(field(3, 5, true)));
        for h in [sys.t_isco, t_orb(&z).unwrap()] {
            let a = base.step(&z, h).unwrap();
            let b = m.step(&z, h).unwrap();
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{id}"
            );
        }
    }
}

/// Equivariance: the field at a rotated state is the rotated field, to rounding: the radial
/// momentum input is `q^.p` (absolute rounding ~1e-16) scaled by 1/pr_half = 1e3 onto the
/// network's box, so 1e-11 relative is the bound.
#[test]
fn learned_field_is_rotation_equivariant() {
    let f = field(4, 8, false);
    let z = draw_states(&Annulus::default(), 1, 3)[0];
    let h = 2.0;
    let v = f.eval(&z, h).unwrap();
    let scale = v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    assert!(scale > 0.0);
    for ang in [0.3f64, 2.0, -1.1] {
        let (s, c) = ang.sin_cos();
        let rot = |w: &State| {
            [
                c * w[0] - s * w[1],
                s * w[0] + c * w[1],
                c * w[2] - s * w[3],
                s * w[2] + c * w[3],
            ]
        };
        let vr = f.eval(&rot(&z), h).unwrap();
        let d = maxdiff(&vr, &rot(&v));
        assert!(d <= 1e-11 * scale, "{ang}: {d:e} of {scale:e}");
    }
}

/// The secular panel's linear-response prediction (no chain, 48 one-window solves) against
/// the chained phase error of the same network-off map over the paper's span: for
/// exp(Omega1 + Omega2) per orbit (chained 4.69e-4 rad) the error is all secular and the
/// prediction holds to 1% (the prediction keeps the quadrupole rate only). For exp(chi1) it
/// does not (predicted 3.1e-4 / 1.7e-4 on E / L against 1.39e-3 chained): that map's error
/// has a non-secular part, the periapsis direction chi1 cannot reach (paper Sec. 3.3), and
/// E and L predictions disagree, which flags it.
#[test]
fn panel_predicts_the_chained_error_of_the_network_off_map() {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let truth = Truth::solve(&sys, &law, t_end, 1e-13).unwrap();
    let panel = Panel::new(&sys, 0.9, 48, |z| t_orb(z), |z, h| w_true(&law, z, h)).unwrap();
    for (id, secular) in [("j2-omega2", true), ("j2-exp", false)] {
        let m = J2::from_id(id, law).unwrap();
        let rule = WindowRule::Orbits(1.0);
        let ch = chain::run(&m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w)).unwrap();
        let sc = score(&sys, &ch.t, &ch.z, &truth, 0.9).unwrap();
        let u: Vec<State> = panel
            .z
            .iter()
            .zip(&panel.h)
            .map(|(z, &h)| m.ip_endpoint(z, h).unwrap())
            .collect();
        let (pe, pl) = panel.predicted(&u);
        println!(
            "{id}@orbit: chained {:.4e} rad, predicted dphi_E {pe:.4e}, dphi_L {pl:.4e}",
            sc.dphi_rad
        );
        if secular {
            assert!((pe - sc.dphi_rad).abs() < 0.01 * sc.dphi_rad.abs(), "{id}");
            assert!((pl - sc.dphi_rad).abs() < 0.01 * sc.dphi_rad.abs(), "{id}");
        } else {
            // the flag: E and L disagree by more than 30%, and neither explains the chain
            assert!((pe - pl).abs() > 0.3 * pe.abs().max(pl.abs()), "{id}");
            assert!(pe.abs().max(pl.abs()) < 0.5 * sc.dphi_rad.abs(), "{id}");
        }
    }
}

/// Every learned bench row's weights are shipped, load under their key, and give a map that
/// steps; a file with another key is refused by name.
#[test]
fn shipped_weights_load_under_their_keys() {
    let sys = System::paper();
    let law = sys.vacuum();
    let names = shipped_names();
    assert!(names.len() >= 63, "{names:?}");
    for id in sinfonia::bench::registry::LEARNED_BENCH {
        let (arm, w) = id.split_once('@').unwrap();
        let rule = WindowRule::parse(w, &sys).unwrap();
        for s in 1..=3 {
            let a = NnId::with_seed(arm, s);
            let cx = sinfonia::maps::registry::ArmContext {
                sys: &sys,
                law: &law,
                rule: &rule,
            };
            let m = (sinfonia::maps::registry::family(&a).unwrap().build)(&a, &cx).unwrap();
            let z = sys.z0();
            let h = rule.h(&z).unwrap();
            let w = m.step(&z, h).unwrap();
            assert!(w.iter().all(|x| x.is_finite()), "{a}");
        }
    }
    // a foreign key: the seed-1 file read as seed 2's
    let rule = WindowRule::Orbits(1.0);
    let nn = NnId::parse("nn-j2-res:base=omega2,seed=1", &sys, &rule).unwrap();
    let dir = std::env::temp_dir().join(format!("sinfonia-nn-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg2 = nn.cfg.clone();
    cfg2.seed = 2;
    let w1 = load_weights(&sys, &law, &nn.cfg).unwrap();
    w1.save(&dir.join(cfg2.file_name())).unwrap();
    std::env::set_var("SINFONIA_WEIGHTS", &dir);
    let e = load_weights(&sys, &law, &cfg2).unwrap_err().to_string();
    std::env::remove_var("SINFONIA_WEIGHTS");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        e.contains(&cfg2.file_name()) && e.contains("another configuration"),
        "{e}"
    );
}

/// Derivatives for fits: the chained state's derivative in a trial drag's kappa through a
/// learned arm (dual numbers through the network) against central differences.
#[test]
fn learned_arm_differentiates_through_the_network() {
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::Orbits(1.0);
    let arm = NnJ2::from_id("nn-j2-res:base=omega2,secular,seed=1", &sys, &law, &rule).unwrap();
    check_kappa_derivative(&arm, &rule, 200.0, "nn-j2-res");
}

/// d y / d kappa of the chained state after `t_end` through `arm` (dual numbers) against
/// central differences (step 1e-3 kappa: truncation ~1e-6 relative), to 1e-5.
fn check_kappa_derivative<A: FitArm>(arm: &A, rule: &WindowRule, t_end: f64, what: &str) {
    let sys = System::paper();
    let kappa = 3e-8;
    let run = |k: Dual64| -> Dual64 {
        let m = arm
            .lift_with(
                Some(Drag {
                    kappa: k,
                    p: Dual64::from(1.0),
                }),
                None,
            )
            .unwrap();
        let z0: [Dual64; 4] = sinfonia::physics::real::lift(&sys.z0());
        let ch = chain::run(&m, rule, &sys, &z0, t_end, |_, w, _| Ok(*w)).unwrap();
        ch.z.last().unwrap()[1]
    };
    let d = run(Dual64::new(kappa, 1.0)).eps;
    let dk = 1e-3 * kappa;
    let fd = (run(Dual64::from(kappa + dk)).re - run(Dual64::from(kappa - dk)).re) / (2.0 * dk);
    println!(
        "{what}: d y / d kappa after {t_end} time units: dual {d:.6e}, central difference {fd:.6e}"
    );
    assert!((d - fd).abs() < 1e-5 * d.abs(), "{what}: {d} vs {fd}");
}

/// `sinfonia train` on one thread reproduces the shipped file (trained on two) bit for bit.
#[test]
fn train_reproduces_a_shipped_file_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("sinfonia-train-{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sinfonia"))
        .args(["train", "nn-j2@isco", "--seed", "2", "--out"])
        .arg(&dir)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let name = "nn-j2-isco-s2.bin";
    let fresh = std::fs::read(dir.join(name)).unwrap();
    let shipped = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("weights")
            .join(name),
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        fresh == shipped,
        "retrained {name} differs from the shipped file"
    );
}

/// Bad ids and windows are refused with the offending part named, and nothing is written.
#[test]
fn train_refuses_bad_ids() {
    let dir = std::env::temp_dir().join(format!("sinfonia-train-bad-{}", std::process::id()));
    for (id, needle) in [
        ("nn-j2-res:base=exp2@orbit", "base=exp2"),
        ("nn-j2-res@2orbit", "trained for @isco and @orbit"),
        ("nn-j2-res:secular", "names its window"),
        ("nn-j2-foo@isco", "unknown learned arm"),
        ("nn-j2-ladder+proj@orbit", "no projection"),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_sinfonia"))
            .args(["train", id, "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{id}: {err}");
        assert!(err.contains(needle), "{id}: {err}");
        assert!(!dir.exists() || std::fs::read_dir(&dir).unwrap().next().is_none());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// SINFONIA-J2K on held-out states (a fresh draw, exact W_true): the dictionary fitted by
/// Adam reaches the least-squares fit of the same draw (within 1.5x of its one-window error),
/// and the MLP encoder stays orders of magnitude above it (the representation, not the
/// optimiser: Adam on the dictionary does not leave a gap). Measured: see --nocapture.
#[test]
fn j2k_by_adam_reaches_least_squares_and_the_encoder_does_not() {
    use sinfonia::maps::j2k::{from_id as j2k_from_id, w_true as j2k_w_true};
    use sinfonia::maps::nn::j2k::NnJ2k;
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::Fixed(sys.t_isco);
    let states = draw_states(&Annulus::default(), 500, 4242);
    let truth: Vec<State> = states
        .iter()
        .map(|z| j2k_w_true(&law, z, sys.t_isco).unwrap())
        .collect();
    let err = |pred: &dyn Fn(&State) -> State| -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for (z, w) in states.iter().zip(&truth) {
            let p = pred(z);
            for k in 0..4 {
                num += (p[k] - w[k]).powi(2);
                den += (w[k] - z[k]).powi(2);
            }
        }
        (num / den).sqrt()
    };
    let ls = j2k_from_id("j2k-d8", &sys, &law, &rule).unwrap();
    let e_ls = err(&|z| ls.predict_w(z).unwrap());
    let adam = NnJ2k::from_id("nn-j2k-adam:seed=1", &sys, &law, &rule).unwrap();
    let e_adam = err(&|z| adam.predict_w(z).unwrap());
    let mlp = NnJ2k::from_id("nn-j2k-mlp:seed=1", &sys, &law, &rule).unwrap();
    let e_mlp = err(&|z| mlp.predict_w(z).unwrap());
    println!("held-out relative one-window error: least squares {e_ls:.3e}, Adam {e_adam:.3e}, MLP encoder {e_mlp:.3e}");
    assert!(e_adam < 1.5 * e_ls, "{e_adam:e} vs {e_ls:e}");
    assert!(e_mlp > 100.0 * e_ls, "{e_mlp:e} vs {e_ls:e}");
}

/// SINFONIA-J1's features for any weights: exact consistency `Phi(u, 0) = u`, and order
/// confinement (the learned term is `O(h^6)`: halving h divides the map's departure from
/// Taylor-5 by 2^6, to the rounding of the difference).
#[test]
fn j1_remainder_is_consistent_and_order_confined() {
    use sinfonia::maps::j1::Taylor;
    use sinfonia::maps::nn::j1::NnJ1;
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::Fixed(sys.t_isco);
    let m = NnJ1::from_id("nn-j1-rem:obj=ode,seed=1", &sys, &law, &rule).unwrap();
    let t5 = Taylor::new(law, 5, false);
    let z = sys.z0();
    assert_eq!(m.step(&z, 0.0).unwrap(), z);
    let dev = |h: f64| maxdiff(&m.step(&z, h).unwrap(), &t5.step(&z, h).unwrap());
    let (d1, d2) = (dev(sys.t_isco), dev(sys.t_isco / 2.0));
    println!(
        "departure from Taylor-5: {d1:.3e} at T_isco, {d2:.3e} at T_isco/2, ratio {:.2}",
        d1 / d2
    );
    assert!(
        d1 > 0.0 && ((d1 / d2) / 64.0 - 1.0).abs() < 1e-3,
        "{d1:e} {d2:e}"
    );
}

/// The learned J1 remainder as a fit's forward model: the chained state's derivative in a
/// trial drag's kappa (dual numbers through the Taylor tower and the network).
#[test]
fn j1_remainder_differentiates_for_fits() {
    use sinfonia::maps::nn::j1::NnJ1;
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::Fixed(sys.t_isco);
    let arm = NnJ1::from_id("nn-j1-rem:obj=ode,seed=1+proj", &sys, &law, &rule).unwrap();
    check_kappa_derivative(&arm, &rule, 30.0, "nn-j1-rem+proj");
}

/// Checkpoints (issue 34.3): observing a training run changes none of its bits, a checkpoint
/// comes every `every` steps, and the last one (taken after the final Adam step of a run
/// without the secular stage) holds the returned network: its panel prediction is the
/// report's `secular_plain`. A small run (512 states, 60 steps) keeps it quick.
#[test]
fn checkpoints_observe_a_training_run_without_changing_it() {
    use sinfonia::maps::nn::train::{train, train_observed};
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::parse("isco", &sys).unwrap();
    let mut cfg = NnId::parse("nn-j2:seed=1", &sys, &rule).unwrap().cfg;
    cfg.n_train = 512;
    cfg.n_val = 64;
    cfg.batch = 64;
    cfg.steps = 60;
    cfg.sec_panel = 8;
    let (w0, r0) = train(&sys, &law, &cfg, &|_, _, _, _| {}).unwrap();
    let mut seen = Vec::new();
    let (w1, r1) = train_observed(&sys, &law, &cfg, &|_, _, _, _| {}, 20, &mut |c| {
        seen.push((c.step, c.secular, c.val_loss));
        Ok(())
    })
    .unwrap();
    assert_eq!(w0.net.params(), w1.net.params());
    assert_eq!(w0.extra, w1.extra);
    assert_eq!(w0.key, w1.key);
    let steps: Vec<usize> = seen.iter().map(|s| s.0).collect();
    assert_eq!(steps, vec![20, 40, 60]);
    let last = seen.last().unwrap();
    assert_eq!(last.1, r1.secular_plain);
    assert_eq!(last.2, r1.val_loss);
    assert_eq!(r0.secular_plain, r1.secular_plain);
    // the checkpoints differ from one another: they are snapshots, not copies of the end
    assert_ne!(seen[0].1, last.1);
}

/// The J1 projection on the learned map's own arc (issue 34's experiment): with the network
/// off (zero last layer) the own arc is the Taylor-5 arc, so the step is the same bits; with
/// a trained network it differs, by far less than the window moves the state (both project
/// the same endpoint; only the flux targets differ, by the remainder's effect on the fluxes).
#[test]
fn j1_own_arc_projection_reduces_to_the_taylor_arc_without_a_network() {
    use sinfonia::maps::nn::j1::NnJ1;
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::parse("isco", &sys).unwrap();
    let trained = NnJ1::from_id(
        "nn-j1-rem:obj=distill,arc=t5,seed=1+proj",
        &sys,
        &law,
        &rule,
    )
    .unwrap();
    assert!(!trained.own_arc);
    let default = NnJ1::from_id("nn-j1-rem:obj=distill,seed=1+proj", &sys, &law, &rule).unwrap();
    assert!(default.own_arc, "arc=own is the default");
    let off = NnJ1 {
        net: Arc::new(Mlp::glorot(&[3, 64, 64, 64, 4], 1, true).unwrap()),
        ..trained.clone()
    };
    let z = sys.z0();
    let h = sys.t_isco;
    let own = |m: &NnJ1| NnJ1 {
        own_arc: true,
        ..m.clone()
    };
    assert_eq!(off.step(&z, h).unwrap(), own(&off).step(&z, h).unwrap());
    let (a, b) = (
        trained.step(&z, h).unwrap(),
        own(&trained).step(&z, h).unwrap(),
    );
    assert_ne!(a, b);
    // both are projections of the same endpoint: they differ by far less than the window moves
    assert!(maxdiff(&a, &b) < 1e-9 * maxdiff(&a, &z), "{a:?} {b:?}");
}
