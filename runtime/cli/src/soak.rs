//! `covey soak`: the command line of a soak and fault campaign.

use crate::{load, Failure, ScenarioArgs};
use clap::Args;
use covey_runtime::soak::{self, SoakLimits, SoakOptions};
use covey_runtime::swarm::faults::{FaultAction, FaultEntry, FaultPlan, KillRobots, RestartPolicy};
use covey_runtime::swarm::launcher::LaunchSettings;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args, Debug)]
pub struct SoakArgs {
    /// A scenario TOML file.
    #[arg(conflicts_with = "preset", required_unless_present = "preset")]
    scenario: Option<PathBuf>,
    /// A shipped preset instead of a file (see `covey presets`).
    #[arg(long)]
    preset: Option<String>,
    /// Number of robots, placed uniformly (overrides robots.count).
    #[arg(long)]
    robots: Option<usize>,
    /// How long to run: seconds, or with a unit (90s, 10m, 1h).
    #[arg(long, default_value = "60s")]
    duration: String,
    /// Seed of the placement (overrides robots.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Loop rate of the robots, Hz.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    rate_hz: f64,
    /// A fault plan (TOML; see docs/SOAK.md). The flags below add to it.
    #[arg(long)]
    faults: Option<PathBuf>,
    /// Restart policy of the supervisor [default: the plan's, else on-failure].
    #[arg(long, value_enum)]
    restart: Option<PolicyArg>,
    /// Seconds before a process is restarted (doubles with each further restart of it).
    #[arg(long, allow_negative_numbers = true)]
    restart_delay: Option<f64>,
    /// SIGKILL this fraction of the robots, spread over the middle 80% of the run.
    #[arg(long, allow_negative_numbers = true)]
    kill_robots: Option<f64>,
    /// SIGKILL the oracle at this second.
    #[arg(long, allow_negative_numbers = true)]
    kill_oracle_at: Option<f64>,
    /// SIGKILL discovery at this second.
    #[arg(long, allow_negative_numbers = true)]
    kill_discovery_at: Option<f64>,
    /// SIGSTOP a random robot at this second ...
    #[arg(long, allow_negative_numbers = true)]
    freeze_robot_at: Option<f64>,
    /// ... for this many seconds, then SIGCONT.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    freeze_for: f64,
    /// Seconds at the start whose growth of memory and descriptors does not count
    /// [default: 10% of the run, at least 10 s, at most 120 s].
    #[arg(long, allow_negative_numbers = true)]
    warmup: Option<f64>,
    /// Seconds between two looks at the swarm's accounts [default: 1, 5 for runs over 10 min].
    #[arg(long, allow_negative_numbers = true)]
    sample_every: Option<f64>,
    /// Output folder [default: covey-out/soak].
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    record: crate::record::RecordArgs,
    /// Across this many hosts emulated on this machine (network namespaces as root, loopback
    /// ports otherwise), as `covey run --hosts N`.
    #[arg(long)]
    hosts: Option<usize>,
    /// How robots are given to hosts.
    #[arg(long, value_enum, default_value_t = crate::hosts::AssignArg::RoundRobin, requires = "hosts")]
    assign: crate::hosts::AssignArg,
    /// Loopback ports even as root (the partition is then cut by the bridges).
    #[arg(long, requires = "hosts")]
    loopback: bool,
    /// The host the faults across hosts hit (its bridge, its partition, its oracle and
    /// discovery) [default: the last host].
    #[arg(long, requires = "hosts")]
    fault_host: Option<u32>,
    /// SIGKILL the fault host's bridge at this second (restarted by the policy).
    #[arg(long, allow_negative_numbers = true, requires = "hosts")]
    kill_bridge_at: Option<f64>,
    /// Cut the fault host off from the others at this second ...
    #[arg(long, allow_negative_numbers = true, requires = "hosts")]
    partition_at: Option<f64>,
    /// ... for this many seconds, then heal.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    partition_for: f64,
    /// Zenoh between the hosts over TLS with mutual authentication and access control, with
    /// certificates made for the soak and removed at its teardown (as `covey run --hosts --tls`).
    #[arg(long, requires = "hosts")]
    tls: bool,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum PolicyArg {
    Never,
    OnFailure,
    Always,
}

/// Units a soak's duration may take (humantime's spellings of seconds, minutes and hours): a
/// soak runs for seconds to hours, and a unit such as days or months is more likely a slip than a
/// run that long.
const DURATION_UNITS: &[&str] = &[
    "s", "sec", "secs", "second", "seconds", "m", "min", "mins", "minute", "minutes", "h", "hr", "hrs",
    "hour", "hours",
];

/// Seconds from "90" (a bare number is seconds), "90s", "10m", "1.5h", "1h 30m" (humantime).
pub fn parse_duration(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let secs = match t.parse::<f64>() {
        Ok(v) => v,
        Err(_) => {
            let mut units = t.split(|c: char| !c.is_ascii_alphabetic()).filter(|u| !u.is_empty());
            if let Some(other) = units.find(|u| !DURATION_UNITS.contains(u)) {
                return Err(format!("--duration: unknown unit `{other}` in `{text}` (use s, m or h)"));
            }
            humantime::parse_duration(t)
                .map_err(|e| format!("--duration must be a positive number of seconds (or 90s, 10m, 1h), got `{text}`: {e}"))?
                .as_secs_f64()
        }
    };
    if secs.is_finite() && secs > 0.0 {
        Ok(secs)
    } else {
        Err(format!("--duration must be a positive number of seconds (or 90s, 10m, 1h), got `{text}`"))
    }
}

fn positive(name: &str, v: f64) -> Result<f64, Failure> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Failure::BadInput(format!("{name} must be positive and finite, got {v}")))
    }
}

