//! Solvers: the one bounded Levenberg–Marquardt ([`lm`]: a least-squares problem trait, the
//! solver, pluggable stop rules), the argmin problems and optimisers of the endpoint objective
//! ([`optimise`]), the joint fits of the likelihood model ([`joint`]), and the one multistart
//! ([`multistart`]).

pub mod joint;
pub mod lm;
pub mod multistart;
pub mod optimise;
