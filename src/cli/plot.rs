//! Figures (plotters, PNG). Each figure is rendered to a temporary `.png` beside the target
//! and renamed into place, so a failure never leaves a partial file. Non-finite or
//! non-positive (on log axes) values are skipped, never a panic.

use crate::error::{Error, Result};
use plotters::prelude::*;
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
        draw_lines(tmp, series, x_label, y_label, title, log_y, span)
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
    x_label: &str,
    y_label: &str,
    title: &str,
    log_y: bool,
    span: Option<(f64, f64, String)>,
) -> Result<()> {
    let e = perr(tmp);
    let segs: Vec<Vec<Vec<(f64, f64)>>> = series.iter().map(|s| segments(s, log_y)).collect();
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
            if !series.is_empty() || span.is_some() {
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
}
