//! Outputs (issue 29, items 5-12): outputs naming inputs or each other refused up front
//! (campaign merge, landscape merge, train), devices and FIFOs written through or refused as
//! directories, the output directory checked before the work and never replaced, progress on
//! stderr, one campaign per directory, and sets of outputs that appear whole or not at all
//! under SIGTERM. Each test runs the release binary on the short fixtures.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

mod common;
use common::Tmp;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn campaign_spec() -> PathBuf {
    fixture("campaign-short.toml")
}

fn sample_spec() -> PathBuf {
    fixture("sample-short.toml")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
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

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn ok(o: &Output) {
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(o), stderr(o));
}

/// Exit 1, stderr `sinfonia: error: ...` holding every needle, no panic.
fn refused(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "stdout: {}\nstderr: {e}",
        stdout(o)
    );
    assert!(e.contains("sinfonia: error: "), "no error line: {e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "{n:?} missing in: {e}");
    }
}

/// Every file under `dir` (relative paths, sorted) with its bytes.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(root: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap_or_default()));
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}

fn names(dir: &Path) -> Vec<String> {
    snapshot(dir).into_iter().map(|(n, _)| n).collect()
}

/// Names anywhere under `dir` that are our temporaries or backups.
fn leftovers(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    fn walk(d: &Path, v: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(d) else { return };
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.contains(".tmp") || n.contains(".bak") || n.contains("sinfonia-probe") {
                v.push(e.path().display().to_string());
            }
            if e.path().is_dir() {
                walk(&e.path(), v);
            }
        }
    }
    walk(dir, &mut v);
    v
}

fn campaign(dir: &Path, out: &str, n: &str, seed: &str) -> Output {
    run_in(
        dir,
        &[
            "campaign",
            s(&campaign_spec()),
            "--injections",
            n,
            "--seed",
            seed,
            "--out",
            out,
        ],
    )
}

fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::metadata(p)
        .map(|m| m.file_type().is_fifo())
        .unwrap_or(false)
}

fn is_char_device(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::metadata(p)
        .map(|m| m.file_type().is_char_device())
        .unwrap_or(false)
}

fn mkfifo(p: &Path) {
    let st = Command::new("mkfifo").arg(p).status().unwrap();
    assert!(st.success(), "mkfifo {}", p.display());
}

/// A character device to write onto: a private null device where we may make one (as root),
/// else /dev/null itself (which an unprivileged process could not replace anyway).
fn char_device(t: &Tmp) -> PathBuf {
    let p = t.p("null");
    let made = Command::new("mknod")
        .args([s(&p), "c", "1", "3"])
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if made {
        p
    } else {
        PathBuf::from("/dev/null")
    }
}

