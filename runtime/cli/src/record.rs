//! `--record FILE.mcap` and `--foxglove [ADDR:PORT]`: the flags, the hidden `covey recorder`
//! role, and `simulate`'s in-process recording (the simulator has no processes; covey-runtime
//! does not depend on a role crate, so the glue lives here).

use crate::Failure;
use covey_node::scenario::Scenario;
use covey_recorder::{SimulationRecording, Sinks, DISPLAY_HZ};
use covey_runtime::simulate::Simulator;
use covey_runtime::swarm::launcher::RecordOptions;
use std::path::PathBuf;

/// The default address of the live view.
pub const FOXGLOVE_DEFAULT: &str = "127.0.0.1:8765";

#[derive(clap::Args, Debug, Clone, Default)]
pub struct RecordArgs {
    /// Record the run to this MCAP file (docs/RECORDING.md).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the run live to Foxglove over its WebSocket protocol [default address: 127.0.0.1:8765].
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = FOXGLOVE_DEFAULT)]
    pub foxglove: Option<String>,
    /// With --record or --foxglove: the scene's display rate (lockstep and simulate: of scenario
    /// time; realtime: of wall time, and the realtime metrics' too) [default: 20].
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub display_hz: Option<f64>,
}

/// The highest display rate accepted, Hz.
pub const DISPLAY_HZ_MAX: f64 = 1000.0;

impl RecordArgs {
    /// The sinks, checked: the file's folder exists, the address has a port.
    ///
    /// # Errors
    /// A bad path or address (bad input).
    pub fn sinks(&self) -> Result<Sinks, Failure> {
        if let Some(f) = &self.record {
            let dir = f.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
            if !dir.is_dir() {
                return Err(Failure::BadInput(format!(
                    "--record {}: no folder {}",
                    f.display(),
                    dir.display()
                )));
            }
        }
        if let Some(a) = &self.foxglove {
            let port = a.rsplit_once(':').map(|(_, p)| p.parse::<u16>());
            if !matches!(port, Some(Ok(_))) {
                return Err(Failure::BadInput(format!(
                    "--foxglove {a}: expected ADDR:PORT, e.g. {FOXGLOVE_DEFAULT}"
                )));
            }
        }
        if let Some(hz) = self.display_hz {
            if self.record.is_none() && self.foxglove.is_none() {
                return Err(Failure::BadInput("--display-hz needs --record or --foxglove".into()));
            }
            if !(hz.is_finite() && hz > 0.0 && hz <= DISPLAY_HZ_MAX) {
                return Err(Failure::BadInput(format!(
                    "--display-hz must be above 0 and at most {DISPLAY_HZ_MAX}, got {hz}"
                )));
            }
        }
        // The recorder runs in the run's folder: a relative path is made absolute here.
        let file = match &self.record {
            Some(f) if f.is_relative() => {
                Some(std::env::current_dir().map(|d| d.join(f)).unwrap_or(f.clone()))
            }
            f => f.clone(),
        };
        Ok(Sinks { file, foxglove: self.foxglove.clone() })
    }

    /// What the launcher is told (None: no recorder).
    ///
    /// # Errors
    /// As [`RecordArgs::sinks`].
    pub fn launch(&self) -> Result<Option<RecordOptions>, Failure> {
        let s = self.sinks()?;
        Ok(s.any().then_some(RecordOptions {
            file: s.file,
            foxglove: s.foxglove,
            display_hz: self.display_hz,
        }))
    }

    /// Refuses a recording of a run across hosts (`what`: the run), as bad input: one recorder
    /// hears one host's iceoryx2 domain, and a recording of every host is not made yet.
    ///
    /// # Errors
    /// `--record` or `--foxglove` was given.
    pub fn refuse_across_hosts(&self, what: &str) -> Result<(), Failure> {
        if self.record.is_some() || self.foxglove.is_some() {
            return Err(Failure::BadInput(format!(
                "--record and --foxglove record one machine's swarm, not {what}"
            )));
        }
        Ok(())
    }

    /// The scene's display rate, Hz.
    pub fn display_hz(&self) -> f64 {
        self.display_hz.unwrap_or(DISPLAY_HZ)
    }
}

/// The hidden `covey recorder` role.
pub fn recorder(spec: &std::path::Path, args: &RecordArgs, incarnation: u32) -> Result<(), Failure> {
    let sinks = args.sinks()?;
    covey_recorder::record_run(spec, &sinks, incarnation, args.display_hz())
        .map_err(|e| Failure::Run(e.to_string()))
}

/// `simulate --record`: the scenario simulated again in process (deterministic: the same bits as
/// the run just reported), every step written to the sinks.
pub fn record_simulation(scenario: &Scenario, threads: usize, args: &RecordArgs) -> Result<(), Failure> {
    let sinks = args.sinks()?;
    if !sinks.any() {
        return Ok(());
    }
    let mut rec = SimulationRecording::open(scenario, &sinks, args.display_hz()).map_err(Failure::Run)?;
    let mut sim = Simulator::new(scenario, threads);
    sim.run(|snap| rec.step(snap.step, snap.states, snap.graph, &snap.metrics))
        .map_err(|e| Failure::Run(format!("the recorded simulation: {e}")))?;
    let report = rec.finish().map_err(Failure::Run)?;
    if let Some(f) = &sinks.file {
        println!("recorded {} ({report})", f.display());
    }
    Ok(())
}
