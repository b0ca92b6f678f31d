//! `sinfonia campaign` end to end on the CI-sized fixture (tests/fixtures/campaign-short.toml:
//! 8 injections of about a second each): one process against 3 shards (every result file and
//! the merged report bit-identical), a rerun that skips finished injections, the Slurm
//! scripts, and the refusals (bad shard, N = 0, missing directory, corrupt result file).

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sinfonia");

mod common;
use common::{run_bin, Out, Tmp};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/campaign-short.toml")
}

fn run(args: &[&str]) -> Out {
    run_bin(Command::new(BIN).args(args), &format!("{args:?}"))
}

fn ok(args: &[&str]) -> Out {
    let o = run(args);
    assert_eq!(o.code, Some(0), "{args:?}\n{}\n{}", o.stdout, o.stderr);
    o
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const N: &str = "8";
const SEED: &str = "7";

/// One process and 3 shards give byte-identical injection files and merged reports (JSON
/// and PNG); the merged report holds 8 recovered injections with levels in [0, 1]; a rerun
/// of a finished shard recomputes nothing, and one with a result removed recomputes only it.
#[test]
fn sharded_campaign_merges_bit_identically() {
    let t = Tmp::new("campaign");
    let spec = fixture();
    let one = t.p("one");
    let sh = t.p("sharded");
    let o = ok(&[
        "campaign",
        s(&spec),
        "--injections",
        N,
        "--seed",
        SEED,
        "--out",
        s(&one),
    ]);
    assert!(
        o.stdout.contains("8 recovered, 0 failed, 0 already done"),
        "{}",
        o.stdout
    );
    for i in 0..3 {
        let shard = format!("{i}/3");
        ok(&[
            "campaign",
            s(&spec),
            "--injections",
            N,
            "--seed",
            SEED,
            "--shard",
            &shard,
            "--out",
            s(&sh),
        ]);
    }
    for k in 0..8 {
        let f = format!("injections/{k:06}.json");
        assert_eq!(
            std::fs::read(one.join(&f)).unwrap(),
            std::fs::read(sh.join(&f)).unwrap(),
            "{f} differs between one process and 3 shards"
        );
    }
    ok(&["campaign", "merge", s(&one)]);
    let m = ok(&["campaign", "merge", s(&sh)]);
    assert!(
        m.stdout.contains("8 of 8 injections recovered"),
        "{}",
        m.stdout
    );
    assert!(m.stdout.contains("KS p"), "{}", m.stdout);
    // the table prints the merged pull std to 3 decimals (it once cut "0.909" to "0.9")
    let mv: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sh.join("merged.json")).unwrap()).unwrap();
    let std0 = mv["params"][0]["pull_std"].as_f64().unwrap();
    assert!(
        m.stdout.contains(&format!(" {std0:.3} ")),
        "pull std {std0:.3} not in\n{}",
        m.stdout
    );
    let a = std::fs::read(one.join("merged.json")).unwrap();
    let b = std::fs::read(sh.join("merged.json")).unwrap();
    assert_eq!(a, b, "merged.json differs between one process and 3 shards");
    assert_eq!(
        std::fs::read(one.join("pp.png")).unwrap(),
        std::fs::read(sh.join("pp.png")).unwrap(),
        "pp.png differs"
    );
    let v: serde_json::Value = serde_json::from_slice(&a).unwrap();
    assert_eq!(v["recovered"], 8);
    // every injection carries its model-error budget, and the merge counts the
    // model-limited ones from the results' own flags
    assert_eq!(v["budgeted"], 8);
    let mut limited = Vec::new();
    let mut models = std::collections::BTreeMap::new();
    for k in 0..8 {
        let f = one.join("injections").join(format!("{k:06}.json"));
        let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
        let b = r["model_bias_sigma"]
            .as_array()
            .expect("a budget per injection");
        assert_eq!(b.len(), 2);
        assert!(b.iter().all(|x| x.as_f64().unwrap().is_finite()));
        assert!(r["model_error_chi2_fitted"].as_f64().unwrap() >= 0.0);
        if r["model_limited"].as_bool().unwrap() {
            limited.push(k);
        }
        // the spec names no arm: the auto arm, whose choice each result records and the
        // merge counts
        let f = r["forward_model"]
            .as_str()
            .expect("a forward model per injection");
        *models.entry(f.to_string()).or_insert(0u64) += 1;
    }
    let merged_models: std::collections::BTreeMap<String, u64> = v["forward_models"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, n)| (k.clone(), n.as_u64().unwrap()))
        .collect();
    assert_eq!(merged_models, models);
    assert!(m.stdout.contains("forward models: "), "{}", m.stdout);
    let merged_limited: Vec<usize> = v["model_limited"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(merged_limited, limited);
    let levels = v["credible_levels"].as_array().unwrap();
    assert_eq!(levels.len(), 8);
    for l in levels {
        for x in l[1].as_array().unwrap() {
            let x = x.as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{x}");
        }
    }
    for p in v["params"].as_array().unwrap() {
        let pv = p["ks_pvalue"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&pv));
    }
    // the merged statistics from the merged levels, recomputed here by their definitions:
    // the two-sided KS distance D = max_i max(i/n - l_(i), l_(i) - (i-1)/n), the central
    // coverages (|l - 1/2| < w/2), the PP curve (fraction of levels below x), and Fisher's
    // combination of the two KS p-values, p1 p2 (1 - ln(p1 p2)) (chi^2_4's survival at
    // -2 ln(p1 p2))
    let params = v["params"].as_array().unwrap();
    assert_eq!(params.len(), 2);
    let mut ps = Vec::new();
    for (k, p) in params.iter().enumerate() {
        let mut lv: Vec<f64> = levels.iter().map(|l| l[1][k].as_f64().unwrap()).collect();
        let n = lv.len() as f64;
        let inside = |w: f64| lv.iter().filter(|l| (*l - 0.5).abs() < 0.5 * w).count() as f64 / n;
        assert_eq!(p["coverage_68"].as_f64(), Some(inside(0.6827)));
        assert_eq!(p["coverage_90"].as_f64(), Some(inside(0.9)));
        let curve: Vec<f64> = (0..=100)
            .map(|i| lv.iter().filter(|&&l| l < i as f64 / 100.0).count() as f64 / n)
            .collect();
        let got: Vec<f64> = v["pp"]["curves"][k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(got, curve, "PP curve {k}");
        lv.sort_by(f64::total_cmp);
        let d = lv
            .iter()
            .enumerate()
            .map(|(i, &l)| ((i + 1) as f64 / n - l).max(l - i as f64 / n))
            .fold(0.0, f64::max);
        assert!(
            (p["ks_statistic"].as_f64().unwrap() - d).abs() < 1e-15,
            "D {k}"
        );
        ps.push(p["ks_pvalue"].as_f64().unwrap());
    }
    let x = ps[0] * ps[1];
    let want = x * (1.0 - x.ln());
    assert!((v["combined_pvalue"].as_f64().unwrap() - want).abs() < 1e-12);
    // a rerun skips everything
    let r = ok(&[
        "campaign",
        s(&spec),
        "--injections",
        N,
        "--seed",
        SEED,
        "--out",
        s(&one),
    ]);
    assert!(
        r.stdout.contains("0 recovered, 0 failed, 8 already done"),
        "{}",
        r.stdout
    );
    // a lost result (a killed shard's current injection) is recomputed, alone and identical
    let f = sh.join("injections/000004.json");
    let before = std::fs::read(&f).unwrap();
    std::fs::remove_file(&f).unwrap();
    let m = run(&["campaign", "merge", s(&sh)]);
    assert_eq!(m.code, Some(1));
    assert!(
        m.stderr
            .contains("1 of 8 injections have no result yet (4)"),
        "{}",
        m.stderr
    );
    let r = ok(&[
        "campaign",
        s(&spec),
        "--injections",
        N,
        "--seed",
        SEED,
        "--shard",
        "1/3",
        "--out",
        s(&sh),
    ]);
    assert!(
        r.stdout.contains("1 recovered, 0 failed, 2 already done"),
        "{}",
        r.stdout
    );
    assert_eq!(std::fs::read(&f).unwrap(), before);
    // no temporaries left
    for e in std::fs::read_dir(sh.join("injections")).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.starts_with('.'), "temporary {n} left");
    }
    // a different campaign in the same directory is refused
    let d = run(&[
        "campaign",
        s(&spec),
        "--injections",
        N,
        "--seed",
        "8",
        "--out",
        s(&sh),
    ]);
    assert_eq!(d.code, Some(1));
    assert!(
        d.stderr.contains("holds a different campaign")
            && d.stderr.contains("seed 7 there, 8 here"),
        "{}",
        d.stderr
    );
    // a corrupt result file is named
    std::fs::write(sh.join("injections/000002.json"), "{ not json").unwrap();
    let c = run(&["campaign", "merge", s(&sh)]);
    assert_eq!(c.code, Some(1));
    assert!(
        c.stderr
            .contains("000002.json:1: not a valid injection result"),
        "{}",
        c.stderr
    );
    let c = run(&[
        "campaign",
        s(&spec),
        "--injections",
        N,
        "--seed",
        SEED,
        "--out",
        s(&sh),
    ]);
    assert_eq!(c.code, Some(1));
    assert!(c.stderr.contains("000002.json"), "{}", c.stderr);
}

