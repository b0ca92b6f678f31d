//! Fuzzing on stable Rust (issue 10, item 18): property tests (proptest) that feed arbitrary
//! bytes and mutated valid inputs to the three parsers a user reaches with text — the CSV
//! reader (`PhaseHistory::parse`), the fit-spec parser (`FitPlan::parse`: schema, values, the resolved plan) and the arm-id
//! parser (`bench::registry::parse`) — and require an `Ok` or an `Err`, never a panic, a hang
//! or a non-finite number: every number of an `Ok` result is finite, and an `Err`'s message
//! holds no `NaN` / `inf` that the input did not spell itself.
//!
//! Mutations: flip, delete, duplicate or insert characters, and swap a number for an extreme
//! (1e308, -1e308, -0, nan, inf, 1e-320, 5e-324, 1e400, ...). Inputs are bounded (at most a
//! few kB), so every call is quick; the arm ids that train a J2K model on first use
//! (`j2k-d<d>...`) are filtered out, and an arm that parses is stepped once under a time limit.
//!
//! Case counts: CSV 3 x 600, spec 3 x 300, arm ids 3 x 150 (each accepted arm with a window
//! up to 2 T_isco is also stepped one window), drawn from a fixed seed (`common::prop_config`:
//! every run draws the same cases; `PROPTEST_CASES=N PROPTEST_RNG_SEED=S` searches further,
//! and a failure found so is shrunk and saved in `fuzz_inputs.proptest-regressions`, replayed
//! by every later run). Whole file: a few seconds in release mode.

mod common;
#[path = "common/fuzz.rs"]
mod fuzz;

use fuzz::*;

use proptest::prelude::*;
use sinfonia::bench::registry::{self, Arm, DEFAULT_BENCH};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::data::history::{to_csv_string, PhaseHistory};
use sinfonia::physics::system::System;

// ---------------------------------------------------------------------------------------
// CSV reader

/// A valid history: header, a comment, `n` rows of a steadily advancing phase (wrapped or
/// not).
fn valid_csv(n: usize, wrapped: bool) -> String {
    let t: Vec<f64> = (0..n).map(|i| 0.5 * i as f64).collect();
    let phase: Vec<f64> = t
        .iter()
        .map(|&t| {
            let p = 1.3 * t + 0.01 * t * t;
            if wrapped {
                sinfonia::physics::system::wrap(p)
            } else {
                p
            }
        })
        .collect();
    format!("# a history\n{}", to_csv_string(&t, &phase))
}

fn check_csv(text: &str) -> Result<(), TestCaseError> {
    let owned = text.to_string();
    let r = bounded(10, format!("CSV {text:?}"), move || {
        PhaseHistory::parse(&owned, "fuzz.csv")
    })?;
    match r {
        Ok(h) => {
            prop_assert!(h.t.len() >= sinfonia::inference::data::history::MIN_ROWS);
            prop_assert_eq!(h.t.len(), h.phase.len());
            prop_assert!(h.t.iter().chain(&h.phase).all(|v| v.is_finite()));
            prop_assert!(h.t.windows(2).all(|w| w[1] > w[0]), "t not increasing");
            prop_assert!(
                h.phase
                    .windows(2)
                    .all(|w| (w[1] - w[0]).abs() < std::f64::consts::PI),
                "unwrapped phase steps >= pi"
            );
            // the interpolant answers inside the span with finite values
            let (a, b) = (h.t[0], *h.t.last().unwrap());
            for u in [0.0, 0.3, 0.5, 0.99, 1.0] {
                let x = a + u * (b - a);
                if let Some(p) = h.phase_at(x) {
                    prop_assert!(p.is_finite(), "phase_at({x}) = {p}");
                }
            }
        }
        Err(e) => check_message(text, &e.to_string())?,
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(600))]

    /// Arbitrary bytes (lossily UTF-8) with and without a header in front.
    #[test]
    fn csv_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..600), header in any::<bool>()) {
        let body = String::from_utf8_lossy(&bytes);
        let text = if header { format!("t,phase\n{body}") } else { body.into_owned() };
        check_csv(&text)?;
    }

    /// Well-formed rows of arbitrary and extreme numbers (reaches the numeric checks).
    #[test]
    fn csv_extreme_rows(rows in prop::collection::vec((number_text(), number_text()), 0..40)) {
        let mut text = String::from("t,phase\n");
        for (a, b) in &rows {
            text.push_str(&format!("{a},{b}\n"));
        }
        check_csv(&text)?;
    }

    /// A valid history (wrapped or unwrapped), then 1 to 8 edits.
    #[test]
    fn csv_mutated_valid(n in 8usize..60, wrapped in any::<bool>(), edits in prop::collection::vec(edit(), 1..8)) {
        let text = mutate(&valid_csv(n, wrapped), &edits);
        check_csv(&text)?;
    }
}

