//! The rehearsal's files: rehearsal.json (typed: [`RehearsalJson`] is its schema) and
//! rehearsal.md, whose budgets and checks are covey-node's one table of checks.

use super::hosts::HostsJson;
use super::mcu_report::{self, McuReport};
use super::{machine_line, Deployment, MachineReport, Rehearsal, RehearseError};
use crate::hosts::host_dir;
use crate::soak::SoakOutcome;
use covey_node::check::{self, Check, TableStyle};
use covey_node::rt::RtApplied;
use covey_node::spec::RoleSettings;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The whole of rehearsal.json. The fields are in alphabetical order, the order the file has
/// always had (docs/REHEARSAL.md, "rehearsal.json").
#[derive(Debug, Serialize)]
pub struct RehearsalJson<'a> {
    pub budgets: &'a [Check],
    pub checks: &'a [Check],
    pub duration_s: Option<f64>,
    /// The budgets and then the checks that failed, by name.
    pub failing: Vec<&'a str>,
    pub go: bool,
    /// Across hosts (`[[host]]`): the network and each host's robots, CPUs, link budget and
    /// what took effect.
    pub hosts: Option<HostsJson>,
    pub machine: Option<&'a MachineReport>,
    /// The manifest's path.
    pub manifest: String,
    pub manifest_text: String,
    pub mcu: Option<&'a McuReport>,
    pub name: &'a str,
    pub rate_hz: f64,
    pub robots: usize,
    pub settings_applied: Applied,
    pub settings_requested: &'a RoleSettings,
    /// When each part was ready (`None` when the swarm did not start).
    pub startup: Option<Vec<Ready>>,
}

/// What took effect in the bridge (across hosts: host 0's), discovery, the oracle, the
/// recorder's receiving loop (with `--record`) and robot 0, read back from their counters
/// (`None`: the process wrote none, or did not run).
#[derive(Debug, Serialize)]
pub struct Applied {
    pub bridge: Option<RtApplied>,
    pub discovery: Option<RtApplied>,
    pub oracle: Option<RtApplied>,
    pub recorder: Option<RtApplied>,
    #[serde(rename = "robot-0")]
    pub robot_0: Option<RtApplied>,
}

/// One part of the start-up, ready after so many seconds.
#[derive(Debug, Serialize)]
pub struct Ready {
    pub part: &'static str,
    pub ready_after_s: f64,
}

const BUDGETS_TABLE: TableStyle<'static> = TableStyle {
    item: "budget",
    pass: "ok",
    fail: "**NO-GO**",
    missing: "not measured",
    detail_column: false,
};

/// What took effect in `role`, from the counters it wrote into `out`/processes.
pub(super) fn applied(out: &Path, role: &str) -> Option<RtApplied> {
    #[derive(Deserialize)]
    struct Counters {
        rt: Option<RtApplied>,
    }
    let text = std::fs::read_to_string(out.join("processes").join(format!("{role}.json"))).ok()?;
    serde_json::from_str::<Counters>(&text).ok()?.rt
}

/// rehearsal.json of a rehearsal whose outputs are in `out`.
pub fn document<'a>(
    d: &'a Deployment,
    r: &'a Rehearsal,
    o: Option<&SoakOutcome>,
    out: &Path,
) -> RehearsalJson<'a> {
    let m = &d.manifest;
    // Across hosts the services are each host's; host 0's stand for them (each host's are in
    // `hosts`), and robot 0's counters are merged into `out`.
    let services = if d.hosts.is_some() { host_dir(out, 0) } else { out.to_path_buf() };
    RehearsalJson {
        budgets: &r.budgets,
        checks: &r.checks,
        duration_s: m.duration_s,
        failing: r.failing(),
        go: r.go,
        hosts: super::hosts::document(d, o, out),
        machine: r.machine.as_ref(),
        manifest: d.path.display().to_string(),
        manifest_text: std::fs::read_to_string(&d.path).unwrap_or_default(),
        mcu: r.mcu.as_ref(),
        name: &m.name,
        rate_hz: m.rate_hz,
        robots: d.scenario.robots(),
        settings_applied: Applied {
            bridge: d.hosts.as_ref().and_then(|_| applied(&services, "bridge-0")),
            discovery: applied(&services, "discovery"),
            oracle: applied(&services, "oracle"),
            recorder: applied(out, "recorder"),
            robot_0: applied(out, "robot-0"),
        },
        settings_requested: &d.launch.settings,
        startup: o.map(|o| {
            o.ready_after.iter().map(|(p, s)| Ready { part: p.name(), ready_after_s: *s }).collect()
        }),
    }
}

