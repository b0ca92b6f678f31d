//! A plan's data, prepared once for every workflow: the phase history (read from its file or
//! synthesised by the truth), the vacuum truth on the same sampling (the floor), the forward
//! model, and the data checks against the spec's system.

use crate::error::{Error, Result};
use crate::inference::config::plan::{DataPlan, FitPlan, Injection};
use crate::inference::data::history::PhaseHistory;
use crate::inference::data::noise::NoiseChoice;
use crate::inference::model::forward::{law_with, Forward};
use crate::inference::model::likelihood::{check_source_span, source_time};
use crate::integrators::truth::Truth;
use crate::maps::j2::J2;
use crate::maps::vacuum::VacuumArm;
use crate::physics::system::{t_orb, System};
use std::path::Path;
use std::time::Instant;

/// Everything a fit needs besides the optimiser.
#[derive(Clone)]
pub struct Prepared {
    pub sys: System,
    pub t_end: f64,
    pub data: PhaseHistory,
    pub injection: Option<Injection>,
    /// The vacuum truth (for the floor), as a phase history on the same sampling.
    pub vacuum: PhaseHistory,
    pub forward: Forward,
    pub wall_truth_s: f64,
    /// What the preparation dropped (e.g. data rows past the span): for stderr.
    pub warnings: Vec<String>,
}

/// Sample a truth's unwrapped phase every `dt` (plus the end point) as a phase history.
pub fn sample(truth: &Truth, t_end: f64, dt: f64, source: &str) -> Result<PhaseHistory> {
    sample_observed(truth, t_end, dt, 0.0, source)
}

/// [`sample`] seen by an observer under the line-of-sight acceleration `a_los` (code units,
/// 1 / T_u; SPEC 7): the same grid of observer times `t` (every `dt` plus the end point),
/// each row the source phase at the source time `tau(t)` ([`source_time`], exact), so the
/// truth must reach `tau(t_end)`. At `a_los = 0`, `tau(t) = t` exactly: [`sample`].
pub fn sample_observed(
    truth: &Truth,
    t_end: f64,
    dt: f64,
    a_los: f64,
    source: &str,
) -> Result<PhaseHistory> {
    let n = (t_end / dt).floor() as usize;
    let mut t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    if t_end - t[n] > 1e-9 * dt {
        t.push(t_end);
    }
    if a_los != 0.0 {
        check_source_span(a_los, &t, "data.a_los")?;
    }
    let phase = t
        .iter()
        .map(|&x| {
            let tau = if a_los == 0.0 {
                x
            } else {
                source_time(x, a_los)
            };
            truth.phase_at(tau)
        })
        .collect::<Result<Vec<_>>>()?;
    PhaseHistory::new(&t, &phase, source)
}

/// The forward model a plan asks for, over `0 .. t_end`.
pub fn forward_model(plan: &FitPlan, t_end: f64) -> Result<Forward> {
    let sys = &plan.sys;
    let arm = match &plan.arm {
        Some(id) => VacuumArm::from_id(id, sys, sys.vacuum(), &plan.rule)?,
        // the direct model integrates the force law and never calls its arm
        None => VacuumArm::J2(J2::from_id("j2-exp", sys.vacuum())?),
    };
    let f = Forward {
        sys: *sys,
        arm,
        rule: plan.rule,
        entry: plan.entry,
        rate: plan.rate,
        t_end,
        outward: false,
    };
    // model.arm = "auto": the pilot's forward model is the ladder's cheapest rung that builds
    if plan.auto_arm {
        return crate::inference::config::ladder::Ladder::shipped()?
            .pilot(&f)
            .map(|(_, f)| f);
    }
    Ok(f)
}

