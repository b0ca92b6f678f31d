//! Coverage of the free-rate fit's 90% Laplace band: the spec's fit repeated on `N` noise
//! draws (white Gaussian phase noise of `SIGMA` rad per sample, seeds 1..=N) of its
//! synthesised data, counting how often the injected rate lies inside the band, pointwise
//! over the central 80% of the swept span (in ln a) and for the whole central curve at once.
//!
//! `cargo run --release --example band_coverage -- [SPEC] [N] [SIGMA]` (defaults:
//! fits/free-rate.toml, 20, 1e-2).
use sinfonia::inference::analysis::instrument::fit_and_audit;
use sinfonia::inference::analysis::prepare::prepare;
use sinfonia::inference::config::plan::FitPlan;

fn main() -> sinfonia::error::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let spec = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "fits/free-rate.toml".into());
    let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let sigma: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1e-2);
    let text = std::fs::read_to_string(&spec)
        .map_err(|e| sinfonia::error::Error::msg(format!("{spec}: {e}")))?;
    // no model scan: one fit per draw
    let text: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("scan"))
        .collect::<Vec<_>>()
        .join("\n");
    let (mut inside, mut total, mut whole) = (0usize, 0usize, 0usize);
    let mut widths = Vec::new();
    for seed in 1..=n {
        let t = format!("{text}\n\n[noise]\nsigma = {sigma:e}\nseed = {seed}\n");
        let plan = FitPlan::parse(&t, &spec)?;
        let prep = prepare(&plan, std::path::Path::new("."), None)?;
        let r = fit_and_audit(&plan, &prep, &|_| {})?;
        let f = r.free_rate.as_ref().expect("a free-rate spec");
        let rows = &f.table[10..f.table.len() - 10];
        let mut all = true;
        let mut w = 0.0f64;
        for row in rows {
            let x = row.edot_injected.expect("synthesised data");
            let ok = x >= row.edot_lo && x <= row.edot_hi;
            inside += ok as usize;
            total += 1;
            all &= ok;
            w = w.max((row.edot_hi - row.edot_lo).abs() / (2.0 * row.edot.abs()));
        }
        whole += all as usize;
        widths.push(w);
        println!(
            "seed {seed:2}: residual {:.4e} rad, central max |ratio - 1| {:.3}%, band half-width up to {:.3}%, covered at {:.0}% of the central points",
            r.residual_rms_rad,
            100.0 * f.max_abs_ratio_err_inner.unwrap_or(f64::NAN),
            100.0 * w,
            100.0 * f.band.covers_injection_inner.unwrap_or(f64::NAN)
        );
    }
    println!(
        "{spec}, sigma {sigma:e} rad, {n} draws: pointwise coverage {:.1}% (nominal 90%), whole central curve inside in {whole} of {n} draws",
        100.0 * inside as f64 / total as f64
    );
    Ok(())
}
