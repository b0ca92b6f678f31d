//! The posterior of the joint model (issue 12, SPEC 6): the likelihood of
//! [`Joint`] with the sampled parameters in natural
//! units (kappa, p, phi0, time_scale, eps) and their priors, as a sampling [`Target`]; and
//! the Laplace approximation of its evidence at a fit.

use crate::inference::model::likelihood::{Joint, Param, NP};
use crate::inference::model::priors::Prior;
use crate::inference::sampling::Target;
use crate::inference::solve::joint::JointFit;

/// The joint model's posterior over its sampled parameters.
pub struct JointTarget<'a> {
    /// The joint model: its `free` are the sampled parameters (priors as pulls removed),
    /// its `base` holds the fixed ones.
    pub joint: Joint<'a>,
    /// The sampled parameters' priors, in `joint.free` order (natural units).
    pub priors: Vec<Prior>,
    /// The noise's Gaussian normalisation (white: `-sum ln(sqrt(2 pi) sigma_i)`).
    pub ln_norm: f64,
}

impl<'a> JointTarget<'a> {
    /// The target of `joint` (sigma known) for the sampled parameters with these priors
    /// (`priors[k]` for `Param::ALL[k]`; `None`: not sampled).
    pub fn new(joint: &Joint<'a>, priors: &[Option<Prior>; NP]) -> JointTarget<'a> {
        let free: Vec<Param> = joint
            .free
            .iter()
            .copied()
            .filter(|p| priors[p.index()].is_some())
            .collect();
        let mut j = joint.with(joint.drag, free, joint.base);
        j.prior = [None; NP];
        let pr = j.free.iter().map(|p| priors[p.index()].unwrap()).collect();
        let ln_norm = j.data.noise.ln_norm(j.data.t.len(), None);
        JointTarget {
            joint: j,
            priors: pr,
            ln_norm,
        }
    }

    /// The sampled parameters' names.
    pub fn names(&self) -> Vec<String> {
        self.joint
            .free
            .iter()
            .map(|p| p.name().to_string())
            .collect()
    }

    /// Natural values to the joint model's internal ones.
    pub fn internal(&self, x: &[f64]) -> Vec<f64> {
        self.joint
            .free
            .iter()
            .zip(x)
            .map(|(p, v)| p.internal(*v))
            .collect()
    }

    /// Internal values to natural ones.
    pub fn natural(&self, x: &[f64]) -> Vec<f64> {
        self.joint
            .free
            .iter()
            .zip(x)
            .map(|(p, v)| p.natural(*v))
            .collect()
    }
}

impl Target for JointTarget<'_> {
    fn dim(&self) -> usize {
        self.joint.free.len()
    }

    fn ln_likelihood(&self, x: &[f64]) -> f64 {
        if x.iter()
            .zip(&self.joint.free)
            .any(|(v, p)| p.is_log() && !(*v > 0.0))
        {
            return f64::NEG_INFINITY;
        }
        match self.joint.chi2(&self.internal(x), self.joint.n()) {
            Ok(c) if c.is_finite() => -0.5 * c + self.ln_norm,
            _ => f64::NEG_INFINITY,
        }
    }

    fn ln_prior(&self, x: &[f64]) -> f64 {
        self.priors.iter().zip(x).map(|(p, v)| p.ln_pdf(*v)).sum()
    }

    fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        self.priors
            .iter()
            .zip(u)
            .map(|(p, v)| p.from_unit(*v))
            .collect()
    }
}

