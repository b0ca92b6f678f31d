//! Configuration: the fit spec (TOML) parsed once into typed values ([`schema`]), read and
//! checked section by section with errors that name the file, line and key ([`spec`]), and
//! resolved into the plan the workflows run ([`plan`]).

pub mod ladder;
pub mod plan;
pub mod schema;
pub mod spec;
