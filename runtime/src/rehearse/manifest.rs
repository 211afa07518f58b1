//! The deployment manifest (TOML): the robots, each process's CPU affinity, priority and memory
//! locking, the loop rate, the start-up order and timeouts, the restart policy, an optional fault
//! schedule, and the budgets the rehearsal is judged by; and, in `[mcu]`, the robot's step on a
//! microcontroller (run in QEMU) with its own budgets; in `[[host]]` the hosts of a deployment
//! across hosts (`manifest_hosts`). See `manifests/` for examples.

use super::manifest_hosts::{AssignRule, HostEntry, HostsDeployment, LinkBudget};
use crate::swarm::faults::{FaultPlan, Restart, ScheduledFault};
use crate::swarm::launcher::{LaunchSettings, StartStep};
use crate::swarm::processes::ProcessGroup;
use covey_node::rt::{current_cpus, Priority, RtSettings};
use covey_node::scenario::{self, Overrides, Placement, Scenario};
use covey_node::spec::RoleSettings;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A manifest as written.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub name: String,
    /// Seconds the swarm runs (after start-up); needed with `[budgets]`.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// The robots' control loop rate, Hz.
    pub rate_hz: f64,
    pub swarm: SwarmEntry,
    #[serde(default)]
    pub startup: StartupEntry,
    #[serde(default)]
    pub process: ProcessEntries,
    /// The swarm's budgets: with them the swarm of processes is rehearsed.
    #[serde(default)]
    pub budgets: Option<Budgets>,
    #[serde(default)]
    pub restart: Option<Restart>,
    /// An optional fault schedule (the `[kill_robots]` and `[[fault]]` of a fault plan).
    #[serde(default)]
    pub faults: Option<FaultPlan>,
    /// The robot's step on a microcontroller, with its budgets.
    #[serde(default)]
    pub mcu: Option<McuEntry>,
    /// `[[host]]`: two or more hosts, emulated on this machine (`manifest_hosts`).
    #[serde(default)]
    pub host: Vec<HostEntry>,
    /// The budget of every link between hosts unless its host says otherwise.
    #[serde(default)]
    pub link_budget: Option<LinkBudget>,
}

/// `[swarm]`: the scenario and the robots.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SwarmEntry {
    /// A shipped preset ...
    #[serde(default)]
    pub preset: Option<String>,
    /// ... or a scenario file, relative to the manifest.
    #[serde(default)]
    pub scenario: Option<PathBuf>,
    /// Robot ids are 0..robots.
    #[serde(default)]
    pub robots: Option<usize>,
    /// Seed of a uniform placement ...
    #[serde(default)]
    pub seed: Option<u64>,
    /// ... or the initial positions, one per robot.
    #[serde(default)]
    pub positions: Option<Vec<[f64; 2]>>,
    /// How robots are dealt to `[[host]]`s that do not list them.
    #[serde(default)]
    pub assign: Option<AssignRule>,
}

/// `[startup]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct StartupEntry {
    /// The order the parts start in, each ready before the next.
    pub order: Vec<ProcessGroup>,
    /// A process that cannot reach the oracle or discovery in this time exits with an error.
    pub connect_timeout_s: f64,
}

impl Default for StartupEntry {
    fn default() -> Self {
        StartupEntry {
            order: vec![ProcessGroup::Oracle, ProcessGroup::Discovery, ProcessGroup::Robots],
            connect_timeout_s: 20.0,
        }
    }
}

/// `[process.oracle]`, `[process.discovery]`, `[process.robots]`, and the real-time settings
/// alone of `[process.bridge]` (each host's, across hosts) and `[process.recorder]` (its
/// receiving loop, with `--record`), which are not parts of the start-up order.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessEntries {
    #[serde(default)]
    pub oracle: ProcessEntry,
    #[serde(default)]
    pub discovery: ProcessEntry,
    #[serde(default)]
    pub robots: ProcessEntry,
    /// Absent: the launcher's scheduling, any CPU.
    #[serde(default)]
    pub bridge: Option<RtSettings>,
    /// Absent: one SCHED_FIFO level above the robots.
    #[serde(default)]
    pub recorder: Option<RtSettings>,
}

