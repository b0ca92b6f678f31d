//! The arm registry: every window-map family once, with the parser of its ids.
//!
//! Each family's file implements [`ArmFamily`] (its id prefix, a one-line id help, and the
//! parser); a family that fits can use implements [`FitArm`] too (its known law and its lift
//! to any scalar type). The table itself is one `arm_registry!` line per family in
//! `maps/mod.rs`; from it come [`VacuumArm`](crate::maps::VacuumArm) (the forward models'
//! closed enum), [`Lifted`](crate::maps::Lifted) and [`FAMILIES`],
//! which the bench registry and the fit spec read.

use crate::error::{Error, Result};
use crate::maps::{WindowMap, WindowRule, FAMILIES};
use crate::physics::real::Real;
use crate::physics::system::{Drag, ForceLaw, System};

/// What an id parser may use: the system, the known force law, the window rule.
#[derive(Clone, Copy)]
pub struct ArmContext<'a> {
    pub sys: &'a System,
    pub law: &'a ForceLaw<f64>,
    pub rule: &'a WindowRule,
}

/// A family of window maps that parses its own ids.
pub trait ArmFamily: Sized {
    /// Every id of the family starts with this (`j2-`, `j1-taylor`, `rk4`, ...).
    const PREFIX: &'static str;
    /// One line of id help, e.g. `j1-taylor<p>[+proj] (1 <= p <= 30)`.
    const IDS: &'static str;
    /// Build the map of `id` (which starts with [`Self::PREFIX`]).
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self>;
}

/// What a fit family takes, known from its id before the arm is built (a spec is checked
/// before J2K trains its dictionary).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FitCapabilities {
    /// Chains with dual numbers: exact derivatives (LM, L-BFGS, gradient descent, the
    /// likelihood mode).
    pub differentiable: bool,
    /// Takes the trial rate inside its force law (`entry = "generator"`); otherwise only by
    /// the shift.
    pub generator_entry: bool,
}

/// A family that forward models can chain: its known vacuum law and its lift to scalar `T`.
pub trait FitArm: ArmFamily + Clone + std::fmt::Debug {
    /// The map over `T`.
    type Lifted<T: Real>: WindowMap<T>;
    /// What the family takes in a fit (default: exact derivatives and either entry).
    const CAPABILITIES: FitCapabilities = FitCapabilities {
        differentiable: true,
        generator_entry: true,
    };
    /// The known vacuum force law of the arm.
    fn law(&self) -> ForceLaw<f64>;
    /// Whether it chains with dual numbers (exact derivatives for the fit).
    fn differentiable(&self) -> bool {
        Self::CAPABILITIES.differentiable
    }
    /// The map over `T`, with an optional trial drag inside its force law (the generator
    /// entry).
    fn lift<T: Real>(&self, drag: Option<Drag<T>>) -> Result<Self::Lifted<T>> {
        self.lift_with(drag, None)
    }
    /// [`FitArm::lift`] with the radiation-reaction coupling `eps` replaced (a fitted vacuum
    /// parameter, SPEC 6; `None`: the arm's own).
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<Self::Lifted<T>>;
}

/// One row of the registry.
pub struct Family {
    pub prefix: &'static str,
    pub ids: &'static str,
    /// Usable as a forward model's arm (a [`FitArm`]): what it takes there.
    pub fit: Option<FitCapabilities>,
    /// Build a bench row's map.
    pub build: fn(&str, &ArmContext<'_>) -> Result<Box<dyn WindowMap<f64>>>,
}

/// The family that claims `id` (by its prefix), if any. An arm id never holds `@` (that
/// is a bench id's window): such an id is claimed by no family.
pub fn family(id: &str) -> Option<&'static Family> {
    if id.contains('@') {
        return None;
    }
    FAMILIES.iter().find(|f| id.starts_with(f.prefix))
}

/// Whether `id` names a family that forward models can use (parsing it may still fail).
/// An id with `@` is none (see [`check_arm_id`]).
pub fn is_fit_id(id: &str) -> bool {
    family(id).is_some_and(|f| f.fit.is_some())
}

/// What the fit family claiming `id` takes, if a fit family claims it (parsing the id may
/// still fail): the spec's checks of entry, optimiser and likelihood mode read this.
pub fn fit_capabilities(id: &str) -> Option<FitCapabilities> {
    family(id).and_then(|f| f.fit)
}

/// The first check of an arm id as a field `name` holds it: no `@` (a bench id's window;
/// a fit's window is its own field) and not empty.
pub fn check_arm_id(name: &str, id: &str) -> Result<()> {
    if id.is_empty() {
        return Err(Error::domain(
            name,
            "\"\"",
            "an arm id is needed, e.g. j2-exp",
        ));
    }
    if let Some((arm, w)) = id.split_once('@') {
        return Err(Error::domain(
            name,
            format!("{id:?}"),
            &format!(
                "an arm id has no '@window' (here {w:?}): write the arm alone ({arm:?}) and the window in its own field"
            ),
        ));
    }
    Ok(())
}

