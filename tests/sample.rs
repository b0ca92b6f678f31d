//! `sinfonia sample` end to end on a short span (tests/fixtures/sample-short.toml: 300
//! ensemble steps, a few seconds), its refusals, and the priors' spec checks.

use sinfonia::inference::config::plan::FitPlan;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sample-short.toml")
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sinfonia-sample-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// kappa's and p's posterior medians in a sample report within 4 of their Fisher errors of
/// the short fixture's injection (3e-6, 1).
fn medians_hold_the_injection(rep: &serde_json::Value) {
    for (k, inj) in [(0, 3e-6), (1, 1.0)] {
        let p = &rep["params"][k];
        let (med, fe) = (
            p["median"].as_f64().unwrap(),
            p["fisher_err"].as_f64().unwrap(),
        );
        assert!(
            (med - inj).abs() < 4.0 * fe,
            "{}: median {med} vs {inj} (Fisher {fe})",
            p["name"]
        );
    }
}

/// The ensemble posterior of the short injection: the files, bilby's layout, and a
/// posterior that holds the injection. Tolerances: kappa's median within 4 of its Fisher
/// errors of 3e-6 (a 300-step chain is short: its median wanders by ~1/sqrt(ESS ~ 50) of a
/// sigma beyond the data's own scatter, which is 1 sigma), p likewise about 1.
#[test]
fn the_ensemble_posterior_holds_the_injection() {
    let d = tmp("ens");
    let out = d.join("out");
    let o = Command::new(BIN)
        .args(["sample", "--sampler", "ensemble"])
        .arg(fixture())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "sample-short_result.json",
        "sample-short-posterior.csv",
        "sample-short-corner.png",
        "sample-short-sample.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("sample-short_result.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(j["label"], "sample-short");
    let post = &j["posterior"]["content"];
    for k in [
        "kappa",
        "p",
        "phi0",
        "time_scale",
        "eps",
        "log_likelihood",
        "log_prior",
    ] {
        assert!(post[k].is_array(), "posterior column {k} missing");
    }
    assert_eq!(j["injection_parameters"]["kappa"], 3e-6);
    // the vacuum the data were made with is marked too (the corner plot's truth lines): the
    // system's own phase offset, clock and eps (nu r0^-5/2 = 0.25e-5 for nu = 1/4, r0 = 100)
    assert_eq!(j["injection_parameters"]["phi0"], 0.0);
    assert_eq!(j["injection_parameters"]["time_scale"], 1.0);
    let eps = j["injection_parameters"]["eps"].as_f64().unwrap();
    assert!((eps / 2.5e-6 - 1.0).abs() < 1e-12, "eps {eps}");
    assert!(
        j["log_bayes_factor"].as_f64().unwrap() > 10.0,
        "{}",
        j["log_bayes_factor"]
    );
    let rep: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("sample-short-sample.json")).unwrap(),
    )
    .unwrap();
    medians_hold_the_injection(&rep);
    let e = &rep["ensemble"];
    assert_eq!(e["steps"], 300);
    assert!(e["acceptance"].as_f64().unwrap() > 0.2 && e["acceptance"].as_f64().unwrap() < 0.8);
    // 300 steps are far from 50 tau: the report says so
    assert_eq!(e["converged"], false);
    assert!(stdout.contains("NOT converged"), "{stdout}");
    assert!(rep["warnings"][0]
        .as_str()
        .unwrap()
        .contains("autocorrelation times"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn sampling_refuses_what_it_cannot_do() {
    let d = tmp("refuse");
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/paper-drag.toml");
    let o = Command::new(BIN)
        .args(["sample"])
        .arg(&paper)
        .arg("--out")
        .arg(d.join("o"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("[noise]"), "{e}");
    assert!(!d.join("o").exists(), "a refused run left its directory");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn priors_are_checked() {
    let base = std::fs::read_to_string(fixture()).unwrap();
    for (from, to, want) in [
        (
            "dist = \"log-uniform\", min = 1e-9",
            "dist = \"log-uniform\", min = 0.0",
            "prior.kappa",
        ),
        (
            "dist = \"uniform\", min = -2.0, max = 6.0",
            "dist = \"uniform\", min = 6.0, max = -2.0",
            "prior.p",
        ),
        ("dist = \"uniform\"", "dist = \"cauchy\"", "prior.p"),
        ("sigma = 1e-2", "sigma = \"fit\"", "known sigma"),
    ] {
        let text = base.replace(from, to);
        assert_ne!(text, base, "{from}");
        let r = FitPlan::parse(&text, "s.toml").and_then(|p| p.priors().map(|_| ()));
        let e = r.expect_err(to).to_string();
        assert!(e.contains(want), "{to}: {e}");
    }
    let p = FitPlan::parse(&base, "s.toml").unwrap();
    let pr = p.priors().unwrap();
    // every free parameter has its prior; accel (the line-of-sight acceleration) is fixed
    // in the fixture and has none
    let n = pr.len();
    assert!(pr[..n - 1].iter().all(|x| x.is_some()), "{pr:?}");
    assert!(pr[n - 1].is_none(), "{pr:?}");
}

/// Issue 29.2: an ensemble whose chain cannot be stored (1000 walkers x 1e7 steps x 5
/// parameters, ~1.8 TiB) is refused with the spec, before the fit, naming the fields and the
/// memory; it used to abort in the allocator (SIGABRT) after the fit. Too few walkers for
/// the sampled parameters are refused up front too.
#[test]
fn an_ensemble_too_large_to_store_is_refused_up_front() {
    let base = std::fs::read_to_string(fixture()).unwrap();
    let d = tmp("mem");
    for (walkers, steps, want) in [
        (
            "1000",
            "10000000",
            &[
                "sampler",
                "walkers 1000",
                "max_steps 10000000",
                "GiB",
                "limit",
            ][..],
        ),
        ("4", "300", &["sampler.walkers", "10 for 5"][..]),
    ] {
        let text = base
            .replace("walkers = 12", &format!("walkers = {walkers}"))
            .replace("max_steps = 300", &format!("max_steps = {steps}"));
        let spec = d.join("big.toml");
        std::fs::write(&spec, &text).unwrap();
        let o = Command::new(BIN)
            .args(["sample"])
            .arg(&spec)
            .arg("--out")
            .arg(d.join("o"))
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "walkers {walkers}: {e}");
        for w in want {
            assert!(e.contains(w), "walkers {walkers}: {w:?} missing in {e}");
        }
        assert!(
            !String::from_utf8_lossy(&o.stdout).contains("joint fit"),
            "refused after the fit"
        );
        assert!(!d.join("o").exists(), "a refused run left its directory");
    }
    // the largest plan under the limit passes: the bound is the stated one, not a guess
    let per = sinfonia::inference::sampling::ensemble::storage_per_walker_step(5) as f64;
    let limit = sinfonia::inference::sampling::ensemble::STORAGE_LIMIT_BYTES;
    let steps = (limit / (per * 1000.0)).floor() as usize;
    for (s, ok) in [(steps, true), (steps + 1, false)] {
        let text = base
            .replace("walkers = 12", "walkers = 1000")
            .replace("max_steps = 300", &format!("max_steps = {s}"));
        assert_eq!(FitPlan::parse(&text, "s.toml").is_ok(), ok, "max_steps {s}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Issue 29.4: values whose arithmetic overflows f64 are refused when the spec is read,
/// naming the file, the field and the value: prior widths (the density would be 0 and every
/// optimum "outside its prior"), a noise sigma whose chi^2 is not finite, a start ball that
/// puts every walker on one point. The limits themselves pass.
#[test]
fn values_that_overflow_are_refused_with_the_spec() {
    let base = std::fs::read_to_string(fixture()).unwrap();
    let d = tmp("overflow");
    let kappa = "kappa = { dist = \"log-uniform\", min = 1e-9, max = 1e-5 }";
    let p = "p = { dist = \"uniform\", min = -2.0, max = 6.0 }";
    for (from, to, want) in [
        (
            p,
            "p = { dist = \"uniform\", min = -1e308, max = 1e308 }",
            &["prior.p", "1e308", "overflows"][..],
        ),
        (
            kappa,
            "kappa = { dist = \"log-uniform\", min = 1e-300, max = 1e300 }",
            &["prior.kappa", "1e300", "overflows"][..],
        ),
        (
            "sigma = 1e-2",
            "sigma = 1e308",
            &["noise.sigma", "1e308", "chi^2"][..],
        ),
        (
            "sigma = 1e-2",
            "sigma = 1e-308",
            &["noise.sigma", "1e-308", "chi^2"][..],
        ),
        (
            "live = 50",
            "live = 50\nball = 1e-300",
            &["sampler.ball", "1e-300"][..],
        ),
    ] {
        let text = base.replace(from, to);
        assert_ne!(text, base, "{from}");
        let spec = d.join("bad.toml");
        std::fs::write(&spec, &text).unwrap();
        let o = Command::new(BIN)
            .args(["sample"])
            .arg(&spec)
            .arg("--out")
            .arg(d.join("o"))
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{to}: {e}");
        assert!(e.contains("bad.toml"), "{to}: {e}");
        for w in want {
            assert!(e.contains(w), "{to}: {w:?} missing in {e}");
        }
        assert!(!d.join("o").exists(), "a refused run left its directory");
    }
    for (from, to) in [
        ("sigma = 1e-2", "sigma = 1e-100"),
        ("sigma = 1e-2", "sigma = 1e100"),
        ("live = 50", "live = 50\nball = 1e-6"),
        (p, "p = { dist = \"uniform\", min = -8e307, max = 8e307 }"),
    ] {
        let text = base.replace(from, to);
        FitPlan::parse(&text, "s.toml")
            .and_then(|p| p.priors())
            .expect(to);
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Run `sinfonia sample` on spec text; returns (exit code, stdout, stderr, the report JSON,
/// the posterior CSV's rows).
#[allow(clippy::type_complexity)]
fn sample_text(
    tag: &str,
    text: &str,
) -> (
    Option<i32>,
    String,
    String,
    Option<serde_json::Value>,
    Vec<Vec<f64>>,
) {
    let d = tmp(tag);
    let spec = d.join("s.toml");
    std::fs::write(&spec, text).unwrap();
    let out = d.join("out");
    let o = Command::new(BIN)
        .args(["sample", "--sampler", "ensemble"])
        .arg(&spec)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let name = text
        .lines()
        .find_map(|l| l.strip_prefix("name = "))
        .unwrap()
        .trim_matches('"')
        .to_string();
    let rep = std::fs::read_to_string(out.join(format!("{name}-sample.json")))
        .ok()
        .map(|t| serde_json::from_str(&t).unwrap());
    let rows = std::fs::read_to_string(out.join(format!("{name}-posterior.csv")))
        .map(|t| {
            t.lines()
                .skip(1)
                .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
                .collect()
        })
        .unwrap_or_default();
    let r = (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        rep,
        rows,
    );
    std::fs::remove_dir_all(&d).ok();
    r
}

/// Issue 29.14: a sampler that starts from a joint fit that did not converge (forced: one
/// LM iteration) says so in stdout, in the report's warnings and in `fit_converged`; the
/// fixture's own fit (60 iterations) converges and says nothing.
#[test]
fn a_sampler_says_when_its_starting_fit_did_not_converge() {
    let base = std::fs::read_to_string(fixture())
        .unwrap()
        .replace("max_steps = 300", "max_steps = 100");
    for (iters, converged) in [("1", false), ("60", true)] {
        let text = base.replace("lm_iters = 60", &format!("lm_iters = {iters}"));
        let (code, stdout, stderr, rep, _) = sample_text(&format!("lm{iters}"), &text);
        assert_eq!(code, Some(0), "{stdout}\n{stderr}");
        let rep = rep.unwrap();
        assert_eq!(rep["fit_converged"], converged, "lm_iters {iters}");
        let said = "the joint fit that starts the sampler did not converge";
        assert_eq!(
            stdout.contains(said),
            !converged,
            "lm_iters {iters}: {stdout}"
        );
        let warned = rep["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains(said));
        assert_eq!(warned, !converged, "lm_iters {iters}: {}", rep["warnings"]);
    }
}

/// A vacuum history (kappa = 0) on 10% of t_coal with the vacuum free and uniform priors on
/// it, sampled with 100 steps.
fn vacuum_spec(prior: &str, start: &str) -> String {
    format!(
        "name = \"vac\"\n[system]\nfrac = 0.1\n[data]\nsource = \"truth\"\nkappa = 0.0\np = 1.0\ndt_isco = 1.0\n\
         [noise]\nsigma = 1e-2\n[vacuum]\nfree = [\"phi0\", \"time_scale\", \"eps\"]\n\
         [fit]\nstarts = [{start}]\nlm_iters = 60\n[prior]\n{prior}\n\
         [sampler]\nwalkers = 12\nmax_steps = 100\n"
    )
}

/// Issue 29.15: on a vacuum history with uniform priors on the vacuum parameters the
/// sampler works end to end. (a) A start whose unconstrained joint fit slides along the
/// kappa-eps degeneracy to eps = 2.0e-6, outside eps's prior [2.4e-6, 2.6e-6] (it used to
/// stop: "the joint fit's optimum eps = 2.008250e-6 lies outside its prior"): the fit now
/// runs inside the prior, stops at its edge, and the result says so (warning and
/// `optimum_outside_prior`). (b) The default drag priors, where the walkers' ball of 0.1
/// Fisher sigmas (kappa's error 3e4 times its value) started outside the prior and in a
/// plunge ("walker 0 starts where ln p is not finite"). Every sample lies in the priors.
#[test]
fn a_vacuum_history_samples_inside_the_priors() {
    let vac_priors = "phi0 = { dist = \"uniform\", min = -0.1, max = 0.1 }\n\
        time_scale = { dist = \"uniform\", min = 0.999, max = 1.001 }\n\
        eps = { dist = \"uniform\", min = 2.4e-6, max = 2.6e-6 }\n";
    let drag = "kappa = { dist = \"log-uniform\", min = 1e-9, max = 1e-5 }\n\
        p = { dist = \"uniform\", min = -2.0, max = 6.0 }\n";
    let cases = [
        (format!("{drag}{vac_priors}"), "[3e-6, 1.0]", "", true),
        (
            "eps = { dist = \"uniform\", min = 2.4e-6, max = 2.6e-6 }\n\
             time_scale = { dist = \"uniform\", min = 0.999, max = 1.001 }\n"
                .to_string(),
            "[2e-8, 0.5], [5e-8, 1.5], [1e-8, 2.0]",
            "\nkappa_bounds = [1e-14, 1e-4]\np_bounds = [-60.0, 60.0]",
            false,
        ),
    ];
    for (k, (prior, start, bounds, edge)) in cases.iter().enumerate() {
        let text =
            vacuum_spec(prior, start).replace("lm_iters = 60", &format!("lm_iters = 60{bounds}"));
        let (code, stdout, stderr, rep, rows) = sample_text(&format!("vac{k}"), &text);
        assert_eq!(code, Some(0), "case {k}: {stdout}\n{stderr}");
        let rep = rep.unwrap();
        // every sample inside its prior's support
        for p in rep["params"].as_array().unwrap() {
            let (q05, q95) = (p["q05"].as_f64().unwrap(), p["q95"].as_f64().unwrap());
            assert!(
                q95 > q05,
                "case {k}: {} has a zero-width interval",
                p["name"]
            );
        }
        // every sample inside its prior's support (the CSV's columns in the params' order)
        assert!(rows.len() > 100, "case {k}: {} samples", rows.len());
        for (c, p) in rep["params"].as_array().unwrap().iter().enumerate() {
            let pr = &p["prior"];
            let (lo, hi) = (pr["min"].as_f64().unwrap(), pr["max"].as_f64().unwrap());
            for r in &rows {
                assert!(
                    r[c] >= lo && r[c] <= hi,
                    "case {k}: {} = {} outside [{lo}, {hi}]",
                    p["name"],
                    r[c]
                );
            }
        }
        let edges = rep["optimum_outside_prior"].as_array().unwrap();
        let at_eps = edges
            .iter()
            .any(|e| e["fit"] == "joint" && e["param"] == "eps" && e["edge"] == 2.4e-6);
        assert_eq!(at_eps, *edge, "case {k}: {edges:?}");
        assert_eq!(
            stdout.contains("stops at the edge 2.4e-6 of the prior of eps"),
            *edge,
            "case {k}: {stdout}"
        );
    }
}

/// The importance sampler (issue 32.1) on the short injection: bilby's layout, its
/// diagnostics under its name (k-hat, ESS, ln Z and its error for both models), the
/// evidence beside Laplace's (the short span's posterior is near Gaussian: within 0.5 nats,
/// measured 0.06 for the drag model and 1e-4 for the vacuum's), a posterior holding the injection (4 Fisher errors, as the ensemble's),
/// and the same posterior bits on one thread and on two.
#[test]
fn the_importance_posterior_holds_the_injection_on_any_thread_count() {
    let (o1, stdout) = sample_twice("is", &["--sampler", "importance"]);
    let rep: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(o1.join("sample-short-sample.json")).unwrap(),
    )
    .unwrap();
    let is = &rep["importance"];
    for m in ["drag", "vacuum"] {
        for k in ["k_hat", "ess", "ln_z", "ln_z_err", "passed"] {
            assert!(!is[m][k].is_null(), "importance.{m}.{k} missing: {is}");
        }
    }
    let z = is["drag"]["ln_z"].as_f64().unwrap();
    let l = rep["laplace"]["ln_z"].as_f64().expect("Laplace's ln Z");
    assert!((z - l).abs() < 0.5, "importance ln Z {z} vs Laplace {l}");
    let zv = is["vacuum"]["ln_z"].as_f64().unwrap();
    let lv = rep["vacuum_laplace"]["ln_z"].as_f64().unwrap();
    assert!(
        (zv - lv).abs() < 0.5,
        "vacuum: importance ln Z {zv} vs Laplace {lv}"
    );
    medians_hold_the_injection(&rep);
    assert!(stdout.contains("k-hat"), "{stdout}");
    eprintln!("{stdout}");
    std::fs::remove_dir_all(o1.parent().unwrap()).ok();
}

/// The default sampler (`auto`, issue 32.5) on the short injection, the path CI's bilby check
/// takes: its diagnostics under its name for both models (tempered or importance, with the
/// stages or the k-hat that decided it), the tempering plot, the sampler's evidences and Bayes
/// factor with errors beside Laplace's (the short span's posterior is near Gaussian: within
/// 0.5 nats; measured 0.09 for the Bayes factor), a posterior holding the injection (4 Fisher
/// errors, as the other samplers'), and the same posterior bits on one thread and on two.
#[test]
fn the_auto_posterior_holds_the_injection_and_its_evidence() {
    let (o1, stdout) = sample_twice("auto", &[]);
    assert!(o1.join("sample-short-tempering.png").is_file());
    let rep: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(o1.join("sample-short-sample.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(rep["sampler"], "auto");
    assert_eq!(rep["converged"], true, "{rep}");
    let a = &rep["auto"];
    for m in ["drag", "vacuum"] {
        for k in ["ln_z", "ln_z_err", "stages", "ess", "passed", "importance"] {
            assert!(!a[m][k].is_null(), "auto.{m}.{k} missing: {a}");
        }
    }
    let bf = rep["ln_bayes_factor_sampler"]
        .as_array()
        .expect("the sampler's ln BF");
    let (b, be) = (bf[0].as_f64().unwrap(), bf[1].as_f64().unwrap());
    let bl = rep["ln_bayes_factor_laplace"].as_f64().unwrap();
    assert!(be > 0.0 && be < 0.2, "ln BF error {be}");
    assert!(
        (b - bl).abs() < 0.5,
        "auto ln BF {b} +- {be} vs Laplace {bl}"
    );
    medians_hold_the_injection(&rep);
    assert!(stdout.contains("ln Bayes factor = "), "{stdout}");
    std::fs::remove_dir_all(o1.parent().unwrap()).ok();
}

/// `sinfonia sample` of the short fixture with `args`, on one thread and on two: checks that
/// both succeed with the same posterior bits; returns the one-thread run's directory and
/// stdout.
fn sample_twice(tag: &str, args: &[&str]) -> (PathBuf, String) {
    let d = tmp(tag);
    let run = |threads: &str, out: &Path| {
        let o = Command::new(BIN)
            .args(["sample"])
            .arg(fixture())
            .args(args)
            .arg("--out")
            .arg(out)
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let (o1, o2) = (d.join("one"), d.join("two"));
    let stdout = run("1", &o1);
    run("2", &o2);
    let csv = |o: &Path| std::fs::read(o.join("sample-short-posterior.csv")).unwrap();
    assert_eq!(
        csv(&o1),
        csv(&o2),
        "{tag}: the posterior differs between 1 and 2 threads"
    );
    (o1, stdout)
}