/// How one kind of process runs: its real-time settings (`cpus`, `priority`, `lock_memory`:
/// the keys of covey-node's [`RtSettings`], which [`ProcessEntry::rt`] gives) and its start-up.
//
// Not `#[serde(flatten)] rt: RtSettings`, though the table would read the same: serde reads a
// flattened struct from a buffered copy of the table, so toml's errors for its keys lose their
// line and no longer name the key (`lock_memory = 1` would read "line of `[process.robots]`:
// invalid type: integer `1`, expected a boolean"), and an unknown key loses the list of known
// ones. The manifest promises one line naming the key; a test keeps the two structs in step.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessEntry {
    /// CPUs it may run on (empty: any).
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// `"inherit"`, `{ nice = 5 }` or `{ fifo = 20 }`.
    #[serde(default)]
    pub priority: Priority,
    /// mlockall at start-up.
    #[serde(default)]
    pub lock_memory: bool,
    /// Seconds it may take to get ready.
    #[serde(default)]
    pub ready_timeout_s: Option<f64>,
    /// Robots: overruns in a row that flag a robot (0: never).
    #[serde(default)]
    pub watchdog_overruns: Option<u64>,
}

impl ProcessEntry {
    /// The real-time settings the process applies as it starts.
    pub fn rt(&self) -> RtSettings {
        RtSettings { cpus: self.cpus.clone(), priority: self.priority, lock_memory: self.lock_memory }
    }
}

/// `[budgets]`: what a go needs. Every budget is optional; the ones given are checked.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Budgets {
    /// Peak resident memory of each robot process, MB.
    pub robot_rss_mb: Option<f64>,
    /// Peak resident memory of the oracle and of discovery, MB.
    pub service_rss_mb: Option<f64>,
    /// Wake-up lateness of the robot loops against their deadlines, p99 of the worst robot, us.
    pub jitter_p99_us: Option<f64>,
    /// The same, the largest of all, us.
    pub jitter_max_us: Option<f64>,
    /// Age of the neighbour data a step uses (publish to use), p99 of the worst robot, ms.
    pub data_age_p99_ms: Option<f64>,
    /// Deadline misses per robot step.
    pub deadline_miss_ratio: Option<f64>,
    /// Seconds from the first spawn until every process is ready.
    pub startup_s: Option<f64>,
    /// Heap allocations in the robots' control loops (all robots).
    pub loop_allocations: Option<u64>,
    /// Samples lost on live links.
    pub samples_lost: Option<u64>,
    /// Robots flagged by their watchdog.
    pub watchdog_flags: Option<u64>,
    /// A killed robot is out of the graph within this many seconds (with a fault schedule).
    pub leave_s: Option<f64>,
}

/// `[mcu]`: the robot's control step as firmware for a microcontroller, run in QEMU on steps of the
/// scenario exported from a host run.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct McuEntry {
    /// The firmware's Cargo project, relative to the manifest.
    pub firmware: PathBuf,
    /// Its Rust target.
    #[serde(default = "default_target")]
    pub target: String,
    /// The QEMU machine (`qemu-system-arm -M`).
    #[serde(default = "default_machine")]
    pub machine: String,
    /// The core clock the step time is estimated at, MHz.
    pub clock_mhz: f64,
    /// Cycles per instruction assumed for that estimate (QEMU counts instructions, not cycles).
    pub cycles_per_instruction: f64,
    /// The robot whose steps are exported.
    pub robot: u32,
    /// The steps of the host run exported (each before the scenario's last).
    pub steps: Vec<u64>,
    /// Seconds QEMU may run.
    #[serde(default = "default_qemu_timeout")]
    pub timeout_s: f64,
    #[serde(default)]
    pub budgets: McuBudgets,
}

