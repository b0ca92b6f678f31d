//! The arm registry: one switch from a bench id (`arm@window`) to a runnable arm.
//!
//! Window maps (every family of the maps registry: J2, J1, J2K, RK4, Slim4) chain on a
//! window rule; RK45 and the DOP853 floor are adaptive and scored on their own accepted-step
//! grids, so they are parsed here.
//!
//! [`BENCH_FAMILIES`] groups the arms as the frontier reports and draws them (one place: a
//! frontier point's `family`, the figure's markers and legend all read it).

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::registry::{self, ArmContext};
use crate::maps::WindowMap;
use crate::physics::system::{ForceLaw, System};

/// The `arm` of the DOP853 line's points (the direct solve at a tolerance).
pub const DOP853_ARM: &str = "dop853";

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
    // the shell projection on orbit-long windows: the own arc's flux targets (off by 2e-6
    // relative per orbit) against the Picard arc's (issue 16, examples/projection_study.rs)
    "j2-exp+proj@orbit",
    "j2-omega2+proj@orbit",
    "j2-exp:arc=picard+proj@orbit",
    "j2-omega2:arc=picard+proj@orbit",
    "j2-omega2:arc=picard2+proj@orbit",
    "j2-omega2:arc=picard2,per-orbit=8+proj@orbit",
    "j2-omega2:arc=picard+proj@0.5orbit",
    "j2-omega2:arc=picard,per-orbit=8+proj@0.25orbit",
    // the J2 maps with a correction fitted in ln a (issue 31.3, maps/j2c.rs)
    "j2c:base=v0@orbit",
    "j2c@2orbit",
    "j2c@orbit",
    "j2c@0.5orbit",
    "j2c:base=exp@orbit",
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

/// The seeds a learned bench id without `seed=` runs (the shipped weight files).
pub const LEARNED_SEEDS: [u64; 3] = [1, 2, 3];

/// The learned rows of the default bench (each runs seeds 1, 2, 3 beside its network-off
/// row; SPEC 4's SINFONIA rows, on the paper's bases and on ours).
pub const LEARNED_BENCH: &[&str] = &[
    "nn-j0@isco",
    "nn-j0-ip@isco",
    "nn-j1-rem:obj=ode@isco",
    "nn-j1-rem:obj=ode+proj@isco",
    "nn-j1-rem:obj=distill@isco",
    "nn-j1-rem:obj=distill+proj@isco",
    "nn-j1-rem:obj=ode,h=isco+proj@isco",
    "nn-j1-rem:obj=distill,h=isco+proj@isco",
    "nn-j2k-adam@isco",
    "nn-j2k-adam+proj@isco",
    "nn-j2k-adam:init=ls@isco",
    "nn-j2k-adam:init=ls+proj@isco",
    "nn-j2k-mlp@isco",
    "nn-j2k-mlp+proj@isco",
    "nn-j2@isco",
    "nn-j2+proj@isco",
    "nn-j2:secular@isco",
    "nn-j2:secular+proj@isco",
    "nn-j2-res@isco",
    "nn-j2-res+lzproj@isco",
    "nn-j2-res+proj@isco",
    "nn-j2-res:base=exp@isco",
    "nn-j2-res:base=exp+lzproj@isco",
    "nn-j2-res:base=exp+proj@isco",
    "nn-j2-res:base=exp1@orbit",
    "nn-j2-res:base=exp1,secular@orbit",
    "nn-j2-res:base=omega2-1@orbit",
    "nn-j2-res:base=omega2-1,secular@orbit",
    "nn-j2-res:base=exp@orbit",
    "nn-j2-res:base=exp,secular@orbit",
    "nn-j2-res:base=omega2@orbit",
    "nn-j2-res:base=omega2,secular@orbit",
    "nn-j2-ladder@isco",
    "nn-j2-ladder@0.25orbit",
    "nn-j2-ladder@0.5orbit",
    "nn-j2-ladder@orbit",
    "nn-j2-ladder@2orbit",
    "nn-j2-ladder@4orbit",
    "nn-j2-ladder:base=exp@isco",
    "nn-j2-ladder:base=exp@0.25orbit",
    "nn-j2-ladder:base=exp@0.5orbit",
    "nn-j2-ladder:base=exp@orbit",
    "nn-j2-ladder:base=exp@2orbit",
    "nn-j2-ladder:base=exp@4orbit",
    "nn-j2-ladder:secular@isco",
    "nn-j2-ladder:secular@0.25orbit",
    "nn-j2-ladder:secular@0.5orbit",
    "nn-j2-ladder:secular@orbit",
    "nn-j2-ladder:secular@2orbit",
    "nn-j2-ladder:secular@4orbit",
    "nn-j2-ladder:base=exp,secular@isco",
    "nn-j2-ladder:base=exp,secular@0.25orbit",
    "nn-j2-ladder:base=exp,secular@0.5orbit",
    "nn-j2-ladder:base=exp,secular@orbit",
    "nn-j2-ladder:base=exp,secular@2orbit",
    "nn-j2-ladder:base=exp,secular@4orbit",
];

