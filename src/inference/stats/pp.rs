//! Calibration statistics: credible levels (rank and truncated bivariate Gaussian), the
//! one-sample Kolmogorov–Smirnov statistic and its p-value (exact and asymptotic), the
//! binomial band of a PP plot, Fisher's combined p-value, and sample quantiles.

use crate::inference::stats::special::{normal_cdf, truncated_normal_cdf};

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

/// The `q`-quantile of ascending `sorted` samples by linear interpolation between order
/// statistics (numpy's default, `method='linear'`; `q` clamped to [0, 1]); NaN for no
/// samples. The one quantile: the campaign's statistics and the corner plot's read it.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (n - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < n {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[n - 1]
    }
}

#[cfg(test)]
mod tests {
    /// numpy's rule for `np.quantile(v, q)` (method 'linear': `(1 - f) v[i] + f v[i + 1]`
    /// with `i + f = q (n - 1)`), worked by hand on 0..4 and on an uneven sample: at q =
    /// 0.1, 0.33, 0.9 of [1, 2, 4, 8, 16, 32], i + f = 0.5, 1.65, 4.5: 1.5, 3.3, 24.
    #[test]
    fn quantiles_interpolate_linearly_as_numpy() {
        let v = [0.0, 1.0, 2.0, 3.0, 4.0];
        for (q, want) in [
            (0.0, 0.0),
            (0.5, 2.0),
            (0.125, 0.5),
            (1.0, 4.0),
            (2.0, 4.0),
            (-1.0, 0.0),
        ] {
            assert_eq!(super::quantile(&v, q), want, "q = {q}");
        }
        let u = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0];
        for (q, want) in [(0.1, 1.5), (0.33, 3.3), (0.9, 24.0)] {
            assert!((super::quantile(&u, q) - want).abs() < 1e-12, "q = {q}");
        }
        assert!(super::quantile(&[], 0.5).is_nan());
    }

    use super::*;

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
