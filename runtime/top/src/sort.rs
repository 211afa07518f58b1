//! The table's order: by one column at a time, the worst first (most misses, oldest data, fewest
//! steps, ...), ties in process order (the oracle, discovery, robots by id).

use crate::row::ProcessRow;
use std::cmp::Ordering;

/// The columns of the table, in their order on screen; each is a sort key.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SortKey {
    Name,
    Pid,
    Incarnation,
    /// The state's severity, then restarts, deadline misses and samples lost.
    #[default]
    State,
    Steps,
    Rate,
    Misses,
    Lateness,
    DataAge,
    Neighbours,
    Lost,
    Rss,
    Descriptors,
    Restarts,
}

impl SortKey {
    pub const ALL: [SortKey; 14] = [
        SortKey::Name,
        SortKey::Pid,
        SortKey::Incarnation,
        SortKey::State,
        SortKey::Steps,
        SortKey::Rate,
        SortKey::Misses,
        SortKey::Lateness,
        SortKey::DataAge,
        SortKey::Neighbours,
        SortKey::Lost,
        SortKey::Rss,
        SortKey::Descriptors,
        SortKey::Restarts,
    ];

    /// The column's heading.
    pub fn heading(self) -> &'static str {
        match self {
            SortKey::Name => "process",
            SortKey::Pid => "pid",
            SortKey::Incarnation => "inc",
            SortKey::State => "state",
            SortKey::Steps => "steps",
            SortKey::Rate => "rate/s",
            SortKey::Misses => "misses",
            SortKey::Lateness => "late p99",
            SortKey::DataAge => "age p50",
            SortKey::Neighbours => "nbrs",
            SortKey::Lost => "lost",
            SortKey::Rss => "rss MB",
            SortKey::Descriptors => "fds",
            SortKey::Restarts => "restarts",
        }
    }

    fn index(self) -> usize {
        SortKey::ALL.iter().position(|&k| k == self).unwrap_or(0)
    }

    /// The next column to the right (wrapping).
    pub fn next(self) -> SortKey {
        SortKey::ALL[(self.index() + 1) % SortKey::ALL.len()]
    }

    /// The next column to the left (wrapping).
    pub fn previous(self) -> SortKey {
        SortKey::ALL[(self.index() + SortKey::ALL.len() - 1) % SortKey::ALL.len()]
    }
}

/// Process order: the oracle, discovery, robots by id, anything else by name.
fn process_order(a: &ProcessRow, b: &ProcessRow) -> Ordering {
    let rank = |p: &ProcessRow| match (p.role.as_str(), p.id) {
        ("oracle", _) => (0, 0, ""),
        ("discovery", _) => (1, 0, ""),
        (_, Some(id)) => (2, id, ""),
        _ => (3, 0, ""),
    };
    rank(a).cmp(&rank(b)).then_with(|| a.name.cmp(&b.name))
}

/// Larger first, unknown last.
fn high_first<T: Ord>(a: Option<T>, b: Option<T>) -> Ordering {
    match (a, b) {
        (Some(a), Some(b)) => b.cmp(&a),
        (Some(_), None) => Ordering::Less,
        (None, Some(_)) => Ordering::Greater,
        (None, None) => Ordering::Equal,
    }
}

/// Smaller first, unknown last.
fn low_first<T: Ord>(a: Option<T>, b: Option<T>) -> Ordering {
    match (a, b) {
        (Some(a), Some(b)) => a.cmp(&b),
        (a, b) => high_first(a.map(|_| ()), b.map(|_| ())),
    }
}

/// A rate as an orderable number (millihertz; rates are finite and not negative).
fn rate_key(p: &ProcessRow) -> Option<u64> {
    p.rate_hz.map(|r| (r * 1e3).round() as u64)
}

/// How `a` and `b` compare under `key`, worst first.
pub fn worst_first(key: SortKey, a: &ProcessRow, b: &ProcessRow) -> Ordering {
    let by = match key {
        SortKey::Name => Ordering::Equal,
        SortKey::Pid => low_first(a.pid, b.pid),
        SortKey::Incarnation => b.incarnation.cmp(&a.incarnation),
        SortKey::State => b
            .state
            .severity()
            .cmp(&a.state.severity())
            .then(b.restarts.cmp(&a.restarts))
            .then(b.deadline_misses.cmp(&a.deadline_misses))
            .then(b.samples_lost.cmp(&a.samples_lost)),
        SortKey::Steps => a.steps.cmp(&b.steps),
        SortKey::Rate => low_first(rate_key(a), rate_key(b)),
        SortKey::Misses => b.deadline_misses.cmp(&a.deadline_misses),
        SortKey::Lateness => high_first(a.lateness_p99_ns, b.lateness_p99_ns),
        SortKey::DataAge => high_first(a.data_age_p50_ns, b.data_age_p50_ns),
        SortKey::Neighbours => low_first(a.neighbours, b.neighbours),
        SortKey::Lost => b.samples_lost.cmp(&a.samples_lost),
        SortKey::Rss => high_first(a.rss_kb, b.rss_kb),
        SortKey::Descriptors => high_first(a.descriptors, b.descriptors),
        SortKey::Restarts => b.restarts.cmp(&a.restarts),
    };
    by.then_with(|| process_order(a, b))
}

/// Sorts `rows` by `key`, worst first (`reversed`: best first).
pub fn sort(rows: &mut [ProcessRow], key: SortKey, reversed: bool) {
    rows.sort_by(|a, b| {
        let o = worst_first(key, a, b);
        if reversed {
            o.reverse()
        } else {
            o
        }
    });
}
