//! Free-function rates (SPEC 5): exact gradients of the fit objective in every rate
//! parameter — the adjoint sweep against forward-mode AD and against central differences —
//! on a short span, and the shipped free-rate specs.

use sinfonia::inference::analysis::prepare::{data_fn, sample};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::config::schema::EntryKind;
use sinfonia::inference::data::history::PhaseHistory;
use sinfonia::inference::model::forward::{law_with, Entry, Forward};
use sinfonia::inference::model::rates::{Chebyshev, LogSpan, Mlp, PowerLaw, Rate};
use sinfonia::inference::solve::optimise::Objective;
use sinfonia::integrators::truth::Truth;
use sinfonia::maps::chain::WindowRule;
use sinfonia::maps::j2::J2;
use sinfonia::physics::system::System;

const T_END: f64 = 250.0;
const KAPPA: f64 = 3e-6;

/// Drag data (kappa 3e-6, p = 1: a strong rate, so a short span carries signal).
fn data() -> PhaseHistory {
    let sys = System::paper();
    let law = law_with(&sys, KAPPA, 1.0, 0.0);
    let truth = Truth::solve(&sys, &law, T_END, 1e-12).unwrap();
    sample(&truth, T_END, 0.25 * sys.t_isco, "test truth").unwrap()
}

fn model(rate: Rate, arm: &str, entry: Entry) -> Forward {
    let sys = System::paper();
    Forward {
        sys,
        arm: sinfonia::maps::vacuum::VacuumArm::J2(J2::from_id(arm, sys.vacuum()).unwrap()),
        rule: WindowRule::Orbits(1.0),
        entry,
        rate,
        t_end: T_END,
        outward: false,
    }
}

const SPAN: LogSpan = LogSpan {
    a_min: 0.55,
    a_max: 1.0,
};

/// Mean square by f64 residuals.
fn ms(fwd: &Forward, th: &[f64], d: &sinfonia::inference::model::forward::DataFn<'_>) -> f64 {
    let r = fwd.residuals::<f64>(Some(th), d).unwrap();
    r.r.iter().map(|x| x * x).sum::<f64>() / r.r.len() as f64
}

fn central_difference(
    fwd: &Forward,
    th: &[f64],
    d: &sinfonia::inference::model::forward::DataFn<'_>,
    step: f64,
) -> Vec<f64> {
    (0..th.len())
        .map(|k| {
            let mut p = th.to_vec();
            p[k] += step;
            let mut m = th.to_vec();
            m[k] -= step;
            (ms(fwd, &p, d) - ms(fwd, &m, d)) / (2.0 * step)
        })
        .collect()
}

fn close(a: &[f64], b: &[f64], rel: f64, what: &str) {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= rel * scale,
            "{what}: component {k}: {x:e} vs {y:e} (scale {scale:e})"
        );
    }
}

#[test]
fn adjoint_gradient_matches_forward_mode_and_finite_differences() {
    let h = data();
    let d = data_fn(&h);
    let cheb = Chebyshev { n: 5, span: SPAN };
    let mut wiggly = cheb.from_power_law(2.5e-6, 0.7);
    wiggly[2] = 0.05;
    wiggly[3] = -0.02;
    wiggly[4] = 0.01;
    let cases: Vec<(Rate, Vec<f64>, &str, Entry)> = vec![
        (
            Rate::PowerLaw,
            PowerLaw::theta(2.5e-6, 0.7).to_vec(),
            "j2-exp1",
            Entry::Shift { average_a: false },
        ),
        (
            Rate::Chebyshev(cheb),
            wiggly.clone(),
            "j2-exp",
            Entry::SplitShift,
        ),
        (
            Rate::Chebyshev(cheb),
            wiggly,
            "j2-exp",
            Entry::Shift { average_a: true },
        ),
    ];
    for (rate, th, arm, entry) in cases {
        let fwd = model(rate, arm, entry);
        let adj = fwd.adjoint_ms_grad(&th, &d).unwrap();
        let obj = Objective::free(&fwd, &d, th.len(), 100.0, false);
        let (ms_f, g_f) = obj.forward_grad(&th).unwrap();
        assert!((adj.ms - ms_f).abs() <= 1e-14 * ms_f, "{ms_f} {}", adj.ms);
        let what = format!("{} {}", rate.kind(), entry.name());
        close(
            &adj.grad,
            &g_f,
            1e-9,
            &format!("{what}: adjoint vs forward"),
        );
        let fd = central_difference(&fwd, &th, &d, 1e-4);
        close(&adj.grad, &fd, 1e-5, &format!("{what}: adjoint vs FD"));
    }
}

