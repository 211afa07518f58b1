//! The links of a run across hosts, from every host's bridge counters (`bridge-<h>.json`):
//! per directed link (from host i to host j, what j received from i) the states sent,
//! delivered, lost, late and the rest, and the age of the neighbour data each host holds, local
//! against remote. The merge puts it in summary.json (`across_hosts`) and `links.md`.
//!
//! - sent: the states host i's bridge put on Zenoh (one put reaches every other host), with
//!   lockstep's resent ones (which arrive superseded).
//! - delivered: published into host j's domain (each state at most once).
//! - lost: dropped by the link's fault draws, lost in transit (gaps in a robot's sequence
//!   numbers among the states that arrived, less those that arrived after all) and dropped
//!   during a partition. Of the lost in transit, the batches that never arrived (gaps in the
//!   sender's batch ticks: Zenoh messages lost between the bridges) are told apart from the
//!   states the sending bridge never picked up (its subscription overflowed while it did not
//!   run; counted by the sender, on every link from it).
//! - late: delivered, but older than one period of the run when mirrored (the robot's publish
//!   to the mirror's publish; realtime only).
//! - superseded: arrived after a newer state of the robot had been mirrored (not published).
//! - unaccounted: sent minus everything j's bridge accounted for: states sent before j's
//!   bridge heard i or after it stopped (the hosts start and end a little apart).
//! - neighbour data age: every millisecond each bridge looks at the newest state of every robot
//!   in its domain (covey-bridge's `freshness`); local: the host's own robots, remote: the
//!   others'.

use covey_node::counters::{NanosHistogram, Percentiles};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What the merge reads of a bridge's counters (covey-bridge's `BridgeCounters`).
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct BridgeFile {
    host: u32,
    sent: SentFile,
    links: Vec<LinkFile>,
    neighbour_age: Vec<AgesFile>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct SentFile {
    states: u64,
    resent: u64,
    pickup_missed: u64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct LinkFile {
    from: u32,
    to: u32,
    states: u64,
    delivered: u64,
    lost: u64,
    recovered: u64,
    batches_missed: u64,
    late: u64,
    superseded: u64,
    pending: u64,
    refused: u64,
    dropped_fault: u64,
    dropped_partition: u64,
    duplicated: u64,
    reordered: u64,
    age: Percentiles,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct AgesFile {
    from: u32,
    local: bool,
    counts: Vec<(u64, u64)>,
    silent: u64,
}

/// One directed link: what host `to` received from host `from`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkRow {
    pub from: u32,
    pub to: u32,
    pub sent: u64,
    /// States that reached the receiving bridge (refused ones included).
    pub arrived: u64,
    pub delivered: u64,
    /// `lost_fault + lost_in_transit + lost_partition`.
    pub lost: u64,
    pub lost_fault: u64,
    pub lost_in_transit: u64,
    pub lost_partition: u64,
    /// Counted lost when a newer state came, then arrived after all (reordered, resent).
    pub recovered: u64,
    /// The sender's batches that never arrived (Zenoh messages lost between the bridges).
    pub batches_missed: u64,
    /// States the sending bridge never picked up from its robots (counted by the sender; in
    /// `lost_in_transit` of each of its links that heard it then).
    pub lost_at_pickup: u64,
    pub late: u64,
    pub superseded: u64,
    pub duplicated: u64,
    pub reordered: u64,
    pub refused: u64,
    /// Still waiting out a delay when the receiving bridge stopped.
    pub pending: u64,
    /// `sent - (delivered + lost + superseded + refused + pending - duplicated)`.
    pub unaccounted: i64,
    /// Lost by fault or in transit, of the states that should have come through
    /// (partitions apart).
    pub loss_ratio: f64,
    /// The robot's publish to the mirror's publish on the receiving host.
    pub hop_age: Percentiles,
    /// The age of this link's robots' data as the receiving host holds it.
    pub data_age: Percentiles,
}

/// The age of the neighbour data the hosts hold, pooled over hosts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NeighbourAge {
    pub local: Percentiles,
    pub remote: Percentiles,
    /// Samples left out because the robot had been silent for 500 ms (out of the graph).
    pub silent_local: u64,
    pub silent_remote: u64,
}

/// The links' report of a run across hosts (`across_hosts` in summary.json).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinksReport {
    /// A delivered state older than this is late (0: lockstep, none is).
    pub late_after_ns: u64,
    pub links: Vec<LinkRow>,
    /// Realtime only (None in lockstep).
    pub neighbour_age: Option<NeighbourAge>,
}

fn read_bridge(path: &Path) -> Option<BridgeFile> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

fn pooled<'a>(counts: impl Iterator<Item = &'a [(u64, u64)]>) -> Percentiles {
    let mut h = NanosHistogram::default();
    for c in counts {
        h.add(&NanosHistogram::from_counts(c));
    }
    h.summary()
}

