//! `bench.json`, typed: the fields of these structs, in their order, are the document's schema
//! (docs/BENCHMARKS.md, "covey bench"). The file is serialised straight from them and keeps that
//! order; no `serde_json::Value` is built on the way, so serde_json's `preserve_order` feature
//! (off in this workspace, where a `Value`'s keys come out sorted) plays no part.

use crate::case::Case;
use crate::latency::PingPongBudget;
use crate::load::LoadFacts;
use covey_node::check::Check;
use covey_node::procfs;
use covey_node::rt::RtApplied;
use serde::Serialize;
use std::collections::BTreeMap;

/// One target of the issue, checked on one run: the check (its `measured` is covey / baseline,
/// and for the tick rate covey / the required rate, against `limit`), the load it ran under and
/// both figures.
#[derive(Clone, Debug, Serialize)]
pub struct Target {
    #[serde(flatten)]
    pub check: Check,
    pub load_robots: usize,
    /// covey's figure and the baseline's (ns, or ticks/s for the tick rate).
    pub covey: f64,
    pub baseline: f64,
}

impl Target {
    /// covey / baseline (tick rate: covey / the required rate).
    pub fn ratio(&self) -> f64 {
        self.covey / self.baseline.max(1.0)
    }
}

/// The whole of `bench.json`.
#[derive(Debug, Serialize)]
pub struct BenchJson<'a> {
    pub covey_version: &'static str,
    /// `bench`.
    pub command: &'static str,
    pub cases: Vec<&'a Case>,
    pub machine: &'a Machine,
    pub settings: &'a Settings,
    /// What the load swarms' own robots counted.
    pub loads: &'a [LoadFacts],
    /// The verdict on each target this run measured.
    pub targets: &'a [Target],
    /// The cases that failed, one sentence each.
    pub failures: &'a [String],
    /// What the reader of the figures should know (fan-out samples some receiver missed).
    pub notes: &'a [String],
}

/// The machine a run measures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Machine {
    pub cpus: usize,
    pub cpu_model: String,
    pub kernel: String,
    /// The 1-, 5- and 15-minute load averages at the start, as /proc/loadavg has them.
    pub loadavg_start: String,
    /// The real-time throttling budget (`sched_rt_runtime_us`), as the kernel writes it.
    pub rt_runtime_us: String,
    pub unix_time_start: u64,
}

impl Machine {
    /// The machine now: CPU count and model, kernel, load average, the real-time throttling
    /// budget, the time.
    pub fn now() -> Machine {
        Machine {
            cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
            cpu_model: procfs::cpu_model().unwrap_or_else(|| "?".to_string()),
            kernel: procfs::kernel_release().unwrap_or_default(),
            loadavg_start: procfs::loadavg().unwrap_or_default(),
            rt_runtime_us: procfs::sched_rt_runtime_us().unwrap_or_default(),
            unix_time_start: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        }
    }
}

/// What the run was asked for, and what took effect.
#[derive(Debug, Serialize)]
pub struct Settings {
    pub quick: bool,
    pub loads: Vec<usize>,
    /// The rate of each load's swarm (`None` for the idle load).
    pub load_rates_hz: Vec<Option<f64>>,
    pub ping_pong: PingPongBudget,
    pub fanout: Fanout,
    pub jitter: Jitter,
    pub lockstep: Vec<Lockstep>,
    /// Bytes of the sample every messaging case sends.
    pub payload_bytes: usize,
    pub rt_requested: bool,
    /// One sentence: what was requested and what took effect.
    pub summary: String,
    /// The bench process's scheduler, CPUs and memory lock, read back.
    pub scheduler: String,
    pub affinity: Vec<usize>,
    pub mlockall: bool,
    pub priorities: Priorities,
    /// What took effect in every role (sender, echo, robot loop, bare thread...), by role.
    pub applied: BTreeMap<String, RtApplied>,
    pub cyclictest: Cyclictest,
    /// iceoryx2 resources of earlier, crashed runs removed at the start.
    pub stale_resources_swept: usize,
}

/// The fan-out cases: receivers per publish, samples, the publishing period.
#[derive(Debug, Serialize)]
pub struct Fanout {
    pub receivers: Vec<u32>,
    pub samples: u64,
    pub interval_ns: u64,
}