#[test]
fn mlp_adjoint_gradient_matches_finite_differences() {
    let h = data();
    let d = data_fn(&h);
    let mlp = Mlp {
        hidden: 4,
        span: SPAN,
    };
    let th = mlp.init(2.5e-6, 0.7, 11, 0.2);
    let fwd = model(Rate::Mlp(mlp), "j2-exp", Entry::SplitShift);
    let adj = fwd.adjoint_ms_grad(&th, &d).unwrap();
    assert_eq!(adj.grad.len(), 14);
    let fd = central_difference(&fwd, &th, &d, 1e-4);
    close(&adj.grad, &fd, 1e-5, "mlp adjoint vs FD");
    // the objective dispatches to the adjoint and agrees
    let obj = Objective::free(&fwd, &d, th.len(), 100.0, true);
    let (m, g) = obj.ms_and_grad(&th);
    assert!((m - adj.ms).abs() <= 1e-15 * m);
    close(&g, &adj.grad, 1e-14, "objective");
}

#[test]
fn shipped_free_rate_specs_parse() {
    for (text, name) in [
        (include_str!("../fits/free-rate.toml"), "free-rate.toml"),
        (
            include_str!("../fits/free-rate-null.toml"),
            "free-rate-null.toml",
        ),
        (
            include_str!("../fits/free-rate-mlp.toml"),
            "free-rate-mlp.toml",
        ),
        (
            include_str!("../fits/free-rate-scan.toml"),
            "free-rate-scan.toml",
        ),
    ] {
        let s = FitPlan::parse(text, name).unwrap();
        assert!(s.rate.is_free(), "{name}");
        assert_eq!(s.spec.model.entry, EntryKind::Shift);
    }
}

/// The chunked forward-mode Jacobian (26 MLP parameters: four passes of 7 directions) is the
/// exact derivative: its `J^T r` is half the adjoint gradient of the sum of squares; and the
/// Jacobian carried through the window linearisations (what LM uses in adjoint mode) is the
/// same matrix (1e-9: two summation orders of 1,518-window sums).
#[test]
fn free_rate_jacobian_matches_the_adjoint() {
    let h = data();
    let d = data_fn(&h);
    let mlp = Mlp {
        hidden: 8,
        span: SPAN,
    };
    let th = mlp.init(2.5e-6, 0.7, 3, 0.2);
    let fwd = model(Rate::Mlp(mlp), "j2-exp", Entry::SplitShift);
    let obj = Objective::free(&fwd, &d, th.len(), 100.0, true);
    let (r, jac) = obj.forward_jacobian(&th).unwrap();
    let n = r.len() as f64;
    let jtr: Vec<f64> = (0..th.len())
        .map(|k| 2.0 * r.iter().zip(&jac).map(|(ri, j)| ri * j[k]).sum::<f64>() / n)
        .collect();
    let adj = fwd.adjoint_ms_grad(&th, &d).unwrap();
    close(&jtr, &adj.grad, 1e-9, "J^T r vs adjoint");
    let (rl, jl) = obj.jacobian(&th).unwrap();
    assert_eq!(rl.len(), r.len());
    let scale = jac.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    for (a, b) in jac.iter().zip(&jl) {
        for (x, y) in a.iter().zip(b) {
            assert!(
                (x - y).abs() <= 1e-9 * scale,
                "linearised {y:e} vs lanes {x:e}"
            );
        }
    }
}

