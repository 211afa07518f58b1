//! A covey recording opened and checked against docs/RECORDING.md: the MCAP magic, the summary,
//! the `covey.run` metadata (scenario, mode, rate, layout version) and the schemas of the state
//! and graph channels; then its messages, streamed in file order.

use super::ReplayError;
use covey_core::{ParamVector, Point, RobotState};
use covey_node::scenario::{Overrides, Scenario, ScenarioFile};
use covey_node::spec::Period;
use covey_node::Mode;
use covey_wire::bytes::{self, GRAPH_BYTES, STATE_BYTES};
use covey_wire::{LAYOUT_VERSION, MAGIC};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The metadata record every covey recording has.
pub const RUN_METADATA: &str = "covey.run";
/// Schema and message encoding of covey's samples: the `#[repr(C)]` bytes, little-endian.
pub const ENCODING: &str = "covey-repr-c";
pub const STATE_SCHEMA: &str = "covey::RobotStateSample";
pub const GRAPH_SCHEMA: &str = "covey::GraphSample";
pub const GRAPH_TOPIC: &str = "/covey/graph";
/// The processes' counters about once a second (JSON rows, from their beats), if recorded.
pub const COUNTERS_TOPIC: &str = "/covey/counters";

/// The channel of robot `id`'s state.
pub fn state_topic(id: u32) -> String {
    format!("/covey/robot/{id}/state")
}

/// How the recorded run kept time (`mode` of `covey.run`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordedMode {
    Simulate,
    Lockstep,
    Realtime,
}

impl RecordedMode {
    pub fn name(self) -> &'static str {
        match self {
            RecordedMode::Simulate => "simulate",
            RecordedMode::Lockstep => "lockstep",
            RecordedMode::Realtime => "realtime",
        }
    }

    /// The run mode a replay's run folder names: a simulation steps as lockstep does.
    pub fn run_mode(self) -> Mode {
        match self {
            RecordedMode::Realtime => Mode::Realtime,
            RecordedMode::Simulate | RecordedMode::Lockstep => Mode::Lockstep,
        }
    }
}

/// Which of covey's channels a message is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    State(u32),
    Graph,
    /// `/covey/counters` in JSON: what the replay's beats take their counters from.
    Counters,
}

/// One recorded sample.
#[derive(Clone, Debug)]
pub struct Recorded {
    /// CLOCK_REALTIME ns at which the recorder received it.
    pub log_time: u64,
    pub topic: Topic,
    /// The sample's bytes, checked to be a sample of its channel's type at this layout.
    pub data: Vec<u8>,
}

/// A recording, checked.
#[derive(Debug)]
pub struct Recording {
    pub path: PathBuf,
    /// The scenario as recorded (overrides applied), and as the run stepped it (a realtime
    /// run's dt is its period).
    pub file: ScenarioFile,
    pub scenario: Scenario,
    pub mode: RecordedMode,
    /// The recorded rate, or 1 / dt for a simulation.
    pub rate: Period,
    pub covey_version: Option<String>,
    channels: HashMap<u16, Topic>,
    /// log_time of the first and last message, from the summary's statistics.
    pub span_ns: Option<(u64, u64)>,
    /// Messages of covey's state and graph channels, from the summary's statistics.
    pub samples: Option<u64>,
    /// The recording has the processes' counters (`/covey/counters`).
    pub has_counters: bool,
}

