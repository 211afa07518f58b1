//! Progress on long runs: a bar on a terminal, a line every 10% otherwise (logs, CI).

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

/// Progress of a run of `total` steps, on stderr.
#[derive(Debug)]
pub struct Progress {
    bar: Option<ProgressBar>,
    label: String,
    total: u64,
    next_report: u64,
    quiet: bool,
    started: std::time::Instant,
}

impl Progress {
    /// `quiet` shows nothing at all.
    pub fn new(label: &str, total: u64, quiet: bool) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template("{msg:>16} [{bar:40}] {pos}/{len} steps, {per_sec}, eta {eta}")
                    .expect("a valid template")
                    .progress_chars("=> "),
            );
            bar.set_message(label.to_string());
            bar
        });
        Progress {
            bar,
            label: label.to_string(),
            total,
            next_report: total / 10,
            quiet,
            started: std::time::Instant::now(),
        }
    }

    /// Reports that `done` of the steps are done.
    pub fn set(&mut self, done: u64) {
        if let Some(bar) = &self.bar {
            if done % 16 == 0 || done == self.total {
                bar.set_position(done);
            }
        } else if !self.quiet && done >= self.next_report && done < self.total {
            self.next_report += (self.total / 10).max(1);
            // Short runs stay silent; long ones report every 10%.
            if self.started.elapsed() < std::time::Duration::from_secs(2) {
                return;
            }
            eprintln!("{}: {}% ({done}/{} steps)", self.label, done * 100 / self.total.max(1), self.total);
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
