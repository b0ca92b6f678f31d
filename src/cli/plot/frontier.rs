//! The accuracy–cost frontier figure (`bench --frontier --png`): log–log axes, x the wall
//! time per inspiral (ms), y `|dphi|` (rad). The arm families (their order, legend text and
//! which family is the connected DOP853 line) come from the bench registry
//! ([`BENCH_FAMILIES`]); this file only gives each family a marker, in the registry's order.

use super::axes::{fmt_log_tick, range};
use super::canvas::{perr, register_font, write_png};
use crate::bench::registry::{bench_family_named, BenchFamily, BENCH_FAMILIES};
use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One point of [`frontier`].
#[derive(Clone, Debug)]
pub struct FrontierMark {
    /// Text beside the point where it is labelled (the DOP853 line's tolerances, the arms
    /// on the front).
    pub label: String,
    /// The name of the arm's [`BenchFamily`] (a frontier point's `family`): markers by
    /// family, the line family's points as the connected line (in the given order); a name
    /// the registry does not know is drawn as its catch-all `other`.
    pub family: String,
    /// Cost: wall time per whole inspiral (ms).
    pub ms: f64,
    /// `|dphi|` at the span end (rad).
    pub abs_dphi: f64,
    pub pareto: bool,
    /// Track lost: drawn hollow and grey, never on the front.
    pub lost: bool,
}

impl FrontierMark {
    fn family(&self) -> &'static BenchFamily {
        bench_family_named(&self.family)
    }

    /// Drawable on log–log axes: both figures finite and positive.
    fn drawable(&self) -> bool {
        self.ms.is_finite() && self.ms > 0.0 && self.abs_dphi.is_finite() && self.abs_dphi > 0.0
    }

    fn at(&self) -> (f64, f64) {
        (self.ms, self.abs_dphi)
    }
}

/// The frontier figure: its points, the truth's own error `floor` (a dashed line; 0 or
/// non-finite: none) and the title.
#[derive(Clone, Copy, Debug)]
pub struct FrontierPlot<'a> {
    pub marks: &'a [FrontierMark],
    pub floor: f64,
    pub title: &'a str,
}

/// Size of the frontier figure (more room than the others: many labelled points).
const FW: u32 = 1300;
const FH: u32 = 900;

/// A polygon marker: colour and vertices (pixel offsets about the point).
type Marker = (RGBColor, Vec<(i32, i32)>);

/// A regular `n`-gon of radius `r` (px), its first vertex at angle `phase`.
fn ngon(n: usize, r: f64, phase: f64) -> Vec<(i32, i32)> {
    (0..n)
        .map(|k| {
            let a = phase + 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
        })
        .collect()
}

/// An `x`: a plus of arm half-length 8 px and half-width 2 px, rotated by 45 degrees.
fn cross() -> Vec<(i32, i32)> {
    let (a, b) = (8, 2);
    let plus = [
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
    ];
    let c = std::f64::consts::FRAC_1_SQRT_2;
    plus.into_iter()
        .map(|(u, v)| {
            let (u, v) = (u as f64, v as f64);
            ((c * (u - v)).round() as i32, (c * (u + v)).round() as i32)
        })
        .collect()
}

/// The marker of the `k`-th marker family in the registry's order (a disc, a square, a
/// triangle, an x, a diamond, a star, a pentagon; then again from the first).
fn marker(k: usize) -> Marker {
    use std::f64::consts::FRAC_PI_2;
    match k % 7 {
        6 => (RGBColor(140, 86, 75), ngon(5, 7.5, -FRAC_PI_2)),
        0 => (RGBColor(31, 119, 180), ngon(20, 6.5, 0.0)),
        1 => (
            RGBColor(255, 127, 14),
            vec![(-6, -6), (6, -6), (6, 6), (-6, 6)],
        ),
        2 => (RGBColor(44, 160, 44), ngon(3, 8.0, -FRAC_PI_2)),
        3 => (RGBColor(214, 39, 40), cross()),
        4 => (RGBColor(148, 103, 189), ngon(4, 8.0, 0.0)),
        _ => (
            RGBColor(227, 119, 194),
            ngon(10, 8.0, -FRAC_PI_2)
                .into_iter()
                .enumerate()
                .map(|(k, (u, v))| if k % 2 == 1 { (u / 2, v / 2) } else { (u, v) })
                .collect(),
        ),
    }
}

