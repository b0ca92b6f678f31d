//! SIMFONIA-J2K: the interaction-picture map on a Chebyshev dictionary (EDMD with a decoder).
//!
//! `Phi(z) = PhiK_h(D_z[A psi(x(z))])` with the invariants `x = (r, sqrt(r) pr,
//! sqrt(r) ptheta)` (`pr = q^.v`, `ptheta = theta^.v` the tangential velocity), `psi` the
//! tensor Chebyshev dictionary of total degree `d` (`C(d+3, 3)` features) on `x` scaled to
//! [-1, 1] by the training annulus, and `A` a 4 x N matrix by SVD least squares against
//! `W_true = PhiK_{-h}(Phi_true_h(z))` on `n_train` seeded states of the annulus. The
//! decoder `D_z` returns `z + increment` with the increment in z's own orbital frame
//! (radial `q^`, tangential `theta^`) and the amplitude prior `|a_pert(z)| (h^2/2, h)` for
//! the (position, velocity) parts, so the regression targets are O(1). The projected variant
//! maps the endpoint onto the shell with flux targets along the order-7 Taylor arc of the
//! full field ([`j1::coeffs`], second-order accurate and more).
//!
//! Training (data and fit) is cached on disk under a key of all its inputs; a corrupt or
//! mismatched cache file is detected (magic, key, length, checksum) and retrained.
//!
//! Files: this one holds the map (dictionary, decoder, id, window step); [`train`] the
//! training data and the least squares; [`cache`] the disk cache.

use crate::error::{Error, Result};
use crate::maps::j1;
use crate::maps::registry::{ArmContext, ArmFamily, FitArm, FitCapabilities};
use crate::maps::{WindowMap, WindowRule};
use crate::physics::kepler::flow_f64;
use crate::physics::real::{lift, val, vals, Real};
use crate::physics::system::{radius, Drag, ForceLaw, State, System};
use std::marker::PhantomData;
use std::sync::Arc;

pub mod cache;
pub mod train;

pub use train::cache_paths;
pub use train::{
    draw_states, encode, state_from_invariants, training_data, w_true, Annulus, J2kConfig,
    CODE_VERSION, DEFAULT_SEED, RCOND, TRUTH_ORDER, TRUTH_SUBSTEPS,
};

/// Taylor order of the flux-target arc of `+proj`.
pub const TARGET_ARC_ORDER: usize = 7;
/// Highest total Chebyshev degree of the dictionary.
pub const MAX_DEGREE: usize = 20;

/// Number of dictionary features of total degree `d` in 3 variables: `C(d+3, 3)`.
pub const fn n_features(d: usize) -> usize {
    (d + 1) * (d + 2) * (d + 3) / 6
}

/// Invariants `x(z) = (r, sqrt(r) pr, sqrt(r) ptheta)` and the frame `(q^, theta^)`.
#[inline]
pub fn invariants(z: &State) -> ([f64; 3], [f64; 2], [f64; 2]) {
    let r = radius(z);
    let qh = [z[0] / r, z[1] / r];
    let th = [-qh[1], qh[0]];
    let pr = qh[0] * z[2] + qh[1] * z[3];
    let pt = th[0] * z[2] + th[1] * z[3];
    let sr = r.sqrt();
    ([r, sr * pr, sr * pt], qh, th)
}

/// `x` scaled from `[lo, hi]` to `[-1, 1]` (the dictionary's and the encoder's inputs).
#[inline]
pub fn to_box(x: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> [f64; 3] {
    let mut u = [0.0; 3];
    for a in 0..3 {
        u[a] = 2.0 * (x[a] - lo[a]) / (hi[a] - lo[a]) - 1.0;
    }
    u
}

/// The Chebyshev values `T_n(u_a)`, n = 0..=d, of the box-scaled invariants.
fn chebyshev(x: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3], d: usize) -> [[f64; MAX_DEGREE + 1]; 3] {
    let mut t = [[0.0f64; MAX_DEGREE + 1]; 3];
    let ub = to_box(x, lo, hi);
    for a in 0..3 {
        let u = ub[a];
        t[a][0] = 1.0;
        if d >= 1 {
            t[a][1] = u;
        }
        for n in 2..=d {
            t[a][n] = 2.0 * u * t[a][n - 1] - t[a][n - 2];
        }
    }
    t
}

