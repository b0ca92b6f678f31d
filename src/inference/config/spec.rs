//! Reading a fit spec (TOML) and checking it: the schema's errors with the file, line and key
//! ([`FitSpec::parse`]), then one validator per section, resolving the spec into the
//! [`FitPlan`] the workflows run ([`FitSpec::plan`]).

use crate::error::{Error, Result};
use crate::inference::config::plan::*;
use crate::inference::config::schema::*;
use crate::inference::data::noise::NoiseChoice;
use crate::inference::model::forward::{Entry, MAX_FORWARD_PARAMS};
use crate::inference::model::likelihood::check_source_span;
use crate::inference::model::rates::{Chebyshev, LogSpan, Mlp, Rate, RateModel};
use crate::inference::sampling::ensemble;
use crate::inference::solve::optimise::Optimiser;
use crate::maps::chain::WindowRule;
use crate::physics::system::System;
use crate::physics::units::{PhaseKind, Physical};
use std::path::Path;

/// Largest fit-spec file read.
const MAX_SPEC_BYTES: u64 = 1 << 20;
/// Most samples of a synthesised history.
const MAX_ROWS: f64 = 5e7;
/// Largest MLP initial weight scale (see the check in [`FitSpec::plan`]).
const MAX_INIT_SCALE: f64 = 10.0;
/// Most starts a spec may list (each runs a whole optimiser).
const MAX_STARTS: usize = 1000;
/// Most windows (an upper bound) of one forward-model evaluation.
const MAX_WINDOWS: f64 = 1e6;
/// `model.arm = "auto"` (analysis::auto_arm) and the arm its window ladder refines.
pub const AUTO: &str = "auto";
pub const AUTO_ARM: &str = "j2-exp";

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
        let table = toml::from_str::<toml::Table>(text).ok();
        let given = |key: &str| {
            table
                .as_ref()
                .and_then(|t| t.get("model")?.as_table()?.get(key))
                .is_some()
        };
        if !given("entry") {
            spec.model.entry = spec.default_entry();
        }
        // an unset arm: the auto arm for a likelihood spec whose drag it can budget (the
        // power law through the generator), the J2 map otherwise (issue 30.2)
        if !given("arm") && spec.auto_by_default() {
            spec.model.arm = AUTO.to_string();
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

    /// Whether an unset `model.arm` means `auto`: a likelihood spec (`[noise]`, or free
    /// `[vacuum]` parameters) with the power law entering by the generator.
    pub fn auto_by_default(&self) -> bool {
        let likelihood =
            self.noise.is_some() || self.vacuum.as_ref().is_some_and(|v| !v.free.is_empty());
        likelihood
            && self.model.rate == RateFamily::PowerLaw
            && self.model.entry == EntryKind::Generator
    }

    /// What the spec's arm takes in a fit, from the arm registry (an id no fit family claims
    /// is refused by the check of `model.arm`; until then it counts as differentiable).
    fn arm_capabilities(&self) -> crate::maps::registry::FitCapabilities {
        crate::maps::registry::fit_capabilities(self.arm_id()).unwrap_or(
            crate::maps::registry::FitCapabilities {
                differentiable: true,
                generator_entry: true,
            },
        )
    }

    /// The arm id the checks and the forward model read: `auto` starts its ladder from
    /// [`AUTO_ARM`] (`analysis::auto_arm`).
    fn arm_id(&self) -> &str {
        if self.model.arm == AUTO {
            AUTO_ARM
        } else {
            &self.model.arm
        }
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
        if let DataPlan::Truth(inj) = &data {
            if inj.a_los != 0.0 {
                check_source_span(inj.a_los, &[0.0, t_end], "data.a_los").map_err(|e| b.wrap(e))?;
            }
        }
        let (starts, warnings) = self.starts_plan(&b)?;
        self.check_landscape(&b)?;
        self.check_audit(&b)?;
        let direct = self.entry_kind() == EntryKind::Direct;
        let entry = self.entry();
        let arm = (!direct).then(|| self.arm_id().to_string());
        let auto_arm = self.model.arm == AUTO;
        let physical = self.physical().map_err(|e| b.wrap(e))?;
        let phase = self.phase_kind();
        let (likelihood, free_noise) = self.noise_plan(&b, &sys, phase, &rate)?;
        if auto_arm {
            self.check_auto(&b, likelihood.is_some())?;
        }
        self.check_prior(&b, likelihood.is_some())?;
        self.check_sampler(&b, likelihood.as_ref())?;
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
            auto_arm,
        })
    }

    /// `model.arm = "auto"`: the ladder refines the J2 window of a likelihood fit, so it takes
    /// the likelihood mode, the generator entry and the power law.
    fn check_auto(&self, b: &Bad, likelihood: bool) -> Result<()> {
        let why = if self.entry_kind() != EntryKind::Generator {
            Some((
                "model.entry",
                format!("{:?}", self.entry().name()),
                "arm = \"auto\" refines the generator entry's window: entry = \"generator\"",
            ))
        } else if !matches!(self.model.rate, RateFamily::PowerLaw) {
            Some(("model.rate", format!("{:?}", self.model.rate.name()), "arm = \"auto\" budgets the power-law drag against the exact model: rate = \"power-law\""))
        } else if !likelihood {
            Some(("model.arm", "\"auto\"".to_string(), "arm = \"auto\" chooses the arm by the likelihood's model-error budget: it needs the likelihood mode ([noise] or free [vacuum] parameters)"))
        } else {
            None
        };
        match why {
            Some((f, v, w)) => b.at(f, v, w),
            None => Ok(()),
        }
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
                a_los: self.data.a_los,
                force: match &self.data.force {
                    None => None,
                    Some(f) => Some(f.environment().or_else(|e| match e {
                        Error::Domain { name, value, why } => {
                            b.at(&format!("data.force.{name}"), value, &why)
                        }
                        e => Err(b.wrap(e)),
                    })?),
                },
            }),
            (DataSource::File, Some(_)) if self.data.force.is_some() => {
                return b.at(
                    "data.force",
                    format!("{:?}", self.data.force.map(|f| f.kind())),
                    "source = \"file\" reads the data: an injected force would be ignored (remove it, or set source = \"truth\")",
                )
            }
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
        let a = self.data.a_los;
        if !a.is_finite() {
            return b.at(
                "data.a_los",
                a.to_string(),
                "the line-of-sight acceleration must be finite (code units, 1 / T_u)",
            );
        }
        if a != 0.0 && self.data.source == DataSource::File {
            return b.at(
                "data.a_los",
                format!("{a:e}"),
                "an injection: source = \"file\" reads the data as they are (fit it with vacuum.free = [.., \"accel\"])",
            );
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
        let arm = self.arm_id();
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
        let mut likelihood = match self.likelihood_plan(sys, phase) {
            Ok(l) => l,
            Err(e) => return Err(b.wrap(e)),
        };
        // a free rate with a known white noise (vacuum fixed) is a weighted least-squares
        // fit: the noise is the residual scale of its weight prior and of its credible band
        let mut free_noise = None;
        if let (true, Some(lp)) = (rate.is_free(), &likelihood) {
            if let (NoiseChoice::Known(sig), false) = (lp.sigma, lp.vacuum_free()) {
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
    fn check_sampler(&self, b: &Bad, likelihood: Option<&LikelihoodPlan>) -> Result<()> {
        let sm = &self.sampler;
        if !(sm.tau_multiple.is_finite() && sm.tau_multiple > 0.0)
            || !(sm.ball.is_finite() && sm.ball > 0.0)
            || sm.max_steps == 0
            || sm.max_steps > 10_000_000
            || !(sm.live >= 10 && sm.live <= 100_000)
            || !(sm.draws >= 100 && sm.draws <= 10_000_000)
            || !(sm.particles >= 100 && sm.particles <= 1_000_000)
            || sm.walkers > 100_000
            || (sm.walkers != 0 && sm.walkers < 4)
        {
            return b.at(
                "sampler",
                format!(
                    "walkers {}, max_steps {}, tau_multiple {}, ball {}, live {}, draws {}, particles {}",
                    sm.walkers, sm.max_steps, sm.tau_multiple, sm.ball, sm.live, sm.draws, sm.particles
                ),
                "need walkers 0 (auto) or 4 ..= 1e5, max_steps 1 ..= 1e7, tau_multiple > 0, ball > 0, live 10 ..= 1e5, draws 100 ..= 1e7, particles 100 ..= 1e6",
            );
        }
        // the start ball (issue 29.4: ball = 1e-300 started every walker on one point and
        // gave zero-width intervals with rc 0). A stretch move scales the spread by z in
        // [1/2, 2], so a ball of b Fisher sigmas takes ~log2(1/b) accepted moves per walker
        // to open to the posterior: b >= 1e-6 costs at most ~20, and keeps the spread of a
        // parameter measured to 1e-9 of its value ~400 float steps wide (the sampler checks
        // the spread itself against 1000 float steps of the centre at its start)
        if sm.ball < BALL_MIN {
            return b.at(
                "sampler.ball",
                format!("{:e}", sm.ball),
                &format!("the walkers' start ball (in Fisher sigmas) must be >= {BALL_MIN:e}: smaller starts every walker on one point within f64's resolution"),
            );
        }
        // the ensemble's storage, before any work (issue 29.2: walkers 1000 x max_steps 1e7
        // passed and the allocator aborted after the fit): only where sampling is possible
        if let Some(lp) = likelihood {
            let fixed = self
                .prior
                .unwrap_or_default()
                .in_order()
                .iter()
                .filter(|p| p.is_some_and(|p| p.fixed().is_some()))
                .count();
            let frees = lp.vacuum_frees();
            let dim = (2 + frees.iter().filter(|f| **f).count()).saturating_sub(fixed);
            let walkers = ensemble::walker_count(sm.walkers, dim);
            if dim > 0 && walkers < 2 * dim {
                return b.at(
                    "sampler.walkers",
                    sm.walkers.to_string(),
                    &format!(
                        "the ensemble needs at least 2 walkers per sampled parameter: {} for {dim} (or 0: automatic)",
                        2 * dim
                    ),
                );
            }
            let bytes = ensemble::storage_bytes(walkers, sm.max_steps, dim);
            if bytes > ensemble::STORAGE_LIMIT_BYTES {
                let gib = |x: f64| x / (1024.0 * 1024.0 * 1024.0);
                return b.at(
                    "sampler",
                    format!("walkers {walkers}, max_steps {}", sm.max_steps),
                    &format!(
                        "the ensemble would store {:.1} GiB ({walkers} walkers x {} steps x {dim} parameters: {} bytes per walker-step for the chain, its posterior copy and the autocorrelation estimate), over the limit of {:.0} GiB: lower sampler.walkers or sampler.max_steps",
                        gib(bytes),
                        sm.max_steps,
                        ensemble::storage_per_walker_step(dim),
                        gib(ensemble::STORAGE_LIMIT_BYTES)
                    ),
                );
            }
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
                if v.eps.is_some() || v.phi0 != 0.0 || v.time_scale != 1.0 || v.accel != 0.0 {
                    return Err(Error::msg(
                        "field `vacuum`: fixed vacuum values other than the system's need the likelihood mode: add [noise] or free a parameter",
                    ));
                }
            }
            return Ok(None);
        }
        let per = phase.per_orbital();
        let sigma = match self.noise.as_ref().map(|n| n.sigma) {
            None | Some(SigmaSpec::Fit) => NoiseChoice::Fitted,
            // with source = "truth" the column must come from `--data`, which the spec does
            // not know: checked where the data are built (analysis::prepare; issue 29.13)
            Some(SigmaSpec::Column) => NoiseChoice::Column,
            Some(SigmaSpec::Value(v)) => {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::msg(format!(
                        "field `noise.sigma` = {v}: must be finite and > 0 (rad)"
                    )));
                }
                // chi^2 = sum r^2 / sigma^2 and the Fisher matrix sum J J^T / sigma^2 must be
                // finite, nonzero and invertible in f64 (issue 29.4: sigma = 1e-308 gave
                // chi^2 = inf, 1e308 sigma^2 = inf and Delta chi^2 = NaN, with rc 0). With
                // residuals up to 1e6 rad, Jacobian entries up to 1e20 rad per unit and up to
                // 1e8 samples the sums stay below 1e48 / sigma^2, the covariance
                // sigma^2 (J J^T)^-1 below sigma^2 1e40: sigma in [1e-100, 1e100] keeps both
                // within f64's 1e±308 with margin
                if !(SIGMA_RANGE[0]..=SIGMA_RANGE[1]).contains(&v) {
                    return Err(Error::msg(format!(
                        "field `noise.sigma` = {v:e}: outside [{:e}, {:e}] rad, where chi^2 and the Fisher matrix of the data stay finite in f64",
                        SIGMA_RANGE[0], SIGMA_RANGE[1]
                    )));
                }
                NoiseChoice::Known(v / per)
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
            accel: 0.0,
            accel_bounds: None,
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
        // accel: every sample of the span 0 .. t_end must keep a source time (1 + 2 a t > 0)
        // anywhere within the bounds
        let t_end = sys.t_end(self.system.frac);
        let accel_b = v
            .accel_bounds
            .unwrap_or([-ACCEL_BOUND / t_end, ACCEL_BOUND / t_end]);
        check("accel", v.accel, accel_b, false)?;
        for a in accel_b {
            check_source_span(a, &[0.0, t_end], "vacuum.accel_bounds")?;
        }
        let pr = v.prior.unwrap_or(VacuumPrior {
            phi0: None,
            time_scale: None,
            eps: None,
            accel: None,
        });
        for (name, w, free) in [
            ("phi0", pr.phi0, is_free(VacuumName::Phi0)),
            ("time_scale", pr.time_scale, is_free(VacuumName::TimeScale)),
            ("eps", pr.eps, is_free(VacuumName::Eps)),
            ("accel", pr.accel, is_free(VacuumName::Accel)),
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
            if sigma == NoiseChoice::Fitted {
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
            accel: VacuumParam {
                free: is_free(VacuumName::Accel),
                value: v.accel,
                bounds: accel_b,
                prior: pr.accel,
            },
        }))
    }
}

/// The default bounds of a free accel, `+-ACCEL_BOUND / t_end`: a source-time shift
/// `a t^2 / 2` of at most 5e-4 t_end at the end of the span (on the paper's span ~3.5 T_u,
/// some 4 rad of phase: far beyond anything a fit that also frees the clock would call a
/// nuisance), with `tau(t_end)` within 1.001 t_end of the system's span.
pub const ACCEL_BOUND: f64 = 1e-3;

/// Reading a spec file (the entry points: parse, validate, resolve).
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
}

/// The known noise sigma's range (rad; see `FitSpec::likelihood_plan` for its origin).
pub const SIGMA_RANGE: [f64; 2] = [1e-100, 1e100];

/// The smallest `[sampler] ball` (Fisher sigmas; see `FitSpec::check_sampler`).
pub const BALL_MIN: f64 = 1e-6;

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
