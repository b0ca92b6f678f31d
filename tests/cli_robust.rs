//! Robustness of the command line (issue 10, items 6, 7, 9, 12, 15, 16, 17): a closed or
//! full stdout, signals and temporaries, read-only targets and outputs naming inputs, bench
//! ids, usage errors, plunge messages, the default `--dt`, the J2K cache warning.

use sinfonia::output::{refuse_overwrite_inputs, remove_stale_temporaries, StagedDir};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

mod common;

use common::Tmp;

impl Tmp {
    fn temporaries(&self) -> Vec<String> {
        self.names()
            .into_iter()
            .filter(|n| n.contains(".tmp"))
            .collect()
    }
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit `code`, stderr `sinfonia: error: ...` holding every needle, no panic.
fn expect_error(o: &Output, code: i32, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {e}");
    assert!(e.starts_with("sinfonia: error: "), "no prefix: {e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "{n:?} missing in: {e}");
    }
}

// ---- item 7: stdout -------------------------------------------------------------------

#[test]
fn full_stdout_exits_1_with_a_message() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = Command::new(BIN)
        .args(["bench", "--list"])
        .stdout(Stdio::from(full))
        .output()
        .unwrap();
    expect_error(&o, 1, &["cannot write to standard output", "No space left"]);
}

#[test]
fn closed_stdout_exits_1_and_the_file_is_written_first() {
    let t = Tmp::new("pipe");
    let mut child = Command::new(BIN)
        .args(["simulate", "--frac", "0.05", "--json", "--out", "h.csv"])
        .current_dir(&t.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away before anything is written
    let o = child.wait_with_output().unwrap();
    expect_error(&o, 1, &["cannot write to standard output", "broken pipe"]);
    let csv = std::fs::read_to_string(t.p("h.csv")).unwrap();
    assert!(csv.starts_with("t,phase\n") && csv.lines().count() > 100);
    assert!(t.temporaries().is_empty(), "{:?}", t.names());
}

/// Both stdout and stderr closed before anything is written: the error has nowhere to go,
/// and the run still exits 1 with the file written (it exited 101, a panic in `eprintln!`).
#[test]
fn closed_stdout_and_stderr_exit_1_not_a_panic() {
    let t = Tmp::new("pipe2");
    let mut child = Command::new(BIN)
        .args(["simulate", "--frac", "0.05", "--json", "--out", "h.csv"])
        .current_dir(&t.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "{status:?}");
    let csv = std::fs::read_to_string(t.p("h.csv")).unwrap();
    assert!(csv.starts_with("t,phase\n") && csv.lines().count() > 100);
}

// ---- item 9: signals and temporaries --------------------------------------------------

/// Send `sig` to the child as soon as `ready` holds (or after `max`), return its output.
fn signal_when(
    mut child: std::process::Child,
    sig: &str,
    max: Duration,
    ready: impl Fn() -> bool,
) -> Output {
    let t0 = Instant::now();
    while !ready() && t0.elapsed() < max {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = Command::new("kill")
        .arg(sig)
        .arg(child.id().to_string())
        .status();
    child.wait_with_output().unwrap()
}

/// A large CSV (about 110 MB) signalled once its temporary exists (the handler is installed
/// long before; a fixed sleep raced the whole job on a loaded machine): exit `code` with
/// nothing left, or, where the write won the race, the whole file and nothing else.
fn interrupted_while_writing(tag: &str, sig: &str, code: i32, name: &str) {
    let t = Tmp::new(tag);
    let child = Command::new(BIN)
        .args([
            "simulate", "--frac", "0.5", "--dt", "0.001", "--out", "big.csv",
        ])
        .current_dir(&t.0)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let o = signal_when(child, sig, Duration::from_secs(60), || {
        !t.temporaries().is_empty()
    });
    let e = stderr(&o);
    if o.status.code() == Some(0) {
        assert_eq!(t.names(), vec!["big.csv".to_string()]);
    } else {
        assert_eq!(o.status.code(), Some(code), "{e}");
        assert!(e.contains(&format!("interrupted by {name}")), "{e}");
        assert!(t.names().is_empty(), "{:?}", t.names());
    }
}

#[test]
fn sigint_while_writing_removes_the_temporary_and_exits_130() {
    interrupted_while_writing("sigint", "-INT", 130, "SIGINT");
}

#[test]
fn sigterm_while_writing_exits_143_and_leaves_nothing() {
    interrupted_while_writing("sigterm", "-TERM", 143, "SIGTERM");
}

#[test]
fn stale_temporary_of_a_dead_pid_is_removed_by_the_next_write() {
    let t = Tmp::new("stale");
    // PIDs above the kernel's maximum (2^22) are never alive
    let dead = t.p(".h.csv.tmp4999999");
    let dead_png = t.p(".h.csv.tmp4999998.png");
    let live = t.p(&format!(".h.csv.tmp{}", std::process::id()));
    let other = t.p(".other.csv.tmp4999999");
    for p in [&dead, &dead_png, &live, &other] {
        std::fs::write(p, "partial").unwrap();
    }
    let o = run_in(&t.0, &["simulate", "--frac", "0.01", "--out", "h.csv"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!dead.exists() && !dead_png.exists(), "{:?}", t.names());
    assert!(live.exists(), "a live process's temporary was removed");
    assert!(other.exists(), "another target's temporary was removed");
    // the library call alone, on a staged directory of a dead PID
    let d = t.p(".run.tmp4999999");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(d.join("a.json"), "{}").unwrap();
    remove_stale_temporaries(&t.p("run"));
    assert!(!d.exists());
}

#[test]
fn staged_dir_appears_whole_or_not_at_all() {
    let t = Tmp::new("staged");
    let target = t.p("out");
    // dropped uncommitted (a failed run): nothing appears
    {
        let s = StagedDir::new(&target).unwrap();
        std::fs::write(s.file("a.json"), "1").unwrap();
        assert!(s.path().exists());
    }
    assert_eq!(t.names(), Vec::<String>::new());
    // committed: the set appears
    let s = StagedDir::new(&target).unwrap();
    std::fs::write(s.file("a.json"), "1").unwrap();
    std::fs::write(s.file("b.png"), "2").unwrap();
    s.commit().unwrap();
    assert_eq!(t.names(), vec!["out".to_string()]);
    // over an existing directory: same names replaced, other files kept
    std::fs::write(target.join("notes.txt"), "mine").unwrap();
    let s = StagedDir::new(&target).unwrap();
    std::fs::write(s.file("a.json"), "new").unwrap();
    assert_eq!(std::fs::read_to_string(target.join("a.json")).unwrap(), "1");
    s.commit().unwrap();
    let read = |n: &str| std::fs::read_to_string(target.join(n)).unwrap();
    assert_eq!(read("a.json"), "new");
    assert_eq!(read("b.png"), "2");
    assert_eq!(read("notes.txt"), "mine");
    assert_eq!(t.names(), vec!["out".to_string()]);
    // a file where the directory should be
    std::fs::write(t.p("plain"), "x").unwrap();
    assert!(StagedDir::new(&t.p("plain")).is_err());
}

// ---- item 12: read-only targets, outputs naming inputs --------------------------------

#[test]
fn read_only_json_target_is_refused_before_the_work() {
    use std::os::unix::fs::PermissionsExt;
    let t = Tmp::new("ro");
    let ro = t.p("ro.json");
    std::fs::write(&ro, "keep").unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o444)).unwrap();
    let t0 = Instant::now();
    let o = run_in(
        &t.0,
        &[
            "bench", "--arm", "rk4@isco", "--frac", "0.5", "--json", "ro.json",
        ],
    );
    expect_error(&o, 1, &["ro.json", "exists and is read-only"]);
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "refused only after the work"
    );
    assert_eq!(std::fs::read_to_string(&ro).unwrap(), "keep");
    // the library's atomic write refuses it too
    let e = sinfonia::output::atomic_write(&ro, b"x").unwrap_err();
    assert!(e.to_string().contains("read-only"), "{e}");
}

