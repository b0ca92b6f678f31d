//! Classical integrators: the DOP853 truth engine (with dense output), fixed-step RK4 and
//! Slim4 (4th-order slimplectic) as window maps, and adaptive Dormand–Prince 5(4).

pub mod dop853;
pub mod rk4;
pub mod rk45;
pub mod slim4;
