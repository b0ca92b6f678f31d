//! Physics: the scalar trait, the binary and its forces, the Kepler flow, Galley's doubled phase space, truncated Taylor
//! series, Gauss–Legendre quadrature and the shell projection. Everything here is written
//! once over [`real::Real`] and depends on nothing above it.

pub mod doubled;
pub mod environment;
pub mod kepler;
pub mod lanes;
pub mod projection;
pub mod quadrature;
pub mod real;
pub mod system;
pub mod taylor;
pub mod units;
