//! The vacuum arm of a forward model: any fit family of the registry (J2 and J1 chain with
//! dual numbers; J2K, for derivative-free fits, in `f64` only). The enum is generated from
//! the registry table in `maps/mod.rs`.

pub use crate::maps::{Lifted, VacuumArm};
