//! A verdict on one requirement ([`Check`]: name, measured, limit, ok, detail) and the one
//! markdown table reports write them as: the bench's targets, the soak's invariants and the
//! rehearsal's budgets and checks.

use serde::{Deserialize, Serialize};
use std::fmt::{self, Write as _};

/// A measured figure or a limit: an integer, a real number, a text, or nothing (`null` in JSON:
/// not measured, or never happened).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Figure {
    Integer(i64),
    Real(f64),
    Text(String),
    Missing,
}

impl Figure {
    /// The figure as a number, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Figure::Integer(i) => Some(*i as f64),
            Figure::Real(r) => Some(*r),
            Figure::Text(_) | Figure::Missing => None,
        }
    }

    /// The figure as a count, if it is a non-negative integer.
    pub fn as_u64(&self) -> Option<u64> {
        match self {
            Figure::Integer(i) => u64::try_from(*i).ok(),
            _ => None,
        }
    }

    /// The figure as a table shows it: reals with three decimals, `missing` for nothing.
    pub fn show(&self, missing: &str) -> String {
        match self {
            Figure::Integer(i) => i.to_string(),
            Figure::Real(r) => format!("{r:.3}"),
            Figure::Text(t) => t.clone(),
            Figure::Missing => missing.to_string(),
        }
    }
}

impl From<i64> for Figure {
    fn from(v: i64) -> Self {
        Figure::Integer(v)
    }
}

impl From<u64> for Figure {
    /// Counts beyond `i64::MAX` become reals (JSON has one number type; nothing is cut).
    fn from(v: u64) -> Self {
        i64::try_from(v).map_or(Figure::Real(v as f64), Figure::Integer)
    }
}

impl From<usize> for Figure {
    fn from(v: usize) -> Self {
        Figure::from(v as u64)
    }
}

impl From<u32> for Figure {
    fn from(v: u32) -> Self {
        Figure::Integer(i64::from(v))
    }
}

impl From<f64> for Figure {
    fn from(v: f64) -> Self {
        Figure::Real(v)
    }
}

impl From<&str> for Figure {
    fn from(v: &str) -> Self {
        Figure::Text(v.to_string())
    }
}

impl From<String> for Figure {
    fn from(v: String) -> Self {
        Figure::Text(v)
    }
}

impl<T: Into<Figure>> From<Option<T>> for Figure {
    fn from(v: Option<T>) -> Self {
        v.map_or(Figure::Missing, Into::into)
    }
}

impl fmt::Display for Figure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.show("not measured"))
    }
}

/// One requirement checked on one run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub name: String,
    pub measured: Figure,
    pub limit: Figure,
    pub ok: bool,
    /// How it was measured, and what was left out and why.
    pub detail: String,
}

impl Check {
    pub fn new(
        name: impl Into<String>,
        measured: impl Into<Figure>,
        limit: impl Into<Figure>,
        ok: bool,
        detail: impl Into<String>,
    ) -> Check {
        Check { name: name.into(), measured: measured.into(), limit: limit.into(), ok, detail: detail.into() }
    }
}

/// How a report words its table of checks.
#[derive(Clone, Copy, Debug)]
pub struct TableStyle<'a> {
    /// The heading of the first column: `target`, `invariant`, `budget`.
    pub item: &'a str,
    /// The verdict of a check that holds (`ok`, `met`) and of one that does not (`**FAIL**`,
    /// `**NO-GO**`, `**missed**`).
    pub pass: &'a str,
    pub fail: &'a str,
    /// What a missing figure reads as: `not measured`, `never`.
    pub missing: &'a str,
    /// The detail as a last column (short details); otherwise [`details`] lists them apart.
    pub detail_column: bool,
}

/// A markdown table cell: a `|` inside would end the cell.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// The markdown table of `checks`: item, measured, limit, verdict (and detail), one row each.
pub fn table<'c>(checks: impl IntoIterator<Item = &'c Check>, style: &TableStyle<'_>) -> String {
    let (extra, rule) = if style.detail_column { (" detail |", "---|") } else { ("", "") };
    let mut s = format!("| {} | measured | limit | verdict |{extra}\n|---|---|---|---|{rule}\n", style.item);
    for c in checks {
        let _ = write!(
            s,
            "| {} | {} | {} | {} |",
            cell(&c.name),
            cell(&c.measured.show(style.missing)),
            cell(&c.limit.show(style.missing)),
            if c.ok { style.pass } else { style.fail }
        );
        if style.detail_column {
            let _ = write!(s, " {} |", cell(&c.detail));
        }
        s.push('\n');
    }
    s
}

/// The details of `checks` as a markdown list, one `` - `name`: detail `` line each.
pub fn details<'c>(checks: impl IntoIterator<Item = &'c Check>) -> String {
    checks.into_iter().fold(String::new(), |mut s, c| {
        let _ = writeln!(s, "- `{}`: {}", c.name, c.detail);
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_serialise_in_the_schemas_order_and_figures_keep_their_json_type() {
        let c = Check::new("samples-lost", 0u64, Some(2.5), true, "gaps in sequence numbers");
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(
            json,
            r#"{"name":"samples-lost","measured":0,"limit":2.5,"ok":true,"detail":"gaps in sequence numbers"}"#
        );
        let back: Check = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
        assert_eq!(
            (c.measured.as_u64(), c.limit.as_u64(), Figure::from(-1i64).as_u64()),
            (Some(0), None, None)
        );
        for (f, text) in [
            (Figure::from(None::<f64>), "null"),
            (Figure::from(-3i64), "-3"),
            (Figure::from(u64::MAX), "1.8446744073709552e+19"),
            (Figure::from("every part ready"), r#""every part ready""#),
        ] {
            assert_eq!(serde_json::to_string(&f).unwrap(), text);
            let back: Figure = serde_json::from_str(text).unwrap();
            assert_eq!(back, f, "{text}");
        }
    }

    #[test]
    fn the_table_has_a_row_per_check_with_its_verdict_and_escapes_bars() {
        let checks = [
            Check::new("a | b", 1.23456, 1.5, true, "short"),
            Check::new("leave-s", None::<f64>, 2u32, false, "never left | the graph"),
        ];
        let style = TableStyle {
            item: "target",
            pass: "met",
            fail: "**missed**",
            missing: "never",
            detail_column: true,
        };
        let t = table(&checks, &style);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[0], "| target | measured | limit | verdict | detail |");
        assert_eq!(lines[1], "|---|---|---|---|---|");
        assert_eq!(lines[2], r"| a \| b | 1.235 | 1.500 | met | short |");
        assert_eq!(lines[3], r"| leave-s | never | 2 | **missed** | never left \| the graph |");
        let plain = table(&checks, &TableStyle { detail_column: false, ..style });
        assert!(plain.starts_with("| target | measured | limit | verdict |\n|---|---|---|---|\n"), "{plain}");
        assert_eq!(plain.lines().nth(3), Some("| leave-s | never | 2 | **missed** |"));
        assert_eq!(details(&checks[1..]), "- `leave-s`: never left | the graph\n");
    }
}
