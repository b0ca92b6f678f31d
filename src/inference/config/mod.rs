//! Configuration: the fit spec (TOML), parsed once into typed values and resolved into the
//! plan the workflows run ([`spec`]).

pub mod spec;
