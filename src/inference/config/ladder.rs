//! The auto arm's ladder (issue 30.2) as data: the forward models `model.arm = "auto"` may
//! choose from, each with its measured cost, cheapest first.
//!
//! The shipped ladder is `assets/ladder.toml`, embedded at build time; `sinfonia bench
//! --ladder FILE` regenerates it (every candidate's cost per likelihood and per Jacobian,
//! median of three, its largest phase error against the exact model and its worst shift at
//! the measured spec's injection). The choice (`analysis::auto_arm`) walks the rungs in
//! the order of their measured cost per likelihood (the unit a sampler pays) and reads
//! the costs nowhere else, so a regenerated file changes which rung is tried first, never
//! what a rung's budget says. Nothing here is typed in: a rung's figures are the bench's.
//!
//! A rung is either a window map (`arm` and `window`, as a spec's `model.arm` and
//! `model.window` write them) or the direct model (`direct_rtol`, DOP853 through the whole
//! force law).

use crate::error::{Error, Result};
use crate::inference::model::forward::Forward;
use crate::integrators::dop853::MIN_RTOL;
use crate::maps::registry::{check_arm_id, fit_capabilities};
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

/// The shipped ladder's text (`assets/ladder.toml`).
pub const SHIPPED: &str = include_str!("../../../assets/ladder.toml");

/// The forward model of one rung.
#[derive(Clone, Debug, PartialEq)]
pub enum RungModel {
    /// A window map: the arm id and the window label (`orbit`, `0.5orbit`, `isco`, ...).
    Map { arm: String, window: String },
    /// The direct model at this DOP853 tolerance.
    Direct { rtol: f64 },
}

impl RungModel {
    /// `arm@window` or `dop853@<rtol>` (the bench's ids).
    pub fn id(&self) -> String {
        match self {
            RungModel::Map { arm, window } => format!("{arm}@{window}"),
            RungModel::Direct { rtol } => format!("dop853@{rtol:e}"),
        }
    }

    /// `base` on this rung: its arm and window with the drag inside the generator, or the
    /// direct model at its tolerance.
    pub fn forward(&self, base: &Forward) -> Result<Forward> {
        match self {
            RungModel::Map { arm, window } => base.on_map(arm, window),
            RungModel::Direct { rtol } => Ok(base.on_direct(*rtol)),
        }
    }

    /// Parse a bench id: `arm@window` or `dop853@<rtol>`.
    pub fn parse(id: &str) -> Result<RungModel> {
        let Some((arm, w)) = id.split_once('@') else {
            return Err(Error::domain(
                "ladder rung",
                format!("{id:?}"),
                "expected arm@window (e.g. j2-exp@0.5orbit) or dop853@<rtol> (e.g. dop853@1e-11)",
            ));
        };
        if arm == "dop853" {
            let rtol = w.parse::<f64>().map_err(|_| {
                Error::domain(
                    "ladder rung",
                    format!("{id:?}"),
                    "dop853@<rtol> with rtol a number",
                )
            })?;
            check_rtol(rtol, id)?;
            return Ok(RungModel::Direct { rtol });
        }
        check_map(arm, w, id)?;
        Ok(RungModel::Map {
            arm: arm.to_string(),
            window: w.to_string(),
        })
    }
}

fn check_rtol(rtol: f64, what: &str) -> Result<()> {
    if !(rtol.is_finite() && (MIN_RTOL..1.0).contains(&rtol)) {
        return Err(Error::domain(
            "ladder rung direct_rtol",
            format!("{rtol:e} ({what})"),
            &format!("must lie in [{MIN_RTOL:e}, 1)"),
        ));
    }
    Ok(())
}

fn check_map(arm: &str, window: &str, what: &str) -> Result<()> {
    check_arm_id("ladder rung arm", arm)?;
    match fit_capabilities(arm) {
        Some(c) if c.differentiable && c.generator_entry => {}
        Some(_) => {
            return Err(Error::domain(
                "ladder rung arm",
                format!("{arm:?} ({what})"),
                "a rung's map takes the trial drag inside its generator with exact derivatives (a J2, J1 or learned J2 arm)",
            ))
        }
        None => {
            return Err(Error::domain(
                "ladder rung arm",
                format!("{arm:?} ({what})"),
                "not an arm forward models can use",
            ))
        }
    }
    if window.is_empty() || window == "direct" {
        return Err(Error::domain(
            "ladder rung window",
            format!("{window:?} ({what})"),
            "a window label: orbit, <k>orbit, isco or a number",
        ));
    }
    Ok(())
}

/// One rung as the file writes it.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RungRecord {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direct_rtol: Option<f64>,
    /// One chi^2 over the measured spec's samples, seconds (median of 3).
    pub likelihood_s: f64,
    /// One Jacobian (every free parameter) there, seconds (median of 3).
    pub jacobian_s: f64,
    /// The largest |phase error| against the exact model (DOP853 at rtol 1e-12) at the
    /// measured spec's injection, rad.
    pub largest_phase_error_rad: f64,
    /// The worst linear-response shift (Fisher errors) at the measured spec's noise.
    pub worst_bias_sigma: f64,
}

