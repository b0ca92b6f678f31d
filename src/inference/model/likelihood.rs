//! The likelihood of a noisy phase history with the vacuum's nuisance parameters (SPEC 6).
//!
//! Model: `m(t_i) = Phi(s t_i; eps, theta) + phi0` at the data's own sample times `t_i`
//! (code units, orbital phase), never by interpolating the data: `Phi` is the forward
//! model's chain ([`Forward::chain_with`], the vacuum arm with coupling eps, the trial drag
//! theta = (ln kappa, p)) with dense output inside each window. Six parameters, in the
//! order of [`Param`]: `ln kappa, p, phi0, ln s, ln eps, accel` (logs keep kappa, s and eps
//! positive and put their scales into the fit; `accel`, the line-of-sight acceleration
//! `a_los`, is the value itself); any subset is free, the rest fixed.
//!
//! Line-of-sight acceleration (SPEC 7, observer-frame effects): the data at observer time
//! `t` carry the source phase at `tau(t)`, `t = tau + a tau^2 / 2` ([`source_time`]), so the
//! model is `Phi(s tau(t_i); eps, theta) + phi0`. With `accel` fixed at 0 (the default) the
//! model is the linear clock `s t_i`, bit for bit; free (or fixed nonzero), chi^2 takes the
//! per-sample route ([`Joint::chi2_per_sample`]'s sum): the moments assume a model cubic in
//! the data time inside each window, which `s tau(t)` is not.
//!
//! Dense output: inside window `n` (endpoints `t_n`, `t_{n+1}`, length `h_n`) the phase is the
//! cubic Hermite in the endpoint phases and the endpoint states' own angular velocities
//! `L / r^2`: exact to `h^4 |phi''''| / 384` for the quasi-circular inspirals the toy
//! makes (test `dense_output_follows_the_truth_between_endpoints`: 9e-8 rad over the
//! steepest 30 orbits of the paper's span, against the model's own 6.7e-4 rad at the
//! injection). The window start's Kepler arc, the obvious alternative, added 2.4e-4 rad
//! RMS in quadrature on the paper's injection (the model at the injection: 5.26e-4 rad RMS
//! with it, 4.67e-4 with the Hermite, the same chain): the osculating ellipse of a
//! decaying circular orbit carries an eccentricity the orbit does not have. Phases are unwrapped by the mean motion: `Phi_{n+1} = Phi_n + d -
//! 2 pi k`, `d` the atan2 difference and `k` the turn count that keeps `d - 2 pi k`
//! closest to `omega_n h_n`, valid while the window's advance departs from the mean
//! motion's by less than pi.
//!
//! chi^2 itself (the samplers' and the fits' cost) runs on the data's per-block moments where
//! the model is a chain of windows and the noise white ([`Moments`], issue 31.1: O(windows),
//! equal to the per-sample sum to rounding); the residual vector and its Jacobian (LM) stay
//! per sample.
//!
//! Residuals `(m_i - d_i) / sigma_i` are generic over [`Real`]: with dual parameters they
//! carry the exact Jacobian through the whole chain, the dense output and the time scale
//! (the sample times `s t_i` are dual too).

use crate::error::{Error, Result};
use crate::inference::data::noise::NoiseModel;
use crate::inference::model::forward::{Entry, Forward};
use crate::inference::model::moments::Moments;
use crate::maps::chain::{Chain, WindowRule};
use crate::physics::lanes::Lanes;
use crate::physics::real::{c, val, vals, Real};
use crate::physics::system::{semi_major, Drag};
use serde::Serialize;
use std::f64::consts::PI;
use std::sync::{Arc, OnceLock};

