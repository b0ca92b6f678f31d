//! The corner plot of a posterior (`sample`): each parameter's histogram on the diagonal,
//! each pair's smoothed 2-D histogram below it with its 1- and 2-sigma contours (numerics
//! in [`density`](super::density)).

use super::axes::{range, AxisFmt};
use super::canvas::{bad_input, draw_box, perr, register_font, write_png, Chart2d};
use super::density::{contour_segments, histogram, mass_levels, Density2d};
use crate::error::{Error, Result};
use crate::inference::stats::pp::quantile;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Image size (width, height) of a [`corner`] plot of `d` parameters.
pub fn corner_size(d: usize) -> (u32, u32) {
    let l = Layout::of(d);
    (
        l.left + d as u32 * l.cell + l.right,
        l.top + d as u32 * l.cell + l.bottom,
    )
}

/// The grid's geometry in pixels: the square cell of one panel, and the margins around
/// the grid (room for the tick labels, the axis titles and the title).
struct Layout {
    cell: u32,
    left: u32,
    right: u32,
    top: u32,
    bottom: u32,
}

impl Layout {
    fn of(d: usize) -> Layout {
        let cell = if d <= 3 {
            320
        } else {
            (1300 / d as u32).max(150)
        };
        Layout {
            cell,
            left: 95,
            right: 25,
            top: 50,
            bottom: 75,
        }
    }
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
    let d = names.len();
    if d == 0 {
        return Err(bad_input(path, "no parameters"));
    }
    if let Some(i) = samples.iter().position(|r| r.len() != d) {
        return Err(bad_input(
            path,
            format!("sample {i} has {} values for {d} names", samples[i].len()),
        ));
    }
    if let Some(t) = truths.filter(|t| t.len() != d) {
        return Err(bad_input(path, format!("{} truths for {d} names", t.len())));
    }
    if !samples.iter().any(|r| r.iter().all(|x| x.is_finite())) {
        return Err(bad_input(path, "no finite samples"));
    }
    write_png(path, |tmp| {
        Corner::new(names, samples, truths).draw(tmp, title)
    })
}

/// What every panel reads: the finite samples, each parameter's sorted values, range,
/// axis format and truth.
struct Corner<'a> {
    rows: Vec<&'a Vec<f64>>,
    sorted: Vec<Vec<f64>>,
    ranges: Vec<(f64, f64)>,
    fmts: Vec<AxisFmt>,
    truths: Vec<Option<f64>>,
    layout: Layout,
}

const INK: RGBColor = RGBColor(20, 20, 20);
const RED: RGBColor = RGBColor(230, 20, 20);
const BLUE: RGBColor = RGBColor(31, 119, 180);
const TICK_FONT: (&str, u32) = ("sans-serif", 15);
const DESC_FONT: (&str, u32) = ("sans-serif", 18);
/// A panel's margin inside its cell (px).
const M: u32 = 5;

type DrawErr<'b> = DrawingAreaErrorKind<<BitMapBackend<'b> as DrawingBackend>::ErrorType>;
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

impl<'a> Corner<'a> {
    fn new(names: &[String], samples: &'a [Vec<f64>], truths: Option<&[Option<f64>]>) -> Self {
        let d = names.len();
        let truths: Vec<Option<f64>> = (0..d)
            .map(|k| truths.and_then(|t| t[k]).filter(|v| v.is_finite()))
            .collect();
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
        let ranges: Vec<(f64, f64)> = (0..d)
            .map(|k| corner_range(&sorted[k], truths[k]))
            .collect();
        let fmts: Vec<AxisFmt> = (0..d)
            .map(|k| AxisFmt::new(&names[k], ranges[k].0, ranges[k].1))
            .collect();
        Corner {
            rows,
            sorted,
            ranges,
            fmts,
            truths,
            layout: Layout::of(d),
        }
    }

