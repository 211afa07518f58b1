//! Across hosts on the command line: `covey host` (one host's part, on a real machine or as a
//! child of `covey run --hosts N`), `covey merge` (the hosts' folders into the run's outputs) and
//! the `--hosts` side of `covey run`.

use crate::{load, print_report, Failure, ScenarioArgs};
use clap::{Args, ValueEnum};
use covey_node::hosts::{assign, Assignment, Host, HostPlan, Network};
use covey_node::spec::Period;
use covey_node::transport::RunPrefix;
use covey_node::Mode;
use covey_runtime::hosts::emulate::{run_emulated, EmulateOptions};
use covey_runtime::hosts::merge::merge;
use covey_runtime::hosts::part::{run_part, PartOptions};
use covey_runtime::hosts::HostRun;
use covey_runtime::swarm::gather::RunOutcome;
use std::path::PathBuf;

/// How robots are given to hosts.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum AssignArg {
    /// Robot i to host i mod N.
    RoundRobin,
    /// Vertical strips of Q, equal in robots (westmost robots on host 0).
    Region,
}

impl AssignArg {
    pub(crate) fn rule(self) -> Assignment {
        match self {
            AssignArg::RoundRobin => Assignment::RoundRobin,
            AssignArg::Region => Assignment::Region,
        }
    }
}

#[derive(Args, Debug)]
pub(crate) struct HostArgs {
    /// The run every host shares (written by `covey run --hosts N`); instead of the scenario,
    /// mode, rate, --hosts and the endpoints.
    #[arg(long, conflicts_with_all = ["scenario", "preset", "hosts", "listen", "connect"])]
    run: Option<PathBuf>,
    /// A scenario TOML file (every host of the run must be given the same).
    scenario: Option<PathBuf>,
    /// A shipped preset instead of a file.
    #[arg(long)]
    preset: Option<String>,
    /// Simulated seconds (overrides time.duration).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Number of robots (overrides robots.count).
    #[arg(long)]
    robots: Option<usize>,
    /// Seed of the initial placement (overrides robots.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = crate::run::ModeArg::Lockstep)]
    mode: crate::run::ModeArg,
    /// Loop rate of realtime robots [default: 1 / the scenario's dt].
    #[arg(long)]
    rate_hz: Option<f64>,
    /// How many hosts the run has.
    #[arg(long)]
    hosts: Option<usize>,
    /// This host's id, 0..hosts.
    #[arg(long)]
    host: u32,
    /// How robots are given to hosts (the same on every host).
    #[arg(long, value_enum, default_value_t = AssignArg::RoundRobin)]
    assign: AssignArg,
    /// A Zenoh endpoint this host's bridge listens on (`tcp/0.0.0.0:7447`); repeatable.
    #[arg(long)]
    listen: Vec<String>,
    /// A Zenoh endpoint of another host to connect to (`tcp/192.168.1.10:7447`); repeatable.
    #[arg(long)]
    connect: Vec<String>,
    /// This host's folder: its records for `covey merge`.
    #[arg(long)]
    out: PathBuf,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    link_faults: LinkFaultArgs,
    /// One more argument of the bridge (`--bridge-arg=--tls --bridge-arg=DIR`); repeatable.
    #[arg(long, allow_hyphen_values = true)]
    bridge_arg: Vec<String>,
}

#[derive(Args, Debug)]
pub(crate) struct MergeArgs {
    /// Every host's folder (`covey host --out`), in any order.
    #[arg(required = true)]
    hosts: Vec<PathBuf>,
    /// Where the run's outputs go.
    #[arg(long)]
    out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    no_figures: bool,
}