/// The Slurm scripts: an array of one task per shard, each running its shard, and a merge job
/// submitted with afterok on the array.
#[test]
fn sbatch_writes_an_array_and_a_dependent_merge() {
    let t = Tmp::new("campaign-sbatch");
    let out = t.p("c");
    let o = ok(&[
        "campaign",
        "sbatch",
        s(&fixture()),
        "--shards",
        "4",
        "--injections",
        "100",
        "--seed",
        "3",
        "--out",
        s(&out),
        "--time",
        "00:30:00",
        "--mem",
        "1G",
        "--partition",
        "short",
    ]);
    assert!(o.stdout.contains("submit.sh"), "{}", o.stdout);
    let arr = std::fs::read_to_string(out.join("campaign.sbatch")).unwrap();
    for want in [
        "#SBATCH --array=0-3",
        "#SBATCH --time=00:30:00",
        "#SBATCH --mem=1G",
        "#SBATCH --partition=short",
        "--shard \"${SLURM_ARRAY_TASK_ID}/4\"",
        "--injections 100 --seed 3 --mode fast",
    ] {
        assert!(arr.contains(want), "missing {want:?} in\n{arr}");
    }
    let merge = std::fs::read_to_string(out.join("merge.sbatch")).unwrap();
    assert!(merge.contains("campaign merge"), "{merge}");
    let submit = std::fs::read_to_string(out.join("submit.sh")).unwrap();
    assert!(submit.contains("--dependency=afterok:"), "{submit}");
    // bad values
    let e = run(&[
        "campaign",
        "sbatch",
        s(&fixture()),
        "--shards",
        "0",
        "--injections",
        "10",
        "--out",
        s(&out),
    ]);
    assert_eq!(e.code, Some(1));
    assert!(e.stderr.contains("invalid shards = 0"), "{}", e.stderr);
    let e = run(&[
        "campaign",
        "sbatch",
        s(&fixture()),
        "--shards",
        "2",
        "--injections",
        "10",
        "--out",
        s(&out),
        "--time",
        "1 hour",
    ]);
    assert_eq!(e.code, Some(1));
    assert!(e.stderr.contains("invalid time"), "{}", e.stderr);
}

