//! The landscape figure (`fit`, `landscape`, `run`): a heatmap of the RMS residual over
//! (kappa, p) on a log10 colour scale, with the injection, the starts and the fitted minimum
//! marked.

use super::axes::{edges, fmt_tick, range};
use super::canvas::{bad_input, perr, register_font, viridis, write_png, H, W};
use crate::error::{Error, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// Kind of a marked point on a heatmap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkStyle {
    Injection,
    Start,
    Minimum,
}

impl MarkStyle {
    /// Drawn (and listed in the legend) in this order.
    const ALL: [MarkStyle; 3] = [MarkStyle::Injection, MarkStyle::Start, MarkStyle::Minimum];

    fn color(self) -> RGBColor {
        match self {
            MarkStyle::Injection => RGBColor(230, 20, 20),
            MarkStyle::Start => WHITE,
            MarkStyle::Minimum => RGBColor(255, 0, 200),
        }
    }
}

/// A labelled point on a heatmap.
#[derive(Clone, Debug)]
pub struct Mark {
    pub x: f64,
    pub y: f64,
    pub label: String,
    pub style: MarkStyle,
}

/// A heatmap of `values[iy][ix]` at cell centres `(xs[ix], ys[iy])` (both strictly
/// increasing), its axis titles, the colour bar's title `bar_label`, a log x axis (`log_x`,
/// needs xs > 0) and the marks.
#[derive(Clone, Copy, Debug)]
pub struct LandscapePlot<'a> {
    pub xs: &'a [f64],
    pub ys: &'a [f64],
    pub values: &'a [Vec<f64>],
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub title: &'a str,
    pub bar_label: &'a str,
    pub log_x: bool,
    pub marks: &'a [Mark],
}

/// Draws `plot` to `path` on a log10 colour scale (viridis, colour bar in decades), with the
/// marks and a legend (one entry per kind). Non-positive or non-finite cells are drawn
/// grey; marks outside the axes are not drawn. Empty, ragged or non-increasing axes are an
/// error, as is a log x axis with a non-positive x.
pub fn landscape(path: &Path, plot: &LandscapePlot<'_>) -> Result<()> {
    let LandscapePlot { xs, ys, values, .. } = *plot;
    if xs.is_empty() || ys.is_empty() {
        return Err(bad_input(path, "empty axes"));
    }
    if values.len() != ys.len() || values.iter().any(|r| r.len() != xs.len()) {
        return Err(bad_input(
            path,
            format!(
                "values must be ys.len() = {} rows of xs.len() = {}",
                ys.len(),
                xs.len()
            ),
        ));
    }
    if xs.iter().chain(ys).any(|v| !v.is_finite())
        || xs.windows(2).any(|w| w[1] <= w[0])
        || ys.windows(2).any(|w| w[1] <= w[0])
    {
        return Err(bad_input(
            path,
            "axes must be finite and strictly increasing",
        ));
    }
    if plot.log_x && xs[0] <= 0.0 {
        return Err(bad_input(path, "log x axis needs positive xs"));
    }
    write_png(path, |tmp| draw_landscape(tmp, plot))
}

/// log10 of the positive finite values (NaN elsewhere) and the colour scale's ends: their
/// range, unpadded.
fn log_values(values: &[Vec<f64>]) -> (Vec<Vec<f64>>, f64, f64) {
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
    (logs, lmin, lmax)
}

fn draw_landscape(tmp: &Path, plot: &LandscapePlot<'_>) -> Result<()> {
    let LandscapePlot {
        xs,
        ys,
        values,
        x_label,
        y_label,
        title,
        bar_label,
        log_x,
        marks,
    } = *plot;
    let e = perr(tmp);
    let (logs, lmin, lmax) = log_values(values);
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
    // the marks in axis coordinates, those inside the axes
    let inside: Vec<Mark> = marks
        .iter()
        .filter(|m| m.x.is_finite() && m.y.is_finite() && (!log_x || m.x > 0.0))
        .map(|m| Mark {
            x: tx(m.x),
            ..m.clone()
        })
        .filter(|m| (x0..=x1).contains(&m.x) && (y0..=y1).contains(&m.y))
        .collect();
    draw_marks(&mut chart, &inside, &e)?;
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
    draw_colour_bar(&bar, bar_label, (lmin, lmax), &e)?;
    root.present().map_err(&e)?;
    Ok(())
}

type HeatChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type DrawErr<'b> = DrawingAreaErrorKind<<BitMapBackend<'b> as DrawingBackend>::ErrorType>;

