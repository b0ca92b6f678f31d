//! Fuzzing the inputs added since `fuzz_inputs.rs` (issue 29, "Fuzz the new inputs"), with
//! its harness (`common/fuzz.rs`: the edits, the extreme numbers, the message check and the
//! time limit): the fit spec's `[prior]`, `[sampler]` and `[campaign]` sections
//! (`FitPlan::parse`, then `FitPlan::priors` and `campaign::campaign_priors`, which
//! `sinfonia sample` and `sinfonia campaign` call before any work), the campaign's command
//! line (`Cli::try_parse_from`, and `campaign sbatch` run into a temp dir), the landscape
//! part files that `landscape --shard i/n --parts DIR` writes and `--merge DIR` reads
//! (through `cli::landscape::run`, their only reader), and a campaign directory's manifest
//! and per-injection result files (`cli::campaign::read_campaign`, then `campaign::merge`).
//!
//! Every call answers `Ok` or `Err` within its time limit, never a panic, a hang or an
//! allocation abort. An `Ok` holds only finite numbers inside their validated ranges (a
//! prior's support, its inverse CDF and its density; the sampler's walkers, steps, ball and
//! storage; a merged landscape's RMS; a merged campaign's statistics), and a sampler's
//! accepted settings run on a cheap Gaussian target over the spec's priors (the ensemble up
//! to 2e4 walker-steps, nested sampling up to 60 live points). The landscape targets run the
//! command itself, so its summary lines appear on stdout (written past the test harness's
//! capture). An `Err` names its section, field, file or line,
//! and holds no `NaN` / `inf` that the input did not spell.
//!
//! Base cases: `tests/fixtures/{sample,campaign}-short.toml` and the shipped likelihood
//! specs `fits/{campaign,paper-drag-noise,bns-drag}.toml`, each with its section replaced by
//! a generated one (every prior kind, unknown kinds, missing and extra fields, wrong types;
//! every sampler key with small, huge, negative, fractional and non-numeric values); landscape
//! parts computed at test time (`campaign-short`, grid 3x2, two shards); a campaign
//! directory written from the library's own types (`Manifest`, `InjectionResult`, serialised
//! as `sinfonia campaign` writes them), with one failed injection. Mutations: the text edits
//! of `fuzz_inputs.rs` (flip, delete, duplicate, insert, swap a number for an extreme), and
//! for the JSON files a leaf of the document replaced by an extreme JSON value.
//!
//! Case counts (fixed seed, `common::prop_config`): prior 2 x 300, sampler 2 x 400 (of
//! which ~60 runs), campaign section 200, campaign command line 300, `Shard::parse` 300,
//! sbatch 100, landscape parts 3 x 150, campaign files 3 x 200, and every leaf of the
//! manifest and of two result files set to each of 22 extreme JSON values (~1200 cases).
//! Whole file: about 5 s in release mode on 2 idle cores (9 s beside another build).
//! `FUZZ_STATS=1 ... --nocapture` prints one `STAT` line per case (what the draws reach).
//! A failure found with `PROPTEST_CASES=N PROPTEST_RNG_SEED=S` is saved in
//! `fuzz_surfaces.proptest-regressions`; the bugs found so far are plain `#[test]`s at the
//! end.

mod common;
#[path = "common/fuzz.rs"]
mod fuzz;

use clap::Parser;
use common::Tmp;
use fuzz::*;
use proptest::prelude::*;
use sinfonia::cli::campaign::{read_campaign, CampaignAction, CampaignArgs};
use sinfonia::cli::landscape::LandscapeArgs;
use sinfonia::cli::{Cli, Command};
use sinfonia::inference::analysis::campaign::{
    self as camp, draw, injection_seed, sub_seed, InjectionResult, Manifest, Shard, FORMAT,
    MAX_SHARDS, PARAMS, STREAM_NOISE,
};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::config::schema::{Mode, PriorSpec};
use sinfonia::inference::config::spec::BALL_MIN;
use sinfonia::inference::model::priors::Prior;
use sinfonia::inference::sampling::{self, ensemble, Problem, SamplerKind, Settings, Target};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// With `FUZZ_STATS` set, one line per case on stderr (`STAT target outcome`), to count
/// what the draws reach: `FUZZ_STATS=1 cargo test --release --test fuzz_surfaces 2>&1 |
/// grep ^STAT | sort | uniq -c`.
fn stat(target: &str, outcome: &str) {
    if std::env::var_os("FUZZ_STATS").is_some() {
        let clean: String = outcome
            .chars()
            .map(|c| if c.is_control() { '?' } else { c })
            .collect();
        eprintln!("STAT {target} {clean}");
    }
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)).unwrap()
}

/// The likelihood-mode specs the section targets start from.
fn bases() -> &'static [(String, String)] {
    static B: OnceLock<Vec<(String, String)>> = OnceLock::new();
    B.get_or_init(|| {
        [
            "tests/fixtures/sample-short.toml",
            "tests/fixtures/campaign-short.toml",
            "fits/campaign.toml",
            "fits/paper-drag-noise.toml",
            "fits/bns-drag.toml",
        ]
        .iter()
        .map(|f| (f.to_string(), read(f)))
        .collect()
    })
}

