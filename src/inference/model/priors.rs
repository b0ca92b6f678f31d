//! Priors of the sampled parameters (issue 12): uniform, log-uniform, truncated normal,
//! fixed. Each is normalised on its support and has an inverse CDF (the prior transform
//! from the unit cube that nested sampling needs). The truncated normal's CDF uses
//! [`ln_erfc`] (relative error < 1.2e-7), inverted in
//! standardised coordinates in closed form
//! ([`truncated_normal_quantile`]).

use crate::error::{Error, Result};
use crate::inference::stats::special::{ln_erfc, truncated_normal_quantile};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, SQRT_2};

/// One parameter's prior, in natural units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dist", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Prior {
    Uniform {
        min: f64,
        max: f64,
    },
    LogUniform {
        min: f64,
        max: f64,
    },
    /// A normal of `mean` and `sigma` truncated to `[min, max]` (default: 10 sigma about the
    /// mean).
    Normal {
        mean: f64,
        sigma: f64,
        #[serde(default)]
        min: Option<f64>,
        #[serde(default)]
        max: Option<f64>,
    },
    Fixed {
        value: f64,
    },
}

/// Standard normal CDF, `Phi(z) = erfc(-z / sqrt 2) / 2`, accurate in both tails.
fn phi(z: f64) -> f64 {
    if z < 0.0 {
        0.5 * ln_erfc(-z / SQRT_2).exp()
    } else {
        1.0 - 0.5 * ln_erfc(z / SQRT_2).exp()
    }
}

/// The standard normal mass of `[za, zb]` (`za <= zb`), accurate where the CDF difference
/// is not: `Phi` carries an absolute error up to ~6e-8 near the centre (that of
/// [`ln_erfc`]), which swamped the mass of a truncation narrower than that (issue 29
/// fuzzing: sigma = 1e308 truncated to [1e-4, 1e300], a mass of 4e-9, came out ~1e-7 and the
/// density's normalisation overflowed). An interval under 0.05 standard deviations wide is
/// integrated by Simpson's rule (relative error < 1e-9); one on one side of the mean by the
/// difference of its tails (no cancellation against 1); one about the mean by `Phi`.
fn normal_mass(za: f64, zb: f64) -> f64 {
    let pdf = |z: f64| (-0.5 * z * z).exp() / (2.0 * PI).sqrt();
    let w = zb - za;
    if w < 0.05 {
        return w / 6.0 * (pdf(za) + 4.0 * pdf(0.5 * (za + zb)) + pdf(zb));
    }
    let tail = |z: f64| 0.5 * ln_erfc(z / SQRT_2).exp(); // Q(z) for z >= 0
    if za >= 0.0 {
        tail(za) - tail(zb)
    } else if zb <= 0.0 {
        tail(-zb) - tail(-za)
    } else {
        phi(zb) - phi(za)
    }
}

/// `ln(sigma sqrt(2 pi) mass)`, a truncated normal's log normalisation; by logs where the
/// product overflows (sigma near f64's largest on a narrow truncation: the product itself,
/// at most the truncation's width, is finite).
fn ln_normal_norm(sigma: f64, mass: f64) -> f64 {
    let norm = sigma * (2.0 * PI).sqrt() * mass;
    if norm.is_finite() {
        norm.ln()
    } else {
        sigma.ln() + ((2.0 * PI).sqrt() * mass).ln()
    }
}

