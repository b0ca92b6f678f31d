//! Inference: rate models, phase histories, fit specs, forward models (with their adjoint),
//! optimisers and the instrument (data checks, floors, audits, verdicts, landscapes).

pub mod bilby;
pub mod campaign;
pub mod forecast;
pub mod forward;
pub mod history;
pub mod instrument;
pub mod joint;
pub mod likelihood;
pub mod lm;
pub mod noise;
pub mod noisy;
pub mod optimise;
pub mod posterior;
pub mod priors;
pub mod rates;
pub mod sample;
pub mod sampling;
pub mod spec;
