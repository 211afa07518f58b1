//! `covey run`: one scenario as a swarm of processes (or across emulated hosts with `--hosts`).

use crate::{hosts, load, print_report, record, Failure};
use clap::Args;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ModeArg {
    /// Step k+1 from the states of step k: byte-identical to `covey simulate`.
    Lockstep,
    /// Periodic loops at --rate-hz on absolute deadlines, with the newest data.
    Realtime,
}

impl From<ModeArg> for covey_node::Mode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Lockstep => covey_node::Mode::Lockstep,
            ModeArg::Realtime => covey_node::Mode::Realtime,
        }
    }
}

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    scenario: crate::ScenarioArgs,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = ModeArg::Lockstep)]
    mode: ModeArg,
    /// Loop rate of realtime robots [default: 1 / the scenario's dt].
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Output folder [default: covey-out/run-<scenario name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip the PNG figures.
    #[arg(long)]
    no_figures: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    /// Robot ids not started by the launcher: they join from outside (hardware in the loop, a
    /// test harness) with their own ports and ready file in <out>/processes.
    #[arg(long, value_delimiter = ',')]
    external_robots: Vec<u32>,
    /// Across hosts: N hosts emulated on this machine, each in its own network namespace (or
    /// on its own loopback port), with Zenoh bridges between them (docs/HOSTS.md).
    #[arg(long, conflicts_with = "external_robots")]
    hosts: Option<usize>,
    /// With --hosts: how robots are given to hosts.
    #[arg(long, value_enum, default_value_t = hosts::AssignArg::RoundRobin, requires = "hosts")]
    assign: hosts::AssignArg,
    /// With --hosts: loopback ports even where network namespaces are available.
    #[arg(long, requires = "hosts")]
    loopback: bool,
    #[command(flatten)]
    link_faults: hosts::LinkFaultArgs,
    /// With --hosts: Zenoh between the hosts over TLS with mutual authentication and access
    /// control (each host publishes only its own states), with certificates made for the run
    /// and removed when it ends.
    #[arg(long, requires = "hosts")]
    tls: bool,
    #[command(flatten)]
    record: record::RecordArgs,
}

pub fn run(args: RunArgs) -> Result<(), Failure> {
    use covey_node::Mode;
    use covey_runtime::swarm::launcher::{self, RunOptions};
    let sc = load(&args.scenario)?;
    let rate = hosts::rate_of(args.rate_hz)?;
    let mode = Mode::from(args.mode);
    let out = args.out.unwrap_or_else(|| PathBuf::from("covey-out").join(format!("run-{}", sc.name)));
    if let Some(n) = args.hosts {
        args.record.refuse_across_hosts("a run across hosts (--hosts)")?;
        let e = hosts::EmulatedRun {
            hosts: n,
            assign: args.assign,
            loopback: args.loopback,
            faults: &args.link_faults,
            tls: args.tls,
        };
        return hosts::run_hosts(&sc, &e, mode, rate, out, !args.no_figures, args.quiet);
    }
    if let Some(flag) = args.link_faults.first_given() {
        return Err(Failure::BadInput(format!("{flag} needs --hosts (link faults are between hosts)")));
    }
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))?;
    if let Some(bad) = args.external_robots.iter().find(|&&id| id as usize >= sc.robots()) {
        return Err(Failure::BadInput(format!(
            "--external-robots: robot {bad} is not below the robot count {}",
            sc.robots()
        )));
    }
    let opts = RunOptions {
        mode,
        rate,
        out,
        figures: !args.no_figures,
        quiet: args.quiet,
        exe,
        external_robots: args.external_robots,
    };
    let extra = launcher::LaunchSettings { recording: args.record.launch()?, ..Default::default() };
    let outcome =
        launcher::run_and_gather_with(&sc, &opts, &extra).map_err(|e| Failure::Run(e.to_string()))?;
    let r = &outcome.report;
    print_report(r);
    let robots: Vec<_> = outcome.counters.iter().filter(|c| c.role == "robot").collect();
    let misses: u64 = robots.iter().map(|c| c.deadline_misses).sum();
    let rss = robots.iter().map(|c| c.max_rss_kb).max().unwrap_or(0);
    println!(
        "  {} robot processes, connected in {:.2} s, ran {:.2} s wall ({:.0} steps/s); deadline misses {misses}, max RSS per robot {:.1} MB",
        robots.len(),
        outcome.facts.connected_s,
        outcome.facts.wall_s,
        if outcome.facts.wall_s > 0.0 { r.steps as f64 / outcome.facts.wall_s } else { 0.0 },
        rss as f64 / 1024.0
    );
    for e in outcome.events.iter().take(10) {
        println!("  discovery: robot {} {} (epoch {})", e.robot, e.kind, e.epoch);
    }
    if outcome.events.len() > 10 {
        println!("  discovery: {} membership events in all (summary.json lists them)", outcome.events.len());
    }
    if !outcome.facts.leftover_resources.is_empty() {
        return Err(Failure::Run(format!(
            "iceoryx2 resources of the run were left behind: {}",
            outcome.facts.leftover_resources.join(", ")
        )));
    }
    if outcome.facts.interrupted {
        return Err(Failure::Run("the run was interrupted; the outputs hold what was recorded".into()));
    }
    if !outcome.failed.is_empty() {
        for f in &outcome.failed {
            eprintln!("  {f}");
        }
    }
    if let Some(why) = outcome.errored_sentence() {
        return Err(Failure::Run(why));
    }
    Ok(())
}
