//! The auto arm's ladder as data (issue 30.2, config::ladder): the shipped
//! `assets/ladder.toml` is the bench's output, not typed in (its accuracy figures are
//! recomputed here and must agree), it is walked cheapest first, its parser refuses a bad
//! file by rung and field, and `sinfonia bench --ladder` writes a file the parser reads back.

use sinfonia::inference::analysis::auto_arm::measure;
use sinfonia::inference::analysis::prepare::prepare;
use sinfonia::inference::config::ladder::{Ladder, RungModel, SHIPPED};
use sinfonia::inference::config::plan::FitPlan;
use std::path::Path;
use std::process::Command;

fn fits() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fits")
}

/// The shipped ladder's accuracy columns are reproduced by measuring its rungs again on the
/// spec it names (the paper's injection, sigma 1e-2, vacuum free, full span: ~8 s). The
/// costs are the machine's and are not compared; the largest phase error and the worst
/// shift are deterministic computations (DOP853, the chains, one linear solve), so they must
/// agree to 1e-6 relative (the file prints them in full; the margin covers another
/// platform's libm in the last digits, amplified by at most the budget's conditioning).
#[test]
fn the_shipped_ladder_is_what_the_bench_measures() {
    let ladder = Ladder::shipped().unwrap();
    assert!(
        ladder.measured_on.starts_with("fits/paper-drag-noise.toml"),
        "{}",
        ladder.measured_on
    );
    for w in ladder.rungs.windows(2) {
        assert!(w[0].record.likelihood_s <= w[1].record.likelihood_s);
    }
    let plan = FitPlan::read(&fits().join("paper-drag-noise.toml")).unwrap();
    let prep = prepare(&plan, &fits(), None).unwrap();
    let models: Vec<RungModel> = ladder.rungs.iter().map(|r| r.model.clone()).collect();
    let rows = measure(&plan, &prep, &models, &|_| {}).unwrap();
    for (lr, m) in ladder.rungs.iter().zip(&rows) {
        let rec = m
            .record
            .as_ref()
            .unwrap_or_else(|| panic!("{}: {:?}", lr.model.id(), m.error));
        for (what, shipped, now) in [
            (
                "largest_phase_error_rad",
                lr.record.largest_phase_error_rad,
                rec.largest_phase_error_rad,
            ),
            (
                "worst_bias_sigma",
                lr.record.worst_bias_sigma,
                rec.worst_bias_sigma,
            ),
        ] {
            assert!(
                (shipped - now).abs() <= 1e-6 * now.abs() + 1e-12,
                "{} {what}: shipped {shipped:e}, measured {now:e}: regenerate with `sinfonia bench --ladder assets/ladder.toml`",
                lr.model.id()
            );
        }
    }
    // the ladder holds the accurate end the module doc promises: a rung under 1e-6 rad
    assert!(ladder
        .rungs
        .iter()
        .any(|r| r.record.largest_phase_error_rad < 1e-6));
}

