//! The forward model's error budget at an estimate (issue 30): how far the arm's phase lies
//! from the exact model's at the user's noise, and the parameter shift that difference causes.
//!
//! At the estimate `theta` the **reference model** is the full force law (the spec's vacuum at
//! the fitted eps, plus the power-law drag at the fitted kappa and p) integrated by DOP853 from
//! the same start state ([`Truth::solve_from`], the truth's solve, `atol = 1e-3 rtol`), read at
//! the model times `s t_i` of the samples, plus `phi0`: the same map from parameters to
//! sampled phases as the arm's ([`Joint::model`]), with no window, no map and no closure.
//! With `D = m_ref - m_arm` over the samples:
//!
//! - `model_error_chi2 = |W D|^2 / s^2`, the arm's distinguishability from the exact model at
//!   this noise (`W` the noise model's whitening, `s^2` the fitted scale or 1). Lindblom, Owen &
//!   Brown, PRD 78, 124020 (2008) ask for the same quantity below 1 of a waveform model.
//! - `bias = F^-1 J^T W^T W D`, the linear-response shift of the estimate when the data follow
//!   the exact model and the arm fits them (Cutler & Vallisneri, PRD 76, 104018 (2007), eq.
//!   12): `F` the fit's Fisher matrix (the priors' rows included: they hold the parameters, and
//!   `D` has no prior rows), `J` the whitened residual Jacobian over the samples (exact, forward
//!   mode AD). Per parameter it is reported in units of its Fisher error `sqrt(s^2 F^-1_kk)`
//!   and, in natural units, times the value for a log parameter.
//! - the reference's own budget: the same two numbers for the reference at `rtol` against the
//!   reference at `rtol / 10`. DOP853's global error falls ~10^(7/8) per decade of rtol, so
//!   this is (nearly) the reference's own error: the budget is trusted when it is far below
//!   the arm's ([`ModelBudget::reference_ok`]).
//!
//! The result is `limited` when any `|bias|` exceeds [`BIAS_LIMIT_SIGMA`] or the chi^2
//! exceeds [`CHI2_LIMIT`]; the verdict then reads `model-limited` (analysis::noisy).
//!
//! Cost: two DOP853 solves of the span and one Jacobian: 0.27 s for the paper's full span
//! (76,144 samples, rtol 1e-12 and 1e-13; measured on the shared 2-core dev machine), against
//! ~3 s for the fit itself.

use crate::error::{Error, Result};
use crate::inference::model::likelihood::{check_source_span, source_time, Joint, Param, NP};
use crate::inference::model::rates::Rate;
use crate::integrators::truth::Truth;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use std::collections::BTreeMap;

/// The reference solve's tolerance (its check runs at a tenth of it).
pub const REFERENCE_RTOL: f64 = 1e-12;
/// A shift beyond this many Fisher errors makes a result model-limited.
pub const BIAS_LIMIT_SIGMA: f64 = 0.3;
/// A model-error chi^2 left after the fit (`model_error_chi2_fitted`) beyond this makes a
/// result model-limited.
pub const CHI2_LIMIT: f64 = 1.0;
/// The reference's own budget must stay below these for the budget to be trusted.
pub const REFERENCE_CHI2_MAX: f64 = 0.01;
pub const REFERENCE_BIAS_MAX_SIGMA: f64 = 0.03;

/// The forward model's error budget at an estimate (module doc).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ModelBudget {
    /// The reference model: `dop853 rtol <r>`.
    pub reference: String,
    pub reference_rtol: f64,
    /// `|W (m_ref - m_arm)|^2 / s^2` over every sample (the raw distinguishability).
    pub model_error_chi2: f64,
    /// What the free parameters leave of it (linear response): the chi^2 a fit of the arm
    /// to noiseless exact data ends at.
    pub model_error_chi2_fitted: f64,
    /// The largest `|m_ref - m_arm|` over the samples (rad, orbital).
    pub model_error_max_abs_rad: f64,
    /// The linear-response shift of each free parameter, in its Fisher errors.
    pub bias_sigma: BTreeMap<String, f64>,
    /// The same shift in natural units.
    pub bias: BTreeMap<String, f64>,
    /// The free parameter with the largest `|bias_sigma|`, and that value.
    pub worst: String,
    pub worst_bias_sigma: f64,
    /// The reference's own budget (against the reference at a tenth of its rtol).
    pub reference_check_rtol: f64,
    pub reference_error_chi2: f64,
    pub reference_bias_sigma_max: f64,
    /// `|bias| > BIAS_LIMIT_SIGMA` for some parameter or `model_error_chi2_fitted > CHI2_LIMIT`.
    pub limited: bool,
    /// Wall time of the budget (both reference solves and the Jacobian), seconds.
    pub wall_s: f64,
}

