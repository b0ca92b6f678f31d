//! The resolved plan of a fit spec: every choice typed, every value checked, in code units
//! ([`FitPlan`]); what the workflows run. No string is matched after parsing.

use crate::error::{Error, Result};
use crate::inference::config::schema::*;
use crate::inference::data::noise::NoiseChoice;
use crate::inference::model::forward::Entry;
use crate::inference::model::likelihood::{Param, NP};
use crate::inference::model::priors::Prior;
use crate::inference::model::rates::{PowerLaw, Rate};
use crate::maps::chain::WindowRule;
use crate::physics::environment::Environment;
use crate::physics::system::System;
use crate::physics::units::{PhaseKind, Physical};
use serde::Serialize;
use std::path::Path;

/// Sizes a landscape grid may take along each axis.
pub const GRID_SIZES: std::ops::RangeInclusive<usize> = 2..=400;

/// Whether a landscape grid `[n_kappa, n_p]` is within [`GRID_SIZES`].
pub fn grid_ok(grid: [usize; 2]) -> bool {
    grid.iter().all(|n| GRID_SIZES.contains(n))
}

/// The injected force of synthesised data.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Injection {
    pub kappa: f64,
    pub p: f64,
    pub beta: f64,
    /// An environment force (SPEC 7), added to the drag and radial term.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force: Option<Environment<f64>>,
    /// The line-of-sight acceleration (code units, 1 / T_u): the sample at observer time t
    /// holds the source phase at `tau(t)`
    /// ([`source_time`](crate::inference::model::likelihood::source_time)); 0: none (and
    /// not reported).
    #[serde(skip_serializing_if = "is_zero")]
    pub a_los: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Where the phase history comes from, resolved.
#[derive(Clone, Debug)]
pub enum DataPlan {
    /// Synthesised by the DOP853 truth with this force.
    Truth(Injection),
    /// A CSV file, relative to the spec's directory.
    File(String),
}

/// A validated spec with every choice resolved into the type that runs it.
#[derive(Clone, Debug)]
pub struct FitPlan {
    /// The spec as written (its numbers: tolerances, iterations, bounds, audit, landscape).
    pub spec: FitSpec,
    pub sys: System,
    /// End of the span (`system.frac` t_coal).
    pub t_end: f64,
    pub data: DataPlan,
    pub rule: WindowRule,
    pub entry: Entry,
    /// The vacuum arm's id (`None`: the direct DOP853 model, which has no map).
    pub arm: Option<String>,
    pub rate: Rate,
    /// Gradients by the adjoint sweep (otherwise forward-mode AD).
    pub adjoint: bool,
    /// The starts `[kappa, p]` within the bounds (at least one).
    pub starts: Vec<[f64; 2]>,
    /// What the plan dropped or will ignore (e.g. starts outside the bounds): for stderr.
    pub warnings: Vec<String>,
    /// The binary in physical units (`system.units = "physical"`).
    pub physical: Option<Physical>,
    /// The history's phase (orbital or GW).
    pub phase: PhaseKind,
    /// The likelihood mode (`[noise]` or free vacuum parameters), resolved.
    pub likelihood: Option<LikelihoodPlan>,
    /// A free rate's known white noise (`[noise]` with a sigma, the vacuum fixed).
    pub free_noise: Option<FreeNoise>,
    /// `model.arm = "auto"`: the likelihood fit picks its window from a ladder by the
    /// model-error budget (`analysis::auto_arm`); `arm` holds the ladder's arm.
    pub auto_arm: bool,
}

/// Known white noise on a free-rate fit's data: seeded draws added to synthesised data; the
/// residual scale of the weight prior and of the credible band.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreeNoise {
    /// Per-sample sigma, rad of orbital phase.
    pub sigma: f64,
    pub seed: u64,
}

/// One vacuum parameter of the likelihood fit: its value (fixed) or start (free) and bounds,
/// in code units and orbital phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VacuumParam {
    pub free: bool,
    pub value: f64,
    pub bounds: [f64; 2],
    /// The Gaussian prior's 1-sigma width (internal form: rad for phi0, relative for the
    /// others), centred on `value`.
    pub prior: Option<f64>,
}

