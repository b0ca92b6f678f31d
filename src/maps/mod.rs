//! The arms: every window map of the paper behind one trait.
//!
//! A [`WindowMap`] advances a state by one window of length `h`; together with a
//! [`WindowRule`] it is a benchmark row, a calibration floor and a
//! forward model alike. Maps written over [`Real`] implement `WindowMap<T>` for every scalar,
//! so a fit can differentiate through a whole chain by forward-mode AD.
//!
//! The registry of arm families is the `arm_registry!` table at the
//! end of this file (one line per family; see [`registry`]).

use crate::error::Result;
use crate::physics::real::Real;

pub mod chain;
pub mod registry;

/// One window `z_n -> z_{n+1}` of length `h`.
pub trait WindowMap<T: Real = f64>: Send + Sync {
    /// Short id, e.g. `j2-exp1+proj`.
    fn id(&self) -> String;
    /// Advance `z` by one window of length `h`.
    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]>;
    /// Force evaluations used so far (for adaptive arms); `None` where it does not apply.
    fn nfev(&self) -> Option<u64> {
        None
    }
}

impl<T: Real, M: WindowMap<T> + ?Sized> WindowMap<T> for std::sync::Arc<M> {
    fn id(&self) -> String {
        (**self).id()
    }
    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        (**self).step(z, h)
    }
    fn nfev(&self) -> Option<u64> {
        (**self).nfev()
    }
}

pub mod vacuum;

pub use chain::WindowRule;

// The arm families: one file each, one line each in the table below.
pub mod j1;
pub mod j2;
pub mod j2c;
pub mod j2k;
pub mod nn;
pub mod rk4;
pub mod slim4;

registry::arm_registry! {
    fit {
        J2(j2::J2<f64>),
        J2c(j2c::J2c<f64>),
        J1(j1::Taylor<f64>),
        J2k(std::sync::Arc<j2k::J2k>),
        NnJ0(nn::j0::NnJ0<f64>),
        NnJ1(nn::j1::NnJ1<f64>),
        NnJ2k(nn::j2k::NnJ2k),
        NnJ2(nn::NnJ2),
    }
    bench {
        rk4::Rk4,
        slim4::Slim4,
    }
}
