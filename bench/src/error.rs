//! The errors of `covey bench`; each reads as a sentence.

use std::fmt;
use std::path::PathBuf;

/// Why the bench (or one of its peers) could not go on.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A setting given on the command line is out of range.
    #[error("{0}")]
    BadSetting(String),
    /// The output folder or a file in it cannot be written.
    #[error("cannot write the output folder {}: {source}", path.display())]
    Output { path: PathBuf, source: std::io::Error },
    /// A process could not be started.
    #[error("cannot start {what}: {source}")]
    Spawn { what: String, source: std::io::Error },
    /// A peer process failed or answered something unexpected.
    #[error("the {what} failed: {detail}")]
    Peer { what: String, detail: String },
    /// A port of a transport could not be opened or used.
    #[error("cannot use {what}: {detail}")]
    Transport { what: String, detail: String },
    /// The load swarm did not start or stopped early.
    #[error("the load swarm failed: {0}")]
    Load(String),
    /// A figure could not be drawn.
    #[error("cannot draw the percentile plot: {0}")]
    Plot(String),
    /// SIGINT or SIGTERM arrived.
    #[error("interrupted; every process of the bench was stopped")]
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

/// A rate out of range is a bad setting.
impl From<covey_node::spec::RateError> for BenchError {
    fn from(e: covey_node::spec::RateError) -> Self {
        BenchError::BadSetting(e.to_string())
    }
}

impl From<covey_node::links::LinkError> for BenchError {
    fn from(e: covey_node::links::LinkError) -> Self {
        BenchError::Transport { what: e.what, detail: e.detail }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_error_reads_as_a_sentence_and_bad_input_is_told_apart() {
        let io = || std::io::Error::new(std::io::ErrorKind::PermissionDenied, "permission denied");
        let out = BenchError::output("/proc/x")(io());
        assert_eq!(out.to_string(), "cannot write the output folder /proc/x: permission denied");
        assert!(out.is_bad_input() && BenchError::BadSetting("--loads".into()).is_bad_input());
        let spawn = BenchError::Spawn { what: "covey run".into(), source: io() };
        assert_eq!(spawn.to_string(), "cannot start covey run: permission denied");
        assert!(!spawn.is_bad_input() && !BenchError::Interrupted.is_bad_input());
        let t = BenchError::transport("a uds socket")("refused");
        assert_eq!(t.to_string(), "cannot use a uds socket: \"refused\"");
        assert_eq!(
            BenchError::Peer { what: "echo peer".into(), detail: "it exited".into() }.to_string(),
            "the echo peer failed: it exited"
        );
        assert_eq!(BenchError::Load("no".into()).to_string(), "the load swarm failed: no");
        assert_eq!(
            BenchError::Plot("no font".into()).to_string(),
            "cannot draw the percentile plot: no font"
        );
    }
}
