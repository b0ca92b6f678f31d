//! Axes: data ranges, cell edges, and the tick labels of linear, log and offset axes.
//!
//! Ranges pad a linear axis by 3% of its extent and widen a degenerate one (all values
//! equal within 1e-12 relative) so that plotters always gets a non-empty range; a tick
//! within 1e-9 of the axis extent of zero is written `0` (a linear axis from -0.1 to 0.1
//! puts its middle tick at -1.4e-17).

/// Finite range of `v`, widened when empty or degenerate; `pos` keeps only positive values.
pub(super) fn range(v: impl Iterator<Item = f64>, pos: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!pos || *x > 0.0)) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if lo > hi {
        return if pos { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if hi - lo <= 1e-12 * hi.abs().max(lo.abs()).max(1e-300) {
        return if pos {
            (lo / 2.0, hi * 2.0)
        } else {
            (lo - 0.5 * lo.abs().max(1.0), hi + 0.5 * hi.abs().max(1.0))
        };
    }
    if pos {
        (lo, hi)
    } else {
        let pad = 0.03 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

/// Cell edges around sorted centres (geometric midpoints when `log`).
pub(super) fn edges(c: &[f64], log: bool) -> Vec<f64> {
    let n = c.len();
    let mid = |a: f64, b: f64| if log { (a * b).sqrt() } else { 0.5 * (a + b) };
    let mut e = Vec::with_capacity(n + 1);
    if n == 1 {
        let w = if log {
            c[0] * 0.5
        } else {
            0.5 * c[0].abs().max(1.0)
        };
        return if log {
            vec![c[0] - w, c[0] * 1.5]
        } else {
            vec![c[0] - w, c[0] + w]
        };
    }
    let first = mid(c[0], c[1]);
    e.push(if log {
        c[0] * c[0] / first
    } else {
        2.0 * c[0] - first
    });
    for i in 0..n - 1 {
        e.push(mid(c[i], c[i + 1]));
    }
    let last = e[n - 1];
    e.push(if log {
        c[n - 1] * c[n - 1] / last
    } else {
        2.0 * c[n - 1] - last
    });
    e
}

/// A tick within rounding of zero on an axis of extent `range` is zero (a linear axis from
/// -0.1 to 0.1 puts its middle tick at -1.4e-17, not at 0).
pub(super) fn snap(v: f64, range: f64) -> f64 {
    if v.abs() <= 1e-9 * range.abs() {
        0.0
    } else {
        v
    }
}

/// A linear tick: `0`, four decimals at most (trailing zeros cut) in 1e-3 .. 1e4, else `1.5e-7`.
pub(super) fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e4).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

/// A tick on a log axis: `0.01` .. `1000` written out, other values as `1e-4`, `2e-9`.
pub(super) fn fmt_log_tick(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return fmt_tick(v);
    }
    let k = v.log10();
    let kr = k.round();
    if (k - kr).abs() < 1e-6 {
        // a decade
        return if (-2.0..=3.0).contains(&kr) {
            fmt_tick(10f64.powf(kr))
        } else {
            format!("1e{kr}")
        };
    }
    if (1e-2..1e4).contains(&v) {
        fmt_tick(v)
    } else {
        format!("{v:.1e}").replace(".0e", "e")
    }
}

/// How one parameter's axis is labelled: ticks show `(v - offset) / scale`, and the axis
/// title says so, e.g. `time_scale - 1 [1e-7]` or `kappa [1e-8]`.
pub(super) struct AxisFmt {
    offset: f64,
    scale: f64,
    pub(super) label: String,
}

impl AxisFmt {
    pub(super) fn new(name: &str, lo: f64, hi: f64) -> Self {
        let span = hi - lo;
        let c = 0.5 * (lo + hi);
        let e = span.abs().max(1e-300).log10().floor();
        let unit = 10f64.powf(e);
        // an offset when the centre dwarfs the spread (1 +- 1e-7)
        let offset = if c.abs() > 100.0 * span {
            let q = 10f64.powf(e + 1.0);
            (c / q).round() * q
        } else {
            0.0
        };
        let scaled = offset != 0.0 || !(1e-2..1e4).contains(&span.abs().max(c.abs()));
        let scale = if scaled { unit } else { 1.0 };
        let mut label = name.to_string();
        if offset != 0.0 {
            let o = format!("{offset}");
            let o = if o.len() > 10 {
                format!("{offset:.6e}")
            } else {
                o
            };
            label = if offset < 0.0 {
                format!("{label} + {}", o.trim_start_matches('-'))
            } else {
                format!("{label} - {o}")
            };
        }
        if scale != 1.0 {
            label = format!("{label} [{}]", fmt_pow10(e));
        }
        AxisFmt {
            offset,
            scale,
            label,
        }
    }

    pub(super) fn tick(&self, v: f64) -> String {
        let x = (v - self.offset) / self.scale;
        if self.scale != 1.0 {
            let s = format!("{x:.2}");
            let s = s.trim_end_matches('0').trim_end_matches('.');
            if s == "-0" {
                "0".into()
            } else {
                s.into()
            }
        } else {
            fmt_tick(x)
        }
    }

    /// A value in full, for titles: three significant figures after the offset.
    pub(super) fn value(&self, v: f64) -> String {
        if self.scale == 1.0 {
            fmt_tick(v)
        } else {
            let x = (v - self.offset) / self.scale;
            format!("{x:.2}")
        }
    }

    /// A difference of two values (no offset), in the axis's unit.
    pub(super) fn delta(&self, dv: f64) -> String {
        if self.scale == 1.0 {
            fmt_tick(dv)
        } else {
            format!("{:.2}", dv / self.scale)
        }
    }
}

fn fmt_pow10(e: f64) -> String {
    format!("1e{}", e as i64)
}
