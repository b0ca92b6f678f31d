//! A bilby result file from a synthetic posterior, for CI's check that bilby reads what
//! `sinfonia::inference::report::bilby` writes (tests/python/check_bilby.py).
//!
//! `cargo run --release --example bilby_fixture -- OUT.json [CORNER.png]`
//!
//! 2,000 draws (ChaCha8 seed 2024, Box–Muller) of a correlated 3-D Gaussian in
//! (kappa, p, time_scale) with means (3e-8, 1, 1) and standard deviations (5e-9, 0.1, 1e-7),
//! correlations kappa-p 0.8, kappa-time_scale 0.3, p-time_scale -0.2; a fixed `eps = 0`;
//! evidences ln Z = -12.345 +- 0.067, ln Z_noise = -20.5. The exact means, standard
//! deviations and correlations are in `meta_data` (`fixture_mean`, `fixture_sd`,
//! `fixture_corr`) for the check. With a second argument, also our own corner plot.

use sinfonia::inference::report::bilby::{write_result, Prior, ResultMeta};
use sinfonia::inference::sampling::Posterior;
use sinfonia::inference::stats::rng::standard_normals;
use std::collections::BTreeMap;
use std::path::Path;

pub const NAMES: [&str; 3] = ["kappa", "p", "time_scale"];
pub const MEAN: [f64; 3] = [3e-8, 1.0, 1.0];
pub const SD: [f64; 3] = [5e-9, 0.1, 1e-7];
pub const CORR: [[f64; 3]; 3] = [[1.0, 0.8, 0.3], [0.8, 1.0, -0.2], [0.3, -0.2, 1.0]];

/// Lower Cholesky factor of a 3 x 3 symmetric positive-definite matrix.
fn cholesky(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut l = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                l[i][i] = (a[i][i] - s).sqrt();
            } else {
                l[i][j] = (a[i][j] - s) / l[j][j];
            }
        }
    }
    l
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first() else {
        eprintln!("usage: bilby_fixture OUT.json [CORNER.png]");
        std::process::exit(2);
    };
    let n = 2000;
    let z = standard_normals(2024, 3 * n);
    let l = cholesky(&CORR);
    let (tg_sigma, tg_lo, tg_hi) = (1e-6, 1.0 - 1e-5, 1.0 + 1e-5);
    let (lu_lo, lu_hi) = (1e-9f64, 1e-6f64);
    let mut post = Posterior {
        names: NAMES.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    };
    for i in 0..n {
        let zi = &z[3 * i..3 * i + 3];
        let x: Vec<f64> = (0..3)
            .map(|a| MEAN[a] + SD[a] * (0..=a).map(|b| l[a][b] * zi[b]).sum::<f64>())
            .collect();
        // x = mean + sd L z: the Mahalanobis distance is |z|^2
        let ln_l = -0.5 * zi.iter().map(|v| v * v).sum::<f64>();
        let ln_p = -x[0].ln() - (lu_hi / lu_lo).ln().ln() // LogUniform
            - (3.0f64).ln() // Uniform(0, 3)
            - 0.5 * ((x[2] - 1.0) / tg_sigma).powi(2)
            - (tg_sigma * (2.0 * std::f64::consts::PI).sqrt()).ln(); // truncation ~ 1 - 1e-23
        post.samples.push(x);
        post.ln_likelihood.push(ln_l);
        post.ln_prior.push(ln_p);
    }
    let mut meta = ResultMeta::new("bilby_fixture", "sinfonia-fixture");
    meta.outdir = Path::new(out)
        .parent()
        .map(|p| p.display().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| ".".into());
    meta.log_evidence = Some(-12.345);
    meta.log_evidence_err = Some(0.067);
    meta.log_noise_evidence = Some(-20.5);
    meta.sampling_time = Some(1.5);
    meta.injection_parameters = Some(BTreeMap::from([
        ("kappa".to_string(), MEAN[0]),
        ("p".to_string(), MEAN[1]),
        ("time_scale".to_string(), MEAN[2]),
        ("eps".to_string(), 0.0),
    ]));
    meta.priors = BTreeMap::from([
        (
            "kappa".to_string(),
            Prior::LogUniform {
                minimum: lu_lo,
                maximum: lu_hi,
            },
        ),
        (
            "p".to_string(),
            Prior::Uniform {
                minimum: 0.0,
                maximum: 3.0,
            },
        ),
        (
            "time_scale".to_string(),
            Prior::TruncatedGaussian {
                mu: 1.0,
                sigma: tg_sigma,
                minimum: tg_lo,
                maximum: tg_hi,
            },
        ),
        ("eps".to_string(), Prior::DeltaFunction { peak: 0.0 }),
    ]);
    meta.fixed_parameter_keys = vec!["eps".into()];
    meta.meta_data
        .insert("fixture_mean".into(), serde_json::json!(MEAN));
    meta.meta_data
        .insert("fixture_sd".into(), serde_json::json!(SD));
    meta.meta_data
        .insert("fixture_corr".into(), serde_json::json!(CORR));
    meta.meta_data
        .insert("fixture_seed".into(), serde_json::json!(2024));
    if let Err(e) = write_result(Path::new(out), &meta, &post) {
        eprintln!("bilby_fixture: {e}");
        std::process::exit(1);
    }
    println!("wrote {out}: {n} samples of {:?}", NAMES);
    if let Some(png) = args.get(1) {
        let truths: Vec<Option<f64>> = MEAN.iter().map(|&m| Some(m)).collect();
        if let Err(e) = sinfonia::cli::plot::corner(
            Path::new(png),
            &post.names,
            &post.samples,
            Some(&truths),
            "bilby fixture: correlated 3-D Gaussian",
        ) {
            eprintln!("bilby_fixture: {e}");
            std::process::exit(1);
        }
        println!("wrote {png}");
    }
}
