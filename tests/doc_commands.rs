//! Every command the guide shows runs (issue 35.3): the fenced ```` ```sh ```` blocks of
//! README.md and docs/*.md are extracted and run, in order, one temporary directory per page
//! (so a later command reads what an earlier one wrote: `simulate --out h.csv`, then
//! `fit --data h.csv`), on a short span so that the whole guide runs in CI in minutes.
//!
//! The rules, which docs/contributing.md states for writers:
//! - a line of an `sh` block is one command (a trailing `\` continues it; `#` lines and blank
//!   lines are skipped); it is `sinfonia ARGS` or `cargo run --release -- ARGS`, run as the
//!   binary this test suite built, without a shell (no pipes or redirections);
//! - `cargo test --release` and the main job `cargo run --release -- run` are not run here:
//!   they are CI itself and `.ci/run`'s figures step (`docs/figures.sh`, which runs the main
//!   job on the embedded default, full span);
//! - any other program in an `sh` block fails the test: examples that are not to be run (a
//!   Slurm submission, a Python session, an error shown on purpose) go in `text` blocks;
//! - the short span: the page's directory holds copies of `fits/` and `tests/fixtures/` with
//!   `[system] frac` at most [`SHORT_FRAC`], sampler sizes and landscape grids capped; on the
//!   command line `--frac` becomes [`SHORT_FRAC`] (and is added to `simulate` and the plain
//!   `bench`, whose default is 0.9), `--grid` 4x4, `--injections` at most 4. The commands are
//!   those of the guide; only the span and the sizes shrink.
//!
//! A command fails when it exits non-zero; the report names the page, the line, the command as
//! written and as run, and the tail of its stderr. `a_broken_command_is_reported` shows that a
//! misspelt flag, an unknown program and shell syntax each fail.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The span, as a fraction of t_coal, every guide command runs on here (the paper's: 0.9).
const SHORT_FRAC: f64 = 0.05;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// One command of a page: its line (the first of a continued command) and its text.
#[derive(Debug, Clone)]
struct DocCommand {
    line: usize,
    text: String,
}

/// The commands of a page's `sh` blocks.
fn commands(text: &str) -> Vec<DocCommand> {
    let mut out = Vec::new();
    let mut in_block = false;
    let mut runnable = false;
    let mut pending: Option<DocCommand> = None;
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.starts_with("```") {
            if in_block {
                if let Some(c) = pending.take() {
                    out.push(c);
                }
                in_block = false;
            } else {
                in_block = true;
                let info = l.trim_start_matches('`').trim();
                runnable = info.split_whitespace().next() == Some("sh");
            }
            continue;
        }
        if !in_block || !runnable {
            continue;
        }
        let (body, cont) = match l.strip_suffix('\\') {
            Some(b) => (b.trim_end(), true),
            None => (l, false),
        };
        match pending.as_mut() {
            Some(c) => {
                c.text.push(' ');
                c.text.push_str(body);
            }
            None => {
                if body.is_empty() || body.starts_with('#') {
                    continue;
                }
                pending = Some(DocCommand {
                    line: i + 1,
                    text: body.to_string(),
                });
            }
        }
        if !cont {
            if let Some(c) = pending.take() {
                out.push(c);
            }
        }
    }
    if let Some(c) = pending.take() {
        out.push(c);
    }
    out
}

/// Shell-like words: whitespace-separated, with '...' and "..." quoting.
fn words(s: &str) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut have = false;
    let mut quote: Option<char> = None;
    for c in s.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => cur.push(c),
            None if c == '\'' || c == '"' => {
                quote = Some(c);
                have = true;
            }
            None if c.is_whitespace() => {
                if have {
                    out.push(std::mem::take(&mut cur));
                    have = false;
                }
            }
            None => {
                cur.push(c);
                have = true;
            }
        }
    }
    if quote.is_some() {
        return Err("an unclosed quote".into());
    }
    if have {
        out.push(cur);
    }
    Ok(out)
}