/// The marker families (the registry's, less its line), each with its marker; the last,
/// the registry's catch-all, a grey hexagon.
fn marker_families() -> Vec<(&'static BenchFamily, Marker)> {
    let (other, named) = BENCH_FAMILIES
        .split_last()
        .expect("the registry has families");
    let mut out: Vec<(&'static BenchFamily, Marker)> = named
        .iter()
        .filter(|f| !f.line)
        .enumerate()
        .map(|(k, f)| (f, marker(k)))
        .collect();
    out.push((other, (RGBColor(110, 110, 110), ngon(6, 6.5, 0.0))));
    out
}

/// The accuracy–cost frontier on log–log axes. Arms are markers coloured and shaped by
/// family (a black ring on the Pareto front), the line family's (DOP853's) points one
/// connected line labelled by their tolerances, the front a step line, the truth's own
/// error a dashed line, the legend beside the axes. Every point is labelled where its label
/// finds a free place (the DOP853 tolerances first, then the front, the lost points, the
/// other arms from the most accurate). Non-finite or non-positive points are skipped.
pub fn frontier(path: &Path, plot: &FrontierPlot<'_>) -> Result<()> {
    write_png(path, |tmp| draw_frontier(tmp, plot))
}

/// A legend entry of [`frontier`], drawn in the side panel.
enum Glyph {
    Dashed(RGBColor),
    Line(RGBAColor, u32),
    LineDot(RGBColor),
    Poly(RGBColor, Vec<(i32, i32)>),
    Ring(RGBColor),
}

type LogChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<LogCoord<f64>, LogCoord<f64>>>;
type DrawErr<'b> = DrawingAreaErrorKind<<BitMapBackend<'b> as DrawingBackend>::ErrorType>;
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

const GREY: RGBColor = RGBColor(120, 120, 120);

fn draw_frontier(tmp: &Path, plot: &FrontierPlot<'_>) -> Result<()> {
    let e = perr(tmp);
    let pts: Vec<&FrontierMark> = plot.marks.iter().filter(|m| m.drawable()).collect();
    let floor = (plot.floor.is_finite() && plot.floor > 0.0).then_some(plot.floor);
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
        .titled(plot.title, ("sans-serif", 26))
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
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0, f), (x1, f)],
                10,
                6,
                GREY.stroke_width(2),
            ))
            .map_err(&e)?;
        legend.push((
            Glyph::Dashed(GREY),
            format!("truth's own error, {f:.1e} rad"),
        ));
    }
    draw_points(&mut chart, &pts, &mut legend, &e)?;
    let texts = place_labels(&chart, &main, &pts, &e)?;
    chart
        .draw_series(texts.iter().map(|(p, off, text, c)| {
            EmptyElement::at(*p) + Text::new(text.clone(), *off, label_font().color(c))
        }))
        .map_err(&e)?;
    draw_legend(&side, &legend, &e)?;
    root.present().map_err(&e)?;
    Ok(())
}

fn label_font() -> TextStyle<'static> {
    TextStyle::from(("sans-serif", 14).into_font())
}

/// The front's step line, the line family, the markers by family, the lost points and the
/// front's rings, in that order (later on top), each adding its legend entry.
fn draw_points<'b>(
    chart: &mut LogChart<'_, 'b>,
    pts: &[&FrontierMark],
    legend: &mut Vec<(Glyph, String)>,
    e: &impl Fn(DrawErr<'b>) -> Error,
) -> Result<()> {
    // the front: a step line through its points, cheapest first
    let mut front: Vec<(f64, f64)> = pts
        .iter()
        .filter(|m| m.pareto && !m.lost)
        .map(|m| m.at())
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
            .map_err(e)?;
        legend.push((Glyph::Line(c, 4), "Pareto front (points ringed)".into()));
    }
    // the line family, its points in the given order
    for fam in BENCH_FAMILIES.iter().filter(|f| f.line) {
        let line: Vec<&FrontierMark> = pts
            .iter()
            .copied()
            .filter(|m| m.family().name == fam.name)
            .collect();
        if line.is_empty() {
            continue;
        }
        let c = RGBColor(0, 0, 0);
        chart
            .draw_series(LineSeries::new(
                line.iter().map(|m| m.at()),
                c.stroke_width(2),
            ))
            .map_err(e)?;
        chart
            .draw_series(line.iter().map(|m| Circle::new(m.at(), 4, c.filled())))
            .map_err(e)?;
        legend.push((Glyph::LineDot(c), fam.legend.to_string()));
    }
    // the arms by family
    for (fam, (c, poly)) in marker_families() {
        let of: Vec<&FrontierMark> = pts
            .iter()
            .copied()
            .filter(|m| !m.lost && m.family().name == fam.name)
            .collect();
        if of.is_empty() {
            continue;
        }
        chart
            .draw_series(
                of.iter()
                    .map(|m| EmptyElement::at(m.at()) + Polygon::new(poly.clone(), c.filled())),
            )
            .map_err(e)?;
        legend.push((Glyph::Poly(c, poly), fam.legend.to_string()));
    }
    if pts.iter().any(|m| m.lost) {
        chart
            .draw_series(
                pts.iter()
                    .filter(|m| m.lost)
                    .map(|m| Circle::new(m.at(), 7, GREY.stroke_width(2))),
            )
            .map_err(e)?;
        legend.push((Glyph::Ring(GREY), "track lost (not a result)".into()));
    }
    // ring the front
    chart
        .draw_series(
            pts.iter()
                .filter(|m| m.pareto && !m.lost)
                .map(|m| Circle::new(m.at(), 11, BLACK.stroke_width(2))),
        )
        .map_err(e)?;
    Ok(())
}

