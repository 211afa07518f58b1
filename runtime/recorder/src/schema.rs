//! The `covey-repr-c` schemas: the text a recording carries for each sample type, naming the
//! layout version, the size, the byte order and every field at its offset, so that a reader can
//! check the bytes it holds are the layout it knows (docs/RECORDING.md).

use covey_wire::{GraphSample, RobotStateSample, LAYOUT_VERSION, MAX_BASIS, MAX_GRAPH_ENTRIES, MAX_ROBOTS};
use std::fmt::Write as _;
use std::mem::{offset_of, size_of};

/// The schema and message encoding of the recorded samples: their `#[repr(C)]` bytes.
pub const REPR_C: &str = "covey-repr-c";

/// One field of a sample: its name, its type as the schema text writes it, its offset.
type Field = (&'static str, String, usize);

fn scalar(name: &'static str, ty: &str, offset: usize) -> Field {
    (name, ty.to_string(), offset)
}

fn array(name: &'static str, ty: &str, n: usize, offset: usize) -> Field {
    (name, format!("{ty}[{n}]"), offset)
}

fn text(type_name: &str, size: usize, fields: &[Field]) -> String {
    let mut s = format!(
        "{REPR_C} 1\ntype {type_name}\nlayout_version {LAYOUT_VERSION}\nsize {size}\nendianness little-endian\n"
    );
    for (name, ty, offset) in fields {
        let _ = writeln!(s, "field {name} {ty} {offset}");
    }
    s
}

/// The schema text of [`RobotStateSample`].
pub fn robot_state_schema() -> String {
    type S = RobotStateSample;
    text(
        "covey::RobotStateSample",
        size_of::<S>(),
        &[
            scalar("magic", "u32", offset_of!(S, magic)),
            scalar("version", "u16", offset_of!(S, version)),
            scalar("flags", "u16", offset_of!(S, flags)),
            scalar("robot_id", "u32", offset_of!(S, robot_id)),
            scalar("basis_len", "u32", offset_of!(S, basis_len)),
            scalar("pid", "u32", offset_of!(S, pid)),
            scalar("_pad", "u32", offset_of!(S, _pad)),
            scalar("sequence", "u64", offset_of!(S, sequence)),
            scalar("step", "u64", offset_of!(S, step)),
            scalar("publish_time_ns", "u64", offset_of!(S, publish_time_ns)),
            array("position", "f64", 2, offset_of!(S, position)),
            array("control", "f64", 2, offset_of!(S, control)),
            array("estimate", "f64", MAX_BASIS, offset_of!(S, estimate)),
        ],
    )
}

/// The schema text of [`GraphSample`].
pub fn graph_schema() -> String {
    type G = GraphSample;
    text(
        "covey::GraphSample",
        size_of::<G>(),
        &[
            scalar("magic", "u32", offset_of!(G, magic)),
            scalar("version", "u16", offset_of!(G, version)),
            scalar("flags", "u16", offset_of!(G, flags)),
            scalar("robot_count", "u32", offset_of!(G, robot_count)),
            scalar("members", "u32", offset_of!(G, members)),
            scalar("epoch", "u64", offset_of!(G, epoch)),
            scalar("sequence", "u64", offset_of!(G, sequence)),
            scalar("publish_time_ns", "u64", offset_of!(G, publish_time_ns)),
            array("member", "u8", MAX_ROBOTS, offset_of!(G, member)),
            array("overflow", "u8", MAX_ROBOTS, offset_of!(G, overflow)),
            array("offsets", "u32", MAX_ROBOTS + 1, offset_of!(G, offsets)),
            array("targets", "u16", MAX_GRAPH_ENTRIES, offset_of!(G, targets)),
        ],
    )
}

/// Where a recorded sample's `sequence` and `publish_time_ns` sit (the MCAP message header
/// carries them), by the schema name of its channel.
pub fn header_offsets(schema_name: &str) -> Option<(usize, usize)> {
    match schema_name {
        "covey::RobotStateSample" => {
            Some((offset_of!(RobotStateSample, sequence), offset_of!(RobotStateSample, publish_time_ns)))
        }
        "covey::GraphSample" => {
            Some((offset_of!(GraphSample, sequence), offset_of!(GraphSample, publish_time_ns)))
        }
        _ => None,
    }
}

/// A little-endian u64 at `offset` of `bytes` (0 if the bytes are too short).
pub fn u64_at(bytes: &[u8], offset: usize) -> u64 {
    bytes.get(offset..offset + 8).map_or(0, |b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_text_names_version_size_order_and_fields() {
        let s = robot_state_schema();
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines[0], "covey-repr-c 1");
        assert_eq!(lines[1], "type covey::RobotStateSample");
        assert_eq!(lines[2], format!("layout_version {LAYOUT_VERSION}"));
        assert_eq!(lines[3], format!("size {}", size_of::<RobotStateSample>()));
        assert_eq!(lines[4], "endianness little-endian");
        assert_eq!(lines[5], "field magic u32 0");
        assert_eq!(*lines.last().unwrap(), format!("field estimate f64[{MAX_BASIS}] 80"));
        let g = graph_schema();
        assert!(g.contains(&format!("size {}", size_of::<GraphSample>())));
        assert!(g.contains(&format!("field targets u16[{MAX_GRAPH_ENTRIES}]")));
    }

    #[test]
    fn header_fields_are_read_from_the_sample_bytes() {
        let mut s = RobotStateSample::new(3, 9);
        s.sequence = 0x0102_0304_0506_0708;
        s.publish_time_ns = 42;
        let bytes = &covey_wire::bytes::state_bytes(&s)[..];
        let (seq, publish) = header_offsets("covey::RobotStateSample").unwrap();
        assert_eq!(u64_at(bytes, seq), s.sequence);
        assert_eq!(u64_at(bytes, publish), 42);
        assert_eq!(u64_at(&bytes[..10], seq), 0);
        assert!(header_offsets("foxglove.Log").is_none());
    }
}
