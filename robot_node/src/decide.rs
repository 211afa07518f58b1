//! The decisions of a realtime robot's tick, as pure functions of what it sees so that each is
//! tested without processes: which tick to run after a wake-up ([`catch_up`], [`joining_tick`])
//! and whether to step or hold its position ([`hold_or_step`]).
//!
//! A realtime robot holds rather than step on a partial view. Stepping with a cell that takes in
//! its neighbours' pulls it into theirs; the move changes the graph, which brings new neighbours,
//! and at hundreds of robots the errors fed each other into swarm-wide churn. A lockstep robot
//! never holds: it waits for the graph of its step and its neighbours' states instead.

/// Realtime: a graph older than this (or three periods, if longer) is stale. Discovery
/// republishes at every one of its ticks, at the robots' rate, so only a discovery that is down
/// (or starved) leaves a graph this old.
pub const GRAPH_STALE_NS: u64 = 1_000_000_000;

/// The age past which a graph is stale for a robot ticking every `period_ns`.
pub fn stale_after_ns(period_ns: u64) -> u64 {
    GRAPH_STALE_NS.max(period_ns.saturating_mul(3))
}

/// What the robot sees of its graph and neighbours at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct View {
    /// The newest graph it took, if any.
    pub graph: Option<GraphSeen>,
    /// The age past which a graph is stale ([`stale_after_ns`]).
    pub stale_after_ns: u64,
    /// The neighbours that graph names for this robot.
    pub named: usize,
    /// How many of them this robot has a state of.
    pub heard: usize,
}

/// The newest graph as one robot sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GraphSeen {
    /// Since it arrived, on this process's monotonic clock.
    pub age_ns: u64,
    /// Whether the graph has this robot as a member.
    pub names_me: bool,
}

/// What the robot does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Evaluate its cell and advance.
    Step,
    /// Keep its position and estimate (zero control), for this reason.
    Hold(Hold),
}

/// Why a robot holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// No graph has arrived yet (the run is starting): waiting, not counted as a step held.
    NoGraph,
    /// The graph is older than the stale age (discovery down): as the robots move, its
    /// neighbours are no longer all of a robot's Voronoi neighbours.
    StaleGraph,
    /// The graph leaves this robot out (restarted and not yet readmitted, or back from a
    /// freeze): with no neighbours its cell would be all of Q.
    LeftOut,
    /// A neighbour the graph names has no state here yet (its subscription is still being
    /// opened): the cell would take in part of that neighbour's.
    Unheard {
        /// Named neighbours without a state.
        missing: usize,
    },
}

impl Hold {
    /// Whether this hold counts in `steps_held`: every hold once the run has a graph.
    pub fn counted(self) -> bool {
        !matches!(self, Hold::NoGraph)
    }
}

/// Step only on a whole, fresh view: a graph, not stale, that names this robot, and a state of
/// every neighbour it names.
pub fn hold_or_step(view: &View) -> Decision {
    let Some(graph) = view.graph else { return Decision::Hold(Hold::NoGraph) };
    if graph.age_ns >= view.stale_after_ns {
        return Decision::Hold(Hold::StaleGraph);
    }
    if !graph.names_me {
        return Decision::Hold(Hold::LeftOut);
    }
    if view.heard < view.named {
        return Decision::Hold(Hold::Unheard { missing: view.named - view.heard });
    }
    Decision::Step
}

/// Where a realtime robot's loop stands after waking for a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// The tick to run now.
    pub tick: u64,
    /// How late that tick runs, in nanoseconds.
    pub late_ns: u64,
    /// Whether the wake-up came more than a period after its deadline (a deadline miss).
    pub overrun: bool,
    /// Whole periods skipped.
    pub skipped: u64,
}

/// After waking `late_ns` past the deadline of `tick` (of `steps`, every `period_ns`): whole
/// periods already past (the process was frozen or starved) are skipped, not replayed in a
/// burst, since a robot that could not run did not move; never past the last tick.
pub fn catch_up(tick: u64, late_ns: u64, period_ns: u64, steps: u64) -> Wake {
    let overrun = late_ns > period_ns;
    if !overrun {
        return Wake { tick, late_ns, overrun, skipped: 0 };
    }
    let skipped = (late_ns / period_ns.max(1)).min(steps.saturating_sub(1).saturating_sub(tick));
    Wake { tick: tick + skipped, late_ns: late_ns - skipped * period_ns, overrun, skipped }
}

