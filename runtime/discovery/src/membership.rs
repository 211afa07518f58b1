//! Who is in the graph: the robots' samples taken and checked, joins and leaves logged to the
//! membership log, and dead processes noticed.

use crate::state::{Discovery, Member, Seen};
use covey_node::clock::monotonic_ns;
use covey_node::counters::SequenceTracker;
use covey_node::membership::MembershipEvent;
use covey_node::procfs;
use covey_node::transport::remove_dead_nodes;
use std::io::Write;

/// How often dead processes are looked for while some robot is quiet (listing the nodes reads
/// and locks a file per node: too costly to do at every tick of a large swarm). Lockstep waits
/// on the quiet robot, so it looks more often.
const LIVENESS_PERIOD_LOCKSTEP_NS: u64 = 50_000_000;
const LIVENESS_PERIOD_REALTIME_NS: u64 = 200_000_000;
/// A robot quiet for this long makes discovery look for dead processes.
const QUIET_NS: u64 = 60_000_000;

/// Lockstep across hosts: the robots this host's bridge knows gone (`covey_bridge::liveness`:
/// their liveliness tokens withdrawn, by their host's bridge when the robot died or with their
/// host's Zenoh session). The bridge writes them as one line of ids into
/// `bridge-<h>.gone` in this host's process folder and replaces the file whole.
fn read_gone(path: &std::path::Path) -> Vec<u32> {
    std::fs::read_to_string(path)
        .map(|t| t.split_whitespace().filter_map(|w| w.parse().ok()).collect())
        .unwrap_or_default()
}

impl Discovery {
    /// Takes every waiting sample of every robot.
    pub(crate) fn drain(&mut self) {
        for id in 0..self.members.len() {
            self.drain_one(id);
        }
    }

    /// Takes robot `id`'s waiting samples; checks each and keeps the accepted ones by step.
    pub(crate) fn drain_one(&mut self, id: usize) {
        let region = &self.scenario.region;
        let m = self.scenario.basis.len();
        let Some(mem) = self.members.get_mut(id) else { return };
        while let Ok(Some(sample)) = mem.sub.receive() {
            let s = *sample.payload();
            self.counters.samples_received += 1;
            match s.to_state(id as u32, region, m) {
                Ok(state) => {
                    if mem.dead && !mem.local {
                        // A mirrored robot taken as lost is heard again: its host or link is back.
                        mem.dead = false;
                    }
                    if mem.pid != 0 && s.pid != mem.pid {
                        // A new process publishes as this robot: it was restarted. Its sequence
                        // numbers start again, and it may join the graph again.
                        mem.sequence = SequenceTracker::default();
                        mem.dead = false;
                    }
                    self.counters.samples_missed += mem.sequence.observe(s.sequence);
                    let seen = Seen {
                        step: s.step,
                        position: state.position,
                        publish_ns: s.publish_time_ns,
                        flags: s.flags,
                    };
                    let slot =
                        mem.recent.iter().position(|r| r.is_none_or(|r| r.step == seen.step)).unwrap_or_else(
                            || (0..3).min_by_key(|&k| mem.recent[k].map_or(0, |r| r.step)).unwrap_or(0),
                        );
                    mem.recent[slot] = Some(seen);
                    mem.last_seen_ns = monotonic_ns();
                    mem.pid = s.pid;
                }
                Err(why) => self.counters.reject(why),
            }
        }
    }

    pub(crate) fn log(&mut self, robot: usize, kind: &str) {
        let last = self.members[robot].newest().map_or(0, |s| s.publish_ns);
        let event = MembershipEvent {
            robot: robot as u32,
            kind: kind.to_string(),
            at_ns: monotonic_ns(),
            last_seen_ns: last,
            epoch: self.epoch_sequence,
        };
        let mut line = serde_json::to_string(&event).expect("an event serialises");
        line.push('\n');
        if let Err(e) = self.events.write_all(line.as_bytes()) {
            eprintln!("discovery: cannot log a membership event: {e}");
        }
    }

    /// Puts robot `id` into the graph; a rejoin (after it was silent) is logged.
    pub(crate) fn join(&mut self, id: usize) {
        let m = &mut self.members[id];
        if m.member {
            return;
        }
        m.member = true;
        let rejoin = std::mem::replace(&mut m.ever_member, true);
        if rejoin {
            self.log(id, "joined");
        }
    }

    /// Marks robots whose process died as gone and removes their stale resources. Only quiet
    /// robots are looked at, by the process id their samples carry (a cheap /proc look-up):
    /// listing iceoryx2's nodes reads and locks files per node, far too slow to do at every tick
    /// of hundreds of robots, so it runs only once a death is seen, to clean up after it.
    /// Lockstep across hosts also takes the remote robots the bridge lists as gone.
    pub(crate) fn check_liveness(&mut self) {
        let now = monotonic_ns();
        let period =
            if self.notify_robots { LIVENESS_PERIOD_LOCKSTEP_NS } else { LIVENESS_PERIOD_REALTIME_NS };
        if now < self.last_liveness_ns + period {
            return;
        }
        self.last_liveness_ns = now;
        let quiet_since = |m: &Member| now.saturating_sub(m.last_seen_ns.max(self.started_ns));
        // Lockstep across hosts: a quiet mirrored robot is waited for however long it takes (a
        // slow host slows the swarm, it is not dropped), unless the bridge knows it gone. Its
        // samples carry the bridge's pid, so a dead bridge takes it too (below). Realtime needs
        // neither: its silent robots leave the graph anyway.
        let waiting_on_remote = self.members.iter().any(|m| !m.dead && !m.local && quiet_since(m) > QUIET_NS);
        let gone = match &self.gone {
            Some(path) if waiting_on_remote => read_gone(path),
            _ => Vec::new(),
        };
        let dead: Vec<usize> = (0..self.members.len())
            .filter(|&i| {
                let m = &self.members[i];
                let quiet = quiet_since(m);
                // The bridge's word also covers a robot never heard (its host went at the start).
                !m.dead
                    && quiet > QUIET_NS
                    && ((m.pid != 0 && !procfs::alive(m.pid))
                        || (!m.local && !m.finished() && gone.contains(&(i as u32))))
            })
            .collect();
        if dead.is_empty() {
            return;
        }
        for &robot in &dead {
            self.members[robot].dead = true;
            self.members[robot].member = false;
            self.log(robot, "left");
        }
        remove_dead_nodes(self.links.node.config());
    }
}
