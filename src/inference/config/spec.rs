//! Fit specs (TOML): the system, the data source, the forward model, the optimiser, the
//! audit and the landscape. Unknown keys are rejected; every choice is deserialised into
//! its enum (a bad value names the file, the line and the key), and [`FitPlan::parse`]
//! checks the values together and resolves them into the [`FitPlan`] the instrument runs:
//! no string is matched after parsing.

use crate::error::{Error, Result};
use crate::inference::model::forward::{Entry, MAX_FORWARD_PARAMS};
use crate::inference::model::likelihood::Param;
use crate::inference::model::priors::Prior;
use crate::inference::model::rates::{Chebyshev, LogSpan, Mlp, PowerLaw, Rate, RateModel};
use crate::inference::solve::optimise::Optimiser;
use crate::maps::chain::WindowRule;
use crate::physics::system::System;
use crate::physics::units::{PhaseKind, Physical};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::Path;
use std::str::FromStr;

choice!(
    /// Where the phase history comes from.
    DataSource {
        /// Synthesised by the DOP853 truth with the injected force law.
        Truth = "truth",
        /// A CSV file.
        File = "file",
    }
);

choice!(
    /// How the trial rate enters the forward model.
    EntryKind {
        Shift = "shift",
        Generator = "generator",
        Direct = "direct",
    }
);

choice!(
    /// Where the shift's semi-major axis is taken.
    ShiftA {
        Start = "start",
        Average = "average",
        Split = "split",
    }
);

choice!(
    /// The rate family.
    RateFamily {
        PowerLaw = "power-law",
        Chebyshev = "chebyshev",
        Mlp = "mlp",
    }
);

choice!(
    /// How gradients are taken.
    GradientMode {
        /// Forward-mode AD up to [`MAX_FORWARD_PARAMS`] parameters, else the adjoint sweep.
        Auto = "auto",
        Forward = "forward",
        Adjoint = "adjoint",
    }
);

choice!(
    /// The unit system of the spec's binary and its phase history (SPEC 6).
    UnitSystem {
        /// G = c = M = 1, lengths in r0, times in sqrt(r0^3/M) (SPEC 1).
        Code = "code",
        /// Total mass in solar masses, times in seconds.
        Physical = "physical",
    }
);

choice!(
    /// A vacuum (nuisance) parameter that the likelihood fit may free (SPEC 6).
    VacuumName {
        /// The phase offset (rad, of the history's phase).
        Phi0 = "phi0",
        /// The ratio of the model's time unit to the data's (the initial orbital frequency).
        TimeScale = "time_scale",
        /// The radiation-reaction coupling (the chirp mass).
        Eps = "eps",
    }
);

/// Optimisers joined by `+` (at least one): the first from every start, each later one from
/// the best result so far.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Method(Vec<Optimiser>);

impl Method {
    /// The optimiser run from every start.
    pub fn first(&self) -> Optimiser {
        self.0[0]
    }
    /// The optimisers run after it, each from the best result so far.
    pub fn polish(&self) -> &[Optimiser] {
        &self.0[1..]
    }
    /// Every optimiser in order.
    pub fn stages(&self) -> &[Optimiser] {
        &self.0
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.0.iter().map(|o| o.name()).collect();
        f.write_str(&names.join("+"))
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        s.split('+')
            .map(|m| {
                Optimiser::deserialize(serde::de::value::StrDeserializer::<
                    serde::de::value::Error,
                >::new(m))
                .map_err(|_| {
                    format!("{s:?}: expected optimisers joined by '+': lm, lbfgs, gradient-descent, nelder-mead (e.g. \"lm\", \"nelder-mead+lbfgs\")")
                })
            })
            .collect::<std::result::Result<Vec<_>, _>>()
            .map(Method)
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

impl Serialize for Method {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FitSpec {
    /// Short name used for output files.
    pub name: String,
    #[serde(default)]
    pub system: SystemSpec,
    pub data: DataSpec,
    #[serde(default)]
    pub model: ModelSpec,
    #[serde(default)]
    pub fit: FitOptions,
    #[serde(default)]
    pub audit: AuditSpec,
    #[serde(default)]
    pub landscape: LandscapeSpec,
    /// White Gaussian phase noise (absent: noiseless data, the SPEC 2/5 protocol).
    #[serde(default)]
    pub noise: Option<NoiseSpec>,
    /// The vacuum's nuisance parameters (absent: all fixed at the system's values).
    #[serde(default)]
    pub vacuum: Option<VacuumSpec>,
    /// Priors of the sampled parameters (`sinfonia sample`), natural units; phi0 in rad of
    /// the history's phase.
    #[serde(default)]
    pub prior: Option<PriorSpec>,
    /// The samplers' settings.
    #[serde(default)]
    pub sampler: SamplerSpec,
    /// Injection–recovery campaigns (`sinfonia campaign`): the recovery mode.
    #[serde(default)]
    pub campaign: Option<CampaignSpec>,
}

/// One prior per sampled parameter (absent: the defaults of [`FitPlan::priors`]).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PriorSpec {
    #[serde(default)]
    pub kappa: Option<Prior>,
    #[serde(default)]
    pub p: Option<Prior>,
    #[serde(default)]
    pub phi0: Option<Prior>,
    #[serde(default)]
    pub time_scale: Option<Prior>,
    #[serde(default)]
    pub eps: Option<Prior>,
}

impl PriorSpec {
    /// The parameters' names, in the joint model's order.
    pub const NAMES: [&'static str; 5] = Param::NAMES;

    /// The given priors in the joint model's order (as [`Self::NAMES`]).
    pub fn in_order(&self) -> [Option<Prior>; 5] {
        [self.kappa, self.p, self.phi0, self.time_scale, self.eps]
    }
}

/// Settings of the ensemble and nested samplers.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerSpec {
    /// Ensemble walkers (0: four per parameter, at least 8).
    #[serde(default)]
    pub walkers: usize,
    /// Most ensemble steps.
    #[serde(default = "d_max_steps")]
    pub max_steps: usize,
    /// Run until the chain is this many autocorrelation times long.
    #[serde(default = "d_tau_multiple")]
    pub tau_multiple: f64,
    /// The walkers' start: a ball of this many Fisher sigmas about the fit.
    #[serde(default = "d_ball")]
    pub ball: f64,
    /// Nested sampling's live points.
    #[serde(default = "d_live")]
    pub live: usize,
    #[serde(default = "d_sampler_seed")]
    pub seed: u64,
}
fn d_max_steps() -> usize {
    4000
}
fn d_tau_multiple() -> f64 {
    50.0
}
fn d_ball() -> f64 {
    0.1
}
fn d_live() -> usize {
    200
}
fn d_sampler_seed() -> u64 {
    1
}
impl Default for SamplerSpec {
    fn default() -> Self {
        SamplerSpec {
            walkers: 0,
            max_steps: d_max_steps(),
            tau_multiple: d_tau_multiple(),
            ball: d_ball(),
            live: d_live(),
            seed: d_sampler_seed(),
        }
    }
}

/// The per-sample phase noise: a known sigma, the CSV's third column, or fitted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum SigmaSpec {
    /// Known per-sample sigma (rad of the history's phase).
    Value(f64),
    /// The CSV's `sigma` column.
    Column,
    /// A free parameter (maximum likelihood: the residuals' RMS).
    Fit,
}

impl<'de> Deserialize<'de> for SigmaSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            N(f64),
            S(String),
        }
        match Raw::deserialize(d)? {
            Raw::N(v) => Ok(SigmaSpec::Value(v)),
            Raw::S(s) if s == "column" => Ok(SigmaSpec::Column),
            Raw::S(s) if s == "fit" => Ok(SigmaSpec::Fit),
            Raw::S(s) => Err(serde::de::Error::custom(format!(
                "sigma {s:?}: expected a number (rad), \"column\" or \"fit\""
            ))),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// A number: the known per-sample sigma (rad, of the history's phase); `"column"`: the
    /// CSV's third column; `"fit"`: a free parameter.
    pub sigma: SigmaSpec,
    /// Seed of the noise added to synthesised data (source = truth).
    #[serde(default = "d_noise_seed")]
    pub seed: u64,
}
fn d_noise_seed() -> u64 {
    1
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VacuumSpec {
    /// The fitted vacuum parameters (any subset of phi0, time_scale, eps).
    #[serde(default)]
    pub free: Vec<VacuumName>,
    /// The phase offset (rad, of the history's phase): its value when fixed; when free the
    /// fit starts from the data's own offset.
    #[serde(default)]
    pub phi0: f64,
    #[serde(default = "d_phi0_bounds")]
    pub phi0_bounds: [f64; 2],
    /// The time scale s (model time = s x data time): value when fixed, start when free.
    #[serde(default = "d_one")]
    pub time_scale: f64,
    #[serde(default = "d_ts_bounds")]
    pub time_scale_bounds: [f64; 2],
    /// The coupling eps (default: the system's `nu (M/r0)^{5/2}`): value or start.
    #[serde(default)]
    pub eps: Option<f64>,
    /// Bounds on eps (default: 0.5 .. 2 x the system's).
    #[serde(default)]
    pub eps_bounds: Option<[f64; 2]>,
    /// Gaussian priors on the free vacuum parameters, centred on their values above
    /// (absent: flat within the bounds). Needs a known sigma.
    #[serde(default)]
    pub prior: Option<VacuumPrior>,
}

/// 1-sigma widths of the vacuum priors.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VacuumPrior {
    /// rad, of the history's phase.
    #[serde(default)]
    pub phi0: Option<f64>,
    /// Relative (of ln time_scale).
    #[serde(default)]
    pub time_scale: Option<f64>,
    /// Relative (of ln eps).
    #[serde(default)]
    pub eps: Option<f64>,
}
fn d_phi0_bounds() -> [f64; 2] {
    [-2.0 * std::f64::consts::PI, 2.0 * std::f64::consts::PI]
}
fn d_one() -> f64 {
    1.0
}
fn d_ts_bounds() -> [f64; 2] {
    [0.99, 1.01]
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    #[serde(default = "d_nu")]
    pub nu: f64,
    /// Initial separation in units of M (default 100; with physical units it may be given
    /// by `f_gw0` instead).
    #[serde(default)]
    pub r0: Option<f64>,
    /// Span as a fraction of t_coal.
    #[serde(default = "d_frac")]
    pub frac: f64,
    /// `code` (SPEC 1) or `physical` (SPEC 6: `mass` in solar masses, times in seconds).
    #[serde(default = "d_units")]
    pub units: UnitSystem,
    /// Total mass in solar masses (physical units).
    #[serde(default)]
    pub mass: Option<f64>,
    /// Initial GW frequency in Hz (physical units; instead of r0).
    #[serde(default)]
    pub f_gw0: Option<f64>,
}
fn d_units() -> UnitSystem {
    UnitSystem::Code
}
fn d_nu() -> f64 {
    0.25
}
fn d_r0() -> f64 {
    100.0
}
fn d_frac() -> f64 {
    0.9
}
impl Default for SystemSpec {
    fn default() -> Self {
        SystemSpec {
            nu: d_nu(),
            r0: None,
            frac: d_frac(),
            units: d_units(),
            mass: None,
            f_gw0: None,
        }
    }
}

