//! The samples' byte form: every field in declaration order, little-endian, written and read one
//! field at a time (no memory reinterpreted, no `unsafe`). For a whole sample these are the
//! `#[repr(C)]` bytes it has in shared memory on a little-endian host (the layouts have no
//! padding between fields, checked below; the graph's four bytes of tail padding are zeros):
//! what a recording holds (`covey-repr-c`, docs/RECORDING.md). A state may also be cut after
//! its first `m` estimate entries ([`put_state`], [`take_state`]): the bridge's compact form.

use crate::{GraphSample, RobotStateSample, MAX_BASIS, MAX_GRAPH_ENTRIES, MAX_ROBOTS};
use std::mem::{offset_of, size_of};

/// Bytes of a whole state sample.
pub const STATE_BYTES: usize = size_of::<RobotStateSample>();
/// Bytes of a state before its estimate entries.
pub const STATE_FIXED_BYTES: usize = offset_of!(RobotStateSample, estimate);
/// Bytes of a whole graph sample.
pub const GRAPH_BYTES: usize = size_of::<GraphSample>();

// The field-by-field order below is the layout: each field right after the one before.
const _: () = {
    type S = RobotStateSample;
    assert!(offset_of!(S, version) == 4 && offset_of!(S, flags) == 6 && offset_of!(S, robot_id) == 8);
    assert!(offset_of!(S, basis_len) == 12 && offset_of!(S, pid) == 16 && offset_of!(S, _pad) == 20);
    assert!(offset_of!(S, sequence) == 24 && offset_of!(S, step) == 32);
    assert!(offset_of!(S, publish_time_ns) == 40 && offset_of!(S, position) == 48);
    assert!(offset_of!(S, control) == 64 && offset_of!(S, estimate) == 80);
    assert!(STATE_FIXED_BYTES + 8 * MAX_BASIS == STATE_BYTES);
    type G = GraphSample;
    assert!(offset_of!(G, version) == 4 && offset_of!(G, flags) == 6 && offset_of!(G, robot_count) == 8);
    assert!(offset_of!(G, members) == 12 && offset_of!(G, epoch) == 16 && offset_of!(G, sequence) == 24);
    assert!(offset_of!(G, publish_time_ns) == 32 && offset_of!(G, member) == 40);
    assert!(offset_of!(G, overflow) == 40 + MAX_ROBOTS);
    assert!(offset_of!(G, offsets) == 40 + 2 * MAX_ROBOTS);
    assert!(offset_of!(G, targets) == offset_of!(G, offsets) + 4 * (MAX_ROBOTS + 1));
    assert!(offset_of!(G, targets) + 2 * MAX_GRAPH_ENTRIES + 4 == GRAPH_BYTES);
};

/// Reads little-endian numbers off the front of a byte slice, one after another. A read past
/// the end panics: the caller checks the length first.
pub struct LeReader<'a>(&'a [u8]);

impl<'a> LeReader<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        LeReader(bytes)
    }
    pub fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("N bytes")
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    pub fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

/// The magic and layout version every covey sample starts with (`u32`, `u16`).
pub fn header(bytes: &[u8]) -> Option<(u32, u16)> {
    let mut r = LeReader(bytes.get(..6)?);
    Some((r.u32(), r.u16()))
}

