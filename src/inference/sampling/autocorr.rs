//! Integrated autocorrelation time (SPEC 6), emcee's convention.
//!
//! The normalised autocorrelation function of a series `x` of length `n` is the biased estimator
//! `rho(k) = C(k) / C(0)`, `C(k) = (1/n) sum_{t<n-k} (x_t - m)(x_{t+k} - m)`. For an ensemble the
//! functions of the walkers (each normalised by its own `C(0)`) are averaged first, then
//! integrated: `tau(M) = 1 + 2 sum_{k=1}^{M} rho(k)`, and Sokal's adaptive window takes the
//! smallest `M` with `M >= c tau(M)` (`c = 5`). Where no lag satisfies it (a chain too short for
//! its own correlation) the estimate at the largest lag is returned, as emcee does, and
//! [`TauEstimate::windowed`] is false.
//!
//! `C(k)` for all lags comes from a hand-written radix-2 FFT (no FFT crate is a dependency) of the
//! zero-padded centred series: O(n log n) per series.

/// Sokal's window constant.
pub const SOKAL_C: f64 = 5.0;

/// An integrated autocorrelation time and the window it was read at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TauEstimate {
    /// The integrated autocorrelation time, in steps (>= 1 for positively correlated chains).
    pub tau: f64,
    /// The window `M` used.
    pub window: usize,
    /// Whether Sokal's criterion `M >= c tau(M)` was met (false: the chain is too short).
    pub windowed: bool,
}

/// In-place iterative radix-2 FFT of `(re, im)`, length a power of two. `inverse` flips the
/// sign of the exponent (no 1/n scaling).
fn fft(re: &mut [f64], im: &mut [f64], inverse: bool) {
    let n = re.len();
    debug_assert!(n.is_power_of_two() && im.len() == n);
    // Bit reversal.
    let mut j = 0usize;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let sign = if inverse { 1.0 } else { -1.0 };
    let mut len = 2;
    while len <= n {
        let ang = sign * 2.0 * std::f64::consts::PI / len as f64;
        let half = len / 2;
        // Twiddles computed directly (not by recurrence) to keep rounding at the 1e-16 level.
        let tw: Vec<(f64, f64)> = (0..half)
            .map(|k| {
                let a = ang * k as f64;
                (a.cos(), a.sin())
            })
            .collect();
        for start in (0..n).step_by(len) {
            for (k, &(wr, wi)) in tw.iter().enumerate() {
                let (a, b) = (start + k, start + k + half);
                let xr = re[b] * wr - im[b] * wi;
                let xi = re[b] * wi + im[b] * wr;
                re[b] = re[a] - xr;
                im[b] = im[a] - xi;
                re[a] += xr;
                im[a] += xi;
            }
        }
        len <<= 1;
    }
}

/// The normalised autocorrelation function `rho(k)`, `k = 0..n`, of one series (biased
/// estimator, emcee's `autocorr_func_1d`). A constant series gives `rho = [1, 0, 0, ...]`.
pub fn autocorr_function(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return Vec::new();
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let m = (2 * n).next_power_of_two();
    let mut re = vec![0.0; m];
    let mut im = vec![0.0; m];
    for (r, &v) in re.iter_mut().zip(x) {
        *r = v - mean;
    }
    fft(&mut re, &mut im, false);
    for (r, i) in re.iter_mut().zip(im.iter_mut()) {
        *r = *r * *r + *i * *i;
        *i = 0.0;
    }
    fft(&mut re, &mut im, true);
    let c0 = re[0];
    let mut acf = vec![0.0; n];
    if c0 > 0.0 && c0.is_finite() {
        for k in 0..n {
            acf[k] = re[k] / c0;
        }
    } else {
        acf[0] = 1.0;
    }
    acf
}

/// Integrate a normalised autocorrelation function with Sokal's adaptive window (constant `c`).
pub fn integrate_with_window(acf: &[f64], c: f64) -> TauEstimate {
    if acf.is_empty() {
        return TauEstimate {
            tau: f64::NAN,
            window: 0,
            windowed: false,
        };
    }
    let mut tau = 1.0;
    for (m, &r) in acf.iter().enumerate().skip(1) {
        tau += 2.0 * r;
        if m as f64 >= c * tau {
            return TauEstimate {
                tau,
                window: m,
                windowed: true,
            };
        }
    }
    TauEstimate {
        tau,
        window: acf.len() - 1,
        windowed: false,
    }
}