impl Prior {
    /// Check the prior (`name` for messages).
    pub fn check(&self, name: &str) -> Result<()> {
        let bad = |why: String| Err(Error::msg(format!("field `prior.{name}`: {why}")));
        let fin = |v: f64| v.is_finite();
        match *self {
            // the widths must be finite numbers (issue 29.4): the uniform's density is
            // 1/(max - min), the log-uniform's 1/(x ln(max/min)) (bilby's too); where the
            // width overflows f64 the density is 0 everywhere and every point "lies outside"
            Prior::Uniform { min, max } => {
                if !(fin(min) && fin(max) && min < max) {
                    return bad(format!(
                        "uniform needs finite min < max, got [{min}, {max}]"
                    ));
                }
                if !fin(max - min) {
                    return bad(format!(
                        "uniform [{min:e}, {max:e}]: its width max - min overflows f64 (the density 1/(max - min) would be 0); narrow it"
                    ));
                }
            }
            Prior::LogUniform { min, max } => {
                if !(fin(min) && fin(max) && min > 0.0 && min < max) {
                    return bad(format!(
                        "log-uniform needs finite 0 < min < max, got [{min}, {max}]"
                    ));
                }
                if !fin(max / min) {
                    return bad(format!(
                        "log-uniform [{min:e}, {max:e}]: the ratio max/min overflows f64 (the density 1/(x ln(max/min)) would be 0); narrow it"
                    ));
                }
            }
            Prior::Normal { mean, sigma, .. } => {
                if !(fin(mean) && fin(sigma) && sigma > 0.0) {
                    return bad(format!(
                        "normal needs a finite mean and sigma > 0, got mean {mean}, sigma {sigma}"
                    ));
                }
                // Laplace's evidence adds the curvature 1/sigma^2
                if !fin(1.0 / (sigma * sigma)) {
                    return bad(format!(
                        "normal sigma {sigma:e}: its curvature 1/sigma^2 overflows f64 (need sigma > 1.5e-154)"
                    ));
                }
                let [lo, hi] = self.support();
                if !(fin(lo) && fin(hi) && lo < hi) {
                    return bad(format!(
                        "normal truncation needs finite min < max, got [{lo}, {hi}] (mean {mean}, sigma {sigma}: the default truncation is 10 sigma about the mean)"
                    ));
                }
                if !fin(hi - lo) {
                    return bad(format!(
                        "normal truncation [{lo:e}, {hi:e}]: its width overflows f64; narrow it"
                    ));
                }
                let mass = normal_mass((lo - mean) / sigma, (hi - mean) / sigma);
                if !(mass >= 1e-12) {
                    return bad(format!(
                        "the truncation [{lo}, {hi}] holds no mass of normal({mean}, {sigma})"
                    ));
                }
                // the density's normalisation (issue 29 fuzzing: sigma = 1e308 truncated to
                // [1e-4, 1e300] passed, and its density was exp(-inf) = 0 everywhere)
                if !ln_normal_norm(sigma, mass).is_finite() {
                    return bad(format!(
                        "normal sigma {sigma:e} on [{lo:e}, {hi:e}]: its normalisation ln(sigma sqrt(2 pi) mass) is not finite (mass {mass:e}); narrow it"
                    ));
                }
            }
            Prior::Fixed { value } => {
                if !fin(value) {
                    return bad(format!("fixed needs a finite value, got {value}"));
                }
            }
        }
        Ok(())
    }

    /// Whether the parameter is fixed (not sampled).
    pub fn fixed(&self) -> Option<f64> {
        match *self {
            Prior::Fixed { value } => Some(value),
            _ => None,
        }
    }

    /// The support `[lo, hi]`.
    pub fn support(&self) -> [f64; 2] {
        match *self {
            Prior::Uniform { min, max } | Prior::LogUniform { min, max } => [min, max],
            Prior::Normal {
                mean,
                sigma,
                min,
                max,
            } => [
                min.unwrap_or(mean - 10.0 * sigma),
                max.unwrap_or(mean + 10.0 * sigma),
            ],
            Prior::Fixed { value } => [value, value],
        }
    }

    /// The normalised log density at `x` (`-inf` outside the support).
    pub fn ln_pdf(&self, x: f64) -> f64 {
        let [lo, hi] = self.support();
        if !(x >= lo && x <= hi) {
            return f64::NEG_INFINITY;
        }
        match *self {
            Prior::Uniform { min, max } => -(max - min).ln(),
            Prior::LogUniform { min, max } => -x.ln() - (max / min).ln().ln(),
            Prior::Normal { mean, sigma, .. } => {
                let z = (x - mean) / sigma;
                let mass = normal_mass((lo - mean) / sigma, (hi - mean) / sigma);
                -0.5 * z * z - ln_normal_norm(sigma, mass)
            }
            Prior::Fixed { .. } => 0.0,
        }
    }

