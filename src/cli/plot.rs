//! Figures (plotters, PNG). Each figure is rendered to a temporary `.png` beside the target
//! and renamed into place, so a failure never leaves a partial file. Non-finite or
//! non-positive (on log axes) values are skipped, never a panic.

use crate::error::{Error, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

const W: u32 = 1000;
const H: u32 = 720;

/// DejaVu Sans, embedded so that text renders through ab_glyph (pure Rust) with no system
/// font or fontconfig; licence in assets/DejaVuSans-LICENSE.txt.
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the embedded font as "sans-serif" (the family every figure names), once.
fn register_font() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(Error::msg("the embedded font could not be read"))
    }
}

/// Kind of a marked point on a heatmap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkStyle {
    Injection,
    Start,
    Minimum,
}

/// A labelled point on a heatmap.
#[derive(Clone, Debug)]
pub struct Mark {
    pub x: f64,
    pub y: f64,
    pub label: String,
    pub style: MarkStyle,
}

/// A named line for [`lines`].
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// A shaded band `lo(x) .. hi(x)` (e.g. a credible band about a curve).
#[derive(Clone, Debug)]
pub struct Band {
    pub name: String,
    pub x: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

fn perr<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::msg(format!("cannot draw {}: {e}", path.display()))
}

/// Viridis, 9 anchors, linear between them; `u` in [0, 1].
fn viridis(u: f64) -> RGBColor {
    const T: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let u = if u.is_finite() {
        u.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = u * (T.len() - 1) as f64;
    let i = (x.floor() as usize).min(T.len() - 2);
    let f = x - i as f64;
    let m = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    RGBColor(
        m(T[i].0, T[i + 1].0),
        m(T[i].1, T[i + 1].1),
        m(T[i].2, T[i + 1].2),
    )
}

/// Finite range of `v`, widened when empty or degenerate; `pos` keeps only positive values.
fn range(v: impl Iterator<Item = f64>, pos: bool) -> (f64, f64) {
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
fn edges(c: &[f64], log: bool) -> Vec<f64> {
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
fn snap(v: f64, range: f64) -> f64 {
    if v.abs() <= 1e-9 * range.abs() {
        0.0
    } else {
        v
    }
}

fn fmt_tick(v: f64) -> String {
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
fn fmt_log_tick(v: f64) -> String {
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

/// Heatmap of `values[iy][ix]` at cell centres `(xs[ix], ys[iy])` on a log10 colour scale
/// (viridis, colour bar in decades), with marks and a legend. Non-positive or non-finite
/// cells are drawn grey. `log_x` puts x on a log axis (needs xs > 0); `bar_label` titles the
/// colour bar. Marks outside the axes are not drawn.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path: &Path,
    xs: &[f64],
    ys: &[f64],
    values: &[Vec<f64>],
    x_label: &str,
    y_label: &str,
    title: &str,
    bar_label: &str,
    log_x: bool,
    marks: &[Mark],
) -> Result<()> {
    if xs.is_empty() || ys.is_empty() {
        return Err(Error::msg(format!(
            "cannot draw {}: empty axes",
            path.display()
        )));
    }
    if values.len() != ys.len() || values.iter().any(|r| r.len() != xs.len()) {
        return Err(Error::msg(format!(
            "cannot draw {}: values must be ys.len() = {} rows of xs.len() = {}",
            path.display(),
            ys.len(),
            xs.len()
        )));
    }
    if xs.iter().chain(ys).any(|v| !v.is_finite())
        || xs.windows(2).any(|w| w[1] <= w[0])
        || ys.windows(2).any(|w| w[1] <= w[0])
    {
        return Err(Error::msg(format!(
            "cannot draw {}: axes must be finite and strictly increasing",
            path.display()
        )));
    }
    if log_x && xs[0] <= 0.0 {
        return Err(Error::msg(format!(
            "cannot draw {}: log x axis needs positive xs",
            path.display()
        )));
    }
    crate::output::check_writable(path)?;
    crate::output::atomic_write_with(path, ".png", |tmp| {
        draw_heatmap(
            tmp, xs, ys, values, x_label, y_label, title, bar_label, log_x, marks,
        )
    })
}

#[allow(clippy::too_many_arguments)]
fn draw_heatmap(
    tmp: &Path,
    xs: &[f64],
    ys: &[f64],
    values: &[Vec<f64>],
    x_label: &str,
    y_label: &str,
    title: &str,
    bar_label: &str,
    log_x: bool,
    marks: &[Mark],
) -> Result<()> {
    let e = perr(tmp);
    let logs: Vec<Vec<f64>> = values
        .iter()
        .map(|r| {
            r.iter()
                .map(|&v| {
                    if v > 0.0 && v.is_finite() {
                        v.log10()
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        })
        .collect();
    let (mut lmin, mut lmax) = range(logs.iter().flatten().copied(), false);
    if logs.iter().flatten().any(|v| v.is_finite()) {
        // No padding on the colour scale.
        let fin = logs.iter().flatten().copied().filter(|v| v.is_finite());
        let (a, b) = fin.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        if b > a {
            lmin = a;
            lmax = b;
        }
    }
    // a log x axis is drawn as a linear axis in log10(x), labelled with x itself: ticks then
    // exist for any range, also within one decade
    let tx = |x: f64| if log_x { x.log10() } else { x };
    let xs_t: Vec<f64> = xs.iter().map(|&x| tx(x)).collect();
    let xe = edges(&xs_t, false);
    let ye = edges(ys, false);
    let (x0, x1) = (xe[0], xe[xs.len()]);
    let (y0, y1) = (ye[0], ye[ys.len()]);

    register_font()?;
    let root = BitMapBackend::new(tmp, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (main, bar) = root.split_horizontally(W - 150);
    let style = MarkStyleSet;
    let mut chart = ChartBuilder::on(&main)
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(60)
        .y_label_area_size(90)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_labels(8)
        .x_label_formatter(&|v| {
            if log_x {
                fmt_tick(10f64.powf(*v))
            } else {
                fmt_tick(*v)
            }
        })
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 22))
        .draw()
        .map_err(&e)?;
    let mut cells = Vec::with_capacity(xs.len() * ys.len());
    for iy in 0..ys.len() {
        for ix in 0..xs.len() {
            let l = logs[iy][ix];
            let c = if l.is_finite() {
                viridis((l - lmin) / (lmax - lmin))
            } else {
                RGBColor(190, 190, 190)
            };
            cells.push(Rectangle::new(
                [(xe[ix], ye[iy]), (xe[ix + 1], ye[iy + 1])],
                c.filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(&e)?;
    for kind in [MarkStyle::Injection, MarkStyle::Start, MarkStyle::Minimum] {
        let pts: Vec<&Mark> = marks
            .iter()
            .filter(|m| {
                m.style == kind && m.x.is_finite() && m.y.is_finite() && (!log_x || m.x > 0.0)
            })
            .filter(|m| (x0..=x1).contains(&tx(m.x)) && (y0..=y1).contains(&m.y))
            .collect();
        for (i, m) in pts.iter().enumerate() {
            let c = style.color(kind);
            let p = (tx(m.x), m.y);
            let drawn = match kind {
                MarkStyle::Injection => chart
                    .draw_series(std::iter::once(Cross::new(p, 10, c.stroke_width(4))))
                    .map_err(&e)?,
                MarkStyle::Start => chart
                    .draw_series(std::iter::once(Circle::new(p, 8, c.stroke_width(3))))
                    .map_err(&e)?,
                MarkStyle::Minimum => chart
                    .draw_series(std::iter::once(TriangleMarker::new(p, 10, c.filled())))
                    .map_err(&e)?,
            };
            // one legend entry per kind
            if i == 0 {
                let label = if pts.len() > 1 {
                    format!("{} (x{})", m.label, pts.len())
                } else {
                    m.label.clone()
                };
                match kind {
                    MarkStyle::Injection => drawn
                        .label(label)
                        .legend(move |(x, y)| Cross::new((x + 10, y), 7, c.stroke_width(3))),
                    MarkStyle::Start => drawn
                        .label(label)
                        .legend(move |(x, y)| Circle::new((x + 10, y), 6, c.stroke_width(3))),
                    MarkStyle::Minimum => drawn
                        .label(label)
                        .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 7, c.filled())),
                };
            }
            chart
                .draw_series(std::iter::once(Circle::new(p, 2, BLACK.filled())))
                .map_err(&e)?;
        }
    }
    if !marks.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 17))
            .draw()
            .map_err(&e)?;
    }

    // Colour bar, labelled in decades.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(20)
        .margin_bottom(75)
        .margin_right(10)
        .y_label_area_size(70)
        .set_label_area_size(LabelAreaPosition::Top, 20)
        .caption(bar_label, ("sans-serif", 18))
        .build_cartesian_2d(0.0..1.0, lmin..lmax)
        .map_err(&e)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_formatter(&|v| format!("{:.1e}", 10f64.powf(*v)))
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(&e)?;
    let nb = 128;
    cb.draw_series((0..nb).map(|k| {
        let a = lmin + (lmax - lmin) * k as f64 / nb as f64;
        let b = lmin + (lmax - lmin) * (k + 1) as f64 / nb as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis((k as f64 + 0.5) / nb as f64).filled(),
        )
    }))
    .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

#[derive(Default)]
struct MarkStyleSet;
impl MarkStyleSet {
    fn color(&self, k: MarkStyle) -> RGBColor {
        match k {
            MarkStyle::Injection => RGBColor(230, 20, 20),
            MarkStyle::Start => WHITE,
            MarkStyle::Minimum => RGBColor(255, 0, 200),
        }
    }
}

/// Line plot of named series with a legend; `log_y` skips non-positive values.
pub fn lines(
    path: &Path,
    series: &[Series],
    x_label: &str,
    y_label: &str,
    title: &str,
    log_y: bool,
) -> Result<()> {
    lines_with_span(path, series, x_label, y_label, title, log_y, None)
}

/// [`lines`] with an optional shaded x span `(x0, x1, label)`.
#[allow(clippy::too_many_arguments)]
pub fn lines_with_span(
    path: &Path,
    series: &[Series],
    x_label: &str,
    y_label: &str,
    title: &str,
    log_y: bool,
    span: Option<(f64, f64, String)>,
) -> Result<()> {
    lines_with_bands(path, series, &[], x_label, y_label, title, log_y, span)
}

/// [`lines_with_span`] with shaded bands drawn under the lines (each in the colour of the
/// series of the same index).
#[allow(clippy::too_many_arguments)]
pub fn lines_with_bands(
    path: &Path,
    series: &[Series],
    bands: &[Band],
    x_label: &str,
    y_label: &str,
    title: &str,
    log_y: bool,
    span: Option<(f64, f64, String)>,
) -> Result<()> {
    if let Some(b) = bands
        .iter()
        .find(|b| b.x.len() != b.lo.len() || b.x.len() != b.hi.len())
    {
        return Err(Error::msg(format!(
            "cannot draw {}: band `{}` has {} x but {} / {} bounds",
            path.display(),
            b.name,
            b.x.len(),
            b.lo.len(),
            b.hi.len()
        )));
    }
    if let Some(s) = series.iter().find(|s| s.x.len() != s.y.len()) {
        return Err(Error::msg(format!(
            "cannot draw {}: series `{}` has {} x but {} y",
            path.display(),
            s.name,
            s.x.len(),
            s.y.len()
        )));
    }
    crate::output::check_writable(path)?;
    crate::output::atomic_write_with(path, ".png", |tmp| {
        draw_lines(tmp, series, bands, x_label, y_label, title, log_y, span)
    })
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Contiguous runs of drawable points.
fn segments(s: &Series, log_y: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![];
    let mut cur = vec![];
    for (&x, &y) in s.x.iter().zip(&s.y) {
        if x.is_finite() && y.is_finite() && (!log_y || y > 0.0) {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn draw_lines(
    tmp: &Path,
    series: &[Series],
    bands: &[Band],
    x_label: &str,
    y_label: &str,
    title: &str,
    log_y: bool,
    span: Option<(f64, f64, String)>,
) -> Result<()> {
    let e = perr(tmp);
    let mut segs: Vec<Vec<Vec<(f64, f64)>>> = series.iter().map(|s| segments(s, log_y)).collect();
    // the bands' finite points, as polygons (hi forward, lo back)
    let polys: Vec<Vec<(f64, f64)>> = bands
        .iter()
        .map(|b| {
            let ok = |x: f64, y: f64| x.is_finite() && y.is_finite() && (!log_y || y > 0.0);
            let mut p: Vec<(f64, f64)> = Vec::new();
            for i in 0..b.x.len() {
                if ok(b.x[i], b.hi[i]) && ok(b.x[i], b.lo[i]) {
                    p.push((b.x[i], b.hi[i]));
                }
            }
            for i in (0..b.x.len()).rev() {
                if ok(b.x[i], b.hi[i]) && ok(b.x[i], b.lo[i]) {
                    p.push((b.x[i], b.lo[i]));
                }
            }
            p
        })
        .collect();
    // the ranges cover the bands too
    segs.push(polys.clone());
    let all = || segs.iter().flatten().flatten();
    let (x0, x1) = range(all().map(|p| p.0), false);
    let (y0, y1) = range(all().map(|p| p.1), log_y);
    let (y0, y1) = if log_y {
        (y0 / 1.5, y1 * 1.5)
    } else {
        (y0, y1)
    };
    let span = span.filter(|s| s.0.is_finite() && s.1.is_finite());
    register_font()?;
    let root = BitMapBackend::new(tmp, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    macro_rules! body {
        ($chart:ident, $ylo:expr, $yhi:expr) => {{
            $chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .x_label_formatter(&|v| fmt_tick(snap(*v, x1 - x0)))
                .y_label_formatter(&|v| fmt_tick(snap(*v, $yhi - $ylo)))
                .label_style(("sans-serif", 18))
                .axis_desc_style(("sans-serif", 22))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(&e)?;
            if let Some((a, b, label)) = &span {
                let (a, b) = (a.max(x0).min(x1), b.max(x0).min(x1));
                let c = RGBColor(255, 200, 80).mix(0.3);
                $chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(a, $ylo), (b, $yhi)],
                        c.filled(),
                    )))
                    .map_err(&e)?
                    .label(label.clone())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 6), (x + 20, y + 6)], c.filled())
                    });
            }
            for (i, (b, poly)) in bands.iter().zip(&polys).enumerate() {
                if poly.len() < 3 {
                    continue;
                }
                let c = PALETTE[i % PALETTE.len()].mix(0.25);
                $chart
                    .draw_series(std::iter::once(Polygon::new(poly.clone(), c.filled())))
                    .map_err(&e)?
                    .label(b.name.clone())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 6), (x + 20, y + 6)], c.filled())
                    });
            }
            for (i, s) in series.iter().enumerate() {
                let c = PALETTE[i % PALETTE.len()];
                let mut first = true;
                if segs[i].is_empty() {
                    let name = format!("{} (nothing to draw)", s.name);
                    $chart
                        .draw_series(LineSeries::new(
                            std::iter::empty::<(f64, f64)>(),
                            c.stroke_width(2),
                        ))
                        .map_err(&e)?
                        .label(name)
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                        });
                }
                for seg in &segs[i] {
                    if seg.len() == 1 {
                        $chart
                            .draw_series(std::iter::once(Circle::new(seg[0], 3, c.filled())))
                            .map_err(&e)?;
                    }
                    let a = $chart
                        .draw_series(LineSeries::new(seg.iter().copied(), c.stroke_width(2)))
                        .map_err(&e)?;
                    if first {
                        a.label(s.name.clone()).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                        });
                        first = false;
                    }
                }
            }
            if !series.is_empty() || span.is_some() || !bands.is_empty() {
                $chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperLeft)
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 18))
                    .draw()
                    .map_err(&e)?;
            }
        }};
    }
    if log_y {
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 26))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(100)
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(&e)?;
        body!(chart, y0, y1);
    } else {
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 26))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(100)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(&e)?;
        body!(chart, y0, y1);
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// One point of [`frontier`].
#[derive(Clone, Debug)]
pub struct FrontierMark {
    /// Text beside the point where it is labelled (the DOP853 line's tolerances, the arms
    /// on the front).
    pub label: String,
    /// `j2`, `j1`, `j2k`, `rk4/slim4`, `rk45`, `nn` (learned), `dop853` (drawn as the
    /// connected line, in the given order); anything else is drawn grey as `other`.
    pub family: String,
    /// Cost: wall time per whole inspiral (ms).
    pub ms: f64,
    /// `|dphi|` at the span end (rad).
    pub abs_dphi: f64,
    pub pareto: bool,
    /// Track lost: drawn hollow and grey, never on the front.
    pub lost: bool,
}

