//! The teardown of a soak across hosts and its count of what was left: every host's shared
//! memory, the namespaces (and with them the veths, which live only inside them), the run's
//! certificates (`--tls`), and this process's children.

use crate::hosts::netns::Namespaces;
use covey_node::hosts::HostPlan;
use std::path::{Path, PathBuf};

/// What was left after [`teardown`].
pub(super) struct Left {
    /// Namespaces that could not be removed.
    pub namespaces: Vec<String>,
    /// Shared-memory files of any host's prefix.
    pub shm: usize,
    /// The certificate folder and how much of it is left (the folder and its files; 0: gone).
    pub certificates: Option<(PathBuf, usize)>,
}

/// Removes every host's shared memory, then the namespaces, then the run's certificate folder
/// `certificates`, whatever happened in the run (the bridges that read it have all ended).
pub(super) fn teardown(plan: &HostPlan, namespaces: &mut Namespaces, certificates: Option<&Path>) -> Left {
    let prefixes = plan.prefixes().unwrap_or_default();
    for p in &prefixes {
        p.remove_resources();
    }
    let namespaces = namespaces.remove();
    let shm = prefixes.iter().map(|p| p.resources().len()).sum();
    let certificates = certificates.map(|dir| (dir.to_path_buf(), remove_folder(dir)));
    Left { namespaces, shm, certificates }
}

/// Removes `dir` and everything in it; returns what is left: the folder and its entries (0 when
/// it is gone; 1 for a folder that stays but cannot be listed).
fn remove_folder(dir: &Path) -> usize {
    let _ = std::fs::remove_dir_all(dir);
    if !dir.exists() {
        return 0;
    }
    1 + std::fs::read_dir(dir).map_or(0, Iterator::count)
}

/// The children of this process still there (their parent pid is ours).
pub(super) fn children_left() -> usize {
    let me = std::process::id().to_string();
    let Ok(dir) = std::fs::read_dir("/proc") else { return 0 };
    dir.filter_map(Result::ok)
        .filter_map(|e| std::fs::read_to_string(e.path().join("stat")).ok())
        .filter(|stat| {
            // pid (comm) state ppid ...: the comm may hold spaces, so read after the last ')'.
            stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().nth(1)) == Some(me.as_str())
        })
        .count()
}

#[cfg(test)]
mod tests {
    use super::remove_folder;

    #[test]
    fn a_removed_folder_leaves_nothing_and_a_missing_one_counts_as_gone() {
        let dir = std::env::temp_dir().join(format!("covey-teardown-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["ca.pem", "host-0.pem", "host-0.key"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        assert_eq!(remove_folder(&dir), 0);
        assert!(!dir.exists());
        assert_eq!(remove_folder(&dir), 0);
    }
}