/// Refusals: a bad shard, N = 0, a missing directory, a spec that is no campaign's; exit
/// codes 2 (usage) or 1, a message naming the problem, no panic.
#[test]
fn campaign_refusals() {
    let t = Tmp::new("campaign-bad");
    let spec = fixture();
    let out = t.p("c");
    let e = run(&[
        "campaign",
        s(&spec),
        "--injections",
        "8",
        "--shard",
        "3/2",
        "--out",
        s(&out),
    ]);
    assert_eq!(e.code, Some(2));
    assert!(
        e.stderr.contains("invalid shard = 3/2") && e.stderr.contains("below the shard count"),
        "{}",
        e.stderr
    );
    for bad in ["2", "a/2", "1/0"] {
        let e = run(&["campaign", s(&spec), "--injections", "8", "--shard", bad]);
        assert_eq!(e.code, Some(2), "{bad}: {}", e.stderr);
        assert!(e.stderr.contains("invalid shard"), "{}", e.stderr);
    }
    let e = run(&["campaign", s(&spec), "--injections", "0", "--out", s(&out)]);
    assert_eq!(e.code, Some(2));
    assert!(e.stderr.contains("invalid injections = 0"), "{}", e.stderr);
    let e = run(&["campaign", s(&spec), "--out", s(&out)]);
    assert_eq!(e.code, Some(2));
    assert!(e.stderr.contains("--injections"), "{}", e.stderr);
    let e = run(&["campaign", "merge", s(&t.p("nowhere"))]);
    assert_eq!(e.code, Some(1));
    assert!(e.stderr.contains("nowhere does not exist"), "{}", e.stderr);
    std::fs::create_dir_all(t.p("empty")).unwrap();
    let e = run(&["campaign", "merge", s(&t.p("empty"))]);
    assert_eq!(e.code, Some(1));
    assert!(
        e.stderr.contains("not a campaign directory"),
        "{}",
        e.stderr
    );
    // a spec without [prior] is no campaign
    let no_prior = t.write(
        "np.toml",
        "name = \"np\"\n[system]\nfrac = 0.04\n[data]\nsource = \"truth\"\nkappa = 2e-5\np = 1.0\n[noise]\nsigma = 1e-2\n",
    );
    let e = run(&[
        "campaign",
        s(&no_prior),
        "--injections",
        "2",
        "--out",
        s(&out),
    ]);
    assert_eq!(e.code, Some(1));
    assert!(
        e.stderr.contains("give both [prior] kappa and p"),
        "{}",
        e.stderr
    );
    let noiseless = t.write(
        "nl.toml",
        "name = \"nl\"\n[system]\nfrac = 0.04\n[data]\nsource = \"truth\"\nkappa = 2e-5\np = 1.0\n",
    );
    let e = run(&[
        "campaign",
        s(&noiseless),
        "--injections",
        "2",
        "--out",
        s(&out),
    ]);
    assert_eq!(e.code, Some(1));
    assert!(e.stderr.contains("likelihood mode"), "{}", e.stderr);
    let e = run(&["campaign", s(&spec), "--injections", "2", "--mode", "slow"]);
    assert_eq!(e.code, Some(2));
    assert!(
        !out.join("injections").exists()
            || std::fs::read_dir(out.join("injections")).unwrap().count() == 0
    );
}