impl Recording {
    /// Opens `path` and checks that it is a covey recording this covey can replay.
    ///
    /// # Errors
    /// It cannot be read, is not MCAP, lacks its summary or `covey.run`, or was recorded with
    /// another layout or other schemas ([`ReplayError`]: one line naming the file).
    pub fn open(path: &Path) -> Result<Recording, ReplayError> {
        let p = path.display().to_string();
        let io = |e: std::io::Error| ReplayError::Read { path: p.clone(), why: e.to_string() };
        let mut file = File::open(path).map_err(io)?;
        let mut magic = [0u8; 8];
        let got = file.read(&mut magic).map_err(io)?;
        if got < magic.len() || magic != mcap::MAGIC {
            return Err(ReplayError::NotMcap { path: p });
        }
        let mcap_err = |e: mcap::McapError| ReplayError::BadMcap { path: p.clone(), why: e.to_string() };
        let summary = read_summary(&mut file)
            .map_err(mcap_err)?
            .ok_or_else(|| ReplayError::NoSummary { path: p.clone() })?;
        let index = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == RUN_METADATA)
            .ok_or_else(|| ReplayError::NotCovey { path: p.clone() })?;
        let meta = read_metadata(&mut file, index).map_err(mcap_err)?;
        let key = |k: &'static str| {
            meta.get(k).ok_or(ReplayError::Metadata { path: p.clone(), key: k, why: "is missing".into() })
        };
        let bad = |k: &'static str, why: String| ReplayError::Metadata { path: p.clone(), key: k, why };

        let layout: u16 = key("layout_version")?
            .trim()
            .parse()
            .map_err(|_| bad("layout_version", "is not a number".into()))?;
        if layout != LAYOUT_VERSION {
            return Err(ReplayError::Layout { path: p, found: layout });
        }
        let mode = match key("mode")?.as_str() {
            "simulate" => RecordedMode::Simulate,
            "lockstep" => RecordedMode::Lockstep,
            "realtime" => RecordedMode::Realtime,
            other => return Err(bad("mode", format!("is `{other}`, not simulate, lockstep or realtime"))),
        };
        let mut file_sc: ScenarioFile = serde_json::from_str(key("scenario_json")?)
            .map_err(|e| bad("scenario_json", format!("is not a scenario: {e}")))?;
        let recorded = file_sc.clone();
        let rate = match (mode, meta.get("rate_hz")) {
            (RecordedMode::Simulate, _) => None,
            (_, None) => {
                return Err(bad("rate_hz", format!("is missing (a {} run has a rate)", mode.name())))
            }
            (_, Some(r)) => Some(
                r.trim()
                    .parse::<f64>()
                    .ok()
                    .and_then(|hz| Period::from_hz(hz).ok())
                    .ok_or_else(|| bad("rate_hz", format!("`{r}` is not a loop rate")))?,
            ),
        };
        if let (RecordedMode::Realtime, Some(rate)) = (mode, rate) {
            file_sc.time.dt = rate.seconds();
        }
        let scenario = Scenario::new(file_sc, Overrides::default())
            .map_err(|e| bad("scenario_json", format!("is not a valid scenario: {e}")))?;
        let rate = match rate {
            Some(r) => r,
            None => {
                Period::from_hz(1.0 / scenario.params.dt).map_err(|e| bad("scenario_json", e.to_string()))?
            }
        };

        let mut channels = HashMap::new();
        // In channel id order, so that a file with several bad channels is always refused
        // naming the same one (the summary's map has no order).
        let mut in_order: Vec<_> = summary.channels.values().collect();
        in_order.sort_by_key(|ch| ch.id);
        for ch in in_order {
            if ch.topic == COUNTERS_TOPIC && ch.message_encoding == "json" {
                channels.insert(ch.id, Topic::Counters);
                continue;
            }
            let (topic, schema, size) = if ch.topic == GRAPH_TOPIC {
                (Topic::Graph, GRAPH_SCHEMA, GRAPH_BYTES)
            } else if let Some(id) = robot_of(&ch.topic) {
                if id as usize >= scenario.robots() {
                    return Err(ReplayError::Channel {
                        path: p,
                        topic: ch.topic.clone(),
                        why: format!("names a robot the run does not have ({} robots)", scenario.robots()),
                    });
                }
                (Topic::State(id), STATE_SCHEMA, STATE_BYTES)
            } else {
                continue; // scene, metrics, counters, logs: not replayed
            };
            let chan = |why: String| ReplayError::Channel { path: p.clone(), topic: ch.topic.clone(), why };
            let Some(s) = &ch.schema else { return Err(chan("has no schema".into())) };
            if s.name != schema || s.encoding != ENCODING || ch.message_encoding != ENCODING {
                return Err(chan(format!(
                    "has schema `{}` ({}, messages {}), not `{schema}` ({ENCODING})",
                    s.name, s.encoding, ch.message_encoding
                )));
            }
            check_schema_text(&s.data, schema, size).map_err(chan)?;
            channels.insert(ch.id, topic);
        }
        if !channels.values().any(|t| matches!(t, Topic::State(_))) {
            return Err(ReplayError::NoStates { path: p });
        }
        let stats = summary.stats.as_ref();
        let samples = stats.map(|s| {
            let samples = |id: &u16| channels.get(id).is_some_and(|t| *t != Topic::Counters);
            s.channel_message_counts.iter().filter(|(id, _)| samples(id)).map(|(_, n)| n).sum()
        });
        let has_counters = channels.values().any(|t| *t == Topic::Counters);
        Ok(Recording {
            path: path.to_path_buf(),
            file: recorded,
            scenario,
            mode,
            rate,
            covey_version: meta.get("covey_version").cloned(),
            channels,
            span_ns: stats.map(|s| (s.message_start_time, s.message_end_time)),
            samples,
            has_counters,
        })
    }

    /// The recorded samples of covey's state and graph channels (and the counters), in file
    /// order; each state and graph is checked (size, magic, layout version, the robot its channel
    /// names) as it is read.
    ///
    /// # Errors
    /// The file cannot be opened again.
    pub fn samples(&self) -> Result<impl Iterator<Item = Result<Recorded, ReplayError>> + '_, ReplayError> {
        let p = self.path.display().to_string();
        let file =
            File::open(&self.path).map_err(|e| ReplayError::Read { path: p.clone(), why: e.to_string() })?;
        let mut n = 0u64;
        let mut failed = false;
        Ok(mcap::io::MessageReader::new(BufReader::with_capacity(1 << 20, file)).filter_map(move |m| {
            if failed {
                return None;
            }
            n += 1;
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    failed = true;
                    return Some(Err(ReplayError::BadMcap { path: p.clone(), why: e.to_string() }));
                }
            };
            let topic = *self.channels.get(&m.channel.id)?;
            let checked = check_sample(topic, &m.data).map_err(|why| ReplayError::Sample {
                path: p.clone(),
                message: n,
                topic: m.channel.topic.clone(),
                why,
            });
            failed = checked.is_err();
            Some(checked.map(|()| Recorded { log_time: m.log_time, topic, data: m.data.into_owned() }))
        }))
    }

    /// Every robot's recorded states, `[i]` robot i's `(step, state)` in step order (a step
    /// recorded twice counts once, as first recorded): what `covey replay --to` merges.
    ///
    /// # Errors
    /// A sample is not one this run's robots publish.
    pub fn robot_states(&self) -> Result<Vec<Vec<(u64, RobotState)>>, ReplayError> {
        let m = self.scenario.basis.len();
        let mut states = vec![Vec::new(); self.scenario.robots()];
        for rec in self.samples()? {
            let rec = rec?;
            let Topic::State(id) = rec.topic else { continue };
            let s = bytes::state_from(&rec.data).expect("checked to be a state");
            if s.basis_len as usize != m {
                return Err(ReplayError::Sample {
                    path: self.path.display().to_string(),
                    message: 0,
                    topic: state_topic(id),
                    why: format!("a state with {} parameters in a run of {m}", s.basis_len),
                });
            }
            let state = RobotState {
                position: Point::new(s.position[0], s.position[1]),
                estimate: ParamVector::from_slice(&s.estimate[..m]),
            };
            states[id as usize].push((s.step, state));
        }
        for list in &mut states {
            list.sort_by_key(|(step, _)| *step);
            list.dedup_by_key(|(step, _)| *step);
        }
        Ok(states)
    }
}

