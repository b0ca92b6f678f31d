//! Injection–recovery campaigns (issue 18): many injections drawn from a spec's prior, each
//! with its own noise, each recovered; the credible level of the injected value per
//! parameter, the PP plot with its binomial band, one-sample KS p-values against
//! Uniform(0, 1), and a table of biases (bilby_pipe's `pp_test`).
//!
//! Reproducibility. Injection `k` of a campaign of seed `S` has the seed
//! [`injection_seed`]`(S, k)` (splitmix64 mixing, never the shard or the thread), from which
//! its prior draws, its noise and its sampler's seed follow ([`sub_seed`]); a campaign split
//! into any number of shards ([`Shard`]) computes every injection exactly as one process
//! does, and [`merge`] reads the results in index order, so the merged report is
//! bit-identical however the campaign ran.
//!
//! Recovery. Fast mode: the spec's joint fit (Levenberg–Marquardt from the spec's starts)
//! and its Fisher covariance, a Gaussian posterior in the fit's coordinates (ln kappa, p)
//! truncated to the priors' box; the credible level of the truth is each 1-D marginal's
//! CDF at the truth ([`truncated_bivariate_levels`]). Full mode: the ensemble sampler
//! of `sinfonia sample`, the level the fraction of posterior samples below the truth
//! ([`rank_level`]).

use crate::error::{Error, Result};
use crate::inference::instrument::Prepared;
use crate::inference::joint::{self, ln_erfc};
use crate::inference::likelihood::Param;
use crate::inference::noisy;
use crate::inference::priors::Prior;
use crate::inference::spec::{DataPlan, FitPlan, Injection, SigmaPlan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::SQRT_2;

/// The format tag of campaign files (manifest, results, merged report).
pub const FORMAT: &str = "sinfonia-campaign-1";

/// The parameters a campaign draws and calibrates, in the joint model's order.
pub const PARAMS: [&str; 2] = ["kappa", "p"];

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

// ---------------------------------------------------------------------------------------
// seeds

/// splitmix64 (Steele, Lea & Flood 2014; the finaliser of Java's `SplittableRandom`): a
/// bijection of u64 with full avalanche, the mixing function of every campaign seed.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of injection `index` of a campaign of seed `seed`: a function of the pair alone
/// (never of the shard or the thread that runs it).
pub fn injection_seed(seed: u64, index: u64) -> u64 {
    splitmix64(splitmix64(seed) ^ splitmix64(index ^ 0x5EED_CA3A_16A1_0000))
}

/// The streams of one injection.
pub const STREAM_PRIOR: u64 = 1;
pub const STREAM_NOISE: u64 = 2;
pub const STREAM_SAMPLER: u64 = 3;

/// An injection's seed for one of its streams ([`STREAM_PRIOR`], ...).
pub fn sub_seed(injection_seed: u64, stream: u64) -> u64 {
    splitmix64(injection_seed ^ splitmix64(stream))
}

/// The injected parameters of one injection: one uniform per parameter from the prior
/// stream, through each prior's inverse CDF.
pub fn draw(priors: &[Prior], injection_seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(injection_seed, STREAM_PRIOR));
    priors
        .iter()
        .map(|p| p.from_unit(rng.random::<f64>()))
        .collect()
}

// ---------------------------------------------------------------------------------------
// shards

/// Shard `index` of `count` (`--shard i/n`, 0 <= i < n): the injections (or grid cells)
/// `k` with `k mod n = i`, so that every index belongs to exactly one shard.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// The most shards a campaign or landscape is split into.
pub const MAX_SHARDS: usize = 100_000;

impl Shard {
    /// The whole job as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parse `i/n` (0 <= i < n <= [`MAX_SHARDS`]).
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = |why: &str| Error::domain("shard", s, why);
        let (a, b) = s.split_once('/').ok_or_else(|| {
            bad("expected i/n with 0 <= i < n, e.g. 0/4 (Slurm's array index / the array size)")
        })?;
        let index: usize = a
            .trim()
            .parse()
            .map_err(|_| bad("the shard index i of i/n is not a non-negative integer"))?;
        let count: usize = b
            .trim()
            .parse()
            .map_err(|_| bad("the shard count n of i/n is not a positive integer"))?;
        if count == 0 || count > MAX_SHARDS {
            return Err(bad(&format!(
                "the shard count n must lie in 1 ..= {MAX_SHARDS}"
            )));
        }
        if index >= count {
            return Err(bad(&format!(
                "the shard index must be below the shard count (0 <= i < {count}; shards are numbered from 0)"
            )));
        }
        Ok(Shard { index, count })
    }

    /// Whether index `k` belongs to this shard.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// This shard's indices of `0 .. n`, ascending.
    pub fn indices(&self, n: usize) -> impl Iterator<Item = usize> + '_ {
        (self.index..n).step_by(self.count)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// `--shard` as clap parses it: a malformed shard is a usage error (exit 2).
pub fn shard_arg(s: &str) -> std::result::Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.to_string())
}

// ---------------------------------------------------------------------------------------
// statistics

/// Standard normal CDF, accurate in both tails (`erfc` through [`ln_erfc`]).
pub fn normal_cdf(z: f64) -> f64 {
    if z < 0.0 {
        0.5 * ln_erfc(-z / SQRT_2).exp()
    } else {
        1.0 - 0.5 * ln_erfc(z / SQRT_2).exp()
    }
}