/// Full mode (the ensemble sampler per injection) on 2 short injections: levels in [0, 1],
/// and the same bits from one process and from 2 shards (seed 3: injection 1 lies at the
/// prior's edge; its fit used to leave the prior and `sinfonia sample` refused it, a
/// `failed` result; the fit now runs inside the prior's support, issue 29.15, and both are
/// recovered).
#[test]
fn full_mode_ranks_the_truth_among_samples() {
    let t = Tmp::new("campaign-full");
    let text = std::fs::read_to_string(fixture())
        .unwrap()
        .replace("mode = \"fast\"", "mode = \"full\"")
        + "\n[sampler]\nwalkers = 8\nmax_steps = 200\n";
    let spec = t.write("full.toml", &text);
    let one = t.p("one");
    let sh = t.p("sh");
    ok(&[
        "campaign",
        s(&spec),
        "--injections",
        "2",
        "--seed",
        "3",
        "--out",
        s(&one),
    ]);
    for i in ["0/2", "1/2"] {
        ok(&[
            "campaign",
            s(&spec),
            "--injections",
            "2",
            "--seed",
            "3",
            "--shard",
            i,
            "--out",
            s(&sh),
        ]);
    }
    for k in 0..2 {
        let f = format!("injections/{k:06}.json");
        let a = std::fs::read(one.join(&f)).unwrap();
        assert_eq!(a, std::fs::read(sh.join(&f)).unwrap(), "{f} differs");
        let v: serde_json::Value = serde_json::from_slice(&a).unwrap();
        assert_eq!(v["status"], "ok", "{v}");
        for x in v["credible_level"].as_array().unwrap() {
            let x = x.as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{x}");
        }
        // full mode carries the budget of the fit that starts the sampler, and the forward
        // model it sampled on
        assert_eq!(
            v["model_bias_sigma"].as_array().map(|b| b.len()),
            Some(2),
            "{v}"
        );
        assert!(
            v["forward_model"].as_str().is_some_and(|f| f.contains('@')),
            "{v}"
        );
    }
    let m = ok(&["campaign", "merge", s(&one)]);
    assert!(
        m.stdout.contains("2 of 2 injections recovered (full mode"),
        "{}",
        m.stdout
    );
    assert!(m.stdout.contains("model-error budget: "), "{}", m.stdout);
}

