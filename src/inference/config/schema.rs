//! The fit spec's schema (TOML): one typed section per table, unknown keys rejected, every
//! choice deserialised into its enum, and the domain defaults of every key. Values are
//! checked together, and resolved into the plan the workflows run, by `FitSpec::plan` in the
//! `spec` module beside this one.

use crate::inference::model::likelihood::{Param, NP};
use crate::inference::model::priors::Prior;
use crate::inference::sampling::SamplerKind;
use crate::inference::solve::optimise::Optimiser;
use crate::physics::environment::{Environment, Medium, Ostriker};
use crate::physics::units::PhaseKind;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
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
        /// Forward-mode AD up to [`MAX_FORWARD_PARAMS`](crate::inference::model::forward::MAX_FORWARD_PARAMS) parameters, else the adjoint sweep.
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
        /// The line-of-sight acceleration a_los (code units, 1 / T_u; SPEC 7).
        Accel = "accel",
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

/// One prior per sampled parameter (absent: the defaults of `FitPlan::priors`).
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
    /// The line-of-sight acceleration (code units, 1 / T_u).
    #[serde(default)]
    pub accel: Option<Prior>,
}

impl PriorSpec {
    /// The parameters' names, in the joint model's order.
    pub const NAMES: [&'static str; NP] = Param::NAMES;

    /// The given priors in the joint model's order (as [`Self::NAMES`]).
    pub fn in_order(&self) -> [Option<Prior>; NP] {
        [
            self.kappa,
            self.p,
            self.phi0,
            self.time_scale,
            self.eps,
            self.accel,
        ]
    }
}

/// Settings of the samplers (each reads its own: the ensemble, nested sampling, importance
/// sampling, SMC and auto).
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
    /// How nested sampling finds a new live point: `slice` (the default) or `walk`.
    #[serde(default)]
    pub nested_moves: crate::inference::sampling::nested::Moves,
    /// Importance sampling's draws per model.
    #[serde(default = "d_draws")]
    pub draws: usize,
    /// Sequential Monte Carlo's particles per model.
    #[serde(default = "d_particles")]
    pub particles: usize,
    /// Where SMC's tempering starts: `laplace` (the fit's Student-t, where the fit gave a
    /// covariance; else the prior) or `prior` (for posteriors with several modes).
    #[serde(default)]
    pub reference: SmcReference,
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
fn d_draws() -> usize {
    20_000
}
/// Where SMC's tempering starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SmcReference {
    #[default]
    Laplace,
    Prior,
}

