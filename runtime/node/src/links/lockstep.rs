//! Lockstep's barrier: who is the last robot of a step, so that a step costs one wake-up of
//! discovery, one of the oracle and one of each robot, not one per announcement.
//!
//! A lockstep step k runs: every robot sends its measurement request for step k, publishes its
//! state of step k and then [announces](Announcer::announce_published_state) it. The announcement
//! counts the robot in the step's slot of a shared page; the one that completes the count (the
//! last live robot) asks the oracle to answer step k, which wakes the oracle and discovery. The
//! oracle answers every request it holds and marks step k answered; discovery, which has every
//! state of step k by then, builds the graph while the oracle answers, waits for that mark
//! (spinning first: it sleeps, and the mark wakes it, only if the oracle is slow) and publishes
//! graph k, which wakes each robot once: its neighbours' states and its measurement are already
//! there when it wakes.
//!
//! Two spins are there to be switched on where the machine is otherwise idle, and off by
//! default: on this VM a process woken onto a halted vCPU runs 70-80 us later, and at the end of
//! a step every robot is asleep, so the cores halt; but on a busy machine a yielding spinner
//! waits behind other processes' slices (docs/BENCHMARKS.md). With discovery's last-robot spin
//! on, the announcement that leaves one robot to come prompts discovery, which takes the states
//! that are in and spins for the last; with the oracle's linger on, the oracle spins after its
//! mark until discovery has woken the robots.
//!
//! Every wake-up is a futex in the page, one system call each: the robots sleep on the graphs
//! ([`Barrier::graph_signal`], [`Barrier::sleep_unless_signalled`]), so discovery's
//! [`Barrier::signal_graph`] wakes them all; the oracle and discovery sleep on the asks
//! ([`Barrier::ask_signal`], [`Barrier::sleep_unless_asked`]), so the last announcement wakes
//! both (discovery sleeps on [`Barrier::sleep_unless_prompted`] instead while its last-robot
//! spin is on); discovery sleeps on the oracle's marks while it waits for one
//! ([`Barrier::sleep_unless_answered`]). Across hosts discovery sleeps on its iceoryx2 event
//! instead, which the bridge notifies for each mirrored state and listens to as well.
//!
//! Discovery sets each step's expected count before the graph that lets robots reach it goes out
//! (a local robot reaches step k+1 only after graph k). Each slot's count carries the step it
//! counts, so a count never mixes two steps: four slots, by step modulo four, keep a late
//! announcement of step k out of the count of step k+1, and an announcement that comes before
//! discovery's expectation (a bridge's mirrored state of a host that is ahead) still counts. A robot
//! that dies before it announces leaves the count short: nobody is woken and discovery, asleep
//! with a timeout, finds the death by its liveness check, asks the oracle itself and goes on
//! without it.
//!
//! The page is one file in /dev/shm named with the run's prefix (removed with the run's other
//! resources). Its contents are atomics only; zero is a valid state (nothing counted, nothing
//! asked), so whichever process opens it first may create it.

use super::shm_page::{futex, futex_bitset, map, unmap, PAGE_LEN};
use super::{LinkError, Links, WakeNotifier};
use crate::transport::SHM_DIR;
use std::fs::OpenOptions;
use std::path::PathBuf;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

