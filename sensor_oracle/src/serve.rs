//! Answering: one request checked and answered ([`Answerer`]), a shard's queue drained, and the
//! realtime service, where worker threads share the shards and poll them at a tenth of the
//! robots' period ([`poll_ns`]).
//!
//! Why shards (`covey_node::links::oracle_shards`): inside iceoryx2 0.10 a server's receive walks
//! its clients' connections to find a request, and every response it loans and sends walks them
//! again to reclaim returned chunks. With one service for every robot a request cost ~100 us at
//! 500 robots, nearly none of it phi; a shard of at most 32 robots costs a few microseconds.
//! Why threads in one process rather than oracle processes: the truth is loaded once and stays in
//! one process, the launcher, the supervisor's restart and the lockstep wake see one oracle, and
//! a second thread is only worth its wake-ups where a core is free (`COVEY_ORACLE_THREADS`; the
//! measured choice is in docs/BENCHMARKS.md, "Capacity").

use covey_core::{Point, Region};
use covey_node::clock::{monotonic_ns, sleep_until};
use covey_node::counters::{NanosHistogram, ProcessCounters};
use covey_node::heartbeat::{Heartbeat, HeartbeatWriter};
use covey_node::links::{LinkError, Links, OracleServer};
use covey_node::measure::SensorModel;
use covey_wire::{MeasurementResponse, MeasurementStatus};
use iceoryx2::service::Service;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Opens the server of every shard of a run of `robots`, the last one last (robots take its
/// server as the sign that the oracle is up).
///
/// # Errors
/// A shard's server cannot be opened.
pub fn open_servers<S: Service>(
    links: &Links<S>,
    robots: usize,
    requests: usize,
) -> Result<Vec<OracleServer<S>>, LinkError> {
    (0..covey_node::links::oracle_shards(robots)).map(|s| links.oracle_server_for(s, requests)).collect()
}

/// Checks and answers requests: the truth, the region and the run's size.
pub struct Answerer<'a> {
    pub sensor: SensorModel<'a>,
    pub region: &'a Region,
    pub robots: usize,
}

impl Answerer<'_> {
    /// Answers every request queued on `server`, counting into `counters` and `tally`; calls
    /// `answered` with each answered request's robot id. Returns how many were answered.
    pub fn drain<S: Service>(
        &self,
        server: &OracleServer<S>,
        counters: &mut ProcessCounters,
        tally: &Tally,
        mut answered: impl FnMut(u32),
    ) -> u64 {
        let mut n = 0;
        loop {
            let request = match server.receive() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(_) => {
                    // A client's connection could not be set up (a dead robot's, mid clean-up):
                    // iceoryx2 refuses every receive until it is; counted, tried again next poll.
                    counters.reject("receive refused (a client connection failed)");
                    tally.rejected.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            };
            let req = *request.payload();
            counters.samples_received += 1;
            tally.received.fetch_add(1, Ordering::Relaxed);
            let status = req.check(self.region, self.robots);
            let value = if status == MeasurementStatus::Ok {
                self.sensor.measure(Point::new(req.position[0], req.position[1]), req.robot_id, req.step)
            } else {
                counters.oracle_errors += 1;
                tally.rejected.fetch_add(1, Ordering::Relaxed);
                counters.reject(format_args!("{status:?}"));
                f64::NAN
            };
            if request.send_copy(MeasurementResponse::new(&req, status, value)).is_ok() {
                counters.samples_sent += 1;
                counters.steps += 1;
                n += 1;
            }
            drop(request);
            answered(req.robot_id);
        }
        tally.answered.fetch_add(n, Ordering::Relaxed);
        n
    }
}

/// What the workers count together, for the heartbeat (read by the first worker).
#[derive(Debug, Default)]
pub struct Tally {
    pub answered: AtomicU64,
    pub received: AtomicU64,
    /// Requests answered with an error status, and receives iceoryx2 refused.
    pub rejected: AtomicU64,
}

/// The realtime poll's bounds (see [`poll_ns`]).
const POLL_MIN_NS: u64 = 250_000;
const POLL_MAX_NS: u64 = 50_000_000;

/// How often the realtime workers drain their shards, for robots ticking every `period_ns`: a
/// tenth of the period (within 0.25-50 ms). A robot sends its request at the end of a tick and
/// takes the answer at its next one, a period later, so an answer within a tenth of it leaves
/// nine tenths for the oracle's own stalls. Each poll is a wake-up of the oracle (about 50 us of
/// CPU on this machine, docs/BENCHMARKS.md) and a walk of every shard's client connections
/// whether or not a request waits: polling every millisecond whatever the rate spent 1,000 of
/// them a second at 20 Hz where 200 do.
pub fn poll_ns(period_ns: u64) -> u64 {
    (period_ns / 10).clamp(POLL_MIN_NS, POLL_MAX_NS)
}
/// The oracle beats about once a second.
pub const BEAT_NS: u64 = 1_000_000_000;

