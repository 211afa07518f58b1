//! Watching a run: [`Monitor`] reads the run once a look (beats, /proc of each beat's pid, the
//! supervisor's log, the graph) and builds a snapshot; the screen loop redraws it every second
//! and takes keys; `--once` takes two looks a beat apart (a rate needs two beats) and prints.

use crate::graph::GraphReader;
use crate::run::{EventLog, Run};
use crate::snapshot::{rate_between, Look, ProcessInput, RunFacts, Snapshot};
use crate::view::{draw, ViewState};
use crate::{SortKey, TopError};
use covey_node::clock::monotonic_ns;
use covey_node::heartbeat::Heartbeat;
use covey_node::{procfs, Mode};
use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often the screen is refreshed.
pub const REFRESH: Duration = Duration::from_secs(1);

/// A run being watched and what earlier looks left (each process's last beat and rate).
#[derive(Debug)]
pub struct Monitor {
    pub run: Run,
    events: EventLog,
    graph: Option<GraphReader>,
    last: BTreeMap<String, Heartbeat>,
    rates: BTreeMap<String, f64>,
}

impl Monitor {
    /// # Errors
    /// `target` is not a run (see [`Run::locate`]).
    pub fn attach(target: &str) -> Result<Monitor, TopError> {
        let run = Run::locate(target)?;
        Ok(Monitor {
            run,
            events: EventLog::default(),
            graph: None,
            last: BTreeMap::new(),
            rates: BTreeMap::new(),
        })
    }

    fn input(&mut self, name: String) -> ProcessInput {
        let beat = self.run.beat(&name);
        if let Some(b) = beat {
            match self.last.get(&name) {
                Some(old) if old.time_ns != b.time_ns => match rate_between(old, &b) {
                    Some(r) => {
                        self.rates.insert(name.clone(), r);
                    }
                    None => {
                        self.rates.remove(&name);
                    }
                },
                _ => {}
            }
            self.last.insert(name.clone(), b);
        }
        let pid = beat.map(|b| b.pid);
        ProcessInput {
            rate_hz: self.rates.get(&name).copied(),
            proc_state: pid.and_then(procfs::stat).map(|s| s.state),
            rss_kb: pid.and_then(procfs::statm).map(|m| m.resident_kb()),
            descriptors: pid.and_then(procfs::fd_count),
            beat,
            name,
        }
    }

    /// One look at the run.
    pub fn look(&mut self) -> Snapshot {
        let live = self.run.launcher_alive();
        if !live {
            self.graph = None;
        } else if self.graph.is_none() {
            self.graph = GraphReader::open(&self.run.spec.prefix(), self.run.scenario.robots());
        }
        let processes: Vec<ProcessInput> =
            self.run.process_names().into_iter().map(|n| self.input(n)).collect();
        self.events.update(&self.run.dir);
        let now_ns = monotonic_ns();
        let start_ns = self.run.start_ns();
        let graph = self.graph.as_mut().and_then(|g| g.newest().cloned());
        let run = RunFacts {
            folder: self.run.folder.display().to_string(),
            prefix: self.run.spec.prefix.clone(),
            mode: match self.run.spec.mode {
                Mode::Lockstep => "lockstep",
                Mode::Realtime => "realtime",
            }
            .to_string(),
            rate_hz: self.run.spec.rate.hz(),
            robots: self.run.scenario.robots(),
            live,
            elapsed_s: start_ns.filter(|&s| now_ns >= s).map(|s| (now_ns - s) as f64 * 1e-9),
            planned_s: self.run.planned_s(),
        };
        Snapshot::build(Look {
            run,
            now_ns,
            start_ns,
            processes: &processes,
            events: &self.events.events,
            graph: graph.as_ref(),
            region: self.run.scenario.region.vertices().iter().map(|p| [p.x, p.y]).collect(),
        })
    }