/// The page's layout (every field an atomic, so a zeroed file is a valid page).
#[repr(C)]
struct Page {
    /// Per step modulo [`SLOTS`]: how many robots announced, and how many discovery expects,
    /// each as `tag << 32 | count` with `tag` the step plus one (0: never set).
    arrived: [AtomicU64; SLOTS],
    expected: [AtomicU64; SLOTS],
    /// The newest step (plus one; 0: none) whose requests are all sent and that the oracle is
    /// asked to answer.
    asked: AtomicU64,
    /// The newest step (plus one) the oracle answered every request of.
    answered: AtomicU64,
    /// Counts the graphs discovery published; the robots sleep on it (a futex: 32 bits).
    graphs: AtomicU32,
    /// 1 while a recorder records the run: discovery then holds graph k until the recorder has
    /// taken graph k-1, so that the recorder's two-sample graph buffer never overflows.
    recorder: AtomicU32,
    /// The newest graph epoch (plus one; 0: none) the recorder took.
    recorded: AtomicU64,
    /// Counts the steps newly asked; the oracle sleeps on it (a futex), and so does discovery
    /// on one host (the ask is the last robot's announcement).
    asks: AtomicU32,
    /// Counts the oracle's marks; discovery sleeps on it while it waits for one.
    answers: AtomicU32,
    /// 1 while discovery may sleep on `answers`: only then does a mark cost the oracle a
    /// system call (discovery mostly catches it spinning).
    answer_waiter: AtomicU32,
    /// 1 if discovery sleeps on its iceoryx2 event rather than on `asks` (across hosts, where
    /// the bridge's mirrored states wake it there): the last announcement then notifies it.
    discovery_on_event: AtomicU32,
    /// Counts the announcements that leave one robot of a step to come, and the steps asked;
    /// discovery sleeps on it (a futex) while it waits for a step's states on one host.
    near: AtomicU32,
    /// 1 while discovery may sleep on `near`: only then does an announcement cost a system call.
    near_waiter: AtomicU32,
    /// Counts the graphs whose robots discovery has woken (after the wake-up's system call).
    graphs_woken: AtomicU32,
    /// `graphs_woken` when the newest step was asked (the oracle lingers until it changes).
    graphs_at_ask: AtomicU32,
}

const SLOTS: usize = 4;
/// `near_waiter`: discovery sleeps until the step is asked, or also until it is prompted.
const ASKED: u32 = 1;
const PROMPTED: u32 = 2;

/// A step's tag in its slot: the step plus one, in 32 bits (0 is a slot never set).
fn tag(step: u64) -> u64 {
    u64::from((step as u32).wrapping_add(1))
}
const _: () = assert!(std::mem::size_of::<Page>() as u64 <= PAGE_LEN);

/// The lockstep barrier page of a run, mapped into this process.
#[derive(Debug)]
pub struct Barrier {
    page: NonNull<Page>,
}

// SAFETY: the page holds atomics only, mapped shared for the life of the value.
#[allow(unsafe_code)]
unsafe impl Send for Barrier {}
#[allow(unsafe_code)]
unsafe impl Sync for Barrier {}

impl Barrier {
    /// The path of the barrier page of the run with iceoryx2 prefix `prefix`.
    pub fn path(prefix: &str) -> PathBuf {
        PathBuf::from(SHM_DIR).join(format!("{prefix}lockstep.barrier"))
    }

    /// Opens (or creates, zeroed) the page at `path`.
    ///
    /// # Errors
    /// The file cannot be created, sized or mapped.
    pub fn open(path: &std::path::Path) -> Result<Barrier, LinkError> {
        let fail =
            |e: std::io::Error| LinkError { what: "the lockstep barrier".into(), detail: e.to_string() };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(fail)?;
        if file.metadata().map_err(fail)?.len() < PAGE_LEN {
            file.set_len(PAGE_LEN).map_err(fail)?;
        }
        Ok(Barrier { page: map(&file).map_err(fail)? })
    }

    fn page(&self) -> &Page {
        // SAFETY: mapped for the life of `self`, and every field is an atomic.
        #[allow(unsafe_code)]
        unsafe {
            self.page.as_ref()
        }
    }

    /// Discovery: robots to expect at `step` (set before the graph of `step - 1` goes out, when
    /// no local robot can announce `step` yet).
    pub fn expect(&self, step: u64, robots: usize) {
        let slot = (step % SLOTS as u64) as usize;
        self.page().expected[slot].store(tag(step) << 32 | robots as u64, Ordering::SeqCst);
    }