#[test]
fn outputs_naming_inputs_or_each_other_are_refused() {
    let t = Tmp::new("inputs");
    let spec = t.p("spec.toml");
    std::fs::write(&spec, "x").unwrap();
    let via_dot = t.0.join(".").join("spec.toml");
    let e = refuse_overwrite_inputs(&[&via_dot], &[&spec]).unwrap_err();
    assert!(e.to_string().contains("it is the input"), "{e}");
    let (a, b) = (t.p("x.png"), t.0.join(".").join("x.png")); // neither exists yet
    let e = refuse_overwrite_inputs(&[&a, &b], &[&spec]).unwrap_err();
    assert!(e.to_string().contains("name the same file"), "{e}");
    refuse_overwrite_inputs(&[&t.p("a.csv"), &t.p("a.png")], &[&spec]).unwrap();
}

// ---- item 6: plunge messages ----------------------------------------------------------

#[test]
fn plunge_message_names_the_accumulated_phase() {
    let t = Tmp::new("plunge");
    let o = run_in(
        &t.0,
        &["simulate", "--kappa", "1e-4", "--p", "1", "--frac", "0.5"],
    );
    expect_error(&o, 1, &["plunge", "accumulated phase"]);
    let e = stderr(&o);
    let phase: f64 = e
        .split("accumulated phase ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no phase in {e}"));
    // the truth's phase just before the plunge (t = 2093.75) is 4387.4 rad
    assert!(phase > 4387.0 && phase < 4500.0, "{e}");
}

