//! Adaptive integrators of the full force law: the DOP853 engine with dense output, adaptive
//! Dormand–Prince 5(4), and the truth built on DOP853. The fixed-step RK4 and Slim4 are
//! window maps and live in the maps layer.

pub mod dop853;
pub mod rk45;
pub mod truth;
