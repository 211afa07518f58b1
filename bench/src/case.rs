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

/// What a case reports: percentiles, or (tick rate) a rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Figures {
    Percentiles(Summary),
    /// Lockstep steps per second of a swarm of `robots` processes, over `steps` steps.
    TickRate {
        ticks_per_s: f64,
        robots: usize,
        steps: u64,
    },
}

/// One case.
#[derive(Clone, Debug, PartialEq)]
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

    /// The case as `bench.json` holds it: the common fields, then the percentiles (`count`,
    /// `p50_ns` ... `max_ns`) or, for the tick rate, `count` (steps), `ticks_per_s` and `robots`
    /// (the lockstep swarm's size).
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::json!({
            "metric": self.metric,
            "transport": self.transport,
            "wake": self.wake,
            "fanout": self.fanout,
            "load_robots": self.load_robots,
            "rate_hz": self.rate_hz,
        });
        let map = v.as_object_mut().expect("an object");
        match self.figures {
            Figures::Percentiles(s) => {
                let p = serde_json::to_value(s).expect("percentiles serialise");
                map.extend(p.as_object().expect("an object").clone());
            }
            Figures::TickRate { ticks_per_s, robots, steps } => {
                map.insert("count".into(), steps.into());
                map.insert("ticks_per_s".into(), ticks_per_s.into());
                map.insert("robots".into(), robots.into());
            }
        }
        v
    }

    pub fn summary(&self) -> Option<Summary> {
        match self.figures {
            Figures::Percentiles(s) => Some(s),
            Figures::TickRate { .. } => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_serialise_with_the_schemas_names() {
        let c = Case {
            metric: Metric::LatencyOneway,
            transport: Transport::Iceoryx2Raw,
            wake: WakeMode::Poll,
            fanout: 1,
            load_robots: 20,
            rate_hz: None,
            figures: Figures::Percentiles(Summary { count: 3, ..Default::default() }),
        };
        let v = c.to_json();
        assert_eq!(v["metric"], "latency-oneway");
        assert_eq!(v["transport"], "iceoryx2-raw");
        assert_eq!(v["wake"], "poll");
        assert!(v["rate_hz"].is_null());
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "count",
                "fanout",
                "load_robots",
                "max_ns",
                "metric",
                "p50_ns",
                "p90_ns",
                "p9999_ns",
                "p999_ns",
                "p99_ns",
                "rate_hz",
                "transport",
                "wake"
            ]
        );
        assert_eq!(c.id(), "latency-oneway_iceoryx2-raw_poll_x1_load20");
    }
}
