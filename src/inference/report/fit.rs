//! The fit report: data, what the instrument found (estimates, floors, audits, verdict,
//! optimiser runs, a free rate's table and band); the CLI formats it, `--json` writes it.

use crate::inference::config::plan::Injection;
use crate::inference::report::likelihood::{LikelihoodReport, ResidualSeries};
use serde::Serialize;

/// One optimiser run as reported: its start and result as `(kappa, p)` (a free rate: its
/// start's initial power law, and its effective power law over the rate's domain), and the
/// parameters themselves.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub method: String,
    pub start_kappa: f64,
    pub start_p: f64,
    pub kappa: f64,
    pub p: f64,
    pub rms_rad: f64,
    pub iterations: u64,
    /// This run's own cost and gradient evaluations.
    pub evaluations: u64,
    pub status: String,
    /// Whether the run stopped by its own convergence test (not at its iteration limit).
    pub converged: bool,
    /// A data-adapted start (the retry when the given starts stay far above the floor).
    pub adapted: bool,
    /// The final parameters (internal parameterisation).
    pub theta: Vec<f64>,
}

/// Result of a fit: what the user reads and what the JSON holds.
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub spec: String,
    pub data_source: String,
    pub arm: String,
    pub window: String,
    pub entry: String,
    pub rate: String,
    pub method: String,
    pub kappa: f64,
    pub p: f64,
    pub residual_rms_rad: f64,
    /// The same forward model (vacuum) against the vacuum truth.
    pub floor_rms_rad: f64,
    /// The same model at the fitted parameters against the truth of the fitted force (power
    /// law, physical fits): the floor the residual is audited against when larger.
    pub floor_at_fit_rms_rad: Option<f64>,
    /// The vacuum model against the data: how much the data depart from the vacuum.
    pub signal_rms_rad: f64,
    pub ratio: f64,
    pub physical: bool,
    /// Whether the best run converged (not stopped at its iteration limit).
    pub converged: bool,
    pub verdict: String,
    pub reasons: Vec<String>,
    pub injection: Option<Injection>,
    pub kappa_rel_err: Option<f64>,
    pub p_rel_err: Option<f64>,
    /// Residuals of the fitted model (its unmasked window endpoints); the key `windows` is
    /// kept for the shipped JSON.
    #[serde(rename = "windows")]
    pub residuals: usize,
    /// Cost evaluations and gradient evaluations in all: the runs' own counts (which add
    /// up to `evaluations + gradient_evaluations`) plus, for a free rate, the gradients
    /// timed for its cost.
    pub evaluations: u64,
    pub gradient_evaluations: u64,
    pub failed_evaluations: u64,
    pub last_failure: Option<String>,
    pub wall_s: f64,
    pub wall_truth_s: f64,
    pub starts: Vec<RunReport>,
    pub polish: Option<RunReport>,
    /// The fitted parameters (internal parameterisation; power law: (ln kappa, p)).
    pub theta: Vec<f64>,
    /// Free rates: the recovered rate over the swept span, and the gradient's cost.
    pub free_rate: Option<FreeRateReport>,
    /// The likelihood mode (noise, free vacuum parameters): estimates with errors, the
    /// correlation matrix, chi^2/dof, the likelihood ratio against the vacuum-only fit.
    #[serde(flatten)]
    pub likelihood: Option<LikelihoodReport>,
    /// The likelihood fits' residuals at every sample (for plots; not in the JSON).
    #[serde(skip)]
    pub series: Option<ResidualSeries>,
}

/// One row of the recovered-rate table.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RateRow {
    pub a: f64,
    pub edot: f64,
    /// The injection's circular-orbit rate: the drag's `-kappa a^-(p+1)` plus an environment
    /// force's `F . v` on the circle of radius a (None where the data are not synthesised).
    pub edot_injected: Option<f64>,
    /// `edot / edot_injected` (None where the injection is unknown or zero).
    pub ratio: Option<f64>,
    /// The credible band's ends (`edot_lo <= edot <= edot_hi`; see [`Band`]).
    pub edot_lo: f64,
    pub edot_hi: f64,
}

/// The recovered rate's credible band: the Laplace approximation about the fit. The
/// parameters' covariance is `s^2 (J^T J + W)^-1` (`J` the exact Jacobian of the residuals,
/// `W` the weight prior's), mapped to `ln(-Edot(a))` by its gradient; the band is
/// `Edot exp(-+ z sd)`, `z` the normal quantile of `level`.
#[derive(Clone, Debug, Serialize)]
pub struct Band {
    pub level: f64,
    /// The residual scale `s` (rad) and where it comes from.
    pub scale_rad: f64,
    pub scale_from: String,
    /// Curvature directions below 1e-12 of the largest, left out (unconstrained).
    pub unconstrained_directions: usize,
    /// Fraction of the table rows over the central 80% of the swept span whose injected
    /// rate lies inside the band (where the injection is known).
    pub covers_injection_inner: Option<f64>,
}