/// Build the data (synthesised or read), the vacuum truth and the forward model; check that
/// the data fit the plan's system.
pub fn prepare(plan: &FitPlan, spec_dir: &Path, data_override: Option<&Path>) -> Result<Prepared> {
    let sigma_plan = plan.likelihood.map(|l| l.sigma);
    if let (Some(NoiseChoice::Column), DataPlan::Truth(_), None) =
        (sigma_plan, &plan.data, data_override)
    {
        // not at parse time: --data replaces the source (issue 29.13)
        return Err(Error::msg(format!(
            "{}: field `noise.sigma` = \"column\": the data are synthesised (source = \"truth\", no --data), and synthesised data have no sigma column; give a number, or pass --data FILE with a t,phase,sigma history",
            plan.name()
        )));
    }
    let sys = plan.sys;
    let t_end = plan.t_end;
    let (rtol, dt) = (plan.spec.data.rtol, plan.spec.data.dt_isco * sys.t_isco);
    let t0 = Instant::now();
    let vac_truth = Truth::solve(&sys, &sys.vacuum(), t_end, rtol)?;
    let vacuum = sample(&vac_truth, t_end, dt, "vacuum truth")?;
    // a file's history in the spec's units and phase, converted to code units and orbital
    // phase (SPEC 6)
    let t_unit = plan.physical.map_or(1.0, |p| p.t_unit_s());
    let per = plan.phase.per_orbital();
    let read = |p: &Path| -> Result<PhaseHistory> {
        let h = PhaseHistory::read(p)?;
        Ok(if t_unit != 1.0 || per != 1.0 {
            h.rescaled(t_unit, per)
        } else {
            h
        })
    };
    let (mut data, injection) = match (data_override, &plan.data) {
        (Some(p), _) => (read(p)?, None),
        (None, DataPlan::File(f)) => (read(&spec_dir.join(f))?, None),
        (None, &DataPlan::Truth(inj)) => {
            if inj.a_los != 0.0 {
                // the observer's grid 0 .. t_end reads the source up to tau(t_end)
                check_source_span(inj.a_los, &[0.0, t_end], "data.a_los")?;
                let t_src = source_time(t_end, inj.a_los).max(t_end);
                let mut law = law_with(&sys, inj.kappa, inj.p, inj.beta);
                law.env = inj.force;
                let truth = Truth::solve(&sys, &law, t_src, rtol).map_err(|e| {
                    Error::msg(format!(
                        "field `data.a_los` = {:e}: the source must reach tau(t_end) = {t_src} ({} t_coal): {e}",
                        inj.a_los,
                        t_src / sys.t_coal
                    ))
                })?;
                let src = format!("synthesised truth (a_los {:e})", inj.a_los);
                (
                    sample_observed(&truth, t_end, dt, inj.a_los, &src)?,
                    Some(inj),
                )
            } else if inj.kappa == 0.0 && inj.beta == 0.0 && inj.force.is_none() {
                (vacuum.clone(), Some(inj))
            } else {
                let mut law = law_with(&sys, inj.kappa, inj.p, inj.beta);
                law.env = inj.force;
                let truth = Truth::solve(&sys, &law, t_end, rtol)?;
                (sample(&truth, t_end, dt, "synthesised truth")?, Some(inj))
            }
        }
    };
    // synthesised data with a known sigma (the likelihood mode, or a free rate's weighted
    // least squares): seeded white noise
    let sigma = plan
        .likelihood
        .map(|l| l.sigma)
        .or(plan.free_noise.map(|n| NoiseChoice::Known(n.sigma)));
    let seed = plan
        .likelihood
        .map(|l| l.seed)
        .or(plan.free_noise.map(|n| n.seed));
    if let (Some(choice @ NoiseChoice::Known(_)), Some(seed), DataPlan::Truth(_), None) =
        (sigma, seed, &plan.data, data_override)
    {
        // a draw of the noise model at every sample of the history
        let n = data.t.len();
        let noise = choice.model(n, None, &data.source)?;
        let z = crate::inference::stats::rng::standard_normals(seed, n);
        let draw = noise.draw(&z)?;
        let noisy: Vec<f64> = data.phase.iter().zip(&draw).map(|(p, e)| p + e).collect();
        let column = noise
            .marginal_sigma()
            .ok_or_else(|| Error::msg("a known noise model without a marginal sigma"))?;
        data = PhaseHistory {
            phase: noisy,
            source: format!(
                "{} + noise (sigma {:e} rad, seed {seed})",
                data.source,
                noise.level(None)
            ),
            ..data
        }
        .with_sigma(column)?;
    }
    // the noise the start checks must tolerate
    let noise_sigma = match sigma {
        Some(NoiseChoice::Known(s)) => s,
        Some(NoiseChoice::Column) => data
            .sigma
            .as_ref()
            .map_or(0.0, |v| v.iter().fold(0.0f64, |m, x| m.max(*x))),
        _ => 0.0,
    };
    let wall_truth_s = t0.elapsed().as_secs_f64();
    // the start checks hold where the vacuum is fixed; free vacuum parameters absorb them.
    // They test a file against the spec's system (units); synthesised data are the system's
    // by construction, and a strong injected drag that moves the first orbits is no unit
    // error (issue 29.13: kappa 3e-4 at frac 0.04 was blamed on the units)
    if !plan.likelihood.is_some_and(|l| l.vacuum_free()) && injection.is_none() {
        check_data(&sys, &data, &vacuum, 0.05 + 5.0 * noise_sigma)?;
    }
    let mut warnings = Vec::new();
    // a file's sigma column that the spec's sigma overrides (issue 29.13: it was silent)
    if let (Some(_), Some(sp)) = (&data.sigma, sigma_plan) {
        let why = match sp {
            NoiseChoice::Known(_) if injection.is_none() => Some("[noise] sigma is a number"),
            NoiseChoice::Fitted => Some("sigma is fitted ([noise] sigma = \"fit\" or absent)"),
            _ => None,
        };
        if let Some(why) = why {
            warnings.push(format!(
                "{}: its sigma column is ignored: {why}, which sets every sample's sigma; use [noise] sigma = \"column\" to weight by the file's",
                data.source
            ));
        }
    }
    let past = data
        .t
        .iter()
        .filter(|&&t| t > t_end * (1.0 + 1e-12))
        .count();
    if past > 0 {
        // in the file's own time unit (issue 29.13: a physical file's span was in code units)
        let span = match plan.physical {
            Some(_) => format!("{:.6} s", t_end * t_unit),
            None => format!("{t_end:.6}"),
        };
        warnings.push(format!(
            "{}: {past} of {} rows lie past the spec's span (t > {span} = system.frac {} t_coal) and are not fitted; raise system.frac to use them",
            data.source,
            data.t.len(),
            plan.spec.system.frac
        ));
    }
    let forward = forward_model(plan, t_end.min(*data.t.last().unwrap()))?;
    Ok(Prepared {
        sys,
        t_end,
        data,
        injection,
        vacuum,
        forward,
        wall_truth_s,
        warnings,
    })
}

