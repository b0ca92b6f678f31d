//! Secular rate models `Edot_theta(a)` for the freed secular scalar (SPEC 5).
//!
//! A rate model maps parameters `theta` and the semi-major axis `a` to the missing energy
//! rate (negative: a loss). Applied after every window along the circular flux lock
//! `dL/dE = 1/omega`. Generic over [`Real`] in both parameters and state, so fits get exact
//! derivatives by forward-mode AD through the chained map.

use crate::real::{c, Real};
use serde::{Deserialize, Serialize};

/// A family of secular energy rates.
pub trait RateModel: Send + Sync {
    /// Number of parameters.
    fn n_params(&self) -> usize;
    /// Parameter names, in order.
    fn names(&self) -> Vec<String>;
    /// `Edot(a)` for parameters `theta` (internal parameterisation).
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T;
}

/// Power law `Edot = -kappa a^-(p+1)`, parameterised as `theta = (ln kappa, p)`: the
/// circular-orbit energy rate of the drag force `-kappa r^-p v`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PowerLaw;

impl PowerLaw {
    /// `(ln kappa, p)` from `(kappa, p)`.
    pub fn theta(kappa: f64, p: f64) -> [f64; 2] {
        [kappa.ln(), p]
    }
}

impl RateModel for PowerLaw {
    fn n_params(&self) -> usize {
        2
    }
    fn names(&self) -> Vec<String> {
        vec!["ln_kappa".into(), "p".into()]
    }
    #[inline]
    fn edot<T: Real>(&self, theta: &[T], a: T) -> T {
        -((theta[0] - (theta[1] + c::<T>(1.0)) * a.ln()).exp())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::{energy, ForceLaw};

    #[test]
    fn power_law_is_the_circular_energy_rate_of_the_drag_force() {
        // On a circle of radius a, F.v = -kappa a^-p v^2 = -kappa a^-(p+1).
        for (kappa, p) in [(3e-8, 1.0), (1e-6, -0.5), (2e-9, 3.0)] {
            let law = ForceLaw::none().with_drag(kappa, p);
            for a in [0.6, 0.8, 1.0] {
                let v = (1.0f64 / a).sqrt();
                let z = [a, 0.0, 0.0, v];
                let (edot, _) = law.fluxes(&z);
                let model = PowerLaw.edot(&PowerLaw::theta(kappa, p), a);
                assert!(
                    (edot - model).abs() < 1e-13 * edot.abs(),
                    "{edot} vs {model}"
                );
                assert!((energy(&z) + 0.5 / a).abs() < 1e-15);
            }
        }
    }
}
