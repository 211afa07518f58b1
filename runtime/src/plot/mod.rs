//! PNG figures in the style of section VI of the paper: robot trajectories (Fig. 3) and the
//! metric time histories (Figs. 4-7), drawn with plotters' bitmap backend.
//!
//! Text is rendered with DejaVu Sans embedded in the binary (`runtime/assets/DejaVuSans.ttf`), so
//! no system font is needed at run time.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

use plotters::drawing::DrawingAreaErrorKind;
use plotters::style::{register_font, FontStyle, RGBColor};

mod metrics;
mod scale;
mod timeline;
mod trajectory;

#[cfg(test)]
mod tests;

pub use metrics::{metric_figures, parameter_error_panels};
pub use timeline::{timeline_figure, Marker, Panel, Series};
pub use trajectory::trajectory_figure;

/// One run's metric history, drawn as one curve per figure.
#[derive(Clone, Copy, Debug)]
pub struct RunSeries<'a> {
    /// Legend entry, e.g. "consensus" or "basic".
    pub label: &'a str,
    pub metrics: &'a [crate::history::MetricsRow],
}

/// What [`trajectory_figure`] draws.
#[derive(Clone, Copy, Debug)]
pub struct TrajectoryFigure<'a> {
    pub title: &'a str,
    pub region: &'a covey_core::Region,
    /// Gaussian centres of phi; `true` marks the ones that contribute significantly (weight above a_min), drawn as red x (the paper's Fig. 3 marks those), the others as small grey +.
    pub centres: &'a [(covey_core::Point, bool)],
    /// One path per robot (positions at the recorded steps, in order).
    pub paths: &'a [Vec<covey_core::Point>],
    /// Final Voronoi cell of each robot (counter-clockwise vertices, may be empty).
    pub final_cells: &'a [Vec<covey_core::Point>],
}

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The output directory could not be created.
    #[error("could not create the figure directory {}: {source}", .path.display())]
    CreateDir { path: PathBuf, source: std::io::Error },
    /// The embedded font could not be registered with plotters.
    #[error("could not load the embedded font to draw {}", .path.display())]
    Font { path: PathBuf },
    /// plotters failed while drawing or encoding the PNG (this includes an unwritable path or a
    /// file name whose extension is not `.png`).
    #[error("could not draw the figure {}: {message}", .path.display())]
    Draw { path: PathBuf, message: String },
}

impl PlotError {
    /// The file (or directory) concerned.
    pub fn path(&self) -> &Path {
        match self {
            PlotError::CreateDir { path, .. } | PlotError::Font { path } | PlotError::Draw { path, .. } => {
                path
            }
        }
    }

    fn draw<E: std::error::Error + Send + Sync>(path: &Path, err: DrawingAreaErrorKind<E>) -> PlotError {
        PlotError::Draw { path: path.to_path_buf(), message: err.to_string() }
    }
}

/// The font family every figure uses; registered from the embedded bytes.
pub const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();
static FONT_OK: AtomicBool = AtomicBool::new(false);

/// Registers the embedded font (once per process); `path` names the figure for the error.
///
/// # Errors
/// The font cannot be registered with plotters.
pub fn ensure_font(path: &Path) -> Result<(), PlotError> {
    FONT_ONCE.call_once(|| {
        let ok = register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok();
        FONT_OK.store(ok, Ordering::Release);
    });
    if FONT_OK.load(Ordering::Acquire) {
        Ok(())
    } else {
        Err(PlotError::Font { path: path.to_path_buf() })
    }
}

/// Distinct colours (Tableau 10), cycled for runs and robots.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Colour `i` of the palette every figure uses (cycled).
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}
