//! Property tests of the physics at random valid inputs (issue 10, item 18), with proptest:
//!
//! - `kepler_flow_reversible`: `PhiK_{-h}(PhiK_h(z)) = z` for bound orbits of eccentricity
//!   up to 0.8 and semi-major axis 0.2 to 3 (r0 units), |h| up to 3 periods;
//! - `kepler_jacobian_matches_fd`: the AD Jacobian `kepler::jacobian` against central finite
//!   differences (and symplectic, `M^T J M = J`);
//! - `projection_hits_targets`: `project_delta(z, dE, dL, w)` lands on `E(z) + dE`,
//!   `L(z) + dL` from a nearby quasi-circular `w`;
//! - `j2_energy_balance`: one window of the J2 maps changes the energy by the energy that the
//!   DOP853 truth radiates over the same window (`E(truth end) - E(z)`, checked against the
//!   Gauss quadrature of the flux `F.v` along the truth), at random tube states, drags and
//!   window lengths.
//!
//! Each tolerance is a stated error model times a margin over the largest value measured
//! over 4000 random inputs (`cargo test --release --test prop_physics -- --ignored
//! --nocapture` prints the measured maxima of each normalised error; the asserts need it
//! below 1). Case counts: flow 400, Jacobian 200, projection 1000, energy balance 60 (x 4
//! arms), from a fixed seed (`common::prop_config`). Whole file: under a second of tests in release mode.

mod common;

use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::TestRunner;
use sinfonia::integrators::truth::one_window;
use sinfonia::maps::j2::J2;
use sinfonia::maps::WindowMap;
use sinfonia::physics::kepler::{flow_f64, jacobian, symplectic_j};
use sinfonia::physics::projection::{circular_excess, project_delta};
use sinfonia::physics::quadrature::gauss;
use sinfonia::physics::system::{ang_mom, energy, ForceLaw, State, System};
use std::f64::consts::PI;

const EPS: f64 = f64::EPSILON;

/// A bound Kepler state (mu = 1) from its elements: semi-major axis `a`, eccentricity `e`,
/// true anomaly `f`, periapsis angle `om`, sense `ccw`.
fn state(a: f64, e: f64, f: f64, om: f64, ccw: bool) -> State {
    let p = a * (1.0 - e * e);
    let r = p / (1.0 + e * f.cos());
    let vr = e * f.sin() / p.sqrt();
    let vt = (1.0 + e * f.cos()) / p.sqrt();
    let th = f + om;
    let (c, s) = (th.cos(), th.sin());
    let vt = if ccw { vt } else { -vt };
    [r * c, r * s, vr * c - vt * s, vr * s + vt * c]
}

fn period(a: f64) -> f64 {
    2.0 * PI * a.powf(1.5)
}

fn norm(z: &State) -> f64 {
    z.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn dist(a: &State, b: &State) -> f64 {
    norm(&[a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3]])
}

// ---------------------------------------------------------------------------------------
// Kepler flow reversibility

/// Inputs of the flow tests: `(a, e, f, om, ccw, h in periods)`.
fn orbit() -> impl Strategy<Value = (f64, f64, f64, f64, bool, f64)> {
    (
        0.2f64..3.0,
        0.0f64..0.8,
        -PI..PI,
        -PI..PI,
        any::<bool>(),
        -3.0f64..3.0,
    )
}

/// Error model of one flow: the universal Kepler equation is solved to rounding and f, g are
/// evaluated with a relative error of a few eps in the state, plus a phase (along-track)
/// error of the period's rounding times the orbits travelled; near periapsis of an eccentric
/// orbit the error is amplified by the speed ratio `(1+e)/(1-e)`. Model:
/// `FLOW_C eps |z| (1 + 2 pi n) (1+e)/(1-e)` with `n = |h|/T`. `FLOW_C = 4096`: the measured
/// maximum of the round trip over 4000 inputs is 1390 (a third of it).
const FLOW_C: f64 = 4096.0;

fn flow_model(z: &State, e: f64, n: f64) -> f64 {
    FLOW_C * EPS * norm(z) * (1.0 + 2.0 * PI * n.abs()) * (1.0 + e) / (1.0 - e)
}