/// The gradient in the joint model's internal coordinates (ln kappa, p, phi0, ln time_scale,
/// ln eps): forward-mode derivatives of chi^2 through the chain ([`Joint::chi2_gradient`]),
/// the priors' exact derivatives, and the log-Jacobian `sum ln x` of the log-scaled ones.
impl super::Gradient for JointTarget<'_> {
    fn to_z(&self, x: &[f64]) -> Vec<f64> {
        self.internal(x)
    }
    fn from_z(&self, z: &[f64]) -> Vec<f64> {
        self.natural(z)
    }
    fn dz_dx(&self, x: &[f64]) -> Vec<f64> {
        self.joint
            .free
            .iter()
            .zip(x)
            .map(|(p, v)| if p.is_log() { 1.0 / v } else { 1.0 })
            .collect()
    }
    fn ln_density_grad(&self, z: &[f64]) -> Option<(f64, f64, Vec<f64>)> {
        let x = self.natural(z);
        let ln_prior = self.ln_prior(&x);
        if !ln_prior.is_finite() {
            return None;
        }
        let (c, gc) = self.joint.chi2_gradient(z, self.joint.n()).ok()?;
        if !c.is_finite() {
            return None;
        }
        let ln_l = -0.5 * c + self.ln_norm;
        let mut lp = ln_l + ln_prior;
        let mut g = Vec::with_capacity(z.len());
        for (k, p) in self.joint.free.iter().enumerate() {
            let dx_dz = if p.is_log() { x[k] } else { 1.0 };
            let mut gk = -0.5 * gc[k] + self.priors[k].d_ln_pdf(x[k]) * dx_dz;
            if p.is_log() {
                lp += z[k];
                gk += 1.0;
            }
            g.push(gk);
        }
        Some((ln_l, lp, g))
    }
}

/// The Laplace approximation of a model's evidence at its fit.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Laplace {
    pub ln_z: f64,
    /// `ln L` at the fit.
    pub ln_l_max: f64,
    /// `ln pi` at the fit (natural units).
    pub ln_prior_at_max: f64,
    /// `ln det` of the posterior's curvature in natural units (Fisher plus the priors').
    pub ln_det: f64,
}

/// `ln Z ~ ln L_max + ln pi(theta) + (k/2) ln 2 pi - 1/2 ln det H` (SPEC 6) at a fit of the
/// target's model, `H` the Fisher matrix of the data in natural units plus the priors'
/// curvature. The fit's own prior pulls (its `[vacuum.prior]`, if any) are taken out of its
/// Fisher matrix first; `None` if the curvature is singular or the fit's free parameters
/// are not the target's.
pub fn laplace(t: &JointTarget<'_>, fit: &JointFit) -> Option<Laplace> {
    if fit.free != t.joint.free {
        return None;
    }
    let k = fit.free.len();
    let mut h = fit.fisher.clone();
    let x_nat: Vec<f64> = fit
        .free
        .iter()
        .map(|p| p.natural(fit.full[p.index()]))
        .collect();
    for (a, p) in fit.free.iter().enumerate() {
        if let Some((_, w)) = fit.pull_widths.iter().find(|(q, _)| q == p) {
            h[(a, a)] -= 1.0 / (w * w);
        }
    }
    // internal (log for kappa, s, eps) to natural: H_nat = D^-1 H D^-1, D = dx_nat / dx_int
    let d: Vec<f64> = fit
        .free
        .iter()
        .zip(&x_nat)
        .map(|(p, v)| if p.is_log() { *v } else { 1.0 })
        .collect();
    for a in 0..k {
        for b in 0..k {
            h[(a, b)] /= d[a] * d[b];
        }
        h[(a, a)] += t.priors[a].curvature();
    }
    let ln_det = h
        .cholesky()?
        .l()
        .diagonal()
        .iter()
        .map(|v| 2.0 * v.ln())
        .sum::<f64>();
    let ln_l_max = t.ln_likelihood(&x_nat);
    let ln_prior_at_max = t.ln_prior(&x_nat);
    Some(Laplace {
        ln_z: ln_l_max + ln_prior_at_max + 0.5 * k as f64 * (2.0 * std::f64::consts::PI).ln()
            - 0.5 * ln_det,
        ln_l_max,
        ln_prior_at_max,
        ln_det,
    })
}
