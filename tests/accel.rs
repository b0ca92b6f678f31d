//! The line-of-sight acceleration (issue 33 part 2, SPEC 7's observer-frame effects): the
//! injection (`[data] a_los`, `simulate --a-los`) and the fitted vacuum parameter `accel`.
//! Short spans (20 to 60 orbits of the paper's system) keep the binary fast.

use sinfonia::inference::analysis::prepare::{sample, sample_observed};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::data::noise::white::White;
use sinfonia::inference::model::forward::{law_with, Entry, Forward};
use sinfonia::inference::model::likelihood::{source_time, Joint, Param, Samples, NP};
use sinfonia::inference::model::rates::Rate;
use sinfonia::inference::solve::joint;
use sinfonia::inference::stats::rng::standard_normals;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::j2::J2;
use sinfonia::maps::VacuumArm;
use sinfonia::physics::system::System;
use std::process::Command;
use std::sync::Arc;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

fn forward(sys: System, t_end: f64) -> Forward {
    Forward {
        sys,
        arm: VacuumArm::J2(J2::from_id("j2-exp", sys.vacuum()).unwrap()),
        rule: WindowRule::Orbits(1.0),
        entry: Entry::Generator,
        rate: Rate::PowerLaw,
        t_end,
        outward: false,
    }
}

fn bounds(sys: &System) -> [[f64; 2]; NP] {
    [
        [(1e-14f64).ln(), (1e-4f64).ln()],
        [-60.0, 60.0],
        [-7.0, 7.0],
        [(0.99f64).ln(), (1.01f64).ln()],
        [(0.5 * sys.eps).ln(), (2.0 * sys.eps).ln()],
        [-1e-5, 1e-5],
    ]
}

/// The observed history of the vacuum (drag `kappa`, p = 1) under `a_los` over `0 ..
/// t_end`, every T_isco, with white noise `sigma` (seed 7) where `sigma > 0`.
fn observed(sys: &System, kappa: f64, a_los: f64, t_end: f64, sigma: f64) -> Samples {
    let t_src = source_time(t_end, a_los).max(t_end);
    let truth = Truth::solve(sys, &law_with(sys, kappa, 1.0, 0.0), t_src, 1e-13).unwrap();
    let h = sample_observed(&truth, t_end, sys.t_isco, a_los, "test").unwrap();
    let n = h.t.len();
    let mut phase = h.phase.clone();
    if sigma > 0.0 {
        for (p, z) in phase.iter_mut().zip(standard_normals(7, n)) {
            *p += sigma * z;
        }
    }
    Samples {
        noise: Arc::new(White::known(sigma.max(1e-2), n)),
        t: h.t,
        phase,
    }
}

fn nominal(sys: &System) -> [f64; NP] {
    [(3e-8f64).ln(), 1.0, 0.0, 0.0, sys.eps.ln(), 0.0]
}

/// `tau(t)` solves `t = tau + a tau^2 / 2` to rounding (the closed form has no
/// cancellation), is exactly `t` at `a = 0`, and its dual derivative is
/// `-tau^2 / (2 sqrt(1 + 2 a t))`.
#[test]
fn the_source_time_inverts_the_observer_clock() {
    use sinfonia::physics::lanes::Lanes;
    for &a in &[-1e-4f64, -1e-9, 0.0, 1e-12, 1e-6, 3e-4] {
        for &t in &[0.0f64, 1e-3, 1.0, 125.0, 1000.0] {
            let tau = source_time(t, a);
            let back = tau + 0.5 * a * tau * tau;
            assert!(
                (back - t).abs() <= 4.0 * f64::EPSILON * t,
                "a {a:e}, t {t}: {back}"
            );
            if a == 0.0 {
                assert_eq!(tau.to_bits(), t.to_bits());
            }
            let d = source_time(
                Lanes::<1>::constant(t),
                Lanes::<1>::constant(a).derivative(0),
            );
            let want = -tau * tau / (2.0 * (1.0 + 2.0 * a * t).sqrt());
            assert!((d.eps[0] - want).abs() <= 1e-12 * want.abs().max(1e-300));
        }
    }
}