    fn draw(&self, tmp: &Path, title: &str) -> Result<()> {
        let e = perr(tmp);
        let d = self.ranges.len();
        let Layout {
            cell,
            left,
            top,
            bottom,
            ..
        } = self.layout;
        register_font()?;
        let root = BitMapBackend::new(tmp, corner_size(d)).into_drawing_area();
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
                // the panels on the edges carry the tick labels and axis titles
                let (ax, aw) = if show_y {
                    (x0 - left, cell + left)
                } else {
                    (x0, cell)
                };
                let ah = if show_x { cell + bottom } else { cell };
                let area = root.clone().shrink((ax, y0), (aw, ah));
                let mut b = ChartBuilder::on(&area);
                b.margin(M);
                if show_x {
                    b.x_label_area_size(bottom);
                }
                if show_y {
                    b.y_label_area_size(left);
                }
                if i == j {
                    self.diagonal(b, &area, j, x0 - ax, show_x, &e)?;
                } else {
                    self.pair(b, (i, j), show_x, show_y, &e)?;
                }
            }
        }
        root.present().map_err(&e)?;
        Ok(())
    }

    /// Parameter `j`'s histogram with its truth, its 5/50/95% quantiles and its title
    /// (`dx`: the panel's offset in `area`, where the title starts).
    fn diagonal<'b>(
        &self,
        mut b: ChartBuilder<'_, 'b, BitMapBackend<'b>>,
        area: &Area<'b>,
        j: usize,
        dx: u32,
        show_x: bool,
        e: &impl Fn(DrawErr<'b>) -> Error,
    ) -> Result<()> {
        let (xlo, xhi) = self.ranges[j];
        let fx = &self.fmts[j];
        let xf = |v: &f64| fx.tick(*v);
        let nb = 35;
        let bw = (xhi - xlo) / nb as f64;
        let counts = histogram(&self.sorted[j], xlo, xhi, nb);
        let cmax = counts.iter().cloned().fold(0.0, f64::max).max(1.0);
        let top = 1.25 * cmax;
        let mut chart = b.build_cartesian_2d(xlo..xhi, 0.0..top).map_err(e)?;
        let mut mesh = chart.configure_mesh();
        mesh.disable_mesh()
            .disable_y_axis()
            .x_labels(4)
            .x_label_formatter(&xf)
            .label_style(TICK_FONT)
            .axis_desc_style(DESC_FONT);
        if show_x {
            mesh.x_desc(fx.label.clone());
        } else {
            mesh.disable_x_axis();
        }
        mesh.draw().map_err(e)?;
        let mut steps = vec![(xlo, 0.0)];
        for (k, &c) in counts.iter().enumerate() {
            steps.push((xlo + k as f64 * bw, c));
            steps.push((xlo + (k + 1) as f64 * bw, c));
        }
        steps.push((xhi, 0.0));
        chart
            .draw_series(LineSeries::new(steps, INK.stroke_width(2)))
            .map_err(e)?;
        if let Some(t) = self.truths[j].filter(|t| (xlo..=xhi).contains(t)) {
            chart
                .draw_series(LineSeries::new(
                    vec![(t, 0.0), (t, top)],
                    RED.stroke_width(2),
                ))
                .map_err(e)?;
        }
        let q: Vec<f64> = [0.05, 0.5, 0.95]
            .iter()
            .map(|&q| quantile(&self.sorted[j], q))
            .collect();
        for (k, &v) in q.iter().enumerate() {
            if !(xlo..=xhi).contains(&v) {
                continue;
            }
            let pts = vec![(v, 0.0), (v, top)];
            if k == 1 {
                chart
                    .draw_series(LineSeries::new(pts, BLUE.stroke_width(1)))
                    .map_err(e)?;
            } else {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, BLUE.stroke_width(2)))
                    .map_err(e)?;
            }
        }
        let t = format!(
            "{} = {} +{} -{}",
            fx.label,
            fx.value(q[1]),
            fx.delta(q[2] - q[1]),
            fx.delta(q[1] - q[0]),
        );
        // the title's size: 15 px where it fits the panel, smaller (down to 9) where a long
        // label and offset would overflow it (DejaVu Sans averages ~0.5 em per character in these titles: measured on the kappa title, which fills its panel at 15 px)
        let avail = area.dim_in_pixel().0.saturating_sub(dx + 2 * M + 6) as f64;
        let size = (avail / (0.5 * t.chars().count().max(1) as f64)).clamp(9.0, 15.0);
        area.draw(&Text::new(
            t,
            ((dx + M + 6) as i32, (M + 6) as i32),
            ("sans-serif", size).into_font(),
        ))
        .map_err(e)?;
        draw_box(&mut chart, (xlo, xhi), (0.0, top), e)
    }

    /// The pair `(i, j)`: x is parameter `j`, y is parameter `i`; the samples outside the
    /// 2-sigma contour as points, the shading inside it, both contours and the truths.
    fn pair<'b>(
        &self,
        mut b: ChartBuilder<'_, 'b, BitMapBackend<'b>>,
        (i, j): (usize, usize),
        show_x: bool,
        show_y: bool,
        e: &impl Fn(DrawErr<'b>) -> Error,
    ) -> Result<()> {
        let ((xlo, xhi), (ylo, yhi)) = (self.ranges[j], self.ranges[i]);
        let (fx, fy) = (&self.fmts[j], &self.fmts[i]);
        let xf = |v: &f64| fx.tick(*v);
        let yf = |v: &f64| fy.tick(*v);
        let den = Density2d::new(
            self.rows.iter().map(|r| (r[j], r[i])),
            (xlo, xhi),
            (ylo, yhi),
            40,
            1.0,
        );
        let lv = mass_levels(&den.g, &[0.393, 0.865]);
        let mut chart = b.build_cartesian_2d(xlo..xhi, ylo..yhi).map_err(e)?;
        let mut mesh = chart.configure_mesh();
        mesh.disable_mesh()
            .x_labels(4)
            .y_labels(4)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style(TICK_FONT)
            .axis_desc_style(DESC_FONT);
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
        mesh.draw().map_err(e)?;
        // the samples outside the 2-sigma contour as points
        chart
            .draw_series(
                self.rows
                    .iter()
                    .filter(|r| den.at(r[j], r[i]) < lv[1])
                    .filter(|r| (xlo..=xhi).contains(&r[j]) && (ylo..=yhi).contains(&r[i]))
                    .map(|r| Circle::new((r[j], r[i]), 1, INK.mix(0.6).filled())),
            )
            .map_err(e)?;
        draw_shading(&mut chart, &den, lv[1], e)?;
        for &l in &lv {
            if l.is_nan() || l <= 0.0 {
                continue;
            }
            let segs = contour_segments(&den.g, &den.xs, &den.ys, l);
            chart
                .draw_series(segs.into_iter().map(|s| {
                    PathElement::new(
                        s.iter()
                            .map(|p| (p.0.clamp(xlo, xhi), p.1.clamp(ylo, yhi)))
                            .collect::<Vec<_>>(),
                        INK.stroke_width(2),
                    )
                }))
                .map_err(e)?;
        }
        let (tx, ty) = (self.truths[j], self.truths[i]);
        if let Some(t) = tx.filter(|t| (xlo..=xhi).contains(t)) {
            chart
                .draw_series(LineSeries::new(
                    vec![(t, ylo), (t, yhi)],
                    RED.stroke_width(2),
                ))
                .map_err(e)?;
        }
        if let Some(t) = ty.filter(|t| (ylo..=yhi).contains(t)) {
            chart
                .draw_series(LineSeries::new(
                    vec![(xlo, t), (xhi, t)],
                    RED.stroke_width(2),
                ))
                .map_err(e)?;
        }
        if let (Some(a), Some(b)) = (tx, ty) {
            if (xlo..=xhi).contains(&a) && (ylo..=yhi).contains(&b) {
                chart
                    .draw_series(std::iter::once(Circle::new((a, b), 5, RED.filled())))
                    .map_err(e)?;
            }
        }
        draw_box(&mut chart, (xlo, xhi), (ylo, yhi), e)
    }
}