/// Where the phase history comes from.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// `truth`: synthesised by the DOP853 truth with the force law below; `file`: a CSV.
    pub source: DataSource,
    /// Injected drag amplitude (source = truth); 0 for the vacuum.
    #[serde(default)]
    pub kappa: f64,
    /// Injected drag exponent.
    #[serde(default = "d_p")]
    pub p: f64,
    /// Injected radial term (out-of-class control).
    #[serde(default)]
    pub beta: f64,
    /// Truth tolerance.
    #[serde(default = "d_rtol")]
    pub rtol: f64,
    /// Sampling step of the synthesised history, in units of T_isco.
    #[serde(default = "d_dt")]
    pub dt_isco: f64,
    /// CSV path (source = file), relative to the spec file.
    #[serde(default)]
    pub file: Option<String>,
    /// The history's phase: `orbital` or `gw` (twice the orbital phase). Default: orbital
    /// in code units, gw in physical units.
    #[serde(default)]
    pub phase: Option<PhaseKind>,
}
fn d_p() -> f64 {
    1.0
}
fn d_rtol() -> f64 {
    1e-13
}
fn d_dt() -> f64 {
    0.25
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Forward-model arm (a J2 id, e.g. `j2-exp`, `j2-exp1`, `j2-exp+proj`, a J1 id
    /// `j1-taylor7+proj`, or a J2K id `j2k-d8+proj` with nelder-mead; ignored for
    /// entry = direct).
    #[serde(default = "d_arm")]
    pub arm: String,
    /// Window rule: `orbit`, `isco`, `<k>orbit`, or a number.
    #[serde(default = "d_window")]
    pub window: String,
    /// Rate family: `power-law` (theta = (ln kappa, p)); free functions of `ln a` (shift
    /// entry only): `chebyshev` (log-rate Chebyshev series), `mlp` (tanh MLP log-rate).
    #[serde(default = "d_rate")]
    pub rate: RateFamily,
    /// Chebyshev coefficients (2 ..= 6).
    #[serde(default = "d_coefficients")]
    pub coefficients: usize,
    /// MLP hidden width (1 ..= 64; 2 + 3 x hidden weights).
    #[serde(default = "d_hidden")]
    pub hidden: usize,
    /// Seed of the MLP's hidden-layer draw.
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// Scale of the MLP's initial output weights (0: the start is exactly the power law).
    #[serde(default = "d_init_scale")]
    pub init_scale: f64,
    /// The MLP's weight prior on its output weights, `v_j ~ N(0, tau^2)` (not the output
    /// bias and power-law skip), minimised with the residuals against the residual scale
    /// (the noise sigma, else the vacuum floor): a number is `tau` (0: none); `"evidence"`
    /// chooses `tau` by the Laplace evidence (MacKay's fixed point `1/tau^2 = gamma /
    /// sum v_j^2`, `gamma` the number of output weights the data determine, each update
    /// followed by a re-fit; the instrument).
    #[serde(default = "d_weight_prior")]
    pub weight_prior: WeightPriorSpec,
    /// The MLP's input weights and biases: `N(theta_start, input_prior^2)`, anchored at the
    /// seeded draw (0: none; [`crate::inference::model::rates::PriorGroup`]).
    #[serde(default = "d_input_prior")]
    pub input_prior: f64,
    /// Model choice for a free rate: the sizes (Chebyshev coefficients or MLP hidden units)
    /// to fit besides the spec's own, each ranked by the Bayesian information criterion in
    /// the report (empty: no scan).
    #[serde(default)]
    pub scan: Vec<usize>,
    /// Separations `[a_min, a_max]` a free rate is defined on (held constant outside).
    #[serde(default = "d_a_span")]
    pub a_span: [f64; 2],
    /// How the trial rate enters: `shift` (secular shift along the flux lock after each
    /// window), `generator` (the trial force inside chi1), `direct` (the trial force inside
    /// the DOP853 force law). Unset: `generator` for the power law, `shift` for free rates
    /// and J2K arms (which admit only the shift), resolved by [`FitSpec::parse`].
    #[serde(default = "d_entry")]
    pub entry: EntryKind,
    /// Where the shift's semi-major axis is taken: `start` (window start, the paper),
    /// `average` (mean of start and end), or `split`: half the shift before the window at
    /// its start's a, half after it at its end's a (removes the shift's leading cross term).
    #[serde(default = "d_shift_a")]
    pub shift_a: ShiftA,
    /// Truth tolerance for entry = direct.
    #[serde(default = "d_direct_rtol")]
    pub direct_rtol: f64,
}
fn d_arm() -> String {
    "j2-exp".into()
}
fn d_window() -> String {
    "orbit".into()
}
fn d_rate() -> RateFamily {
    RateFamily::PowerLaw
}
fn d_coefficients() -> usize {
    5
}
fn d_hidden() -> usize {
    8
}
fn d_seed() -> u64 {
    1
}
fn d_init_scale() -> f64 {
    0.1
}
fn d_weight_prior() -> WeightPriorSpec {
    WeightPriorSpec::Scale(3.0)
}
fn d_input_prior() -> f64 {
    crate::inference::model::rates::INPUT_SCALE
}

/// `model.weight_prior`: a fixed prior scale, or one chosen by the evidence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WeightPriorSpec {
    /// `tau` (0: no prior).
    Scale(f64),
    /// `tau` by the Laplace evidence, started from 3.
    Evidence,
}

impl WeightPriorSpec {
    /// The starting `tau` (the fixed one, or the evidence's start).
    pub fn tau(&self) -> f64 {
        match self {
            WeightPriorSpec::Scale(t) => *t,
            WeightPriorSpec::Evidence => 3.0,
        }
    }
}

impl Serialize for WeightPriorSpec {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            WeightPriorSpec::Scale(t) => s.serialize_f64(*t),
            WeightPriorSpec::Evidence => s.serialize_str("evidence"),
        }
    }
}

