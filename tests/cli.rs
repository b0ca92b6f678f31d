//! Integration tests of the command line: they run the built binary and check exit codes,
//! that stderr names the problem (flag, field, value, file:line), that nothing panics, that
//! an existing output file survives a failed run and that no temporary or partial files are
//! left behind. Spans are short so the whole file runs in seconds in release.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");
const SENTINEL: &str = "precious content, must survive\n";

mod common;

use common::Tmp;

/// The CLI tests' own checks of a test directory.
impl Tmp {
    /// A file with known content that a failing run must leave alone.
    fn keep(&self, name: &str) -> PathBuf {
        self.write(name, SENTINEL)
    }
    /// Names in the directory (recursively, relative), sorted.
    fn entries(&self) -> Vec<String> {
        fn walk(base: &Path, d: &Path, out: &mut Vec<String>) {
            for e in std::fs::read_dir(d).unwrap() {
                let e = e.unwrap();
                let p = e.path();
                out.push(p.strip_prefix(base).unwrap().display().to_string());
                if p.is_dir() {
                    walk(base, &p, out);
                }
            }
        }
        let mut v = Vec::new();
        walk(&self.0, &self.0, &mut v);
        v.sort();
        v
    }
    /// No temporary files (`.name.tmpPID`, `.sinfonia-probePID`) anywhere in the directory.
    fn assert_no_temporaries(&self) {
        for e in self.entries() {
            let name = Path::new(&e)
                .file_name()
                .unwrap()
                .to_string_lossy()
                .to_string();
            assert!(
                !name.starts_with('.') && !name.contains(".tmp") && !name.contains("probe"),
                "temporary file left behind: {e} (all: {:?})",
                self.entries()
            );
        }
    }
}

struct Out {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    args: String,
}

/// Run the binary in `dir` with `args`.
fn sinfonia(dir: &Path, args: &[&str]) -> Out {
    let o = Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run sinfonia");
    let out = Out {
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        args: args.join(" "),
    };
    assert!(
        !out.stderr.contains("panicked") && !out.stderr.contains("RUST_BACKTRACE"),
        "`sinfonia {}` panicked:\n{}",
        out.args,
        out.stderr
    );
    assert!(
        out.code.is_some(),
        "`sinfonia {}` was killed by a signal:\n{}",
        out.args,
        out.stderr
    );
    out
}

impl Out {
    /// Exit 0.
    fn ok(&self) -> &Self {
        assert_eq!(
            self.code,
            Some(0),
            "`sinfonia {}` failed:\nstdout:\n{}\nstderr:\n{}",
            self.args,
            self.stdout,
            self.stderr
        );
        self
    }
    /// Exit 1 with `sinfonia: error: ...` naming each needle.
    fn error(&self, needles: &[&str]) -> &Self {
        assert_eq!(
            self.code,
            Some(1),
            "`sinfonia {}`: expected exit 1\nstdout:\n{}\nstderr:\n{}",
            self.args,
            self.stdout,
            self.stderr
        );
        assert!(
            self.stderr.contains("sinfonia: error: "),
            "`sinfonia {}`: no error line:\n{}",
            self.args,
            self.stderr
        );
        self.names(needles)
    }
    /// Exit 2 (clap usage error) naming each needle.
    fn usage(&self, needles: &[&str]) -> &Self {
        assert_eq!(
            self.code,
            Some(2),
            "`sinfonia {}`: expected a usage error (exit 2)\nstdout:\n{}\nstderr:\n{}",
            self.args,
            self.stdout,
            self.stderr
        );
        self.names(needles)
    }
    fn names(&self, needles: &[&str]) -> &Self {
        for n in needles {
            assert!(
                self.stderr.contains(n),
                "`sinfonia {}`: stderr does not name `{n}`:\n{}",
                self.args,
                self.stderr
            );
        }
        // a single clear line, not hundreds of digits
        let first = self.stderr.lines().next().unwrap_or("");
        assert!(
            first.len() < 600,
            "`sinfonia {}`: message too long:\n{first}",
            self.args
        );
        self
    }
}

// ------------------------------------------------------------------ helpers for fit specs

/// A fit spec on a short span (0.05 t_coal, one map per orbit): a fit takes about a second.
fn short_spec(extra_fit: &str) -> String {
    format!(
        "name = \"short\"\n\n[system]\nnu = 0.25\nr0 = 100.0\nfrac = 0.05\n\n[data]\nsource = \"truth\"\nkappa = 3e-8\np = 1.0\n\n[model]\narm = \"j2-exp\"\nwindow = \"orbit\"\n{extra_fit}"
    )
}

/// Simulated data for the short spec's system, `--dt 0.02`.
fn simulate_data(t: &Tmp, name: &str, extra: &[&str]) -> PathBuf {
    let mut args = vec![
        "simulate", "--kappa", "3e-8", "--p", "1", "--frac", "0.05", "--dt", "0.02", "--out", name,
    ];
    args.extend_from_slice(extra);
    sinfonia(&t.0, &args).ok();
    t.p(name)
}

