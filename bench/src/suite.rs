//! `covey bench`: every case at every load, then the outputs.

mod messaging;

use crate::case::{Case, Figures, Key, Metric, Transport, WakeMode};
use crate::env::Env;
use crate::error::BenchError;
use crate::jitter::{self, Swarm};
use crate::latency::PingPongBudget;
use crate::load::{self, Load, LoadFacts};
use crate::report::{self, Measured};
use crate::schema::Target;
use crate::schema::{BenchJson, Cyclictest, Fanout, Jitter, Lockstep, Machine, Priorities, Settings};
use crate::stats::Summary;
use covey_node::counters::NanosHistogram;
use covey_node::rt::{self, RtApplied};
use covey_runtime::progress::Progress;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The loads of a full run.
pub const FULL_LOADS: [usize; 5] = [0, 20, 100, 200, 500];
/// The loads of a quick run.
pub const QUICK_LOADS: [usize; 2] = [0, 20];
/// The fan-out cases' publishing period.
pub const FANOUT_INTERVAL_NS: u64 = 1_000_000;
/// The jitter loops' rates.
pub const JITTER_RATES: [f64; 2] = [100.0, 1000.0];

/// What `covey bench` is asked for.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub out: PathBuf,
    pub quick: bool,
    /// Robot counts of the load swarms (0: idle); default by `quick`.
    pub loads: Option<Vec<usize>>,
    /// Apply affinity, SCHED_FIFO and mlockall where permitted.
    pub rt: bool,
    pub quiet: bool,
    /// The covey executable (peers and swarms are started from it).
    pub exe: PathBuf,
}

/// How much of everything.
#[derive(Clone, Debug)]
struct Plan {
    loads: Vec<usize>,
    ping: PingPongBudget,
    fanouts: Vec<u32>,
    fanout_samples: u64,
    jitter_seconds: f64,
    lockstep: Vec<(usize, f64)>,
}

impl Plan {
    fn of(o: &BenchOptions) -> Plan {
        let loads =
            o.loads
                .clone()
                .unwrap_or_else(|| if o.quick { QUICK_LOADS.to_vec() } else { FULL_LOADS.to_vec() });
        if o.quick {
            Plan {
                loads,
                ping: PingPongBudget { samples: 2_000, max_seconds: 0.3, warmup: 50 },
                fanouts: vec![6],
                fanout_samples: 200,
                jitter_seconds: 2.0,
                lockstep: vec![(20, 1.0)],
            }
        } else {
            Plan {
                loads,
                ping: PingPongBudget { samples: 50_000, max_seconds: 3.0, warmup: 500 },
                fanouts: vec![6, 12],
                fanout_samples: 2_000,
                jitter_seconds: 15.0,
                lockstep: vec![(20, 10.0), (100, 2.0)],
            }
        }
    }

    /// Progress units: one per case group.
    fn units(&self) -> u64 {
        let per_load = 5 + self.fanouts.len() as u64 * 8 + 1 + self.lockstep.len() as u64;
        per_load * self.loads.len() as u64
    }
}

/// The load rate for a swarm of `robots` (within the 20-50 Hz).
pub fn load_rate(robots: usize) -> f64 {
    if robots > 200 {
        20.0
    } else {
        50.0
    }
}

/// What a run produced.
#[derive(Debug)]
pub struct BenchOutcome {
    pub files: Vec<PathBuf>,
    pub cases: Vec<Measured>,
    pub targets: Vec<Target>,
    pub failures: Vec<String>,
}

impl BenchOptions {
    /// # Errors
    /// A setting is out of range or the output folder cannot be written.
    pub fn validate(&self) -> Result<(), BenchError> {
        if let Some(loads) = &self.loads {
            if loads.is_empty() {
                return Err(BenchError::BadSetting("--loads needs at least one robot count".into()));
            }
            if let Some(bad) = loads.iter().find(|&&n| n > 900) {
                return Err(BenchError::BadSetting(format!(
                    "--loads: {bad} robots is more than the 900 the bench supports"
                )));
            }
        }
        std::fs::create_dir_all(&self.out).map_err(BenchError::output(&self.out))?;
        let probe = self.out.join(".covey-bench-probe");
        std::fs::write(&probe, b"").map_err(BenchError::output(&self.out))?;
        let _ = std::fs::remove_file(&probe);
        if !crate::transport::socket_path_fits(&std::env::temp_dir()) {
            return Err(BenchError::BadSetting(
                "the temporary folder's path is too long for Unix sockets".into(),
            ));
        }
        Ok(())
    }
}

struct Runner<'a> {
    env: &'a Env,
    plan: Plan,
    cases: Vec<Measured>,
    failures: Vec<String>,
    /// What the reader of the figures should know (fan-out samples some receiver missed).
    notes: Vec<String>,
    settings: Vec<(String, RtApplied)>,
    progress: Progress,
    done: u64,
    quiet: bool,
}

