//! Helpers for the end-to-end tests: find the built `covey` binary, run it, and give each test its
//! own scratch folder that is removed afterwards.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// The `covey` binary built beside this test executable (`target/<profile>/covey`).
///
/// # Panics
/// If it has not been built: run the tests through `cargo test --workspace` or
/// `cargo nextest run --workspace`, which build it (the `covey` package has integration tests).
pub fn covey_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("the test knows its own path");
    let profile_dir = exe.parent().and_then(Path::parent).expect("tests run from target/<profile>/deps");
    let bin = profile_dir.join(format!("covey{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} is missing: run the tests with `cargo nextest run --workspace` (or `cargo test --workspace`), which builds it",
        bin.display()
    );
    bin
}

/// Runs `covey` with `args` in `cwd`.
///
/// # Panics
/// If the process cannot be started.
pub fn covey(args: &[&str], cwd: &Path) -> Output {
    Command::new(covey_bin()).args(args).current_dir(cwd).output().expect("covey starts")
}

/// A scratch folder unique to one test, removed on drop.
#[derive(Debug)]
pub struct Scratch {
    path: PathBuf,
}

impl Scratch {
    /// # Panics
    /// If the folder cannot be created.
    pub fn new(label: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("covey-test-{label}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("scratch folder");
        Scratch { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn join(&self, p: &str) -> PathBuf {
        self.path.join(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// Reads a JSON file.
///
/// # Panics
/// If it is missing or not JSON.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A final metric from a `summary.json`.
///
/// # Panics
/// If the field is missing.
pub fn final_metric(summary: &serde_json::Value, name: &str) -> f64 {
    summary["final_metrics"][name].as_f64().unwrap_or_else(|| panic!("summary has no final_metrics.{name}"))
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Stdout as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}
