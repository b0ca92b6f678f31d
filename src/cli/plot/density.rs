//! The density numerics of the corner plot: quantiles, 1-D and 2-D histograms, Gaussian
//! smoothing, the density levels that enclose a given mass, and marching-squares contours.
//!
//! Levels follow corner.py: the cells of the smoothed 2-D histogram are sorted by density,
//! and the level of mass `m` is the density of the cell at which their running sum first
//! reaches `m` of the total. For a 2-D Gaussian the region of mass `m` is the disc of radius
//! `r = sigma sqrt(-2 ln(1 - m))`, so 39.3% and 86.5% are the 1-sigma and 2-sigma discs and
//! the level of mass `m` is `(1 - m)` times the peak density (the tests check both).
//!
//! The smoothing kernel is not normalised (`exp(-i^2 / 2 sigma^2)`, cut at 3 sigma): every
//! use is scale-free (mass fractions, a shading relative to the peak).

/// Counts of `v` in `nb` equal bins from `lo` to `hi` (each bin holds `[a, b)`; values
/// outside, and non-finite ones, are not counted).
pub(super) fn histogram(v: &[f64], lo: f64, hi: f64, nb: usize) -> Vec<f64> {
    let bw = (hi - lo) / nb as f64;
    let mut counts = vec![0.0; nb];
    for &x in v {
        let k = ((x - lo) / bw).floor();
        if k >= 0.0 && (k as usize) < nb {
            counts[k as usize] += 1.0;
        }
    }
    counts
}

/// A 2-D histogram of points on `nb x nb` equal bins over a box, with one ring of empty
/// bins around it (so that every contour closes), smoothed by a Gaussian of `sigma` bins.
pub(super) struct Density2d {
    /// `g[ky][kx]`, `(nb + 2)^2` cells; cell `k` of the box is `k + 1` here.
    pub g: Vec<Vec<f64>>,
    /// Cell centres along x and y (`nb + 2` each, the ring's included).
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    /// The box's low corner and its bin widths.
    pub x0: f64,
    pub y0: f64,
    pub bx: f64,
    pub by: f64,
    pub nb: usize,
}

impl Density2d {
    /// Bins `points` over `[x0, x1) x [y0, y1)` (points outside are not counted).
    pub fn new(
        points: impl Iterator<Item = (f64, f64)>,
        (x0, x1): (f64, f64),
        (y0, y1): (f64, f64),
        nb: usize,
        sigma: f64,
    ) -> Self {
        let (bx, by) = ((x1 - x0) / nb as f64, (y1 - y0) / nb as f64);
        let n2 = nb + 2;
        let mut g = vec![vec![0.0; n2]; n2];
        for (x, y) in points {
            let kx = ((x - x0) / bx).floor();
            let ky = ((y - y0) / by).floor();
            if kx >= 0.0 && ky >= 0.0 && (kx as usize) < nb && (ky as usize) < nb {
                g[ky as usize + 1][kx as usize + 1] += 1.0;
            }
        }
        let g = smooth(&g, sigma);
        let xs: Vec<f64> = (0..n2).map(|k| x0 + (k as f64 - 0.5) * bx).collect();
        let ys: Vec<f64> = (0..n2).map(|k| y0 + (k as f64 - 0.5) * by).collect();
        Density2d {
            g,
            xs,
            ys,
            x0,
            y0,
            bx,
            by,
            nb,
        }
    }

    /// The smoothed density of the cell holding `(x, y)` (0 outside the grid).
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let n2 = self.nb + 2;
        let kx = ((x - self.x0) / self.bx).floor() + 1.0;
        let ky = ((y - self.y0) / self.by).floor() + 1.0;
        if kx >= 0.0 && ky >= 0.0 && (kx as usize) < n2 && (ky as usize) < n2 {
            self.g[ky as usize][kx as usize]
        } else {
            0.0
        }
    }

    /// The highest cell's density (0 when all are empty).
    pub fn max(&self) -> f64 {
        self.g.iter().flatten().cloned().fold(0.0, f64::max)
    }
}

/// Separable Gaussian smoothing (sigma in bins) of `g[iy][ix]`, zero outside.
pub(super) fn smooth(g: &[Vec<f64>], sigma: f64) -> Vec<Vec<f64>> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let ny = g.len() as isize;
    let nx = g[0].len() as isize;
    let pass = |src: &Vec<Vec<f64>>, along_x: bool| {
        let mut out = vec![vec![0.0; nx as usize]; ny as usize];
        for y in 0..ny {
            for x in 0..nx {
                let mut s = 0.0;
                for (o, w) in (-r..=r).zip(&k) {
                    let (xx, yy) = if along_x { (x + o, y) } else { (x, y + o) };
                    if (0..nx).contains(&xx) && (0..ny).contains(&yy) {
                        s += w * src[yy as usize][xx as usize];
                    }
                }
                out[y as usize][x as usize] = s;
            }
        }
        out
    };
    pass(&pass(&g.to_vec(), true), false)
}