/// The CDF at `x` of a normal of `mean` and `sd` truncated to `[lo, hi]` (0 below, 1 above).
pub fn truncated_normal_cdf(x: f64, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    if x <= lo {
        return 0.0;
    }
    if x >= hi {
        return 1.0;
    }
    let (a, b, z) = (
        normal_cdf((lo - mean) / sd),
        normal_cdf((hi - mean) / sd),
        normal_cdf((x - mean) / sd),
    );
    if b - a <= 0.0 {
        // the whole Gaussian lies beyond one end of the support: the truncated law is the
        // mass at that end; the level is where x sits between the ends
        return if mean <= lo { 0.0 } else { 1.0 };
    }
    ((z - a) / (b - a)).clamp(0.0, 1.0)
}

/// The credible levels of `t` under a bivariate Gaussian (mean `m`, covariance `c`)
/// truncated to the box `[lo, hi]`: `P(X_k < t_k | X in box)` for k = 0, 1, each by
/// Simpson's rule (2000 intervals) over the other coordinate of the conditional normal CDF
/// (the fast mode's posterior with flat priors in the fit's coordinates: the truncation of
/// one parameter moves the other's marginal through their correlation). Where the other
/// coordinate's box holds no Gaussian mass in f64, or the correlation is 1, each marginal is
/// truncated alone ([`truncated_normal_cdf`]).
pub fn truncated_bivariate_levels(
    m: [f64; 2],
    c: [[f64; 2]; 2],
    lo: [f64; 2],
    hi: [f64; 2],
    t: [f64; 2],
) -> [f64; 2] {
    let sd = [c[0][0].sqrt(), c[1][1].sqrt()];
    let rho = (c[0][1] / (sd[0] * sd[1])).clamp(-1.0, 1.0);
    let mut out = [0.0; 2];
    for k in 0..2 {
        let j = 1 - k;
        let alone = truncated_normal_cdf(t[k], m[k], sd[k], lo[k], hi[k]);
        let sc = sd[k] * (1.0 - rho * rho).sqrt();
        let (a, b) = (
            lo[j].max(m[j] - 12.0 * sd[j]),
            hi[j].min(m[j] + 12.0 * sd[j]),
        );
        if !(sc > 0.0 && sc.is_finite() && a < b) {
            out[k] = alone;
            continue;
        }
        if t[k] <= lo[k] || t[k] >= hi[k] {
            out[k] = if t[k] <= lo[k] { 0.0 } else { 1.0 };
            continue;
        }
        let n = 2000;
        let h = (b - a) / n as f64;
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..=n {
            let x = a + h * i as f64;
            let w = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let z = (x - m[j]) / sd[j];
            let wx = w * (-0.5 * z * z).exp();
            let mu = m[k] + rho * sd[k] * z;
            let f_lo = normal_cdf((lo[k] - mu) / sc);
            num += wx * (normal_cdf((t[k] - mu) / sc) - f_lo);
            den += wx * (normal_cdf((hi[k] - mu) / sc) - f_lo);
        }
        out[k] = if den > 0.0 {
            (num / den).clamp(0.0, 1.0)
        } else {
            alone
        };
    }
    out
}

/// The credible level of `truth` among posterior `samples`: the fraction below it (ties
/// count one half).
pub fn rank_level(samples: &[f64], truth: f64) -> f64 {
    let below = samples.iter().filter(|&&s| s < truth).count() as f64;
    let ties = samples.iter().filter(|&&s| s == truth).count() as f64;
    (below + 0.5 * ties) / samples.len() as f64
}

/// The one-sample Kolmogorov–Smirnov statistic of `x` against Uniform(0, 1):
/// `D = max_i max(i/n - x_(i), x_(i) - (i-1)/n)`.
pub fn ks_statistic(x: &[f64]) -> f64 {
    let mut s: Vec<f64> = x.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len() as f64;
    s.iter()
        .enumerate()
        .map(|(i, &v)| {
            let v = v.clamp(0.0, 1.0);
            ((i + 1) as f64 / n - v).max(v - i as f64 / n)
        })
        .fold(0.0, f64::max)
}

/// Kolmogorov's limiting distribution's survival function
/// `Q_KS(lambda) = 2 sum_{j>=1} (-1)^{j-1} exp(-2 j^2 lambda^2)` (Kolmogorov 1933), summed
/// directly for `lambda >= 1.18`; below, its Jacobi-theta form
/// `1 - sqrt(2 pi)/lambda sum_{j>=1} exp(-(2j-1)^2 pi^2 / (8 lambda^2))`, which converges
/// fast there (Numerical Recipes, 3rd ed., section 6.14.12).
pub fn kolmogorov_q(lambda: f64) -> f64 {
    if !(lambda > 0.0) {
        return 1.0;
    }
    if lambda < 1.18 {
        let y = (-std::f64::consts::PI * std::f64::consts::PI / (8.0 * lambda * lambda)).exp();
        // y^1 + y^9 + y^25 + y^49 + ... (the odd squares)
        let mut s = 0.0;
        for j in 1..=8 {
            let k = (2 * j - 1) as i32;
            s += y.powi(k * k);
        }
        (1.0 - (2.0 * std::f64::consts::PI).sqrt() / lambda * s).clamp(0.0, 1.0)
    } else {
        let mut s = 0.0;
        for j in 1..=100 {
            let t = (-2.0 * (j * j) as f64 * lambda * lambda).exp();
            s += if j % 2 == 1 { t } else { -t };
            if t < 1e-17 {
                break;
            }
        }
        (2.0 * s).clamp(0.0, 1.0)
    }
}