/// Rewrite the rows of a `t,phase` CSV.
fn map_rows(text: &str, f: impl Fn(f64, f64) -> Option<(f64, f64)>) -> String {
    let mut s = String::from("t,phase\n");
    for line in text.lines().skip(1) {
        let (a, b) = line.split_once(',').unwrap();
        if let Some((x, y)) = f(a.parse().unwrap(), b.parse().unwrap()) {
            s.push_str(&format!("{x},{y}\n"));
        }
    }
    s
}

// ---------------------------------------------------------------------- every subcommand

#[test]
fn unknown_flags_and_subcommands_are_usage_errors() {
    let t = Tmp::new("flags");
    t.write("s.toml", &short_spec(""));
    for args in [
        vec!["simulate", "--bogus"],
        vec!["bench", "--bogus"],
        vec!["fit", "s.toml", "--bogus"],
        vec!["landscape", "s.toml", "--bogus"],
        vec!["run", "--bogus"],
    ] {
        sinfonia(&t.0, &args).usage(&["--bogus"]);
    }
    sinfonia(&t.0, &["frobnicate"]).usage(&["frobnicate"]);
    sinfonia(&t.0, &[]).usage(&["Usage"]);
    sinfonia(&t.0, &["fit"]).usage(&["SPEC"]);
    sinfonia(&t.0, &["simulate", "--nu"]).usage(&["--nu"]);
    sinfonia(&t.0, &["simulate", "--nu", "abc"]).usage(&["--nu", "abc"]);
    // a forgotten value is a usage error naming the flag, not a silent default
    sinfonia(&t.0, &["simulate", "--nu", "--json"]).usage(&["--nu"]);
    sinfonia(&t.0, &["bench", "--frac", "--list"]).usage(&["--frac"]);
    sinfonia(&t.0, &["bench", "--frac", "x"]).usage(&["--frac", "x"]);
    // nothing was written (no default output of `run`, no landscape PNG)
    assert_eq!(t.entries(), vec!["s.toml".to_string()]);
    sinfonia(&t.0, &["--help"]).ok();
    sinfonia(&t.0, &["simulate", "--help"]).ok();
}

// ---------------------------------------------------------------------------- simulate

#[test]
fn simulate_rejects_out_of_domain_numbers() {
    let t = Tmp::new("simdomain");
    t.keep("keep.csv");
    // (flag, value, extra args, what the message shows)
    let mut cases: Vec<(&str, &str, Vec<&str>, &str)> = Vec::new();
    for v in ["nan", "inf", "-inf", "-1", "0", "1e400", "0.3", "-0"] {
        cases.push(("--nu", v, vec![], "invalid nu"));
    }
    for v in [
        "nan", "inf", "-1", "0", "1e400", "6", "5.9", "-1e-300", "1e300",
    ] {
        cases.push(("--r0", v, vec![], "invalid r0"));
    }
    for v in ["nan", "inf", "-1", "0", "1e400", "1", "1.5"] {
        cases.push(("--frac", v, vec![], "invalid frac"));
    }
    for v in ["nan", "inf", "-1", "0", "1e400", "1", "-1e-300"] {
        cases.push(("--rtol", v, vec![], "invalid rtol"));
    }
    for v in ["nan", "inf", "-1", "0", "1e400", "1e-300"] {
        cases.push(("--dt", v, vec![], "invalid dt"));
    }
    for v in ["nan", "inf", "-1", "1e400"] {
        cases.push(("--kappa", v, vec!["--p", "1"], "invalid kappa"));
    }
    for v in ["nan", "inf", "-inf", "1e400"] {
        cases.push(("--p", v, vec!["--kappa", "1e-8"], "invalid p"));
    }
    for v in ["nan", "inf", "1e400"] {
        cases.push(("--beta", v, vec![], "invalid beta"));
    }
    // --kappa without --p and vice versa: a usage error (exit 2) naming the missing flag
    sinfonia(&t.0, &["simulate", "--kappa", "1e-8", "--out", "keep.csv"]).usage(&["--p"]);
    sinfonia(&t.0, &["simulate", "--p", "1", "--out", "keep.csv"]).usage(&["--kappa"]);
    for (flag, v, extra, needle) in &cases {
        let mut args = vec!["simulate", flag, v, "--frac", "0.01", "--out", "keep.csv"];
        // the case's own --frac comes first; clap keeps the last, so put it after
        if *flag == "--frac" {
            args = vec!["simulate", "--out", "keep.csv", flag, v];
        }
        args.extend(extra.iter());
        let o = sinfonia(&t.0, &args);
        o.error(&[needle]);
        // the value is shown (as parsed: 1e400 is inf, nan is NaN)
        let shown = match *v {
            "nan" => "NaN".to_string(),
            "1e400" | "inf" => "inf".to_string(),
            _ => String::new(),
        };
        if !shown.is_empty() {
            o.names(&[&shown]);
        }
        assert_eq!(
            t.read("keep.csv"),
            SENTINEL,
            "{flag} {v} clobbered the output"
        );
    }
    t.assert_no_temporaries();
    assert_eq!(t.entries(), vec!["keep.csv".to_string()]);
}