/// Build the arm of a bench id `arm@window` for the force law `law`. A window map needs its
/// window (`j2-exp@isco`); for `rk45` and `dop853-floor` the part after `@` is the tolerance,
/// which may be left out with its `@` (`rk45`: 1e-12, `dop853-floor`: 1e-13). An empty part
/// on either side of `@` is an error naming the id.
pub fn parse(id: &str, sys: &System, law: &ForceLaw<f64>) -> Result<ArmSpec> {
    let adaptive = |a: &str| a == "rk45" || a == "dop853-floor";
    let (arm, window) = match id.split_once('@') {
        Some((a, _)) if a.is_empty() => {
            return Err(Error::domain(
                "bench id",
                format!("{id:?}"),
                "no arm before '@' (ids are arm@window, e.g. j2-exp@isco)",
            ))
        }
        Some((a, w)) if w.is_empty() => {
            let what = if adaptive(a) {
                format!("a tolerance (e.g. {a}@1e-12), or no '@' for the default")
            } else {
                format!("a window (e.g. {a}@isco or {a}@orbit)")
            };
            return Err(Error::domain(
                "bench id",
                format!("{id:?}"),
                &format!("nothing after '@': expected {what}"),
            ));
        }
        Some((a, w)) => (a.to_string(), w.to_string()),
        None if adaptive(id) => (id.to_string(), String::new()),
        None if registry::family(id).is_some() => {
            return Err(Error::domain(
                "bench id",
                format!("{id:?}"),
                &format!(
                "a window map needs its window: ids are arm@window, e.g. {id}@isco or {id}@orbit"
            ),
            ))
        }
        None => {
            return Err(Error::domain(
                "arm",
                id,
                &format!(
                    "unknown arm; known: {}, {ADAPTIVE_IDS}",
                    registry::known_ids(false)
                ),
            ))
        }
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
            let rule = WindowRule::parse(&window, sys)?;
            let cx = ArmContext {
                sys,
                law,
                rule: &rule,
            };
            let map = match registry::family(&arm) {
                Some(f) => (f.build)(&arm, &cx)?,
                None => {
                    return Err(Error::domain(
                        "arm",
                        &arm,
                        &format!(
                            "unknown arm; known: {}, {ADAPTIVE_IDS}",
                            registry::known_ids(false)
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

/// The adaptive rows, which are not window maps.
const ADAPTIVE_IDS: &str = "rk45[@rtol], dop853-floor[@rtol]";

/// A family of bench arms as the frontier reports and draws it.
#[derive(Debug)]
pub struct BenchFamily {
    /// The `family` of a frontier point (`j2`, `rk4/slim4`, ...), as its JSON writes it.
    pub name: &'static str,
    /// The family's legend entry on the frontier figure.
    pub legend: &'static str,
    /// Drawn as one connected line through its points, labelled by tolerance (the DOP853
    /// line), not as markers.
    pub line: bool,
    /// Whether the family claims an arm (the part of a bench id before `@`).
    claims: fn(&str) -> bool,
}

impl BenchFamily {
    /// Whether the family claims `arm`.
    pub fn claims(&self, arm: &str) -> bool {
        (self.claims)(arm)
    }
}

/// The bench families, in the frontier legend's order. The named families' claims are
/// disjoint; the last, `other`, claims every arm, and is an arm's family only where no
/// named one claims it.
pub static BENCH_FAMILIES: &[BenchFamily] = &[
    BenchFamily {
        name: "j2",
        legend: "J2 (Magnusian)",
        line: false,
        claims: |a| a.starts_with("j2-"),
    },
    BenchFamily {
        name: "j2c",
        legend: "J2C (J2 + fitted correction in ln a)",
        line: false,
        claims: |a| a.starts_with("j2c"),
    },
    BenchFamily {
        name: "j1",
        legend: "J1 (Taylor)",
        line: false,
        claims: |a| a.starts_with("j1-"),
    },
    BenchFamily {
        name: "j2k",
        legend: "J2K (EDMD)",
        line: false,
        claims: |a| a.starts_with("j2k-"),
    },
    BenchFamily {
        name: "rk4/slim4",
        legend: "RK4 / Slim4 (fixed step)",
        line: false,
        claims: |a| (a.starts_with("rk4") && a != "rk45") || a.starts_with("slim4"),
    },
    BenchFamily {
        name: "rk45",
        legend: "RK45 (adaptive)",
        line: false,
        claims: |a| a == "rk45",
    },
    BenchFamily {
        name: "nn",
        legend: "learned (nn-*)",
        line: false,
        claims: |a| a.starts_with("nn-"),
    },
    BenchFamily {
        name: "dop853",
        legend: "DOP853, labelled by rtol",
        line: true,
        claims: |a| a == DOP853_ARM || a == "dop853-floor",
    },
    BenchFamily {
        name: "other",
        legend: "other",
        line: false,
        claims: |_| true,
    },
];

/// The family that claims `arm` (`other` when no named family does).
pub fn bench_family(arm: &str) -> &'static BenchFamily {
    BENCH_FAMILIES
        .iter()
        .find(|f| f.claims(arm))
        .unwrap_or(&BENCH_FAMILIES[BENCH_FAMILIES.len() - 1])
}

/// The family called `name` (`other` for a name no family has).
pub fn bench_family_named(name: &str) -> &'static BenchFamily {
    BENCH_FAMILIES
        .iter()
        .find(|f| f.name == name)
        .unwrap_or(&BENCH_FAMILIES[BENCH_FAMILIES.len() - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_arm_has_one_family() {
        for (a, f) in [
            ("j2-exp1", "j2"),
            ("j2-single+proj", "j2"),
            ("j2k-d8+proj", "j2k"),
            ("j1-taylor7", "j1"),
            ("rk4", "rk4/slim4"),
            ("slim4", "rk4/slim4"),
            ("rk45", "rk45"),
            ("dop853", "dop853"),
            ("dop853-floor", "dop853"),
            ("nn-j2-res:base=exp", "nn"),
            ("nn-j0:off", "nn"),
            ("x", "other"),
        ] {
            assert_eq!(bench_family(a).name, f, "{a}");
        }
        // every arm of the default and learned benches has a named family, and exactly one
        let named = &BENCH_FAMILIES[..BENCH_FAMILIES.len() - 1];
        for id in DEFAULT_BENCH.iter().chain(LEARNED_BENCH) {
            let arm = id.split_once('@').map_or(*id, |(a, _)| a);
            let n = named.iter().filter(|f| f.claims(arm)).count();
            assert_eq!(n, 1, "{arm} is claimed by {n} families");
        }
        assert_eq!(bench_family_named("rk45").legend, "RK45 (adaptive)");
        assert_eq!(bench_family_named("brand-new").name, "other");
        assert_eq!(BENCH_FAMILIES.iter().filter(|f| f.line).count(), 1);
        // the names are what the frontier's JSON and figure match on: distinct
        for (k, a) in BENCH_FAMILIES.iter().enumerate() {
            assert!(
                BENCH_FAMILIES[k + 1..].iter().all(|b| b.name != a.name),
                "{}",
                a.name
            );
        }
    }
}
