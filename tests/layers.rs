//! The folders are layers (see the crate doc in src/lib.rs): no module may use a module of a
//! higher layer. This test reads every source file and checks each `crate::` path it names.

use std::path::{Path, PathBuf};

/// Layer of a top-level module name, bottom up.
fn layer(module: &str) -> Option<usize> {
    Some(match module {
        "error" | "output" => 0,
        "physics" | "nn" => 1,
        "integrators" => 2,
        "maps" => 3,
        "bench" => 4,
        "inference" => 5,
        // the CLI's stdout macros (`#[macro_export]` puts them at the crate root)
        "cli" | "out" | "outln" => 6,
        _ => return None,
    })
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Every `crate::<name>` in `text` (word-bounded), with its line number.
fn crate_paths(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut rest = line;
        while let Some(i) = rest.find("crate::") {
            let before = rest[..i].chars().last();
            let tail = &rest[i + 7..];
            let name: String = tail
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') && !name.is_empty() {
                out.push((ln + 1, name));
            }
            rest = tail;
        }
    }
    out
}

#[test]
fn no_module_uses_a_higher_layer() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&root, &mut files);
    files.sort();
    let mut checked = 0;
    let mut violations = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let top = top.trim_end_matches(".rs");
        if top == "lib" || top == "main" {
            continue;
        }
        let own = layer(top).unwrap_or_else(|| {
            panic!(
                "{}: module `{top}` has no layer: add it to lib.rs's diagram and this test",
                rel.display()
            )
        });
        let text = std::fs::read_to_string(f).unwrap();
        for (ln, name) in crate_paths(&text) {
            let l = layer(&name)
                .unwrap_or_else(|| panic!("{}:{ln}: crate::{name} is not a layer", rel.display()));
            checked += 1;
            if l > own {
                violations.push(format!(
                    "{}:{ln}: layer {own} ({top}) uses crate::{name} (layer {l})",
                    rel.display()
                ));
            }
        }
    }
    assert!(
        checked > 100,
        "only {checked} crate:: paths found: is the scan broken?"
    );
    assert!(
        violations.is_empty(),
        "upward imports:\n{}",
        violations.join("\n")
    );
}

#[test]
fn the_scan_sees_an_upward_import() {
    // the scanner itself: a path inside a word is not a crate path, a real one is
    let found =
        crate_paths("use crate::cli::plot; // mycrate::x\n  let a = crate::maps::chain::run;");
    assert_eq!(found, vec![(1, "cli".to_string()), (2, "maps".to_string())]);
}
