//! `covey`: the one user-facing command.
//!
//! Exit codes: 0 success, 1 a run failed after it started (what was written stays), 2 bad input
//! (command line, scenario file).

mod bench;
mod bridge;
mod capacity;
mod convergence;
mod demo;
mod hosts;
mod record;
mod rehearse;
mod replay;
mod run;
mod run_certs;
mod soak;
mod top;

/// Counts heap allocations per thread (robots report their control loop's count, which must be
/// zero); otherwise the system allocator.
#[global_allocator]
static ALLOCATOR: covey_robot::CountingAllocator = covey_robot::CountingAllocator::new();

use clap::{Args, Parser, Subcommand};
use covey_node::scenario::{self, Overrides, Scenario, ScenarioError, ScenarioFile, PRESETS};
use covey_runtime::report::{self, SimulateOptions, SimulationReport};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "covey",
    version,
    about = "A zero-copy shared-memory swarm runtime for consensus-learning coverage control"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The main job: the paper's 20-robot consensus swarm as processes, checked bit for bit
    /// against the simulator, with the basic controller beside it, a report and the figures.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "covey-out/demo")]
        out: PathBuf,
        /// Simulated seconds of the lockstep phase (default: the paper's 30 s).
        #[arg(long, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Seconds of the realtime phase (the swarm at 100 Hz beside the machine's floor).
        #[arg(long, default_value_t = demo::REALTIME_SECONDS, allow_negative_numbers = true)]
        realtime_seconds: f64,
        /// Skip the realtime phase (the lockstep result and the bit-for-bit check only).
        #[arg(long, conflicts_with = "realtime_seconds")]
        no_realtime: bool,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Simulate a scenario in process (deterministic) and write CSVs, summary.json and figures.
    Simulate(SimulateArgs),
    /// Reproduce the paper's section VI: both presets, each with its figures, and the
    /// consensus-versus-basic comparison of Figs. 4-7 on the same axes.
    Paper(PaperArgs),
    /// Convergence in the time step: a scenario at several dt, with the projected step and the
    /// old clamp; the mean parameter error of each, a table and a figure.
    Convergence(convergence::ConvergenceArgs),
    /// Run the swarm as processes: the sensor oracle, the discovery service and one process per
    /// robot over iceoryx2 shared memory; writes the same outputs as `simulate` plus per-process
    /// counters.
    Run(run::RunArgs),
    /// A soak and fault campaign: a realtime swarm run for a long time while robots, the oracle
    /// and discovery are killed, frozen and restarted; checks that nothing is lost or leaked and
    /// writes soak.json, soak.md and a timeline figure. Exit 1 if an invariant fails.
    Soak(soak::SoakArgs),
    /// A deployment rehearsal: brings the swarm of a manifest up in order with its real-time
    /// settings, runs it, measures every budget and gives a go/no-go (rehearsal.json,
    /// rehearsal.md). Exit 0 on go, 1 on no-go.
    Rehearse(rehearse::RehearseArgs),
    /// A live view of a running run (by its folder or prefix): every process's state, steps,
    /// rate, misses, lateness, data age, memory and restarts, sortable; the swarm as a map; the
    /// totals and the supervisor's events. `--once --json` prints one snapshot for scripts.
    Top(top::TopArgs),
    /// Replay a recording (`--record FILE.mcap`): its states and graphs republished into a fresh
    /// iceoryx2 domain at the recorded timing, for `covey top` or any subscriber; or, with
    /// `--to DIR`, the run's trajectory.csv and metrics.csv rebuilt from it.
    Replay(replay::ReplayArgs),
    /// One host's part of a run across hosts (its oracle, discovery, bridge and robots), on a
    /// real machine with the Zenoh endpoints to listen on and connect to; `covey merge` makes
    /// the run's outputs from every host's folder.
    Host(hosts::HostArgs),
    /// Merge the folders of every host of a run (`covey host --out`) into the run's outputs.
    Merge(hosts::MergeArgs),
    /// (internal) One robot process of a run.
    #[command(hide = true)]
    Robot {
        #[arg(long)]
        spec: PathBuf,
        #[arg(long)]
        id: u32,
        /// Which start of this robot this is: a supervisor restarting a dead robot counts up
        /// (appends to its record, waits for the dead one's publisher slot, resumes if the run
        /// spec says so).
        #[arg(long, default_value_t = 0)]
        incarnation: u64,
    },
    /// (internal) The sensor oracle of a run.
    #[command(hide = true)]
    Oracle {
        #[arg(long)]
        spec: PathBuf,
    },
    /// (internal) The recorder of a run (`--record`, `--foxglove`).
    #[command(hide = true)]
    Recorder {
        #[arg(long)]
        spec: PathBuf,
        #[command(flatten)]
        record: record::RecordArgs,
        #[arg(long, default_value_t = 0)]
        incarnation: u32,
    },
    /// (internal) The discovery service of a run.
    #[command(hide = true)]
    Discovery {
        #[arg(long)]
        spec: PathBuf,
        /// 0 at the start of a run; n after the supervisor restarted it n times.
        #[arg(long, default_value_t = 0)]
        incarnation: u32,
    },
    /// Consensus-messaging latency, timestep jitter, data age and the lockstep tick rate, idle and
    /// under a realtime swarm, beside raw iceoryx2, sockets, a channel and a bare thread.
    Bench(bench::BenchArgs),
    /// The robots x rate grid of realtime swarms this machine holds within a deadline budget.
    Capacity(capacity::CapacityArgs),
    /// (internal) One host's bridge of a run across hosts (Zenoh between hosts).
    #[command(hide = true)]
    Bridge(bridge::BridgeArgs),
    /// (internal) The run's certificates for the bridges (one CA, one per host).
    #[command(hide = true)]
    BridgeCerts(bridge::CertsArgs),
    /// (internal) A Zenoh or UDP peer for the bridge's tests and `covey bench --hosts`.
    #[command(hide = true, subcommand)]
    BridgeProbe(bridge::ProbeArgs),
    /// (internal) A peer process of `covey bench`.
    #[command(hide = true)]
    BenchPeer {
        #[arg(long)]
        spec: String,
    },
    /// List the shipped presets, or print one as TOML.
    Presets {
        /// Print this preset's TOML.
        name: Option<String>,
    },
}