/// `self.method::<K>(args)` for K the free-parameter count (1 ..= [`NP`], the dual lanes' width).
macro_rules! per_free_count {
    ($self:ident . $m:ident ($($a:expr),*), $k:expr) => {
        match $k {
            1 => $self.$m::<1>($($a),*),
            2 => $self.$m::<2>($($a),*),
            3 => $self.$m::<3>($($a),*),
            4 => $self.$m::<4>($($a),*),
            5 => $self.$m::<5>($($a),*),
            6 => $self.$m::<6>($($a),*),
            k => Err(Error::msg(format!(
                "the joint model has 1 ..= {NP} free parameters, not {k}"
            ))),
        }
    };
}

/// The joint model's parameters, in their internal (fit) form: the one parameter table (the
/// order, the reported names, which are the drag's and which the vacuum's, the internal log
/// scaling) that the spec, the fits, the samplers, the campaign, the reports and the Python
/// package read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Param {
    LnKappa,
    P,
    Phi0,
    LnTimeScale,
    LnEps,
    /// The line-of-sight acceleration `a_los` (code units, 1 / T_u; internal form the value
    /// itself): the model reads the source at `tau(t)` ([`source_time`]).
    Accel,
}

/// The number of joint-model parameters (the length of every array indexed by [`Param`]).
pub const NP: usize = 6;

impl Param {
    pub const ALL: [Param; NP] = [
        Param::LnKappa,
        Param::P,
        Param::Phi0,
        Param::LnTimeScale,
        Param::LnEps,
        Param::Accel,
    ];

    /// The reported names, in [`Param::ALL`]'s order.
    pub const NAMES: [&'static str; NP] = {
        let mut n = [""; NP];
        let mut i = 0;
        while i < NP {
            n[i] = Param::ALL[i].name();
            i += 1;
        }
        n
    };

    /// The drag's parameters (the rest are the vacuum's nuisance parameters).
    pub const DRAG: [Param; 2] = [Param::LnKappa, Param::P];

    /// The parameter of a reported name.
    pub fn from_name(name: &str) -> Option<Param> {
        Param::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Whether it is a parameter of the drag (kappa, p), not of the vacuum.
    pub const fn is_drag(self) -> bool {
        matches!(self, Param::LnKappa | Param::P)
    }

    /// Position in the full parameter vector.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The natural parameter's name (as reported).
    pub const fn name(self) -> &'static str {
        match self {
            Param::LnKappa => "kappa",
            Param::P => "p",
            Param::Phi0 => "phi0",
            Param::LnTimeScale => "time_scale",
            Param::LnEps => "eps",
            Param::Accel => "accel",
        }
    }

    /// Whether the internal parameter is the log of the natural one.
    pub const fn is_log(self) -> bool {
        matches!(self, Param::LnKappa | Param::LnTimeScale | Param::LnEps)
    }

    /// The natural value of an internal one.
    pub fn natural(self, x: f64) -> f64 {
        if self.is_log() {
            x.exp()
        } else {
            x
        }
    }

    /// The internal value of a natural one.
    pub fn internal(self, v: f64) -> f64 {
        if self.is_log() {
            v.ln()
        } else {
            v
        }
    }
}

/// A phase history prepared for the likelihood: code-unit times, orbital phase, its noise.
#[derive(Clone, Debug)]
pub struct Samples {
    pub t: Vec<f64>,
    /// Unwrapped orbital phase; [`Joint::new`] moves it by whole turns onto the model's
    /// branch.
    pub phase: Vec<f64>,
    /// The noise model over these samples: its whitening weights the residuals (and so the
    /// Jacobian's columns); its scale is known or fitted.
    pub noise: Arc<dyn NoiseModel>,
}

