//! The likelihood mode (issue 11, SPEC 6): the joint model's exact Jacobian, the vacuum
//! re-fit against SPEC 6's independent check, a misstated time scale and phase origin
//! recovered, the noisy verdicts on the shipped specs, code and physical units giving the
//! same kappa, and the spec's new checks.

use sinfonia::inference::analysis::instrument::fit_and_audit;
use sinfonia::inference::analysis::noisy;
use sinfonia::inference::analysis::prepare::prepare;
use sinfonia::inference::analysis::verdict::{decide_noise, NoiseVerdictInputs};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::config::schema::AuditSpec;
use sinfonia::inference::data::noise::fitted::Fitted;
use sinfonia::inference::data::noise::white::White;
use sinfonia::inference::data::noise::{NoiseModel, Whitening};
use sinfonia::inference::model::forward::{law_with, Entry, Forward};
use sinfonia::inference::model::likelihood::{Joint, Param, Samples, NP};
use sinfonia::inference::model::rates::Rate;
use sinfonia::inference::report::fit::FitReport;
use sinfonia::inference::solve::joint::{self};
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::j2::J2;
use sinfonia::maps::VacuumArm;
use sinfonia::physics::system::System;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fits() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fits")
}

fn fit(spec: &str) -> FitReport {
    let plan = FitPlan::read(&fits().join(spec)).unwrap();
    let prep = prepare(&plan, &fits(), None).unwrap();
    fit_and_audit(&plan, &prep, &|_| {}).unwrap()
}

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

/// Noiseless samples every T_isco of a truth, phase at model time `s t` plus `phi0`.
fn truth_samples(sys: &System, kappa: f64, t_end: f64, s: f64, phi0: f64) -> Samples {
    let truth = Truth::solve(sys, &law_with(sys, kappa, 1.0, 0.0), t_end, 1e-13).unwrap();
    let dt = sys.t_isco;
    let n = ((t_end / s) / dt).floor() as usize;
    let t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    let phase = t
        .iter()
        .map(|&x| truth.phase_at(s * x).unwrap() + phi0)
        .collect();
    Samples {
        noise: std::sync::Arc::new(Fitted::new(t.len())),
        t,
        phase,
    }
}

fn bounds(sys: &System) -> [[f64; 2]; NP] {
    [
        [(1e-14f64).ln(), (1e-4f64).ln()],
        [-60.0, 60.0],
        [-7.0, 7.0],
        [(0.99f64).ln(), (1.01f64).ln()],
        [(0.5 * sys.eps).ln(), (2.0 * sys.eps).ln()],
        [-1e-6, 1e-6],
    ]
}

/// d residual / d parameter by forward-mode AD against central differences, for all five
/// parameters on a short span (20 orbits). Each residual is a difference of phases of ~125
/// rad through iterative solves, so it carries ~1e-13 rad of rounding, and the FD error is
/// ~h^2 r''' + 1e-13 / h:
/// steps 1e-4 in ln kappa (column ~1e-3), 1e-2 in p (column ~1e-6, nearly linear: r^-p
/// with ln r ~ -0.1), 1e-6 in phi0 (column 1), 1e-7 in ln s and
/// ln eps (columns ~1e2); the bound is 1e-5 of the column's scale plus that rounding term.
#[test]
fn the_joint_jacobian_is_exact() {
    let sys = System::paper();
    let t_end = 125.0;
    let data = truth_samples(&sys, 3e-8, t_end, 1.0, 0.0);
    let fwd = forward(sys, t_end);
    let base = [(3e-8f64).ln(), 1.0, 0.01, 1e-5, sys.eps.ln() + 1e-3, 0.0];
    let j = Joint::new(
        &fwd,
        &data,
        true,
        Param::ALL[..5].to_vec(),
        base,
        bounds(&sys),
    )
    .unwrap();
    let x = j.start();
    let (_, jac) = j.jacobian(&x, j.n()).unwrap();
    let steps = [1e-4, 1e-2, 1e-6, 1e-7, 1e-7];
    for k in 0..5 {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[k] += steps[k];
        xm[k] -= steps[k];
        let rp = j.residuals::<f64>(&j.full(&xp), j.n()).unwrap();
        let rm = j.residuals::<f64>(&j.full(&xm), j.n()).unwrap();
        let scale = jac.iter().map(|row| row[k].abs()).fold(0.0, f64::max);
        assert!(scale > 0.0, "column {k} is zero");
        let worst = (0..rp.len())
            .map(|i| ((rp[i] - rm[i]) / (2.0 * steps[k]) - jac[i][k]).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-5 * scale + 1e-13 / steps[k],
            "{}: AD vs FD differ by {worst:e} (column scale {scale:e})",
            Param::ALL[k].name()
        );
    }
}