/// What the test does with a command.
#[derive(Debug, PartialEq)]
enum Plan {
    /// Run the binary with these arguments.
    Run(Vec<String>),
    /// Not run here, for the stated reason.
    Exempt(&'static str),
}

fn plan(text: &str) -> Result<Plan, String> {
    let w = words(text)?;
    if let Some(bad) = w
        .iter()
        .find(|t| ["|", ">", ">>", "<", "&&", "||", ";", "&"].contains(&t.as_str()))
    {
        return Err(format!(
            "shell syntax `{bad}`: a guide command is one program run without a shell"
        ));
    }
    let ws: Vec<&str> = w.iter().map(String::as_str).collect();
    if ws.starts_with(&["cargo", "test", "--release"]) {
        return Ok(Plan::Exempt("CI's first step (.ci/run)"));
    }
    if ws == ["cargo", "run", "--release", "--", "run"] {
        return Ok(Plan::Exempt(
            "the main job: .ci/run runs it through docs/figures.sh",
        ));
    }
    let args: Vec<String> = if ws.starts_with(&["cargo", "run", "--release", "--"]) {
        w[4..].to_vec()
    } else if ws.first() == Some(&"sinfonia") {
        w[1..].to_vec()
    } else {
        return Err(format!(
            "`{}` is not a sinfonia command (put examples that are not run in a `text` block)",
            ws.first().unwrap_or(&"")
        ));
    };
    Ok(Plan::Run(shorten(args)))
}

/// The command line on the short span.
fn shorten(mut args: Vec<String>) -> Vec<String> {
    let mut i = 0;
    let mut has_frac = false;
    while i < args.len() {
        let next = i + 1 < args.len();
        match args[i].as_str() {
            "--frac" if next => {
                args[i + 1] = SHORT_FRAC.to_string();
                has_frac = true;
            }
            "--grid" if next => args[i + 1] = "4x4".into(),
            "--injections" if next => {
                if let Ok(n) = args[i + 1].parse::<u64>() {
                    args[i + 1] = n.min(4).to_string();
                }
            }
            _ => {}
        }
        i += 1;
    }
    let sub = args.first().map(String::as_str);
    let spec_bench = args.iter().any(|a| a == "--ladder" || a == "--likelihood");
    let takes_frac = sub == Some("simulate") || (sub == Some("bench") && !spec_bench);
    if takes_frac && !has_frac && !args.iter().any(|a| a == "--list") {
        args.push("--frac".into());
        args.push(SHORT_FRAC.to_string());
    }
    args
}

/// A spec on the short span: frac capped, sampler sizes and the landscape grid capped.
fn short_spec(text: &str) -> String {
    let mut t: toml::Table = text.parse().expect("a shipped spec parses as TOML");
    let sys = t
        .entry("system")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let Some(sys) = sys.as_table_mut() {
        let frac = sys
            .get("frac")
            .and_then(toml::Value::as_float)
            .unwrap_or(0.9);
        sys.insert("frac".into(), toml::Value::Float(frac.min(SHORT_FRAC)));
    }
    if let Some(s) = t.get_mut("sampler").and_then(toml::Value::as_table_mut) {
        for (key, cap) in [
            ("particles", 300),
            ("draws", 2000),
            ("max_steps", 300),
            ("live", 50),
        ] {
            if let Some(v) = s.get(key).and_then(toml::Value::as_integer) {
                s.insert(key.into(), toml::Value::Integer(v.min(cap)));
            }
        }
    }
    if let Some(l) = t.get_mut("landscape").and_then(toml::Value::as_table_mut) {
        if l.contains_key("grid") {
            l.insert(
                "grid".into(),
                toml::Value::Array(vec![toml::Value::Integer(4), toml::Value::Integer(4)]),
            );
        }
    }
    toml::to_string(&t).expect("a spec serialises")
}

/// A page's working directory: short copies of fits/ and tests/fixtures/.
fn workspace() -> tempdir::Dir {
    let d = tempdir::Dir::new("sinfonia-doc");
    for folder in ["fits", "tests/fixtures"] {
        let to = d.0.join(folder);
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(root().join(folder)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().and_then(|x| x.to_str()) == Some("toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                std::fs::write(to.join(p.file_name().unwrap()), short_spec(&text)).unwrap();
            }
        }
    }
    d
}

mod tempdir {
    use std::path::PathBuf;
    pub struct Dir(pub PathBuf);
    impl Dir {
        pub fn new(prefix: &str) -> Dir {
            use std::sync::atomic::{AtomicUsize, Ordering};
            static N: AtomicUsize = AtomicUsize::new(0);
            let p = std::env::temp_dir().join(format!(
                "{prefix}-{}-{}",
                std::process::id(),
                N.fetch_add(1, Ordering::SeqCst)
            ));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir_all(&p).unwrap();
            Dir(p)
        }
    }
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Runs a page's commands; returns one message per failure and the commands run.
fn run_page(name: &str, text: &str) -> (Vec<String>, usize) {
    let dir = workspace();
    let mut failures = Vec::new();
    let mut ran = 0;
    for c in commands(text) {
        let args = match plan(&c.text) {
            Ok(Plan::Run(a)) => a,
            Ok(Plan::Exempt(_)) => continue,
            Err(e) => {
                failures.push(format!("{name}:{}: `{}`: {e}", c.line, c.text));
                continue;
            }
        };
        let t0 = std::time::Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_sinfonia"))
            .args(&args)
            .current_dir(&dir.0)
            .env("SINFONIA_CACHE", dir.0.join("cache"))
            .output()
            .expect("the binary runs");
        ran += 1;
        eprintln!(
            "{name}:{}: sinfonia {} ({:.1} s)",
            c.line,
            args.join(" "),
            t0.elapsed().as_secs_f64()
        );
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let tail: Vec<&str> = err.lines().rev().take(10).collect();
            let tail: Vec<&str> = tail.into_iter().rev().collect();
            failures.push(format!(
                "{name}:{}: `{}` (run as `sinfonia {}`) exited {:?}:\n    {}",
                c.line,
                c.text,
                args.join(" "),
                out.status.code(),
                tail.join("\n    ")
            ));
        }
    }
    (failures, ran)
}

fn pages() -> Vec<(String, String)> {
    let mut files = vec![root().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/ exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().and_then(|x| x.to_str()) == Some("md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(root()).unwrap_or(Path::new("?")).display();
            (rel.to_string(), std::fs::read_to_string(&p).unwrap())
        })
        .collect()
}

#[test]
fn every_guide_command_runs() {
    let mut failures = Vec::new();
    let mut ran = 0;
    for (name, text) in pages() {
        let (f, n) = run_page(&name, &text);
        failures.extend(f);
        ran += n;
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // the guide shows commands: a test that ran none would pass on an empty guide
    assert!(ran >= 15, "only {ran} guide commands ran");
}

#[test]
fn the_front_page_has_a_quick_start_that_runs_here() {
    let (_, readme) = pages().into_iter().next().unwrap();
    let cmds = commands(&readme);
    let run: Vec<_> = cmds
        .iter()
        .filter(|c| matches!(plan(&c.text), Ok(Plan::Run(_))))
        .collect();
    assert!(
        (3..=6).contains(&run.len()),
        "the quick start has {} commands: {run:?}",
        run.len()
    );
    let exempt: Vec<_> = cmds
        .iter()
        .filter(|c| matches!(plan(&c.text), Ok(Plan::Exempt(_))))
        .collect();
    assert_eq!(exempt.len(), 2, "the two set-up commands: {exempt:?}");
}

#[test]
fn a_broken_command_is_reported() {
    let page = "# t\n\n```sh\nsinfonia simulate --kappa 3e-8 --p 1 --out h.csv\nsinfonia fit fits/paper-drag.toml \\\n  --data h.csv --bogus-flag\n```\n\n```sh\npython x.py\nsinfonia simulate | head\ncargo test --release\n```\n\n```text\nsinfonia not-run\n```\n";
    let cmds = commands(page);
    assert_eq!(cmds.len(), 5, "{cmds:?}");
    assert_eq!(cmds[1].line, 5);
    assert!(
        cmds[1].text.ends_with("--data h.csv --bogus-flag"),
        "{cmds:?}"
    );
    let (failures, ran) = run_page("t.md", page);
    assert_eq!(ran, 2, "{failures:?}");
    assert_eq!(failures.len(), 3, "{failures:#?}");
    assert!(
        failures[0].starts_with("t.md:5:") && failures[0].contains("bogus-flag"),
        "{}",
        failures[0]
    );
    assert!(
        failures[1].contains("not a sinfonia command"),
        "{}",
        failures[1]
    );
    assert!(failures[2].contains("shell syntax `|`"), "{}", failures[2]);
}

#[test]
fn the_short_span_rewrites() {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    assert_eq!(
        plan("sinfonia simulate --kappa 3e-8 --p 1 --out h.csv").unwrap(),
        Plan::Run(s(&[
            "simulate", "--kappa", "3e-8", "--p", "1", "--out", "h.csv", "--frac", "0.05"
        ]))
    );
    assert_eq!(
        plan("cargo run --release -- landscape fits/paper-drag.toml --grid 100x100").unwrap(),
        Plan::Run(s(&["landscape", "fits/paper-drag.toml", "--grid", "4x4"]))
    );
    assert_eq!(
        plan("sinfonia campaign fits/campaign.toml --injections 100 --frac 0.9").unwrap(),
        Plan::Run(s(&[
            "campaign",
            "fits/campaign.toml",
            "--injections",
            "4",
            "--frac",
            "0.05"
        ]))
    );
    assert_eq!(
        plan("sinfonia bench --likelihood fits/paper-drag-noise.toml").unwrap(),
        Plan::Run(s(&["bench", "--likelihood", "fits/paper-drag-noise.toml"]))
    );
    assert_eq!(
        plan("sinfonia simulate --force 'kind=edge,r_edge=0.8'").unwrap(),
        Plan::Run(s(&[
            "simulate",
            "--force",
            "kind=edge,r_edge=0.8",
            "--frac",
            "0.05"
        ]))
    );
    let spec = short_spec("name = \"x\"\n[system]\nfrac = 0.9\n[sampler]\nparticles = 1000\n[landscape]\ngrid = [31, 31]\n");
    let t: toml::Table = spec.parse().unwrap();
    assert_eq!(t["system"]["frac"].as_float(), Some(SHORT_FRAC));
    assert_eq!(t["sampler"]["particles"].as_integer(), Some(300));
    assert_eq!(t["landscape"]["grid"].as_array().unwrap().len(), 2);
    let spec = short_spec("name = \"x\"\n");
    let t: toml::Table = spec.parse().unwrap();
    assert_eq!(t["system"]["frac"].as_float(), Some(SHORT_FRAC));
}