/// The exact CDF `P(D_n < d)` of the one-sample KS statistic on `n` points, by Durbin's
/// matrix method as Marsaglia, Tsang & Wang evaluate it ("Evaluating Kolmogorov's
/// distribution", J. Stat. Softw. 8(18), 2003): `n!/n^n (H^n)_{kk}` with `k = floor(n d) + 1`,
/// `H` of order `2k - 1`, the power by squaring with a decimal exponent kept aside (no
/// overflow).
pub fn ks_cdf_exact(n: usize, d: f64) -> f64 {
    if d <= 0.0 {
        return 0.0;
    }
    if d >= 1.0 {
        return 1.0;
    }
    let nf = n as f64;
    let k = (nf * d) as usize + 1;
    let m = 2 * k - 1;
    let h = k as f64 - nf * d;
    let mut hm = vec![0.0f64; m * m];
    for i in 0..m {
        for j in 0..m {
            if i + 1 >= j {
                hm[i * m + j] = 1.0;
            }
        }
    }
    for i in 0..m {
        hm[i * m] -= h.powi(i as i32 + 1);
        hm[(m - 1) * m + i] -= h.powi((m - i) as i32);
    }
    if 2.0 * h - 1.0 > 0.0 {
        hm[(m - 1) * m] += (2.0 * h - 1.0).powi(m as i32);
    }
    for i in 0..m {
        for j in 0..m {
            if i + 1 > j {
                for g in 1..=(i + 1 - j) {
                    hm[i * m + j] /= g as f64;
                }
            }
        }
    }
    let mul = |a: &[f64], b: &[f64]| -> Vec<f64> {
        let mut c = vec![0.0; m * m];
        for i in 0..m {
            for l in 0..m {
                let x = a[i * m + l];
                if x != 0.0 {
                    for j in 0..m {
                        c[i * m + j] += x * b[l * m + j];
                    }
                }
            }
        }
        c
    };
    // (matrix, decimal exponent): rescaled by 1e-140 whenever its centre passes 1e140
    let norm = |v: &mut Vec<f64>, e: &mut i32| {
        if v[(k - 1) * m + k - 1] > 1e140 {
            v.iter_mut().for_each(|x| *x *= 1e-140);
            *e += 140;
        }
    };
    let mut r: Vec<f64> = (0..m * m)
        .map(|i| if i / m == i % m { 1.0 } else { 0.0 })
        .collect();
    let mut re = 0i32;
    let (mut p, mut pe) = (hm, 0i32);
    let mut e = n;
    while e > 0 {
        if e & 1 == 1 {
            r = mul(&r, &p);
            re += pe;
            norm(&mut r, &mut re);
        }
        e >>= 1;
        if e > 0 {
            p = mul(&p, &p);
            pe *= 2;
            norm(&mut p, &mut pe);
        }
    }
    let mut s = r[(k - 1) * m + k - 1];
    for i in 1..=n {
        s *= i as f64 / nf;
        if s < 1e-140 {
            s *= 1e140;
            re -= 140;
        }
    }
    (s * 10f64.powi(re)).clamp(0.0, 1.0)
}

/// The KS p-value `P(D_n >= d)` of a statistic `d` on `n` points: exact
/// ([`ks_cdf_exact`]) for `n <= 2000` where `n d^2 < 18` (beyond, p < 1e-15), else the
/// Kolmogorov limit with Stephens' (1970) finite-n correction,
/// `Q_KS((sqrt n + 0.12 + 0.11/sqrt n) d)` (Numerical Recipes, 3rd ed., eq. 14.3.18).
pub fn ks_pvalue(d: f64, n: usize) -> f64 {
    if n == 0 {
        return f64::NAN;
    }
    let nf = n as f64;
    if n <= 2000 && nf * d * d < 18.0 {
        return (1.0 - ks_cdf_exact(n, d)).clamp(0.0, 1.0);
    }
    let sn = nf.sqrt();
    kolmogorov_q((sn + 0.12 + 0.11 / sn) * d)
}

/// `ln C(n, k)` for every k in `0 ..= n`, by the running product (exact to rounding, no
/// gamma function).
fn ln_binomial_coefficients(n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n + 1);
    let mut acc = 0.0;
    out.push(0.0);
    for k in 1..=n {
        acc += ((n - k + 1) as f64).ln() - (k as f64).ln();
        out.push(acc);
    }
    out
}

/// The `q`-quantile of Binomial(n, x): the smallest k with `P(K <= k) >= q` (scipy's
/// `binom.ppf`), the pmf summed in log space.
pub fn binomial_quantile(n: usize, x: f64, q: f64) -> usize {
    binomial_quantile_with(&ln_binomial_coefficients(n), n, x, q)
}

fn binomial_quantile_with(lnc: &[f64], n: usize, x: f64, q: f64) -> usize {
    if x <= 0.0 {
        return 0;
    }
    if x >= 1.0 {
        return n;
    }
    let (lx, l1x) = (x.ln(), (-x).ln_1p());
    let mut cdf = 0.0;
    for k in 0..=n {
        cdf += (lnc[k] + k as f64 * lx + (n - k) as f64 * l1x).exp();
        // a relative slack of 1e-12 against the rounding of the running sum
        if cdf >= q * (1.0 - 1e-12) {
            return k;
        }
    }
    n
}

