//! A robot's trajectory record, `robot-<id>.csv`: `step,x,y,a0,...` per completed step, written
//! straight into a buffered file (no per-step allocation), and read back by a restarted robot.

use covey_core::{ParamVector, Point, RobotState, MAX_BASIS};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;

/// The open record of one robot.
#[derive(Debug)]
pub struct Record {
    out: BufWriter<File>,
}

impl Record {
    /// The first incarnation of a robot starts a fresh record with its header.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(path: &Path, basis_len: usize) -> std::io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        write!(out, "step,x,y")?;
        for j in 0..basis_len {
            write!(out, ",a{j}")?;
        }
        writeln!(out)?;
        Ok(Record { out })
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
        Ok(Record { out: BufWriter::new(file) })
    }

    /// Appends the state of `step`.
    ///
    /// # Errors
    /// The write fails.
    pub fn write(&mut self, step: u64, s: &RobotState) -> std::io::Result<()> {
        write!(self.out, "{step},{},{}", s.position.x, s.position.y)?;
        for a in s.estimate.as_slice() {
            write!(self.out, ",{a}")?;
        }
        writeln!(self.out)
    }

    /// # Errors
    /// The write fails.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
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
    let text = std::fs::read_to_string(path).ok()?;
    let whole = &text[..text.rfind('\n')? + 1];
    whole.lines().rev().find_map(|line| parse_line(line, basis_len))
}

fn parse_line(line: &str, basis_len: usize) -> Option<(u64, RobotState)> {
    let mut fields = line.split(',');
    let step: u64 = fields.next()?.parse().ok()?;
    let x: f64 = fields.next()?.parse().ok()?;
    let y: f64 = fields.next()?.parse().ok()?;
    let mut estimate = ParamVector::zeros(basis_len);
    for a in estimate.as_mut_slice() {
        *a = fields.next()?.parse().ok()?;
    }
    if fields.next().is_some() {
        return None;
    }
    let state = RobotState { position: Point::new(x, y), estimate };
    (state.position.is_finite() && state.estimate.is_finite()).then_some((step, state))
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