/// Levenberg–Marquardt on free rates (short span, strong drag: the power law is the truth,
/// so every family's best fit sits at the model's floor, the line's residual): Chebyshev-3
/// from a flat start at a third of the amplitude converges there, to no more than 200
/// L-BFGS iterations reach from the same start; the MLP, started exactly as a wrong power
/// law (p = 0.5, output weights zero), converges to within 5% of it by the rate-change test.
#[test]
fn levenberg_marquardt_converges_on_free_rates() {
    use sinfonia::inference::solve::optimise::{
        lbfgs, levenberg_marquardt, levenberg_marquardt_tol,
    };
    let h = data();
    let d = data_fn(&h);
    let line = Chebyshev { n: 2, span: SPAN };
    let lf = model(Rate::Chebyshev(line), "j2-exp", Entry::SplitShift);
    let lo = Objective::free(&lf, &d, 2, 100.0, false);
    let l = levenberg_marquardt(&lo, &line.from_power_law(1e-6, -1.0), 30).unwrap();
    assert!(l.converged, "{}", l.status);
    let cheb = Chebyshev { n: 3, span: SPAN };
    let cf = model(Rate::Chebyshev(cheb), "j2-exp", Entry::SplitShift);
    let co = Objective::free(&cf, &d, 3, 100.0, false);
    let th0 = cheb.from_power_law(1e-6, -1.0);
    let a = levenberg_marquardt(&co, &th0, 40).unwrap();
    let b = lbfgs(&co, &th0, 200).unwrap();
    println!(
        "line rms {:.4e} ({} its); chebyshev-3 from flat: LM {:.4e} in {} its ({}), L-BFGS {:.4e} in {} its",
        l.rms_rad, l.iterations, a.rms_rad, a.iterations, a.status, b.rms_rad, b.iterations
    );
    assert!(a.converged && a.rms_rad <= b.rms_rad * (1.0 + 1e-6));
    assert!(a.rms_rad <= l.rms_rad * (1.0 + 1e-6));
    let mlp = Mlp {
        hidden: 4,
        span: SPAN,
    };
    let mf = model(Rate::Mlp(mlp), "j2-exp", Entry::SplitShift);
    let mut mo = Objective::free(&mf, &d, 14, 100.0, false);
    mo.rate_tol = Some(1e-5);
    let th = mlp.init(KAPPA, 0.5, 7, 0.0);
    let m = levenberg_marquardt_tol(&mo, &th, 60, 1e-12).unwrap();
    println!(
        "mlp-4 from p = 0.5: LM {:.4e} in {} its ({})",
        m.rms_rad, m.iterations, m.status
    );
    assert!(m.converged, "{}", m.status);
    // within 5% of the floor (the over-complete network stops on the flat valley floor, not
    // necessarily at its lowest point: measured 1.024x)
    assert!(
        m.rms_rad <= 1.05 * l.rms_rad,
        "{} vs {}",
        m.rms_rad,
        l.rms_rad
    );
}

/// The MLP's output-weight prior by the evidence, end to end on a shorter span (0.6 t_coal)
/// with known noise (sigma 1e-2 rad, seed 2): the evidence shrinks tau from its start of 3
/// (measured on the full span: 6.7e-3, 0.78 of 8 output weights determined), the fit is in
/// class against the noise, and the 90% band covers most of the injected rate (measured
/// over 20 draws on the full span: 84.9% of the central points).
#[test]
fn mlp_evidence_shrinks_the_output_prior_and_bands_the_rate() {
    use sinfonia::inference::analysis::instrument::fit_and_audit;
    use sinfonia::inference::analysis::prepare::prepare;
    let text = std::fs::read_to_string("fits/free-rate-mlp.toml")
        .unwrap()
        .replace("frac = 0.9", "frac = 0.6");
    let text = format!("{text}\n[noise]\nsigma = 1e-2\nseed = 2\n");
    let plan = FitPlan::parse(&text, "free-rate-mlp.toml").unwrap();
    let prep = prepare(&plan, std::path::Path::new("."), None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let f = r.free_rate.as_ref().unwrap();
    let e = f.evidence.as_ref().expect("weight_prior = \"evidence\"");
    eprintln!(
        "tau {:?}, gamma {:.3}, verdict {}, central err {:?}, covers {:?}",
        e.tau_history, e.gamma, r.verdict, f.max_abs_ratio_err_inner, f.band.covers_injection_inner
    );
    assert_eq!(e.tau_history[0], 3.0);
    assert!(e.tau < 0.3, "tau {}", e.tau);
    assert!(e.gamma < e.n_output as f64, "gamma {}", e.gamma);
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
    assert!(f.max_abs_ratio_err_inner.unwrap() < 0.05);
    assert!(f.band.covers_injection_inner.unwrap() >= 0.5);
}

/// Levenberg–Marquardt's failure at its start names the cause: the bounds the start lies
/// outside, or the forward model's own error (a drag of kappa = 1 throws the chain off any
/// orbit within its first windows).
#[test]
fn levenberg_marquardt_names_why_its_start_fails() {
    use sinfonia::inference::solve::optimise::levenberg_marquardt;
    let h = data();
    let d = data_fn(&h);
    let fwd = model(Rate::PowerLaw, "j2-exp", Entry::Generator);
    let obj = Objective::new(&fwd, &d, [1e-14, 1e-4], [-60.0, 60.0]);
    let e = levenberg_marquardt(&obj, &PowerLaw::theta(1e-2, 1.0), 3)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("fails at the start") && e.contains("outside the bounds"),
        "{e}"
    );
    let wide = Objective::new(&fwd, &d, [1e-14, 10.0], [-60.0, 60.0]);
    let e = levenberg_marquardt(&wide, &PowerLaw::theta(1.0, 1.0), 3)
        .unwrap_err()
        .to_string();
    let model_error = fwd
        .residuals::<f64>(Some(&PowerLaw::theta(1.0, 1.0)), &d)
        .unwrap_err()
        .to_string();
    // the Jacobian's dual-number run fails where the f64 run does, its residual's last bits
    // aside: compare the error's kind, before its figures
    let kind = model_error.split('(').next().unwrap().trim();
    // the model's error says where (the window's start) and why (the state it solved from
    // is unbound), not only that a Kepler solve failed
    assert!(
        model_error.contains("at t = ") && model_error.contains("unbound"),
        "{model_error}"
    );
    assert!(
        e.contains("fails at the start") && e.contains(kind) && !e.contains("bounds"),
        "{e}\nmodel: {model_error}"
    );
}