/// The joint model: a forward model, the data, which parameters are free.
///
/// Built from a spec as the commands build it: the chi^2 by the data's moments equals the
/// per-sample sum to rounding, and its exact gradient (forward-mode AD through the whole
/// chained inspiral) agrees with central differences:
///
/// ```
/// use sinfonia::inference::analysis::noisy::{joint_model, samples};
/// use sinfonia::inference::config::plan::FitPlan;
/// use std::path::Path;
///
/// let spec = r#"
///     name = "doc-joint"
///     [system]
///     frac = 0.05
///     [data]
///     source = "truth"
///     kappa = 3e-6
///     p = 1.0
///     [noise]
///     sigma = 1e-2
///     [vacuum]
///     free = ["phi0", "time_scale", "eps"]
///     [fit]
///     starts = [[3e-6, 1.0]]
/// "#;
/// let plan = FitPlan::parse(spec, "<doc>")?;
/// let (prep, _) = sinfonia::cli::fit::prepare_quiet(&plan, Path::new("."), None)?;
/// let lp = plan.likelihood.as_ref().unwrap();
/// let data = samples(&prep.data, lp, plan.t_end)?;
/// let j = joint_model(&plan, &prep, lp, &data)?;
/// let (x, n) = (j.start(), data.t.len());
/// assert!(j.uses_moments());
/// let (c, per_sample) = (j.chi2(&x, n)?, j.chi2_per_sample(&x, n)?);
/// assert!((c - per_sample).abs() <= 1e-9 * per_sample, "{c} vs {per_sample}");
/// let (_, g) = j.chi2_gradient(&x, n)?;
/// let k = 1; // p, the drag's radial exponent
/// let (mut hi, mut lo) = (x.clone(), x.clone());
/// hi[k] += 1e-5;
/// lo[k] -= 1e-5;
/// let fd = (j.chi2(&hi, n)? - j.chi2(&lo, n)?) / 2e-5;
/// assert!((g[k] - fd).abs() <= 1e-4 * g[k].abs().max(1.0), "{} vs {fd}", g[k]);
/// # Ok::<(), sinfonia::error::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct Joint<'a> {
    pub fwd: &'a Forward,
    pub data: &'a Samples,
    /// The data phase moved onto the model's branch (whole turns).
    pub d: Vec<f64>,
    /// Whether the trial drag is in the model (otherwise the vacuum-only model).
    pub drag: bool,
    /// The free parameters, in fit order.
    pub free: Vec<Param>,
    /// Every parameter's value (internal form): the fixed ones' values, the free ones'
    /// starts.
    pub base: [f64; NP],
    /// Internal bounds of every parameter.
    pub bounds: [[f64; 2]; NP],
    /// Gaussian priors `(mean, sigma)` (internal form) on free parameters: each adds the
    /// residual row `(x - mean) / sigma` (a pull) after the samples'.
    pub prior: [Option<[f64; 2]>; NP],
    /// The data term's moments ([`Moments`], issue 31.1), built on the first chi^2 where the
    /// model is a chain of windows and the noise white; `None` inside: the per-sample sum.
    moments: OnceLock<Option<Arc<Moments>>>,
}

impl<'a> Joint<'a> {
    /// A joint model; `base` and `bounds` in internal form. With phi0 free its start is
    /// the data's mean offset from the model over the first orbit; the data are moved by
    /// whole turns so that offset lies in (-pi, pi] (fixed phi0: the residual at the first
    /// sample does).
    pub fn new(
        fwd: &'a Forward,
        data: &'a Samples,
        drag: bool,
        free: Vec<Param>,
        base: [f64; NP],
        bounds: [[f64; 2]; NP],
    ) -> Result<Self> {
        if data.t.is_empty() {
            return Err(Error::msg("no data samples"));
        }
        if free.iter().any(|p| p.is_drag()) && !drag {
            return Err(Error::msg("a vacuum-only model has no rate parameters"));
        }
        let mut j = Joint::raw(fwd, data, data.phase.clone(), drag, free, base, bounds);
        // the model at the starts over (at most) its first orbit
        let t_orb = 2.0 * PI / val(j.base[Param::LnTimeScale.index()].exp());
        let n0 = data.t.partition_point(|&t| t <= data.t[0] + t_orb).max(1);
        let m = j.model::<f64>(&j.base, n0)?;
        let phi0 = j.base[Param::Phi0.index()];
        let diff0 = data.phase[0] - m[0] - phi0;
        let k = (diff0 / (2.0 * PI)).round();
        for d in &mut j.d {
            *d -= 2.0 * PI * k;
        }
        if j.free.contains(&Param::Phi0) {
            // continue the offset along the first orbit (it moves far less than pi per sample)
            let mut prev = diff0 - 2.0 * PI * k;
            let mut sum = 0.0;
            for i in 0..n0 {
                let raw = j.d[i] - m[i] - phi0;
                let r = raw - 2.0 * PI * ((raw - prev) / (2.0 * PI)).round();
                sum += r;
                prev = r;
            }
            let [lo, hi] = j.bounds[Param::Phi0.index()];
            j.base[Param::Phi0.index()] = (phi0 + sum / n0 as f64).clamp(lo, hi);
        }
        Ok(j)
    }

