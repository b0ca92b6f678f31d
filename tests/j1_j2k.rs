//! SIMFONIA-J1 (Taylor tower) and SIMFONIA-J2K (Chebyshev EDMD) checks.

use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j1::{self, Taylor};
use sinfonia::maps::j2k::{self, J2k, J2kConfig};
use sinfonia::maps::WindowMap;
use sinfonia::physics::system::{ang_mom, energy, State, System};
use sinfonia::physics::taylor::Series;
use std::path::PathBuf;

fn err(a: &State, b: &State) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn err2(a: &State, b: &State) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn reference(law: &sinfonia::physics::system::ForceLaw, z: &State, h: f64) -> State {
    j1::taylor_flow(law, z, h, 26, 6).unwrap()
}

#[test]
fn series_arithmetic_matches_known_functions() {
    let n = 18;
    let t = 0.1;
    let x = Series::var(0.7, n); // 0.7 + t
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() <= 1e-14 * b.abs().max(1.0),
            "{what}: {a} vs {b}"
        )
    };
    close(x.powf(-1.5).unwrap().eval(t), 0.8f64.powf(-1.5), "pow -3/2");
    close(x.powf(2.5).unwrap().eval(t), 0.8f64.powf(2.5), "pow 5/2");
    close(x.exp().eval(t), 0.8f64.exp(), "exp");
    close(x.ln().unwrap().eval(t), 0.8f64.ln(), "ln");
    let (s, c) = x.sin_cos();
    close(s.eval(t), 0.8f64.sin(), "sin");
    close(c.eval(t), 0.8f64.cos(), "cos");
    let one = Series::constant(1.0, n);
    close(one.div(&x).unwrap().eval(t), 1.0 / 0.8, "div");
    // composite: exp(sin(x)) / (x^2)^(3/4) and the chain rule through deriv
    let f = s.exp().div(&x.mul(&x).powf(0.75).unwrap()).unwrap();
    close(
        f.eval(t),
        0.8f64.sin().exp() / 0.8f64.powf(1.5),
        "composite",
    );
    let df = f.deriv().eval(t);
    let u = 0.8f64;
    let exact = u.sin().exp() * (u.cos() * u.powf(-1.5) - 1.5 * u.powf(-2.5));
    assert!((df - exact).abs() < 1e-12, "deriv {df} vs {exact}");
    // binomial coefficients of (1 + t)^alpha
    let b = Series::var(1.0, 6).powf(-0.5).unwrap();
    let exact = [1.0, -0.5, 0.375, -0.3125, 0.2734375, -0.24609375];
    for k in 0..6 {
        assert!((b.0[k] - exact[k]).abs() < 1e-15, "binomial k={k}");
    }
    assert!(Series::constant(-1.0, 4).powf(0.5).is_none());
    assert!(Series::constant(0.0, 4).ln().is_none());
}

#[test]
fn reference_taylor_flow_is_converged() {
    let sys = System::paper();
    let law = sys.vacuum().with_drag(3e-8, 1.0).with_radial(5e-4);
    for z in [sys.z0(), [0.56, 0.1, -0.2, 1.28], [0.8, -0.3, 0.3, 0.9]] {
        let a = j1::taylor_flow(&law, &z, sys.t_isco, 20, 2).unwrap();
        let b = reference(&law, &z, sys.t_isco);
        assert!(err(&a, &b) < 3e-16, "{:e}", err(&a, &b));
    }
}

#[test]
fn j1_one_window_errors_match_spec() {
    let sys = System::paper();
    let law = sys.vacuum();
    let z0 = sys.z0();
    let h = sys.t_isco;
    let r = reference(&law, &z0, h);
    for (p, spec) in [(3usize, 4.3e-6), (5, 1.2e-9), (7, 1.9e-13)] {
        let w = Taylor::new(law, p, false).step(&z0, h).unwrap();
        // SPEC's figures are the Euclidean norm of the 4-vector error
        let e = err2(&w, &r);
        println!("p = {p}: one-window error {e:.3e} (SPEC {spec:.1e})");
        assert!(e < 3.0 * spec && e > spec / 3.0, "p={p}: {e:e} vs {spec:e}");
        // order of convergence in h: local error ~ h^(p+1)
        // (from h and 2h: at h/2 the p = 7 error nears rounding)
        let e2 = err2(
            &Taylor::new(law, p, false).step(&z0, 2.0 * h).unwrap(),
            &reference(&law, &z0, 2.0 * h),
        );
        let order = (e2 / e).log2();
        println!(
            "p = {p}: observed local order {order:.2} (expect {})",
            p + 1
        );
        assert!(
            (order - (p + 1) as f64).abs() < 0.3,
            "p={p} local order {order}"
        );
    }
    // the tower from the full field: drag and radial terms enter
    let full = law.with_drag(3e-8, 1.0).with_radial(5e-4);
    let w = Taylor::new(full, 7, false).step(&z0, h).unwrap();
    assert!(err(&w, &reference(&full, &z0, h)) < 1e-12);
    assert!(err(&w, &reference(&law, &z0, h)) > 1e-7);
}

