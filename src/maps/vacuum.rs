//! The vacuum arm of a forward model: any map of the bench that can be chained with dual
//! numbers (J2, J1) or, for derivative-free fits, in `f64` only (J2K).

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::j1::Taylor;
use crate::maps::j2::J2;
use crate::maps::j2k::J2k;
use crate::maps::WindowMap;
use crate::physics::real::{lift, val, vals, Real};
use crate::physics::system::{Drag, ForceLaw, System};
use std::sync::Arc;

/// A forward model's vacuum map.
#[derive(Clone, Debug)]
pub enum VacuumArm {
    J2(J2<f64>),
    J1(Taylor<f64>),
    /// Trained on the vacuum; f64 only (no AD), shift entries only.
    J2k(Arc<J2k>),
}

/// The arm over scalar `T`, ready to chain.
pub enum Lifted<T: Real> {
    J2(J2<T>),
    J1(Taylor<T>),
    J2k(Arc<J2k>),
}

impl VacuumArm {
    /// Build from a bench arm id (`j2-...`, `j1-taylor<p>[+proj]`, `j2k-...`) for `law` on
    /// the window `rule` (J2K trains, or loads its cache, for a fixed window).
    pub fn from_id(id: &str, sys: &System, law: ForceLaw<f64>, rule: &WindowRule) -> Result<Self> {
        if id.starts_with("j2-") {
            Ok(VacuumArm::J2(J2::from_id(id, law)?))
        } else if id.starts_with("j1-taylor") {
            Ok(VacuumArm::J1(crate::maps::j1::from_id(id, &law)?))
        } else if id.starts_with("j2k-") {
            Ok(VacuumArm::J2k(Arc::new(crate::maps::j2k::from_id(
                id, sys, &law, rule,
            )?)))
        } else {
            Err(Error::domain(
                "model.arm",
                id,
                "forward models are J2 (j2-...), J1 (j1-taylor<p>[+proj]) or J2K (j2k-...) arms",
            ))
        }
    }

    /// The known vacuum force law of the arm.
    pub fn law(&self) -> ForceLaw<f64> {
        match self {
            VacuumArm::J2(m) => m.law,
            VacuumArm::J1(m) => m.law,
            VacuumArm::J2k(m) => m.law,
        }
    }

    /// Whether the arm chains with dual numbers (exact derivatives for the fit).
    pub fn differentiable(&self) -> bool {
        !matches!(self, VacuumArm::J2k(_))
    }

    /// The arm over `T`, with an optional trial drag inside its force law (the generator
    /// entry; not for J2K, whose dictionary knows only the vacuum).
    pub fn lift<T: Real>(&self, drag: Option<Drag<T>>) -> Result<Lifted<T>> {
        match self {
            VacuumArm::J2(m) => {
                let mut a: J2<T> = m.lift();
                a.law.drag = drag.or(a.law.drag);
                Ok(Lifted::J2(a))
            }
            VacuumArm::J1(m) => {
                let mut law: ForceLaw<T> = m.law.lift();
                law.drag = drag.or(law.drag);
                Ok(Lifted::J1(Taylor::new(law, m.order, m.proj)))
            }
            VacuumArm::J2k(m) => {
                if drag.is_some() {
                    return Err(Error::msg("J2K's dictionary is trained on the vacuum: the trial rate enters by the shift (entry = \"shift\")"));
                }
                if T::NDERIV > 0 {
                    return Err(Error::msg(
                        "J2K has no AD derivatives: fit it with nelder-mead",
                    ));
                }
                Ok(Lifted::J2k(m.clone()))
            }
        }
    }
}

impl<T: Real> WindowMap<T> for Lifted<T> {
    fn id(&self) -> String {
        match self {
            Lifted::J2(m) => m.id(),
            Lifted::J1(m) => m.id(),
            Lifted::J2k(m) => m.id(),
        }
    }
    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        match self {
            Lifted::J2(m) => m.step(z, h),
            Lifted::J1(m) => m.step(z, h),
            // only built for NDERIV = 0, i.e. T = f64: the conversions are the identity
            Lifted::J2k(m) => Ok(lift(&m.step(&vals(z), val(h))?)),
        }
    }
}
