//! Special functions: `ln erfc` without underflow, the normal CDF (both tails) and quantile,
//! the truncated normal CDF, the Gaussian-equivalent significance of a likelihood ratio,
//! `ln Gamma` and `ln sum exp`.

use std::f64::consts::SQRT_2;

/// `ln erfc(x)` for `x >= 0` without underflow (Numerical Recipes' Chebyshev fit to
/// `erfc(x) exp(x^2)`, relative error < 1.2e-7 everywhere).
pub fn ln_erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398
                                + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    t.ln() - z * z + poly
}

/// The Gaussian-equivalent (two-sided) significance of a likelihood ratio `delta_chi2`
/// for `k` extra parameters by Wilks' chi^2_k tail (k = 1 or 2, in closed form; SPEC 6:
/// approximate here, kappa sits on its boundary and p is undefined at kappa = 0): the Z
/// with `erfc(Z / sqrt 2) = P(chi^2_k > delta_chi2)`.
pub fn significance(delta_chi2: f64, k: usize) -> f64 {
    if !(delta_chi2 > 0.0) {
        return 0.0;
    }
    if k == 1 {
        return delta_chi2.sqrt();
    }
    // k = 2: the tail is exp(-x/2); k > 2 is treated as 2 (a lower bound on the tail)
    let ln_p = -0.5 * delta_chi2;
    let (mut lo, mut hi) = (0.0f64, delta_chi2.sqrt() + 10.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if ln_erfc(mid / std::f64::consts::SQRT_2) > ln_p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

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

/// The quantile at level `u` in [0, 1] of the standard normal truncated to `[za, zb]`
/// (`za < zb`, either may be infinite), in standardised coordinates: the caller transforms
/// `x = mean + sd z`. Closed form through [`normal_quantile`], no iteration: the level is
/// carried in whichever tail is the smaller, `Phi(za) + u m` below or
/// `Q(zb) + (1 - u) m` above (`Q(z) = Phi(-z)`, `m` the mass), so a truncation far in
/// either tail or a level near 1 keeps its relative precision. The result is clamped to
/// `[za, zb]`.
pub fn truncated_normal_quantile(u: f64, za: f64, zb: f64) -> f64 {
    let u = if u.is_nan() { 0.5 } else { u };
    if u <= 0.0 {
        return za;
    }
    if u >= 1.0 {
        return zb;
    }
    // the mass, each part in its own accurate tail
    let m = if za >= 0.0 {
        normal_cdf(-za) - normal_cdf(-zb)
    } else if zb <= 0.0 {
        normal_cdf(zb) - normal_cdf(za)
    } else {
        1.0 - normal_cdf(za) - normal_cdf(-zb)
    };
    let below = normal_cdf(za) + u * m;
    let above = normal_cdf(-zb) + (1.0 - u) * m;
    let z = if below <= above {
        normal_quantile(below)
    } else {
        -normal_quantile(above)
    };
    z.clamp(za, zb)
}

/// The standard normal quantile (Acklam's rational approximation: relative error below
/// 1.2e-9, far below what a band's level needs).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -normal_quantile(1.0 - p)
    }
}