/// The report from the bridge counters in `files` (host h's at `[h]`; a missing or unreadable
/// file leaves that host's links out), for a run whose period is `period_ns` (0: lockstep).
pub fn report(files: &[PathBuf], period_ns: u64) -> LinksReport {
    let bridges: Vec<Option<BridgeFile>> = files.iter().map(|p| read_bridge(p)).collect();
    let sender = |h: u32| bridges.get(h as usize).and_then(Option::as_ref);
    let sent_by = |h: u32| sender(h).map_or(0, |b| b.sent.states + b.sent.resent);
    let mut links = Vec::new();
    for b in bridges.iter().flatten() {
        for l in b.links.iter().filter(|l| l.from != b.host) {
            let sent = sent_by(l.from);
            let lost = l.dropped_fault + l.lost + l.dropped_partition;
            let accounted = l.delivered + lost + l.superseded + l.refused + l.pending;
            let through = (l.delivered + l.superseded + l.pending + l.dropped_fault + l.lost)
                .saturating_sub(l.duplicated);
            let data_age =
                pooled(b.neighbour_age.iter().filter(|a| a.from == l.from).map(|a| a.counts.as_slice()));
            links.push(LinkRow {
                from: l.from,
                to: l.to,
                sent,
                arrived: l.states,
                delivered: l.delivered,
                lost,
                lost_fault: l.dropped_fault,
                lost_in_transit: l.lost,
                lost_partition: l.dropped_partition,
                recovered: l.recovered,
                batches_missed: l.batches_missed,
                lost_at_pickup: sender(l.from).map_or(0, |b| b.sent.pickup_missed),
                late: l.late,
                superseded: l.superseded,
                duplicated: l.duplicated,
                reordered: l.reordered,
                refused: l.refused,
                pending: l.pending,
                unaccounted: sent as i64 - (accounted as i64 - l.duplicated as i64),
                loss_ratio: if through > 0 {
                    (l.dropped_fault + l.lost) as f64 / through as f64
                } else {
                    0.0
                },
                hop_age: l.age.clone(),
                data_age,
            });
        }
    }
    links.sort_by_key(|l| (l.from, l.to));
    let ages: Vec<&AgesFile> = bridges.iter().flatten().flat_map(|b| &b.neighbour_age).collect();
    let neighbour_age = (!ages.is_empty()).then(|| NeighbourAge {
        local: pooled(ages.iter().filter(|a| a.local).map(|a| a.counts.as_slice())),
        remote: pooled(ages.iter().filter(|a| !a.local).map(|a| a.counts.as_slice())),
        silent_local: ages.iter().filter(|a| a.local).map(|a| a.silent).sum(),
        silent_remote: ages.iter().filter(|a| !a.local).map(|a| a.silent).sum(),
    });
    LinksReport { late_after_ns: period_ns, links, neighbour_age }
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// The report as text: a table of the links and a line of the ages (`links.md`, and what
/// `covey run --hosts` and `covey merge` print).
pub fn text(r: &LinksReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| link | sent | delivered | lost (fault + transit + partition) | loss | late | superseded | unaccounted | hop p50 / p99 ms | data age p50 / p99 ms |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for l in &r.links {
        let _ = writeln!(
            s,
            "| {} -> {} | {} | {} | {} ({} + {} + {}) | {:.2}% | {} | {} | {} | {:.2} / {:.2} | {} |",
            l.from,
            l.to,
            l.sent,
            l.delivered,
            l.lost,
            l.lost_fault,
            l.lost_in_transit,
            l.lost_partition,
            100.0 * l.loss_ratio,
            l.late,
            l.superseded,
            l.unaccounted,
            ms(l.hop_age.p50_ns),
            ms(l.hop_age.p99_ns),
            if l.data_age.count > 0 {
                format!("{:.2} / {:.2}", ms(l.data_age.p50_ns), ms(l.data_age.p99_ns))
            } else {
                "-".into()
            },
        );
    }
    let transit: Vec<String> = r
        .links
        .iter()
        .filter(|l| l.lost_in_transit + l.recovered > 0)
        .map(|l| {
            format!(
                "{} -> {} {} ({} batches never arrived; the sender never picked up {}; {} more came after all)",
                l.from, l.to, l.lost_in_transit, l.batches_missed, l.lost_at_pickup, l.recovered
            )
        })
        .collect();
    if !transit.is_empty() {
        let _ = writeln!(s, "\nlost in transit: {}.", transit.join("; "));
    }
    if r.late_after_ns > 0 {
        let _ = writeln!(
            s,
            "\nlate: delivered older than one period ({:.1} ms) when mirrored.",
            ms(r.late_after_ns)
        );
    }
    match &r.neighbour_age {
        Some(a) => {
            let _ = writeln!(
                s,
                "neighbour data age (every robot's newest state on each host, sampled every 1 ms): local p50 {:.2} ms, p99 {:.2} ms; remote p50 {:.2} ms, p99 {:.2} ms",
                ms(a.local.p50_ns),
                ms(a.local.p99_ns),
                ms(a.remote.p50_ns),
                ms(a.remote.p99_ns)
            );
        }
        None => {
            let _ = writeln!(s, "neighbour data age: not sampled (lockstep).");
        }
    }
    s
}

/// Writes the report into `out`: `links.md`, and `across_hosts` into its summary.json.
///
/// # Errors
/// A file cannot be read or written (a sentence).
pub fn write(out: &Path, r: &LinksReport) -> Result<(), String> {
    let md = out.join("links.md");
    std::fs::write(&md, format!("# Links between hosts\n\n{}", text(r)))
        .map_err(|e| format!("cannot write {}: {e}", md.display()))?;
    let path = out.join("summary.json");
    let body = std::fs::read_to_string(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    // Inserted as text, first (the file's keys are alphabetical and `across_hosts` sorts before
    // them all): a parse and rewrite of the whole file could move the last digit of its numbers.
    let rest = body
        .strip_prefix("{\n")
        .ok_or_else(|| format!("{} is not a pretty-printed JSON object", path.display()))?;
    let report = serde_json::to_string_pretty(r).expect("the report serialises").replace('\n', "\n  ");
    let comma = if rest.trim_start().starts_with('}') { "" } else { "," };
    std::fs::write(&path, format!("{{\n  \"across_hosts\": {report}{comma}\n{rest}"))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// The report a merged run's summary.json in `out` holds, if any.
pub fn load(out: &Path) -> Option<LinksReport> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).ok()?).ok()?;
    serde_json::from_value(v.get("across_hosts")?.clone()).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bridge(dir: &Path, host: u32, text: &str) -> PathBuf {
        let p = dir.join(format!("bridge-{host}.json"));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn links_pair_the_senders_count_with_the_receivers_and_ages_pool_by_place() {
        let dir = std::env::temp_dir().join(format!("covey-links-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let b0 = bridge(
            &dir,
            0,
            r#"{"host":0,"sent":{"states":1000},"links":[{"from":0,"to":0},
               {"from":1,"to":0,"states":1190,"delivered":1170,"lost":5,"recovered":1,"batches_missed":2,"late":3,"superseded":2,
                "pending":1,"dropped_fault":12,"duplicated":0,"age":{"count":1170,"p50_ns":2000000,"p99_ns":3000000,"p999_ns":0,"max_ns":0}}],
               "neighbour_age":[{"from":0,"local":true,"counts":[[1000000,10]],"silent":0},
                                {"from":1,"local":false,"counts":[[3000000,10]],"silent":2}]}"#,
        );
        let b1 = bridge(
            &dir,
            1,
            r#"{"host":1,"sent":{"states":1200,"pickup_missed":3},"links":[{"from":0,"to":1,"states":990,"delivered":985,"dropped_fault":5},{"from":1,"to":1}]}"#,
        );
        let r = report(&[b0, b1], 20_000_000);
        assert_eq!(r.links.len(), 2);
        let l = &r.links[0];
        assert_eq!((l.from, l.to, l.sent, l.delivered), (0, 1, 1000, 985));
        assert_eq!((l.lost, l.unaccounted), (5, 10), "sent 1000 = 985 + 5 + 10 not heard");
        let l = &r.links[1];
        assert_eq!((l.from, l.to, l.sent, l.lost, l.late), (1, 0, 1200, 17, 3));
        assert_eq!((l.recovered, l.batches_missed, l.lost_at_pickup), (1, 2, 3), "host 1 never picked up 3");
        assert_eq!(l.unaccounted, 1200 - (1170 + 17 + 2 + 1));
        assert!((l.loss_ratio - 17.0 / 1190.0).abs() < 1e-12, "{}", l.loss_ratio);
        let a = r.neighbour_age.clone().unwrap();
        let near = |v: u64, want: u64| v.abs_diff(want) <= want / 500;
        assert!(near(a.local.p50_ns, 1_000_000) && near(a.remote.p99_ns, 3_000_000), "{a:?}");
        assert_eq!((a.silent_local, a.silent_remote), (0, 2));
        assert!(near(l.data_age.p50_ns, 3_000_000), "the link's own robots' ages");
        let t = text(&r);
        assert!(t.contains("| 1 -> 0 | 1200 | 1170 | 17 (12 + 5 + 0) | 1.43% | 3 | 2 | 10 |"), "{t}");
        assert!(t.contains("older than one period (20.0 ms)"), "{t}");
        assert!(t.contains("lost in transit: 1 -> 0 5 (2 batches never arrived; the sender never picked up 3; 1 more came after all)."), "{t}");
        let before = "{\n  \"mode\": \"realtime\",\n  \"param_err\": 1.2120000000000001e-9\n}";
        std::fs::write(dir.join("summary.json"), before).unwrap();
        write(&dir, &r).unwrap();
        let mut back = load(&dir).expect("summary.json holds the report");
        for (b, l) in back.links.iter_mut().zip(&r.links) {
            assert!((b.loss_ratio - l.loss_ratio).abs() < 1e-15);
            b.loss_ratio = l.loss_ratio;
        }
        assert_eq!(back, r);
        let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
        assert!(
            text.ends_with("  \"mode\": \"realtime\",\n  \"param_err\": 1.2120000000000001e-9\n}"),
            "{text}"
        );
        assert!(text.starts_with("{\n  \"across_hosts\": {\n    \"late_after_ns\""), "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
