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
/// Lockstep across hosts: a mirrored robot heard before and then silent this long is taken as
/// lost with its host (or its link), so the hosts that remain step on without it; it comes back
/// when it speaks again. Realtime needs no such rule: its silent robots leave the graph anyway.
const REMOTE_LOST_NS: u64 = 5_000_000_000;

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
    pub(crate) fn check_liveness(&mut self) {
        let now = monotonic_ns();
        let period =
            if self.notify_robots { LIVENESS_PERIOD_LOCKSTEP_NS } else { LIVENESS_PERIOD_REALTIME_NS };
        if now < self.last_liveness_ns + period {
            return;
        }
        self.last_liveness_ns = now;
        let quiet_since = |m: &Member| now.saturating_sub(m.last_seen_ns.max(self.started_ns));
        let lockstep = self.notify_robots;
        let dead: Vec<usize> = (0..self.members.len())
            .filter(|&i| {
                let m = &self.members[i];
                let quiet = quiet_since(m);
                !m.dead
                    && m.pid != 0
                    && ((quiet > QUIET_NS && !procfs::alive(m.pid))
                        || (lockstep && !m.local && quiet > REMOTE_LOST_NS))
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
