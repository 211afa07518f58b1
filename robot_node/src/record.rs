//! A robot's trajectory record, `robot-<id>.csv`: `step,x,y,a0,...` per completed step, and read
//! back by a restarted robot. Written and read by the `csv` crate through covey-node's
//! [`csv_text`](covey_node::csv_text) rows (numbers as `{}` writes them, the bytes gather merges
//! into a lockstep run's trajectory.csv).
//!
//! The control loop never touches the disk: it hands fixed-size lines (and heartbeats) to a
//! writer thread through a bounded crossbeam channel allocated at start-up, and that thread formats and
//! writes them. A write into a page the kernel is writing back waits for the writeback (stable
//! pages): on this machine's ext4 that stalled SCHED_FIFO robot loops for up to 120 ms, about
//! every 30 s (the dirty-page expiry).

use covey_core::{ParamVector, Point, RobotState, MAX_BASIS};
use covey_node::clock::monotonic_ns;
use covey_node::csv_text::{header_with_estimate, Num, Nums, RecordLine, RecordRow, RECORD_COLUMNS};
use covey_node::heartbeat::{Heartbeat, HeartbeatWriter};
use crossbeam_channel::{bounded, Receiver, Sender};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Lines the loop may be ahead of the disk before `write` waits (80 s at 50 Hz).
const SPOOL_LINES: usize = 4096;

/// What the loop hands to the writer thread.
// A line is the common message and is sent by value: boxing it would allocate in the loop.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Spooled {
    Line {
        step: u64,
        x: f64,
        y: f64,
        len: usize,
        a: [f64; MAX_BASIS],
    },
    Beat(Heartbeat),
    /// The file the beats go to.
    BeatFile(HeartbeatWriter),
    /// Flush everything written so far and acknowledge.
    Flush(Sender<std::io::Result<()>>),
    /// From now on, after taking what is queued, sleep until the next instant of this
    /// schedule before looking again: the writer wakes once a period, not once a line.
    Batch(Batch),
}

/// When a batching writer wakes: at `phase_ns + k * period_ns` on CLOCK_MONOTONIC. Absolute and
/// phase-spread by robot, as the ticks are: a relative sleep after each batch left the writers
/// of a swarm, all told to batch at the run's start, waking within a few milliseconds of one
/// another every period, and 500 of them then held both cores for milliseconds ahead of the
/// ticks due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Batch {
    pub period_ns: u64,
    pub phase_ns: u64,
}

impl Batch {
    /// Robot `id` of `robots`: one wake-up every `period`, the robots' phases spread evenly over it.
    pub fn spread(period: std::time::Duration, id: u32, robots: usize) -> Self {
        let period_ns = (period.as_nanos() as u64).max(1);
        Batch { period_ns, phase_ns: period_ns * u64::from(id) / (robots.max(1) as u64) }
    }

    /// The first instant of the schedule after `now_ns`.
    pub fn next_after(&self, now_ns: u64) -> u64 {
        let (p, off) = (self.period_ns.max(1), self.phase_ns % self.period_ns.max(1));
        let k = if now_ns < off { 0 } else { (now_ns - off) / p + 1 };
        k * p + off
    }
}

/// A sender into the writer thread (the heartbeats hold one).
pub type Spool = Sender<Spooled>;

/// The open record of one robot.
#[derive(Debug)]
pub struct Record {
    tx: Spool,
    worker: Option<std::thread::JoinHandle<()>>,
}