/// Visit the dictionary's features `T_i(u0) T_j(u1) T_k(u2)` of total degree `d` in their
/// order (i, then j, then k), with their index.
#[inline(always)]
fn features(t: &[[f64; MAX_DEGREE + 1]; 3], d: usize, mut f: impl FnMut(usize, f64)) {
    let mut m = 0;
    for i in 0..=d {
        for j in 0..=d - i {
            let tij = t[0][i] * t[1][j];
            for k in 0..=d - i - j {
                f(m, tij * t[2][k]);
                m += 1;
            }
        }
    }
}

/// Dictionary `psi(x)` of total degree `d` into `out` (length `n_features(d)`), with `x`
/// scaled to [-1, 1] by `lo`, `hi`. Order: `T_i(u0) T_j(u1) T_k(u2)`, i, then j, then k.
pub fn dictionary(x: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3], d: usize, out: &mut [f64]) {
    let t = chebyshev(x, lo, hi, d);
    features(&t, d, |m, v| out[m] = v);
}

/// `psi(x)^T C` for coefficients `coef[f * 4 + c]` (feature f, output c), summed in feature
/// order as `dictionary` and a dot product would, to the same bits, without the dictionary
/// stored (the map's hot path: a degree-8 dictionary is 165 features, its buffer at the
/// highest degree 1,771).
pub fn dictionary_dot(
    x: &[f64; 3],
    lo: &[f64; 3],
    hi: &[f64; 3],
    d: usize,
    coef: &[f64],
) -> [f64; 4] {
    let t = chebyshev(x, lo, hi, d);
    let coef = &coef[..n_features(d) * 4];
    let mut c = [0.0f64; 4];
    features(&t, d, |m, p| {
        let row = &coef[m * 4..m * 4 + 4];
        for k in 0..4 {
            c[k] += p * row[k];
        }
    });
    c
}

/// Amplitude prior `(A_q, A_v) = |a_pert(z)| (h^2/2, h)` (1 where the force vanishes).
#[inline]
pub(super) fn prior(law: &ForceLaw<f64>, z: &State, h: f64) -> (f64, f64) {
    let a = law.accel(z);
    let mut m = (a[0] * a[0] + a[1] * a[1]).sqrt();
    if !(m > 0.0) || !m.is_finite() {
        m = 1.0;
    }
    (m * h * h * 0.5, m * h)
}

/// Decode a prediction `c` (4 frame components over the prior) into `w`.
fn decode(
    law: &ForceLaw<f64>,
    z: &State,
    c: &[f64; 4],
    h: f64,
    qh: &[f64; 2],
    th: &[f64; 2],
) -> State {
    let (aq, av) = prior(law, z, h);
    [
        z[0] + aq * (c[0] * qh[0] + c[1] * th[0]),
        z[1] + aq * (c[0] * qh[1] + c[1] * th[1]),
        z[2] + av * (c[2] * qh[0] + c[3] * th[0]),
        z[3] + av * (c[2] * qh[1] + c[3] * th[1]),
    ]
}

/// The arc along which `+proj` integrates the force-law fluxes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetArc {
    /// Order-7 Taylor polynomial of the full field from z (id `+proj`).
    Taylor7,
    /// Kepler arc of the interaction-picture midpoint, `PhiK_t((z + W(z))/2)`, with W the
    /// map's own prediction (second order; id `+proj-mid`).
    Midpoint,
}

/// A trained (or identity) J2K map.
#[derive(Clone, Debug)]
pub struct J2k {
    pub law: ForceLaw<f64>,
    /// Dictionary degree; `None` for the identity control (W = id).
    pub degree: Option<usize>,
    pub h: f64,
    pub proj: bool,
    /// Arc of the `+proj` flux targets (default [`TargetArc::Taylor7`]).
    pub arc: TargetArc,
    pub annulus: Annulus,
    /// Coefficients, `coef[f * 4 + c]` for feature f, output component c.
    pub coef: Vec<f64>,
    /// Relative training residual `|Psi C - Y|_F / |Y|_F`.
    pub residual: f64,
    /// Wall time of the `train` call (s), of its data part and of its fit part.
    pub train_seconds: f64,
    pub data_seconds: f64,
    pub fit_seconds: f64,
    /// Whether data / fit came from the cache.
    pub data_from_cache: bool,
    pub fit_from_cache: bool,
    pub seed: u64,
    pub n_train: usize,
    /// Why the cache could not be written, if it could not (training still succeeded).
    pub cache_error: Option<String>,
    /// A learned encoder in place of the dictionary (SINFONIA-J2K's MLP encoder): the frame
    /// components are `encoder(u)`, `u` the invariants scaled to [-1, 1] on the annulus.
    pub encoder: Option<Arc<crate::nn::Mlp>>,
}

