//! The workflows: the instrument ([`instrument`]: noiseless fits, free rates, audits,
//! landscapes), the verdicts ([`verdict`]), fits to noisy data ([`noisy`]), the detectability forecast
//! ([`forecast`]), posteriors and evidences ([`sample`]), injection–recovery campaigns
//! ([`campaign`]).

pub mod campaign;
pub mod forecast;
pub mod instrument;
pub mod noisy;
pub mod prepare;
pub mod sample;
pub mod verdict;
