//! The recording's one foxglove context and its sinks: the MCAP file (`--record`) and the live
//! WebSocket server (`--foxglove`), and the channels every writer of a recording logs to.

use crate::mcap_file::{FileTotals, McapFile};
use crate::schema::{graph_schema, robot_state_schema, REPR_C};
use covey_wire::bytes::{write_graph, write_state};
use covey_wire::{GraphSample, RobotStateSample};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

/// The published JSON schema of `foxglove.SceneUpdate` (vendored, see schemas/README.md).
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("../schemas/SceneUpdate.json");
/// The published JSON schema of `foxglove.Log`.
pub const LOG_SCHEMA: &str = include_str!("../schemas/Log.json");

/// Topics of the display channels (the sample channels' are in docs/RECORDING.md).
pub const SCENE_TOPIC: &str = "/covey/scene";
pub const METRICS_TOPIC: &str = "/covey/metrics";
pub const COUNTERS_TOPIC: &str = "/covey/counters";
pub const LOG_TOPIC: &str = "/covey/log";
pub const RECORDER_TOPIC: &str = "/covey/recorder";

/// Where a recording goes.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Sinks {
    /// `--record FILE.mcap`.
    pub file: Option<PathBuf>,
    /// `--foxglove ADDR:PORT`.
    pub foxglove: Option<String>,
}

impl Sinks {
    pub fn any(&self) -> bool {
        self.file.is_some() || self.foxglove.is_some()
    }
}

/// The `covey.run` metadata record (docs/RECORDING.md).
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetadata {
    pub scenario_json: String,
    /// `simulate`, `lockstep` or `realtime`.
    pub mode: String,
    pub rate_hz: Option<f64>,
}

impl RunMetadata {
    fn record(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("scenario_json".into(), self.scenario_json.clone());
        m.insert("mode".into(), self.mode.clone());
        if let Some(hz) = self.rate_hz {
            m.insert("rate_hz".into(), format!("{hz}"));
        }
        m.insert("layout_version".into(), covey_wire::LAYOUT_VERSION.to_string());
        m.insert("covey_version".into(), env!("CARGO_PKG_VERSION").to_string());
        m
    }
}

/// A recording: its context, sinks and channels.
pub struct Recording {
    context: Arc<Context>,
    file: Option<Arc<McapFile>>,
    server: Option<WebSocketServerHandle>,
    states: Vec<Arc<RawChannel>>,
    graph: Arc<RawChannel>,
    pub scene: Arc<RawChannel>,
    pub metrics: Arc<RawChannel>,
    pub counters: Arc<RawChannel>,
    pub log: Arc<RawChannel>,
    pub recorder: Arc<RawChannel>,
    buf: Vec<u8>,
}

fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema: Schema,
    encoding: &str,
) -> Result<Arc<RawChannel>, String> {
    ctx.channel_builder(topic)
        .schema(schema)
        .message_encoding(encoding)
        .build_raw()
        .map_err(|e| format!("cannot open the channel {topic}: {e}"))
}

fn json_schema(name: &str, text: &str) -> Schema {
    Schema::new(name, "jsonschema", text.as_bytes().to_vec())
}

/// A JSON schema that says only that the message is an object of numbers and strings (the
/// metrics and counters: Foxglove reads the fields from the messages).
fn object_schema(title: &str) -> Schema {
    json_schema(title, &format!("{{\"title\":\"{title}\",\"type\":\"object\"}}"))
}

fn address(addr: &str) -> Result<(String, u16), String> {
    let (host, port) =
        addr.rsplit_once(':').ok_or_else(|| format!("--foxglove {addr}: expected ADDR:PORT"))?;
    let port = port.parse().map_err(|_| format!("--foxglove {addr}: {port} is not a port number"))?;
    Ok((host.trim_matches(['[', ']']).to_string(), port))
}

