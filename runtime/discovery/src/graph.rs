//! The graph: the Delaunay graph of the members' positions, written into the graph sample and
//! published with its epoch; the graph publisher's set-up; the heartbeat that reports the graph.

use crate::error::{link, DiscoveryError};
use crate::state::Discovery;
use covey_core::{NeighbourGraph, Point};
use covey_node::clock::monotonic_ns;
use covey_node::heartbeat::Heartbeat;
use covey_node::links::{GraphPublisher, LinkError, Links, Local};
use covey_node::transport::remove_dead_nodes;
use covey_node::RunSpec;
use std::time::Duration;

impl Discovery {
    /// Builds and publishes the graph of `positions` (robot id, position), waking the robots.
    pub(crate) fn publish(&mut self, epoch: u64, positions: &[(usize, Point)]) -> Result<(), DiscoveryError> {
        self.build(epoch, positions)?;
        self.send()
    }

    /// Builds the graph of `positions` into the graph sample (lockstep does it while the oracle
    /// answers the step).
    pub(crate) fn build(&mut self, epoch: u64, positions: &[(usize, Point)]) -> Result<(), DiscoveryError> {
        let points: Vec<Point> = positions.iter().map(|(_, p)| *p).collect();
        let graph = NeighbourGraph::delaunay(&points).map_err(|e| DiscoveryError::Spec(e.to_string()))?;
        // Every list in one buffer kept between epochs (not a vector per robot per step).
        let (targets, spans) = (&mut self.lists.0, &mut self.lists.1);
        targets.clear();
        spans.clear();
        spans.resize(self.members.len(), None);
        for (a, &(id, _)) in positions.iter().enumerate() {
            // Graph indices ascend with id, so the lists stay ascending.
            let from = targets.len();
            targets.extend(graph.neighbours(a).iter().map(|&b| positions[b as usize].0 as u32));
            spans[id] = Some((from, targets.len()));
        }
        let g = &mut self.graph;
        g.epoch = epoch;
        g.sequence = self.epoch_sequence;
        let lists = spans.iter().map(|s| s.map(|(a, b)| &targets[a..b]));
        self.counters.graph_overflows += g.set_lists(lists) as u64;
        Ok(())
    }

    /// Publishes the graph sample built last and, in lockstep, wakes the robots.
    pub(crate) fn send(&mut self) -> Result<(), DiscoveryError> {
        let g = &mut self.graph;
        g.publish_time_ns = monotonic_ns();
        let sample = self.publisher.loan_uninit().map_err(|e| link("a graph sample", e))?;
        sample.write_payload(**g).send().map_err(|e| link("a graph sample", e))?;
        self.epoch_sequence += 1;
        self.counters.samples_sent += 1;
        self.counters.steps += 1;
        if let Some(barrier) = &self.lockstep {
            // One system call wakes every robot (they sleep on the barrier's futex).
            barrier.signal_graph();
        }
        // The recorder's copy, once the robots have theirs and are stepping (off the step's
        // serial part: the recorder's mark for it is waited for before the next graph).
        let tap = self.tap.loan_uninit().map_err(|e| link("the recorder's graph sample", e))?;
        tap.write_payload(**g).send().map_err(|e| link("the recorder's graph sample", e))?;
        Ok(())
    }

    /// Writes the heartbeat: graphs published, robots in the graph and its edges.
    pub(crate) fn heartbeat(&mut self, now: u64) {
        let members = self.members.iter().filter(|m| m.member).count() as u64;
        let g = &self.graph;
        let edges = (0..self.members.len()).map(|i| g.neighbours_of(i).len() as u64).sum::<u64>() / 2;
        let beat = Heartbeat {
            time_ns: now,
            pid: self.counters.pid,
            steps: self.counters.steps,
            tick: self.epoch_sequence,
            samples_sent: self.counters.samples_sent,
            samples_received: self.counters.samples_received,
            samples_missed: self.counters.samples_missed,
            samples_rejected: self.counters.rejected_total(),
            neighbours: members,
            edges,
            subscriptions: self.members.len() as u64,
            ..Heartbeat::default()
        };
        let _ = self.beat.write(&beat);
    }
}

/// A graph publisher (`open`: the robots' or the recorder's). A killed predecessor may still
/// hold the service's single publisher slot until its resources are cleaned up: then dead nodes
/// are removed and it is tried again, until the spec's connect timeout.
pub(crate) fn graph_publisher(
    links: &Links<Local>,
    spec: &RunSpec,
    open: impl Fn(&Links<Local>) -> Result<GraphPublisher<Local>, LinkError>,
) -> Result<GraphPublisher<Local>, DiscoveryError> {
    let until = monotonic_ns() + (spec.connect_timeout_s * 1e9) as u64;
    loop {
        match open(links) {
            Ok(p) => return Ok(p),
            Err(e) if monotonic_ns() > until => return Err(DiscoveryError::Link(e)),
            Err(_) => {
                remove_dead_nodes(links.node.config());
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}
