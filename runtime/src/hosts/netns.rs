//! Emulated hosts in Linux network namespaces: one namespace per host (`ip netns add`), every
//! pair of hosts joined by its own veth pair (created with both ends inside the namespaces, so
//! nothing is added to this machine's own network), the addresses of the plan, the links up; a
//! child started inside a namespace (`setns` before `exec`); the teardown; and the sweep of
//! namespaces whose launcher died (their name carries its pid: `cvy<pid>x<nonce>h<h>`).

use covey_node::hosts::{launcher_pid_of, links, HostPlan};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Where `ip netns` keeps its namespaces (a bind mount each).
const NETNS_DIR: &str = "/var/run/netns";

/// Why a namespace could not be set up.
#[derive(Debug, thiserror::Error)]
#[error("cannot {what}: {why}")]
pub struct NetnsError {
    pub what: String,
    pub why: String,
}

/// Runs `ip <args>`; its stderr's first line is the error.
fn ip(args: &[&str]) -> Result<(), NetnsError> {
    let what = format!("run `ip {}`", args.join(" "));
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| NetnsError { what: what.clone(), why: e.to_string() })?;
    if out.status.success() {
        Ok(())
    } else {
        let err = String::from_utf8_lossy(&out.stderr);
        Err(NetnsError { what, why: err.lines().next().unwrap_or("failed").trim().to_string() })
    }
}

/// Whether this process can make network namespaces: root and a working `ip netns`. The
/// reason when not.
pub fn available() -> Result<(), String> {
    if !effective_root() {
        return Err("not root".into());
    }
    match Command::new("ip").args(["netns", "list"]).stdout(Stdio::null()).stderr(Stdio::null()).status() {
        Ok(s) if s.success() => Ok(()),
        Ok(_) => Err("`ip netns list` failed".into()),
        Err(e) => Err(format!("no `ip` command ({e})")),
    }
}

/// Whether the effective user is root (the second field of /proc/self/status's `Uid:` line).
fn effective_root() -> bool {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status.lines().find_map(|l| l.strip_prefix("Uid:")).and_then(|l| l.split_whitespace().nth(1)) == Some("0")
}

/// The namespaces of covey runs on this machine (their names).
pub fn list() -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(NETNS_DIR) else { return Vec::new() };
    let mut out: Vec<String> = entries
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| launcher_pid_of(n).is_some())
        .collect();
    out.sort();
    out
}

/// Deletes the namespaces of covey runs whose launcher is gone (a crashed or killed run);
/// their veths go with them. Returns how many were deleted.
pub fn sweep_stale() -> usize {
    list()
        .into_iter()
        .filter(|n| launcher_pid_of(n).is_some_and(|pid| !covey_node::procfs::exists(pid)))
        .filter(|n| ip(&["netns", "del", n]).is_ok())
        .count()
}

/// The path a child opens to enter namespace `name`.
pub fn path_of(name: &str) -> PathBuf {
    Path::new(NETNS_DIR).join(name)
}

/// The namespaces of one run; dropping it deletes them (and with them every veth).
#[derive(Debug, Default)]
pub struct Namespaces {
    pub names: Vec<String>,
}

impl Namespaces {
    /// Makes the namespaces and links of `plan`: each host's namespace with its loopback up, and
    /// for every pair of hosts a veth pair, one end in each, addressed and up.
    ///
    /// # Errors
    /// A namespace or link cannot be made (what was made is deleted).
    pub fn create(plan: &HostPlan) -> Result<Namespaces, NetnsError> {
        let mut made = Namespaces::default();
        let names: Vec<String> = plan.hosts.iter().filter_map(|h| h.netns.clone()).collect();
        if names.len() != plan.hosts.len() {
            return Err(NetnsError {
                what: "set up the hosts".into(),
                why: "a host has no namespace".into(),
            });
        }
        for name in &names {
            ip(&["netns", "add", name])?;
            made.names.push(name.clone());
            ip(&["-n", name, "link", "set", "lo", "up"])?;
        }
        for link in links(plan.hosts.len()) {
            let (ns_lo, ns_hi) = (&names[link.lo as usize], &names[link.hi as usize]);
            let (if_lo, if_hi) = link.interfaces();
            let (a_lo, a_hi) = link.addresses();
            ip(&[
                "link", "add", &if_lo, "netns", ns_lo, "type", "veth", "peer", "name", &if_hi, "netns", ns_hi,
            ])?;
            ip(&["-n", ns_lo, "addr", "add", &format!("{a_lo}/30"), "dev", &if_lo])?;
            ip(&["-n", ns_hi, "addr", "add", &format!("{a_hi}/30"), "dev", &if_hi])?;
            ip(&["-n", ns_lo, "link", "set", &if_lo, "up"])?;
            ip(&["-n", ns_hi, "link", "set", &if_hi, "up"])?;
        }
        Ok(made)
    }

    /// Sets host `from`'s end of its link to host `to` down or up (a partition of that link).
    ///
    /// # Errors
    /// `ip` refuses.
    pub fn set_link(&self, from: u32, to: u32, up: bool) -> Result<(), NetnsError> {
        let ns = self.names.get(from as usize).ok_or_else(|| NetnsError {
            what: format!("set the link {from}-{to}"),
            why: format!("there is no host {from}"),
        })?;
        ip(&["-n", ns, "link", "set", &format!("h{to}"), if up { "up" } else { "down" }])
    }

    /// Deletes every namespace of the run; returns the ones that could not be deleted.
    pub fn remove(&mut self) -> Vec<String> {
        let mut left = Vec::new();
        for name in self.names.drain(..) {
            if ip(&["netns", "del", &name]).is_err() && path_of(&name).exists() {
                left.push(name);
            }
        }
        left
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        self.remove();
    }
}

/// Makes `cmd` start inside network namespace `name` (entered with `setns` between fork and
/// exec), and receive SIGTERM if this launcher dies, so a crashed launcher leaves no host
/// part running.
///
/// The namespace's descriptor is returned: keep it until `cmd` is spawned.
///
/// # Errors
/// The namespace cannot be opened.
pub fn enter_on_spawn(
    cmd: &mut Command,
    name: Option<&str>,
) -> std::io::Result<Option<std::os::fd::OwnedFd>> {
    use std::os::fd::{AsRawFd, OwnedFd};
    use std::os::unix::process::CommandExt;
    let ns: Option<OwnedFd> = match name {
        Some(n) => Some(std::fs::File::open(path_of(n))?.into()),
        None => None,
    };
    let raw = ns.as_ref().map(AsRawFd::as_raw_fd);
    // SAFETY: between fork and exec the closure calls only async-signal-safe system calls
    // (prctl, setns) on a descriptor opened before the fork, which the caller keeps open until
    // the spawn.
    #[allow(unsafe_code)]
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if let Some(fd) = raw {
                if libc::setns(fd, libc::CLONE_NEWNET) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    Ok(ns)
}