#[test]
fn simulate_extreme_values_give_short_messages() {
    let t = Tmp::new("simextreme");
    // no 300-digit numbers in a message; the problem is named
    sinfonia(&t.0, &["simulate", "--dt", "1e-300"]).error(&["dt", "1e-300", "rows"]);
    sinfonia(&t.0, &["simulate", "--r0", "1e300"]).error(&["r0", "1e300"]);
    sinfonia(&t.0, &["simulate", "--nu", "1e-300"]).error(&["rows", "--frac"]);
    assert!(t.entries().is_empty());
}

#[test]
fn simulate_unwritable_output() {
    let t = Tmp::new("simunwritable");
    std::fs::create_dir(t.p("adir")).unwrap();
    for (out, needle) in [
        ("/proc/x", "/proc/x"),
        ("no/such/dir/x.csv", "no/such/dir"),
        ("adir", "directory"),
    ] {
        sinfonia(&t.0, &["simulate", "--frac", "0.01", "--out", out]).error(&[needle]);
        sinfonia(
            &t.0,
            &["simulate", "--frac", "0.01", "--json", "--out", out],
        )
        .error(&[needle]);
    }
    assert_eq!(t.entries(), vec!["adir".to_string()]);
}

#[test]
fn simulate_plunge_and_escape_stop_with_when_and_where() {
    let t = Tmp::new("simplunge");
    t.keep("keep.csv");
    let o = sinfonia(
        &t.0,
        &[
            "simulate", "--kappa", "1e-3", "--p", "1", "--frac", "0.5", "--out", "keep.csv",
        ],
    );
    o.error(&["plunge", "t = ", "r = ", "ISCO"]);
    assert_eq!(t.read("keep.csv"), SENTINEL);
    sinfonia(
        &t.0,
        &[
            "simulate", "--kappa", "1e-3", "--p", "1", "--frac", "0.5", "--out", "new.csv",
        ],
    )
    .error(&["plunge", "t = "]);
    // JSON mode: nothing on stdout, no file
    let o = sinfonia(
        &t.0,
        &[
            "simulate", "--kappa", "1e-3", "--p", "1", "--frac", "0.5", "--json", "--out",
            "new.csv",
        ],
    );
    o.error(&["plunge"]);
    assert!(o.stdout.trim().is_empty(), "{}", o.stdout);
    // to stdout: no partial CSV either
    let o = sinfonia(
        &t.0,
        &["simulate", "--kappa", "1e-3", "--p", "1", "--frac", "0.5"],
    );
    o.error(&["plunge"]);
    assert!(o.stdout.is_empty(), "partial CSV on stdout");
    // an outward radial force is not a physical input (beta >= 0); an inward one falls in
    // and is named as such, with when and where
    let o = sinfonia(
        &t.0,
        &[
            "simulate", "--beta", "-1", "--frac", "0.5", "--out", "keep.csv",
        ],
    );
    o.error(&["invalid beta"]);
    let o = sinfonia(
        &t.0,
        &[
            "simulate", "--beta", "1", "--frac", "0.5", "--out", "keep.csv",
        ],
    );
    o.error(&["fell inward", "t = ", "r = "]);
    assert_eq!(t.read("keep.csv"), SENTINEL);
    t.assert_no_temporaries();
    assert_eq!(t.entries(), vec!["keep.csv".to_string()]);
}

