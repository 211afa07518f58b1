//! Heartbeats: each long-running process rewrites one fixed-size line in `<process>.beat` in the
//! run folder about once a second, so the supervisor can tell a live process from a hung one and
//! follow the accounts of a run over time without asking the process anything.
//!
//! The line is `beat1` and `key=value` words up to `end`, so a reader skips the keys it does not
//! know and leaves the ones a writer did not send at 0: keys are added without a new version.
//!
//! Writing a beat allocates nothing (the line is formatted into a stack buffer and written in
//! place with `pwrite`), so a robot can beat from inside its control loop.

use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Bytes of one beat on disk (the line is padded with spaces to this size): room for every field
/// at its largest value (tested), so no beat is ever cut short of its `end`.
pub const HEARTBEAT_BYTES: usize = 768;
const VERSION: &str = "beat1";

/// What a process reports in a beat. Counters are totals since the process started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Heartbeat {
    /// CLOCK_MONOTONIC at the time of writing, ns.
    pub time_ns: u64,
    pub pid: u32,
    /// Robots: control steps; discovery: graphs published; oracle: requests answered.
    pub steps: u64,
    /// The tick the loop is at (robots; otherwise equals `steps`).
    pub tick: u64,
    pub deadline_misses: u64,
    /// Deadline overruns in a row right now (the watchdog's input).
    pub overrun_streak: u64,
    /// 1 once the watchdog flagged this process (the streak reached its limit).
    pub flagged: u64,
    pub ticks_skipped: u64,
    pub samples_sent: u64,
    pub samples_received: u64,
    /// Gaps in neighbours' sequence numbers.
    pub samples_missed: u64,
    pub samples_rejected: u64,
    pub measurements_missing: u64,
    /// Robots: neighbours in the current graph; discovery: robots in the graph.
    pub neighbours: u64,
    /// Discovery: edges of the current graph.
    pub edges: u64,
    /// Neighbour subscriptions currently open.
    pub subscriptions: u64,
    /// Which start of the process this is (0 the first; the supervisor counts restarts up).
    pub incarnation: u64,
    /// Robots (realtime): wake-up lateness, 99th percentile since the process started, ns.
    pub lateness_p99_ns: u64,
    /// Robots (realtime): the age of the neighbours' data a tick took, median, ns.
    pub data_age_p50_ns: u64,
    /// Robots: the position last published, in millionths of the scenario's unit of length
    /// (integers keep the line's grammar; a micro-unit is far below what a map can show).
    pub x_micro: i64,
    pub y_micro: i64,
}

macro_rules! beat_fields {
    ($m:ident) => {
        $m!(
            time_ns,
            pid,
            steps,
            tick,
            deadline_misses,
            overrun_streak,
            flagged,
            ticks_skipped,
            samples_sent,
            samples_received,
            samples_missed,
            samples_rejected,
            measurements_missing,
            neighbours,
            edges,
            subscriptions,
            incarnation,
            lateness_p99_ns,
            data_age_p50_ns,
            x_micro,
            y_micro
        )
    };
}

impl Heartbeat {
    /// Formats the beat into `buf` (no allocation); returns the bytes used, always
    /// `HEARTBEAT_BYTES`.
    pub fn encode(&self, buf: &mut [u8; HEARTBEAT_BYTES]) -> usize {
        buf.fill(b' ');
        let mut cursor = std::io::Cursor::new(&mut buf[..]);
        macro_rules! put {
            ($($f:ident),*) => {{
                let _ = write!(cursor, "{VERSION}");
                $( let _ = write!(cursor, " {}={}", stringify!($f), self.$f); )*
                let _ = write!(cursor, " end");
            }};
        }
        beat_fields!(put);
        buf[HEARTBEAT_BYTES - 1] = b'\n';
        HEARTBEAT_BYTES
    }

    /// Reads a beat back; `None` for a torn, truncated or foreign line.
    pub fn parse(text: &str) -> Option<Heartbeat> {
        let mut words = text.split_whitespace();
        if words.next()? != VERSION {
            return None;
        }
        let mut beat = Heartbeat::default();
        let mut complete = false;
        for word in words {
            if word == "end" {
                complete = true;
                break;
            }
            let (key, value) = word.split_once('=')?;
            // Wide enough for every field's type; each field takes only what fits it.
            let value: i128 = value.parse().ok()?;
            macro_rules! set {
                ($($f:ident),*) => {
                    match key {
                        $( stringify!($f) => beat.$f = value.try_into().ok()?, )*
                        _ => {} // a field from a newer writer
                    }
                };
            }
            beat_fields!(set);
        }
        complete.then_some(beat)
    }

    /// A position in the scenario's unit as the beat carries it (see [`Heartbeat::x_micro`]).
    pub fn micro(v: f64) -> i64 {
        if v.is_finite() {
            (v * 1e6).round() as i64
        } else {
            0
        }
    }

    /// The position carried, in the scenario's unit.
    pub fn position(&self) -> (f64, f64) {
        (self.x_micro as f64 * 1e-6, self.y_micro as f64 * 1e-6)
    }