/// Size of the frontier figure (more room than the others: many labelled points).
const FW: u32 = 1300;
const FH: u32 = 900;

/// A marker family of [`frontier`]: name, legend text, colour, polygon (pixel offsets).
type MarkerFamily = (&'static str, &'static str, RGBColor, Vec<(i32, i32)>);

/// The marker families of [`frontier`].
fn frontier_families() -> Vec<MarkerFamily> {
    let ngon = |n: usize, r: f64, phase: f64| -> Vec<(i32, i32)> {
        (0..n)
            .map(|k| {
                let a = phase + 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
            })
            .collect()
    };
    let plus = |a: i32, b: i32| -> Vec<(i32, i32)> {
        vec![
            (-b, -a),
            (b, -a),
            (b, -b),
            (a, -b),
            (a, b),
            (b, b),
            (b, a),
            (-b, a),
            (-b, b),
            (-a, b),
            (-a, -b),
            (-b, -b),
        ]
    };
    let x: Vec<(i32, i32)> = {
        // the plus rotated by 45 degrees
        let c = std::f64::consts::FRAC_1_SQRT_2;
        plus(8, 2)
            .into_iter()
            .map(|(u, v)| {
                let (u, v) = (u as f64, v as f64);
                ((c * (u - v)).round() as i32, (c * (u + v)).round() as i32)
            })
            .collect()
    };
    vec![
        (
            "j2",
            "J2 (Magnusian)",
            RGBColor(31, 119, 180),
            ngon(20, 6.5, 0.0),
        ),
        (
            "j1",
            "J1 (Taylor)",
            RGBColor(255, 127, 14),
            vec![(-6, -6), (6, -6), (6, 6), (-6, 6)],
        ),
        (
            "j2k",
            "J2K (EDMD)",
            RGBColor(44, 160, 44),
            ngon(3, 8.0, -std::f64::consts::FRAC_PI_2),
        ),
        (
            "rk4/slim4",
            "RK4 / Slim4 (fixed step)",
            RGBColor(214, 39, 40),
            x,
        ),
        (
            "rk45",
            "RK45 (adaptive)",
            RGBColor(148, 103, 189),
            ngon(4, 8.0, 0.0),
        ),
        (
            "nn",
            "learned (nn-*)",
            RGBColor(227, 119, 194),
            ngon(10, 8.0, -std::f64::consts::FRAC_PI_2)
                .into_iter()
                .enumerate()
                .map(|(k, (u, v))| if k % 2 == 1 { (u / 2, v / 2) } else { (u, v) })
                .collect(),
        ),
        ("other", "other", RGBColor(110, 110, 110), ngon(6, 6.5, 0.0)),
    ]
}

