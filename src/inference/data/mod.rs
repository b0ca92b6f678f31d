//! Data: phase histories ([`history`]: CSV files, units, checks) and the noise models
//! ([`noise`]: the whitening, normalisation and synthesis the likelihood reads).

pub mod history;
pub mod noise;