/// The Fisher matrix holds the priors' rows: with Gaussian priors on the time scale and eps
/// as wide as the data's own marginal errors (20 orbits, sigma 1e-2, the vacuum-only fit of
/// phi0, s, eps), the fit's covariance is `(J^T J + diag(1 / w^2))^-1`, `J` the whitened
/// sample rows (exact Jacobian at the optimum) and `w` the priors' widths set here, to 1e-9
/// relative (the same sums in another order); without the prior rows the variances of s
/// and eps would be about twice as large (asserted above 1.3: the priors matter here).
#[test]
fn the_fisher_matrix_holds_the_priors() {
    let sys = System::paper();
    let t_end = 125.0;
    let mut data = truth_samples(&sys, 0.0, t_end, 1.0, 0.0);
    data.noise = std::sync::Arc::new(White::known(1e-2, data.t.len()));
    let fwd = forward(sys, t_end);
    let base = [(3e-8f64).ln(), 1.0, 0.0, 0.0, sys.eps.ln(), 0.0];
    let free = vec![Param::Phi0, Param::LnTimeScale, Param::LnEps];
    let mut j = Joint::new(&fwd, &data, false, free, base, bounds(&sys)).unwrap();
    let n = j.n();
    let gram = |jac: &[Vec<f64>]| {
        let mut f = nalgebra::DMatrix::<f64>::zeros(3, 3);
        for row in &jac[..n] {
            for a in 0..3 {
                for b in 0..3 {
                    f[(a, b)] += row[a] * row[b];
                }
            }
        }
        f
    };
    // the priors' widths: the data-only marginal errors at the start
    let (_, jac0) = j.jacobian(&j.start(), n).unwrap();
    let c0 = gram(&jac0).try_inverse().unwrap();
    let (w_s, w_e) = (c0[(1, 1)].sqrt(), c0[(2, 2)].sqrt());
    j.prior[Param::LnTimeScale.index()] = Some([0.0, w_s]);
    j.prior[Param::LnEps.index()] = Some([sys.eps.ln(), w_e]);
    let v = joint::fit_vacuum(&j, 40).unwrap();
    assert!(v.run.converged, "{}", v.run.status);
    let x: Vec<f64> = v.free.iter().map(|p| v.full[p.index()]).collect();
    let (_, jac) = j.jacobian(&x, n).unwrap();
    let f = gram(&jac);
    let mut fp = f.clone();
    fp[(1, 1)] += 1.0 / (w_s * w_s);
    fp[(2, 2)] += 1.0 / (w_e * w_e);
    let (cov_data, cov_prior) = (f.try_inverse().unwrap(), fp.try_inverse().unwrap());
    let cov = v.cov.as_ref().unwrap();
    for a in 0..3 {
        for b in 0..3 {
            let scale = (cov_prior[(a, a)] * cov_prior[(b, b)]).sqrt();
            assert!(
                (cov[(a, b)] - cov_prior[(a, b)]).abs() < 1e-9 * scale,
                "cov ({a}, {b}): fit {:e}, (J^T J + priors)^-1 {:e}",
                cov[(a, b)],
                cov_prior[(a, b)]
            );
        }
    }
    for a in [1, 2] {
        let r = cov_data[(a, a)] / cov_prior[(a, a)];
        assert!(
            r > 1.3,
            "the prior on parameter {a} hardly matters (variance ratio {r})"
        );
    }
}

/// The direct model in the likelihood (`entry = "direct"`, Forward::direct_phase): against
/// noiseless truth samples of the same force law with a clock off by 2e-4 and a phase
/// origin of 0.7 rad, at those parameters, the residuals are the two DOP853 solves'
/// difference (rtol 1e-12 against the data's 1e-13: measured 1.1e-11 rad at most over 20
/// orbits; bound 1e-8), which checks the branch (whole turns) and the clock; and the AD
/// Jacobian (lanes through the integrator at the f64 solve's steps) against central
/// differences: the differenced model re-chooses its steps, a jump of ~rtol per residual,
/// so the bound is 1e-5 of the column's scale plus 1e-11 / step (measured: 2e-6 of the
/// scale for kappa, 1.9e-5 for eps, where the 1e-11 / step term holds it).
#[test]
fn the_direct_model_is_the_truth_and_its_jacobian_exact() {
    let sys = System::paper();
    let t_end = 125.0;
    let (s_true, phi0_true) = (1.0 + 2e-4, 0.7);
    let data = truth_samples(&sys, 3e-8, t_end / s_true, s_true, phi0_true);
    let mut fwd = forward(sys, t_end);
    fwd.entry = Entry::Direct { rtol: 1e-12 };
    let base = [
        (3e-8f64).ln(),
        1.0,
        phi0_true,
        s_true.ln(),
        sys.eps.ln(),
        0.0,
    ];
    let j = Joint::new(
        &fwd,
        &data,
        true,
        Param::ALL[..5].to_vec(),
        base,
        bounds(&sys),
    )
    .unwrap();
    let x: Vec<f64> = base.to_vec();
    let raw = j.raw_residuals(&x).unwrap();
    let worst = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(worst < 1e-8, "direct model vs truth: {worst:e} rad");
    let (_, jac) = j.jacobian(&x, j.n()).unwrap();
    let steps = [1e-4, 1e-2, 1e-6, 1e-7, 1e-7];
    for k in 0..5 {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[k] += steps[k];
        xm[k] -= steps[k];
        let rp = j.residuals::<f64>(&j.full(&xp), j.n()).unwrap();
        let rm = j.residuals::<f64>(&j.full(&xm), j.n()).unwrap();
        let scale = jac.iter().map(|row| row[k].abs()).fold(0.0, f64::max);
        assert!(scale > 0.0, "column {k} is zero");
        let worst = (0..rp.len())
            .map(|i| ((rp[i] - rm[i]) / (2.0 * steps[k]) - jac[i][k]).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-5 * scale + 1e-11 / steps[k],
            "{}: AD vs FD differ by {worst:e} (column scale {scale:e})",
            Param::ALL[k].name()
        );
    }
}