/// The file: where it was measured, and its rungs.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LadderFile {
    /// The spec, span and samples the figures were measured on.
    pub measured_on: String,
    /// How to regenerate the file.
    pub command: String,
    pub rung: Vec<RungRecord>,
}

/// One rung: its model and its measured figures.
#[derive(Clone, Debug)]
pub struct LadderRung {
    pub model: RungModel,
    pub record: RungRecord,
}

/// The ladder, cheapest rung (by cost per likelihood) first.
#[derive(Clone, Debug)]
pub struct Ladder {
    pub measured_on: String,
    pub rungs: Vec<LadderRung>,
}

impl Ladder {
    /// Parse and check a ladder file's text; `what` names it in errors.
    pub fn parse(text: &str, what: &str) -> Result<Ladder> {
        let f: LadderFile = toml::from_str(text)
            .map_err(|e| Error::msg(format!("{what}: not a ladder file: {e}")))?;
        if f.rung.is_empty() {
            return Err(Error::msg(format!("{what}: the ladder has no [[rung]]")));
        }
        let mut rungs = Vec::with_capacity(f.rung.len());
        for (i, r) in f.rung.iter().enumerate() {
            let at = format!("{what}, rung {}", i + 1);
            let model = match (&r.arm, &r.window, r.direct_rtol) {
                (Some(a), Some(w), None) => {
                    check_map(a, w, &at)?;
                    RungModel::Map {
                        arm: a.clone(),
                        window: w.clone(),
                    }
                }
                (None, None, Some(rtol)) => {
                    check_rtol(rtol, &at)?;
                    RungModel::Direct { rtol }
                }
                _ => {
                    return Err(Error::msg(format!(
                        "{at}: a rung is either arm + window or direct_rtol alone"
                    )))
                }
            };
            for (name, v) in [
                ("likelihood_s", r.likelihood_s),
                ("jacobian_s", r.jacobian_s),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::domain(
                        name,
                        format!("{v} ({at})"),
                        "a measured cost: finite and positive",
                    ));
                }
            }
            for (name, v) in [
                ("largest_phase_error_rad", r.largest_phase_error_rad),
                ("worst_bias_sigma", r.worst_bias_sigma),
            ] {
                if !v.is_finite() {
                    return Err(Error::domain(name, format!("{v} ({at})"), "must be finite"));
                }
            }
            if rungs.iter().any(|o: &LadderRung| o.model == model) {
                return Err(Error::msg(format!("{at}: {} is listed twice", model.id())));
            }
            rungs.push(LadderRung {
                model,
                record: r.clone(),
            });
        }
        // cheapest first; ties keep the file's order (a stable sort)
        rungs.sort_by(|a, b| a.record.likelihood_s.total_cmp(&b.record.likelihood_s));
        Ok(Ladder {
            measured_on: f.measured_on,
            rungs,
        })
    }

    /// The pilot's forward model: the cheapest rung that builds for `base`'s system, and
    /// its index.
    pub fn pilot(&self, base: &Forward) -> Result<(usize, Forward)> {
        let mut why = Vec::new();
        for (i, r) in self.rungs.iter().enumerate() {
            match r.model.forward(base) {
                Ok(f) => return Ok((i, f)),
                Err(e) => why.push(format!("{}: {e}", r.model.id())),
            }
        }
        Err(Error::msg(format!(
            "arm = auto: no rung of the ladder builds for this system ({})",
            why.join("; ")
        )))
    }

    /// The shipped ladder (`assets/ladder.toml`), parsed once.
    pub fn shipped() -> Result<&'static Ladder> {
        static L: OnceLock<std::result::Result<Ladder, String>> = OnceLock::new();
        L.get_or_init(|| {
            Ladder::parse(SHIPPED, "the shipped assets/ladder.toml").map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| Error::msg(e.clone()))
    }

    /// The file's text for `rungs` (in the order given).
    pub fn to_toml(measured_on: &str, command: &str, rungs: &[RungRecord]) -> Result<String> {
        let f = LadderFile {
            measured_on: measured_on.to_string(),
            command: command.to_string(),
            rung: rungs.to_vec(),
        };
        let body = toml::to_string(&f).map_err(|e| Error::msg(format!("the ladder: {e}")))?;
        Ok(format!(
            "# The auto arm's ladder (model.arm = \"auto\", analysis::auto_arm): written by the bench,\n# not by hand. The choice walks the rungs cheapest first by likelihood_s.\n{body}"
        ))
    }
}

impl RungRecord {
    /// The record of `model` with its figures.
    pub fn new(
        model: &RungModel,
        likelihood_s: f64,
        jacobian_s: f64,
        largest_phase_error_rad: f64,
        worst_bias_sigma: f64,
    ) -> RungRecord {
        let (arm, window, direct_rtol) = match model {
            RungModel::Map { arm, window } => (Some(arm.clone()), Some(window.clone()), None),
            RungModel::Direct { rtol } => (None, None, Some(*rtol)),
        };
        RungRecord {
            arm,
            window,
            direct_rtol,
            likelihood_s,
            jacobian_s,
            largest_phase_error_rad,
            worst_bias_sigma,
        }
    }
}
