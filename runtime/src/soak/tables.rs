//! The soak's CSV files, written by `csv` from one row struct each (its fields are the columns,
//! in order): the swarm at every look, each process incarnation's resources, and every look at
//! every process. Reals keep the fixed decimals these files have always had ([`Fixed`]).

use super::sampler::Sampler;
use serde::{Serialize, Serializer};

/// A real written with `N` decimals (`csv` alone would write its shortest round-trip form).
#[derive(Clone, Copy, Debug, Default)]
struct Fixed<const N: usize>(f64);

impl<const N: usize> Serialize for Fixed<N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*}", N, self.0))
    }
}

/// `soak-timeline.csv`: the swarm at one look.
#[derive(Debug, Default, Serialize)]
struct TimelineRow {
    t_s: Fixed<3>,
    robots_running: u64,
    rss_median_kb: u64,
    rss_max_kb: u64,
    fds_max: u64,
    shm_files: u64,
    steps: u64,
    deadline_misses: u64,
    samples_sent: u64,
    samples_received: u64,
    samples_missed: u64,
    samples_rejected: u64,
    measurements_missing: u64,
    watchdog_flagged: u64,
    graph_robots: u64,
    graph_edges: u64,
    look_ms: Fixed<2>,
}

/// `soak-processes.csv`: one incarnation of one process, its first, last and peak figures.
#[derive(Debug, Default, Serialize)]
struct ProcessRow<'a> {
    process: &'a str,
    pid: u32,
    incarnation: u32,
    samples: usize,
    first_t_s: Fixed<1>,
    last_t_s: Fixed<1>,
    rss_first_kb: u64,
    rss_last_kb: u64,
    rss_max_kb: u64,
    private_first_kb: u64,
    private_last_kb: u64,
    fds_first: u64,
    fds_last: u64,
    fds_max: u64,
    shm_first: u64,
    shm_last: u64,
}

/// `soak-process-series.csv`: one look at one process.
#[derive(Debug, Default, Serialize)]
struct SeriesRow<'a> {
    process: &'a str,
    pid: u32,
    incarnation: u32,
    t_s: Fixed<2>,
    rss_kb: u64,
    private_kb: u64,
    fds: u64,
    shm_files: u64,
    subscriptions: u64,
}

/// `rows` as CSV text under a header of `R`'s field names, which is there without rows too.
fn csv_text<R: Serialize + Default>(rows: impl IntoIterator<Item = R>) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut empty = true;
    for row in rows {
        w.serialize(row)?;
        empty = false;
    }
    if empty {
        // csv writes the header with the first record: write a blank one and keep the header.
        w.serialize(R::default())?;
    }
    let mut text = w.into_inner().map_err(|e| csv::Error::from(e.into_error()))?;
    if empty {
        let header = text.iter().position(|&b| b == b'\n').map_or(text.len(), |i| i + 1);
        text.truncate(header);
    }
    Ok(text)
}

/// `soak-timeline.csv`.
pub(super) fn timeline(s: &Sampler) -> Result<Vec<u8>, csv::Error> {
    csv_text(s.swarm.iter().map(|p| TimelineRow {
        t_s: Fixed(p.t_s),
        robots_running: p.robots_running,
        rss_median_kb: p.rss_median_kb,
        rss_max_kb: p.rss_max_kb,
        fds_max: p.fds_max,
        shm_files: p.shm_files,
        steps: p.steps,
        deadline_misses: p.deadline_misses,
        samples_sent: p.samples_sent,
        samples_received: p.samples_received,
        samples_missed: p.samples_missed,
        samples_rejected: p.samples_rejected,
        measurements_missing: p.measurements_missing,
        watchdog_flagged: p.watchdog_flagged,
        graph_robots: p.graph_robots,
        graph_edges: p.graph_edges,
        look_ms: Fixed(p.look_ms),
    }))
}

/// `soak-processes.csv` (incarnations never sampled are left out).
pub(super) fn processes(s: &Sampler) -> Result<Vec<u8>, csv::Error> {
    csv_text(s.processes.values().filter_map(|p| {
        let (a, b) = (p.points.first()?, p.points.last()?);
        Some(ProcessRow {
            process: &p.name,
            pid: p.pid,
            incarnation: p.incarnation,
            samples: p.points.len(),
            first_t_s: Fixed(a.t_s),
            last_t_s: Fixed(b.t_s),
            rss_first_kb: a.rss_kb,
            rss_last_kb: b.rss_kb,
            rss_max_kb: p.points.iter().map(|q| q.rss_kb).max().unwrap_or(0),
            private_first_kb: a.private_kb,
            private_last_kb: b.private_kb,
            fds_first: a.fds,
            fds_last: b.fds,
            fds_max: p.points.iter().map(|q| q.fds).max().unwrap_or(0),
            shm_first: a.shm_files,
            shm_last: b.shm_files,
        })
    }))
}

