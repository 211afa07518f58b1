//! The outputs of a bench run: `bench.json`, one `.hgrm` file per case, `bench.md` (the tables
//! and the verdict on each target) and the percentile plot.

use crate::case::{Case, Figures, Key, Metric, Transport, WakeMode};
use crate::error::BenchError;
use crate::schema::{BenchJson, Target};
use crate::stats::{self, Summary};
use covey_node::check::{self, Check, TableStyle};
use covey_node::counters::NanosHistogram;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A case with its histogram (none for the tick rate).
#[derive(Debug)]
pub struct Measured {
    pub case: Case,
    pub hist: Option<NanosHistogram>,
}

fn find(cases: &[Measured], key: Key) -> Option<&Summary> {
    cases.iter().map(|m| &m.case).find(|c| key.matches(c)).and_then(|c| match &c.figures {
        Figures::Percentiles(s) if s.count > 0 => Some(s),
        _ => None,
    })
}

/// A ratio target: covey's figure over the baseline's, at most `limit`.
struct Ratio<'s> {
    name: String,
    covey: Option<&'s Summary>,
    baseline: Option<&'s Summary>,
    /// The baseline's name in the detail.
    against: &'static str,
    pick: fn(&Summary) -> u64,
    limit: f64,
}

impl Ratio<'_> {
    /// The target, if both figures were measured.
    fn at(self, load: usize) -> Option<Target> {
        let (c, b) = (self.covey?, self.baseline?);
        let (covey, baseline) = ((self.pick)(c) as f64, (self.pick)(b) as f64);
        let ratio = covey / baseline.max(1.0);
        let detail = format!(
            "load {load}: covey {} us, {} {} us",
            us(covey as u64),
            self.against,
            us(baseline as u64)
        );
        let check = Check::new(self.name, ratio, self.limit, ratio <= self.limit, detail);
        Some(Target { check, load_robots: load, covey, baseline })
    }
}

/// The target on every figure that this run measured (issue 15's: covey's layer within
/// [`LAYER_LIMIT`] of bare iceoryx2 one way and round trip, polled and woken; fan-out to 6 woken
/// within [`FANOUT_LIMIT`] of bare iceoryx2's; the loop's jitter beside a bare thread; the lockstep
/// tick rates of [`REQUIRED_TICKS_PER_S`]). Comparisons with sockets are cases, not targets: bare
/// iceoryx2 itself is 0.40-0.46x of a Unix socket polled on this machine, below the old 0.3x.
pub fn targets(cases: &[Measured], loads: &[usize]) -> Vec<Target> {
    let mut out = Vec::new();
    let p50 = |s: &Summary| s.p50_ns;
    let p99 = |s: &Summary| s.p99_ns;
    for &load in loads {
        let mut ratios = Vec::new();
        for (metric, what) in [(Metric::LatencyOneway, "one-way"), (Metric::LatencyRtt, "round trip")] {
            let at = |t, w| find(cases, Key::new(metric, t, w, 1, load, None));
            for wake in [WakeMode::Poll, WakeMode::Event] {
                ratios.push(Ratio {
                    name: format!("{what} p50, covey / iceoryx2-raw ({}) <= {LAYER_LIMIT}", wake.label()),
                    covey: at(Transport::Covey, wake),
                    baseline: at(Transport::Iceoryx2Raw, wake),
                    against: "iceoryx2-raw",
                    pick: p50,
                    limit: LAYER_LIMIT,
                });
            }
        }
        let fan = |t| find(cases, Key::new(Metric::LatencyOneway, t, WakeMode::Event, 6, load, None));
        ratios.push(Ratio {
            name: format!("fan-out to 6, p50 to the last, covey / iceoryx2-raw (event) <= {FANOUT_LIMIT}"),
            covey: fan(Transport::Covey),
            baseline: fan(Transport::Iceoryx2Raw),
            against: "iceoryx2-raw",
            pick: p50,
            limit: FANOUT_LIMIT,
        });
        for rate in [100.0, 1000.0] {
            let j = |t| find(cases, Key::new(Metric::Jitter, t, WakeMode::Timer, 1, load, Some(rate)));
            ratios.push(Ratio {
                name: format!("jitter p99 at {rate} Hz, covey loop / bare thread <= 1.5"),
                covey: j(Transport::Covey),
                baseline: j(Transport::BareThread),
                against: "bare thread",
                pick: p99,
                limit: 1.5,
            });
        }
        out.extend(ratios.into_iter().filter_map(|r| r.at(load)));
    }
    for m in cases {
        let Figures::TickRate { ticks_per_s, robots, .. } = m.case.figures else { continue };
        let Some(&(_, required)) = REQUIRED_TICKS_PER_S.iter().find(|(n, _)| *n == robots) else { continue };
        let detail =
            format!("load {}: covey {ticks_per_s:.0}/s, required {required:.0}/s", m.case.load_robots);
        out.push(Target {
            check: Check::new(
                format!("lockstep tick rate of {robots} robot processes >= {required:.0} /s"),
                ticks_per_s / required,
                1.0,
                ticks_per_s >= required,
                detail,
            ),
            load_robots: m.case.load_robots,
            covey: ticks_per_s,
            baseline: required,
        });
    }
    out
}