    /// A joint model with the data phase `d` taken as given (no move onto the model's branch,
    /// no phi0 start from the data; no check): for callers that evaluate the model itself,
    /// e.g. the Python package's forward model at arbitrary times.
    #[allow(clippy::too_many_arguments)]
    pub fn raw(
        fwd: &'a Forward,
        data: &'a Samples,
        d: Vec<f64>,
        drag: bool,
        free: Vec<Param>,
        base: [f64; NP],
        bounds: [[f64; 2]; NP],
    ) -> Joint<'a> {
        Joint {
            fwd,
            data,
            d,
            drag,
            free,
            base,
            bounds,
            prior: [None; NP],
            moments: OnceLock::new(),
        }
    }

    /// The same data and forward model with another free set, starts and drag switch.
    pub fn with(&self, drag: bool, free: Vec<Param>, base: [f64; NP]) -> Joint<'a> {
        Joint {
            drag,
            free,
            base,
            ..self.clone()
        }
    }

    /// Number of samples.
    pub fn n(&self) -> usize {
        self.data.t.len()
    }

    /// Every parameter, with the free ones set to `x` (in fit order).
    pub fn full<T: Real>(&self, x: &[T]) -> [T; NP] {
        let mut f: [T; NP] = std::array::from_fn(|i| c(self.base[i]));
        for (k, p) in self.free.iter().enumerate() {
            f[p.index()] = x[k];
        }
        f
    }

    /// The free parameters' current values (fit order).
    pub fn start(&self) -> Vec<f64> {
        self.free.iter().map(|p| self.base[p.index()]).collect()
    }

    /// Whether `x` (fit order) lies within the bounds.
    pub fn inside(&self, x: &[f64]) -> bool {
        x.len() == self.free.len()
            && self.free.iter().zip(x).all(|(p, v)| {
                let [lo, hi] = self.bounds[p.index()];
                v.is_finite() && *v >= lo && *v <= hi
            })
    }

    /// The model phase (orbital, rad) at the first `n` samples, all parameters given.
    pub fn model<T: Real>(&self, x: &[T; NP], n: usize) -> Result<Vec<T>> {
        let n = n.min(self.n());
        let s = x[Param::LnTimeScale.index()].exp();
        let accel = self.accel_of(x);
        if let Entry::Direct { rtol } = self.fwd.entry {
            // the exact model: DOP853 through the whole force law (Forward::direct_phase)
            let phi0 = x[Param::Phi0.index()];
            let eps = x[Param::LnEps.index()].exp();
            let theta = [x[Param::LnKappa.index()], x[Param::P.index()]];
            let drag = self.drag.then_some(&theta[..]);
            let ph = match accel {
                None => self
                    .fwd
                    .direct_phase(drag, eps, s, &self.data.t[..n], rtol)?,
                Some(a) => {
                    let tm = self.model_times(s, a, n)?;
                    self.fwd.direct_phase_at(drag, eps, &tm, rtol)?
                }
            };
            return Ok(ph.into_iter().map(|p| p + phi0).collect());
        }
        let ch = self.chain(x, n)?;
        let tm: Vec<T> = match accel {
            None => self.data.t[..n].iter().map(|&t| s * t).collect(),
            Some(a) => self.model_times(s, a, n)?,
        };
        let phi0 = x[Param::Phi0.index()];
        Ok(dense_phase(&ch, &tm)?
            .into_iter()
            .map(|p| p + phi0)
            .collect())
    }

    /// The line-of-sight acceleration where it enters the model: free, or fixed at a
    /// nonzero value (`None`: the linear clock `s t`, bit for bit the model without it).
    fn accel_of<T: Real>(&self, x: &[T; NP]) -> Option<T> {
        let a = x[Param::Accel.index()];
        (self.free.contains(&Param::Accel) || val(a) != 0.0).then_some(a)
    }

    /// The model times `s tau(t_i)` of the first `n` samples under the line-of-sight
    /// acceleration `a` ([`source_time`], checked by [`check_source_span`]).
    fn model_times<T: Real>(&self, s: T, a: T, n: usize) -> Result<Vec<T>> {
        let t = &self.data.t[..n];
        check_source_span(val(a), t, "accel")?;
        Ok(t.iter().map(|&ti| s * source_time(c(ti), a)).collect())
    }

    /// Whitened residuals `W (m - d)` at the first `n` samples (white noise: `(m_i - d_i) /
    /// sigma_i`), then the pulls of the free parameters' priors.
    pub fn residuals<T: Real>(&self, x: &[T; NP], n: usize) -> Result<Vec<T>> {
        let m = self.model(x, n)?;
        let mut r: Vec<T> = m
            .into_iter()
            .enumerate()
            .map(|(i, mi)| mi - self.d[i])
            .collect();
        self.data.noise.whitening().whiten(&mut r);
        for p in &self.free {
            if let Some([mean, w]) = self.prior[p.index()] {
                r.push((x[p.index()] - mean) * (1.0 / w));
            }
        }
        Ok(r)
    }

    /// The prior pulls `(x - mean) / sigma` of the free parameters that have priors.
    pub fn pulls(&self, full: &[f64; NP]) -> Vec<(Param, f64)> {
        self.free
            .iter()
            .filter_map(|p| self.prior[p.index()].map(|[m, w]| (*p, (full[p.index()] - m) / w)))
            .collect()
    }

    /// The forward model's chain of windows (a map arm) far enough to hold the first `n`
    /// samples' model times.
    pub fn chain<T: Real>(&self, x: &[T; NP], n: usize) -> Result<Chain<T>> {
        let n = n.min(self.n()).max(1);
        let s = x[Param::LnTimeScale.index()].exp();
        let eps = x[Param::LnEps.index()].exp();
        let theta = [x[Param::LnKappa.index()], x[Param::P.index()]];
        let t_last = match self.accel_of(x) {
            None => self.data.t[n - 1],
            Some(a) => {
                check_source_span(val(a), &self.data.t[..n], "accel")?;
                source_time(self.data.t[n - 1], val(a))
            }
        };
        let t_end = val(s) * t_last + window_margin(&self.fwd.rule);
        self.fwd
            .chain_with(self.drag.then_some(&theta[..]), Some(eps), t_end)
    }

    /// `chi^2` (weighted sum of squares) at free parameters `x` over the first `n` samples:
    /// by the data's moments where they exist (O(windows), [`Moments`]), else the per-sample
    /// sum ([`Joint::chi2_per_sample`]); the two agree to rounding.
    pub fn chi2(&self, x: &[f64], n: usize) -> Result<f64> {
        self.chi2_at::<f64>(&self.full(x), n)
    }

    /// `chi^2` by the per-sample sum of squared whitened residuals (the reference the
    /// moments reproduce; the only route for correlated noise and the direct model).
    pub fn chi2_per_sample(&self, x: &[f64], n: usize) -> Result<f64> {
        let r = self.residuals::<f64>(&self.full(x), n)?;
        Ok(r.iter().map(|v| v * v).sum())
    }

    /// Whether [`Joint::chi2`] runs on the data's moments (a map arm, white noise, a chain
    /// at the joint's starting point to block the data by, and no line-of-sight
    /// acceleration: neither free nor fixed away from 0).
    pub fn uses_moments(&self) -> bool {
        self.accel_of(&self.base).is_none() && self.moments().is_some()
    }

    /// `chi^2` at every parameter (internal form), generic: dual parameters carry its exact
    /// gradient.
    pub fn chi2_at<T: Real>(&self, x: &[T; NP], n: usize) -> Result<T> {
        // the moments hold a model that is a cubic in the data time inside each window: the
        // line-of-sight acceleration's clock `s tau(t)` is not linear in t, so with it the
        // per-sample sum
        let linear = self.accel_of(x).is_none();
        let Some(m) = self.moments().filter(|_| linear) else {
            let r = self.residuals(x, n)?;
            return Ok(r.iter().fold(T::zero(), |acc, v| acc + *v * *v));
        };
        let ch = self.chain(x, n)?;
        let (phi, rate) = endpoint_phases(&ch)?;
        let s = x[Param::LnTimeScale.index()].exp();
        let mut v = m.chi2(&ch, &phi, &rate, s, x[Param::Phi0.index()], n)?;
        for p in &self.free {
            if let Some([mean, w]) = self.prior[p.index()] {
                let pull = (x[p.index()] - mean) * (1.0 / w);
                v += pull * pull;
            }
        }
        Ok(v)
    }

    /// `chi^2` and its exact gradient in the free parameters (fit order), by forward-mode
    /// AD through the chain and the moments (issue 31.4).
    pub fn chi2_gradient(&self, x: &[f64], n: usize) -> Result<(f64, Vec<f64>)> {
        per_free_count!(self.grad_n(x, n), x.len())
    }

    fn grad_n<const N: usize>(&self, x: &[f64], n: usize) -> Result<(f64, Vec<f64>)> {
        let xd: Vec<Lanes<N>> = x
            .iter()
            .enumerate()
            .map(|(k, &v)| Lanes::<N>::constant(v).derivative(k))
            .collect();
        let v = self.chi2_at(&self.full(&xd), n)?;
        Ok((v.re, v.eps.to_vec()))
    }

    /// The moments, built once: blocks are the windows of the model at the joint's
    /// starting point (so a window meets about two blocks wherever the parameters go).
    fn moments(&self) -> Option<&Moments> {
        self.moments
            .get_or_init(|| {
                if matches!(self.fwd.entry, Entry::Direct { .. }) {
                    return None;
                }
                let wh = self.data.noise.whitening();
                if !wh.sub.is_empty() || wh.len() != self.n() {
                    return None;
                }
                let ch = self.chain::<f64>(&self.base, self.n()).ok()?;
                let s = self.base[Param::LnTimeScale.index()].exp();
                let t = &self.data.t;
                let mut starts = vec![0usize];
                for edge in &ch.t[1..ch.windows()] {
                    let i = t.partition_point(|&ti| s * ti < *edge);
                    if i > *starts.last().unwrap() && i < t.len() {
                        starts.push(i);
                    }
                }
                Moments::new(t, &self.d, &wh.diag, &starts)
                    .ok()
                    .map(Arc::new)
            })
            .as_deref()
    }

    /// Unweighted residuals (rad of orbital phase) over every sample (no prior rows).
    pub fn raw_residuals(&self, x: &[f64]) -> Result<Vec<f64>> {
        let m = self.model::<f64>(&self.full(x), self.n())?;
        Ok(m.iter().zip(&self.d).map(|(a, b)| a - b).collect())
    }

    /// Weighted residuals and their exact Jacobian (row i: d r_i / d x_k, fit order) by
    /// forward-mode AD with one dual direction per free parameter.
    pub fn jacobian(&self, x: &[f64], n: usize) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
        per_free_count!(self.jac_n(x, n), x.len())
    }

    fn jac_n<const N: usize>(&self, x: &[f64], n: usize) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
        let xd: Vec<Lanes<N>> = x
            .iter()
            .enumerate()
            .map(|(k, &v)| Lanes::<N>::constant(v).derivative(k))
            .collect();
        let r = self.residuals(&self.full(&xd), n)?;
        let mut vals_ = Vec::with_capacity(r.len());
        let mut jac = Vec::with_capacity(r.len());
        for ri in &r {
            vals_.push(ri.re);
            jac.push(ri.eps.to_vec());
        }
        Ok((vals_, jac))
    }
}