/// The plan file with the flags added.
fn plan(args: &SoakArgs) -> Result<FaultPlan, Failure> {
    let mut plan = match &args.faults {
        Some(path) => FaultPlan::load(path).map_err(|e| Failure::BadInput(e.to_string()))?,
        None => FaultPlan::default(),
    };
    let mut restart = plan.restart.clone().unwrap_or_else(|| covey_runtime::swarm::faults::Restart {
        policy: RestartPolicy::OnFailure,
        ..Default::default()
    });
    if let Some(p) = args.restart {
        restart.policy = match p {
            PolicyArg::Never => RestartPolicy::Never,
            PolicyArg::OnFailure => RestartPolicy::OnFailure,
            PolicyArg::Always => RestartPolicy::Always,
        };
    }
    if let Some(d) = args.restart_delay {
        if !(d.is_finite() && d >= 0.0) {
            return Err(Failure::BadInput(format!("--restart-delay must be a non-negative number, got {d}")));
        }
        restart.delay_s = d;
        restart.max_delay_s = restart.max_delay_s.max(d);
    }
    plan.restart = Some(restart);
    if let Some(f) = args.kill_robots {
        plan.kill_robots = Some(KillRobots { fraction: Some(f), count: None, from_s: None, to_s: None });
    }
    let mut add = |at: Option<f64>, action, process: &str, for_s| {
        if let Some(at_s) = at {
            plan.faults.push(FaultEntry { at_s, action, process: process.to_string(), for_s });
        }
    };
    add(args.kill_oracle_at, FaultAction::Kill, "oracle", None);
    add(args.kill_discovery_at, FaultAction::Kill, "discovery", None);
    add(args.freeze_robot_at, FaultAction::Stop, "random-robot", Some(args.freeze_for));
    Ok(plan)
}

/// The soak across hosts of `--hosts N` and its faults, checked before anything starts.
fn hosts_options(
    args: &SoakArgs,
    sc: &covey_node::scenario::Scenario,
    duration_s: f64,
) -> Result<Option<soak::HostsOptions>, Failure> {
    let Some(n) = args.hosts else { return Ok(None) };
    if n < 2 {
        return Err(Failure::BadInput(format!(
            "--hosts must be at least 2 for a soak across hosts, got {n}"
        )));
    }
    args.record.refuse_across_hosts("a soak across hosts (--hosts)")?;
    // The plan's own refusals (more hosts than robots) are bad input too.
    covey_node::hosts::assign(&args.assign.rule(), n, &sc.initial_positions)
        .map_err(|e| Failure::BadInput(format!("--hosts {n}: {e}")))?;
    let host = args.fault_host.unwrap_or(n as u32 - 1);
    if host as usize >= n {
        return Err(Failure::BadInput(format!("--fault-host {host} is not below --hosts {n}")));
    }
    let within = |name: &str, t: f64| {
        if t.is_finite() && t >= 0.0 && t < duration_s {
            Ok(t)
        } else {
            Err(Failure::BadInput(format!(
                "{name} must be a second within the run (0..{duration_s}), got {t}"
            )))
        }
    };
    let kill_bridges = match args.kill_bridge_at {
        Some(t) => vec![(host, within("--kill-bridge-at", t)?)],
        None => Vec::new(),
    };
    let partitions = match args.partition_at {
        Some(t) => {
            let at_s = within("--partition-at", t)?;
            let for_s = positive("--partition-for", args.partition_for)?;
            if at_s + for_s >= duration_s {
                return Err(Failure::BadInput(format!(
                    "the partition ({at_s} s for {for_s} s) must heal before the run ends ({duration_s} s)"
                )));
            }
            vec![soak::PartitionPlan { host, at_s, for_s }]
        }
        None => Vec::new(),
    };
    Ok(Some(soak::HostsOptions {
        hosts: n,
        assignment: args.assign.rule(),
        loopback: args.loopback,
        service_host: host,
        kill_bridges,
        partitions,
        launch: Vec::new(),
        bridge_args: Vec::new(),
        certificates: None,
    }))
}

