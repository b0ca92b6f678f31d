//! The plumbing every figure shares: the embedded font, the staged PNG write, the error of a
//! failed draw, the frame of a chart and the colours.

use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

/// Size of the line plots and the landscape (width, height in pixels).
pub(super) const W: u32 = 1000;
pub(super) const H: u32 = 720;

/// DejaVu Sans, embedded so that text renders through ab_glyph (pure Rust) with no system
/// font or fontconfig; licence in assets/DejaVuSans-LICENSE.txt.
static FONT: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");

/// Registers the embedded font as "sans-serif" (the family every figure names), once.
pub(super) fn register_font() -> Result<()> {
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

/// Writes a figure: `path` must be writable; `draw` renders into a temporary `.png` beside
/// it, which is renamed into place only when `draw` succeeds (no partial file on failure).
pub(super) fn write_png(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    crate::output::check_writable(path)?;
    crate::output::atomic_write_with(path, ".png", draw)
}

/// A plotters error while drawing `path`, as the crate's error.
pub(super) fn perr<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::msg(format!("cannot draw {}: {e}", path.display()))
}

/// The error of a figure that cannot be drawn from its input (`why`), before any file.
pub(super) fn bad_input(path: &Path, why: impl std::fmt::Display) -> Error {
    Error::msg(format!("cannot draw {}: {why}", path.display()))
}

/// The line colours, in series order (matplotlib's tab10, first eight).
pub(super) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Viridis, 9 anchors, linear between them; `u` in [0, 1] (clamped; non-finite: 0).
pub(super) fn viridis(u: f64) -> RGBColor {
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

/// The linear 2-D chart every panel of the corner plot is.
pub(super) type Chart2d<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A black frame around a chart's plotting area.
pub(super) fn draw_box<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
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
