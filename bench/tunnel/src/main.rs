//! `covey-tunnel-bench`: iceoryx2's own Zenoh tunnel (`iceoryx2-link-tunnel` over
//! `iceoryx2-integrations-zenoh-link-carrier`, 0.10) between two network namespaces joined by a
//! veth pair, measured one way as `covey bench --hosts` measures covey's bridges.
//!
//! - `run --out DIR [--ticks N] [--interval-us U] [--robots R] [--wake reactive|woken|poll|all]
//!   [--max-publishers P]` (P publisher slots a state service, 2 by default: see `measure`):
//!   makes the namespaces, starts one tunnel in each, publishes R robot states a tick in host
//!   0's iceoryx2 domain and reads them in host 1's as a neighbour does; writes
//!   `DIR/tunnel.json` and `DIR/tunnel.md` and prints the table.
//! - `tunnel --prefix P ...`: one host's tunnel (started by `run` inside a namespace).
//! - `wake-race [--rounds N] [--burst B]`: counts lost wake-ups of a process-local event
//!   notified from another thread, as the Zenoh carrier wakes the tunnel (see `race`).

mod args;
mod error;
mod measure;
mod pair;
mod race;
mod tunnel;

use error::Error;
use std::process::ExitCode;

const USAGE: &str = "usage: covey-tunnel-bench run --out DIR [--ticks N] [--interval-us U] \
                     [--robots R] [--wake reactive|woken|poll|all] [--max-publishers P] (root, ip netns)";

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let result = match argv.first().map(String::as_str) {
        Some("run") => measure::main(&argv[1..]),
        Some("tunnel") => tunnel::main(&argv[1..]),
        Some("wake-race") => race::main(&argv[1..]),
        Some(other) => Err(Error::Usage(format!("unknown command `{other}`; {USAGE}"))),
        None => Err(Error::Usage(USAGE.into())),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("covey-tunnel-bench: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