/// A reader of `fifo` that gives up after 30 s (so that a regression, a FIFO replaced by a
/// regular file, fails the test instead of hanging it).
fn fifo_reader(fifo: &Path) -> std::process::Child {
    Command::new("timeout")
        .args(["30", "cat", s(fifo)])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

// ---- item 5: campaign merge ----------------------------------------------------------

#[test]
fn campaign_merge_refuses_outputs_naming_the_campaigns_files() {
    let t = Tmp::new("merge-own");
    ok(&campaign(&t.0, "D", "3", "7"));
    let d = t.p("D");
    let before = snapshot(&d);
    for (args, needle) in [
        (vec!["--json", "D/campaign.json"], "the campaign's manifest"),
        (
            vec!["--png", "D/./campaign.json"],
            "the campaign's manifest",
        ),
        (
            vec!["--png", "D/injections/000001.json"],
            "in the campaign's results folder",
        ),
        (
            vec!["--json", "D/injections/000009.json"],
            "in the campaign's results folder",
        ),
        (
            vec!["--json", "x.out", "--png", "x.out"],
            "name the same file",
        ),
        (vec!["--json", "D/pp.png"], "name the same file"),
    ] {
        let mut a = vec!["campaign", "merge", "D"];
        a.extend(&args);
        let o = run_in(&t.0, &a);
        refused(&o, &[needle]);
        assert_eq!(snapshot(&d), before, "{args:?} changed the campaign");
        assert!(!t.p("x.out").exists(), "{args:?} wrote x.out");
    }
    // the campaign is intact: a rerun skips everything, a merge works
    let o = campaign(&t.0, "D", "3", "7");
    ok(&o);
    assert!(stdout(&o).contains("3 already done"), "{}", stdout(&o));
    let o = run_in(&t.0, &["campaign", "merge", "D", "--json", "m.json"]);
    ok(&o);
    assert!(t.p("m.json").is_file() && d.join("pp.png").is_file());
    assert!(leftovers(&t.0).is_empty(), "{:?}", leftovers(&t.0));
}

// ---- item 6: landscape merge ---------------------------------------------------------

#[test]
fn landscape_merge_refuses_to_overwrite_its_part_files() {
    let t = Tmp::new("lmerge");
    let spec = campaign_spec();
    for i in ["0/2", "1/2"] {
        ok(&run_in(
            &t.0,
            &[
                "landscape",
                s(&spec),
                "--grid",
                "4x3",
                "--shard",
                i,
                "--parts",
                "P",
            ],
        ));
    }
    let before = snapshot(&t.p("P"));
    let p0 = "P/campaign-short-landscape-part-0-of-2.csv";
    let p1 = "P/./campaign-short-landscape-part-1-of-2.csv";
    for args in [
        vec!["--csv", p0, "--png", "l.png"],
        vec!["--png", p1, "--csv", "l.csv"],
        vec!["--png", p1],
    ] {
        let mut a = vec!["landscape", s(&spec), "--grid", "4x3", "--merge", "P"];
        a.extend(&args);
        let o = run_in(&t.0, &a);
        refused(
            &o,
            &["refusing to write", "landscape-part-", "it is the input"],
        );
        assert_eq!(snapshot(&t.p("P")), before, "{args:?} changed a part file");
        assert!(!t.p("l.png").exists() && !t.p("l.csv").exists());
    }
    let o = run_in(
        &t.0,
        &[
            "landscape",
            s(&spec),
            "--grid",
            "4x3",
            "--merge",
            "P",
            "--png",
            "l.png",
        ],
    );
    ok(&o);
    assert!(t.p("l.png").is_file() && t.p("l.csv").is_file());
}

// ---- item 7: train -------------------------------------------------------------------

#[test]
fn train_refuses_outputs_naming_each_other_before_training() {
    let t = Tmp::new("train");
    std::fs::create_dir(t.p("W")).unwrap();
    std::fs::write(t.p("W/nn-j2k-adam-isco-s1.bin"), "old weights").unwrap();
    for args in [
        vec![
            "--seed",
            "1",
            "--out",
            "W",
            "--json",
            "W/nn-j2k-adam-isco-s1.bin",
        ],
        vec![
            "--seed",
            "2,1",
            "--out",
            "W",
            "--json",
            "W/./nn-j2k-adam-isco-s1.bin",
        ],
        vec!["--seed", "1,1", "--out", "W"],
    ] {
        let mut a = vec!["train", "nn-j2k-adam@isco"];
        a.extend(&args);
        let t0 = Instant::now();
        let o = run_in(&t.0, &a);
        refused(&o, &["nn-j2k-adam-isco-s1.bin", "name the same file"]);
        // training one seed takes ~10 s: the refusal comes first
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "{args:?}: refused late"
        );
        assert_eq!(
            std::fs::read_to_string(t.p("W/nn-j2k-adam-isco-s1.bin")).unwrap(),
            "old weights"
        );
        assert_eq!(names(&t.p("W")), vec!["nn-j2k-adam-isco-s1.bin"]);
    }
    // a FIFO as the weights' directory
    mkfifo(&t.p("wf"));
    let o = run_in(&t.0, &["train", "nn-j2k-adam@isco", "--out", "wf"]);
    refused(&o, &["cannot write into wf: it is a FIFO, not a directory"]);
}

// ---- item 8: devices and FIFOs -------------------------------------------------------