/// A user's history must start at t = 0 from z0, cover a few orbits, and match the
/// system's vacuum phase over the first orbits (where no plausible drag can act yet).
/// `tol`: the largest phase mismatch tolerated at the start (rad; 0.05 for noiseless data,
/// widened by 5 sigma for noisy ones).
pub fn check_data(
    sys: &System,
    data: &PhaseHistory,
    vacuum: &PhaseHistory,
    tol: f64,
) -> Result<()> {
    let src = &data.source;
    let t_first = data.t[0];
    if t_first.abs() > 1e-9 {
        return Err(Error::msg(format!(
            "{src}: the history starts at t = {t_first}, not at t = 0 (z0 of the spec's system)"
        )));
    }
    let t_orb0 = t_orb(&sys.z0())?;
    let t_last = *data.t.last().unwrap();
    if t_last < 5.0 * t_orb0 {
        return Err(Error::msg(format!(
            "{src}: the history covers t = 0 .. {t_last:.4} ({:.2} orbits); at least 5 orbits are needed",
            t_last / t_orb0
        )));
    }
    let phi0 = data.phase[0];
    if phi0.abs() > tol {
        return Err(Error::msg(format!(
            "{src}: the phase at t = 0 is {phi0:.4} rad; the spec's z0 starts at phase 0"
        )));
    }
    // over the first 3 orbits any in-class drag shifts the phase by << 0.01 rad
    let t_check = 3.0 * t_orb0;
    let mut worst: f64 = 0.0;
    let mut t_worst = 0.0;
    for i in 0..=60 {
        let t = t_check * i as f64 / 60.0;
        if let (Some(a), Some(b)) = (data.phase_at(t), vacuum.phase_at(t)) {
            if (a - b).abs() > worst.abs() {
                worst = a - b;
                t_worst = t;
            }
        }
    }
    if worst.abs() > tol {
        return Err(Error::msg(format!(
            "{src}: the data do not match the spec's system (nu = {}, r0 = {}): over the first 3 orbits the phase differs from its vacuum inspiral by {worst:.4} rad (at t = {t_worst:.3}); check the system and the units (SPEC 1: lengths in r0, times in sqrt(r0^3/M))",
            sys.nu, sys.r0
        )));
    }
    Ok(())
}

/// The data as a [`DataFn`](crate::inference::model::forward::DataFn).
pub fn data_fn(h: &PhaseHistory) -> impl Fn(f64) -> Option<(f64, f64)> + Sync + '_ {
    // the node slopes once, not two per query (a model asks at every window end)
    let slopes = h.node_slopes();
    move |t| h.phase_and_rate_with(&slopes, t)
}