/// An AR(1) noise model written here, outside the crate (as a new noise model's file would
/// be): its whitening `e_i = (r_i - rho r_{i-1}) / a` reaches the joint model's residuals and,
/// through the dual numbers, every Jacobian column: both equal `W` applied to the white
/// model's (unit weights) to rounding (1e-12 of the column's scale: one multiply-add more).
#[derive(Debug)]
struct Ar1(Whitening);
impl NoiseModel for Ar1 {
    fn name(&self) -> &'static str {
        "ar1"
    }
    fn whitening(&self) -> &Whitening {
        &self.0
    }
    fn level(&self, _: Option<f64>) -> f64 {
        f64::NAN
    }
    fn marginal_sigma(&self) -> Option<Vec<f64>> {
        None
    }
}

#[test]
fn a_correlated_noise_model_whitens_residuals_and_jacobian_columns() {
    let sys = System::paper();
    let t_end = 60.0;
    let white = truth_samples(&sys, 3e-8, t_end, 1.0, 0.0);
    let n = white.t.len();
    let (a, rho) = (0.02, 0.7);
    let w = Whitening {
        diag: vec![1.0 / a; n],
        sub: vec![vec![-rho / a; n]],
    };
    let mut corr = white.clone();
    corr.noise = std::sync::Arc::new(Ar1(w.clone()));
    let fwd = forward(sys, t_end);
    let base = [(3e-8f64).ln(), 1.0, 0.01, 1e-5, sys.eps.ln() + 1e-3, 0.0];
    let jw = Joint::new(
        &fwd,
        &white,
        true,
        Param::ALL[..5].to_vec(),
        base,
        bounds(&sys),
    )
    .unwrap();
    let jc = Joint::new(
        &fwd,
        &corr,
        true,
        Param::ALL[..5].to_vec(),
        base,
        bounds(&sys),
    )
    .unwrap();
    let x = jw.start();
    let (rw, jacw) = jw.jacobian(&x, n).unwrap();
    let (rc, jacc) = jc.jacobian(&x, n).unwrap();
    let mut want = rw.clone();
    w.whiten(&mut want);
    let rscale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..n {
        assert!((rc[i] - want[i]).abs() <= 1e-12 * rscale, "residual {i}");
    }
    assert!((rc[1] - (rw[1] - rho * rw[0]) / a).abs() <= 1e-12 * rscale);
    for k in 0..5 {
        let mut col: Vec<f64> = jacw.iter().map(|row| row[k]).collect();
        w.whiten(&mut col);
        let scale = col.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        for i in 0..n {
            assert!(
                (jacc[i][k] - col[i]).abs() <= 1e-12 * scale,
                "column {k} row {i}: {} vs {}",
                jacc[i][k],
                col[i]
            );
        }
    }
}

/// SPEC 6, checked by independent least squares on noiseless data every T_isco: a vacuum
/// model with (eps, s, phi0) free absorbs most of the paper's drag, leaving RMS 3.8e-2 rad
/// (largest 0.14 rad, at the end) at eps +0.11%, s + 8.4e-5, phi0 -8.2e-2 rad. Bounds:
/// the checked figures' last digit (our forward model is not the check's).
#[test]
fn the_vacuum_refit_leaves_what_spec_6_found() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let data = truth_samples(&sys, 3e-8, t_end, 1.0, 0.0);
    let fwd = forward(sys, t_end);
    let base = [(3e-8f64).ln(), 1.0, 0.0, 0.0, sys.eps.ln(), 0.0];
    let free = vec![Param::Phi0, Param::LnTimeScale, Param::LnEps];
    let j = Joint::new(&fwd, &data, false, free, base, bounds(&sys)).unwrap();
    let v = joint::fit_vacuum(&j, 40).unwrap();
    assert!(v.run.converged, "{}", v.run.status);
    let eps_rel = v.full[4].exp() / sys.eps - 1.0;
    let ds = v.full[3].exp() - 1.0;
    let phi0 = v.full[2];
    assert!(
        (v.rms_rad - 3.8e-2).abs() < 0.05e-2 * 10.0,
        "rms {}",
        v.rms_rad
    );
    assert!((v.max_abs_rad - 0.14).abs() < 0.01, "max {}", v.max_abs_rad);
    assert!((eps_rel - 1.1e-3).abs() < 0.05e-3, "eps {eps_rel:e}");
    assert!((ds - 8.4e-5).abs() < 0.05e-5 * 2.0, "s {ds:e}");
    assert!((phi0 + 8.2e-2).abs() < 0.05e-2 * 2.0, "phi0 {phi0}");
}

