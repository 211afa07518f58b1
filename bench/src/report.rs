//! The outputs of a bench run: `bench.json`, one `.hgrm` file per case, `bench.md` (the tables
//! and the verdict on each target) and the percentile plot.

use crate::case::{Case, Figures, Key, Metric, Transport, WakeMode};
use crate::error::BenchError;
use crate::stats::{self, Summary};
use covey_node::counters::NanosHistogram;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A case with its histogram (none for the tick rate).
#[derive(Debug)]
pub struct Measured {
    pub case: Case,
    pub hist: Option<NanosHistogram>,
}

/// One target of the issue, checked on one run.
#[derive(Clone, Debug, Serialize)]
pub struct Verdict {
    pub target: String,
    pub load_robots: usize,
    /// covey's figure and the baseline's (ns, or ticks/s for the tick rate).
    pub covey: f64,
    pub baseline: f64,
    /// covey / baseline (tick rate: covey / the required rate).
    pub ratio: f64,
    pub limit: f64,
    pub met: bool,
}

fn find(cases: &[Measured], key: Key) -> Option<&Summary> {
    cases.iter().map(|m| &m.case).find(|c| key.matches(c)).and_then(|c| match &c.figures {
        Figures::Percentiles(s) if s.count > 0 => Some(s),
        _ => None,
    })
}

/// The verdict on every target that this run measured.
pub fn verdicts(cases: &[Measured], loads: &[usize]) -> Vec<Verdict> {
    let mut out = Vec::new();
    let mut ratio = |target: String,
                     load: usize,
                     covey: Option<&Summary>,
                     base: Option<&Summary>,
                     pick: fn(&Summary) -> u64,
                     limit: f64| {
        if let (Some(c), Some(b)) = (covey, base) {
            let (cv, bv) = (pick(c) as f64, pick(b) as f64);
            let r = cv / bv.max(1.0);
            out.push(Verdict {
                target,
                load_robots: load,
                covey: cv,
                baseline: bv,
                ratio: r,
                limit,
                met: r <= limit,
            });
        }
    };
    let p50 = |s: &Summary| s.p50_ns;
    let p99 = |s: &Summary| s.p99_ns;
    for &load in loads {
        let one = |t, w| find(cases, Key::new(Metric::LatencyOneway, t, w, 1, load, None));
        for wake in [WakeMode::Poll, WakeMode::Event] {
            let w = wake.label();
            ratio(
                format!("one-way p50, covey / iceoryx2-raw ({w}) <= 1.5"),
                load,
                one(Transport::Covey, wake),
                one(Transport::Iceoryx2Raw, wake),
                p50,
                1.5,
            );
        }
        for base in [Transport::Uds, Transport::Udp] {
            let b = base.label();
            ratio(
                format!("one-way p50 polled, covey / {b} <= 0.3"),
                load,
                one(Transport::Covey, WakeMode::Poll),
                one(base, WakeMode::Poll),
                p50,
                0.3,
            );
            ratio(
                format!("one-way p50 woken, covey / {b} blocking <= 1.1"),
                load,
                one(Transport::Covey, WakeMode::Event),
                one(base, WakeMode::Event),
                p50,
                1.1,
            );
        }
        for wake in [WakeMode::Poll, WakeMode::Event] {
            let f = |t| find(cases, Key::new(Metric::LatencyOneway, t, wake, 6, load, None));
            ratio(
                format!("fan-out to 6, p50 to the last, covey / uds ({}) <= 0.2", wake.label()),
                load,
                f(Transport::Covey),
                f(Transport::Uds),
                p50,
                0.2,
            );
        }
        for rate in [100.0, 1000.0] {
            let j = |t| find(cases, Key::new(Metric::Jitter, t, WakeMode::Timer, 1, load, Some(rate)));
            ratio(
                format!("jitter p99 at {rate} Hz, covey loop / bare thread <= 1.5"),
                load,
                j(Transport::Covey),
                j(Transport::BareThread),
                p99,
                1.5,
            );
        }
    }
    for m in cases {
        if let Figures::TickRate { ticks_per_s, robots: 20, .. } = m.case.figures {
            out.push(Verdict {
                target: "lockstep tick rate of 20 robot processes >= 2000 /s".into(),
                load_robots: m.case.load_robots,
                covey: ticks_per_s,
                baseline: 2000.0,
                ratio: ticks_per_s / 2000.0,
                limit: 1.0,
                met: ticks_per_s >= 2000.0,
            });
        }
    }
    out
}

