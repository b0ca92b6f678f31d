//! SINFONIA-J2C (issue 31.3): J2 with a fitted per-window correction in ln a. The chained
//! phase over the paper's whole span against the DOP853 truth, the fit's own residual,
//! rotation equivariance, the exact derivative through the correction, and the refusals.
//! Run with `cargo test --release --test j2c -- --nocapture` to see the measured numbers.

use sinfonia::bench::scoring::score;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::{self, WindowRule};
use sinfonia::maps::j2c::J2c;
use sinfonia::maps::registry::{ArmContext, FitArm};
use sinfonia::maps::WindowMap;
use sinfonia::physics::lanes::Lanes;
use sinfonia::physics::system::{t_orb, State, System};

fn build(id: &str, sys: &System, rule: &WindowRule) -> sinfonia::error::Result<J2c> {
    let law = sys.vacuum();
    J2c::from_id(
        id,
        &ArmContext {
            sys,
            law: &law,
            rule,
        },
    )
}

/// Over the paper's span (0.9 t_coal, ~1500 one-orbit windows) against the truth at rtol
/// 1e-14 (own error 4.2e-8 rad): `j2c` (base z + chi1, 91 rad off uncorrected) measured
/// 5.9e-7 rad, `j2c:base=exp` 3.3e-8 (at the truth's floor; j2-exp alone 1.39e-3). Bounds
/// 2e-6 and 2e-7: the 1e-6 target with the measured figure's margin, and the floor
/// plus the fit's residual. The fit: every component within 1e-6 of its largest defect over
/// the panel states of the span (measured 6e-9; near the ISCO it degrades, see
/// `Correction::residual`).
#[test]
fn the_corrected_map_holds_the_phase_over_the_whole_span() {
    let sys = System::paper();
    let law = sys.vacuum();
    let t_end = sys.t_end(0.9);
    let truth = Truth::solve(&sys, &law, t_end, 1e-14).unwrap();
    let rule = WindowRule::Orbits(1.0);
    for (id, bound, fit_bound) in [("j2c", 2e-6, 1e-6), ("j2c:base=exp", 2e-7, 1e-5)] {
        let m = build(id, &sys, &rule).unwrap();
        // the scored span reaches a ~ 0.56 (leading order (1 - 0.9)^(1/4))
        let fit = m.corr.fit_residual_above(0.5);
        assert!(fit < fit_bound, "{id}: fit residual {fit:e}");
        let ch = chain::run(&m, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w)).unwrap();
        let sc = score(&sys, &ch.t, &ch.z, &truth, 0.9).unwrap();
        eprintln!(
            "{id}@orbit: |dphi| {:.2e} rad over {} windows, fit residual {fit:.1e} over the span, per piece from the ISCO up {}",
            sc.dphi_rad.abs(),
            ch.windows(),
            sinfonia::maps::j2c::Residuals(&m.corr.residual)
        );
        assert!(!sc.lost && sc.trk == 1.0);
        assert!(sc.dphi_rad.abs() < bound, "{id}: {:e}", sc.dphi_rad);
    }
}

fn rotate(z: &State, a: f64) -> State {
    let (s, c) = a.sin_cos();
    [
        c * z[0] - s * z[1],
        s * z[0] + c * z[1],
        c * z[2] - s * z[3],
        s * z[2] + c * z[3],
    ]
}