/// `ln Gamma(x)` for x > 0 (Lanczos, g = 7, 9 terms: 1e-15 relative).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_known_values() {
        for (x, want) in [
            (1.0, 0.0),
            (0.5, 0.5 * std::f64::consts::PI.ln()),
            (5.0, 24f64.ln()),
            (3.5, (3.323_350_970_447_842_6f64).ln()),
        ] {
            assert!(
                (ln_gamma(x) - want).abs() < 1e-13,
                "{x}: {} vs {want}",
                ln_gamma(x)
            );
        }
    }

    /// Known quantiles of the standard normal (to 1e-8).
    #[test]
    fn normal_quantiles() {
        for (p, z) in [
            (0.5, 0.0),
            (0.95, 1.6448536269514722),
            (0.975, 1.959963984540054),
            (0.999, 3.090232306167813),
            (0.01, -2.3263478740408408),
        ] {
            assert!(
                (normal_quantile(p) - z).abs() < 1e-8,
                "{p}: {}",
                normal_quantile(p)
            );
        }
    }

    /// Quantiles of truncated standard normals against Python's `statistics.NormalDist`
    /// (`inv_cdf` of `Phi(za) + u (Phi(zb) - Phi(za))`, exact to ~1e-15): a truncation
    /// straddling nothing, one in each far tail, the untruncated law, and the ends.
    #[test]
    fn truncated_normal_quantiles() {
        let cases = [
            (0.5, 3.0, 0.1, 0.5893335405904019),
            (0.5, 3.0, 0.5, 1.0154582534059826),
            (0.5, 3.0, 0.9, 1.8512240709778358),
            (5.0, 6.0, 0.1, 5.020202578936887),
            (5.0, 6.0, 0.5, 5.131371763283919),
            (5.0, 6.0, 0.9, 5.42148435093792),
            (-6.0, -5.0, 0.1, -5.421484350937918),
            (-6.0, -5.0, 0.9, -5.020202578936887),
            (-10.0, 10.0, 0.975, 1.9599639845400536),
            (f64::NEG_INFINITY, f64::INFINITY, 1e-10, -6.361340902404056),
        ];
        for (za, zb, u, want) in cases {
            let got = truncated_normal_quantile(u, za, zb);
            // Acklam's 1.2e-9 relative in z, the erfc fit's 1.2e-7 relative in the level
            // (a shift of 1.2e-7 / (z f(z) / F(z)) in z: 3e-8 in the far tails here)
            assert!(
                (got - want).abs() < 1e-7 * want.abs().max(1.0),
                "[{za}, {zb}] u {u}: {got} vs {want}"
            );
        }
        assert_eq!(truncated_normal_quantile(0.0, 0.5, 3.0), 0.5);
        assert_eq!(truncated_normal_quantile(1.0, 0.5, 3.0), 3.0);
        assert!(truncated_normal_quantile(f64::NAN, -1.0, 1.0).abs() < 1e-12);
    }

    /// Two-sided Gaussian tails `p = erfc(Z / sqrt 2)` to full precision (Python's
    /// `math.erfc`): Z = 1, 3, 5 give 0.31731050786291415, 2.6997960632601913e-3,
    /// 5.733031437583892e-7; for two parameters p = exp(-dchi2/2), so dchi2 = -2 ln p gives
    /// back Z to the erfc fit's 1.2e-7 relative accuracy: dZ = dp/p / |d ln p / dZ| < 1e-7
    /// (|d ln p / dZ| >= 1.5 for Z >= 1); bound 1e-6.
    #[test]
    fn significance_inverts_the_gaussian_tail() {
        for (z, p) in [
            (3.0, 2.6997960632601913e-3),
            (5.0, 5.733031437583892e-7),
            (1.0, 0.31731050786291415),
        ] {
            let d = -2.0 * f64::ln(p);
            let got = significance(d, 2);
            assert!((got - z).abs() < 1e-6, "{z}: {got}");
            // and ln erfc itself, to its stated 1.2e-7 relative accuracy
            let le = ln_erfc(z / SQRT_2);
            assert!((le - p.ln()).abs() < 1.2e-7, "ln erfc({z}/sqrt 2) = {le}");
        }
        assert_eq!(significance(-1.0, 2), 0.0);
        // far tails stay finite and grow like sqrt(dchi2)
        let big = significance(1e6, 2);
        assert!(big.is_finite() && (big / 1e3 - 1.0).abs() < 0.01, "{big}");
        assert!((significance(9.0, 1) - 3.0).abs() < 1e-12);
    }
}

/// `ln sum_i exp(x_i)` without overflow (`-inf` terms add nothing; all `-inf`: `-inf`).
pub fn log_sum_exp(x: &[f64]) -> f64 {
    let m = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + x.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}