#[test]
fn simulate_happy_path_csv_and_json() {
    let t = Tmp::new("simok");
    t.keep("h.csv"); // replaced atomically by the good run
    let o = sinfonia(
        &t.0,
        &["simulate", "--frac", "0.01", "--out", "h.csv", "--json"],
    );
    o.ok();
    let j: serde_json::Value = serde_json::from_str(&o.stdout).expect("JSON on stdout");
    for k in ["phase_end", "r_end", "t_end", "nfev", "wall_s", "rows"] {
        assert!(j.get(k).is_some(), "JSON lacks {k}: {j}");
    }
    let t_end = j["t_end"].as_f64().unwrap();
    let phase_end = j["phase_end"].as_f64().unwrap();
    let r_end = j["r_end"].as_f64().unwrap();
    assert!(j["nfev"].as_u64().unwrap() > 0);
    assert!(j["wall_s"].as_f64().unwrap() >= 0.0);
    // 0.01 t_coal of the paper's system: t_coal = 5 / (256 * 0.25 * 100^-2.5)
    let t_coal = 5.0 / (256.0 * 0.25 * 100f64.powf(-2.5));
    assert!((t_end - 0.01 * t_coal).abs() < 1e-9 * t_coal, "{t_end}");
    // The phase and radius at the end against the library's truth solved independently here
    // (the paper's system, the vacuum law, the CLI's default rtol 1e-14). Same solver and
    // tolerance, so they agree to round-off: 1e-9 rad on a phase of ~78 rad (and 1e-12 on
    // r ~ 0.99) leaves room for a different step sequence while catching any lost turn or
    // wrong span (one orbit here is ~6 rad).
    let sys = sinfonia::physics::system::System::paper();
    let truth = sinfonia::integrators::truth::Truth::solve(&sys, &sys.vacuum(), t_end, 1e-14)
        .expect("truth solve");
    let (phase_ref, r_ref) = (truth.phase_at(t_end).unwrap(), truth.r_at(t_end).unwrap());
    assert!(
        (phase_end - phase_ref).abs() < 1e-9,
        "phase_end {phase_end} vs truth {phase_ref}"
    );
    assert!(
        (r_end - r_ref).abs() < 1e-12,
        "r_end {r_end} vs truth {r_ref}"
    );

    let csv = t.read("h.csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,phase"));
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let (a, b) = l.split_once(',').expect("two fields");
            (a.parse().unwrap(), b.parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len() as u64, j["rows"].as_u64().unwrap());
    let dt = j["dt"].as_f64().unwrap();
    let expect = (t_end / dt).ceil() as usize + 1;
    assert!(
        rows.len() == expect || rows.len() == expect - 1,
        "{} rows, expected about {expect}",
        rows.len()
    );
    assert_eq!(rows[0], (0.0, 0.0));
    assert!(rows.windows(2).all(|w| w[1].0 > w[0].0), "t not increasing");
    assert!(
        rows.windows(2).all(|w| w[1].1 > w[0].1),
        "phase not increasing"
    );
    let last = rows.last().unwrap();
    assert_eq!(last.0, t_end);
    assert!((last.1 - phase_end).abs() < 1e-9);

    // --dt and CSV on stdout
    let o = sinfonia(&t.0, &["simulate", "--frac", "0.001", "--dt", "0.5"]);
    o.ok();
    let lines: Vec<&str> = o.stdout.lines().collect();
    assert_eq!(lines[0], "t,phase");
    let t_end = 0.001 * t_coal;
    assert_eq!(lines.len() - 1, (t_end / 0.5).ceil() as usize + 1);
    t.assert_no_temporaries();
    assert_eq!(t.entries(), vec!["h.csv".to_string()]);
}

// ------------------------------------------------------------------------------- bench

#[test]
fn bench_list_bad_arms_and_numbers() {
    let t = Tmp::new("bench");
    let o = sinfonia(&t.0, &["bench", "--list"]);
    o.ok();
    assert!(o.stdout.lines().any(|l| l == "j2-exp@isco"), "{}", o.stdout);
    assert!(o.stdout.lines().count() > 5);
    t.keep("keep.json");
    for (arm, needles) in [
        ("nope", vec!["nope", "unknown arm"]),
        ("", vec!["arm", "unknown arm"]),
        ("j2-exp@nope", vec!["window", "nope"]),
        ("j2-exp@-1", vec!["window", "-1"]),
        ("rk45@0", vec!["tolerance", "0"]),
        ("rk45@nan", vec!["tolerance", "nan"]),
        // these printed 300-digit numbers or ran without end
        ("rk45@1e-300", vec!["tolerance", "1e-300"]),
        ("dop853-floor@1e-300", vec!["tolerance", "1e-300"]),
        ("j2-exp@1e-300", vec!["window", "1e-300", "windows"]),
        ("j2-exp1@1e-9orbit", vec!["window", "1e-9orbit", "windows"]),
    ] {
        sinfonia(
            &t.0,
            &[
                "bench",
                "--arm",
                "rk4@isco",
                "--arm",
                arm,
                "--json",
                "keep.json",
            ],
        )
        .error(&needles);
    }
    for v in ["nan", "inf", "-inf", "-1", "0", "1", "1e400"] {
        sinfonia(&t.0, &["bench", "--frac", v, "--json", "keep.json"]).error(&["frac"]);
    }
    for v in ["nan", "inf", "-1", "0", "1e-3", "1e400", "1e-300"] {
        sinfonia(&t.0, &["bench", "--rtol", v, "--json", "keep.json"]).error(&["rtol"]);
    }
    sinfonia(&t.0, &["bench", "--json", "/proc/x.json"]).error(&["/proc/x.json"]);
    sinfonia(&t.0, &["bench", "--json", "missing/x.json"]).error(&["missing"]);
    assert_eq!(t.read("keep.json"), SENTINEL);
    // a short happy run
    let o = sinfonia(
        &t.0,
        &[
            "bench", "--frac", "0.01", "--arm", "rk4@isco", "--json", "b.json",
        ],
    );
    o.ok();
    assert!(o.stdout.contains("rk4"), "{}", o.stdout);
    let j: serde_json::Value = serde_json::from_str(&t.read("b.json")).unwrap();
    assert_eq!(j.as_array().map(|a| a.len()), Some(1));
    t.assert_no_temporaries();
    assert_eq!(
        t.entries(),
        vec!["b.json".to_string(), "keep.json".to_string()]
    );
}

// --------------------------------------------------------------------------------- fit

