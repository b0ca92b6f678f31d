//! `sinfonia simulate` with noise (`--noise`, `--seed`) and physical units (`--units
//! physical`, `--mass`, `--f-gw0`, `--phase`): the built binary is run on short spans
//! (0.01 t_coal of the paper's system, about 78 code time units) so each test takes well
//! under a second in release.

use sinfonia::inference::data::history::PhaseHistory;
use sinfonia::physics::units::{Physical, T_SUN_S};
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

mod common;
use common::{run_bin, Out, Tmp};

/// Run `sinfonia simulate --frac 0.01 ARGS` in `dir`.
fn simulate(dir: &Path, args: &[&str]) -> Out {
    run_bin(
        Command::new(BIN)
            .arg("simulate")
            .args(["--frac", "0.01"])
            .args(args)
            .current_dir(dir),
        &format!("simulate {args:?}"),
    )
}

fn ok(dir: &Path, args: &[&str]) -> Out {
    let o = simulate(dir, args);
    assert_eq!(o.code, Some(0), "`simulate {args:?}` failed:\n{}", o.stderr);
    o
}

/// The data rows of a CSV (comment lines and the header skipped): one Vec per row.
fn rows(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
        .collect()
}

fn col(r: &[Vec<f64>], k: usize) -> Vec<f64> {
    r.iter().map(|row| row[k]).collect()
}

#[test]
fn noise_is_seeded_and_has_the_requested_sigma() {
    let t = Tmp::new("noise");
    let sigma = 0.01;
    ok(&t.0, &["--dt", "0.02", "--out", "clean.csv"]);
    ok(&t.0, &["--dt", "0.02", "--noise", "0.01", "--out", "a.csv"]);
    ok(
        &t.0,
        &[
            "--dt", "0.02", "--noise", "0.01", "--seed", "1", "--out", "b.csv",
        ],
    );
    ok(
        &t.0,
        &[
            "--dt", "0.02", "--noise", "0.01", "--seed", "2", "--out", "c.csv",
        ],
    );
    let (a, b, c) = (t.read("a.csv"), t.read("b.csv"), t.read("c.csv"));
    // the default seed is 1, and the same seed gives the same file byte for byte
    assert_eq!(a, b);
    assert_ne!(a, c);
    let clean = t.read("clean.csv");
    assert!(clean.starts_with("t,phase\n"), "no comment without --noise");
    let first: Vec<&str> = a.lines().take(2).collect();
    assert!(
        first[0].starts_with("# sinfonia simulate: units code")
            && first[0].contains("phase orbital")
            && first[0].contains("noise sigma 0.01 rad, seed 1"),
        "{}",
        first[0]
    );
    assert_eq!(first[1], "t,phase,sigma");
    let (rc, ra, rcc) = (rows(&clean), rows(&a), rows(&c));
    assert_eq!(rc.len(), ra.len());
    assert!(rc.len() > 3000, "{} rows", rc.len());
    assert_eq!(col(&rc, 0), col(&ra, 0), "same times");
    assert!(ra.iter().all(|r| r.len() == 3 && r[2] == sigma));
    // Sample std of (noisy - clean) against SIGMA: for n Gaussian draws the standard error of
    // the sample standard deviation is sigma / sqrt(2 (n - 1)); allow 5 of them.
    for noisy in [&ra, &rcc] {
        let d: Vec<f64> = noisy.iter().zip(&rc).map(|(x, y)| x[1] - y[1]).collect();
        let n = d.len() as f64;
        let mean = d.iter().sum::<f64>() / n;
        let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let se = sigma / (2.0 * (n - 1.0)).sqrt();
        assert!(
            (std - sigma).abs() < 5.0 * se,
            "sample std {std} vs sigma {sigma} (se {se})"
        );
        assert!(mean.abs() < 5.0 * sigma / n.sqrt(), "mean {mean}");
    }
    // the history reader takes the file: comment skipped, sigma column kept
    let h = PhaseHistory::read(&t.p("a.csv")).unwrap();
    assert_eq!(h.t.len(), ra.len());
    assert!(h.sigma.as_ref().unwrap().iter().all(|&s| s == sigma));
}

