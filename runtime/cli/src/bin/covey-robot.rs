//! `covey-robot`: one robot process of a run, the robot role alone, as `covey robot` is.
//!
//! The launcher starts robots with it when it sits beside `covey` (cargo builds both), and with
//! `covey robot` otherwise. Why a binary of its own: a robot that locks its memory
//! (`mlockall`, the rehearsal's settings) makes every mapped page of its executable resident, and
//! `covey` carries the bridge's Zenoh and tokio and the recorder's Foxglove server, which no robot
//! runs: 35 MB of the 55 MB a locked robot of `covey` held. On a robot computer this is the
//! program that would be deployed.
//!
//! Exit codes as `covey`'s: 0 success, 1 the robot failed, 2 bad arguments.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// Counts heap allocations per thread, as `covey` does: the robot reports its control loop's
/// count, which must be zero.
#[global_allocator]
static ALLOCATOR: covey_robot::CountingAllocator = covey_robot::CountingAllocator::new();

/// One robot process of a run (started by covey's launcher).
#[derive(Parser, Debug)]
#[command(name = "covey-robot", version)]
struct RobotCli {
    /// The run's `processes/run.json`.
    #[arg(long)]
    spec: PathBuf,
    #[arg(long)]
    id: u32,
    /// Which start of this robot this is (a supervisor restarting a dead robot counts up).
    #[arg(long, default_value_t = 0)]
    incarnation: u64,
}

fn main() -> ExitCode {
    let cli = match RobotCli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            let text = e.to_string();
            eprintln!("{}", text.lines().next().unwrap_or("covey-robot: bad arguments"));
            return ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let args = covey_robot::RobotArgs { spec: &cli.spec, id: cli.id, incarnation: cli.incarnation };
    match covey_robot::join_run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
