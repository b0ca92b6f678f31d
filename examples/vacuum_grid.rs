//! The evidence of the drag model by brute force on a (ln kappa, p) grid (issue 32's check of
//! the samplers on vacuum data, where the drag's posterior piles at kappa's prior edge and
//! Laplace fails): in each cell the vacuum parameters are fitted with the drag held there
//! and marginalised by Laplace (`ln Z_v(kappa, p)`, their priors included), and
//! `Z = int pi(ln kappa) pi(p) Z_v d ln kappa dp` by the trapezoid rule over the drag priors'
//! whole supports (kappa log-uniform, p uniform, as the spec's priors must be). Cells where
//! the model fails (a plunge) count zero. Also prints the marginal of log10 kappa's CDF at a
//! few points, to compare with a sampler's quantiles, and ln B against the vacuum-only
//! model's Laplace evidence.
//!
//! `cargo run --release --example vacuum_grid -- SPEC.toml [N_LNKAPPA N_P]` (default 80 x 121).

use rayon::prelude::*;
use sinfonia::inference::analysis::{noisy, prepare::prepare};
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::model::likelihood::Param;
use sinfonia::inference::model::priors::Prior;
use sinfonia::inference::sampling::posterior::{laplace, JointTarget};
use sinfonia::inference::solve::joint;

fn main() -> sinfonia::error::Result<()> {
    use sinfonia::error::Error;
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::PathBuf::from(
        args.get(1)
            .ok_or_else(|| Error::msg("usage: vacuum_grid SPEC.toml [N_LNKAPPA N_P]"))?,
    );
    let nk: usize = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(80);
    let np: usize = args.get(3).and_then(|v| v.parse().ok()).unwrap_or(121);
    if nk < 2 || np < 2 {
        return Err(Error::msg(format!(
            "the grid needs at least 2 x 2 cells, not {nk} x {np}"
        )));
    }
    let plan = FitPlan::read(&path)?;
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    let prep = prepare(&plan, dir, None)?;
    let lp = plan.likelihood.as_ref().ok_or_else(|| {
        Error::msg(format!(
            "{}: needs the likelihood mode ([noise] with a known sigma)",
            path.display()
        ))
    })?;
    let data = noisy::samples(&prep.data, lp, plan.t_end)?;
    let j = noisy::joint_model(&plan, &prep, lp, &data)?;
    let priors = plan.priors()?;
    let iters = plan.spec.fit.lm_iters;
    let (k_lo, k_hi) = match priors[Param::LnKappa.index()] {
        Some(Prior::LogUniform { min, max }) => (min.ln(), max.ln()),
        other => {
            return Err(Error::msg(format!(
                "{}: [prior] kappa must be log-uniform for the grid, not {other:?}",
                path.display()
            )))
        }
    };
    let (p_lo, p_hi) = match priors[Param::P.index()] {
        Some(Prior::Uniform { min, max }) => (min, max),
        other => {
            return Err(Error::msg(format!(
                "{}: [prior] p must be uniform for the grid, not {other:?}",
                path.display()
            )))
        }
    };
    // the vacuum-only model: its fit and Laplace evidence
    let vac = joint::fit_vacuum(&j, iters)?;
    let vac_free: Vec<Param> = j.free.iter().copied().filter(|p| !p.is_drag()).collect();
    let vt = JointTarget::new(&j.with(false, vac_free.clone(), vac.full), &priors);
    let vz = laplace(&vt, &vac)
        .expect("the vacuum model's Laplace evidence")
        .ln_z;
    let t0 = std::time::Instant::now();
    let lk: Vec<f64> = (0..nk)
        .map(|i| k_lo + (k_hi - k_lo) * i as f64 / (nk - 1) as f64)
        .collect();
    let ps: Vec<f64> = (0..np)
        .map(|i| p_lo + (p_hi - p_lo) * i as f64 / (np - 1) as f64)
        .collect();
    let cells: Vec<(usize, usize)> = (0..nk).flat_map(|a| (0..np).map(move |b| (a, b))).collect();
    let lnz: Vec<f64> = cells
        .par_iter()
        .map(|&(a, b)| {
            let mut base = vac.full;
            base[Param::LnKappa.index()] = lk[a];
            base[Param::P.index()] = ps[b];
            let Ok(fit) = joint::fit_conditional(&j, base, iters) else {
                return f64::NEG_INFINITY;
            };
            let s = j.with(true, vac_free.clone(), fit.full);
            let t = JointTarget::new(&s, &priors);
            laplace(&t, &fit).map_or(f64::NEG_INFINITY, |l| l.ln_z)
        })
        .collect();
    let failed = lnz.iter().filter(|v| !v.is_finite()).count();
    // trapezoid weights over the grid, times the priors' densities in (ln kappa, p)
    let (dk, dp) = (
        (k_hi - k_lo) / (nk - 1) as f64,
        (p_hi - p_lo) / (np - 1) as f64,
    );
    let w = |i: usize, n: usize| if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
    let ln_prior = -((k_hi - k_lo) * (p_hi - p_lo)).ln();
    let terms: Vec<f64> = cells
        .iter()
        .zip(&lnz)
        .map(|(&(a, b), z)| z + (w(a, nk) * w(b, np) * dk * dp).ln() + ln_prior)
        .collect();
    let m = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = terms.iter().map(|t| (t - m).exp()).sum();
    let ln_z = m + sum.ln();
    println!(
        "{}: grid {nk} x {np} over ln kappa [{k_lo:.2}, {k_hi:.2}], p [{p_lo}, {p_hi}] ({failed} cells failed) in {:.1} s",
        plan.name(),
        t0.elapsed().as_secs_f64()
    );
    println!("ln Z(drag, grid x Laplace over the vacuum) = {ln_z:.3}");
    println!("ln Z(vacuum, Laplace) = {vz:.3}; ln B = {:.3}", ln_z - vz);
    // kappa's marginal: the CDF in ln kappa
    let mut row: Vec<f64> = (0..nk)
        .map(|a| (0..np).map(|b| (terms[a * np + b] - m).exp()).sum::<f64>() / sum)
        .collect();
    let mut cum = 0.0;
    for (a, r) in row.iter_mut().enumerate() {
        cum += *r;
        *r = cum;
        if a % (nk / 10).max(1) == 0 || a == nk - 1 {
            println!("  P(kappa <= {:.3e}) = {cum:.4}", lk[a].exp());
        }
    }
    Ok(())
}
