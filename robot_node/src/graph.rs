//! The newest neighbour graph a robot has taken from discovery, and which graph to take: pure,
//! so that it is tested without processes.

use crate::decide::GraphSeen;
use arrayvec::ArrayVec;
use covey_wire::{GraphSample, LAYOUT_VERSION, MAGIC, MAX_DEGREE};

/// What became of a graph offered to the view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// It is the newest: the view holds it now.
    Taken,
    /// Not newer than the one held: ignored.
    Older,
    /// Not a graph of this layout: ignored (the caller counts it).
    BadHeader,
}

/// The newest graph, in a buffer allocated once and overwritten in place.
pub struct GraphView {
    graph: Box<GraphSample>,
    /// Whether `graph` holds a graph that came (not the empty one it starts with).
    taken: bool,
    /// When (this process's monotonic clock) it came.
    received_ns: u64,
}

impl GraphView {
    /// No graph yet, for a run of `robots` robots.
    pub fn new(robots: u32) -> Self {
        GraphView { graph: Box::new(GraphSample::empty(robots)), taken: false, received_ns: 0 }
    }

    /// Offers `g`, arrived at `now_ns`: the first graph is taken, and after it one that is newer
    /// by sequence or comes from a restarted discovery (its sequence starts again, its publish
    /// time does not go back).
    pub fn offer(&mut self, g: &GraphSample, now_ns: u64) -> Offer {
        if g.magic != MAGIC || g.version != LAYOUT_VERSION {
            return Offer::BadHeader;
        }
        let newer = g.sequence > self.graph.sequence || g.publish_time_ns > self.graph.publish_time_ns;
        if self.taken && !newer {
            return Offer::Older;
        }
        copy_used(&mut self.graph, g);
        self.taken = true;
        self.received_ns = now_ns;
        Offer::Taken
    }

    /// The epoch (lockstep: the step) of the graph held, if any.
    pub fn epoch(&self) -> Option<u64> {
        self.taken.then_some(self.graph.epoch)
    }

    /// The graph as robot `id` sees it at `now_ns`, if one came.
    pub fn seen(&self, id: u32, now_ns: u64) -> Option<GraphSeen> {
        self.taken.then(|| GraphSeen {
            age_ns: now_ns.saturating_sub(self.received_ns),
            names_me: self.graph.member.get(id as usize).is_some_and(|&m| m != 0),
        })
    }

    /// Whether the graph held cut robot `id`'s neighbour list.
    pub fn overflowed(&self, id: u32) -> bool {
        self.taken && self.graph.overflow.get(id as usize).is_some_and(|&o| o != 0)
    }

    /// Fills `ids` with robot `id`'s neighbours in the graph held, ascending as the graph lists
    /// them (none without a graph); false if they did not all fit.
    pub fn neighbours_into(&self, id: u32, ids: &mut ArrayVec<u32, MAX_DEGREE>) -> bool {
        ids.clear();
        if !self.taken {
            return true;
        }
        // The wire cuts lists at MAX_DEGREE, the capacity of `ids`.
        self.graph.neighbours_of(id as usize).iter().all(|&j| ids.try_push(u32::from(j)).is_ok())
    }
}

