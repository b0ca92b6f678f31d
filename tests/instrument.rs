//! The instrument end to end on the shipped specs (SPEC 5, issue 4's figures), full span.
//! Tolerances: the targets (kappa within 0.1% and p within 2% for the default
//! forward model; the paper's vacuum null kappa / 3e-8 <= 2e-10) and the verdicts.

use sinfonia::inference::analysis::instrument::fit_and_audit;
use sinfonia::inference::analysis::prepare::prepare;
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::model::rates::PAPER_KAPPA;
use sinfonia::inference::report::fit::FitReport;
use std::path::Path;

fn fit(spec: &str) -> FitReport {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fits")
        .join(spec);
    let plan = FitPlan::read(&path).unwrap();
    let prep = prepare(&plan, &fits_dir(), None).unwrap();
    fit_and_audit(&plan, &prep, &|_| {}).unwrap()
}

#[test]
fn the_papers_injection_is_recovered_by_the_default_model() {
    let r = fit("paper-drag.toml");
    let (dk, dp) = (r.kappa_rel_err.unwrap(), r.p_rel_err.unwrap());
    assert!(
        dk.abs() < 1e-3 && dp.abs() < 2e-2,
        "kappa {dk:+e}, p {dp:+e}"
    );
    assert_eq!(r.verdict, "in-class", "{:?}", r.reasons);
    // the in-class fit sits below its own forward-model floor (paper: ~10x)
    assert!(
        r.residual_rms_rad < r.floor_rms_rad,
        "{} vs {}",
        r.residual_rms_rad,
        r.floor_rms_rad
    );
    assert_eq!(r.failed_evaluations, 0);
}

#[test]
fn the_vacuum_gives_a_clean_null() {
    let r = fit("vacuum-null.toml");
    assert_eq!(r.verdict, "null", "{:?}", r.reasons);
    assert!(
        r.kappa / PAPER_KAPPA <= 2e-10,
        "kappa / 3e-8 = {:e}",
        r.kappa / PAPER_KAPPA
    );
}

#[test]
fn a_radial_force_is_exposed_as_out_of_class() {
    let r = fit("out-of-class.toml");
    assert_eq!(r.verdict, "out-of-class", "{:?}", r.reasons);
    // both audits fire: unphysical parameters and a residual far above the floor
    assert!(!r.physical, "p = {}", r.p);
    assert!(r.ratio > 10.0, "ratio {}", r.ratio);
}

/// The shipped specs' folder.
fn fits_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fits")
}

/// The paper's spec over 0.1 t_coal with `method` and 20 Nelder–Mead iterations, plus `edits`.
fn short_paper_drag(method: &str, edits: &[(&str, &str)]) -> FitPlan {
    let path = fits_dir().join("paper-drag.toml");
    let mut text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("frac = 0.9", "frac = 0.1")
        .replace("method = \"lm\"", &format!("method = \"{method}\""))
        .replace("nm_iters = 150", "nm_iters = 20");
    for (from, to) in edits {
        text = text.replace(from, to);
    }
    FitPlan::parse(&text, "short.toml").unwrap()
}

/// Same inputs, same bits, whatever the thread count: the landscape and a multi-start fit
/// under rayon pools of 1 and 2 threads (short span).
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let plan = short_paper_drag("nelder-mead", &[]);
    let prep = prepare(&plan, &fits_dir(), None).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let l = sinfonia::inference::analysis::landscape::landscape(
                &prep.forward,
                &prep.data,
                [2e-8, 4e-8],
                [0.5, 1.5],
                [3, 3],
                &|| {},
            );
            let r = fit_and_audit(&plan, &prep, &|_| {}).unwrap();
            let starts: Vec<(u64, u64)> = r
                .starts
                .iter()
                .map(|s| (s.kappa.to_bits(), s.p.to_bits()))
                .collect();
            (l.to_csv(), r.kappa.to_bits(), r.p.to_bits(), starts)
        })
    };
    assert_eq!(run(1), run(2));
}

/// Each start counts its own evaluations: the counts add up to the totals and are the same
/// under rayon pools of 1 and 2 threads (three Nelder–Mead starts, then an L-BFGS polish,
/// short span).
#[test]
fn per_start_evaluation_counts_add_up_and_do_not_depend_on_the_thread_count() {
    let plan = short_paper_drag(
        "nelder-mead+lbfgs",
        &[("lbfgs_iters = 40", "lbfgs_iters = 3")],
    );
    assert_eq!(plan.starts.len(), 3);
    let prep = prepare(&plan, &fits_dir(), None).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let r = pool.install(|| fit_and_audit(&plan, &prep, &|_| {}).unwrap());
        let per_run: Vec<u64> = r
            .starts
            .iter()
            .chain(r.polish.as_ref())
            .map(|s| s.evaluations)
            .collect();
        assert_eq!(
            per_run.iter().sum::<u64>(),
            r.evaluations + r.gradient_evaluations,
            "{threads} threads: {per_run:?} vs {} + {}",
            r.evaluations,
            r.gradient_evaluations
        );
        assert!(per_run.iter().all(|&n| n > 0), "{per_run:?}");
        (per_run, r.evaluations, r.gradient_evaluations)
    };
    assert_eq!(run(1), run(2));
}
