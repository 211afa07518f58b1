//! The message between hosts: one batch of robot states, a header and the samples.
//!
//! Every number is little-endian on the wire whatever the host, written and read field by field
//! (no memory is reinterpreted), so the layout is this file and not a compiler's. A state is sent
//! compact: its fixed fields, then only the `basis_len` used entries of the estimate (the rest
//! are zero by the sample's contract), 152 bytes for the paper's 9 functions instead of the
//! 336-byte shared-memory sample.
//!
//! ```text
//! header (32 bytes)
//!   0  u32  magic "CVYB"            4  u16  wire version        6  u8  endianness (1: little)
//!   7  u8   reserved (0)            8  u16  covey_wire LAYOUT_VERSION   10 u16 reserved (0)
//!  12  u32  host id of the sender  16  u64  tick (the sender's batch count, from 0)
//!  24  u32  count of states        28  u32  sender's send time, low 32 bits of CLOCK_MONOTONIC us
//! state (80 + 8 m bytes)
//!   magic u32, version u16, flags u16, robot_id u32, basis_len u32, pid u32, _pad u32,
//!   sequence u64, step u64, publish_time_ns u64, position 2 x f64, control 2 x f64,
//!   estimate m x f64
//! ```

use covey_wire::{RobotStateSample, LAYOUT_VERSION, MAX_BASIS};

/// "CVYB": the first four bytes of every batch.
pub const BATCH_MAGIC: u32 = 0x4259_5643;
/// The version of this layout: change a field and bump it.
pub const WIRE_VERSION: u16 = 1;
/// The endianness byte: the numbers are little-endian.
pub const LITTLE_ENDIAN: u8 = 1;
pub const HEADER_BYTES: usize = 32;
/// A state's bytes before its estimate entries.
pub const STATE_FIXED_BYTES: usize = covey_wire::bytes::STATE_FIXED_BYTES;

/// A batch's header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    pub host: u32,
    pub tick: u64,
    pub count: u32,
    /// The sender's CLOCK_MONOTONIC at send, microseconds, low 32 bits (only meaningful where
    /// the hosts share a clock: emulated hosts; it splits the latency into its legs).
    pub sent_us: u32,
}

/// Why a message is not a batch this bridge can read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("the message is shorter than a batch header")]
    Short,
    #[error("the batch's magic number is wrong")]
    BadMagic,
    #[error("the batch's wire version is unsupported")]
    BadWireVersion,
    #[error("the batch is not little-endian")]
    BadEndianness,
    #[error("the batch carries another sample layout version")]
    BadLayoutVersion,
    #[error("the batch's length does not match its count of states")]
    BadLength,
    #[error("a state in the batch has more estimate entries than the wire allows")]
    BadBasisLength,
}

/// The encoded size of one state with `basis_len` estimate entries.
pub fn state_bytes(basis_len: usize) -> usize {
    STATE_FIXED_BYTES + 8 * basis_len
}

/// Builds batches into one reused buffer (no allocation once it has grown to a batch).
#[derive(Debug, Default)]
pub struct BatchWriter {
    buf: Vec<u8>,
    count: u32,
}

impl BatchWriter {
    /// Starts a batch (the header is written by [`BatchWriter::finish`]).
    pub fn begin(&mut self) {
        self.buf.clear();
        self.buf.resize(HEADER_BYTES, 0);
        self.count = 0;
    }

    pub fn count(&self) -> u32 {
        self.count
    }

    /// Appends one state (its estimate cut to `basis_len`, at most [`MAX_BASIS`]).
    pub fn push(&mut self, s: &RobotStateSample) {
        let m = (s.basis_len as usize).min(MAX_BASIS);
        let cut = RobotStateSample { basis_len: m as u32, _pad: 0, ..*s };
        covey_wire::bytes::put_state(&cut, m, &mut self.buf);
        self.count += 1;
    }

    /// Writes the header and gives the message.
    pub fn finish(&mut self, host: u32, tick: u64, sent_us: u32) -> &[u8] {
        let h = &mut self.buf[..HEADER_BYTES];
        h[0..4].copy_from_slice(&BATCH_MAGIC.to_le_bytes());
        h[4..6].copy_from_slice(&WIRE_VERSION.to_le_bytes());
        h[6] = LITTLE_ENDIAN;
        h[7] = 0;
        h[8..10].copy_from_slice(&LAYOUT_VERSION.to_le_bytes());
        h[10..12].copy_from_slice(&0u16.to_le_bytes());
        h[12..16].copy_from_slice(&host.to_le_bytes());
        h[16..24].copy_from_slice(&tick.to_le_bytes());
        h[24..28].copy_from_slice(&self.count.to_le_bytes());
        h[28..32].copy_from_slice(&sent_us.to_le_bytes());
        &self.buf
    }
}

/// Reads a batch's header and checks that the rest of the message is exactly its states.
///
/// # Errors
/// The first thing that does not hold.
pub fn read_header(msg: &[u8]) -> Result<Header, WireError> {
    if msg.len() < HEADER_BYTES {
        return Err(WireError::Short);
    }
    let mut r = covey_wire::bytes::LeReader::new(msg);
    if r.u32() != BATCH_MAGIC {
        return Err(WireError::BadMagic);
    }
    if r.u16() != WIRE_VERSION {
        return Err(WireError::BadWireVersion);
    }
    let [endianness, _] = r.take::<2>();
    if endianness != LITTLE_ENDIAN {
        return Err(WireError::BadEndianness);
    }
    if r.u16() != LAYOUT_VERSION {
        return Err(WireError::BadLayoutVersion);
    }
    let _reserved = r.u16();
    let host = r.u32();
    let tick = r.u64();
    let count = r.u32();
    let sent_us = r.u32();
    Ok(Header { host, tick, count, sent_us })
}

