//! The recorder process (`covey recorder`): subscribes to every robot's state and to the graph
//! the way discovery does (no publisher slot, no part in the lockstep's wake-ups), hands every
//! sample to a writer thread with its CLOCK_REALTIME arrival time, and stops at the run's end or
//! on SIGINT/SIGTERM, finishing the file either way. In lockstep it marks each graph it takes on
//! the run's barrier page, and discovery holds graph k until graph k-1 is marked, so a recorder
//! that falls behind slows the swarm instead of losing samples (its buffers hold two graphs and
//! eight states, and no robot gets more than a step ahead of the newest graph).

use crate::outputs::{Recording, RunMetadata, Sinks};
use crate::writer::{Arrival, Writer, WriterConfig, QUEUE};
use covey_node::counters::SequenceTracker;
use covey_node::links::Links;
use covey_node::rt::{self, Priority, RtSettings};
use covey_node::{Mode, RunSpec};
use covey_wire::{MAX_ROBOTS, STATE_FINISHED};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Why the recorder stopped.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("recorder: {0}")]
    Setup(String),
    #[error("recorder: {0}")]
    Link(#[from] covey_node::links::LinkError),
    #[error("recorder: cannot install the signal handlers: {0}")]
    Signals(std::io::Error),
    #[error("recorder: {0}")]
    Finish(String),
}

/// CLOCK_REALTIME now, ns.
pub fn realtime_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The receiving loop's settings: the run's for the recorder (a rehearsal manifest's
/// `[process.recorder]`), else one SCHED_FIFO level above the robots' (level 1 if they are not
/// FIFO, which still puts it before every ordinary process).
fn receive_settings(spec: &RunSpec) -> RtSettings {
    if let Some(s) = &spec.settings.recorder {
        return s.clone();
    }
    let priority = match spec.settings.robot.priority {
        Priority::Fifo(level) => Priority::Fifo((level + 1).min(99)),
        Priority::Inherit | Priority::Nice(_) => Priority::Fifo(1),
    };
    RtSettings { priority, ..RtSettings::default() }
}

/// `recorder.json`: the recorder's account and what took effect of its receiving loop's
/// settings (read back as every role's `rt`).
#[derive(serde::Serialize)]
struct Account<'a> {
    #[serde(flatten)]
    report: &'a crate::writer::RecorderReport,
    rt: &'a rt::RtApplied,
}

/// Realtime: the pause between two looks over every subscription, a quarter of the robots'
/// period (from 200 us to 10 ms): a subscriber holds 8 states and 2 graphs.
fn realtime_look(rate_hz: f64) -> Duration {
    Duration::from_secs_f64(0.25 / rate_hz).clamp(Duration::from_micros(200), Duration::from_millis(10))
}

/// The recording's file for incarnation `n`: the file itself for the first start, and
/// `<stem>-<n>.mcap` beside it for a restarted recorder (the first file stays whole).
pub fn file_for(sinks: &Sinks, incarnation: u32) -> Sinks {
    let mut s = sinks.clone();
    if incarnation > 0 {
        s.file = s.file.map(|f| {
            let stem = f.file_stem().map(|x| x.to_string_lossy().into_owned()).unwrap_or_default();
            f.with_file_name(format!("{stem}-{incarnation}.mcap"))
        });
        // A restarted recorder does not take the port its predecessor may still hold.
        s.foxglove = None;
    }
    s
}

