//! The accounts of a long run, sampled over time: each process's memory, descriptors and open
//! shared-memory files from /proc, each process's heartbeat, and the run's files in /dev/shm.

use crate::swarm::running::Swarm;
use crate::swarm::supervisor::{Observer, SupervisorEvent};
use covey_node::clock::monotonic_ns;
use covey_node::heartbeat::{beat_path, Heartbeat};
use covey_node::procfs;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One look at one process.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ProcPoint {
    /// Seconds since the run's start.
    pub t_s: f64,
    pub rss_kb: u64,
    /// The private part of `rss_kb` (heap, stacks: what a leak grows), without the pages of
    /// shared memory and files it maps, which grow as it touches more of its peers' segments.
    pub private_kb: u64,
    pub fds: u64,
    /// Descriptors of this process open on files of the run in /dev/shm.
    pub shm_files: u64,
    /// A robot's neighbour subscriptions, from its heartbeat (0 for the services).
    pub subscriptions: u64,
}

/// The resource history of one incarnation of one process.
#[derive(Clone, Debug, Serialize)]
pub struct ProcSeries {
    pub name: String,
    pub pid: u32,
    pub incarnation: u32,
    pub points: Vec<ProcPoint>,
}

/// One look at the whole swarm.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct SwarmPoint {
    pub t_s: f64,
    /// Robot processes running.
    pub robots_running: u64,
    pub rss_median_kb: u64,
    pub rss_max_kb: u64,
    pub fds_max: u64,
    /// Files and folders of the run in /dev/shm (top level and in its root folder).
    pub shm_files: u64,
    /// Totals over every robot incarnation seen so far (from their last heartbeats).
    pub steps: u64,
    pub deadline_misses: u64,
    pub samples_sent: u64,
    pub samples_received: u64,
    pub samples_missed: u64,
    pub samples_rejected: u64,
    pub measurements_missing: u64,
    pub watchdog_flagged: u64,
    /// The discovery's last heartbeat: robots in the graph and its edges.
    pub graph_robots: u64,
    pub graph_edges: u64,
    /// How long this look took, ms (it runs on the supervisor's thread).
    pub look_ms: f64,
}

/// The accounts gathered over a run.
#[derive(Debug, Default)]
pub struct Sampler {
    pub swarm: Vec<SwarmPoint>,
    pub processes: BTreeMap<(String, u32), ProcSeries>,
    /// The last beat of each robot incarnation, by pid.
    pub robot_beats: BTreeMap<u32, (String, Heartbeat)>,
    /// The last beat of the discovery (any incarnation).
    pub discovery_beat: Option<Heartbeat>,
    /// Every look at each robot incarnation's beat, by pid: (seconds since the run's start,
    /// steps, samples missed), so a soak across hosts can tell when gaps were seen.
    pub robot_series: BTreeMap<u32, Vec<(f64, u64, u64)>>,
    /// Inodes of /dev/shm in use that are not the run's, from the one listing at the first look.
    foreign_inodes: Option<u64>,
}

/// What the supervisor's thread hands over: which processes exist (cheap to take).
#[derive(Debug, Clone)]
struct Snapshot {
    t_s: f64,
    /// (name, pid, incarnation, running, robot)
    procs: Vec<(String, u32, u32, bool, bool)>,
    dir: PathBuf,
    shm_prefix: String,
}

/// The sampler's thread: reading /proc and the beat files of hundreds of processes takes long on
/// a loaded machine, so it is done off the supervisor's loop (which must restart and inject
/// faults on time). Looks that pile up while one is being taken are skipped, not queued.
#[derive(Debug)]
pub struct SamplerThread {
    tx: Option<std::sync::mpsc::Sender<Snapshot>>,
    worker: Option<std::thread::JoinHandle<Sampler>>,
}

impl Default for SamplerThread {
    fn default() -> Self {
        let (tx, rx) = std::sync::mpsc::channel::<Snapshot>();
        let worker = std::thread::spawn(move || {
            let mut sampler = Sampler::default();
            while let Ok(mut snap) = rx.recv() {
                // The newest look only, except that the final one is never skipped.
                while let Ok(newer) = rx.try_recv() {
                    snap = newer;
                }
                sampler.look(&snap);
            }
            sampler
        });
        SamplerThread { tx: Some(tx), worker: Some(worker) }
    }
}

