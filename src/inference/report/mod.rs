//! Reports other tools read: bilby's result files ([`bilby`]).

pub mod bilby;