/// The link faults of `covey run --hosts N` (handed to every host's bridge) and of `covey host`
/// (to its own bridge: what it receives); docs/HOSTS.md.
#[derive(Args, Debug, Default)]
pub(crate) struct LinkFaultArgs {
    /// With --hosts: a fault plan TOML whose `[[link]]` and `[[partition]]` tables apply to
    /// what each bridge receives (`seed` too); the flags below come on top for every link.
    #[arg(long)]
    link_faults: Option<PathBuf>,
    /// With --hosts: delay every state between hosts by this many milliseconds (fixed part).
    #[arg(long, allow_negative_numbers = true)]
    delay_ms: Option<f64>,
    /// With --hosts: plus a uniform draw in [-jitter, +jitter] milliseconds.
    #[arg(long, allow_negative_numbers = true)]
    jitter_ms: Option<f64>,
    /// With --hosts: drop a state between hosts with this probability.
    #[arg(long, allow_negative_numbers = true)]
    loss: Option<f64>,
    /// With --hosts: deliver a state between hosts twice with this probability.
    #[arg(long, allow_negative_numbers = true)]
    duplicate: Option<f64>,
    /// With --hosts: hold a state back behind its link's next one with this probability.
    #[arg(long, allow_negative_numbers = true)]
    reorder: Option<f64>,
    /// With --hosts: seed of the link-fault draws [default: the plan's seed, else 1].
    #[arg(long)]
    link_seed: Option<u64>,
}

impl LinkFaultArgs {
    /// The first of these flags given, if any (`covey run` takes them only with --hosts).
    pub(crate) fn first_given(&self) -> Option<&'static str> {
        let given = [
            ("--link-faults", self.link_faults.is_some()),
            ("--delay-ms", self.delay_ms.is_some()),
            ("--jitter-ms", self.jitter_ms.is_some()),
            ("--loss", self.loss.is_some()),
            ("--duplicate", self.duplicate.is_some()),
            ("--reorder", self.reorder.is_some()),
            ("--link-seed", self.link_seed.is_some()),
        ];
        given.into_iter().find_map(|(flag, on)| on.then_some(flag))
    }

    /// The bridges' arguments for these faults, checked against a run of `hosts` hosts.
    fn bridge_args(&self, hosts: usize) -> Result<Vec<String>, Failure> {
        use covey_bridge::faults::{FaultError, LinkFault, LinkFaults};
        let mut args = Vec::new();
        if let Some(plan) = &self.link_faults {
            let shown = |e: FaultError| match e {
                e @ (FaultError::Read { .. } | FaultError::Parse { .. }) => Failure::BadInput(e.to_string()),
                e => Failure::BadInput(format!("--link-faults {}: {e}", plan.display())),
            };
            LinkFaults::load(plan).and_then(|f| f.validate(hosts)).map_err(shown)?;
            // The bridges run in other folders (and namespaces): the plan's absolute path.
            let abs = std::path::absolute(plan)
                .map_err(|e| Failure::BadInput(format!("--link-faults {}: {e}", plan.display())))?;
            args.extend(["--link-faults".to_string(), abs.display().to_string()]);
        }
        let flags = [
            ("delay-ms", self.delay_ms),
            ("jitter-ms", self.jitter_ms),
            ("loss", self.loss),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
        ];
        let every = LinkFault {
            delay_ms: self.delay_ms.unwrap_or(0.0),
            jitter_ms: self.jitter_ms.unwrap_or(0.0),
            loss: self.loss.unwrap_or(0.0),
            duplicate: self.duplicate.unwrap_or(0.0),
            reorder: self.reorder.unwrap_or(0.0),
            ..LinkFault::default()
        };
        LinkFaults { links: vec![every], ..Default::default() }.validate(hosts).map_err(|e| match e {
            FaultError::Value { key, what, value } => {
                Failure::BadInput(format!("--{} must be {what}, got {value}", key.replace('_', "-")))
            }
            e => Failure::BadInput(e.to_string()),
        })?;
        for (flag, v) in flags {
            if let Some(v) = v {
                args.extend([format!("--{flag}"), v.to_string()]);
            }
        }
        if let Some(seed) = self.link_seed {
            args.extend(["--seed".to_string(), seed.to_string()]);
        }
        Ok(args)
    }
}

pub(crate) fn rate_of(hz: Option<f64>) -> Result<Option<Period>, Failure> {
    hz.map(Period::from_hz).transpose().map_err(|e| Failure::BadInput(format!("--rate-hz: {e}")))
}

fn exe() -> Result<PathBuf, Failure> {
    std::env::current_exe().map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))
}