/// A placed label: (point, pixel offset, text, colour).
type Placed = ((f64, f64), (i32, i32), String, RGBColor);

/// Labels, placed greedily without overlap (a label that finds no free place beside its
/// point, inside the plotting area, is left out): the line family's tolerances, the front,
/// the lost points, then the other arms from the most accurate.
fn place_labels<'b>(
    chart: &LogChart<'_, 'b>,
    main: &Area<'b>,
    pts: &[&FrontierMark],
    e: &impl Fn(DrawErr<'b>) -> Error,
) -> Result<Vec<Placed>> {
    let font = label_font();
    let (prx, pry) = chart.plotting_area().get_pixel_range();
    let mut taken: Vec<[i32; 4]> = pts
        .iter()
        .map(|m| {
            let (x, y) = chart.backend_coord(&m.at());
            [x - 8, y - 8, x + 8, y + 8]
        })
        .collect();
    let overlaps =
        |a: &[i32; 4], b: &[i32; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
    let rank = |m: &FrontierMark| {
        if m.family().line {
            0
        } else if m.pareto && !m.lost {
            1
        } else if m.lost {
            2
        } else {
            3
        }
    };
    let mut order: Vec<&FrontierMark> = pts.to_vec();
    order.sort_by(|a, b| {
        rank(a)
            .cmp(&rank(b))
            .then(a.abs_dphi.total_cmp(&b.abs_dphi))
    });
    let mut texts: Vec<Placed> = Vec::new();
    for m in order {
        let text = if m.lost {
            format!("{} (lost)", m.label)
        } else {
            m.label.clone()
        };
        let (tw, th) = main.estimate_text_size(&text, &font).map_err(e)?;
        let (tw, th) = (tw as i32, th as i32);
        let (x, y) = chart.backend_coord(&m.at());
        let r = if m.pareto { 15 } else { 13 };
        let (right, left) = ((r, -th / 2), (-r - tw, -th / 2));
        // the DOP853 line runs down to the right and the front's steps leave each point to
        // the right: its labels go left first
        let (first, second) = if m.family().line {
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
                let c = if m.lost { GREY } else { BLACK };
                texts.push((m.at(), (dx, dy), text, c));
                break;
            }
        }
    }
    Ok(texts)
}