/// `text` without its table `[name]` (and `[name.*]`), up to the next table header.
fn without_section(text: &str, name: &str) -> String {
    let mut out = String::new();
    let mut skip = false;
    for l in text.lines() {
        let t = l.trim_start();
        if t.starts_with('[') {
            skip = t.starts_with(&format!("[{name}]")) || t.starts_with(&format!("[{name}."));
        }
        if !skip {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

/// Run `f` on the parsed plan of `text` under the time limit.
fn with_plan<T: Send + 'static>(
    text: &str,
    f: impl FnOnce(&FitPlan) -> T + Send + 'static,
) -> Result<sinfonia::error::Result<T>, TestCaseError> {
    let owned = text.to_string();
    bounded(10, format!("spec {text:?}"), move || {
        FitPlan::parse(&owned, "fuzz.toml").map(|p| f(&p))
    })
}

/// An error message: the harness's check, and it names `what` or a line of the spec
/// (`fuzz.toml:N:`, N > 0: the schema's errors quote the line, e.g. an unknown key).
fn check_named(input: &str, msg: &str, what: &[&str]) -> Result<(), TestCaseError> {
    check_message(input, msg)?;
    let line = msg
        .strip_prefix("fuzz.toml:")
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.parse::<usize>().ok())
        .is_some_and(|n| n > 0);
    prop_assert!(
        line || what.iter().any(|w| msg.contains(w)),
        "the message does not name {what:?}: {msg}\ninput:\n{input}"
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------
// [prior]

/// A number for a prior: plausible values (so that many priors pass the schema and reach
/// the value checks) and the harness's arbitrary and extreme ones.
fn prior_number() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(&[
            "1e-9", "1e-5", "3e-5", "2e-6", "-2.0", "6.0", "0.5", "1.5", "1.0", "0.0", "1e-4",
            "0.99", "1.01", "-6.28", "6.28", "3e-6", "1e-2", "2e-5", "1", "-1e300", "1e300",
            "1e-160", "1e-300", "1e154",
        ][..])
        .prop_map(str::to_string),
        3 => number_text(),
    ]
}

/// One prior's TOML value: every kind, and malformed ones.
fn prior_value() -> impl Strategy<Value = String> {
    let n = prior_number;
    let opt = || prop::option::of(prior_number());
    prop_oneof![
        2 => (n(), n()).prop_map(|(a, b)| format!("{{ dist = \"uniform\", min = {a}, max = {b} }}")),
        2 => (n(), n()).prop_map(|(a, b)| format!("{{ dist = \"log-uniform\", min = {a}, max = {b} }}")),
        2 => (n(), n()).prop_map(|(a, b)| format!("{{ dist = \"normal\", mean = {a}, sigma = {b} }}")),
        2 => (n(), n(), opt(), opt()).prop_map(|(a, b, lo, hi)| {
            let mut s = format!("{{ dist = \"normal\", mean = {a}, sigma = {b}");
            if let Some(lo) = lo {
                s.push_str(&format!(", min = {lo}"));
            }
            if let Some(hi) = hi {
                s.push_str(&format!(", max = {hi}"));
            }
            s + " }"
        }),
        1 => n().prop_map(|v| format!("{{ dist = \"fixed\", value = {v} }}")),
        1 => prop::sample::select(&[
            "{ dist = \"gauss\", mean = 1.0, sigma = 1.0 }",
            "{ dist = \"uniform\", min = 1.0 }",
            "{ dist = \"uniform\", min = 0.0, max = 1.0, extra = 2 }",
            "{ dist = \"normal\", mean = 1.0 }",
            "{ dist = \"fixed\" }",
            "\"uniform\"",
            "1.0",
            "[0.0, 1.0]",
            "{ dist = 3 }",
            "{ min = 0.0, max = 1.0 }",
            "{ dist = \"fixed\", value = \"one\" }",
            "{ dist = \"normal\", mean = 1.0, sigma = 1.0, min = \"a\" }",
            "{}",
            "{ dist = \"log-uniform\", min = 1, max = 10 }",
            "{ dist = \"Uniform\", min = 0.0, max = 1.0 }",
            "{ dist = \"uniform\", min = 2.0, max = 1.0 }",
            "{ dist = \"log-uniform\", min = -1.0, max = 1.0 }",
            "{ dist = \"normal\", mean = 0.0, sigma = 1.0, min = 40.0, max = 50.0 }",
            "{ dist = \"normal\", mean = 0.0, sigma = -1.0 }",
            "{ dist = \"uniform\", min = -1e308, max = 1e308 }",
            "{ dist = \"log-uniform\", min = 5e-324, max = 1e308 }",
            "{ dist = \"normal\", mean = 1e308, sigma = 1e307 }",
            "{ dist = \"normal\", mean = 0.0, sigma = 1e-200 }",
        ][..])
        .prop_map(str::to_string),
    ]
}

/// A well-formed prior of every kind, its numbers ordered (so that most reach the value
/// checks and the sampler's use), from ordinary to extreme scales.
fn good_prior() -> impl Strategy<Value = String> {
    let at = || {
        prop::sample::select(
            &[
                -1e300, -6.0, -2.0, -1e-9, 0.0, 1e-300, 1e-9, 2e-6, 1e-5, 0.5, 1.0, 3.0, 1e10,
                1e300,
            ][..],
        )
    };
    let width =
        || prop::sample::select(&[1e-300, 1e-12, 1e-6, 0.5, 1.0, 8.0, 1e3, 1e20, 1e300][..]);
    let k = || prop::sample::select(&[0.0, 1e-9, 0.5, 1.0, 3.0, 10.0, 40.0][..]);
    prop_oneof![
        (at(), width())
            .prop_map(|(a, w)| format!("{{ dist = \"uniform\", min = {a:e}, max = {:e} }}", a + w)),
        (
            prop::sample::select(&[5e-324, 1e-300, 1e-9, 2e-6, 1e-5, 1.0, 1e300][..]),
            prop::sample::select(&[1.0 + 1e-15, 1.0000001, 3.0, 10.0, 1e4, 1e300][..])
        )
            .prop_map(|(a, f)| format!(
                "{{ dist = \"log-uniform\", min = {a:e}, max = {:e} }}",
                a * f
            )),
        (at(), width(), prop::option::of((k(), k()))).prop_map(|(m, s, t)| match t {
            None => format!("{{ dist = \"normal\", mean = {m:e}, sigma = {s:e} }}"),
            Some((a, b)) => format!(
                "{{ dist = \"normal\", mean = {m:e}, sigma = {s:e}, min = {:e}, max = {:e} }}",
                m - a * s,
                m + b * s
            ),
        }),
        at().prop_map(|v| format!("{{ dist = \"fixed\", value = {v:e} }}")),
    ]
}

/// A generated `[prior]` table: each parameter's entry (well-formed, arbitrary or none), an
/// unknown parameter's now and then, and a repeated key now and then (a TOML error).
fn prior_section() -> impl Strategy<Value = String> {
    let entry = || {
        prop_oneof![
            5 => good_prior().prop_map(Some),
            1 => prior_value().prop_map(Some),
            3 => Just(None),
        ]
    };
    (
        prop::collection::vec(entry(), 5),
        prop::option::weighted(0.1, (0usize..6, prior_value())),
    )
        .prop_map(|(v, extra)| {
            let names = ["kappa", "p", "phi0", "time_scale", "eps", "ln_kappa"];
            let mut s = String::from("\n[prior]\n");
            for (k, val) in v.iter().enumerate() {
                if let Some(val) = val {
                    s.push_str(&format!("{} = {val}\n", names[k]));
                }
            }
            if let Some((k, val)) = extra.filter(|(k, _)| *k == 5 || v[*k].is_none()) {
                s.push_str(&format!("{} = {val}\n", names[k]));
            }
            s
        })
}

/// A resolved prior is usable: a finite support with width, an inverse CDF inside it and a
/// density that is a number there.
fn check_prior(name: &str, p: &Prior, text: &str) -> Result<(), TestCaseError> {
    let [lo, hi] = p.support();
    prop_assert!(
        lo.is_finite() && hi.is_finite() && lo < hi && (hi - lo).is_finite(),
        "prior.{name} {p:?}: support [{lo}, {hi}]\n{text}"
    );
    prop_assert!(p.curvature().is_finite(), "prior.{name} {p:?}: curvature");
    for u in [0.0, 1e-300, 1e-12, 0.1, 0.5, 0.9, 1.0 - 1e-12, 1.0] {
        let x = p.from_unit(u);
        prop_assert!(
            x.is_finite() && x >= lo && x <= hi,
            "prior.{name} {p:?}: from_unit({u}) = {x} outside [{lo}, {hi}]\n{text}"
        );
        let d = p.ln_pdf(x);
        prop_assert!(!d.is_nan(), "prior.{name} {p:?}: ln_pdf({x}) = NaN");
        if u > 0.0 && u < 1.0 {
            prop_assert!(
                d.is_finite(),
                "prior.{name} {p:?}: ln_pdf({x}) = {d} inside the support\n{text}"
            );
        }
    }
    Ok(())
}

type Priors = sinfonia::error::Result<[Option<Prior>; sinfonia::inference::model::likelihood::NP]>;
type CampaignPriors = sinfonia::error::Result<Vec<Prior>>;

fn check_priors(text: &str) -> Result<(), TestCaseError> {
    let r = with_plan(text, |plan| -> (Priors, CampaignPriors) {
        (plan.priors(), camp::campaign_priors(plan))
    })?;
    stat(
        "prior",
        match &r {
            Err(_) => "spec-err",
            Ok((Err(_), _)) => "priors-err",
            Ok((Ok(_), Err(_))) => "priors-ok campaign-err",
            Ok((Ok(_), Ok(_))) => "priors-ok campaign-ok",
        },
    );
    if let Err(e) = &r {
        stat(
            "prior-why",
            &e.to_string().chars().take(90).collect::<String>(),
        );
    }
    match r {
        Err(e) => check_named(text, &e.to_string(), &["prior"])?,
        Ok((pr, cp)) => {
            match pr {
                Ok(arr) => {
                    for (name, p) in PriorSpec::NAMES.iter().zip(arr) {
                        if let Some(p) = p {
                            check_prior(name, &p, text)?;
                        }
                    }
                }
                Err(e) => check_named(text, &e.to_string(), &["prior"])?,
            }
            match cp {
                Ok(v) => {
                    prop_assert_eq!(v.len(), 2);
                    for (name, p) in PARAMS.iter().zip(&v) {
                        check_prior(name, p, text)?;
                    }
                    prop_assert!(v[0].support()[0] > 0.0, "kappa prior {:?}", v[0]);
                    for k in 0..4 {
                        let x = draw(&v, injection_seed(1, k));
                        for (p, x) in v.iter().zip(&x) {
                            let [lo, hi] = p.support();
                            prop_assert!(x.is_finite() && *x >= lo && *x <= hi, "draw {x}");
                        }
                    }
                }
                Err(e) => check_message(text, &e.to_string())?,
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(300))]

    /// A base spec with its `[prior]` replaced by a generated one.
    #[test]
    fn prior_generated(which in any::<usize>(), section in prior_section()) {
        let (_, base) = &bases()[which % bases().len()];
        let text = without_section(base, "prior") + &section;
        check_priors(&text)?;
    }

    /// A generated `[prior]`, then 1 to 4 edits of the section's text.
    #[test]
    fn prior_mutated(which in any::<usize>(), section in prior_section(), edits in prop::collection::vec(edit(), 1..4)) {
        let (_, base) = &bases()[which % bases().len()];
        let text = without_section(base, "prior") + &mutate(&section, &edits);
        check_priors(&text)?;
    }
}

/// A `[vacuum.prior]` table of Gaussian widths (the defaults of the free vacuum
/// parameters' priors), ordinary to extreme.
fn vacuum_prior_section() -> impl Strategy<Value = String> {
    let w = || {
        prop::option::of(prop_oneof![
            3 => prop::sample::select(&[
                "1e-4", "1e-2", "0.5", "5e-324", "1e-300", "1e-160", "1e300", "1e308", "0",
                "-1e-4", "1",
            ][..])
            .prop_map(str::to_string),
            1 => number_text(),
        ])
    };
    (w(), w(), w()).prop_map(|(a, b, c)| {
        let mut s = String::from("\n[vacuum.prior]\n");
        for (k, v) in [("phi0", a), ("time_scale", b), ("eps", c)] {
            if let Some(v) = v {
                s.push_str(&format!("{k} = {v}\n"));
            }
        }
        s
    })
}

proptest! {
    #![proptest_config(common::prop_config(200))]

    /// A base spec with its `[vacuum.prior]` widths replaced, and now and then its `[prior]`.
    #[test]
    fn vacuum_prior_generated(which in any::<usize>(), section in vacuum_prior_section(), prior in prop::option::weighted(0.3, prior_section())) {
        let (_, base) = &bases()[which % bases().len()];
        let mut text = without_section(base, "vacuum.prior") + &section;
        if let Some(p) = prior {
            text = without_section(&text, "prior") + &p;
        }
        check_priors(&text)?;
    }
}

#[test]
fn prior_bases_are_valid() {
    for (name, text) in bases() {
        let plan = FitPlan::parse(text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        plan.priors().unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

// ---------------------------------------------------------------------------------------
// [sampler]

/// A `[sampler]` value: counts small and huge, negative, fractional and non-numeric.
fn sampler_value() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(&[
            "0", "1", "2", "3", "4", "5", "7", "8", "9", "10", "12", "50", "100", "200", "300",
            "1000", "4000", "99999", "100000", "100001", "10000000", "10000001", "4294967296",
            "9223372036854775807", "18446744073709551615", "18446744073709551616", "-1",
            "-9223372036854775808", "1e7", "0.1", "1e-6", "9.9e-7", "50.0", "1e-300", "1e300",
            "0.5", "2.5", "-0.1", "\"auto\"", "true", "[1, 2]", "{}", "\"\"",
        ][..])
        .prop_map(str::to_string),
        2 => number_text(),
        1 => any::<u64>().prop_map(|v| v.to_string()),
    ]
}

/// Each key's own plausible values, its edges among them.
const SAMPLER_PLAUSIBLE: [(&str, &[&str]); 6] = [
    (
        "walkers",
        &[
            "0", "4", "8", "12", "16", "32", "3", "1", "100000", "100001",
        ],
    ),
    (
        "max_steps",
        &["1", "10", "100", "300", "1000", "0", "10000000", "10000001"],
    ),
    (
        "tau_multiple",
        &["1e-300", "0.5", "5", "50.0", "1e300", "0", "-1.0"],
    ),
    (
        "ball",
        &["1e-6", "9.99e-7", "0.1", "1.0", "10", "1e300", "0.0"],
    ),
    ("live", &["10", "20", "50", "9", "100000", "100001", "400"]),
    ("seed", &["0", "1", "18446744073709551615", "-1"]),
];

/// A generated `[sampler]` table: each key with one of its plausible values, an arbitrary
/// value or none, and now and then an unknown key (`burn`, `nested`, `thin`).
fn sampler_section() -> impl Strategy<Value = String> {
    let entry = || {
        prop_oneof![
            6 => any::<usize>().prop_map(|i| Some(Ok(i))),
            1 => sampler_value().prop_map(|v| Some(Err(v))),
            3 => Just(None),
        ]
    };
    (
        prop::collection::vec(entry(), 6),
        prop::option::weighted(
            0.1,
            (
                prop::sample::select(&["burn", "nested", "thin", "Walkers"][..]),
                sampler_value(),
            ),
        ),
    )
        .prop_map(|(v, extra)| {
            let mut s = String::from("\n[sampler]\n");
            for ((key, vals), e) in SAMPLER_PLAUSIBLE.iter().zip(v) {
                match e {
                    Some(Ok(i)) => s.push_str(&format!("{key} = {}\n", vals[i % vals.len()])),
                    Some(Err(val)) => s.push_str(&format!("{key} = {val}\n")),
                    None => {}
                }
            }
            if let Some((key, val)) = extra {
                s.push_str(&format!("{key} = {val}\n"));
            }
            s
        })
}

/// A cheap posterior over the spec's priors: independent Gaussians about each prior's
/// median, a tenth of its width wide.
struct Cheap {
    priors: Vec<Prior>,
}

impl Cheap {
    fn centre(&self) -> Vec<f64> {
        self.priors.iter().map(|p| p.from_unit(0.5)).collect()
    }
    fn width(&self, i: usize) -> f64 {
        let [lo, hi] = self.priors[i].support();
        0.1 * (hi - lo)
    }
}

impl Target for Cheap {
    fn dim(&self) -> usize {
        self.priors.len()
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        let c = self.centre();
        -0.5 * (0..x.len())
            .map(|i| ((x[i] - c[i]) / self.width(i)).powi(2))
            .sum::<f64>()
    }
    fn ln_prior(&self, x: &[f64]) -> f64 {
        self.priors.iter().zip(x).map(|(p, v)| p.ln_pdf(*v)).sum()
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        self.priors
            .iter()
            .zip(u)
            .map(|(p, v)| p.from_unit(*v))
            .collect()
    }
}

/// What a spec's sampler check leaves to run: the settings and the sampled priors.
type SamplerOut = (
    sinfonia::inference::config::schema::SamplerSpec,
    Option<Vec<Prior>>,
);

fn check_sampler(text: &str, run: bool) -> Result<(), TestCaseError> {
    let r = with_plan(text, |plan| -> SamplerOut {
        let pr = plan
            .priors()
            .ok()
            .map(|a| a.into_iter().flatten().collect());
        (plan.spec.sampler, pr)
    })?;
    stat("sampler", if r.is_ok() { "ok" } else { "err" });
    if let Err(e) = &r {
        stat(
            "sampler-why",
            &e.to_string().chars().take(90).collect::<String>(),
        );
    }
    let (sm, priors) = match r {
        Err(e) => return check_named(text, &e.to_string(), &["sampler", "prior"]),
        Ok(x) => x,
    };
    prop_assert!(
        sm.walkers == 0 || (4..=100_000).contains(&sm.walkers),
        "walkers {}",
        sm.walkers
    );
    prop_assert!(
        (1..=10_000_000).contains(&sm.max_steps),
        "max_steps {}",
        sm.max_steps
    );
    prop_assert!(sm.tau_multiple.is_finite() && sm.tau_multiple > 0.0);
    prop_assert!(
        sm.ball.is_finite() && sm.ball >= BALL_MIN,
        "ball {}",
        sm.ball
    );
    prop_assert!((10..=100_000).contains(&sm.live), "live {}", sm.live);
    let Some(priors) = priors else {
        return Ok(());
    };
    let dim = priors.len();
    let walkers = ensemble::walker_count(sm.walkers, dim);
    prop_assert!(walkers >= 2 * dim, "{walkers} walkers for {dim} parameters");
    let bytes = ensemble::storage_bytes(walkers, sm.max_steps, dim);
    prop_assert!(
        bytes <= ensemble::STORAGE_LIMIT_BYTES,
        "{bytes} bytes accepted"
    );
    if !run {
        return Ok(());
    }
    // accepted settings run (where they are cheap): Ok, or an error that says why
    let settings = Settings {
        walkers: sm.walkers,
        max_steps: sm.max_steps,
        tau_multiple: sm.tau_multiple,
        ball: sm.ball,
        live: sm.live,
        draws: 4000,
        particles: 1000,
        nested_moves: Default::default(),
        prior_reference: false,
        seed: sm.seed,
    };
    let mut kinds = Vec::new();
    if (walkers * sm.max_steps) as f64 <= 2e4 {
        kinds.push(SamplerKind::Ensemble);
    }
    if sm.live <= 60 {
        kinds.push(SamplerKind::Nested);
    }
    for kind in kinds {
        stat("sampler-run", &format!("{kind:?}"));
        let pr = priors.clone();
        let what = format!("{kind:?} with {settings:?} on {pr:?}");
        let r = bounded(20, what.clone(), move || {
            let t = Cheap { priors: pr };
            let names: Vec<String> = (0..t.dim()).map(|i| format!("x{i}")).collect();
            let centre = t.centre();
            let errors: Vec<Option<f64>> = (0..t.dim()).map(|i| Some(t.width(i))).collect();
            let supports: Vec<[f64; 2]> = t.priors.iter().map(Prior::support).collect();
            let pb = Problem {
                drag: &t,
                vacuum: &t,
                gradient: None,
                names: &names,
                center: &centre,
                errors: &errors,
                supports: &supports,
                covariance: None,
                vacuum_center: None,
                vacuum_covariance: None,
            };
            sampling::run(kind, &pb, &settings, &|_| {}, None).map(|r| r.posterior)
        })?;
        match r {
            Ok(post) => {
                prop_assert!(!post.samples.is_empty(), "{what}: no samples");
                for row in &post.samples {
                    prop_assert!(row.iter().all(|v| v.is_finite()), "{what}: {row:?}");
                }
            }
            Err(e) => check_message(text, &e)?,
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(400))]

    /// A base spec with its `[sampler]` replaced by a generated one; accepted settings run.
    #[test]
    fn sampler_generated(which in any::<usize>(), section in sampler_section()) {
        let (_, base) = &bases()[which % bases().len()];
        let text = without_section(base, "sampler") + &section;
        check_sampler(&text, true)?;
    }

    /// A generated `[sampler]`, then 1 to 4 edits of its text.
    #[test]
    fn sampler_mutated(which in any::<usize>(), section in sampler_section(), edits in prop::collection::vec(edit(), 1..4)) {
        let (_, base) = &bases()[which % bases().len()];
        let text = without_section(base, "sampler") + &mutate(&section, &edits);
        check_sampler(&text, false)?;
    }
}

// ---------------------------------------------------------------------------------------
// [campaign] and the campaign's command line

fn campaign_section() -> impl Strategy<Value = String> {
    let value = prop::sample::select(
        &[
            "\"fast\"",
            "\"full\"",
            "\"slow\"",
            "\"FAST\"",
            "\"ensemble\"",
            "\"nested\"",
            "\"emcee\"",
            "1",
            "true",
            "\"\"",
            "[\"fast\"]",
            "{}",
        ][..],
    );
    let key = prop::sample::select(
        &[
            "mode",
            "sampler",
            "mode",
            "sampler",
            "injections",
            "seed",
            "shards",
        ][..],
    );
    prop::collection::vec((key, value), 0..4).prop_map(|v| {
        let mut s = String::from("\n[campaign]\n");
        for (k, val) in v {
            s.push_str(&format!("{k} = {val}\n"));
        }
        s
    })
}

proptest! {
    #![proptest_config(common::prop_config(200))]

    /// A base spec with its `[campaign]` replaced by a generated one (and edited).
    #[test]
    fn campaign_section_generated(which in any::<usize>(), section in campaign_section(), edits in prop::collection::vec(edit(), 0..3)) {
        let (_, base) = &bases()[which % bases().len()];
        let text = without_section(base, "campaign") + &mutate(&section, &edits);
        let r = with_plan(&text, |plan| (plan.spec.campaign, camp::campaign_priors(plan).map(|_| ())))?;
        match r {
            Ok((c, cp)) => {
                if let Some(c) = c {
                    prop_assert!(matches!(c.mode, None | Some(Mode::Fast) | Some(Mode::Full)));
                }
                if let Err(e) = cp {
                    check_message(&text, &e.to_string())?;
                }
            }
            Err(e) => check_named(&text, &e.to_string(), &["campaign"])?,
        }
    }
}

/// A command-line value: counts, shards and words, extremes included.
fn arg_value() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => prop::sample::select(&[
            "1", "0", "4", "100", "1000000", "1000001", "0/1", "0/4", "3/4", "4/4", "0/0",
            "1/100000", "0/100001", "99999/100000", "-1/4", "0/-4", "1/2/3", "/", "0/",
            "/4", " 1/4 ", "1 /4", "fast", "full", "slow", "18446744073709551615",
            "18446744073709551616", "-1", "1e3", "0x10", "", " ", "01:00:00", "2G",
            "a b", "x'y", "\"q\"", "gpu", "\n",
        ][..])
        .prop_map(str::to_string),
        2 => prop::sample::select(EXTREMES).prop_map(str::to_string),
        1 => "[0-9/ .e+-]{0,10}",
    ]
}

/// A flag's plausible values (its edges among them), or an arbitrary one.
fn flag_value(flag: &'static str) -> BoxedStrategy<String> {
    let plausible: &'static [&'static str] = match flag {
        "--injections" => &["1", "4", "100", "1000000", "1000001", "0", " 7 "],
        "--seed" => &["0", "1", "18446744073709551615", "18446744073709551616"],
        "--shard" => &[
            "0/1",
            "0/4",
            "3/4",
            "4/4",
            "99999/100000",
            "0/100001",
            " 1/2 ",
        ],
        "--mode" => &["fast", "full", "slow"],
        "--shards" => &["1", "4", "100000", "100001", "0"],
        "--cpus-per-task" => &["1", "4", "1024", "1025", "0"],
        "--time" => &["01:00:00", "1-00:00:00", "a b", "", "1'h"],
        "--mem" => &["2G", "512M", "x\"y", "\n"],
        _ => &["gpu", "a b", "\t"],
    };
    prop_oneof![
        6 => prop::sample::select(plausible).prop_map(str::to_string),
        1 => arg_value(),
    ]
    .boxed()
}