/// The worker threads: `COVEY_ORACLE_THREADS` if set (1 to the shards), else one.
///
/// # Errors
/// The variable is set but not a thread count.
pub fn threads(shards: usize) -> Result<usize, String> {
    match std::env::var("COVEY_ORACLE_THREADS") {
        Err(_) => Ok(1),
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(n) if n >= 1 => Ok(n.min(shards)),
            _ => Err(format!("COVEY_ORACLE_THREADS={v} is not a thread count (1 or more)")),
        },
    }
}

/// How the realtime service polls: `workers` threads, each draining its shards every `poll_ns`
/// ([`poll_ns`]).
#[derive(Debug, Clone, Copy)]
pub struct Polling {
    pub workers: usize,
    pub poll_ns: u64,
}

/// Serves realtime robots until `stop`: `polling.workers` threads, worker w polling the shards
/// w, w + workers, ... every `polling.poll_ns`; the first beats. The workers' counts end in
/// `counters`, the polls' lateness in its `wake_lateness` and a poll's work in its `tick_work`.
pub fn realtime(
    servers: &[OracleServer],
    answerer: &Answerer<'_>,
    polling: Polling,
    stop: &AtomicBool,
    counters: &mut ProcessCounters,
    beats: Option<&mut HeartbeatWriter>,
) {
    let tally = Tally::default();
    let (pid, tally_ref) = (counters.pid, &tally);
    let per_worker: Vec<(ProcessCounters, NanosHistogram, NanosHistogram)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..polling.workers)
            .map(|w| scope.spawn(move || poll(servers, w, polling, answerer, stop, tally_ref, None, pid)))
            .collect();
        let mut all = vec![poll(servers, 0, polling, answerer, stop, tally_ref, beats, pid)];
        all.extend(handles.into_iter().filter_map(|h| h.join().ok()));
        all
    });
    let (mut lateness, mut work) = (NanosHistogram::default(), NanosHistogram::default());
    for (mut c, l, w) in per_worker {
        c.settle_rejections();
        counters.steps += c.steps;
        counters.samples_received += c.samples_received;
        counters.samples_sent += c.samples_sent;
        counters.oracle_errors += c.oracle_errors;
        for (reason, n) in c.samples_rejected {
            *counters.samples_rejected.entry(reason).or_default() += n;
        }
        lateness.add(&l);
        work.add(&w);
    }
    counters.wake_lateness = lateness.summary();
    counters.tick_work = work.summary();
}

/// One worker: its shards (`first`, then every `polling.workers`th) drained once every
/// `polling.poll_ns` on absolute deadlines (a late poll is recorded, never made up for), the
/// heartbeat if it has the writer.
#[allow(clippy::too_many_arguments)]
fn poll(
    servers: &[OracleServer],
    first: usize,
    polling: Polling,
    answerer: &Answerer<'_>,
    stop: &AtomicBool,
    tally: &Tally,
    mut beats: Option<&mut HeartbeatWriter>,
    pid: u32,
) -> (ProcessCounters, NanosHistogram, NanosHistogram) {
    let mut c = ProcessCounters::new("oracle", None);
    let (mut lateness, mut work) = (NanosHistogram::default(), NanosHistogram::default());
    let mut due = monotonic_ns();
    let mut last_beat = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let woke = monotonic_ns();
        lateness.record(woke.saturating_sub(due));
        for server in servers.iter().skip(first).step_by(polling.workers) {
            answerer.drain(server, &mut c, tally, |_| {});
        }
        let now = monotonic_ns();
        work.record(now.saturating_sub(woke));
        if let Some(w) = beats.as_deref_mut() {
            if now >= last_beat + BEAT_NS {
                last_beat = now;
                let _ = w.write(&beat(pid, tally, now));
            }
        }
        due = (due + polling.poll_ns).max(now);
        sleep_until(due);
    }
    if let Some(w) = beats {
        let _ = w.write(&beat(pid, tally, monotonic_ns()));
    }
    (c, lateness, work)
}

/// The oracle's heartbeat from the workers' tally.
pub fn beat(pid: u32, tally: &Tally, now: u64) -> Heartbeat {
    let answered = tally.answered.load(Ordering::Relaxed);
    Heartbeat {
        time_ns: now,
        pid,
        steps: answered,
        tick: answered,
        samples_sent: answered,
        samples_received: tally.received.load(Ordering::Relaxed),
        samples_rejected: tally.rejected.load(Ordering::Relaxed),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::poll_ns;

    #[test]
    fn the_poll_is_a_tenth_of_the_period_within_its_bounds() {
        assert_eq!(poll_ns(50_000_000), 5_000_000, "20 Hz");
        assert_eq!(poll_ns(10_000_000), 1_000_000, "100 Hz");
        assert_eq!(poll_ns(1_000_000), 250_000, "1 kHz: the floor");
        assert_eq!(poll_ns(10_000_000_000), 50_000_000, "0.1 Hz: the ceiling");
    }
}