#[test]
fn j1_bad_inputs_are_errors() {
    let sys = System::paper();
    let law = sys.vacuum();
    assert!(Taylor::new(law, 0, false).step(&sys.z0(), 0.1).is_err());
    assert!(Taylor::new(law, 31, false).step(&sys.z0(), 0.1).is_err());
    assert!(Taylor::new(law, 5, false)
        .step(&[0.0, 0.0, 1.0, 0.0], 0.1)
        .is_err());
    assert!(Taylor::new(law, 5, false)
        .step(&[f64::NAN, 0.0, 1.0, 0.0], 0.1)
        .is_err());
    assert!(Taylor::new(law, 5, true)
        .step(&sys.z0(), f64::INFINITY)
        .is_err());
    assert_eq!(Taylor::new(law, 7, true).id(), "j1-taylor7+proj");
    assert_eq!(Taylor::new(law, 5, false).id(), "j1-taylor5");
}

#[test]
fn projection_lands_on_the_arc_targets() {
    let sys = System::paper();
    let law = sys.vacuum().with_drag(3e-8, 1.0);
    let h = sys.t_isco;
    for z in [sys.z0(), [0.6, 0.2, -0.35, 1.15]] {
        let tc = j1::coeffs(&law, &z, 5).unwrap();
        let (de, dl) = j1::arc_targets(&law, |t| tc.eval(t), h, 8);
        let w = Taylor::new(law, 5, true).step(&z, h).unwrap();
        assert!((energy(&w) - energy(&z) - de).abs() < 2e-15, "E");
        assert!((ang_mom(&w) - ang_mom(&z) - dl).abs() < 2e-15, "L");
        // and the targets are the true flux over the window to high accuracy
        let r = reference(&law, &z, h);
        let de_true = energy(&r) - energy(&z);
        assert!(
            (de - de_true).abs() < 1e-6 * de_true.abs(),
            "dE {de:e} vs {de_true:e}"
        );
    }
}

#[test]
fn j1_short_chain_taylor7_proj_tracks_reference() {
    let sys = System::paper();
    let law = sys.vacuum();
    let rule = WindowRule::Fixed(sys.t_isco);
    let t_end = 2000.0 * sys.t_isco;
    let reference_map = RefMap(law);
    let r = chain::run(&reference_map, &rule, &sys, &sys.z0(), t_end, |_, w, _| {
        Ok(*w)
    })
    .unwrap();
    for (p, proj, tol) in [(7, true, 1e-9), (7, false, 1e-6), (5, true, 1e-6)] {
        let c = chain::run(
            &Taylor::new(law, p, proj),
            &rule,
            &sys,
            &sys.z0(),
            t_end,
            |_, w, _| Ok(*w),
        )
        .unwrap();
        assert_eq!(c.t, r.t);
        let zl = c.z.last().unwrap();
        let zr = r.z.last().unwrap();
        let dphi = (zl[1].atan2(zl[0]) - zr[1].atan2(zr[0])).abs();
        println!("p={p} proj={proj}: dphi after 2000 windows {dphi:.3e}");
        assert!(dphi < tol, "p={p} proj={proj} dphi {dphi:e}");
    }
}

struct RefMap(sinfonia::physics::system::ForceLaw);
impl WindowMap<f64> for RefMap {
    fn id(&self) -> String {
        "ref".into()
    }
    fn step(&self, z: &State, h: f64) -> sinfonia::error::Result<State> {
        j1::taylor_flow(&self.0, z, h, 20, 2)
    }
}