/// The marks (in axis coordinates), kind by kind, each with a black centre dot; the first
/// of a kind carries its legend entry (`label (xN)` when there are N).
fn draw_marks<'b>(
    chart: &mut HeatChart<'_, 'b>,
    marks: &[Mark],
    e: &impl Fn(DrawErr<'b>) -> Error,
) -> Result<()> {
    for kind in MarkStyle::ALL {
        let pts: Vec<&Mark> = marks.iter().filter(|m| m.style == kind).collect();
        for (i, m) in pts.iter().enumerate() {
            let c = kind.color();
            let p = (m.x, m.y);
            let drawn = match kind {
                MarkStyle::Injection => chart
                    .draw_series(std::iter::once(Cross::new(p, 10, c.stroke_width(4))))
                    .map_err(e)?,
                MarkStyle::Start => chart
                    .draw_series(std::iter::once(Circle::new(p, 8, c.stroke_width(3))))
                    .map_err(e)?,
                MarkStyle::Minimum => chart
                    .draw_series(std::iter::once(TriangleMarker::new(p, 10, c.filled())))
                    .map_err(e)?,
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
                .map_err(e)?;
        }
    }
    Ok(())
}

/// The colour bar over log10 values `lmin .. lmax`, labelled in decades (128 steps).
fn draw_colour_bar<'b>(
    bar: &DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    bar_label: &str,
    (lmin, lmax): (f64, f64),
    e: &impl Fn(DrawErr<'b>) -> Error,
) -> Result<()> {
    let mut cb = ChartBuilder::on(bar)
        .margin_top(20)
        .margin_bottom(75)
        .margin_right(10)
        .y_label_area_size(70)
        .set_label_area_size(LabelAreaPosition::Top, 20)
        .caption(bar_label, ("sans-serif", 18))
        .build_cartesian_2d(0.0..1.0, lmin..lmax)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_formatter(&|v| format!("{:.1e}", 10f64.powf(*v)))
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(e)?;
    let nb = 128;
    cb.draw_series((0..nb).map(|k| {
        let a = lmin + (lmax - lmin) * k as f64 / nb as f64;
        let b = lmin + (lmax - lmin) * (k + 1) as f64 / nb as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis((k as f64 + 0.5) / nb as f64).filled(),
        )
    }))
    .map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::plot::test_util::{check_png, dir};

    fn grid() -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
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
    fn landscape_renders() {
        let d = dir("heat");
        let (xs, ys, v) = grid();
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
        let plot = LandscapePlot {
            xs: &xs,
            ys: &ys,
            values: &v,
            x_label: "kappa",
            y_label: "p",
            title: "RMS residual (rad)",
            bar_label: "RMS [rad]",
            log_x: true,
            marks: &marks,
        };
        landscape(&p, &plot).unwrap();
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
        let mut w = v.clone();
        w[3][4] = f64::NAN;
        w[5][5] = 0.0;
        w[6][6] = -1.0;
        let odd = LandscapePlot {
            values: &w,
            title: "odd",
            log_x: false,
            marks: &[],
            ..plot
        };
        landscape(&d.join("heat_odd.png"), &odd).unwrap();
        let flat = vec![vec![2.0; xs.len()]; ys.len()];
        let flat = LandscapePlot {
            values: &flat,
            title: "flat",
            ..plot
        };
        landscape(&d.join("heat_flat.png"), &flat).unwrap();
        let nan = vec![vec![f64::NAN; xs.len()]; ys.len()];
        let nan = LandscapePlot {
            values: &nan,
            title: "nan",
            ..odd
        };
        landscape(&d.join("heat_nan.png"), &nan).unwrap();
        let one = [vec![3.0]];
        let one = LandscapePlot {
            xs: &[1.0],
            ys: &[2.0],
            values: &one,
            title: "one",
            marks: &[],
            ..plot
        };
        landscape(&d.join("heat_one.png"), &one).unwrap();
        // Bad input and bad paths are errors, not panics.
        let ragged = LandscapePlot {
            ys: &ys[..3],
            ..odd
        };
        assert!(landscape(&d.join("bad.png"), &ragged).is_err());
        let descending: Vec<f64> = ys.iter().rev().copied().collect();
        let descending = LandscapePlot {
            ys: &descending,
            ..odd
        };
        assert!(landscape(&d.join("bad.png"), &descending).is_err());
        let neg_x: Vec<f64> = xs.iter().map(|x| x - 1e-6).collect();
        let neg_x = LandscapePlot { xs: &neg_x, ..plot };
        assert!(landscape(&d.join("bad.png"), &neg_x).is_err());
        assert!(landscape(&d.join("no/such/dir/h.png"), &odd).is_err());
        assert!(landscape(&d, &odd).is_err());
        assert!(!d.join("bad.png").exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