/// `landscape --shard i/n --parts DIR` and `--merge DIR`: the same CSV and PNG as one
/// process; a missing shard is named.
#[test]
fn sharded_landscape_merges_identically() {
    let t = Tmp::new("landscape-shard");
    let spec = fixture();
    let (png1, csv1) = (t.p("one.png"), t.p("one.csv"));
    ok(&[
        "landscape",
        s(&spec),
        "--grid",
        "4x3",
        "--png",
        s(&png1),
        "--csv",
        s(&csv1),
    ]);
    let parts = t.p("parts");
    let m = run(&["landscape", s(&spec), "--grid", "4x3", "--merge", s(&parts)]);
    assert_eq!(m.code, Some(1));
    assert!(m.stderr.contains("does not exist"), "{}", m.stderr);
    ok(&[
        "landscape",
        s(&spec),
        "--grid",
        "4x3",
        "--shard",
        "0/3",
        "--parts",
        s(&parts),
    ]);
    ok(&[
        "landscape",
        s(&spec),
        "--grid",
        "4x3",
        "--shard",
        "2/3",
        "--parts",
        s(&parts),
    ]);
    let (png2, csv2) = (t.p("two.png"), t.p("two.csv"));
    let args = [
        "landscape",
        s(&spec),
        "--grid",
        "4x3",
        "--merge",
        s(&parts),
        "--png",
        s(&png2),
        "--csv",
        s(&csv2),
    ];
    let m = run(&args);
    assert_eq!(m.code, Some(1));
    assert!(
        m.stderr.contains("missing landscape shard(s) 1/3"),
        "{}",
        m.stderr
    );
    ok(&[
        "landscape",
        s(&spec),
        "--grid",
        "4x3",
        "--shard",
        "1/3",
        "--parts",
        s(&parts),
    ]);
    ok(&args);
    assert_eq!(std::fs::read(&csv1).unwrap(), std::fs::read(&csv2).unwrap());
    assert_eq!(std::fs::read(&png1).unwrap(), std::fs::read(&png2).unwrap());
    // another grid's parts are refused, naming the file
    let m = run(&[
        "landscape",
        s(&spec),
        "--grid",
        "5x3",
        "--merge",
        s(&parts),
        "--png",
        s(&png2),
    ]);
    assert_eq!(m.code, Some(1));
    assert!(
        m.stderr
            .contains("landscape-part-0-of-3.csv:1: computed for another landscape"),
        "{}",
        m.stderr
    );
    // a shard without --parts is a usage error
    let m = run(&["landscape", s(&spec), "--shard", "0/2"]);
    assert_eq!(m.code, Some(2), "{}", m.stderr);
}