    /// `d ln_pdf / dx` inside the support.
    pub fn d_ln_pdf(&self, x: f64) -> f64 {
        match *self {
            Prior::Uniform { .. } | Prior::Fixed { .. } => 0.0,
            Prior::LogUniform { .. } => -1.0 / x,
            Prior::Normal { mean, sigma, .. } => -(x - mean) / (sigma * sigma),
        }
    }

    /// The inverse CDF at `u` in [0, 1].
    pub fn from_unit(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        match *self {
            // clamped to the support: the rounding of `min + u (max - min)` and of
            // `exp(ln min + ...)` can land one float step outside it (issue 29 fuzzing:
            // log-uniform [1e-5, 3e-5] gave 9.999999999999997e-6 at u = 0, where the prior's
            // own density is 0 and a nested sampler's draw lies outside its support)
            Prior::Uniform { min, max } => (min + u * (max - min)).clamp(min, max),
            Prior::LogUniform { min, max } => {
                (min.ln() + u * (max / min).ln()).exp().clamp(min, max)
            }
            Prior::Normal { mean, sigma, .. } => {
                // in standardised coordinates (issue 29.1: a bisection in x could not shrink
                // its bracket below one float step where sigma < ~1e-5 mean, and spun)
                let [lo, hi] = self.support();
                let z = truncated_normal_quantile(u, (lo - mean) / sigma, (hi - mean) / sigma);
                (mean + sigma * z).clamp(lo, hi)
            }
            Prior::Fixed { value } => value,
        }
    }

    /// The same prior for the parameter `factor x` (a unit change).
    pub fn scaled(&self, f: f64) -> Prior {
        match *self {
            Prior::Uniform { min, max } => Prior::Uniform {
                min: (min * f).min(max * f),
                max: (min * f).max(max * f),
            },
            Prior::LogUniform { min, max } => Prior::LogUniform {
                min: min * f,
                max: max * f,
            },
            Prior::Normal {
                mean,
                sigma,
                min,
                max,
            } => Prior::Normal {
                mean: mean * f,
                sigma: sigma * f.abs(),
                min: min.map(|v| v * f),
                max: max.map(|v| v * f),
            },
            Prior::Fixed { value } => Prior::Fixed { value: value * f },
        }
    }

