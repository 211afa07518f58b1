//! `covey capacity`: how many robots at what rate this machine carries within a budget. Realtime
//! swarms of growing size and rate, one per cell of a robots x rate grid, each launched through
//! covey-runtime's launcher and judged against the budget ([`grid::Budget`]); a row (one robot
//! count) stops at its first failing rate. Writes `capacity.json`, `capacity.md` and
//! `capacity.png` (the grid coloured by verdict). Ctrl-C ends the running cell, keeps what was
//! measured and writes the outputs.

pub mod cell;
mod cpu;
pub mod figure;
pub mod grid;
pub mod phases;
pub mod report;

use cell::{CellError, CellSettings};
use covey_node::check::Check;
use grid::{Budget, Verdict, Verdicts};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The default robot counts.
pub const ROBOTS: [usize; 6] = [20, 50, 100, 200, 500, 1000];
/// The default rates, Hz.
pub const RATES_HZ: [f64; 4] = [10.0, 20.0, 50.0, 100.0];
/// The default seconds of each cell.
pub const SECONDS: f64 = 10.0;

/// What to sweep and where to write.
#[derive(Clone, Debug)]
pub struct CapacityOptions {
    pub robots: Vec<usize>,
    pub rates_hz: Vec<f64>,
    pub seconds: f64,
    pub budget: Budget,
    pub fifo: bool,
    pub lock_memory: bool,
    /// Keep each cell's whole run folder (default: only its summary.json and processes.csv).
    pub keep_runs: bool,
    pub out: PathBuf,
    pub exe: PathBuf,
    pub quiet: bool,
}

/// Why the sweep could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum CapacityError {
    /// A flag is out of range.
    #[error("{0}")]
    BadSetting(String),
    #[error("cannot write {}: {source}", path.display())]
    Output { path: PathBuf, source: std::io::Error },
    #[error("cannot draw the capacity figure: {0}")]
    Plot(String),
}

impl CapacityError {
    pub fn is_bad_input(&self) -> bool {
        matches!(self, CapacityError::BadSetting(_))
    }
}

impl CapacityOptions {
    /// # Errors
    /// The first setting out of range, as a sentence naming its flag.
    pub fn validate(&self) -> Result<(), CapacityError> {
        let bad = |m: String| Err(CapacityError::BadSetting(m));
        if self.robots.is_empty() || self.rates_hz.is_empty() {
            return bad("--robots and --rates need at least one value each".into());
        }
        if let Some(n) = self.robots.iter().find(|&&n| n == 0) {
            return bad(format!("--robots: {n} robots is not a swarm"));
        }
        if let Some(hz) = self.rates_hz.iter().find(|&&hz| covey_node::spec::Period::from_hz(hz).is_err()) {
            return bad(format!(
                "--rates: {hz} Hz is not a loop rate (above 0, at most {} Hz)",
                covey_node::spec::Period::MAX_HZ
            ));
        }
        let strictly_rising = |v: &[f64]| v.windows(2).all(|w| w[0] < w[1]);
        if !strictly_rising(&self.rates_hz)
            || !strictly_rising(&self.robots.iter().map(|&n| n as f64).collect::<Vec<_>>())
        {
            return bad(
                "--robots and --rates must each rise strictly (a row stops at its first failure)".into()
            );
        }
        if !(self.seconds.is_finite() && self.seconds >= 1.0 && self.seconds <= 3600.0) {
            return bad(format!("--seconds: {} is not from 1 to 3600", self.seconds));
        }
        if let Some(n) = self.robots.iter().find(|&&n| cell::scenario_of(n, self.seconds).is_err()) {
            let why = cell::scenario_of(*n, self.seconds).err().unwrap_or_default();
            return bad(format!("--robots: {n}: {why}"));
        }
        self.budget.validate().map_err(CapacityError::BadSetting)
    }
}