#[test]
fn fit_rejects_bad_specs_naming_file_line_and_key() {
    let t = Tmp::new("fitspec");
    t.keep("keep.json");
    // unknown key at the top level (line 2) and inside a table
    let text = short_spec("").replacen('\n', "\ncolour = 3\n", 1);
    t.write("unk.toml", &text);
    sinfonia(&t.0, &["fit", "unk.toml", "--json", "keep.json"]).error(&["unk.toml:2", "colour"]);
    let text = format!("{}\n[fit]\nmethod = \"lm\"\nlm_iter = 3\n", short_spec(""));
    let line = text.lines().position(|l| l.starts_with("lm_iter")).unwrap() + 1;
    t.write("unk2.toml", &text);
    sinfonia(&t.0, &["fit", "unk2.toml"]).error(&[&format!("unk2.toml:{line}"), "lm_iter"]);
    // a wrong type names file:line
    t.write(
        "type.toml",
        &short_spec("").replace("kappa = 3e-8", "kappa = \"x\""),
    );
    sinfonia(&t.0, &["fit", "type.toml"]).error(&["type.toml:", "kappa", "f64"]);
    // a syntax error
    t.write("syntax.toml", "name = \n");
    sinfonia(&t.0, &["fit", "syntax.toml"]).error(&["syntax.toml:1"]);
    // a missing table
    t.write("nodata.toml", "name = \"x\"\n");
    sinfonia(&t.0, &["fit", "nodata.toml"]).error(&["nodata.toml", "data"]);
    // missing spec file; a directory as spec
    sinfonia(&t.0, &["fit", "missing.toml", "--json", "keep.json"]).error(&["missing.toml"]);
    std::fs::create_dir(t.p("adir")).unwrap();
    sinfonia(&t.0, &["fit", "adir"]).error(&["adir"]);
    // bounds that exclude every start
    t.write(
        "bounds.toml",
        &short_spec("\n[fit]\nstarts = [[1e-3, 1.0]]\nkappa_bounds = [1e-14, 1e-4]\n"),
    );
    sinfonia(&t.0, &["fit", "bounds.toml", "--json", "keep.json"]).error(&[
        "bounds.toml",
        "fit.starts",
        "exclude every start",
    ]);
    // out-of-domain values name the field and the value
    for (from, to, field, value) in [
        ("frac = 0.05", "frac = nan", "system.frac", "NaN"),
        ("frac = 0.05", "frac = 1.0", "system.frac", "1"),
        ("frac = 0.05", "frac = -inf", "system.frac", "-inf"),
        ("r0 = 100.0", "r0 = 6.0", "r0", "6"),
        ("nu = 0.25", "nu = 0.5", "nu", "0.5"),
        ("r0 = 100.0", "r0 = 1e300", "system.r0", "1e300"),
        ("r0 = 100.0", "r0 = 1e6", "data.dt_isco", "rows"),
        ("kappa = 3e-8", "kappa = inf", "data.kappa", "inf"),
        ("kappa = 3e-8", "kappa = -1.0", "data.kappa", "-1"),
        ("p = 1.0", "p = nan", "data.p", "NaN"),
        (
            "window = \"orbit\"",
            "window = \"-1\"",
            "model.window",
            "-1",
        ),
        ("arm = \"j2-exp\"", "arm = \"rk4\"", "model.arm", "rk4"),
        // these used to panic (capacity overflow) or run without end
        (
            "p = 1.0",
            "p = 1.0\ndt_isco = 1e-300",
            "data.dt_isco",
            "1e-300",
        ),
        (
            "window = \"orbit\"",
            "window = \"1e-300\"",
            "model.window",
            "windows",
        ),
        (
            "window = \"orbit\"",
            "window = \"1e-9orbit\"",
            "model.window",
            "windows",
        ),
        ("p = 1.0", "p = 1.0\nrtol = 1e-300", "data.rtol", "1e-300"),
        ("p = 1.0", "p = 1.0\nrtol = nan", "data.rtol", "NaN"),
        (
            "window = \"orbit\"",
            "window = \"orbit\"\ndirect_rtol = 0.0",
            "model.direct_rtol",
            "0",
        ),
        (
            "p = 1.0",
            "p = 1.0\n[landscape]\nkappa = [1e-8, inf]",
            "landscape.kappa",
            "inf",
        ),
        (
            "p = 1.0",
            "p = 1.0\n[landscape]\np = [nan, 1.0]",
            "landscape.p",
            "NaN",
        ),
    ] {
        let text = short_spec("").replace(from, to);
        assert_ne!(text, short_spec(""));
        t.write("bad.toml", &text);
        sinfonia(&t.0, &["fit", "bad.toml", "--json", "keep.json"])
            .error(&["bad.toml", field, value]);
    }
    // the same on landscape
    sinfonia(&t.0, &["landscape", "unk.toml", "--png", "l.png"]).error(&["unk.toml:2", "colour"]);
    sinfonia(&t.0, &["landscape", "missing.toml"]).error(&["missing.toml"]);
    assert_eq!(t.read("keep.json"), SENTINEL);
    t.assert_no_temporaries();
    assert!(!t.p("l.png").exists() && !t.p("short-landscape.png").exists());
}