fn flag_values(flags: &'static [&'static str]) -> impl Strategy<Value = Vec<String>> {
    flags.iter().map(|f| flag_value(f)).collect::<Vec<_>>()
}

fn check_campaign_cli(args: &[String]) -> Result<(), TestCaseError> {
    let what = args.join(" ");
    let owned = args.to_vec();
    let r = bounded(5, what.clone(), move || {
        Cli::try_parse_from(owned).map_err(|e| e.to_string())
    })?;
    stat("campaign-cli", if r.is_ok() { "ok" } else { "err" });
    match r {
        Ok(cli) => {
            let Command::Campaign(a) = cli.command else {
                return Err(TestCaseError::fail(format!("{what}: not a campaign")));
            };
            if let Some(CampaignAction::Sbatch(s)) = &a.action {
                prop_assert!((1..=1_000_000).contains(&s.injections), "{what}");
            } else if a.action.is_none() {
                let n = a.run.injections.unwrap();
                prop_assert!((1..=1_000_000).contains(&n), "{what}: injections {n}");
                if let Some(sh) = a.run.shard {
                    prop_assert!(
                        sh.count >= 1 && sh.count <= MAX_SHARDS && sh.index < sh.count,
                        "{what}: {sh:?}"
                    );
                }
            }
        }
        Err(msg) => {
            check_message(&what, &msg)?;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(300))]

    /// `campaign SPEC --injections N --seed S --shard i/n --mode M` with arbitrary values.
    #[test]
    fn campaign_cli(vals in flag_values(&["--injections", "--seed", "--shard", "--mode"]), drop in prop::collection::vec(any::<bool>(), 4)) {
        let flags = ["--injections", "--seed", "--shard", "--mode"];
        let mut args: Vec<String> = ["sinfonia", "campaign", "spec.toml"].map(String::from).to_vec();
        for ((f, v), d) in flags.iter().zip(&vals).zip(&drop) {
            if !d || *f == "--injections" {
                args.push(f.to_string());
                args.push(v.clone());
            }
        }
        check_campaign_cli(&args)?;
    }

    /// `Shard::parse` on arbitrary text: Ok only for `i/n` with `0 <= i < n <= MAX_SHARDS`.
    #[test]
    fn shard_parse(s in prop_oneof![arg_value(), "\\PC{0,12}"]) {
        match Shard::parse(&s) {
            Ok(sh) => prop_assert!(sh.count >= 1 && sh.count <= MAX_SHARDS && sh.index < sh.count, "{s:?}: {sh:?}"),
            Err(e) => check_named(&s, &e.to_string(), &["shard"])?,
        }
    }
}