/// One size of a free rate's model-choice scan.
#[derive(Clone, Debug, Serialize)]
pub struct ScanRow {
    /// Chebyshev coefficients or MLP hidden units.
    pub size: usize,
    pub n_params: usize,
    pub residual_rms_rad: f64,
    /// Bayesian information criterion (lower is preferred): `RSS / s^2 + k ln n`, `s` the
    /// residual scale (`analysis::free_rate::residual_scale`).
    pub bic: f64,
    pub converged: bool,
    /// Max |recovered / injected - 1| over the central 80% of the swept span (where known).
    pub max_abs_ratio_err_inner: Option<f64>,
}

/// The model-choice scan: every size fitted by the spec's method, ranked by the BIC.
#[derive(Clone, Debug, Serialize)]
pub struct ModelChoice {
    pub criterion: String,
    pub rows: Vec<ScanRow>,
    /// The size the criterion prefers.
    pub preferred: usize,
}

/// The recovered free rate and what it cost.
#[derive(Clone, Debug, Serialize)]
pub struct FreeRateReport {
    pub family: String,
    pub n_params: usize,
    /// Separations the fitted model sweeps (its window endpoints).
    pub swept_a: [f64; 2],
    /// The rate's own domain.
    pub a_span: [f64; 2],
    /// Max |ratio - 1| over the swept span (where the injection is known and nonzero).
    pub max_abs_ratio_err: Option<f64>,
    /// The same over the central 80% of the swept span in ln a (the ends, the first and
    /// last orbits, carry the least phase leverage).
    pub max_abs_ratio_err_inner: Option<f64>,
    /// Local exponent `p_eff = -dln(-Edot)/dln a - 1` over the swept span: [min, max].
    pub p_eff_range: [f64; 2],
    /// Max `|Edot| / (3e-8 a^-2)` over the swept span (the paper's injection as the unit).
    pub max_rate_over_paper: f64,
    /// Gradient mode used: `forward(N)` or `adjoint`.
    pub gradient: String,
    /// Median wall time of one forward model (f64) and one gradient, and their ratio.
    pub forward_wall_s: f64,
    pub gradient_wall_s: f64,
    pub gradient_cost_ratio: f64,
    /// The other mode's cost ratio where both apply (forward-mode AD up to 6 parameters).
    pub alt_gradient: Option<(String, f64)>,
    /// Median wall time of the full residual Jacobian (LM's forward-mode passes, in
    /// parallel) and its ratio to one forward model.
    pub jacobian_wall_s: f64,
    pub jacobian_cost_ratio: f64,
    /// The fit's Bayesian information criterion (see [`ScanRow::bic`]).
    pub bic: f64,
    pub band: Band,
    /// The model-choice scan (`model.scan`), if asked for.
    pub model_choice: Option<ModelChoice>,
    /// The output-weight prior chosen by the evidence (`model.weight_prior = "evidence"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evidence: Option<EvidenceReport>,
    pub table: Vec<RateRow>,
    /// Where the table was written (set by the CLI).
    pub table_path: Option<String>,
}

impl FreeRateReport {
    /// CSV `a,edot,edot_lo,edot_hi,edot_injected,ratio` (empty fields where unknown; the
    /// band at the level in the JSON report, 90% by default).
    pub fn to_csv(&self) -> String {
        let mut s = String::from("a,edot,edot_lo,edot_hi,edot_injected,ratio\n");
        let o = |x: Option<f64>| x.map(|v| format!("{v:.10e}")).unwrap_or_default();
        for r in &self.table {
            s.push_str(&format!(
                "{:.10e},{:.10e},{:.10e},{:.10e},{},{}\n",
                r.a,
                r.edot,
                r.edot_lo,
                r.edot_hi,
                o(r.edot_injected),
                o(r.ratio)
            ));
        }
        s
    }
}

/// The output-weight prior chosen by the Laplace evidence (`model.weight_prior =
/// "evidence"`).
#[derive(Clone, Debug, Serialize)]
pub struct EvidenceReport {
    /// The chosen `tau` of `v_j ~ N(0, tau^2)`.
    pub tau: f64,
    /// The number of output weights the data determine, `gamma = sum_j (1 - alpha
    /// Sigma_jj)` (`alpha = 1 / tau^2`, `Sigma` the posterior covariance).
    pub gamma: f64,
    pub n_output: usize,
    /// `tau` after each re-fit (the first: the spec's start).
    pub tau_history: Vec<f64>,
    /// The last update moved `tau` by less than 10%.
    pub converged: bool,
}
