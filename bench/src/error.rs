//! The errors of `covey bench`; each reads as a sentence.

use std::fmt;
use std::path::PathBuf;

/// Why the bench (or one of its peers) could not go on.
#[derive(Debug)]
pub enum BenchError {
    /// A setting given on the command line is out of range.
    BadSetting(String),
    /// The output folder or a file in it cannot be written.
    Output { path: PathBuf, source: std::io::Error },
    /// A process could not be started.
    Spawn { what: String, source: std::io::Error },
    /// A peer process failed or answered something unexpected.
    Peer { what: String, detail: String },
    /// A port of a transport could not be opened or used.
    Transport { what: String, detail: String },
    /// The load swarm did not start or stopped early.
    Load(String),
    /// A figure could not be drawn.
    Plot(String),
    /// SIGINT or SIGTERM arrived.
    Interrupted,
}

impl BenchError {
    /// Whether the error is the user's input (exit code 2) rather than a failure of the run.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, BenchError::BadSetting(_) | BenchError::Output { .. })
    }

    pub(crate) fn transport<E: fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> BenchError {
        let what = what.into();
        move |e| BenchError::Transport { what, detail: format!("{e:?}") }
    }

    pub(crate) fn output(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> BenchError {
        let path = path.into();
        move |source| BenchError::Output { path, source }
    }
}

impl fmt::Display for BenchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BenchError::BadSetting(m) => write!(f, "{m}"),
            BenchError::Output { path, source } => {
                write!(f, "cannot write the output folder {}: {source}", path.display())
            }
            BenchError::Spawn { what, source } => write!(f, "cannot start {what}: {source}"),
            BenchError::Peer { what, detail } => write!(f, "the {what} failed: {detail}"),
            BenchError::Transport { what, detail } => write!(f, "cannot use {what}: {detail}"),
            BenchError::Load(m) => write!(f, "the load swarm failed: {m}"),
            BenchError::Plot(m) => write!(f, "cannot draw the percentile plot: {m}"),
            BenchError::Interrupted => write!(f, "interrupted; every process of the bench was stopped"),
        }
    }
}

impl std::error::Error for BenchError {}

impl From<covey_node::links::LinkError> for BenchError {
    fn from(e: covey_node::links::LinkError) -> Self {
        BenchError::Transport { what: e.what, detail: e.detail }
    }
}
