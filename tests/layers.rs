//! The folders are layers (see the crate doc in src/lib.rs): no module may use a module of a
//! higher layer. This test reads every source file and checks each `crate::` path it names:
//! the top-level layers, the sub-layers inside `inference/` and `maps/nn/` ([`SUB_LAYERS`]),
//! and that no two files import each other, directly or round a circle (a `mod.rs` is
//! aside: it declares its folder's files and may re-export them).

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

/// Folders whose children are ordered layers, bottom up: a file in child `c` may name a
/// child of the same folder only from its own group or an earlier one. (The folder's own
/// `mod.rs` is aside.)
const SUB_LAYERS: &[(&str, &[&[&str]])] = &[
    (
        "inference",
        &[
            &["stats"],
            &["data"],
            &["model"],
            &["solve"],
            &["sampling"],
            &["config"],
            &["report"],
            &["analysis"],
        ],
    ),
    (
        "maps::nn",
        &[&["field", "secular"], &["train"], &["j0", "j1", "j2k"]],
    ),
];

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

/// The module path of a source file (`inference/model/forward.rs` -> `inference::model::forward`;
/// a `mod.rs` is its folder).
fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

/// Every module path a file names: `crate::a::b::Item` and each member of a braced group
/// `crate::a::{b, c::d}` (one level), and `super::x` resolved against the file's own module.
fn named_paths(text: &str, own: &[String]) -> Vec<Vec<String>> {
    // the `::`-separated identifiers at the start of `s`, and the bytes they take (with a
    // trailing `::`, as before a braced group)
    let ident = |s: &str| -> (Vec<String>, usize) {
        let mut out = Vec::new();
        let mut cur = String::new();
        let mut used = 0;
        let b = s.as_bytes();
        while used < b.len() {
            let c = b[used] as char;
            if c.is_ascii_alphanumeric() || c == '_' {
                cur.push(c);
                used += 1;
            } else if s[used..].starts_with("::") && !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
                used += 2;
            } else {
                break;
            }
        }
        if !cur.is_empty() {
            out.push(cur);
        }
        (out, used)
    };
    let mut out = Vec::new();
    for prefix in ["crate::", "super::"] {
        // `super::` is the parent of the file's module (for a mod.rs, whose module is its
        // folder, the folder's parent)
        let base: Vec<String> = match prefix {
            "crate::" => Vec::new(),
            _ => own[..own.len().saturating_sub(1)].to_vec(),
        };
        let mut rest = text;
        while let Some(i) = rest.find(prefix) {
            let before = rest[..i].chars().last();
            let tail = &rest[i + prefix.len()..];
            rest = tail;
            if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let (head, used) = ident(tail);
            let mut path = base.clone();
            path.extend(head);
            // a braced group right after the path: `crate::a::{b, c::d}`
            let after = &tail[used..];
            if after.starts_with('{') {
                let group = &after[1..after.find('}').unwrap_or(after.len())];
                for member in group.split(',') {
                    let (m, _) = ident(member.trim());
                    if m.first().is_some_and(|s| s != "self") {
                        let mut p = path.clone();
                        p.extend(m);
                        out.push(p);
                    }
                }
            }
            out.push(path);
        }
    }
    out
}

/// The longest prefix of `path` that is a source file's module.
fn resolve<'a>(
    path: &[String],
    modules: &'a std::collections::BTreeSet<Vec<String>>,
) -> Option<&'a Vec<String>> {
    (1..=path.len())
        .rev()
        .find_map(|k| modules.get(&path[..k].to_vec()))
}

/// The strongly connected components with more than one node (Tarjan), each sorted.
fn circles(graph: &std::collections::BTreeMap<Vec<String>, Vec<Vec<String>>>) -> Vec<Vec<String>> {
    struct T<'g> {
        g: &'g std::collections::BTreeMap<Vec<String>, Vec<Vec<String>>>,
        index: std::collections::BTreeMap<&'g Vec<String>, (usize, usize)>,
        stack: Vec<&'g Vec<String>>,
        on: std::collections::BTreeSet<&'g Vec<String>>,
        n: usize,
        out: Vec<Vec<String>>,
    }
    fn visit<'g>(t: &mut T<'g>, v: &'g Vec<String>) {
        t.index.insert(v, (t.n, t.n));
        t.n += 1;
        t.stack.push(v);
        t.on.insert(v);
        for w in t.g.get(v).into_iter().flatten() {
            if !t.index.contains_key(w) {
                visit(t, w);
                let lw = t.index[w].1;
                let e = t.index.get_mut(v).unwrap();
                e.1 = e.1.min(lw);
            } else if t.on.contains(w) {
                let iw = t.index[w].0;
                let e = t.index.get_mut(v).unwrap();
                e.1 = e.1.min(iw);
            }
        }
        let (i, l) = t.index[v];
        if i == l {
            let mut c = Vec::new();
            loop {
                let w = t.stack.pop().unwrap();
                t.on.remove(w);
                c.push(w.join("::"));
                if w == v {
                    break;
                }
            }
            if c.len() > 1 {
                c.sort();
                t.out.push(c);
            }
        }
    }
    let mut t = T {
        g: graph,
        index: Default::default(),
        stack: Vec::new(),
        on: Default::default(),
        n: 0,
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !t.index.contains_key(v) {
            visit(&mut t, v);
        }
    }
    t.out
}