// ---- item 15: bench ids ---------------------------------------------------------------

#[test]
fn bench_ids_without_window_or_with_empty_parts_are_errors() {
    let t = Tmp::new("ids");
    for (id, needle) in [
        ("j2-exp@", "nothing after '@'"),
        ("j2-exp", "needs its window"),
        ("j2-exp:@orbit", "empty option"),
        ("@isco", "no arm before '@'"),
        ("rk45@", "nothing after '@'"),
    ] {
        let o = run_in(&t.0, &["bench", "--arm", id, "--frac", "0.001"]);
        expect_error(&o, 1, &[needle]);
        assert!(stderr(&o).contains(id.split('@').next().unwrap()));
    }
}

#[test]
fn spec_arm_with_a_window_fails_at_model_arm_before_the_solve() {
    let t = Tmp::new("specarm");
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/paper-drag.toml"))
            .unwrap();
    let edited: String = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("arm ") || l.trim_start().starts_with("arm=") {
                "arm = \"j2-exp@\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(edited.contains("arm = \"j2-exp@\""));
    std::fs::write(t.p("pd.toml"), edited).unwrap();
    let t0 = Instant::now();
    let o = run_in(&t.0, &["fit", "pd.toml"]);
    expect_error(&o, 1, &["model.arm", "j2-exp@"]);
    assert!(t0.elapsed() < Duration::from_secs(5));
    assert!(sinfonia::maps::registry::check_arm_id("model.arm", "j2-exp@isco").is_err());
    assert!(!sinfonia::maps::registry::is_fit_id("j2-exp@"));
}

// ---- item 16: usage errors and simulate's checks --------------------------------------

#[test]
fn usage_errors_are_prefixed_and_exit_2() {
    let t = Tmp::new("usage");
    for args in [
        vec!["simulate", "--kappa", "3e-8"],
        vec!["simulate", "--p", "1"],
        vec!["bench", "--bogus"],
        vec!["nonsense"],
    ] {
        let o = run_in(&t.0, &args);
        expect_error(&o, 2, &[]);
    }
    let o = run_in(&t.0, &["simulate", "--kappa", "3e-8"]);
    assert!(stderr(&o).contains("--p"));
    let o = run_in(&t.0, &["--help"]);
    assert_eq!(o.status.code(), Some(0));
}

#[test]
fn simulate_names_nu_rejects_negative_beta_and_calls_no_inward_fall_an_escape() {
    let t = Tmp::new("sim");
    let o = run_in(&t.0, &["simulate", "--nu", "1e-320"]);
    expect_error(&o, 1, &["invalid nu = 1e-320", "underflows"]);
    assert!(!stderr(&o).contains("r0 ="), "{}", stderr(&o));
    let o = run_in(&t.0, &["simulate", "--beta", "-5e-4"]);
    expect_error(&o, 1, &["invalid beta", ">= 0"]);
    let o = run_in(&t.0, &["simulate", "--beta", "1"]);
    expect_error(&o, 1, &["fell inward", "beta = 1"]);
    assert!(!stderr(&o).contains("escape"), "{}", stderr(&o));
}

