//! The detectability forecast (`sinfonia forecast`, src/inference/analysis/forecast.rs) on a short
//! span: its scaling with sigma, the agreement of its two routes, the linear regime, and the
//! command line's refusals. Runs in seconds in release.

use sinfonia::inference::analysis::forecast::{forecast, lr_threshold, ZS};
use sinfonia::inference::config::plan::FitPlan;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

/// The paper's system over its first 5% of t_coal (4,232 samples) with a drag of 3e-7 (ten
/// times the paper's): linear enough (measured: Delta chi^2 ratio 103.4 against 10x less;
/// at 1e-6 it is 112, at 1e-5 240, the drag's own dephasing feeding back on the orbit), and
/// far above the forward model's own error over so short a span.
const SHORT: &str = r#"
name = "forecast-short"

[system]
nu = 0.25
r0 = 100.0
frac = 0.05

[data]
source = "truth"
kappa = 3e-7
p = 1.0
rtol = 1e-13
dt_isco = 1.0

[noise]
sigma = 1e-2
seed = 1

[vacuum]
free = ["phi0", "time_scale", "eps"]
time_scale_bounds = [0.99, 1.01]

[model]
arm = "j2-exp"
window = "orbit"
rate = "power-law"
entry = "generator"

[fit]
method = "lm"
starts = [[1e-7, 0.5]]
kappa_bounds = [1e-14, 1e-2]
p_bounds = [-60.0, 60.0]
lm_iters = 60

[audit]
p_physical = [-2.0, 6.0]
detect_sigma = 5.0
chi2_sigma = 5.0
"#;

#[test]
fn forecast_scales_and_its_two_routes_agree() {
    let plan = FitPlan::parse(SHORT, "forecast-short (inline)").unwrap();
    let sigmas = [1e-4, 1e-3, 1e-2, 1e-1];
    let f = forecast(&plan, Path::new("."), &sigmas, &|_| {}).unwrap();
    eprintln!(
        "short forecast: {} samples, Delta chi^2(ref, 1) = {:.4e}, ratio {:.3}, sigma_kappa(p fixed, 1) = {:.4e}, (p free) {:.4e}, notes {:?}",
        f.samples,
        f.asimov_ref.delta_chi2,
        f.linearity_ratio,
        f.sigma_kappa_unit_p_fixed,
        f.sigma_kappa_unit_p_free,
        f.notes
    );
    assert_eq!(f.rows.len(), sigmas.len());
    assert!(f.asimov_ref.drag_converged && f.asimov_ref.vacuum_converged);
    // (i) kappa_min is linear in sigma (exact by construction: F ~ 1/sigma^2, Delta chi^2 ~
    // 1/sigma^2)
    let r0 = &f.rows[0];
    for r in &f.rows {
        let s = r.sigma_rad / r0.sigma_rad;
        for k in 0..ZS.len() {
            for (a, b) in [
                (r.kappa_min_fisher[k], r0.kappa_min_fisher[k]),
                (r.kappa_min_lr[k], r0.kappa_min_lr[k]),
            ] {
                assert!((a / (b * s) - 1.0).abs() < 1e-12, "{a} vs {b} x {s}");
            }
        }
        assert!((r.sigma_kappa_p_free / (r0.sigma_kappa_p_free * s) - 1.0).abs() < 1e-12);
    }
    // (ii) LR against Fisher (p fixed) at 5 sigma: in the linear regime, with the vacuum
    // re-fitted in both, Delta chi^2 = (kappa / sigma_kappa(p fixed))^2 (p's direction is
    // second order in kappa at the injection, the drag fit reaches the data's own floor), so
    // the two routes differ only by their thresholds: chi^2_1's Z^2 = 25 against chi^2_2's
    // -2 ln erfc(5 / sqrt 2) = 28.7, a factor sqrt(28.7 / 25) = 1.07 in kappa, plus the
    // forward model's own error, which the fits see and the Fisher matrix does not.
    let k5 = ZS.iter().position(|&z| z == 5.0).unwrap();
    for r in &f.rows {
        let q = r.kappa_min_lr[k5] / r.kappa_min_fisher[k5];
        assert!(q > 0.5 && q < 2.0, "LR / Fisher at 5 sigma = {q}");
    }
    let expect = (lr_threshold(5.0) / 25.0).sqrt();
    eprintln!(
        "LR / Fisher at 5 sigma: {:.4} (thresholds alone: {expect:.4})",
        f.rows[0].kappa_min_lr[k5] / f.rows[0].kappa_min_fisher[k5]
    );
    // the thresholds' ratio: -2 ln erfc(5 / sqrt 2) = 28.743702426857556 (Python's
    // math.erfc) against 25; the two routes agree to it up to the forward model's own error
    // (measured: 1.0717 against 1.0723; bound 2%)
    assert!((expect - (28.743702426857556f64 / 25.0).sqrt()).abs() < 1e-6);
    assert!((f.delta_chi2_threshold_lr[k5] - 28.743702426857556).abs() < 1e-5);
    assert!((f.delta_chi2_threshold_fisher[k5] - 25.0).abs() < 1e-12);
    let q = f.rows[0].kappa_min_lr[k5] / f.rows[0].kappa_min_fisher[k5];
    assert!(
        (q / expect - 1.0).abs() < 0.02,
        "LR / Fisher {q} vs {expect}"
    );
    // every row is the unit forecast scaled: sigma_kappa(p fixed) sigma Z, and
    // Delta chi^2(kappa_ref, sigma) = Delta chi^2(kappa_ref, 1) / sigma_orbital^2
    for r in &f.rows {
        let so = r.sigma_orbital_rad;
        assert!(
            (r.kappa_min_fisher[k5] / (5.0 * f.sigma_kappa_unit_p_fixed * so) - 1.0).abs() < 1e-12
        );
        assert!((r.delta_chi2_ref * so * so / f.asimov_ref.delta_chi2 - 1.0).abs() < 1e-12);
    }
    // (iii) the linear regime: Delta chi^2 at kappa_ref over that at kappa_ref / 10
    assert!(
        (f.linearity_ratio / 100.0 - 1.0).abs() < 0.1,
        "linearity ratio {}",
        f.linearity_ratio
    );
    // p free can only widen kappa's error
    assert!(f.sigma_kappa_unit_p_free >= f.sigma_kappa_unit_p_fixed * (1.0 - 1e-9));
}

fn run(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(BIN)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run sinfonia");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    (o.status.code(), err)
}

/// (iv) A noiseless spec (no [noise], vacuum fixed) is refused with what to add; sigma must
/// be finite and > 0.
#[test]
fn forecast_cli_refuses_bad_inputs() {
    let (code, err) = run(&["forecast", "fits/paper-drag.toml"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("likelihood-mode") && err.contains("[noise]") && err.contains("[vacuum]"),
        "{err}"
    );
    for bad in ["0", "-1e-2", "1e-2,0", "inf", "NaN"] {
        let flag = format!("--sigma={bad}");
        let (code, err) = run(&["forecast", "fits/paper-drag-noise.toml", &flag]);
        assert_ne!(code, Some(0), "--sigma {bad}: {err}");
        assert!(err.contains("--sigma"), "--sigma {bad}: {err}");
    }
    let (code, err) = run(&["forecast", "fits/paper-drag-noise.toml", "--sigma", "abc"]);
    assert_eq!(code, Some(2), "{err}");
}