/// The run of a real machine's host: the plan by the rule, this host's endpoints and prefix.
fn machine_run(args: &HostArgs) -> Result<HostRun, Failure> {
    let scenario_args = ScenarioArgs {
        scenario: args.scenario.clone(),
        preset: args.preset.clone(),
        duration: args.duration,
        robots: args.robots,
        seed: args.seed,
    };
    let sc = load(&scenario_args)?;
    let n = args.hosts.ok_or_else(|| Failure::BadInput("give --hosts N (or --run FILE)".into()))?;
    if args.host as usize >= n {
        return Err(Failure::BadInput(format!("--host {} is not below --hosts {n}", args.host)));
    }
    if args.listen.is_empty() && args.connect.is_empty() && n > 1 {
        return Err(Failure::BadInput("give this host's --listen or --connect endpoints".into()));
    }
    check_endpoints(args, n)?;
    let rule = args.assign.rule();
    let lists = assign(&rule, n, &sc.initial_positions).map_err(|e| Failure::BadInput(e.to_string()))?;
    let prefix = RunPrefix::generate();
    let hosts = lists
        .into_iter()
        .enumerate()
        .map(|(h, robots)| {
            let me = h as u32 == args.host;
            Host {
                id: h as u32,
                robots,
                listen: if me { args.listen.clone() } else { Vec::new() },
                connect: if me { args.connect.clone() } else { Vec::new() },
                prefix: if me { prefix.as_str().to_string() } else { String::new() },
                netns: None,
            }
        })
        .collect();
    Ok(HostRun {
        scenario: sc.file.clone(),
        mode: Mode::from(args.mode),
        rate: rate_of(args.rate_hz)?,
        plan: HostPlan { network: Network::Machines, assignment: rule, hosts },
    })
}

/// The Zenoh endpoints as the bridge's session will read them (`<protocol>/<address>`), so that
/// a malformed one is refused here rather than stopping the bridge at its start.
fn check_endpoints(args: &HostArgs, hosts: usize) -> Result<(), Failure> {
    for (flag, endpoints) in [("--listen", &args.listen), ("--connect", &args.connect)] {
        for e in endpoints {
            if !e.split_once('/').is_some_and(|(p, a)| !p.is_empty() && !a.is_empty()) {
                return Err(Failure::BadInput(format!(
                    "{flag} {e}: a Zenoh endpoint is <protocol>/<address>, e.g. tcp/0.0.0.0:7447"
                )));
            }
            let plan = covey_bridge::session::SessionPlan {
                me: args.host,
                hosts,
                listen: if flag == "--listen" { vec![e.clone()] } else { Vec::new() },
                connect: if flag == "--connect" { vec![e.clone()] } else { Vec::new() },
                tls: None,
            };
            if let Err(why) = covey_bridge::session::config(&plan) {
                // Zenoh's message, without the source locations it appends.
                let why = why.to_string();
                let why = why.split(" at /").next().unwrap_or(&why).split_whitespace().collect::<Vec<_>>();
                return Err(Failure::BadInput(format!("{flag} {e}: {}", why.join(" "))));
            }
        }
    }
    Ok(())
}

/// `covey host`.
pub(crate) fn host(args: HostArgs) -> Result<(), Failure> {
    let run = match &args.run {
        Some(path) => HostRun::load(path).map_err(Failure::BadInput)?,
        None => machine_run(&args)?,
    };
    crate::bridge::check_extra_args(args.host, run.plan.hosts.len(), &args.bridge_arg)?;
    let mut bridge_args = args.link_faults.bridge_args(run.plan.hosts.len())?;
    bridge_args.extend(args.bridge_arg.iter().cloned());
    let opts =
        PartOptions { host: args.host, dir: args.out.clone(), exe: exe()?, quiet: args.quiet, bridge_args };
    let facts = run_part(&run, &opts).map_err(|e| match e {
        covey_runtime::hosts::part::PartError::Invalid(m) => Failure::BadInput(m),
        e => Failure::Run(e.to_string()),
    })?;
    if !args.quiet {
        println!(
            "host {}: robots {:?}, connected in {:.2} s, ran {:.2} s; records in {} (merge them with `covey merge`)",
            facts.host,
            facts.robots,
            facts.connected_s,
            facts.wall_s,
            args.out.display()
        );
    }
    if !facts.leftover_resources.is_empty() {
        return Err(Failure::Run(format!(
            "iceoryx2 resources of host {} were left behind: {}",
            facts.host,
            facts.leftover_resources.join(", ")
        )));
    }
    Ok(())
}