impl Recording {
    /// Opens the sinks and the channels of a run of `robots` robots, and writes `covey.run`.
    ///
    /// # Errors
    /// The file cannot be created, the server cannot bind, or a channel cannot be opened.
    pub fn open(sinks: &Sinks, robots: usize, run: &RunMetadata) -> Result<Recording, String> {
        let context = Context::new();
        let file = match &sinks.file {
            Some(path) => {
                let f = Arc::new(McapFile::create(path)?);
                f.metadata("covey.run", run.record())?;
                context.add_sink(f.clone());
                Some(f)
            }
            None => None,
        };
        let server = match &sinks.foxglove {
            Some(addr) => {
                let (host, port) = address(addr)?;
                let handle = context
                    .websocket_server()
                    .name("covey")
                    .bind(host, port)
                    .start_blocking()
                    .map_err(|e| format!("cannot serve Foxglove on {addr}: {e}"))?;
                Some(handle)
            }
            None => None,
        };
        let state_schema = Schema::new("covey::RobotStateSample", REPR_C, robot_state_schema().into_bytes());
        let states = (0..robots)
            .map(|i| channel(&context, &format!("/covey/robot/{i}/state"), state_schema.clone(), REPR_C))
            .collect::<Result<Vec<_>, _>>()?;
        let graph = channel(
            &context,
            "/covey/graph",
            Schema::new("covey::GraphSample", REPR_C, graph_schema().into_bytes()),
            REPR_C,
        )?;
        Ok(Recording {
            scene: channel(
                &context,
                SCENE_TOPIC,
                json_schema("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
                "json",
            )?,
            metrics: channel(&context, METRICS_TOPIC, object_schema("covey.Metrics"), "json")?,
            counters: channel(&context, COUNTERS_TOPIC, object_schema("covey.Counters"), "json")?,
            log: channel(&context, LOG_TOPIC, json_schema("foxglove.Log", LOG_SCHEMA), "json")?,
            recorder: channel(&context, RECORDER_TOPIC, object_schema("covey.Recorder"), "json")?,
            context,
            file,
            server,
            states,
            graph,
            buf: Vec::with_capacity(std::mem::size_of::<GraphSample>()),
        })
    }

    /// The port the live server listens on.
    pub fn foxglove_port(&self) -> Option<u16> {
        self.server.as_ref().map(WebSocketServerHandle::port)
    }

    /// Logs robot `s.robot_id`'s state at `log_time_ns` (CLOCK_REALTIME).
    pub fn state(&mut self, s: &RobotStateSample, log_time_ns: u64) {
        if let Some(ch) = self.states.get(s.robot_id as usize) {
            write_state(s, &mut self.buf);
            ch.log_with_meta(&self.buf, PartialMetadata::with_log_time(log_time_ns));
        }
    }

    /// Logs a graph at `log_time_ns`.
    pub fn graph(&mut self, g: &GraphSample, log_time_ns: u64) {
        write_graph(g, &mut self.buf);
        self.graph.log_with_meta(&self.buf, PartialMetadata::with_log_time(log_time_ns));
    }

    /// Logs a JSON message on `channel` at `log_time_ns`.
    pub fn json(channel: &RawChannel, value: &impl serde::Serialize, log_time_ns: u64) {
        if channel.has_sinks() {
            let text = serde_json::to_vec(value).expect("a display message serialises");
            channel.log_with_meta(&text, PartialMetadata::with_log_time(log_time_ns));
        }
    }

    /// Whether anyone listens to `channel` (the server's clients subscribe per channel).
    pub fn wanted(channel: &RawChannel) -> bool {
        channel.has_sinks()
    }

    /// Stops the server and finishes the file (chunk index and summary).
    ///
    /// # Errors
    /// The file could not be finished.
    pub fn finish(mut self) -> Result<Option<FileTotals>, String> {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
        let totals = match self.file.take() {
            Some(f) => {
                self.context.remove_sink(foxglove::Sink::id(f.as_ref()));
                Some(f.finish()?)
            }
            None => None,
        };
        Ok(totals)
    }
}