/// Appends `s`'s fixed fields and its first `estimates` estimate entries (at most [`MAX_BASIS`])
/// to `out`: [`STATE_FIXED_BYTES`] + 8 `estimates` bytes. Every field is written as it is.
pub fn put_state(s: &RobotStateSample, estimates: usize, out: &mut Vec<u8>) {
    out.extend_from_slice(&s.magic.to_le_bytes());
    out.extend_from_slice(&s.version.to_le_bytes());
    out.extend_from_slice(&s.flags.to_le_bytes());
    for v in [s.robot_id, s.basis_len, s.pid, s._pad] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [s.sequence, s.step, s.publish_time_ns] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let estimate = &s.estimate[..estimates.min(MAX_BASIS)];
    for v in s.position.iter().chain(&s.control).chain(estimate) {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// The state whose fixed fields and first `estimates` estimate entries are `bytes` (the other
/// entries zero); `None` unless `bytes` is exactly that long and `estimates` at most [`MAX_BASIS`].
pub fn take_state(bytes: &[u8], estimates: usize) -> Option<RobotStateSample> {
    if estimates > MAX_BASIS || bytes.len() != STATE_FIXED_BYTES + 8 * estimates {
        return None;
    }
    let mut r = LeReader(bytes);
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
    s.position = [r.f64(), r.f64()];
    s.control = [r.f64(), r.f64()];
    s.estimate = [0.0; MAX_BASIS];
    for e in &mut s.estimate[..estimates] {
        *e = r.f64();
    }
    Some(s)
}

/// `out` (cleared first) becomes the bytes of the whole sample `s`.
pub fn write_state(s: &RobotStateSample, out: &mut Vec<u8>) {
    out.clear();
    put_state(s, MAX_BASIS, out);
}

/// The bytes of the whole sample `s`.
pub fn state_bytes(s: &RobotStateSample) -> Vec<u8> {
    let mut out = Vec::with_capacity(STATE_BYTES);
    put_state(s, MAX_BASIS, &mut out);
    out
}

/// The whole state sample in `bytes`, or `None` if they are not one's size.
pub fn state_from(bytes: &[u8]) -> Option<RobotStateSample> {
    take_state(bytes, MAX_BASIS)
}

/// `out` (cleared first) becomes the bytes of `g` (the tail padding zero).
pub fn write_graph(g: &GraphSample, out: &mut Vec<u8>) {
    out.clear();
    out.reserve(GRAPH_BYTES);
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
    out.resize(GRAPH_BYTES, 0);
}

/// The bytes of `g` (the tail padding zero).
pub fn graph_bytes(g: &GraphSample) -> Vec<u8> {
    let mut out = Vec::new();
    write_graph(g, &mut out);
    out
}

/// The graph sample in `bytes`, or `None` if they are not one's size.
pub fn graph_from(bytes: &[u8]) -> Option<Box<GraphSample>> {
    if bytes.len() != GRAPH_BYTES {
        return None;
    }
    let mut r = LeReader(bytes);
    let mut g = Box::new(GraphSample::empty(0));
    g.magic = r.u32();
    g.version = r.u16();
    g.flags = r.u16();
    g.robot_count = r.u32();
    g.members = r.u32();
    g.epoch = r.u64();
    g.sequence = r.u64();
    g.publish_time_ns = r.u64();
    g.member.copy_from_slice(&r.0[..MAX_ROBOTS]);
    g.overflow.copy_from_slice(&r.0[MAX_ROBOTS..2 * MAX_ROBOTS]);
    r.0 = &r.0[2 * MAX_ROBOTS..];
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

    fn state() -> RobotStateSample {
        let mut s = RobotStateSample::new(7, 3);
        s.sequence = u64::MAX - 1;
        s.step = 42;
        s.flags = 3;
        s.pid = 4321;
        s.publish_time_ns = 0x0102_0304_0506_0708;
        s.position = [0.25, -0.0];
        s.control = [f64::MIN_POSITIVE, 1e300];
        s.estimate[..3].copy_from_slice(&[0.1, 5e-324, 17.0]);
        s
    }

    #[test]
    fn a_state_goes_to_bytes_and_back_bit_for_bit_at_the_layout_offsets() {
        let s = state();
        let b = state_bytes(&s);
        assert_eq!(b.len(), STATE_BYTES);
        assert_eq!(&b[..4], &crate::MAGIC.to_le_bytes());
        let at = offset_of!(RobotStateSample, position);
        assert_eq!(b[at..at + 8], 0.25f64.to_le_bytes());
        let at = offset_of!(RobotStateSample, estimate) + 2 * 8;
        assert_eq!(b[at..at + 8], 17.0f64.to_le_bytes());
        let at = offset_of!(RobotStateSample, sequence);
        assert_eq!(b[at..at + 8], (u64::MAX - 1).to_le_bytes());
        let back = state_from(&b).unwrap();
        assert_eq!(back, s);
        assert!(back.position[1].is_sign_negative());
        assert_eq!(state_bytes(&back), b);
        let mut again = vec![9u8; 3];
        write_state(&back, &mut again);
        assert_eq!(again, b, "write_state clears first");
        assert_eq!(header(&b), Some((crate::MAGIC, crate::LAYOUT_VERSION)));
        assert_eq!(header(&b[..5]), None);
        assert!(state_from(&b[1..]).is_none(), "a short sample is not a state");
    }

    #[test]
    fn a_cut_state_keeps_its_first_entries_and_zeroes_the_rest() {
        let mut s = state();
        s.estimate[5] = 2.5; // past the cut
        let mut b = Vec::new();
        put_state(&s, 3, &mut b);
        assert_eq!(b.len(), STATE_FIXED_BYTES + 24);
        assert_eq!(b[..], state_bytes(&s)[..b.len()], "the whole form's prefix");
        let back = take_state(&b, 3).unwrap();
        assert_eq!(back.estimate[..3], s.estimate[..3]);
        assert_eq!(back.estimate[5], 0.0);
        assert_eq!((back.sequence, back.pid, back.control), (s.sequence, s.pid, s.control));
        assert!(take_state(&b, 2).is_none(), "the length must match the entries");
        assert!(take_state(&b, MAX_BASIS + 1).is_none());
        put_state(&s, MAX_BASIS + 5, &mut b);
        assert_eq!(b.len(), STATE_FIXED_BYTES + 24 + STATE_BYTES, "appended, at most MAX_BASIS entries");
    }

    #[test]
    fn a_graph_goes_to_bytes_and_back_at_the_layout_offsets() {
        let mut g = Box::new(GraphSample::empty(4));
        let lists: Vec<Option<Vec<u32>>> = vec![Some(vec![1, 3]), Some(vec![0]), None, Some(vec![0])];
        g.set_lists(lists.iter().map(|l| l.as_deref()));
        g.epoch = 9;
        g.sequence = 10;
        g.publish_time_ns = 77;
        let b = graph_bytes(&g);
        assert_eq!(b.len(), GRAPH_BYTES);
        let at = offset_of!(GraphSample, targets);
        assert_eq!(b[at..at + 6], [1, 0, 3, 0, 0, 0]);
        assert_eq!(b[GRAPH_BYTES - 4..], [0, 0, 0, 0], "the tail padding");
        let back = graph_from(&b).unwrap();
        assert_eq!(graph_bytes(&back), b);
        assert_eq!((back.epoch, back.sequence, back.members, back.publish_time_ns), (9, 10, 3, 77));
        assert_eq!(back.neighbours_of(0), &[1, 3]);
        assert_eq!(back.member[..4], g.member[..4]);
        assert!(graph_from(&b[..100]).is_none());
    }
}
