//! What the realtime phase's measurements say, each beside its baseline: the figures of the
//! report's "What it costs" section and of `cost.json`.

use super::realtime::Realtime;
use covey_bench::case::{Transport, WakeMode};
use covey_bench::stats::Summary;
use covey_node::counters::{NanosHistogram, ProcessCounters};
use covey_node::rt::RtApplied;
use covey_node::spec::RoleSettings;
use covey_runtime::history::MetricsRow;
use covey_runtime::output::sorted_keys;
use serde::Serialize;
use std::collections::BTreeMap;

/// A distribution beside its baseline.
#[derive(Clone, Debug)]
pub struct Comparison {
    pub what: String,
    pub measured_label: String,
    pub measured: Summary,
    pub baseline_label: String,
    pub baseline: Summary,
}

/// Reads one percentile of a summary.
pub type Pick = fn(&Summary) -> u64;

/// The percentiles compared, with their names.
pub const PERCENTILES: [(&str, Pick); 4] =
    [("p50", |s| s.p50_ns), ("p99", |s| s.p99_ns), ("p99.9", |s| s.p999_ns), ("max", |s| s.max_ns)];

impl Comparison {
    /// measured / baseline at each of [`PERCENTILES`] (`None` where the baseline is 0 or empty).
    pub fn ratios(&self) -> Vec<Option<f64>> {
        PERCENTILES
            .iter()
            .map(|(_, f)| {
                let (m, b) = (f(&self.measured), f(&self.baseline));
                (b > 0 && self.measured.count > 0).then(|| m as f64 / b as f64)
            })
            .collect()
    }
}

impl From<Comparison> for ComparisonJson {
    fn from(c: Comparison) -> Self {
        let ratio = PERCENTILES.iter().map(|(name, _)| *name).zip(c.ratios()).collect();
        ComparisonJson {
            baseline: Side { label: c.baseline_label, percentiles: c.baseline },
            measured: Side { label: c.measured_label, percentiles: c.measured },
            ratio,
            what: c.what,
        }
    }
}

/// One comparison in `cost.json`. `cost.json`'s structs have their fields in alphabetical order,
/// the order the file has always had (it was a `json!` document, whose keys serde_json sorts);
/// no document fixes another.
#[derive(Debug, Serialize)]
pub struct ComparisonJson {
    pub baseline: Side,
    pub measured: Side,
    /// measured / baseline by percentile name (null where there is no baseline).
    pub ratio: BTreeMap<&'static str, Option<f64>>,
    pub what: String,
}

/// A distribution with its label.
#[derive(Debug, Serialize)]
pub struct Side {
    pub label: String,
    #[serde(serialize_with = "sorted_keys")]
    pub percentiles: Summary,
}

/// How many of `h`'s values are above `limit`.
pub fn count_above(h: &NanosHistogram, limit: u64) -> u64 {
    h.to_counts().iter().filter(|(v, _)| *v > limit).map(|(_, n)| n).sum()
}

/// Every comparison of the phase: lateness, data age, one-way latency polled and woken.
pub fn comparisons(rt: &Realtime) -> Vec<Comparison> {
    let mut out = vec![
        Comparison {
            what: "wake-up lateness".into(),
            measured_label: format!("robots ({} wake-ups)", thousands(rt.lateness.len())),
            measured: Summary::of(&rt.lateness),
            baseline_label: format!("floor: bare threads ({})", thousands(rt.floor.len())),
            baseline: Summary::of(&rt.floor),
        },
        Comparison {
            what: "data age of neighbour states".into(),
            measured_label: format!("robots ({} reads)", thousands(rt.data_age.len())),
            measured: Summary::of(&rt.data_age),
            baseline_label: "perfect schedule".into(),
            baseline: Summary::of(&rt.schedule_age),
        },
    ];
    for wake in [WakeMode::Poll, WakeMode::Event] {
        let find = |t: Transport| rt.latency.iter().find(|l| l.transport == t && l.wake == wake);
        if let (Some(c), Some(raw)) = (find(Transport::Covey), find(Transport::Iceoryx2Raw)) {
            let mode = if wake == WakeMode::Poll { "polled" } else { "woken by an event" };
            out.push(Comparison {
                what: format!("one-way latency, {mode}"),
                measured_label: format!("covey ({} samples)", thousands(c.result.oneway.len())),
                measured: Summary::of(&c.result.oneway),
                baseline_label: format!("bare iceoryx2 ({})", thousands(raw.result.oneway.len())),
                baseline: Summary::of(&raw.result.oneway),
            });
        }
    }
    out
}

/// The robots' counters of the run.
pub fn robots(rt: &Realtime) -> Vec<&ProcessCounters> {
    rt.outcome.counters.iter().filter(|c| c.role == "robot").collect()
}

/// The sum of one counter over the robots.
pub fn total(rt: &Realtime, f: fn(&ProcessCounters) -> u64) -> u64 {
    robots(rt).iter().map(|c| f(c)).sum()
}