#[test]
fn csv_bases_are_valid() {
    for wrapped in [false, true] {
        let h = PhaseHistory::parse(&valid_csv(20, wrapped), "base.csv").unwrap();
        assert_eq!(h.t.len(), 20);
    }
}

// ---------------------------------------------------------------------------------------
// Fit specs

fn shipped_specs() -> Vec<(String, String)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fits");
    let mut v: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    assert!(v.len() >= 5, "expected the shipped fits/*.toml");
    v
}

/// Every float in a serialised spec.
fn floats(v: &toml::Value, path: &str, out: &mut Vec<(String, f64)>) {
    match v {
        toml::Value::Float(x) => out.push((path.to_string(), *x)),
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                floats(x, &format!("{path}[{i}]"), out);
            }
        }
        toml::Value::Table(t) => {
            for (k, x) in t {
                floats(x, &format!("{path}.{k}"), out);
            }
        }
        _ => {}
    }
}

fn check_spec(text: &str) -> Result<(), TestCaseError> {
    let owned = text.to_string();
    let r = bounded(10, format!("spec {text:?}"), move || {
        // the whole check a spec gets before any work: schema, values, the resolved plan
        FitPlan::parse(&owned, "fuzz.toml").map(|p| toml::Value::try_from(&p.spec))
    })?;
    match r {
        Ok(value) => {
            let value =
                value.map_err(|e| TestCaseError::fail(format!("spec does not serialise: {e}")))?;
            let mut fl = Vec::new();
            floats(&value, "", &mut fl);
            for (path, x) in fl {
                prop_assert!(x.is_finite(), "accepted spec holds {path} = {x}:\n{text}");
            }
        }
        Err(e) => check_message(text, &e.to_string())?,
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(300))]

    /// Arbitrary printable text and arbitrary bytes.
    #[test]
    fn spec_arbitrary_text(s in "[ -~\n]{0,400}", bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        check_spec(&s)?;
        check_spec(&String::from_utf8_lossy(&bytes))?;
    }

    /// A shipped spec, then 1 to 6 edits (mostly number swaps).
    #[test]
    fn spec_mutated_shipped(which in any::<usize>(), edits in prop::collection::vec(edit(), 1..6)) {
        let specs = shipped_specs();
        let (_, base) = &specs[which % specs.len()];
        check_spec(&mutate(base, &edits))?;
    }

    /// A shipped spec with one key's value replaced by an extreme (every field reachable).
    #[test]
    fn spec_extreme_value(which in any::<usize>(), line in any::<usize>(), v in prop::sample::select(EXTREMES)) {
        let specs = shipped_specs();
        let (_, base) = &specs[which % specs.len()];
        let lines: Vec<&str> = base.lines().collect();
        let keyed: Vec<usize> = (0..lines.len())
            .filter(|&i| lines[i].contains('=') && !lines[i].trim_start().starts_with('#'))
            .collect();
        let k = keyed[line % keyed.len()];
        let key = lines[k].split('=').next().unwrap();
        let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        out[k] = format!("{key}= {v}");
        check_spec(&out.join("\n"))?;
    }
}

#[test]
fn shipped_specs_parse() {
    for (name, text) in shipped_specs() {
        FitPlan::parse(&text, &name).unwrap_or_else(|e| panic!("{name}: {e}"));
        check_spec(&text).unwrap();
    }
}

// ---------------------------------------------------------------------------------------
// Arm ids

/// J2K ids of a degree train a model on first use (slow): not fuzzed here.
fn trains(id: &str) -> bool {
    id.split('@').next().unwrap_or("").starts_with("j2k-d")
}

fn base_ids() -> Vec<String> {
    let mut v: Vec<String> = DEFAULT_BENCH
        .iter()
        .filter(|id| !trains(id))
        .map(|s| s.to_string())
        .collect();
    v.extend(
        [
            "j2-exp:nodes=3@orbit",
            "j2-exp1+proj:arc=mid@isco",
            "j2-exp:tol=1e-12@0.5orbit",
            "j2-exp:mid=4,per-orbit=2@2orbit",
            "j2-exp:rk4=3@isco",
            "j2-exp:rk4-per-orbit=2@0.1",
            "j2-single+proj:arc=start@isco",
            "j1-taylor5@isco",
            "rk45",
            "dop853-floor",
        ]
        .map(String::from),
    );
    v
}