    /// Counts one announcement of `step`; true for the one that completes the count discovery
    /// expects (none before it set one: it looks at the states itself then).
    pub fn arrive(&self, step: u64) -> bool {
        self.arrive_leaving(step) == Some(0)
    }

    /// Counts one announcement of `step`; how many announcements the step still expects after
    /// it (none if discovery has not set the step's count yet, or it is reached already).
    pub fn arrive_leaving(&self, step: u64) -> Option<u64> {
        let slot = (step % SLOTS as u64) as usize;
        let p = self.page();
        let mut seen = p.arrived[slot].load(Ordering::SeqCst);
        let now = loop {
            // A count of an older step in the slot starts again at this one.
            let next = if seen >> 32 == tag(step) { seen + 1 } else { tag(step) << 32 | 1 };
            match p.arrived[slot].compare_exchange_weak(seen, next, Ordering::SeqCst, Ordering::SeqCst) {
                Ok(_) => break next,
                Err(current) => seen = current,
            }
        };
        let expected = p.expected[slot].load(Ordering::SeqCst);
        if expected >> 32 != tag(step) || now > expected {
            return None;
        }
        Some(expected - now)
    }

    /// How many announcements `step` still expects (none if discovery has not set its count).
    pub fn left(&self, step: u64) -> Option<u64> {
        let slot = (step % SLOTS as u64) as usize;
        let p = self.page();
        let expected = p.expected[slot].load(Ordering::SeqCst);
        if expected >> 32 != tag(step) {
            return None;
        }
        let arrived = p.arrived[slot].load(Ordering::SeqCst);
        let counted = if arrived >> 32 == tag(step) { arrived & u64::from(u32::MAX) } else { 0 };
        Some((expected & u64::from(u32::MAX)).saturating_sub(counted))
    }

    /// One robot of a step is left to come: wakes discovery if it sleeps in
    /// [`Barrier::sleep_unless_prompted`] (it takes the states that are in and spins for the
    /// last); nothing otherwise.
    pub fn prompt_discovery(&self) {
        let p = self.page();
        if p.near_waiter.load(Ordering::SeqCst) == PROMPTED {
            p.near.fetch_add(1, Ordering::SeqCst);
            futex(&p.near, libc::FUTEX_WAKE, 1, None);
        }
    }

    /// The step is complete: wakes discovery if it sleeps on `near` (only while it spins for
    /// the last robot; otherwise it sleeps on the asks with the oracle).
    fn wake_discovery(&self) {
        let p = self.page();
        p.near.fetch_add(1, Ordering::SeqCst);
        if p.near_waiter.load(Ordering::SeqCst) != 0 {
            futex(&p.near, libc::FUTEX_WAKE, 1, None);
        }
    }

    /// Discovery on one host, before it looks at the states: the signal to sleep on if a step
    /// is not in.
    pub fn near_signal(&self) -> u32 {
        self.page().near.load(Ordering::SeqCst)
    }

    /// Discovery on one host, with states of the step missing: sleeps until a step is asked
    /// after `seen` (as [`Barrier::near_signal`] gave it before the look), or `limit` passes
    /// (then false).
    pub fn sleep_unless_near(&self, seen: u32, limit: Duration) -> bool {
        self.sleep_on_near(seen, limit, ASKED)
    }

    /// As [`Barrier::sleep_unless_near`], and an announcement that leaves one robot of a step to
    /// come ends the sleep too ([`Barrier::prompt_discovery`]).
    pub fn sleep_unless_prompted(&self, seen: u32, limit: Duration) -> bool {
        self.sleep_on_near(seen, limit, PROMPTED)
    }

