//! J2K training: the seeded states of the annulus, `W_true` on them, and the least squares
//! of the dictionary coefficients (both cached on disk by [`super::cache`]).

use super::cache::{read_blob, write_blob};
use super::{dictionary, invariants, n_features, prior, J2k, MAX_DEGREE};
use crate::error::{Error, Result};
use crate::maps::j1;
use crate::output::blob;
use crate::physics::kepler::flow_f64;
use crate::physics::system::{ForceLaw, State, System};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Version of the training code; part of every cache key (and of the learned J2K files'
/// keys). v2: the Kepler kernel of issue 16, whose backward flows (the data's `W_true`) differ
/// from v1's in the last bits. Under v1 a cache written by the earlier kernel made a
/// retrain depend on the machine's cache (measured: of the shipped nn-j2k files, seed 1
/// retrained to its bits here and seeds 2 and 3 did not).
pub const CODE_VERSION: &str = "j2k-v2";
/// Relative singular-value cutoff of the least squares (`sigma < RCOND sigma_max` dropped).
pub const RCOND: f64 = 1e-13;
/// Default seed of the data draw.
pub const DEFAULT_SEED: u64 = 20_150_101;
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
    pub fn lo(&self) -> [f64; 3] {
        [self.r_lo, -self.pr_half, 1.0 - self.pt_half]
    }
    pub fn hi(&self) -> [f64; 3] {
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
    /// Total Chebyshev degree d (1..=[`MAX_DEGREE`]).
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
    /// The cache directory: the `cache_dir` field, else the default described there.
    pub(super) fn cache_dir(&self) -> PathBuf {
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

/// Encode `w - z` in z's frame, divided by the prior: the regression target.
pub fn encode(law: &ForceLaw<f64>, z: &State, w: &State, h: f64) -> [f64; 4] {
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
pub fn training_data(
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
        if cfg.degree == 0 || cfg.degree > MAX_DEGREE {
            return Err(Error::domain(
                "degree",
                cfg.degree,
                &format!("must lie in 1..={MAX_DEGREE}"),
            ));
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
}

/// Cache file paths `(data, fit)` of a training configuration.
pub fn cache_paths(sys: &System, law: &ForceLaw<f64>, cfg: &J2kConfig) -> (PathBuf, PathBuf) {
    let (dk, fk) = keys(sys, law, cfg);
    let dir = cfg.cache_dir();
    (
        dir.join(format!("j2k-data-{:016x}.bin", blob::fnv1a(dk.as_bytes()))),
        dir.join(format!("j2k-fit-{:016x}.bin", blob::fnv1a(fk.as_bytes()))),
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
