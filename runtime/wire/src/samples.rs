//! The samples. All are `Copy`, `#[repr(C)]` and `ZeroCopySend`; their layout is part of
//! [`LAYOUT_VERSION`]: change a field and bump it.

// The ZeroCopySend derive expands to an `unsafe impl` (the layout promise, which `#[repr(C)]` and
// plain-data fields keep); nothing else in this crate is unsafe.
#![allow(unsafe_code)]

use iceoryx2::prelude::ZeroCopySend;

/// "COVY" in ASCII: the first field of every sample.
pub const MAGIC: u32 = 0x434F_5659;
/// The version of the sample layouts.
pub const LAYOUT_VERSION: u16 = 2;
/// Parameter vectors carry up to this many entries.
pub const MAX_BASIS: usize = covey_core::MAX_BASIS;
/// A graph sample describes up to this many robots (ids 0..MAX_ROBOTS).
pub const MAX_ROBOTS: usize = 1024;
/// A graph sample lists up to this many neighbours per robot; more is flagged as overflow.
pub const MAX_DEGREE: usize = 64;

/// [`RobotStateSample::flags`]: the robot has finished its run (last sample).
pub const STATE_FINISHED: u16 = 1;
/// [`RobotStateSample::flags`]: this step ran without a fresh measurement (oracle unreachable).
pub const STATE_NO_MEASUREMENT: u16 = 2;

/// What a robot publishes every step on its own service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("covey::RobotStateSample")]
#[repr(C)]
pub struct RobotStateSample {
    pub magic: u32,
    pub version: u16,
    pub flags: u16,
    pub robot_id: u32,
    /// The number of used entries of `estimate` (m).
    pub basis_len: u32,
    /// The publishing process (lets discovery tell a dead robot from a slow one cheaply).
    pub pid: u32,
    pub _pad: u32,
    /// Increments by one with every sample this robot publishes: a gap is a lost sample.
    pub sequence: u64,
    /// The controller step this state belongs to.
    pub step: u64,
    /// Monotonic clock (CLOCK_MONOTONIC) at publish, in nanoseconds.
    pub publish_time_ns: u64,
    pub position: [f64; 2],
    /// The control input u_i that produced this position.
    pub control: [f64; 2],
    /// The parameter estimate a^_i; entries past `basis_len` are zero.
    pub estimate: [f64; MAX_BASIS],
}

/// This process's id, asked of the kernel once: `std::process::id` is a system call each time,
/// and a robot builds a sample every tick.
fn own_pid() -> u32 {
    static PID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *PID.get_or_init(std::process::id)
}

impl RobotStateSample {
    /// A sample with a valid header and zero content.
    pub fn new(robot_id: u32, basis_len: usize) -> Self {
        RobotStateSample {
            magic: MAGIC,
            version: LAYOUT_VERSION,
            flags: 0,
            robot_id,
            basis_len: basis_len as u32,
            pid: own_pid(),
            _pad: 0,
            sequence: 0,
            step: 0,
            publish_time_ns: 0,
            position: [0.0; 2],
            control: [0.0; 2],
            estimate: [0.0; MAX_BASIS],
        }
    }
}

/// Neighbour-list entries a graph sample holds in all: a planar (Delaunay) graph has at most
/// 3n - 6 edges, and each coincident robot adds one, so 6 per robot always suffice.
pub const MAX_GRAPH_ENTRIES: usize = 6 * MAX_ROBOTS;

/// The Delaunay neighbour graph as discovery publishes it, in compressed-row form: robot i's
/// neighbours are `targets[offsets[i]..offsets[i + 1]]`, ascending.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("covey::GraphSample")]
#[repr(C)]
pub struct GraphSample {
    pub magic: u32,
    pub version: u16,
    /// Bit 0 ([`GRAPH_OVERFLOW`]): some list was cut at [`MAX_DEGREE`] (see `overflow`).
    pub flags: u16,
    /// The robots the run was started with (ids 0..robot_count).
    pub robot_count: u32,
    /// The number of robots in the graph (alive and reporting).
    pub members: u32,
    /// The step of the positions the graph was built from (lockstep: the graph of step k).
    pub epoch: u64,
    /// Increments with every graph published.
    pub sequence: u64,
    pub publish_time_ns: u64,
    /// 1 if robot i is in the graph.
    pub member: [u8; MAX_ROBOTS],
    /// 1 if robot i's neighbour list was cut at [`MAX_DEGREE`].
    pub overflow: [u8; MAX_ROBOTS],
    pub offsets: [u32; MAX_ROBOTS + 1],
    pub targets: [u16; MAX_GRAPH_ENTRIES],
}

/// [`GraphSample::flags`]: some neighbour list overflowed.
pub const GRAPH_OVERFLOW: u16 = 1;

impl GraphSample {
    /// An empty graph with a valid header.
    pub fn empty(robot_count: u32) -> Self {
        GraphSample {
            magic: MAGIC,
            version: LAYOUT_VERSION,
            flags: 0,
            robot_count,
            members: 0,
            epoch: 0,
            sequence: 0,
            publish_time_ns: 0,
            member: [0; MAX_ROBOTS],
            overflow: [0; MAX_ROBOTS],
            offsets: [0; MAX_ROBOTS + 1],
            targets: [0; MAX_GRAPH_ENTRIES],
        }
    }

