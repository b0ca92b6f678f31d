//! `sinfonia bench --frontier` end to end on a short span (0.1 t_coal, a few arms: seconds
//! in release): the JSON's schema, the DOP853 line, the Pareto flags recomputed from the
//! JSON, the table, the PNG; and its bad inputs, refused before any work.

mod common;

use common::Tmp;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

/// Run the binary in `dir`: (exit code, stdout, stderr); a panic or a signal fails the test.
fn run(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let o = Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run sinfonia");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(
        !err.contains("panicked"),
        "`{}` panicked:\n{err}",
        args.join(" ")
    );
    let code = o
        .status
        .code()
        .unwrap_or_else(|| panic!("`{}` killed by a signal:\n{err}", args.join(" ")));
    (code, out, err)
}

const ARMS: [&str; 4] = [
    "rk4@isco",
    "j2-single+proj@isco",
    "j2-exp@orbit",
    // merged into the DOP853 line, not a seventh DOP853 row
    "dop853-floor@1e-12",
];

#[test]
fn frontier_short_run_json_table_and_png() {
    let t = Tmp::new("ok");
    let mut args = vec!["bench", "--frontier", "--frac", "0.1"];
    for a in ARMS {
        args.extend(["--arm", a]);
    }
    args.extend(["--json", "f.json", "--png", "f.png"]);
    let (code, out, err) = run(&t.0, &args);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");

    // ---- the JSON: one object per point, the schema
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.p("f.json")).unwrap()).unwrap();
    let pts = j.as_array().expect("a JSON array");
    assert_eq!(pts.len(), 3 + 6, "3 arms and 6 DOP853 rtols: {j:#}");
    struct P {
        arm: String,
        window: String,
        dphi: f64,
        ms: f64,
        pareto: bool,
        lost: bool,
    }
    let mut ps = Vec::new();
    for p in pts {
        let f = |k: &str| {
            p.get(k)
                .and_then(|v| v.as_f64())
                .unwrap_or_else(|| panic!("`{k}` missing or not a number in {p}"))
        };
        let s = |k: &str| {
            p.get(k)
                .and_then(|v| v.as_str())
                .unwrap_or_else(|| panic!("`{k}` missing or not a string in {p}"))
                .to_string()
        };
        let b = |k: &str| {
            p.get(k)
                .and_then(|v| v.as_bool())
                .unwrap_or_else(|| panic!("`{k}` missing or not a bool in {p}"))
        };
        let (dphi, trk, ms) = (f("dphi_rad"), f("trk"), f("ms_per_inspiral"));
        assert!(dphi.is_finite(), "{p}");
        assert!((0.0..=1.0).contains(&trk), "{p}");
        assert!(ms.is_finite() && ms > 0.0, "{p}");
        assert!(f("runs") >= 3.0, "at least 3 timing runs: {p}");
        ps.push(P {
            arm: s("arm"),
            window: s("window"),
            dphi,
            ms,
            pareto: b("pareto"),
            lost: b("lost"),
        });
    }
    // the arms, in the order given, labelled as the plain bench labels them
    let aw: Vec<(&str, &str)> = ps
        .iter()
        .map(|p| (p.arm.as_str(), p.window.as_str()))
        .collect();
    assert_eq!(
        aw[..3],
        [
            ("rk4", "isco"),
            ("j2-single+proj", "isco"),
            ("j2-exp", "orbit")
        ]
    );
    // the DOP853 line: six rows, loose to tight, and tighter is more accurate at the ends
    let line: Vec<&P> = ps.iter().filter(|p| p.arm == "dop853").collect();
    let windows: Vec<&str> = line.iter().map(|p| p.window.as_str()).collect();
    assert_eq!(
        windows,
        [
            "rtol 1e-8",
            "rtol 1e-9",
            "rtol 1e-10",
            "rtol 1e-11",
            "rtol 1e-12",
            "rtol 1e-13"
        ]
    );
    assert!(!ps.iter().any(|p| p.arm == "dop853-floor"));
    assert!(line[5].dphi.abs() < 1e-3 * line[0].dphi.abs());
    assert!(line[5].ms > line[0].ms, "rtol 1e-13 cheaper than 1e-8?");
    // RK4 at T_isco is nowhere near the truth: 0.1 rad by 0.1 t_coal
    assert!(
        (0.05..0.2).contains(&ps[0].dphi.abs()),
        "rk4: {}",
        ps[0].dphi
    );

    // ---- the Pareto flags, recomputed: errors raised to the truth's own error (the
    // header's self-error), weak dominance
    let floor: f64 = out
        .split("self-error ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no self-error in the header:\n{out}"));
    let e = |p: &P| p.dphi.abs().max(floor);
    for (i, p) in ps.iter().enumerate() {
        let dominated = ps.iter().enumerate().any(|(k, q)| {
            k != i && !q.lost && e(q) <= e(p) && q.ms <= p.ms && (e(q) < e(p) || q.ms < p.ms)
        });
        assert_eq!(
            p.pareto,
            !p.lost && !dominated,
            "{} {}: pareto flag {} (dominated: {dominated})",
            p.arm,
            p.window,
            p.pareto
        );
    }
    assert!(ps.iter().any(|p| p.pareto), "no point on the front");
    // the cheapest valid point is always on the front
    let cheapest = ps
        .iter()
        .filter(|p| !p.lost)
        .min_by(|a, b| a.ms.total_cmp(&b.ms))
        .unwrap();
    assert!(cheapest.pareto);

    // ---- the table: every point, cheapest first, the front marked and listed
    let rows: Vec<&str> = out
        .lines()
        .skip_while(|l| !l.starts_with("arm "))
        .skip(1)
        .take(ps.len())
        .collect();
    assert_eq!(rows.len(), ps.len(), "{out}");
    let ms_col: Vec<f64> = rows
        .iter()
        .map(|r| {
            let c: Vec<&str> = r.split_whitespace().collect();
            let k = c.iter().position(|x| x.ends_with('%')).unwrap();
            c[k + 2].parse::<f64>().unwrap_or_else(|_| panic!("{r}"))
        })
        .collect();
    assert!(
        ms_col.windows(2).all(|w| w[0] <= w[1]),
        "not sorted by cost:\n{out}"
    );
    assert_eq!(
        rows.iter().filter(|r| r.ends_with("<==")).count(),
        ps.iter().filter(|p| p.pareto).count(),
        "{out}"
    );
    assert!(out.contains("Pareto front, cheapest first: "), "{out}");

    // ---- the PNG
    let b = std::fs::read(t.p("f.png")).unwrap();
    assert!(b.len() > 5000, "f.png is only {} bytes", b.len());
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(t.names(), ["f.json", "f.png"], "temporaries left behind?");
}

