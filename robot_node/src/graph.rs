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

/// The newest graph as one robot sees it: the graph's header and that robot's own row (whether
/// it is a member, whether its list was cut, its neighbours), read in place from the received
/// sample. Nothing of the other robots' rows is copied: a robot's step reads only its own, and the
/// rest of a 100-robot graph is tens of cache lines that discovery has just written on another
/// core.
pub struct GraphView {
    /// Whether a graph came (not the empty view it starts with).
    taken: bool,
    /// When (this process's monotonic clock) it came.
    received_ns: u64,
    epoch: u64,
    sequence: u64,
    publish_time_ns: u64,
    /// The robot whose row is held.
    id: u32,
    member: bool,
    overflow: bool,
    /// Its neighbours, ascending as the graph lists them (the wire cuts lists at MAX_DEGREE).
    neighbours: ArrayVec<u16, MAX_DEGREE>,
}

impl GraphView {
    /// No graph yet, for a run of `robots` robots (not needed now that only one row is kept).
    pub fn new(_robots: u32) -> Self {
        GraphView {
            taken: false,
            received_ns: 0,
            epoch: 0,
            sequence: 0,
            publish_time_ns: 0,
            id: 0,
            member: false,
            overflow: false,
            neighbours: ArrayVec::new(),
        }
    }

    /// Offers `g`, arrived at `now_ns`, for robot `id`: the first graph is taken, and after it
    /// one that is newer by sequence or comes from a restarted discovery (its sequence starts
    /// again, its publish time does not go back).
    pub fn offer(&mut self, g: &GraphSample, id: u32, now_ns: u64) -> Offer {
        if g.magic != MAGIC || g.version != LAYOUT_VERSION {
            return Offer::BadHeader;
        }
        let newer = g.sequence > self.sequence || g.publish_time_ns > self.publish_time_ns;
        if self.taken && !newer {
            return Offer::Older;
        }
        self.taken = true;
        self.received_ns = now_ns;
        self.epoch = g.epoch;
        self.sequence = g.sequence;
        self.publish_time_ns = g.publish_time_ns;
        self.id = id;
        let i = id as usize;
        self.member = g.member.get(i).is_some_and(|&m| m != 0);
        self.overflow = g.overflow.get(i).is_some_and(|&o| o != 0);
        self.neighbours.clear();
        // `neighbours_of` checks the offsets; the wire cuts a list at MAX_DEGREE, the capacity.
        let list = g.neighbours_of(i);
        self.neighbours.extend(list.iter().copied().take(MAX_DEGREE));
        Offer::Taken
    }

    /// The epoch (lockstep: the step) of the graph held, if any.
    pub fn epoch(&self) -> Option<u64> {
        self.taken.then_some(self.epoch)
    }

    /// Whether the view holds robot `id`'s row (the robot it was offered for).
    fn holds(&self, id: u32) -> bool {
        debug_assert!(!self.taken || id == self.id, "the view holds robot {}'s row, not {id}'s", self.id);
        self.taken && id == self.id
    }

    /// The graph as robot `id` sees it at `now_ns`, if one came.
    pub fn seen(&self, id: u32, now_ns: u64) -> Option<GraphSeen> {
        self.taken.then(|| GraphSeen {
            age_ns: now_ns.saturating_sub(self.received_ns),
            names_me: self.holds(id) && self.member,
        })
    }

    /// Whether the graph held cut robot `id`'s neighbour list.
    pub fn overflowed(&self, id: u32) -> bool {
        self.holds(id) && self.overflow
    }