/// A bad ladder file is refused with the rung and the field.
#[test]
fn a_bad_ladder_is_refused_by_rung_and_field() {
    let cases: [(&str, &str, &str); 6] = [
        ("likelihood_s = 0.01", "likelihood_s = -1.0", "likelihood_s"),
        (
            "arm = \"j2-exp\"\nwindow = \"orbit\"",
            "arm = \"j2-exp\"\nwindow = \"orbit\"\ndirect_rtol = 1e-11",
            "either arm + window or direct_rtol",
        ),
        (
            "arm = \"j2-exp\"\nwindow = \"orbit\"",
            "arm = \"rk4\"\nwindow = \"orbit\"",
            "rk4",
        ),
        (
            "arm = \"j2-exp\"\nwindow = \"orbit\"",
            "arm = \"j2-exp\"\nwindow = \"0.5orbit\"",
            "listed twice",
        ),
        ("direct_rtol = 1e-11", "direct_rtol = 1e-30", "direct_rtol"),
        (
            "likelihood_s = 0.01",
            "likelihood_s = 0.01\ncost = 3",
            "cost",
        ),
    ];
    let base = "measured_on = \"t\"\ncommand = \"c\"\n[[rung]]\narm = \"j2-exp\"\nwindow = \"orbit\"\nlikelihood_s = 0.01\njacobian_s = 0.05\nlargest_phase_error_rad = 1e-3\nworst_bias_sigma = 0.2\n[[rung]]\narm = \"j2-exp\"\nwindow = \"0.5orbit\"\nlikelihood_s = 0.02\njacobian_s = 0.1\nlargest_phase_error_rad = 1e-4\nworst_bias_sigma = 0.01\n[[rung]]\ndirect_rtol = 1e-11\nlikelihood_s = 0.1\njacobian_s = 0.2\nlargest_phase_error_rad = 1e-5\nworst_bias_sigma = 0.001\n";
    let ok = Ladder::parse(base, "base.toml").unwrap();
    assert_eq!(ok.rungs.len(), 3);
    for (from, to, expect) in cases {
        assert!(base.contains(from), "{from}");
        let bad = base.replacen(from, to, 1);
        let e = Ladder::parse(&bad, "bad.toml").unwrap_err().to_string();
        assert!(e.contains(expect), "{to}: {e}");
        assert!(e.contains("bad.toml"), "{e}");
    }
    let e = Ladder::parse(
        "measured_on = \"t\"\ncommand = \"c\"\nrung = []\n",
        "empty.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("no [[rung]]"), "{e}");
    // cheapest first, whatever the file's order
    let swapped = base.replacen("likelihood_s = 0.01", "likelihood_s = 0.5", 1);
    let l = Ladder::parse(&swapped, "t").unwrap();
    assert_eq!(l.rungs[2].model.id(), "j2-exp@orbit");
    assert_eq!(l.rungs[0].model.id(), "j2-exp@0.5orbit");
    // the shipped text is itself a ladder
    Ladder::parse(SHIPPED, "shipped").unwrap();
}

/// `sinfonia bench --ladder FILE --spec S --rung ...` on a short spec: the file reads back
/// as a ladder with the rungs asked for, and the output may not be the spec.
#[test]
fn the_bench_writes_a_ladder_the_auto_arm_reads() {
    let bin = env!("CARGO_BIN_EXE_sinfonia");
    let dir = std::env::temp_dir().join(format!("sinfonia-ladder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sample-short.toml");
    let out = dir.join("ladder.toml");
    let o = Command::new(bin)
        .args(["bench", "--ladder"])
        .arg(&out)
        .arg("--spec")
        .arg(&spec)
        .args(["--rung", "j2-exp@orbit", "--rung", "dop853@1e-11"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("j2-exp@orbit") && stdout.contains("dop853@1e-11"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let l = Ladder::parse(&text, "written").unwrap();
    let ids: Vec<String> = l.rungs.iter().map(|r| r.model.id()).collect();
    assert_eq!(ids.len(), 2);
    assert!(ids.contains(&"j2-exp@orbit".to_string()) && ids.contains(&"dop853@1e-11".to_string()));
    assert!(
        l.measured_on.contains("sample-short.toml"),
        "{}",
        l.measured_on
    );
    // the spec is an input: not overwritten
    let before = std::fs::read(&spec).unwrap();
    let o = Command::new(bin)
        .args(["bench", "--ladder"])
        .arg(&spec)
        .arg("--spec")
        .arg(&spec)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert_eq!(std::fs::read(&spec).unwrap(), before);
    // a bad rung id names itself
    let o = Command::new(bin)
        .args(["bench", "--ladder"])
        .arg(dir.join("x.toml"))
        .args(["--rung", "j2-exp"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("\"j2-exp\"") && e.contains("arm@window"), "{e}");
    assert!(!dir.join("x.toml").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// `sinfonia bench --likelihood SPEC --arm ... --json F`: one row per forward model with its
/// cost, its model-error chi^2 and the sample count; K > 1 is refused by name (batched
/// evaluation is not built) and writes nothing.
#[test]
fn the_likelihood_bench_prints_a_row_per_forward_model() {
    let bin = env!("CARGO_BIN_EXE_sinfonia");
    let dir = std::env::temp_dir().join(format!("sinfonia-likbench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sample-short.toml");
    let json = dir.join("rows.json");
    let o = Command::new(bin)
        .args(["bench", "--likelihood"])
        .arg(&spec)
        .args(["--arm", "j2-exp@orbit", "--arm", "dop853@1e-11", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let (a, b) = (&rows[0], &rows[1]);
    assert_eq!(
        (a["arm"].as_str(), a["window"].as_str()),
        (Some("j2-exp"), Some("orbit"))
    );
    assert_eq!(b["window"].as_str(), Some("direct"));
    for r in rows {
        assert_eq!(r["batch"], 1);
        assert!(r["ms_per_eval"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["ms_per_gradient"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["model_error_chi2"].as_f64().unwrap() >= 0.0, "{r}");
        assert!(r["samples"].as_u64().unwrap() > 100, "{r}");
    }
    // the direct model at 1e-11 is closer to the reference than J2 on one orbit
    assert!(
        b["model_error_chi2"].as_f64().unwrap() < a["model_error_chi2"].as_f64().unwrap(),
        "{rows:?}"
    );
    let out = dir.join("k4.json");
    let o = Command::new(bin)
        .args(["bench", "--likelihood"])
        .arg(&spec)
        .args(["--batch", "4", "--json"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--batch") && e.contains("31.2"), "{e}");
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}