#[test]
fn frontier_bad_inputs_are_refused_before_any_work() {
    let t = Tmp::new("bad");
    std::fs::write(t.p("keep.json"), "keep\n").unwrap();
    // --png belongs to --frontier (a usage error)
    let (code, _, err) = run(&t.0, &["bench", "--png", "x.png", "--arm", "rk4@isco"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--frontier"), "{err}");
    // an unwritable PNG or JSON path, checked before the (full, default) run starts
    for (flag, path) in [("--png", "missing/x.png"), ("--json", "missing/x.json")] {
        let s = std::time::Instant::now();
        let (code, out, err) = run(&t.0, &["bench", "--frontier", flag, path]);
        assert_eq!(code, 1, "{flag} {path}: {err}");
        assert!(
            err.contains("sinfonia: error: ") && err.contains(path),
            "{err}"
        );
        assert!(out.is_empty(), "{out}");
        assert!(s.elapsed().as_secs_f64() < 30.0, "the run started first");
    }
    // the PNG and the JSON the same file
    let (code, _, err) = run(
        &t.0,
        &[
            "bench",
            "--frontier",
            "--arm",
            "rk4@isco",
            "--json",
            "keep.json",
            "--png",
            "./keep.json",
        ],
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("twice"), "{err}");
    // bad ids and numbers name the flag and the value
    for (args, needles) in [
        (vec!["--arm", "nope@isco"], vec!["nope", "unknown arm"]),
        (vec!["--arm", "j2-exp@nope"], vec!["window", "nope"]),
        (vec!["--arm", "dop853-floor@0"], vec!["tolerance", "0"]),
        (vec!["--frac", "2"], vec!["frac", "2"]),
        (vec!["--frac", "nan"], vec!["frac", "NaN"]),
        (vec!["--rtol", "1e-300"], vec!["rtol", "1e-300"]),
    ] {
        let mut a = vec![
            "bench",
            "--frontier",
            "--png",
            "f.png",
            "--json",
            "keep.json",
        ];
        a.extend(&args);
        let (code, _, err) = run(&t.0, &a);
        assert_eq!(code, 1, "{args:?}: {err}");
        for n in needles {
            assert!(
                err.contains(n),
                "{args:?}: stderr does not name `{n}`:\n{err}"
            );
        }
    }
    assert_eq!(std::fs::read_to_string(t.p("keep.json")).unwrap(), "keep\n");
    assert_eq!(t.names(), ["keep.json"]);
}
