//! Messages that must say the true cause (issue 29, item 13), end to end with the binary:
//! `sigma = "column"` with `--data`, a strong synthesised drag, the span warning of a
//! physical-units file, a file's ignored sigma column, a sampler with every parameter fixed,
//! and a one-injection campaign merge.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

mod common;
use common::{run_bin, Out, Tmp};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn run(args: &[&str]) -> Out {
    run_bin(Command::new(BIN).args(args), &format!("{args:?}"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A history `t,phase,sigma` of sample-short's system (10% of t_coal, kappa = 3e-6, sigma
/// 1e-2) from `sinfonia simulate`.
fn noisy_history(t: &Tmp) -> PathBuf {
    let csv = t.p("d.csv");
    let o = run(&[
        "simulate",
        "--kappa",
        "3e-6",
        "--p",
        "1",
        "--frac",
        "0.1",
        "--noise",
        "1e-2",
        "--out",
        s(&csv),
    ]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(std::fs::read_to_string(&csv)
        .unwrap()
        .contains("t,phase,sigma"));
    csv
}

/// `sigma = "column"` with `source = "truth"` is refused only where no `--data` replaces
/// the source (it was refused at parse time as "synthesised data have no sigma column"
/// even with --data), and the message says --data would do; with --data it samples.
#[test]
fn a_sigma_column_is_taken_from_data() {
    let t = Tmp::new("msg-column");
    let csv = noisy_history(&t);
    let text = std::fs::read_to_string(fixture("sample-short.toml"))
        .unwrap()
        .replace("sigma = 1e-2", "sigma = \"column\"")
        .replace("max_steps = 300", "max_steps = 60");
    let spec = t.write("col.toml", &text);
    let o = run(&["sample", s(&spec), "--data", s(&csv), "--out", s(&t.p("a"))]);
    assert_eq!(o.code, Some(0), "{}\n{}", o.stdout, o.stderr);
    let o = run(&["sample", s(&spec), "--out", s(&t.p("b"))]);
    assert_eq!(o.code, Some(1), "{}", o.stdout);
    for w in ["noise.sigma", "synthesised", "--data"] {
        assert!(o.stderr.contains(w), "{w:?}: {}", o.stderr);
    }
    assert!(!t.p("b").exists());
}

/// A numeric `[noise] sigma` overrides a file's sigma column: said in a warning (it was
/// silent); a file without the column gets no such warning.
#[test]
fn an_ignored_sigma_column_is_warned() {
    let t = Tmp::new("msg-ignored");
    let csv = noisy_history(&t);
    let spec = fixture("sample-short.toml");
    let o = run(&["fit", s(&spec), "--data", s(&csv)]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(
        o.stderr
            .contains("d.csv: its sigma column is ignored: [noise] sigma is a number"),
        "{}",
        o.stderr
    );
    let bare = t.p("bare.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut out = String::new();
    for l in text.lines() {
        if l.starts_with('#') {
            out.push_str(l);
        } else {
            out.push_str(l.rsplit_once(',').unwrap().0);
        }
        out.push('\n');
    }
    std::fs::write(&bare, out).unwrap();
    let o = run(&["fit", s(&spec), "--data", s(&bare)]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(!o.stderr.contains("sigma column"), "{}", o.stderr);
}

/// A strong synthesised drag (kappa = 3e-4 at 4% of t_coal, inside kappa_bounds) moves the
/// first orbits by 0.15 rad; it used to be refused as "the data do not match the spec's
/// system ... check the units". Synthesised data are the spec's system: the fit runs and
/// recovers the injection.
#[test]
fn a_strong_synthesised_drag_is_not_blamed_on_units() {
    let t = Tmp::new("msg-strong");
    let text = std::fs::read_to_string(fixture("campaign-short.toml")).unwrap();
    let text = text[..text.find("[prior]").unwrap()]
        .replace("kappa = 2e-5", "kappa = 3e-4")
        .replace("starts = [[2e-5, 1.0]]", "starts = [[3e-4, 1.0]]");
    assert!(text.contains("kappa = 3e-4") && text.contains("kappa_bounds = [1e-9, 1e-3]"));
    for (tag, t2) in [
        ("noisy", text.clone()),
        ("clean", text.replace("[noise]\nsigma = 1e-2\n", "")),
    ] {
        let spec = t.write(&format!("{tag}.toml"), &t2);
        let json = t.p(&format!("{tag}.json"));
        let o = run(&["fit", s(&spec), "--json", s(&json)]);
        assert_eq!(o.code, Some(0), "{tag}: {}", o.stderr);
        assert!(!o.stderr.contains("units"), "{tag}: {}", o.stderr);
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let k = j["kappa"].as_f64().unwrap();
        assert!((k / 3e-4 - 1.0).abs() < 1e-2, "{tag}: kappa {k}");
    }
}

/// The span warning of a physical-units file states the span in seconds, the file's unit
/// (it was in code units: 312.5 for 4.31 s).
#[test]
fn a_physical_span_warning_is_in_seconds() {
    let t = Tmp::new("msg-span");
    let csv = t.p("p.csv");
    let o = run(&[
        "simulate",
        "--units",
        "physical",
        "--mass",
        "2.8",
        "--frac",
        "0.05",
        "--kappa",
        "3e-6",
        "--p",
        "1",
        "--out",
        s(&csv),
    ]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let spec = t.write(
        "p.toml",
        "name = \"p\"\n[system]\nunits = \"physical\"\nmass = 2.8\nnu = 0.25\nr0 = 100.0\nfrac = 0.04\n\
         [data]\nsource = \"truth\"\nphase = \"gw\"\nkappa = 3e-6\np = 1.0\ndt_isco = 1.0\n\
         [fit]\nstarts = [[3e-6, 1.0]]\n",
    );
    let o = run(&["fit", s(&spec), "--data", s(&csv)]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let w = o
        .stderr
        .lines()
        .find(|l| l.contains("past the spec's span"))
        .unwrap_or_else(|| panic!("no span warning: {}", o.stderr));
    // the span in s: 0.04 t_coal = 0.04 x 7812.5 T_u, T_u = sqrt(r0^3 / M) G M / c^3
    let t_u = 2.8 * 4.925490947641267e-6 * 1000.0;
    let want = 0.04 * 7812.5 * t_u;
    let got: f64 = w
        .split("t > ")
        .nth(1)
        .and_then(|r| r.split_once(" s = "))
        .and_then(|(n, _)| n.parse().ok())
        .unwrap_or_else(|| panic!("no span in s: {w}"));
    assert!((got / want - 1.0).abs() < 1e-5, "{w}: {got} s vs {want} s");
    // the rows counted past it are those with t > the span in s
    let text = std::fs::read_to_string(&csv).unwrap();
    let past = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('t'))
        .filter(|l| l.split(',').next().unwrap().parse::<f64>().unwrap() > want * (1.0 + 1e-9))
        .count();
    assert!(w.contains(&format!(": {past} of ")), "{w}: {past}");
}

/// Every parameter fixed by its prior: refused before any work, naming them (it ran a
/// sampler of nothing and failed at the corner plot, naming the staging directory).
#[test]
fn a_sampler_with_every_parameter_fixed_is_refused_up_front() {
    let t = Tmp::new("msg-fixed");
    let text = std::fs::read_to_string(fixture("sample-short.toml")).unwrap().replace(
        "kappa = { dist = \"log-uniform\", min = 1e-9, max = 1e-5 }\np = { dist = \"uniform\", min = -2.0, max = 6.0 }",
        "kappa = { dist = \"fixed\", value = 3e-6 }\np = { dist = \"fixed\", value = 1.0 }\n\
         phi0 = { dist = \"fixed\", value = 0.0 }\ntime_scale = { dist = \"fixed\", value = 1.0 }\n\
         eps = { dist = \"fixed\", value = 2.5e-6 }",
    );
    assert!(text.contains("eps = { dist = \"fixed\""));
    let spec = t.write("fixed.toml", &text);
    let o = run(&["sample", s(&spec), "--out", s(&t.p("o"))]);
    assert_eq!(o.code, Some(1), "{}", o.stdout);
    assert!(
        o.stderr.contains("nothing to sample")
            && o.stderr.contains("kappa, p, phi0, time_scale, eps fixed"),
        "{}",
        o.stderr
    );
    assert!(!o.stderr.contains(".tmp"), "{}", o.stderr);
    assert_eq!(t.names(), vec!["fixed.toml"]);
}

/// A one-injection merge has no pull standard deviation: `-` in stdout and null in
/// merged.json (it printed 0.000); two injections give a number.
#[test]
fn a_one_injection_merge_has_no_pull_std() {
    let t = Tmp::new("msg-merge");
    let spec = fixture("campaign-short.toml");
    for (n, defined) in [("1", false), ("2", true)] {
        let dir = t.p(&format!("c{n}"));
        let o = run(&["campaign", s(&spec), "--injections", n, "--out", s(&dir)]);
        assert_eq!(o.code, Some(0), "{}", o.stderr);
        let o = run(&["campaign", "merge", s(&dir)]);
        assert_eq!(o.code, Some(0), "{}", o.stderr);
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("merged.json")).unwrap())
                .unwrap();
        for p in m["params"].as_array().unwrap() {
            assert_eq!(p["pull_std"].is_f64(), defined, "{n}: {p}");
            assert_eq!(p["pull_std"].is_null(), !defined, "{n}: {p}");
        }
        let row = o
            .stdout
            .lines()
            .find(|l| l.trim_start().starts_with("kappa"))
            .unwrap();
        let cols: Vec<&str> = row.split_whitespace().collect();
        // param, KS D, KS p, mean err, mean rel err, pull mean, pull std, ...
        assert_eq!(cols[6] == "-", !defined, "{n}: {row}");
    }
}

/// A spec stored as the campaign's manifest path (`DIR/campaign.json` with `--out DIR`) was
/// read as a broken manifest, with the advice to delete it: the spec. Now both `campaign`
/// and `campaign sbatch` refuse it naming the spec and the manifest, and the spec's bytes
/// are untouched; the same spec elsewhere runs.
#[test]
fn a_spec_at_the_manifests_path_is_not_advised_deleted() {
    let t = Tmp::new("msg-manifest-spec");
    let dir = t.p("c");
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("campaign.json");
    let bytes = std::fs::read(fixture("campaign-short.toml")).unwrap();
    std::fs::write(&spec, &bytes).unwrap();
    for args in [
        vec!["campaign", s(&spec), "--injections", "1", "--out", s(&dir)],
        vec![
            "campaign",
            "sbatch",
            s(&spec),
            "--shards",
            "1",
            "--injections",
            "1",
            "--out",
            s(&dir),
        ],
    ] {
        let o = run(&args);
        assert_eq!(o.code, Some(1), "{args:?}: {}", o.stderr);
        assert!(
            o.stderr
                .contains("is where this campaign keeps its manifest")
                && !o.stderr.contains("delete it"),
            "{}",
            o.stderr
        );
        assert_eq!(std::fs::read(&spec).unwrap(), bytes, "the spec was changed");
        assert!(!dir.join("injections").exists() && !dir.join("slurm").exists());
    }
    let elsewhere = t.p("other");
    let o = run(&[
        "campaign",
        s(&spec),
        "--injections",
        "1",
        "--out",
        s(&elsewhere),
    ]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(elsewhere.join("campaign.json").exists());
}
