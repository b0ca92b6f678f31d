//! The instrument (SPEC 5): from a fit spec and a phase history to a fitted secular rate,
//! its forward-model floor, the audits and a verdict; and the residual landscape.

use crate::chain::WindowRule;
use crate::error::{Error, Result};
use crate::fit::{self, Objective, RunResult};
use crate::fitspec::FitSpec;
use crate::forward::{law_with, DataFn, Entry, Forward};
use crate::io::PhaseHistory;
use crate::maps::j2::J2;
use crate::rates::PowerLaw;
use crate::system::{t_orb, System};
use crate::truth::Truth;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// The injected force of synthesised data.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Injection {
    pub kappa: f64,
    pub p: f64,
    pub beta: f64,
}

/// Everything a fit needs besides the optimiser.
pub struct Prepared {
    pub sys: System,
    pub t_end: f64,
    pub data: PhaseHistory,
    pub injection: Option<Injection>,
    /// The vacuum truth (for the floor), as a phase history on the same sampling.
    pub vacuum: PhaseHistory,
    pub forward: Forward,
    pub wall_truth_s: f64,
}

/// Sample a truth's unwrapped phase every `dt` (plus the end point) as a phase history.
pub fn sample(truth: &Truth, t_end: f64, dt: f64, source: &str) -> Result<PhaseHistory> {
    let n = (t_end / dt).floor() as usize;
    let mut t: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
    if t_end - t[n] > 1e-9 * dt {
        t.push(t_end);
    }
    let phase = t
        .iter()
        .map(|&x| truth.phase_at(x))
        .collect::<Result<Vec<_>>>()?;
    PhaseHistory::new(&t, &phase, source)
}

/// The forward model a spec asks for.
pub fn forward_model(spec: &FitSpec, sys: &System, t_end: f64) -> Result<Forward> {
    let rule = WindowRule::parse(&spec.model.window, sys)?;
    let entry = match spec.model.entry.as_str() {
        "shift" => Entry::Shift {
            average_a: spec.model.shift_a == "average",
        },
        "generator" => Entry::Generator,
        _ => Entry::Direct {
            rtol: spec.model.direct_rtol,
        },
    };
    let arm = if matches!(entry, Entry::Direct { .. }) {
        J2::from_id("j2-exp", sys.vacuum())?
    } else {
        J2::from_id(&spec.model.arm, sys.vacuum())?
    };
    Ok(Forward {
        sys: *sys,
        arm,
        rule,
        entry,
        rate: PowerLaw,
        t_end,
    })
}

/// Build the data (synthesised or read), the vacuum truth and the forward model; check that
/// the data fit the spec's system.
pub fn prepare(spec: &FitSpec, spec_dir: &Path, data_override: Option<&Path>) -> Result<Prepared> {
    let sys = spec.system()?;
    let t_end = sys.t_end(spec.system.frac);
    let dt = spec.data.dt_isco * sys.t_isco;
    let t0 = Instant::now();
    let vac_truth = Truth::solve(&sys, &sys.vacuum(), t_end, spec.data.rtol)?;
    let vacuum = sample(&vac_truth, t_end, dt, "vacuum truth")?;
    let (data, injection) = match (data_override, spec.data.source.as_str()) {
        (Some(p), _) => (PhaseHistory::read(p)?, None),
        (None, "file") => {
            let f = spec.data.file.as_deref().unwrap_or_default();
            (PhaseHistory::read(&spec_dir.join(f))?, None)
        }
        (None, _) => {
            let inj = Injection {
                kappa: spec.data.kappa,
                p: spec.data.p,
                beta: spec.data.beta,
            };
            if inj.kappa == 0.0 && inj.beta == 0.0 {
                (vacuum.clone(), Some(inj))
            } else {
                let law = law_with(&sys, inj.kappa, inj.p, inj.beta);
                let truth = Truth::solve(&sys, &law, t_end, spec.data.rtol)?;
                (sample(&truth, t_end, dt, "synthesised truth")?, Some(inj))
            }
        }
    };
    let wall_truth_s = t0.elapsed().as_secs_f64();
    check_data(&sys, &data, &vacuum)?;
    let forward = forward_model(spec, &sys, t_end.min(*data.t.last().unwrap()))?;
    Ok(Prepared {
        sys,
        t_end,
        data,
        injection,
        vacuum,
        forward,
        wall_truth_s,
    })
}

/// A user's history must start at t = 0 from z0, cover a few orbits, and match the
/// system's vacuum phase over the first orbits (where no plausible drag can act yet).
pub fn check_data(sys: &System, data: &PhaseHistory, vacuum: &PhaseHistory) -> Result<()> {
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
    if phi0.abs() > 0.05 {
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
    if worst.abs() > 0.05 {
        return Err(Error::msg(format!(
            "{src}: the data do not match the spec's system (nu = {}, r0 = {}): over the first 3 orbits the phase differs from its vacuum inspiral by {worst:.4} rad (at t = {t_worst:.3}); check the system and the units (SPEC 1: lengths in r0, times in sqrt(r0^3/M))",
            sys.nu, sys.r0
        )));
    }
    Ok(())
}

/// The data as a [`DataFn`].
pub fn data_fn(h: &PhaseHistory) -> impl Fn(f64) -> Option<(f64, f64)> + Sync + '_ {
    move |t| h.phase_and_rate_at(t)
}

