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
//! 4. [`bench`](mod@bench) — the arm registry, SPEC 2's scoring, the benchmark table.
//! 5. [`inference`] — in sub-layers: statistics, data, models, solvers, samplers, configuration,
//!    reports, workflows (the instrument, noisy fits, forecasts, posteriors, campaigns).
//! 6. [`cli`] — the commands and the plots.
//!
//! # Using the library
//!
//! The command line is a thin layer: every command has a function that returns its report
//! without a terminal or files (the Python package, `python/`, calls the same ones). A fit
//! spec is parsed once into a typed plan ([`inference::config::plan::FitPlan`]) and fitted
//! by [`cli::fit::fit_quiet`], whose report is what `sinfonia fit --json` writes. Here a
//! strong drag (kappa = 3e-6, p = 1) is injected over 10% of t_coal, noiseless, and
//! recovered by the default forward model (`j2-exp@orbit`: here to 5e-5 in kappa and 3e-3 in
//! p, its own error):
//!
//! ```
//! use sinfonia::inference::config::plan::FitPlan;
//! use std::path::Path;
//!
//! let spec = r#"
//!     name = "doc-example"
//!     [system]
//!     frac = 0.1
//!     [data]
//!     source = "truth"
//!     kappa = 3e-6
//!     p = 1.0
//!     [fit]
//!     starts = [[1e-6, 0.5]]
//! "#;
//! let plan = FitPlan::parse(spec, "<doc>")?;
//! let (report, _warnings) = sinfonia::cli::fit::fit_quiet(&plan, Path::new("."), None)?;
//! assert_eq!(report.verdict, "in-class", "{:?}", report.reasons);
//! assert!((report.kappa / 3e-6 - 1.0).abs() < 1e-3, "kappa {}", report.kappa);
//! assert!((report.p - 1.0).abs() < 1e-2, "p {}", report.p);
//! # Ok::<(), sinfonia::error::Error>(())
//! ```
//!
//! Below the inference layer the pieces are usable alone: the system and its force laws
//! ([`physics::system`]), the exact solution ([`integrators::truth::Truth`]), a benchmark
//! row of any arm ([`cli::bench::one_row`]).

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
