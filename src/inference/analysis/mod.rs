//! The workflows: the instrument ([`instrument`]: noiseless fits and their audits), a free
//! rate's report ([`free_rate`]), the residual landscape ([`landscape`]), the verdicts
//! ([`verdict`]), fits to noisy data ([`noisy`]) and the forward model they choose by its
//! error budget ([`auto_arm`]), the detectability forecast ([`forecast`]),
//! posteriors and evidences ([`sample`]), injection–recovery campaigns ([`campaign`]).

pub mod auto_arm;
pub mod campaign;
pub mod compare;
pub mod forecast;
pub mod free_rate;
pub mod instrument;
pub mod landscape;
pub mod noisy;
pub mod prepare;
pub mod sample;
pub mod verdict;