impl Record {
    /// The first incarnation of a robot starts a fresh record with its header.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(path: &Path, basis_len: usize) -> std::io::Result<Self> {
        let mut out = writer(File::create(path)?);
        out.write_record(header_with_estimate(&RECORD_COLUMNS, basis_len))?;
        Self::spawn(out)
    }

    fn spawn(out: csv::Writer<File>) -> std::io::Result<Self> {
        let (tx, rx) = bounded(SPOOL_LINES);
        let worker =
            std::thread::Builder::new().name("record-writer".into()).spawn(move || write_loop(out, rx))?;
        Ok(Record { tx, worker: Some(worker) })
    }

    /// Lets the writer take lines in batches, waking on `batch`'s schedule ([`Spooled::Batch`]);
    /// a flush wakes it at once.
    pub fn batch_writes(&self, batch: Batch) {
        let _ = self.tx.send(Spooled::Batch(batch));
    }

    /// A sender for heartbeats, written by the same thread into `beats`.
    pub fn spool(&self, beats: HeartbeatWriter) -> Spool {
        let _ = self.tx.send(Spooled::BeatFile(beats));
        self.tx.clone()
    }

    /// A restarted robot appends to the record of its predecessor. A predecessor killed
    /// mid-write leaves a partial last line: it is cut off first, so the record stays a sequence
    /// of whole lines. A missing or empty file is started afresh with its header.
    ///
    /// # Errors
    /// The file cannot be opened, trimmed or written.
    pub fn append(path: &Path, basis_len: usize) -> std::io::Result<Self> {
        let len = std::fs::metadata(path).map_or(0, |m| m.len());
        if len == 0 {
            return Self::create(path, basis_len);
        }
        let mut file = OpenOptions::new().read(true).write(true).open(path)?;
        let keep = whole_lines_len(&mut file, len)?;
        if keep == 0 {
            drop(file);
            return Self::create(path, basis_len);
        }
        file.set_len(keep)?;
        file.seek(SeekFrom::End(0))?;
        Self::spawn(writer(file))
    }

    /// Appends the state of `step`.
    ///
    /// # Errors
    /// The write fails.
    pub fn write(&mut self, step: u64, s: &RobotState) -> std::io::Result<()> {
        let est = s.estimate.as_slice();
        let mut a = [0.0; MAX_BASIS];
        a[..est.len()].copy_from_slice(est);
        let line = Spooled::Line { step, x: s.position.x, y: s.position.y, len: est.len(), a };
        self.tx.send(line).map_err(|_| std::io::Error::other("the record writer stopped"))
    }

    /// Waits until everything handed over is written and flushed (not for the control loop).
    ///
    /// # Errors
    /// A write failed.
    pub fn flush(&mut self) -> std::io::Result<()> {
        let (ack, done) = bounded(1);
        self.tx.send(Spooled::Flush(ack)).map_err(|_| std::io::Error::other("the record writer stopped"))?;
        // A batching writer sleeps parked until its next instant: this ends the sleep.
        if let Some(w) = &self.worker {
            w.thread().unpark();
        }
        done.recv().unwrap_or_else(|_| Err(std::io::Error::other("the record writer stopped")))
    }
}

impl Drop for Record {
    fn drop(&mut self) {
        let _ = self.flush();
        // The heartbeats' sender may outlive this one; the thread ends with the last sender.
        drop(self.worker.take());
    }
}

/// The record's CSV writer (the header is written by [`Record::create`] only, not by an append).
fn writer(file: File) -> csv::Writer<File> {
    csv::WriterBuilder::new().has_headers(false).from_writer(file)
}

/// The writer thread: formats lines into the record, rewrites the beat file; the first error is
/// kept and reported at the next flush.
fn write_loop(mut out: csv::Writer<File>, rx: Receiver<Spooled>) {
    let mut beats: Option<HeartbeatWriter> = None;
    let mut failed: Option<std::io::Error> = None;
    let mut batch: Option<Batch> = None;
    while let Ok(first) = rx.recv() {
        for msg in std::iter::once(first).chain(rx.try_iter()) {
            let result = take(msg, &mut out, &mut beats, &mut failed, &mut batch);
            if let Err(e) = result {
                failed.get_or_insert(e);
            }
        }
        if let Some(b) = batch {
            // Parked rather than asleep, so that a flush (`Record::flush` unparks this thread)
            // is not kept waiting; an early wake-up only takes the queue sooner.
            let until = b.next_after(monotonic_ns());
            std::thread::park_timeout(std::time::Duration::from_nanos(until.saturating_sub(monotonic_ns())));
        }
    }
    let _ = out.flush();
}

