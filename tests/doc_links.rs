//! Every relative link of the Markdown documentation resolves (issue 35.3): a link to a file
//! names a file or directory of the repository, and a link to `#anchor` (in the same page or
//! another) names one of that page's headings, as GitHub spells the anchor (lower case,
//! punctuation but `-` and `_` dropped, spaces to `-`, a repeated heading suffixed `-1`,
//! `-2`, ...). Links inside code (fenced blocks, `inline spans`) are not links.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// GitHub's anchor of a heading's text.
fn slug(heading: &str) -> String {
    let text: String = strip_code(heading).replace('`', "");
    text.trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                Some(c)
            } else if c == ' ' {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

/// A line with its inline code spans' contents removed (the backticks kept as markers).
fn strip_code(line: &str) -> String {
    let mut out = String::new();
    let mut inside = false;
    for c in line.chars() {
        if c == '`' {
            inside = !inside;
            out.push('`');
        } else if !inside {
            out.push(c);
        }
    }
    out
}

/// The page's lines outside fenced code blocks.
fn prose(text: &str) -> Vec<(usize, String)> {
    let mut fenced = false;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        if l.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            out.push((i + 1, l.to_string()));
        }
    }
    out
}

fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen: BTreeSet<String> = BTreeSet::new();
    for (_, l) in prose(text) {
        let t = l.trim_start();
        if t.starts_with('#') {
            let h = t.trim_start_matches('#');
            if h.starts_with(' ') {
                let base = slug(h);
                let mut s = base.clone();
                let mut k = 0;
                while seen.contains(&s) {
                    k += 1;
                    s = format!("{base}-{k}");
                }
                seen.insert(s);
            }
        }
    }
    seen
}

/// `(line, target)` of every Markdown link `[text](target)` outside code.
fn links(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, l) in prose(text) {
        let l = strip_code(&l);
        let b = l.as_bytes();
        let mut i = 0;
        while let Some(k) = l[i..].find("](") {
            let start = i + k + 2;
            let Some(end) = l[start..].find(')') else {
                break;
            };
            let target = l[start..start + end].trim();
            // `[x](y)` only: the `]` closes a `[`
            if l[..i + k].contains('[') && !target.is_empty() && b[start] != b' ' {
                out.push((n, target.split_whitespace().next().unwrap().to_string()));
            }
            i = start + end;
        }
    }
    out
}

/// The Markdown pages: README.md and every `.md` under docs/ (where it exists).
fn pages() -> Vec<PathBuf> {
    let mut v = vec![root().join("README.md")];
    fn walk(d: &Path, v: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(d) else { return };
        let mut es: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        es.sort();
        for p in es {
            if p.is_dir() {
                walk(&p, v);
            } else if p.extension().is_some_and(|e| e == "md") {
                v.push(p);
            }
        }
    }
    walk(&root().join("docs"), &mut v);
    v
}

/// Broken relative links of one page: `page:line: target (why)`.
fn broken(page: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(page).unwrap();
    let own = anchors(&text);
    let dir = page.parent().unwrap();
    let mut bad = Vec::new();
    for (n, t) in links(&text) {
        if t.contains("://") || t.starts_with("mailto:") {
            continue;
        }
        let (file, anchor) = match t.split_once('#') {
            Some((f, a)) => (f, Some(a)),
            None => (t.as_str(), None),
        };
        let at = format!("{}:{n}: {t}", page.display());
        let target_anchors = if file.is_empty() {
            Some(own.clone())
        } else {
            let p = dir.join(file);
            if !p.exists() {
                bad.push(format!("{at} (no such file {})", p.display()));
                continue;
            }
            (p.extension().is_some_and(|e| e == "md"))
                .then(|| anchors(&std::fs::read_to_string(&p).unwrap()))
        };
        if let (Some(a), Some(set)) = (anchor, target_anchors) {
            if !set.contains(a) {
                bad.push(format!("{at} (no heading with anchor #{a})"));
            }
        }
    }
    bad
}

#[test]
fn every_relative_link_resolves() {
    let bad: Vec<String> = pages().iter().flat_map(|p| broken(p)).collect();
    assert!(bad.is_empty(), "broken links:\n{}", bad.join("\n"));
}

/// The checker itself: GitHub's anchors, links in code ignored, a broken file link and a
/// broken anchor found (so that the test above can fail).
#[test]
fn the_checker_finds_what_is_broken() {
    assert_eq!(
        slug(" Environment forces (SPEC 7)"),
        "environment-forces-spec-7"
    );
    assert_eq!(
        slug(" Injection–recovery campaigns and Slurm"),
        "injectionrecovery-campaigns-and-slurm"
    );
    let text = "# A\n## A\n[x](#a-1) [y](#b) `[z](#c)`\n```\n[w](#d)\n```\n[f](no/such.md)\n";
    assert_eq!(anchors(text).into_iter().collect::<Vec<_>>(), ["a", "a-1"]);
    let l: Vec<String> = links(text).into_iter().map(|(_, t)| t).collect();
    assert_eq!(l, ["#a-1", "#b", "no/such.md"]);
    let d = std::env::temp_dir().join(format!("sinfonia-links-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("page.md");
    std::fs::write(&p, text).unwrap();
    let b = broken(&p);
    assert_eq!(b.len(), 2, "{b:?}");
    assert!(
        b[0].contains("#b") && b[1].contains("no such file"),
        "{b:?}"
    );
    std::fs::remove_dir_all(&d).ok();
}