/// `covey merge`.
pub(crate) fn merge_command(args: MergeArgs) -> Result<(), Failure> {
    let outcome = merge(&args.hosts, &args.out, !args.no_figures).map_err(|e| Failure::Run(e.to_string()))?;
    print_report(&outcome.report);
    print_links(&args.out);
    report_failed(&outcome);
    Ok(())
}

/// The links' table and the neighbour data's ages the merge wrote (links.md), indented.
fn print_links(out: &std::path::Path) {
    if let Some(r) = covey_runtime::hosts::links::load(out) {
        for line in covey_runtime::hosts::links::text(&r).lines() {
            println!("  {line}");
        }
    }
}

fn report_failed(outcome: &RunOutcome) {
    for f in &outcome.failed {
        eprintln!("  {f}");
    }
}

/// `covey run --hosts N`.
pub(crate) struct EmulatedRun<'a> {
    pub hosts: usize,
    pub assign: AssignArg,
    pub loopback: bool,
    pub faults: &'a LinkFaultArgs,
    /// Zenoh between the hosts over TLS with the run's own certificates.
    pub tls: bool,
}

/// `covey run --hosts N`: the emulated hosts, merged.
pub(crate) fn run_hosts(
    sc: &covey_node::scenario::Scenario,
    e: &EmulatedRun<'_>,
    mode: Mode,
    rate: Option<Period>,
    out: PathBuf,
    figures: bool,
    quiet: bool,
) -> Result<(), Failure> {
    let mut bridge_args = e.faults.bridge_args(e.hosts.max(1))?;
    // Removed below, or when this ends (drop), however the run ends.
    let certs = crate::run_certs::for_run(e.tls, sc, e.hosts, &e.assign.rule(), &mut bridge_args)?;
    let opts = EmulateOptions {
        hosts: e.hosts,
        assignment: e.assign.rule(),
        mode,
        rate,
        out,
        figures,
        quiet,
        exe: exe()?,
        loopback: e.loopback,
        bridge_args,
    };
    let result = run_emulated(sc, &opts);
    let certs_left = certs.map(crate::run_certs::RunCerts::remove).transpose()?;
    let done = result.map_err(|err| match err {
        covey_runtime::hosts::emulate::EmulateError::Plan(m) => Failure::BadInput(m),
        err => Failure::Run(err.to_string()),
    })?;
    print_report(&done.outcome.report);
    let net = match &done.why_loopback {
        None => "network namespaces joined by veth pairs".to_string(),
        Some(why) => format!("loopback ports (no network namespaces: {why})"),
    };
    println!("  {} hosts on {net}", done.plan.hosts.len());
    if let Some(dir) = certs_left {
        println!(
            "  Zenoh between hosts over TLS with mutual authentication and access control; the run's certificates ({}) removed",
            dir.display()
        );
    }
    for h in &done.plan.hosts {
        println!("  host {}: robots {:?}, listens on {}", h.id, h.robots, h.listen.join(" "));
    }
    print_links(&done.outcome.report.out);
    report_failed(&done.outcome);
    if !done.namespaces_left.is_empty() {
        return Err(Failure::Run(format!(
            "namespaces were left behind: {}",
            done.namespaces_left.join(", ")
        )));
    }
    if !done.outcome.facts.leftover_resources.is_empty() {
        return Err(Failure::Run(format!(
            "iceoryx2 resources of the run were left behind: {}",
            done.outcome.facts.leftover_resources.join(", ")
        )));
    }
    if done.outcome.facts.interrupted {
        return Err(Failure::Run("the run was interrupted; the outputs hold what was recorded".into()));
    }
    if let Some(why) = done.outcome.errored_sentence() {
        return Err(Failure::Run(why));
    }
    Ok(())
}
