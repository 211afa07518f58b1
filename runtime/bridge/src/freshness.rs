//! The age of the neighbour data a host holds, local against remote: every millisecond of a
//! realtime run the bridge looks at the newest state of every robot in its domain (its own
//! robots' as it picked them up, the remote robots' as it mirrored them) and records how old
//! each is, by the host that runs the robot. A robot ticking at any phase reads data of that
//! age, so the local and remote distributions compare like for like: the remote one is the
//! local one plus the hop (bridges, Zenoh, the link's faults) and a period for each lost state.
//!
//! Left out: a robot not heard yet, one whose newest state is its last step (done), and one
//! silent for [`SILENT_NS`] (discovery takes it out of the graph: its data is no neighbour's).
//! The local ages are at most one look of the bridge older than a local subscriber's (the
//! bridge sees a local state when it polls).

use covey_node::counters::{NanosHistogram, Percentiles};
use serde::Serialize;

/// How often the ages are sampled.
pub const SAMPLE_EVERY_NS: u64 = 1_000_000;
/// Silent this long, a robot leaves the realtime graph (discovery's rule), and its age is not
/// sampled.
pub const SILENT_NS: u64 = 500_000_000;

/// The ages of one host's robots' data as this host holds it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct HostAges {
    /// The host that runs the robots.
    pub from: u32,
    /// Whether that is this host (local data).
    pub local: bool,
    pub age: Percentiles,
    /// The whole distribution, (value ns, count), so the merge can pool hosts.
    pub counts: Vec<(u64, u64)>,
    /// Samples left out because the robot was silent for [`SILENT_NS`].
    pub silent: u64,
    #[serde(skip)]
    hist: NanosHistogram,
}

/// The sampler.
#[derive(Debug)]
pub struct Freshness {
    /// The owning host of each robot.
    owners: Vec<u32>,
    /// (publish time, step) of the newest state of each robot in this domain.
    newest: Vec<Option<(u64, u64)>>,
    /// The run's last step: a robot whose newest state is of it is done.
    last_step: u64,
    next_ns: u64,
    pub hosts: Vec<HostAges>,
}

impl Freshness {
    /// A sampler for robots owned by `owners` (index: robot id) on host `me`, in a run of
    /// `steps` steps.
    pub fn new(owners: Vec<u32>, hosts: usize, me: u32, steps: u64) -> Freshness {
        let newest = vec![None; owners.len()];
        let hosts =
            (0..hosts as u32).map(|h| HostAges { from: h, local: h == me, ..Default::default() }).collect();
        Freshness { owners, newest, last_step: steps.saturating_sub(1), next_ns: 0, hosts }
    }

    /// Robot `robot`'s state of `step`, published at `publish_ns`, is now the newest here.
    pub fn saw(&mut self, robot: u32, step: u64, publish_ns: u64) {
        if let Some(slot) = self.newest.get_mut(robot as usize) {
            *slot = Some((publish_ns, step));
        }
    }

    /// Samples every robot's age if a sample is due at `now_ns`.
    pub fn sample(&mut self, now_ns: u64) {
        if now_ns < self.next_ns {
            return;
        }
        // Due times on the millisecond grid; a stall skips the samples it missed.
        self.next_ns = now_ns - now_ns % SAMPLE_EVERY_NS + SAMPLE_EVERY_NS;
        for (robot, newest) in self.newest.iter().enumerate() {
            let Some((publish_ns, step)) = *newest else { continue };
            if step >= self.last_step {
                continue;
            }
            let h = &mut self.hosts[self.owners[robot] as usize];
            let age = now_ns.saturating_sub(publish_ns);
            if age >= SILENT_NS {
                h.silent += 1;
            } else {
                h.hist.record(age);
            }
        }
    }

    /// The summaries and distributions, at the end.
    pub fn settle(&mut self) -> Vec<HostAges> {
        for h in &mut self.hosts {
            h.age = h.hist.summary();
            h.counts = h.hist.to_counts();
        }
        self.hosts.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ages_are_sampled_by_owner_every_millisecond_leaving_out_the_done_and_the_silent() {
        // Robots 0 and 2 on host 0 (this one), robot 1 on host 1; 100 steps.
        let mut f = Freshness::new(vec![0, 1, 0], 2, 0, 100);
        f.saw(0, 5, 1_000_000);
        f.saw(1, 5, 0);
        f.sample(3_000_000);
        f.sample(3_500_000);
        assert_eq!((f.hosts[0].hist.len(), f.hosts[1].hist.len()), (1, 1), "one sample per millisecond");
        f.sample(4_000_000);
        f.saw(2, 99, 4_000_000);
        f.saw(1, 6, 0);
        f.saw(0, 7, SILENT_NS);
        f.sample(SILENT_NS + 1_000_000);
        let hosts = f.settle();
        assert_eq!(hosts[0].age.count, 3, "robot 2 is done; robot 0 is sampled three times");
        assert_eq!((hosts[1].age.count, hosts[1].silent), (2, 1), "robot 1 fell silent");
        assert!(hosts[0].local && !hosts[1].local);
        let near = |v: u64, want: u64| v.abs_diff(want) <= want / 500;
        assert!(near(hosts[1].age.max_ns, 4_000_000), "{:?}", hosts[1].age);
        assert!(near(hosts[0].age.p50_ns, 2_000_000), "{:?}", hosts[0].age);
        assert_eq!(hosts[0].counts.iter().map(|c| c.1).sum::<u64>(), 3);
    }
}
