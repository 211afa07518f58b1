//! iceoryx2 set-up for a run: the per-run prefix and root folder, limits raised for hundreds of
//! robots, and the removal of a run's resources (at the end, and of crashed earlier runs at start).
//!
//! Every run has its own `global.prefix` (`cvy<launcher pid>x<nonce>_`) and its own root folder
//! under /dev/shm, so two runs on one machine never see each other, and teardown can remove
//! exactly what the run created.

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, Path as IoxPath, SemanticString};
use std::path::{Path, PathBuf};

/// Where iceoryx2 keeps shared memory (tmpfs).
pub const SHM_DIR: &str = "/dev/shm";
/// Every covey prefix starts with this.
pub const PREFIX_STEM: &str = "cvy";
/// The run's iceoryx2 config in its process folder ([`RunPrefix::write_config`]).
pub const CONFIG_FILE: &str = "iceoryx2.toml";

/// A run's iceoryx2 identity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunPrefix(String);

impl RunPrefix {
    /// A new prefix for a run launched by this process.
    pub fn generate() -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        RunPrefix(format!("{PREFIX_STEM}{}x{:08x}_", std::process::id(), nanos))
    }

    /// A prefix received from the launcher.
    ///
    /// # Errors
    /// If it does not have the shape of a covey prefix.
    pub fn parse(s: &str) -> Result<Self, String> {
        let pid = launcher_pid(s);
        if pid.is_none() || !s.ends_with('_') || s.len() > 64 {
            return Err(format!("`{s}` is not a covey run prefix"));
        }
        Ok(RunPrefix(s.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The run's iceoryx2 root folder.
    pub fn root_dir(&self) -> PathBuf {
        Path::new(SHM_DIR).join(format!("{}root", self.0))
    }

    /// The iceoryx2 configuration of the run, sized for `robots` robots.
    pub fn config(&self, robots: usize) -> Config {
        let mut c = Config::default();
        c.global.prefix = FileName::new(self.0.as_bytes()).expect("a covey prefix is a valid file name");
        let root = format!("{}/", self.root_dir().display());
        c.global.set_root_path(&IoxPath::new(root.as_bytes()).expect("the root folder is a valid path"));
        c.global.creation_timeout = std::time::Duration::from_secs(10);
        // One cleaner of dead nodes (the supervisor, after it reaped a killed child; discovery
        // after a robot died) instead of every process that opens a service or creates a node:
        // a killed oracle or discovery is attached to every robot's service, and hundreds of
        // processes trying to clean it up at once (most refused with
        // AnotherInstanceIsCleaningUpTheNode) held restarts up for tens of seconds. Nor when a
        // node ends: each scan opens every node's details file, so 500 robots ending together
        // made a million opens and were still scanning (SIGKILLed) 40 s after the run's end.
        // The launcher removes the run's resources at its end.
        c.global.service.cleanup_dead_nodes_on_open = false;
        c.global.node.cleanup_dead_nodes_on_creation = false;
        c.global.node.cleanup_dead_nodes_on_destruction = false;
        let ports = robots + 8;
        let d = &mut c.defaults;
        d.publish_subscribe.max_subscribers = ports;
        d.publish_subscribe.max_publishers = 2;
        d.publish_subscribe.max_nodes = ports + 4;
        d.event.max_listeners = 2;
        d.event.max_notifiers = ports;
        d.event.max_nodes = ports + 4;
        d.request_response.max_clients = ports;
        d.request_response.max_servers = 2;
        d.request_response.max_nodes = ports + 4;
        c
    }

    /// Writes [`RunPrefix::config`] in iceoryx2's own format (TOML) as `dir/iceoryx2.toml`, and
    /// links it as `dir/config/iceoryx2.toml`, the project-local file iceoryx2's tools load: so
    /// `iox2 service list` and `iox2 node list` run in `dir` list the run's services and nodes.
    ///
    /// # Errors
    /// A file cannot be written.
    pub fn write_config(&self, robots: usize, dir: &Path) -> std::io::Result<PathBuf> {
        let text = toml::to_string(&self.config(robots)).map_err(std::io::Error::other)?;
        let path = dir.join(CONFIG_FILE);
        std::fs::write(&path, text)?;
        let local = dir.join("config");
        std::fs::create_dir_all(&local)?;
        let link = local.join(CONFIG_FILE);
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(Path::new("..").join(CONFIG_FILE), &link)?;
        Ok(path)
    }

    /// Every file and folder of this run in /dev/shm.
    pub fn resources(&self) -> Vec<PathBuf> {
        resources_with_prefix(&self.0)
    }

    /// Removes every resource of this run; returns how many were removed.
    pub fn remove_resources(&self) -> usize {
        remove_all(&self.resources())
    }
}

/// Removes the resources of the run's dead iceoryx2 nodes (killed processes); returns how many
/// nodes were cleaned up.
pub fn remove_dead_nodes(config: &Config) -> usize {
    use iceoryx2::node::{Node, NodeState};
    use iceoryx2::prelude::CallbackProgression;
    let mut removed = 0;
    let _ = Node::<iceoryx2::service::ipc_threadsafe::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            removed += usize::from(view.try_remove_stale_resources().is_ok());
        }
        CallbackProgression::Continue
    });
    removed
}