impl<'de> Deserialize<'de> for WeightPriorSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = WeightPriorSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a prior scale (a number >= 0) or \"evidence\"")
            }
            fn visit_f64<E: serde::de::Error>(self, x: f64) -> std::result::Result<Self::Value, E> {
                Ok(WeightPriorSpec::Scale(x))
            }
            fn visit_i64<E: serde::de::Error>(self, x: i64) -> std::result::Result<Self::Value, E> {
                Ok(WeightPriorSpec::Scale(x as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, x: u64) -> std::result::Result<Self::Value, E> {
                Ok(WeightPriorSpec::Scale(x as f64))
            }
            fn visit_str<E: serde::de::Error>(
                self,
                x: &str,
            ) -> std::result::Result<Self::Value, E> {
                match x {
                    "evidence" => Ok(WeightPriorSpec::Evidence),
                    other => Err(E::invalid_value(serde::de::Unexpected::Str(other), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}
fn d_a_span() -> [f64; 2] {
    [0.55, 1.0]
}
/// The default entry as deserialised; [`FitSpec::parse`] resolves an unset entry by the rate
/// and the arm ([`FitSpec::default_entry`]).
fn d_entry() -> EntryKind {
    EntryKind::Generator
}
fn d_shift_a() -> ShiftA {
    ShiftA::Start
}
fn d_direct_rtol() -> f64 {
    1e-12
}
impl Default for ModelSpec {
    fn default() -> Self {
        ModelSpec {
            arm: d_arm(),
            window: d_window(),
            rate: d_rate(),
            coefficients: d_coefficients(),
            hidden: d_hidden(),
            seed: d_seed(),
            init_scale: d_init_scale(),
            weight_prior: d_weight_prior(),
            input_prior: d_input_prior(),
            scan: Vec::new(),
            a_span: d_a_span(),
            entry: d_entry(),
            shift_a: d_shift_a(),
            direct_rtol: d_direct_rtol(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FitOptions {
    /// Optimisers joined by `+`: the first runs from every start (in parallel), each later one
    /// from the best result so far. `lm` (Levenberg–Marquardt on the residual vector with its
    /// exact AD Jacobian), `lbfgs` (L-BFGS with exact AD gradients), `nelder-mead`
    /// (derivative-free), `gradient-descent`
    /// (steepest descent with the exact gradients). E.g. `lm`, `nelder-mead+lbfgs`,
    /// `lbfgs+lm` (a first-order descent with a Gauss–Newton finish). Free rates take every
    /// method (LM's Jacobian by forward mode, up to 8 parameters per pass); their starts are the
    /// initial rates `-kappa a^-(p+1)` of `starts`.
    #[serde(default = "d_method")]
    pub method: Method,
    /// Starts `[kappa, p]` (exactly two numbers each).
    #[serde(default = "d_starts", deserialize_with = "de_starts")]
    pub starts: Vec<[f64; 2]>,
    #[serde(default = "d_kb")]
    pub kappa_bounds: [f64; 2],
    #[serde(default = "d_pb")]
    pub p_bounds: [f64; 2],
    /// Nelder–Mead iterations per start.
    #[serde(default = "d_nm_iters")]
    pub nm_iters: u64,
    /// L-BFGS iterations.
    #[serde(default = "d_lbfgs_iters")]
    pub lbfgs_iters: u64,
    /// Levenberg–Marquardt iterations.
    #[serde(default = "d_lm_iters")]
    pub lm_iters: u64,
    /// Levenberg–Marquardt stops when an accepted step lowers the sum of squares by less
    /// than this, relative (or moves theta by less than 1e-9).
    #[serde(default = "d_lm_ftol")]
    pub lm_ftol: f64,
    /// Free rates: LM has converged when an accepted step moves the recovered `ln(-Edot)` by
    /// less than this anywhere on the rate's span (the function converges where an
    /// over-complete MLP's weights need not).
    #[serde(default = "d_rate_tol")]
    pub rate_tol: f64,
    /// Gradient-descent iterations.
    #[serde(default = "d_gd_iters")]
    pub gd_iters: u64,
    /// Gradients: `auto` (forward-mode AD up to 6 parameters, else the adjoint sweep),
    /// `forward`, `adjoint` (shift entry only).
    #[serde(default = "d_gradient")]
    pub gradient: GradientMode,
    /// Free rates: every parameter within `[-param_bound, param_bound]`.
    #[serde(default = "d_param_bound")]
    pub param_bound: f64,
    /// Free rates: fit the best power law (a line in ln a, by Levenberg–Marquardt) from each
    /// start first, and start the free rate exactly as that law (the MLP's output weights at
    /// zero, Chebyshev's higher coefficients at zero).
    #[serde(default = "d_true")]
    pub line_start: bool,
}
fn d_true() -> bool {
    true
}
/// Starts as written: each exactly `[kappa, p]` (a third value is an error, not dropped).
fn de_starts<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Vec<[f64; 2]>, D::Error> {
    let v: Vec<Vec<f64>> = Vec::deserialize(d)?;
    v.into_iter()
        .map(|s| {
            <[f64; 2]>::try_from(s.as_slice()).map_err(|_| {
                serde::de::Error::custom(format!(
                    "each start is [kappa, p]: {s:?} has {} values",
                    s.len()
                ))
            })
        })
        .collect()
}
fn d_gd_iters() -> u64 {
    100
}
fn d_gradient() -> GradientMode {
    GradientMode::Auto
}
fn d_param_bound() -> f64 {
    100.0
}
fn d_rate_tol() -> f64 {
    1e-5
}
fn d_lm_ftol() -> f64 {
    1e-12
}
fn d_lm_iters() -> u64 {
    30
}
fn d_method() -> Method {
    Method(vec![Optimiser::Lm])
}
fn d_starts() -> Vec<[f64; 2]> {
    vec![[2e-8, 0.5], [5e-8, 1.5], [1e-8, 2.0]]
}
fn d_kb() -> [f64; 2] {
    [1e-14, 1e-4]
}
fn d_pb() -> [f64; 2] {
    [-60.0, 60.0]
}
fn d_nm_iters() -> u64 {
    150
}
fn d_lbfgs_iters() -> u64 {
    40
}
impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            method: d_method(),
            starts: d_starts(),
            kappa_bounds: d_kb(),
            p_bounds: d_pb(),
            nm_iters: d_nm_iters(),
            lbfgs_iters: d_lbfgs_iters(),
            lm_iters: d_lm_iters(),
            lm_ftol: d_lm_ftol(),
            rate_tol: d_rate_tol(),
            gd_iters: d_gd_iters(),
            gradient: d_gradient(),
            param_bound: d_param_bound(),
            line_start: true,
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AuditSpec {
    /// Residual / floor above which a fit is out of class.
    #[serde(default = "d_ratio")]
    pub ratio_max: f64,
    /// Physical range of p (a drag falls off with r; dynamical friction and gas drag sit in
    /// roughly -1 .. 5).
    #[serde(default = "d_pphys")]
    pub p_physical: [f64; 2],
    /// Signal / floor below which the data show no significant drag (null).
    #[serde(default = "d_null")]
    pub null_ratio: f64,
    /// The largest vacuum floor (rad RMS) of a model that may assert a null: above it the
    /// model cannot resolve a drag of a few floors, and the verdict is `inconclusive`. The
    /// default 0.1 rad lets a null exclude drags above ~`null_ratio` x 0.1 = 0.3 rad RMS,
    /// a tenth of the paper's injection (3.36 rad RMS, 9.3 rad by the end), and passes the
    /// paper's own exp1@orbit model (floor 2.85e-2 rad) with a margin of 3.5.
    #[serde(default = "d_floor_max")]
    pub floor_max_rad: f64,
    /// Tolerance of the physical range of p, relative to each end's magnitude (at least 1):
    /// a fit at `p_physical[1] (1 + p_tol)` is still physical. The default 0.01 sits above
    /// the recovered p's error on the shipped injections (1.4e-3 at p = 1, 1.2e-4 at p = 6).
    #[serde(default = "d_p_tol")]
    pub p_tol: f64,
    /// With noise: the likelihood ratio's significance (sigma) below which the verdict is
    /// `null` (no significant drag).
    #[serde(default = "d_five")]
    pub detect_sigma: f64,
    /// With a known sigma: how many standard deviations of the chi^2 distribution,
    /// `sqrt(2 / dof)`, chi^2/dof may lie above 1 before the class is rejected.
    #[serde(default = "d_five")]
    pub chi2_sigma: f64,
    /// With vacuum priors: the largest pull (prior sigmas) a fitted vacuum parameter may
    /// take before the class is rejected (the data demand a vacuum the prior excludes).
    #[serde(default = "d_five")]
    pub prior_pull_max: f64,
}
fn d_five() -> f64 {
    5.0
}
fn d_floor_max() -> f64 {
    0.1
}
fn d_p_tol() -> f64 {
    0.01
}
fn d_ratio() -> f64 {
    3.0
}
fn d_pphys() -> [f64; 2] {
    [-2.0, 6.0]
}
fn d_null() -> f64 {
    3.0
}
impl Default for AuditSpec {
    fn default() -> Self {
        AuditSpec {
            ratio_max: d_ratio(),
            p_physical: d_pphys(),
            null_ratio: d_null(),
            floor_max_rad: d_floor_max(),
            p_tol: d_p_tol(),
            detect_sigma: d_five(),
            chi2_sigma: d_five(),
            prior_pull_max: d_five(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LandscapeSpec {
    /// kappa range (log-spaced).
    #[serde(default = "d_lk")]
    pub kappa: [f64; 2],
    /// p range (linear).
    #[serde(default = "d_lp")]
    pub p: [f64; 2],
    /// Grid `[n_kappa, n_p]`.
    #[serde(default = "d_grid")]
    pub grid: [usize; 2],
}
fn d_lk() -> [f64; 2] {
    [1e-8, 1e-7]
}
fn d_lp() -> [f64; 2] {
    [0.0, 2.0]
}
fn d_grid() -> [usize; 2] {
    [21, 21]
}
impl Default for LandscapeSpec {
    fn default() -> Self {
        LandscapeSpec {
            kappa: d_lk(),
            p: d_lp(),
            grid: d_grid(),
        }
    }
}

/// Most samples of a synthesised history.
const MAX_ROWS: f64 = 5e7;
/// Largest MLP initial weight scale (see the check in [`FitSpec::plan`]).
const MAX_INIT_SCALE: f64 = 10.0;
/// Most starts a spec may list (each runs a whole optimiser).
const MAX_STARTS: usize = 1000;
/// Largest fit-spec file read.
const MAX_SPEC_BYTES: u64 = 1 << 20;
/// Most windows (an upper bound) of one forward-model evaluation.
const MAX_WINDOWS: f64 = 1e6;
/// Sizes a landscape grid may take along each axis.
pub const GRID_SIZES: std::ops::RangeInclusive<usize> = 2..=400;

/// Whether a landscape grid `[n_kappa, n_p]` is within [`GRID_SIZES`].
pub fn grid_ok(grid: [usize; 2]) -> bool {
    grid.iter().all(|n| GRID_SIZES.contains(n))
}

/// The injected force of synthesised data.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Injection {
    pub kappa: f64,
    pub p: f64,
    pub beta: f64,
}

/// Where the phase history comes from, resolved.
#[derive(Clone, Debug)]
pub enum DataPlan {
    /// Synthesised by the DOP853 truth with this force.
    Truth(Injection),
    /// A CSV file, relative to the spec's directory.
    File(String),
}

/// A validated spec with every choice resolved into the type that runs it.
#[derive(Clone, Debug)]
pub struct FitPlan {
    /// The spec as written (its numbers: tolerances, iterations, bounds, audit, landscape).
    pub spec: FitSpec,
    pub sys: System,
    /// End of the span (`system.frac` t_coal).
    pub t_end: f64,
    pub data: DataPlan,
    pub rule: WindowRule,
    pub entry: Entry,
    /// The vacuum arm's id (`None`: the direct DOP853 model, which has no map).
    pub arm: Option<String>,
    pub rate: Rate,
    /// Gradients by the adjoint sweep (otherwise forward-mode AD).
    pub adjoint: bool,
    /// The starts `[kappa, p]` within the bounds (at least one).
    pub starts: Vec<[f64; 2]>,
    /// What the plan dropped or will ignore (e.g. starts outside the bounds): for stderr.
    pub warnings: Vec<String>,
    /// The binary in physical units (`system.units = "physical"`).
    pub physical: Option<Physical>,
    /// The history's phase (orbital or GW).
    pub phase: PhaseKind,
    /// The likelihood mode (`[noise]` or free vacuum parameters), resolved.
    pub likelihood: Option<LikelihoodPlan>,
    /// A free rate's known white noise (`[noise]` with a sigma, the vacuum fixed).
    pub free_noise: Option<FreeNoise>,
}

/// Known white noise on a free-rate fit's data: seeded draws added to synthesised data; the
/// residual scale of the weight prior and of the credible band.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreeNoise {
    /// Per-sample sigma, rad of orbital phase.
    pub sigma: f64,
    pub seed: u64,
}

/// How the per-sample sigma is known, in rad of orbital phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SigmaPlan {
    Known(f64),
    Column,
    Fitted,
}

/// One vacuum parameter of the likelihood fit: its value (fixed) or start (free) and bounds,
/// in code units and orbital phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VacuumParam {
    pub free: bool,
    pub value: f64,
    pub bounds: [f64; 2],
    /// The Gaussian prior's 1-sigma width (internal form: rad for phi0, relative for the
    /// others), centred on `value`.
    pub prior: Option<f64>,
}

/// The likelihood mode: the noise model and the vacuum's nuisance parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LikelihoodPlan {
    pub sigma: SigmaPlan,
    /// Seed of the noise added to synthesised data.
    pub seed: u64,
    /// Whether the spec has a `[noise]` table (otherwise sigma is fitted).
    pub noisy: bool,
    pub phi0: VacuumParam,
    pub time_scale: VacuumParam,
    pub eps: VacuumParam,
}

impl LikelihoodPlan {
    /// Whether any vacuum parameter is free.
    pub fn vacuum_free(&self) -> bool {
        self.phi0.free || self.time_scale.free || self.eps.free
    }
}

impl FitPlan {
    /// Read, validate and resolve a spec file.
    pub fn read(path: &Path) -> Result<Self> {
        // a spec is a page of TOML: refuse a huge file before parsing it
        if let Ok(m) = std::fs::metadata(path) {
            if m.len() > MAX_SPEC_BYTES {
                return Err(Error::msg(format!(
                    "{}: a fit spec of {} bytes (limit {MAX_SPEC_BYTES}): not a fit spec?",
                    path.display(),
                    m.len()
                )));
            }
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::msg(format!("cannot read fit spec {}: {e}", path.display())))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parse, validate and resolve spec text; `source` names it in messages.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        FitSpec::parse(text, source)?.plan(source)
    }

    /// The data file the plan reads, resolved against the spec's directory (none for
    /// synthesised data).
    pub fn data_file(&self, spec_dir: &Path) -> Option<std::path::PathBuf> {
        match &self.data {
            DataPlan::File(f) => Some(spec_dir.join(f)),
            DataPlan::Truth(_) => None,
        }
    }

    /// The spec's name (used for output files).
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The optimisers.
    pub fn method(&self) -> &Method {
        &self.spec.fit.method
    }

    /// The forward model's name in reports: the arm id, or `dop853` for the direct model.
    pub fn arm_label(&self) -> &str {
        self.arm.as_deref().unwrap_or("dop853")
    }

    /// The priors of the sampled parameters, in the joint model's order (kappa, p, phi0,
    /// time_scale, eps; natural units, phi0 in orbital rad); `None` for a parameter that is
    /// not sampled (a fixed vacuum parameter, or a prior `dist = "fixed"`, whose value then
    /// replaces the plan's). Defaults: kappa log-uniform and p uniform over the fit's
    /// bounds; a free vacuum parameter normal about its value with its `[vacuum.prior]`
    /// width where given (truncated to its bounds), else uniform over its bounds.
    pub fn priors(&self) -> Result<[Option<Prior>; 5]> {
        let Some(lp) = &self.likelihood else {
            return Err(Error::msg(format!(
                "{}: sampling needs the likelihood mode: add [noise] with a known sigma (and [vacuum] free = [...])",
                self.name()
            )));
        };
        if lp.sigma == SigmaPlan::Fitted {
            return Err(Error::msg(format!(
                "{}: sampling needs a known sigma: [noise] sigma = a number or \"column\"",
                self.name()
            )));
        }
        let per = self.phase.per_orbital();
        let given = self.spec.prior.unwrap_or_default();
        let fit = &self.spec.fit;
        let vac = |v: &VacuumParam, rel: bool| -> Option<Prior> {
            v.free.then(|| match v.prior {
                Some(w) => Prior::Normal {
                    mean: v.value,
                    sigma: if rel { w * v.value } else { w },
                    min: Some(v.bounds[0]),
                    max: Some(v.bounds[1]),
                },
                None => Prior::Uniform {
                    min: v.bounds[0],
                    max: v.bounds[1],
                },
            })
        };
        let defaults = [
            Some(Prior::LogUniform {
                min: fit.kappa_bounds[0],
                max: fit.kappa_bounds[1],
            }),
            Some(Prior::Uniform {
                min: fit.p_bounds[0],
                max: fit.p_bounds[1],
            }),
            vac(&lp.phi0, false),
            vac(&lp.time_scale, true),
            vac(&lp.eps, true),
        ];
        let mut out = defaults;
        let frees = [true, true, lp.phi0.free, lp.time_scale.free, lp.eps.free];
        // each prior's own values were checked with the spec ([`FitSpec::plan`])
        for (k, g) in given.in_order().into_iter().enumerate() {
            let Some(mut pr) = g else { continue };
            if !frees[k] {
                return Err(Error::msg(format!(
                    "field `prior.{}`: the parameter is fixed: free it in vacuum.free",
                    PriorSpec::NAMES[k]
                )));
            }
            if k == 2 {
                pr = pr.scaled(1.0 / per);
            }
            out[k] = if pr.fixed().is_some() { None } else { Some(pr) };
        }
        Ok(out)
    }

    /// The fixed values that `dist = "fixed"` priors set (name order as [`Self::priors`]).
    pub fn fixed_by_prior(&self) -> [Option<f64>; 5] {
        let g = self.spec.prior.unwrap_or_default();
        let per = self.phase.per_orbital();
        let mut out = g.in_order().map(|p| p.and_then(|p| p.fixed()));
        out[2] = out[2].map(|v| v / per);
        out
    }

    /// The start `[kappa, p]` whose power law is the line `ln(-Edot) = c0 + c1 x` on the
    /// rate's span (the inverse of [`LogSpan::line`]).
    pub fn start_of_line(&self, c0: f64, c1: f64) -> [f64; 2] {
        let (l0, l1) = (
            self.spec.model.a_span[0].ln(),
            self.spec.model.a_span[1].ln(),
        );
        let (m, h) = (0.5 * (l0 + l1), 0.5 * (l1 - l0));
        let p1 = -c1 / h;
        [(c0 + p1 * m).exp(), p1 - 1.0]
    }

    /// The start parameters of the plan's rate from a start `[kappa, p]`.
    pub fn start_theta(&self, start: [f64; 2]) -> Vec<f64> {
        let [kappa, p] = start;
        match self.rate {
            Rate::PowerLaw => PowerLaw::theta(kappa, p).to_vec(),
            Rate::Chebyshev(m) => m.from_power_law(kappa, p),
            Rate::Mlp(m) => m.init(kappa, p, self.spec.model.seed, self.spec.model.init_scale),
        }
    }
}

/// The dotted key (`table.key`) that line `line` (1-based) of a TOML text sets, if any.
fn key_at(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?.trim();
    let (key, _) = here.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('[') || key.starts_with('#') {
        return None;
    }
    let table = lines[..line - 1].iter().rev().find_map(|l| {
        let l = l.trim();
        l.strip_prefix('[')
            .and_then(|r| r.split_once(']'))
            .map(|(t, _)| t.trim().to_string())
    });
    Some(match table {
        Some(t) => format!("{t}.{key}"),
        None => key.to_string(),
    })
}

impl FitSpec {
    /// Parse spec text (the schema only: keys, types and choices); `source` names it in
    /// messages. [`FitSpec::plan`] checks the values.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        let mut spec: FitSpec = Self::parse_schema(text, source)?;
        let given = toml::from_str::<toml::Table>(text)
            .ok()
            .and_then(|t| t.get("model")?.as_table()?.get("entry").cloned())
            .is_some();
        if !given {
            spec.model.entry = spec.default_entry();
        }
        Ok(spec)
    }

    fn parse_schema(text: &str, source: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(0);
            let msg = e.message().trim_end();
            // quote the offending line (it names the key and the value), unless the error
            // concerns the whole document (a missing field)
            let whole = msg.starts_with("missing field");
            let quoted = match e.span() {
                Some(s) if s.end - s.start < text.len() && line > 0 && !whole => text
                    .lines()
                    .nth(line - 1)
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .map(|l| format!(" (in `{l}`)"))
                    .unwrap_or_default(),
                _ => String::new(),
            };
            // a bad value: name its key as the validation messages do
            let field = match key_at(text, line) {
                Some(k) if !whole && !msg.starts_with("unknown field") => {
                    format!("field `{k}`: ")
                }
                _ => String::new(),
            };
            Error::File {
                file: source.into(),
                line,
                why: format!("{field}{msg}{quoted}"),
            }
        })
    }

    /// The rate family of the spec.
    pub fn rate_model(&self) -> Rate {
        let span = LogSpan {
            a_min: self.model.a_span[0],
            a_max: self.model.a_span[1],
        };
        match self.model.rate {
            RateFamily::PowerLaw => Rate::PowerLaw,
            RateFamily::Chebyshev => Rate::Chebyshev(Chebyshev {
                n: self.model.coefficients,
                span,
            }),
            RateFamily::Mlp => Rate::Mlp(Mlp {
                hidden: self.model.hidden,
                span,
            }),
        }
    }

    /// The entry of a spec without an `entry` line: `generator` for the power law, `shift`
    /// for free rates and J2K arms (the only entry they admit).
    pub fn default_entry(&self) -> EntryKind {
        if self.model.rate != RateFamily::PowerLaw || !self.arm_capabilities().generator_entry {
            EntryKind::Shift
        } else {
            EntryKind::Generator
        }
    }

    /// What the spec's arm takes in a fit, from the arm registry (an id no fit family claims
    /// is refused by the check of `model.arm`; until then it counts as differentiable).
    fn arm_capabilities(&self) -> crate::maps::registry::FitCapabilities {
        crate::maps::registry::fit_capabilities(&self.model.arm).unwrap_or(
            crate::maps::registry::FitCapabilities {
                differentiable: true,
                generator_entry: true,
            },
        )
    }

    /// The entry.
    pub fn entry_kind(&self) -> EntryKind {
        self.model.entry
    }

    /// How the trial rate enters the forward model.
    pub fn entry(&self) -> Entry {
        match (self.entry_kind(), self.model.shift_a) {
            (EntryKind::Shift, ShiftA::Split) => Entry::SplitShift,
            (EntryKind::Shift, a) => Entry::Shift {
                average_a: a == ShiftA::Average,
            },
            (EntryKind::Generator, _) => Entry::Generator,
            (EntryKind::Direct, _) => Entry::Direct {
                rtol: self.model.direct_rtol,
            },
        }
    }

    /// The starts within the bounds.
    pub fn starts_in_bounds(&self) -> Vec<[f64; 2]> {
        let ([k0, k1], [p0, p1]) = (self.fit.kappa_bounds, self.fit.p_bounds);
        self.fit
            .starts
            .iter()
            .filter(|s| s[0] >= k0 && s[0] <= k1 && s[1] >= p0 && s[1] <= p1)
            .copied()
            .collect()
    }

    /// The system of the spec.
    pub fn system(&self) -> Result<System> {
        System::new(self.system.nu, self.r0()?)
    }

    /// The initial separation (M): `system.r0`, or from `system.f_gw0` in physical units.
    pub fn r0(&self) -> Result<f64> {
        match (self.system.r0, self.physical()?) {
            (Some(r), _) => Ok(r),
            (None, Some(p)) => Ok(p.r0),
            (None, None) => Ok(d_r0()),
        }
    }

    /// The binary in physical units (`None` in code units).
    pub fn physical(&self) -> Result<Option<Physical>> {
        let s = &self.system;
        let bad = |f: &str, why: &str| Err(Error::msg(format!("field `system.{f}`: {why}")));
        match s.units {
            UnitSystem::Code => {
                if s.mass.is_some() || s.f_gw0.is_some() {
                    return bad(
                        if s.mass.is_some() { "mass" } else { "f_gw0" },
                        "physical quantities need units = \"physical\"",
                    );
                }
                Ok(None)
            }
            UnitSystem::Physical => {
                let Some(m) = s.mass else {
                    return bad(
                        "mass",
                        "units = \"physical\" needs the total mass in solar masses",
                    );
                };
                Ok(Some(match (s.r0, s.f_gw0) {
                    (Some(_), Some(_)) => {
                        return bad("f_gw0", "give r0 or f_gw0, not both");
                    }
                    (_, Some(f)) => Physical::from_f_gw0(m, s.nu, f)?,
                    (r, None) => Physical::new(m, s.nu, r.unwrap_or(d_r0()))?,
                }))
            }
        }
    }

    /// The history's phase.
    pub fn phase_kind(&self) -> PhaseKind {
        self.data.phase.unwrap_or(match self.system.units {
            UnitSystem::Code => PhaseKind::Orbital,
            UnitSystem::Physical => PhaseKind::Gw,
        })
    }

    /// Check the values together and resolve them into a plan; `src` names the spec.
    pub fn plan(self, src: &str) -> Result<FitPlan> {
        let b = Bad(src);
        let sys = self.checked_system(&b)?;
        let data = self.data_plan(&b)?;
        self.check_model(&b)?;
        let (rate, adjoint) = self.rate_plan(&b)?;
        self.check_arm(&b)?;
        let (t_end, rule) = self.span_plan(&b, &sys)?;
        let (starts, warnings) = self.starts_plan(&b)?;
        self.check_landscape(&b)?;
        self.check_audit(&b)?;
        let direct = self.entry_kind() == EntryKind::Direct;
        let entry = self.entry();
        let arm = (!direct).then(|| self.model.arm.clone());
        let physical = self.physical().map_err(|e| b.wrap(e))?;
        let phase = self.phase_kind();
        let (likelihood, free_noise) = self.noise_plan(&b, &sys, phase, &rate)?;
        self.check_prior(&b, likelihood.is_some())?;
        self.check_sampler(&b)?;
        if physical.is_none()
            && self.data.phase == Some(PhaseKind::Gw)
            && self.data.source == DataSource::Truth
        {
            return b.at(
                "data.phase",
                "\"gw\"".into(),
                "synthesised data in code units hold the orbital phase",
            );
        }
        Ok(FitPlan {
            spec: self,
            sys,
            t_end,
            data,
            rule,
            entry,
            arm,
            rate,
            adjoint,
            starts,
            warnings,
            physical,
            phase,
            likelihood,
            free_noise,
        })
    }

    /// The system, the spec's name (a plain file stem: it names files inside `--out`) and
    /// `system.frac`.
    fn checked_system(&self, b: &Bad) -> Result<System> {
        let sys = match self.system() {
            Ok(s) => s,
            Err(e) => {
                return b.at(
                    "system",
                    format!("nu {}, r0 {:?}", self.system.nu, self.system.r0),
                    &e.to_string(),
                )
            }
        };
        // the name becomes file names inside --out: a plain file stem, nothing else
        let n = &self.name;
        if n.is_empty()
            || n.starts_with('.')
            || n.len() > 100
            || !n
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        {
            return b.at(
                "name",
                format!("{n:?}"),
                "must be a plain file stem: 1-100 of A-Z a-z 0-9 - _ . , not starting with '.'",
            );
        }
        let f = self.system.frac;
        if !(f > 0.0 && f < 1.0) {
            return b.at("system.frac", f.to_string(), "must lie in (0, 1)");
        }
        Ok(sys)
    }

    /// The `[data]` section: the source, the injection, the truth's tolerances, the sampling.
    fn data_plan(&self, b: &Bad) -> Result<DataPlan> {
        let data = match (self.data.source, &self.data.file) {
            (DataSource::Truth, Some(f)) => {
                return b.at(
                    "data.file",
                    format!("{f:?}"),
                    "source = \"truth\" synthesises the data and would ignore the file: set source = \"file\" or remove file",
                )
            }
            (DataSource::Truth, None) => DataPlan::Truth(Injection {
                kappa: self.data.kappa,
                p: self.data.p,
                beta: self.data.beta,
            }),
            (DataSource::File, Some(f)) => DataPlan::File(f.clone()),
            (DataSource::File, None) => {
                return b.at(
                    "data.file",
                    "(missing)".into(),
                    "source = \"file\" needs a file",
                )
            }
        };
        for (name, v) in [
            ("data.kappa", self.data.kappa),
            ("data.beta", self.data.beta),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return b.at(name, v.to_string(), "must be finite and >= 0");
            }
        }
        if !self.data.p.is_finite() {
            return b.at("data.p", self.data.p.to_string(), "must be finite");
        }
        let min_rtol = crate::integrators::dop853::MIN_RTOL;
        for (name, v) in [
            ("data.rtol", self.data.rtol),
            ("model.direct_rtol", self.model.direct_rtol),
        ] {
            if !(v > min_rtol && v < 1e-3) {
                return b.at(
                    name,
                    format!("{v:e}"),
                    &format!("must lie in ({min_rtol:.2e}, 1e-3) (DOP853 in f64)"),
                );
            }
        }
        if !(self.data.dt_isco > 0.0 && self.data.dt_isco <= 4.0) {
            return b.at(
                "data.dt_isco",
                self.data.dt_isco.to_string(),
                "must lie in (0, 4] (the phase must advance by less than pi per row)",
            );
        }
        Ok(data)
    }

    /// The `[model]` section's rate family and sizes, and the free rates' `[fit]` tolerances.
    fn check_model(&self, b: &Bad) -> Result<()> {
        let entry_kind = self.entry_kind();
        let entry_name = format!("{:?}", entry_kind.name());
        let free = self.model.rate != RateFamily::PowerLaw;
        let shift = entry_kind == EntryKind::Shift;
        if free && !shift {
            return b.at(
                "model.entry",
                entry_name,
                "a free rate is no force law: it enters by the secular shift (entry = \"shift\")",
            );
        }
        if !(2..=6).contains(&self.model.coefficients) {
            return b.at(
                "model.coefficients",
                self.model.coefficients.to_string(),
                "must lie in 2 ..= 6",
            );
        }
        if !(1..=64).contains(&self.model.hidden) {
            return b.at(
                "model.hidden",
                self.model.hidden.to_string(),
                "must lie in 1 ..= 64",
            );
        }
        // the hidden layer's weights are drawn with this scale: past ~10 every tanh unit
        // saturates for every a in the span, and beyond f64's range the rate is not a number
        if !(self.model.init_scale >= 0.0 && self.model.init_scale <= MAX_INIT_SCALE) {
            return b.at(
                "model.init_scale",
                format!("{:e}", self.model.init_scale),
                &format!("must lie in [0, {MAX_INIT_SCALE}]"),
            );
        }
        if !(self.fit.rate_tol >= 0.0 && self.fit.rate_tol.is_finite()) {
            return b.at(
                "fit.rate_tol",
                format!("{:e}", self.fit.rate_tol),
                "must be finite and >= 0",
            );
        }
        if !(self.fit.lm_ftol >= 0.0 && self.fit.lm_ftol < 1.0) {
            return b.at(
                "fit.lm_ftol",
                format!("{:e}", self.fit.lm_ftol),
                "must lie in [0, 1)",
            );
        }
        for &k in &self.model.scan {
            let ok = match self.model.rate {
                RateFamily::Chebyshev => (2..=6).contains(&k),
                RateFamily::Mlp => (1..=64).contains(&k),
                _ => false,
            };
            if !ok || self.model.scan.len() > 16 {
                return b.at(
                    "model.scan",
                    format!("{:?}", self.model.scan),
                    "a free rate's sizes: Chebyshev coefficients in 2 ..= 6 or MLP hidden units in 1 ..= 64, at most 16 of them",
                );
            }
        }
        if let WeightPriorSpec::Scale(t) = self.model.weight_prior {
            if !(t >= 0.0 && t.is_finite()) {
                return b.at(
                    "model.weight_prior",
                    format!("{t:e}"),
                    "must be finite and >= 0 (0: no prior), or \"evidence\"",
                );
            }
        }
        if !(self.model.input_prior >= 0.0 && self.model.input_prior.is_finite()) {
            return b.at(
                "model.input_prior",
                format!("{:e}", self.model.input_prior),
                "must be finite and >= 0 (0: no prior)",
            );
        }
        let [a0, a1] = self.model.a_span;
        if !(a0 > 0.0 && a1 > a0 && a1.is_finite()) {
            return b.at(
                "model.a_span",
                format!("[{a0}, {a1}]"),
                "need 0 < a_min < a_max",
            );
        }
        if self.fit.gradient == GradientMode::Adjoint && !shift {
            return b.at(
                "fit.gradient",
                "\"adjoint\"".into(),
                "the adjoint sweep needs entry = \"shift\"",
            );
        }
        Ok(())
    }

    /// The rate model and its gradient: whether the adjoint sweep computes it.
    fn rate_plan(&self, b: &Bad) -> Result<(Rate, bool)> {
        let rate = self.rate_model();
        let n_params = rate.n_params();
        if self.fit.gradient == GradientMode::Forward && n_params > MAX_FORWARD_PARAMS {
            return b.at(
                "fit.gradient",
                "\"forward\"".into(),
                &format!("forward-mode AD takes at most {MAX_FORWARD_PARAMS} parameters; this rate has {n_params}: use \"adjoint\" or \"auto\""),
            );
        }
        let adjoint = match self.fit.gradient {
            GradientMode::Adjoint => true,
            GradientMode::Forward => false,
            GradientMode::Auto => n_params > MAX_FORWARD_PARAMS,
        };
        if !(self.fit.param_bound > 0.0 && self.fit.param_bound.is_finite()) {
            return b.at(
                "fit.param_bound",
                self.fit.param_bound.to_string(),
                "must be finite and > 0",
            );
        }
        Ok((rate, adjoint))
    }

    /// The arm: a fit family of the registry, with what it takes (entry, optimisers).
    fn check_arm(&self, b: &Bad) -> Result<()> {
        let entry_kind = self.entry_kind();
        let direct = entry_kind == EntryKind::Direct;
        let arm = self.model.arm.as_str();
        let method = &self.fit.method;
        let method_name = format!("{:?}", method.to_string());
        if !direct && !crate::maps::registry::is_fit_id(arm) {
            return b.at(
                "model.arm",
                format!("{:?}", self.model.arm),
                &format!(
                    "unknown arm; forward models use {}",
                    crate::maps::registry::known_ids(true)
                ),
            );
        }
        let caps = self.arm_capabilities();
        if !caps.generator_entry && entry_kind == EntryKind::Generator {
            return b.at("model.entry", "\"generator\"".into(), &format!("{arm}'s map is trained on the vacuum: the trial rate enters by the shift (entry = \"shift\")"));
        }
        if !caps.differentiable && method.stages().iter().any(|m| *m != Optimiser::NelderMead) {
            return b.at(
                "fit.method",
                method_name,
                &format!("{arm} has no AD derivatives: use \"nelder-mead\""),
            );
        }
        Ok(())
    }

    /// The span and the window rule, with the bounds on rows and windows per evaluation.
    fn span_plan(&self, b: &Bad, sys: &System) -> Result<(f64, WindowRule)> {
        let f = self.system.frac;
        if !(sys.t_coal.is_finite() && sys.t_isco > 0.0) {
            return b.at(
                "system.r0",
                format!("{:e}", sys.r0),
                "too large: the coalescence time or the ISCO period is not representable in f64",
            );
        }
        let t_end = sys.t_end(f);
        let count = crate::error::large;
        let rows = t_end / (self.data.dt_isco * sys.t_isco);
        if !(rows <= MAX_ROWS) {
            return b.at(
                "data.dt_isco",
                format!("{:e}", self.data.dt_isco),
                &format!("the span 0 .. {t_end:e} would be sampled at {} rows (limit {MAX_ROWS:.0e}); raise data.dt_isco or lower system.frac", count(rows)),
            );
        }
        let rule = match WindowRule::parse(&self.model.window, sys) {
            Err(e) => {
                return b.at(
                    "model.window",
                    format!("{:?}", self.model.window),
                    &e.to_string(),
                )
            }
            Ok(rule) => rule,
        };
        // an upper bound: no window is shorter than the ISCO orbit
        let h_min = match rule {
            WindowRule::Fixed(h) => h,
            WindowRule::Orbits(k) => k * sys.t_isco,
        };
        let n = t_end / h_min;
        if !(n <= MAX_WINDOWS) {
            return b.at(
                "model.window",
                format!("{:?}", self.model.window),
                &format!("the span could take up to {} windows per model evaluation (limit {MAX_WINDOWS:.0e}); use a longer window", count(n)),
            );
        }
        Ok((t_end, rule))
    }

    /// The fit's bounds and starts (those outside the bounds dropped, with a warning).
    fn starts_plan(&self, b: &Bad) -> Result<(Vec<[f64; 2]>, Vec<String>)> {
        let src = b.0;
        let [k0, k1] = self.fit.kappa_bounds;
        if !(k0 > 0.0 && k1 > k0 && k1.is_finite()) {
            return b.at(
                "fit.kappa_bounds",
                format!("[{k0}, {k1}]"),
                "need 0 < lower < upper",
            );
        }
        let [p0, p1] = self.fit.p_bounds;
        if !(p1 > p0 && p0.is_finite() && p1.is_finite()) {
            return b.at(
                "fit.p_bounds",
                format!("[{p0}, {p1}]"),
                "need lower < upper, finite",
            );
        }
        if let Some(s) = self
            .fit
            .starts
            .iter()
            .find(|s| !s.iter().all(|v| v.is_finite()))
        {
            return b.at("fit.starts", format!("{s:?}"), "every start must be finite");
        }
        if self.fit.starts.is_empty() {
            return b.at("fit.starts", "[]".into(), "need at least one start");
        }
        if self.fit.starts.len() > MAX_STARTS {
            return b.at(
                "fit.starts",
                format!("{} starts", self.fit.starts.len()),
                &format!("at most {MAX_STARTS}: each start runs a whole optimiser"),
            );
        }
        let starts = self.starts_in_bounds();
        if starts.is_empty() {
            return b.at(
                "fit.starts",
                format!("{:?}", self.fit.starts),
                "the bounds exclude every start",
            );
        }
        let mut warnings = Vec::new();
        let dropped: Vec<_> = self
            .fit
            .starts
            .iter()
            .filter(|s| !starts.contains(s))
            .collect();
        if !dropped.is_empty() {
            warnings.push(format!(
                "{src}: fit.starts {dropped:?} lie outside the bounds (kappa {:?}, p {:?}) and are dropped; {} start(s) remain",
                self.fit.kappa_bounds,
                self.fit.p_bounds,
                starts.len()
            ));
        }
        Ok((starts, warnings))
    }

    /// The `[landscape]` section.
    fn check_landscape(&self, b: &Bad) -> Result<()> {
        let [lk0, lk1] = self.landscape.kappa;
        if !(lk0 > 0.0 && lk1 > lk0 && lk1.is_finite()) {
            return b.at(
                "landscape.kappa",
                format!("[{lk0}, {lk1}]"),
                "need 0 < lower < upper",
            );
        }
        let [lp0, lp1] = self.landscape.p;
        if !(lp1 > lp0 && lp0.is_finite() && lp1.is_finite()) {
            return b.at(
                "landscape.p",
                format!("[{lp0}, {lp1}]"),
                "need lower < upper, finite",
            );
        }
        let [g0, g1] = self.landscape.grid;
        if !grid_ok(self.landscape.grid) {
            return b.at(
                "landscape.grid",
                format!("[{g0}, {g1}]"),
                &format!("each size in {GRID_SIZES:?}"),
            );
        }
        Ok(())
    }

    /// The `[audit]` section.
    fn check_audit(&self, b: &Bad) -> Result<()> {
        let [pp0, pp1] = self.audit.p_physical;
        if !(pp0 < pp1 && pp0.is_finite() && pp1.is_finite()) {
            return b.at(
                "audit.p_physical",
                format!("[{pp0}, {pp1}]"),
                "need lower < upper, finite",
            );
        }
        let finite_pos = |v: f64| v > 0.0 && v.is_finite();
        if !finite_pos(self.audit.ratio_max) || !finite_pos(self.audit.null_ratio) {
            return b.at(
                "audit",
                format!(
                    "ratio_max {}, null_ratio {}",
                    self.audit.ratio_max, self.audit.null_ratio
                ),
                "must be finite and > 0",
            );
        }
        if !finite_pos(self.audit.floor_max_rad) {
            return b.at(
                "audit.floor_max_rad",
                self.audit.floor_max_rad.to_string(),
                "must be finite and > 0",
            );
        }
        for (name, v) in [
            ("audit.detect_sigma", self.audit.detect_sigma),
            ("audit.chi2_sigma", self.audit.chi2_sigma),
            ("audit.prior_pull_max", self.audit.prior_pull_max),
        ] {
            if !finite_pos(v) {
                return b.at(name, v.to_string(), "must be finite and > 0");
            }
        }
        if !(self.audit.p_tol >= 0.0 && self.audit.p_tol < 1.0) {
            return b.at(
                "audit.p_tol",
                self.audit.p_tol.to_string(),
                "must lie in [0, 1)",
            );
        }
        Ok(())
    }

    /// The noise: the likelihood plan (`[noise]`, free `[vacuum]` parameters), or a free
    /// rate's known white noise; the likelihood mode's requirements of the rate and the arm.
    fn noise_plan(
        &self,
        b: &Bad,
        sys: &System,
        phase: PhaseKind,
        rate: &Rate,
    ) -> Result<(Option<LikelihoodPlan>, Option<FreeNoise>)> {
        let entry_kind = self.entry_kind();
        let entry_name = format!("{:?}", entry_kind.name());
        let direct = entry_kind == EntryKind::Direct;
        let mut likelihood = match self.likelihood_plan(sys, phase) {
            Ok(l) => l,
            Err(e) => return Err(b.wrap(e)),
        };
        // a free rate with a known white noise (vacuum fixed) is a weighted least-squares
        // fit: the noise is the residual scale of its weight prior and of its credible band
        let mut free_noise = None;
        if let (true, Some(lp)) = (rate.is_free(), &likelihood) {
            if let (SigmaPlan::Known(sig), false) = (lp.sigma, lp.vacuum_free()) {
                free_noise = Some(FreeNoise {
                    sigma: sig,
                    seed: lp.seed,
                });
                likelihood = None;
            }
        }
        if likelihood.is_some() {
            let why = if rate.is_free() {
                Some((
                    "model.rate",
                    format!("{:?}", self.model.rate.name()),
                    "a free rate takes a known noise sigma with the vacuum fixed; the likelihood mode with a fitted sigma or free [vacuum] parameters fits the power law",
                ))
            } else if direct {
                Some(("model.entry", entry_name.clone(), "the likelihood mode needs exact derivatives: entry = \"generator\" or \"shift\""))
            } else if !self.arm_capabilities().differentiable {
                Some((
                    "model.arm",
                    format!("{:?}", self.model.arm),
                    "the likelihood mode needs exact derivatives: an arm that chains with dual numbers (j2, j1, the learned j2/j1/j0 arms)",
                ))
            } else {
                None
            };
            if let Some((f, v, w)) = why {
                return b.at(f, v, w);
            }
        }
        Ok((likelihood, free_noise))
    }

    /// The `[prior]` section: only with the likelihood, each given prior's own values.
    fn check_prior(&self, b: &Bad, likelihood: bool) -> Result<()> {
        if self.prior.is_some() && !likelihood {
            return b.at(
                "prior",
                "(given)".into(),
                "priors are for sampling the likelihood: add [noise] (and [vacuum] free)",
            );
        }
        if let Some(g) = &self.prior {
            // each given prior's own values (finite, ordered, with mass), before any work
            for (name, pr) in PriorSpec::NAMES.iter().zip(g.in_order()) {
                if let Some(pr) = pr {
                    pr.check(name).map_err(|e| b.wrap(e))?;
                }
            }
        }
        Ok(())
    }

    /// The `[sampler]` section.
    fn check_sampler(&self, b: &Bad) -> Result<()> {
        let sm = &self.sampler;
        if !(sm.tau_multiple.is_finite() && sm.tau_multiple > 0.0)
            || !(sm.ball.is_finite() && sm.ball > 0.0)
            || sm.max_steps == 0
            || sm.max_steps > 10_000_000
            || !(sm.live >= 10 && sm.live <= 100_000)
            || sm.walkers > 100_000
            || (sm.walkers != 0 && sm.walkers < 4)
        {
            return b.at(
                "sampler",
                format!(
                    "walkers {}, max_steps {}, tau_multiple {}, ball {}, live {}",
                    sm.walkers, sm.max_steps, sm.tau_multiple, sm.ball, sm.live
                ),
                "need walkers 0 (auto) or 4 ..= 1e5, max_steps 1 ..= 1e7, tau_multiple > 0, ball > 0, live 10 ..= 1e5",
            );
        }
        Ok(())
    }

    /// The likelihood plan (`None`: no `[noise]` and no free vacuum parameter), converted to
    /// code units and orbital phase.
    fn likelihood_plan(&self, sys: &System, phase: PhaseKind) -> Result<Option<LikelihoodPlan>> {
        let vac = self.vacuum.clone();
        let free_any = vac.as_ref().is_some_and(|v| !v.free.is_empty());
        if self.noise.is_none() && !free_any {
            if let Some(v) = &vac {
                if v.eps.is_some() || v.phi0 != 0.0 || v.time_scale != 1.0 {
                    return Err(Error::msg(
                        "field `vacuum`: fixed vacuum values other than the system's need the likelihood mode: add [noise] or free a parameter",
                    ));
                }
            }
            return Ok(None);
        }
        let per = phase.per_orbital();
        let sigma = match self.noise.as_ref().map(|n| n.sigma) {
            None | Some(SigmaSpec::Fit) => SigmaPlan::Fitted,
            Some(SigmaSpec::Column) => {
                if self.data.source == DataSource::Truth {
                    return Err(Error::msg(
                        "field `noise.sigma` = \"column\": synthesised data (source = \"truth\") have no sigma column; give a number",
                    ));
                }
                SigmaPlan::Column
            }
            Some(SigmaSpec::Value(v)) => {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::msg(format!(
                        "field `noise.sigma` = {v}: must be finite and > 0 (rad)"
                    )));
                }
                SigmaPlan::Known(v / per)
            }
        };
        let v = vac.unwrap_or(VacuumSpec {
            free: Vec::new(),
            phi0: 0.0,
            phi0_bounds: d_phi0_bounds(),
            time_scale: 1.0,
            time_scale_bounds: d_ts_bounds(),
            eps: None,
            eps_bounds: None,
            prior: None,
        });
        let is_free = |n: VacuumName| v.free.contains(&n);
        let check = |name: &str, value: f64, b: [f64; 2], positive: bool| -> Result<()> {
            if !(b[0] < b[1] && b[0].is_finite() && b[1].is_finite()) || (positive && b[0] <= 0.0) {
                return Err(Error::msg(format!(
                    "field `vacuum.{name}_bounds` = [{}, {}]: need {}lower < upper, finite",
                    b[0],
                    b[1],
                    if positive { "0 < " } else { "" }
                )));
            }
            if !(value >= b[0] && value <= b[1]) {
                return Err(Error::msg(format!(
                    "field `vacuum.{name}` = {value}: outside its bounds [{}, {}]",
                    b[0], b[1]
                )));
            }
            Ok(())
        };
        let eps = v.eps.unwrap_or(sys.eps);
        let eps_b = v.eps_bounds.unwrap_or([0.5 * sys.eps, 2.0 * sys.eps]);
        check("phi0", v.phi0, v.phi0_bounds, false)?;
        check("time_scale", v.time_scale, v.time_scale_bounds, true)?;
        check("eps", eps, eps_b, true)?;
        let pr = v.prior.unwrap_or(VacuumPrior {
            phi0: None,
            time_scale: None,
            eps: None,
        });
        for (name, w, free) in [
            ("phi0", pr.phi0, is_free(VacuumName::Phi0)),
            ("time_scale", pr.time_scale, is_free(VacuumName::TimeScale)),
            ("eps", pr.eps, is_free(VacuumName::Eps)),
        ] {
            let Some(w) = w else { continue };
            if !(w.is_finite() && w > 0.0) {
                return Err(Error::msg(format!(
                    "field `vacuum.prior.{name}` = {w}: a prior width must be finite and > 0"
                )));
            }
            if !free {
                return Err(Error::msg(format!(
                    "field `vacuum.prior.{name}`: a prior on a fixed parameter does nothing: free it in vacuum.free or drop the prior"
                )));
            }
            if sigma == SigmaPlan::Fitted {
                return Err(Error::msg(format!(
                    "field `vacuum.prior.{name}`: priors need a known sigma ([noise] sigma = a number or \"column\")"
                )));
            }
        }
        Ok(Some(LikelihoodPlan {
            sigma,
            seed: self.noise.as_ref().map_or(d_noise_seed(), |n| n.seed),
            noisy: self.noise.is_some(),
            phi0: VacuumParam {
                free: is_free(VacuumName::Phi0),
                value: v.phi0 / per,
                bounds: [v.phi0_bounds[0] / per, v.phi0_bounds[1] / per],
                prior: pr.phi0.map(|w| w / per),
            },
            time_scale: VacuumParam {
                free: is_free(VacuumName::TimeScale),
                value: v.time_scale,
                bounds: v.time_scale_bounds,
                prior: pr.time_scale,
            },
            eps: VacuumParam {
                free: is_free(VacuumName::Eps),
                value: eps,
                bounds: eps_b,
                prior: pr.eps,
            },
        }))
    }
}

/// How each injection is recovered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The joint fit and its Fisher (Laplace) covariance: a Gaussian posterior.
    Fast,
    /// The ensemble sampler (`sinfonia sample`'s): the truth's rank among the samples.
    Full,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Fast => "fast",
            Mode::Full => "full",
        }
    }
}