/// One message of the loop: a line formatted into the record, a beat written, a flush acknowledged.
fn take(
    msg: Spooled,
    out: &mut csv::Writer<File>,
    beats: &mut Option<HeartbeatWriter>,
    failed: &mut Option<std::io::Error>,
    batch: &mut Option<Batch>,
) -> std::io::Result<()> {
    match msg {
        Spooled::Line { step, x, y, len, a } => {
            let line = RecordLine { step, x: Num(x), y: Num(y), a: Nums(&a[..len]) };
            out.serialize(line).map_err(std::io::Error::from)
        }
        Spooled::Beat(beat) => match beats {
            Some(w) => w.write(&beat),
            None => Ok(()),
        },
        Spooled::BeatFile(w) => {
            *beats = Some(w);
            Ok(())
        }
        Spooled::Batch(b) => {
            *batch = Some(b);
            Ok(())
        }
        Spooled::Flush(ack) => {
            let r = match failed.take() {
                Some(e) => Err(e),
                None => out.flush(),
            };
            let _ = ack.send(r);
            Ok(())
        }
    }
}

/// The length of `file` up to and including its last newline.
fn whole_lines_len(file: &mut File, len: u64) -> std::io::Result<u64> {
    let mut end = len;
    let mut buf = [0u8; 4096];
    while end > 0 {
        let from = end.saturating_sub(buf.len() as u64);
        let chunk = &mut buf[..(end - from) as usize];
        file.seek(SeekFrom::Start(from))?;
        file.read_exact(chunk)?;
        if let Some(i) = chunk.iter().rposition(|&b| b == b'\n') {
            return Ok(from + i as u64 + 1);
        }
        end = from;
    }
    Ok(0)
}

/// The last whole line of the record at `path` for a basis of `basis_len` functions: the step and
/// the state recorded at it. `None` if the file is missing or holds no whole, well-formed line.
pub fn last_state(path: &Path, basis_len: usize) -> Option<(u64, RobotState)> {
    if basis_len > MAX_BASIS {
        return None;
    }
    let text = std::fs::read(path).ok()?;
    let whole = &text[..text.iter().rposition(|&b| b == b'\n')? + 1];
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_reader(whole);
    // The header is not a state; nor is a line that does not read as one.
    reader.records().filter_map(|r| state_of(&r.ok()?, basis_len)).last()
}

