//! The forward model's error budget (issue 30, model::budget) against what it predicts:
//! the offset of a fit of the arm to **noiseless** exact data is the model's own bias, so
//! the budget's linear-response shift at the estimate must equal that offset in units of
//! the Fisher errors, and its fitted chi^2 the chi^2 the fit ends at. Both are independent of
//! the budget's arithmetic: a fit (LM over the arm's chain) against the budget's one DOP853
//! solve and one linear solve. The paper's system and injection over its full span (0.9
//! t_coal, one sample per T_isco, 76,144 samples): j2-exp@orbit with the vacuum pinned (sigma
//! 1e-2, a shift of -3.6 sigma in kappa: the biased campaign of the issue) and with the
//! vacuum free (sigma 1e-3: -2.4 sigma in the time scale). Each case: ~1-4 s; the auto
//! arm's cases ~5-10 s.

use sinfonia::inference::analysis::instrument::fit_and_audit;
use sinfonia::inference::analysis::noisy;
use sinfonia::inference::analysis::prepare::{prepare, sample};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::model::forward::law_with;
use sinfonia::integrators::truth::Truth;
use std::path::Path;

/// The shipped paper-drag-noise spec with its noise sigma replaced and, if `pinned`, the
/// vacuum fixed at the system's values (no [vacuum] tables).
fn spec(sigma: &str, pinned: bool) -> FitPlan {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let mut text = std::fs::read_to_string(dir.join("paper-drag-noise.toml")).unwrap();
    text = text.replace(
        "sigma = 1e-2\nseed = 1",
        &format!("sigma = {sigma}\nseed = 1"),
    );
    if pinned {
        let a = text.find("[vacuum]").unwrap();
        let b = text.find("[model]").unwrap();
        text.replace_range(a..b, "");
    }
    FitPlan::parse(&text, "budget test spec").unwrap()
}

/// Fit the spec's arm to noiseless truth samples of the injection (kappa 3e-8, p 1) and
/// compare each free parameter's offset (in its Fisher error) with the budget's shift.
/// Returns the budget's worst shift.
fn offset_is_predicted(plan: &FitPlan, truth_values: &[(&str, f64)], tol_rel: f64) -> f64 {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let prep = prepare(plan, &dir, None).unwrap();
    let sys = prep.sys;
    let truth = Truth::solve(&sys, &law_with(&sys, 3e-8, 1.0, 0.0), plan.t_end, 1e-13).unwrap();
    let h = sample(&truth, plan.t_end, sys.t_isco, "noiseless truth").unwrap();
    let lp = plan.likelihood.as_ref().unwrap();
    let data = noisy::samples(&h, lp, plan.t_end).unwrap();
    let o = noisy::fit_on(plan, &prep, lp, &data, &|_| {}).unwrap();
    assert!(o.converged);
    let l = &o.report;
    let b = l.model_budget.as_ref().expect("a budget");
    assert!(b.reference_ok(), "{b:?}");
    for &(name, v) in truth_values {
        let measured = (l.params[name] - v) / l.errors[name];
        let predicted = b.bias_sigma[name];
        // linear response against the fit's nonlinear optimum, and the fit's own stop rule
        // (steps under 1e-2 of an error): tol_rel of the shift plus 0.01 sigma (measured:
        // 7e-4 sigma at most, kappa pinned)
        assert!(
            (measured - predicted).abs() < tol_rel * predicted.abs() + 0.01,
            "{name}: the noiseless fit is off by {measured:+.4} sigma, the budget predicts {predicted:+.4}"
        );
    }
    // the chi^2 the noiseless fit ends at is what the parameters leave of the model error
    // (measured: 1.1316 vs 1.1318 pinned, 28.0184 vs 28.0183 free)
    let ended = l.chi2;
    assert!(
        (ended - b.model_error_chi2_fitted).abs() < 0.01 * b.model_error_chi2_fitted + 1e-3,
        "noiseless fit chi^2 {ended}, budget {}",
        b.model_error_chi2_fitted
    );
    assert!(b.model_error_chi2 > b.model_error_chi2_fitted);
    b.worst_bias_sigma
}

/// Vacuum pinned, sigma 1e-2: the biased campaign (kappa pulls averaging -3.57).
/// Measured: kappa -3.6166 (fit) vs -3.6159 (budget); p +1.6884 vs +1.6886.
#[test]
fn the_budget_predicts_the_pinned_vacuums_bias() {
    let plan = spec("1e-2", true);
    let worst = offset_is_predicted(&plan, &[("kappa", 3e-8), ("p", 1.0)], 0.01);
    assert!(worst < -3.0, "worst shift {worst}");
}

