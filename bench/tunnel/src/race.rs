//! `covey-tunnel-bench wake-race [--rounds N] [--burst B] [--threads T]`: the tunnel's lost
//! wake-ups, apart from the tunnel. T threads share one notifier of a process-local
//! (`local_threadsafe`) event, as the Zenoh carrier shares the tunnel's wake handle among the
//! callbacks of every arrival, and notify it in bursts of B each; the main thread waits on a
//! WaitSet with the event's listener attached and drains it, as the tunnel's loop does. A wait
//! that ran into its 20 ms timeout although notifications were sent before it began and not
//! drained yet slept through them: a lost wake-up. Prints the count; exits 0 either way (it
//! measures iceoryx2, it does not test covey).

use crate::args::Args;
use crate::error::Error;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Timeouts in one round after which the round is given up (a notification never counted).
const GIVE_UP: u32 = 50;

pub fn main(argv: &[String]) -> Result<(), Error> {
    let a = Args::parse(argv, &["rounds", "burst", "threads"])?;
    let rounds: u64 = a.number("rounds", 20_000)?;
    let burst: u64 = a.number("burst", 4)?;
    let threads: u64 = a.number("threads", 1)?;
    if rounds == 0 || burst == 0 || threads == 0 {
        return Err(Error::Usage("--rounds, --burst and --threads must be at least 1".into()));
    }
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<local_threadsafe::Service>()
        .map_err(Error::setup("the node"))?;
    let name = ServiceName::new(&format!("covey/wake-race/{}", std::process::id()))
        .map_err(Error::setup("the service name"))?;
    let service = node.service_builder(&name).event().create().map_err(Error::setup("the event"))?;
    let listener = service.listener_builder().create().map_err(Error::setup("the listener"))?;
    // One notifier, shared by the sending threads as the carrier shares its wake handle.
    let notifier = Arc::new(service.notifier_builder().create().map_err(Error::setup("the notifier"))?);
    let (go, sent) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let senders: Vec<_> = (0..threads)
        .map(|_| {
            let (go_t, sent_t, n) = (Arc::clone(&go), Arc::clone(&sent), Arc::clone(&notifier));
            std::thread::spawn(move || {
                for r in 1..=rounds {
                    while go_t.load(Ordering::Acquire) < r {
                        std::hint::spin_loop();
                    }
                    for _ in 0..burst {
                        let _ = n.notify();
                        sent_t.fetch_add(1, Ordering::AcqRel);
                    }
                }
            })
        })
        .collect();
    let ws = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(Error::setup("the wait set"))?;
    let guard = ws.attach_notification(&listener).map_err(Error::setup("the listener's attachment"))?;
    let (mut received, mut lost, mut abandoned) = (0u64, 0u64, 0u64);
    for r in 1..=rounds {
        go.store(r, Ordering::Release);
        let mut timeouts = 0;
        while received < r * burst * threads && timeouts < GIVE_UP {
            let before = sent.load(Ordering::Acquire);
            let mut woke = false;
            ws.wait_and_process_once_with_timeout(
                |_| {
                    woke = true;
                    CallbackProgression::Continue
                },
                Duration::from_millis(20),
            )
            .map_err(Error::setup("the wait"))?;
            if !woke {
                timeouts += 1;
                lost += u64::from(before > received);
            }
            received += listener.try_wait(|_| {}).map_err(Error::setup("the drain"))?;
        }
        if timeouts == GIVE_UP {
            abandoned += 1;
            received = sent.load(Ordering::Acquire);
        }
    }
    drop(guard);
    for t in senders {
        let _ = t.join();
    }
    println!(
        "{rounds} rounds of {burst} notifications from each of {threads} threads: {lost} waits \
         slept through notifications sent before them (woken only by the 20 ms timeout); \
         {abandoned} rounds given up"
    );
    Ok(())
}
