//! Line plots: named series with a legend, optional shaded bands under them and a shaded x
//! span. Every line figure is one: the dephasing and residual plots (`fit`, `run`), the
//! likelihood residuals and the free rate (`fit`), the PP plot (`campaign merge`) and the
//! forecast's minimum detectable kappa (`forecast`).

use super::axes::{fmt_tick, range, snap};
use super::canvas::{bad_input, perr, register_font, write_png, H, PALETTE, W};
use crate::error::Result;
use plotters::prelude::*;
use std::path::Path;

/// A named line of a [`LinePlot`].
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

/// A shaded x span `x0 .. x1` with its legend text (clipped to the axes; not drawn when an
/// end is not finite).
#[derive(Clone, Debug)]
pub struct Span {
    pub x0: f64,
    pub x1: f64,
    pub label: String,
}

/// A line plot: the series (in the colours of the palette, in order: tab10), bands
/// drawn under them (each in the colour of the series of the same index), an optional span,
/// the axis titles, a log y axis (`log_y`, which skips non-positive values), where the
/// legend goes, and a counted x axis (`integer_x`: stages, iterations).
#[derive(Clone, Debug, Default)]
pub struct LinePlot<'a> {
    pub series: &'a [Series],
    pub bands: &'a [Band],
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub title: &'a str,
    pub log_y: bool,
    pub span: Option<Span>,
    pub legend: Legend,
    /// The x values count something: ticks at whole numbers only, the range padded by half
    /// a unit each side so that the first and last points are not on the frame, and every
    /// point marked.
    pub integer_x: bool,
}

/// The corner of the axes the legend is drawn in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Legend {
    #[default]
    UpperLeft,
    UpperRight,
    LowerLeft,
    LowerRight,
}

impl Legend {
    fn position(self) -> SeriesLabelPosition {
        match self {
            Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
            Legend::UpperRight => SeriesLabelPosition::UpperRight,
            Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
            Legend::LowerRight => SeriesLabelPosition::LowerRight,
        }
    }
}

/// Line plot of named series with a legend; `log_y` skips non-positive values (a
/// [`LinePlot`] with no bands and no span).
pub fn lines(
    path: &Path,
    series: &[Series],
    x_label: &str,
    y_label: &str,
    title: &str,
    log_y: bool,
) -> Result<()> {
    line_plot(
        path,
        &LinePlot {
            series,
            x_label,
            y_label,
            title,
            log_y,
            ..LinePlot::default()
        },
    )
}

/// Draws `plot` to `path`. A series or band whose columns differ in length is an error;
/// non-finite points (and non-positive ones on a log axis) are skipped, a series with
/// nothing left is listed as such in the legend.
pub fn line_plot(path: &Path, plot: &LinePlot<'_>) -> Result<()> {
    if let Some(b) = plot
        .bands
        .iter()
        .find(|b| b.x.len() != b.lo.len() || b.x.len() != b.hi.len())
    {
        return Err(bad_input(
            path,
            format!(
                "band `{}` has {} x but {} / {} bounds",
                b.name,
                b.x.len(),
                b.lo.len(),
                b.hi.len()
            ),
        ));
    }
    if let Some(s) = plot.series.iter().find(|s| s.x.len() != s.y.len()) {
        return Err(bad_input(
            path,
            format!(
                "series `{}` has {} x but {} y",
                s.name,
                s.x.len(),
                s.y.len()
            ),
        ));
    }
    write_png(path, |tmp| draw_lines(tmp, plot))
}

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

/// A band's drawable points as a polygon: `hi` forward, then `lo` back (a point is kept
/// where both bounds are drawable).
fn band_polygon(b: &Band, log_y: bool) -> Vec<(f64, f64)> {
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
}

fn draw_lines(tmp: &Path, plot: &LinePlot<'_>) -> Result<()> {
    let LinePlot {
        series,
        bands,
        x_label,
        y_label,
        title,
        log_y,
        ..
    } = *plot;
    let e = perr(tmp);
    let mut segs: Vec<Vec<Vec<(f64, f64)>>> = series.iter().map(|s| segments(s, log_y)).collect();
    let polys: Vec<Vec<(f64, f64)>> = bands.iter().map(|b| band_polygon(b, log_y)).collect();
    // the ranges cover the bands too
    segs.push(polys.clone());
    let all = || segs.iter().flatten().flatten();
    let (x0, x1) = if plot.integer_x {
        let lo = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let hi = all().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() && hi.is_finite() {
            (lo.floor() - 0.5, hi.ceil() + 0.5)
        } else {
            (0.5, 1.5)
        }
    } else {
        range(all().map(|p| p.0), false)
    };
    // whole-number ticks: at most ~10 labels, every k-th count
    let n_x_labels = if plot.integer_x {
        let count = (x1 - x0).round().max(1.0) as usize;
        let step = count.div_ceil(10).max(1);
        count.div_ceil(step) + 1
    } else {
        10
    };
    let integer_x = plot.integer_x;
    let (y0, y1) = range(all().map(|p| p.1), log_y);
    let (y0, y1) = if log_y {
        (y0 / 1.5, y1 * 1.5)
    } else {
        (y0, y1)
    };
    let span = plot
        .span
        .as_ref()
        .filter(|s| s.x0.is_finite() && s.x1.is_finite());
    register_font()?;
    let root = BitMapBackend::new(tmp, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    macro_rules! body {
        ($chart:ident, $ylo:expr, $yhi:expr) => {{
            $chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .x_labels(n_x_labels)
                .x_label_formatter(&|v| {
                    if integer_x {
                        // a count: whole numbers only (plotters may place ticks between)
                        if (v - v.round()).abs() < 1e-9 {
                            format!("{}", v.round() as i64)
                        } else {
                            String::new()
                        }
                    } else {
                        fmt_tick(snap(*v, x1 - x0))
                    }
                })
                .y_label_formatter(&|v| fmt_tick(snap(*v, $yhi - $ylo)))
                .label_style(("sans-serif", 18))
                .axis_desc_style(("sans-serif", 22))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(&e)?;
            if let Some(Span {
                x0: a,
                x1: b,
                label,
            }) = span
            {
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
                    if integer_x {
                        $chart
                            .draw_series(seg.iter().map(|&p| Circle::new(p, 4, c.filled())))
                            .map_err(&e)?;
                    } else if seg.len() == 1 {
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
                    .position(plot.legend.position())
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
    use crate::cli::plot::test_util::{check_png, dir};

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
        let plot = LinePlot {
            series: &s,
            x_label: "t",
            y_label: "dephasing (rad)",
            title: "Dephasing vs time",
            span: Some(Span {
                x0: 6000.0,
                x1: 7000.0,
                label: "masked".into(),
            }),
            ..LinePlot::default()
        };
        line_plot(&p, &plot).unwrap();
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
        // bands under the lines, on a log axis; a ragged band is an error
        let band = Band {
            name: "band".into(),
            x: x.clone(),
            lo: s[0].y.iter().map(|y| 0.9 * y).collect(),
            hi: s[0].y.iter().map(|y| 1.1 * y).collect(),
        };
        let p = d.join("bands.png");
        let bands = [band.clone()];
        let banded = LinePlot {
            bands: &bands,
            log_y: true,
            ..plot.clone()
        };
        line_plot(&p, &banded).unwrap();
        check_png(&p);
        let ragged = [Band {
            lo: vec![1.0],
            ..band
        }];
        let ragged = LinePlot {
            bands: &ragged,
            ..plot.clone()
        };
        assert!(line_plot(&d.join("bad.png"), &ragged).is_err());
        assert!(!d.join("bad.png").exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
