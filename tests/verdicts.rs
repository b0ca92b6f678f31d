//! The verdict's logic as a table (issue 10, item 20), the landscape's axes against the
//! spec's bounds, and the secular-shift entry end to end on the paper's injection (full
//! span): tests that fail on the single-line mutations the issue found surviving.

use sinfonia::inference::analysis::instrument::fit_and_audit;
use sinfonia::inference::analysis::landscape::landscape;
use sinfonia::inference::analysis::prepare::prepare;
use sinfonia::inference::analysis::verdict::{decide, physical_range, NoiseFloor, VerdictInputs};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::config::schema::AuditSpec;
use std::path::Path;

fn spec_text(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fits")
            .join(name),
    )
    .unwrap()
}

fn dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fits")
}

/// One row: the inputs, and the verdict they must give.
struct Row {
    what: &'static str,
    signal: f64,
    floor: f64,
    floor_at_fit: Option<f64>,
    residual: f64,
    converged: bool,
    physical: bool,
    verdict: &'static str,
}

#[test]
fn the_verdict_follows_its_table() {
    let a = AuditSpec::default(); // ratio_max 3, null_ratio 3, floor_max_rad 0.1
    let row = |what, signal, floor, floor_at_fit, residual, converged, physical, verdict| Row {
        what,
        signal,
        floor,
        floor_at_fit,
        residual,
        converged,
        physical,
        verdict,
    };
    let rows = [
        // the vacuum, a good model: signal == floor
        row(
            "vacuum, resolving model",
            5.4e-4,
            5.4e-4,
            None,
            5.4e-4,
            true,
            false,
            "null",
        ),
        // the paper's exp1@orbit model on the vacuum (floor 2.85e-2 < floor_max_rad)
        row(
            "vacuum, exp1",
            2.85e-2,
            2.85e-2,
            None,
            2.8e-2,
            true,
            true,
            "null",
        ),
        // a blind model: its floor hides the drag (signal within 3 x floor, floor > 0.1 rad)
        row(
            "blind model",
            9.3,
            388.0,
            None,
            9.0,
            true,
            true,
            "inconclusive",
        ),
        row(
            "blind model, vacuum",
            0.5,
            0.5,
            None,
            0.5,
            true,
            true,
            "inconclusive",
        ),
        // a null does not depend on the optimiser
        row(
            "vacuum, unconverged",
            5.4e-4,
            5.4e-4,
            None,
            5.4e-4,
            false,
            false,
            "null",
        ),
        row(
            "paper injection",
            3.36,
            5.4e-4,
            Some(5.5e-4),
            3.3e-5,
            true,
            true,
            "in-class",
        ),
        // the residual lies between the two floors: audited against the larger one
        row(
            "residual between floors",
            3.36,
            1e-3,
            Some(1e-2),
            2e-2,
            true,
            true,
            "in-class",
        ),
        row(
            "residual above both",
            3.36,
            1e-3,
            Some(1e-2),
            4e-2,
            true,
            true,
            "out-of-class",
        ),
        // a floor at the fit below the vacuum floor does not lower the audit floor
        row(
            "floor at fit below",
            3.36,
            1e-2,
            Some(1e-3),
            2e-2,
            true,
            true,
            "in-class",
        ),
        row(
            "unphysical",
            3.36,
            5.4e-4,
            None,
            3e-5,
            true,
            false,
            "out-of-class",
        ),
        row(
            "far above the floor",
            14.6,
            5.4e-4,
            None,
            0.18,
            true,
            false,
            "out-of-class",
        ),
        row(
            "unconverged, far",
            3.36,
            5.4e-4,
            None,
            60.0,
            false,
            true,
            "not-converged",
        ),
        row(
            "unconverged, unphysical",
            3.36,
            5.4e-4,
            None,
            3e-5,
            false,
            false,
            "not-converged",
        ),
        // an unconverged run already within the floor: a longer run can only lower it
        row(
            "unconverged, within",
            3.36,
            5.4e-4,
            Some(5.5e-4),
            3e-6,
            false,
            true,
            "in-class",
        ),
    ];
    for r in &rows {
        let d = decide(
            &VerdictInputs {
                signal: r.signal,
                floor: r.floor,
                floor_at_fit: r.floor_at_fit,
                residual: r.residual,
                converged: r.converged,
                unphysical: if r.physical {
                    vec![]
                } else {
                    vec!["p = 11 outside the physical range".into()]
                },
                noise: None,
            },
            &a,
        );
        assert_eq!(d.verdict, r.verdict, "{}: {:?}", r.what, d.reasons);
        let want_floor = r.floor_at_fit.map_or(r.floor, |f| f.max(r.floor));
        assert_eq!(d.audit_floor, want_floor, "{}", r.what);
        assert_eq!(d.ratio, r.residual / want_floor, "{}", r.what);
        assert!(!d.reasons.is_empty(), "{}", r.what);
    }
    // known noise (a free-rate fit with [noise] sigma): a residual at the noise is in
    // class, the null is a chi^2 test: at 1518 residuals, 3 sigma is chi^2/n <= 1.109
    let noise = Some(NoiseFloor {
        sigma: 1e-2,
        n: 1518,
    });
    let noisy = |signal: f64, residual: f64| {
        decide(
            &VerdictInputs {
                signal,
                floor: 5.4e-4,
                residual,
                converged: true,
                noise,
                ..Default::default()
            },
            &a,
        )
    };
    let d = noisy(3.355, 8.9e-3);
    assert_eq!(d.verdict, "in-class", "{:?}", d.reasons);
    assert!((d.audit_floor - (5.4e-4f64).hypot(1e-2)).abs() < 1e-15);
    assert_eq!(noisy(1.04e-2, 1.0e-2).verdict, "null");
    // chi^2/n = 1.12 / (1 + 2.9e-3): just beyond 3 sigma
    assert_ne!(noisy(1.06e-2, 1.0e-2).verdict, "null");
    assert_eq!(noisy(3.355, 4e-2).verdict, "out-of-class");
    // the reasons say why
    let blind = decide(
        &VerdictInputs {
            signal: 9.3,
            floor: 388.0,
            residual: 9.0,
            converged: true,
            ..Default::default()
        },
        &a,
    );
    assert!(
        blind.reasons[0].contains("cannot tell a drag below"),
        "{:?}",
        blind.reasons
    );
    let far = decide(
        &VerdictInputs {
            signal: 14.6,
            floor: 5.4e-4,
            residual: 0.18,
            converged: true,
            ..Default::default()
        },
        &a,
    );
    assert!(
        far.reasons.iter().any(|s| s.contains("the spec's system")),
        "{:?}",
        far.reasons
    );
    // the physical range's tolerance: p = 6.0007 (recovered from 6) is physical, 6.1 is not
    let [lo, hi] = physical_range(&a);
    assert!(
        lo < -2.0 && lo > -2.05 && hi > 6.0007 && hi < 6.1,
        "[{lo}, {hi}]"
    );
}