/// The file-level import graph of `src/`: an edge from each file (not a `mod.rs`) to every
/// file module it names, other than itself and `mod.rs` files.
fn file_graph() -> std::collections::BTreeMap<Vec<String>, Vec<Vec<String>>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&root, &mut files);
    files.sort();
    let rels: Vec<PathBuf> = files
        .iter()
        .map(|f| f.strip_prefix(&root).unwrap().to_path_buf())
        .collect();
    let is_mod = |r: &Path| r.file_name().is_some_and(|n| n == "mod.rs");
    let modules: std::collections::BTreeSet<Vec<String>> =
        rels.iter().map(|r| module_of(r)).collect();
    let mod_rs: std::collections::BTreeSet<Vec<String>> = rels
        .iter()
        .filter(|r| is_mod(r))
        .map(|r| module_of(r))
        .collect();
    let mut graph = std::collections::BTreeMap::new();
    for (f, rel) in files.iter().zip(&rels) {
        if is_mod(rel) || rel == Path::new("lib.rs") || rel == Path::new("main.rs") {
            continue;
        }
        let own = module_of(rel);
        let text = std::fs::read_to_string(f).unwrap();
        let mut deps: Vec<Vec<String>> = named_paths(&text, &own)
            .iter()
            .filter_map(|p| resolve(p, &modules))
            .filter(|m| **m != own && !mod_rs.contains(*m))
            .cloned()
            .collect();
        deps.sort();
        deps.dedup();
        graph.insert(own, deps);
    }
    graph
}

#[test]
fn sub_layers_are_ordered() {
    let graph = file_graph();
    let mut violations = Vec::new();
    let mut checked = 0;
    for (folder, groups) in SUB_LAYERS {
        let folder: Vec<String> = folder.split("::").map(String::from).collect();
        let group = |child: &str| groups.iter().position(|g| g.contains(&child));
        for (file, deps) in &graph {
            if file.len() <= folder.len() || file[..folder.len()] != folder[..] {
                continue;
            }
            let own_child = &file[folder.len()];
            let own = group(own_child).unwrap_or_else(|| {
                panic!(
                    "{}: `{own_child}` is not in SUB_LAYERS for {}: add it",
                    file.join("::"),
                    folder.join("::")
                )
            });
            for d in deps {
                if d.len() <= folder.len() || d[..folder.len()] != folder[..] {
                    continue;
                }
                checked += 1;
                let theirs = group(&d[folder.len()]).unwrap_or(usize::MAX);
                if theirs > own {
                    violations.push(format!(
                        "{} (sub-layer {own}) uses {} (sub-layer {theirs})",
                        file.join("::"),
                        d.join("::")
                    ));
                }
            }
        }
    }
    assert!(
        checked > 50,
        "only {checked} sub-layer paths: is the scan broken?"
    );
    assert!(
        violations.is_empty(),
        "upward imports between sub-layers:\n{}",
        violations.join("\n")
    );
}

#[test]
fn no_import_circle_between_files() {
    let graph = file_graph();
    let edges: usize = graph.values().map(Vec::len).sum();
    assert!(
        graph.len() > 60 && edges > 200,
        "{} files, {edges} edges: is the scan broken?",
        graph.len()
    );
    let found = circles(&graph);
    assert!(
        found.is_empty(),
        "import circles between files (each line one circle):\n{}",
        found
            .iter()
            .map(|c| c.join(" <-> "))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn the_circle_finder_finds_circles() {
    // a -> b -> c -> a is one circle; d -> a is not in it; e -> e (a self edge) is not a circle
    let v = |s: &str| vec![s.to_string()];
    let g: std::collections::BTreeMap<_, _> = [
        (v("a"), vec![v("b")]),
        (v("b"), vec![v("c")]),
        (v("c"), vec![v("a")]),
        (v("d"), vec![v("a")]),
        (v("e"), vec![v("e")]),
    ]
    .into_iter()
    .collect();
    assert_eq!(circles(&g), vec![vec!["a", "b", "c"]]);
    // the path scanner: crate paths, braced groups and super:: against the file's module
    let own: Vec<String> = ["inference", "model", "forward"].map(String::from).to_vec();
    let p = named_paths(
        "use crate::maps::{chain, j2::J2};\nuse super::rates::Rate; // mycrate::x",
        &own,
    );
    let joined: Vec<String> = p.iter().map(|x| x.join("::")).collect();
    assert!(joined.contains(&"maps::chain".to_string()), "{joined:?}");
    assert!(joined.contains(&"maps::j2::J2".to_string()), "{joined:?}");
    assert!(
        joined.contains(&"inference::model::rates::Rate".to_string()),
        "{joined:?}"
    );
    assert!(
        !joined.iter().any(|x| x.contains("mycrate") || x == "x"),
        "{joined:?}"
    );
}
