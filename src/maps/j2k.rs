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

use crate::error::{Error, Result};
use crate::maps::j1;
use crate::maps::{WindowMap, WindowRule};
use crate::output::atomic_write;
use crate::physics::kepler::flow_f64;
use crate::physics::system::{radius, ForceLaw, State, System};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Version of the training code; part of every cache key.
pub const CODE_VERSION: &str = "j2k-v1";
/// Relative singular-value cutoff of the least squares (`sigma < RCOND sigma_max` dropped).
pub const RCOND: f64 = 1e-13;
/// Default seed of the data draw.
pub const DEFAULT_SEED: u64 = 20_150_101;
/// Taylor order of the flux-target arc of `+proj`.
pub const TARGET_ARC_ORDER: usize = 7;
/// `W_true` source: Taylor order and substeps per window (see [`w_true`]).
pub const TRUTH_ORDER: usize = 20;
pub const TRUTH_SUBSTEPS: usize = 2;

/// Training box in invariant coordinates: `r` in `[r_lo, r_hi]`, `sqrt(r) pr` in
/// `[-pr_half, pr_half]`, `sqrt(r) ptheta` in `[1 - pt_half, 1 + pt_half]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Annulus {
    pub r_lo: f64,
    pub r_hi: f64,
    pub pr_half: f64,
    pub pt_half: f64,
}

impl Default for Annulus {
    /// Covers the scored inspiral (r from 1 down to 0.562 at 0.9 t_coal) with margin, near
    /// circular (`|e| <~ 2e-3`).
    fn default() -> Self {
        Annulus {
            r_lo: 0.54,
            r_hi: 1.02,
            pr_half: 1e-3,
            pt_half: 1e-3,
        }
    }
}

impl Annulus {
    fn lo(&self) -> [f64; 3] {
        [self.r_lo, -self.pr_half, 1.0 - self.pt_half]
    }
    fn hi(&self) -> [f64; 3] {
        [self.r_hi, self.pr_half, 1.0 + self.pt_half]
    }
    fn check(&self) -> Result<()> {
        let ok = self.r_lo > 0.0
            && self.r_hi > self.r_lo
            && self.pr_half > 0.0
            && self.pt_half > 0.0
            && self.pt_half < 1.0;
        let fin = self.r_lo.is_finite()
            && self.r_hi.is_finite()
            && self.pr_half.is_finite()
            && self.pt_half.is_finite();
        if !(ok && fin) {
            return Err(Error::domain(
                "annulus",
                format!("{self:?}"),
                "need 0 < r_lo < r_hi, pr_half > 0, 0 < pt_half < 1",
            ));
        }
        Ok(())
    }
}

/// Training configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct J2kConfig {
    /// Total Chebyshev degree d (1..=20).
    pub degree: usize,
    /// Training states (paper: 32,768).
    pub n_train: usize,
    pub seed: u64,
    /// Window length the map is trained for (time units of SPEC 1).
    pub h: f64,
    pub proj: bool,
    /// Cache directory; `None`: `$SINFONIA_CACHE`, else `$XDG_CACHE_HOME/sinfonia`, else
    /// `$HOME/.cache/sinfonia`, else `sinfonia-cache` in the system temporary directory.
    pub cache_dir: Option<PathBuf>,
    pub annulus: Annulus,
}

impl J2kConfig {
    /// Paper defaults: 32,768 states, window `sys.t_isco`, default seed and annulus.
    pub fn new(sys: &System, degree: usize) -> Self {
        J2kConfig {
            degree,
            n_train: 32_768,
            seed: DEFAULT_SEED,
            h: sys.t_isco,
            proj: false,
            cache_dir: None,
            annulus: Annulus::default(),
        }
    }
    fn cache_dir(&self) -> PathBuf {
        match &self.cache_dir {
            Some(d) => d.clone(),
            None => {
                let env = |k: &str| {
                    std::env::var_os(k)
                        .filter(|v| !v.is_empty())
                        .map(PathBuf::from)
                };
                env("SINFONIA_CACHE")
                    .or_else(|| env("XDG_CACHE_HOME").map(|d| d.join("sinfonia")))
                    .or_else(|| env("HOME").map(|d| d.join(".cache").join("sinfonia")))
                    .unwrap_or_else(|| std::env::temp_dir().join("sinfonia-cache"))
            }
        }
    }
}