/// Copies `g` into `into` as far as its robots use it: the header, the first `robot_count`
/// entries of each per-robot array and the targets their offsets reach (a graph of 100 robots is
/// 1.8 kB of the sample's 18.5 kB; copying the whole sample from shared memory was a robot's
/// largest single cost, measured with perf). A different robot count copies everything.
fn copy_used(into: &mut GraphSample, g: &GraphSample) {
    let n = g.robot_count as usize;
    if n != into.robot_count as usize || n >= covey_wire::MAX_ROBOTS {
        *into = *g;
        return;
    }
    let entries = (g.offsets[n] as usize).min(covey_wire::MAX_GRAPH_ENTRIES);
    into.magic = g.magic;
    into.version = g.version;
    into.flags = g.flags;
    into.members = g.members;
    into.epoch = g.epoch;
    into.sequence = g.sequence;
    into.publish_time_ns = g.publish_time_ns;
    into.member[..n].copy_from_slice(&g.member[..n]);
    into.overflow[..n].copy_from_slice(&g.overflow[..n]);
    into.offsets[..=n].copy_from_slice(&g.offsets[..=n]);
    into.targets[..entries].copy_from_slice(&g.targets[..entries]);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(sequence: u64, publish_time_ns: u64, lists: &[Option<&[u32]>]) -> Box<GraphSample> {
        let mut g = Box::new(GraphSample::empty(lists.len() as u32));
        g.set_lists(lists.iter().copied());
        g.sequence = sequence;
        g.publish_time_ns = publish_time_ns;
        g.epoch = sequence;
        g
    }

    #[test]
    fn the_first_graph_is_taken_then_only_newer_ones() {
        let mut v = GraphView::new(3);
        assert_eq!((v.epoch(), v.seen(0, 5)), (None, None), "no graph yet");
        let mut ids = ArrayVec::new();
        assert!(v.neighbours_into(0, &mut ids) && ids.is_empty());
        let lists: [Option<&[u32]>; 3] = [Some(&[1, 2]), Some(&[0]), None];
        assert_eq!(v.offer(&graph(4, 100, &lists), 1_000), Offer::Taken);
        assert_eq!(v.epoch(), Some(4));
        assert_eq!(v.offer(&graph(4, 100, &lists), 2_000), Offer::Older, "the same graph again");
        assert_eq!(v.offer(&graph(3, 90, &lists), 2_000), Offer::Older);
        assert_eq!(v.seen(0, 1_500), Some(GraphSeen { age_ns: 500, names_me: true }), "age from the first");
        assert_eq!(v.offer(&graph(5, 100, &lists), 3_000), Offer::Taken, "newer by sequence");
        assert_eq!(v.seen(2, 3_000), Some(GraphSeen { age_ns: 0, names_me: false }), "robot 2 is left out");
        assert!(v.neighbours_into(0, &mut ids));
        assert_eq!(ids.as_slice(), &[1, 2]);
        assert!(v.neighbours_into(2, &mut ids) && ids.is_empty(), "a robot left out has none");
    }

    #[test]
    fn a_taken_graph_reads_as_the_whole_sample_would() {
        let lists: [Option<&[u32]>; 4] = [Some(&[1, 2, 3]), Some(&[0]), None, Some(&[0, 1])];
        let other: [Option<&[u32]>; 4] = [Some(&[3]), None, Some(&[3]), Some(&[0, 2])];
        let mut v = GraphView::new(4);
        for (seq, l) in [(1, &lists), (2, &other), (3, &lists)] {
            let g = graph(seq, seq * 10, l);
            assert_eq!(v.offer(&g, 7), Offer::Taken);
            let mut ids = ArrayVec::new();
            for id in 0..4u32 {
                assert!(v.neighbours_into(id, &mut ids));
                let want: Vec<u32> = g.neighbours_of(id as usize).iter().map(|&j| u32::from(j)).collect();
                assert_eq!(ids.as_slice(), &want[..], "robot {id} after graph {seq}");
                assert_eq!(v.seen(id, 7).map(|s| s.names_me), Some(g.member[id as usize] == 1));
            }
            assert_eq!(v.epoch(), Some(seq));
        }
    }

    #[test]
    fn a_restarted_discovery_is_followed_though_its_sequence_starts_again() {
        let mut v = GraphView::new(2);
        let lists: [Option<&[u32]>; 2] = [Some(&[1]), Some(&[0])];
        assert_eq!(v.offer(&graph(900, 5_000, &lists), 1), Offer::Taken);
        assert_eq!(v.offer(&graph(1, 6_000, &lists), 2), Offer::Taken, "published later");
        assert_eq!(v.epoch(), Some(1));
    }

    #[test]
    fn a_foreign_header_is_refused_and_overflow_is_seen() {
        let mut v = GraphView::new(2);
        let mut bad = graph(1, 1, &[Some(&[1]), Some(&[0])]);
        bad.magic ^= 1;
        assert_eq!(v.offer(&bad, 1), Offer::BadHeader);
        assert_eq!(v.epoch(), None);
        let long: Vec<u32> = (1..=MAX_DEGREE as u32 + 1).collect();
        let mut lists: Vec<Option<&[u32]>> = vec![Some(&long)];
        lists.extend(std::iter::repeat_n(Some(&[0u32][..]), MAX_DEGREE + 1));
        assert_eq!(v.offer(&graph(1, 1, &lists), 1), Offer::Taken);
        assert!(v.overflowed(0) && !v.overflowed(1));
        let mut ids = ArrayVec::new();
        assert!(v.neighbours_into(0, &mut ids), "the wire cut the list to MAX_DEGREE: it fits");
        assert_eq!(ids.len(), MAX_DEGREE);
    }
}
