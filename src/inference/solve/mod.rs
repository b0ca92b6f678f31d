//! Solvers: the one bounded Levenberg–Marquardt ([`lm`]: a least-squares problem trait, the
//! solver, pluggable stop rules), the argmin problems and optimisers of the endpoint objective
//! ([`optimise`]), and the joint fits of the likelihood model ([`joint`]).

pub mod joint;
pub mod lm;
pub mod optimise;