/// The likelihood mode: the noise model and the vacuum's nuisance parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LikelihoodPlan {
    pub sigma: NoiseChoice,
    /// Seed of the noise added to synthesised data.
    pub seed: u64,
    /// Whether the spec has a `[noise]` table (otherwise sigma is fitted).
    pub noisy: bool,
    pub phi0: VacuumParam,
    pub time_scale: VacuumParam,
    pub eps: VacuumParam,
    /// The line-of-sight acceleration a_los (code units, 1 / T_u); its prior width is
    /// absolute.
    pub accel: VacuumParam,
}

impl LikelihoodPlan {
    /// Whether any vacuum parameter is free.
    pub fn vacuum_free(&self) -> bool {
        self.phi0.free || self.time_scale.free || self.eps.free || self.accel.free
    }

    /// Whether each vacuum parameter is free, in the joint model's order (phi0, time_scale,
    /// eps, accel).
    pub fn vacuum_frees(&self) -> [bool; NP - 2] {
        [
            self.phi0.free,
            self.time_scale.free,
            self.eps.free,
            self.accel.free,
        ]
    }
}

impl FitPlan {
    /// The data file the plan reads, resolved against the spec's directory (none for
    /// synthesised data).
    pub fn data_file(&self, spec_dir: &Path) -> Option<std::path::PathBuf> {
        match &self.data {
            DataPlan::File(f) => Some(spec_dir.join(f)),
            DataPlan::Truth(_) => None,
        }
    }

    /// The spec's name (used for output files).
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The optimisers.
    pub fn method(&self) -> &Method {
        &self.spec.fit.method
    }

    /// The forward model's name in reports: the arm id, or `dop853` for the direct model.
    pub fn arm_label(&self) -> &str {
        self.arm.as_deref().unwrap_or("dop853")
    }