/// The central `level` band of the PP plot at each `x`: the `(1 - level)/2` and
/// `(1 + level)/2` quantiles of Binomial(n, x), over n (bilby's `make_pp_plot` band).
pub fn binomial_band(n: usize, xs: &[f64], level: f64) -> (Vec<f64>, Vec<f64>) {
    let lnc = ln_binomial_coefficients(n);
    let (qlo, qhi) = (0.5 * (1.0 - level), 0.5 * (1.0 + level));
    xs.iter()
        .map(|&x| {
            (
                binomial_quantile_with(&lnc, n, x, qlo) as f64 / n as f64,
                binomial_quantile_with(&lnc, n, x, qhi) as f64 / n as f64,
            )
        })
        .unzip()
}

/// The PP curve: the fraction of `levels` below each `x`.
pub fn pp_curve(levels: &[f64], xs: &[f64]) -> Vec<f64> {
    let n = levels.len() as f64;
    xs.iter()
        .map(|&x| levels.iter().filter(|&&l| l < x).count() as f64 / n)
        .collect()
}

/// Fisher's combined p-value of independent p-values: `-2 sum ln p_i ~ chi^2_{2k}`, whose
/// survival function for an even number of degrees of freedom is
/// `exp(-x/2) sum_{i<k} (x/2)^i / i!` (bilby's `combine_pvalues`).
pub fn fisher_combined(ps: &[f64]) -> f64 {
    if ps.is_empty() {
        return f64::NAN;
    }
    let x: f64 = ps
        .iter()
        .map(|p| -2.0 * p.max(f64::MIN_POSITIVE).ln())
        .sum();
    let h = 0.5 * x;
    let mut term = 1.0;
    let mut s = 1.0;
    for i in 1..ps.len() {
        term *= h / i as f64;
        s += term;
    }
    ((-h).exp() * s).clamp(0.0, 1.0)
}

/// The grid of credible levels the PP curves and the band are reported on (101 points).
pub fn pp_grid() -> Vec<f64> {
    (0..=100).map(|i| i as f64 / 100.0).collect()
}

// ---------------------------------------------------------------------------------------
// files

/// What every shard of a campaign agrees on (`DIR/campaign.json`): a shard that finds a
/// different manifest in its directory refuses to mix its results in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub spec: String,
    /// FNV-1a of the spec file's bytes, hex.
    pub spec_hash: String,
    pub injections: usize,
    pub seed: u64,
    pub mode: Mode,
    pub params: Vec<String>,
    pub priors: Vec<Prior>,
    /// The per-sample noise sigma (rad, orbital phase).
    pub sigma_rad: f64,
    /// The span (`system.frac` of t_coal) and the samples per injection.
    pub frac: f64,
}

/// One injection's result (`DIR/injections/NNNNNN.json`): deterministic (no wall time), so
/// that a shard's file is byte-identical to a one-process run's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InjectionResult {
    pub format: String,
    pub index: usize,
    pub seed: u64,
    pub noise_seed: u64,
    /// `ok`, or `failed` (with `error`): a failed recovery is reported by the merge, never
    /// dropped silently.
    pub status: String,
    #[serde(default)]
    pub error: Option<String>,
    /// The injected values (natural units, [`PARAMS`] order).
    pub truth: Vec<f64>,
    /// The posterior's centre (fast: the fit; full: the median), natural units.
    #[serde(default)]
    pub estimate: Vec<f64>,
    /// The posterior's standard deviation in the fit's coordinates (ln kappa, p).
    #[serde(default)]
    pub sd_internal: Vec<f64>,
    /// The credible level of the truth per parameter (the posterior CDF there).
    #[serde(default)]
    pub credible_level: Vec<f64>,
    /// The optimiser converged (fast), the chains did (full).
    #[serde(default)]
    pub converged: bool,
    /// chi^2 per degree of freedom of the fit (fast mode).
    #[serde(default)]
    pub chi2_dof: Option<f64>,
}

impl InjectionResult {
    /// The file name of injection `index`.
    pub fn file_name(index: usize) -> String {
        format!("{index:06}.json")
    }
}

/// Per-parameter statistics of a merged campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamStats {
    pub name: String,
    pub ks_statistic: f64,
    pub ks_pvalue: f64,
    /// Mean of `estimate - truth` (natural units) and of `(estimate - truth) / truth`.
    pub mean_error: f64,
    pub mean_relative_error: f64,
    /// The standardised error `(estimate - truth) / sd` in the fit's coordinates: mean and
    /// standard deviation (0 and 1 for a calibrated Gaussian posterior).
    pub pull_mean: f64,
    pub pull_std: f64,
    /// The fraction of injections inside the central 68% and 90% credible intervals.
    pub coverage_68: f64,
    pub coverage_90: f64,
}

/// The PP plot's data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpData {
    pub x: Vec<f64>,
    /// The 90% binomial band of N recovered injections.
    pub band_level: f64,
    pub band_lo: Vec<f64>,
    pub band_hi: Vec<f64>,
    /// One curve per parameter ([`PARAMS`] order).
    pub curves: Vec<Vec<f64>>,
}

/// A failed injection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    pub index: usize,
    pub error: String,
}

/// The merged report (`sinfonia campaign merge`): no wall time, no shard id; the same bits
/// from one process or any number of shards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Merged {
    pub format: String,
    pub manifest: Manifest,
    /// Injections recovered (in the PP statistics), failed, and not converged among the
    /// recovered.
    pub recovered: usize,
    pub failed: Vec<Failure>,
    pub unconverged: Vec<usize>,
    pub params: Vec<ParamStats>,
    /// Fisher's combination of the per-parameter KS p-values.
    pub combined_pvalue: f64,
    pub pp: PpData,
    /// Every recovered injection's credible levels, in index order (`[index, levels...]`).
    pub credible_levels: Vec<(usize, Vec<f64>)>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn std_dev(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)).sqrt()
}