/// Result of a fit: what the user reads and what the JSON holds.
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub spec: String,
    pub data_source: String,
    pub arm: String,
    pub window: String,
    pub entry: String,
    pub rate: String,
    pub method: String,
    pub kappa: f64,
    pub p: f64,
    pub residual_rms_rad: f64,
    /// The same forward model (vacuum) against the vacuum truth.
    pub floor_rms_rad: f64,
    /// The vacuum model against the data: how much the data depart from the vacuum.
    pub signal_rms_rad: f64,
    pub ratio: f64,
    pub physical: bool,
    pub verdict: String,
    pub reasons: Vec<String>,
    pub injection: Option<Injection>,
    pub kappa_rel_err: Option<f64>,
    pub p_rel_err: Option<f64>,
    pub windows: usize,
    pub evaluations: u64,
    pub gradient_evaluations: u64,
    pub failed_evaluations: u64,
    pub last_failure: Option<String>,
    pub wall_s: f64,
    pub wall_truth_s: f64,
    pub starts: Vec<RunResult>,
    pub polish: Option<RunResult>,
}

/// Run the fit the spec asks for on prepared data.
pub fn run_fit(spec: &FitSpec, prep: &Prepared, progress: &dyn Fn(&str)) -> Result<FitReport> {
    let t0 = Instant::now();
    let fwd = &prep.forward;
    let data = data_fn(&prep.data);
    let vac = data_fn(&prep.vacuum);
    progress("floor: the vacuum model against the vacuum truth");
    let floor = fwd.residuals::<f64>(None, &vac)?.rms();
    let signal = fwd.residuals::<f64>(None, &data)?.rms();
    let obj = Objective::new(
        fwd,
        &data as &DataFn<'_>,
        spec.fit.kappa_bounds,
        spec.fit.p_bounds,
    );
    let starts: Vec<[f64; 2]> = spec
        .fit
        .starts
        .iter()
        .filter(|s| {
            s[0] >= spec.fit.kappa_bounds[0]
                && s[0] <= spec.fit.kappa_bounds[1]
                && s[1] >= spec.fit.p_bounds[0]
                && s[1] <= spec.fit.p_bounds[1]
        })
        .map(|s| PowerLaw::theta(s[0], s[1]))
        .collect();
    // method "a+b+...": `a` from every start (in parallel), each later one from the best so far
    let mut stages = spec.fit.method.split('+');
    let first = stages.next().unwrap_or("lm");
    progress(&format!("{first} from {} starts", starts.len()));
    let mut runs = Vec::new();
    for r in starts
        .par_iter()
        .map(|s| run_method(&obj, first, *s, spec))
        .collect::<Vec<_>>()
    {
        runs.push(r?);
    }
    let mut best = runs
        .iter()
        .min_by(|a, b| a.rms_rad.total_cmp(&b.rms_rad))
        .cloned();
    let mut polish = None;
    for stage in stages {
        let b = best.clone().ok_or_else(|| Error::msg("no optimiser ran"))?;
        progress(&format!("{stage} from the best start"));
        let r = run_method(&obj, stage, PowerLaw::theta(b.kappa, b.p), spec)?;
        if r.rms_rad <= b.rms_rad {
            best = Some(r.clone());
        }
        polish = Some(r);
    }
    let best = best.ok_or_else(|| Error::msg("no optimiser ran"))?;
    let residual = best.rms_rad;
    let ratio = residual / floor;
    let [pl, ph] = spec.audit.p_physical;
    let kb = spec.fit.kappa_bounds;
    let mut unphysical = Vec::new();
    if !(best.p >= pl && best.p <= ph) {
        unphysical.push(format!(
            "p = {:.3} outside the physical range [{pl}, {ph}]",
            best.p
        ));
    }
    if best.kappa >= kb[1] / 1.0001 {
        unphysical.push(format!("kappa = {:.3e} at the upper bound", best.kappa));
    }
    let physical = unphysical.is_empty();
    let mut reasons = Vec::new();
    let verdict = if signal <= spec.audit.null_ratio * floor {
        reasons.push(format!(
            "the vacuum model already fits the data to {signal:.3e} rad, within {} x its own floor {floor:.3e} rad: no significant drag",
            spec.audit.null_ratio
        ));
        "null"
    } else {
        if !physical {
            reasons.push(format!("unphysical parameters: {}", unphysical.join(", ")));
        }
        if ratio > spec.audit.ratio_max {
            reasons.push(format!("residual {residual:.3e} rad is {ratio:.1} x the forward-model floor {floor:.3e} rad (limit {})", spec.audit.ratio_max));
        }
        if reasons.is_empty() {
            reasons.push(format!(
                "physical parameters and a residual {ratio:.2} x the floor"
            ));
            "in-class"
        } else {
            "out-of-class"
        }
    };
    let (kerr, perr) = match prep.injection {
        Some(inj) if inj.kappa > 0.0 => (
            Some(best.kappa / inj.kappa - 1.0),
            Some(best.p / inj.p - 1.0),
        ),
        _ => (None, None),
    };
    let last_failure = obj.last_failure.lock().unwrap().clone();
    let windows = fwd
        .residuals::<f64>(Some(&PowerLaw::theta(best.kappa, best.p)), &data)
        .map(|r| r.r.len())
        .unwrap_or(0);
    Ok(FitReport {
        spec: spec.name.clone(),
        data_source: prep.data.source.clone(),
        arm: if matches!(fwd.entry, Entry::Direct { .. }) {
            "dop853".into()
        } else {
            spec.model.arm.clone()
        },
        window: spec.model.window.clone(),
        entry: fwd.entry.name().into(),
        rate: spec.model.rate.clone(),
        method: spec.fit.method.clone(),
        kappa: best.kappa,
        p: best.p,
        residual_rms_rad: residual,
        floor_rms_rad: floor,
        signal_rms_rad: signal,
        ratio,
        physical,
        verdict: verdict.into(),
        reasons,
        injection: prep.injection,
        kappa_rel_err: kerr,
        p_rel_err: perr,
        windows,
        evaluations: obj.evals.load(Ordering::Relaxed),
        gradient_evaluations: obj.grad_evals.load(Ordering::Relaxed),
        failed_evaluations: obj.failures.load(Ordering::Relaxed),
        last_failure,
        wall_s: t0.elapsed().as_secs_f64(),
        wall_truth_s: prep.wall_truth_s,
        starts: runs,
        polish,
    })
}