/// Issue 29.3 and 29.4: landscape parts carry the hash of the resolved spec and data, so
/// parts of two specs with one name, grid and ranges (another `frac`, another injected
/// kappa) are refused instead of merged into a landscape of two computations; a part
/// without a hash (older sinfonia) is refused as such; an RMS that is negative or not
/// finite is refused with its file, line and value instead of becoming the grid minimum.
#[test]
fn landscape_parts_of_another_spec_or_with_a_bad_rms_are_refused() {
    let t = Tmp::new("landscape-hash");
    let base = std::fs::read_to_string(fixture()).unwrap();
    let a = t.write("a.toml", &base);
    for (tag, from, to) in [
        ("frac", "frac = 0.04", "frac = 0.05"),
        ("kappa", "kappa = 2e-5", "kappa = 2.5e-5"),
    ] {
        let text = base.replacen(from, to, 1);
        assert_ne!(text, base, "{from}");
        let b = t.write(&format!("b-{tag}.toml"), &text);
        let parts = t.p(&format!("parts-{tag}"));
        for (spec, shard) in [(&a, "0/2"), (&b, "1/2")] {
            ok(&[
                "landscape",
                s(spec),
                "--grid",
                "3x2",
                "--shard",
                shard,
                "--parts",
                s(&parts),
            ]);
        }
        for spec in [&a, &b] {
            let png = t.p("m.png");
            let m = run(&[
                "landscape",
                s(spec),
                "--grid",
                "3x2",
                "--merge",
                s(&parts),
                "--png",
                s(&png),
            ]);
            assert_eq!(m.code, Some(1), "{tag}: {}\n{}", m.stdout, m.stderr);
            assert!(
                m.stderr
                    .contains(".csv:1: computed from another spec or data"),
                "{tag}: {}",
                m.stderr
            );
            assert!(
                !png.exists() && !t.p("m.csv").exists(),
                "{tag}: a refused merge wrote"
            );
        }
    }
    // one spec's parts merge; then an old header, a negative and an infinite RMS
    let parts = t.p("parts-ok");
    for shard in ["0/2", "1/2"] {
        ok(&[
            "landscape",
            s(&a),
            "--grid",
            "3x2",
            "--shard",
            shard,
            "--parts",
            s(&parts),
        ]);
    }
    let png = t.p("ok.png");
    ok(&[
        "landscape",
        s(&a),
        "--grid",
        "3x2",
        "--merge",
        s(&parts),
        "--png",
        s(&png),
    ]);
    let part = parts.join("campaign-short-landscape-part-1-of-2.csv");
    let good = std::fs::read_to_string(&part).unwrap();
    let head = good.lines().next().unwrap().to_string();
    assert!(head.contains(" spec-hash="), "{head}");
    let old_head: String = head
        .split(' ')
        .filter(|w| !w.starts_with("spec-hash="))
        .collect::<Vec<_>>()
        .join(" ");
    let row = good.lines().nth(2).unwrap().to_string();
    let (cell, _) = row.split_once(',').unwrap();
    for (text, want) in [
        (good.replacen(&head, &old_head, 1), "without a spec hash"),
        (
            good.replacen(&row, &format!("{cell},-1e-3"), 1),
            "is not a finite number >= 0",
        ),
        (
            good.replacen(&row, &format!("{cell},inf"), 1),
            "is not a finite number >= 0",
        ),
    ] {
        std::fs::write(&part, &text).unwrap();
        let m = run(&[
            "landscape",
            s(&a),
            "--grid",
            "3x2",
            "--merge",
            s(&parts),
            "--png",
            s(&png),
        ]);
        assert_eq!(m.code, Some(1), "{want}: {}", m.stdout);
        assert!(
            m.stderr.contains("landscape-part-1-of-2.csv:") && m.stderr.contains(want),
            "{}",
            m.stderr
        );
        assert!(!m.stdout.contains("grid minimum"), "{}", m.stdout);
    }
}