impl SamplerThread {
    /// Waits for the last look and returns the accounts.
    pub fn finish(mut self) -> Sampler {
        drop(self.tx.take());
        self.worker.take().and_then(|w| w.join().ok()).unwrap_or_default()
    }
}

impl Observer for SamplerThread {
    fn observe(&mut self, swarm: &Swarm, _events: &[SupervisorEvent], now_ns: u64) {
        let snap = Snapshot {
            t_s: now_ns.saturating_sub(swarm.start_ns) as f64 / 1e9,
            procs: swarm
                .procs
                .all
                .iter()
                .map(|p| (p.name.clone(), p.pid(), p.incarnation, p.status.is_none(), p.robot_id().is_some()))
                .collect(),
            dir: swarm.spec.dir.clone(),
            shm_prefix: format!("/dev/shm/{}", swarm.prefix.as_str()),
        };
        if let Some(tx) = &self.tx {
            let _ = tx.send(snap);
        }
    }
}

impl Sampler {
    fn look(&mut self, snap: &Snapshot) {
        let began = monotonic_ns();
        let t_s = snap.t_s;
        let mut rss = Vec::new();
        let mut point = SwarmPoint { t_s, ..Default::default() };
        for (name, pid, incarnation, running, robot) in &snap.procs {
            let pid = *pid;
            let mut subscriptions = 0;
            if *robot {
                // Also after it exited: its last beat holds its final accounts.
                if let Some(beat) = Heartbeat::read(&beat_path(&snap.dir, name)) {
                    if beat.pid == pid {
                        subscriptions = beat.subscriptions;
                        let series = self.robot_series.entry(pid).or_default();
                        if series.last().is_none_or(|l| (l.1, l.2) != (beat.steps, beat.samples_missed)) {
                            series.push((t_s, beat.steps, beat.samples_missed));
                        }
                        self.robot_beats.insert(pid, (name.clone(), beat));
                    }
                }
            }
            if !running {
                continue;
            }
            // statm and the descriptor table only: /proc/<pid>/maps would stall the process.
            let Some(memory) = procfs::statm(pid) else { continue };
            let (rss_kb, private_kb) = (memory.resident_kb(), memory.private_kb());
            let open = procfs::descriptors(pid, &snap.shm_prefix).unwrap_or_default();
            let (fds, shm_files) = (open.open, open.matching);
            let series = self.processes.entry((name.clone(), *incarnation)).or_insert_with(|| ProcSeries {
                name: name.clone(),
                pid,
                incarnation: *incarnation,
                points: Vec::new(),
            });
            series.points.push(ProcPoint { t_s, rss_kb, private_kb, fds, shm_files, subscriptions });
            if *robot {
                point.robots_running += 1;
                rss.push(rss_kb);
                point.fds_max = point.fds_max.max(fds);
            }
        }
        if let Some(beat) = Heartbeat::read(&beat_path(&snap.dir, "discovery")) {
            self.discovery_beat = Some(beat);
        }
        rss.sort_unstable();
        point.rss_median_kb = rss.get(rss.len() / 2).copied().unwrap_or(0);
        point.rss_max_kb = rss.last().copied().unwrap_or(0);
        // Listing /dev/shm (thousands of files at hundreds of robots) holds its directory lock
        // against every robot that creates or removes a segment: it is listed once, at the first
        // look, and after that the run's files are the file system's inodes in use (statvfs, no
        // lock) less the others counted then.
        point.shm_files = match (self.foreign_inodes, shm_inodes_used()) {
            (Some(foreign), Some(used)) => used.saturating_sub(foreign),
            (None, used) => {
                let n = run_files(&snap.shm_prefix);
                self.foreign_inodes = used.map(|u| u.saturating_sub(n));
                n
            }
            (Some(_), None) => 0,
        };
        for (_, b) in self.robot_beats.values() {
            point.steps += b.steps;
            point.deadline_misses += b.deadline_misses;
            point.samples_sent += b.samples_sent;
            point.samples_received += b.samples_received;
            point.samples_missed += b.samples_missed;
            point.samples_rejected += b.samples_rejected;
            point.measurements_missing += b.measurements_missing;
            point.watchdog_flagged += b.flagged;
        }
        if let Some(d) = self.discovery_beat {
            point.graph_robots = d.neighbours;
            point.graph_edges = d.edges;
        }
        point.look_ms = monotonic_ns().saturating_sub(began) as f64 / 1e6;
        // The last look, after every process exited, only collects the final beats.
        if point.robots_running > 0 || self.swarm.is_empty() {
            self.swarm.push(point);
        } else if let Some(last) = self.swarm.last_mut() {
            let keep = *last;
            *last = SwarmPoint {
                t_s: keep.t_s,
                look_ms: keep.look_ms,
                robots_running: keep.robots_running,
                rss_median_kb: keep.rss_median_kb,
                rss_max_kb: keep.rss_max_kb,
                fds_max: keep.fds_max,
                shm_files: keep.shm_files,
                ..point
            };
        }
    }
}

