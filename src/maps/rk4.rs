//! Classical fixed-step Runge–Kutta 4 on the full force law, one step per window
//! (order 4, 4 force evaluations per window, nothing conserved exactly).

use crate::error::{Error, Result};
use crate::maps::registry::{ArmContext, ArmFamily};
use crate::maps::WindowMap;
use crate::physics::system::{ForceLaw, State};

/// RK4 window map (id `rk4`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rk4 {
    pub law: ForceLaw<f64>,
}

/// One classical RK4 step of length `h` of `z' = law.rhs(z)`.
#[inline]
pub fn rk4_step(law: &ForceLaw<f64>, z: &State, h: f64) -> State {
    let k1 = law.rhs(z);
    let mut y = [0.0; 4];
    for i in 0..4 {
        y[i] = z[i] + 0.5 * h * k1[i];
    }
    let k2 = law.rhs(&y);
    for i in 0..4 {
        y[i] = z[i] + 0.5 * h * k2[i];
    }
    let k3 = law.rhs(&y);
    for i in 0..4 {
        y[i] = z[i] + h * k3[i];
    }
    let k4 = law.rhs(&y);
    let mut out = [0.0; 4];
    for i in 0..4 {
        out[i] = z[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
    out
}

impl WindowMap<f64> for Rk4 {
    fn id(&self) -> String {
        "rk4".into()
    }
    fn step(&self, z: &State, h: f64) -> Result<State> {
        let w = rk4_step(&self.law, z, h);
        if w.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                t: None,
                what: format!("rk4 step from {z:?}"),
            });
        }
        Ok(w)
    }
}

impl ArmFamily for Rk4 {
    const PREFIX: &'static str = "rk4";
    const IDS: &'static str = "rk4";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        if id != Self::IDS {
            return Err(Error::domain("arm", id, "unknown arm; did you mean rk4?"));
        }
        Ok(Rk4 { law: *cx.law })
    }
}