    /// Waits (at most `limit`) until every process that beat before has beaten again.
    fn wait_for_beats(&self, limit: Duration) {
        let until = Instant::now() + limit;
        while Instant::now() < until {
            let all_new = self.last.iter().all(|(name, old)| {
                self.run.beat(name).is_some_and(|b| b.time_ns != old.time_ns) || !procfs::alive(old.pid)
            });
            if all_new {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A look that has rates: a first look, then another once the processes have beaten again
    /// (only one look if the run is over).
    pub fn settled_look(&mut self) -> Snapshot {
        let first = self.look();
        if !first.run.live {
            return first;
        }
        self.wait_for_beats(REFRESH * 2 + REFRESH / 2);
        self.look()
    }
}

/// What a key does to the view; `true` to quit.
pub fn on_key(view: &mut ViewState, key: KeyEvent, rows: usize) -> bool {
    if key.kind == KeyEventKind::Release {
        return false;
    }
    let last = rows.saturating_sub(1);
    match key.code {
        KeyCode::Char('q') | KeyCode::Esc => return true,
        KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => return true,
        KeyCode::Right | KeyCode::Tab | KeyCode::Char('>') => view.sort = view.sort.next(),
        KeyCode::Left | KeyCode::BackTab | KeyCode::Char('<') => view.sort = view.sort.previous(),
        KeyCode::Char('r') => view.reversed = !view.reversed,
        KeyCode::Char('s') => *view = ViewState { sort: SortKey::default(), ..*view },
        KeyCode::Down | KeyCode::Char('j') => view.offset = (view.offset + 1).min(last),
        KeyCode::Up | KeyCode::Char('k') => view.offset = view.offset.saturating_sub(1),
        KeyCode::PageDown => view.offset = (view.offset + 10).min(last),
        KeyCode::PageUp => view.offset = view.offset.saturating_sub(10),
        KeyCode::Home => view.offset = 0,
        _ => {}
    }
    false
}

fn screen_loop(
    terminal: &mut ratatui::DefaultTerminal,
    monitor: &mut Monitor,
    stop: &AtomicBool,
) -> Result<(), TopError> {
    let mut view = ViewState::default();
    let mut snap = monitor.look();
    let mut next = Instant::now() + REFRESH;
    loop {
        terminal.draw(|f| draw(f, &snap, &view)).map_err(TopError::Terminal)?;
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        // At most a tenth of a second, so that a SIGTERM is seen soon.
        let wait = next.saturating_duration_since(Instant::now()).min(REFRESH / 10);
        if event::poll(wait).map_err(TopError::Terminal)? {
            if let Event::Key(key) = event::read().map_err(TopError::Terminal)? {
                if on_key(&mut view, key, snap.processes.len()) {
                    return Ok(());
                }
            }
        }
        if Instant::now() >= next {
            snap = monitor.look();
            next = Instant::now() + REFRESH;
        }
    }
}

/// The live screen on the terminal until q, Esc, Ctrl-C (a key in raw mode), SIGTERM or SIGHUP.
/// The terminal is restored on every way out (an error returned, or a panic: ratatui's hook
/// restores it before the message).
///
/// # Errors
/// `target` is not a run, or the terminal cannot be set up or drawn on.
pub fn interactive(target: &str) -> Result<(), TopError> {
    let mut monitor = Monitor::attach(target)?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP] {
        signal_hook::flag::register(signal, stop.clone()).map_err(TopError::Signals)?;
    }
    let mut terminal = ratatui::try_init().map_err(TopError::Terminal)?;
    let result = screen_loop(&mut terminal, &mut monitor, &stop);
    ratatui::try_restore().map_err(TopError::Terminal)?;
    result
}

/// One settled look at the run in `target`: JSON, or the screen drawn as text at `width` x
/// `height`.
///
/// # Errors
/// `target` is not a run.
pub fn once(target: &str, json: bool, width: u16, height: u16) -> Result<String, TopError> {
    let mut monitor = Monitor::attach(target)?;
    let snap = monitor.settled_look();
    Ok(if json {
        serde_json::to_string_pretty(&snap).expect("a snapshot serialises") + "\n"
    } else {
        crate::view::text(&snap, &ViewState::default(), width, height)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(code: KeyCode, modifiers: KeyModifiers) -> KeyEvent {
        KeyEvent::new(code, modifiers)
    }

    #[test]
    fn keys_quit_sort_reverse_and_scroll() {
        let mut v = ViewState::default();
        let none = KeyModifiers::NONE;
        assert!(on_key(&mut v, key(KeyCode::Char('q'), none), 5));
        assert!(on_key(&mut v, key(KeyCode::Esc, none), 5));
        assert!(on_key(&mut v, key(KeyCode::Char('c'), KeyModifiers::CONTROL), 5));
        assert!(!on_key(&mut v, key(KeyCode::Char('c'), none), 5), "c alone is not Ctrl-C");
        assert!(!on_key(&mut v, key(KeyCode::Right, none), 5));
        assert_eq!(v.sort, SortKey::Steps);
        on_key(&mut v, key(KeyCode::Left, none), 5);
        on_key(&mut v, key(KeyCode::Left, none), 5);
        assert_eq!(v.sort, SortKey::Incarnation);
        on_key(&mut v, key(KeyCode::Char('r'), none), 5);
        assert!(v.reversed);
        for _ in 0..9 {
            on_key(&mut v, key(KeyCode::Down, none), 5);
        }
        assert_eq!(v.offset, 4, "not past the last row");
        on_key(&mut v, key(KeyCode::PageUp, none), 5);
        assert_eq!(v.offset, 0);
        on_key(&mut v, key(KeyCode::Char('s'), none), 5);
        assert_eq!((v.sort, v.reversed), (SortKey::State, true));
    }
}