impl McuEntry {
    /// The microseconds `instructions` take at this MCU's clock and cycles per instruction.
    pub fn step_us(&self, instructions: f64) -> f64 {
        instructions * self.cycles_per_instruction / self.clock_mhz
    }
}

fn default_target() -> String {
    "thumbv7em-none-eabihf".into()
}

fn default_machine() -> String {
    "netduinoplus2".into()
}

fn default_qemu_timeout() -> f64 {
    120.0
}

/// `[mcu.budgets]`. Every budget is optional; the results' bits are always checked.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct McuBudgets {
    /// Flash: the vector table, code, read-only data and the initial values of .data, KiB.
    pub flash_kb: Option<f64>,
    /// RAM: .data, .bss (the heap is a static there) and the deepest stack, KiB.
    pub ram_kb: Option<f64>,
    /// The deepest stack of the firmware, from the top, KiB.
    pub stack_kb: Option<f64>,
    /// The most heap in use at once, KiB.
    pub heap_kb: Option<f64>,
    /// The slowest step (evaluate + advance) at `clock_mhz` and `cycles_per_instruction`, us.
    pub step_us: Option<f64>,
    /// Heap allocations in the steps (after `Controller::new`).
    pub loop_allocations: Option<u64>,
}

/// Why a manifest was refused; Display names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ManifestError {
    #[error("cannot read the manifest {path}: {message}")]
    Read { path: String, message: String },
    #[error("the manifest {path} is not valid: {message}")]
    Syntax { path: String, message: String },
    #[error("manifest: `{field}` {message}")]
    Field { field: String, message: String },
}

pub(super) fn field(name: impl Into<String>, message: impl Into<String>) -> ManifestError {
    ManifestError::Field { field: name.into(), message: message.into() }
}

/// A checked manifest, ready to run.
#[derive(Clone, Debug)]
pub struct Deployment {
    pub manifest: Manifest,
    pub path: PathBuf,
    pub scenario: Scenario,
    pub launch: LaunchSettings,
    pub restart: Restart,
    pub faults: Vec<ScheduledFault>,
    /// Across hosts (`[[host]]`): each host's robots, settings and link budget.
    pub hosts: Option<HostsDeployment>,
}