/// How far past the last sample the chain must run for its last window to hold it: the
/// longest window (an orbit window is longest at the start, a <= 1 up to the tiny
/// eccentric excess, so 2 pi k x 1.01).
fn window_margin(rule: &WindowRule) -> f64 {
    match *rule {
        WindowRule::Fixed(h) => h,
        WindowRule::Orbits(k) => 2.0 * PI * k * 1.01,
    }
}

/// The chain's unwrapped endpoint phases and the endpoint states' angular velocities `L /
/// r^2`: the data of every window's cubic Hermite (module doc).
pub fn endpoint_phases<T: Real>(ch: &Chain<T>) -> Result<(Vec<T>, Vec<T>)> {
    let nw = ch.windows();
    if nw == 0 {
        return Err(Error::msg(
            "the model chain holds no window: the data span is shorter than one window",
        ));
    }
    let ang: Vec<T> = ch.z.iter().map(|z| z[1].atan2(z[0])).collect();
    // the angular velocity L / r^2 of each endpoint state, and its mean motion (f64)
    let rate: Vec<T> =
        ch.z.iter()
            .map(|z| (z[0] * z[3] - z[1] * z[2]) / (z[0] * z[0] + z[1] * z[1]))
            .collect();
    let omega: Vec<f64> =
        ch.z.iter()
            .map(|z| semi_major(&vals(z)).powf(-1.5))
            .collect();
    // unwrapped endpoint phases
    let mut phi: Vec<T> = Vec::with_capacity(nw + 1);
    phi.push(ang[0]);
    for n in 0..nw {
        let h = val(ch.t[n + 1] - ch.t[n]);
        let d = ang[n + 1] - ang[n];
        let k = ((val(d) - omega[n] * h) / (2.0 * PI)).round();
        let next = phi[n] + d - 2.0 * PI * k;
        phi.push(next);
    }
    Ok((phi, rate))
}