/// Vacuum data whose clock runs 3e-4 fast and whose phase starts at 1.3 rad: over the whole
/// span that is 2.9 rad of dephasing from the nominal start, beyond one turn at the end.
/// The growing-span fit recovers s and phi0 to what the model's own vacuum error allows:
/// its floor, 5.4e-4 rad RMS, bounds phi0's error and, spread over the span's 9.5e3 rad,
/// s's to ~6e-8 (measured: -7.6e-8 and 7.1e-5 rad; bounds 3e-7 and 5e-4 rad).
#[test]
fn a_misstated_clock_and_phase_origin_are_recovered() {
    let sys = System::paper();
    let t_end = sys.t_end(0.9);
    let (s_true, phi0_true) = (1.0 + 3e-4, 1.3);
    let data = truth_samples(&sys, 0.0, t_end, s_true, phi0_true);
    let fwd = forward(sys, t_end);
    let base = [(3e-8f64).ln(), 1.0, 0.0, 0.0, sys.eps.ln(), 0.0];
    let free = vec![Param::Phi0, Param::LnTimeScale];
    let j = Joint::new(&fwd, &data, false, free, base, bounds(&sys)).unwrap();
    let v = joint::fit_vacuum(&j, 40).unwrap();
    assert!(v.run.converged, "{}", v.run.status);
    let s = v.full[3].exp();
    assert!((s - s_true).abs() < 3e-7, "s {s} vs {s_true}");
    assert!((v.full[2] - phi0_true).abs() < 5e-4, "phi0 {}", v.full[2]);
    assert!(v.rms_rad < 1e-3, "rms {}", v.rms_rad);
}