/// A disc edge (SPEC 7: the paper's drag outside r_edge = 0.75, smoothed over w = 0.02,
/// nothing inside) is out of class for a power law but a free rate finds it: the Chebyshev
/// rate (6 coefficients) of `fits/free-rate.toml` on that injection puts its half-step
/// (|Edot| at half the outer drag's) at a = 0.7504 against the injection's 0.7500 (measured):
/// within w / 4 here. The table carries the environment's own circular-orbit rate as the
/// injected one (it read 0 before), and the verdict is out-of-class (the local exponent runs
/// to p_eff ~ -2,300 across the step).
#[test]
fn a_free_rate_finds_a_disc_edge() {
    let spec = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/free-rate.toml"),
    )
    .unwrap()
    .replace("name = \"free-rate\"", "name = \"edge-free\"")
    .replace(
        "kappa = 3e-8\np = 1.0\n",
        "kappa = 0.0\np = 1.0\nforce = { kind = \"edge\", r_edge = 0.75, w = 0.02, inner = { kind = \"drag\", kappa = 3e-8, p = 1.0 } }\n",
    )
    .replace("coefficients = 4", "coefficients = 6");
    assert!(spec.contains("edge") && spec.contains("coefficients = 6"));
    let d = std::env::temp_dir().join(format!("sinfonia-edge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("e.toml"), spec).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_sinfonia"))
        .arg("fit")
        .arg(d.join("e.toml"))
        .arg("--json")
        .arg(d.join("e.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("e.json")).unwrap()).unwrap();
    assert_eq!(j["verdict"], "out-of-class", "{}", j["reasons"]);
    let rows = j["free_rate"]["table"].as_array().unwrap();
    // |Edot| / (3e-8 a^-2) crosses 1/2: recovered and injected
    let half = |key: &str| -> f64 {
        let f = |r: &serde_json::Value| {
            let a = r["a"].as_f64().unwrap();
            (r[key].as_f64().unwrap().abs() / (3e-8 * a.powi(-2)), a)
        };
        rows.windows(2)
            .find_map(|w| {
                let ((x0, a0), (x1, a1)) = (f(&w[0]), f(&w[1]));
                (x0 < 0.5 && x1 >= 0.5).then(|| a0 + (0.5 - x0) * (a1 - a0) / (x1 - x0))
            })
            .unwrap_or_else(|| panic!("{key} never reaches half the outer drag"))
    };
    let (rec, inj) = (half("edot"), half("edot_injected"));
    assert!(
        (inj - 0.75).abs() < 1e-3,
        "the injection's own half-step {inj}"
    );
    assert!(
        (rec - inj).abs() < 0.005,
        "recovered half-step {rec} vs {inj}"
    );
    std::fs::remove_dir_all(&d).ok();
}