/// The chain's phase at model times `tm` (ascending, within the chain's span): the cubic
/// Hermite of each window in its endpoint phases and angular velocities (module doc).
pub fn dense_phase<T: Real>(ch: &Chain<T>, tm: &[T]) -> Result<Vec<T>> {
    let nw = ch.windows();
    let (phi, rate) = endpoint_phases(ch)?;
    let t_last = val(ch.t[nw]);
    let mut out = Vec::with_capacity(tm.len());
    let mut n = 0usize;
    for &t in tm {
        let tv = val(t);
        if !(tv <= t_last * (1.0 + 1e-14)) || !tv.is_finite() {
            return Err(Error::msg(format!(
                "a sample's model time {tv:.6} lies past the model chain's end {t_last:.6}"
            )));
        }
        while n + 1 < nw && val(ch.t[n + 1]) <= tv {
            n += 1;
        }
        let h = ch.t[n + 1] - ch.t[n];
        let s = (t - ch.t[n]) / h;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = s3 * 2.0 - s2 * 3.0 + 1.0;
        let h10 = s3 - s2 * 2.0 + s;
        let h01 = s2 * 3.0 - s3 * 2.0;
        let h11 = s3 - s2;
        out.push(h00 * phi[n] + h10 * h * rate[n] + h01 * phi[n + 1] + h11 * h * rate[n + 1]);
    }
    Ok(out)
}