/// The legend, in the side panel beside the axes: one glyph and its text a row.
fn draw_legend<'b>(
    side: &Area<'b>,
    legend: &[(Glyph, String)],
    e: &impl Fn(DrawErr<'b>) -> Error,
) -> Result<()> {
    let lf = TextStyle::from(("sans-serif", 17).into_font());
    let (x, mut y) = (15, 60);
    for (g, text) in legend {
        let at = EmptyElement::at((x, y));
        match g {
            Glyph::Dashed(c) => side
                .draw(
                    &(at + PathElement::new(vec![(0, 0), (9, 0)], c.stroke_width(2))
                        + PathElement::new(vec![(15, 0), (24, 0)], c.stroke_width(2))),
                )
                .map_err(e)?,
            Glyph::Line(c, w) => side
                .draw(&(at + PathElement::new(vec![(0, 0), (24, 0)], c.stroke_width(*w))))
                .map_err(e)?,
            Glyph::LineDot(c) => side
                .draw(
                    &(at + PathElement::new(vec![(0, 0), (24, 0)], c.stroke_width(2))
                        + Circle::new((12, 0), 4, c.filled())),
                )
                .map_err(e)?,
            Glyph::Poly(c, poly) => side
                .draw(&(EmptyElement::at((x + 12, y)) + Polygon::new(poly.clone(), c.filled())))
                .map_err(e)?,
            Glyph::Ring(c) => side
                .draw(&Circle::new((x + 12, y), 7, c.stroke_width(2)))
                .map_err(e)?,
        }
        side.draw(&Text::new(
            text.clone(),
            (x + 36, y),
            lf.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
        y += 30;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::plot::test_util::{check_png, dir};

    #[test]
    fn frontier_renders() {
        let d = dir("frontier");
        let f = |p: &Path, marks: &[FrontierMark], floor: f64, title: &str| {
            frontier(
                p,
                &FrontierPlot {
                    marks,
                    floor,
                    title,
                },
            )
        };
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
            m("j2c@orbit", "j2c", 3.3, 6e-7, true, false),
            // skipped, never a panic
            m("nan", "j2", f64::NAN, 1.0, false, false),
            m("zero", "j2", 1.0, 0.0, true, false),
            m("neg", "j2", -1.0, 1.0, false, false),
        ];
        let p = d.join("frontier.png");
        f(&p, &marks, 4.17e-8, "frontier").unwrap();
        check_png(&p);
        let dec = png::Decoder::new(std::fs::File::open(&p).unwrap());
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (FW, FH));
        // every family of the marks is drawn in its marker's colour inside the axes (the
        // legend, on the right 300 px, is not searched); filled polygons are not
        // antialiased, so the exact colour occurs: a quarter of the smallest marker (the x,
        // ~60 px) is asked for
        let ch = info.line_size / info.width as usize;
        let count = |c: RGBColor| {
            (0..FH as usize)
                .flat_map(|y| (0..(FW - 300) as usize).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let i = y * info.line_size + x * ch;
                    (buf[i], buf[i + 1], buf[i + 2]) == (c.0, c.1, c.2)
                })
                .count()
        };
        for (fam, (c, _)) in marker_families() {
            let n = count(c);
            assert!(n > 15, "family {}: {n} px of its colour {c:?}", fam.name);
        }
        // degenerate sets draw too
        f(&d.join("empty.png"), &[], f64::NAN, "empty").unwrap();
        f(&d.join("one.png"), &marks[..1], 0.0, "one").unwrap();
        f(&d.join("lost.png"), &marks[7..8], 1e-8, "lost only").unwrap();
        // bad paths are errors
        assert!(f(&d.join("no/such/f.png"), &marks, 0.0, "t").is_err());
        assert!(f(&d, &marks, 0.0, "t").is_err());
        assert_eq!(fmt_log_tick(1e-4), "1e-4");
        assert_eq!(fmt_log_tick(0.01), "0.01");
        assert_eq!(fmt_log_tick(100.0), "100");
        assert_eq!(fmt_log_tick(2e-9), "2e-9");
        assert_eq!(fmt_log_tick(1e5), "1e5");
        let _ = std::fs::remove_dir_all(&d);
    }

    /// The markers follow the registry: its families in its order, less the line family,
    /// the catch-all last; a family name the registry lacks is drawn as the catch-all.
    #[test]
    fn marker_families_are_the_registrys() {
        let names: Vec<&str> = marker_families().iter().map(|(f, _)| f.name).collect();
        let want: Vec<&str> = BENCH_FAMILIES
            .iter()
            .filter(|f| !f.line)
            .map(|f| f.name)
            .collect();
        assert_eq!(names, want);
        assert_eq!(names.last(), Some(&"other"));
        // distinct markers for the named families
        let fams = marker_families();
        for (a, (fa, ma)) in fams.iter().enumerate() {
            for (fb, mb) in &fams[a + 1..] {
                assert!(ma != mb, "{} and {} share a marker", fa.name, fb.name);
            }
        }
        let m = FrontierMark {
            label: String::new(),
            family: "brand-new".into(),
            ms: 1.0,
            abs_dphi: 1.0,
            pareto: false,
            lost: false,
        };
        assert_eq!(m.family().name, "other");
    }
}