    fn sleep_on_near(&self, seen: u32, limit: Duration, waiter: u32) -> bool {
        let p = self.page();
        // Set before the futex compares the word: a wake-up that saw it unset came before the
        // compare, which then returns at once (a prompt that saw it unset is only missed: the
        // step's ask wakes discovery then).
        p.near_waiter.store(waiter, Ordering::SeqCst);
        let woken = futex(&p.near, libc::FUTEX_WAIT, seen, Some(limit)) != Some(libc::ETIMEDOUT);
        p.near_waiter.store(0, Ordering::SeqCst);
        woken
    }

    /// Asks the oracle to answer `step` (every request of it is sent) and wakes whoever sleeps
    /// on the asks (the oracle; discovery on one host), in one system call; true if it was not
    /// asked yet (then only is anyone woken).
    pub fn ask(&self, step: u64) -> bool {
        let p = self.page();
        let new = p.asked.fetch_max(step + 1, Ordering::SeqCst) < step + 1;
        if new {
            // Graph `step` goes out only after the oracle's mark of it, so this is the count
            // before it.
            p.graphs_at_ask.store(p.graphs_woken.load(Ordering::SeqCst), Ordering::SeqCst);
            p.asks.fetch_add(1, Ordering::SeqCst);
            futex(&p.asks, libc::FUTEX_WAKE, i32::MAX as u32, None);
            self.wake_discovery();
        }
        new
    }

    /// The oracle, or discovery on one host, before it looks at what is asked or in: the
    /// signal to sleep on if nothing is.
    pub fn ask_signal(&self) -> u32 {
        self.page().asks.load(Ordering::SeqCst)
    }

    /// Sleeps until a step is asked after `seen` (as [`Barrier::ask_signal`] gave it before the
    /// look), or `limit` passes (then false).
    pub fn sleep_unless_asked(&self, seen: u32, limit: Duration) -> bool {
        futex(&self.page().asks, libc::FUTEX_WAIT, seen, Some(limit)) != Some(libc::ETIMEDOUT)
    }

    /// The oracle: the newest step asked (plus one; 0: none), read before taking the requests.
    pub fn asked(&self) -> u64 {
        self.page().asked.load(Ordering::SeqCst)
    }

    /// The oracle: every request up to the step `asked` (as [`Barrier::asked`] gave it) is
    /// answered. Wakes discovery if it sleeps in [`Barrier::sleep_unless_answered`].
    pub fn mark_answered(&self, asked: u64) {
        let p = self.page();
        p.answered.fetch_max(asked, Ordering::SeqCst);
        p.answers.fetch_add(1, Ordering::SeqCst);
        if p.answer_waiter.load(Ordering::SeqCst) != 0 {
            futex(&p.answers, libc::FUTEX_WAKE, 1, None);
        }
    }

    /// The oracle, after its mark: spins until discovery has woken the robots for the graph of
    /// the step asked last, or something new is asked, for at most `limit` (then false). Every
    /// robot is asleep then and discovery busy on the other core, so this core would halt, and
    /// on this VM a process woken onto a halted vCPU runs 70-80 us later, onto a busy one about
    /// 25 us later, onto its own within 1-2 us (docs/BENCHMARKS.md). Spinning until the wake-up
    /// is done (not merely signalled) keeps the core running while the robots are put on it.
    pub fn linger_until_graph(&self, limit: Duration) -> bool {
        if limit.is_zero() {
            return false;
        }
        let p = self.page();
        let (graphs, asks) = (p.graphs_at_ask.load(Ordering::SeqCst), p.asks.load(Ordering::SeqCst));
        let until = crate::clock::monotonic_ns() + limit.as_nanos() as u64;
        loop {
            if p.graphs_woken.load(Ordering::SeqCst) != graphs || p.asks.load(Ordering::SeqCst) != asks {
                return true;
            }
            if crate::clock::monotonic_ns() >= until {
                return false;
            }
            // Yields, not a bare spin: whatever else is runnable on this CPU goes first.
            std::thread::yield_now();
        }
    }