/// The campaign fixture written into `t` (its manifest's spec).
fn campaign_spec(t: &Tmp) -> PathBuf {
    t.write(
        "campaign-short.toml",
        &read("tests/fixtures/campaign-short.toml"),
    )
}

proptest! {
    #![proptest_config(common::prop_config(100))]

    /// `campaign sbatch SPEC --shards N ...` parsed and run into a temp dir: the scripts, or
    /// an error naming the bad option.
    #[test]
    fn campaign_sbatch(vals in flag_values(&["--shards", "--injections", "--seed", "--cpus-per-task", "--time", "--mem", "--partition"]), drop in prop::collection::vec(any::<bool>(), 7)) {
        let t = Tmp::new("fuzz-sbatch");
        let spec = campaign_spec(&t);
        let out = t.p("out");
        let flags = ["--shards", "--injections", "--seed", "--cpus-per-task", "--time", "--mem", "--partition"];
        let mut args: Vec<String> = vec!["sinfonia".into(), "campaign".into(), "sbatch".into(), spec.display().to_string(), "--out".into(), out.display().to_string()];
        for ((f, v), d) in flags.iter().zip(&vals).zip(&drop) {
            if !d || *f == "--shards" || *f == "--injections" {
                args.push(f.to_string());
                args.push(v.clone());
            }
        }
        let what = args.join(" ");
        let r = bounded(10, what.clone(), move || {
            let cli = Cli::try_parse_from(args).map_err(|e| e.to_string())?;
            stat("sbatch", "parsed");
            let Command::Campaign(a) = cli.command else { unreachable!() };
            let a: CampaignArgs = a;
            sinfonia::cli::campaign::run(&a).map_err(|e| e.to_string())
        })?;
        stat("sbatch", if r.is_ok() { "ok" } else { "err" });
        match r {
            Ok(()) => {
                for f in ["campaign.sbatch", "merge.sbatch", "submit.sh", "campaign.json"] {
                    prop_assert!(out.join(f).is_file(), "{what}: no {f}");
                }
                let s = std::fs::read_to_string(out.join("campaign.sbatch")).unwrap();
                let head: Vec<&str> = s.lines().filter(|l| l.starts_with("#SBATCH")).collect();
                for l in head {
                    prop_assert!(l.matches(' ').count() == 1, "{what}: {l:?}");
                }
            }
            Err(msg) => check_message(&what, &msg)?,
        }
    }
}