#[test]
fn single_file_outputs_write_through_fifos_and_character_devices() {
    let t = Tmp::new("through");
    // a FIFO: the reader gets the whole CSV, the FIFO stays a FIFO
    let fifo = t.p("fifo");
    mkfifo(&fifo);
    let reader = fifo_reader(&fifo);
    let o = run_in(&t.0, &["simulate", "--frac", "0.01", "--out", "fifo"]);
    ok(&o);
    let got = reader.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&got.stdout);
    assert!(
        text.starts_with("t,phase\n") && text.lines().count() > 100,
        "{text}"
    );
    assert!(is_fifo(&fifo), "the FIFO was replaced");
    // the same bytes as a regular file
    ok(&run_in(
        &t.0,
        &["simulate", "--frac", "0.01", "--out", "h.csv"],
    ));
    assert_eq!(std::fs::read_to_string(t.p("h.csv")).unwrap(), text);
    // a PNG through a FIFO (landscape: the CSV a regular file, the PNG the FIFO)
    let reader = fifo_reader(&fifo);
    let spec = campaign_spec();
    let o = run_in(
        &t.0,
        &[
            "landscape",
            s(&spec),
            "--grid",
            "4x3",
            "--png",
            "fifo",
            "--csv",
            "l.csv",
        ],
    );
    ok(&o);
    let png = reader.wait_with_output().unwrap().stdout;
    assert!(png.starts_with(b"\x89PNG"), "no PNG through the FIFO");
    assert!(is_fifo(&fifo) && t.p("l.csv").is_file());
    // a character device: written through, still a device
    let null = char_device(&t);
    for args in [
        vec!["simulate", "--frac", "0.01", "--out", s(&null)],
        vec!["fit", s(&spec), "--json", s(&null)],
        vec![
            "landscape",
            s(&spec),
            "--grid",
            "4x3",
            "--png",
            s(&null),
            "--csv",
            s(&null),
        ],
    ] {
        let o = run_in(&t.0, &args);
        ok(&o);
        assert!(is_char_device(&null), "{args:?} replaced the device");
    }
    assert!(leftovers(&t.0).is_empty(), "{:?}", leftovers(&t.0));
}

#[test]
fn directory_outputs_refuse_fifos_and_devices() {
    let t = Tmp::new("through-dir");
    let fifo = t.p("fifo");
    mkfifo(&fifo);
    let null = char_device(&t);
    let cspec = campaign_spec();
    let sspec = sample_spec();
    for out in [s(&fifo), s(&null)] {
        let what = if out.ends_with("fifo") {
            "a FIFO"
        } else {
            "a character device"
        };
        for args in [
            vec!["sample", s(&sspec), "--out", out],
            vec!["run", "--no-landscape", "--out", out],
            vec!["fit", s(&cspec), "--out", out],
            vec!["campaign", s(&cspec), "--injections", "2", "--out", out],
        ] {
            let t0 = Instant::now();
            let o = run_in(&t.0, &args);
            refused(&o, &[&format!("it is {what}, not a directory")]);
            assert!(
                t0.elapsed() < Duration::from_secs(5),
                "{args:?}: refused late"
            );
        }
    }
    assert!(is_fifo(&fifo) && is_char_device(&null));
    assert!(leftovers(&t.0).is_empty(), "{:?}", leftovers(&t.0));
}

// ---- item 9: the output directory ----------------------------------------------------