/// Density levels enclosing the masses `masses` of the binned density `g` (corner.py's rule:
/// the highest-density cells, summed until the mass is reached).
pub(super) fn mass_levels(g: &[Vec<f64>], masses: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = g.iter().flatten().copied().collect();
    v.sort_by(|a, b| b.total_cmp(a));
    let total: f64 = v.iter().sum();
    let mut cum = Vec::with_capacity(v.len());
    let mut s = 0.0;
    for &x in &v {
        s += x;
        cum.push(s / total.max(1e-300));
    }
    masses
        .iter()
        .map(|&m| {
            let i = cum
                .partition_point(|&c| c < m)
                .min(v.len().saturating_sub(1));
            v.get(i).copied().unwrap_or(0.0)
        })
        .collect()
}

/// Marching squares: segments of the `level` contour of `g[iy][ix]` sampled at `(xs[ix],
/// ys[iy])`.
pub(super) fn contour_segments(
    g: &[Vec<f64>],
    xs: &[f64],
    ys: &[f64],
    level: f64,
) -> Vec<[(f64, f64); 2]> {
    let mut out = vec![];
    for iy in 0..ys.len().saturating_sub(1) {
        for ix in 0..xs.len().saturating_sub(1) {
            // corners counter-clockwise from bottom left
            let c = [
                (xs[ix], ys[iy], g[iy][ix]),
                (xs[ix + 1], ys[iy], g[iy][ix + 1]),
                (xs[ix + 1], ys[iy + 1], g[iy + 1][ix + 1]),
                (xs[ix], ys[iy + 1], g[iy + 1][ix]),
            ];
            let above: Vec<bool> = c.iter().map(|p| p.2 >= level).collect();
            let cut = |a: usize, b: usize| {
                let (pa, pb) = (c[a], c[b]);
                let t = if pb.2 != pa.2 {
                    ((level - pa.2) / (pb.2 - pa.2)).clamp(0.0, 1.0)
                } else {
                    0.5
                };
                (pa.0 + t * (pb.0 - pa.0), pa.1 + t * (pb.1 - pa.1))
            };
            // the edges (k, k+1) that the contour crosses
            let crossed: Vec<usize> = (0..4).filter(|&k| above[k] != above[(k + 1) % 4]).collect();
            match crossed.len() {
                2 => out.push([
                    cut(crossed[0], (crossed[0] + 1) % 4),
                    cut(crossed[1], (crossed[1] + 1) % 4),
                ]),
                4 => {
                    // saddle: the centre's value decides which corners connect
                    let centre = c.iter().map(|p| p.2).sum::<f64>() / 4.0;
                    let e: Vec<(f64, f64)> = (0..4).map(|k| cut(k, (k + 1) % 4)).collect();
                    if (centre >= level) == above[0] {
                        // corner 0's region joins corner 2's: cut off corners 1 and 3
                        out.push([e[0], e[1]]);
                        out.push([e[2], e[3]]);
                    } else {
                        out.push([e[3], e[0]]);
                        out.push([e[1], e[2]]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `exp(-(x^2 + y^2) / 2)` (a unit 2-D Gaussian without its normalisation) at the cell
    /// centres of `n x n` cells of width `h` centred on the origin: (grid, centres).
    fn gaussian_grid(n: usize, h: f64) -> (Vec<Vec<f64>>, Vec<f64>) {
        let c: Vec<f64> = (0..n)
            .map(|k| (k as f64 + 0.5 - n as f64 / 2.0) * h)
            .collect();
        let g = c
            .iter()
            .map(|&y| c.iter().map(|&x| (-(x * x + y * y) / 2.0).exp()).collect())
            .collect();
        (g, c)
    }

    /// Standard normal pairs from a fixed LCG (Box–Muller), so the test is deterministic.
    fn normal_pairs(n: usize, seed: u64) -> Vec<(f64, f64)> {
        let mut s = seed;
        let mut u = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let (r, a) = ((-2.0 * u().ln()).sqrt(), 2.0 * std::f64::consts::PI * u());
                (r * a.cos(), r * a.sin())
            })
            .collect()
    }

    #[test]
    fn histogram_counts_half_open_bins() {
        let v = [0.0, 0.24, 0.25, 0.99, 1.0, -0.1, f64::NAN, f64::INFINITY];
        // bins of 0.25: [0, .25) holds 0 and 0.24; 1.0 is the upper end, outside
        assert_eq!(histogram(&v, 0.0, 1.0, 4), vec![2.0, 1.0, 0.0, 1.0]);
    }

    /// A delta smooths into the sampled kernel `k(dx) k(dy)`, `k(i) = exp(-i^2 / 2 sigma^2)`
    /// for `|i| <= ceil(3 sigma)`, zero beyond; the kernel is cut at the grid's edge.
    #[test]
    fn smoothing_a_delta_gives_the_kernel() {
        let n = 21;
        let mut g = vec![vec![0.0; n]; n];
        g[10][10] = 1.0;
        g[0][0] = 1.0;
        let sigma = 1.5;
        let s = smooth(&g, sigma);
        let k = |i: isize| {
            if i.abs() <= (3.0 * sigma).ceil() as isize {
                (-0.5 * (i as f64 / sigma).powi(2)).exp()
            } else {
                0.0
            }
        };
        for y in 0..n as isize {
            for x in 0..n as isize {
                let want = k(x - 10) * k(y - 10) + k(x) * k(y);
                let got = s[y as usize][x as usize];
                assert!((got - want).abs() < 1e-15, "({x}, {y}): {got} vs {want}");
            }
        }
    }

    /// The level of mass m of a 2-D Gaussian is (1 - m) times its peak (module doc).
    /// Tolerance 3e-3 (absolute, in units of the peak): on 240 x 240 cells of 0.05 sigma the
    /// midpoint sums are exact to far below that; the level moves in steps of one cell's
    /// share of the mass (~2.4e-4 at r = 1, up to 8 cells of equal value by symmetry).
    #[test]
    fn mass_levels_of_a_gaussian_are_one_minus_the_mass() {
        let (g, _) = gaussian_grid(240, 0.05);
        let m = [1.0 - (-0.5f64).exp(), 1.0 - (-2.0f64).exp(), 0.5];
        let lv = mass_levels(&g, &m);
        let peak = g.iter().flatten().cloned().fold(0.0, f64::max);
        for (l, m) in lv.iter().zip(m) {
            let want = 1.0 - m;
            assert!(
                (l / peak - want).abs() < 3e-3,
                "mass {m}: level {} of the peak, want {want}",
                l / peak
            );
        }
        // the rule itself: the cells at or above each level hold at least its mass, those
        // strictly above it less
        let total: f64 = g.iter().flatten().sum();
        let share = |keep: &dyn Fn(f64) -> bool| {
            g.iter().flatten().filter(|v| keep(**v)).sum::<f64>() / total
        };
        for (&l, m) in lv.iter().zip(m) {
            let (at_or_above, above) = (share(&|v| v >= l), share(&|v| v > l));
            assert!(
                at_or_above >= m && above < m,
                "{m}: {above} .. {at_or_above}"
            );
        }
    }

    /// The 1-sigma contour of a unit Gaussian (level exp(-1/2)) is the unit circle: every
    /// endpoint within 2e-3 of radius 1 (linear interpolation along a cell edge of h = 0.1
    /// errs by O(h^2); measured 1.1e-3 at worst), and the segments' total length 2 pi within
    /// 0.5% (an inscribed polygon's chords fall short by O(h^2)).
    #[test]
    fn contour_of_a_gaussian_is_its_circle() {
        let (g, c) = gaussian_grid(60, 0.1);
        let segs = contour_segments(&g, &c, &c, (-0.5f64).exp());
        assert!(segs.len() > 60, "{} segments", segs.len());
        let mut len = 0.0;
        for s in &segs {
            for p in s {
                let r = p.0.hypot(p.1);
                assert!((r - 1.0).abs() < 2e-3, "endpoint {p:?} at radius {r}");
            }
            len += (s[1].0 - s[0].0).hypot(s[1].1 - s[0].1);
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        assert!((len / two_pi - 1.0).abs() < 5e-3, "length {len}");
        // nothing above the peak, nothing below everything
        assert!(contour_segments(&g, &c, &c, 2.0).is_empty());
        assert!(contour_segments(&g, &c, &c, -1.0).is_empty());
    }

    /// End to end as the corner plot uses it: 20,000 standard-normal pairs on 40 x 40 bins
    /// over +-4 sigma, smoothed by one bin (0.2 sigma). The 39.3% and 86.5% levels then hold
    /// 39.3% and 86.5% of the samples within 0.02: the smoothing widens the density to
    /// sigma sqrt(1 + 0.2^2) = 1.02 sigma, so the discs hold 40.1% and 87.5% of the raw
    /// samples (+0.008, +0.010), and the sampling noise is sqrt(m (1 - m) / N) < 0.004.
    #[test]
    fn corner_levels_hold_their_mass_of_gaussian_samples() {
        let pts = normal_pairs(20_000, 42);
        let d = Density2d::new(pts.iter().copied(), (-4.0, 4.0), (-4.0, 4.0), 40, 1.0);
        assert_eq!((d.g.len(), d.xs.len(), d.ys.len()), (42, 42, 42));
        let m = [0.393, 0.865];
        let lv = mass_levels(&d.g, &m);
        for (l, m) in lv.iter().zip(m) {
            let inside = pts.iter().filter(|p| d.at(p.0, p.1) >= *l).count();
            let f = inside as f64 / pts.len() as f64;
            assert!(
                (f - m).abs() < 0.02,
                "level of mass {m} holds {f} of the samples"
            );
        }
        // the ring stays empty before smoothing: outside the box reads 0
        assert_eq!(d.at(-100.0, 0.0), 0.0);
        assert!(d.max() > 0.0);
    }
}