fn launcher_pid(prefix: &str) -> Option<u32> {
    let rest = prefix.strip_prefix(PREFIX_STEM)?;
    let (pid, _) = rest.split_once('x')?;
    pid.parse().ok()
}

fn resources_with_prefix(prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect();
    out.sort();
    out
}

fn remove_all(paths: &[PathBuf]) -> usize {
    paths
        .iter()
        .filter(
            |p| if p.is_dir() { std::fs::remove_dir_all(p).is_ok() } else { std::fs::remove_file(p).is_ok() },
        )
        .count()
}

/// Removes the resources of earlier covey runs whose launcher is no longer alive (a crashed or
/// killed run). Returns the number of files and folders removed.
pub fn sweep_stale_runs() -> usize {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return 0;
    };
    let mut stale = Vec::new();
    for e in entries.filter_map(Result::ok) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = launcher_pid(&name) else { continue };
        if !crate::procfs::exists(pid) {
            stale.push(e.path());
        }
    }
    remove_all(&stale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_name_their_launcher_and_parse_back() {
        let p = RunPrefix::generate();
        assert_eq!(launcher_pid(p.as_str()), Some(std::process::id()));
        assert_eq!(RunPrefix::parse(p.as_str()).unwrap(), p);
        assert!(RunPrefix::parse("iox2_").is_err());
        assert!(RunPrefix::parse("cvyabc_").is_err());
    }

    #[test]
    fn the_config_carries_the_prefix_and_the_raised_limits() {
        let p = RunPrefix::generate();
        let c = p.config(500);
        assert_eq!(c.global.prefix.as_bytes(), p.as_str().as_bytes());
        assert!(c.defaults.publish_subscribe.max_subscribers >= 500);
        assert!(c.defaults.request_response.max_clients >= 500);
        assert!(c.defaults.event.max_notifiers >= 500);
    }

    #[test]
    fn the_written_config_reads_back_through_iceoryx2_as_the_run_s_config() {
        let p = RunPrefix::generate();
        let dir = std::env::temp_dir().join(format!("covey-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = p.write_config(20, &dir).unwrap();
        for file in [path, dir.join("config").join(CONFIG_FILE)] {
            let name = iceoryx2::prelude::FilePath::new(file.to_str().unwrap().as_bytes()).unwrap();
            let read = Config::from_file(&name).unwrap();
            assert_eq!(read, p.config(20), "{}", file.display());
        }
        p.write_config(20, &dir).expect("a second write replaces the first");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