    /// How long the oracle lingers after its mark ([`Barrier::linger_until_graph`]):
    /// `COVEY_LOCKSTEP_LINGER_US` where the machine has two cores or more, else none. Off by
    /// default: on a busy machine a yielding oracle waits behind other processes' slices and the
    /// swarm slowed 2-3 times (docs/BENCHMARKS.md); for an idle machine, to be measured quiet.
    pub fn linger_limit() -> Duration {
        static LIMIT: std::sync::OnceLock<Duration> = std::sync::OnceLock::new();
        *LIMIT.get_or_init(|| {
            let us = std::env::var("COVEY_LOCKSTEP_LINGER_US").ok().and_then(|v| v.parse::<u64>().ok());
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            Duration::from_micros(if cores >= 2 { us.unwrap_or(0) } else { 0 })
        })
    }

    /// Discovery, before it looks for the oracle's mark: the signal to sleep on if it is not there.
    pub fn answer_signal(&self) -> u32 {
        self.page().answers.load(Ordering::SeqCst)
    }

    /// Discovery, with the mark it waits for not there: sleeps until the oracle marks after
    /// `seen` (as [`Barrier::answer_signal`] gave it before the look), or `limit` passes (then
    /// false).
    pub fn sleep_unless_answered(&self, seen: u32, limit: Duration) -> bool {
        let p = self.page();
        // Set before the futex compares the word: a mark that saw it unset came before the
        // compare, which then returns at once.
        p.answer_waiter.store(1, Ordering::SeqCst);
        let woken = futex(&p.answers, libc::FUTEX_WAIT, seen, Some(limit)) != Some(libc::ETIMEDOUT);
        p.answer_waiter.store(0, Ordering::SeqCst);
        woken
    }

    /// Whether the oracle answered every request of `step`.
    pub fn answered(&self, step: u64) -> bool {
        self.page().answered.load(Ordering::SeqCst) > step
    }

    /// Discovery, at start-up: whether it sleeps on its iceoryx2 event (across hosts) rather
    /// than on the asks.
    pub fn set_discovery_on_event(&self, on_event: bool) {
        self.page().discovery_on_event.store(u32::from(on_event), Ordering::SeqCst);
    }

    /// Whether the last announcement of a step must notify discovery's event.
    pub fn discovery_on_event(&self) -> bool {
        self.page().discovery_on_event.load(Ordering::SeqCst) != 0
    }

    /// The recorder, once subscribed and before the first robot publishes: graphs wait for it.
    pub fn attach_recorder(&self) {
        self.page().recorder.store(1, Ordering::SeqCst);
    }

    /// The recorder: it took the graph of epoch `epoch`.
    pub fn recorded(&self, epoch: u64) {
        self.page().recorded.fetch_max(epoch + 1, Ordering::SeqCst);
    }

    /// Discovery: whether graph `epoch` may go out as far as the recorder is concerned (no
    /// recorder, or it took every graph before `epoch`).
    pub fn recorder_ready_for(&self, epoch: u64) -> bool {
        let p = self.page();
        p.recorder.load(Ordering::SeqCst) == 0 || p.recorded.load(Ordering::SeqCst) >= epoch
    }

    /// Discovery, after a graph is published: wakes every robot asleep in
    /// [`Barrier::sleep_unless_signalled`], in one system call.
    pub fn signal_graph(&self) {
        let p = self.page();
        p.graphs.fetch_add(1, Ordering::SeqCst);
        futex(&p.graphs, libc::FUTEX_WAKE, i32::MAX as u32, None);
        p.graphs_woken.fetch_add(1, Ordering::SeqCst);
    }

    /// A robot, before it looks for a new graph: the signal to sleep on if it finds none.
    pub fn graph_signal(&self) -> u32 {
        self.page().graphs.load(Ordering::SeqCst)
    }