/// The state a record line holds, if it is one: a step, a finite position and `basis_len` finite
/// estimates.
fn state_of(record: &csv::StringRecord, basis_len: usize) -> Option<(u64, RobotState)> {
    let row: RecordRow = record.deserialize(None).ok()?;
    if row.a.len() != basis_len {
        return None;
    }
    let state = RobotState { position: Point::new(row.x, row.y), estimate: ParamVector::from_slice(&row.a) };
    (state.position.is_finite() && state.estimate.is_finite()).then_some((row.step, state))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("covey-record-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("robot-3.csv")
    }

    fn state(x: f64, a: f64) -> RobotState {
        RobotState { position: Point::new(x, 0.5), estimate: ParamVector::filled(2, a) }
    }

    #[test]
    fn a_restart_appends_after_the_last_whole_line_and_reads_it_back() {
        let path = scratch("append");
        let mut r = Record::create(&path, 2).unwrap();
        r.write(0, &state(0.25, 0.1)).unwrap();
        r.write(1, &state(0.3, 0.2)).unwrap();
        r.flush().unwrap();
        drop(r);
        // A predecessor killed mid-write.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"2,0.35,0.5,0.").unwrap();
        drop(f);
        let (step, s) = last_state(&path, 2).unwrap();
        assert_eq!((step, s), (1, state(0.3, 0.2)));
        let mut r = Record::append(&path, 2).unwrap();
        r.write(40, &state(0.4, 0.3)).unwrap();
        r.flush().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text, "step,x,y,a0,a1\n0,0.25,0.5,0.1,0.1\n1,0.3,0.5,0.2,0.2\n40,0.4,0.5,0.3,0.3\n",
            "one header, whole lines only"
        );
        assert_eq!(last_state(&path, 2).map(|(k, _)| k), Some(40));
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn batches_wake_on_a_schedule_spread_by_robot() {
        let period = std::time::Duration::from_millis(250);
        let b = Batch::spread(period, 3, 10);
        assert_eq!(b, Batch { period_ns: 250_000_000, phase_ns: 75_000_000 });
        assert_eq!(b.next_after(0), 75_000_000);
        assert_eq!(b.next_after(75_000_000), 325_000_000, "strictly after now");
        assert_eq!(b.next_after(1_000_000_123), 1_075_000_000);
        // Ten robots' next instants, spread evenly over the period.
        let phases: Vec<u64> =
            (0..10).map(|i| Batch::spread(period, i, 10).next_after(4_999_999_999)).collect();
        assert!(phases.windows(2).all(|w| w[1] == w[0] + 25_000_000), "{phases:?}");
        assert_eq!(Batch::spread(period, 0, 0).phase_ns, 0, "no robots: no phase");
    }

    #[test]
    fn a_flush_wakes_a_batching_writer() {
        // Batches an hour apart: the flush must not wait for the next one.
        let path = scratch("batched");
        let mut r = Record::create(&path, 1).unwrap();
        r.batch_writes(Batch::spread(std::time::Duration::from_secs(3600), 0, 1));
        for k in 0..3 {
            r.write(k, &RobotState { position: Point::new(0.5, 0.5), estimate: ParamVector::filled(1, 0.1) })
                .unwrap();
            r.flush().unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            assert_eq!(text.lines().count() as u64, k + 2, "header and {} lines: {text}", k + 1);
        }
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_missing_or_headless_record_gives_no_state_and_starts_afresh() {
        let path = scratch("missing");
        let _ = std::fs::remove_file(&path);
        assert_eq!(last_state(&path, 2), None);
        let r = Record::append(&path, 2).unwrap();
        drop(r);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "step,x,y,a0,a1\n");
        assert_eq!(last_state(&path, 2), None, "a header is not a state");
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn numbers_are_written_as_display_writes_them_and_read_back_to_the_same_bits() {
        let path = scratch("round-trip");
        let awkward = RobotState {
            position: Point::new(5e-324, -0.0),
            estimate: ParamVector::from_slice(&[1e21, 0.30000000000000004, 1e-7]),
        };
        let mut r = Record::create(&path, 3).unwrap();
        r.write(0, &awkward).unwrap();
        r.write(1, &RobotState { position: Point::new(0.5, 1.0), ..awkward }).unwrap();
        r.flush().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let display = |k: u64, s: &RobotState| {
            let mut fields = vec![k.to_string(), s.position.x.to_string(), s.position.y.to_string()];
            fields.extend(s.estimate.as_slice().iter().map(f64::to_string));
            fields.join(",") + "\n"
        };
        let second = RobotState { position: Point::new(0.5, 1.0), ..awkward };
        assert_eq!(text, format!("step,x,y,a0,a1,a2\n{}{}", display(0, &awkward), display(1, &second)));
        assert!(text.contains(",1000000000000000000000,0.30000000000000004,0.0000001\n"), "{text}");
        let (step, back) = last_state(&path, 3).unwrap();
        assert_eq!(step, 1);
        let bits = |s: &RobotState| {
            [s.position.x, s.position.y]
                .iter()
                .chain(s.estimate.as_slice())
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&back), bits(&second));
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn corrupt_lines_are_not_states_and_the_last_good_one_is_taken() {
        let path = scratch("corrupt");
        let good = "step,x,y,a0\n3,0.25,0.5,0.1\n";
        let bad: [&[u8]; 8] = [
            b"4,0.3,0.5\n",
            b"4,0.3,0.5,0.1,0.2\n",
            b"x,0.3,0.5,0.1\n",
            b"4,0.3,nope,0.1\n",
            b"4,inf,0.5,0.1\n",
            b"4,\"0.3\n5,1\",0.5\n",
            b"4,\xff,0.5,0.1\n",
            b"\n\n",
        ];
        for bad in bad {
            std::fs::write(&path, [good.as_bytes(), bad].concat()).unwrap();
            let last = last_state(&path, 1).map(|(k, s)| (k, s.position.x));
            assert_eq!(last, Some((3, 0.25)), "after {:?}", String::from_utf8_lossy(bad));
        }
        std::fs::write(&path, "garbage without a newline").unwrap();
        assert_eq!(last_state(&path, 1), None);
        assert_eq!(last_state(&path, MAX_BASIS + 1), None, "more than a controller holds");
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}