/// The internal (fit) coordinate of parameter `k` of [`PARAMS`].
pub fn internal(k: usize, v: f64) -> f64 {
    if k == 0 {
        v.ln()
    } else {
        v
    }
}

/// Merge a campaign's results (all `manifest.injections` of them, in index order).
pub fn merge(manifest: &Manifest, results: &[InjectionResult]) -> Result<Merged> {
    let np = manifest.params.len();
    let ok: Vec<&InjectionResult> = results.iter().filter(|r| r.status == "ok").collect();
    let failed: Vec<Failure> = results
        .iter()
        .filter(|r| r.status != "ok")
        .map(|r| Failure {
            index: r.index,
            error: r.error.clone().unwrap_or_default(),
        })
        .collect();
    if ok.is_empty() {
        return Err(Error::msg(format!(
            "campaign {}: none of its {} injections was recovered (first failure: {})",
            manifest.spec,
            results.len(),
            failed.first().map(|f| f.error.as_str()).unwrap_or("-")
        )));
    }
    let n = ok.len();
    let xs = pp_grid();
    let level = 0.9;
    let (band_lo, band_hi) = binomial_band(n, &xs, level);
    let mut params = Vec::new();
    let mut curves = Vec::new();
    for k in 0..np {
        let lv: Vec<f64> = ok.iter().map(|r| r.credible_level[k]).collect();
        let d = ks_statistic(&lv);
        let err: Vec<f64> = ok.iter().map(|r| r.estimate[k] - r.truth[k]).collect();
        let rel: Vec<f64> = ok
            .iter()
            .map(|r| (r.estimate[k] - r.truth[k]) / r.truth[k])
            .collect();
        let pulls: Vec<f64> = ok
            .iter()
            .map(|r| (internal(k, r.estimate[k]) - internal(k, r.truth[k])) / r.sd_internal[k])
            .collect();
        let inside =
            |w: f64| lv.iter().filter(|&&l| (l - 0.5).abs() < 0.5 * w).count() as f64 / n as f64;
        params.push(ParamStats {
            name: manifest.params[k].clone(),
            ks_statistic: d,
            ks_pvalue: ks_pvalue(d, n),
            mean_error: mean(&err),
            mean_relative_error: mean(&rel),
            pull_mean: mean(&pulls),
            pull_std: std_dev(&pulls),
            coverage_68: inside(0.6827),
            coverage_90: inside(0.9),
        });
        curves.push(pp_curve(&lv, &xs));
    }
    let combined_pvalue = fisher_combined(&params.iter().map(|p| p.ks_pvalue).collect::<Vec<_>>());
    Ok(Merged {
        format: FORMAT.into(),
        manifest: manifest.clone(),
        recovered: n,
        failed,
        unconverged: ok
            .iter()
            .filter(|r| !r.converged)
            .map(|r| r.index)
            .collect(),
        params,
        combined_pvalue,
        pp: PpData {
            x: xs,
            band_level: level,
            band_lo,
            band_hi,
            curves,
        },
        credible_levels: ok
            .iter()
            .map(|r| (r.index, r.credible_level.clone()))
            .collect(),
    })
}

// ---------------------------------------------------------------------------------------
// the campaign's plan and one injection

/// A campaign's base plan, checked: synthesised data, a known noise sigma, and explicit
/// `[prior]` kappa and p to draw from. Returns the priors ([`PARAMS`] order).
pub fn campaign_priors(plan: &FitPlan) -> Result<Vec<Prior>> {
    let name = plan.name();
    if !matches!(plan.data, DataPlan::Truth(_)) {
        return Err(Error::msg(format!(
            "{name}: a campaign synthesises its data: data.source = \"truth\" (the injected kappa, p are drawn from [prior])"
        )));
    }
    let lp = plan.likelihood.ok_or_else(|| {
        Error::msg(format!(
            "{name}: a campaign needs the likelihood mode: add [noise] with a known sigma"
        ))
    })?;
    if !matches!(lp.sigma, SigmaPlan::Known(_)) || !lp.noisy {
        return Err(Error::msg(format!(
            "{name}: a campaign needs a known noise sigma: [noise] sigma = a number"
        )));
    }
    let given = plan.spec.prior.unwrap_or_default();
    let (Some(_), Some(_)) = (given.kappa, given.p) else {
        return Err(Error::msg(format!(
            "{name}: a campaign draws its injections from the spec's prior: give both [prior] kappa and p"
        )));
    };
    let pr = plan.priors()?;
    let (Some(k), Some(p)) = (pr[0], pr[1]) else {
        return Err(Error::msg(format!(
            "{name}: a campaign draws kappa and p: their priors must not be `fixed`"
        )));
    };
    if k.support()[0] <= 0.0 {
        return Err(Error::msg(format!(
            "{name}: field `prior.kappa`: a campaign's kappa prior must lie above 0"
        )));
    }
    Ok(vec![k, p])
}

