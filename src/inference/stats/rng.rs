//! Seeded streams and normal draws: splitmix64 mixing for derived seeds, ChaCha8 (rand_chacha,
//! the stream the J2K trainer and the MLP initialiser already use) for draws, and the
//! Box–Muller transform, written here because the crate list has no `rand_distr`: Box–Muller
//! is exact (not an approximation to the normal), needs two uniforms per pair and is a dozen
//! lines. The same seed gives the same draws on every machine and thread count (the draws are
//! made in order). (The MLP rate's initialiser, `model::rates::Mlp::init`, keeps its own
//! Box–Muller with `u1 = max(u, 1e-300)`: a different stream whose weights the shipped
//! free-rate figures were computed with.)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// splitmix64 (Steele, Lea & Flood 2014; the finaliser of Java's `SplittableRandom`): a
/// bijection of u64 with full avalanche, the mixing function of every campaign seed.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `n` independent standard normal draws from `seed`.
pub fn standard_normals(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        // u1 in (0, 1]: ln u1 is finite
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        let rad = (-2.0 * u1.ln()).sqrt();
        out.push(rad * (2.0 * PI * u2).cos());
        out.push(rad * (2.0 * PI * u2).sin());
    }
    out.truncate(n);
    out
}

/// A standard normal draw (Box-Muller, one of the pair).
pub fn standard_normal<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Moments of 200,000 draws against the normal's: mean 0 (standard error 2.2e-3), variance
    /// 1 (standard error sqrt(2/n) = 3.2e-3), kurtosis 3 (standard error sqrt(24/n) = 1.1e-2);
    /// bounds at 5 standard errors. The tail fraction beyond 2 sigma is 4.55% (standard error
    /// 4.7e-4). Same seed, same bits.
    #[test]
    fn draws_are_standard_normal_and_reproducible() {
        let n = 200_000;
        let x = standard_normals(7, n);
        assert_eq!(x.len(), n);
        let nf = n as f64;
        let m = x.iter().sum::<f64>() / nf;
        let v = x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / nf;
        let k = x.iter().map(|a| (a - m).powi(4)).sum::<f64>() / nf / (v * v);
        let tail = x.iter().filter(|a| a.abs() > 2.0).count() as f64 / nf;
        assert!(m.abs() < 5.0 * (1.0 / nf).sqrt(), "mean {m}");
        assert!((v - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(), "var {v}");
        assert!((k - 3.0).abs() < 5.0 * (24.0 / nf).sqrt(), "kurtosis {k}");
        assert!((tail - 0.0455).abs() < 5.0 * 4.7e-4, "tail {tail}");
        assert_eq!(standard_normals(7, 11), x[..11].to_vec());
        assert_ne!(standard_normals(8, 11), x[..11].to_vec());
    }

    /// splitmix64's published outputs from state 0 (the state advanced by the golden gamma
    /// each call): 0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F.
    #[test]
    fn splitmix64_matches_the_reference_stream() {
        let g = 0x9E37_79B9_7F4A_7C15u64;
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(g), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(splitmix64(g.wrapping_mul(2)), 0x06C4_5D18_8009_454F);
    }
}