/// What took effect, by role: distinct descriptions with how many processes had each.
pub fn applied(rt: &Realtime) -> Vec<(String, Vec<(String, usize)>)> {
    let group = |items: Vec<Option<&RtApplied>>| -> Vec<(String, usize)> {
        let mut out: Vec<(String, usize)> = Vec::new();
        for a in items {
            let d = a.map_or_else(|| "not reported".to_string(), RtApplied::describe);
            match out.iter_mut().find(|(k, _)| *k == d) {
                Some((_, n)) => *n += 1,
                None => out.push((d, 1)),
            }
        }
        out
    };
    let role =
        |r: &str| group(rt.outcome.counters.iter().filter(|c| c.role == r).map(|c| c.rt.as_ref()).collect());
    let mut roles = vec![
        ("robots".to_string(), role("robot")),
        ("oracle".to_string(), role("oracle")),
        ("discovery".to_string(), role("discovery")),
        ("floor threads".to_string(), group(rt.floor_settings.iter().map(Some).collect())),
    ];
    let ends: Vec<Option<&RtApplied>> =
        rt.latency.iter().flat_map(|l| l.result.settings.iter().map(Some)).collect();
    if !ends.is_empty() {
        roles.push(("ping-pong ends".to_string(), group(ends)));
    }
    roles
}

/// How far from the asked time a row may be and still stand for it (rows are recorded every few
/// steps of 0.01 s).
const SAME_TIME_S: f64 = 0.06;

/// The value of `f` in the row of `rows` at time `t` (the nearest, if within [`SAME_TIME_S`]).
pub fn at_time(rows: &[MetricsRow], t: f64, f: fn(&MetricsRow) -> f64) -> Option<f64> {
    rows.iter()
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
        .filter(|r| (r.t - t).abs() <= SAME_TIME_S)
        .map(f)
}

/// `cost.json`: everything the section shows, as numbers. Alphabetical, as [`ComparisonJson`];
/// the machine and the requested settings with their keys sorted too ([`sorted_keys`]).
#[derive(Debug, Serialize)]
pub struct CostJson<'a> {
    pub comparisons: Vec<ComparisonJson>,
    pub convergence: Convergence,
    pub failures: &'a [String],
    pub late_by_more_than_a_period: Late,
    #[serde(serialize_with = "sorted_keys")]
    pub machine: &'a covey_bench::schema::Machine,
    pub rate_hz: f64,
    pub robots: usize,
    pub robots_without_histograms: &'a [u32],
    pub samples: Samples,
    pub settings: Settings<'a>,
    pub steps_held: u64,
    pub steps_without_measurement: u64,
    pub wall_seconds: f64,
}

/// The realtime run's convergence beside the lockstep run's at the same time.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Convergence {
    pub disagreement_end: Option<f64>,
    pub lockstep_disagreement_at_t_end: Option<f64>,
    pub lockstep_param_err_at_t_end: Option<f64>,
    pub param_err_end: Option<f64>,
    pub param_err_start: Option<f64>,
    pub t_end: f64,
}

/// Wake-ups later than a period, robots' and floor's, and what the robots counted.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Late {
    pub floor: u64,
    pub floor_wake_ups: u64,
    pub robot_deadline_misses_counted: u64,
    pub robot_ticks_skipped: u64,
    pub robot_wake_ups: u64,
    pub robots: u64,
}

/// The robots' samples, summed.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Samples {
    pub lost: u64,
    pub received: u64,
    pub rejected: u64,
    pub sent: u64,
}

/// The real-time settings asked for, and what took effect by role.
#[derive(Debug, Serialize)]
pub struct Settings<'a> {
    pub applied: BTreeMap<String, Vec<Applied>>,
    #[serde(serialize_with = "sorted_keys")]
    pub requested: &'a RoleSettings,
}

/// One description of what took effect, with how many processes had it.
#[derive(Clone, Debug, Serialize)]
pub struct Applied {
    pub processes: usize,
    pub settings: String,
}

