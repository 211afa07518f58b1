//! covey_wire's samples to and from the bytes a recording holds (`covey-repr-c`: the `#[repr(C)]`
//! layout, little-endian), field by field at their `offset_of!` offsets: no `unsafe`, and a
//! sample decoded and written again has the recorded bytes (the layouts have no padding between
//! fields; the graph's 4 bytes of tail padding are written as zeros).

use covey_wire::{GraphSample, RobotStateSample, MAX_BASIS, MAX_GRAPH_ENTRIES, MAX_ROBOTS};
use std::mem::{offset_of, size_of};

/// Bytes of a recorded state sample.
pub const STATE_BYTES: usize = size_of::<RobotStateSample>();
/// Bytes of a recorded graph sample.
pub const GRAPH_BYTES: usize = size_of::<GraphSample>();

/// Reads little-endian fields out of a sample's bytes.
struct Fields<'a>(&'a [u8]);

impl Fields<'_> {
    fn take<const N: usize>(&self, at: usize) -> [u8; N] {
        self.0[at..at + N].try_into().expect("the caller checked the length")
    }
    fn u16(&self, at: usize) -> u16 {
        u16::from_le_bytes(self.take(at))
    }
    fn u32(&self, at: usize) -> u32 {
        u32::from_le_bytes(self.take(at))
    }
    fn u64(&self, at: usize) -> u64 {
        u64::from_le_bytes(self.take(at))
    }
    fn f64(&self, at: usize) -> f64 {
        f64::from_le_bytes(self.take(at))
    }
    fn f64s<const N: usize>(&self, at: usize) -> [f64; N] {
        std::array::from_fn(|i| self.f64(at + 8 * i))
    }
}

/// The magic and layout version every covey sample starts with (`u32`, `u16`).
pub fn header(bytes: &[u8]) -> Option<(u32, u16)> {
    (bytes.len() >= 6).then(|| (Fields(bytes).u32(0), Fields(bytes).u16(4)))
}

/// The state sample in `bytes`, or `None` if they are not one's size.
pub fn state_from(bytes: &[u8]) -> Option<RobotStateSample> {
    if bytes.len() != STATE_BYTES {
        return None;
    }
    let f = Fields(bytes);
    macro_rules! at {
        ($field:ident) => {
            offset_of!(RobotStateSample, $field)
        };
    }
    Some(RobotStateSample {
        magic: f.u32(at!(magic)),
        version: f.u16(at!(version)),
        flags: f.u16(at!(flags)),
        robot_id: f.u32(at!(robot_id)),
        basis_len: f.u32(at!(basis_len)),
        pid: f.u32(at!(pid)),
        _pad: f.u32(at!(_pad)),
        sequence: f.u64(at!(sequence)),
        step: f.u64(at!(step)),
        publish_time_ns: f.u64(at!(publish_time_ns)),
        position: f.f64s::<2>(at!(position)),
        control: f.f64s::<2>(at!(control)),
        estimate: f.f64s::<MAX_BASIS>(at!(estimate)),
    })
}

/// The bytes of `s` as a recording holds them.
pub fn state_bytes(s: &RobotStateSample) -> Vec<u8> {
    let mut b = vec![0u8; STATE_BYTES];
    let mut put = |at: usize, v: &[u8]| b[at..at + v.len()].copy_from_slice(v);
    macro_rules! at {
        ($field:ident) => {
            offset_of!(RobotStateSample, $field)
        };
    }
    put(at!(magic), &s.magic.to_le_bytes());
    put(at!(version), &s.version.to_le_bytes());
    put(at!(flags), &s.flags.to_le_bytes());
    put(at!(robot_id), &s.robot_id.to_le_bytes());
    put(at!(basis_len), &s.basis_len.to_le_bytes());
    put(at!(pid), &s.pid.to_le_bytes());
    put(at!(_pad), &s._pad.to_le_bytes());
    put(at!(sequence), &s.sequence.to_le_bytes());
    put(at!(step), &s.step.to_le_bytes());
    put(at!(publish_time_ns), &s.publish_time_ns.to_le_bytes());
    for (i, v) in s.position.iter().chain(&s.control).enumerate() {
        put(at!(position) + 8 * i, &v.to_le_bytes());
    }
    for (i, v) in s.estimate.iter().enumerate() {
        put(at!(estimate) + 8 * i, &v.to_le_bytes());
    }
    b
}