#[test]
fn sample_checks_its_output_directory_before_sampling() {
    use std::os::unix::fs::PermissionsExt;
    let t = Tmp::new("sample-out");
    let spec = sample_spec();
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    std::fs::write(t.p("file"), "keep").unwrap();
    std::fs::create_dir(t.p("ro")).unwrap();
    std::fs::write(t.p("ro/keep"), "keep").unwrap();
    std::fs::create_dir(t.p("roe")).unwrap();
    for d in ["ro", "roe"] {
        std::fs::set_permissions(t.p(d), std::fs::Permissions::from_mode(0o555)).unwrap();
    }
    for (out, needle) in [
        (
            "file",
            "cannot write into file: it is a file, not a directory",
        ),
        (
            "ro",
            "cannot write into ro: the directory is read-only (mode 555)",
        ),
        (
            "roe",
            "cannot write into roe: the directory is read-only (mode 555)",
        ),
        ("roe/.", "the directory is read-only (mode 555)"),
    ] {
        let t0 = Instant::now();
        let o = run_in(&t.0, &["sample", s(&spec), "--out", out]);
        refused(&o, &[needle]);
        // sampling takes seconds: the refusal comes before it
        assert!(t0.elapsed() < Duration::from_secs(2), "{out}: refused late");
    }
    assert_eq!(std::fs::read_to_string(t.p("file")).unwrap(), "keep");
    assert_eq!((mode(&t.p("ro")), mode(&t.p("roe"))), (0o555, 0o555));
    assert_eq!(names(&t.p("ro")), vec!["keep"]);
    assert_eq!(names(&t.p("roe")), Vec::<String>::new());
    for d in ["ro", "roe"] {
        std::fs::set_permissions(t.p(d), std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    // `--out .`: into the current directory, which keeps its mode and its other files
    let cwd = t.p("cwd");
    std::fs::create_dir(&cwd).unwrap();
    std::fs::write(cwd.join("notes.txt"), "mine").unwrap();
    std::fs::set_permissions(&cwd, std::fs::Permissions::from_mode(0o750)).unwrap();
    let o = run_in(&cwd, &["sample", s(&spec), "--out", "."]);
    ok(&o);
    assert_eq!(
        names(&cwd),
        vec![
            "notes.txt",
            "sample-short-corner.png",
            "sample-short-posterior.csv",
            "sample-short-sample.json",
            "sample-short-tempering.png",
            "sample-short_result.json"
        ]
    );
    assert_eq!(mode(&cwd), 0o750);
    assert_eq!(
        std::fs::read_to_string(cwd.join("notes.txt")).unwrap(),
        "mine"
    );
    assert!(leftovers(&t.0).is_empty(), "{:?}", leftovers(&t.0));
}

// ---- item 10: progress on stderr, a closed stdout ------------------------------------

#[test]
fn campaign_progress_is_on_stderr_and_a_closed_stdout_loses_no_result() {
    let t = Tmp::new("camp-stdout");
    let spec = campaign_spec();
    let args = |out: &str| -> Vec<String> {
        [
            "campaign",
            s(&spec),
            "--injections",
            "4",
            "--seed",
            "7",
            "--out",
            out,
        ]
        .iter()
        .map(|x| x.to_string())
        .collect()
    };
    // stdout read normally: the summary alone, the progress on stderr
    let o = run_in(
        &t.0,
        &args("A").iter().map(|x| x.as_str()).collect::<Vec<_>>(),
    );
    ok(&o);
    let out = stdout(&o);
    assert_eq!(out.lines().count(), 1, "{out}");
    assert!(out.contains("4 recovered, 0 failed"), "{out}");
    assert!(stderr(&o).contains("[4/4] injection 3"), "{}", stderr(&o));
    let results = |d: &str| names(&t.p(d)).len();
    assert_eq!(results("A"), 5); // the manifest and 4 results
                                 // the reader goes away before anything is written
    let mut child = Command::new(BIN)
        .args(args("B"))
        .current_dir(&t.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    refused(&o, &["broken pipe", "4 result files are written"]);
    assert_eq!(results("B"), 5);
    // a full stdout
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = Command::new(BIN)
        .args(args("C"))
        .current_dir(&t.0)
        .stdout(Stdio::from(full))
        .output()
        .unwrap();
    refused(&o, &["No space left", "4 result files are written"]);
    assert_eq!(results("C"), 5);
    for f in ["injections/000000.json", "injections/000003.json"] {
        let a = std::fs::read(t.p("A").join(f)).unwrap();
        assert_eq!(a, std::fs::read(t.p("B").join(f)).unwrap());
        assert_eq!(a, std::fs::read(t.p("C").join(f)).unwrap());
    }
}

// ---- item 11: one campaign per directory ---------------------------------------------

#[test]
fn two_campaigns_started_into_one_directory_do_not_mix() {
    let t = Tmp::new("camp-mix");
    let spec = campaign_spec();
    let start = |n: &str, seed: &str| {
        Command::new(BIN)
            .args([
                "campaign",
                s(&spec),
                "--injections",
                n,
                "--seed",
                seed,
                "--out",
                "C",
            ])
            .current_dir(&t.0)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (start("3", "7"), start("5", "8"));
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    let won: Vec<bool> = [&a, &b]
        .iter()
        .map(|o| o.status.code() == Some(0))
        .collect();
    assert_eq!(
        won.iter().filter(|w| **w).count(),
        1,
        "exactly one campaign may claim the directory:\n{}\n{}",
        stderr(&a),
        stderr(&b)
    );
    let (winner_n, loser) = if won[0] { (3, &b) } else { (5, &a) };
    refused(loser, &["holds a different campaign", "seed"]);
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(t.p("C/campaign.json")).unwrap()).unwrap();
    assert_eq!(m["injections"], winner_n);
    assert_eq!(names(&t.p("C/injections")).len(), winner_n);
    // sbatch into another campaign's directory: refused, no script written
    let o = run_in(
        &t.0,
        &[
            "campaign",
            "sbatch",
            s(&spec),
            "--shards",
            "2",
            "--injections",
            "4",
            "--seed",
            "9",
            "--out",
            "C",
        ],
    );
    refused(&o, &["C holds a different campaign", "9 here"]);
    assert!(!t.p("C/campaign.sbatch").exists() && !t.p("C/slurm").exists());
    // sbatch into a fresh directory claims it for its campaign: an array task of that
    // campaign runs there, another campaign is refused
    let sb = [
        "campaign",
        "sbatch",
        s(&spec),
        "--shards",
        "2",
        "--injections",
        "2",
        "--seed",
        "9",
        "--out",
        "E",
    ];
    ok(&run_in(&t.0, &sb));
    assert!(t.p("E/campaign.json").is_file() && t.p("E/campaign.sbatch").is_file());
    ok(&run_in(&t.0, &sb)); // rewriting the same campaign's scripts is fine
    let o = run_in(
        &t.0,
        &[
            "campaign",
            s(&spec),
            "--injections",
            "2",
            "--seed",
            "9",
            "--mode",
            "fast",
            "--shard",
            "1/2",
            "--out",
            "E",
        ],
    );
    ok(&o);
    refused(
        &campaign(&t.0, "E", "2", "10"),
        &["holds a different campaign"],
    );
}

// ---- item 12: sets under SIGTERM -----------------------------------------------------

fn sigterm(child: &std::process::Child) {
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
}

/// The landscape's CSV and PNG are one set: SIGTERM while it is being written (as soon as a
/// staged file or the new CSV shows) leaves either both old files or both new ones, and no
/// temporary (the old code renamed the CSV before drawing the PNG: a new CSV beside the old
/// PNG in most runs).
#[test]
fn landscape_csv_and_png_appear_together_under_sigterm() {
    let t = Tmp::new("sig-landscape");
    let spec = campaign_spec();
    let (csv, png) = (t.p("l.csv"), t.p("l.png"));
    let mut interrupted = 0;
    for i in 0..8 {
        ok(&run_in(
            &t.0,
            &["landscape", s(&spec), "--grid", "4x3", "--png", "l.png"],
        ));
        let (old_csv, old_png) = (std::fs::read(&csv).unwrap(), std::fs::read(&png).unwrap());
        let mut child = Command::new(BIN)
            .args(["landscape", s(&spec), "--grid", "5x3", "--png", "l.png"])
            .current_dir(&t.0)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        loop {
            let staged = std::fs::read_dir(&t.0)
                .unwrap()
                .flatten()
                .any(|e| e.file_name().to_string_lossy().starts_with(".l.csv.tmp"));
            let new_csv = std::fs::read(&csv).map(|b| b != old_csv).unwrap_or(false);
            if staged || new_csv || t0.elapsed() > Duration::from_secs(20) {
                break;
            }
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        sigterm(&child);
        let o = child.wait_with_output().unwrap();
        let code = o.status.code();
        assert!(
            code == Some(0) || code == Some(143),
            "run {i}: {}",
            stderr(&o)
        );
        interrupted += (code == Some(143)) as usize;
        let (c, p) = (std::fs::read(&csv).unwrap(), std::fs::read(&png).unwrap());
        let (c_new, p_new) = (c != old_csv, p != old_png);
        assert_eq!(
            c_new, p_new,
            "run {i} (exit {code:?}): new CSV {c_new}, new PNG {p_new}"
        );
        if code == Some(0) {
            assert!(c_new);
        }
        assert!(leftovers(&t.0).is_empty(), "run {i}: {:?}", leftovers(&t.0));
    }
    // (how many runs the signal caught before their commit depends on the machine's load)
    eprintln!("{interrupted} of 8 runs exited 143");
}

/// SIGTERM while `sample` writes its staged files (once the first file shows in the stage):
/// exit 143 with no directory and no temporary left (the old handler could race the writer
/// and leave an empty `.S.tmpPID`), or, where the commit won, the whole set.
#[test]
fn sample_sigterm_during_the_staged_write_leaves_nothing() {
    let t = Tmp::new("sig-sample");
    let spec = sample_spec();
    let mut child = Command::new(BIN)
        .args(["sample", s(&spec), "--out", "S"])
        .current_dir(&t.0)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    loop {
        let staged = std::fs::read_dir(&t.0).unwrap().flatten().any(|e| {
            e.file_name().to_string_lossy().contains(".tmp")
                && std::fs::read_dir(e.path())
                    .map(|mut r| r.next().is_some())
                    .unwrap_or(false)
        });
        if staged || t0.elapsed() > Duration::from_secs(60) {
            break;
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    sigterm(&child);
    let o = child.wait_with_output().unwrap();
    match o.status.code() {
        Some(143) => {
            assert!(
                stderr(&o).contains("interrupted by SIGTERM"),
                "{}",
                stderr(&o)
            );
            assert_eq!(names(&t.0), Vec::<String>::new(), "left behind");
            assert_eq!(
                std::fs::read_dir(&t.0).unwrap().count(),
                0,
                "a directory left"
            );
        }
        Some(0) => assert_eq!(names(&t.p("S")).len(), 4),
        c => panic!("exit {c:?}: {}", stderr(&o)),
    }
    assert!(leftovers(&t.0).is_empty(), "{:?}", leftovers(&t.0));
}