/// The states of a batch, in order, each decoded into a whole sample (estimate entries past
/// `basis_len` zero). The header must have been read by [`read_header`].
///
/// # Errors
/// A state's basis length is over the wire's maximum, or the states do not fill the message
/// exactly (checked before any state is given out, so a batch is taken whole or not at all).
pub fn states(msg: &[u8], header: &Header, out: &mut Vec<RobotStateSample>) -> Result<(), WireError> {
    let read = read_states(msg, header, out);
    if read.is_err() {
        out.clear();
    }
    read
}

fn read_states(msg: &[u8], header: &Header, out: &mut Vec<RobotStateSample>) -> Result<(), WireError> {
    out.clear();
    let mut at = HEADER_BYTES;
    for _ in 0..header.count {
        if msg.len() < at + STATE_FIXED_BYTES {
            return Err(WireError::BadLength);
        }
        let m = u32::from_le_bytes(msg[at + 12..at + 16].try_into().expect("4 bytes")) as usize;
        if m > MAX_BASIS {
            return Err(WireError::BadBasisLength);
        }
        let end = at + state_bytes(m);
        if msg.len() < end {
            return Err(WireError::BadLength);
        }
        out.push(covey_wire::bytes::take_state(&msg[at..end], m).expect("the length was checked"));
        at = end;
    }
    if at != msg.len() {
        return Err(WireError::BadLength);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(id: u32, m: usize) -> RobotStateSample {
        let mut s = RobotStateSample::new(id, m);
        s.sequence = 7 + u64::from(id);
        s.step = 41;
        s.publish_time_ns = 123_456_789;
        s.position = [0.25, -1.5e-300];
        s.control = [f64::MIN_POSITIVE, -0.0];
        for (i, e) in s.estimate[..m].iter_mut().enumerate() {
            *e = 0.1 * i as f64 + 1e-17;
        }
        s.flags = covey_wire::STATE_FINISHED;
        s
    }

    #[test]
    fn a_batch_round_trips_bit_for_bit_and_is_compact() {
        let mut w = BatchWriter::default();
        w.begin();
        let sent = [sample(3, 9), sample(5, 9), sample(8, 32), sample(9, 0)];
        for s in &sent {
            w.push(s);
        }
        let msg = w.finish(2, 17, 99).to_vec();
        assert_eq!(msg.len(), HEADER_BYTES + 2 * 152 + state_bytes(32) + STATE_FIXED_BYTES);
        assert_eq!(&msg[..4], b"CVYB");
        let h = read_header(&msg).unwrap();
        assert_eq!(h, Header { host: 2, tick: 17, count: 4, sent_us: 99 });
        let mut got = Vec::new();
        states(&msg, &h, &mut got).unwrap();
        assert_eq!(got.len(), 4);
        for (a, b) in got.iter().zip(&sent) {
            assert_eq!(a, b);
            assert_eq!(a.control[1].to_bits(), b.control[1].to_bits(), "-0.0 stays -0.0");
        }
    }

    #[test]
    fn every_bad_header_is_refused_with_its_reason() {
        let mut w = BatchWriter::default();
        w.begin();
        w.push(&sample(1, 9));
        let good = w.finish(0, 0, 0).to_vec();
        type Edit = fn(&mut Vec<u8>);
        let cases: [(Edit, WireError); 5] = [
            (|m| m.truncate(20), WireError::Short),
            (|m| m[0] ^= 1, WireError::BadMagic),
            (|m| m[4] = 9, WireError::BadWireVersion),
            (|m| m[6] = 2, WireError::BadEndianness),
            (|m| m[8] = 0xff, WireError::BadLayoutVersion),
        ];
        for (edit, why) in cases {
            let mut m = good.clone();
            edit(&mut m);
            assert_eq!(read_header(&m), Err(why));
        }
    }

    #[test]
    fn a_batch_whose_states_do_not_fill_it_exactly_is_refused_whole() {
        let mut w = BatchWriter::default();
        w.begin();
        w.push(&sample(1, 9));
        w.push(&sample(2, 9));
        let good = w.finish(0, 0, 0).to_vec();
        let mut out = Vec::new();
        for (msg, why) in [
            (good[..good.len() - 1].to_vec(), WireError::BadLength),
            ([good.clone(), vec![0]].concat(), WireError::BadLength),
        ] {
            let h = read_header(&msg).unwrap();
            assert_eq!(states(&msg, &h, &mut out), Err(why));
            assert!(out.is_empty());
        }
        let mut over = good.clone();
        over[HEADER_BYTES + 12] = 33; // the first state's basis_len
        let h = read_header(&over).unwrap();
        assert_eq!(states(&over, &h, &mut out), Err(WireError::BadBasisLength));
        let mut more = good;
        more[24] = 3; // count 3, two states
        let h = read_header(&more).unwrap();
        assert_eq!(states(&more, &h, &mut out), Err(WireError::BadLength));
    }
}