#[derive(Args, Debug)]
struct ScenarioArgs {
    /// A scenario TOML file.
    #[arg(conflicts_with = "preset", required_unless_present = "preset")]
    scenario: Option<PathBuf>,
    /// A shipped preset instead of a file (see `covey presets`).
    #[arg(long)]
    preset: Option<String>,
    /// Simulated seconds (overrides time.duration).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Number of robots, placed uniformly (overrides robots.count).
    #[arg(long)]
    robots: Option<usize>,
    /// Seed of the initial placement and measurement noise (overrides robots.seed).
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(Args, Debug)]
struct SimulateArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Output folder [default: covey-out/<scenario name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    #[command(flatten)]
    record: record::RecordArgs,
    /// Skip the PNG figures.
    #[arg(long)]
    no_figures: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct PaperArgs {
    /// Output folder: one subfolder per preset and the comparison figures at the top.
    #[arg(long, default_value = "covey-out/paper")]
    out: PathBuf,
    /// Simulated seconds (default: the paper's 30 s).
    #[arg(long)]
    duration: Option<f64>,
    /// Seed of the initial placement (both runs start from the same positions).
    #[arg(long)]
    seed: Option<u64>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// An error of the command, with its exit code.
pub(crate) enum Failure {
    BadInput(String),
    Run(String),
}

impl From<ScenarioError> for Failure {
    fn from(e: ScenarioError) -> Self {
        Failure::BadInput(e.to_string())
    }
}

impl From<report::RunError> for Failure {
    fn from(e: report::RunError) -> Self {
        Failure::Run(e.to_string())
    }
}

fn load(args: &ScenarioArgs) -> Result<Scenario, Failure> {
    let file: ScenarioFile = match (&args.scenario, &args.preset) {
        (Some(path), _) => scenario::load_file(path)?,
        (None, Some(name)) => scenario::load_preset(name)?,
        (None, None) => return Err(Failure::BadInput("give a scenario file or --preset NAME".into())),
    };
    let overrides = Overrides { duration: args.duration, robots: args.robots, seed: args.seed };
    Ok(Scenario::new(file, overrides)?)
}

fn print_report(r: &SimulationReport) {
    let m = &r.final_metrics;
    println!(
        "{}: {} steps in {:.2} s ({:.0} steps/s); final param_err {:.3e}, true_pos_err {:.3e}, est_pos_err {:.3e}, lyapunov {:.4e}, disagreement {:.3e}",
        r.name,
        r.steps,
        r.compute_seconds,
        r.steps_per_second(),
        m.parameter_error,
        m.true_position_error,
        m.estimated_position_error,
        m.lyapunov,
        m.disagreement
    );
    println!("  wrote {}", r.out.display());
}

fn simulate(args: SimulateArgs) -> Result<(), Failure> {
    let sc = load(&args.scenario)?;
    args.record.sinks()?;
    let out = args.out.unwrap_or_else(|| PathBuf::from("covey-out").join(&sc.name));
    let opts = SimulateOptions { out, threads: args.threads, figures: !args.no_figures, quiet: args.quiet };
    let r = report::simulate(&sc, &opts)?;
    print_report(&r);
    record::record_simulation(&sc, args.threads, &args.record)
}

fn paper(args: PaperArgs) -> Result<(), Failure> {
    let mut reports = Vec::new();
    for name in ["paper-consensus", "paper-basic"] {
        let file = scenario::load_preset(name)?;
        let sc = Scenario::new(file, Overrides { duration: args.duration, robots: None, seed: args.seed })?;
        let opts = SimulateOptions { out: args.out.join(name), threads: 0, figures: true, quiet: args.quiet };
        let r = report::simulate(&sc, &opts)?;
        print_report(&r);
        reports.push(r);
    }
    let refs: Vec<&SimulationReport> = reports.iter().collect();
    let figures = report::comparison_figures(&args.out, &refs)?;
    println!("comparison figures (consensus and basic on the same axes):");
    for f in figures {
        println!("  {}", f.display());
    }
    Ok(())
}

fn demo_command(
    out: PathBuf,
    duration: Option<f64>,
    realtime: Option<f64>,
    quiet: bool,
) -> Result<(), Failure> {
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(Failure::BadInput(format!("--duration must be positive and finite, got {d}")));
        }
    }
    if let Some(s) = realtime {
        // Below a second the realtime swarm is still starting up: there is nothing to measure.
        if !(s.is_finite() && (1.0..=3600.0).contains(&s)) {
            return Err(Failure::BadInput(format!("--realtime-seconds must be between 1 and 3600, got {s}")));
        }
    }
    let outcome = demo::run(&demo::DemoOptions { out, duration, realtime, quiet }).map_err(Failure::Run)?;
    println!("{}", outcome.headline.trim_end());
    println!("\nreport: {}", outcome.report.display());
    Ok(())
}