/// Round-trip error `|PhiK_{-h}(PhiK_h(z)) - z|` and the drifts of E and L over one flow,
/// each over its model (the flow's model above; E and L scaled by `|E| |z|`, `|L| |z|`).
fn flow_roundtrip_ratio(a: f64, e: f64, f: f64, om: f64, ccw: bool, n: f64) -> (f64, f64) {
    let z = state(a, e, f, om, ccw);
    let h = n * period(a);
    let w = flow_f64(&z, h).unwrap();
    let back = flow_f64(&w, -h).unwrap();
    let model = flow_model(&z, e, n);
    let de = (energy(&w) - energy(&z)).abs() / energy(&z).abs();
    let dl = (ang_mom(&w) - ang_mom(&z)).abs() / ang_mom(&z).abs();
    (dist(&back, &z) / model, de.max(dl) * norm(&z) / model)
}

proptest! {
    #![proptest_config(common::prop_config(400))]

    #[test]
    fn kepler_flow_reversible((a, e, f, om, ccw, n) in orbit()) {
        let (ratio, drift) = flow_roundtrip_ratio(a, e, f, om, ccw, n);
        prop_assert!(ratio <= 1.0, "round trip error {ratio} x its model (a {a}, e {e}, f {f}, n {n})");
        // the flow conserves E and L to the same accuracy
        prop_assert!(drift <= 1.0, "E/L drift {drift} x the model (a {a}, e {e}, f {f}, n {n})");
    }
}

// ---------------------------------------------------------------------------------------
// Kepler Jacobian against central differences

/// AD Jacobian against the central difference with step `d = 1e-5 |z|`: truncation
/// `d^2/6 |D^3 Phi|` plus the flows' own errors over `d` (`flow_model / d`). Derivatives of
/// the flow grow secularly with the orbits travelled (the period depends on the state):
/// `|D^k Phi| ~ s^k`, `s = (1 + 2 pi n)(1+e)/(1-e) / r_peri`. Model per entry:
/// `JAC_C d^2 s^3 + flow_model / d`. The shape is the error model's; its constant is fitted:
/// at `JAC_C = 1` the measured maximum over 4000 inputs is 2073 x the model (s^3 understates
/// the velocity columns of short, near-circular orbits), so `JAC_C = 8192`.
const JAC_C: f64 = 8192.0;

fn jacobian_fd_ratio(a: f64, e: f64, f: f64, om: f64, ccw: bool, n: f64) -> (f64, f64) {
    let z = state(a, e, f, om, ccw);
    let h = n * period(a);
    let (_w, m) = jacobian(&z, h).unwrap();
    let d = 1e-5 * norm(&z);
    let amp = (1.0 + 2.0 * PI * n.abs()) * (1.0 + e) / (1.0 - e) / (a * (1.0 - e));
    let model = JAC_C * d * d * amp.powi(3) + flow_model(&z, e, n) / d;
    let mut worst: f64 = 0.0;
    for j in 0..4 {
        let mut zp = z;
        let mut zm = z;
        zp[j] += d;
        zm[j] -= d;
        let wp = flow_f64(&zp, h).unwrap();
        let wm = flow_f64(&zm, h).unwrap();
        for i in 0..4 {
            let fd = (wp[i] - wm[i]) / (2.0 * d);
            worst = worst.max((fd - m[(i, j)]).abs() / model);
        }
    }
    // symplectic: |M^T J M - J| relative to |M|^2 eps
    let jm = symplectic_j();
    let s = m.transpose() * jm * m - jm;
    let symp = s.amax() / (64.0 * EPS * m.amax().powi(2) * (1.0 + 2.0 * PI * n.abs()));
    (worst, symp)
}

proptest! {
    #![proptest_config(common::prop_config(200))]

    #[test]
    fn kepler_jacobian_matches_fd((a, e, f, om, ccw, n) in orbit()) {
        let (fd, symp) = jacobian_fd_ratio(a, e, f, om, ccw, n);
        prop_assert!(fd <= 1.0, "AD vs FD {fd} x its model (a {a}, e {e}, f {f}, n {n})");
        prop_assert!(symp <= 1.0, "M^T J M - J {symp} x its model");
    }
}

// ---------------------------------------------------------------------------------------
// Projection onto the (E, L) shell

