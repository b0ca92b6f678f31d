//! The arm registry: one switch from a bench id (`arm@window`) to a runnable arm.
//!
//! Window maps (every J2 variant, RK4, Slim4, J1, J2K) chain on a window rule; RK45 and the
//! DOP853 floor are adaptive and scored on their own accepted-step grids.

use crate::chain::WindowRule;
use crate::error::{Error, Result};
use crate::integrators::{rk4::Rk4, slim4::Slim4};
use crate::maps::j1::Taylor;
use crate::maps::j2::J2;
use crate::maps::j2k::{J2k, J2kConfig, TargetArc};
use crate::maps::WindowMap;
use crate::system::{ForceLaw, System};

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
                a if a.starts_with("j1-taylor") => Box::new(taylor(a, law)?),
                a if a.starts_with("j2k-") => Box::new(j2k(a, sys, law, &rule)?),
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

/// `j1-taylor<p>[+proj]`.
pub fn taylor(id: &str, law: &ForceLaw<f64>) -> Result<Taylor> {
    let (base, proj) = match id.strip_suffix("+proj") {
        Some(b) => (b, true),
        None => (id, false),
    };
    let order = base
        .strip_prefix("j1-taylor")
        .and_then(|p| p.parse::<usize>().ok())
        .filter(|p| (1..=crate::maps::j1::MAX_ORDER).contains(p))
        .ok_or_else(|| {
            Error::domain(
                "arm",
                id,
                "expected j1-taylor<p> with 1 <= p <= 30, e.g. j1-taylor7+proj",
            )
        })?;
    Ok(Taylor {
        law: *law,
        order,
        proj,
    })
}

/// `j2k-d<d>[+proj|+proj-mid][:seed=N]` and the identity controls; trained (or loaded from
/// the cache) for the fixed window of `rule`.
pub fn j2k(id: &str, sys: &System, law: &ForceLaw<f64>, rule: &WindowRule) -> Result<J2k> {
    let bad = |why: &str| Error::domain("arm", id, why);
    let (id_main, seed) = match id.split_once(":seed=") {
        Some((a, s)) => (
            a,
            Some(
                s.parse::<u64>()
                    .map_err(|_| bad("seed must be a non-negative integer"))?,
            ),
        ),
        None => (id, None),
    };
    let (base, proj, arc) = if let Some(b) = id_main.strip_suffix("+proj-mid") {
        (b, true, TargetArc::Midpoint)
    } else if let Some(b) = id_main.strip_suffix("+proj") {
        (b, true, TargetArc::Taylor7)
    } else {
        (id_main, false, TargetArc::Taylor7)
    };
    let h = match *rule {
        WindowRule::Fixed(h) => h,
        WindowRule::Orbits(_) => return Err(bad("J2K is trained for a fixed window (e.g. @isco)")),
    };
    let mut m = if base == "j2k-identity" {
        J2k::identity(law, proj)
    } else {
        let d = base
            .strip_prefix("j2k-d")
            .and_then(|d| d.parse::<usize>().ok())
            .filter(|d| (1..=20).contains(d))
            .ok_or_else(|| bad("expected j2k-d<d> with 1 <= d <= 20, or j2k-identity"))?;
        let mut cfg = J2kConfig::new(sys, d);
        cfg.h = h;
        cfg.proj = proj;
        if let Some(s) = seed {
            cfg.seed = s;
        }
        J2k::train(sys, law, &cfg)?
    };
    m.arc = arc;
    Ok(m)
}

const J2_IDS: &str =
    "j2-single, j2-exp1, j2-exp, j2-omega2-1, j2-omega2, j2-v0 (each with optional +proj)";