/// The source time `tau` of an observer time `t_obs` under a constant line-of-sight
/// acceleration `a` (code units, 1 / T_u; SPEC 7, observer-frame effects): the root of
/// `t_obs = tau + a tau^2 / 2` that tends to `t_obs` as `a -> 0`, in the form
/// `tau = 2 t_obs / (1 + sqrt(1 + 2 a t_obs))` (no cancellation at small `a`; exactly
/// `t_obs` at `a = 0`). Real where `1 + 2 a t_obs > 0` ([`check_source_span`]). Generic:
/// a dual `a` carries `d tau / d a = -tau^2 / (2 sqrt(1 + 2 a t_obs))`.
pub fn source_time<T: Real>(t_obs: T, a: T) -> T {
    t_obs * 2.0 / ((a * t_obs * 2.0 + 1.0).sqrt() + 1.0)
}

/// Whether the line-of-sight acceleration `a` maps every observer time in `t` to a source
/// time ([`source_time`]: `1 + 2 a t > 0`, and `a` finite); the error names `field` and
/// the value, and the largest `|a|` the span allows.
pub fn check_source_span(a: f64, t: &[f64], field: &str) -> Result<()> {
    if !a.is_finite() {
        return Err(Error::msg(format!(
            "field `{field}` = {a}: the line-of-sight acceleration must be finite"
        )));
    }
    for &ti in [t.first(), t.last()].into_iter().flatten() {
        let q = 1.0 + 2.0 * a * ti;
        if !(q > 0.0) {
            let reach = t.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            return Err(Error::msg(format!(
                "field `{field}` = {a:e}: no source time for the observer time t = {ti} (t_obs = tau + a tau^2 / 2 needs 1 + 2 a t > 0, here {q:e}): |{field}| must stay below 1 / (2 max |t|) = {:e} over this span",
                0.5 / reach
            )));
        }
    }
    Ok(())
}