/// Writes `bench.json`, the `.hgrm` files and `bench.md` into `out`; returns their paths.
///
/// # Errors
/// A file cannot be written.
pub fn write(
    out: &Path,
    header: &serde_json::Value,
    cases: &[Measured],
    verdicts: &[Verdict],
) -> Result<Vec<PathBuf>, BenchError> {
    let mut files = Vec::new();
    let hgrm_dir = out.join("hgrm");
    std::fs::create_dir_all(&hgrm_dir).map_err(BenchError::output(&hgrm_dir))?;
    for m in cases {
        if let Some(h) = &m.hist {
            let path = hgrm_dir.join(format!("{}.hgrm", m.case.id()));
            std::fs::write(&path, stats::hgrm(h)).map_err(BenchError::output(&path))?;
        }
    }
    let mut doc = header.clone();
    let map = doc.as_object_mut().expect("the header is an object");
    map.insert("cases".into(), cases.iter().map(|m| m.case.to_json()).collect::<Vec<_>>().into());
    map.insert("targets".into(), serde_json::to_value(verdicts).expect("verdicts serialise"));
    let json = out.join("bench.json");
    std::fs::write(&json, serde_json::to_string_pretty(&doc).expect("json"))
        .map_err(BenchError::output(&json))?;
    files.push(json);
    let md = out.join("bench.md");
    std::fs::write(&md, markdown(header, cases, verdicts)).map_err(BenchError::output(&md))?;
    files.push(md);
    files.push(hgrm_dir);
    Ok(files)
}

fn us(ns: u64) -> String {
    let v = ns as f64 / 1000.0;
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The markdown report: machine and settings, one table of every case, the verdicts.
pub fn markdown(header: &serde_json::Value, cases: &[Measured], verdicts: &[Verdict]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# covey bench\n");
    let m = &header["machine"];
    let _ = writeln!(
        s,
        "Machine: {} CPUs ({}), kernel {}, load average at start {}.\n",
        m["cpus"],
        m["cpu_model"].as_str().unwrap_or("?"),
        m["kernel"].as_str().unwrap_or("?"),
        m["loadavg_start"].as_str().unwrap_or("?")
    );
    let st = &header["settings"];
    let _ = writeln!(s, "Settings: {}\n", st["summary"].as_str().unwrap_or(""));
    if let Some(skip) = st["cyclictest"]["skipped"].as_str() {
        let _ = writeln!(s, "cyclictest: skipped ({skip}).\n");
    }
    let _ = writeln!(s, "Values in microseconds.\n");
    let _ = writeln!(s, "| metric | transport | wake | fanout | load | rate Hz | count | p50 | p90 | p99 | p99.9 | p99.99 | max |");
    let _ = writeln!(s, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for c in cases.iter().map(|m| &m.case) {
        let rate = c.rate_hz.map_or("-".to_string(), |r| format!("{r}"));
        let head = format!(
            "| {} | {} | {} | {} | {} | {rate} |",
            c.metric.label(),
            c.transport.label(),
            c.wake.label(),
            c.fanout,
            c.load_robots
        );
        match c.figures {
            Figures::Percentiles(p) => {
                let _ = writeln!(
                    s,
                    "{head} {} | {} | {} | {} | {} | {} | {} |",
                    p.count,
                    us(p.p50_ns),
                    us(p.p90_ns),
                    us(p.p99_ns),
                    us(p.p999_ns),
                    us(p.p9999_ns),
                    us(p.max_ns)
                );
            }
            Figures::TickRate { ticks_per_s, robots, steps } => {
                let _ = writeln!(
                    s,
                    "{head} {steps} | **{ticks_per_s:.0} ticks/s** ({robots} robots, lockstep) | | | | | |"
                );
            }
        }
    }
    let _ = writeln!(s, "\n## Targets\n");
    let _ = writeln!(s, "| target | load | covey | baseline | ratio | verdict |");
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---|");
    for v in verdicts {
        let tick = v.target.starts_with("lockstep");
        let (c, b) = if tick {
            (format!("{:.0}/s", v.covey), format!("{:.0}/s", v.baseline))
        } else {
            (format!("{} us", us(v.covey as u64)), format!("{} us", us(v.baseline as u64)))
        };
        let _ = writeln!(
            s,
            "| {} | {} | {c} | {b} | {:.2} | {} |",
            v.target,
            v.load_robots,
            v.ratio,
            if v.met { "met" } else { "**missed**" }
        );
    }
    if let Some(loads) = header["loads"].as_array() {
        let _ = writeln!(s, "\n## The load swarms' own counters\n");
        let _ = writeln!(s, "| robots | rate Hz | connected s | robot ticks | deadline misses | lateness p50 / p99 (median robot) | data age p50 / p99 (median robot) |");
        let _ = writeln!(s, "|---:|---:|---:|---:|---:|---|---|");
        for l in loads {
            let n = |k: &str| l[k].as_u64().unwrap_or(0);
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} | {} | {} | {} / {} us | {} / {} us |",
                n("robots"),
                l["rate_hz"],
                l["connected_s"].as_f64().unwrap_or(0.0),
                n("robot_ticks"),
                n("deadline_misses"),
                us(n("wake_lateness_p50_median_ns")),
                us(n("wake_lateness_p99_median_ns")),
                us(n("data_age_p50_median_ns")),
                us(n("data_age_p99_median_ns"))
            );
        }
    }
    if let Some(n) = header["notes"].as_array().filter(|n| !n.is_empty()) {
        let _ = writeln!(s, "\n## Notes\n");
        for e in n {
            let _ = writeln!(s, "- {}", e.as_str().unwrap_or(""));
        }
    }
    if let Some(f) = header["failures"].as_array().filter(|f| !f.is_empty()) {
        let _ = writeln!(s, "\n## Cases that failed\n");
        for e in f {
            let _ = writeln!(s, "- {}", e.as_str().unwrap_or(""));
        }
    }
    s
}