#[test]
fn fit_rejects_bad_data_files() {
    let t = Tmp::new("fitdata");
    t.keep("keep.json");
    t.write("s.toml", &short_spec(""));
    let good = simulate_data(&t, "data.csv", &[]);
    let text = std::fs::read_to_string(&good).unwrap();
    let fit = |data: &str| {
        sinfonia(
            &t.0,
            &["fit", "s.toml", "--data", data, "--json", "keep.json"],
        )
    };
    // a missing data file
    fit("nope.csv").error(&["nope.csv", "does not exist"]);
    // ... named by the spec (relative to the spec's directory)
    std::fs::create_dir(t.p("specs")).unwrap();
    let file_spec = short_spec("").replace(
        "source = \"truth\"",
        "source = \"file\"\nfile = \"../nope.csv\"",
    );
    t.write("specs/f.toml", &file_spec);
    let o = sinfonia(&t.0, &["fit", "specs/f.toml"]);
    o.error(&["nope.csv", "cannot read"]);
    assert!(!o.stderr.contains(":0:"), "{}", o.stderr);
    t.write(
        "specs/g.toml",
        &file_spec.replace("../nope.csv", "../data.csv"),
    );
    sinfonia(&t.0, &["fit", "specs/g.toml", "--json", "g.json"]).ok();
    let j: serde_json::Value = serde_json::from_str(&t.read("g.json")).unwrap();
    assert!(
        j["data_source"].as_str().unwrap().ends_with("data.csv"),
        "{j}"
    );
    // a failed fit leaves no (empty) output directory behind
    sinfonia(
        &t.0,
        &["fit", "s.toml", "--data", "nope.csv", "--out", "od"],
    )
    .error(&["nope.csv"]);
    t.write("nonnum0.csv", "t,phase\n0,0\n0.1,abc\n");
    sinfonia(
        &t.0,
        &["fit", "s.toml", "--data", "nonnum0.csv", "--out", "od"],
    )
    .error(&["nonnum0.csv:3"]);
    assert!(
        !t.p("od").exists(),
        "a failed fit left its output directory"
    );
    std::fs::create_dir(t.p("mine")).unwrap();
    sinfonia(
        &t.0,
        &["fit", "s.toml", "--data", "nonnum0.csv", "--out", "mine"],
    )
    .error(&["nonnum0.csv:3"]);
    assert!(
        t.p("mine").is_dir(),
        "a failed fit removed the user's directory"
    );
    // not starting at t = 0
    t.write("shifted.csv", &map_rows(&text, |a, b| Some((a + 1.0, b))));
    fit("shifted.csv").error(&["shifted.csv", "t = 1", "t = 0"]);
    // less than 5 orbits (2 pi each in these units)
    t.write(
        "short.csv",
        &map_rows(&text, |a, b| (a < 4.0 * 6.3).then_some((a, b))),
    );
    fit("short.csv").error(&["short.csv", "orbits", "5 orbits"]);
    // non-numeric and non-finite fields: file:line
    t.write("nonnum.csv", "# my data\nt,phase\n0,0\n0.1,abc\n");
    fit("nonnum.csv").error(&["nonnum.csv:4", "abc"]);
    t.write("nonfin.csv", "t,phase\n0,0\n0.1,0.1\n0.2,inf\n");
    fit("nonfin.csv").error(&["nonfin.csv:4", "inf"]);
    t.write("header.csv", "time,phase\n0,0\n");
    fit("header.csv").error(&["header.csv:1", "t,phase"]);
    t.write("fields.csv", "t,phase\n0,0,1\n");
    fit("fields.csv").error(&["fields.csv:2", "fields"]);
    t.write("empty.csv", "");
    fit("empty.csv").error(&["empty.csv", "header"]);
    t.write("dup.csv", "t,phase\n0,0\n0.1,0.1\n0.1,0.2\n");
    fit("dup.csv").error(&["dup.csv:4", "increase"]);
    // a phase offset at t = 0
    t.write("offset.csv", &map_rows(&text, |a, b| Some((a, b + 1.0))));
    fit("offset.csv").error(&["offset.csv", "phase at t = 0"]);
    // phase at twice the rate (e.g. the GW phase instead of the orbital phase)
    t.write("double.csv", &map_rows(&text, |a, b| Some((a, 2.0 * b))));
    fit("double.csv").error(&["double.csv", "do not match the spec's system"]);
    // a retrograde (clockwise) phase
    t.write("retro.csv", &map_rows(&text, |a, b| Some((a, -b))));
    fit("retro.csv").error(&["retro.csv", "do not match the spec's system"]);
    // times in units of M instead of sqrt(r0^3/M)
    t.write("units.csv", &map_rows(&text, |a, b| Some((a * 1000.0, b))));
    fit("units.csv").error(&["units.csv", "do not match the spec's system"]);
    // another system: r0 = 30 instead of the spec's 100
    sinfonia(
        &t.0,
        &[
            "simulate", "--nu", "0.25", "--r0", "30", "--frac", "0.3", "--out", "r30.csv",
        ],
    )
    .ok();
    fit("r30.csv").error(&["r30.csv", "do not match the spec's system", "r0 = 100"]);
    // r0 = 30 over only 0.05 of its t_coal: too short, said so
    sinfonia(
        &t.0,
        &[
            "simulate", "--nu", "0.25", "--r0", "30", "--frac", "0.05", "--out", "r30s.csv",
        ],
    )
    .ok();
    fit("r30s.csv").error(&["r30s.csv", "5 orbits"]);
    // landscape checks the data the same way
    sinfonia(
        &t.0,
        &[
            "landscape",
            "s.toml",
            "--data",
            "nope.csv",
            "--png",
            "l.png",
        ],
    )
    .error(&["nope.csv", "does not exist"]);
    sinfonia(
        &t.0,
        &[
            "landscape",
            "s.toml",
            "--data",
            "nonnum.csv",
            "--png",
            "l.png",
        ],
    )
    .error(&["nonnum.csv:4"]);
    sinfonia(
        &t.0,
        &[
            "landscape",
            "s.toml",
            "--data",
            "double.csv",
            "--png",
            "l.png",
        ],
    )
    .error(&["double.csv", "do not match"]);
    assert!(!t.p("l.png").exists() && !t.p("l.csv").exists());
    assert_eq!(t.read("keep.json"), SENTINEL);
    t.assert_no_temporaries();
}