/// The correction is written in z's own frame, so a rotated start gives the rotated end
/// (to rounding, 1e-13 of |z|); its derivative in eps through the `(eps / eps0)^2` scale and
/// the base map, by dual numbers, matches central differences (step 1e-4 relative; the
/// bound is 1e-6 of the derivative's scale, the FD's h^2 error).
#[test]
fn the_correction_is_equivariant_and_differentiable() {
    let sys = System::paper();
    let rule = WindowRule::Orbits(1.0);
    let m = build("j2c", &sys, &rule).unwrap();
    let z = sys.z0();
    let h = t_orb(&z).unwrap();
    let w = m.step(&z, h).unwrap();
    for ang in [0.7, 2.0, -2.9] {
        let wr = m.step(&rotate(&z, ang), h).unwrap();
        let want = rotate(&w, ang);
        let d = (0..4).map(|i| (wr[i] - want[i]).abs()).fold(0.0, f64::max);
        assert!(d < 1e-13, "rotation {ang}: {d:e}");
    }
    let eps = sys.eps;
    let md = m
        .lift_with::<Lanes<1>>(None, Some(Lanes::<1>::constant(eps).derivative(0)))
        .unwrap();
    let zd: [Lanes<1>; 4] = std::array::from_fn(|i| Lanes::<1>::constant(z[i]));
    let wd = md.step(&zd, Lanes::<1>::constant(h)).unwrap();
    let de = 1e-4 * eps;
    let at = |e: f64| {
        m.lift_with::<f64>(None, Some(e))
            .unwrap()
            .step(&z, h)
            .unwrap()
    };
    let (wp, wm) = (at(eps + de), at(eps - de));
    let scale = (0..4).map(|i| wd[i].eps[0].abs()).fold(0.0, f64::max);
    for i in 0..4 {
        let fd = (wp[i] - wm[i]) / (2.0 * de);
        assert!(
            (wd[i].eps[0] - fd).abs() < 1e-6 * scale,
            "component {i}: dual {} vs FD {fd}",
            wd[i].eps[0]
        );
    }
}

/// Bad ids name the option; an eccentric window start and one outside the fitted range of
/// a are refused with the value, not mapped.
#[test]
fn the_corrected_map_refuses_what_it_was_not_fitted_on() {
    let sys = System::paper();
    let rule = WindowRule::Orbits(1.0);
    for bad in [
        "j2c:",
        "j2c:base=foo",
        "j2c:deg=1",
        "j2c:deg=x",
        "j2cx",
        "j2c:base=exp,",
    ] {
        let e = build(bad, &sys, &rule)
            .err()
            .unwrap_or_else(|| panic!("{bad} accepted"));
        eprintln!("{bad}: {e}");
    }
    let m = build("j2c", &sys, &rule).unwrap();
    // e = 0.05: 5% faster than circular at r = 1
    let ecc = [1.0, 0.0, 0.0, 1.05];
    let e = m.step(&ecc, 6.0).unwrap_err().to_string();
    assert!(e.contains("eccentricity"), "{e}");
    // a = 2: above the fitted range
    let far = [2.0, 0.0, 0.0, (0.5f64).sqrt()];
    let e = m.step(&far, 6.0).unwrap_err().to_string();
    assert!(
        e.contains("semi-major axis") && e.contains("fitted range"),
        "{e}"
    );
}

/// With a trial drag inside the generator (the fits' entry), the drag's linear and
/// quadratic response tables carry the correction: over the paper's span against the truth
/// of the same law (DOP853 rtol 1e-14), kappa = 3e-8 (the paper's injection, 9.3 rad) at p =
/// 1, and at p = -1 and 3 (outside the p = -1, 0, 1 differences: the quadratic in p
/// extrapolated), and kappa = 1e-7 at p = 2. Bound 1e-4 rad: a tenth of the sigma
/// of 1e-2 over the ~100 samples of the last orbits, with the measured figures below it
/// by the margin printed; uncorrected j2-single is tens of radians off.
#[test]
fn the_correction_follows_a_trial_drag() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let rule = WindowRule::Orbits(1.0);
    let m = build("j2c", &sys, &rule).unwrap();
    eprintln!("drag response fit residual {:.1e}", m.corr.drag_residual);
    for (kappa, p) in [(3e-8, 1.0), (3e-8, -1.0), (3e-8, 3.0), (1e-7, 2.0)] {
        let law = sys.vacuum().with_drag(kappa, p);
        let truth = Truth::solve(&sys, &law, t_end, 1e-14).unwrap();
        let md = m
            .lift_with::<f64>(Some(sinfonia::physics::system::Drag { kappa, p }), None)
            .unwrap();
        let ch = chain::run(&md, &rule, &sys, &sys.z0(), t_end, |_, w, _| Ok(*w)).unwrap();
        let sc = score(&sys, &ch.t, &ch.z, &truth, 0.9).unwrap();
        eprintln!(
            "kappa {kappa:e} p {p}: |dphi| {:.2e} rad",
            sc.dphi_rad.abs()
        );
        assert!(
            sc.dphi_rad.abs() < 1e-4,
            "kappa {kappa:e} p {p}: {:e}",
            sc.dphi_rad
        );
    }
}