/// `3` of `/covey/robot/3/state`.
fn robot_of(topic: &str) -> Option<u32> {
    let id = topic.strip_prefix("/covey/robot/")?.strip_suffix("/state")?;
    id.parse().ok().filter(|_| !id.starts_with('+'))
}

/// The schema text names this type, this layout version and this size (docs/RECORDING.md).
fn check_schema_text(data: &[u8], name: &str, size: usize) -> Result<(), String> {
    let text = std::str::from_utf8(data).map_err(|_| "has schema data that is not text".to_string())?;
    let value = |key: &str| text.lines().find_map(|l| l.strip_prefix(key)?.strip_prefix(' ')).map(str::trim);
    let expect = [
        ("covey-repr-c", "1".to_string()),
        ("type", name.to_string()),
        ("layout_version", LAYOUT_VERSION.to_string()),
        ("size", size.to_string()),
        ("endianness", "little-endian".to_string()),
    ];
    for (key, want) in expect {
        match value(key) {
            Some(v) if v == want => {}
            Some(v) => return Err(format!("has a schema whose {key} is {v}, not {want}")),
            None => return Err(format!("has a schema without `{key}`")),
        }
    }
    Ok(())
}

fn check_sample(topic: Topic, data: &[u8]) -> Result<(), String> {
    let (what, size) = match topic {
        Topic::State(_) => ("state", STATE_BYTES),
        Topic::Graph => ("graph", GRAPH_BYTES),
        Topic::Counters => return Ok(()), // JSON, read for what it gives (folder.rs)
    };
    if data.len() != size {
        return Err(format!("{} bytes, not a {what} sample's {size}", data.len()));
    }
    match bytes::header(data) {
        Some((MAGIC, LAYOUT_VERSION)) => {}
        Some((MAGIC, v)) => {
            return Err(format!("a {what} sample of layout version {v}, not {LAYOUT_VERSION}"))
        }
        _ => return Err(format!("not a covey {what} sample (no magic)")),
    }
    if let Topic::State(id) = topic {
        let s = bytes::state_from(data).expect("the size was checked");
        if s.robot_id != id {
            return Err(format!("the state of robot {} on robot {id}'s channel", s.robot_id));
        }
    }
    Ok(())
}

