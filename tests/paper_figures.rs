//! The paper's Table 1 rows (SPEC 4) reproduced over the full span: every arm chained from z0
//! to 0.9 t_coal and scored against the DOP853 truth. Tolerances: the SPEC's "checked"
//! figures come from an independent implementation quoted to 2-3 digits; we require
//! agreement to 5% (10% where only the paper's 2-digit figure exists), and for rows at the
//! truth floor only an upper bound.

use sinfonia::bench::registry::{self, Arm};
use sinfonia::bench::scoring::{score, Score};
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain;
use sinfonia::physics::system::System;
use std::sync::OnceLock;

fn truth() -> &'static Truth {
    static T: OnceLock<Truth> = OnceLock::new();
    T.get_or_init(|| {
        let sys = System::paper();
        Truth::solve(&sys, &sys.vacuum(), sys.t_end(0.9), 1e-14).unwrap()
    })
}

fn run(id: &str) -> Score {
    let sys = System::paper();
    let law = sys.vacuum();
    let spec = registry::parse(id, &sys, &law).unwrap();
    let Arm::Map { map, rule } = spec.built else {
        panic!("{id} is not a window map")
    };
    let ch = chain::run(
        map.as_ref(),
        &rule,
        &sys,
        &sys.z0(),
        sys.t_end(0.9),
        |_, w, _| Ok(*w),
    )
    .unwrap();
    score(&sys, &ch.t, &ch.z, truth(), 0.9).unwrap()
}

fn close(id: &str, expect: f64, rel: f64) {
    let s = run(id);
    assert!(
        !s.lost && s.trk == 1.0,
        "{id}: track lost ({})",
        s.summary()
    );
    let got = s.abs_dphi_rad;
    assert!(
        (got / expect - 1.0).abs() <= rel,
        "{id}: |dphi| = {got:.4e}, expected {expect:.4e} within {rel}"
    );
}

#[test]
fn truth_self_error_is_below_the_paper_floor() {
    let sys = System::paper();
    let loose = Truth::solve(&sys, &sys.vacuum(), sys.t_end(0.9), 1e-13).unwrap();
    let t = sys.t_end(0.9);
    let d = (loose.phase_at(t).unwrap() - truth().phase_at(t).unwrap()).abs();
    // paper: 1.0e-7 rad; ours 4.2e-8
    assert!(d < 1e-7, "truth self-error {d:e}");
    assert!((truth().phase_at(t).unwrap() - 9535.7826).abs() < 1e-4);
}

#[test]
fn magnusian_rows_at_t_isco() {
    close("j2-single@isco", 4.1e-2, 0.05); // paper 4.1e-2
    close("j2-exp1@isco", 2.26e-6, 0.05); // checked 2.26e-6 (8 nodes, 3 iterations)
    close("j2-exp1:nodes=8@isco", 2.26e-6, 0.05); // the paper's node count
                                                  // the V = 0 control: checked 4.1e-2 with full tracking (the paper's 2.2e3 / trk 44% does
                                                  // not reproduce)
    close("j2-v0+proj@isco", 4.1e-2, 0.05);
    // z + chi1 + projection at the truth floor (checked 1.2e-7, paper 1.7e-7)
    let s = run("j2-single+proj@isco");
    assert!(s.abs_dphi_rad < 2e-7 && s.trk == 1.0, "{}", s.summary());
}

#[test]
fn one_map_per_orbit_and_the_window_ladder() {
    close("j2-exp1@orbit", 2.849e-2, 0.01); // checked 2.849e-2 (1,517 windows)
    close("j2-omega2-1@orbit", 2.76e-2, 0.05); // checked 2.76e-2
    close("j2-exp1@0.25orbit", 1.41e-4, 0.05); // checked 1.41e-4
    close("j2-exp1@0.5orbit", 2.15e-4, 0.05); // checked 2.15e-4 (paper's 0.15 is aliasing)
    close("j2-exp1@2orbit", 0.440, 0.05); // checked 0.440, paper 0.44
                                          // the converged exponential: checked 1.5e-3 with 16 midpoint sub-steps, limit ~1.4e-3
    close("j2-exp@orbit", 1.4e-3, 0.05);
    close("j2-exp:mid=16@orbit", 1.5e-3, 0.05);
    // Omega1 + Omega2: checked 5.7e-4 with 16 midpoint sub-steps; converged lower
    close("j2-omega2:mid=16@orbit", 5.7e-4, 0.05);
    let s = run("j2-omega2@orbit");
    assert!(
        s.abs_dphi_rad < 5.7e-4 && s.abs_dphi_rad > 3e-4,
        "{}",
        s.summary()
    );
}

#[test]
fn taylor_towers() {
    close("j1-taylor7@isco", 6.63e-3, 0.05); // checked 6.63e-3, paper 6.6e-3
    close("j1-taylor5+proj@isco", 1.34e-4, 0.05); // checked 1.34e-4, paper 1.35e-4
    let s = run("j1-taylor7+proj@isco"); // paper: < 1e-7 (truth-limited), checked 5.8e-8
    assert!(s.abs_dphi_rad < 1e-7 && s.trk == 1.0, "{}", s.summary());
    // unprojected Taylor-5: 19.87 rad continued; the SPEC's 1.02 rad is 19.87 - 3 (2 pi)
    let s = run("j1-taylor5@isco");
    assert!(
        (s.abs_dphi_rad - 19.87).abs() < 0.1 && s.max_step_rad < 0.5,
        "{}",
        s.summary()
    );
}

#[test]
fn koopman_edmd_rows() {
    // the identity interaction-picture control: paper 2,504 rad with the track lost
    let s = run("j2k-identity@isco");
    assert!(
        s.lost && (s.abs_dphi_rad / 2504.0 - 1.0).abs() < 0.02,
        "{}",
        s.summary()
    );
    // projection without dictionary, targets on the Kepler arc: the V = 0 control (4.1e-2)
    close("j2k-identity+proj-mid@isco", 4.1e-2, 0.05);
    // d = 8: paper 1.07e-2 raw, 6.1e-7 projected; ours must be at least as good
    let raw = run("j2k-d8@isco");
    let proj = run("j2k-d8+proj@isco");
    assert!(
        raw.trk == 1.0 && raw.abs_dphi_rad < 1.07e-2,
        "{}",
        raw.summary()
    );
    assert!(
        proj.trk == 1.0 && proj.abs_dphi_rad < 6.1e-7,
        "{}",
        proj.summary()
    );
}
