//! The bilby result JSON (src/inference/report/bilby.rs) and the corner plot (src/cli/plot/corner.rs).
//! bilby itself reads the file in CI (.ci/run, tests/python/check_bilby.py).

use serde_json::Value;
use sinfonia::cli::plot::{corner, corner_size};
use sinfonia::inference::report::bilby::{result_json, write_result, Prior, ResultMeta};
use sinfonia::inference::sampling::Posterior;
use sinfonia::inference::stats::rng::standard_normals;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `n` draws of a 3-D Gaussian, means (3e-8, 1, 1), sds (5e-9, 0.1, 1e-7), correlations
/// kappa-p `r`, the others 0.
fn gaussian(n: usize, r: f64) -> Posterior {
    let z = standard_normals(7, 3 * n);
    let mut post = Posterior {
        names: vec!["kappa".into(), "p".into(), "time_scale".into()],
        ..Default::default()
    };
    for i in 0..n {
        let (a, b, c) = (z[3 * i], z[3 * i + 1], z[3 * i + 2]);
        let x = vec![
            3e-8 + 5e-9 * a,
            1.0 + 0.1 * (r * a + (1.0 - r * r).sqrt() * b),
            1.0 + 1e-7 * c,
        ];
        post.samples.push(x);
        post.ln_likelihood.push(-0.5 * (a * a + b * b + c * c));
        post.ln_prior.push(-1.0);
    }
    post
}

