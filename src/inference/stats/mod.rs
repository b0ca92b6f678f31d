//! Statistics helpers that know nothing of orbits: special functions ([`special`]), seeded
//! streams and normal draws ([`rng`]), PP and Kolmogorov–Smirnov statistics ([`pp`]), and the
//! normal matrix and covariances of least squares ([`linalg`]).

pub mod linalg;
pub mod pp;
pub mod rng;
pub mod special;