fn json_of(o: &Output) -> serde_json::Value {
    assert_eq!(o.status.code(), Some(0), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn default_dt_keeps_the_phase_step_below_a_quarter_turn() {
    let t = Tmp::new("dt");
    // the paper's system: T_isco as before
    let j = json_of(&run_in(&t.0, &["simulate", "--frac", "0.9", "--json"]));
    assert_eq!(j["dt"], j["system"]["t_isco"]);
    // r0 = 12: T_isco would step the phase by 5.3 rad at the end
    let j = json_of(&run_in(
        &t.0,
        &["simulate", "--r0", "12", "--json", "--out", "h.csv"],
    ));
    assert!(j["dt"].as_f64().unwrap() < j["system"]["t_isco"].as_f64().unwrap());
    let csv = std::fs::read_to_string(t.p("h.csv")).unwrap();
    let ph: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let max_step = ph
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert!(
        max_step <= std::f64::consts::FRAC_PI_4 * 1.001,
        "step {max_step}"
    );
}

// ---- item 17: the J2K cache -----------------------------------------------------------

#[test]
fn unusable_j2k_cache_warns_once() {
    let t = Tmp::new("cache");
    let o = Command::new(BIN)
        .args([
            "bench",
            "--arm",
            "j2k-d2@isco",
            "--arm",
            "j2k-d4@isco",
            "--frac",
            "0.001",
        ])
        .env("SINFONIA_CACHE", "/proc/no-such-cache-dir")
        .current_dir(&t.0)
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    assert_eq!(
        e.matches("warning: the J2K cache is not usable").count(),
        1,
        "{e}"
    );
}

// ---- issue 33: environment forces ------------------------------------------------------

/// `simulate --force` runs the truth with the environment (the JSON's end phase is the
/// library truth's of the same law, bit for bit) and adds to --kappa/--p; a bad value or an
/// unknown kind is a message naming it and exit 1, never a panic.
#[test]
fn simulate_force_matches_the_library_truth_and_rejects_bad_values() {
    use sinfonia::cli::simulate::parse_force;
    use sinfonia::integrators::truth::Truth;
    use sinfonia::physics::system::System;
    let t = Tmp::new("force");
    let f = "kind=edge,r_edge=0.9,w=0.02,inner=ostriker,A=2e-6,alpha=1,c_s=0.8,ln_lambda=3";
    let o = run_in(
        &t.0,
        &[
            "simulate", "--frac", "0.05", "--kappa", "1e-8", "--p", "1", "--force", f, "--json",
            "--out", "h.csv",
        ],
    );
    let j = json_of(&o);
    let sys = System::paper();
    let law = sys
        .vacuum()
        .with_drag(1e-8, 1.0)
        .with_env(parse_force(f).unwrap());
    let truth = Truth::solve(&sys, &law, sys.t_end(0.05), j["rtol"].as_f64().unwrap()).unwrap();
    let t_end = truth.t_end();
    assert_eq!(
        j["phase_end"].as_f64().unwrap(),
        truth.phase_at(t_end).unwrap()
    );
    // and the environment is not a no-op: the drag alone ends elsewhere
    let plain = Truth::solve(&sys, &sys.vacuum().with_drag(1e-8, 1.0), t_end, 1e-14).unwrap();
    assert!((plain.phase_at(t_end).unwrap() - truth.phase_at(t_end).unwrap()).abs() > 1e-6);
    let o = run_in(
        &t.0,
        &[
            "simulate",
            "--frac",
            "0.05",
            "--force",
            "kind=ostriker,A=1e-6,alpha=1,c_s=-1,ln_lambda=3",
        ],
    );
    expect_error(&o, 1, &["invalid --force c_s = -1", "sound speed"]);
    let o = run_in(
        &t.0,
        &["simulate", "--frac", "0.05", "--force", "kind=wind,v=1"],
    );
    expect_error(&o, 1, &["--force", "unknown variant `wind`"]);
    let o = run_in(
        &t.0,
        &[
            "simulate",
            "--frac",
            "0.05",
            "--force",
            "kind=eddington,rate",
        ],
    );
    expect_error(&o, 1, &["`rate` is not key=value"]);
}