/// Records the run of `spec_path` into `sinks` until its end or a stop request.
///
/// # Errors
/// The spec cannot be read, a port, the file or the server cannot be opened, or the file cannot
/// be finished.
pub fn record_run(
    spec_path: &Path,
    sinks: &Sinks,
    incarnation: u32,
    display_hz: f64,
) -> Result<(), RecorderError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(RecorderError::Signals)?;
    }
    let spec = RunSpec::load(spec_path).map_err(RecorderError::Setup)?;
    let scenario = spec.scenario().map_err(|e| RecorderError::Setup(e.to_string()))?;
    let n = scenario.robots();
    if n > MAX_ROBOTS {
        return Err(RecorderError::Setup(format!("{n} robots: a graph holds at most {MAX_ROBOTS}")));
    }
    let sinks = file_for(sinks, incarnation);
    let run = RunMetadata {
        scenario_json: serde_json::to_string(&spec.scenario)
            .map_err(|e| RecorderError::Setup(e.to_string()))?,
        mode: match spec.mode {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
        .to_string(),
        rate_hz: Some(spec.rate.hz()),
    };
    let recording = Recording::open(&sinks, n, &run).map_err(RecorderError::Setup)?;
    let links = Links::open(&spec.prefix(), n, "recorder")?;
    let mut subs = Vec::with_capacity(n);
    for id in 0..n as u32 {
        subs.push(links.state_subscriber(id)?);
    }
    // The graphs' copy for the recorder, whose buffer holds 32 (the robots' subscriptions hold
    // 2, and a graph lost there was the recorder's one loss at 500 robots).
    let graph_sub = links.graph_tap_subscriber()?;
    let barrier = match spec.mode {
        Mode::Lockstep => Some(links.lockstep_barrier()?),
        Mode::Realtime => None,
    };
    if let Some(b) = &barrier {
        b.attach_recorder();
    }
    let config = WriterConfig::new(&scenario, spec.mode, display_hz, spec.dir.clone());
    let (writer, queue) = Writer::spawn(recording, scenario, config).map_err(RecorderError::Setup)?;
    // The receiving loop is what must keep up (the writer has its queue): by default it runs a
    // SCHED_FIFO level above the robots where permitted (the writer thread, made already, stays
    // as it was), so that hundreds of runnable robots do not hold it off past its buffers. A
    // look is short.
    let receiving = rt::apply(&receive_settings(&spec));
    eprintln!("recorder: receiving loop at {}", receiving.describe());
    spec.handshake("recorder").map_err(RecorderError::Setup)?;

    let mut sequences = vec![SequenceTracker::default(); n];
    let mut graph_sequence = SequenceTracker::default();
    let mut finished = vec![false; n];
    let mut lost = 0u64;
    let mut queue_full = 0u64;
    let mut ended_at: Option<std::time::Instant> = None;
    let realtime_look = realtime_look(spec.rate.hz());
    let send = |a: Arrival, queue_full: &mut u64| {
        if queue.len() >= QUEUE || queue.send(a).is_err() {
            *queue_full += 1;
        }
    };
    loop {
        let mut got = 0usize;
        for (id, sub) in subs.iter().enumerate() {
            while let Ok(Some(sample)) = sub.receive() {
                let s = *sample.payload();
                drop(sample);
                got += 1;
                lost += sequences[id].observe(s.sequence);
                finished[id] |= s.flags & STATE_FINISHED != 0;
                send(Arrival::State(s, realtime_ns()), &mut queue_full);
            }
        }
        while let Ok(Some(sample)) = graph_sub.receive() {
            let g = Box::new(*sample.payload());
            drop(sample);
            got += 1;
            lost += graph_sequence.observe(g.sequence);
            if let Some(b) = &barrier {
                b.recorded(g.epoch);
            }
            send(Arrival::Graph(g, realtime_ns()), &mut queue_full);
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if ended_at.is_none() && finished.iter().all(|&f| f) {
            ended_at = Some(std::time::Instant::now());
        }
        // After every robot's last sample, a last look for the graph that follows it.
        if ended_at.is_some_and(|t| t.elapsed() > Duration::from_millis(200)) {
            break;
        }
        // Lockstep: the swarm waits for the recorder's graph mark, so it looks again soon.
        // Realtime: samples arrive all the time (the robots' phases are spread), so "sleep when
        // nothing came" never slept and the looks over every subscription took most of a core
        // at 200 robots; a look every quarter period is enough for buffers of 8 states and 2
        // graphs.
        match barrier {
            Some(_) if got > 0 => {}
            Some(_) => std::thread::sleep(Duration::from_micros(200)),
            None => std::thread::sleep(realtime_look),
        }
    }
    let _ = queue.send(Arrival::End { lost, queue_full });
    drop(queue);
    let report = writer
        .join()
        .map_err(|_| RecorderError::Finish("the writer thread panicked".into()))?
        .map_err(RecorderError::Finish)?;
    eprintln!("recorder: {report}");
    // The account, beside the other processes' counters (samples lost are a failure of the run).
    let json = serde_json::to_string_pretty(&Account { report: &report, rt: &receiving })
        .expect("the report serialises");
    std::fs::write(spec.counters_path("recorder"), json + "\n")
        .map_err(|e| RecorderError::Finish(format!("cannot write recorder.json: {e}")))?;
    Ok(())
}