pub fn run(args: SoakArgs) -> Result<(), Failure> {
    let duration_s = parse_duration(&args.duration).map_err(Failure::BadInput)?;
    let rate = covey_node::spec::Period::from_hz(args.rate_hz)
        .map_err(|e| Failure::BadInput(format!("--rate-hz: {e}")))?;
    let rate_hz = rate.hz();
    let scenario_args = ScenarioArgs {
        scenario: args.scenario.clone(),
        preset: args.preset.clone(),
        duration: Some(duration_s),
        robots: args.robots,
        seed: args.seed,
    };
    let sc = load(&scenario_args)?;
    let plan = plan(&args)?;
    let faults = plan.schedule(sc.robots(), duration_s).map_err(|e| Failure::BadInput(e.to_string()))?;
    let warmup_s = match args.warmup {
        Some(w) if w.is_finite() && w >= 0.0 && w < duration_s => w,
        Some(w) => {
            return Err(Failure::BadInput(format!(
                "--warmup must be at least 0 and shorter than the run ({duration_s} s), got {w}"
            )))
        }
        None => (0.1 * duration_s).clamp(10.0, 120.0).min(0.5 * duration_s),
    };
    let sample_every = match args.sample_every {
        Some(s) => positive("--sample-every", s)?,
        None if duration_s > 600.0 => 5.0,
        None => 1.0,
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("covey-out/soak"));
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(format!("cannot find the covey executable: {e}")))?;
    let mut hosts = hosts_options(&args, &sc, duration_s)?;
    // The soak removes them at its teardown and judges that; the drop, however the soak ends.
    let _certs = match &mut hosts {
        Some(h) => {
            let c = crate::run_certs::for_run(args.tls, &sc, h.hosts, &h.assignment, &mut h.bridge_args)?;
            h.certificates = c.as_ref().map(|c| c.dir().to_path_buf());
            c
        }
        None => None,
    };
    let opts = SoakOptions {
        rate,
        out,
        quiet: args.quiet,
        exe,
        restart: plan.restart(),
        faults,
        limits: SoakLimits { warmup_s, ..Default::default() },
        sample_every: Duration::from_secs_f64(sample_every),
        launch: LaunchSettings { recording: args.record.launch()?, ..Default::default() },
        figures: false,
        hosts,
    };
    let o = soak::soak(&sc, &opts).map_err(|e| Failure::Run(e.to_string()))?;
    println!(
        "covey soak: {} robots at {rate_hz} Hz for {duration_s:.0} s, {} faults, verdict: {}",
        o.robots,
        opts.faults.len(),
        if o.ok { "ok" } else { "FAILED" }
    );
    for i in &o.invariants {
        println!(
            "  {:<32} {:>10}  limit {:<8} {}",
            i.name,
            i.measured.show("never"),
            i.limit.show("never"),
            if i.ok { "ok" } else { "FAIL" }
        );
    }
    println!("report: {}", opts.out.join("soak.md").display());
    if o.run.facts.interrupted {
        return Err(Failure::Run("the soak was interrupted; soak.json holds what was recorded".into()));
    }
    if o.ok {
        Ok(())
    } else {
        let failed: Vec<&str> = o.invariants.iter().filter(|i| !i.ok).map(|i| i.name.as_str()).collect();
        Err(Failure::Run(format!("the soak failed: {}", failed.join(", "))))
    }
}

#[cfg(test)]
mod tests {
    use super::parse_duration;

    #[test]
    fn durations_read_with_and_without_units() {
        for (text, secs) in [
            ("90", 90.0),
            ("2.5", 2.5),
            (" 90s ", 90.0),
            ("90 s", 90.0),
            ("10m", 600.0),
            ("10min", 600.0),
            ("1.5m", 90.0),
            ("1.5h", 5400.0),
            ("1.5 h", 5400.0),
            ("1h 30m", 5400.0),
            ("1h30m15s", 5415.0),
            ("2hours", 7200.0),
        ] {
            assert_eq!(parse_duration(text), Ok(secs), "{text}");
        }
        for bad in ["", "0", "0s", "-5", "-5s", "1d", "3d", "500ms", "abc", "nan", "inf", "1.5.h", "s"] {
            let e = parse_duration(bad).expect_err(bad);
            assert!(e.starts_with("--duration") && !e.contains('\n'), "{bad}: {e}");
        }
        assert_eq!(parse_duration("3d").unwrap_err(), "--duration: unknown unit `d` in `3d` (use s, m or h)");
    }
}