pub(super) fn read_summary(file: &mut File) -> mcap::McapResult<Option<mcap::Summary>> {
    let size = file.metadata()?.len();
    let mut reader = SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(size));
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// The key-value pairs of the metadata record `index` points to.
fn read_metadata(
    file: &mut File,
    index: &mcap::records::MetadataIndex,
) -> mcap::McapResult<std::collections::BTreeMap<String, String>> {
    // A record: opcode (1 byte), body length (8), body.
    const HEAD: u64 = 9;
    if index.length < HEAD || index.length > file.metadata()?.len() {
        return Err(mcap::McapError::BadIndex);
    }
    let mut record = vec![0u8; index.length as usize];
    file.seek(SeekFrom::Start(index.offset))?;
    file.read_exact(&mut record)?;
    match mcap::read::parse_record(record[0], &record[HEAD as usize..])? {
        mcap::records::Record::Metadata(m) => Ok(m.metadata),
        _ => Err(mcap::McapError::BadIndex),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_topics_name_their_robot() {
        assert_eq!(robot_of(&state_topic(12)), Some(12));
        assert_eq!(robot_of("/covey/robot/+1/state"), None);
        assert_eq!(robot_of("/covey/robot/1/scene"), None);
        assert_eq!(robot_of("/covey/graph"), None);
    }

    #[test]
    fn the_schema_text_must_name_this_layout() {
        let text = |v: u16, size: usize| {
            format!(
                "covey-repr-c 1\ntype {STATE_SCHEMA}\nlayout_version {v}\nsize {size}\nendianness little-endian\nfield magic u32 0\n"
            )
        };
        assert_eq!(
            check_schema_text(text(LAYOUT_VERSION, STATE_BYTES).as_bytes(), STATE_SCHEMA, STATE_BYTES),
            Ok(())
        );
        let old =
            check_schema_text(text(LAYOUT_VERSION - 1, STATE_BYTES).as_bytes(), STATE_SCHEMA, STATE_BYTES);
        assert_eq!(
            old.unwrap_err(),
            format!("has a schema whose layout_version is {}, not {LAYOUT_VERSION}", LAYOUT_VERSION - 1)
        );
        assert!(check_schema_text(text(LAYOUT_VERSION, 8).as_bytes(), STATE_SCHEMA, STATE_BYTES)
            .unwrap_err()
            .contains("size is 8"));
        assert!(check_schema_text(b"covey-repr-c 1\n", STATE_SCHEMA, STATE_BYTES)
            .unwrap_err()
            .contains("without `type`"));
    }
}