/// The optional `[campaign]` table of a fit spec.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    /// `fast` (default) or `full`.
    #[serde(default)]
    pub mode: Option<Mode>,
}

/// The spec file's name in error messages: `FILE: field `F` = V: why`.
struct Bad<'a>(&'a str);

impl Bad<'_> {
    /// The error of field `field` holding `value`.
    fn at<T>(&self, field: &str, value: String, why: &str) -> Result<T> {
        Err(Error::msg(format!(
            "{}: field `{field}` = {value}: {why}",
            self.0
        )))
    }
    /// An error found by a helper, prefixed with the file.
    fn wrap(&self, e: impl std::fmt::Display) -> Error {
        Error::msg(format!("{}: {e}", self.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const MIN: &str = "name = \"t\"\n[data]\nsource = \"truth\"\nkappa = 3e-8\n";

    #[test]
    fn minimal_spec_parses_with_defaults() {
        let s = FitSpec::parse(MIN, "t.toml").unwrap();
        assert_eq!(s.model.arm, "j2-exp");
        assert_eq!(s.model.window, "orbit");
        assert_eq!(s.fit.starts.len(), 3);
    }

    #[test]
    fn unknown_keys_are_rejected_with_the_line() {
        let text = format!("{MIN}colour = 3\n");
        let e = FitSpec::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains("t.toml:5") && e.contains("colour"), "{e}");
    }

    #[test]
    fn bounds_that_exclude_every_start_are_rejected() {
        let text = format!("{MIN}[fit]\nstarts = [[1e-3, 1.0]]\n");
        let e = FitPlan::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains("exclude every start"), "{e}");
    }

    #[test]
    fn nothing_is_dropped_silently() {
        // a third value in a start is an error, not dropped
        let text = format!("{MIN}[fit]\nstarts = [[3e-8, 1.0, 2.0]]\n");
        let e = FitPlan::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains("fit.starts") && e.contains("3 values"), "{e}");
        // a start outside the bounds: dropped with a warning naming it
        let text = format!("{MIN}[fit]\nstarts = [[2e-8, 0.5], [1e-3, 1.0]]\n");
        let p = FitPlan::parse(&text, "t.toml").unwrap();
        assert_eq!(p.starts, vec![[2e-8, 0.5]]);
        assert!(
            p.warnings.len() == 1 && p.warnings[0].contains("[[0.001, 1.0]]"),
            "{:?}",
            p.warnings
        );
        // a file with source = "truth" would be ignored: an error
        let text = MIN.replace("source = \"truth\"", "source = \"truth\"\nfile = \"x.csv\"");
        let e = FitPlan::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains("data.file"), "{e}");
    }

    #[test]
    fn the_default_entry_is_the_generator_for_the_power_law() {
        let p = FitPlan::parse(MIN, "t.toml").unwrap();
        assert_eq!(p.entry, Entry::Generator);
        let free = format!("{MIN}[model]\nrate = \"chebyshev\"\n[fit]\nmethod = \"lbfgs\"\n");
        assert_eq!(
            FitPlan::parse(&free, "t.toml").unwrap().spec.model.entry,
            EntryKind::Shift
        );
        let shift = format!("{MIN}[model]\nentry = \"shift\"\n");
        assert!(matches!(
            FitPlan::parse(&shift, "t.toml").unwrap().entry,
            Entry::Shift { .. }
        ));
    }

    #[test]
    fn bad_values_name_the_field() {
        for (extra, field) in [
            ("[system]\nfrac = 1.5\n", "system.frac"),
            ("[model]\nentry = \"sideways\"\n", "model.entry"),
            ("[model]\nwindow = \"-1\"\n", "model.window"),
            ("[fit]\nkappa_bounds = [1e-5, 1e-9]\n", "fit.kappa_bounds"),
            ("[model]\nrate = \"spline\"\n", "model.rate"),
            (
                "[model]\nrate = \"mlp\"\nentry = \"generator\"\n",
                "model.entry",
            ),
            (
                "[model]\nrate = \"chebyshev\"\ncoefficients = 9\n",
                "model.coefficients",
            ),
            (
                "[model]\nrate = \"mlp\"\n[fit]\nmethod = \"lbfgs\"\ngradient = \"forward\"\n",
                "fit.gradient",
            ),
            (
                "[model]\nrate = \"chebyshev\"\n[fit]\nlm_ftol = 2.0\n",
                "fit.lm_ftol",
            ),
            (
                "[model]\nrate = \"chebyshev\"\n[fit]\nrate_tol = -1.0\n",
                "fit.rate_tol",
            ),
            (
                "[model]\nrate = \"chebyshev\"\nscan = [2, 9]\n",
                "model.scan",
            ),
            ("[model]\nrate = \"power-law\"\nscan = [2]\n", "model.scan"),
            (
                "[model]\nrate = \"mlp\"\nweight_prior = -3.0\n",
                "model.weight_prior",
            ),
            (
                "[model]\nrate = \"mlp\"\nweight_prior = \"evidance\"\n",
                "weight_prior",
            ),
            (
                "[model]\nrate = \"mlp\"\ninput_prior = -1.0\n",
                "model.input_prior",
            ),
            ("[model]\na_span = [1.0, 0.5]\n", "model.a_span"),
            // a prior's values are checked with the spec, not first when a campaign draws
            (
                "[noise]\nsigma = 1e-2\n[prior]\nkappa = { dist = \"log-uniform\", min = nan, max = 6e-6 }\n",
                "prior.kappa",
            ),
            (
                "[noise]\nsigma = 1e-2\n[prior]\np = { dist = \"uniform\", min = 2.0, max = 1.0 }\n",
                "prior.p",
            ),
        ] {
            let e = FitPlan::parse(&format!("{MIN}{extra}"), "t.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(field), "{extra}: {e}");
        }
    }

    #[test]
    fn bad_choices_name_the_file_line_and_key() {
        for (extra, line, field) in [
            ("[model]\nentry = \"sideways\"\n", 6, "model.entry"),
            ("[fit]\nmethod = \"lm+newton\"\n", 6, "fit.method"),
            ("[fit]\ngradient = \"reverse\"\n", 6, "fit.gradient"),
            ("[model]\nshift_a = \"end\"\n", 6, "model.shift_a"),
        ] {
            let e = FitPlan::parse(&format!("{MIN}{extra}"), "t.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("t.toml:{line}")) && e.contains(field),
                "{extra}: {e}"
            );
        }
        let e = FitPlan::parse(&MIN.replace("truth", "disk"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml:3") && e.contains("data.source"), "{e}");
    }

    #[test]
    fn the_plan_resolves_every_choice() {
        let text = format!("{MIN}[model]\nentry = \"shift\"\nshift_a = \"split\"\n[fit]\nmethod = \"nelder-mead+lbfgs\"\nstarts = [[1e-3, 1.0], [2e-8, 1.0]]\n");
        let p = FitPlan::parse(&text, "t.toml").unwrap();
        assert_eq!(p.entry, Entry::SplitShift);
        assert_eq!(p.method().first(), Optimiser::NelderMead);
        assert_eq!(p.method().polish(), &[Optimiser::Lbfgs]);
        assert_eq!(p.method().to_string(), "nelder-mead+lbfgs");
        assert_eq!(p.starts, vec![[2e-8, 1.0]]);
        assert_eq!(p.arm_label(), "j2-exp");
        assert!(!p.adjoint);
    }
}
