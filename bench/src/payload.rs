//! The payload of every messaging case: a real `covey_wire::RobotStateSample` with a paper-preset
//! state (9 parameter entries), and its byte form for the socket baselines (field by field, little
//! endian, as a user of a socket would write it).

use covey_core::{ParamVector, Point, Region, RobotState};
use covey_node::clock::monotonic_ns;
use covey_wire::{RobotStateSample, MAX_BASIS};

/// Parameter entries of the paper preset (9 Gaussians).
pub const BASIS_LEN: usize = 9;

/// Bytes of a sample on a socket (the size of the `#[repr(C)]` struct).
pub const WIRE_BYTES: usize = std::mem::size_of::<RobotStateSample>();

/// The region receivers check positions against (the paper's unit square).
pub fn region() -> Region {
    Region::new(&[Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 1.0), Point::new(0.0, 1.0)])
        .expect("the unit square is a valid region")
}

/// A plausible state of robot `id` (inside the unit square, estimates near the paper's a).
pub fn state(id: u32) -> RobotState {
    let f = f64::from(id % 100) / 100.0;
    let estimate = ParamVector::from_slice(&[100.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 100.0]);
    RobotState { position: Point::new(0.2 + 0.6 * f, 0.7 - 0.4 * f), estimate }
}

/// The sample robot `id` publishes as its `sequence`-th, stamped now (what a robot's publish
/// does: header, state, control, step, sequence, publish time).
pub fn stamped(id: u32, st: &RobotState, sequence: u64) -> RobotStateSample {
    let mut s = RobotStateSample::new(id, st.estimate.len());
    s.set_state(st);
    s.control = [0.01, -0.02];
    s.step = sequence;
    s.sequence = sequence;
    s.publish_time_ns = monotonic_ns();
    s
}

/// The sample's bytes, field by field in layout order (padding as zero).
pub fn encode(s: &RobotStateSample, buf: &mut [u8; WIRE_BYTES]) {
    let mut w = Writer { buf, at: 0 };
    w.put(&s.magic.to_le_bytes());
    w.put(&s.version.to_le_bytes());
    w.put(&s.flags.to_le_bytes());
    w.put(&s.robot_id.to_le_bytes());
    w.put(&s.basis_len.to_le_bytes());
    w.put(&s.pid.to_le_bytes());
    w.put(&s._pad.to_le_bytes());
    w.put(&s.sequence.to_le_bytes());
    w.put(&s.step.to_le_bytes());
    w.put(&s.publish_time_ns.to_le_bytes());
    for v in s.position.iter().chain(&s.control).chain(&s.estimate) {
        w.put(&v.to_le_bytes());
    }
}

/// The inverse of [`encode`]; `None` if `bytes` is not one whole sample.
pub fn decode(bytes: &[u8]) -> Option<RobotStateSample> {
    if bytes.len() != WIRE_BYTES {
        return None;
    }
    let mut r = Reader { buf: bytes, at: 0 };
    let mut s = RobotStateSample::new(0, 0);
    s.magic = u32::from_le_bytes(r.take());
    s.version = u16::from_le_bytes(r.take());
    s.flags = u16::from_le_bytes(r.take());
    s.robot_id = u32::from_le_bytes(r.take());
    s.basis_len = u32::from_le_bytes(r.take());
    s.pid = u32::from_le_bytes(r.take());
    s._pad = u32::from_le_bytes(r.take());
    s.sequence = u64::from_le_bytes(r.take());
    s.step = u64::from_le_bytes(r.take());
    s.publish_time_ns = u64::from_le_bytes(r.take());
    for v in s.position.iter_mut().chain(s.control.iter_mut()) {
        *v = f64::from_le_bytes(r.take());
    }
    for v in s.estimate.iter_mut().take(MAX_BASIS) {
        *v = f64::from_le_bytes(r.take());
    }
    Some(s)
}

struct Writer<'a> {
    buf: &'a mut [u8; WIRE_BYTES],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) {
        self.buf[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.buf[self.at..self.at + N]);
        self.at += N;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_byte_form_round_trips_and_passes_the_receivers_checks() {
        let s = stamped(3, &state(3), 42);
        let mut buf = [0u8; WIRE_BYTES];
        encode(&s, &mut buf);
        let back = decode(&buf).expect("one whole sample");
        assert_eq!(back, s);
        assert!(back.to_state(3, &region(), BASIS_LEN).is_ok());
        assert!(decode(&buf[1..]).is_none());
    }
}