/// One judged (or skipped) cell.
#[derive(Debug)]
pub struct CellOutcome {
    pub robots: usize,
    pub rate_hz: f64,
    pub verdict: Verdict,
    pub checks: Vec<Check>,
    pub measured: Option<cell::Measured>,
    /// Why it failed without figures, or why it was not run.
    pub note: Option<String>,
    pub wall_s: Option<f64>,
}

/// The whole sweep.
#[derive(Debug)]
pub struct Sweep {
    pub opts: CapacityOptions,
    pub machine: crate::schema::Machine,
    pub loadavg_end: String,
    pub cells: Vec<CellOutcome>,
    pub interrupted: bool,
    pub files: Vec<PathBuf>,
}

/// The checks of a cell that ran: the budget's, and that every process ended well.
fn judge(opts: &CapacityOptions, robots: usize, rate_hz: f64, m: &cell::Measured) -> Vec<Check> {
    let period_ns = (1e9 / rate_hz).round() as u64;
    let mut checks = opts.budget.checks(&m.judged(), period_ns);
    checks.push(Check::new(
        "every process ended well",
        m.failed_processes.len(),
        0u64,
        m.failed_processes.is_empty() && m.robots_reporting == robots,
        format!(
            "{} of {robots} robots reported their counters; failed: {}",
            m.robots_reporting,
            if m.failed_processes.is_empty() { "none".to_string() } else { m.failed_processes.join(", ") }
        ),
    ));
    checks
}