/// The plan of one injection: the base plan with the drawn `(kappa, p)` as the truth and
/// the injection's noise seed.
pub fn injection_plan(base: &FitPlan, truth: &[f64], noise_seed: u64) -> FitPlan {
    let mut plan = base.clone();
    let inj = Injection {
        kappa: truth[0],
        p: truth[1],
        beta: 0.0,
    };
    plan.data = DataPlan::Truth(inj);
    plan.spec.data.kappa = truth[0];
    plan.spec.data.p = truth[1];
    if let Some(lp) = plan.likelihood.as_mut() {
        lp.seed = noise_seed;
    }
    if let Some(n) = plan.spec.noise.as_mut() {
        n.seed = noise_seed;
    }
    plan
}

/// The recovery of one injection (before it is written).
pub struct Recovery {
    pub estimate: Vec<f64>,
    pub sd_internal: Vec<f64>,
    pub credible_level: Vec<f64>,
    pub converged: bool,
    pub chi2_dof: Option<f64>,
}

/// The prior's support in the fit's coordinate.
fn internal_support(k: usize, p: &Prior) -> [f64; 2] {
    let [lo, hi] = p.support();
    [internal(k, lo), internal(k, hi)]
}

/// Fast mode: the joint fit (the spec's starts, LM) and its Fisher covariance; the credible
/// levels of the truth by the marginals of the Gaussian in (ln kappa, p) truncated to the
/// priors' box (free vacuum parameters marginalised: the (ln kappa, p) block).
pub fn recover_fast(
    plan: &FitPlan,
    prep: &Prepared,
    priors: &[Prior],
    truth: &[f64],
) -> Result<Recovery> {
    let lp = plan
        .likelihood
        .ok_or_else(|| Error::msg("a campaign needs the likelihood mode"))?;
    let data = noisy::samples(&prep.data, &lp, plan.t_end)?;
    let j = noisy::joint_model(plan, prep, &lp, &data)?;
    let fit = joint::fit_drag(&j, j.base, &plan.starts, plan.spec.fit.lm_iters)?;
    let cov = fit.cov.as_ref().ok_or_else(|| {
        Error::msg("the Fisher matrix is singular at the fit: no Gaussian posterior")
    })?;
    let mut idx = [0usize; 2];
    for (k, par) in [Param::LnKappa, Param::P].into_iter().enumerate() {
        idx[k] = fit
            .free
            .iter()
            .position(|p| *p == par)
            .ok_or_else(|| Error::msg("the drag parameters are not free"))?;
        let v = cov[(idx[k], idx[k])];
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::msg(format!(
                "the Fisher variance of {} is {v}: no Gaussian posterior",
                PARAMS[k]
            )));
        }
    }
    let m = [fit.full[Param::LnKappa.index()], fit.full[Param::P.index()]];
    let c = [
        [cov[(idx[0], idx[0])], cov[(idx[0], idx[1])]],
        [cov[(idx[1], idx[0])], cov[(idx[1], idx[1])]],
    ];
    let [lo0, hi0] = internal_support(0, &priors[0]);
    let [lo1, hi1] = internal_support(1, &priors[1]);
    let level = truncated_bivariate_levels(
        m,
        c,
        [lo0, lo1],
        [hi0, hi1],
        [internal(0, truth[0]), internal(1, truth[1])],
    )
    .to_vec();
    let estimate = vec![Param::LnKappa.natural(m[0]), Param::P.natural(m[1])];
    let sd = vec![c[0][0].sqrt(), c[1][1].sqrt()];
    Ok(Recovery {
        estimate,
        sd_internal: sd,
        credible_level: level,
        converged: fit.run.converged,
        chi2_dof: Some(fit.chi2_data / fit.dof as f64),
    })
}