fn meta() -> ResultMeta {
    let mut m = ResultMeta::new("t", "sinfonia-test");
    m.priors = BTreeMap::from([
        (
            "kappa".into(),
            Prior::LogUniform {
                minimum: 1e-9,
                maximum: 1e-6,
            },
        ),
        (
            "p".into(),
            Prior::Uniform {
                minimum: 0.0,
                maximum: 3.0,
            },
        ),
        (
            "time_scale".into(),
            Prior::TruncatedGaussian {
                mu: 1.0,
                sigma: 1e-6,
                minimum: 0.99,
                maximum: 1.01,
            },
        ),
        ("eps".into(), Prior::DeltaFunction { peak: 0.0 }),
    ]);
    m.fixed_parameter_keys = vec!["eps".into()];
    m.injection_parameters = Some(BTreeMap::from([("kappa".into(), 3e-8), ("p".into(), 1.0)]));
    m.sampling_time = Some(2.5);
    m
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sinfonia-bilby-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn result_json_has_bilby_layout() {
    let post = gaussian(500, 0.8);
    let mut m = meta();
    m.log_evidence = Some(-3.5);
    m.log_evidence_err = Some(0.1);
    m.log_noise_evidence = Some(-7.0);
    m.meta_data
        .insert("tau".into(), serde_json::json!([12.0, 9.5]));
    let v = result_json(&m, &post);
    for k in [
        "label",
        "outdir",
        "sampler",
        "log_evidence",
        "log_evidence_err",
        "log_noise_evidence",
        "log_bayes_factor",
        "priors",
        "posterior",
        "injection_parameters",
        "meta_data",
        "search_parameter_keys",
        "fixed_parameter_keys",
        "sampling_time",
        "version",
    ] {
        assert!(v.get(k).is_some(), "key {k} missing");
    }
    assert_eq!(v["log_bayes_factor"], 3.5);
    assert_eq!(v["sampling_time"]["__timedelta__"], true);
    assert_eq!(v["sampling_time"]["__total_seconds__"], 2.5);
    assert_eq!(v["search_parameter_keys"], serde_json::json!(post.names));
    let p = &v["posterior"];
    assert_eq!(p["__dataframe__"], true);
    let cols = p["content"].as_object().unwrap();
    for c in [
        "kappa",
        "p",
        "time_scale",
        "log_likelihood",
        "log_prior",
        "eps",
    ] {
        let col = cols.get(c).unwrap_or_else(|| panic!("column {c} missing"));
        assert_eq!(col.as_array().unwrap().len(), 500, "column {c} length");
    }
    assert_eq!(cols["kappa"][3].as_f64().unwrap(), post.samples[3][0]);
    assert_eq!(cols["eps"][0].as_f64().unwrap(), 0.0);
    let pr = &v["priors"];
    assert_eq!(pr["__prior_dict__"], true);
    assert_eq!(pr["__module__"], "bilby.core.prior.dict");
    assert_eq!(pr["__name__"], "PriorDict");
    assert_eq!(pr["kappa"]["__prior__"], true);
    assert_eq!(pr["kappa"]["__module__"], "bilby.core.prior.analytical");
    assert_eq!(pr["kappa"]["__name__"], "LogUniform");
    assert_eq!(pr["kappa"]["kwargs"]["minimum"], 1e-9);
    assert_eq!(pr["time_scale"]["__name__"], "TruncatedGaussian");
    assert_eq!(pr["time_scale"]["kwargs"]["sigma"], 1e-6);
    assert_eq!(pr["eps"]["__name__"], "DeltaFunction");
    assert_eq!(pr["eps"]["kwargs"]["peak"], 0.0);
    let text = serde_json::to_string(&v).unwrap();
    assert!(!text.contains("NaN") && !text.contains("Infinity"));
    // it parses back as standard JSON
    let _: Value = serde_json::from_str(&text).unwrap();
}

#[test]
fn missing_and_non_finite_numbers() {
    let mut post = gaussian(20, 0.0);
    post.ln_likelihood[2] = f64::NEG_INFINITY;
    post.samples[4][1] = f64::NAN;
    let mut m = meta();
    m.log_evidence = None;
    m.log_noise_evidence = Some(f64::NAN);
    m.sampling_time = Some(f64::INFINITY);
    let v = result_json(&m, &post);
    // unknown evidences are omitted (bilby then uses its default, nan)
    for k in [
        "log_evidence",
        "log_evidence_err",
        "log_noise_evidence",
        "log_bayes_factor",
    ] {
        assert!(v.get(k).is_none(), "{k} present: {:?}", v.get(k));
    }
    assert!(v["sampling_time"].is_null());
    let c = &v["posterior"]["content"];
    assert!(c["log_likelihood"][2].is_null());
    assert!(c["p"][4].is_null());
    let text = serde_json::to_string_pretty(&v).unwrap();
    assert!(!text.contains("NaN") && !text.contains("Infinity"));
    // write_result refuses what bilby could not use
    let d = dir("refuse");
    assert!(write_result(&d.join("a.json"), &m, &post).is_err());
    let mut ragged = gaussian(5, 0.0);
    ragged.samples[1].pop();
    assert!(write_result(&d.join("b.json"), &m, &ragged).is_err());
    let mut short = gaussian(5, 0.0);
    short.ln_prior.pop();
    assert!(write_result(&d.join("c.json"), &m, &short).is_err());
    let mut nop = meta();
    nop.priors.remove("p");
    assert!(write_result(&d.join("d.json"), &nop, &gaussian(5, 0.0)).is_err());
    let mut badp = meta();
    badp.priors.insert(
        "kappa".into(),
        Prior::LogUniform {
            minimum: 0.0,
            maximum: 1.0,
        },
    );
    assert!(write_result(&d.join("e.json"), &badp, &gaussian(5, 0.0)).is_err());
    assert!(
        std::fs::read_dir(&d).unwrap().next().is_none(),
        "files left"
    );
    // and writes the good one, which reads back
    let good = gaussian(50, 0.5);
    let p = d.join("t_result.json");
    write_result(&p, &meta(), &good).unwrap();
    // (compared as text: ryu writes the shortest round-tripping digits, but serde_json's
    // default parser is not correctly rounded, so a parsed Value may differ in the last bit)
    let text = std::fs::read_to_string(&p).unwrap();
    assert_eq!(
        text,
        serde_json::to_string_pretty(&result_json(&meta(), &good)).unwrap()
    );
    let back: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        back["posterior"]["content"]["p"].as_array().unwrap().len(),
        50
    );
    // the file holds the posterior's own numbers (not only the writer's): every column
    // against the samples it came from (to 1e-15 relative: serde_json's parser is not
    // correctly rounded in the last bit), the fixed parameter at its DeltaFunction's peak,
    // and the priors' arguments
    let c = &back["posterior"]["content"];
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-15 * b.abs();
    for i in 0..50 {
        for (j, name) in good.names.iter().enumerate() {
            let v = c[name][i].as_f64().unwrap();
            assert!(same(v, good.samples[i][j]), "{name}[{i}] = {v}");
        }
        assert!(same(
            c["log_likelihood"][i].as_f64().unwrap(),
            good.ln_likelihood[i]
        ));
        assert!(same(c["log_prior"][i].as_f64().unwrap(), good.ln_prior[i]));
        assert_eq!(c["eps"][i].as_f64(), Some(0.0));
    }
    let pr = &back["priors"];
    assert_eq!(pr["p"]["kwargs"]["minimum"].as_f64(), Some(0.0));
    assert_eq!(pr["p"]["kwargs"]["maximum"].as_f64(), Some(3.0));
    assert_eq!(pr["kappa"]["kwargs"]["maximum"].as_f64(), Some(1e-6));
    assert_eq!(pr["time_scale"]["kwargs"]["mu"].as_f64(), Some(1.0));
    assert_eq!(pr["time_scale"]["kwargs"]["minimum"].as_f64(), Some(0.99));
    assert_eq!(pr["time_scale"]["kwargs"]["maximum"].as_f64(), Some(1.01));
    assert_eq!(back["injection_parameters"]["kappa"].as_f64(), Some(3e-8));
    assert_eq!(
        back["sampling_time"]["__total_seconds__"].as_f64(),
        Some(2.5)
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// RGB(A) pixels of a PNG: (width, height, channels, bytes).
fn read_png(p: &Path) -> (u32, u32, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    let ch = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        c => panic!("colour type {c:?}"),
    };
    (info.width, info.height, ch, buf)
}

#[test]
fn corner_plot_renders() {
    let d = dir("corner");
    let post = gaussian(3000, 0.8);
    let p = d.join("corner.png");
    let truths = [Some(3e-8), Some(1.0), None];
    corner(
        &p,
        &post.names,
        &post.samples,
        Some(&truths),
        "correlated 3-D Gaussian",
    )
    .unwrap();
    let (w, h, ch, buf) = read_png(&p);
    assert_eq!((w, h), corner_size(3));
    // the kappa-p panel (row 1, column 0) is shaded blue along the rising diagonal: in its
    // plotting area, blue-ish pixels' row falls as the column grows (image y points down)
    let (cell, left, top) = (320usize, 95usize, 50usize);
    let (x0, y0) = (left, top + cell);
    let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for y in y0 + 10..y0 + cell - 10 {
        for x in x0 + 10..x0 + cell - 10 {
            let i = (y * w as usize + x) * ch;
            let (r, g, b) = (buf[i] as f64, buf[i + 1] as f64, buf[i + 2] as f64);
            if b > r + 40.0 && b > g + 10.0 {
                n += 1.0;
                sx += x as f64;
                sy += y as f64;
                sxx += (x * x) as f64;
                sxy += (x * y) as f64;
            }
        }
    }
    assert!(n > 2000.0, "only {n} shaded pixels in the kappa-p panel");
    let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    assert!(
        slope < -0.3,
        "kappa-p shading slope {slope} (pixels), expected rising"
    );
    // odd inputs: one parameter, NaN rows, a constant column; errors without panics
    let mut odd = gaussian(200, 0.0);
    odd.samples[3][0] = f64::NAN;
    for r in odd.samples.iter_mut() {
        r[2] = 2.0;
    }
    corner(&d.join("odd.png"), &odd.names, &odd.samples, None, "odd").unwrap();
    let one: Vec<Vec<f64>> = odd.samples.iter().map(|r| vec![r[1]]).collect();
    corner(&d.join("one.png"), &odd.names[1..2], &one, None, "one").unwrap();
    assert_eq!(read_png(&d.join("one.png")).0, corner_size(1).0);
    assert!(corner(&d.join("x.png"), &[], &[], None, "none").is_err());
    assert!(corner(&d.join("x.png"), &post.names, &one, None, "ragged").is_err());
    assert!(corner(
        &d.join("x.png"),
        &post.names,
        &post.samples,
        Some(&truths[..2]),
        "t"
    )
    .is_err());
    assert!(corner(
        &d.join("no/such/x.png"),
        &post.names,
        &post.samples,
        None,
        "t"
    )
    .is_err());
    assert!(!d.join("x.png").exists());
    let _ = std::fs::remove_dir_all(&d);
}
