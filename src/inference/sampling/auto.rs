//! `--sampler auto` (issue 32.5): importance sampling from the Laplace approximation where
//! it stands, sequential Monte Carlo where it does not, model by model.
//!
//! The tempered run's first draws are the importance sampler's own: `particles` draws from
//! the Student-t on the joint fit's optimum and covariance ([`super::importance`]). Where
//! their weights pass PSIS k-hat and the ESS floor, the model's posterior and evidence are
//! those weights' (one likelihood per draw, nothing more); where they fail, the same draws
//! start the tempering of [`super::smc`] (no draw is wasted). A model without a covariance
//! (a singular Fisher matrix) is tempered from its prior. The diagnostics say, per model,
//! which of the two produced the result, with its k-hat, ESS and tempering ladder.

use crate::inference::sampling::smc::{run_models, Diagnostics};
use crate::inference::sampling::{Problem, Run, Sampler, Settings, Tick};

/// Importance sampling, falling back to SMC (this module).
pub struct Auto;

impl Sampler for Auto {
    type Diagnostics = Diagnostics;
    const ADVICE: &'static str = "more sampler.particles, or sampler.reference = \"prior\"";

    fn run(
        problem: &Problem<'_>,
        settings: &Settings,
        progress: &dyn Fn(&str),
        _tick: Tick<'_>,
    ) -> Result<Run<Diagnostics>, String> {
        run_models(problem, settings, true, progress)
    }
}