fn tmp_cache(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sinfonia-j2k-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn j2k_feature_counts() {
    let expect = [(2, 10), (3, 20), (4, 35), (6, 84), (8, 165), (10, 286)];
    for (d, n) in expect {
        assert_eq!(j2k::n_features(d), n);
        let mut out = vec![f64::NAN; n];
        j2k::dictionary(
            &[0.7, 0.0, 1.0],
            &[0.5, -1e-3, 0.999],
            &[1.0, 1e-3, 1.001],
            d,
            &mut out,
        );
        assert!(out.iter().all(|v| v.is_finite() && v.abs() <= 1.0 + 1e-12));
        assert_eq!(out[0], 1.0);
    }
}

#[test]
fn j2k_fit_improves_with_degree_and_cache_round_trips() {
    let sys = System::paper();
    let law = sys.vacuum();
    let dir = tmp_cache("deg");
    let held: Vec<State> = j2k::draw_states(&Default::default(), 200, 99);
    let truth: Vec<State> = held
        .iter()
        .map(|z| j2k::w_true(&law, z, sys.t_isco).unwrap())
        .collect();
    let mut last = (f64::INFINITY, f64::INFINITY);
    for d in [2, 4, 6, 8] {
        let mut cfg = J2kConfig::new(&sys, d);
        cfg.n_train = 4096;
        cfg.cache_dir = Some(dir.clone());
        let m = J2k::train(&sys, &law, &cfg).unwrap();
        assert_eq!(m.id(), format!("j2k-d{d}"));
        // held-out relative one-window error of W (the interaction-picture increment)
        let mut e = 0.0f64;
        for (z, w) in held.iter().zip(&truth) {
            let p = m.predict_w(z).unwrap();
            let inc = err(w, z);
            e = e.max(err(&p, w) / inc);
        }
        println!(
            "d={d}: residual {:.3e}, held-out rel error {e:.3e}, train {:.2}s",
            m.residual, m.train_seconds
        );
        assert!(
            m.residual < last.0 && e < last.1,
            "d={d}: {} {e}",
            m.residual
        );
        last = (m.residual, e);
    }
    // cache: the second call loads and gives the identical matrix
    let mut cfg = J2kConfig::new(&sys, 6);
    cfg.n_train = 4096;
    cfg.cache_dir = Some(dir.clone());
    let a = J2k::train(&sys, &law, &cfg).unwrap();
    assert!(a.fit_from_cache);
    let (dpath, fpath) = j2k::cache_paths(&sys, &law, &cfg);
    std::fs::remove_file(&fpath).unwrap();
    let b = J2k::train(&sys, &law, &cfg).unwrap();
    assert!(!b.fit_from_cache && b.data_from_cache);
    assert_eq!(a.coef, b.coef);
    // corrupt both files: detected, retrained, same result
    let mut bytes = std::fs::read(&fpath).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x40;
    std::fs::write(&fpath, &bytes).unwrap();
    std::fs::write(&dpath, b"garbage").unwrap();
    let c = J2k::train(&sys, &law, &cfg).unwrap();
    assert!(!c.fit_from_cache && !c.data_from_cache);
    assert_eq!(a.coef, c.coef);
    let d = J2k::train(&sys, &law, &cfg).unwrap();
    assert!(d.fit_from_cache);
    assert_eq!(a.coef, d.coef);
    // another seed is another key
    cfg.seed += 1;
    let e = J2k::train(&sys, &law, &cfg).unwrap();
    assert!(!e.fit_from_cache && a.coef != e.coef);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn j2k_maps_and_controls() {
    let sys = System::paper();
    let law = sys.vacuum();
    let dir = tmp_cache("maps");
    let mut cfg = J2kConfig::new(&sys, 6);
    cfg.n_train = 2048;
    cfg.cache_dir = Some(dir.clone());
    cfg.proj = true;
    let m = J2k::train(&sys, &law, &cfg).unwrap();
    assert_eq!(m.id(), "j2k-d6+proj");
    let z = sys.z0();
    let h = sys.t_isco;
    let w = m.step(&z, h).unwrap();
    let r = reference(&law, &z, h);
    assert!(err(&w, &r) < 1e-9, "{:e}", err(&w, &r));
    // projected endpoint on the Taylor-7 arc targets
    let tc = j1::coeffs(&law, &z, 7).unwrap();
    let (de, dl) = j1::arc_targets(&law, |t| tc.eval(t), h, 8);
    assert!((energy(&w) - energy(&z) - de).abs() < 2e-15);
    assert!((ang_mom(&w) - ang_mom(&z) - dl).abs() < 2e-15);
    // wrong window and bad input are errors
    assert!(m.step(&z, 2.0 * h).is_err());
    assert!(m.step(&[f64::NAN, 0.0, 0.0, 1.0], h).is_err());
    let mut bad = cfg.clone();
    bad.degree = 0;
    assert!(J2k::train(&sys, &law, &bad).is_err());
    bad.degree = 10;
    bad.n_train = 100;
    assert!(J2k::train(&sys, &law, &bad).is_err());
    // controls
    let id = J2k::identity(&law, false);
    assert_eq!(id.id(), "j2k-identity");
    assert_eq!(
        id.step(&z, h).unwrap(),
        sinfonia::physics::kepler::flow_f64(&z, h).unwrap()
    );
    assert_eq!(J2k::identity(&law, true).id(), "j2k-identity+proj");
    // an unwritable cache is reported, not fatal
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("not-a-dir");
    std::fs::write(&file, b"x").unwrap();
    let mut cfg2 = cfg.clone();
    cfg2.n_train = 512;
    cfg2.degree = 3;
    cfg2.cache_dir = Some(file.join("sub"));
    let m2 = J2k::train(&sys, &law, &cfg2).unwrap();
    assert!(m2.cache_error.is_some() && !m2.fit_from_cache);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn j1_generic_over_duals_gives_parameter_derivatives() {
    use sinfonia::physics::real::{lift, Dual64};
    use sinfonia::physics::system::Drag;
    let sys = System::paper();
    let h = sys.t_isco;
    let (kappa, p) = (3e-8, 1.0);
    // at r = 0.6 (ln r = -0.5) the drag depends visibly on its exponent p
    let z_start = [0.6, 0.0, 0.0, 0.6f64.powf(-0.5)];
    // the projection's lambda is ill-conditioned near the circle (dE/dlambda ~ e^2), so
    // rounding differences between the f64 and dual paths grow there: looser tolerances.
    for (proj, tol_re, tol_d) in [(false, 1e-14, 1e-6f64), (true, 1e-10, 1e-2)] {
        let run_f64 = |k: f64, pp: f64| {
            let m = Taylor::new(sys.vacuum().with_drag(k, pp), 7, proj);
            let mut z = z_start;
            for _ in 0..50 {
                z = m.step(&z, h).unwrap();
            }
            z
        };
        let base = run_f64(kappa, p);
        for which in 0..2 {
            let mut law = sys.vacuum().with_drag(kappa, p).lift::<Dual64>();
            law.drag = Some(if which == 0 {
                Drag {
                    kappa: Dual64::new(kappa, 1.0),
                    p: Dual64::from(p),
                }
            } else {
                Drag {
                    kappa: Dual64::from(kappa),
                    p: Dual64::new(p, 1.0),
                }
            });
            let m = Taylor::new(law, 7, proj);
            let mut z: [Dual64; 4] = lift(&z_start);
            for _ in 0..50 {
                z = m.step(&z, Dual64::from(h)).unwrap();
            }
            let d = if which == 0 { kappa * 0.1 } else { 1e-2 };
            // central differences: exact for kappa (linear), O(d^2) for p
            let tol_d = if which == 0 { tol_d } else { tol_d.max(1e-3) };
            let (zp, zm) = if which == 0 {
                (run_f64(kappa + d, p), run_f64(kappa - d, p))
            } else {
                (run_f64(kappa, p + d), run_f64(kappa, p - d))
            };
            let scale = zp
                .iter()
                .zip(&zm)
                .map(|(a, b)| ((a - b) / (2.0 * d)).abs())
                .fold(0.0, f64::max);
            for i in 0..4 {
                assert!(
                    (z[i].re - base[i]).abs() < tol_re,
                    "proj {proj}: real part {} vs {}",
                    z[i].re,
                    base[i]
                );
                let fd = (zp[i] - zm[i]) / (2.0 * d);
                assert!(
                    (z[i].eps - fd).abs() <= tol_d * scale,
                    "proj {proj} param {which} comp {i}: ad {} fd {fd}",
                    z[i].eps
                );
            }
        }
    }
}

#[test]
fn shell_projection_accepts_rounding_level_shortfall_only() {
    let w: State = [0.9, 0.1, -0.01, 1.05];
    let l: f64 = ang_mom(&w);
    let e_min = -0.5 / (l * l);
    let p = sinfonia::physics::projection::project(&w, e_min - 1e-15 * e_min.abs(), l).unwrap();
    assert!((energy(&p) - e_min).abs() < 1e-15 && (ang_mom::<f64>(&p) - l).abs() < 1e-15);
    assert!(sinfonia::physics::projection::project(&w, e_min - 1e-10 * e_min.abs(), l).is_err());
    let p = sinfonia::physics::projection::project(&w, e_min + 1e-9, l).unwrap();
    assert!((energy::<f64>(&p) - e_min - 1e-9).abs() < 1e-15);
}