// ---------------------------------------------------------------------------------------
// landscape part files

/// The parts of `campaign-short` on a 3x2 grid in two shards, computed once: (file name,
/// text).
fn base_parts() -> &'static [(String, String)] {
    static P: OnceLock<Vec<(String, String)>> = OnceLock::new();
    P.get_or_init(|| {
        let t = Tmp::new("fuzz-parts-base");
        let spec = campaign_spec(&t);
        let parts = t.p("parts");
        for shard in ["0/2", "1/2"] {
            let a = LandscapeArgs {
                spec: spec.clone(),
                data: None,
                grid: Some([3, 2]),
                png: None,
                csv: None,
                shard: Some(Shard::parse(shard).unwrap()),
                parts: Some(parts.clone()),
                merge: None,
            };
            sinfonia::cli::landscape::run(&a).unwrap();
        }
        let mut v: Vec<(String, String)> = std::fs::read_dir(&parts)
            .unwrap()
            .map(|e| {
                let p = e.unwrap().path();
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    std::fs::read_to_string(&p).unwrap(),
                )
            })
            .collect();
        v.sort();
        assert_eq!(v.len(), 2);
        v
    })
}

/// Merge `files` (name, text) with `landscape --merge` into a temp dir.
fn check_parts(files: &[(String, String)]) -> Result<(), TestCaseError> {
    let t = Tmp::new("fuzz-parts");
    let spec = campaign_spec(&t);
    let parts = t.p("parts");
    std::fs::create_dir_all(&parts).unwrap();
    for (n, text) in files {
        std::fs::write(parts.join(n), text).unwrap();
    }
    let (png, csv) = (t.p("m.png"), t.p("m.csv"));
    let a = LandscapeArgs {
        spec,
        data: None,
        grid: Some([3, 2]),
        png: Some(png.clone()),
        csv: Some(csv.clone()),
        shard: None,
        parts: None,
        merge: Some(parts.clone()),
    };
    let what: String = files.iter().map(|(n, s)| format!("{n}:\n{s}\n")).collect();
    let r = bounded(10, what.clone(), move || sinfonia::cli::landscape::run(&a))?;
    stat("parts", if r.is_ok() { "ok" } else { "err" });
    match r {
        Ok(()) => {
            let out = std::fs::read_to_string(&csv).unwrap();
            let rows: Vec<&str> = out.lines().skip(1).collect();
            prop_assert_eq!(rows.len(), 6, "{}", out);
            for row in rows {
                let f: Vec<&str> = row.split(',').collect();
                prop_assert_eq!(f.len(), 4, "{}", row);
                match f[3] {
                    "ok" => {
                        let v: f64 = f[2].parse().unwrap();
                        prop_assert!(v.is_finite() && v >= 0.0, "merged rms {v} from\n{what}");
                    }
                    "lost" => prop_assert_eq!(f[2], ""),
                    s => prop_assert!(false, "status {s}"),
                }
            }
        }
        Err(e) => {
            let msg = e.to_string();
            check_named(
                &what,
                &msg,
                &["-landscape-part-", &parts.display().to_string()],
            )?;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(150))]

    /// The parts, one or both edited (mostly number swaps: cells, RMS, header values), or
    /// only the rows below the two header lines.
    #[test]
    fn parts_mutated(which in 0usize..3, rows_only in any::<bool>(), edits in prop::collection::vec(edit(), 1..6)) {
        let mut files = base_parts().to_vec();
        for (i, f) in files.iter_mut().enumerate() {
            if which == 2 || which == i {
                f.1 = if rows_only {
                    let head: String = f.1.lines().take(2).map(|l| format!("{l}\n")).collect();
                    let rows = &f.1[head.len().min(f.1.len())..];
                    head + &mutate(rows, &edits)
                } else {
                    mutate(&f.1, &edits)
                };
            }
        }
        check_parts(&files)?;
    }

    /// A part's rows replaced by arbitrary `cell,value` rows (extremes, repeats, holes).
    #[test]
    fn parts_arbitrary_rows(which in 0usize..2, rows in prop::collection::vec((prop_oneof![Just("0".to_string()), Just("5".to_string()), number_text()], number_text()), 0..8)) {
        let mut files = base_parts().to_vec();
        let head: String = files[which].1.lines().take(2).map(|l| format!("{l}\n")).collect();
        files[which].1 = head + &rows.iter().map(|(c, v)| format!("{c},{v}\n")).collect::<String>();
        check_parts(&files)?;
    }

    /// The file set itself: a part dropped, doubled under another shard's name, or a part
    /// of another count beside them; then arbitrary bytes in one.
    #[test]
    fn parts_file_set(op in 0usize..4, bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let base = base_parts();
        let mut files = base.to_vec();
        match op {
            0 => { files.remove(0); }
            1 => files.push((base[0].0.replace("-0-of-2", "-2-of-3"), base[0].1.replace("shard=0/2", "shard=2/3"))),
            2 => files.push((base[0].0.replace(".csv", "-copy.csv"), base[0].1.clone())),
            _ => files[1].1 = String::from_utf8_lossy(&bytes).into_owned(),
        }
        check_parts(&files)?;
    }
}