/// Inputs: a near-circular base state (radius `r`, eccentricity `e0`, anomaly `f`), a window
/// `w` = the base flowed by `n` periods with its eccentricity perturbed, and flux increments
/// `de`, `dl` of a window of radiation reaction (relative sizes `u`, `v`).
fn shell() -> impl Strategy<Value = (f64, f64, f64, f64, f64, f64, f64)> {
    (
        0.1f64..2.0,
        0.0f64..0.05,
        -PI..PI,
        0.0f64..0.05,
        0.0f64..2.0,
        -1.0f64..1.0,
        -1.0f64..1.0,
    )
}

/// Hits the targets `E* = E(z) + de`, `L* = L(z) + dl`, both to rounding: `|L - L*| <= 8 eps
/// L*`, `|E - E*| <= 8 eps |E*|`, and the excess above the circular orbit (what is solved
/// for, without cancellation) to `64 eps` relative plus the excess' own rounding
/// `8 eps |E_min|`. Returns the worst of the three normalised errors (measured maximum over
/// 4000 inputs: 0.86; the test allows 2).
fn projection_ratio(r: f64, e0: f64, f: f64, ew: f64, n: f64, u: f64, v: f64) -> f64 {
    let z = state(r, e0, f, 0.3, true);
    let w = state(r * (1.0 + 1e-3 * u), ew, f + 2.0 * PI * n, 0.3, true);
    let lz = ang_mom(&z);
    let ez = energy(&z);
    // one window's worth of radiation reaction at eps ~ 1e-5, of either sign, kept on the
    // reachable side: the target excess stays >= 0
    let dl = 1e-5 * v * lz;
    let ls = lz + dl;
    let emin_s = -1.0 / (2.0 * ls * ls);
    let ex_target_min = 0.0;
    let de_min = emin_s - ez + ex_target_min;
    let de = de_min + (1e-5 * u.abs()) * ez.abs();
    let out = project_delta(&z, de, dl, &w).unwrap();
    let es = ez + de;
    let exs = circular_excess(&z) + de - dl * (lz + ls) / (lz * lz * ls * ls * 2.0);
    let el = (ang_mom(&out) - ls).abs() / (8.0 * EPS * ls.abs());
    let ee = (energy(&out) - es).abs() / (8.0 * EPS * es.abs());
    let ex =
        (circular_excess(&out) - exs).abs() / (64.0 * EPS * exs.abs() + 8.0 * EPS * emin_s.abs());
    el.max(ee).max(ex)
}

proptest! {
    #![proptest_config(common::prop_config(1000))]

    #[test]
    fn projection_hits_targets((r, e0, f, ew, n, u, v) in shell()) {
        let ratio = projection_ratio(r, e0, f, ew, n, u, v);
        prop_assert!(ratio <= 2.0, "projection misses its targets by {ratio} x rounding");
    }
}

// ---------------------------------------------------------------------------------------
// Window maps: energy balance over one window

const ARMS: [&str; 4] = ["j2-single", "j2-exp1", "j2-exp", "j2-exp1+proj"];

/// Inputs: radius on the inspiral tube (r0 = 100 units: from r0 down to 2.5 r_isco), the
/// drag `kappa`, `p`, the window length in periods, the orbital angle.
fn window() -> impl Strategy<Value = (f64, f64, f64, f64, f64)> {
    (
        0.15f64..1.0,
        0.0f64..1e-6,
        -1.0f64..3.0,
        0.1f64..1.0,
        -PI..PI,
    )
}

