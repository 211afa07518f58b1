//! `covey run --hosts N`: N hosts emulated on this machine. Each host is its own Linux network
//! namespace (joined to every other by a veth pair; see [`super::netns`]) and its own iceoryx2
//! prefix, so every byte between hosts goes through the kernel's network stack and no shared
//! memory crosses hosts. Without namespaces (not root, no `ip`, or asked), each host listens on
//! its own loopback port instead. Each host's part is a `covey host` child (the code path of a
//! real machine) started inside its namespace; at the end their folders are merged into the
//! run's outputs, and the namespaces, veths and every host's shared memory are removed, also
//! after SIGINT. A launcher that crashed leaves namespaces named after its pid
//! (`cvy<pid>x<nonce>h<h>`): the next start deletes them, as it removes stale iceoryx2 files.

use super::merge::{merge, MergeError};
use super::netns::{self, Namespaces, NetnsError};
use super::{host_dir, HostRun};
use crate::swarm::gather::RunOutcome;
use covey_node::hosts::{Assignment, HostPlan, Network};
use covey_node::scenario::Scenario;
use covey_node::spec::Period;
use covey_node::transport::{sweep_stale_runs, RunPrefix};
use covey_node::Mode;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How to run N emulated hosts.
#[derive(Clone, Debug)]
pub struct EmulateOptions {
    pub hosts: usize,
    pub assignment: Assignment,
    pub mode: Mode,
    pub rate: Option<Period>,
    pub out: PathBuf,
    pub figures: bool,
    pub quiet: bool,
    pub exe: PathBuf,
    /// Loopback ports even where namespaces are available.
    pub loopback: bool,
    /// More arguments of every host's bridge (certificates, link faults).
    pub bridge_args: Vec<String>,
}

/// Why an emulated run failed.
#[derive(Debug, thiserror::Error)]
pub enum EmulateError {
    #[error("{0}")]
    Plan(String),
    #[error(transparent)]
    Netns(#[from] NetnsError),
    #[error("cannot {what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error("host {host} failed ({status}); its log: {log}")]
    Host { host: u32, status: String, log: String },
    #[error("interrupted; every host was stopped and its resources removed")]
    Interrupted,
    #[error(transparent)]
    Merge(#[from] MergeError),
}

/// What an emulated run did besides its outcome.
#[derive(Debug)]
pub struct Emulated {
    pub outcome: RunOutcome,
    pub network: Network,
    /// Why namespaces were not used (loopback mode).
    pub why_loopback: Option<String>,
    pub plan: HostPlan,
    /// Namespaces that could not be deleted (should be none).
    pub namespaces_left: Vec<String>,
}

/// Free TCP ports on the loopback, one per host (bound and released: a host's bridge binds it
/// moments later).
fn free_ports(n: usize) -> std::io::Result<Vec<u16>> {
    let listeners: Vec<std::net::TcpListener> =
        (0..n).map(|_| std::net::TcpListener::bind("127.0.0.1:0")).collect::<Result<_, _>>()?;
    listeners.iter().map(|l| l.local_addr().map(|a| a.port())).collect()
}

/// Runs `scenario` on `opts.hosts` emulated hosts and merges their records into `opts.out`.
///
/// # Errors
/// The plan is impossible, a namespace cannot be made, a host fails, or the merge fails.
pub fn run_emulated(scenario: &Scenario, opts: &EmulateOptions) -> Result<Emulated, EmulateError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|source| EmulateError::Io { what: "install the signal handlers".into(), source })?;
    }
    // Bad input first, before anything is swept or said.
    covey_node::hosts::assign(&opts.assignment, opts.hosts, &scenario.initial_positions)
        .map_err(|e| EmulateError::Plan(e.to_string()))?;
    let say = |msg: String| {
        if !opts.quiet {
            eprintln!("{msg}");
        }
    };
    let swept_ns = netns::sweep_stale();
    let swept = sweep_stale_runs();
    if swept_ns + swept > 0 {
        say(format!(
            "removed {swept_ns} namespaces and {swept} iceoryx2 resources left by earlier crashed runs"
        ));
    }
    let why_loopback =
        if opts.loopback { Some("asked (--loopback)".to_string()) } else { netns::available().err() };
    let network = if why_loopback.is_some() { Network::Loopback } else { Network::Namespaces };
    let stem = RunPrefix::generate().as_str().trim_end_matches('_').to_string();
    let ports = if network == Network::Loopback {
        free_ports(opts.hosts)
            .map_err(|source| EmulateError::Io { what: "find free ports".into(), source })?
    } else {
        Vec::new()
    };
    let plan =
        HostPlan::emulated(network, &opts.assignment, opts.hosts, &scenario.initial_positions, &stem, &ports)
            .map_err(|e| EmulateError::Plan(e.to_string()))?;
    match &why_loopback {
        None => say(format!("{} hosts in network namespaces joined by veth pairs ({stem}h*)", opts.hosts)),
        Some(why) => {
            say(format!("{} hosts on loopback ports {ports:?}, not in network namespaces: {why}", opts.hosts))
        }
    }
    let mut namespaces =
        if network == Network::Namespaces { Namespaces::create(&plan)? } else { Namespaces::default() };
    let result = run_hosts(scenario, opts, &plan, &stop);
    // Teardown whatever happened: every host's shared memory (its part removes it; a crashed
    // part may not have), then the namespaces and with them the veths.
    if let Ok(prefixes) = plan.prefixes() {
        for p in prefixes {
            p.remove_resources();
        }
    }
    let namespaces_left = namespaces.remove();
    let outcome = result?;
    Ok(Emulated { outcome, network, why_loopback, plan, namespaces_left })
}