/// Vacuum free (with the spec's priors), sigma 1e-3: the time scale absorbs most of the
/// model error and shifts by -2.4404 sigma (fit and budget alike), kappa by +0.715.
#[test]
fn the_budget_predicts_the_free_vacuums_bias() {
    let plan = spec("1e-3", false);
    let values = [
        ("kappa", 3e-8),
        ("p", 1.0),
        ("phi0", 0.0),
        ("time_scale", 1.0),
        ("eps", plan.sys.eps),
    ];
    let worst = offset_is_predicted(&plan, &values, 0.01);
    assert!(worst.abs() > 1.0, "worst shift {worst}");
}

/// Through the whole fit on noisy data: the pinned vacuum at sigma 1e-2 is model-limited
/// (the reason names kappa and its shift, and what the fit alone would have said); the
/// shipped spec (vacuum free, sigma 1e-2: shifts under 0.25 sigma) stays in-class with its
/// budget in the report.
#[test]
fn a_model_limited_fit_says_so() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let plan = spec("1e-2", true);
    let prep = prepare(&plan, &dir, None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    assert_eq!(r.verdict, "model-limited", "{:?}", r.reasons);
    let why = r.reasons.join(" | ");
    assert!(why.contains("shifts kappa by -3.6"), "{why}");
    assert!(why.contains("would read in-class"), "{why}");
    let plan = FitPlan::read(&dir.join("paper-drag-noise.toml")).unwrap();
    let prep = prepare(&plan, &dir, None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
    let b = r
        .likelihood
        .as_ref()
        .unwrap()
        .model_budget
        .as_ref()
        .unwrap();
    assert!(!b.limited && b.worst_bias_sigma.abs() < 0.3, "{b:?}");
}

/// `model.arm = "auto"` on the pinned vacuum at sigma 1e-2: the ladder's rungs at the pilot
/// estimate are budgeted coarsest first, every rung before the chosen one misses the 0.1
/// sigma target, the chosen one meets it, and the final fit (its own budget at its own
/// estimate) is in-class with its window in the report. Measured: the ladder's cheapest
/// rung, j2c@orbit (J2 with its defect fitted in ln a, issue 31.3), shifts kappa by +0.034
/// sigma and is chosen at once (before it: j2-exp at one orbit -3.62, half -0.23, a quarter
/// +0.10, an eighth +0.04 sigma, the eighth chosen).
#[test]
fn the_auto_arm_takes_the_cheapest_rung_that_meets_its_target() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let mut text = std::fs::read_to_string(dir.join("paper-drag-noise.toml"))
        .unwrap()
        .replace("arm = \"j2-exp\"", "arm = \"auto\"");
    let a = text.find("[vacuum]").unwrap();
    let b = text.find("[model]").unwrap();
    text.replace_range(a..b, "");
    let plan = FitPlan::parse(&text, "auto").unwrap();
    assert!(plan.auto_arm);
    let prep = prepare(&plan, &dir, None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let l = r.likelihood.as_ref().unwrap();
    let c = l.arm_choice.as_ref().expect("the auto arm's choice");
    let (last, before) = c.rungs.split_last().unwrap();
    for rung in before {
        let b = rung.budget.as_ref().unwrap();
        assert!(
            b.worst_bias_sigma.abs() >= c.target_bias_sigma || b.model_error_chi2_fitted >= 1.0,
            "{} passes but was not chosen: {b:?}",
            rung.id
        );
    }
    let lb = last.budget.as_ref().unwrap();
    assert!(lb.worst_bias_sigma.abs() < c.target_bias_sigma, "{lb:?}");
    assert_eq!(c.chosen, last.id);
    assert_eq!(r.window, last.window);
    assert_eq!(
        (c.rungs.len(), c.chosen.as_str()),
        (1, "j2c@orbit"),
        "the cheapest rung meets the target here: {:?}",
        c.rungs
    );
    let fb = l.model_budget.as_ref().unwrap();
    assert!(fb.worst_bias_sigma.abs() < 0.15 && !fb.limited, "{fb:?}");
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
}

/// `arm = "auto"` needs the likelihood mode, the generator entry and the power law; each
/// refusal names the field.
#[test]
fn the_auto_arm_is_refused_where_it_cannot_choose() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let noisy = std::fs::read_to_string(dir.join("paper-drag-noise.toml"))
        .unwrap()
        .replace("arm = \"j2-exp\"", "arm = \"auto\"");
    let shift = noisy.replace("entry = \"generator\"", "entry = \"shift\"");
    let e = FitPlan::parse(&shift, "t").unwrap_err().to_string();
    assert!(e.contains("model.entry") && e.contains("auto"), "{e}");
    let plain = std::fs::read_to_string(dir.join("paper-drag.toml"))
        .unwrap()
        .replace("arm = \"j2-exp\"", "arm = \"auto\"");
    assert!(plain.contains("arm = \"auto\""));
    let e = FitPlan::parse(&plain, "t").unwrap_err().to_string();
    assert!(e.contains("model.arm") && e.contains("likelihood"), "{e}");
}