#[test]
fn base_parts_merge() {
    check_parts(base_parts()).unwrap();
}

// ---------------------------------------------------------------------------------------
// campaign directories: the manifest and the result files

/// A campaign directory's files (relative path, text) from the library's types: 4
/// injections of `campaign-short`, injection 2 failed.
fn base_campaign() -> &'static [(String, String)] {
    static C: OnceLock<Vec<(String, String)>> = OnceLock::new();
    C.get_or_init(|| {
        let text = read("tests/fixtures/campaign-short.toml");
        let plan = FitPlan::parse(&text, "campaign-short.toml").unwrap();
        let priors = camp::campaign_priors(&plan).unwrap();
        let seed = 7;
        let n = 4;
        let m = Manifest {
            format: FORMAT.into(),
            spec: plan.name().into(),
            spec_hash: "0123456789abcdef".into(),
            injections: n,
            seed,
            mode: Mode::Fast,
            params: PARAMS.iter().map(|s| s.to_string()).collect(),
            priors: priors.clone(),
            sigma_rad: 1e-2,
            frac: plan.spec.system.frac,
        };
        let mut files = vec![(
            "campaign.json".to_string(),
            serde_json::to_string_pretty(&m).unwrap(),
        )];
        for k in 0..n {
            let s = injection_seed(seed, k as u64);
            let truth = draw(&priors, s);
            let failed = k == 2;
            let r = InjectionResult {
                format: FORMAT.into(),
                index: k,
                seed: s,
                noise_seed: sub_seed(s, STREAM_NOISE),
                status: if failed { "failed" } else { "ok" }.into(),
                error: failed.then(|| "plunge: r = 5.9 fell below the ISCO radius".into()),
                estimate: if failed {
                    vec![]
                } else {
                    truth.iter().map(|v| v * 1.01).collect()
                },
                sd_internal: if failed { vec![] } else { vec![0.05, 0.02] },
                credible_level: if failed {
                    vec![]
                } else {
                    vec![0.2 + 0.2 * k as f64, 0.7 - 0.15 * k as f64]
                },
                converged: k != 1,
                chi2_dof: (!failed).then_some(1.02),
                model_bias_sigma: (!failed).then(|| vec![0.05, -0.02]),
                model_error_chi2_fitted: (!failed).then_some(0.01),
                model_limited: (!failed).then_some(k == 3),
                forward_model: (!failed).then(|| "j2-exp@0.5orbit".into()),
                truth,
            };
            files.push((
                format!("injections/{}", InjectionResult::file_name(k)),
                serde_json::to_string_pretty(&r).unwrap(),
            ));
        }
        files
    })
}

/// Extreme JSON values for a leaf.
const JSON_EXTREMES: &[&str] = &[
    "1e308",
    "-1e308",
    "0",
    "-0.0",
    "5e-324",
    "1e400",
    "-1",
    "18446744073709551615",
    "18446744073709551616",
    "1000001",
    "4294967296",
    "null",
    "\"\"",
    "\"nan\"",
    "true",
    "[]",
    "[1e308, -1e308]",
    "[0, 0, 0]",
    "{}",
    "2",
    "0.5",
    "1.5",
];

/// Replace the `which`-th leaf (a number, string, bool or null) of a JSON text by `v`.
fn json_leaf_swap(text: &str, which: usize, v: &str) -> String {
    // leaves: scan the text's values outside strings' contents (pretty JSON: one leaf a
    // line after `: ` or alone in an array)
    let lines: Vec<&str> = text.lines().collect();
    let leafy: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            let l = lines[i].trim().trim_end_matches(',');
            !l.is_empty() && !l.ends_with('{') && !l.ends_with('[') && l != "}" && l != "]"
        })
        .collect();
    if leafy.is_empty() {
        return text.to_string();
    }
    let i = leafy[which % leafy.len()];
    let l = lines[i];
    let comma = if l.trim_end().ends_with(',') { "," } else { "" };
    let new = match l.find("\": ") {
        Some(p) => format!("{}\": {v}{comma}", &l[..p]),
        None => {
            let indent = &l[..l.len() - l.trim_start().len()];
            format!("{indent}{v}{comma}")
        }
    };
    let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    out[i] = new;
    out.join("\n")
}

/// Every number of a merged report (as JSON: a non-finite number is `null`) is finite,
/// except `pull_std`, which is `null` for one recovered injection.
fn finite_json(v: &serde_json::Value, path: &str) -> Result<(), TestCaseError> {
    match v {
        serde_json::Value::Null => {
            prop_assert!(path.ends_with("pull_std"), "null (non-finite) at {path}")
        }
        serde_json::Value::Number(n) => {
            prop_assert!(n.as_f64().is_some_and(f64::is_finite), "{path} = {n}")
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                finite_json(x, &format!("{path}[{i}]"))?;
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                finite_json(x, &format!("{path}.{k}"))?;
            }
        }
        _ => {}
    }
    Ok(())
}

