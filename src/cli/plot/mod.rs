//! Figures (plotters, PNG). Reports are data; these functions format them: each figure
//! takes its points and an options struct, and is rendered to a temporary `.png` beside the
//! target and renamed into place, so a failure never leaves a partial file. Non-finite or
//! non-positive (on log axes) values are skipped, never a panic.
//!
//! - [`lines`] / [`line_plot`] ([`LinePlot`], `lines.rs`): the dephasing and residual plots,
//!   the likelihood residuals, the free rate with its credible band, the PP plot with its
//!   binomial band and the forecast's minimum detectable kappa;
//! - [`landscape`] ([`LandscapePlot`], `landscape.rs`): the residual landscape's heatmap;
//! - [`frontier`] ([`FrontierPlot`], `frontier.rs`): the bench's accuracy–cost frontier,
//!   its arm families read from the bench registry;
//! - [`corner`] (`corner.rs`): the posterior's corner plot, its densities and contours from
//!   `density.rs`.
//!
//! Shared: `canvas.rs` (the embedded font, the staged write, colours) and `axes.rs`
//! (ranges and tick labels).

mod axes;
mod canvas;
mod corner;
mod density;
mod frontier;
mod landscape;
mod lines;

pub use corner::{corner, corner_size};
pub use frontier::{frontier, FrontierMark, FrontierPlot};
pub use landscape::{landscape, LandscapePlot, Mark, MarkStyle};
pub use lines::{line_plot, lines, Band, Legend, LinePlot, Series, Span};

#[cfg(test)]
mod test_util {
    use std::path::{Path, PathBuf};

    /// A fresh directory for one test's figures.
    pub fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sinfonia-plot-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// `p` is a PNG of some substance, and no temporary file was left beside it.
    pub fn check_png(p: &Path) {
        let b = std::fs::read(p).unwrap();
        assert!(b.len() > 5000, "{} is only {} bytes", p.display(), b.len());
        assert_eq!(&b[1..4], b"PNG");
        let tmp_left = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().contains(".tmp"));
        assert!(!tmp_left, "temporary file left behind");
    }
}