fn progress(opts: &CapacityOptions, total: usize) -> Option<ProgressBar> {
    (!opts.quiet && std::io::stderr().is_terminal()).then(|| {
        let bar = ProgressBar::new(total as u64);
        bar.set_style(
            ProgressStyle::with_template("covey capacity [{bar:30}] {pos}/{len} cells, {elapsed} {msg}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        bar.enable_steady_tick(std::time::Duration::from_millis(500));
        bar
    })
}

/// Runs the sweep and writes its outputs into `opts.out`.
///
/// # Errors
/// A bad setting (nothing is run), or the outputs cannot be written.
pub fn sweep(opts: &CapacityOptions) -> Result<Sweep, CapacityError> {
    opts.validate()?;
    let out_err = |path: &std::path::Path| {
        let path = path.to_path_buf();
        move |source| CapacityError::Output { path, source }
    };
    std::fs::create_dir_all(&opts.out).map_err(out_err(&opts.out))?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        let _ = signal_hook::flag::register(sig, Arc::clone(&stop));
    }
    let machine = crate::schema::Machine::now();
    let settings = CellSettings {
        seconds: opts.seconds,
        fifo: opts.fifo,
        lock_memory: opts.lock_memory,
        exe: opts.exe.clone(),
    };
    let order = grid::order(&opts.robots, &opts.rates_hz);
    let mut verdicts = Verdicts::new(opts.robots.len(), opts.rates_hz.len());
    let mut outcomes: Vec<Option<CellOutcome>> = (0..order.len()).map(|_| None).collect();
    let bar = progress(opts, order.len());
    let say = |line: String| match &bar {
        Some(b) => b.println(line),
        None if !opts.quiet => eprintln!("{line}"),
        None => {}
    };
    for (i, &(r, c)) in order.iter().enumerate() {
        if let Some(b) = &bar {
            b.set_position(i as u64);
        }
        if !verdicts.should_run(r, c) || stop.load(Ordering::Relaxed) {
            continue;
        }
        let (robots, rate_hz) = (opts.robots[r], opts.rates_hz[c]);
        if let Some(b) = &bar {
            b.set_message(format!("{robots} robots x {rate_hz} Hz"));
        }
        let folder = opts.out.join("runs").join(format!("r{robots}-{rate_hz}hz"));
        let label = format!("{robots} x {rate_hz} Hz");
        let result = cell::run(&settings, robots, rate_hz, &folder, &label);
        let outcome = match result {
            Ok(run) => {
                let checks = judge(opts, robots, rate_hz, &run.measured);
                let verdict = if run.interrupted || stop.load(Ordering::Relaxed) {
                    Verdict::Interrupted
                } else if checks.iter().all(|c| c.ok) {
                    Verdict::Holds
                } else {
                    Verdict::Fails
                };
                if !opts.keep_runs {
                    report::prune(&run.folder);
                }
                CellOutcome {
                    robots,
                    rate_hz,
                    verdict,
                    checks,
                    measured: Some(run.measured),
                    note: None,
                    wall_s: Some(run.wall_s),
                }
            }
            Err(e) => {
                let verdict = if matches!(e, CellError::Interrupted) || stop.load(Ordering::Relaxed) {
                    Verdict::Interrupted
                } else {
                    Verdict::Fails
                };
                CellOutcome {
                    robots,
                    rate_hz,
                    verdict,
                    checks: Vec::new(),
                    measured: None,
                    note: Some(e.to_string()),
                    wall_s: None,
                }
            }
        };
        say(report::progress_line(&outcome));
        verdicts.set(r, c, outcome.verdict);
        outcomes[i] = Some(outcome);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let interrupted = stop.load(Ordering::Relaxed)
        || verdicts.cells.iter().flatten().any(|v| *v == Some(Verdict::Interrupted));
    verdicts.close();
    let cells: Vec<CellOutcome> = order
        .iter()
        .zip(outcomes)
        .map(|(&(r, c), o)| {
            o.unwrap_or_else(|| {
                let verdict = verdicts.cells[r][c].unwrap_or(Verdict::Skipped);
                CellOutcome {
                    robots: opts.robots[r],
                    rate_hz: opts.rates_hz[c],
                    verdict,
                    checks: Vec::new(),
                    measured: None,
                    note: Some(match verdict {
                        Verdict::Interrupted => "not run: the sweep was interrupted".to_string(),
                        _ => "not run: a lower rate of this row failed".to_string(),
                    }),
                    wall_s: None,
                }
            })
        })
        .collect();
    let mut sweep = Sweep {
        opts: opts.clone(),
        machine,
        loadavg_end: covey_node::procfs::loadavg().unwrap_or_default(),
        cells,
        interrupted,
        files: Vec::new(),
    };
    sweep.files = report::write_all(&sweep)?;
    let png = sweep.opts.out.join("capacity.png");
    figure::draw(&png, &sweep)?;
    sweep.files.push(png);
    Ok(sweep)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> CapacityOptions {
        CapacityOptions {
            robots: ROBOTS.to_vec(),
            rates_hz: RATES_HZ.to_vec(),
            seconds: SECONDS,
            budget: Budget::default(),
            fifo: true,
            lock_memory: false,
            keep_runs: false,
            out: PathBuf::from("/tmp/unused"),
            exe: PathBuf::from("/bin/false"),
            quiet: true,
        }
    }

    #[test]
    fn the_defaults_are_valid_and_each_bad_setting_is_named() {
        assert!(opts().validate().is_ok());
        let refused = |o: CapacityOptions, flag: &str| {
            let e = o.validate().expect_err(flag);
            assert!(e.is_bad_input() && e.to_string().contains(flag), "{e}");
        };
        refused(CapacityOptions { robots: vec![], ..opts() }, "--robots");
        refused(CapacityOptions { robots: vec![0, 20], ..opts() }, "--robots: 0");
        refused(CapacityOptions { robots: vec![50, 20], ..opts() }, "rise strictly");
        refused(CapacityOptions { rates_hz: vec![10.0, 10.0], ..opts() }, "rise strictly");
        refused(CapacityOptions { rates_hz: vec![-5.0], ..opts() }, "--rates: -5 Hz");
        refused(CapacityOptions { rates_hz: vec![f64::NAN], ..opts() }, "--rates");
        refused(CapacityOptions { seconds: 0.5, ..opts() }, "--seconds");
        refused(CapacityOptions { robots: vec![2_000_000], ..opts() }, "--robots: 2000000");
        let budget = Budget { max_unmeasured_ratio: 2.0, ..Budget::default() };
        refused(CapacityOptions { budget, ..opts() }, "--max-unmeasured-pct");
    }
}
