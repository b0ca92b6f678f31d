//! Data: phase histories ([`history`]: CSV files, units, checks).

pub mod history;