/// The graph sample in `bytes`, or `None` if they are not one's size.
pub fn graph_from(bytes: &[u8]) -> Option<Box<GraphSample>> {
    if bytes.len() != GRAPH_BYTES {
        return None;
    }
    let f = Fields(bytes);
    macro_rules! at {
        ($field:ident) => {
            offset_of!(GraphSample, $field)
        };
    }
    let mut g = Box::new(GraphSample::empty(0));
    g.magic = f.u32(at!(magic));
    g.version = f.u16(at!(version));
    g.flags = f.u16(at!(flags));
    g.robot_count = f.u32(at!(robot_count));
    g.members = f.u32(at!(members));
    g.epoch = f.u64(at!(epoch));
    g.sequence = f.u64(at!(sequence));
    g.publish_time_ns = f.u64(at!(publish_time_ns));
    g.member.copy_from_slice(&bytes[at!(member)..at!(member) + MAX_ROBOTS]);
    g.overflow.copy_from_slice(&bytes[at!(overflow)..at!(overflow) + MAX_ROBOTS]);
    for (i, o) in g.offsets.iter_mut().enumerate() {
        *o = f.u32(at!(offsets) + 4 * i);
    }
    for (i, t) in g.targets.iter_mut().enumerate() {
        *t = f.u16(at!(targets) + 2 * i);
    }
    Some(g)
}

/// The bytes of `g` as a recording holds them (the tail padding zero).
pub fn graph_bytes(g: &GraphSample) -> Vec<u8> {
    let mut b = vec![0u8; GRAPH_BYTES];
    let mut put = |at: usize, v: &[u8]| b[at..at + v.len()].copy_from_slice(v);
    macro_rules! at {
        ($field:ident) => {
            offset_of!(GraphSample, $field)
        };
    }
    put(at!(magic), &g.magic.to_le_bytes());
    put(at!(version), &g.version.to_le_bytes());
    put(at!(flags), &g.flags.to_le_bytes());
    put(at!(robot_count), &g.robot_count.to_le_bytes());
    put(at!(members), &g.members.to_le_bytes());
    put(at!(epoch), &g.epoch.to_le_bytes());
    put(at!(sequence), &g.sequence.to_le_bytes());
    put(at!(publish_time_ns), &g.publish_time_ns.to_le_bytes());
    put(at!(member), &g.member);
    put(at!(overflow), &g.overflow);
    for (i, o) in g.offsets.iter().enumerate() {
        put(at!(offsets) + 4 * i, &o.to_le_bytes());
    }
    for (i, t) in g.targets.iter().enumerate() {
        put(at!(targets) + 2 * i, &t.to_le_bytes());
    }
    b
}

// The layouts these functions assume: every field accounted for, nothing in between.
const _: () = assert!(offset_of!(RobotStateSample, estimate) + 8 * MAX_BASIS == STATE_BYTES);
const _: () = assert!(offset_of!(GraphSample, targets) + 2 * MAX_GRAPH_ENTRIES + 4 == GRAPH_BYTES);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_goes_to_bytes_and_back_bit_for_bit() {
        let mut s = RobotStateSample::new(7, 3);
        s.sequence = u64::MAX - 1;
        s.step = 42;
        s.flags = 3;
        s.publish_time_ns = 0x0102_0304_0506_0708;
        s.position = [0.25, -0.0];
        s.control = [f64::MIN_POSITIVE, 1e300];
        s.estimate[..3].copy_from_slice(&[0.1, 5e-324, 17.0]);
        let b = state_bytes(&s);
        assert_eq!(&b[..4], &covey_wire::MAGIC.to_le_bytes());
        let back = state_from(&b).unwrap();
        assert_eq!(back, s);
        assert!(back.position[1].is_sign_negative());
        assert_eq!(state_bytes(&back), b);
        assert_eq!(header(&b), Some((covey_wire::MAGIC, covey_wire::LAYOUT_VERSION)));
        assert!(state_from(&b[1..]).is_none(), "a short sample is not a state");
    }

    #[test]
    fn a_graph_goes_to_bytes_and_back() {
        let mut g = Box::new(GraphSample::empty(4));
        let lists: Vec<Option<Vec<u32>>> = vec![Some(vec![1, 3]), Some(vec![0]), None, Some(vec![0])];
        g.set_lists(lists.iter().map(|l| l.as_deref()));
        g.epoch = 9;
        g.sequence = 10;
        let b = graph_bytes(&g);
        let back = graph_from(&b).unwrap();
        assert_eq!(graph_bytes(&back), b);
        assert_eq!((back.epoch, back.sequence, back.members), (9, 10, 3));
        assert_eq!(back.neighbours_of(0), &[1, 3]);
        assert!(graph_from(&b[..100]).is_none());
    }
}