/// The cells of the box at or above `level` (the 2-sigma contour's), white to blue with
/// density (from 15% to 75% of the way, relative to the peak).
fn draw_shading<'b>(
    chart: &mut Chart2d<'_, BitMapBackend<'b>>,
    den: &Density2d,
    level: f64,
    e: &impl Fn(DrawErr<'b>) -> Error,
) -> Result<()> {
    let (nb, gmax) = (den.nb, den.max());
    let (xlo, ylo, bx, by) = (den.x0, den.y0, den.bx, den.by);
    let mut cells = vec![];
    for (ky, row) in den.g.iter().enumerate().take(nb + 1).skip(1) {
        for (kx, &v) in row.iter().enumerate().take(nb + 1).skip(1) {
            if v < level {
                continue;
            }
            let u = ((v - level) / (gmax - level).max(1e-300)).clamp(0.0, 1.0);
            let u = 0.15 + 0.6 * u;
            let mix = |a: u8, b: u8| (a as f64 + u * (b as f64 - a as f64)) as u8;
            let c = RGBColor(mix(255, BLUE.0), mix(255, BLUE.1), mix(255, BLUE.2));
            let (cx, cy) = (xlo + (kx - 1) as f64 * bx, ylo + (ky - 1) as f64 * by);
            cells.push(Rectangle::new([(cx, cy), (cx + bx, cy + by)], c.filled()));
        }
    }
    chart.draw_series(cells).map_err(e)?;
    Ok(())
}