    /// The newest beat in `path`, if it exists and reads whole.
    pub fn read(path: &Path) -> Option<Heartbeat> {
        Heartbeat::parse(&std::fs::read_to_string(path).ok()?)
    }
}

/// The beat file of `process` in the run folder `dir`.
pub fn beat_path(dir: &Path, process: &str) -> PathBuf {
    dir.join(format!("{process}.beat"))
}

/// Writes beats in place into one file, opened once.
#[derive(Debug)]
pub struct HeartbeatWriter {
    file: std::fs::File,
    buf: [u8; HEARTBEAT_BYTES],
}

impl HeartbeatWriter {
    /// # Errors
    /// The file cannot be created.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(HeartbeatWriter { file: std::fs::File::create(path)?, buf: [b' '; HEARTBEAT_BYTES] })
    }

    /// Overwrites the file with `beat` (one `pwrite`, no allocation).
    ///
    /// # Errors
    /// The write fails.
    pub fn write(&mut self, beat: &Heartbeat) -> std::io::Result<()> {
        let n = beat.encode(&mut self.buf);
        self.file.write_all_at(&self.buf[..n], 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_beat_reads_back_as_written() {
        let beat = Heartbeat {
            time_ns: u64::MAX,
            pid: u32::MAX,
            steps: 12,
            tick: 13,
            deadline_misses: 1,
            overrun_streak: 2,
            flagged: 1,
            ticks_skipped: 3,
            samples_sent: 4,
            samples_received: 5,
            samples_missed: 6,
            samples_rejected: 7,
            measurements_missing: 8,
            neighbours: 9,
            edges: 10,
            subscriptions: 11,
            incarnation: 2,
            lateness_p99_ns: 14,
            data_age_p50_ns: 15,
            x_micro: -16,
            y_micro: 17,
        };
        let mut buf = [0u8; HEARTBEAT_BYTES];
        assert_eq!(beat.encode(&mut buf), HEARTBEAT_BYTES);
        let text = std::str::from_utf8(&buf).unwrap();
        assert_eq!(Heartbeat::parse(text), Some(beat));
    }

    #[test]
    fn every_field_at_its_largest_fits_the_line() {
        let mut beat =
            Heartbeat { pid: u32::MAX, x_micro: i64::MIN, y_micro: i64::MIN, ..Default::default() };
        macro_rules! max {
            ($($f:ident),*) => { $( if stringify!($f) != "pid" && !stringify!($f).ends_with("_micro") {
                beat.$f = u64::MAX.try_into().unwrap();
            } )* };
        }
        beat_fields!(max);
        let mut buf = [0u8; HEARTBEAT_BYTES];
        beat.encode(&mut buf);
        assert_eq!(Heartbeat::parse(std::str::from_utf8(&buf).unwrap()), Some(beat));
        assert_eq!(buf[HEARTBEAT_BYTES - 1], b'\n');
    }

    #[test]
    fn positions_round_trip_in_micro_units_and_old_lines_still_read() {
        assert_eq!(Heartbeat::micro(-0.25), -250_000);
        assert_eq!(Heartbeat::micro(f64::NAN), 0);
        let beat = Heartbeat {
            x_micro: Heartbeat::micro(0.123456),
            y_micro: Heartbeat::micro(-2.5),
            ..Default::default()
        };
        assert_eq!(beat.position(), (0.123456, -2.5));
        // A line without the newer keys (as written before they existed) reads with them at 0.
        let old = Heartbeat::parse("beat1 time_ns=5 pid=7 steps=3 end").unwrap();
        assert_eq!((old.pid, old.steps, old.incarnation, old.x_micro), (7, 3, 0, 0));
        // A counter is never negative.
        assert_eq!(Heartbeat::parse("beat1 steps=-1 end"), None);
        assert_eq!(Heartbeat::parse("beat1 pid=4294967296 end"), None, "pid does not fit u32");
    }

    #[test]
    fn torn_or_foreign_lines_are_refused() {
        let mut buf = [0u8; HEARTBEAT_BYTES];
        Heartbeat { steps: 5, ..Default::default() }.encode(&mut buf);
        let text = std::str::from_utf8(&buf).unwrap();
        let cut = text.find(" end").unwrap();
        assert_eq!(Heartbeat::parse(&text[..cut]), None);
        assert_eq!(Heartbeat::parse("beat0 steps=1 end"), None);
        assert_eq!(Heartbeat::parse("beat1 steps=x end"), None);
        assert_eq!(Heartbeat::parse(""), None);
    }

    #[test]
    fn the_writer_overwrites_in_place() {
        let dir = std::env::temp_dir().join(format!("covey-beat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = beat_path(&dir, "robot-1");
        let mut w = HeartbeatWriter::create(&path).unwrap();
        w.write(&Heartbeat { steps: 1, ..Default::default() }).unwrap();
        w.write(&Heartbeat { steps: 2, ..Default::default() }).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), HEARTBEAT_BYTES as u64);
        assert_eq!(Heartbeat::read(&path).map(|b| b.steps), Some(2));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