fn run_method(
    obj: &Objective,
    method: &str,
    theta0: [f64; 2],
    spec: &FitSpec,
) -> Result<RunResult> {
    match method {
        "nelder-mead" => fit::nelder_mead(obj, theta0, spec.fit.nm_iters),
        "lbfgs" => fit::lbfgs(obj, theta0, spec.fit.lbfgs_iters),
        "lm" => fit::levenberg_marquardt(obj, theta0, spec.fit.lm_iters),
        other => Err(Error::msg(format!("unknown fit method {other:?}"))),
    }
}

/// RMS residual over a (kappa, p) grid: `rms[ip][ik]`.
#[derive(Clone, Debug, Serialize)]
pub struct Landscape {
    pub kappa: Vec<f64>,
    pub p: Vec<f64>,
    pub rms: Vec<Vec<f64>>,
}

impl Landscape {
    /// CSV with header `kappa,p,rms_rad`.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("kappa,p,rms_rad\n");
        for (ip, p) in self.p.iter().enumerate() {
            for (ik, k) in self.kappa.iter().enumerate() {
                s.push_str(&format!("{k:e},{p},{:e}\n", self.rms[ip][ik]));
            }
        }
        s
    }
    /// The grid minimum `(kappa, p, rms)`.
    pub fn minimum(&self) -> (f64, f64, f64) {
        let mut best = (f64::NAN, f64::NAN, f64::INFINITY);
        for (ip, p) in self.p.iter().enumerate() {
            for (ik, k) in self.kappa.iter().enumerate() {
                if self.rms[ip][ik] < best.2 {
                    best = (*k, *p, self.rms[ip][ik]);
                }
            }
        }
        best
    }
}

/// Evaluate the residual landscape in parallel (rows of p in order: deterministic).
pub fn landscape(
    fwd: &Forward,
    data: &PhaseHistory,
    kappa: [f64; 2],
    p: [f64; 2],
    grid: [usize; 2],
    tick: &(dyn Fn() + Sync),
) -> Landscape {
    let [nk, np] = grid;
    let ks: Vec<f64> = (0..nk)
        .map(|i| {
            (kappa[0].ln() + (kappa[1].ln() - kappa[0].ln()) * i as f64 / (nk - 1) as f64).exp()
        })
        .collect();
    let ps: Vec<f64> = (0..np)
        .map(|i| p[0] + (p[1] - p[0]) * i as f64 / (np - 1) as f64)
        .collect();
    let d = data_fn(data);
    let cells: Vec<(usize, usize)> = (0..np)
        .flat_map(|ip| (0..nk).map(move |ik| (ip, ik)))
        .collect();
    let vals: Vec<f64> = cells
        .par_iter()
        .map(|&(ip, ik)| {
            let r = fwd
                .residuals::<f64>(Some(&PowerLaw::theta(ks[ik], ps[ip])), &d)
                .map(|r| r.rms())
                .unwrap_or(f64::NAN);
            tick();
            r
        })
        .collect();
    let rms = (0..np)
        .map(|ip| vals[ip * nk..(ip + 1) * nk].to_vec())
        .collect();
    Landscape {
        kappa: ks,
        p: ps,
        rms,
    }
}
