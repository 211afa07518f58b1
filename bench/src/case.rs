//! One measured case of `bench.json`: what was measured, over which transport, woken how, under
//! which load, and its percentiles.

use crate::stats::Summary;
use serde::{Deserialize, Serialize};

/// What a case measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Metric {
    LatencyOneway,
    LatencyRtt,
    Jitter,
    DataAge,
    TickRate,
}

/// The path a measurement goes through.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// covey's own layers: `Links`, the state publisher, the subscriber set-up and the receiver's
    /// `covey_wire` checks.
    Covey,
    /// A bare iceoryx2 node, service, publisher and subscriber with the same payload type.
    #[serde(rename = "iceoryx2-raw")]
    Iceoryx2Raw,
    /// Unix domain datagram socket.
    Uds,
    /// UDP on loopback.
    Udp,
    /// A crossbeam channel between two threads of one process.
    Crossbeam,
    /// A bare periodic thread on absolute deadlines.
    BareThread,
    /// rt-tests' cyclictest.
    Cyclictest,
}

/// How the receiver (or the periodic loop) waits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WakeMode {
    /// Spins on a non-blocking receive.
    Poll,
    /// Blocks and is woken: an iceoryx2 event, a blocking socket receive, a blocking channel receive.
    Event,
    /// Sleeps until an absolute deadline (jitter).
    Timer,
}

impl Metric {
    pub const ALL: [Metric; 5] =
        [Metric::LatencyOneway, Metric::LatencyRtt, Metric::Jitter, Metric::DataAge, Metric::TickRate];

    pub fn label(self) -> &'static str {
        match self {
            Metric::LatencyOneway => "latency-oneway",
            Metric::LatencyRtt => "latency-rtt",
            Metric::Jitter => "jitter",
            Metric::DataAge => "data-age",
            Metric::TickRate => "tick-rate",
        }
    }
}

impl Transport {
    pub fn label(self) -> &'static str {
        match self {
            Transport::Covey => "covey",
            Transport::Iceoryx2Raw => "iceoryx2-raw",
            Transport::Uds => "uds",
            Transport::Udp => "udp",
            Transport::Crossbeam => "crossbeam",
            Transport::BareThread => "bare-thread",
            Transport::Cyclictest => "cyclictest",
        }
    }
}

impl WakeMode {
    pub fn label(self) -> &'static str {
        match self {
            WakeMode::Poll => "poll",
            WakeMode::Event => "event",
            WakeMode::Timer => "timer",
        }
    }
}

/// What identifies a case (everything but its figures).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Key {
    pub metric: Metric,
    pub transport: Transport,
    pub wake: WakeMode,
    pub fanout: u32,
    pub load_robots: usize,
    pub rate_hz: Option<f64>,
}

impl Key {
    pub fn new(
        metric: Metric,
        transport: Transport,
        wake: WakeMode,
        fanout: u32,
        load_robots: usize,
        rate_hz: Option<f64>,
    ) -> Key {
        Key { metric, transport, wake, fanout, load_robots, rate_hz }
    }

    /// The case of this key with these figures.
    pub fn with(self, figures: Figures) -> Case {
        Case {
            metric: self.metric,
            transport: self.transport,
            wake: self.wake,
            fanout: self.fanout,
            load_robots: self.load_robots,
            rate_hz: self.rate_hz,
            figures,
        }
    }

    /// Whether `case` has this key.
    pub fn matches(&self, case: &Case) -> bool {
        case.metric == self.metric
            && case.transport == self.transport
            && case.wake == self.wake
            && case.fanout == self.fanout
            && case.load_robots == self.load_robots
            && case.rate_hz == self.rate_hz
    }
}

/// What a case reports: percentiles, or (tick rate) a rate. In `bench.json` its fields follow
/// the case's own.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Figures {
    Percentiles(Summary),
    /// Lockstep steps per second of a swarm of `robots` processes, over `steps` steps.
    TickRate {
        #[serde(rename = "count")]
        steps: u64,
        ticks_per_s: f64,
        robots: usize,
    },
}

