//! Across hosts: one host's part of a run ([`part`], `covey host`), N hosts emulated on this
//! machine ([`emulate`], `covey run --hosts N`: network namespaces joined by veth pairs, or
//! loopback ports), and the merge of the hosts' records into the run's outputs ([`merge`],
//! `covey merge`). docs/HOSTS.md describes the layout and the command lines.
//!
//! Folders: a host's part writes into its own folder `<dir>` (`<dir>/processes`: its run.json,
//! records, counters, logs; `<dir>/host.json`: how its processes ended, [`HostFacts`]). The
//! emulated run puts host h's folder at `<out>/hosts/host-<h>` and the merged outputs in `<out>`.

pub mod emulate;
pub mod links;
pub mod merge;
pub mod netns;
pub mod part;

use super::swarm::processes::ExitRecord;
use covey_node::hosts::HostPlan;
use covey_node::scenario::ScenarioFile;
use covey_node::spec::Period;
use covey_node::Mode;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What every host of a run is given: the scenario (every override applied), the timing and
/// the plan. The emulated run writes it to `<out>/hosts/run.json` for its `covey host` children;
/// on real machines each `covey host` makes it from its command line.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HostRun {
    pub scenario: ScenarioFile,
    pub mode: Mode,
    /// The realtime loop rate (absent: 1 / the scenario's dt).
    #[serde(default, skip_serializing_if = "Option::is_none", rename = "rate_hz")]
    pub rate: Option<Period>,
    pub plan: HostPlan,
}

impl HostRun {
    /// # Errors
    /// The file cannot be read or is not a host run.
    pub fn load(path: &Path) -> Result<HostRun, String> {
        let text =
            std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{} is not a host run: {e}", path.display()))
    }

    /// # Errors
    /// The file cannot be written.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self).expect("a host run serialises"))
    }
}

/// How one host's part went: written by the host's launcher to `<dir>/host.json` at its end,
/// read by the merge.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HostFacts {
    pub host: u32,
    pub robots: Vec<u32>,
    pub prefix: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub netns: Option<String>,
    /// Seconds from the first spawn until every process of the host was ready.
    pub connected_s: f64,
    /// Seconds from `go` until the host's last robot exited.
    pub wall_s: f64,
    /// How every incarnation of every process of the host ended.
    pub exits: Vec<ExitRecord>,
    pub resources_removed: usize,
    pub leftover_resources: Vec<String>,
    pub interrupted: bool,
}

impl HostFacts {
    pub fn path_in(dir: &Path) -> PathBuf {
        dir.join("host.json")
    }
}

/// Host h's folder in an emulated run's output folder.
pub fn host_dir(out: &Path, host: u32) -> PathBuf {
    out.join("hosts").join(format!("host-{host}"))
}
