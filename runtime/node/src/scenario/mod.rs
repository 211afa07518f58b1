//! Scenarios: the TOML file a person writes, its validation into the core's types, and the
//! shipped presets.

mod file;
mod validate;

pub use file::*;
pub use validate::{Overrides, Scenario};

use std::fmt;
use std::path::{Path, PathBuf};

/// The presets shipped with covey (the files in `presets/`, compiled in).
pub const PRESETS: &[(&str, &str)] = &[
    ("paper-consensus", include_str!("../../../../presets/paper-consensus.toml")),
    ("paper-basic", include_str!("../../../../presets/paper-basic.toml")),
];

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {}: {source}", .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// The text is not valid TOML or does not fit the schema.
    #[error("invalid scenario {origin}, line {line}, column {column}: {message}")]
    Parse { origin: String, line: usize, column: usize, message: String },
    /// A value is out of range or inconsistent; `field` is its dotted path.
    #[error("invalid scenario: {field}: {message}")]
    Invalid { field: String, message: String },
    /// No preset has this name.
    #[error("unknown preset `{name}`; the presets are: {}", preset_names())]
    UnknownPreset { name: String },
}

impl ScenarioError {
    pub(crate) fn invalid(field: impl Into<String>, message: impl fmt::Display) -> Self {
        ScenarioError::Invalid { field: field.into(), message: message.to_string() }
    }
}

/// The presets' names, comma-separated.
fn preset_names() -> String {
    PRESETS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// Parses scenario text; `origin` names it in errors (a path or `preset NAME`).
///
/// # Errors
/// Malformed TOML, a wrong type, a missing or unknown key.
pub fn parse(text: &str, origin: &str) -> Result<ScenarioFile, ScenarioError> {
    toml::from_str::<ScenarioFile>(text).map_err(|e| {
        let (line, column) = e.span().map(|span| line_column(text, span.start)).unwrap_or((1, 1));
        // toml's message can span lines; keep the error on one.
        let mut message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
        if let Some(key) = key_at_line(text, line) {
            message = format!("{key}: {message}");
        }
        ScenarioError::Parse { origin: origin.to_string(), line, column, message }
    })
}

/// The dotted key assigned on `line` (1-based), from the nearest `[table]` header above it.
fn key_at_line(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?;
    let (lhs, _) = here.split_once('=')?;
    let key = lhs.trim();
    if key.is_empty() || key.contains(['[', '"', '#']) {
        return None;
    }
    let table = lines[..line - 1]
        .iter()
        .rev()
        .map(|l| l.trim())
        .find(|l| l.starts_with('[') && !l.starts_with("[["))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Reads and parses a scenario file.
///
/// # Errors
/// As [`parse`], or the file cannot be read.
pub fn load_file(path: &Path) -> Result<ScenarioFile, ScenarioError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ScenarioError::Io { path: path.to_path_buf(), source })?;
    parse(&text, &path.display().to_string())
}

/// Parses a shipped preset.
///
/// # Errors
/// No preset of that name.
pub fn load_preset(name: &str) -> Result<ScenarioFile, ScenarioError> {
    let (_, text) = PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .ok_or_else(|| ScenarioError::UnknownPreset { name: name.to_string() })?;
    parse(text, &format!("preset {name}"))
}