impl J2k {
    /// The identity interaction-picture control (W = id: pure Kepler drift), optionally
    /// projected with the same flux targets as the trained `+proj` maps.
    pub fn identity(law: &ForceLaw<f64>, proj: bool) -> J2k {
        J2k {
            law: *law,
            degree: None,
            h: f64::NAN,
            proj,
            arc: TargetArc::Taylor7,
            annulus: Annulus::default(),
            coef: vec![],
            residual: f64::NAN,
            train_seconds: 0.0,
            data_seconds: 0.0,
            fit_seconds: 0.0,
            data_from_cache: false,
            fit_from_cache: false,
            seed: 0,
            n_train: 0,
            cache_error: None,
            encoder: None,
        }
    }

    /// Predicted interaction-picture endpoint `W(z)` for the trained window.
    pub fn predict_w(&self, z: &State) -> Result<State> {
        if z.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                t: None,
                what: format!("J2K input z = {z:?}"),
            });
        }
        let d = match self.degree {
            None => return Ok(*z),
            Some(d) => d,
        };
        let (x, qh, th) = invariants(z);
        if !(x[0] > 0.0) {
            return Err(Error::domain("r", x[0], "J2K needs r > 0"));
        }
        if let Some(enc) = &self.encoder {
            let u = to_box(&x, &self.annulus.lo(), &self.annulus.hi());
            let o = enc.eval(&u);
            let c = [o[0], o[1], o[2], o[3]];
            return Ok(decode(&self.law, z, &c, self.h, &qh, &th));
        }
        let c = dictionary_dot(&x, &self.annulus.lo(), &self.annulus.hi(), d, &self.coef);
        Ok(decode(&self.law, z, &c, self.h, &qh, &th))
    }
}

/// `j2k-d<d>[+proj|+proj-mid][:seed=N]` and the identity controls; trained (or loaded from
/// the cache) for the fixed window of `rule`.
pub fn from_id(id: &str, sys: &System, law: &ForceLaw<f64>, rule: &WindowRule) -> Result<J2k> {
    let bad = |why: &str| Error::domain("arm", id, why);
    let (id_main, seed) = match id.split_once(":seed=") {
        Some((a, s)) => (
            a,
            Some(
                s.parse::<u64>()
                    .map_err(|_| bad("seed must be a non-negative integer"))?,
            ),
        ),
        None => (id, None),
    };
    let (base, proj, arc) = if let Some(b) = id_main.strip_suffix("+proj-mid") {
        (b, true, TargetArc::Midpoint)
    } else if let Some(b) = id_main.strip_suffix("+proj") {
        (b, true, TargetArc::Taylor7)
    } else {
        (id_main, false, TargetArc::Taylor7)
    };
    let h = match *rule {
        WindowRule::Fixed(h) => h,
        WindowRule::Orbits(_) => return Err(bad("J2K is trained for a fixed window (e.g. @isco)")),
    };
    let mut m = if base == "j2k-identity" {
        J2k::identity(law, proj)
    } else {
        let d = base
            .strip_prefix("j2k-d")
            .and_then(|d| d.parse::<usize>().ok())
            .filter(|d| (1..=MAX_DEGREE).contains(d))
            .ok_or_else(|| {
                bad(&format!(
                    "expected j2k-d<d> with 1 <= d <= {MAX_DEGREE}, or j2k-identity"
                ))
            })?;
        let mut cfg = J2kConfig::new(sys, d);
        cfg.h = h;
        cfg.proj = proj;
        if let Some(s) = seed {
            cfg.seed = s;
        }
        J2k::train(sys, law, &cfg)?
    };
    m.arc = arc;
    Ok(m)
}

impl WindowMap<f64> for J2k {
    fn id(&self) -> String {
        let base = match self.degree {
            Some(d) => format!("j2k-d{d}"),
            None => "j2k-identity".into(),
        };
        match (self.proj, self.arc) {
            (false, _) => base,
            (true, TargetArc::Taylor7) => base + "+proj",
            (true, TargetArc::Midpoint) => base + "+proj-mid",
        }
    }