fn check_campaign_dir(files: &[(String, String)]) -> Result<(), TestCaseError> {
    let t = Tmp::new("fuzz-campaign");
    std::fs::create_dir_all(t.p("injections")).unwrap();
    for (n, text) in files {
        std::fs::write(t.p(n), text).unwrap();
    }
    let dir = t.0.clone();
    let what: String = files.iter().map(|(n, s)| format!("{n}:\n{s}\n")).collect();
    let r = bounded(10, what.clone(), move || {
        read_campaign(&dir).map(|(m, rs)| {
            let merged = camp::merge(&m, &rs).map(|x| serde_json::to_value(&x).unwrap());
            (m, rs.len(), merged)
        })
    })?;
    stat(
        "campaign-dir",
        match &r {
            Err(_) => "read-err",
            Ok((_, _, Err(_))) => "merge-err",
            Ok(_) => "ok",
        },
    );
    match r {
        Ok((m, n, merged)) => {
            prop_assert_eq!(n, m.injections);
            prop_assert!(
                m.injections <= 1_000_000,
                "manifest of {} injections",
                m.injections
            );
            prop_assert!(m.params.len() == 2, "manifest params {:?}", m.params);
            for (name, p) in m.params.iter().zip(&m.priors) {
                check_prior(name, p, &what)?;
            }
            match merged {
                Ok(v) => {
                    finite_json(&v, "merged")?;
                    let p = v["combined_pvalue"].as_f64().unwrap();
                    prop_assert!((0.0..=1.0).contains(&p), "combined p {p}");
                }
                Err(e) => check_named(&what, &e.to_string(), &["campaign", "injection"])?,
            }
        }
        Err(e) => {
            let msg = e.to_string();
            check_named(&what, &msg, &[&t.0.display().to_string()])?;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::prop_config(200))]

    /// One file (manifest or a result) with one leaf replaced by an extreme value.
    #[test]
    fn campaign_json_leaf(file in 0usize..5, leaf in any::<usize>(), v in prop::sample::select(JSON_EXTREMES), twice in prop::option::of((any::<usize>(), prop::sample::select(JSON_EXTREMES)))) {
        let mut files = base_campaign().to_vec();
        files[file].1 = json_leaf_swap(&files[file].1, leaf, v);
        if let Some((leaf2, v2)) = twice {
            files[file].1 = json_leaf_swap(&files[file].1, leaf2, v2);
        }
        check_campaign_dir(&files)?;
    }

    /// One file with 1 to 6 text edits.
    #[test]
    fn campaign_json_mutated(file in 0usize..5, edits in prop::collection::vec(edit(), 1..6)) {
        let mut files = base_campaign().to_vec();
        files[file].1 = mutate(&files[file].1, &edits);
        check_campaign_dir(&files)?;
    }

    /// A result file dropped or replaced by arbitrary bytes, or the manifest by another.
    #[test]
    fn campaign_files_arbitrary(op in 0usize..3, file in 1usize..5, bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut files = base_campaign().to_vec();
        match op {
            0 => { files.remove(file); }
            1 => files[file].1 = String::from_utf8_lossy(&bytes).into_owned(),
            _ => files[0].1 = String::from_utf8_lossy(&bytes).into_owned(),
        }
        check_campaign_dir(&files)?;
    }
}

#[test]
fn base_campaign_merges() {
    check_campaign_dir(base_campaign()).unwrap();
}

/// Every leaf of the manifest, of an ok and of a failed result, set to every extreme (the
/// draws above reach the manifest's fields rarely).
#[test]
fn campaign_every_leaf_every_extreme() {
    let t0 = std::time::Instant::now();
    let mut fails = Vec::new();
    for file in [0usize, 1, 3] {
        let leaves = base_campaign()[file].1.lines().count();
        for leaf in 0..leaves {
            for v in JSON_EXTREMES {
                let mut files = base_campaign().to_vec();
                files[file].1 = json_leaf_swap(&files[file].1, leaf, v);
                if let Err(e) = check_campaign_dir(&files) {
                    fails.push(format!("{} leaf {leaf} = {v}: {e}", files[file].0));
                }
            }
        }
    }
    eprintln!("every leaf: {:.2} s", t0.elapsed().as_secs_f64());
    assert!(
        fails.is_empty(),
        "{} failures:\n{}",
        fails.len(),
        fails.join("\n")
    );
}

// ---------------------------------------------------------------------------------------
// regressions: the bugs the targets above found, minimised

/// The inverse CDF of a log-uniform (and a uniform) prior stays inside its support at the
/// ends: `exp(ln 1e-5)` is 9.999999999999997e-6, below the prior's own `min`, where its
/// density is 0 (found by `prior_generated` on every base spec's default kappa prior).
#[test]
fn prior_inverse_cdf_stays_in_its_support() {
    let ps = [
        Prior::LogUniform {
            min: 1e-5,
            max: 3e-5,
        },
        Prior::LogUniform {
            min: 1e-14,
            max: 1e-4,
        },
        Prior::Uniform { min: 0.1, max: 0.7 },
        Prior::Uniform {
            min: -1e300,
            max: 1e300,
        },
    ];
    for p in ps {
        let [lo, hi] = p.support();
        for u in [0.0, 1e-300, 0.5, 1.0 - 1e-16, 1.0] {
            let x = p.from_unit(u);
            assert!(x >= lo && x <= hi, "{p:?}: from_unit({u}) = {x:e}");
            assert!(p.ln_pdf(x).is_finite(), "{p:?}: ln_pdf({x:e})");
        }
    }
}

/// A JSON text with the top-level `key` set to `v`.
fn set_json(text: &str, key: &str, v: serde_json::Value) -> String {
    let mut doc: serde_json::Value = serde_json::from_str(text).unwrap();
    doc[key] = v;
    serde_json::to_string_pretty(&doc).unwrap()
}

/// `read_campaign` on the base campaign with `file`'s `key` set to `v`: its error.
fn campaign_error(file: usize, key: &str, v: serde_json::Value) -> String {
    let mut files = base_campaign().to_vec();
    files[file].1 = set_json(&files[file].1, key, v);
    let t = Tmp::new("fuzz-campaign-regression");
    std::fs::create_dir_all(t.p("injections")).unwrap();
    for (n, text) in &files {
        std::fs::write(t.p(n), text).unwrap();
    }
    match read_campaign(&t.0) {
        Err(e) => e.to_string(),
        Ok((m, rs)) => match camp::merge(&m, &rs) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("{key} = {}: accepted", files[file].1),
        },
    }
}

/// A manifest of 4294967296 injections aborted `campaign merge` on allocating its results
/// (exit 134, "memory allocation of 927712935936 bytes failed"), one of 2^64 - 1 panicked
/// (capacity overflow), one of 1e6 + 1 looked for a million files (found by
/// `campaign_every_leaf_every_extreme`): now refused with the manifest's file and field.
#[test]
fn campaign_manifest_of_huge_injections_is_refused() {
    for n in [4294967296u64, u64::MAX, 1_000_001, 0] {
        let e = campaign_error(0, "injections", n.into());
        assert!(
            e.contains("campaign.json") && e.contains("field `injections`"),
            "{n}: {e}"
        );
    }
}