/// The accuracy–cost frontier on log–log axes: x the wall time per inspiral (ms), y
/// `|dphi|` (rad). Arms are markers coloured and shaped by family (a black ring on the
/// Pareto front), the `dop853` points one connected line labelled by their tolerances, the
/// front a step line, the truth's own error `floor` a dashed line (0 or non-finite: none),
/// the legend beside the axes. Every point is labelled where its label finds a free place
/// (the DOP853 tolerances first, then the front, the lost points, the other arms from the
/// most accurate). Non-finite or non-positive points are skipped.
pub fn frontier(path: &Path, marks: &[FrontierMark], floor: f64, title: &str) -> Result<()> {
    crate::output::check_writable(path)?;
    crate::output::atomic_write_with(path, ".png", |tmp| draw_frontier(tmp, marks, floor, title))
}

/// A legend entry of [`frontier`], drawn in the side panel.
enum Glyph {
    Dashed(RGBColor),
    Line(RGBAColor, u32),
    LineDot(RGBColor),
    Poly(RGBColor, Vec<(i32, i32)>),
    Ring(RGBColor),
}

fn draw_frontier(tmp: &Path, marks: &[FrontierMark], floor: f64, title: &str) -> Result<()> {
    let e = perr(tmp);
    let ok = |m: &&FrontierMark| {
        m.ms.is_finite() && m.ms > 0.0 && m.abs_dphi.is_finite() && m.abs_dphi > 0.0
    };
    let pts: Vec<&FrontierMark> = marks.iter().filter(ok).collect();
    let floor = (floor.is_finite() && floor > 0.0).then_some(floor);
    let (x0, x1) = range(pts.iter().map(|m| m.ms), true);
    let (y0, y1) = range(pts.iter().map(|m| m.abs_dphi).chain(floor), true);
    // room for the markers and their labels
    let (x0, x1) = (x0 / 2.0, x1 * 3.0);
    let (y0, y1) = (y0 / 4.0, y1 * 4.0);
    register_font()?;
    let root = BitMapBackend::new(tmp, (FW, FH)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let body = root
        .margin(12, 0, 0, 0)
        .titled(title, ("sans-serif", 26))
        .map_err(&e)?;
    let (main, side) = body.split_horizontally(FW - 300);
    let mut chart = ChartBuilder::on(&main)
        .margin(20)
        .x_label_area_size(65)
        .y_label_area_size(105)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc("wall time per whole inspiral [ms] (one thread)")
        .y_desc("|dphi| at the end of the span [rad]")
        .x_label_formatter(&|v| fmt_log_tick(*v))
        .y_label_formatter(&|v| fmt_log_tick(*v))
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 22))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(&e)?;
    let mut legend: Vec<(Glyph, String)> = Vec::new();
    if let Some(f) = floor {
        let c = RGBColor(120, 120, 120);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0, f), (x1, f)],
                10,
                6,
                c.stroke_width(2),
            ))
            .map_err(&e)?;
        legend.push((Glyph::Dashed(c), format!("truth's own error, {f:.1e} rad")));
    }
    // the front: a step line through its points, cheapest first
    let mut front: Vec<(f64, f64)> = pts
        .iter()
        .filter(|m| m.pareto && !m.lost)
        .map(|m| (m.ms, m.abs_dphi))
        .collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    if !front.is_empty() {
        let mut step = vec![front[0]];
        for w in front.windows(2) {
            step.push((w[1].0, w[0].1));
            step.push(w[1]);
        }
        let c = RGBColor(0, 0, 0).mix(0.45);
        chart
            .draw_series(LineSeries::new(step, c.stroke_width(4)))
            .map_err(&e)?;
        legend.push((Glyph::Line(c, 4), "Pareto front (points ringed)".into()));
    }
    // the DOP853 line
    let line: Vec<&FrontierMark> = pts
        .iter()
        .copied()
        .filter(|m| m.family == "dop853")
        .collect();
    if !line.is_empty() {
        let c = RGBColor(0, 0, 0);
        chart
            .draw_series(LineSeries::new(
                line.iter().map(|m| (m.ms, m.abs_dphi)),
                c.stroke_width(2),
            ))
            .map_err(&e)?;
        chart
            .draw_series(
                line.iter()
                    .map(|m| Circle::new((m.ms, m.abs_dphi), 4, c.filled())),
            )
            .map_err(&e)?;
        legend.push((Glyph::LineDot(c), "DOP853, labelled by rtol".into()));
    }
    // the arms by family
    let fams = frontier_families();
    let fam_of = |name: &str| {
        fams.iter()
            .find(|f| f.0 == name)
            .unwrap_or(fams.last().expect("families"))
    };
    for (name, text, c, poly) in fams.iter() {
        let of: Vec<&FrontierMark> = pts
            .iter()
            .copied()
            .filter(|m| m.family != "dop853" && !m.lost && fam_of(&m.family).0 == *name)
            .collect();
        if of.is_empty() {
            continue;
        }
        chart
            .draw_series(of.iter().map(|m| {
                EmptyElement::at((m.ms, m.abs_dphi)) + Polygon::new(poly.clone(), c.filled())
            }))
            .map_err(&e)?;
        legend.push((Glyph::Poly(*c, poly.clone()), text.to_string()));
    }
    let grey = RGBColor(120, 120, 120);
    if pts.iter().any(|m| m.lost) {
        chart
            .draw_series(
                pts.iter()
                    .filter(|m| m.lost)
                    .map(|m| Circle::new((m.ms, m.abs_dphi), 7, grey.stroke_width(2))),
            )
            .map_err(&e)?;
        legend.push((Glyph::Ring(grey), "track lost (not a result)".into()));
    }
    // ring the front
    chart
        .draw_series(
            pts.iter()
                .filter(|m| m.pareto && !m.lost)
                .map(|m| Circle::new((m.ms, m.abs_dphi), 11, BLACK.stroke_width(2))),
        )
        .map_err(&e)?;

    // Labels, placed greedily without overlap (a label that finds no free place beside its
    // point is left out): the DOP853 tolerances, the front, the lost points, then the
    // other arms from the most accurate.
    let font = TextStyle::from(("sans-serif", 14).into_font());
    let (prx, pry) = chart.plotting_area().get_pixel_range();
    let mut taken: Vec<[i32; 4]> = pts
        .iter()
        .map(|m| {
            let (x, y) = chart.backend_coord(&(m.ms, m.abs_dphi));
            [x - 8, y - 8, x + 8, y + 8]
        })
        .collect();
    let overlaps =
        |a: &[i32; 4], b: &[i32; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
    let rank = |m: &FrontierMark| {
        if m.family == "dop853" {
            0
        } else if m.pareto && !m.lost {
            1
        } else if m.lost {
            2
        } else {
            3
        }
    };
    let mut order: Vec<&FrontierMark> = pts.clone();
    order.sort_by(|a, b| {
        rank(a)
            .cmp(&rank(b))
            .then(a.abs_dphi.total_cmp(&b.abs_dphi))
    });
    // (point, pixel offset, text, colour)
    type Placed = ((f64, f64), (i32, i32), String, RGBColor);
    let mut texts: Vec<Placed> = Vec::new();
    for m in order {
        let text = if m.lost {
            format!("{} (lost)", m.label)
        } else {
            m.label.clone()
        };
        let (tw, th) = main.estimate_text_size(&text, &font).map_err(&e)?;
        let (tw, th) = (tw as i32, th as i32);
        let (x, y) = chart.backend_coord(&(m.ms, m.abs_dphi));
        let r = if m.pareto { 15 } else { 13 };
        let (right, left) = ((r, -th / 2), (-r - tw, -th / 2));
        // the DOP853 line runs down to the right and the front's steps leave each point to
        // the right: its labels go left first
        let (first, second) = if m.family == "dop853" {
            (left, right)
        } else {
            (right, left)
        };
        let spots = [
            first,
            second,
            (-tw / 2, -r - th),
            (-tw / 2, r),
            (r - 4, -r - th + 4),
            (r - 4, r - 4),
            (-r - tw + 4, -r - th + 4),
            (-r - tw + 4, r - 4),
        ];
        for (dx, dy) in spots {
            let b = [x + dx, y + dy, x + dx + tw, y + dy + th];
            let inside =
                b[0] >= prx.start && b[2] <= prx.end && b[1] >= pry.start && b[3] <= pry.end;
            if inside && !taken.iter().any(|t| overlaps(t, &b)) {
                taken.push(b);
                let c = if m.lost { grey } else { BLACK };
                texts.push(((m.ms, m.abs_dphi), (dx, dy), text, c));
                break;
            }
        }
    }
    chart
        .draw_series(texts.iter().map(|(p, off, text, c)| {
            EmptyElement::at(*p) + Text::new(text.clone(), *off, font.clone().color(c))
        }))
        .map_err(&e)?;

    // the legend, beside the axes
    let lf = TextStyle::from(("sans-serif", 17).into_font());
    let (x, mut y) = (15, 60);
    for (g, text) in &legend {
        let at = EmptyElement::at((x, y));
        match g {
            Glyph::Dashed(c) => side
                .draw(
                    &(at + PathElement::new(vec![(0, 0), (9, 0)], c.stroke_width(2))
                        + PathElement::new(vec![(15, 0), (24, 0)], c.stroke_width(2))),
                )
                .map_err(&e)?,
            Glyph::Line(c, w) => side
                .draw(&(at + PathElement::new(vec![(0, 0), (24, 0)], c.stroke_width(*w))))
                .map_err(&e)?,
            Glyph::LineDot(c) => side
                .draw(
                    &(at + PathElement::new(vec![(0, 0), (24, 0)], c.stroke_width(2))
                        + Circle::new((12, 0), 4, c.filled())),
                )
                .map_err(&e)?,
            Glyph::Poly(c, poly) => side
                .draw(&(EmptyElement::at((x + 12, y)) + Polygon::new(poly.clone(), c.filled())))
                .map_err(&e)?,
            Glyph::Ring(c) => side
                .draw(&Circle::new((x + 12, y), 7, c.stroke_width(2)))
                .map_err(&e)?,
        }
        side.draw(&Text::new(
            text.clone(),
            (x + 36, y),
            lf.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(&e)?;
        y += 30;
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Image size (width, height) of a [`corner`] plot of `d` parameters.
pub fn corner_size(d: usize) -> (u32, u32) {
    let (cell, l, r, t, b) = corner_layout(d);
    (l + d as u32 * cell + r, t + d as u32 * cell + b)
}

/// (cell, left, right, top, bottom) in pixels.
fn corner_layout(d: usize) -> (u32, u32, u32, u32, u32) {
    let cell = if d <= 3 {
        320
    } else {
        (1300 / d as u32).max(150)
    };
    (cell, 95, 25, 50, 75)
}

/// How one parameter's axis is labelled: ticks show `(v - offset) / scale`, and the axis
/// title says so, e.g. `time_scale - 1 [1e-7]` or `kappa [1e-8]`.
struct AxisFmt {
    offset: f64,
    scale: f64,
    label: String,
}

impl AxisFmt {
    fn new(name: &str, lo: f64, hi: f64) -> Self {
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

    fn tick(&self, v: f64) -> String {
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
    fn value(&self, v: f64) -> String {
        if self.scale == 1.0 {
            fmt_tick(v)
        } else {
            let x = (v - self.offset) / self.scale;
            format!("{x:.2}")
        }
    }

    /// A difference of two values (no offset), in the axis's unit.
    fn delta(&self, dv: f64) -> String {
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

/// Linear-interpolated quantile of sorted `v`.
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let i = x.floor() as usize;
    let j = (i + 1).min(v.len() - 1);
    v[i] + (x - i as f64) * (v[j] - v[i])
}

/// Axis range of one parameter: its 0.1%..99.9% quantiles widened by 10% (and the truth).
fn corner_range(sorted: &[f64], truth: Option<f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (quantile(sorted, 0.001), quantile(sorted, 0.999));
    if let Some(t) = truth.filter(|t| t.is_finite()) {
        lo = lo.min(t);
        hi = hi.max(t);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi - lo <= 1e-12 * hi.abs().max(lo.abs()).max(1e-300) {
        return range([lo, hi].into_iter(), false);
    }
    let pad = 0.1 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Separable Gaussian smoothing (sigma in bins) of `g[iy][ix]`, zero outside.
fn smooth(g: &[Vec<f64>], sigma: f64) -> Vec<Vec<f64>> {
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
fn mass_levels(g: &[Vec<f64>], masses: &[f64]) -> Vec<f64> {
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
fn contour_segments(g: &[Vec<f64>], xs: &[f64], ys: &[f64], level: f64) -> Vec<[(f64, f64); 2]> {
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

/// Corner plot of posterior `samples` (rows; columns named `names`): a lower-triangle grid
/// with each parameter's histogram on the diagonal (35 bins; dashed lines at the 5% and 95%
/// quantiles, solid at the median, its title `median +(q95-q50) -(q50-q5)`) and, below it,
/// each pair's smoothed 2-D histogram (40 x 40 bins, Gaussian sigma 1 bin) shaded inside its
/// 2-sigma contour, with the 1-sigma and 2-sigma contours (the levels enclosing 39.3% and
/// 86.5% of the mass, as corner.py draws them) and the samples outside drawn as points.
/// `truths` (one per name, `None` for none) are drawn as red lines. Ticks of a parameter with
/// a tiny spread about a large centre show an offset and a power of ten in the axis title
/// (`time_scale - 1 [1e-7]`); so do very small or large ones (`kappa [1e-8]`). Non-finite
/// values are skipped. The image is [`corner_size`]`(names.len())`.
pub fn corner(
    path: &Path,
    names: &[String],
    samples: &[Vec<f64>],
    truths: Option<&[Option<f64>]>,
    title: &str,
) -> Result<()> {
    let bad = |why: String| Error::msg(format!("cannot draw {}: {why}", path.display()));
    let d = names.len();
    if d == 0 {
        return Err(bad("no parameters".into()));
    }
    if let Some(i) = samples.iter().position(|r| r.len() != d) {
        return Err(bad(format!(
            "sample {i} has {} values for {d} names",
            samples[i].len()
        )));
    }
    if let Some(t) = truths.filter(|t| t.len() != d) {
        return Err(bad(format!("{} truths for {d} names", t.len())));
    }
    if !samples.iter().any(|r| r.iter().all(|x| x.is_finite())) {
        return Err(bad("no finite samples".into()));
    }
    crate::output::check_writable(path)?;
    crate::output::atomic_write_with(path, ".png", |tmp| {
        draw_corner(tmp, names, samples, truths, title)
    })
}

fn draw_corner(
    tmp: &Path,
    names: &[String],
    samples: &[Vec<f64>],
    truths: Option<&[Option<f64>]>,
    title: &str,
) -> Result<()> {
    let e = perr(tmp);
    let d = names.len();
    let (cell, left, _right, top, bottom) = corner_layout(d);
    let (w, h) = corner_size(d);
    let truth = |k: usize| truths.and_then(|t| t[k]).filter(|v| v.is_finite());
    let rows: Vec<&Vec<f64>> = samples
        .iter()
        .filter(|r| r.iter().all(|x| x.is_finite()))
        .collect();
    let sorted: Vec<Vec<f64>> = (0..d)
        .map(|k| {
            let mut v: Vec<f64> = rows.iter().map(|r| r[k]).collect();
            v.sort_by(f64::total_cmp);
            v
        })
        .collect();
    let ranges: Vec<(f64, f64)> = (0..d).map(|k| corner_range(&sorted[k], truth(k))).collect();
    let fmts: Vec<AxisFmt> = (0..d)
        .map(|k| AxisFmt::new(&names[k], ranges[k].0, ranges[k].1))
        .collect();
    let ink = RGBColor(20, 20, 20);
    let red = RGBColor(230, 20, 20);
    let blue = RGBColor(31, 119, 180);
    let tick_font = ("sans-serif", 15);
    let desc_font = ("sans-serif", 18);
    let m = 5u32;

    register_font()?;
    let root = BitMapBackend::new(tmp, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    root.draw(&Text::new(
        title.to_string(),
        (left as i32, 14),
        ("sans-serif", 24).into_font(),
    ))
    .map_err(&e)?;

    for i in 0..d {
        for j in 0..=i {
            let x0 = left + j as u32 * cell;
            let y0 = top + i as u32 * cell;
            let show_x = i == d - 1;
            let show_y = j == 0 && i > 0;
            let (ax, aw) = if show_y {
                (x0 - left, cell + left)
            } else {
                (x0, cell)
            };
            let ah = if show_x { cell + bottom } else { cell };
            let area = root.clone().shrink((ax, y0), (aw, ah));
            let (xlo, xhi) = ranges[j];
            let fx = &fmts[j];
            let xf = |v: &f64| fx.tick(*v);
            let mut b = ChartBuilder::on(&area);
            b.margin(m);
            if show_x {
                b.x_label_area_size(bottom);
            }
            if show_y {
                b.y_label_area_size(left);
            }
            if i == j {
                // 1-D histogram
                let nb = 35;
                let bw = (xhi - xlo) / nb as f64;
                let mut counts = vec![0.0; nb];
                for &v in &sorted[j] {
                    let k = ((v - xlo) / bw).floor();
                    if k >= 0.0 && (k as usize) < nb {
                        counts[k as usize] += 1.0;
                    }
                }
                let cmax = counts.iter().cloned().fold(0.0, f64::max).max(1.0);
                let mut chart = b
                    .build_cartesian_2d(xlo..xhi, 0.0..1.25 * cmax)
                    .map_err(&e)?;
                let mut mesh = chart.configure_mesh();
                mesh.disable_mesh()
                    .disable_y_axis()
                    .x_labels(4)
                    .x_label_formatter(&xf)
                    .label_style(tick_font)
                    .axis_desc_style(desc_font);
                if show_x {
                    mesh.x_desc(fx.label.clone());
                } else {
                    mesh.disable_x_axis();
                }
                mesh.draw().map_err(&e)?;
                let mut steps = vec![(xlo, 0.0)];
                for (k, &c) in counts.iter().enumerate() {
                    steps.push((xlo + k as f64 * bw, c));
                    steps.push((xlo + (k + 1) as f64 * bw, c));
                }
                steps.push((xhi, 0.0));
                chart
                    .draw_series(LineSeries::new(steps, ink.stroke_width(2)))
                    .map_err(&e)?;
                if let Some(t) = truth(j).filter(|t| (xlo..=xhi).contains(t)) {
                    chart
                        .draw_series(LineSeries::new(
                            vec![(t, 0.0), (t, 1.25 * cmax)],
                            red.stroke_width(2),
                        ))
                        .map_err(&e)?;
                }
                let q: Vec<f64> = [0.05, 0.5, 0.95]
                    .iter()
                    .map(|&q| quantile(&sorted[j], q))
                    .collect();
                for (k, &v) in q.iter().enumerate() {
                    if !(xlo..=xhi).contains(&v) {
                        continue;
                    }
                    let pts = vec![(v, 0.0), (v, 1.25 * cmax)];
                    if k == 1 {
                        chart
                            .draw_series(LineSeries::new(pts, blue.stroke_width(1)))
                            .map_err(&e)?;
                    } else {
                        chart
                            .draw_series(DashedLineSeries::new(pts, 8, 5, blue.stroke_width(2)))
                            .map_err(&e)?;
                    }
                }
                let t = format!(
                    "{} = {} +{} -{}",
                    fx.label,
                    fx.value(q[1]),
                    fx.delta(q[2] - q[1]),
                    fx.delta(q[1] - q[0]),
                );
                area.draw(&Text::new(
                    t,
                    ((x0 - ax + m + 6) as i32, (m + 6) as i32),
                    ("sans-serif", 15).into_font(),
                ))
                .map_err(&e)?;
                draw_box(&mut chart, (xlo, xhi), (0.0, 1.25 * cmax), &e)?;
            } else {
                // 2-D: x is parameter j, y is parameter i
                let (ylo, yhi) = ranges[i];
                let fy = &fmts[i];
                let yf = |v: &f64| fy.tick(*v);
                let nb = 40usize;
                let (bx, by) = ((xhi - xlo) / nb as f64, (yhi - ylo) / nb as f64);
                // one ring of empty bins around, so the contours close
                let n2 = nb + 2;
                let mut g = vec![vec![0.0; n2]; n2];
                for r in &rows {
                    let kx = ((r[j] - xlo) / bx).floor();
                    let ky = ((r[i] - ylo) / by).floor();
                    if kx >= 0.0 && ky >= 0.0 && (kx as usize) < nb && (ky as usize) < nb {
                        g[ky as usize + 1][kx as usize + 1] += 1.0;
                    }
                }
                let g = smooth(&g, 1.0);
                let xs: Vec<f64> = (0..n2).map(|k| xlo + (k as f64 - 0.5) * bx).collect();
                let ys: Vec<f64> = (0..n2).map(|k| ylo + (k as f64 - 0.5) * by).collect();
                let lv = mass_levels(&g, &[0.393, 0.865]);
                let gmax = g.iter().flatten().cloned().fold(0.0, f64::max);
                let mut chart = b.build_cartesian_2d(xlo..xhi, ylo..yhi).map_err(&e)?;
                let mut mesh = chart.configure_mesh();
                mesh.disable_mesh()
                    .x_labels(4)
                    .y_labels(4)
                    .x_label_formatter(&xf)
                    .y_label_formatter(&yf)
                    .label_style(tick_font)
                    .axis_desc_style(desc_font);
                if show_x {
                    mesh.x_desc(fx.label.clone());
                } else {
                    mesh.disable_x_axis();
                }
                if show_y {
                    mesh.y_desc(fy.label.clone());
                } else {
                    mesh.disable_y_axis();
                }
                mesh.draw().map_err(&e)?;
                // the samples outside the 2-sigma contour as points
                let value_at = |x: f64, y: f64| {
                    let kx = ((x - xlo) / bx).floor() + 1.0;
                    let ky = ((y - ylo) / by).floor() + 1.0;
                    if kx >= 0.0 && ky >= 0.0 && (kx as usize) < n2 && (ky as usize) < n2 {
                        g[ky as usize][kx as usize]
                    } else {
                        0.0
                    }
                };
                chart
                    .draw_series(
                        rows.iter()
                            .filter(|r| value_at(r[j], r[i]) < lv[1])
                            .filter(|r| (xlo..=xhi).contains(&r[j]) && (ylo..=yhi).contains(&r[i]))
                            .map(|r| Circle::new((r[j], r[i]), 1, ink.mix(0.6).filled())),
                    )
                    .map_err(&e)?;
                // shading inside the 2-sigma contour, white to blue with density
                let mut cells = vec![];
                for (ky, row) in g.iter().enumerate().take(nb + 1).skip(1) {
                    for (kx, &v) in row.iter().enumerate().take(nb + 1).skip(1) {
                        if v < lv[1] {
                            continue;
                        }
                        let u = ((v - lv[1]) / (gmax - lv[1]).max(1e-300)).clamp(0.0, 1.0);
                        let u = 0.15 + 0.6 * u;
                        let mix = |a: u8, b: u8| (a as f64 + u * (b as f64 - a as f64)) as u8;
                        let c = RGBColor(mix(255, blue.0), mix(255, blue.1), mix(255, blue.2));
                        let (cx, cy) = (xlo + (kx - 1) as f64 * bx, ylo + (ky - 1) as f64 * by);
                        cells.push(Rectangle::new([(cx, cy), (cx + bx, cy + by)], c.filled()));
                    }
                }
                chart.draw_series(cells).map_err(&e)?;
                for &l in &lv {
                    if l.is_nan() || l <= 0.0 {
                        continue;
                    }
                    let segs = contour_segments(&g, &xs, &ys, l);
                    chart
                        .draw_series(segs.into_iter().map(|s| {
                            PathElement::new(
                                s.iter()
                                    .map(|p| (p.0.clamp(xlo, xhi), p.1.clamp(ylo, yhi)))
                                    .collect::<Vec<_>>(),
                                ink.stroke_width(2),
                            )
                        }))
                        .map_err(&e)?;
                }
                let (tx, ty) = (truth(j), truth(i));
                if let Some(t) = tx.filter(|t| (xlo..=xhi).contains(t)) {
                    chart
                        .draw_series(LineSeries::new(
                            vec![(t, ylo), (t, yhi)],
                            red.stroke_width(2),
                        ))
                        .map_err(&e)?;
                }
                if let Some(t) = ty.filter(|t| (ylo..=yhi).contains(t)) {
                    chart
                        .draw_series(LineSeries::new(
                            vec![(xlo, t), (xhi, t)],
                            red.stroke_width(2),
                        ))
                        .map_err(&e)?;
                }
                if let (Some(a), Some(b)) = (tx, ty) {
                    if (xlo..=xhi).contains(&a) && (ylo..=yhi).contains(&b) {
                        chart
                            .draw_series(std::iter::once(Circle::new((a, b), 5, red.filled())))
                            .map_err(&e)?;
                    }
                }
                draw_box(&mut chart, (xlo, xhi), (ylo, yhi), &e)?;
            }
        }
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// A black frame around a chart's plotting area.
fn draw_box<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    e: &impl Fn(DrawingAreaErrorKind<DB::ErrorType>) -> Error,
) -> Result<()> {
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)],
            BLACK.stroke_width(1),
        )))
        .map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sinfonia-plot-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn check_png(p: &Path) {
        let b = std::fs::read(p).unwrap();
        assert!(b.len() > 5000, "{} is only {} bytes", p.display(), b.len());
        assert_eq!(&b[1..4], b"PNG");
        let tmp_left = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().contains(".tmp"));
        assert!(!tmp_left, "temporary file left behind");
    }

    fn landscape() -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
        let xs: Vec<f64> = (0..30)
            .map(|i| 1e-9 * 10f64.powf(i as f64 / 10.0))
            .collect();
        let ys: Vec<f64> = (0..25).map(|i| 0.5 + i as f64 * 0.04).collect();
        let v = ys
            .iter()
            .map(|&p| {
                xs.iter()
                    .map(|&k| 1e-4 + ((k / 3e-8).ln() - 2.0 * (p - 1.0)).powi(2))
                    .collect()
            })
            .collect();
        (xs, ys, v)
    }

    #[test]
    fn heatmap_renders() {
        let d = dir("heat");
        let (xs, ys, mut v) = landscape();
        let marks = vec![
            Mark {
                x: 3e-8,
                y: 1.0,
                label: "kappa=3e-8, p=1".into(),
                style: MarkStyle::Injection,
            },
            Mark {
                x: 1e-8,
                y: 0.7,
                label: "NM start".into(),
                style: MarkStyle::Start,
            },
            Mark {
                x: 3.1e-8,
                y: 0.98,
                label: "best fit".into(),
                style: MarkStyle::Minimum,
            },
        ];
        let p = d.join("heat.png");
        heatmap(
            &p,
            &xs,
            &ys,
            &v,
            "kappa",
            "p",
            "RMS residual (rad)",
            "RMS [rad]",
            true,
            &marks,
        )
        .unwrap();
        check_png(&p);
        // Decode it: the requested size, and the colour scale's two ends where the data put
        // them. The highest cell of `landscape()` is (xs[0], ys[24]) (value 18.7, top left;
        // the bottom-right corner is 18.3) and gets exactly viridis(1); the lowest (1e-4 in
        // the valley) gets exactly viridis(0). Rectangles are not antialiased, so the exact
        // colours occur; the colour bar (the right 150 px) holds both too, so only the main
        // area is searched.
        let dec = png::Decoder::new(std::fs::File::open(&p).unwrap());
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (W, H), "image size");
        let ch = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            c => panic!("colour type {c:?}"),
        };
        let at = |x: u32, y: u32| {
            let i = (y as usize * info.line_size) + x as usize * ch;
            (buf[i], buf[i + 1], buf[i + 2])
        };
        let (hi, lo) = (viridis(1.0), viridis(0.0));
        let (hi, lo) = ((hi.0, hi.1, hi.2), (lo.0, lo.1, lo.2));
        let (mut n_hi, mut sx_hi, mut sy_hi, mut n_lo) = (0u64, 0u64, 0u64, 0u64);
        for y in 0..H {
            for x in 0..W - 150 {
                let c = at(x, y);
                if c == hi {
                    n_hi += 1;
                    sx_hi += x as u64;
                    sy_hi += y as u64;
                } else if c == lo {
                    n_lo += 1;
                }
            }
        }
        // one cell is ~(1000-150-105)/30 x (720-75)/25 ~ 25 x 26 px; ask for a quarter of it
        assert!(n_hi > 150, "highest cell's colour {hi:?}: {n_hi} px");
        assert!(n_lo > 150, "lowest cell's colour {lo:?}: {n_lo} px");
        let (cx, cy) = (sx_hi / n_hi, sy_hi / n_hi);
        assert!(
            cx < ((W - 150) / 4) as u64 && cy < (H / 4) as u64,
            "highest cell drawn at ({cx}, {cy}), not top left"
        );
        // the low end is the dark end of viridis
        let lum = |c: (u8, u8, u8)| 0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64;
        assert!(lum(lo) < 0.5 * lum(hi), "{lo:?} not darker than {hi:?}");
        // Odd data: NaN, zeros, all-equal; linear x.
        v[3][4] = f64::NAN;
        v[5][5] = 0.0;
        v[6][6] = -1.0;
        heatmap(
            &d.join("heat_odd.png"),
            &xs,
            &ys,
            &v,
            "kappa",
            "p",
            "odd",
            "RMS [rad]",
            false,
            &[],
        )
        .unwrap();
        let flat = vec![vec![2.0; xs.len()]; ys.len()];
        heatmap(
            &d.join("heat_flat.png"),
            &xs,
            &ys,
            &flat,
            "x",
            "y",
            "flat",
            "RMS [rad]",
            true,
            &marks,
        )
        .unwrap();
        let nan = vec![vec![f64::NAN; xs.len()]; ys.len()];
        heatmap(
            &d.join("heat_nan.png"),
            &xs,
            &ys,
            &nan,
            "x",
            "y",
            "nan",
            "RMS [rad]",
            false,
            &[],
        )
        .unwrap();
        heatmap(
            &d.join("heat_one.png"),
            &[1.0],
            &[2.0],
            &[vec![3.0]],
            "x",
            "y",
            "one",
            "RMS [rad]",
            true,
            &[],
        )
        .unwrap();
        // Bad input and bad paths are errors, not panics.
        assert!(heatmap(
            &d.join("bad.png"),
            &xs,
            &ys[..3],
            &v,
            "x",
            "y",
            "t",
            "RMS [rad]",
            false,
            &[],
        )
        .is_err());
        assert!(heatmap(
            &d.join("no/such/dir/h.png"),
            &xs,
            &ys,
            &v,
            "x",
            "y",
            "t",
            "RMS [rad]",
            false,
            &[],
        )
        .is_err());
        assert!(heatmap(&d, &xs, &ys, &v, "x", "y", "t", "v", false, &[]).is_err());
        assert!(!d.join("bad.png").exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn lines_render() {
        let d = dir("lines");
        let x: Vec<f64> = (0..200).map(|i| i as f64 * 35.0).collect();
        let s = vec![
            Series {
                name: "data".into(),
                x: x.clone(),
                y: x.iter().map(|t| 9.3 * (t / 7000.0).powi(2)).collect(),
            },
            Series {
                name: "vacuum model".into(),
                x: x.clone(),
                y: vec![0.0; 200],
            },
            Series {
                name: "fitted model".into(),
                x: x.clone(),
                y: x.iter()
                    .map(|t| 9.3 * (t / 7000.0).powi(2) + 1e-3 * (t / 300.0).sin())
                    .collect(),
            },
        ];
        let p = d.join("lines.png");
        lines_with_span(
            &p,
            &s,
            "t",
            "dephasing (rad)",
            "Dephasing vs time",
            false,
            Some((6000.0, 7000.0, "masked".into())),
        )
        .unwrap();
        check_png(&p);
        let p = d.join("lines_log.png");
        let mut odd = s.clone();
        odd[0].y[50] = f64::NAN;
        odd[2].y[10] = f64::INFINITY;
        lines(
            &p,
            &odd,
            "t",
            "|dphi| (rad)",
            "log, with NaN and zeros",
            true,
        )
        .unwrap();
        check_png(&p);
        let empty = vec![Series {
            name: "none".into(),
            x: vec![],
            y: vec![],
        }];
        lines(&d.join("empty.png"), &empty, "x", "y", "empty", true).unwrap();
        lines(&d.join("noseries.png"), &[], "x", "y", "nothing", false).unwrap();
        let one = vec![Series {
            name: "pt".into(),
            x: vec![1.0],
            y: vec![1.0],
        }];
        lines(&d.join("one.png"), &one, "x", "y", "one point", false).unwrap();
        let bad = vec![Series {
            name: "bad".into(),
            x: vec![1.0, 2.0],
            y: vec![1.0],
        }];
        assert!(lines(&d.join("bad.png"), &bad, "x", "y", "t", false).is_err());
        assert!(lines(&d.join("no/such/l.png"), &s, "x", "y", "t", false).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn frontier_renders() {
        let d = dir("frontier");
        let m = |label: &str, family: &str, ms: f64, abs_dphi: f64, pareto: bool, lost: bool| {
            FrontierMark {
                label: label.into(),
                family: family.into(),
                ms,
                abs_dphi,
                pareto,
                lost,
            }
        };
        let marks = vec![
            m("rk4@isco", "rk4/slim4", 9.0, 113.0, true, false),
            m("j2-single+proj@isco", "j2", 190.0, 6e-8, true, false),
            m("j1-taylor7@isco", "j1", 146.0, 6.6e-3, false, false),
            m("j2k-d8+proj@isco", "j2k", 310.0, 4.3e-9, false, false),
            m("rk45@rtol 1e-12", "rk45", 170.0, 1.8e-4, false, false),
            m("nn-j2-res@orbit", "nn", 150.0, 2e-8, false, false),
            m("mystery@isco", "brand-new", 50.0, 1e-3, false, false),
            m("j2k-identity@isco", "j2k", 16.0, 2.5e3, false, true),
            m("1e-8", "dop853", 20.0, 1e-3, true, false),
            m("1e-10", "dop853", 45.0, 3e-6, true, false),
            m("1e-13", "dop853", 130.0, 4e-8, false, false),
            // skipped, never a panic
            m("nan", "j2", f64::NAN, 1.0, false, false),
            m("zero", "j2", 1.0, 0.0, true, false),
            m("neg", "j2", -1.0, 1.0, false, false),
        ];
        let p = d.join("frontier.png");
        frontier(&p, &marks, 4.17e-8, "frontier").unwrap();
        check_png(&p);
        let dec = png::Decoder::new(std::fs::File::open(&p).unwrap());
        let info = dec.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height), (FW, FH));
        // degenerate sets draw too
        frontier(&d.join("empty.png"), &[], f64::NAN, "empty").unwrap();
        frontier(&d.join("one.png"), &marks[..1], 0.0, "one").unwrap();
        frontier(&d.join("lost.png"), &marks[7..8], 1e-8, "lost only").unwrap();
        // bad paths are errors
        assert!(frontier(&d.join("no/such/f.png"), &marks, 0.0, "t").is_err());
        assert!(frontier(&d, &marks, 0.0, "t").is_err());
        assert_eq!(fmt_log_tick(1e-4), "1e-4");
        assert_eq!(fmt_log_tick(0.01), "0.01");
        assert_eq!(fmt_log_tick(100.0), "100");
        assert_eq!(fmt_log_tick(2e-9), "2e-9");
        assert_eq!(fmt_log_tick(1e5), "1e5");
        let _ = std::fs::remove_dir_all(&d);
    }
}