#[test]
fn fit_unwritable_outputs_and_plunging_data() {
    let t = Tmp::new("fitout");
    t.write("s.toml", &short_spec(""));
    sinfonia(&t.0, &["fit", "s.toml", "--json", "/proc/x.json"]).error(&["/proc/x.json"]);
    sinfonia(&t.0, &["fit", "s.toml", "--json", "no/dir/x.json"]).error(&["no/dir"]);
    sinfonia(&t.0, &["fit", "s.toml", "--out", "/proc/x"]).error(&["/proc/x"]);
    t.keep("keep.json");
    // --out naming an existing file: refused, the file kept
    sinfonia(&t.0, &["fit", "s.toml", "--out", "keep.json"]).error(&["keep.json"]);
    assert_eq!(t.read("keep.json"), SENTINEL);
    // the spec's injected drag plunges the synthesised data before the span ends
    t.write(
        "plunge.toml",
        &short_spec("").replace("kappa = 3e-8", "kappa = 1e-3"),
    );
    sinfonia(&t.0, &["fit", "plunge.toml", "--json", "keep.json"]).error(&[
        "short",
        "plunge",
        "t = ",
        "r = ",
        "system.frac",
    ]);
    assert_eq!(t.read("keep.json"), SENTINEL);
    t.assert_no_temporaries();
    assert_eq!(t.entries(), vec!["keep.json", "plunge.toml", "s.toml"]);
}

#[test]
fn fit_end_to_end_on_a_users_data_file() {
    let t = Tmp::new("fitok");
    t.write("s.toml", &short_spec(""));
    simulate_data(&t, "data.csv", &[]);
    t.keep("res.json"); // replaced by the result
    let o = sinfonia(
        &t.0,
        &[
            "fit", "s.toml", "--data", "data.csv", "--json", "res.json", "--out", "od",
        ],
    );
    o.ok();
    assert!(o.stdout.contains("kappa = "), "{}", o.stdout);
    assert!(o.stdout.contains("verdict"), "{}", o.stdout);
    let j: serde_json::Value = serde_json::from_str(&t.read("res.json")).unwrap();
    let kappa = j["kappa"].as_f64().unwrap();
    let p = j["p"].as_f64().unwrap();
    // Against the injection (kappa = 3e-8, p = 1). Measured: kappa 2.978e-8 (rel. error
    // 7.4e-3), so 2e-2 is a 2.7x margin. Over 0.05 t_coal r moves only ~5%, so kappa r^-p
    // hardly sees p: p is loosely constrained (measured 2.23); the bound 1.5 on |p - 1|
    // catches a fit that ran to a bound (or a p of the wrong sign) without claiming more.
    assert!(
        (kappa / 3e-8 - 1.0).abs() < 2e-2,
        "kappa {kappa} vs 3e-8: {j}"
    );
    assert!((p - 1.0).abs() < 1.5, "p {p} vs 1: {j}");
    // residual vs the floor at the fit (vacuum model vs vacuum truth): measured 0.0988;
    // in-class needs the residual below the floor, and 0.2 keeps a 2x margin on the
    // measured ratio. The reported ratio is residual / floor_at_fit (to round-off, 1e-9).
    let ratio = j["ratio"].as_f64().unwrap();
    assert!(ratio < 0.2, "residual/floor {ratio}: {j}");
    let floor = j["floor_at_fit_rms_rad"].as_f64().unwrap();
    assert!(
        (ratio / (j["residual_rms_rad"].as_f64().unwrap() / floor) - 1.0).abs() < 1e-9,
        "ratio is not residual/floor_at_fit: {j}"
    );
    // the drag is found: the residual is far below the data's departure from the vacuum
    let (res, signal) = (
        j["residual_rms_rad"].as_f64().unwrap(),
        j["signal_rms_rad"].as_f64().unwrap(),
    );
    assert!(res < 0.1 * signal, "residual {res} vs signal {signal}");
    assert!(j["data_source"].as_str().unwrap().contains("data.csv"));
    assert!(j["injection"].is_null());
    assert!(j["windows"].as_u64().unwrap() > 10);
    assert!(j["verdict"].is_string());
    // the convergence of the best run and of each start is reported
    assert_eq!(j["converged"].as_bool(), Some(true), "{j}");
    assert!(j["starts"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["converged"].is_boolean() && s["adapted"].is_boolean()));
    for f in [
        "od/short.json",
        "od/short-dephasing.png",
        "od/short-residual.png",
    ] {
        assert!(t.p(f).is_file(), "{f} missing: {:?}", t.entries());
    }
    t.assert_no_temporaries();
}