fn check_arm(id: &str) -> Result<(), TestCaseError> {
    if trains(id) {
        return Ok(());
    }
    let owned = id.to_string();
    let t0 = std::time::Instant::now();
    let slow = id.to_string();
    let r = bounded(30, format!("arm id {id:?}"), move || {
        let sys = System::paper();
        let law = sys.vacuum().with_drag(3e-8, 1.0);
        registry::parse(&owned, &sys, &law).map(|spec| {
            // a parsed arm must run: one window from the start state answers Ok (finite) or
            // Err, also for windows of extreme length
            let z0 = sys.z0();
            let (window, nums, step) = match &spec.built {
                Arm::Map { map, rule } => {
                    let h = rule.h(&z0);
                    let step = h.as_ref().ok().map(|&h| {
                        if h <= 2.0 * sys.t_isco {
                            Some(map.step(&z0, h))
                        } else {
                            None
                        }
                    });
                    (
                        spec.window.clone(),
                        h.ok().into_iter().collect::<Vec<f64>>(),
                        step.flatten(),
                    )
                }
                Arm::Rk45 { rtol } | Arm::Dop853 { rtol } => {
                    (spec.window.clone(), vec![*rtol], None)
                }
            };
            (window, nums, step)
        })
    })?;
    if t0.elapsed().as_secs_f64() > 2.0 {
        eprintln!("slow arm {slow:?}: {:.2} s", t0.elapsed().as_secs_f64());
    }
    match r {
        Ok((window, nums, step)) => {
            prop_assert!(!window.is_empty(), "empty window label for {id:?}");
            prop_assert!(
                !window.contains("NaN") && !has_word(&window, "inf"),
                "label {window}"
            );
            for x in nums {
                prop_assert!(x.is_finite() && x > 0.0, "{id:?}: window/tolerance {x}");
            }
            match step {
                Some(Ok(z)) => {
                    prop_assert!(z.iter().all(|v| v.is_finite()), "{id:?} stepped to {z:?}")
                }
                Some(Err(e)) => check_message(id, &e.to_string())?,
                None => {}
            }
        }
        Err(e) => check_message(id, &e.to_string())?,
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(150))]

    /// Arbitrary short ids from the id alphabet and from any printable character.
    #[test]
    fn arm_arbitrary(a in "[a-z0-9@:=,+.-]{0,24}", b in "\\PC{0,24}") {
        check_arm(&a)?;
        check_arm(&b)?;
    }

    /// Valid ids (the default bench and option forms), then 1 to 4 edits.
    #[test]
    fn arm_mutated_valid(which in any::<usize>(), edits in prop::collection::vec(edit(), 1..4)) {
        let ids = base_ids();
        check_arm(&mutate(&ids[which % ids.len()], &edits))?;
    }

    /// An arm with an extreme window or option value.
    #[test]
    fn arm_extreme_parts(which in any::<usize>(), v in prop::sample::select(EXTREMES), opt in 0usize..9) {
        let ids = base_ids();
        let arm = ids[which % ids.len()].split('@').next().unwrap().to_string();
        let id = match opt {
            0 => format!("{arm}@{v}"),
            1 => format!("{arm}@{v}orbit"),
            2 => format!("j2-exp:nodes={v}@orbit"),
            3 => format!("j2-exp:tol={v}@isco"),
            4 => format!("j2-exp:rk4-per-orbit={v}@isco"),
            5 => format!("j2-exp:per-orbit={v}@isco"),
            6 => format!("j2-exp:mid={v}@isco"),
            7 => format!("rk45@{v}"),
            _ => format!("j2k-identity:seed={v}@isco"),
        };
        check_arm(&id)?;
    }
}

#[test]
fn base_ids_parse() {
    let sys = System::paper();
    let law = sys.vacuum();
    for id in base_ids() {
        registry::parse(&id, &sys, &law).unwrap_or_else(|e| panic!("{id}: {}", e));
    }
}

/// Phases near the ends of f64 whose step overflows: an error that names the values, not a
/// step of `-inf` (found by `csv_extreme_rows`' number swaps).
#[test]
fn csv_overflowing_step_is_named() {
    let mut text = String::from("t,phase\n");
    for i in 0..10 {
        let p = if i % 2 == 0 { "1e308" } else { "-1e308" };
        text.push_str(&format!("{i},{p}\n"));
    }
    let e = PhaseHistory::parse(&text, "x.csv").unwrap_err().to_string();
    assert!(!has_word(&e, "inf") && e.contains("1e308"), "{e}");
}

/// `rk4-per-orbit=1e308` parsed and then stepped `ceil(1e308 h / T)` RK4 sub-steps: an
/// endless window (found by `arm_extreme_parts`). Now capped at 256 per orbit like `rk4=K`.
#[test]
fn rk4_per_orbit_is_bounded() {
    let sys = System::paper();
    let law = sys.vacuum();
    for v in ["1e308", "inf", "257"] {
        let id = format!("j2-exp:rk4-per-orbit={v}@isco");
        assert!(registry::parse(&id, &sys, &law).is_err(), "{id} accepted");
    }
    assert!(registry::parse("j2-exp:rk4-per-orbit=256@isco", &sys, &law).is_ok());
}