fn run_hosts(
    scenario: &Scenario,
    opts: &EmulateOptions,
    plan: &HostPlan,
    stop: &AtomicBool,
) -> Result<RunOutcome, EmulateError> {
    let io = |what: String| move |source| EmulateError::Io { what, source };
    let hosts_dir = opts.out.join("hosts");
    std::fs::create_dir_all(&hosts_dir).map_err(io(format!("create {}", hosts_dir.display())))?;
    let run =
        HostRun { scenario: scenario.file.clone(), mode: opts.mode, rate: opts.rate, plan: plan.clone() };
    let run_path = hosts_dir.join("run.json");
    run.save(&run_path).map_err(io(format!("write {}", run_path.display())))?;
    let mut children: Vec<(u32, Child, PathBuf)> = Vec::new();
    let spawned: Result<(), EmulateError> = (|| {
        for host in &plan.hosts {
            let dir = host_dir(&opts.out, host.id);
            std::fs::create_dir_all(&dir).map_err(io(format!("create {}", dir.display())))?;
            let log_path = hosts_dir.join(format!("host-{}.log", host.id));
            let log =
                std::fs::File::create(&log_path).map_err(io(format!("create {}", log_path.display())))?;
            let mut cmd = Command::new(&opts.exe);
            cmd.args(["host", "--run"])
                .arg(&run_path)
                .args(["--host", &host.id.to_string(), "--out"])
                .arg(&dir);
            cmd.arg("--quiet");
            for a in &opts.bridge_args {
                cmd.arg(format!("--bridge-arg={a}"));
            }
            cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(log);
            let ns = netns::enter_on_spawn(&mut cmd, host.netns.as_deref())
                .map_err(io(format!("open the namespace of host {}", host.id)))?;
            let child = cmd.spawn().map_err(io(format!("start host {}", host.id)))?;
            drop(ns);
            children.push((host.id, child, log_path));
        }
        Ok(())
    })();
    let mut forwarded = false;
    let mut status: Vec<Option<std::process::ExitStatus>> = vec![None; children.len()];
    loop {
        if (stop.load(Ordering::Relaxed) || spawned.is_err()) && !forwarded {
            forwarded = true;
            for (_, c, _) in &children {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(c.id() as i32),
                    nix::sys::signal::SIGTERM,
                );
            }
        }
        for (i, (_, c, _)) in children.iter_mut().enumerate() {
            if status[i].is_none() {
                status[i] = c.try_wait().ok().flatten();
            }
        }
        if status.iter().all(Option::is_some) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    spawned?;
    let interrupted = stop.load(Ordering::Relaxed);
    for ((host, _, log), s) in children.iter().zip(&status) {
        let s = s.expect("every host exited");
        if !s.success() && !interrupted {
            let text = std::fs::read_to_string(log).unwrap_or_default();
            let last = text.lines().last().unwrap_or("no output").to_string();
            return Err(EmulateError::Host { host: *host, status: s.to_string(), log: last });
        }
    }
    let dirs: Vec<PathBuf> = plan.hosts.iter().map(|h| host_dir(&opts.out, h.id)).collect();
    // Interrupted: what the hosts recorded until then, as an interrupted one-host run keeps it.
    merge(&dirs, &opts.out, opts.figures).map_err(|e| {
        if interrupted {
            EmulateError::Interrupted
        } else {
            e.into()
        }
    })
}