    /// A robot that found no new graph: sleeps until discovery signals one after `seen` (as
    /// [`Barrier::graph_signal`] gave it before the look), or `limit` passes. Returns at once
    /// if one was signalled since, so no signal is missed between the look and the sleep.
    /// False if it slept the whole `limit`.
    pub fn sleep_unless_signalled(&self, seen: u32, limit: Duration) -> bool {
        futex(&self.page().graphs, libc::FUTEX_WAIT, seen, Some(limit)) != Some(libc::ETIMEDOUT)
    }

    /// As [`Barrier::sleep_unless_signalled`], for robot `id`: a [nudge](Barrier::nudge) of `id`
    /// ends the sleep too (without a new graph).
    pub fn sleep_unless_signalled_as(&self, id: u32, seen: u32, limit: Duration) -> bool {
        let word = &self.page().graphs;
        // FUTEX_WAIT_BITSET's limit is a point on CLOCK_MONOTONIC; a graph's FUTEX_WAKE matches
        // every bit.
        let until = Duration::from_nanos(crate::clock::monotonic_ns()) + limit;
        futex_bitset(word, libc::FUTEX_WAIT_BITSET, seen, Some(until), robot_bit(id)) != Some(libc::ETIMEDOUT)
    }

    /// Wakes robot `id` (and the few others that share its bit, ids equal modulo 32) from
    /// [`Barrier::sleep_unless_signalled_as`], for it to look again without a new graph: a
    /// robot that subscribed to `id` late asks it so to hand over its history (a sleeping
    /// publisher sets up a new subscriber's connection only when it looks again).
    pub fn nudge(&self, id: u32) {
        futex_bitset(&self.page().graphs, libc::FUTEX_WAKE_BITSET, i32::MAX as u32, None, robot_bit(id));
    }
}

/// Robot `id`'s bit of a futex bitset.
fn robot_bit(id: u32) -> u32 {
    1 << (id % 32)
}

impl Drop for Barrier {
    fn drop(&mut self) {
        unmap(self.page);
    }
}

/// What a publisher of robot states does, in lockstep, after each state it publishes: a robot
/// for its own state, and a bridge for each remote robot's state it republishes locally.
#[derive(Debug)]
pub struct Announcer {
    barrier: Barrier,
    discovery: WakeNotifier,
}

impl Announcer {
    /// Opens the run's barrier and the notifier of discovery (the oracle sleeps on the barrier).
    ///
    /// # Errors
    /// The barrier or the event service cannot be opened.
    pub fn open(links: &Links) -> Result<Announcer, LinkError> {
        Ok(Announcer { barrier: links.lockstep_barrier()?, discovery: links.discovery_waker()? })
    }

    /// The run's barrier (a robot sleeps on its graph signal).
    pub fn barrier(&self) -> &Barrier {
        &self.barrier
    }

    /// Announces in lockstep a state of `step` just published (and, before it, the publisher's
    /// measurement request of `step`, if it makes one): counts it at the barrier and, if it is
    /// the last live robot's, asks the oracle to answer the step, which wakes the oracle (and
    /// discovery if it sleeps; across hosts discovery sleeps on its iceoryx2 event, which is
    /// notified then); the last but one prompts discovery (a system call only if it sleeps
    /// waiting for prompts).
    /// Every other announcement costs one atomic compare-and-swap and no system call.
    ///
    /// Call it after the state's `send` returned, never before: discovery takes the count as
    /// proof that every state of the step is in, and the oracle that every request is.
    pub fn announce_published_state(&self, step: u64) {
        match self.barrier.arrive_leaving(step) {
            Some(0) => {
                self.barrier.ask(step);
                if self.barrier.discovery_on_event() {
                    let _ = self.discovery.notify();
                }
            }
            // One robot left: its core is busy, the others asleep, so discovery wakes on a free
            // core, takes the states that are in and spins for the last one (a system call only
            // if discovery sleeps).
            Some(1) => self.barrier.prompt_discovery(),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests;
