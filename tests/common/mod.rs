//! Fixtures shared by the integration tests (`mod common;` in each test file).
#![allow(dead_code)]

use sinfonia::integrators::truth::one_window;
use sinfonia::physics::kepler::flow_f64;
use sinfonia::physics::system::{ForceLaw, State};

/// Largest componentwise difference of two states.
pub fn maxdiff(a: &State, b: &State) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The one-window reference: `(W_true, end)` with `end = Phi_true_h(z)` from one DOP853 solve
/// of the window at rtol 1e-14 and `W_true = PhiK_{-h}(end)` its interaction-picture
/// endpoint.
pub fn w_true(law: &ForceLaw<f64>, z: &State, h: f64) -> (State, State) {
    let end = one_window(law, z, h, 1e-14).unwrap();
    (flow_f64(&end, -h).unwrap(), end)
}
