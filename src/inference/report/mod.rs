//! Reports: plain data the CLI formats and `--json` writes — a fit's ([`fit`]) with its
//! likelihood part ([`likelihood`]) — and bilby's result files ([`bilby`]).

pub mod bilby;
pub mod fit;
pub mod likelihood;