/// Relative error of each arm's one-window energy change against the energy radiated in the
/// truth (DOP853 at rtol 1e-13), over its error model, and the truth's own balance against
/// the flux quadrature. Model: the J2 maps are second order in the perturbation, so the
/// window's energy change is right to `O(eps_eff h)` relative, `eps_eff = |dE|/E` per unit
/// of the window: `|dE_map - dE_truth| <= C |dE_truth| (|dE_truth / E| + 1e-9)`, with the
/// 1e-9 standing for the truth's and the quadrature's floors; `C` per arm from the measured
/// maxima.
fn energy_balance(r: f64, kappa: f64, p: f64, n: f64, th: f64) -> ([f64; 4], f64) {
    let sys = System::paper();
    let law: ForceLaw<f64> = sys.vacuum().with_drag(kappa, p);
    // a tube state: circular plus the adiabatic radial infall of radiation reaction
    let vr = -64.0 / 5.0 * sys.eps * r.powi(-3);
    let vt = r.powf(-0.5);
    let (c, s) = (th.cos(), th.sin());
    let z: State = [r * c, r * s, vr * c - vt * s, vr * s + vt * c];
    let h = n * period(r);
    let zt = one_window(&law, &z, h, 1e-13).unwrap();
    let de_truth = energy(&zt) - energy(&z);
    // the radiated energy as the flux integral along the truth (16-point Gauss)
    let rule = gauss(16);
    let mut flux = 0.0;
    for (x, wt) in rule.nodes.iter().zip(&rule.weights) {
        let zx = one_window(&law, &z, x * h, 1e-13).unwrap();
        flux += wt * law.fluxes(&zx).0;
    }
    let flux = flux * h;
    let floor = 1e-9;
    let rel = (de_truth / energy(&z)).abs();
    let truth_ratio = (flux - de_truth).abs() / (de_truth.abs() * floor);
    let mut out = [0.0; 4];
    for (k, id) in ARMS.iter().enumerate() {
        let map = J2::from_id(id, law).unwrap();
        let zm = map.step(&z, h).unwrap();
        let de_map = energy(&zm) - energy(&z);
        out[k] = (de_map - de_truth).abs() / (de_truth.abs() * (rel + floor));
    }
    (out, truth_ratio)
}

/// `C` per arm: three times the largest normalised error measured over 400 inputs
/// (j2-single 44.8, j2-exp1 0.85, j2-exp 0.017, j2-exp1+proj 0.52). The single step is first
/// order in its exponential, hence its larger constant.
const ARM_C: [f64; 4] = [135.0, 2.6, 0.051, 1.6];

proptest! {
    #![proptest_config(common::prop_config(60))]

    #[test]
    fn j2_energy_balance((r, kappa, p, n, th) in window()) {
        let (arms, truth) = energy_balance(r, kappa, p, n, th);
        prop_assert!(truth <= 1.0, "truth's dE vs its flux integral: {truth} x 1e-9");
        for k in 0..4 {
            prop_assert!(arms[k] <= ARM_C[k], "{}: dE off by {} x its model (r {r}, kappa {kappa}, p {p}, n {n})", ARMS[k], arms[k]);
        }
    }
}

// ---------------------------------------------------------------------------------------
// Measured maxima (the basis of the tolerances above)

fn sample<S: Strategy>(s: &S, k: usize) -> Vec<S::Value> {
    let mut runner = TestRunner::deterministic();
    (0..k)
        .map(|_| s.new_tree(&mut runner).unwrap().current())
        .collect()
}

#[test]
#[ignore = "measurement: prints the largest normalised errors over many random inputs"]
fn measured_maxima() {
    let mut flow: f64 = 0.0;
    let mut drift: f64 = 0.0;
    let mut fd: f64 = 0.0;
    let mut symp: f64 = 0.0;
    for (a, e, f, om, ccw, n) in sample(&orbit(), 4000) {
        let (x, y) = flow_roundtrip_ratio(a, e, f, om, ccw, n);
        flow = flow.max(x);
        drift = drift.max(y);
        let (x, y) = jacobian_fd_ratio(a, e, f, om, ccw, n);
        fd = fd.max(x);
        symp = symp.max(y);
    }
    let mut proj: f64 = 0.0;
    for (r, e0, f, ew, n, u, v) in sample(&shell(), 4000) {
        proj = proj.max(projection_ratio(r, e0, f, ew, n, u, v));
    }
    let mut arms = [0.0f64; 4];
    let mut truth: f64 = 0.0;
    for (r, kappa, p, n, th) in sample(&window(), 400) {
        let (a, t) = energy_balance(r, kappa, p, n, th);
        for k in 0..4 {
            arms[k] = arms[k].max(a[k]);
        }
        truth = truth.max(t);
    }
    println!("flow round trip  max {flow:.3e} of its model; E/L drift {drift:.3e}");
    println!("Jacobian AD-FD   max {fd:.3e} of its model; symplectic {symp:.3e}");
    println!("projection       max {proj:.3e} of rounding");
    println!("energy balance   max {arms:?} ({ARMS:?}); truth vs flux {truth:.3e}");
}