/// The landscape's axes end exactly on the spec's bounds, evenly spaced (kappa in ln, p
/// linearly), and its grid minimum is the cell next to the fit (short span, the paper's
/// injection).
#[test]
fn the_landscape_spans_the_specs_bounds_with_its_minimum_at_the_fit() {
    let text = spec_text("paper-drag.toml")
        .replace("frac = 0.9", "frac = 0.5")
        .replace("kappa = [2.4e-8, 3.6e-8]", "kappa = [2.4e-8, 3.75e-8]")
        .replace("grid = [31, 31]", "grid = [7, 5]")
        .replace(
            "starts = [[2e-8, 0.5], [5e-8, 1.5], [1e-8, 2.0]]",
            "starts = [[2e-8, 0.5]]",
        );
    let plan = FitPlan::parse(&text, "paper-drag-short.toml").unwrap();
    let prep = prepare(&plan, &dir(), None).unwrap();
    let ls = &plan.spec.landscape;
    let l = landscape(&prep.forward, &prep.data, ls.kappa, ls.p, ls.grid, &|| {});
    let (nk, np) = (l.kappa.len(), l.p.len());
    assert_eq!([nk, np], ls.grid);
    assert_eq!(l.kappa[0], ls.kappa[0]);
    assert_eq!(l.kappa[nk - 1], ls.kappa[1]);
    assert_eq!(l.p[0], ls.p[0]);
    assert_eq!(l.p[np - 1], ls.p[1]);
    let dk = (ls.kappa[1] / ls.kappa[0]).ln() / (nk - 1) as f64;
    for w in l.kappa.windows(2) {
        let step = (w[1] / w[0]).ln();
        assert!((step / dk - 1.0).abs() < 1e-9, "kappa axis {:?}", l.kappa);
    }
    let dp = (ls.p[1] - ls.p[0]) / (np - 1) as f64;
    for w in l.p.windows(2) {
        assert!(((w[1] - w[0]) / dp - 1.0).abs() < 1e-9, "p axis {:?}", l.p);
    }
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
    let (km, pm, _) = l.minimum();
    // the grid cell nearest the fit, in grid steps
    let ik_fit = (r.kappa / ls.kappa[0]).ln() / dk;
    let ip_fit = (r.p - ls.p[0]) / dp;
    let ik_min = (km / ls.kappa[0]).ln() / dk;
    let ip_min = (pm - ls.p[0]) / dp;
    assert!(
        (ik_min - ik_fit).abs() <= 1.0 && (ip_min - ip_fit).abs() <= 1.0,
        "grid minimum ({km:e}, {pm}) vs fit ({:e}, {}): cells ({ik_min:.2}, {ip_min:.2}) vs ({ik_fit:.2}, {ip_fit:.2})",
        r.kappa,
        r.p
    );
}