    /// The curvature `-d^2 ln p / dx^2` (a normal's `1/sigma^2`, else 0), for Laplace.
    pub fn curvature(&self) -> f64 {
        match *self {
            Prior::Normal { sigma, .. } => 1.0 / (sigma * sigma),
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each prior integrates to 1 over its support (midpoint rule on 20,000 cells: error
    /// ~1e-8 for these smooth densities; log-uniform on a log grid), and from_unit inverts
    /// the CDF (the density's integral up to from_unit(u) is u).
    #[test]
    fn priors_are_normalised_and_invert_their_cdf() {
        let ps = [
            Prior::Uniform {
                min: -2.0,
                max: 6.0,
            },
            Prior::LogUniform {
                min: 1e-10,
                max: 1e-6,
            },
            Prior::Normal {
                mean: 1.0,
                sigma: 1e-4,
                min: None,
                max: None,
            },
            Prior::Normal {
                mean: 0.0,
                sigma: 1.0,
                min: Some(0.5),
                max: Some(3.0),
            },
        ];
        for p in ps {
            p.check("x").unwrap();
            let [lo, hi] = p.support();
            let n = 20_000;
            let log = matches!(p, Prior::LogUniform { .. });
            let cell = |i: usize| -> (f64, f64) {
                let f = |k: f64| {
                    if log {
                        (lo.ln() + (hi / lo).ln() * k / n as f64).exp()
                    } else {
                        lo + (hi - lo) * k / n as f64
                    }
                };
                let (a, b) = (f(i as f64), f(i as f64 + 1.0));
                (0.5 * (a + b), b - a)
            };
            let mut cdf = vec![0.0];
            for i in 0..n {
                let (m, w) = cell(i);
                cdf.push(cdf[i] + p.ln_pdf(m).exp() * w);
            }
            assert!((cdf[n] - 1.0).abs() < 1e-6, "{p:?}: mass {}", cdf[n]);
            for u in [0.1, 0.5, 0.9] {
                let x = p.from_unit(u);
                let k = (0..=n).position(|i| cell(i.min(n - 1)).0 >= x).unwrap_or(n);
                assert!(
                    (cdf[k] - u).abs() < 2e-3,
                    "{p:?}: u {u} -> {x}, cdf {}",
                    cdf[k]
                );
            }
        }
        assert!(Prior::LogUniform { min: 0.0, max: 1.0 }.check("k").is_err());
        // widths that overflow f64 (issue 29.4): refused, naming the field and the values;
        // the widest that fit pass
        for (p, ok) in [
            (
                Prior::Uniform {
                    min: -1e308,
                    max: 1e308,
                },
                false,
            ),
            (
                Prior::Uniform {
                    min: -8e307,
                    max: 8e307,
                },
                true,
            ),
            (
                Prior::LogUniform {
                    min: 1e-300,
                    max: 1e300,
                },
                false,
            ),
            (
                Prior::LogUniform {
                    min: 1e-150,
                    max: 1e150,
                },
                true,
            ),
            (
                Prior::Normal {
                    mean: 0.0,
                    sigma: 1e-160,
                    min: None,
                    max: None,
                },
                false,
            ),
            (
                Prior::Normal {
                    mean: 0.0,
                    sigma: 1.0,
                    min: Some(-1e308),
                    max: Some(1e308),
                },
                false,
            ),
        ] {
            let r = p.check("k");
            assert_eq!(r.is_ok(), ok, "{p:?}: {r:?}");
            if ok {
                // a finite density everywhere in the support
                let [lo, hi] = p.support();
                for u in [0.0, 0.3, 1.0] {
                    let x = p.from_unit(u);
                    assert!(
                        x >= lo && x <= hi && p.ln_pdf(x).is_finite(),
                        "{p:?} at {x}"
                    );
                }
            } else {
                let e = r.unwrap_err().to_string();
                assert!(e.contains("prior.k") && e.contains("overflows"), "{e}");
            }
        }
        assert!(Prior::Normal {
            mean: 0.0,
            sigma: 1.0,
            min: Some(40.0),
            max: Some(50.0)
        }
        .check("k")
        .is_err());
    }

    /// Issue 29.1: a normal far narrower than its mean (sigma 1e-6 .. 1e-15 of it) has its
    /// known quantiles `mean + sigma z_u` (to the quantile's accuracy or one float step of
    /// the mean, whichever is larger); the old bisection in x never returned here. A
    /// truncation in the far tail keeps its quantiles too.
    #[test]
    fn narrow_normals_have_their_quantiles() {
        // z_u of the standard normal (Python's statistics.NormalDist().inv_cdf)
        let z = [
            (0.025, -1.959963984540054),
            (0.5, 0.0),
            (0.841344746068543, 1.0),
            (0.975, 1.959963984540054),
        ];
        for (mean, sigma) in [
            (1.0, 1e-6),
            (1.0, 1e-9),
            (1.0, 1e-15),
            (1e10, 1e-3),
            (-3.0, 1e-12),
        ] {
            let p = Prior::Normal {
                mean,
                sigma,
                min: None,
                max: None,
            };
            p.check("x").unwrap();
            for (u, zu) in z {
                let x = p.from_unit(u);
                let want = mean + sigma * zu;
                let tol = (1e-7 * sigma).max(2.0 * f64::EPSILON * mean.abs());
                assert!(
                    (x - want).abs() <= tol,
                    "N({mean}, {sigma}) u {u}: {x} vs {want}"
                );
            }
            let [lo, hi] = p.support();
            assert_eq!(p.from_unit(0.0), lo);
            assert_eq!(p.from_unit(1.0), hi);
        }
        // truncated to [mean + 5 sigma, mean + 6 sigma]: the median at z = 5.131371763283919
        let p = Prior::Normal {
            mean: 1.0,
            sigma: 1e-6,
            min: Some(1.0 + 5e-6),
            max: Some(1.0 + 6e-6),
        };
        p.check("x").unwrap();
        let x = p.from_unit(0.5);
        assert!((x - (1.0 + 5.131371763283919e-6)).abs() < 1e-13, "{x}");
    }
}
