//! The partitions of a soak across hosts: a host cut off from the others for a while and
//! healed. In network namespaces the soak sets the host's veths down and up itself, at the
//! planned times from that host's start; on loopback ports every bridge cuts and heals on its
//! own host's clock, from the `[[partition]]` tables the soak writes for them.

use super::super::cross::PartitionDone;
use super::super::SoakError;
use crate::hosts::netns::Namespaces;
use covey_node::clock::monotonic_ns;
use covey_node::hosts::Network;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// A host cut off from the others for a while.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PartitionPlan {
    pub host: u32,
    /// Seconds after the host's start.
    pub at_s: f64,
    pub for_s: f64,
}

/// Without namespaces the bridges cut the partitions themselves: the `[[partition]]` tables
/// written into `hosts_dir`, and the bridge arguments that hand them over (none with
/// namespaces, or without partitions).
///
/// # Errors
/// The file cannot be written.
pub(super) fn bridge_args(
    network: Network,
    partitions: &[PartitionPlan],
    hosts_dir: &Path,
) -> Result<Vec<String>, SoakError> {
    if network != Network::Loopback || partitions.is_empty() {
        return Ok(Vec::new());
    }
    let mut toml = String::new();
    for p in partitions {
        toml.push_str(&format!(
            "[[partition]]\nhost = {}\nfrom_s = {}\nfor_s = {}\n",
            p.host, p.at_s, p.for_s
        ));
    }
    let path = hosts_dir.join("link-faults.toml");
    std::fs::write(&path, toml).map_err(|source| SoakError::Write { path: path.clone(), source })?;
    Ok(vec!["--link-faults".to_string(), path.display().to_string()])
}

/// Sets every link of `host` down or up (both ends).
fn set_host_links(ns: &Namespaces, hosts: usize, host: u32, up: bool) -> Result<(), String> {
    for other in (0..hosts as u32).filter(|&o| o != host) {
        ns.set_link(host, other, up).map_err(|e| e.to_string())?;
        ns.set_link(other, host, up).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Sleeps until `at_ns` or a stop.
fn sleep_until(at_ns: u64, stop: &AtomicBool) -> bool {
    while monotonic_ns() < at_ns {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    true
}

/// Carries out `plan` once every host is up (`starts`: each host's start): in namespaces cuts
/// and heals each partition at its time (returning at a stop), on loopback only notes when the
/// bridges, each on its own host's clock, cut and heal it.
pub(super) fn carry_out(
    plan: &[PartitionPlan],
    starts: &[u64],
    network: Network,
    namespaces: &Namespaces,
    stop: &AtomicBool,
    quiet: bool,
) -> Vec<PartitionDone> {
    let hosts = starts.len();
    let mut partitions = Vec::new();
    for p in plan {
        let base = starts.get(p.host as usize).copied().unwrap_or(0);
        let (down_ns, up_ns) = (base + (p.at_s * 1e9) as u64, base + ((p.at_s + p.for_s) * 1e9) as u64);
        let mut done = PartitionDone { host: p.host, down_ns, up_ns, held_until_ns: up_ns, failed: None };
        if network == Network::Namespaces {
            if !sleep_until(down_ns, stop) {
                break;
            }
            done.down_ns = monotonic_ns();
            let cut = set_host_links(namespaces, hosts, p.host, false);
            if !quiet {
                eprintln!("soak: host {} partitioned (its veths down) for {} s", p.host, p.for_s);
            }
            let healed = sleep_until(up_ns, stop);
            done.up_ns = monotonic_ns();
            done.held_until_ns = done.up_ns;
            let heal = set_host_links(namespaces, hosts, p.host, true);
            done.failed = cut.err().or(heal.err());
            if !quiet {
                eprintln!("soak: host {} healed (its veths up)", p.host);
            }
            partitions.push(done);
            if !healed {
                break;
            }
        } else {
            // Each bridge cuts and heals on its own host's clock.
            let at = |base: u64, secs: f64| base + (secs * 1e9) as u64;
            let (first, last) =
                (starts.iter().min().copied().unwrap_or(0), starts.iter().max().copied().unwrap_or(0));
            done.down_ns = at(first, p.at_s);
            done.held_until_ns = at(first, p.at_s + p.for_s);
            done.up_ns = at(last, p.at_s + p.for_s);
            partitions.push(done);
        }
    }
    partitions
}