/// At a_los = 0 nothing moves, bit for bit: the observed sampling is the plain one, and the
/// joint model's residuals and chi^2 with accel fixed at 0 (the linear clock, the moments)
/// equal those with accel free at 0 (the clock `s tau(t)`, the per-sample sum; `tau(t) = t`
/// exactly), to the last bit for the residuals and to the moments' rounding for chi^2
/// (their documented agreement, 1e-12 relative). The old code's fixed-seed fits are
/// compared in the commit (rounding-identical), not here: this test has no older build.
#[test]
fn a_zero_acceleration_changes_nothing() {
    let sys = System::paper();
    let t_end = 125.0;
    let truth = Truth::solve(&sys, &law_with(&sys, 3e-8, 1.0, 0.0), t_end, 1e-13).unwrap();
    let a = sample(&truth, t_end, sys.t_isco, "x").unwrap();
    let b = sample_observed(&truth, t_end, sys.t_isco, 0.0, "x").unwrap();
    assert!(a
        .t
        .iter()
        .zip(&b.t)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a
        .phase
        .iter()
        .zip(&b.phase)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    let data = observed(&sys, 3e-8, 0.0, t_end, 1e-2);
    let fwd = forward(sys, t_end);
    let mut base = nominal(&sys);
    base[Param::LnTimeScale.index()] = 1e-5;
    let vac = vec![Param::Phi0, Param::LnTimeScale, Param::LnEps];
    let fixed = Joint::new(&fwd, &data, true, vac.clone(), base, bounds(&sys)).unwrap();
    let mut with_a = vac.clone();
    with_a.push(Param::Accel);
    let free = fixed.with(true, with_a, fixed.base);
    assert!(fixed.uses_moments() && !free.uses_moments());
    let x = fixed.start();
    let mut xa = x.clone();
    xa.push(0.0);
    let r0 = fixed.residuals::<f64>(&fixed.full(&x), fixed.n()).unwrap();
    let r1 = free.residuals::<f64>(&free.full(&xa), free.n()).unwrap();
    assert!(r0.iter().zip(&r1).all(|(p, q)| p.to_bits() == q.to_bits()));
    let c0 = fixed.chi2_per_sample(&x, fixed.n()).unwrap();
    let c1 = free.chi2(&xa, free.n()).unwrap();
    assert_eq!(c0.to_bits(), c1.to_bits(), "{c0} vs {c1}");
    let cm = fixed.chi2(&x, fixed.n()).unwrap();
    assert!(
        (cm - c0).abs() <= 1e-12 * c0,
        "moments {cm} vs samples {c0}"
    );
}

/// d residual / d accel and d chi^2 / d accel by forward-mode AD against central
/// differences (20 orbits, accel 2e-7 and every vacuum parameter free, drag on). The
/// column is `-omega tau^2 / 2 ~ -8e3` rad per unit accel at the end; the residuals carry
/// ~1e-13 rad of rounding, so with step h = 1e-9 the FD error is `h^2 r''' (~1e-9) + 1e-13
/// / h (1e-4)`; bound 1e-5 of the column's scale plus that rounding. chi^2's derivative:
/// its rounding ~1e-13 chi^2 over h, plus the same relative truncation.
#[test]
fn the_accel_derivatives_are_exact() {
    let sys = System::paper();
    let t_end = 125.0;
    let data = observed(&sys, 3e-8, 2e-7, t_end, 1e-2);
    let fwd = forward(sys, t_end);
    let mut base = nominal(&sys);
    base[Param::Accel.index()] = 2e-7;
    let free = vec![
        Param::LnKappa,
        Param::P,
        Param::Phi0,
        Param::LnTimeScale,
        Param::LnEps,
        Param::Accel,
    ];
    let j = Joint::new(&fwd, &data, true, free, base, bounds(&sys)).unwrap();
    let x = j.start();
    let k = 5;
    let h = 1e-9;
    let (_, jac) = j.jacobian(&x, j.n()).unwrap();
    let (mut xp, mut xm) = (x.clone(), x.clone());
    xp[k] += h;
    xm[k] -= h;
    let rp = j.residuals::<f64>(&j.full(&xp), j.n()).unwrap();
    let rm = j.residuals::<f64>(&j.full(&xm), j.n()).unwrap();
    let scale = jac.iter().map(|row| row[k].abs()).fold(0.0, f64::max);
    assert!(scale > 1e3, "accel column {scale:e}");
    let worst = (0..rp.len())
        .map(|i| ((rp[i] - rm[i]) / (2.0 * h) - jac[i][k]).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-5 * scale + 1e-13 / h,
        "accel: AD vs FD differ by {worst:e} (column scale {scale:e})"
    );
    let (c, g) = j.chi2_gradient(&x, j.n()).unwrap();
    let fd = (j.chi2(&xp, j.n()).unwrap() - j.chi2(&xm, j.n()).unwrap()) / (2.0 * h);
    assert!(
        (g[k] - fd).abs() < 1e-5 * g[k].abs() + 1e-13 * c / h,
        "d chi^2 / d accel: AD {:e} vs FD {fd:e}",
        g[k]
    );
    eprintln!(
        "accel column scale {scale:.3e}, worst AD - FD {worst:.2e}; dchi2/da AD {:.6e} FD {fd:.6e}",
        g[k]
    );
}

/// A noisy history (60 orbits, sigma 1e-2 rad, seed 7) with a_los injected, fitted by the
/// vacuum model with phi0, time_scale and accel free (eps known: with eps free too the two
/// are degenerate on so short a span, corr 1.0000 and accel's error 6e-6, 15x the
/// injection; the chirp's own t^2 term is the acceleration's): accel is recovered within 3 of
/// its Fisher errors (the noise is Gaussian and the estimator unbiased to first order, so a
/// seeded draw lies within 3 sigma unless the errors are wrong), and the injection is
/// significant (over 3 sigma from 0), so the test can fail. The fit's chi^2 per dof is
/// ~1 (within 5 sqrt(2 / dof) of it): the model holds the effect.
#[test]
fn an_injected_acceleration_is_recovered_within_its_fisher_error() {
    let sys = System::paper();
    let t_end = 375.0;
    let a_true = 4e-7;
    let data = observed(&sys, 0.0, a_true, t_end, 1e-2);
    let fwd = forward(sys, t_end);
    let vac = vec![Param::Phi0, Param::LnTimeScale, Param::Accel];
    let j = Joint::new(&fwd, &data, false, vac, nominal(&sys), bounds(&sys)).unwrap();
    let fit = joint::fit_vacuum(&j, 60).unwrap();
    assert!(fit.run.converged, "{:?}", fit.run);
    let k = fit.free.iter().position(|p| *p == Param::Accel).unwrap();
    let a_hat = fit.full[Param::Accel.index()];
    let err = fit.errors().expect("a regular Fisher matrix")[k];
    let chi2_dof = fit.chi2 / fit.dof as f64;
    let corr = fit.correlation().unwrap();
    eprintln!(
        "accel: injected {a_true:e}, fitted {a_hat:.4e} +- {err:.3e} ({:+.2} sigma), chi2/dof {chi2_dof:.4}, corr(accel, time_scale) {:.4}",
        (a_hat - a_true) / err,
        corr[k][1]
    );
    assert!(
        (a_hat - a_true).abs() < 3.0 * err,
        "{a_hat:e} vs {a_true:e} +- {err:e}"
    );
    assert!(
        a_true > 3.0 * err,
        "the injection is not significant: error {err:e}"
    );
    assert!(
        (chi2_dof - 1.0).abs() < 5.0 * (2.0 / fit.dof as f64).sqrt(),
        "{chi2_dof}"
    );
}

/// The degeneracy of SPEC 7: on a short span the phase of a line-of-sight acceleration
/// and of a p = 0 drag (Eddington accretion) are both -4PN, at leading order the same
/// function of time (`~t^2`, SPEC 7), so the Fisher matrix at a weak p = 0 drag with
/// ln kappa, phi0, time_scale and accel free (eps fixed: the drag against the
/// acceleration alone) has |corr(ln kappa, accel)| close to 1. Measured on 20 orbits:
/// 1 - |r| = 3.7e-7 with eps fixed (3.2e-5 with eps free too). The two separate only through
/// the next order, relative size ~ the change of x over the span (~1e-2 here), so 1 - |r|
/// ~ (1e-2)^2 / 10 or less: asserted |r| > 0.999 (1 - |r| < 1e-3), which a model that lost
/// the degeneracy (e.g. accel entering at the wrong order) fails.
#[test]
fn accel_and_a_p0_drag_are_degenerate_on_a_short_span() {
    let sys = System::paper();
    let t_end = 125.0;
    let data = observed(&sys, 0.0, 0.0, t_end, 1e-2);
    let fwd = forward(sys, t_end);
    let mut base = nominal(&sys);
    base[Param::LnKappa.index()] = (1e-9f64).ln();
    base[Param::P.index()] = 0.0;
    let corr_of = |free: Vec<Param>| {
        let j = Joint::new(&fwd, &data, true, free.clone(), base, bounds(&sys)).unwrap();
        let x: Vec<f64> = free.iter().map(|p| base[p.index()]).collect();
        let (_, jac) = j.jacobian(&x, j.n()).unwrap();
        let m = free.len();
        let f = nalgebra::DMatrix::<f64>::from_fn(m, m, |a, b| {
            jac.iter().map(|r| r[a] * r[b]).sum::<f64>()
        });
        let c = f.cholesky().expect("regular Fisher").inverse();
        let (ik, ia) = (0, m - 1);
        c[(ik, ia)] / (c[(ik, ik)] * c[(ia, ia)]).sqrt()
    };
    let r = corr_of(vec![
        Param::LnKappa,
        Param::Phi0,
        Param::LnTimeScale,
        Param::Accel,
    ]);
    let r_eps = corr_of(vec![
        Param::LnKappa,
        Param::Phi0,
        Param::LnTimeScale,
        Param::LnEps,
        Param::Accel,
    ]);
    eprintln!(
        "corr(ln kappa [p = 0], accel) over 20 orbits: {r:.9} (1 - |r| = {:.2e}, eps fixed), {r_eps:.9} (1 - |r| = {:.2e}, eps free)",
        1.0 - r.abs(),
        1.0 - r_eps.abs()
    );
    assert!(r.abs() > 0.999, "{r}");
}

/// Bad a_los inputs are refused with the field and the value: the spec's data.a_los (not
/// finite; 1 + 2 a t_end <= 0; with a data file), vacuum.accel out of its bounds, sampling
/// a free accel without a prior, and simulate's --a-los (rc 2 for clap's parse, 1 for the
/// domain).
#[test]
fn bad_accelerations_are_refused_by_name() {
    let base = "name = \"t\"\n[data]\nsource = \"truth\"\nkappa = 3e-8\n";
    for (extra, needles) in [
        ("a_los = inf\n", vec!["data.a_los", "inf", "finite"]),
        (
            "a_los = -1.0\n",
            vec!["data.a_los", "-1e0", "1 + 2 a t > 0"],
        ),
        (
            "a_los = 1e-9\n[vacuum]\nfree = [\"accel\"]\naccel = 1.0\n",
            vec!["vacuum.accel", "outside its bounds"],
        ),
        (
            "[vacuum]\nfree = [\"accel\"]\naccel_bounds = [-1.0, 1.0]\n",
            vec!["vacuum.accel_bounds", "-1e0"],
        ),
    ] {
        let text = format!("{base}{extra}");
        let e = FitPlan::parse(&text, "t.toml").unwrap_err().to_string();
        for n in needles {
            assert!(e.contains(n), "{extra:?}: {n:?} missing in {e}");
        }
    }
    let file = "name = \"t\"\n[data]\nsource = \"file\"\nfile = \"h.csv\"\na_los = 1e-9\n";
    let e = FitPlan::parse(file, "t.toml").unwrap_err().to_string();
    assert!(e.contains("data.a_los") && e.contains("1e-9"), "{e}");
    // sampling: a free accel needs a prior
    let p = FitPlan::parse(
        &format!("{base}[noise]\nsigma = 0.01\n[vacuum]\nfree = [\"phi0\", \"accel\"]\n"),
        "t.toml",
    )
    .unwrap();
    let e = p.priors().unwrap_err().to_string();
    assert!(e.contains("prior.accel") && e.contains("uniform"), "{e}");
    let p = FitPlan::parse(
        &format!("{base}[noise]\nsigma = 0.01\n[vacuum]\nfree = [\"phi0\", \"accel\"]\n[prior]\naccel = {{dist = \"uniform\", min = -1e-8, max = 1e-8}}\n"),
        "t.toml",
    )
    .unwrap();
    let pr = p.priors().unwrap();
    assert!(pr[Param::Accel.index()].is_some());
    let dir = std::env::temp_dir();
    for (args, code, needles) in [
        (vec!["--a-los", "nan"], 1, vec!["a-los", "NaN", "finite"]),
        (
            vec!["--a-los", "-1"],
            1,
            vec!["a-los", "-1", "1 + 2 a_los t > 0"],
        ),
        (vec!["--a-los", "x"], 2, vec!["--a-los"]),
    ] {
        let o = Command::new(BIN)
            .arg("simulate")
            .args(["--frac", "0.01"])
            .args(&args)
            .current_dir(&dir)
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{e}");
        for n in needles {
            assert!(e.contains(n), "{args:?}: {n:?} missing in {e}");
        }
    }
}

/// `simulate --a-los` writes the source phase at tau(t) on the observer's grid: the rows'
/// times are those without it, and each phase is the plain run's truth read at tau(t)
/// (here against the library's truth and source_time; 1e-9 rad: two DOP853 solves to
/// different ends agree to their tolerance, 1e-14 relative of ~60 rad).
#[test]
fn simulate_writes_the_observed_history() {
    let a = 2e-6;
    let run = |extra: &[&str]| {
        let o = Command::new(BIN)
            .args(["simulate", "--frac", "0.01", "--dt", "0.5"])
            .args(extra)
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let text = String::from_utf8(o.stdout).unwrap();
        let rows: Vec<(f64, f64)> = text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.starts_with('t'))
            .map(|l| {
                let mut it = l.split(',').map(|v| v.parse::<f64>().unwrap());
                (it.next().unwrap(), it.next().unwrap())
            })
            .collect();
        (text, rows)
    };
    let (_, plain) = run(&[]);
    let (text, seen) = run(&["--a-los", "2e-6"]);
    assert!(
        text.starts_with("# sinfonia simulate:") && text.contains("a_los 0.000002"),
        "{}",
        &text[..200]
    );
    assert_eq!(plain.len(), seen.len());
    let sys = System::paper();
    let t_end = sys.t_end(0.01);
    let truth = Truth::solve(&sys, &sys.vacuum(), t_end, 1e-14).unwrap();
    let mut moved = 0.0f64;
    for ((t0, p0), (t1, p1)) in plain.iter().zip(&seen) {
        assert_eq!(t0.to_bits(), t1.to_bits());
        let want = truth.phase_at(source_time(*t1, a)).unwrap();
        assert!((p1 - want).abs() < 1e-9, "t {t1}: {p1} vs {want}");
        moved = moved.max((p1 - p0).abs());
    }
    assert!(moved > 1e-3, "a_los moved the phase by only {moved:e}");
}