#[test]
fn fit_where_the_forward_model_loses_the_orbit_warns_without_crashing() {
    let t = Tmp::new("fitlose");
    simulate_data(&t, "data.csv", &[]);
    // a start at a drag so strong that the forward model cannot hold the orbit (the shift
    // entry: the generator entry fails at the start itself, which LM reports as an error)
    t.write(
        "lose.toml",
        &short_spec(
            "entry = \"shift\"\n\n[fit]\nmethod = \"lm\"\nstarts = [[1e-3, 1.0]]\nkappa_bounds = [1e-14, 1e-2]\nlm_iters = 3\n",
        ),
    );
    let o = sinfonia(
        &t.0,
        &["fit", "lose.toml", "--data", "data.csv", "--json", "r.json"],
    );
    o.ok();
    assert!(
        (o.stdout.to_lowercase() + &o.stderr.to_lowercase()).contains("warning"),
        "no warning:\n{}\n{}",
        o.stdout,
        o.stderr
    );
    let j: serde_json::Value = serde_json::from_str(&t.read("r.json")).unwrap();
    assert!(j["failed_evaluations"].as_u64().unwrap() > 0, "{j}");
    t.assert_no_temporaries();
}

// --------------------------------------------------------------------------- landscape

#[test]
fn landscape_bad_grid_and_outputs() {
    let t = Tmp::new("land");
    t.write("s.toml", &short_spec(""));
    t.keep("keep.png");
    t.keep("keep.csv");
    for g in [
        "1x1",
        "3",
        "axb",
        "3x",
        "x3",
        "401x3",
        "3x401",
        "0x0",
        "-3x3",
        "3x-3",
        "",
        "99999999999999999999x3",
        "3x3x3",
        "2.5x3",
    ] {
        sinfonia(
            &t.0,
            &[
                "landscape",
                "s.toml",
                "--grid",
                g,
                "--png",
                "keep.png",
                "--csv",
                "keep.csv",
            ],
        )
        .usage(&["sinfonia: error:", "grid", &format!("= {g}:")]);
        sinfonia(&t.0, &["run", "--grid", g, "--out", "rundir"]).usage(&["grid"]);
    }
    assert!(
        !t.p("rundir").exists(),
        "run created its output before validating"
    );
    sinfonia(&t.0, &["landscape", "s.toml", "--png", "/nonexist/a.png"]).error(&["/nonexist"]);
    sinfonia(
        &t.0,
        &[
            "landscape",
            "s.toml",
            "--png",
            "ok.png",
            "--csv",
            "/proc/x.csv",
        ],
    )
    .error(&["/proc/x.csv"]);
    sinfonia(&t.0, &["run", "--out", "/proc/x"]).error(&["/proc/x"]);
    assert_eq!(t.read("keep.png"), SENTINEL);
    assert_eq!(t.read("keep.csv"), SENTINEL);
    t.assert_no_temporaries();
    assert_eq!(t.entries(), vec!["keep.csv", "keep.png", "s.toml"]);
    // a small happy run on a user's file
    simulate_data(&t, "data.csv", &[]);
    let o = sinfonia(
        &t.0,
        &[
            "landscape",
            "s.toml",
            "--data",
            "data.csv",
            "--grid",
            "3x3",
            "--png",
            "l.png",
        ],
    );
    o.ok();
    assert!(o.stdout.contains("grid minimum"), "{}", o.stdout);
    let csv = t.read("l.csv");
    assert!(csv.lines().count() >= 10, "{csv}");
    assert!(std::fs::metadata(t.p("l.png")).unwrap().len() > 100);
    // a grid where the forward model loses the orbit everywhere: a warning, no crash
    t.write(
        "lost.toml",
        &short_spec("\n[landscape]\nkappa = [1e-2, 1e-1]\np = [0.0, 1.0]\n"),
    );
    let o = sinfonia(
        &t.0,
        &[
            "landscape",
            "lost.toml",
            "--data",
            "data.csv",
            "--grid",
            "2x2",
            "--png",
            "lost.png",
        ],
    );
    o.ok();
    assert!(o.stderr.contains("warning"), "{}", o.stderr);
    assert!(!o.stdout.contains("kappa = NaN"), "{}", o.stdout);
    t.assert_no_temporaries();
}