/// The first tick of a robot that joins a running run (restarted) `elapsed_ns` after its start:
/// the next one due, never past the last of `steps`; and how many ticks passed before it (they
/// are skipped: neither missed deadlines nor late wake-ups).
pub fn joining_tick(elapsed_ns: u64, period_ns: u64, steps: u64) -> (u64, u64) {
    let next = elapsed_ns / period_ns.max(1) + 1;
    (next.min(steps.saturating_sub(1)), next.min(steps))
}

#[cfg(test)]
mod tests {
    use super::*;

    const STALE: u64 = GRAPH_STALE_NS;

    fn seen(age_ns: u64, names_me: bool, named: usize, heard: usize) -> View {
        View { graph: Some(GraphSeen { age_ns, names_me }), stale_after_ns: STALE, named, heard }
    }

    #[test]
    fn a_whole_fresh_view_steps() {
        assert_eq!(hold_or_step(&seen(0, true, 5, 5)), Decision::Step);
        assert_eq!(hold_or_step(&seen(STALE - 1, true, 5, 5)), Decision::Step, "just fresh");
        assert_eq!(hold_or_step(&seen(10, true, 0, 0)), Decision::Step, "a lone member steps");
    }

    #[test]
    fn without_a_graph_it_holds_uncounted() {
        let view = View { graph: None, stale_after_ns: STALE, named: 0, heard: 0 };
        assert_eq!(hold_or_step(&view), Decision::Hold(Hold::NoGraph));
        assert!(!Hold::NoGraph.counted());
    }

    #[test]
    fn a_stale_graph_holds_even_with_every_neighbour_heard() {
        assert_eq!(hold_or_step(&seen(STALE, true, 3, 3)), Decision::Hold(Hold::StaleGraph));
        assert_eq!(hold_or_step(&seen(u64::MAX, false, 3, 0)), Decision::Hold(Hold::StaleGraph));
        assert!(Hold::StaleGraph.counted());
    }

    #[test]
    fn a_graph_that_leaves_the_robot_out_holds() {
        assert_eq!(hold_or_step(&seen(5, false, 0, 0)), Decision::Hold(Hold::LeftOut));
        assert!(Hold::LeftOut.counted());
    }

    #[test]
    fn an_unheard_neighbour_holds_and_says_how_many() {
        assert_eq!(hold_or_step(&seen(5, true, 4, 1)), Decision::Hold(Hold::Unheard { missing: 3 }));
        assert_eq!(hold_or_step(&seen(5, true, 1, 0)), Decision::Hold(Hold::Unheard { missing: 1 }));
        assert!(Hold::Unheard { missing: 1 }.counted());
    }

    #[test]
    fn the_stale_age_is_a_second_or_three_periods() {
        assert_eq!(stale_after_ns(20_000_000), GRAPH_STALE_NS, "50 Hz");
        assert_eq!(stale_after_ns(500_000_000), 1_500_000_000, "2 Hz: three periods");
        assert_eq!(stale_after_ns(u64::MAX), u64::MAX, "no overflow");
    }

    #[test]
    fn a_late_wake_up_skips_the_periods_already_past() {
        const P: u64 = 10;
        assert_eq!(catch_up(5, 3, P, 100), Wake { tick: 5, late_ns: 3, overrun: false, skipped: 0 });
        assert_eq!(
            catch_up(5, P, P, 100),
            Wake { tick: 5, late_ns: P, overrun: false, skipped: 0 },
            "a period late is on time"
        );
        assert_eq!(catch_up(5, P + 1, P, 100), Wake { tick: 6, late_ns: 1, overrun: true, skipped: 1 });
        assert_eq!(catch_up(5, 47, P, 100), Wake { tick: 9, late_ns: 7, overrun: true, skipped: 4 });
        assert_eq!(
            catch_up(97, 1_000, P, 100),
            Wake { tick: 99, late_ns: 980, overrun: true, skipped: 2 },
            "never past the last tick"
        );
        assert_eq!(catch_up(99, 1_000, P, 100).skipped, 0);
    }

    #[test]
    fn a_restarted_robot_joins_at_the_next_tick_due() {
        assert_eq!(joining_tick(0, 10, 100), (1, 1));
        assert_eq!(joining_tick(35, 10, 100), (4, 4));
        assert_eq!(joining_tick(5_000, 10, 100), (99, 100), "after the end: the last tick, all skipped");
        assert_eq!(joining_tick(5, 10, 0), (0, 0));
    }
}
