//! Figures from synthetic data: files exist, are PNGs of the expected size, edge cases are Ok.
//!
//! Set `COVEY_PLOT_KEEP=1` to keep the output directories (their paths are printed) for viewing.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use covey_core::Region;

use super::*;

mod metrics;
mod trajectory;

/// A fresh directory under the system temp dir, removed on drop.
pub(super) struct TempDir(pub PathBuf);

impl TempDir {
    pub(super) fn new(name: &str) -> TempDir {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let unique =
            format!("covey-plot-{name}-{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed));
        let dir = std::env::temp_dir().join(unique);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::env::var_os("COVEY_PLOT_KEEP").is_some() {
            eprintln!("kept {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Width and height from the IHDR chunk, after checking the PNG signature.
pub(super) fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 24, "{} is too short for a PNG", path.display());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} lacks the PNG signature", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let word = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (word(16), word(20))
}

#[test]
fn errors_name_the_file() {
    let dir = TempDir::new("errors");
    let blocker = dir.0.join("not-a-dir");
    std::fs::write(&blocker, b"x").unwrap();
    let err = metric_figures(&blocker, &[]).unwrap_err();
    assert!(matches!(err, PlotError::CreateDir { .. }));
    assert!(err.to_string().contains("not-a-dir"), "{err}");

    let region = Region::unit_square();
    let fig = TrajectoryFigure { title: "t", region: &region, centres: &[], paths: &[], final_cells: &[] };
    let target = dir.0.join("missing").join("fig3.png");
    let err = trajectory_figure(&target, &fig).unwrap_err();
    assert!(matches!(err, PlotError::Draw { .. }));
    assert!(err.to_string().contains("fig3.png"), "{err}");
    assert_eq!(err.path(), target);
    let _: &dyn std::error::Error = &err;
}
