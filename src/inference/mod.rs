//! Inference: from a phase history to an answer. The sub-folders are layers, each using only
//! those listed before it (`tests/layers.rs` fails on an upward import or an import circle):
//!
//! | layer | what it holds |
//! |---|---|
//! | [`stats`] | special functions, seeded streams and normal draws, PP/KS statistics, the normal matrix and covariances |
//! | [`data`] | phase histories (CSV, units, checks) and the noise models |
//! | [`model`] | rate models, forward models (with their adjoint), the joint likelihood model and its parameter table, priors |
//! | [`solve`] | the optimisers: argmin adapters, Levenberg–Marquardt, the joint fits |
//! | [`sampling`] | the posterior target, the samplers and their diagnostics, the Laplace evidence |
//! | [`config`] | the fit spec (TOML): schema, error positions, validation, the resolved plan |
//! | [`report`] | result files other tools read (bilby) |
//! | [`analysis`] | the workflows: the instrument (fits, audits, verdicts, landscapes), noisy fits, forecast, sampling runs, campaigns |

/// Spec choices with a fixed set of values: deserialised from (and named by) their
/// kebab-case spec names. Defined before the layers so that a choice belongs to the layer
/// that uses it (the optimisers' names to [`solve`], the spec's own to [`config`]).
macro_rules! choice {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
        pub enum $name {
            $($(#[$vm])* #[serde(rename = $s)] $v),+
        }
        impl $name {
            /// The spec name.
            pub fn name(self) -> &'static str {
                match self { $($name::$v => $s),+ }
            }
        }
    };
}

pub mod analysis;
pub mod config;
pub mod data;
pub mod model;
pub mod report;
pub mod sampling;
pub mod solve;
pub mod stats;
