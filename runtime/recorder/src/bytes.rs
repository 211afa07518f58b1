//! A sample's `#[repr(C)]` bytes, written field by field in little-endian order (safe code, and
//! the same bytes as the sample in shared memory on a little-endian host: the layouts have no
//! implicit padding but the graph's four trailing bytes, written as zeros), and read back.

use covey_wire::{GraphSample, RobotStateSample};
use std::mem::size_of;

/// Appends the bytes of `s` to `out` (cleared first).
pub fn encode_state(s: &RobotStateSample, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&s.magic.to_le_bytes());
    out.extend_from_slice(&s.version.to_le_bytes());
    out.extend_from_slice(&s.flags.to_le_bytes());
    for v in [s.robot_id, s.basis_len, s.pid, s._pad] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [s.sequence, s.step, s.publish_time_ns] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in s.position.iter().chain(&s.control).chain(&s.estimate) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    debug_assert_eq!(out.len(), size_of::<RobotStateSample>());
}

/// Appends the bytes of `g` to `out` (cleared first).
pub fn encode_graph(g: &GraphSample, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&g.magic.to_le_bytes());
    out.extend_from_slice(&g.version.to_le_bytes());
    out.extend_from_slice(&g.flags.to_le_bytes());
    out.extend_from_slice(&g.robot_count.to_le_bytes());
    out.extend_from_slice(&g.members.to_le_bytes());
    for v in [g.epoch, g.sequence, g.publish_time_ns] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&g.member);
    out.extend_from_slice(&g.overflow);
    for v in &g.offsets {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in &g.targets {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.resize(size_of::<GraphSample>(), 0);
}

/// Reads little-endian numbers off a byte slice.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("N bytes")
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

/// The state sample whose bytes these are (`None` for the wrong length).
pub fn decode_state(bytes: &[u8]) -> Option<RobotStateSample> {
    if bytes.len() != size_of::<RobotStateSample>() {
        return None;
    }
    let mut r = Reader(bytes);
    let mut s = RobotStateSample::new(0, 0);
    s.magic = r.u32();
    s.version = r.u16();
    s.flags = r.u16();
    s.robot_id = r.u32();
    s.basis_len = r.u32();
    s.pid = r.u32();
    s._pad = r.u32();
    s.sequence = r.u64();
    s.step = r.u64();
    s.publish_time_ns = r.u64();
    for v in s.position.iter_mut().chain(&mut s.control).chain(&mut s.estimate) {
        *v = r.f64();
    }
    Some(s)
}

/// The graph sample whose bytes these are (`None` for the wrong length).
pub fn decode_graph(bytes: &[u8]) -> Option<Box<GraphSample>> {
    if bytes.len() != size_of::<GraphSample>() {
        return None;
    }
    let mut r = Reader(bytes);
    let mut g = Box::new(GraphSample::empty(0));
    g.magic = r.u32();
    g.version = r.u16();
    g.flags = r.u16();
    g.robot_count = r.u32();
    g.members = r.u32();
    g.epoch = r.u64();
    g.sequence = r.u64();
    g.publish_time_ns = r.u64();
    for v in g.member.iter_mut().chain(g.overflow.iter_mut()) {
        *v = r.take::<1>()[0];
    }
    for v in &mut g.offsets {
        *v = r.u32();
    }
    for v in &mut g.targets {
        *v = r.u16();
    }
    Some(g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::offset_of;

    #[test]
    fn state_bytes_round_trip_at_the_layout_offsets() {
        let mut s = RobotStateSample::new(7, 9);
        s.sequence = 11;
        s.step = 10;
        s.publish_time_ns = 123_456;
        s.position = [0.25, 0.75];
        s.control = [-1.5, 2.0];
        s.estimate[8] = 3.5;
        let mut out = Vec::new();
        encode_state(&s, &mut out);
        assert_eq!(out.len(), size_of::<RobotStateSample>());
        let at = offset_of!(RobotStateSample, position);
        assert_eq!(out[at..at + 8], 0.25f64.to_le_bytes());
        let at = offset_of!(RobotStateSample, estimate) + 8 * 8;
        assert_eq!(out[at..at + 8], 3.5f64.to_le_bytes());
        assert_eq!(decode_state(&out), Some(s));
        assert_eq!(decode_state(&out[1..]), None);
    }

    #[test]
    fn graph_bytes_round_trip_at_the_layout_offsets() {
        let mut g = GraphSample::empty(3);
        g.set_lists([Some(&[1u32, 2][..]), Some(&[0][..]), Some(&[0][..])].into_iter());
        g.epoch = 5;
        let mut out = Vec::new();
        encode_graph(&g, &mut out);
        assert_eq!(out.len(), size_of::<GraphSample>());
        let at = offset_of!(GraphSample, targets);
        assert_eq!(out[at..at + 4], [1, 0, 2, 0]);
        let back = decode_graph(&out).unwrap();
        assert_eq!((back.epoch, back.members), (5, 3));
        assert_eq!(back.neighbours_of(0), &[1, 2]);
        assert!(decode_graph(&out[..100]).is_none());
    }
}
