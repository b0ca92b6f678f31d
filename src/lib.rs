//! SINFONIA: finite-time flow maps for long inspirals, and the freed secular scalar as an
//! instrument for hidden dissipative forces.
//!
//! The folders are the layers; each module uses only its own layer and those below it
//! (checked by `tests/layers.rs`). Bottom up:
//!
//! 0. `error`, `output` — typed errors; atomic file writes.
//! 1. [`physics`] — the scalar trait, the system and its forces, Kepler flow, Taylor series, quadrature, projection;
//!    [`nn`] — the tanh MLP, Adam and weight files of the learned arms.
//! 2. [`integrators`] — DOP853 (dense output), RK45, and the truth built on DOP853.
//! 3. [`maps`] — the `WindowMap` trait and `WindowRule`, chaining, and one file per arm (J2, J1, J2K, RK4, Slim4).
//! 4. [`bench`] — the arm registry, SPEC 2's scoring, the benchmark table.
//! 5. [`inference`] — in sub-layers: statistics, data, models, solvers, samplers, configuration,
//!    reports, workflows (the instrument, noisy fits, forecasts, posteriors, campaigns).
//! 6. [`cli`] — the commands and the plots.

pub mod error;
#[macro_use]
pub mod output;

pub mod physics;

pub mod nn;

pub mod integrators;

pub mod maps;

pub mod bench;

pub mod inference;

pub mod cli;