/// Number of dictionary features of total degree `d` in 3 variables: `C(d+3, 3)`.
pub fn n_features(d: usize) -> usize {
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

/// Dictionary `psi(x)` of total degree `d` into `out` (length `n_features(d)`), with `x`
/// scaled to [-1, 1] by `lo`, `hi`. Order: `T_i(u0) T_j(u1) T_k(u2)`, i, then j, then k.
pub fn dictionary(x: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3], d: usize, out: &mut [f64]) {
    let mut t = [[0.0f64; 21]; 3];
    for a in 0..3 {
        let u = 2.0 * (x[a] - lo[a]) / (hi[a] - lo[a]) - 1.0;
        t[a][0] = 1.0;
        if d >= 1 {
            t[a][1] = u;
        }
        for n in 2..=d {
            t[a][n] = 2.0 * u * t[a][n - 1] - t[a][n - 2];
        }
    }
    let mut m = 0;
    for i in 0..=d {
        for j in 0..=d - i {
            let tij = t[0][i] * t[1][j];
            for k in 0..=d - i - j {
                out[m] = tij * t[2][k];
                m += 1;
            }
        }
    }
}

/// Amplitude prior `(A_q, A_v) = |a_pert(z)| (h^2/2, h)` (1 where the force vanishes).
#[inline]
fn prior(law: &ForceLaw<f64>, z: &State, h: f64) -> (f64, f64) {
    let a = law.accel(z);
    let mut m = (a[0] * a[0] + a[1] * a[1]).sqrt();
    if !(m > 0.0) || !m.is_finite() {
        m = 1.0;
    }
    (m * h * h * 0.5, m * h)
}

/// Encode `w - z` in z's frame, divided by the prior: the regression target.
fn encode(law: &ForceLaw<f64>, z: &State, w: &State, h: f64) -> [f64; 4] {
    let (_, qh, th) = invariants(z);
    let (aq, av) = prior(law, z, h);
    let d = [w[0] - z[0], w[1] - z[1], w[2] - z[2], w[3] - z[3]];
    [
        (d[0] * qh[0] + d[1] * qh[1]) / aq,
        (d[0] * th[0] + d[1] * th[1]) / aq,
        (d[2] * qh[0] + d[3] * qh[1]) / av,
        (d[2] * th[0] + d[3] * th[1]) / av,
    ]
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

/// The exact interaction-picture endpoint `W_true(z) = PhiK_{-h}(Phi_true_h(z))`.
/// Source: the Taylor flow of the full field, order [`TRUTH_ORDER`] with
/// [`TRUTH_SUBSTEPS`] substeps (one-window error ~1e-16 at T_isco; swap here for DOP853).
pub fn w_true(law: &ForceLaw<f64>, z: &State, h: f64) -> Result<State> {
    let w = j1::taylor_flow(law, z, h, TRUTH_ORDER, TRUTH_SUBSTEPS)?;
    flow_f64(&w, -h)
}

/// Seeded training states of the annulus (uniform in each invariant and in the angle).
pub fn draw_states(ann: &Annulus, n: usize, seed: u64) -> Vec<State> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = (ann.lo(), ann.hi());
    (0..n)
        .map(|_| {
            let mut x = [0.0; 3];
            for a in 0..3 {
                x[a] = lo[a] + (hi[a] - lo[a]) * rng.random::<f64>();
            }
            let ang = std::f64::consts::TAU * rng.random::<f64>();
            state_from_invariants(&x, ang)
        })
        .collect()
}

/// The state with invariants `x` at polar angle `ang`.
pub fn state_from_invariants(x: &[f64; 3], ang: f64) -> State {
    let (s, c) = ang.sin_cos();
    let r = x[0];
    let sr = r.sqrt();
    let (pr, pt) = (x[1] / sr, x[2] / sr);
    [r * c, r * s, pr * c - pt * s, pr * s + pt * c]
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
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

const MAGIC: &[u8; 8] = b"SJ2KCAC1";

fn blob_bytes(key: &str, data: &[f64]) -> Vec<u8> {
    let mut b = Vec::with_capacity(32 + key.len() + 8 * data.len());
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&(key.len() as u64).to_le_bytes());
    b.extend_from_slice(key.as_bytes());
    b.extend_from_slice(&(data.len() as u64).to_le_bytes());
    for v in data {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let ck = fnv1a(&b);
    b.extend_from_slice(&ck.to_le_bytes());
    b
}

/// Read a cache blob; `None` when absent, corrupt, or written under another key.
fn read_blob(path: &Path, key: &str) -> Option<Vec<f64>> {
    let b = std::fs::read(path).ok()?;
    if b.len() < 32 || &b[..8] != MAGIC {
        return None;
    }
    let (body, tail) = b.split_at(b.len() - 8);
    if fnv1a(body) != u64::from_le_bytes(tail.try_into().ok()?) {
        return None;
    }
    let kl = u64::from_le_bytes(body[8..16].try_into().ok()?) as usize;
    if body.len() < 24 + kl || &body[16..16 + kl] != key.as_bytes() {
        return None;
    }
    let n = u64::from_le_bytes(body[16 + kl..24 + kl].try_into().ok()?) as usize;
    let rest = &body[24 + kl..];
    if rest.len() != 8 * n {
        return None;
    }
    Some(
        rest.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect(),
    )
}

fn write_blob(dir: &Path, path: &Path, key: &str, data: &[f64]) -> Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::msg(format!("cannot create cache dir {}: {e}", dir.display())))?;
    atomic_write(path, &blob_bytes(key, data))
}

