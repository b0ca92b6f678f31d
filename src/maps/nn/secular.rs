//! The secular-aware objective and diagnostic (paper Sec. 3.5): a map's relative defect in
//! the per-window energy and angular-momentum changes on a fixed quasi-circular panel, with
//! exact targets, mapped to the phase it would accumulate over the scored inspiral.
//!
//! Linear response: if the secular rate is `adot (1 + d(a))`, then at fixed time `t_end` the
//! phase moves by `dphi = int_{a_end}^{a0} (omega_end - omega(a)) d(a) / |adot(a)| da` (the
//! time to reach each a shifts by `-int d/|adot|`, and the phase at fixed time is the phase
//! at shifted a minus `omega_end` times that shift). With the quadrupole rate `|adot| =
//! 64/5 eps a^-3` and a uniform `d`, this is ~7.2e3 d rad on the paper's span (SPEC 4: a
//! relative rate error d costs roughly d x 1e4 rad). The weights `K_i` below are that kernel
//! times the trapezoid rule on the panel's grid in a; a defect is measured on E and on L
//! separately, so the diagnostic is a signed pair `(dphi_E, dphi_L)` in radians.

use crate::error::Result;
use crate::physics::system::{ang_mom, energy, State, System};
use rayon::prelude::*;

/// A fixed panel of quasi-circular states with exact one-window targets.
#[derive(Clone, Debug)]
pub struct Panel {
    pub z: Vec<State>,
    pub h: Vec<f64>,
    pub w_true: Vec<State>,
    /// Exact per-window changes `E(W_true) - E(z)` and `L(W_true) - L(z)`.
    pub de: Vec<f64>,
    pub dl: Vec<f64>,
    /// Phase kernel times quadrature weight (rad per unit relative defect).
    pub k: Vec<f64>,
}

/// The quasi-circular state of semi-major axis `a` at polar angle `ang`, with the leading
/// radial infall `-64/5 eps a^-3`.
pub fn quasi_circular(sys: &System, a: f64, ang: f64) -> State {
    let (s, c) = ang.sin_cos();
    let vr = -64.0 / 5.0 * sys.eps / (a * a * a);
    let vt = (1.0 / a).sqrt();
    [a * c, a * s, vr * c - vt * s, vr * s + vt * c]
}

impl Panel {
    /// `n` states evenly spaced in a over the scored span `[a_end, 1]` (`a_end` the
    /// leading-order `(1 - frac)^(1/4)`), windows from `window(z)`, targets from `truth`.
    pub fn new(
        sys: &System,
        frac: f64,
        n: usize,
        window: impl Fn(&State) -> Result<f64> + Sync,
        truth: impl Fn(&State, f64) -> Result<State> + Sync,
    ) -> Result<Panel> {
        let a_end = (1.0 - frac).powf(0.25);
        let om_end = a_end.powf(-1.5);
        let a: Vec<f64> = (0..n)
            .map(|i| a_end + (1.0 - a_end) * i as f64 / (n - 1) as f64)
            .collect();
        let da = (1.0 - a_end) / (n - 1) as f64;
        let z: Vec<State> = a
            .iter()
            .enumerate()
            .map(|(i, &ai)| quasi_circular(sys, ai, 2.399_963_229_728_653 * i as f64))
            .collect();
        let h = z.iter().map(&window).collect::<Result<Vec<_>>>()?;
        let w_true = z
            .par_iter()
            .zip(&h)
            .map(|(z, &h)| truth(z, h))
            .collect::<Result<Vec<_>>>()?;
        let de = z
            .iter()
            .zip(&w_true)
            .map(|(z, w)| energy(w) - energy(z))
            .collect();
        let dl = z
            .iter()
            .zip(&w_true)
            .map(|(z, w)| ang_mom(w) - ang_mom(z))
            .collect();
        let k = a
            .iter()
            .enumerate()
            .map(|(i, &ai)| {
                let adot = 64.0 / 5.0 * sys.eps / (ai * ai * ai);
                let tw = if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
                (om_end - ai.powf(-1.5)) / adot * da * tw
            })
            .collect();
        Ok(Panel {
            z,
            h,
            w_true,
            de,
            dl,
            k,
        })
    }

    /// Gradients of `E` and `L` at state `w`.
    pub fn grads(w: &State) -> ([f64; 4], [f64; 4]) {
        let r2 = w[0] * w[0] + w[1] * w[1];
        let r3 = r2 * r2.sqrt();
        (
            [w[0] / r3, w[1] / r3, w[2], w[3]],
            [w[3], -w[2], -w[1], w[0]],
        )
    }

    /// Predicted accumulated phase `(dphi_E, dphi_L)` of a map whose interaction-picture
    /// endpoints on the panel are `u` (Kepler flow conserves E and L, so the endpoint before
    /// it carries the map's whole per-window change). Linear in the defect `u - W_true`.
    pub fn predicted(&self, u: &[State]) -> (f64, f64) {
        let (mut pe, mut pl) = (0.0, 0.0);
        for i in 0..self.z.len() {
            let w = &self.w_true[i];
            let (ge, gl) = Self::grads(w);
            let d: Vec<f64> = (0..4).map(|k| u[i][k] - w[k]).collect();
            let e: f64 = (0..4).map(|k| ge[k] * d[k]).sum();
            let l: f64 = (0..4).map(|k| gl[k] * d[k]).sum();
            pe += self.k[i] * e / self.de[i];
            pl += self.k[i] * l / self.dl[i];
        }
        (pe, pl)
    }
}