impl Runner<'_> {
    fn step(&mut self) {
        self.done += 1;
        self.progress.set(self.done);
    }

    fn push(&mut self, key: Key, h: NanosHistogram) {
        let case = key.with(Figures::Percentiles(Summary::of(&h)));
        self.cases.push(Measured { case, hist: Some(h) });
    }

    /// Notes a failed case and goes on, unless the run was interrupted.
    fn outcome<T>(&mut self, what: &str, r: Result<T, BenchError>) -> Result<Option<T>, BenchError> {
        match r {
            Ok(v) => Ok(Some(v)),
            Err(BenchError::Interrupted) => Err(BenchError::Interrupted),
            Err(e) => {
                let msg = format!("{what}: {e}");
                if !self.quiet {
                    eprintln!("covey bench: {msg}");
                }
                self.failures.push(msg);
                Ok(None)
            }
        }
    }

    fn note(&mut self, role: String, applied: Option<RtApplied>) {
        if let Some(a) = applied {
            if !self.settings.iter().any(|(r, _)| *r == role) {
                self.settings.push((role, a));
            }
        }
    }

    fn timing(&mut self, load: usize, swarm: &Swarm) -> Result<(), BenchError> {
        let seconds = self.plan.jitter_seconds;
        let env = self.env;
        let cyclic = jitter::cyclictest_available();
        let (loops, cyc) = std::thread::scope(|s| {
            let cyc =
                cyclic.then(|| s.spawn(move || jitter::cyclictest(env, 1000, (seconds * 1000.0) as u64)));
            let loops = jitter::periodic(env, swarm, &JITTER_RATES, seconds);
            (loops, cyc.map(|h| h.join().unwrap_or(Err(BenchError::Interrupted))))
        });
        if let Some(results) = self.outcome(&format!("periodic loops at load {load}"), loops)? {
            for r in results {
                self.note(format!("robot loop {} Hz", r.rate_hz), r.covey.settings.clone());
                self.note(format!("bare thread {} Hz", r.rate_hz), r.bare.settings.clone());
                let rate = Some(r.rate_hz);
                self.push(
                    Key::new(Metric::Jitter, Transport::Covey, WakeMode::Timer, 1, load, rate),
                    r.covey.lateness,
                );
                self.push(
                    Key::new(Metric::Jitter, Transport::BareThread, WakeMode::Timer, 1, load, rate),
                    r.bare.lateness,
                );
                self.push(
                    Key::new(Metric::DataAge, Transport::Covey, WakeMode::Timer, 1, load, rate),
                    r.covey.data_age,
                );
            }
        }
        if let Some(c) = cyc {
            if let Some((h, _args)) = self.outcome(&format!("cyclictest at load {load}"), c)? {
                self.push(
                    Key::new(Metric::Jitter, Transport::Cyclictest, WakeMode::Timer, 1, load, Some(1000.0)),
                    h,
                );
            }
        }
        self.step();
        for (robots, seconds) in self.plan.lockstep.clone() {
            self.env.check()?;
            let r = load::lockstep(self.env, robots, seconds);
            if let Some(t) =
                self.outcome(&format!("lockstep tick rate of {robots} robots at load {load}"), r)?
            {
                let case = Case {
                    metric: Metric::TickRate,
                    transport: Transport::Covey,
                    wake: WakeMode::Event,
                    fanout: 1,
                    load_robots: load,
                    rate_hz: None,
                    figures: Figures::TickRate {
                        ticks_per_s: t.ticks_per_s,
                        robots: t.robots,
                        steps: t.steps,
                    },
                };
                self.cases.push(Measured { case, hist: None });
            }
            self.step();
        }
        Ok(())
    }

    fn at_load(&mut self, load: usize) -> Result<Option<LoadFacts>, BenchError> {
        let running = if load > 0 {
            if !self.quiet {
                eprintln!(
                    "covey bench: starting a realtime swarm of {load} robots at {} Hz",
                    load_rate(load)
                );
            }
            match self
                .outcome(&format!("load of {load} robots"), Load::start(self.env, load, load_rate(load)))?
            {
                Some(l) => Some(l),
                None => return Ok(None),
            }
        } else {
            None
        };
        let own = self.env.prefix();
        let swarm = match &running {
            Some(l) => Swarm { prefix: l.prefix.clone(), robots: load, rate_hz: l.rate_hz },
            None => Swarm { prefix: own.clone(), robots: 0, rate_hz: load_rate(20) },
        };
        let r = self.messaging(load).and_then(|()| self.timing(load, &swarm));
        self.env.release(&own);
        let facts = running.map(Load::stop);
        r.map(|()| facts)
    }
}

