//! The supervisor: while a swarm runs, reaps every child as it exits (a killed process must be
//! reaped for iceoryx2 to see it dead), restarts it by the restart policy with backoff, carries
//! out a fault plan, and hands a periodic look at the swarm to an observer (`covey soak` and
//! `covey rehearse` keep their accounts that way). Everything it does is logged, as it happens,
//! to `supervisor-events.jsonl` in the run folder.

use super::faults::{FaultAction, Restart, ScheduledFault};
use super::running::Swarm;
use covey_node::clock::monotonic_ns;
use covey_node::Mode;
use nix::sys::signal::Signal;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::time::Duration;

/// What the supervisor does besides reaping.
#[derive(Clone, Debug)]
pub struct SupervisorOptions {
    pub restart: Restart,
    pub faults: Vec<ScheduledFault>,
    /// How often the observer looks at the swarm.
    pub observe_every: Duration,
    /// The label of the progress display.
    pub label: String,
}

impl Default for SupervisorOptions {
    fn default() -> Self {
        SupervisorOptions {
            restart: Restart::default(),
            faults: Vec::new(),
            observe_every: Duration::from_secs(1),
            label: "covey run".to_string(),
        }
    }
}

/// Something the supervisor did or saw.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SupervisorEvent {
    /// CLOCK_MONOTONIC, ns.
    pub at_ns: u64,
    pub process: String,
    pub pid: u32,
    pub incarnation: u32,
    /// `kill`, `stop`, `cont` (faults); `exit` (reaped); `restart` (spawned again); `ready` (the
    /// restarted process is ready and was told the start); `watchdog` (acted on a heartbeat);
    /// `give-up` (not restarted, see detail).
    pub kind: String,
    pub detail: String,
}

/// Receives a look at the swarm every `observe_every` and once at the end.
pub trait Observer {
    fn observe(&mut self, swarm: &Swarm, events: &[SupervisorEvent], now_ns: u64);
}

impl Observer for () {
    fn observe(&mut self, _: &Swarm, _: &[SupervisorEvent], _: u64) {}
}

#[derive(Debug)]
struct PendingRestart {
    index: usize,
    at_ns: u64,
}

/// The supervisor of one run.
#[derive(Debug)]
pub struct Supervisor {
    opts: SupervisorOptions,
    events: Vec<SupervisorEvent>,
    log: Option<std::fs::File>,
    /// The incarnation whose exit has been handled, per process.
    handled: Vec<Option<u32>>,
    pending: Vec<PendingRestart>,
    /// Restarted processes not yet told to go.
    awaiting_go: Vec<usize>,
    /// Frozen processes to continue: (index, when).
    to_continue: Vec<(usize, u64)>,
    next_fault: usize,
    /// Robot incarnations (pids) the watchdog already acted on.
    watched: std::collections::BTreeSet<u32>,
    last_watch_ns: u64,
}

/// A running robot whose heartbeat is older than this is hung (not frozen by the plan).
const STALE_BEAT_NS: u64 = 5_000_000_000;

impl Supervisor {
    pub fn new(opts: SupervisorOptions, swarm: &Swarm) -> Self {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(swarm.spec.dir.join("supervisor-events.jsonl"))
            .ok();
        Supervisor {
            opts,
            events: Vec::new(),
            log,
            handled: vec![None; swarm.procs.all.len()],
            pending: Vec::new(),
            awaiting_go: Vec::new(),
            to_continue: Vec::new(),
            next_fault: 0,
            watched: std::collections::BTreeSet::new(),
            last_watch_ns: 0,
        }
    }

    /// Everything logged so far.
    pub fn events(&self) -> &[SupervisorEvent] {
        &self.events
    }

    fn record(&mut self, swarm: &Swarm, index: usize, kind: &str, detail: String) {
        let p = &swarm.procs.all[index];
        let event = SupervisorEvent {
            at_ns: monotonic_ns(),
            process: p.name.clone(),
            pid: p.pid(),
            incarnation: p.incarnation,
            kind: kind.to_string(),
            detail,
        };
        if let Some(log) = &mut self.log {
            let _ = writeln!(log, "{}", serde_json::to_string(&event).expect("an event serialises"));
        }
        if !swarm.quiet && kind != "exit" && kind != "ready" {
            eprintln!("supervisor: {} {} (pid {}) {}", event.kind, event.process, event.pid, event.detail);
        }
        self.events.push(event);
    }

