//! Time for the processes: CLOCK_MONOTONIC in nanoseconds (comparable across processes on one
//! machine) and a periodic loop on absolute deadlines (clock_nanosleep with TIMER_ABSTIME, so a
//! late wake-up does not shift the following deadlines).

use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

/// Now on CLOCK_MONOTONIC, in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC is always available");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (returns at once if it passed).
pub fn sleep_until(deadline_ns: u64) {
    let ts = TimeSpec::new((deadline_ns / 1_000_000_000) as i64, (deadline_ns % 1_000_000_000) as i64);
    // EINTR (a signal) just ends the sleep early; the caller checks the time and its flags.
    let _ = clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts);
}

/// A periodic schedule: tick j is due at `start + j * period`.
#[derive(Debug, Clone, Copy)]
pub struct Periodic {
    pub start_ns: u64,
    pub period_ns: u64,
}

impl Periodic {
    pub fn deadline(&self, tick: u64) -> u64 {
        self.start_ns + tick * self.period_ns
    }

    /// Sleeps until tick `tick` is due; returns how late the wake-up was, in nanoseconds.
    pub fn wait(&self, tick: u64) -> u64 {
        let d = self.deadline(tick);
        sleep_until(d);
        monotonic_ns().saturating_sub(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_moves_forward_and_sleeps_reach_their_deadline() {
        let a = monotonic_ns();
        let p = Periodic { start_ns: a, period_ns: 2_000_000 };
        for tick in 1..=3 {
            p.wait(tick);
            assert!(monotonic_ns() >= p.deadline(tick), "woke before the deadline of tick {tick}");
        }
        // A deadline in the past returns at once with the lateness.
        assert!(p.wait(0) >= 6_000_000);
    }
}
