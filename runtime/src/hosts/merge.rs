//! The merge (`covey merge`): every host's folder of a run across hosts into the run's outputs,
//! the same files one host would have written. Each robot's record and counters are taken from
//! the host that ran it (the plan says which) into `<out>/processes`, and gathered as a one-host
//! run's are (trajectory.csv, metrics.csv, processes.csv, summary.json, the figures); the hosts'
//! own processes (oracle, discovery, bridge) are listed by host in processes.csv and in
//! `<out>/hosts.json`; the links between hosts (from the bridges' counters, [`super::links`])
//! go into summary.json's `across_hosts` and `<out>/links.md`.

use super::HostFacts;
use crate::swarm::gather::{self, GatherError, RunFacts, RunOutcome};
use covey_node::RunSpec;
use std::path::{Path, PathBuf};

/// Why the hosts' folders could not be merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error("{0}")]
    Folder(String),
    #[error("the hosts' folders do not belong to one run: {0}")]
    Mismatch(String),
    #[error("cannot {what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error(transparent)]
    Gather(#[from] GatherError),
}

/// A host's folder, read.
struct HostFolder {
    spec: RunSpec,
    facts: HostFacts,
}

fn read_folder(dir: &Path) -> Result<HostFolder, MergeError> {
    let spec = RunSpec::load(&RunSpec::path_in(&dir.join("processes"))).map_err(MergeError::Folder)?;
    let path = HostFacts::path_in(dir);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        MergeError::Folder(format!("cannot read {} (did the host's part finish?): {e}", path.display()))
    })?;
    let facts: HostFacts = serde_json::from_str(&text)
        .map_err(|e| MergeError::Folder(format!("{} is not a host's facts: {e}", path.display())))?;
    Ok(HostFolder { spec, facts })
}

/// Merges the folders of every host of one run into `out`.
///
/// # Errors
/// A folder is missing or belongs to another run, a host is missing or given twice, or the
/// records cannot be gathered.
pub fn merge(dirs: &[PathBuf], out: &Path, figures: bool) -> Result<RunOutcome, MergeError> {
    let folders: Vec<HostFolder> = dirs.iter().map(|d| read_folder(d)).collect::<Result<_, _>>()?;
    let first = folders.first().ok_or_else(|| MergeError::Folder("no host folders given".into()))?;
    let plan = first
        .spec
        .hosts
        .clone()
        .ok_or_else(|| MergeError::Mismatch(format!("{} is a one-host run", dirs[0].display())))?;
    let same = |s: &RunSpec| {
        serde_json::to_string(&s.scenario).ok() == serde_json::to_string(&first.spec.scenario).ok()
            && s.mode == first.spec.mode
            && s.hosts.as_ref().map(|p| (p.hosts.len(), &p.assignment))
                == Some((plan.hosts.len(), &plan.assignment))
    };
    let mut by_host: Vec<Option<&HostFolder>> = vec![None; plan.hosts.len()];
    for (f, dir) in folders.iter().zip(dirs) {
        if !same(&f.spec) {
            return Err(MergeError::Mismatch(format!(
                "{} has another scenario, mode or plan",
                dir.display()
            )));
        }
        let h =
            f.spec.host.ok_or_else(|| MergeError::Mismatch(format!("{} names no host", dir.display())))?;
        let slot = by_host
            .get_mut(h as usize)
            .ok_or_else(|| MergeError::Mismatch(format!("{} is host {h}, beyond the plan", dir.display())))?;
        if slot.replace(f).is_some() {
            return Err(MergeError::Mismatch(format!("host {h} is given twice")));
        }
    }
    if let Some(h) = by_host.iter().position(Option::is_none) {
        return Err(MergeError::Mismatch(format!("host {h}'s folder is missing")));
    }
    let by_host: Vec<&HostFolder> = by_host.into_iter().flatten().collect();

    let merged = out.join("processes");
    std::fs::create_dir_all(&merged)
        .map_err(|source| MergeError::Io { what: format!("create {}", merged.display()), source })?;
    for f in &by_host {
        for &r in &f.facts.robots {
            for ext in ["csv", "json", "hist.json", "beat"] {
                let name = format!("robot-{r}.{ext}");
                let from = f.spec.dir.join(&name);
                if from.exists() {
                    std::fs::copy(&from, merged.join(&name)).map_err(|source| MergeError::Io {
                        what: format!("copy {}", from.display()),
                        source,
                    })?;
                }
            }
        }
    }
    let mut spec = first.spec.clone();
    spec.dir = merged;
    spec.host = None;
    spec.prefix = first.facts.prefix.clone();
    spec.save().map_err(|source| MergeError::Io { what: "write the merged run spec".into(), source })?;
    let scenario = spec.scenario().map_err(|e| MergeError::Folder(e.to_string()))?;

    let mut exits = Vec::new();
    for f in &by_host {
        for e in &f.facts.exits {
            let mut e = e.clone();
            if !e.name.starts_with("robot-") && !e.name.starts_with("bridge-") {
                e.name = format!("{}-{}", e.name, f.facts.host);
            }
            exits.push(e);
        }
    }
    let facts = RunFacts {
        mode: spec.mode,
        rate_hz: spec.rate.hz(),
        prefix: by_host.iter().map(|f| f.facts.prefix.as_str()).collect::<Vec<_>>().join(","),
        connected_s: by_host.iter().map(|f| f.facts.connected_s).fold(0.0, f64::max),
        wall_s: by_host.iter().map(|f| f.facts.wall_s).fold(0.0, f64::max),
        exits,
        resources_removed: by_host.iter().map(|f| f.facts.resources_removed).sum(),
        leftover_resources: by_host.iter().flat_map(|f| f.facts.leftover_resources.clone()).collect(),
        interrupted: by_host.iter().any(|f| f.facts.interrupted),
    };
    let mut outcome = gather::gather(&scenario, &spec, out, figures, facts)?;
    let bridges: Vec<PathBuf> =
        by_host.iter().map(|f| f.spec.counters_path(&format!("bridge-{}", f.facts.host))).collect();
    let period_ns = if spec.mode == covey_node::Mode::Realtime { spec.rate.ns() } else { 0 };
    super::links::write(out, &super::links::report(&bridges, period_ns)).map_err(MergeError::Folder)?;
    outcome.report.files.push(out.join("links.md"));
    let hosts: Vec<&HostFacts> = by_host.iter().map(|f| &f.facts).collect();
    let path = out.join("hosts.json");
    std::fs::write(&path, serde_json::to_string_pretty(&hosts).expect("host facts serialise"))
        .map_err(|source| MergeError::Io { what: format!("write {}", path.display()), source })?;
    Ok(outcome)
}
