//! `--tls` of `covey run --hosts N` and `covey soak --hosts N`: the run's own certificates (one
//! CA, a certificate and key per host, from covey-bridge's `tls`: files 0600 in a 0700 folder,
//! the CA's key never written) in the temp folder, named after this launcher
//! (`covey-tls-<pid>x<nonce>`), handed to every bridge ([`for_run`]), removed when the run ends
//! however it ends (SIGINT included: the emulated run handles it and returns; the soak removes
//! them at its teardown and judges that nothing is left). A folder that a crashed launcher left
//! is removed at the next `--tls` start, as its namespaces are.
//!
//! Whether the hosts get namespaces or loopback ports is decided when the run starts, after the
//! certificates are made; so each host's certificate names the addresses of both: its
//! namespace link addresses and 127.0.0.1.

use crate::Failure;
use covey_node::hosts::{Assignment, HostPlan, Network};
use covey_node::scenario::Scenario;
use std::path::{Path, PathBuf};

const STEM: &str = "covey-tls-";

/// The certificate folder of one run; removed on drop.
pub(crate) struct RunCerts {
    dir: PathBuf,
}

/// The launcher pid a certificate folder's name carries.
fn launcher_of(name: &str) -> Option<u32> {
    name.strip_prefix(STEM)?.split_once('x')?.0.parse().ok()
}

/// Removes the certificate folders of launchers that are gone; returns how many.
fn sweep_stale(parent: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(parent) else { return 0 };
    let mut removed = 0;
    for e in entries.filter_map(Result::ok) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = launcher_of(&name) else { continue };
        if !Path::new(&format!("/proc/{pid}")).exists() && std::fs::remove_dir_all(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// With `tls`, the run's certificates for `hosts` hosts of `sc` by `rule`, made before the hosts
/// start, and `bridge_args` extended to hand them to every bridge; removed on drop.
///
/// # Errors
/// As [`RunCerts::make`].
pub(crate) fn for_run(
    tls: bool,
    sc: &Scenario,
    hosts: usize,
    rule: &Assignment,
    bridge_args: &mut Vec<String>,
) -> Result<Option<RunCerts>, Failure> {
    if !tls {
        return Ok(None);
    }
    let c = RunCerts::make(sc, hosts, rule)?;
    bridge_args.extend(["--tls".to_string(), c.dir().display().to_string()]);
    Ok(Some(c))
}

/// Every host with the addresses it would listen on in namespaces and on loopback ports.
fn certificate_plan(sc: &Scenario, hosts: usize, rule: &Assignment) -> Result<HostPlan, Failure> {
    let bad = |e: covey_node::hosts::HostsError| Failure::BadInput(e.to_string());
    let initial = &sc.initial_positions;
    let mut plan =
        HostPlan::emulated(Network::Namespaces, rule, hosts, initial, "cvy0x0", &[]).map_err(bad)?;
    let ports = vec![0u16; hosts];
    let lo = HostPlan::emulated(Network::Loopback, rule, hosts, initial, "cvy0x0", &ports).map_err(bad)?;
    for (h, l) in plan.hosts.iter_mut().zip(lo.hosts) {
        h.listen.extend(l.listen);
    }
    Ok(plan)
}

impl RunCerts {
    /// Makes the run's certificates for `hosts` hosts of `sc` by `rule`.
    ///
    /// # Errors
    /// The plan is impossible (bad input), or the files cannot be made.
    pub(crate) fn make(sc: &Scenario, hosts: usize, rule: &Assignment) -> Result<RunCerts, Failure> {
        let plan = certificate_plan(sc, hosts, rule)?;
        let parent = std::env::temp_dir();
        sweep_stale(&parent);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let dir = parent.join(format!("{STEM}{}x{nanos:08x}", std::process::id()));
        match covey_bridge::tls::make_run_certificates(&plan, &dir) {
            Ok(_) => Ok(RunCerts { dir }),
            Err(e) => {
                // A folder this call created (not one that was there) goes with its half.
                if !matches!(&e, covey_bridge::tls::TlsError::Write { path, .. } if *path == dir.display().to_string())
                {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                Err(Failure::Run(e.to_string()))
            }
        }
    }

    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }

    /// Removes the folder now; returns where it was.
    ///
    /// # Errors
    /// It could not be removed (a key would be left).
    pub(crate) fn remove(mut self) -> Result<PathBuf, Failure> {
        let dir = std::mem::take(&mut self.dir);
        std::fs::remove_dir_all(&dir).map_err(|e| {
            Failure::Run(format!("the run's certificates in {} could not be removed: {e}", dir.display()))
        })?;
        Ok(dir)
    }
}

impl Drop for RunCerts {
    fn drop(&mut self) {
        if !self.dir.as_os_str().is_empty() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_names_its_launcher_and_only_a_dead_ones_is_swept() {
        assert_eq!(launcher_of("covey-tls-123x0000abcd"), Some(123));
        assert_eq!(launcher_of("covey-tls-x1"), None);
        assert_eq!(launcher_of("cvy123x1"), None);
        let parent = std::env::temp_dir().join(format!("covey-tls-sweep-test-{}", std::process::id()));
        std::fs::create_dir_all(&parent).unwrap();
        let mine = parent.join(format!("{STEM}{}x1", std::process::id()));
        // No process has pid 4194304 or more (the kernel's largest pid_max).
        let dead = parent.join(format!("{STEM}4194304x1"));
        std::fs::create_dir_all(&mine).unwrap();
        std::fs::create_dir_all(&dead).unwrap();
        assert_eq!(sweep_stale(&parent), 1);
        assert!(mine.exists() && !dead.exists());
        std::fs::remove_dir_all(&parent).unwrap();
    }
}