/// Writes rehearsal.json and rehearsal.md into `out`; returns their paths.
pub(super) fn write(
    d: &Deployment,
    r: &Rehearsal,
    o: Option<&SoakOutcome>,
    out: &Path,
) -> Result<Vec<PathBuf>, RehearseError> {
    let doc = document(d, r, o, out);
    let json_path = out.join("rehearsal.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&doc).expect("serialises"))
        .map_err(|source| RehearseError::Write { path: json_path.clone(), source })?;
    let md_path = out.join("rehearsal.md");
    std::fs::write(&md_path, markdown(d, &doc, o.is_some()))
        .map_err(|source| RehearseError::Write { path: md_path.clone(), source })?;
    Ok(vec![json_path, md_path])
}

fn markdown(d: &Deployment, doc: &RehearsalJson, swarm_ran: bool) -> String {
    let m = &d.manifest;
    let mut md = String::new();
    let _ = writeln!(md, "# Rehearsal `{}`: {}\n", m.name, if doc.go { "GO" } else { "NO-GO" });
    if !doc.failing.is_empty() {
        let _ = writeln!(md, "Failing: {}.\n", doc.failing.join(", "));
    }
    if let Some(duration_s) = m.duration_s.filter(|_| m.budgets.is_some()) {
        let _ =
            writeln!(md, "{} robot processes at {} Hz for {duration_s} s.", d.scenario.robots(), m.rate_hz);
    }
    if let Some(mcu) = &m.mcu {
        let _ = writeln!(
            md,
            "The robot's step on a microcontroller: `{}` on QEMU's {}.",
            mcu.firmware.display(),
            mcu.machine
        );
    }
    let _ = writeln!(md, "From `{}`.\n\n## Budgets\n", d.path.display());
    md.push_str(&check::table(doc.budgets, &BUDGETS_TABLE));
    if let Some(hosts) = &doc.hosts {
        super::hosts::markdown(&mut md, hosts);
    }
    if let Some(report) = doc.mcu {
        md.push_str(&mcu_report::markdown(report));
    }
    if let Some(machine) = doc.machine {
        swarm_markdown(&mut md, doc, machine);
    }
    let _ = writeln!(md, "\nHow each budget was measured:\n");
    md.push_str(&check::details(doc.budgets));
    if swarm_ran {
        let _ =
            writeln!(md, "\nThe swarm's accounts over time are in [soak.md](soak.md) and soak_timeline.png.");
    }
    md
}

/// The swarm's checks, settings and the machine, in rehearsal.md.
fn swarm_markdown(md: &mut String, doc: &RehearsalJson, machine: &MachineReport) {
    let _ = writeln!(md, "\n## Checks (nothing lost, nothing leaked, everything reaped)\n");
    md.push_str(&check::table(doc.checks, &TableStyle { item: "check", ..BUDGETS_TABLE }));
    let _ = writeln!(md, "\n## What took effect\n");
    let a = &doc.settings_applied;
    let roles = [("oracle", &a.oracle), ("discovery", &a.discovery), ("robot-0", &a.robot_0)];
    // The bridge (host 0's) and the recorder only where they ran.
    let ran = [("bridge-0", &a.bridge), ("recorder", &a.recorder)];
    for (role, applied) in roles.into_iter().chain(ran.into_iter().filter(|(_, a)| a.is_some())) {
        let shown = applied.as_ref().map_or("not measured".to_string(), |a| {
            serde_json::to_string(a).expect("real-time settings serialise")
        });
        let _ = writeln!(md, "- {role}: {shown}");
    }
    let _ = writeln!(
        md,
        "\n## The machine meanwhile\n\n{}. A robot stall that the bare threads saw at the same moment is the machine's (a descheduled vCPU, an interrupt storm), not covey's.",
        machine_line(machine)
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::soak::{documented, fields_in_order};

    #[test]
    fn rehearsal_json_has_its_fields_in_the_documented_order() {
        let budgets = [Check::new("startup-s", 0.2, 30.0, true, "oracle ready after 0.01 s")];
        let requested = RoleSettings::default();
        let doc = RehearsalJson {
            budgets: &budgets,
            checks: &[],
            duration_s: Some(14.0),
            failing: Vec::new(),
            go: true,
            hosts: None,
            machine: None,
            manifest: "m.toml".into(),
            manifest_text: "name = \"m\"".into(),
            mcu: None,
            name: "m",
            rate_hz: 50.0,
            robots: 10,
            settings_applied: Applied {
                bridge: None,
                discovery: None,
                oracle: Some(RtApplied::default()),
                recorder: None,
                robot_0: None,
            },
            settings_requested: &requested,
            startup: Some(vec![Ready { part: "oracle", ready_after_s: 0.01 }]),
        };
        let top = fields_in_order(&doc);
        let mut sorted = top.clone();
        sorted.sort();
        assert_eq!((top.len(), &top), (16, &sorted));
        let docs = include_str!("../../../docs/REHEARSAL.md");
        assert!(documented(docs, &top), "docs/REHEARSAL.md does not list rehearsal.json's fields as {top:?}");
        let budget = fields_in_order(&budgets[0]);
        assert!(documented(docs, &budget), "docs/REHEARSAL.md does not list a budget's fields as {budget:?}");
        let applied = fields_in_order(&doc.settings_applied);
        assert_eq!(applied, ["bridge", "discovery", "oracle", "recorder", "robot-0"]);
        assert!(
            documented(docs, &applied),
            "docs/REHEARSAL.md does not list settings_applied as {applied:?}"
        );
        let v = serde_json::to_value(&doc).unwrap();
        assert_eq!(v["startup"][0]["part"], "oracle");
        assert_eq!(v["budgets"][0]["limit"], 30.0);
        assert!(v["settings_applied"]["oracle"]["scheduler"].is_string() && v["machine"].is_null());
    }

    #[test]
    fn the_hosts_part_has_its_fields_in_the_documented_order() {
        use super::super::hosts::HostJson;
        use super::super::LinkBudget;
        let host = HostJson {
            cpus: Some(vec![0]),
            host: 0,
            link_budget: LinkBudget { latency_p99_ms: Some(40.0), loss_pct: None },
            robots: vec![0, 1],
            settings_applied: [("discovery".to_string(), None), ("robot-0".into(), None)].into(),
        };
        let hosts = HostsJson {
            hosts: vec![host],
            network: Some(covey_node::hosts::Network::Loopback),
            why_loopback: Some("not root".into()),
        };
        let docs = include_str!("../../../docs/REHEARSAL.md");
        for fields in [fields_in_order(&hosts), fields_in_order(&hosts.hosts[0])] {
            let mut sorted = fields.clone();
            sorted.sort();
            assert_eq!(fields, sorted);
            assert!(documented(docs, &fields), "docs/REHEARSAL.md does not list {fields:?}");
        }
        let v = serde_json::to_value(&hosts).unwrap();
        assert_eq!(v["network"], "loopback");
        assert_eq!(
            v["hosts"][0]["link_budget"],
            serde_json::json!({"latency_p99_ms": 40.0, "loss_pct": null})
        );
    }

    #[test]
    fn budgets_and_checks_are_the_one_table_with_the_measured_value_before_the_limit() {
        let budgets = [
            Check::new(
                "startup",
                "oracle not ready in 10 s",
                "every part ready within its timeout",
                false,
                "",
            ),
            Check::new("loop-allocations", None::<u64>, 0u64, false, "no robot reported"),
        ];
        let table = check::table(&budgets, &BUDGETS_TABLE);
        assert_eq!(
            table,
            "| budget | measured | limit | verdict |\n|---|---|---|---|\n\
             | startup | oracle not ready in 10 s | every part ready within its timeout | **NO-GO** |\n\
             | loop-allocations | not measured | 0 | **NO-GO** |\n"
        );
    }
}
