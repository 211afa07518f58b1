//! The text of covey's CSV files, as serde types for the `csv` crate: numbers as Rust's `{}`
//! writes them, and the line of a robot's record (`robot-<id>.csv`: `step,x,y,a0,...`), which the
//! robot writes and reads back after a restart and the orchestrator's gather merges.
//!
//! csv's own float format (ryu's: `1.0`, `1e-7`, `1e21`) is not `{}`'s (`1`, `0.0000001`,
//! `1000000000000000000000`). [`Num`] keeps `{}`, so the files keep their bytes: a lockstep run's
//! trajectory.csv is byte-identical to the simulator's, and to earlier runs'. Both texts are the
//! shortest that read back to the same bits.

use serde::de::{self, Deserializer, Visitor};
use serde::ser::{SerializeSeq, Serializer};
use serde::{Deserialize, Serialize};
use std::fmt::{self, Write as _};

/// An `f64` in a CSV field, written as `{}` writes it (never an exponent) and read back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Num(pub f64);

/// Room for the longest `{}` text of an f64: 309 digits of `f64::MAX`, or `-0.` and 324
/// decimals of the smallest subnormal.
const NUM_TEXT: usize = 330;

/// A stack buffer for one number, so writing a field allocates nothing.
struct NumText {
    buf: [u8; NUM_TEXT],
    len: usize,
}

impl fmt::Write for NumText {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let end = self.len + s.len();
        self.buf.get_mut(self.len..end).ok_or(fmt::Error)?.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

impl Serialize for Num {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut text = NumText { buf: [0; NUM_TEXT], len: 0 };
        match write!(text, "{}", self.0).ok().and_then(|()| std::str::from_utf8(&text.buf[..text.len]).ok()) {
            Some(t) => s.serialize_str(t),
            None => s.collect_str(&self.0),
        }
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Text;
        impl Visitor<'_> for Text {
            type Value = Num;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Num, E> {
                v.parse().map(Num).map_err(|_| E::invalid_value(de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_str(Text)
    }
}

/// Numbers written one field each, as [`Num`] writes them (the `a0,...` columns).
#[derive(Clone, Copy, Debug)]
pub struct Nums<'a>(pub &'a [f64]);

impl Serialize for Nums<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for v in self.0 {
            seq.serialize_element(&Num(*v))?;
        }
        seq.end()
    }
}

/// The header of a file whose columns are `fixed` and then `a0` .. `a{m-1}`.
pub fn header_with_estimate(fixed: &[&str], m: usize) -> Vec<String> {
    fixed.iter().map(|c| c.to_string()).chain((0..m).map(|j| format!("a{j}"))).collect()
}

/// The fixed columns of a robot's record, before the estimate.
pub const RECORD_COLUMNS: [&str; 3] = ["step", "x", "y"];

/// One line of a robot's record as it is written: the state after `step`.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RecordLine<'a> {
    pub step: u64,
    pub x: Num,
    pub y: Num,
    pub a: Nums<'a>,
}

/// One line of a robot's record as it is read, by position (the estimate takes the rest of the
/// line; the reader checks its length).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct RecordRow {
    pub step: u64,
    pub x: f64,
    pub y: f64,
    pub a: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values whose `{}` and ryu texts differ, and the extremes.
    const AWKWARD: [f64; 12] = [
        0.1,
        1.0,
        -0.0,
        1e-7,
        1e21,
        0.30000000000000004,
        f64::MAX,
        f64::MIN_POSITIVE,
        5e-324,
        -2.2250738585072014e-308,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];

    #[test]
    fn a_num_is_written_as_display_writes_it_and_reads_back_to_the_same_bits() {
        for v in AWKWARD {
            let json = serde_json::to_string(&Num(v)).unwrap();
            assert_eq!(json, format!("\"{v}\""), "{v:e}");
            let back: Num = serde_json::from_str(&json).unwrap();
            assert_eq!(back.0.to_bits(), v.to_bits(), "{v:e}");
        }
        let nan: Num = serde_json::from_str(&serde_json::to_string(&Num(f64::NAN)).unwrap()).unwrap();
        assert!(nan.0.is_nan());
        assert!(serde_json::from_str::<Num>("\"0.1x\"").is_err(), "not a number");
    }

    #[test]
    fn the_header_names_the_estimate_columns() {
        assert_eq!(header_with_estimate(&RECORD_COLUMNS, 2), ["step", "x", "y", "a0", "a1"]);
        assert_eq!(header_with_estimate(&["t"], 0), ["t"]);
    }

    #[test]
    fn a_record_line_is_its_fields_in_order() {
        let line = RecordLine { step: 7, x: Num(0.5), y: Num(1.0), a: Nums(&[0.1, 1e-7]) };
        assert_eq!(
            serde_json::to_value(line).unwrap(),
            serde_json::json!({"step": 7, "x": "0.5", "y": "1", "a": ["0.1", "0.0000001"]})
        );
    }
}
