//! The arm registry: one switch from a bench id (`arm@window`) to a runnable arm.
//!
//! Window maps (every J2 variant, RK4, Slim4, J1, J2K) chain on a window rule; RK45 and the
//! DOP853 floor are adaptive and scored on their own accepted-step grids.

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::j1;
use crate::maps::j2::J2;
use crate::maps::j2k;
use crate::maps::WindowMap;
use crate::maps::{rk4::Rk4, slim4::Slim4};
use crate::physics::system::{ForceLaw, System};

/// A runnable bench row.
pub enum Arm {
    /// A window map and its window rule.
    Map {
        map: Box<dyn WindowMap<f64>>,
        rule: WindowRule,
    },
    /// Adaptive Dormand–Prince 5(4) at a relative tolerance.
    Rk45 { rtol: f64 },
    /// DOP853 at `rtol` on its own step grid (the truth's own floor).
    Dop853 { rtol: f64 },
}

/// A parsed bench id.
pub struct ArmSpec {
    pub arm: String,
    pub window: String,
    pub built: Arm,
}

/// The default bench: every arm of the paper's Table 1 that this build has, with the ladders.
pub const DEFAULT_BENCH: &[&str] = &[
    "rk4@isco",
    "slim4@isco",
    "rk45@1e-12",
    "dop853-floor@1e-13",
    "j2-single@isco",
    "j2-exp1@isco",
    "j2-exp@isco",
    "j2-single+proj@isco",
    "j2-v0+proj@isco",
    "j2-exp1@0.25orbit",
    "j2-exp1@0.5orbit",
    "j2-exp1@orbit",
    "j2-exp1@2orbit",
    "j2-exp1@4orbit",
    "j2-exp@0.5orbit",
    "j2-exp@orbit",
    "j2-exp@2orbit",
    "j2-exp@4orbit",
    "j2-omega2-1@orbit",
    "j2-omega2-1@2orbit",
    "j2-omega2-1@4orbit",
    "j2-omega2@orbit",
    "j2-omega2@2orbit",
    "j2-omega2@4orbit",
    "j1-taylor5@isco",
    "j1-taylor5+proj@isco",
    "j1-taylor7@isco",
    "j1-taylor7+proj@isco",
    "j2k-identity@isco",
    "j2k-identity+proj@isco",
    "j2k-identity+proj-mid@isco",
    "j2k-d2@isco",
    "j2k-d2+proj@isco",
    "j2k-d4@isco",
    "j2k-d4+proj@isco",
    "j2k-d6@isco",
    "j2k-d6+proj@isco",
    "j2k-d8@isco",
    "j2k-d8+proj@isco",
    "j2k-d10@isco",
    "j2k-d10+proj@isco",
];

/// Build the arm of a bench id `arm[@window]` for the force law `law` (the window defaults
/// to `isco`; for `rk45` and `dop853-floor` the part after `@` is the tolerance).
pub fn parse(id: &str, sys: &System, law: &ForceLaw<f64>) -> Result<ArmSpec> {
    let (arm, window) = match id.split_once('@') {
        Some((a, w)) => (a.to_string(), w.to_string()),
        None => (id.to_string(), String::new()),
    };
    let tol = |w: &str, default: f64| -> Result<f64> {
        if w.is_empty() {
            return Ok(default);
        }
        match w.parse::<f64>() {
            Ok(v) if v > 0.0 && v < 1e-2 => Ok(v),
            _ => Err(Error::domain(
                "tolerance",
                w,
                "expected a number in (0, 1e-2), e.g. rk45@1e-12",
            )),
        }
    };
    let built = match arm.as_str() {
        "rk45" => Arm::Rk45 {
            rtol: tol(&window, 1e-12)?,
        },
        "dop853-floor" => Arm::Dop853 {
            rtol: tol(&window, 1e-13)?,
        },
        _ => {
            let w = if window.is_empty() {
                "isco"
            } else {
                window.as_str()
            };
            let rule = WindowRule::parse(w, sys)?;
            let map: Box<dyn WindowMap<f64>> = match arm.as_str() {
                "rk4" => Box::new(Rk4 { law: *law }),
                "slim4" => Box::new(Slim4 { law: *law }),
                a if a.starts_with("j2-") => Box::new(J2::from_id(a, *law)?),
                a if a.starts_with("j1-taylor") => Box::new(j1::from_id(a, law)?),
                a if a.starts_with("j2k-") => Box::new(j2k::from_id(a, sys, law, &rule)?),
                a => {
                    return Err(Error::domain(
                        "arm",
                        a,
                        &format!(
                        "unknown arm; known: rk4, slim4, rk45, dop853-floor, {J2_IDS}, {OTHER_IDS}"
                    ),
                    ))
                }
            };
            Arm::Map { map, rule }
        }
    };
    let window = match &built {
        Arm::Map { rule, .. } => rule.label(sys),
        Arm::Rk45 { rtol } | Arm::Dop853 { rtol } => format!("rtol {rtol:e}"),
    };
    Ok(ArmSpec { arm, window, built })
}

const OTHER_IDS: &str =
    "j1-taylor<p>[+proj], j2k-d<d>[+proj|+proj-mid][:seed=N], j2k-identity[+proj|+proj-mid]";

const J2_IDS: &str =
    "j2-single, j2-exp1, j2-exp, j2-omega2-1, j2-omega2, j2-v0 (each with optional +proj)";