impl Manifest {
    /// Reads and checks a manifest.
    ///
    /// # Errors
    /// The file is missing or not a manifest, or a value is out of range.
    pub fn load(path: &Path) -> Result<Deployment, ManifestError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ManifestError::Read { path: shown.clone(), message: e.to_string() })?;
        let manifest: Manifest = toml::from_str(&text).map_err(|e| {
            let message = match e.span() {
                Some(span) => {
                    let line = text[..span.start.min(text.len())].matches('\n').count();
                    let source = text.lines().nth(line).unwrap_or("").trim();
                    format!("line {}, `{source}`: {}", line + 1, e.message().trim())
                }
                None => e.message().trim().to_string(),
            };
            ManifestError::Syntax { path: shown.clone(), message: message.replace('\n', " ") }
        })?;
        manifest.check(path)
    }

    /// Checks every value and builds the deployment.
    ///
    /// # Errors
    /// A value out of range, an unknown CPU, a bad start-up order, an invalid scenario.
    pub fn check(self, path: &Path) -> Result<Deployment, ManifestError> {
        let m = &self;
        if m.name.trim().is_empty() {
            return Err(field("name", "must not be empty"));
        }
        if let Some(d) = m.duration_s {
            positive("duration_s", d)?;
        }
        if m.budgets.is_some() && m.duration_s.is_none() {
            return Err(field("duration_s", "is needed with [budgets] (how long the swarm runs)"));
        }
        if m.budgets.is_none() && m.mcu.is_none() {
            return Err(field(
                "budgets",
                "is missing: a manifest needs [budgets] (the swarm), [mcu] (a microcontroller), or both",
            ));
        }
        positive("rate_hz", m.rate_hz)?;
        if m.rate_hz > 10_000.0 {
            return Err(field("rate_hz", format!("must be at most 10000 Hz, got {}", m.rate_hz)));
        }
        let mut order = m.startup.order.clone();
        order.sort_by_key(|p| p.name());
        order.dedup();
        if order.len() != 3 || m.startup.order.len() != 3 {
            return Err(field("startup.order", "must name oracle, discovery and robots, each once"));
        }
        positive("startup.connect_timeout_s", m.startup.connect_timeout_s)?;
        let p = &m.process;
        for (name, p) in [("oracle", &p.oracle), ("discovery", &p.discovery), ("robots", &p.robots)] {
            check_rt(name, &p.rt())?;
            if let Some(t) = p.ready_timeout_s {
                positive(&format!("process.{name}.ready_timeout_s"), t)?;
            }
        }
        for (name, rt) in [("bridge", &p.bridge), ("recorder", &p.recorder)] {
            if let Some(rt) = rt {
                check_rt(name, rt)?;
            }
        }
        let b = m.budgets.clone().unwrap_or_default();
        for (name, v) in [
            ("budgets.robot_rss_mb", b.robot_rss_mb),
            ("budgets.service_rss_mb", b.service_rss_mb),
            ("budgets.jitter_p99_us", b.jitter_p99_us),
            ("budgets.jitter_max_us", b.jitter_max_us),
            ("budgets.data_age_p99_ms", b.data_age_p99_ms),
            ("budgets.startup_s", b.startup_s),
            ("budgets.leave_s", b.leave_s),
        ] {
            if let Some(v) = v {
                positive(name, v)?;
            }
        }
        if let Some(r) = b.deadline_miss_ratio {
            if !(0.0..=1.0).contains(&r) {
                return Err(field("budgets.deadline_miss_ratio", format!("must be in 0..=1, got {r}")));
            }
        }
        let scenario = self.scenario(path)?;
        if let Some(mcu) = &m.mcu {
            check_mcu(mcu, &scenario)?;
        }
        let restart = m.restart.clone().unwrap_or_default();
        let mut plan = m.faults.clone().unwrap_or_default();
        if plan.restart.is_some() {
            return Err(field("faults.restart", "belongs in the manifest's own [restart] table"));
        }
        plan.restart = Some(restart.clone());
        let faults = match m.duration_s {
            Some(duration_s) => plan.schedule(scenario.robots(), duration_s).map_err(|e| match e {
                crate::swarm::faults::PlanError::Field { field: f, message } => {
                    field(format!("faults.{f}"), message)
                }
                other => field("faults", other.to_string()),
            })?,
            None if m.faults.is_some() => {
                return Err(field("faults", "needs a swarm to act on ([budgets] and duration_s)"))
            }
            None => Vec::new(),
        };
        let timeout = |part: ProcessGroup| {
            let p = match part {
                ProcessGroup::Oracle => &m.process.oracle,
                ProcessGroup::Discovery => &m.process.discovery,
                ProcessGroup::Robots => &m.process.robots,
            };
            p.ready_timeout_s.map(Duration::from_secs_f64)
        };
        let launch = LaunchSettings {
            settings: RoleSettings {
                robot: m.process.robots.rt(),
                oracle: m.process.oracle.rt(),
                discovery: m.process.discovery.rt(),
                bridge: m.process.bridge.clone().unwrap_or_default(),
                recorder: m.process.recorder.clone(),
            },
            watchdog_overruns: m.process.robots.watchdog_overruns.unwrap_or(10),
            connect_timeout_s: m.startup.connect_timeout_s,
            resume: true,
            startup: m.startup.order.iter().map(|&part| StartStep { part, timeout: timeout(part) }).collect(),
            recording: None,
        };
        let hosts = super::manifest_hosts::check(m, &scenario, &launch)?;
        Ok(Deployment { manifest: self, path: path.to_path_buf(), scenario, launch, restart, faults, hosts })
    }

    fn scenario(&self, path: &Path) -> Result<Scenario, ManifestError> {
        let s = &self.swarm;
        let mut file = match (&s.preset, &s.scenario) {
            (Some(name), None) => {
                scenario::load_preset(name).map_err(|e| field("swarm.preset", e.to_string()))?
            }
            (None, Some(rel)) => {
                let p = path.parent().unwrap_or(Path::new(".")).join(rel);
                scenario::load_file(&p).map_err(|e| field("swarm.scenario", e.to_string()))?
            }
            _ => return Err(field("swarm", "needs exactly one of `preset` or `scenario`")),
        };
        if let Some(positions) = &s.positions {
            if s.robots.is_some_and(|n| n != positions.len()) {
                return Err(field("swarm.positions", "must give one position per robot (`robots`)"));
            }
            file.robots.placement = Placement::Explicit;
            file.robots.positions = Some(positions.clone());
            file.robots.count = None;
        }
        if let Some(seed) = s.seed {
            file.robots.seed = seed;
        }
        file.name = Some(self.name.clone());
        let robots = if s.positions.is_some() { None } else { s.robots };
        Scenario::new(file, Overrides { duration: self.duration_s, robots, seed: None })
            .map_err(|e| field("swarm", e.to_string()))
    }
}