    /// The priors of the sampled parameters, in the joint model's order (kappa, p, phi0,
    /// time_scale, eps, accel; natural units, phi0 in orbital rad); `None` for a parameter
    /// that is not sampled (a fixed vacuum parameter, or a prior `dist = "fixed"`, whose
    /// value then replaces the plan's). Defaults: kappa log-uniform and p uniform over the
    /// fit's bounds; a free vacuum parameter normal about its value with its
    /// `[vacuum.prior]` width where given (truncated to its bounds), else uniform over its
    /// bounds; except accel, whose default bounds are only the span's validity box: a free
    /// accel needs a prior (`[prior] accel` or `[vacuum.prior] accel`), else an error.
    pub fn priors(&self) -> Result<[Option<Prior>; NP]> {
        let Some(lp) = &self.likelihood else {
            return Err(Error::msg(format!(
                "{}: sampling needs the likelihood mode: add [noise] with a known sigma (and [vacuum] free = [...])",
                self.name()
            )));
        };
        if lp.sigma == NoiseChoice::Fitted {
            return Err(Error::msg(format!(
                "{}: sampling needs a known sigma: [noise] sigma = a number or \"column\"",
                self.name()
            )));
        }
        let per = self.phase.per_orbital();
        let given = self.spec.prior.unwrap_or_default();
        let fit = &self.spec.fit;
        let vac = |v: &VacuumParam, rel: bool| -> Option<Prior> {
            v.free.then(|| match v.prior {
                Some(w) => Prior::Normal {
                    mean: v.value,
                    sigma: if rel { w * v.value } else { w },
                    min: Some(v.bounds[0]),
                    max: Some(v.bounds[1]),
                },
                None => Prior::Uniform {
                    min: v.bounds[0],
                    max: v.bounds[1],
                },
            })
        };
        let defaults = [
            Some(Prior::LogUniform {
                min: fit.kappa_bounds[0],
                max: fit.kappa_bounds[1],
            }),
            Some(Prior::Uniform {
                min: fit.p_bounds[0],
                max: fit.p_bounds[1],
            }),
            vac(&lp.phi0, false),
            vac(&lp.time_scale, true),
            vac(&lp.eps, true),
            vac(&lp.accel, false),
        ];
        let mut out = defaults;
        let v = lp.vacuum_frees();
        let frees = [true, true, v[0], v[1], v[2], v[3]];
        let accel = Param::Accel.index();
        if lp.accel.free && lp.accel.prior.is_none() && given.in_order()[accel].is_none() {
            return Err(Error::msg(format!(
                "{}: field `prior.accel`: accel is free and sampling needs its prior: give [prior] accel = {{dist = \"uniform\", min = .., max = ..}} (code units, 1 / T_u) or a Gaussian width vacuum.prior.accel",
                self.name()
            )));
        }
        // each prior's own values were checked with the spec ([`FitSpec::plan`])
        for (k, g) in given.in_order().into_iter().enumerate() {
            let Some(mut pr) = g else { continue };
            if !frees[k] {
                return Err(Error::msg(format!(
                    "field `prior.{}`: the parameter is fixed: free it in vacuum.free",
                    PriorSpec::NAMES[k]
                )));
            }
            if k == 2 {
                pr = pr.scaled(1.0 / per);
            }
            out[k] = if pr.fixed().is_some() { None } else { Some(pr) };
        }
        // each resolved prior as the samplers get it (issue 29 fuzzing: a GW-phase phi0
        // prior log-uniform on [5e-324, 1.5e-323], checked as written, halved to orbital
        // phase into [0, 1e-323], and its inverse CDF was NaN; the defaults are built from
        // the bounds and the [vacuum.prior] widths, which nothing checked as a prior)
        for (k, p) in out.iter().enumerate() {
            let Some(p) = p else { continue };
            p.check(PriorSpec::NAMES[k]).map_err(|e| {
                let from = if given.in_order()[k].is_some() {
                    ""
                } else {
                    " (the default prior, from the [fit] or [vacuum] bounds and the [vacuum.prior] width)"
                };
                let unit = if k == 2 && per != 1.0 {
                    " (in orbital phase: the spec's GW-phase values halved)"
                } else {
                    ""
                };
                Error::msg(format!("{}: {e}{unit}{from}", self.name()))
            })?;
        }
        if out.iter().all(Option::is_none) {
            // issue 29.13: this used to run a sampler of no parameters and fail at the corner
            // plot, naming the staging directory
            let fixed: Vec<&str> = given
                .in_order()
                .iter()
                .zip(PriorSpec::NAMES)
                .filter(|(p, _)| p.is_some_and(|p| p.fixed().is_some()))
                .map(|(_, n)| n)
                .collect();
            return Err(Error::msg(format!(
                "{}: field `prior`: nothing to sample: {} fixed by their priors and no other parameter free; give one a prior that is not fixed, or use `sinfonia fit`",
                self.name(),
                fixed.join(", ")
            )));
        }
        Ok(out)
    }

    /// The fixed values that `dist = "fixed"` priors set (name order as [`Self::priors`]).
    pub fn fixed_by_prior(&self) -> [Option<f64>; NP] {
        let g = self.spec.prior.unwrap_or_default();
        let per = self.phase.per_orbital();
        let mut out = g.in_order().map(|p| p.and_then(|p| p.fixed()));
        out[2] = out[2].map(|v| v / per);
        out
    }

    /// The start `[kappa, p]` whose power law is the line `ln(-Edot) = c0 + c1 x` on the
    /// rate's span (the inverse of [`LogSpan::line`](crate::inference::model::rates::LogSpan::line)).
    pub fn start_of_line(&self, c0: f64, c1: f64) -> [f64; 2] {
        let (l0, l1) = (
            self.spec.model.a_span[0].ln(),
            self.spec.model.a_span[1].ln(),
        );
        let (m, h) = (0.5 * (l0 + l1), 0.5 * (l1 - l0));
        let p1 = -c1 / h;
        [(c0 + p1 * m).exp(), p1 - 1.0]
    }

    /// The start parameters of the plan's rate from a start `[kappa, p]`.
    pub fn start_theta(&self, start: [f64; 2]) -> Vec<f64> {
        let [kappa, p] = start;
        match self.rate {
            Rate::PowerLaw => PowerLaw::theta(kappa, p).to_vec(),
            Rate::Chebyshev(m) => m.from_power_law(kappa, p),
            Rate::Mlp(m) => m.init(kappa, p, self.spec.model.seed, self.spec.model.init_scale),
        }
    }
}