#[test]
fn physical_units_scale_time_and_double_the_phase() {
    let t = Tmp::new("phys");
    let oc = ok(&t.0, &["--out", "code.csv", "--json"]);
    let op = ok(
        &t.0,
        &[
            "--units", "physical", "--mass", "2.8", "--out", "phys.csv", "--json",
        ],
    );
    ok(
        &t.0,
        &[
            "--units", "physical", "--mass", "2.8", "--phase", "orbital", "--out", "orb.csv",
        ],
    );
    // T_u = (r0/M)^{3/2} M T_sun = 1000 * 2.8 * T_sun = 1.37914e-2 s (SPEC 6)
    let tu = 1000.0 * 2.8 * T_SUN_S;
    assert!((tu - 1.37914e-2).abs() < 1e-7);
    let (code, phys, orb) = (t.read("code.csv"), t.read("phys.csv"), t.read("orb.csv"));
    let head = phys.lines().next().unwrap();
    assert!(
        head.starts_with("# sinfonia simulate: units physical (t in s, M = 2.8 Msun")
            && head.contains("phase gw (2x orbital)"),
        "{head}"
    );
    assert!(orb.lines().next().unwrap().contains("phase orbital"));
    let (rc, rp, ro) = (rows(&code), rows(&phys), rows(&orb));
    assert_eq!(rc.len(), rp.len());
    assert_eq!(rc.len(), ro.len());
    for ((c, p), o) in rc.iter().zip(&rp).zip(&ro) {
        assert!(
            (p[0] - c[0] * tu).abs() <= 1e-12 * p[0].abs(),
            "{p:?} {c:?}"
        );
        assert_eq!(p[1], 2.0 * c[1], "gw phase = 2x orbital");
        assert_eq!(o[1], c[1]);
        assert_eq!(o[0], p[0]);
    }
    let jc: serde_json::Value = serde_json::from_str(&oc.stdout).unwrap();
    let jp: serde_json::Value = serde_json::from_str(&op.stdout).unwrap();
    assert_eq!(jc["units"], "code");
    assert_eq!(jc["phase"], "orbital");
    assert!(jc["t_unit_s"].is_null() && jc["mass_msun"].is_null());
    assert!(jc["noise_sigma"].is_null() && jc["seed"].is_null());
    assert!(jc.get("f_gw_start_hz").is_none());
    assert_eq!(jp["units"], "physical");
    assert_eq!(jp["phase"], "gw");
    assert_eq!(jp["mass_msun"], 2.8);
    assert!((jp["t_unit_s"].as_f64().unwrap() - tu).abs() < 1e-15);
    let f0 = jp["f_gw_start_hz"].as_f64().unwrap();
    assert!((f0 - 23.08).abs() < 5e-3, "{f0}");
    let f1 = jp["f_gw_end_hz"].as_f64().unwrap();
    assert!(f1 > f0 && f1 < 1.01 * f0, "{f1}");
    let span = jp["span_s"].as_f64().unwrap();
    assert!((span - jp["t_end"].as_f64().unwrap() * tu).abs() < 1e-12 * span);
    assert_eq!(rp.last().unwrap()[0], span);
}

#[test]
fn f_gw0_reproduces_r0() {
    let t = Tmp::new("fgw0");
    let f = Physical::new(2.8, 0.25, 100.0).unwrap().f_gw0_hz();
    assert!((f - 23.0813).abs() < 1e-3, "{f}");
    let fs = format!("{f}");
    ok(
        &t.0,
        &[
            "--units", "physical", "--mass", "2.8", "--dt", "0.05", "--out", "r.csv",
        ],
    );
    let o = ok(
        &t.0,
        &[
            "--units", "physical", "--mass", "2.8", "--f-gw0", &fs, "--dt", "0.05", "--out",
            "f.csv", "--json",
        ],
    );
    let j: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    assert!((j["system"]["r0"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    let (rr, rf) = (rows(&t.read("r.csv")), rows(&t.read("f.csv")));
    assert_eq!(rr.len(), rf.len());
    for (a, b) in rr.iter().zip(&rf) {
        assert!((a[0] - b[0]).abs() <= 1e-12 * a[0].abs(), "{a:?} {b:?}");
        assert!((a[1] - b[1]).abs() < 1e-9, "{a:?} {b:?}");
    }
    // --f-gw0 and an explicit --r0 conflict
    let o = simulate(
        &t.0,
        &[
            "--units", "physical", "--mass", "2.8", "--f-gw0", &fs, "--r0", "100", "--out", "x.csv",
        ],
    );
    assert_eq!(o.code, Some(2), "{}", o.stderr);
    assert!(o.stderr.contains("--f-gw0") && o.stderr.contains("--r0"));
    assert!(!t.p("x.csv").exists());
}

#[test]
fn bad_inputs_name_the_flag_and_value_and_write_nothing() {
    let t = Tmp::new("bad");
    let cases: &[(&[&str], &[&str])] = &[
        (&["--noise", "-1"], &["noise", "-1"]),
        (&["--noise", "nan"], &["noise", "NaN"]),
        (&["--noise", "0"], &["noise", "0"]),
        (&["--noise", "inf"], &["noise", "inf"]),
        (&["--seed", "3"], &["--seed", "3", "--noise"]),
        (&["--mass", "2.8"], &["--mass", "2.8", "--units physical"]),
        (&["--f-gw0", "23"], &["--f-gw0", "23", "--units physical"]),
        (&["--units", "physical"], &["--units physical", "--mass"]),
        (
            &["--units", "physical", "--mass", "-1"],
            &["mass", "-1", "> 0"],
        ),
        (
            &["--units", "physical", "--mass", "2.8", "--f-gw0", "0"],
            &["f-gw0", "0"],
        ),
        (
            &["--units", "physical", "--mass", "2.8", "--f-gw0", "1e6"],
            &["f-gw0", "1000000", "r0"],
        ),
    ];
    for (args, needles) in cases {
        let mut a = args.to_vec();
        a.extend(["--out", "o.csv"]);
        let o = simulate(&t.0, &a);
        assert_eq!(o.code, Some(1), "{args:?}: expected exit 1\n{}", o.stderr);
        assert!(o.stderr.contains("sinfonia: error: "), "{}", o.stderr);
        for n in *needles {
            assert!(o.stderr.contains(n), "{args:?}: no `{n}` in\n{}", o.stderr);
        }
        assert!(t.names().is_empty(), "{args:?} wrote {:?}", t.names());
    }
    // an unknown enum value is a usage error naming it
    let o = simulate(&t.0, &["--units", "si", "--out", "o.csv"]);
    assert_eq!(o.code, Some(2));
    assert!(o.stderr.contains("si") && o.stderr.contains("--units"));
    assert!(t.names().is_empty());
}
