//! The teardown of a soak across hosts and its count of what was left: every host's shared
//! memory, the namespaces (and with them the veths, which live only inside them), and this
//! process's children.

use crate::hosts::netns::Namespaces;
use covey_node::hosts::HostPlan;

/// What was left after [`teardown`].
pub(super) struct Left {
    /// Namespaces that could not be removed.
    pub namespaces: Vec<String>,
    /// Shared-memory files of any host's prefix.
    pub shm: usize,
}

/// Removes every host's shared memory, then the namespaces, whatever happened in the run.
pub(super) fn teardown(plan: &HostPlan, namespaces: &mut Namespaces) -> Left {
    let prefixes = plan.prefixes().unwrap_or_default();
    for p in &prefixes {
        p.remove_resources();
    }
    let namespaces = namespaces.remove();
    let shm = prefixes.iter().map(|p| p.resources().len()).sum();
    Left { namespaces, shm }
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