/// The periodic loops of the jitter and data-age cases.
#[derive(Debug, Serialize)]
pub struct Jitter {
    pub rates_hz: Vec<f64>,
    pub seconds: f64,
    /// Neighbour subscriptions the covey robot loop drains each step.
    pub neighbours: u32,
    pub coordinated_omission_corrected: bool,
}

/// One lockstep tick-rate run.
#[derive(Debug, Serialize)]
pub struct Lockstep {
    pub robots: usize,
    pub simulated_seconds: f64,
}

/// The priorities asked for, in words.
#[derive(Debug, Serialize)]
pub struct Priorities {
    pub periodic_loops: String,
    pub messaging: String,
}

/// Whether cyclictest ran and with which arguments, or why it was skipped.
#[derive(Debug, Serialize)]
pub struct Cyclictest {
    pub available: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub args: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::tests::fields_in_order;
    use crate::report::{self, markdown};

    fn settings() -> Settings {
        Settings {
            quick: true,
            loads: vec![0],
            load_rates_hz: vec![None],
            ping_pong: PingPongBudget { samples: 10, max_seconds: 0.1, warmup: 1 },
            fanout: Fanout { receivers: vec![6], samples: 20, interval_ns: 1_000_000 },
            jitter: Jitter {
                rates_hz: vec![100.0],
                seconds: 1.0,
                neighbours: 6,
                coordinated_omission_corrected: true,
            },
            lockstep: vec![Lockstep { robots: 20, simulated_seconds: 1.0 }],
            payload_bytes: 336,
            rt_requested: false,
            summary: "no real-time settings requested".into(),
            scheduler: "SCHED_OTHER nice 0".into(),
            affinity: vec![0, 1],
            mlockall: false,
            priorities: Priorities { periodic_loops: "inherited".into(), messaging: "inherited".into() },
            applied: BTreeMap::new(),
            cyclictest: Cyclictest { available: false, args: None, skipped: Some("not on PATH".into()) },
            stale_resources_swept: 0,
        }
    }

    #[test]
    fn the_document_and_its_markdown_hold_every_part_in_the_schemas_order() {
        let cases = report::tests::measured();
        let targets = report::targets(&cases, &[0]);
        let machine = Machine::now();
        let settings = settings();
        let failures = vec!["fan-out to 6 over udp (poll) at load 0: it failed".to_string()];
        let doc = BenchJson {
            covey_version: "0.1.0",
            command: "bench",
            cases: cases.iter().map(|m| &m.case).collect(),
            machine: &machine,
            settings: &settings,
            loads: &[],
            targets: &targets,
            failures: &failures,
            notes: &[],
        };
        assert_eq!(
            fields_in_order(&doc),
            [
                "covey_version",
                "command",
                "cases",
                "machine",
                "settings",
                "loads",
                "targets",
                "failures",
                "notes"
            ]
        );
        assert_eq!(
            fields_in_order(&machine),
            ["cpus", "cpu_model", "kernel", "loadavg_start", "rt_runtime_us", "unix_time_start"]
        );
        assert!(machine.cpus >= 1 && !machine.kernel.is_empty(), "{machine:?}");
        let s = fields_in_order(&settings);
        assert_eq!(s.len(), 17, "{s:?}");
        assert_eq!(
            (s[0].as_str(), s[3].as_str(), s[16].as_str()),
            ("quick", "ping_pong", "stale_resources_swept")
        );
        let v = serde_json::to_value(&doc).unwrap();
        assert_eq!(
            v["settings"]["cyclictest"],
            serde_json::json!({"available": false, "skipped": "not on PATH"})
        );
        assert_eq!(v["cases"].as_array().map(Vec::len), Some(6));
        assert_eq!(v["targets"][0]["measured"].as_f64(), Some(targets[0].ratio()));

        let md = markdown(&doc);
        assert!(md.contains("cyclictest: skipped (not on PATH)."), "{md}");
        assert!(md.contains("| latency-oneway | covey | poll | 1 | 0 | - | 10 |"), "{md}");
        assert!(md.contains("| target | measured | limit | verdict | detail |"), "{md}");
        assert!(
            md.contains("| one-way p50, covey / iceoryx2-raw (poll) <= 1.15 | 1.100 | 1.150 | met | load 0: covey 1.10 us, iceoryx2-raw 1.00 us |"),
            "{md}"
        );
        assert!(md.contains("| **missed** |"), "{md}");
        assert!(md.contains("## Cases that failed\n\n- fan-out to 6 over udp"), "{md}");
        assert!(!md.contains("## Notes"), "{md}");
    }
}
