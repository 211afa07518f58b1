//! The graph discovery publishes, taken as one more subscriber of `covey/graph` (like every robot
//! is): who is in it and its edges. `covey top` subscribes to nothing else.

use covey_node::links::{GraphSubscriber, Links};
use covey_wire::{GraphSample, LAYOUT_VERSION, MAGIC};
use serde::Serialize;

/// What `covey top` keeps of one graph.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GraphFacts {
    /// Increments with every graph discovery publishes (a restarted discovery starts again).
    pub sequence: u64,
    /// The step of the positions it was built from.
    pub epoch: u64,
    pub members: u32,
    /// Robot ids in the graph, ascending.
    #[serde(skip)]
    pub member: Vec<u32>,
    /// Each edge once, `[i, j]` with `i < j`, ascending.
    pub edges: Vec<[u32; 2]>,
    /// Some neighbour list was cut at the wire's degree limit.
    pub overflowed: bool,
}

impl GraphFacts {
    /// The facts of `g`, or `None` for a sample that is not a graph of this layout.
    pub fn of(g: &GraphSample) -> Option<GraphFacts> {
        if g.magic != MAGIC || g.version != LAYOUT_VERSION {
            return None;
        }
        let robots = (g.robot_count as usize).min(g.member.len());
        let member: Vec<u32> = (0..robots).filter(|&i| g.member[i] != 0).map(|i| i as u32).collect();
        let mut edges: Vec<[u32; 2]> = member
            .iter()
            .flat_map(|&i| g.neighbours_of(i as usize).iter().map(move |&j| [i, u32::from(j)]))
            .filter(|[i, j]| i < j)
            .collect();
        // One side's list may have been cut: an edge named from either end counts once.
        edges.extend(
            member
                .iter()
                .flat_map(|&i| g.neighbours_of(i as usize).iter().map(move |&j| [u32::from(j), i]))
                .filter(|[a, b]| a < b),
        );
        edges.sort_unstable();
        edges.dedup();
        Some(GraphFacts {
            sequence: g.sequence,
            epoch: g.epoch,
            members: g.members,
            member,
            edges,
            overflowed: g.overflowed(),
        })
    }
}

/// A subscription to the run's graph.
pub struct GraphReader {
    // The subscriber before the node it was made by.
    subscriber: GraphSubscriber,
    _links: Links,
    newest: Option<GraphFacts>,
}

impl std::fmt::Debug for GraphReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraphReader").field("newest", &self.newest).finish()
    }
}

impl GraphReader {
    /// Subscribes to the graph of the run with `prefix` and `robots` robots, if discovery's
    /// publisher is there (the service is opened, never created: a run that ended is left as
    /// it was).
    pub fn open(prefix: &covey_node::transport::RunPrefix, robots: usize) -> Option<GraphReader> {
        let links = Links::open(prefix, robots, "covey-top").ok()?;
        if !links.graph_publisher_present() {
            return None;
        }
        let subscriber = links.graph_subscriber().ok()?;
        Some(GraphReader { subscriber, _links: links, newest: None })
    }

    /// Takes every graph that arrived (receiving connects to a new publisher, a restarted
    /// discovery) and gives the newest so far.
    pub fn newest(&mut self) -> Option<&GraphFacts> {
        while let Ok(Some(sample)) = self.subscriber.receive() {
            if let Some(facts) = GraphFacts::of(sample.payload()) {
                self.newest = Some(facts);
            }
        }
        self.newest.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_graph_gives_its_members_and_each_edge_once() {
        let mut g = Box::new(GraphSample::empty(5));
        let lists: Vec<Option<Vec<u32>>> =
            vec![Some(vec![1, 2]), Some(vec![0, 2]), Some(vec![0, 1, 4]), None, Some(vec![2])];
        g.set_lists(lists.iter().map(|l| l.as_deref()));
        g.sequence = 9;
        g.epoch = 40;
        let f = GraphFacts::of(&g).unwrap();
        assert_eq!(f.member, [0, 1, 2, 4]);
        assert_eq!(f.edges, [[0, 1], [0, 2], [1, 2], [2, 4]]);
        assert_eq!((f.sequence, f.epoch, f.members, f.overflowed), (9, 40, 4, false));
        g.magic ^= 1;
        assert_eq!(GraphFacts::of(&g), None, "a foreign sample is not a graph");
    }

    #[test]
    fn an_edge_named_from_one_end_only_counts() {
        let mut g = Box::new(GraphSample::empty(3));
        let lists: Vec<Option<Vec<u32>>> = vec![Some(vec![]), Some(vec![]), Some(vec![0, 1])];
        g.set_lists(lists.iter().map(|l| l.as_deref()));
        assert_eq!(GraphFacts::of(&g).unwrap().edges, [[0, 2], [1, 2]]);
    }
}