    /// Runs until every robot is done (or a stop is requested), restarting and injecting faults
    /// on the way; `observer` looks at the swarm periodically and once at the end.
    pub fn supervise(&mut self, swarm: &mut Swarm, observer: &mut dyn Observer) {
        let realtime = swarm.spec.mode == Mode::Realtime;
        let end_ns = if realtime { swarm.end_ns() } else { u64::MAX };
        // A realtime run far past its planned end is stopped rather than left to hang.
        let give_up_ns = end_ns.saturating_add(30_000_000_000);
        let mut progress =
            crate::progress::Progress::new(&self.opts.label, swarm.scenario.steps, swarm.quiet);
        let mut forwarded = false;
        let mut last_progress = 0u64;
        let mut last_observed = 0u64;
        let observe_ns = self.opts.observe_every.as_nanos() as u64;
        loop {
            let now = monotonic_ns();
            // Whether any child exited since the last look (one system call); only then is
            // each child asked.
            let look = super::processes::Processes::any_exited();
            self.reap(swarm, now, end_ns, look);
            if !swarm.stopped() {
                self.restart_due(swarm, now);
                self.inject_due(swarm, now);
            }
            self.continue_due(swarm, now);
            self.go_when_ready(swarm);
            if realtime && !swarm.stopped() && now < end_ns && now > self.last_watch_ns + 1_000_000_000 {
                self.last_watch_ns = now;
                self.watch(swarm, now);
            }
            if swarm.stopped() && !forwarded {
                forwarded = true;
                self.pending.clear();
                for p in &mut swarm.procs.all {
                    p.signal(Signal::SIGTERM);
                    p.signal(Signal::SIGCONT);
                }
            }
            if now > give_up_ns {
                // Past its end: asked to stop, and after 10 s more, killed (a hung process must
                // not hold the run forever; it shows as an unexpected exit).
                let kill = now > give_up_ns + 10_000_000_000;
                for i in 0..swarm.procs.all.len() {
                    let p = &mut swarm.procs.all[i];
                    if kill && p.signal(Signal::SIGKILL) {
                        self.record(
                            swarm,
                            i,
                            "give-up",
                            "SIGKILL: still running 40 s after the run's end".into(),
                        );
                    } else {
                        swarm.procs.all[i].signal(Signal::SIGTERM);
                    }
                }
            }
            if now >= last_observed + observe_ns {
                last_observed = now;
                observer.observe(swarm, &self.events, now);
            }
            if now >= last_progress + 200_000_000 {
                last_progress = now;
                progress.set(
                    if realtime {
                        now.saturating_sub(swarm.start_ns) / swarm.spec.rate.ns()
                    } else {
                        super::gather::progress_of(&swarm.spec, 0)
                    }
                    .min(swarm.scenario.steps),
                );
            }
            let robots_running = swarm
                .procs
                .all
                .iter_mut()
                .filter_map(|p| p.robot_id().is_some().then(|| !p.poll_if(look)))
                .filter(|&running| running)
                .count();
            let robot_pending = self.pending.iter().any(|r| swarm.procs.all[r.index].robot_id().is_some());
            if robots_running == 0 && !robot_pending {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        observer.observe(swarm, &self.events, monotonic_ns());
        progress.finish();
    }

    /// Handles processes that exited since the last look: logs them, removes what a killed
    /// one left in iceoryx2, and schedules a restart if the policy wants one.
    /// Each child is asked only when `look` (some child exited); one reaped elsewhere (a signal
    /// sent polls first) is handled either way.
    fn reap(&mut self, swarm: &mut Swarm, now: u64, end_ns: u64, look: bool) {
        for i in 0..swarm.procs.all.len() {
            let p = &mut swarm.procs.all[i];
            if !p.poll_if(look) || self.handled[i] == Some(p.incarnation) {
                continue;
            }
            self.handled[i] = Some(p.incarnation);
            let record = p.exit_record().expect("polled as exited");
            let failed = record.code != Some(0);
            let how = match (record.code, record.signal) {
                (_, Some(sig)) => format!("ended by signal {sig}"),
                (Some(c), _) => format!("exited with status {c}"),
                _ => "exited".to_string(),
            };
            self.record(swarm, i, "exit", how);
            if failed {
                // A killed process leaves its iceoryx2 node behind; its successor (and every
                // peer) needs it gone. This is the run's one cleaner (see `RunPrefix::config`);
                // listing nodes is slow at hundreds of robots, so it runs off this loop.
                let config = swarm.prefix.config(swarm.scenario.robots());
                std::thread::spawn(move || covey_node::transport::remove_dead_nodes(&config));
            }
            let restarts = swarm.procs.all[i].incarnation + 1;
            if swarm.stopped() || swarm.spec.mode == Mode::Lockstep || !self.opts.restart.wants(failed) {
                continue;
            }
            if restarts > self.opts.restart.max_restarts {
                let detail = format!("not restarted: it was restarted {} times already", restarts - 1);
                self.record(swarm, i, "give-up", detail);
                continue;
            }
            let at_ns = now + self.opts.restart.delay(restarts).as_nanos() as u64;
            // A restart that could not get ready before the run ends would only delay the end.
            if at_ns + 1_000_000_000 > end_ns {
                self.record(swarm, i, "give-up", "not restarted: the run ends first".to_string());
                continue;
            }
            self.pending.push(PendingRestart { index: i, at_ns });
        }
    }

    /// Acts on the robots' heartbeats by the restart policy: a robot its watchdog flagged (too
    /// many deadline overruns in a row), or whose heartbeat stopped while it is neither frozen by
    /// the plan nor starting, is killed, and then restarted like any failed process. With the
    /// policy `never` it is only reported.
    fn watch(&mut self, swarm: &mut Swarm, now: u64) {
        for i in 0..swarm.procs.all.len() {
            let p = &mut swarm.procs.all[i];
            let pid = p.pid();
            if p.robot_id().is_none() || p.poll() || self.watched.contains(&pid) {
                continue;
            }
            if self.awaiting_go.contains(&i) || self.to_continue.iter().any(|(j, _)| *j == i) {
                continue;
            }
            let path = covey_node::heartbeat::beat_path(&swarm.spec.dir, &p.name);
            let Some(beat) = covey_node::heartbeat::Heartbeat::read(&path) else { continue };
            if beat.pid != pid {
                continue; // not written by this incarnation yet
            }
            let why = if beat.flagged != 0 {
                format!("its watchdog flagged it ({} overruns in a row)", beat.overrun_streak)
            } else if now.saturating_sub(beat.time_ns) > STALE_BEAT_NS {
                format!("its heartbeat stopped {:.1} s ago", now.saturating_sub(beat.time_ns) as f64 / 1e9)
            } else {
                continue;
            };
            self.watched.insert(pid);
            if self.opts.restart.policy == super::faults::RestartPolicy::Never {
                self.record(swarm, i, "watchdog", format!("{why}; left running (restart policy never)"));
            } else {
                self.record(swarm, i, "watchdog", format!("{why}; SIGKILL, to be restarted"));
                swarm.procs.all[i].signal(Signal::SIGKILL);
            }
        }
    }

    fn restart_due(&mut self, swarm: &mut Swarm, now: u64) {
        let due: Vec<usize> = self.pending.iter().filter(|r| r.at_ns <= now).map(|r| r.index).collect();
        self.pending.retain(|r| r.at_ns > now);
        for i in due {
            match swarm.procs.respawn(i, &swarm.spec, &swarm.exe) {
                Ok(()) => {
                    let n = swarm.procs.all[i].incarnation;
                    self.record(swarm, i, "restart", format!("incarnation {n}"));
                    self.awaiting_go.push(i);
                }
                Err(e) => self.record(swarm, i, "give-up", format!("cannot restart: {e}")),
            }
        }
    }

    /// A restarted process gets the run's original start, so its loop joins the others' phase
    /// (skipping the periods that already passed).
    fn go_when_ready(&mut self, swarm: &mut Swarm) {
        let mut still = Vec::new();
        for i in std::mem::take(&mut self.awaiting_go) {
            let name = swarm.procs.all[i].name.clone();
            if swarm.procs.all[i].poll() {
                continue; // died during start-up: reap() handles it
            }
            if swarm.spec.ready_path(&name).exists() {
                swarm.procs.go(i, swarm.start_ns);
                self.record(swarm, i, "ready", String::new());
            } else {
                still.push(i);
            }
        }
        self.awaiting_go = still;
    }

    fn inject_due(&mut self, swarm: &mut Swarm, now: u64) {
        while let Some(f) = self.opts.faults.get(self.next_fault) {
            if swarm.start_ns + f.at_ns > now {
                break;
            }
            let f = f.clone();
            self.next_fault += 1;
            let Some(i) = swarm.index_of(&f.process) else { continue };
            let running = !swarm.procs.all[i].poll();
            match f.action {
                FaultAction::Kill if running => {
                    self.record(swarm, i, "kill", "SIGKILL by the fault plan".to_string());
                    swarm.procs.all[i].signal(Signal::SIGKILL);
                }
                FaultAction::Stop if running => {
                    self.record(swarm, i, "stop", format!("SIGSTOP for {:.1} s", f.for_ns as f64 / 1e9));
                    swarm.procs.all[i].signal(Signal::SIGSTOP);
                    self.to_continue.push((i, now + f.for_ns));
                }
                _ => self.record(swarm, i, "give-up", format!("fault {:?} skipped: not running", f.action)),
            }
        }
    }

    fn continue_due(&mut self, swarm: &mut Swarm, now: u64) {
        let due: Vec<usize> = self.to_continue.iter().filter(|(_, t)| *t <= now).map(|(i, _)| *i).collect();
        self.to_continue.retain(|(_, t)| *t > now);
        for i in due {
            if swarm.procs.all[i].signal(Signal::SIGCONT) {
                self.record(swarm, i, "cont", "SIGCONT".to_string());
            }
        }
    }
}