/// `soak-process-series.csv`.
pub(super) fn process_series(s: &Sampler) -> Result<Vec<u8>, csv::Error> {
    csv_text(s.processes.values().flat_map(|p| {
        p.points.iter().map(|q| SeriesRow {
            process: &p.name,
            pid: p.pid,
            incarnation: p.incarnation,
            t_s: Fixed(q.t_s),
            rss_kb: q.rss_kb,
            private_kb: q.private_kb,
            fds: q.fds,
            shm_files: q.shm_files,
            subscriptions: q.subscriptions,
        })
    }))
}

#[cfg(test)]
mod tests {
    use super::super::sampler::{ProcPoint, ProcSeries, SwarmPoint};
    use super::*;

    /// Looks with the values that test the formats: rounding at the last decimal, a count near
    /// u64::MAX, a process with no look.
    fn sampler() -> Sampler {
        let look = |t_s: f64, base: u64, look_ms: f64| SwarmPoint {
            t_s,
            robots_running: base,
            rss_median_kb: base + 1,
            rss_max_kb: base + 2,
            fds_max: base + 3,
            shm_files: base + 4,
            steps: base + 5,
            deadline_misses: base + 6,
            samples_sent: base + 7,
            samples_received: base + 8,
            samples_missed: base + 9,
            samples_rejected: base + 10,
            measurements_missing: base + 11,
            watchdog_flagged: base + 12,
            graph_robots: base + 13,
            graph_edges: base + 14,
            look_ms,
        };
        let point = |t_s: f64, b: u64| ProcPoint {
            t_s,
            rss_kb: 16_000 + b,
            private_kb: 4000 + b,
            fds: 80 + b,
            shm_files: 30 + b,
            subscriptions: b % 7,
        };
        let series = |name: &str, pid: u32, incarnation: u32, points: Vec<ProcPoint>| {
            ((name.to_string(), incarnation), ProcSeries { name: name.into(), pid, incarnation, points })
        };
        let mut s = Sampler::default();
        s.swarm = vec![
            look(0.0, 0, 0.0),
            look(1.0005, 7, 12.345),
            look(59.9996, 1_000_000, 0.005),
            look(3600.123456, u64::MAX - 20, 1234.5678),
            look(0.125, 3, 0.125),
        ];
        s.processes = [
            series("oracle", 100, 0, vec![point(0.05, 0), point(1.25, 9), point(2.96, 3)]),
            series("robot-3", 4_000_000, 1, vec![point(10.449, 1), point(10.451, 20), point(0.005, 2)]),
            series("robot-4", 201, 0, Vec::new()),
        ]
        .into_iter()
        .collect();
        s
    }

    /// What the format strings before `csv` wrote for [`sampler`], byte for byte.
    const TIMELINE: &str = "\
t_s,robots_running,rss_median_kb,rss_max_kb,fds_max,shm_files,steps,deadline_misses,samples_sent,samples_received,samples_missed,samples_rejected,measurements_missing,watchdog_flagged,graph_robots,graph_edges,look_ms
0.000,0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,0.00
1.000,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,12.35
60.000,1000000,1000001,1000002,1000003,1000004,1000005,1000006,1000007,1000008,1000009,1000010,1000011,1000012,1000013,1000014,0.01
3600.123,18446744073709551595,18446744073709551596,18446744073709551597,18446744073709551598,18446744073709551599,18446744073709551600,18446744073709551601,18446744073709551602,18446744073709551603,18446744073709551604,18446744073709551605,18446744073709551606,18446744073709551607,18446744073709551608,18446744073709551609,1234.57
0.125,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,0.12
";
    const PROCESSES: &str = "\
process,pid,incarnation,samples,first_t_s,last_t_s,rss_first_kb,rss_last_kb,rss_max_kb,private_first_kb,private_last_kb,fds_first,fds_last,fds_max,shm_first,shm_last
oracle,100,0,3,0.1,3.0,16000,16003,16009,4000,4003,80,83,89,30,33
robot-3,4000000,1,3,10.4,0.0,16001,16002,16020,4001,4002,81,82,100,31,32
";
    const SERIES: &str = "\
process,pid,incarnation,t_s,rss_kb,private_kb,fds,shm_files,subscriptions
oracle,100,0,0.05,16000,4000,80,30,0
oracle,100,0,1.25,16009,4009,89,39,2
oracle,100,0,2.96,16003,4003,83,33,3
robot-3,4000000,1,10.45,16001,4001,81,31,1
robot-3,4000000,1,10.45,16020,4020,100,50,6
robot-3,4000000,1,0.01,16002,4002,82,32,2
";

    fn text(bytes: Result<Vec<u8>, csv::Error>) -> String {
        String::from_utf8(bytes.unwrap()).unwrap()
    }

    #[test]
    fn the_csvs_have_the_bytes_of_the_format_strings_they_replace() {
        let s = sampler();
        assert_eq!(text(timeline(&s)), TIMELINE);
        assert_eq!(text(processes(&s)), PROCESSES);
        assert_eq!(text(process_series(&s)), SERIES);
    }

    #[test]
    fn without_looks_each_csv_is_its_header_line() {
        let s = Sampler::default();
        for (written, full) in
            [(timeline(&s), TIMELINE), (processes(&s), PROCESSES), (process_series(&s), SERIES)]
        {
            let header = &full[..=full.find('\n').unwrap()];
            assert_eq!(text(written), header);
        }
    }
}