/// Cache file paths `(data, fit)` of a training configuration.
pub fn cache_paths(sys: &System, law: &ForceLaw<f64>, cfg: &J2kConfig) -> (PathBuf, PathBuf) {
    let (dk, fk) = keys(sys, law, cfg);
    let dir = cfg.cache_dir();
    (
        dir.join(format!("j2k-data-{:016x}.bin", fnv1a(dk.as_bytes()))),
        dir.join(format!("j2k-fit-{:016x}.bin", fnv1a(fk.as_bytes()))),
    )
}

fn keys(sys: &System, law: &ForceLaw<f64>, cfg: &J2kConfig) -> (String, String) {
    let a = &cfg.annulus;
    let data = format!(
        "{CODE_VERSION};truth=taylor{TRUTH_ORDER}x{TRUTH_SUBSTEPS};sys={:?};law={:?};n={};seed={};h={:016x};ann={:016x},{:016x},{:016x},{:016x}",
        sys,
        law,
        cfg.n_train,
        cfg.seed,
        cfg.h.to_bits(),
        a.r_lo.to_bits(),
        a.r_hi.to_bits(),
        a.pr_half.to_bits(),
        a.pt_half.to_bits()
    );
    let fit = format!("{data};degree={};rcond={:e}", cfg.degree, RCOND);
    (data, fit)
}

