//! Errors of the toolkit. Every error names what went wrong and where.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A user-supplied value outside its domain.
    #[error("invalid {name} = {value}: {why}")]
    Domain {
        name: String,
        value: String,
        why: String,
    },
    /// The trajectory crossed inside the ISCO (`phase`: the accumulated phase there).
    #[error("plunge: r = {r:.6} fell below the ISCO radius {r_isco:.6} at t = {t:.6} (accumulated phase {phase:.4} rad)")]
    Plunge {
        t: f64,
        r: f64,
        r_isco: f64,
        phase: f64,
    },
    /// The trajectory became unbound (E >= 0) or ran away.
    /// `t`: `None` where the code that saw it does not know the time (a window map, a
    /// window rule); the chain fills in the window's start.
    #[error("escape: the orbit became unbound (E = {energy:.3e}, r = {r:.6}) {}", at(*.t))]
    Escape { t: Option<f64>, r: f64, energy: f64 },
    /// A non-finite number appeared (`t` as for [`Error::Escape`]).
    #[error("non-finite state {}: {what}", at(*.t))]
    NonFinite { t: Option<f64>, what: String },
    /// DOP853's step size underflowed at `t`: the tolerance is not reachable there.
    #[error("DOP853: step size too small: h = {h:.3e} at t = {t:.6}")]
    Stall { h: f64, t: f64 },
    /// The universal Kepler equation did not converge (`t` as for [`Error::Escape`]: the
    /// window's start, filled in by the chain).
    #[error("Kepler solve did not converge {} (h = {h:.6e}, r0 = {r0:.6e}, alpha = 2/r - v^2 = {alpha:.6e}, residual {residual:.3e}){}", at(*.t), kepler_hint(*.alpha))]
    Kepler {
        t: Option<f64>,
        h: f64,
        r0: f64,
        alpha: f64,
        residual: f64,
    },
    /// A shell projection target that is not a number (the trial rate or the flux left f64).
    #[error("projection: the flux target is not finite (E* excess {excess:e}, L* = {l_target:e}): the trial rate or the force law overflowed f64")]
    NonFiniteTarget { excess: f64, l_target: f64 },
    /// A shell projection target that no state on the ray can reach.
    #[error("projection: target shell unreachable (E* = {e_target:.12e} below the circular minimum {e_min:.12e} of L* = {l_target:.12e})")]
    Unreachable {
        e_target: f64,
        e_min: f64,
        l_target: f64,
    },
    /// An iterative solve (Newton, fixed point) that did not converge.
    #[error("{what} did not converge after {iters} iterations (residual {residual:.3e})")]
    NoConvergence {
        what: String,
        iters: usize,
        residual: f64,
    },
    /// Problems with a user's file (`line` 0: the file as a whole).
    #[error("{}", file_message(.file, *.line, .why))]
    File {
        file: String,
        line: usize,
        why: String,
    },
    /// Standard output could not be written (closed pipe, full disk).
    #[error("cannot write to standard output: {0}")]
    Stdout(String),
    /// Anything else, stated.
    #[error("{0}")]
    Msg(String),
}

/// What an unconverged Kepler solve says about its state.
fn kepler_hint(alpha: f64) -> &'static str {
    if alpha < 0.0 {
        ": the state solved from is unbound (alpha < 0), e.g. a map's intermediate state thrown off the orbit by a far too strong trial rate"
    } else {
        ""
    }
}

/// `at t = ...`, or `at an unknown time`.
fn at(t: Option<f64>) -> String {
    match t {
        Some(t) => format!("at t = {t:.6}"),
        None => "at an unknown time".into(),
    }
}

fn file_message(file: &str, line: usize, why: &str) -> String {
    if line == 0 {
        format!("{file}: {why}")
    } else {
        format!("{file}:{line}: {why}")
    }
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn domain(name: &str, value: impl std::fmt::Display, why: &str) -> Self {
        Error::Domain {
            name: name.into(),
            value: value.to_string(),
            why: why.into(),
        }
    }
    pub fn msg(s: impl Into<String>) -> Self {
        Error::Msg(s.into())
    }
    /// A failed write to standard output.
    pub fn stdout(e: std::io::Error) -> Self {
        let why = match e.kind() {
            std::io::ErrorKind::BrokenPipe => "broken pipe (the reader has closed it)".to_string(),
            _ => e.to_string(),
        };
        Error::Stdout(why)
    }
}

/// A large positive figure for a message: `1.234e5`, or "more than 1e308" where it overflowed
/// f64 (never an "inf" the user did not type).
pub fn large(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3e}")
    } else {
        "more than 1e308".into()
    }
}