/// `cost.json` of the realtime phase `rt`, `lockstep` the lockstep run's metric rows.
pub fn json<'a>(rt: &'a Realtime, lockstep: &[MetricsRow]) -> CostJson<'a> {
    let rows = &rt.outcome.report.rows;
    let end_t = rows.last().map_or(0.0, |r| r.t);
    let period_ns = rt.rate.ns();
    let applied = applied(rt)
        .into_iter()
        .map(|(role, list)| {
            (role, list.into_iter().map(|(settings, processes)| Applied { processes, settings }).collect())
        })
        .collect();
    CostJson {
        comparisons: comparisons(rt).into_iter().map(ComparisonJson::from).collect(),
        convergence: Convergence {
            disagreement_end: rows.last().map(|r| r.metrics.disagreement),
            lockstep_disagreement_at_t_end: at_time(lockstep, end_t, |r| r.metrics.disagreement),
            lockstep_param_err_at_t_end: at_time(lockstep, end_t, |r| r.metrics.parameter_error),
            param_err_end: rows.last().map(|r| r.metrics.parameter_error),
            param_err_start: rows.first().map(|r| r.metrics.parameter_error),
            t_end: end_t,
        },
        failures: &rt.failures,
        late_by_more_than_a_period: Late {
            floor: count_above(&rt.floor, period_ns),
            floor_wake_ups: rt.floor.len(),
            robot_deadline_misses_counted: total(rt, |c| c.deadline_misses),
            robot_ticks_skipped: total(rt, |c| c.ticks_skipped),
            robot_wake_ups: rt.lateness.len(),
            robots: count_above(&rt.lateness, period_ns),
        },
        machine: &rt.machine,
        rate_hz: rt.rate.hz(),
        robots: robots(rt).len(),
        robots_without_histograms: &rt.missing,
        samples: Samples {
            lost: total(rt, |c| c.samples_missed),
            received: total(rt, |c| c.samples_received),
            rejected: total(rt, ProcessCounters::rejected_total),
            sent: total(rt, |c| c.samples_sent),
        },
        settings: Settings { applied, requested: &rt.requested },
        steps_held: total(rt, |c| c.steps_held),
        steps_without_measurement: total(rt, |c| c.measurements_missing),
        wall_seconds: rt.outcome.facts.wall_s,
    }
}

/// `12345` -> `12,345`.
pub fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// A duration in the unit that suits it: `850 ns`, `42.1 µs`, `3.20 ms`, `1.05 s`.
pub fn duration(ns: u64) -> String {
    let v = ns as f64;
    if v < 1e3 {
        format!("{ns} ns")
    } else if v < 1e4 {
        format!("{:.2} µs", v / 1e3)
    } else if v < 1e5 {
        format!("{:.1} µs", v / 1e3)
    } else if v < 1e6 {
        format!("{:.0} µs", v / 1e3)
    } else if v < 1e9 {
        format!("{:.2} ms", v / 1e6)
    } else {
        format!("{:.2} s", v / 1e9)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_well() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1000), "1,000");
        assert_eq!(thousands(1_234_567), "1,234,567");
        assert_eq!(duration(850), "850 ns");
        assert_eq!(duration(1_250), "1.25 µs");
        assert_eq!(duration(42_100), "42.1 µs");
        assert_eq!(duration(420_000), "420 µs");
        assert_eq!(duration(3_200_000), "3.20 ms");
    }

    #[test]
    fn ratios_are_per_percentile_and_absent_without_a_baseline() {
        let s = |v: u64| Summary {
            count: 10,
            p50_ns: v,
            p90_ns: v,
            p99_ns: 2 * v,
            p999_ns: 3 * v,
            p9999_ns: 3 * v,
            max_ns: 4 * v,
        };
        let c = Comparison {
            what: "x".into(),
            measured_label: "a".into(),
            measured: s(30),
            baseline_label: "b".into(),
            baseline: s(10),
        };
        assert_eq!(c.ratios(), vec![Some(3.0); 4]);
        let none = Comparison { baseline: Summary::default(), ..c };
        assert_eq!(none.ratios(), vec![None; 4]);
    }

    #[test]
    fn cost_documents_keep_their_alphabetical_order_at_every_level() {
        let s = |v: u64| Summary {
            count: 10,
            p50_ns: v,
            p90_ns: v,
            p99_ns: v,
            p999_ns: v,
            p9999_ns: v,
            max_ns: v,
        };
        let c = Comparison {
            what: "x".into(),
            measured_label: "a".into(),
            measured: s(30),
            baseline_label: "b".into(),
            baseline: Summary::default(),
        };
        let json = ComparisonJson::from(c);
        let text = serde_json::to_string(&json).unwrap();
        // A `serde_json::Value` sorts its keys, as the `json!` document it replaces did.
        let value = serde_json::to_value(&json).unwrap();
        assert_eq!(text, value.to_string());
        assert_eq!(value["ratio"], serde_json::json!({"max": null, "p50": null, "p99": null, "p99.9": null}));
        assert_eq!(value["measured"]["percentiles"]["p999_ns"], 30);
        let late = Late {
            floor: 1,
            floor_wake_ups: 2,
            robot_deadline_misses_counted: 3,
            robot_ticks_skipped: 4,
            robot_wake_ups: 5,
            robots: 6,
        };
        let samples = Samples { lost: 1, received: 2, rejected: 3, sent: 4 };
        let conv = Convergence {
            disagreement_end: None,
            lockstep_disagreement_at_t_end: Some(1.0),
            lockstep_param_err_at_t_end: Some(2.0),
            param_err_end: None,
            param_err_start: Some(3.0),
            t_end: 4.0,
        };
        for text in [
            serde_json::to_string(&late).unwrap(),
            serde_json::to_string(&samples).unwrap(),
            serde_json::to_string(&conv).unwrap(),
            serde_json::to_string(&Applied { processes: 2, settings: "s".into() }).unwrap(),
        ] {
            let sorted = serde_json::from_str::<serde_json::Value>(&text).unwrap().to_string();
            assert_eq!(text, sorted);
        }
    }
}