    /// Fills `ids` with robot `id`'s neighbours in the graph held, ascending as the graph lists
    /// them (none without a graph); false if they did not all fit.
    pub fn neighbours_into(&self, id: u32, ids: &mut ArrayVec<u32, MAX_DEGREE>) -> bool {
        ids.clear();
        if !self.holds(id) {
            return true;
        }
        self.neighbours.iter().all(|&j| ids.try_push(u32::from(j)).is_ok())
    }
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
        assert_eq!(v.offer(&graph(4, 100, &lists), 0, 1_000), Offer::Taken);
        assert_eq!(v.epoch(), Some(4));
        assert_eq!(v.offer(&graph(4, 100, &lists), 0, 2_000), Offer::Older, "the same graph again");
        assert_eq!(v.offer(&graph(3, 90, &lists), 0, 2_000), Offer::Older);
        assert_eq!(v.seen(0, 1_500), Some(GraphSeen { age_ns: 500, names_me: true }), "age from the first");
        assert_eq!(v.offer(&graph(5, 100, &lists), 0, 3_000), Offer::Taken, "newer by sequence");
        assert!(v.neighbours_into(0, &mut ids));
        assert_eq!(ids.as_slice(), &[1, 2]);
        let mut left_out = GraphView::new(3);
        assert_eq!(left_out.offer(&graph(5, 100, &lists), 2, 3_000), Offer::Taken);
        assert_eq!(
            left_out.seen(2, 3_000),
            Some(GraphSeen { age_ns: 0, names_me: false }),
            "robot 2 is left out"
        );
        assert!(left_out.neighbours_into(2, &mut ids) && ids.is_empty(), "a robot left out has none");
    }

    #[test]
    fn a_taken_graph_reads_as_the_whole_sample_would() {
        let lists: [Option<&[u32]>; 4] = [Some(&[1, 2, 3]), Some(&[0]), None, Some(&[0, 1])];
        let other: [Option<&[u32]>; 4] = [Some(&[3]), None, Some(&[3]), Some(&[0, 2])];
        let mut views: Vec<GraphView> = (0..4).map(|_| GraphView::new(4)).collect();
        for (seq, l) in [(1, &lists), (2, &other), (3, &lists)] {
            let g = graph(seq, seq * 10, l);
            let mut ids = ArrayVec::new();
            for (id, v) in (0..4u32).zip(views.iter_mut()) {
                assert_eq!(v.offer(&g, id, 7), Offer::Taken);
                assert!(v.neighbours_into(id, &mut ids));
                let want: Vec<u32> = g.neighbours_of(id as usize).iter().map(|&j| u32::from(j)).collect();
                assert_eq!(ids.as_slice(), &want[..], "robot {id} after graph {seq}");
                assert_eq!(v.seen(id, 7).map(|s| s.names_me), Some(g.member[id as usize] == 1));
                assert_eq!(v.epoch(), Some(seq));
            }
        }
    }

    #[test]
    fn a_restarted_discovery_is_followed_though_its_sequence_starts_again() {
        let mut v = GraphView::new(2);
        let lists: [Option<&[u32]>; 2] = [Some(&[1]), Some(&[0])];
        assert_eq!(v.offer(&graph(900, 5_000, &lists), 0, 1), Offer::Taken);
        assert_eq!(v.offer(&graph(1, 6_000, &lists), 0, 2), Offer::Taken, "published later");
        assert_eq!(v.epoch(), Some(1));
    }

    #[test]
    fn a_foreign_header_is_refused_and_overflow_is_seen() {
        let mut v = GraphView::new(2);
        let mut bad = graph(1, 1, &[Some(&[1]), Some(&[0])]);
        bad.magic ^= 1;
        assert_eq!(v.offer(&bad, 0, 1), Offer::BadHeader);
        assert_eq!(v.epoch(), None);
        let long: Vec<u32> = (1..=MAX_DEGREE as u32 + 1).collect();
        let mut lists: Vec<Option<&[u32]>> = vec![Some(&long)];
        lists.extend(std::iter::repeat_n(Some(&[0u32][..]), MAX_DEGREE + 1));
        assert_eq!(v.offer(&graph(1, 1, &lists), 0, 1), Offer::Taken);
        assert!(v.overflowed(0));
        let mut one = GraphView::new(2);
        assert_eq!(one.offer(&graph(1, 1, &lists), 1, 1), Offer::Taken);
        assert!(!one.overflowed(1));
        let mut ids = ArrayVec::new();
        assert!(v.neighbours_into(0, &mut ids), "the wire cut the list to MAX_DEGREE: it fits");
        assert_eq!(ids.len(), MAX_DEGREE);
    }
}