/// One case, as `bench.json` holds it: the common fields, then the percentiles (`count`,
/// `p50_ns` ... `max_ns`) or, for the tick rate, `count` (steps), `ticks_per_s` and `robots`
/// (the lockstep swarm's size).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Case {
    pub metric: Metric,
    pub transport: Transport,
    pub wake: WakeMode,
    /// Receivers per publish (1 unless fanned out).
    pub fanout: u32,
    /// Robot processes of the realtime load swarm running meanwhile (0: idle).
    pub load_robots: usize,
    /// Loop rate (jitter, data age), or `None`.
    pub rate_hz: Option<f64>,
    #[serde(flatten)]
    pub figures: Figures,
}

impl Case {
    /// A file-name-safe identifier, unique within a run.
    pub fn id(&self) -> String {
        let rate = self.rate_hz.map(|r| format!("_{r}hz")).unwrap_or_default();
        let robots = match self.figures {
            Figures::TickRate { robots, .. } => format!("_{robots}robots"),
            Figures::Percentiles(_) => String::new(),
        };
        format!(
            "{}_{}_{}_x{}{rate}{robots}_load{}",
            self.metric.label(),
            self.transport.label(),
            self.wake.label(),
            self.fanout,
            self.load_robots
        )
    }

    pub fn summary(&self) -> Option<Summary> {
        match self.figures {
            Figures::Percentiles(s) => Some(s),
            Figures::TickRate { .. } => None,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The fields of `value`'s JSON object, in the order the file holds them (read off the
    /// pretty form, where they alone are indented by two spaces).
    pub(crate) fn fields_in_order(value: &impl Serialize) -> Vec<String> {
        let text = serde_json::to_string_pretty(value).unwrap();
        text.lines()
            .filter_map(|l| l.strip_prefix("  \""))
            .filter_map(|l| l.split_once("\":").map(|(k, _)| k.to_string()))
            .collect()
    }

    #[test]
    fn cases_serialise_with_the_schemas_names_in_its_order() {
        let c = Case {
            metric: Metric::LatencyOneway,
            transport: Transport::Iceoryx2Raw,
            wake: WakeMode::Poll,
            fanout: 1,
            load_robots: 20,
            rate_hz: None,
            figures: Figures::Percentiles(Summary { count: 3, ..Default::default() }),
        };
        let v = serde_json::to_value(&c).unwrap();
        assert_eq!(v["metric"], "latency-oneway");
        assert_eq!(v["transport"], "iceoryx2-raw");
        assert_eq!(v["wake"], "poll");
        assert!(v["rate_hz"].is_null());
        assert_eq!(v["count"], 3);
        assert_eq!(
            fields_in_order(&c),
            [
                "metric",
                "transport",
                "wake",
                "fanout",
                "load_robots",
                "rate_hz",
                "count",
                "p50_ns",
                "p90_ns",
                "p99_ns",
                "p999_ns",
                "p9999_ns",
                "max_ns"
            ]
        );
        assert_eq!(c.id(), "latency-oneway_iceoryx2-raw_poll_x1_load20");
        let tick = Case {
            metric: Metric::TickRate,
            transport: Transport::Covey,
            wake: WakeMode::Event,
            figures: Figures::TickRate { steps: 200, ticks_per_s: 812.5, robots: 20 },
            ..c
        };
        let tick_keys = ["metric", "transport", "wake", "fanout", "load_robots", "rate_hz"];
        let tick_keys: Vec<&str> = tick_keys.into_iter().chain(["count", "ticks_per_s", "robots"]).collect();
        assert_eq!(fields_in_order(&tick), tick_keys);
        let v = serde_json::to_value(&tick).unwrap();
        assert_eq!(
            (v["count"].as_u64(), v["ticks_per_s"].as_f64(), v["robots"].as_u64()),
            (Some(200), Some(812.5), Some(20))
        );
        assert_eq!(tick.id(), "tick-rate_covey_event_x1_20robots_load20");
    }
}