/// Integrated autocorrelation time of one series (Sokal's window, `c = 5`).
pub fn integrated_time(x: &[f64]) -> TauEstimate {
    integrate_with_window(&autocorr_function(x), SOKAL_C)
}

/// Integrated autocorrelation time of an ensemble: `walkers[w]` is walker `w`'s series (all of
/// the same length). The walkers' normalised autocorrelation functions are averaged, then
/// integrated with Sokal's window (`c = 5`), as emcee's `integrated_time`.
pub fn integrated_time_ensemble<S: AsRef<[f64]>>(walkers: &[S]) -> TauEstimate {
    let Some(first) = walkers.first() else {
        return TauEstimate {
            tau: f64::NAN,
            window: 0,
            windowed: false,
        };
    };
    let n = first.as_ref().len();
    let mut mean_acf = vec![0.0; n];
    for w in walkers {
        let a = autocorr_function(w.as_ref());
        assert_eq!(a.len(), n, "walkers' series must have equal lengths");
        for (m, v) in mean_acf.iter_mut().zip(a) {
            *m += v;
        }
    }
    let k = walkers.len() as f64;
    mean_acf.iter_mut().for_each(|v| *v /= k);
    integrate_with_window(&mean_acf, SOKAL_C)
}

/// Effective sample size `n_walkers * n_steps / tau`.
pub fn ess(n_walkers: usize, n_steps: usize, tau: f64) -> f64 {
    (n_walkers * n_steps) as f64 / tau
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::stats::rng::standard_normal as normal;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn ar1(rho: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = (1.0 - rho * rho).sqrt();
        let mut x = normal(&mut rng);
        (0..n)
            .map(|_| {
                x = rho * x + s * normal(&mut rng);
                x
            })
            .collect()
    }

    #[test]
    fn fft_matches_direct_autocorrelation() {
        let x = ar1(0.5, 300, 7);
        let acf = autocorr_function(&x);
        let m = x.iter().sum::<f64>() / x.len() as f64;
        let c = |k: usize| {
            (0..x.len() - k)
                .map(|t| (x[t] - m) * (x[t + k] - m))
                .sum::<f64>()
        };
        for k in [0, 1, 5, 50, 299] {
            assert!((acf[k] - c(k) / c(0)).abs() < 1e-12, "lag {k}");
        }
    }

    #[test]
    fn ar1_single_series_tau_within_10_percent() {
        // rho = 0.9: tau = (1 + rho) / (1 - rho) = 19. 200,000 steps: relative error of the
        // estimate ~ sqrt(2 (2M+1) / n) ~ 4%.
        let x = ar1(0.9, 200_000, 11);
        let t = integrated_time(&x);
        assert!(t.windowed);
        assert!((t.tau - 19.0).abs() < 1.9, "tau = {}", t.tau);
    }

    #[test]
    fn ar1_ensemble_tau_within_10_percent() {
        let walkers: Vec<Vec<f64>> = (0..32).map(|w| ar1(0.9, 5_000, 100 + w)).collect();
        let t = integrated_time_ensemble(&walkers);
        assert!(t.windowed);
        assert!((t.tau - 19.0).abs() < 1.9, "tau = {}", t.tau);
        let e = ess(32, 5_000, t.tau);
        assert!((e - 160_000.0 / 19.0).abs() < 0.1 * 160_000.0 / 19.0);
    }

    #[test]
    fn white_noise_tau_is_one_and_short_chain_is_flagged() {
        let x = ar1(0.0, 20_000, 3);
        let t = integrated_time(&x);
        assert!((t.tau - 1.0).abs() < 0.1, "tau = {}", t.tau);
        // A correlation that never decays: Sokal's criterion is never met, the flag says so.
        let t = integrate_with_window(&[1.0; 100], SOKAL_C);
        assert!(!t.windowed && t.window == 99 && t.tau == 199.0);
    }
}
