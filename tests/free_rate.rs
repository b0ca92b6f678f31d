//! Free-function rates (SPEC 5): exact gradients of the fit objective in every rate
//! parameter — the adjoint sweep against forward-mode AD and against central differences —
//! on a short span, and the shipped free-rate specs.

use sinfonia::inference::forward::{law_with, Entry, Forward};
use sinfonia::inference::history::PhaseHistory;
use sinfonia::inference::instrument::{data_fn, sample};
use sinfonia::inference::optimise::Objective;
use sinfonia::inference::rates::{Chebyshev, LogSpan, Mlp, PowerLaw, Rate};
use sinfonia::inference::spec::{EntryKind, FitPlan};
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
    }
}

const SPAN: LogSpan = LogSpan {
    a_min: 0.55,
    a_max: 1.0,
};

/// Mean square by f64 residuals.
fn ms(fwd: &Forward, th: &[f64], d: &sinfonia::inference::forward::DataFn<'_>) -> f64 {
    let r = fwd.residuals::<f64>(Some(th), d).unwrap();
    r.r.iter().map(|x| x * x).sum::<f64>() / r.r.len() as f64
}

fn central_difference(
    fwd: &Forward,
    th: &[f64],
    d: &sinfonia::inference::forward::DataFn<'_>,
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
    ] {
        let s = FitPlan::parse(text, name).unwrap();
        assert!(s.rate.is_free(), "{name}");
        assert_eq!(s.spec.model.entry, EntryKind::Shift);
    }
}