    fn step(&self, z: &State, h: f64) -> Result<State> {
        if !h.is_finite() {
            return Err(Error::domain("h", h, "window length must be finite"));
        }
        if self.degree.is_some() && (h - self.h).abs() > 1e-12 * self.h {
            return Err(Error::domain(
                "h",
                h,
                &format!("this J2K map is trained for h = {}", self.h),
            ));
        }
        let w = self.predict_w(z)?;
        let end = flow_f64(&w, h)?;
        if !self.proj {
            return Ok(end);
        }
        let (de, dl) = match self.arc {
            TargetArc::Taylor7 => {
                let tc = j1::coeffs(&self.law, z, TARGET_ARC_ORDER)?;
                j1::arc_targets(&self.law, |t| tc.eval(t), h, j1::target_nodes(h))
            }
            TargetArc::Midpoint => {
                let m = [
                    (z[0] + w[0]) * 0.5,
                    (z[1] + w[1]) * 0.5,
                    (z[2] + w[2]) * 0.5,
                    (z[3] + w[3]) * 0.5,
                ];
                let g = crate::physics::quadrature::gauss(j1::target_nodes(h));
                let (mut de, mut dl) = (0.0, 0.0);
                for (s, wt) in g.nodes.iter().zip(&g.weights) {
                    let (e, l) = self.law.fluxes(&flow_f64(&m, s * h)?);
                    de += wt * e;
                    dl += wt * l;
                }
                (de * h, dl * h)
            }
        };
        crate::physics::projection::project_delta(z, de, dl, &end)
    }
}

/// Forward models hold the trained map behind an `Arc` (it is shared, not copied, by every
/// model evaluation).
impl ArmFamily for Arc<J2k> {
    const PREFIX: &'static str = "j2k-";
    const IDS: &'static str = "j2k-d<d>[+proj|+proj-mid][:seed=N], j2k-identity[+proj|+proj-mid]";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        Ok(Arc::new(from_id(id, cx.sys, cx.law, cx.rule)?))
    }
}

/// The J2K map as a map over `T`: built only for `T = f64` (see [`FitArm::lift`]), where the
/// conversions are the identity.
pub struct OnF64<T>(pub Arc<J2k>, PhantomData<fn() -> T>);

impl<T: Real> WindowMap<T> for OnF64<T> {
    fn id(&self) -> String {
        self.0.id()
    }
    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        Ok(lift(&self.0.step(&vals(z), val(h))?))
    }
}

/// Trained on the vacuum; `f64` only (no AD), shift entries only.
impl FitArm for Arc<J2k> {
    type Lifted<T: Real> = OnF64<T>;
    /// f64 only, the trial rate by the shift.
    const CAPABILITIES: FitCapabilities = FitCapabilities {
        differentiable: false,
        generator_entry: false,
    };
    fn law(&self) -> ForceLaw<f64> {
        self.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<OnF64<T>> {
        if eps.is_some_and(|e| val(e) != self.law.eps) {
            return Err(Error::msg(
                "J2K's dictionary is trained for one eps: fix eps (leave it out of vacuum.free)",
            ));
        }
        if drag.is_some() {
            return Err(Error::msg("J2K's dictionary is trained on the vacuum: the trial rate enters by the shift (entry = \"shift\")"));
        }
        if T::NDERIV > 0 {
            return Err(Error::msg(
                "J2K has no AD derivatives: fit it with nelder-mead",
            ));
        }
        Ok(OnF64(self.clone(), PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fused prediction sums the same products in the same order as the stored
    /// dictionary and its dot product: equal bits at every degree, at points inside and
    /// outside the box.
    #[test]
    fn dictionary_dot_is_the_dictionary_times_the_coefficients() {
        let (lo, hi) = ([0.05, -0.3, 0.8], [1.2, 0.3, 1.1]);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for d in [0, 1, 2, 5, 8, 13, MAX_DEGREE] {
            let nf = n_features(d);
            let coef: Vec<f64> = (0..nf * 4).map(|_| next() * 2.0 - 1.0).collect();
            for _ in 0..50 {
                let x = [
                    lo[0] + (hi[0] - lo[0]) * (1.4 * next() - 0.2),
                    lo[1] + (hi[1] - lo[1]) * (1.4 * next() - 0.2),
                    lo[2] + (hi[2] - lo[2]) * (1.4 * next() - 0.2),
                ];
                let mut psi = vec![0.0; nf];
                dictionary(&x, &lo, &hi, d, &mut psi);
                let mut want = [0.0f64; 4];
                for (f, p) in psi.iter().enumerate() {
                    for k in 0..4 {
                        want[k] += p * coef[f * 4 + k];
                    }
                }
                let got = dictionary_dot(&x, &lo, &hi, d, &coef);
                for k in 0..4 {
                    assert_eq!(got[k].to_bits(), want[k].to_bits(), "d {d}, x {x:?}");
                }
            }
        }
    }
}