impl ModelBudget {
    /// Whether the reference's own error is small enough for the budget to be trusted.
    pub fn reference_ok(&self) -> bool {
        self.reference_error_chi2 <= REFERENCE_CHI2_MAX
            && self.reference_bias_sigma_max <= REFERENCE_BIAS_MAX_SIGMA
    }

    /// One line for the verdict's reasons.
    pub fn reason(&self) -> String {
        format!(
            "the forward model's own error shifts {} by {:+.2} sigma (linear response to the exact model; limit {BIAS_LIMIT_SIGMA}) and leaves chi^2 = {:.3} after the fit at this noise (limit {CHI2_LIMIT}; {:.3} before): the error bars do not cover the model's bias; use a more accurate arm or window",
            self.worst, self.worst_bias_sigma, self.model_error_chi2_fitted, self.model_error_chi2
        )
    }
}

/// The reference model's sampled phases at full parameters `full` (internal form) over the
/// first `n` samples: the full force law by DOP853 at `rtol` (module doc).
pub fn reference_phase(j: &Joint<'_>, full: &[f64; NP], n: usize, rtol: f64) -> Result<Vec<f64>> {
    if !matches!(j.fwd.rate, Rate::PowerLaw) {
        return Err(Error::msg(
            "the model-error budget needs a physical drag law (rate = \"power-law\")",
        ));
    }
    let n = n.min(j.n());
    if n == 0 {
        return Ok(Vec::new());
    }
    let s = full[Param::LnTimeScale.index()].exp();
    let eps = full[Param::LnEps.index()].exp();
    let phi0 = full[Param::Phi0.index()];
    let mut law = j.fwd.arm.law();
    law.eps = eps;
    if j.drag {
        // the outward power law's force is +kappa r^-p v: a drag of amplitude -kappa
        let k = full[Param::LnKappa.index()].exp();
        let kappa = if j.fwd.outward { -k } else { k };
        law = law.with_drag(kappa, full[Param::P.index()]);
    }
    let mut z0 = j.fwd.sys.z0();
    z0[2] = -64.0 * eps / 5.0;
    // the model time: `s t`, or `s tau(t)` under a line-of-sight acceleration
    let a = full[Param::Accel.index()];
    if a != 0.0 {
        check_source_span(a, &j.data.t[..n], "accel")?;
    }
    let tm = |t: f64| {
        if a == 0.0 {
            s * t
        } else {
            s * source_time(t, a)
        }
    };
    let t_last = tm(j.data.t[n - 1]);
    let truth = Truth::solve_from(&j.fwd.sys, &law, &z0, t_last, rtol)?;
    j.data.t[..n]
        .iter()
        .map(|&t| truth.phase_at(tm(t).min(t_last)).map(|p| p + phi0))
        .collect()
}

/// The chi^2, the chi^2 the parameters leave of it, and the linear-response shift
/// (internal units, fit order) of a phase difference `d` over the samples:
/// `(|W d|^2 / scale, (|W d|^2 - g^T F^-1 g) / scale, F^-1 g)`, `g = J^T W d`.
fn response(
    j: &Joint<'_>,
    jac: &[Vec<f64>],
    chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
    d: &[f64],
    scale: f64,
) -> (f64, f64, DVector<f64>) {
    let mut w = d.to_vec();
    j.data.noise.whitening().whiten(&mut w);
    let ww = w.iter().map(|v| v * v).sum::<f64>();
    let k = chol.l().nrows();
    let mut g = DVector::<f64>::zeros(k);
    for (row, wi) in jac.iter().zip(&w) {
        for (a, ja) in row.iter().enumerate() {
            g[a] += ja * wi;
        }
    }
    let shift = chol.solve(&g);
    let absorbed = g.dot(&shift);
    (ww / scale, (ww - absorbed).max(0.0) / scale, shift)
}

/// The reference model at an estimate, solved once for every arm budgeted there: its
/// sampled phases at [`REFERENCE_RTOL`] and at a tenth of it.
#[derive(Clone, Debug)]
pub struct Reference {
    pub phase: Vec<f64>,
    pub check: Vec<f64>,
    pub wall_s: f64,
}

impl Reference {
    /// The reference at free parameters `x` (internal, `j`'s fit order) over every sample.
    pub fn at(j: &Joint<'_>, x: &[f64]) -> Result<Reference> {
        let t0 = std::time::Instant::now();
        let full = j.full(x);
        let n = j.n();
        let phase = reference_phase(j, &full, n, REFERENCE_RTOL)?;
        let check = reference_phase(j, &full, n, 0.1 * REFERENCE_RTOL)?;
        Ok(Reference {
            phase,
            check,
            wall_s: t0.elapsed().as_secs_f64(),
        })
    }
}

