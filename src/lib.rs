//! SINFONIA: finite-time flow maps for long inspirals, and the freed secular scalar as an
//! instrument for hidden dissipative forces. Layers, bottom up:
//! physics (`real`, `system`, `kepler`, `quadrature`) <- integrators and maps
//! (`integrators`, `maps`, `projection`) <- chaining and scoring (`chain`, `truth`,
//! `scoring`) <- inference (`rates`, `fit`) <- I/O, plots and the CLI.

pub mod arms;
pub mod bench;
pub mod chain;
pub mod cli;
pub mod error;
pub mod fit;
pub mod fitspec;
pub mod forward;
pub mod instrument;
pub mod integrators;
pub mod io;
pub mod kepler;
pub mod maps;
pub mod output;
pub mod plot;
pub mod projection;
pub mod quadrature;
pub mod rates;
pub mod real;
pub mod scoring;
pub mod system;
pub mod taylor;
pub mod truth;