fn d_particles() -> usize {
    2000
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
            nested_moves: Default::default(),
            draws: d_draws(),
            particles: d_particles(),
            reference: SmcReference::Laplace,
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
pub(super) fn d_noise_seed() -> u64 {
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
    /// The line-of-sight acceleration a_los (code units, 1 / T_u: `t_obs = tau + a_los
    /// tau^2 / 2`, SPEC 7): value when fixed, start when free (default 0: none).
    #[serde(default)]
    pub accel: f64,
    /// Bounds on accel (default: +-1e-3 / t_end, t_end the span's end in T_u).
    #[serde(default)]
    pub accel_bounds: Option<[f64; 2]>,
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
    /// Absolute (code units, 1 / T_u).
    #[serde(default)]
    pub accel: Option<f64>,
}
pub(super) fn d_phi0_bounds() -> [f64; 2] {
    [-2.0 * std::f64::consts::PI, 2.0 * std::f64::consts::PI]
}
fn d_one() -> f64 {
    1.0
}
pub(super) fn d_ts_bounds() -> [f64; 2] {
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
pub(super) fn d_r0() -> f64 {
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
    /// Injected line-of-sight acceleration (source = truth), code units (1 / T_u): the
    /// sample at observer time t carries the source phase at `tau`, `t = tau + a_los tau^2
    /// / 2` (SPEC 7). Physical: `a_los = (a / c) T_u`, a in m/s^2. Default 0 (none).
    #[serde(default)]
    pub a_los: f64,
    /// Injected environment force (SPEC 7), added to the drag and radial term:
    /// `force = { kind = "ostriker", A = .., alpha = .., c_s = .., ln_lambda = .. }`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force: Option<ForceSpec>,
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

/// An environment force as a spec writes it (SPEC 7), tagged by `kind`; resolved and checked
/// by [`ForceSpec::environment`]. Field names follow SPEC 7 (`A`, `B`, `K`, `C`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ForceSpec {
    /// Ostriker gas dynamical friction `-A r^-alpha I(M) v / |v|^3`, `M = |v| / c_s`.
    Ostriker {
        #[serde(rename = "A")]
        a: f64,
        alpha: f64,
        c_s: f64,
        ln_lambda: f64,
        #[serde(default = "d_delta")]
        delta: f64,
    },
    /// Eddington accretion `-rate v`.
    Eddington { rate: f64 },
    /// Bondi–Hoyle accretion `-B r^-alpha |v|^-3 v`.
    Bondi {
        #[serde(rename = "B")]
        b: f64,
        alpha: f64,
    },
    /// Type-I migration torque `-K r^-p |v| t_hat`: either `K, p` or the disc's `C, beta,
    /// gamma` (`K = C`, `p = beta + 2 gamma - 1/2`).
    Torque {
        #[serde(rename = "K", default, skip_serializing_if = "Option::is_none")]
        k: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        p: Option<f64>,
        #[serde(rename = "C", default, skip_serializing_if = "Option::is_none")]
        c: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        beta: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gamma: Option<f64>,
    },
    /// A medium switched off inside `r_edge` over a width `w`.
    Edge {
        r_edge: f64,
        w: f64,
        inner: MediumSpec,
    },
}

/// The medium inside a disc edge: `kind = "drag"` (`kappa, p`) or `kind = "ostriker"`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum MediumSpec {
    Drag {
        kappa: f64,
        p: f64,
    },
    Ostriker {
        #[serde(rename = "A")]
        a: f64,
        alpha: f64,
        c_s: f64,
        ln_lambda: f64,
        #[serde(default = "d_delta")]
        delta: f64,
    },
}

fn d_delta() -> f64 {
    crate::physics::environment::DELTA_DEFAULT
}

impl ForceSpec {
    /// The `kind` as written.
    pub fn kind(&self) -> &'static str {
        match self {
            ForceSpec::Ostriker { .. } => "ostriker",
            ForceSpec::Eddington { .. } => "eddington",
            ForceSpec::Bondi { .. } => "bondi",
            ForceSpec::Torque { .. } => "torque",
            ForceSpec::Edge { .. } => "edge",
        }
    }

    /// The physics layer's environment, every field checked: an [`Error::Domain`] whose name
    /// is the field as written (`c_s`, `inner.kappa`, `K`).
    ///
    /// [`Error::Domain`]: crate::error::Error::Domain
    pub fn environment(&self) -> crate::error::Result<Environment<f64>> {
        use crate::error::Error;
        let ostriker = |a, alpha, c_s, ln_lambda, delta| Ostriker {
            a,
            alpha,
            c_s,
            ln_lambda,
            delta,
        };
        let env = match *self {
            ForceSpec::Ostriker {
                a,
                alpha,
                c_s,
                ln_lambda,
                delta,
            } => Environment::Ostriker(ostriker(a, alpha, c_s, ln_lambda, delta)),
            ForceSpec::Eddington { rate } => Environment::Eddington { rate },
            ForceSpec::Bondi { b, alpha } => Environment::Bondi { b, alpha },
            ForceSpec::Torque {
                k,
                p,
                c,
                beta,
                gamma,
            } => match (k, p, c, beta, gamma) {
                (Some(k), Some(p), None, None, None) => Environment::Torque { k, p },
                (None, None, Some(c), Some(beta), Some(gamma)) => {
                    for (n, v) in [("C", c), ("beta", beta), ("gamma", gamma)] {
                        if !v.is_finite() {
                            return Err(Error::domain(n, v, "must be finite"));
                        }
                    }
                    Environment::torque_disc(c, beta, gamma)
                }
                _ => {
                    return Err(Error::domain(
                        "K/p/C/beta/gamma",
                        format!("K = {k:?}, p = {p:?}, C = {c:?}, beta = {beta:?}, gamma = {gamma:?}"),
                        "a torque takes either K and p, or the disc's C, beta and gamma (K = C, p = beta + 2 gamma - 1/2), not a mix",
                    ))
                }
            },
            ForceSpec::Edge { r_edge, w, inner } => Environment::Edge {
                inner: match inner {
                    MediumSpec::Drag { kappa, p } => Medium::PowerLaw { kappa, p },
                    MediumSpec::Ostriker {
                        a,
                        alpha,
                        c_s,
                        ln_lambda,
                        delta,
                    } => Medium::Ostriker(ostriker(a, alpha, c_s, ln_lambda, delta)),
                },
                r_edge,
                w,
            },
        };
        env.validate()?;
        Ok(env)
    }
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

/// How each injection is recovered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The joint fit and its Fisher (Laplace) covariance: a Gaussian posterior.
    Fast,
    /// A sampler of `sinfonia sample` (`[campaign] sampler`, default the ensemble): the
    /// truth's rank among the samples.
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
    /// Full mode's sampler (any of the registry's; default `ensemble`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampler: Option<SamplerKind>,
}