/// How far covey's messaging may sit above bare iceoryx2 in the same run (issue 15).
pub const LAYER_LIMIT: f64 = 1.15;

/// How far covey's fan-out to 6 woken receivers may sit above bare iceoryx2's, one event per
/// receiver (issue 15).
pub const FANOUT_LIMIT: f64 = 1.2;

/// The lockstep tick rates asked of the bench's swarms, by robot processes (issue 15).
const REQUIRED_TICKS_PER_S: [(usize, f64); 2] = [(20, 2000.0), (100, 400.0)];

/// How `bench.md` words its targets.
const TARGETS_TABLE: TableStyle<'static> = TableStyle {
    item: "target",
    pass: "met",
    fail: "**missed**",
    missing: "not measured",
    detail_column: true,
};

/// Writes `bench.json` (`doc`), the `.hgrm` files of `cases` and `bench.md` into `out`; returns
/// their paths.
///
/// # Errors
/// A file cannot be written.
pub fn write(out: &Path, doc: &BenchJson<'_>, cases: &[Measured]) -> Result<Vec<PathBuf>, BenchError> {
    let mut files = Vec::new();
    let hgrm_dir = out.join("hgrm");
    std::fs::create_dir_all(&hgrm_dir).map_err(BenchError::output(&hgrm_dir))?;
    for m in cases {
        if let Some(h) = &m.hist {
            let path = hgrm_dir.join(format!("{}.hgrm", m.case.id()));
            std::fs::write(&path, stats::hgrm(h)).map_err(BenchError::output(&path))?;
        }
    }
    let json = out.join("bench.json");
    std::fs::write(&json, serde_json::to_string_pretty(doc).expect("bench.json serialises"))
        .map_err(BenchError::output(&json))?;
    files.push(json);
    let md = out.join("bench.md");
    std::fs::write(&md, markdown(doc)).map_err(BenchError::output(&md))?;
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
pub fn markdown(doc: &BenchJson<'_>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# covey bench\n");
    let m = doc.machine;
    let _ = writeln!(
        s,
        "Machine: {} CPUs ({}), kernel {}, load average at start {}.\n",
        m.cpus, m.cpu_model, m.kernel, m.loadavg_start
    );
    let st = doc.settings;
    let _ = writeln!(s, "Settings: {}\n", st.summary);
    if let Some(skip) = &st.cyclictest.skipped {
        let _ = writeln!(s, "cyclictest: skipped ({skip}).\n");
    }
    let _ = writeln!(s, "Values in microseconds.\n");
    let _ = writeln!(s, "| metric | transport | wake | fanout | load | rate Hz | count | p50 | p90 | p99 | p99.9 | p99.99 | max |");
    let _ = writeln!(s, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for c in &doc.cases {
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
    s.push_str(&check::table(doc.targets.iter().map(|t| &t.check), &TARGETS_TABLE));
    let _ = writeln!(s, "\n## The load swarms' own counters\n");
    let _ = writeln!(s, "| robots | rate Hz | connected s | robot ticks | deadline misses | lateness p50 / p99 (median robot) | data age p50 / p99 (median robot) |");
    let _ = writeln!(s, "|---:|---:|---:|---:|---:|---|---|");
    for l in doc.loads {
        let _ = writeln!(
            s,
            "| {} | {:?} | {:.1} | {} | {} | {} / {} us | {} / {} us |",
            l.robots,
            l.rate_hz,
            l.connected_s,
            l.robot_ticks,
            l.deadline_misses,
            us(l.wake_lateness_p50_median_ns),
            us(l.wake_lateness_p99_median_ns),
            us(l.data_age_p50_median_ns),
            us(l.data_age_p99_median_ns)
        );
    }
    if !doc.notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for e in doc.notes {
            let _ = writeln!(s, "- {e}");
        }
    }
    if !doc.failures.is_empty() {
        let _ = writeln!(s, "\n## Cases that failed\n");
        for e in doc.failures {
            let _ = writeln!(s, "- {e}");
        }
    }
    s
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::case::tests::fields_in_order;

    fn oneway(transport: Transport, load: usize, p50_ns: u64) -> Measured {
        let key = Key::new(Metric::LatencyOneway, transport, WakeMode::Poll, 1, load, None);
        let mut h = NanosHistogram::default();
        h.record_n(p50_ns, 10);
        Measured { case: key.with(Figures::Percentiles(Summary::of(&h))), hist: Some(h) }
    }

    pub(crate) fn measured() -> Vec<Measured> {
        let tick = Case {
            metric: Metric::TickRate,
            transport: Transport::Covey,
            wake: WakeMode::Event,
            fanout: 1,
            load_robots: 0,
            rate_hz: None,
            figures: Figures::TickRate { steps: 1000, ticks_per_s: 833.0, robots: 20 },
        };
        let hundred = Case {
            figures: Figures::TickRate { steps: 200, ticks_per_s: 450.0, robots: 100 },
            ..tick.clone()
        };
        let fifty = Case {
            figures: Figures::TickRate { steps: 200, ticks_per_s: 900.0, robots: 50 },
            ..tick.clone()
        };
        vec![
            oneway(Transport::Covey, 0, 1100),
            oneway(Transport::Iceoryx2Raw, 0, 1000),
            oneway(Transport::Uds, 0, 2000),
            Measured { case: tick, hist: None },
            Measured { case: hundred, hist: None },
            // No rate is asked of 50 robots: no target.
            Measured { case: fifty, hist: None },
        ]
    }

    #[test]
    fn targets_are_checks_on_what_was_measured_with_both_figures() {
        let cases = measured();
        let t = targets(&cases, &[0]);
        let names: Vec<&str> = t.iter().map(|t| t.check.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "one-way p50, covey / iceoryx2-raw (poll) <= 1.15",
                "lockstep tick rate of 20 robot processes >= 2000 /s",
                "lockstep tick rate of 100 robot processes >= 400 /s"
            ],
            "only the targets whose two figures were measured"
        );
        let raw = &t[0];
        assert!(raw.check.ok, "1.10 is within 1.15: {raw:?}");
        assert!((raw.ratio() - 1.1).abs() < 0.01 && raw.check.measured.as_f64() == Some(raw.ratio()));
        assert_eq!(raw.check.limit.as_f64(), Some(1.15));
        assert_eq!(raw.check.detail, "load 0: covey 1.10 us, iceoryx2-raw 1.00 us");
        let tick = &t[1];
        assert!(!tick.check.ok && (tick.ratio() - 833.0 / 2000.0).abs() < 1e-12);
        assert_eq!((tick.covey, tick.baseline, tick.load_robots), (833.0, 2000.0, 0));
        let hundred = &t[2];
        assert!(hundred.check.ok && (hundred.ratio() - 450.0 / 400.0).abs() < 1e-12, "{hundred:?}");
        assert_eq!(
            fields_in_order(raw),
            ["name", "measured", "limit", "ok", "detail", "load_robots", "covey", "baseline"]
        );
    }
}
