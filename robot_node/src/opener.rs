//! The thread that opens and closes a robot's subscriptions, so that their cost (milliseconds,
//! far more when hundreds of processes open at once, and the allocations that come with it)
//! never falls on the control loop.
//!
//! It talks to the loop through three bounded crossbeam channels made at start-up, each of
//! [`LINK_CAPACITY`]: sending and receiving on them without waiting (`try_send`, `try_recv`)
//! allocates nothing on the control thread.

use covey_node::clock::monotonic_ns;
use covey_node::links::{LinkError, Links, StateSubscriber};
use covey_wire::MAX_DEGREE;
use crossbeam_channel::{bounded, select_biased, Receiver, Sender, TrySendError};
use iceoryx2::port::update_connections::UpdateConnections;
use std::sync::Arc;

/// Subscriptions a robot holds at most: its current neighbours (at most the wire's
/// [`MAX_DEGREE`]) and those of the last steps it has not yet dropped.
pub const LINK_CAPACITY: usize = 2 * MAX_DEGREE;

/// A subscription opened by the opener thread.
pub struct Opened {
    pub id: u32,
    pub subscriber: Result<StateSubscriber, LinkError>,
    /// How long opening it took.
    pub took_ns: u64,
}

/// The loop's side of the opener thread; dropping it ends the thread.
pub struct Opener {
    /// Robot ids to subscribe to (`None` once dropped).
    asked: Option<Sender<u32>>,
    /// Subscriptions to close.
    retired: Option<Sender<StateSubscriber>>,
    /// Subscriptions opened (or failed).
    done: Option<Receiver<Opened>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Opener {
    /// Starts the thread; it opens through `links` and ends when the opener is dropped.
    ///
    /// # Errors
    /// The thread cannot be started.
    pub fn spawn(links: Arc<Links>) -> std::io::Result<Self> {
        let (asked, ask_rx) = bounded(LINK_CAPACITY);
        let (retired, retire_rx) = bounded(LINK_CAPACITY);
        let (done_tx, done) = bounded(LINK_CAPACITY);
        let thread = std::thread::Builder::new()
            .name("subscription-opener".into())
            .spawn(move || open_loop(&ask_rx, &retire_rx, &done_tx, &links))?;
        Ok(Opener { asked: Some(asked), retired: Some(retired), done: Some(done), thread: Some(thread) })
    }

    /// Asks for a subscription to `id`; false if the mailbox is full.
    pub fn ask(&self, id: u32) -> bool {
        self.asked.as_ref().is_some_and(|a| a.try_send(id).is_ok())
    }

    /// A subscription the thread has finished, if any (never waits).
    pub fn take_done(&self) -> Option<Opened> {
        self.done.as_ref()?.try_recv().ok()
    }

    /// Hands `subscriber` to the thread to close (closing one touches shared memory and may
    /// allocate); with the mailbox full it is closed here.
    pub fn retire(&self, subscriber: StateSubscriber) {
        let Some(retired) = &self.retired else { return };
        if let Err(TrySendError::Full(s) | TrySendError::Disconnected(s)) = retired.try_send(subscriber) {
            drop(s);
        }
    }
}

/// Closes what is retired before opening what is asked (closing frees shared memory and
/// descriptors); ends when the loop's side is dropped.
fn open_loop(
    asked: &Receiver<u32>,
    retired: &Receiver<StateSubscriber>,
    done: &Sender<Opened>,
    links: &Links,
) {
    loop {
        let id = select_biased! {
            recv(retired) -> old => match old {
                Ok(old) => { drop(old); continue; }
                Err(_) => return,
            },
            recv(asked) -> id => match id {
                Ok(id) => id,
                Err(_) => return,
            },
        };
        let started = monotonic_ns();
        let subscriber = links.state_subscriber(id);
        if let Ok(s) = &subscriber {
            // Connects to the publisher here, not in the control loop's first receive.
            let _ = s.update_connections();
        }
        let took_ns = monotonic_ns() - started;
        if done.send(Opened { id, subscriber, took_ns }).is_err() {
            return;
        }
    }
}

impl Drop for Opener {
    fn drop(&mut self) {
        // Disconnects every mailbox: the thread closes what was retired, then ends (and never
        // waits on a full `done`).
        drop((self.asked.take(), self.retired.take(), self.done.take()));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl std::fmt::Debug for Opener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Opener")
    }
}