/// Full mode: the ensemble sampler of `sinfonia sample` (seeded by the injection's sampler
/// stream); the level the truth's rank among the equal-weight samples.
pub fn recover_full(
    plan: &FitPlan,
    prep: &Prepared,
    truth: &[f64],
    sampler_seed: u64,
) -> Result<Recovery> {
    use crate::inference::sample::{sample, SamplerKind};
    let r = sample(
        plan,
        prep,
        SamplerKind::Ensemble,
        Some(sampler_seed),
        &|_| {},
        None,
    )?;
    let post = &r.posterior;
    let mut estimate = Vec::new();
    let mut sd = Vec::new();
    let mut level = Vec::new();
    for (k, name) in PARAMS.iter().enumerate() {
        let c = post
            .names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| Error::msg(format!("the posterior has no column {name}")))?;
        let col: Vec<f64> = post.samples.iter().map(|row| row[c]).collect();
        let mut s = col.clone();
        s.sort_by(f64::total_cmp);
        estimate.push(s[s.len() / 2]);
        let ic: Vec<f64> = col.iter().map(|&v| internal(k, v)).collect();
        sd.push(std_dev(&ic));
        level.push(rank_level(&col, truth[k]));
    }
    let converged = r.report.ensemble.as_ref().is_none_or(|e| e.converged);
    Ok(Recovery {
        estimate,
        sd_internal: sd,
        credible_level: level,
        converged,
        chi2_dof: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// splitmix64's published outputs from state 0 (the state advanced by the golden gamma
    /// each call): 0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F.
    #[test]
    fn splitmix64_matches_the_reference_stream() {
        let g = 0x9E37_79B9_7F4A_7C15u64;
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(g), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(splitmix64(g.wrapping_mul(2)), 0x06C4_5D18_8009_454F);
    }

    /// Seeds depend on (S, index) only, differ across indices and seeds, and the draws are
    /// reproducible and within the priors.
    #[test]
    fn injection_seeds_are_a_function_of_seed_and_index() {
        let mut seen = std::collections::HashSet::new();
        for s in [0u64, 1, 42] {
            for k in 0..1000u64 {
                assert!(seen.insert(injection_seed(s, k)), "collision at ({s}, {k})");
            }
        }
        assert_eq!(injection_seed(7, 3), injection_seed(7, 3));
        let pr = [
            Prior::LogUniform {
                min: 1e-6,
                max: 1e-5,
            },
            Prior::Uniform { min: 0.5, max: 1.5 },
        ];
        let a = draw(&pr, injection_seed(7, 3));
        assert_eq!(a, draw(&pr, injection_seed(7, 3)));
        assert!(a[0] >= 1e-6 && a[0] <= 1e-5 && a[1] >= 0.5 && a[1] <= 1.5);
        assert_ne!(a, draw(&pr, injection_seed(7, 4)));
        assert_ne!(
            sub_seed(injection_seed(7, 3), STREAM_NOISE),
            sub_seed(injection_seed(7, 3), STREAM_SAMPLER)
        );
        // the draws of many injections are uniform in the prior's CDF (KS against U(0,1))
        let u: Vec<f64> = (0..2000)
            .map(|k| {
                let x = draw(&pr, injection_seed(11, k))[1];
                x - 0.5
            })
            .collect();
        assert!(ks_pvalue(ks_statistic(&u), u.len()) > 1e-3);
    }

    /// Every index belongs to exactly one shard, for many (N, n).
    #[test]
    fn shards_partition_the_indices() {
        for n_inj in [0usize, 1, 7, 8, 100, 101] {
            for count in [1usize, 2, 3, 4, 7, 16, 200] {
                let mut hits = vec![0usize; n_inj];
                for i in 0..count {
                    let s = Shard { index: i, count };
                    for k in s.indices(n_inj) {
                        assert!(s.contains(k));
                        hits[k] += 1;
                    }
                }
                assert!(hits.iter().all(|&h| h == 1), "N {n_inj}, n {count}");
            }
        }
    }

    #[test]
    fn shard_syntax() {
        assert_eq!(Shard::parse("0/4").unwrap(), Shard { index: 0, count: 4 });
        assert_eq!(Shard::parse("3/4").unwrap(), Shard { index: 3, count: 4 });
        for bad in [
            "3/2", "2/2", "0/0", "1", "a/4", "-1/4", "1/-4", "", "1/2/3", "0/100001",
        ] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("shard"), "{bad}: {e}");
        }
        assert!(Shard::parse("3/2")
            .unwrap_err()
            .to_string()
            .contains("below the shard count"));
    }

    /// Q_KS against values of Kolmogorov's distribution (both series summed to convergence
    /// independently in Python, to 1e-9):
    /// Q(0.5) = 0.96394524, Q(1.0) = 0.26999967, Q(1.36) = 0.049486, Q(1.63) = 0.009846,
    /// continuous where the two series meet.
    #[test]
    fn kolmogorov_known_values() {
        let cases = [
            (0.3, 0.9999906941986655),
            (0.5, 0.9639452436648751),
            (1.0, 0.26999967167735456),
            (1.2, 0.11224966667072496),
            (1.36, 0.049485876755377876),
            (1.63, 0.009846364888486529),
            (2.0, 0.0006709252557796953),
        ];
        for (l, q) in cases {
            let got = kolmogorov_q(l);
            assert!((got - q).abs() < 1e-9, "Q({l}) = {got}, want {q}");
        }
        let (a, b) = (kolmogorov_q(1.18 - 1e-12), kolmogorov_q(1.18 + 1e-12));
        assert!((a - b).abs() < 1e-10);
        assert_eq!(kolmogorov_q(0.0), 1.0);
        assert!(kolmogorov_q(10.0) < 1e-80);
    }

    /// The KS statistic of a perfectly uniform grid, of a shifted one, and the p-value's
    /// limits.
    #[test]
    fn ks_statistic_and_pvalue() {
        let n = 100;
        let grid: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) / n as f64).collect();
        assert!((ks_statistic(&grid) - 0.5 / n as f64).abs() < 1e-15);
        assert!(ks_pvalue(ks_statistic(&grid), n) > 0.999);
        let shifted: Vec<f64> = grid.iter().map(|x| x * 0.8).collect();
        assert!((ks_statistic(&shifted) - (1.0 - 0.8 * 0.995)).abs() < 1e-12);
        assert!(ks_pvalue(ks_statistic(&shifted), n) < 1e-3);
        // the exact p-value of D = 0.1 on n = 100: 0.252693 (Marsaglia, Tsang & Wang's
        // algorithm written independently in Python)
        assert!((ks_pvalue(0.1, 100) - 0.2526927570063894).abs() < 1e-9);
        // the limit with Stephens' correction where n is large: Q((sqrt n + 0.12 + 0.11 /
        // sqrt n) D)
        let n = 5000;
        let sn = (n as f64).sqrt();
        assert_eq!(
            ks_pvalue(0.02, n),
            kolmogorov_q((sn + 0.12 + 0.11 / sn) * 0.02)
        );
        // the exact finite-n value and Stephens' form agree to 2% at n = 100
        assert!((ks_pvalue(0.1, 100) - 0.25622118507010405).abs() < 0.02 * 0.2527);
        // n = 1: P(D >= d) = 2 (1 - d) for d >= 1/2
        assert!((ks_pvalue(0.75, 1) - 0.5).abs() < 1e-12);
    }

    /// Binomial quantiles against direct sums, and the band's known values:
    /// Binomial(100, 0.5): 5% quantile 42, 95% quantile 58 (exact integer sums in Python).
    #[test]
    fn binomial_band_known_values() {
        assert_eq!(binomial_quantile(100, 0.5, 0.05), 42);
        assert_eq!(binomial_quantile(100, 0.5, 0.95), 58);
        assert_eq!(binomial_quantile(100, 0.1, 0.05), 5);
        assert_eq!(binomial_quantile(100, 0.1, 0.95), 15);
        assert_eq!(binomial_quantile(10, 0.3, 0.5), 3);
        assert_eq!(binomial_quantile(7, 0.0, 0.05), 0);
        assert_eq!(binomial_quantile(7, 1.0, 0.05), 7);
        // no underflow on a large n (the pmf in log space)
        assert_eq!(binomial_quantile(5000, 0.5, 0.5), 2500);
        // against a direct product sum on n = 20
        let n = 20;
        for &x in &[0.05f64, 0.3, 0.77] {
            for &q in &[0.05, 0.5, 0.95] {
                let mut cdf = 0.0;
                let mut k_want = n;
                for k in 0..=n {
                    let mut c = 1.0;
                    for i in 0..k {
                        c *= (n - i) as f64 / (i + 1) as f64;
                    }
                    cdf += c * x.powi(k as i32) * (1.0 - x).powi((n - k) as i32);
                    if cdf >= q {
                        k_want = k;
                        break;
                    }
                }
                assert_eq!(binomial_quantile(n, x, q), k_want, "x {x} q {q}");
            }
        }
        let (lo, hi) = binomial_band(100, &[0.0, 0.5, 1.0], 0.9);
        assert_eq!(lo, vec![0.0, 0.42, 1.0]);
        assert_eq!(hi, vec![0.0, 0.58, 1.0]);
    }

    /// The truncated bivariate levels (to 1e-6: the normal CDF through `ln_erfc` is good to
    /// ~1e-7): without truncation the plain normal CDF; without
    /// correlation each truncated marginal alone; with correlation, a truncation of one
    /// coordinate moves the other's level the way the conditional mean moves; symmetric
    /// cases give 1/2.
    #[test]
    fn truncated_bivariate_levels_known_cases() {
        let big = ([-1e3, -1e3], [1e3, 1e3]);
        let c = [[1.0, 0.6], [0.6, 4.0]];
        let l = truncated_bivariate_levels([0.0, 1.0], c, big.0, big.1, [1.0, 1.0 + 2.0]);
        assert!((l[0] - normal_cdf(1.0)).abs() < 1e-6, "{l:?}");
        assert!((l[1] - normal_cdf(1.0)).abs() < 1e-6, "{l:?}");
        let c0 = [[1.0, 0.0], [0.0, 1.0]];
        let l = truncated_bivariate_levels([0.0, 0.0], c0, [-1.0, -0.5], [2.0, 0.5], [0.3, 0.1]);
        assert!((l[0] - truncated_normal_cdf(0.3, 0.0, 1.0, -1.0, 2.0)).abs() < 1e-6);
        assert!((l[1] - truncated_normal_cdf(0.1, 0.0, 1.0, -0.5, 0.5)).abs() < 1e-6);
        let l = truncated_bivariate_levels([0.0, 0.0], c, [-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]);
        assert!(
            (l[0] - 0.5).abs() < 1e-6 && (l[1] - 0.5).abs() < 1e-6,
            "{l:?}"
        );
        // positive correlation, x1 cut to [0, inf): x0's posterior moves up, so the level of
        // x0 = 0 falls below 1/2; E[x0 | x1 >= 0] = rho sqrt(2/pi) for unit variances
        let cr = [[1.0, 0.8], [0.8, 1.0]];
        let l = truncated_bivariate_levels([0.0, 0.0], cr, [-50.0, 0.0], [50.0, 50.0], [0.0, 1.0]);
        // P(x0 < 0 | x1 >= 0) = 1/2 - asin(rho)/pi (orthant probability / 1/2)
        let want = 0.5 - (0.8f64).asin() / std::f64::consts::PI;
        assert!((l[0] - want).abs() < 1e-6, "{} vs {want}", l[0]);
        // a truth outside the box
        let l = truncated_bivariate_levels([0.0, 0.0], cr, [-1.0, -1.0], [1.0, 1.0], [2.0, -3.0]);
        assert_eq!(l, [1.0, 0.0]);
    }

    #[test]
    fn fisher_combination_and_levels() {
        // one p-value combines to itself; two p-values of 0.5: x = 2.7726, sf = 0.5966
        assert!((fisher_combined(&[0.3]) - 0.3).abs() < 1e-12);
        let c = fisher_combined(&[0.5, 0.5]);
        assert!(
            (c - (0.5f64 * 0.5) * (1.0 - (0.25f64).ln())).abs() < 1e-12,
            "{c}"
        );
        assert!((normal_cdf(1.0) - 0.841344746).abs() < 1e-7);
        assert!((truncated_normal_cdf(0.0, 0.0, 1.0, -1.0, 1.0) - 0.5).abs() < 1e-6);
        assert_eq!(truncated_normal_cdf(2.0, 0.0, 1.0, -1.0, 1.0), 1.0);
        assert_eq!(rank_level(&[1.0, 2.0, 3.0, 4.0], 2.0), 0.375);
        assert_eq!(
            pp_curve(&[0.1, 0.5, 0.9], &[0.0, 0.5, 1.0]),
            vec![0.0, 1.0 / 3.0, 1.0]
        );
    }
}
