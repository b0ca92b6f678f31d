//! `sinfonia compare` (issue 33.3) end to end on the short fixture's span
//! (tests/fixtures/sample-short.toml, 8,462 samples, sigma = 1e-2 rad): the model with the
//! injected effect wins by its evidence, the vacuum wins on vacuum data by the Occam factor,
//! Laplace's evidence is refused where it spills out of the prior, and bad input is refused
//! before any file is written.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

fn fixture() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sample-short.toml"),
    )
    .unwrap()
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sinfonia-compare-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `compare` on `spec` (written into `d`), returning the JSON report and stdout.
fn compare(d: &Path, spec: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let s = d.join("c.toml");
    std::fs::write(&s, spec).unwrap();
    let j = d.join("c.json");
    let o = Command::new(BIN)
        .arg("compare")
        .arg(&s)
        .arg("--json")
        .arg(&j)
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    (v, stdout)
}

fn model<'a>(v: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    v["models"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == name)
        .unwrap_or_else(|| panic!("no model {name} in {v}"))
}

fn ln_z(v: &serde_json::Value, name: &str) -> f64 {
    model(v, name)["ln_evidence"].as_f64().unwrap()
}

/// The fixture's drag (kappa = 3e-6, a 22-sigma detection): power-law is best, its
/// evidence exceeds the vacuum's by far more than any Occam factor (> 100 nats; the
/// likelihood ratio is ~270 nats, the drag's prior volume ln(ln(1e4) x 8) ~ 4.3), its
/// (kappa, p) hold the injection within 4 Fisher errors, every row has the fields,
/// and the acceleration model's fit that stops on its prior's edge is not named best.
#[test]
fn the_drag_wins_on_drag_data_and_an_edge_fit_is_not_trusted() {
    let d = tmp("drag");
    let (v, out) = compare(&d, &fixture(), &["--out", d.join("o").to_str().unwrap()]);
    assert_eq!(v["best"], "power-law", "{out}");
    assert!(ln_z(&v, "power-law") - ln_z(&v, "vacuum") > 100.0, "{out}");
    let pl = model(&v, "power-law");
    for (k, inj) in [("kappa", 3e-6), ("p", 1.0)] {
        let (x, e) = (
            pl["params"][k].as_f64().unwrap(),
            pl["errors"][k].as_f64().unwrap(),
        );
        assert!((x - inj).abs() < 4.0 * e, "{k} = {x} +- {e} vs {inj}");
    }
    for m in v["models"].as_array().unwrap() {
        for f in [
            "name",
            "ln_evidence",
            "ln_evidence_err",
            "method",
            "chi2_dof",
            "verdict",
            "params",
            "errors",
            "correlations",
        ] {
            assert!(m.get(f).is_some(), "{f} missing in {m}");
        }
        // a fit on a prior's edge is never trusted
        let edge = m["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("edge"));
        if edge {
            assert_eq!(m["converged"], false, "{m}");
            assert_ne!(v["best"], m["name"]);
        }
    }
    assert_eq!(model(&v, "power-law")["method"], "laplace");
    assert!(model(&v, "power-law")["ln_bayes_factor_vs_best"].as_f64() == Some(0.0));
    for f in [
        "sample-short-compare.json",
        "sample-short-compare-residuals.png",
    ] {
        assert!(d.join("o").join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Vacuum data (no drag): the vacuum wins. The drag fit piles at kappa's lower prior edge,
/// where Laplace's Gaussian spills out of the prior (it would claim ln BF ~ +9 for a drag
/// the data do not have): that row must fail its checks and not be named best.
#[test]
fn the_vacuum_wins_on_vacuum_data() {
    let d = tmp("vac");
    let spec = fixture().replace("kappa = 3e-6\np = 1.0\n", "kappa = 0.0\np = 1.0\n");
    assert_ne!(spec, fixture());
    let (v, out) = compare(&d, &spec, &["--models", "vacuum,power-law"]);
    assert_eq!(v["best"], "vacuum", "{out}");
    let pl = model(&v, "power-law");
    assert_eq!(pl["converged"], false, "{out}");
    assert_eq!(pl["laplace_trusted"], false, "{out}");
    assert_eq!(model(&v, "vacuum")["converged"], true, "{out}");
    assert_eq!(v["models"].as_array().unwrap().len(), 2);
    std::fs::remove_dir_all(&d).ok();
}

/// A line-of-sight acceleration alone (a_los = 2e-6 / T_u, the accel prior uniform on
/// +-1e-5): the accel model's evidence beats the vacuum's by > 10 nats and its estimate
/// holds the injection within 4 Fisher errors.
#[test]
fn an_acceleration_is_found_by_the_accel_model() {
    let d = tmp("acc");
    let spec = fixture()
        .replace("kappa = 3e-6\np = 1.0\n", "kappa = 0.0\np = 1.0\na_los = 2e-6\n")
        .replace(
            "[vacuum]\nfree = [\"phi0\", \"time_scale\", \"eps\"]\n",
            "[vacuum]\nfree = [\"phi0\", \"time_scale\", \"eps\"]\naccel_bounds = [-1e-5, 1e-5]\n",
        )
        .replace(
            "p = { dist = \"uniform\", min = -2.0, max = 6.0 }\n",
            "p = { dist = \"uniform\", min = -2.0, max = 6.0 }\naccel = { dist = \"uniform\", min = -1e-5, max = 1e-5 }\n",
        );
    assert!(spec.contains("accel_bounds") && spec.contains("accel = {") && spec.contains("a_los"));
    let (v, out) = compare(&d, &spec, &["--models", "vacuum,accel"]);
    assert_eq!(v["best"], "accel", "{out}");
    assert!(ln_z(&v, "accel") - ln_z(&v, "vacuum") > 10.0, "{out}");
    let a = model(&v, "accel");
    let (x, e) = (
        a["params"]["accel"].as_f64().unwrap(),
        a["errors"]["accel"].as_f64().unwrap(),
    );
    assert!((x - 2e-6).abs() < 4.0 * e, "accel {x} +- {e}");
    std::fs::remove_dir_all(&d).ok();
}

/// An outward migration torque (SPEC 7's `-K r^-p |v| t_hat` with K = -3e-6, p = 1: on
/// circles the power law with the opposite sign, a force that adds energy): `thrust`, the
/// power law of that sign, is best, over the vacuum by > 100 nats, with its signed amplitude
/// kappa within 4 Fisher errors of K (negative) and p of 1, in class (measured: -3.0030e-6 +-
/// 1.60e-7, p 0.999 +- 0.33, 204.6 nats above the power law, whose fit piles on its prior's
/// edges); the ordinary power law, which can only take energy, never wins on it.
#[test]
fn an_outward_torque_is_recovered_with_its_sign() {
    let d = tmp("thrust");
    let spec = fixture().replace(
        "kappa = 3e-6\np = 1.0\n",
        "kappa = 0.0\np = 1.0\nforce = { kind = \"torque\", K = -3e-6, p = 1.0 }\n",
    );
    assert!(spec.contains("torque"));
    let (v, out) = compare(&d, &spec, &["--models", "vacuum,power-law,thrust"]);
    assert_eq!(v["best"], "thrust", "{out}");
    assert!(ln_z(&v, "thrust") - ln_z(&v, "vacuum") > 100.0, "{out}");
    let t = model(&v, "thrust");
    for (k, inj) in [("kappa", -3e-6), ("p", 1.0)] {
        let (x, e) = (
            t["params"][k].as_f64().unwrap(),
            t["errors"][k].as_f64().unwrap(),
        );
        assert!(
            (x - inj).abs() < 4.0 * e,
            "{k} = {x} +- {e} vs {inj}\n{out}"
        );
    }
    assert!(t["reasons"].to_string().contains("adds energy"), "{t}");
    assert!(!t["reasons"].to_string().contains("sigma drag"), "{t}");
    // the model-error budget's exact model carries the sign too (with a drag of the wrong
    // sign there it read "model-limited": kappa shifted by -37 sigma)
    assert_eq!(t["verdict"], "in-class", "{out}");
    let pl = model(&v, "power-law");
    assert!(
        pl["ln_evidence"]
            .as_f64()
            .is_none_or(|z| z < ln_z(&v, "thrust") - 100.0),
        "{out}"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// Bad input: an unknown model, a model not yet available, a spec without the likelihood
/// mode; each exits non-zero naming the problem, and the --out directory is not left behind.
#[test]
fn bad_input_is_refused_before_any_file() {
    let d = tmp("bad");
    let s = d.join("c.toml");
    std::fs::write(&s, fixture()).unwrap();
    for (models, want) in [
        ("vacuum,drag", "unknown model"),
        ("free-rate", "not a model of `sinfonia compare` yet"),
        ("vacuum,vacuum", "named twice"),
    ] {
        let out = d.join("o");
        let o = Command::new(BIN)
            .arg("compare")
            .arg(&s)
            .args(["--models", models, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{models}: {e}");
        assert!(e.contains(want) && e.contains("models"), "{models}: {e}");
        assert!(!out.exists(), "{models}: a refused run left its directory");
    }
    let no_noise = fixture().replace("[noise]\nsigma = 1e-2\n", "");
    std::fs::write(&s, &no_noise).unwrap();
    let o = Command::new(BIN).arg("compare").arg(&s).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("[noise]"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}