/// `[process.<name>]`'s CPUs (allowed on this machine) and priority (in range).
fn check_rt(name: &str, rt: &RtSettings) -> Result<(), ManifestError> {
    let cpus = current_cpus();
    if let Some(bad) = rt.cpus.iter().find(|c| !cpus.contains(c)) {
        return Err(field(
            format!("process.{name}.cpus"),
            format!("names CPU {bad}, but this machine lets covey use {cpus:?}"),
        ));
    }
    match rt.priority {
        Priority::Fifo(l) if !(1..=99).contains(&l) => {
            Err(field(format!("process.{name}.priority"), format!("fifo must be 1..=99, got {l}")))
        }
        Priority::Nice(n) if !(-20..=19).contains(&n) => {
            Err(field(format!("process.{name}.priority"), format!("nice must be -20..=19, got {n}")))
        }
        _ => Ok(()),
    }
}

fn check_mcu(mcu: &McuEntry, scenario: &Scenario) -> Result<(), ManifestError> {
    positive("mcu.clock_mhz", mcu.clock_mhz)?;
    positive("mcu.cycles_per_instruction", mcu.cycles_per_instruction)?;
    positive("mcu.timeout_s", mcu.timeout_s)?;
    super::mcu_export::check_paper_controller(scenario).map_err(|e| field("mcu", e))?;
    if mcu.robot as usize >= scenario.robots() {
        return Err(field(
            "mcu.robot",
            format!("is {}, but the swarm has robots 0..{}", mcu.robot, scenario.robots()),
        ));
    }
    if mcu.steps.is_empty() {
        return Err(field("mcu.steps", "must name at least one step"));
    }
    if let Some(&bad) = mcu.steps.iter().find(|&&k| k >= scenario.steps) {
        return Err(field(
            "mcu.steps",
            format!("names step {bad}, but the run's last step is {}", scenario.steps),
        ));
    }
    if mcu.steps.windows(2).any(|w| w[0] >= w[1]) {
        return Err(field("mcu.steps", "must be in increasing order"));
    }
    let b = &mcu.budgets;
    for (name, v) in [
        ("mcu.budgets.flash_kb", b.flash_kb),
        ("mcu.budgets.ram_kb", b.ram_kb),
        ("mcu.budgets.stack_kb", b.stack_kb),
        ("mcu.budgets.heap_kb", b.heap_kb),
        ("mcu.budgets.step_us", b.step_us),
    ] {
        if let Some(v) = v {
            positive(name, v)?;
        }
    }
    Ok(())
}

fn positive(name: &str, v: f64) -> Result<(), ManifestError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(field(name, format!("must be a positive number, got {v}")))
    }
}
