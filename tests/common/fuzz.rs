//! The fuzz harness shared by `fuzz_inputs.rs` and `fuzz_surfaces.rs` (included by each with
//! `#[path = "common/fuzz.rs"] mod fuzz;`): the edits that mutate a valid text, the extreme
//! numbers they swap in, the check of an error message, and the time limit of one call.
#![allow(dead_code)]

use proptest::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::mpsc;
use std::time::Duration;

/// Extreme replacements for a number.
pub const EXTREMES: &[&str] = &[
    "1e308",
    "-1e308",
    "-0",
    "0",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "+inf",
    "1e-320",
    "-1e-320",
    "5e-324",
    "1e400",
    "-1e400",
    "1e20",
    "-1",
    "2.5e6",
    "4294967296",
    "18446744073709551616",
    "0x10",
    "1_000",
    "",
    "1e",
    ".",
    "-",
    "9007199254740993",
];

/// One edit of a text: `kind` picks the edit, `pos` its place (mod the length), `arg` a
/// character or an extreme, `len` a span length.
#[derive(Clone, Debug)]
pub struct Edit {
    pub kind: u8,
    pub pos: usize,
    pub arg: usize,
    pub len: usize,
}

pub fn edit() -> impl Strategy<Value = Edit> {
    (0u8..6, any::<usize>(), any::<usize>(), 1usize..12).prop_map(|(kind, pos, arg, len)| Edit {
        kind,
        pos,
        arg,
        len,
    })
}

/// Characters that matter to the three grammars.
pub const CHARS: &[char] = &[
    ',', '\n', '#', '=', '"', '[', ']', '.', '-', '+', 'e', '0', '1', '9', ' ', '\t', '@', ':',
    '\r', '\u{feff}', 'é', '\'', '{', '}', 'x', '\\', '\0',
];

/// Spans of numbers in `s` (a digit, optionally a leading sign or dot, then digits, dots,
/// exponents).
pub fn number_spans(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut j = i;
            while j < b.len()
                && (b[j].is_ascii_digit()
                    || b[j] == b'.'
                    || b[j] == b'e'
                    || b[j] == b'E'
                    || ((b[j] == b'-' || b[j] == b'+') && j > 0 && matches!(b[j - 1], b'e' | b'E')))
            {
                j += 1;
            }
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            out.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

pub fn char_boundary(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Apply the edits in order (every edit is valid on any text).
pub fn mutate(base: &str, edits: &[Edit]) -> String {
    let mut s = base.to_string();
    for e in edits {
        let n = s.len();
        let at = char_boundary(&s, if n == 0 { 0 } else { e.pos % (n + 1) });
        let end = char_boundary(&s, at + e.len);
        match e.kind {
            // flip: replace one character
            0 => {
                let c = CHARS[e.arg % CHARS.len()];
                let next = char_boundary(&s, at + s[at..].chars().next().map_or(0, char::len_utf8));
                s.replace_range(at..next, &c.to_string());
            }
            // delete a span
            1 => s.replace_range(at..end, ""),
            // duplicate a span
            2 => {
                let piece = s[at..end].to_string();
                s.insert_str(at, &piece);
            }
            // insert a character
            3 => s.insert(at, CHARS[e.arg % CHARS.len()]),
            // swap a number for an extreme (twice as likely)
            _ => {
                let spans = number_spans(&s);
                if !spans.is_empty() {
                    let (a, b) = spans[e.pos % spans.len()];
                    s.replace_range(a..b, EXTREMES[e.arg % EXTREMES.len()]);
                }
            }
        }
    }
    // bounded inputs: no hang from sheer size
    s.truncate(char_boundary(&s, 20_000));
    s
}

/// Whether `text` holds `word` not inside a longer word (so `inf` matches `= inf` but not
/// `infall`).
pub fn has_word(text: &str, word: &str) -> bool {
    let t = text.as_bytes();
    text.match_indices(word).any(|(i, _)| {
        let before = i == 0 || !t[i - 1].is_ascii_alphabetic();
        let j = i + word.len();
        let after = j >= t.len() || !t[j].is_ascii_alphabetic();
        before && after
    })
}

/// An error message must not show a NaN or an infinity that the input did not spell (or
/// overflow to, through an exponent of 309 or more).
pub fn check_message(input: &str, msg: &str) -> Result<(), TestCaseError> {
    let low = input.to_ascii_lowercase();
    // the TOML parser names the keywords it expected ("invalid float, expected `inf`")
    let msg = &msg.replace("`inf`", "").replace("`nan`", "");
    prop_assert!(!msg.is_empty(), "empty error message");
    if !low.contains("nan") {
        prop_assert!(
            !msg.contains("NaN"),
            "NaN in an error message for an input without one: {msg}"
        );
    }
    let overflowing = number_spans(input).iter().any(|&(a, b)| {
        input[a..b]
            .trim_start_matches('-')
            .parse::<f64>()
            .is_ok_and(|v| !v.is_finite())
    }) || low.contains("e4")
        || low.contains("e3");
    if !low.contains("inf") && !overflowing {
        prop_assert!(
            !has_word(msg, "inf"),
            "inf in an error message for an input without one: {msg}"
        );
    }
    Ok(())
}

/// Run `f` on another thread; a panic or more than `secs` seconds is a test failure.
pub fn bounded<T: Send + 'static>(
    secs: u64,
    what: String,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, TestCaseError> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let r = catch_unwind(AssertUnwindSafe(f));
        let _ = tx.send(r);
    });
    match rx.recv_timeout(Duration::from_secs(secs)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(_)) => Err(TestCaseError::fail(format!("panic on {what}"))),
        Err(_) => Err(TestCaseError::fail(format!(
            "no answer within {secs} s on {what}"
        ))),
    }
}

/// A number as a user might write it, extremes included.
pub fn number_text() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => any::<f64>().prop_map(|v| format!("{v}")),
        3 => (-1e3f64..1e3).prop_map(|v| format!("{v:e}")),
        2 => prop::sample::select(EXTREMES).prop_map(str::to_string),
        1 => "[0-9eE.+-]{0,8}",
    ]
}