/// The manifest's other values, read from a file and used unchecked before: its format,
/// parameters, priors, sigma and span.
#[test]
fn campaign_manifest_values_are_checked() {
    use serde_json::json;
    for (key, v, want) in [
        ("format", json!("sinfonia-campaign-0"), "field `format`"),
        ("params", json!(["kappa"]), "field `params`"),
        ("params", json!(["p", "kappa"]), "field `params`"),
        (
            "priors",
            json!([{"dist": "uniform", "min": 0.5, "max": 1.5}]),
            "field `priors`",
        ),
        (
            "priors",
            json!([{"dist": "uniform", "min": 1.0, "max": 0.5}, {"dist": "uniform", "min": 0.5, "max": 1.5}]),
            "field `priors`",
        ),
        (
            "priors",
            json!([{"dist": "uniform", "min": -1.0, "max": 1.0}, {"dist": "uniform", "min": 0.5, "max": 1.5}]),
            "field `priors`",
        ),
        ("sigma_rad", json!(0.0), "field `sigma_rad`"),
        ("frac", json!(1.5), "field `frac`"),
    ] {
        let e = campaign_error(0, key, v.clone());
        assert!(
            e.contains("campaign.json") && e.contains(want),
            "{key} = {v}: {e}"
        );
    }
}

/// A result's estimate of 1e308 merged into `pull_mean: null` (a non-finite statistic in
/// `merged.json`, exit 0), as did a truth outside the prior, a standard deviation of 0 and
/// an unknown status (counted as a failure with an empty error): now refused, naming the
/// file (or the injection) and the field (found by `campaign_json_leaf`).
#[test]
fn campaign_result_values_are_checked() {
    use serde_json::json;
    for (key, v, want) in [
        (
            "estimate",
            json!([3e-5, 1e308]),
            "injection 1: the pull of p",
        ),
        ("estimate", json!([-3e-5, 1.0]), "field `estimate`"),
        ("sd_internal", json!([0.0, 0.02]), "field `sd_internal`"),
        (
            "sd_internal",
            json!([5e-324, 0.02]),
            "injection 1: the pull of kappa",
        ),
        ("truth", json!([1.0, 1.0]), "field `truth`"),
        ("status", json!("okay"), "field `status`"),
        ("format", json!("x"), "field `format`"),
        ("chi2_dof", json!(-1.0), "field `chi2_dof`"),
        ("noise_seed", json!(1), "field `noise_seed`"),
    ] {
        let e = campaign_error(2, key, v.clone());
        assert!(e.contains(want), "{key} = {v}: {e}");
        assert!(!e.contains("NaN") && !has_word(&e, "inf"), "{e}");
    }
    // a failed result must say why
    let e = campaign_error(3, "error", serde_json::Value::Null);
    assert!(
        e.contains("000002.json") && e.contains("without an `error`"),
        "{e}"
    );
}

/// A normal prior truncated to a sliver of its width: its mass was the difference of two
/// CDF values near 1/2, each off by up to ~6e-8, so a mass of 4e-9 came out as noise.
/// Found by `prior_mutated` as sigma = 1e308 on [1e-4, 1e300] (mean -4e9): accepted, with
/// the density's normalisation `sigma sqrt(2 pi) mass` overflowing to a density of
/// exp(-inf) = 0 everywhere, every point "outside" its own prior. Now the mass of a narrow
/// truncation is integrated (Simpson), and a normalisation that still overflows is refused.
#[test]
fn normal_prior_of_a_narrow_truncation_is_normalised() {
    let found = Prior::Normal {
        mean: -3991767848.6227064,
        sigma: 1e308,
        min: Some(1e-4),
        max: Some(1e300),
    };
    found.check("kappa").unwrap();
    for u in [0.1, 0.5, 0.9] {
        let x = found.from_unit(u);
        let d = found.ln_pdf(x);
        // uniform to 1e-8 over [1e-4, 1e300]: ln p = -ln(1e300)
        assert!((d + 1e300f64.ln()).abs() < 1e-6, "ln_pdf({x:e}) = {d}");
    }
    // normal(0, 1) on [0, 1e-9]: a density of 1e9 there
    let narrow = Prior::Normal {
        mean: 0.0,
        sigma: 1.0,
        min: Some(0.0),
        max: Some(1e-9),
    };
    narrow.check("p").unwrap();
    let d = narrow.ln_pdf(5e-10);
    assert!(
        (d - 1e9f64.ln()).abs() < 1e-9,
        "ln_pdf = {d}, not {}",
        1e9f64.ln()
    );
    // a truncation far in a tail keeps its mass: normal(0, 1) on [8, 9] holds 6.2e-16 of
    // it, under the 1e-12 the check asks (refused); on [5, 6] 2.9e-7 (accepted, normalised)
    assert!(Prior::Normal {
        mean: 0.0,
        sigma: 1.0,
        min: Some(8.0),
        max: Some(9.0)
    }
    .check("p")
    .is_err());
    let tail = Prior::Normal {
        mean: 0.0,
        sigma: 1.0,
        min: Some(5.0),
        max: Some(6.0),
    };
    tail.check("p").unwrap();
    // int_5^6 of the density by the midpoint rule on 10^5 cells is 1
    let n = 100_000;
    let sum: f64 = (0..n)
        .map(|i| tail.ln_pdf(5.0 + (i as f64 + 0.5) / n as f64).exp() / n as f64)
        .sum();
    assert!((sum - 1.0).abs() < 1e-6, "mass {sum}");
    // the spec names the field where the normalisation overflows
    let base = without_section(&read("tests/fixtures/sample-short.toml"), "prior");
    let text = base
        + "\n[prior]\np = { dist = \"normal\", mean = 0.0, sigma = 1.7e308, min = -1.7e308, max = 0.0 }\n";
    match FitPlan::parse(&text, "x.toml") {
        Err(e) => {
            let e = e.to_string();
            assert!(e.contains("prior.p"), "{e}");
        }
        Ok(plan) => {
            let p = plan.priors().unwrap()[1].unwrap();
            assert!(
                p.ln_pdf(-1.0).is_finite(),
                "{p:?} accepted with a density of 0"
            );
        }
    }
}

/// A GW-phase spec's phi0 prior is checked as written, then halved into orbital phase:
/// log-uniform [5e-324, 1.5e-323] became [0, 1e-323], and its inverse CDF was NaN (found by
/// `prior_generated` with seed 22 on `fits/bns-drag.toml`). The resolved priors are now
/// checked as the samplers get them, naming the field and the unit change.
#[test]
fn halved_gw_phase_prior_is_checked() {
    let base = without_section(&read("fits/bns-drag.toml"), "prior");
    let text =
        base + "\n[prior]\nphi0 = { dist = \"log-uniform\", min = 5e-324, max = 1.5e-323 }\n";
    let plan = FitPlan::parse(&text, "x.toml").unwrap();
    let e = plan.priors().unwrap_err().to_string();
    assert!(
        e.contains("prior.phi0") && e.contains("orbital phase") && !e.contains("NaN"),
        "{e}"
    );
    // the defaults built from [vacuum.prior] widths, which passed as widths (finite, > 0):
    // a phi0 width of 5e-324 halved to 0 (a normal of sigma 0), a relative time_scale width
    // of 1e-300 (curvature 1/sigma^2 = inf for the Laplace evidence)
    for (key, w) in [("phi0", "5e-324"), ("time_scale", "1e-300")] {
        let base = without_section(&read("fits/bns-drag.toml"), "vacuum.prior");
        let text = format!("{base}\n[vacuum.prior]\n{key} = {w}\n");
        let e = match FitPlan::parse(&text, "x.toml") {
            Ok(plan) => plan.priors().unwrap_err().to_string(),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(key) && e.contains("prior"), "{key} = {w}: {e}");
    }
}