/// Measures every case of the bench (idle and under each load) and writes the outputs into
/// `opts.out`.
///
/// # Errors
/// Bad settings, an unwritable output folder, an interruption, or outputs that cannot be written.
pub fn measure_all(opts: &BenchOptions) -> Result<BenchOutcome, BenchError> {
    opts.validate()?;
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| BenchError::Spawn { what: "the signal handlers".into(), source: e })?;
    }
    let swept = covey_node::transport::sweep_stale_runs();
    let machine = Machine::now();
    let env = Env::new(opts.exe.clone(), opts.rt, stop)?;
    let plan = Plan::of(opts);
    let units = plan.units();
    let mut runner = Runner {
        env: &env,
        plan: plan.clone(),
        cases: Vec::new(),
        failures: Vec::new(),
        notes: Vec::new(),
        settings: Vec::new(),
        progress: Progress::new("covey bench", units, opts.quiet),
        done: 0,
        quiet: opts.quiet,
    };
    let main_applied = rt::apply(&covey_node::rt::RtSettings { lock_memory: opts.rt, ..Default::default() });
    runner.note("bench process".into(), Some(main_applied.clone()));
    let mut loads = Vec::new();
    for &load in &plan.loads {
        if let Some(f) = runner.at_load(load)? {
            loads.push(f);
        }
    }
    runner.progress.finish();
    env.cleanup();
    let settings = settings(opts, &plan, &runner, &main_applied, swept);
    let targets = report::targets(&runner.cases, &plan.loads);
    let doc = BenchJson {
        covey_version: env!("CARGO_PKG_VERSION"),
        command: "bench",
        cases: runner.cases.iter().map(|m| &m.case).collect(),
        machine: &machine,
        settings: &settings,
        loads: &loads,
        targets: &targets,
        failures: &runner.failures,
        notes: &runner.notes,
    };
    let mut files = report::write(&opts.out, &doc, &runner.cases)?;
    let png = opts.out.join("percentiles.png");
    crate::plot::percentile_plot(&png, &runner.cases, &plan.loads)?;
    files.push(png);
    Ok(BenchOutcome { files, cases: runner.cases, targets, failures: runner.failures })
}

fn settings(
    opts: &BenchOptions,
    plan: &Plan,
    runner: &Runner<'_>,
    main: &RtApplied,
    swept: usize,
) -> Settings {
    let cyclictest = if jitter::cyclictest_available() {
        Cyclictest {
            available: true,
            args: Some("-q -i 1000 -l <n> -h 20000 (and -m -p 80 with real-time settings)".into()),
            skipped: None,
        }
    } else {
        Cyclictest {
            available: false,
            args: None,
            skipped: Some("cyclictest is not on PATH (Debian package rt-tests)".into()),
        }
    };
    let all_locked = runner.settings.iter().all(|(_, a)| a.memory_locked);
    let fifo = runner.settings.iter().any(|(_, a)| a.scheduler.starts_with("SCHED_FIFO"));
    let summary = if opts.rt {
        format!(
            "real-time settings requested: messaging endpoints pinned to one CPU each (sender / receiver), SCHED_OTHER; periodic loops SCHED_FIFO {}; mlockall everywhere. Took effect: SCHED_FIFO {}, memory locked in every process {}.",
            crate::env::FIFO_LEVEL,
            if fifo { "yes" } else { "no" },
            if all_locked { "yes" } else { "no" }
        )
    } else {
        "no real-time settings requested (--no-rt): SCHED_OTHER, no affinity, no mlockall".to_string()
    };
    Settings {
        quick: opts.quick,
        loads: plan.loads.clone(),
        load_rates_hz: plan.loads.iter().map(|&n| (n > 0).then(|| load_rate(n))).collect(),
        ping_pong: plan.ping,
        fanout: Fanout {
            receivers: plan.fanouts.clone(),
            samples: plan.fanout_samples,
            interval_ns: FANOUT_INTERVAL_NS,
        },
        jitter: Jitter {
            rates_hz: JITTER_RATES.to_vec(),
            seconds: plan.jitter_seconds,
            neighbours: jitter::NEIGHBOURS,
            coordinated_omission_corrected: true,
        },
        lockstep: plan
            .lockstep
            .iter()
            .map(|&(robots, simulated_seconds)| Lockstep { robots, simulated_seconds })
            .collect(),
        payload_bytes: crate::payload::WIRE_BYTES,
        rt_requested: opts.rt,
        summary,
        scheduler: main.scheduler.clone(),
        affinity: main.cpus.clone(),
        mlockall: main.memory_locked,
        priorities: Priorities {
            periodic_loops: if opts.rt {
                format!("SCHED_FIFO {}", crate::env::FIFO_LEVEL)
            } else {
                "inherited".into()
            },
            messaging: "inherited (SCHED_OTHER)".into(),
        },
        applied: runner.settings.iter().cloned().collect(),
        cyclictest,
        stale_resources_swept: swept,
    }
}