/// The families' id help, comma-separated (`fit_only`: only those fits can use).
pub fn known_ids(fit_only: bool) -> String {
    FAMILIES
        .iter()
        .filter(|f| f.fit.is_some() || !fit_only)
        .map(|f| f.ids)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The error for an id no family claims.
pub fn unknown(name: &str, id: &str, fit_only: bool) -> Error {
    Error::domain(
        name,
        id,
        &format!("unknown arm; known: {}", known_ids(fit_only)),
    )
}

/// The registry table: `fit { Variant(Type), ... } bench { Type, ... }`. Each type
/// implements [`ArmFamily`]; fit types implement [`FitArm`] as well, and each becomes a
/// variant of `VacuumArm` and `Lifted`. Bench-only types must implement `WindowMap<f64>`.
macro_rules! arm_registry {
    (fit { $($v:ident($ty:ty)),* $(,)? } bench { $($bty:ty),* $(,)? }) => {
        /// Every arm family, in the order ids are matched.
        pub const FAMILIES: &[$crate::maps::registry::Family] = &[
            $($crate::maps::registry::Family {
                prefix: <$ty as $crate::maps::registry::ArmFamily>::PREFIX,
                ids: <$ty as $crate::maps::registry::ArmFamily>::IDS,
                fit: Some(<$ty as $crate::maps::registry::FitArm>::CAPABILITIES),
                build: |id, cx| {
                    Ok(Box::new(<$ty as $crate::maps::registry::ArmFamily>::parse_id(id, cx)?))
                },
            },)*
            $($crate::maps::registry::Family {
                prefix: <$bty as $crate::maps::registry::ArmFamily>::PREFIX,
                ids: <$bty as $crate::maps::registry::ArmFamily>::IDS,
                fit: None,
                build: |id, cx| {
                    Ok(Box::new(<$bty as $crate::maps::registry::ArmFamily>::parse_id(id, cx)?))
                },
            },)*
        ];

        /// A forward model's vacuum map: one variant per fit family of the registry.
        #[derive(Clone, Debug)]
        pub enum VacuumArm {
            $($v($ty),)*
        }

        /// The arm over scalar `T`, ready to chain.
        pub enum Lifted<T: $crate::physics::real::Real> {
            $($v(<$ty as $crate::maps::registry::FitArm>::Lifted<T>),)*
        }

        impl VacuumArm {
            /// Build from an arm id for `law` on the window `rule` (J2K trains, or loads its
            /// cache, for a fixed window).
            pub fn from_id(
                id: &str,
                sys: &$crate::physics::system::System,
                law: $crate::physics::system::ForceLaw<f64>,
                rule: &$crate::maps::WindowRule,
            ) -> $crate::error::Result<Self> {
                $crate::maps::registry::check_arm_id("model.arm", id)?;
                let cx = $crate::maps::registry::ArmContext { sys, law: &law, rule };
                $(if id.starts_with(<$ty as $crate::maps::registry::ArmFamily>::PREFIX) {
                    return Ok(VacuumArm::$v(
                        <$ty as $crate::maps::registry::ArmFamily>::parse_id(id, &cx)?,
                    ));
                })*
                Err($crate::maps::registry::unknown("model.arm", id, true))
            }

            /// The arm's id (as its map writes it).
            pub fn id(&self) -> String {
                match self {
                    $(VacuumArm::$v(m) => $crate::maps::WindowMap::<f64>::id(m),)*
                }
            }

            /// The known vacuum force law of the arm.
            pub fn law(&self) -> $crate::physics::system::ForceLaw<f64> {
                match self {
                    $(VacuumArm::$v(m) => $crate::maps::registry::FitArm::law(m),)*
                }
            }

            /// Whether the arm chains with dual numbers (exact derivatives for the fit).
            pub fn differentiable(&self) -> bool {
                match self {
                    $(VacuumArm::$v(m) => $crate::maps::registry::FitArm::differentiable(m),)*
                }
            }

            /// The arm over `T`, with an optional trial drag inside its force law.
            pub fn lift<T: $crate::physics::real::Real>(
                &self,
                drag: Option<$crate::physics::system::Drag<T>>,
            ) -> $crate::error::Result<Lifted<T>> {
                self.lift_with(drag, None)
            }

            /// [`VacuumArm::lift`] with the coupling eps replaced (a fitted vacuum parameter).
            pub fn lift_with<T: $crate::physics::real::Real>(
                &self,
                drag: Option<$crate::physics::system::Drag<T>>,
                eps: Option<T>,
            ) -> $crate::error::Result<Lifted<T>> {
                match self {
                    $(VacuumArm::$v(m) => {
                        Ok(Lifted::$v($crate::maps::registry::FitArm::lift_with(m, drag, eps)?))
                    })*
                }
            }
        }

        impl<T: $crate::physics::real::Real> $crate::maps::WindowMap<T> for Lifted<T> {
            fn id(&self) -> String {
                match self {
                    $(Lifted::$v(m) => m.id(),)*
                }
            }
            fn step(&self, z: &[T; 4], h: T) -> $crate::error::Result<[T; 4]> {
                match self {
                    $(Lifted::$v(m) => m.step(z, h),)*
                }
            }
        }
    };
}
pub(crate) use arm_registry;