/// At sigma 1e-3 with the vacuum pinned the cheapest rung misses the target and the walk goes
/// on, in the shipped ladder's cost order: j2c@orbit shifts kappa by +0.34 sigma (its drag
/// response, 1.3e-5 rad over the span, is what this noise resolves), j2c@0.5orbit by +0.012
/// (at the injection; before issue 31.3 no J2 window reached it: -36.2, -2.29, +1.01, +0.38
/// sigma from one orbit of j2-exp to an eighth, and the learned map was chosen). The first
/// that meets the target is chosen and the fit uses it (the report names it; its own budget
/// is under the target; the verdict is in-class).
#[test]
fn the_auto_arm_leaves_the_j2_windows_at_sigma_1e_3() {
    use sinfonia::inference::config::ladder::Ladder;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let mut text = std::fs::read_to_string(dir.join("paper-drag-noise.toml"))
        .unwrap()
        .replace("arm = \"j2-exp\"", "arm = \"auto\"")
        .replace("sigma = 1e-2\nseed = 1", "sigma = 1e-3\nseed = 1");
    let a = text.find("[vacuum]").unwrap();
    let b = text.find("[model]").unwrap();
    text.replace_range(a..b, "");
    let plan = FitPlan::parse(&text, "auto-accurate").unwrap();
    let prep = prepare(&plan, &dir, None).unwrap();
    let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
    let l = r.likelihood.as_ref().unwrap();
    let c = l.arm_choice.as_ref().unwrap();
    let ladder = Ladder::shipped().unwrap();
    let order: Vec<String> = ladder.rungs.iter().map(|r| r.model.id()).collect();
    let tried: Vec<&String> = c.rungs.iter().map(|r| &r.id).collect();
    assert_eq!(
        tried,
        order[..tried.len()].iter().collect::<Vec<_>>(),
        "the rungs are tried in the ladder's order"
    );
    let (last, before) = c.rungs.split_last().unwrap();
    for rung in before {
        let w = rung.budget.as_ref().unwrap().worst_bias_sigma;
        assert!(w.abs() >= c.target_bias_sigma, "{} {w}", rung.id);
    }
    assert_eq!(c.rungs[0].id, "j2c@orbit");
    assert!(
        c.rungs.len() >= 2,
        "the cheapest rung passed: {:?}",
        c.rungs
    );
    assert_eq!(c.chosen, "j2c@0.5orbit", "{:?}", c.rungs);
    assert_eq!(c.chosen, last.id);
    let lb = last.budget.as_ref().unwrap();
    assert!(lb.worst_bias_sigma.abs() < c.target_bias_sigma, "{lb:?}");
    if last.window == "direct" {
        assert_eq!((r.arm.as_str(), r.entry.as_str()), ("dop853", "direct"));
    } else {
        assert_eq!(format!("{}@{}", r.arm, r.window), c.chosen);
        assert_eq!(r.entry, "generator");
    }
    let fb = l.model_budget.as_ref().unwrap();
    assert!(fb.worst_bias_sigma.abs() < c.target_bias_sigma, "{fb:?}");
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
}

/// The shipped noisy specs with their arm line removed (an unset arm in a likelihood spec is
/// the auto arm) keep their verdicts: the vacuum null stays `null` and the radial force the
/// time scale absorbs stays `out-of-class` (measured: both on j2-exp@0.5orbit; the null's
/// drag at 2.06 sigma, the out-of-class time scale pulled +10.0 prior sigma).
#[test]
fn the_shipped_noisy_specs_keep_their_verdicts_under_the_auto_arm() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    for (name, verdict) in [
        ("vacuum-null-noise.toml", "null"),
        ("out-of-class-noise.toml", "out-of-class"),
    ] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        assert!(text.contains("arm = \"j2-exp\"\n"), "{name}");
        let text = text.replace("arm = \"j2-exp\"\n", "");
        let plan = FitPlan::parse(&text, name).unwrap();
        assert!(
            plan.auto_arm,
            "{name}: an unset arm is auto in a likelihood spec"
        );
        let prep = prepare(&plan, &dir, None).unwrap();
        let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
        let l = r.likelihood.as_ref().unwrap();
        assert!(l.arm_choice.is_some(), "{name}");
        assert_eq!(r.verdict, verdict, "{name}: {:?}", r.reasons);
    }
    // a spec without a likelihood keeps the J2 map
    let plain = std::fs::read_to_string(dir.join("paper-drag.toml"))
        .unwrap()
        .replace("arm = \"j2-exp\"\n", "");
    let plan = FitPlan::parse(&plain, "paper-drag.toml").unwrap();
    assert!(!plan.auto_arm);
    assert_eq!(plan.arm_label(), "j2-exp");
}