fn role<E: std::fmt::Display>(r: Result<(), E>) -> Result<(), Failure> {
    r.map_err(|e| Failure::Run(e.to_string()))
}

fn presets(name: Option<String>) -> Result<(), Failure> {
    match name {
        None => {
            for (n, text) in PRESETS {
                let file = scenario::parse(text, n)?;
                println!("{n:<18} {}", file.description.unwrap_or_default());
            }
        }
        Some(n) => {
            let (_, text) = PRESETS
                .iter()
                .find(|(p, _)| *p == n)
                .ok_or_else(|| Failure::from(ScenarioError::UnknownPreset { name: n.clone() }))?;
            print!("{text}");
        }
    }
    Ok(())
}

/// Parses the command line; usage errors become one line (exit 2), help and version print as usual.
fn parse_cli() -> Result<Cli, ExitCode> {
    Cli::try_parse().map_err(|e| {
        use clap::error::ErrorKind;
        if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) || !e.use_stderr() {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        eprintln!("error: {} (see `covey --help`)", clap_line(&e));
        ExitCode::from(2)
    })
}

/// A usage error of clap's as one line, without its `error: ` (clap's message and, when it ends
/// in a colon, the next line, which names what it means).
pub(crate) fn clap_line(e: &clap::Error) -> String {
    let rendered = e.render().to_string();
    let mut lines = rendered.lines().map(str::trim).filter(|l| !l.is_empty());
    let first = lines.next().unwrap_or("invalid command line");
    let mut message = first.strip_prefix("error: ").unwrap_or(first).to_string();
    if message.ends_with(':') {
        // "the following required arguments were not provided:" names them on the next line.
        if let Some(next) = lines.next() {
            message = format!("{message} {next}");
        }
    }
    message
}

/// Restores the default action of SIGPIPE, so that `covey simulate ... | head` ends quietly as
/// Unix tools do: Rust ignores SIGPIPE, which turns a closed pipe into a panic at the next print.
/// Only for commands that start no processes: the launcher writes to its children's stdin and
/// must survive a child that died early.
#[allow(unsafe_code)]
fn default_sigpipe() {
    use nix::sys::signal::{signal, SigHandler, Signal};
    // SAFETY: installing SIG_DFL runs no handler code of ours; this happens at start-up, before
    // any thread exists.
    let _ = unsafe { signal(Signal::SIGPIPE, SigHandler::SigDfl) };
}

fn main() -> ExitCode {
    let cli = match parse_cli() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    if matches!(
        cli.command,
        Command::Simulate(_)
            | Command::Paper(_)
            | Command::Convergence(_)
            | Command::Presets { .. }
            | Command::Top(_)
            | Command::Replay(_)
    ) {
        default_sigpipe();
    }
    let result = match cli.command {
        Command::Simulate(a) => simulate(a),
        Command::Paper(a) => paper(a),
        Command::Convergence(a) => convergence::run(a),
        Command::Presets { name } => presets(name),
        Command::Demo { out, duration, realtime_seconds, no_realtime, quiet } => {
            demo_command(out, duration, (!no_realtime).then_some(realtime_seconds), quiet)
        }
        Command::Run(a) => run::run(a),
        Command::Host(a) => hosts::host(a),
        Command::Merge(a) => hosts::merge_command(a),
        Command::Soak(a) => soak::run(a),
        Command::Rehearse(a) => rehearse::run(a),
        Command::Top(a) => top::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Robot { spec, id, incarnation } => {
            role(covey_robot::join_run(&covey_robot::RobotArgs { spec: &spec, id, incarnation }))
        }
        Command::Oracle { spec } => role(covey_oracle::serve_measurements(&spec)),
        Command::Discovery { spec, incarnation } => role(covey_discovery::serve_graph(&spec, incarnation)),
        Command::Recorder { spec, record: r, incarnation } => record::recorder(&spec, &r, incarnation),
        Command::Bench(a) => bench::run(a),
        Command::Capacity(a) => capacity::run(a),
        Command::BenchPeer { spec } => bench::peer(&spec),
        Command::Bridge(a) => bridge::run(a),
        Command::BridgeCerts(a) => bridge::certs(a),
        Command::BridgeProbe(a) => bridge::probe(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::BadInput(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Run(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(1)
        }
    }
}
