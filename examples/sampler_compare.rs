//! Our stretch-move ensemble sampler against `ganesh`'s AIES on the same correlated 5-D Gaussian
//! (equicorrelated, rho = 0.99), same walkers (32), same number of likelihood evaluations. Both
//! chains' tau are measured by our `autocorr` (emcee's ensemble convention, Sokal c = 5) after
//! the same burn-in, so tau and ESS are comparable. Run twice: a cheap likelihood (sampler
//! overhead dominates) and one made to cost ~20 us (the SINFONIA likelihood is an ODE solve, far
//! dearer), where our rayon evaluation of each half in parallel matters.
//!
//! `cargo run --release --example sampler_compare [steps]`

use std::convert::Infallible;
use std::time::Instant;

use ganesh::algorithms::mcmc::{AIESConfig, AIESInit, AIESMove, AIES};
use ganesh::core::{Callbacks, MaxSteps};
use ganesh::traits::{Algorithm, LogDensity};
use ganesh::{NalgebraProvider, Vector};
use nalgebra::{DMatrix, DVector};
use sinfonia::inference::sampling::autocorr::integrated_time_ensemble;
use sinfonia::inference::sampling::ensemble::{gaussian_ball, run_ensemble, EnsembleOptions};
use sinfonia::inference::sampling::Target;

struct Gauss {
    prec: DMatrix<f64>,
    mean: DVector<f64>,
    spin_us: u64,
}

impl Gauss {
    fn ln_l(&self, x: &[f64]) -> f64 {
        if self.spin_us > 0 {
            let t = Instant::now();
            while t.elapsed().as_micros() < self.spin_us as u128 {
                std::hint::spin_loop();
            }
        }
        let r = DVector::from_column_slice(x) - &self.mean;
        -0.5 * r.dot(&(&self.prec * &r))
    }
}

impl Target for Gauss {
    fn dim(&self) -> usize {
        self.mean.len()
    }
    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        self.ln_l(x)
    }
    fn ln_prior(&self, _x: &[f64]) -> f64 {
        0.0
    }
    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        u.to_vec()
    }
}

impl LogDensity<f64, NalgebraProvider, ()> for Gauss {
    fn log_density(&self, x: &Vector, _: &()) -> Result<f64, Infallible> {
        Ok(self.ln_l(&x.to_vec()))
    }
}

fn taus(chain: &[Vec<Vec<f64>>], burn: usize) -> Vec<f64> {
    // chain[walker][step][i]
    (0..chain[0][0].len())
        .map(|i| {
            let s: Vec<Vec<f64>> = chain
                .iter()
                .map(|w| w[burn..].iter().map(|x| x[i]).collect())
                .collect();
            integrated_time_ensemble(&s).tau
        })
        .collect()
}

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(4000);
    let (d, walkers, burn) = (5usize, 32usize, 500usize);
    let scales = [1.0, 2.0, 0.5, 3.0, 1.0];
    let cov = DMatrix::from_fn(d, d, |i, j| {
        scales[i] * scales[j] * if i == j { 1.0 } else { 0.99 }
    });
    let mean = DVector::from_vec(vec![1.0, -2.0, 0.5, 3.0, 0.0]);
    let start = gaussian_ball(mean.as_slice(), &[1e-3; 5], walkers, 7);
    println!(
        "correlated 5-D Gaussian (rho 0.99), {walkers} walkers, {steps} steps, burn {burn}, threads {}",
        rayon::current_num_threads()
    );
    for spin_us in [0u64, 20] {
        let g = Gauss {
            prec: cov.clone().try_inverse().unwrap(),
            mean: mean.clone(),
            spin_us,
        };
        // Ours.
        let opts = EnsembleOptions {
            walkers,
            max_steps: steps,
            min_tau_multiple: 1e9, // run to max_steps: same evaluations as ganesh
            check_every: steps,
            seed: 1,
            a: 2.0,
        };
        let t0 = Instant::now();
        let r = run_ensemble(&g, &start, &opts, None).unwrap();
        let ours_s = t0.elapsed().as_secs_f64();
        let ours_chain: Vec<Vec<Vec<f64>>> = (0..walkers)
            .map(|w| (0..r.n_steps).map(|s| r.position(s, w).to_vec()).collect())
            .collect();
        let t0 = Instant::now();
        let ours_tau = taus(&ours_chain, burn);
        if spin_us == 0 {
            println!(
                "  (one ensemble tau estimate, 5 parameters x {walkers} walkers x {} steps: {:.3} s; run_ensemble makes two per check)",
                steps - burn,
                t0.elapsed().as_secs_f64()
            );
        }
        let ours_evals = r.evaluations;
        // ganesh.
        let init = AIESInit::new(start.iter().map(|x| Vector::from(x.clone())).collect()).unwrap();
        let cfg: AIESConfig = AIESConfig::default()
            .with_moves([AIESMove::stretch(1.0)])
            .unwrap();
        let t0 = Instant::now();
        let s = AIES::new(Some(1))
            .process(
                &g,
                &(),
                init,
                cfg,
                Callbacks::empty().with_terminator(MaxSteps(steps)),
            )
            .unwrap();
        let gan_s = t0.elapsed().as_secs_f64();
        // ganesh's chain keeps the start as its first row.
        let gan_chain: Vec<Vec<Vec<f64>>> = s
            .chain
            .iter()
            .map(|w| w.iter().skip(1).map(|x| x.to_vec()).collect())
            .collect();
        let gan_tau = taus(&gan_chain, burn);
        let gan_evals = walkers * steps;
        let kept = (steps - burn) * walkers;
        for (name, secs, tau, evals) in [
            ("ours  ", ours_s, &ours_tau, ours_evals),
            ("ganesh", gan_s, &gan_tau, gan_evals),
        ] {
            let tmax = tau.iter().copied().fold(0.0, f64::max);
            println!(
                "  likelihood +{spin_us:>2} us | {name}: wall {secs:7.3} s, evals {evals}, tau {:?}, max tau {tmax:.1}, ESS(min)/eval {:.2e}, ESS(min)/s {:.0}",
                tau.iter().map(|t| (t * 10.0).round() / 10.0).collect::<Vec<_>>(),
                kept as f64 / tmax / evals as f64,
                kept as f64 / tmax / secs
            );
        }
    }
}