/// The drag of internal parameters (for building truths at a fit).
pub fn drag_of(x: &[f64; NP]) -> Drag<f64> {
    Drag {
        kappa: x[Param::LnKappa.index()].exp(),
        p: x[Param::P.index()],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::model::forward::law_with;
    use crate::integrators::truth::Truth;
    use crate::physics::system::{t_orb, System};

    /// The dense output alone: a chain of exact truth states one orbit apart, interpolated
    /// at 40 times per window, against the truth's own phase there. The cubic Hermite's
    /// error is `h^4 |phi''''| / 384` plus the orbit's residual eccentric wobble; measured
    /// 9e-8 rad at most over the paper's last 30 orbits (the steepest), bound 1e-6 —
    /// far below the model's own error at the injection (6.7e-4 rad RMS, SPEC 5).
    #[test]
    fn dense_output_follows_the_truth_between_endpoints() {
        let sys = System::paper();
        let t_end = sys.t_end(0.9);
        let truth = Truth::solve(&sys, &law_with(&sys, 3e-8, 1.0, 0.0), t_end, 1e-13).unwrap();
        let mut ch = Chain {
            t: vec![],
            z: vec![],
        };
        let mut t = t_end - 30.0 * 2.65;
        while t < t_end {
            let z = truth.state_at(t).unwrap();
            ch.t.push(t);
            ch.z.push(z);
            t += t_orb(&z).unwrap();
        }
        let (t0, t1) = (ch.t[0], *ch.t.last().unwrap());
        let tm: Vec<f64> = (0..=40 * ch.windows())
            .map(|i| t0 + (t1 - t0) * i as f64 / (40 * ch.windows()) as f64)
            .collect();
        let got = dense_phase(&ch, &tm).unwrap();
        let p0 = truth.phase_at(t0).unwrap() - got[0];
        let worst = tm
            .iter()
            .zip(&got)
            .map(|(&t, g)| (truth.phase_at(t).unwrap() - g - p0).abs())
            .fold(0.0f64, f64::max);
        assert!(worst < 1e-6, "dense output off the truth by {worst:e} rad");
        eprintln!(
            "dense output: worst {worst:.2e} rad over {} windows",
            ch.windows()
        );
    }
}