/// The paper's injection recovered with the secular shift entry (shift_a = "split", LM) on
/// the full span: this tests the flux lock dL/dE = 1/omega end to end.
#[test]
fn the_shift_entry_recovers_the_papers_injection_on_the_full_span() {
    let text = spec_text("paper-drag.toml")
        .replace("entry = \"generator\"", "entry = \"shift\"")
        .replace("shift_a = \"start\"", "shift_a = \"split\"")
        .replace(
            "starts = [[2e-8, 0.5], [5e-8, 1.5], [1e-8, 2.0]]",
            "starts = [[2e-8, 0.5]]",
        );
    let plan = FitPlan::parse(&text, "paper-drag-shift.toml").unwrap();
    let prep = prepare(&plan, &dir(), None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let (dk, dp) = (r.kappa_rel_err.unwrap(), r.p_rel_err.unwrap());
    eprintln!(
        "shift entry: kappa {dk:+e}, p {dp:+e}, residual {:e}",
        r.residual_rms_rad
    );
    assert!(
        dk.abs() < KAPPA_TOL && dp.abs() < P_TOL,
        "kappa {dk:+e}, p {dp:+e}"
    );
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
    assert!(r.converged);
}

/// Tolerances of the shift-entry recovery: about 6x the measured errors (kappa -1.5e-4,
/// p +8.3e-4 with the split shift and LM from (2e-8, 0.5)).
const KAPPA_TOL: f64 = 1e-3;
const P_TOL: f64 = 5e-3;

/// End to end: an optimiser stopped at its limit gives `not-converged` (LM with no
/// iterations, from the data-adapted starts too), and a blind model (one quadrature node:
/// a floor of hundreds of rad against the injection's 3.4 rad RMS) gives `inconclusive`.
#[test]
fn unconverged_fits_and_blind_models_assert_no_verdict() {
    let run = |from: &str, to: &str| {
        let text = spec_text("paper-drag.toml").replace(from, to);
        let plan = FitPlan::parse(&text, "paper-drag-edit.toml").unwrap();
        let prep = prepare(&plan, &dir(), None).unwrap();
        fit_and_audit(&plan, &prep, &|_| {}).unwrap()
    };
    let r = run("lm_iters = 30", "lm_iters = 0");
    assert_eq!(r.verdict, "not-converged", "{:?}", r.reasons);
    assert!(!r.converged && r.starts.iter().all(|s| !s.converged));
    assert!(r.starts.iter().any(|s| s.adapted), "no data-adapted retry");
    let r = run("arm = \"j2-exp\"", "arm = \"j2-exp:nodes=1\"");
    assert_eq!(r.verdict, "inconclusive", "{:?}", r.reasons);
    assert!(r.floor_rms_rad > 10.0, "floor {}", r.floor_rms_rad);
}