    /// Fills the lists from `lists[i]` = robot i's neighbours (robots with `None` are not
    /// members). Lists longer than [`MAX_DEGREE`] are cut and flagged, and the total is capped at
    /// [`MAX_GRAPH_ENTRIES`] (flagged likewise); returns the number of robots cut.
    pub fn set_lists<'a>(&mut self, lists: impl Iterator<Item = Option<&'a [u32]>>) -> usize {
        let mut cut = 0;
        let mut used = 0usize;
        self.flags &= !GRAPH_OVERFLOW;
        self.members = 0;
        self.member = [0; MAX_ROBOTS];
        self.overflow = [0; MAX_ROBOTS];
        let mut count = 0;
        for (i, list) in lists.take(MAX_ROBOTS).enumerate() {
            self.offsets[i] = used as u32;
            count = i + 1;
            let Some(list) = list else { continue };
            self.member[i] = 1;
            self.members += 1;
            let room = MAX_DEGREE.min(MAX_GRAPH_ENTRIES - used);
            if list.len() > room {
                self.overflow[i] = 1;
                self.flags |= GRAPH_OVERFLOW;
                cut += 1;
            }
            for &j in list.iter().take(room) {
                self.targets[used] = j as u16;
                used += 1;
            }
        }
        for o in &mut self.offsets[count..] {
            *o = used as u32;
        }
        cut
    }

    /// Robot `i`'s neighbours (empty if `i` is not a member).
    pub fn neighbours_of(&self, i: usize) -> &[u16] {
        if i >= MAX_ROBOTS || self.member[i] == 0 {
            return &[];
        }
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        if a > b || b > MAX_GRAPH_ENTRIES {
            return &[];
        }
        &self.targets[a..b]
    }

    /// Whether any list was cut.
    pub fn overflowed(&self) -> bool {
        self.flags & GRAPH_OVERFLOW != 0
    }
}

#[cfg(test)]
mod graph_tests {
    use super::*;

    #[test]
    fn lists_round_trip_and_overflow_is_flagged() {
        let mut g = GraphSample::empty(4);
        let lists: Vec<Option<Vec<u32>>> =
            vec![Some(vec![1, 2]), None, Some(vec![0]), Some((0..100).collect())];
        let cut = g.set_lists(lists.iter().map(|l| l.as_deref()));
        assert_eq!(cut, 1);
        assert_eq!(g.neighbours_of(0), &[1, 2]);
        assert_eq!(g.neighbours_of(1), &[] as &[u16]);
        assert_eq!(g.neighbours_of(2), &[0]);
        assert_eq!(g.neighbours_of(3).len(), MAX_DEGREE);
        assert!(g.overflowed() && g.overflow[3] == 1 && g.overflow[0] == 0);
        assert_eq!(g.members, 3);
        assert_eq!(g.neighbours_of(5000), &[] as &[u16]);
    }
}

/// A robot asks the oracle for phi at its position.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("covey::MeasurementRequest")]
#[repr(C)]
pub struct MeasurementRequest {
    pub magic: u32,
    pub version: u16,
    pub _reserved: u16,
    pub robot_id: u32,
    pub _pad: u32,
    pub step: u64,
    pub position: [f64; 2],
}

impl MeasurementRequest {
    pub fn new(robot_id: u32, step: u64, position: [f64; 2]) -> Self {
        MeasurementRequest {
            magic: MAGIC,
            version: LAYOUT_VERSION,
            _reserved: 0,
            robot_id,
            _pad: 0,
            step,
            position,
        }
    }
}

/// Why the oracle answered without a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
pub enum MeasurementStatus {
    Ok = 0,
    BadHeader = 1,
    NonFinite = 2,
    OutsideRegion = 3,
    UnknownRobot = 4,
}

impl MeasurementStatus {
    pub fn from_code(code: u16) -> Option<Self> {
        Some(match code {
            0 => MeasurementStatus::Ok,
            1 => MeasurementStatus::BadHeader,
            2 => MeasurementStatus::NonFinite,
            3 => MeasurementStatus::OutsideRegion,
            4 => MeasurementStatus::UnknownRobot,
            _ => return None,
        })
    }
}

/// The oracle's answer.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("covey::MeasurementResponse")]
#[repr(C)]
pub struct MeasurementResponse {
    pub magic: u32,
    pub version: u16,
    /// A [`MeasurementStatus`] code; `value` is meaningful only for `Ok`.
    pub status: u16,
    pub robot_id: u32,
    pub _pad: u32,
    pub step: u64,
    pub value: f64,
}

impl MeasurementResponse {
    pub fn new(request: &MeasurementRequest, status: MeasurementStatus, value: f64) -> Self {
        MeasurementResponse {
            magic: MAGIC,
            version: LAYOUT_VERSION,
            status: status as u16,
            robot_id: request.robot_id,
            _pad: 0,
            step: request.step,
            value,
        }
    }
}
