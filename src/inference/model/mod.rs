//! Models: rate models ([`rates`]), forward models with their exact derivatives
//! ([`forward`]), the joint likelihood model of a noisy history and its parameter table
//! ([`likelihood`]), its data term by per-block moments ([`moments`]), the forward model's error budget against the exact model
//! ([`budget`]), and priors ([`priors`]).

pub mod budget;
pub mod forward;
pub mod likelihood;
pub mod moments;
pub mod priors;
pub mod rates;