/// Least squares `Psi C = Y` (m x N, m x 4) by a chunked Householder QR of `[Psi | Y]`
/// (parallel, deterministic) and an SVD of the N x N factor with cutoff `RCOND`.
/// Returns `C` (N x 4, row-major per feature) and the relative residual.
fn least_squares(feats: &[f64], y: &[[f64; 4]], nf: usize) -> Result<(Vec<f64>, f64)> {
    let m = y.len();
    let nc = nf + 4;
    const CHUNK: usize = 2048;
    let nchunks = m.div_ceil(CHUNK);
    let rs: Vec<DMatrix<f64>> = (0..nchunks)
        .into_par_iter()
        .map(|c| {
            let (a, b) = (c * CHUNK, ((c + 1) * CHUNK).min(m));
            let mat = DMatrix::from_fn(b - a, nc, |i, j| {
                if j < nf {
                    feats[(a + i) * nf + j]
                } else {
                    y[a + i][j - nf]
                }
            });
            mat.qr().r()
        })
        .collect();
    let rows: usize = rs.iter().map(|r| r.nrows()).sum();
    let mut stack = DMatrix::zeros(rows, nc);
    let mut off = 0;
    for r in &rs {
        stack.view_mut((off, 0), (r.nrows(), nc)).copy_from(r);
        off += r.nrows();
    }
    let r = stack.qr().r();
    if r.nrows() < nf {
        return Err(Error::domain(
            "n_train",
            m,
            "fewer training states than dictionary features",
        ));
    }
    let r11 = r.view((0, 0), (nf, nf)).into_owned();
    let qty = r.view((0, nf), (nf, 4)).into_owned();
    let svd = r11.svd(true, true);
    let smax = svd.singular_values.max();
    if !(smax > 0.0) || !smax.is_finite() {
        return Err(Error::msg(
            "J2K least squares: dictionary matrix is zero or non-finite",
        ));
    }
    let c = svd
        .solve(&qty, RCOND * smax)
        .map_err(|e| Error::msg(format!("J2K least squares: {e}")))?;
    let mut coef = vec![0.0; nf * 4];
    for f in 0..nf {
        for k in 0..4 {
            coef[f * 4 + k] = c[(f, k)];
        }
    }
    // residual, directly
    let (num, den) = (0..m)
        .into_par_iter()
        .map(|i| {
            let mut e = 0.0;
            let mut s = 0.0;
            for k in 0..4 {
                let mut p = 0.0;
                for f in 0..nf {
                    p += feats[i * nf + f] * coef[f * 4 + k];
                }
                e += (p - y[i][k]).powi(2);
                s += y[i][k].powi(2);
            }
            (e, s)
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    let res = if den > 0.0 {
        (num / den).sqrt()
    } else {
        num.sqrt()
    };
    if coef.iter().any(|v| !v.is_finite()) {
        return Err(Error::msg("J2K least squares: non-finite coefficients"));
    }
    Ok((coef, res))
}

/// Training data `(states, W_true)`, from the cache or computed (rayon, order-preserving).
/// Returns `(states, W_true, from_cache, cache write error)`.
fn training_data(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &J2kConfig,
) -> Result<(Vec<State>, Vec<State>, bool, Option<String>)> {
    let (dk, _) = keys(sys, law, cfg);
    let (dpath, _) = cache_paths(sys, law, cfg);
    let states = draw_states(&cfg.annulus, cfg.n_train, cfg.seed);
    if let Some(v) = read_blob(&dpath, &dk) {
        if v.len() == 4 * cfg.n_train {
            let ws = v
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect();
            return Ok((states, ws, true, None));
        }
    }
    let ws: Vec<State> = states
        .par_iter()
        .map(|z| w_true(law, z, cfg.h))
        .collect::<Result<Vec<_>>>()?;
    let flat: Vec<f64> = ws.iter().flat_map(|w| w.iter().copied()).collect();
    let werr = write_blob(&cfg.cache_dir(), &dpath, &dk, &flat)
        .err()
        .map(|e| e.to_string());
    Ok((states, ws, false, werr))
}

impl J2k {
    /// Train (or load from the cache) the J2K map of `cfg` for `law` on `sys`.
    pub fn train(sys: &System, law: &ForceLaw<f64>, cfg: &J2kConfig) -> Result<J2k> {
        let t0 = Instant::now();
        if cfg.degree == 0 || cfg.degree > 20 {
            return Err(Error::domain("degree", cfg.degree, "must lie in 1..=20"));
        }
        if !(cfg.h.is_finite() && cfg.h > 0.0) {
            return Err(Error::domain(
                "h",
                cfg.h,
                "window length must be finite and positive",
            ));
        }
        cfg.annulus.check()?;
        let nf = n_features(cfg.degree);
        if cfg.n_train < nf {
            return Err(Error::domain(
                "n_train",
                cfg.n_train,
                "fewer training states than dictionary features",
            ));
        }
        let (_, fk) = keys(sys, law, cfg);
        let (_, fpath) = cache_paths(sys, law, cfg);
        let mut map = J2k {
            degree: Some(cfg.degree),
            h: cfg.h,
            annulus: cfg.annulus,
            seed: cfg.seed,
            n_train: cfg.n_train,
            ..J2k::identity(law, cfg.proj)
        };
        if let Some(v) = read_blob(&fpath, &fk) {
            if v.len() == 1 + 4 * nf {
                map.residual = v[0];
                map.coef = v[1..].to_vec();
                map.fit_from_cache = true;
                map.data_from_cache = true;
                map.train_seconds = t0.elapsed().as_secs_f64();
                return Ok(map);
            }
        }
        let td = Instant::now();
        let (states, ws, cached, werr) = training_data(sys, law, cfg)?;
        map.cache_error = werr;
        map.data_seconds = td.elapsed().as_secs_f64();
        map.data_from_cache = cached;
        let tf = Instant::now();
        let (lo, hi) = (cfg.annulus.lo(), cfg.annulus.hi());
        let mut feats = vec![0.0; states.len() * nf];
        feats
            .par_chunks_mut(nf)
            .zip(states.par_iter())
            .for_each(|(row, z)| {
                let (x, _, _) = invariants(z);
                dictionary(&x, &lo, &hi, cfg.degree, row);
            });
        let y: Vec<[f64; 4]> = states
            .iter()
            .zip(&ws)
            .map(|(z, w)| encode(law, z, w, cfg.h))
            .collect();
        let (coef, res) = least_squares(&feats, &y, nf)?;
        map.coef = coef;
        map.residual = res;
        map.fit_seconds = tf.elapsed().as_secs_f64();
        let mut blob = Vec::with_capacity(1 + 4 * nf);
        blob.push(res);
        blob.extend_from_slice(&map.coef);
        if let Err(e) = write_blob(&cfg.cache_dir(), &fpath, &fk, &blob) {
            map.cache_error.get_or_insert(e.to_string());
        }
        map.train_seconds = t0.elapsed().as_secs_f64();
        Ok(map)
    }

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
        }
    }

    /// Predicted interaction-picture endpoint `W(z)` for the trained window.
    pub fn predict_w(&self, z: &State) -> Result<State> {
        if z.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                t: f64::NAN,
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
        let nf = n_features(d);
        let mut psi = [0.0f64; 1771]; // n_features(20)
        dictionary(
            &x,
            &self.annulus.lo(),
            &self.annulus.hi(),
            d,
            &mut psi[..nf],
        );
        let mut c = [0.0f64; 4];
        for (f, p) in psi[..nf].iter().enumerate() {
            let row = &self.coef[f * 4..f * 4 + 4];
            for k in 0..4 {
                c[k] += p * row[k];
            }
        }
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
            .filter(|d| (1..=20).contains(d))
            .ok_or_else(|| bad("expected j2k-d<d> with 1 <= d <= 20, or j2k-identity"))?;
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