/// The budget of the joint model `j` at free parameters `x` (internal, fit order); `scale`
/// is the covariance scale (the fitted sigma's square, or 1). The Fisher matrix is `J^T J`
/// over every whitened row at `x`, the priors' rows included: the fit's own at its optimum.
pub fn budget(j: &Joint<'_>, x: &[f64], scale: f64) -> Result<ModelBudget> {
    let r = Reference::at(j, x)?;
    budget_with(j, x, scale, &r)
}

/// [`budget`] against a reference already solved at `x` (another arm's budget at the same
/// estimate, e.g. the rungs of analysis::auto_arm).
pub fn budget_with(
    j: &Joint<'_>,
    x: &[f64],
    scale: f64,
    reference: &Reference,
) -> Result<ModelBudget> {
    let t0 = std::time::Instant::now();
    let n = j.n();
    let k = x.len();
    if k == 0 {
        return Err(Error::msg("the model-error budget needs free parameters"));
    }
    if reference.phase.len() != n || reference.check.len() != n {
        return Err(Error::msg(
            "the model-error budget's reference was solved on other samples",
        ));
    }
    let full = j.full(x);
    let m_arm = j.model::<f64>(&full, n)?;
    let (_, jac_all) = j.jacobian(x, n)?;
    let mut fisher = DMatrix::<f64>::zeros(k, k);
    for row in &jac_all {
        for a in 0..k {
            for b in 0..k {
                fisher[(a, b)] += row[a] * row[b];
            }
        }
    }
    let chol = fisher
        .cholesky()
        .ok_or_else(|| Error::msg("the Fisher matrix is singular: no model-error budget"))?;
    let jac = &jac_all[..n];
    let (m_ref, m_chk) = (&reference.phase, &reference.check);
    let d: Vec<f64> = m_ref.iter().zip(&m_arm).map(|(r, a)| r - a).collect();
    let dc: Vec<f64> = m_chk.iter().zip(m_ref).map(|(c, r)| c - r).collect();
    let (chi2, chi2_fit, shift) = response(j, jac, &chol, &d, scale);
    let (chi2_r, _, shift_r) = response(j, jac, &chol, &dc, scale);
    let cov_diag: Vec<f64> = {
        let inv = chol.inverse();
        (0..k)
            .map(|a| (scale * inv[(a, a)]).max(0.0).sqrt())
            .collect()
    };
    let mut bias_sigma = BTreeMap::new();
    let mut bias = BTreeMap::new();
    let (mut worst, mut worst_b) = (String::new(), 0.0f64);
    let mut ref_max = 0.0f64;
    for (a, p) in j.free.iter().enumerate() {
        let b = shift[a] / cov_diag[a];
        let natural = if p.is_log() {
            shift[a] * p.natural(full[p.index()])
        } else {
            shift[a]
        };
        bias_sigma.insert(p.name().to_string(), b);
        bias.insert(p.name().to_string(), natural);
        if b.abs() > worst_b.abs() || worst.is_empty() {
            worst = p.name().to_string();
            worst_b = b;
        }
        ref_max = ref_max.max((shift_r[a] / cov_diag[a]).abs());
    }
    let max_abs = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (name, v) in [
        ("model_error_chi2", chi2),
        ("model_error_chi2_fitted", chi2_fit),
        ("reference_error_chi2", chi2_r),
        ("worst_bias_sigma", worst_b),
        ("reference_bias_sigma_max", ref_max),
    ] {
        if !v.is_finite() {
            return Err(Error::msg(format!(
                "the model-error budget's {name} is not finite ({v}): the reference or the arm left its domain"
            )));
        }
    }
    Ok(ModelBudget {
        reference: format!("dop853 rtol {REFERENCE_RTOL:e}"),
        reference_rtol: REFERENCE_RTOL,
        model_error_chi2: chi2,
        model_error_chi2_fitted: chi2_fit,
        model_error_max_abs_rad: max_abs,
        limited: worst_b.abs() > BIAS_LIMIT_SIGMA || chi2_fit > CHI2_LIMIT,
        bias_sigma,
        bias,
        worst,
        worst_bias_sigma: worst_b,
        reference_check_rtol: 0.1 * REFERENCE_RTOL,
        reference_error_chi2: chi2_r,
        reference_bias_sigma_max: ref_max,
        wall_s: reference.wall_s + t0.elapsed().as_secs_f64(),
    })
}