/// The paper's injection with sigma = 1e-2 rad and (phi0, s, eps) free: in-class, the
/// injection within 3 Fisher sigma, chi^2/dof within 5 sqrt(2/dof) of 1, the drag detected
/// far above 5 sigma, and the surviving dephasing near SPEC 6's noiseless 3.8e-2 rad (noise
/// adds sigma^2 / RMS ~ 3e-3 rad in quadrature; bound 10%).
///
/// The errors and correlations are checked against chi^2 itself: half its Hessian at the
/// reported optimum by central second differences of `Joint::chi2` (samples and prior pulls;
/// no Jacobian, no AD; 102 evaluations), inverted and carried to natural units here. The two
/// differ by the residuals' curvature term `sum r r''` (zero mean; measured: errors agree
/// to 4e-4). Bounds: errors to 1%, correlations to 0.01 absolute. An error off by
/// sqrt 2, a dof or Jacobian factor, a prior pull counted twice or a wrong unit transform
/// fails them.
#[test]
fn the_noisy_injection_is_recovered_with_honest_errors() {
    let plan = FitPlan::read(&fits().join("paper-drag-noise.toml")).unwrap();
    let prep = prepare(&plan, &fits(), None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let l = r.likelihood.as_ref().unwrap();
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
    for (name, inj) in [("kappa", 3e-8), ("p", 1.0)] {
        let (v, e) = (l.params[name], l.errors[name]);
        assert!((v - inj).abs() < 3.0 * e, "{name} {v} +- {e} vs {inj}");
    }
    assert!((l.chi2_dof - 1.0).abs() < 5.0 * (2.0 / l.dof as f64).sqrt());
    assert!(l.significance_sigma > 100.0, "{}", l.significance_sigma);
    assert!((l.vacuum_only_rms_rad / 3.8e-2 - 1.0).abs() < 0.1);
    assert!((l.raw_dephasing_rad - 9.32).abs() < 0.05);
    assert_eq!(l.param_names, ["kappa", "p", "phi0", "time_scale", "eps"]);
    // the independent Fisher matrix: half the central-difference Hessian of chi^2
    let lp = plan.likelihood.as_ref().unwrap();
    let data = noisy::samples(&prep.data, lp, plan.t_end).unwrap();
    let j = noisy::joint_model(&plan, &prep, lp, &data).unwrap();
    let names = ["kappa", "p", "phi0", "time_scale", "eps"];
    let logs = [true, false, false, true, true];
    let x0: Vec<f64> = (0..5)
        .map(|a| {
            let v = l.params[names[a]];
            if logs[a] {
                v.ln()
            } else {
                v
            }
        })
        .collect();
    // The Hessian is taken in the basis of the Fisher matrix's eigenvectors, each scaled
    // to one standard deviation along it: the axes themselves are useless here, the
    // correlation matrix's smallest eigenvalue being ~3e-6, so axis-aligned differences
    // need chi^2 to ~1e-8 relative and the forward model's own rounding and the steps'
    // quartic error both exceed that (measured: errors 25-50% off, drifting with the step).
    // The basis only picks where to difference; the curvature is chi^2's. In it the
    // reported Fisher matrix is the identity, and chi^2 changes by ~SC^2 per step.
    let n = j.n();
    let c0 = j.chi2(&x0, n).unwrap();
    let (_, jac) = j.jacobian(&x0, n).unwrap();
    let mut f_ad = nalgebra::DMatrix::<f64>::zeros(5, 5);
    for row in &jac {
        for a in 0..5 {
            for b in 0..5 {
                f_ad[(a, b)] += row[a] * row[b];
            }
        }
    }
    let eig = f_ad.symmetric_eigen();
    // column k: the internal displacement of one standard deviation along eigenvector k
    let basis = nalgebra::DMatrix::<f64>::from_fn(5, 5, |a, k| {
        eig.eigenvectors[(a, k)] / eig.eigenvalues[k].sqrt()
    });
    let chi2 = |sc: f64, d: &[(usize, f64)]| {
        let mut x = x0.clone();
        for &(k, s) in d {
            for a in 0..5 {
                x[a] += s * sc * basis[(a, k)];
            }
        }
        j.chi2(&x, n).unwrap()
    };
    let hessian = |sc: f64| {
        let mut m = nalgebra::DMatrix::<f64>::zeros(5, 5);
        for a in 0..5 {
            m[(a, a)] =
                0.5 * (chi2(sc, &[(a, 1.0)]) - 2.0 * c0 + chi2(sc, &[(a, -1.0)])) / (sc * sc);
            for b in 0..a {
                let d2 = chi2(sc, &[(a, 1.0), (b, 1.0)])
                    - chi2(sc, &[(a, 1.0), (b, -1.0)])
                    - chi2(sc, &[(a, -1.0), (b, 1.0)])
                    + chi2(sc, &[(a, -1.0), (b, -1.0)]);
                m[(a, b)] = 0.5 * d2 / (4.0 * sc * sc);
                m[(b, a)] = m[(a, b)];
            }
        }
        m
    };
    // Along the weakest direction chi^2 is far from quadratic over one standard deviation
    // (measured: M_ww = 1 + 2.75 SC^2, a quartic term: the valley is curved, a straight step
    // leaves it), so the second differences at SC = 1/4 and 1/2 are extrapolated to zero
    // step (Richardson: (4 M(h/2) - M(h)) / 3 removes the h^2 term). The reported Fisher
    // matrix must be chi^2's Hessian at the optimum: M(0) = I, to the observed-minus-expected
    // information term (measured 0.004 on the weakest direction, 2e-5 elsewhere; bound 0.02).
    let (m_q, m_h) = (hessian(0.25), hessian(0.5));
    let m0 = (4.0 * &m_q - &m_h) / 3.0;
    for a in 0..5 {
        for b in 0..5 {
            let want = if a == b { 1.0 } else { 0.0 };
            assert!(
                (m0[(a, b)] - want).abs() < 0.02,
                "chi^2's Hessian in the reported Fisher basis, entry ({a}, {b}): {} (step 1/4: {}, 1/2: {})",
                m0[(a, b)],
                m_q[(a, b)],
                m_h[(a, b)]
            );
        }
    }
    let binv = basis.clone().try_inverse().unwrap();
    let fisher = binv.transpose() * m0 * &binv;
    let cov = fisher
        .cholesky()
        .expect("chi^2's Hessian is positive definite")
        .inverse();
    for a in 0..5 {
        let e_int = cov[(a, a)].sqrt();
        let e_fd = if logs[a] {
            e_int * l.params[names[a]]
        } else {
            e_int
        };
        let e = l.errors[names[a]];
        assert!(
            (e / e_fd - 1.0).abs() < 0.01,
            "{}: reported error {e:e}, independent Fisher {e_fd:e}",
            names[a]
        );
        for b in 0..5 {
            let c_fd = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
            let c = l.correlation[a][b];
            assert!(
                (c - c_fd).abs() < 0.01,
                "corr({}, {}): reported {c}, independent {c_fd}",
                names[a],
                names[b]
            );
        }
    }
}

#[test]
fn noisy_vacuum_is_null_and_a_radial_force_out_of_class() {
    let r = fit("vacuum-null-noise.toml");
    assert_eq!(r.verdict, "null", "{:?}", r.reasons);
    let l = r.likelihood.as_ref().unwrap();
    assert!(l.significance_sigma < 5.0);
    let r = fit("out-of-class-noise.toml");
    assert_eq!(r.verdict, "out-of-class", "{:?}", r.reasons);
    let l = r.likelihood.as_ref().unwrap();
    assert!(
        l.prior_pulls["time_scale"].abs() > 5.0,
        "{:?}",
        l.prior_pulls
    );
}

/// The verdict on noisy data as a table.
#[test]
fn the_noisy_verdict_follows_its_table() {
    let a = AuditSpec::default(); // detect 5, chi2_sigma 5, prior_pull_max 5
    let base = NoiseVerdictInputs {
        converged: true,
        sigma_known: true,
        chi2_dof: 1.0,
        dof: 10_000,
        significance: 50.0,
        unphysical: vec![],
        pulls: vec![],
    };
    let with = |f: &dyn Fn(&mut NoiseVerdictInputs)| {
        let mut v = base.clone();
        f(&mut v);
        decide_noise(&v, &a).0
    };
    assert_eq!(with(&|_| {}), "in-class");
    assert_eq!(with(&|v| v.converged = false), "not-converged");
    // 1 + 5 sqrt(2/1e4) = 1.0707
    assert_eq!(with(&|v| v.chi2_dof = 1.07), "in-class");
    assert_eq!(with(&|v| v.chi2_dof = 1.08), "out-of-class");
    assert_eq!(
        with(&|v| {
            v.chi2_dof = 1.08;
            v.sigma_known = false
        }),
        "in-class"
    );
    assert_eq!(with(&|v| v.significance = 4.9), "null");
    assert_eq!(with(&|v| v.significance = 5.0), "in-class");
    assert_eq!(
        with(&|v| v.unphysical = vec!["p = 40".into()]),
        "out-of-class"
    );
    assert_eq!(
        with(&|v| {
            v.unphysical = vec!["p = 40".into()];
            v.significance = 1.0
        }),
        "null"
    );
    assert_eq!(
        with(&|v| v.pulls = vec![("time_scale".into(), 5.1)]),
        "out-of-class"
    );
    assert_eq!(with(&|v| v.pulls = vec![("eps".into(), -4.9)]), "in-class");
    assert_eq!(
        with(&|v| v.pulls = vec![("eps".into(), f64::NAN)]),
        "out-of-class"
    );
}

/// The same data in code units (orbital phase) and in physical units (seconds, GW phase:
/// simulate's CSV) fit to the same kappa on a short span (frac 0.1, 10% of t_coal): the
/// conversions are exact to rounding, so the estimates agree far within the fit's stop rule
/// (1e-2 sigma): to 1e-4 of kappa's error and 1e-3 relative. (The drag is not detected
/// here, kappa's error is 1e3 times kappa: Gauss–Newton steps along that flat direction
/// carry the two runs' rounding differences, measured 3.3e-5 relative, 3.5e-8 of the
/// error; the damped steps of the earlier LM agreed to 1e-11 relative.)
#[test]
fn code_and_physical_units_give_the_same_kappa() {
    let dir = std::env::temp_dir().join(format!("sinfonia-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bin = env!("CARGO_BIN_EXE_sinfonia");
    let sim = |args: &[&str], out: &Path| {
        let o = Command::new(bin)
            .args(["simulate", "--kappa", "3e-7", "--p", "1", "--rtol", "1e-13"])
            .args(["--frac", "0.1", "--noise", "0.02", "--seed", "5"])
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (code_csv, phys_csv) = (dir.join("code.csv"), dir.join("bns.csv"));
    sim(&["--phase", "gw"], &code_csv);
    sim(&["--units", "physical", "--mass", "2.8"], &phys_csv);
    let spec = |units: &str| {
        format!(
            r#"name = "u"
[system]
{units}
frac = 0.1
[data]
source = "file"
file = "x.csv"
phase = "gw"
[noise]
sigma = "column"
[vacuum]
free = ["phi0", "time_scale", "eps"]
[fit]
starts = [[3e-7, 1.0]]
lm_iters = 60
"#
        )
    };
    let run = |text: &str, csv: &Path| {
        let plan = FitPlan::parse(text, "u.toml").unwrap();
        let prep = prepare(&plan, &dir, Some(csv)).unwrap();
        fit_and_audit(&plan, &prep, &|_| {}).unwrap()
    };
    let a = run(&spec(""), &code_csv);
    let b = run(&spec("units = \"physical\"\nmass = 2.8"), &phys_csv);
    let err = a.likelihood.as_ref().unwrap().errors["kappa"];
    assert!(
        (a.kappa / b.kappa - 1.0).abs() < 1e-3 && (a.kappa - b.kappa).abs() < 1e-4 * err,
        "{} vs {} (error {err})",
        a.kappa,
        b.kappa
    );
    let pb = b.likelihood.as_ref().unwrap().physical.as_ref().unwrap();
    assert!((pb.f_gw0_hz - 23.08).abs() < 0.01, "{}", pb.f_gw0_hz);
    // the fitted chirp mass within 5 of its errors of the simulated binary's nu^{3/5} M
    assert!(
        (pb.chirp_mass_msun - 0.25f64.powf(0.6) * 2.8).abs() < 5.0 * pb.chirp_mass_err_msun,
        "{} +- {}",
        pb.chirp_mass_msun,
        pb.chirp_mass_err_msun
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The spec's likelihood checks name the field.
#[test]
fn likelihood_specs_are_checked() {
    let base = "name = \"t\"\n[data]\nsource = \"truth\"\nkappa = 3e-8\n";
    for (extra, field) in [
        ("[noise]\nsigma = -1.0\n", "noise.sigma"),
        // sigma = "column" with source = "truth" parses: --data may replace the source
        // (refused where the data are built: tests/messages.rs)
        ("[noise]\nsigma = \"loud\"\n", "noise.sigma"),
        (
            "[noise]\nsigma = 0.01\n[vacuum]\nfree = [\"eps\"]\neps_bounds = [1e-6, 1e-7]\n",
            "vacuum.eps_bounds",
        ),
        (
            "[noise]\nsigma = 0.01\n[vacuum]\nfree = [\"phi0\"]\n[vacuum.prior]\neps = 0.01\n",
            "vacuum.prior.eps",
        ),
        (
            "[vacuum]\nfree = [\"eps\"]\n[vacuum.prior]\neps = 0.01\n",
            "vacuum.prior.eps",
        ),
        ("[vacuum]\nfree = [\"mass\"]\n", "vacuum.free"),
        ("[system]\nmass = 2.8\n", "system.mass"),
        ("[system]\nunits = \"physical\"\n", "system.mass"),
        (
            "[system]\nunits = \"physical\"\nmass = 2.8\nr0 = 100.0\nf_gw0 = 23.0\n",
            "system.f_gw0",
        ),
    ] {
        let text = format!("{base}{extra}");
        let e = FitPlan::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains(field), "{extra:?}: {e}");
    }
    // the direct model is a likelihood model (issue 30: Forward::direct_phase)
    let p = FitPlan::parse(
        &format!("{base}[noise]\nsigma = 0.01\n[model]\nentry = \"direct\"\n"),
        "t.toml",
    )
    .unwrap();
    assert!(p.likelihood.is_some() && matches!(p.entry, Entry::Direct { .. }));
    // f_gw0 gives r0
    let p = FitPlan::parse(
        &format!("{base}[system]\nunits = \"physical\"\nmass = 2.8\nf_gw0 = 23.0803596\n"),
        "t.toml",
    )
    .unwrap();
    assert!((p.sys.r0 - 100.0).abs() < 1e-5, "{}", p.sys.r0);
}

/// sigma = "fit": the maximum-likelihood sigma of noisy data is the noise's own, within 5
/// of its standard errors `sigma / sqrt(2 dof)` (the model's own error, ~1e-5 rad on this
/// short span, adds nothing visible in quadrature to 1e-2), and the Fisher errors scale
/// with it.
#[test]
fn a_fitted_sigma_is_the_noises() {
    let dir = std::env::temp_dir().join(format!("sinfonia-sigfit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("d.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_sinfonia"))
        .args(["simulate", "--kappa", "3e-7", "--p", "1", "--rtol", "1e-13"])
        .args(["--frac", "0.1", "--noise", "0.01", "--seed", "9", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = "name = \"s\"\n[system]\nfrac = 0.1\n[data]\nsource = \"file\"\nfile = \"d.csv\"\n[noise]\nsigma = \"fit\"\n[vacuum]\nfree = [\"phi0\"]\n[fit]\nstarts = [[3e-7, 1.0]]\nlm_iters = 60\n";
    let plan = FitPlan::parse(text, "s.toml").unwrap();
    let prep = prepare(&plan, &dir, None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let l = r.likelihood.as_ref().unwrap();
    assert_eq!(l.sigma_mode, "fitted");
    let se = 0.01 / (2.0 * l.dof as f64).sqrt();
    assert!(
        (l.sigma_rad - 0.01).abs() < 5.0 * se,
        "{} +- {se}",
        l.sigma_rad
    );
    assert!((l.chi2_dof - 1.0).abs() < 1e-9, "{}", l.chi2_dof);
    // dof = n - k (kappa, p, phi0 free), and the fitted sigma's error sigma / sqrt(2 dof)
    assert_eq!(l.dof, l.samples - 3);
    let err = l.sigma_err_rad.unwrap();
    assert!((err / (l.sigma_rad / (2.0 * l.dof as f64).sqrt()) - 1.0).abs() < 1e-12);
    // the Fisher errors scale with the fitted sigma: the same data with sigma known at
    // 0.01 fit to the same optimum (both stop within 1e-2 of an error of it), whose errors
    // are the fitted ones times 0.01 / sigma_hat (to the Jacobian's change over that step,
    // ~1e-3)
    let known = text.replace("sigma = \"fit\"", "sigma = 0.01");
    let plan = FitPlan::parse(&known, "s.toml").unwrap();
    let prep = prepare(&plan, &dir, None).unwrap();
    let rk = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let lk = rk.likelihood.as_ref().unwrap();
    assert_eq!(lk.sigma_mode, "known");
    for name in ["kappa", "p", "phi0"] {
        let ratio = l.errors[name] / lk.errors[name];
        assert!(
            (ratio / (l.sigma_rad / 0.01) - 1.0).abs() < 3e-3,
            "{name}: errors {} (fitted) vs {} (known): ratio {ratio}, sigma ratio {}",
            l.errors[name],
            lk.errors[name],
            l.sigma_rad / 0.01
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Issue 31.1: chi^2 by the data's moments equals the per-sample sum to rounding, on the
/// paper's noisy injection (76,143 samples, sigma 1e-2, j2-exp per orbit): at the
/// injection, at time scales 1e-6 and 1e-4 off (a sample's model time moves by up to 7
/// and 700 time units, so samples cross window edges and blocks; the blocks are the
/// windows at the starting point), far off in the drag (kappa x 3, p 2), over a prefix of
/// the samples, on windows of an eighth of an orbit, and with phi0 moved. The bound 1e-10
/// relative: the per-sample sum itself is a sum of 76k terms in f64 (1e-12 measured
/// between the two; the moments' own terms are of the chi^2's size, module doc). The
/// gradient through the moments is the exact `2 J^T r` of the per-sample Jacobian plus the
/// priors' `2 pull / w`, to 1e-8 of its largest entry (the dual arithmetic in two orders),
/// and its value that Jacobian's sum of squares to 1e-10.
/// A correlated noise model and the direct model keep the per-sample sum.
#[test]
fn moments_chi2_equals_the_sample_sum() {
    let plan = FitPlan::read(&fits().join("paper-drag-noise.toml")).unwrap();
    let prep = prepare(&plan, &fits(), None).unwrap();
    let lp = plan.likelihood.as_ref().unwrap();
    let data = noisy::samples(&prep.data, lp, plan.t_end).unwrap();
    let j = noisy::joint_model(&plan, &prep, lp, &data).unwrap();
    assert!(j.uses_moments());
    let x0 = j.start();
    let n = j.n();
    assert!(n > 70_000, "{n}");
    let check = |j: &Joint, x: &[f64], n: usize, what: &str| {
        let a = j.chi2(x, n).unwrap();
        let b = j.chi2_per_sample(x, n).unwrap();
        assert!(
            (a - b).abs() <= 1e-10 * b,
            "{what}: moments {a} vs samples {b} ({:e} relative)",
            (a - b) / b
        );
        eprintln!(
            "{what}: chi2 {b:.6}, moments off by {:.1e} relative",
            (a - b) / b
        );
        a
    };
    let c0 = check(&j, &x0, n, "the start");
    let mut inj = x0.clone();
    inj[0] = (3e-8f64).ln();
    inj[1] = 1.0;
    check(&j, &inj, n, "the injection");
    for ds in [1e-6, -1e-6, 1e-4] {
        let mut x = inj.clone();
        x[3] += ds;
        check(&j, &x, n, &format!("ln s {ds:+e}"));
    }
    let mut far = inj.clone();
    far[0] += 3f64.ln();
    far[1] = 2.0;
    far[2] += 0.3;
    let cf = check(&j, &far, n, "far off");
    assert!(cf > 10.0 * c0, "far off is not far: {cf} vs {c0}");
    check(&j, &inj, n / 3, "a third of the samples");
    // windows of an eighth of an orbit: blocks of ~5 samples
    let mut fwd = prep.forward.clone();
    fwd.rule = WindowRule::Orbits(0.125);
    let j8 = Joint::new(&fwd, &data, true, j.free.clone(), j.base, j.bounds).unwrap();
    assert!(j8.uses_moments());
    let mut x8 = j8.start();
    x8[3] += 3e-6;
    check(&j8, &x8, n, "eighth-orbit windows");
    // the gradient: 2 J^T r plus the priors' rows (which the Jacobian carries as rows too)
    let (v, g) = j.chi2_gradient(&inj, n).unwrap();
    let (r, jac) = j.jacobian(&inj, n).unwrap();
    let want: Vec<f64> = (0..inj.len())
        .map(|k| 2.0 * r.iter().zip(&jac).map(|(ri, row)| ri * row[k]).sum::<f64>())
        .collect();
    let scale = want.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    for k in 0..inj.len() {
        assert!(
            (g[k] - want[k]).abs() <= 1e-8 * scale,
            "gradient {k}: {} vs {} (scale {scale:e})",
            g[k],
            want[k]
        );
    }
    // the value part of the dual chain is not the f64 chain's bits (its fixed-point solves
    // stop on the same tolerance along other roundings): the Jacobian's own residuals show
    // the same offset, so it is the chain's, not the moments'
    let c = j.chi2(&inj, n).unwrap();
    let cr: f64 = r.iter().map(|x| x * x).sum();
    eprintln!(
        "the dual chi2 off the f64 one by {:.1e} relative; the Jacobian's residuals by {:.1e}",
        (v - c) / c,
        (cr - c) / c
    );
    assert!((v - cr).abs() <= 1e-10 * c, "{v} vs {cr}");
    assert!((v - c).abs() <= 1e-8 * c, "{v} vs {c}");
    // correlated noise and the direct model: the per-sample sum
    let mut corr = data.clone();
    let w = Whitening {
        diag: vec![100.0; data.t.len()],
        sub: vec![vec![-70.0; data.t.len()]],
    };
    corr.noise = std::sync::Arc::new(Ar1(w));
    let jc = Joint::new(&prep.forward, &corr, true, j.free.clone(), j.base, j.bounds).unwrap();
    assert!(!jc.uses_moments());
    let mut direct = prep.forward.clone();
    direct.entry = Entry::Direct { rtol: 1e-10 };
    let jd = Joint::new(&direct, &data, true, j.free.clone(), j.base, j.bounds).unwrap();
    assert!(!jd.uses_moments());
}