/// Files and folders of the run in /dev/shm (`shm_prefix` is /dev/shm/<prefix>), counting the
/// content of its root folder.
/// Inodes in use on the /dev/shm file system.
#[allow(unsafe_code)]
#[allow(clippy::unnecessary_cast)] // fsfilcnt_t is 32 bits on some targets
fn shm_inodes_used() -> Option<u64> {
    let path = std::ffi::CString::new("/dev/shm").ok()?;
    // SAFETY: statvfs writes into the zeroed struct it is given, and reads the path's C string.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(path.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_files.saturating_sub(st.f_ffree) as u64)
}

fn run_files(shm_prefix: &str) -> u64 {
    let Some(name) = shm_prefix.strip_prefix("/dev/shm/") else { return 0 };
    let Ok(dir) = std::fs::read_dir("/dev/shm") else { return 0 };
    dir.filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(name))
        .map(|e| if e.file_type().is_ok_and(|t| t.is_dir()) { 1 + count_tree(&e.path()) } else { 1 })
        .sum()
}

fn count_tree(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir).map_or(0, |entries| {
        entries
            .filter_map(Result::ok)
            .map(|e| if e.file_type().is_ok_and(|t| t.is_dir()) { 1 + count_tree(&e.path()) } else { 1 })
            .sum()
    })
}

impl Sampler {
    /// The accounts of a soak's hosts (host, its start, its accounts) as one, for the report's
    /// tables and figure: processes named `host-<h>/<name>`, the looks of the same index added
    /// up (at the first host's times, from `first_start_ns`), the graph the smallest of the
    /// hosts' graphs (the swarm's graph is whole when every host's is).
    pub fn merged(parts: &[(u32, u64, &Sampler)], first_start_ns: u64) -> Sampler {
        let mut s = Sampler::default();
        let looks = parts.iter().map(|(_, _, p)| p.swarm.len()).min().unwrap_or(0);
        for i in 0..looks {
            let (_, start0, s0) = parts[0];
            let t_s = s0.swarm[i].t_s + start0.saturating_sub(first_start_ns) as f64 / 1e9;
            let mut p = SwarmPoint { t_s, graph_robots: u64::MAX, ..Default::default() };
            for q in parts.iter().map(|(_, _, x)| &x.swarm[i]) {
                p.robots_running += q.robots_running;
                p.rss_median_kb = p.rss_median_kb.max(q.rss_median_kb);
                p.rss_max_kb = p.rss_max_kb.max(q.rss_max_kb);
                p.fds_max = p.fds_max.max(q.fds_max);
                p.shm_files += q.shm_files;
                p.steps += q.steps;
                p.deadline_misses += q.deadline_misses;
                p.samples_sent += q.samples_sent;
                p.samples_received += q.samples_received;
                p.samples_missed += q.samples_missed;
                p.samples_rejected += q.samples_rejected;
                p.measurements_missing += q.measurements_missing;
                p.watchdog_flagged += q.watchdog_flagged;
                p.graph_robots = p.graph_robots.min(q.graph_robots);
                p.graph_edges = p.graph_edges.max(q.graph_edges);
                p.look_ms = p.look_ms.max(q.look_ms);
            }
            s.swarm.push(p);
        }
        for (host, _, x) in parts {
            for ((name, inc), series) in &x.processes {
                let mut series = series.clone();
                series.name = format!("host-{host}/{name}");
                s.processes.insert((series.name.clone(), *inc), series);
            }
            s.robot_beats.extend(x.robot_beats.iter().map(|(k, v)| (*k, v.clone())));
            s.robot_series.extend(x.robot_series.iter().map(|(k, v)| (*k, v.clone())));
        }
        s
    }
}
