//! The bench's errors, each a sentence.

/// Why the bench or a tunnel stopped.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Usage(String),
    #[error("cannot set up {what}: {detail}")]
    Setup { what: String, detail: String },
    #[error("`ip {args}` failed: {detail} (the bench needs root and `ip netns`)")]
    Ip { args: String, detail: String },
    #[error("{what} failed: {detail}")]
    Peer { what: String, detail: String },
    #[error("cannot write {path}: {source}")]
    Output { path: String, source: std::io::Error },
    #[error("interrupted; the namespaces, tunnels and shared memory were removed")]
    Interrupted,
}

impl Error {
    /// 2 for bad input, 1 for everything else.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Usage(_) => 2,
            _ => 1,
        }
    }

    /// A set-up failure of `what` with any debuggable cause.
    pub fn setup<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> Error {
        let what = what.into();
        move |e| Error::Setup { what, detail: format!("{e:?}") }
    }
}
