//! The messaging cases of one load: ping-pong and fan-out over every transport, covey and bare
//! iceoryx2 side by side in alternating halves.

use super::{Runner, FANOUT_INTERVAL_NS};
use crate::case::{Key, Metric, Transport, WakeMode};
use crate::env::Env;
use crate::error::BenchError;
use crate::latency::{self, PingPongBudget};

impl Runner<'_> {
    pub(super) fn messaging(&mut self, load: usize) -> Result<(), BenchError> {
        let budget = self.plan.ping;
        let half = PingPongBudget {
            samples: budget.samples.div_ceil(2),
            max_seconds: budget.max_seconds / 2.0,
            warmup: budget.warmup,
        };
        for wake in [WakeMode::Poll, WakeMode::Event] {
            let [covey, raw] = self.paired(
                |t, env| latency::ping_pong(env, t, wake, half),
                merge_ping,
                |t| format!("ping-pong over {} ({}) at load {load}", t.label(), wake.label()),
            )?;
            for (transport, p) in [(Transport::Covey, covey), (Transport::Iceoryx2Raw, raw)] {
                if let Some(p) = p {
                    self.ping_pong_case(transport, wake, load, p);
                }
            }
        }
        self.step();
        self.step();
        for transport in [Transport::Uds, Transport::Udp, Transport::Crossbeam] {
            for wake in [WakeMode::Poll, WakeMode::Event] {
                self.env.check()?;
                let what = format!("ping-pong over {} ({}) at load {load}", transport.label(), wake.label());
                let r = if transport == Transport::Crossbeam {
                    latency::crossbeam(self.env, wake, budget)
                } else {
                    latency::ping_pong(self.env, transport, wake, budget)
                };
                if let Some(p) = self.outcome(&what, r)? {
                    self.ping_pong_case(transport, wake, load, p);
                }
            }
            self.step();
        }
        let samples = self.plan.fanout_samples;
        for n in self.plan.fanouts.clone() {
            for wake in [WakeMode::Poll, WakeMode::Event] {
                let fan =
                    |t, env: &Env| latency::fanout(env, t, wake, n, samples.div_ceil(2), FANOUT_INTERVAL_NS);
                let what = |t: Transport| {
                    format!("fan-out to {n} over {} ({}) at load {load}", t.label(), wake.label())
                };
                let [covey, raw] = self.paired(fan, merge_fanout, what)?;
                for (transport, f) in [(Transport::Covey, covey), (Transport::Iceoryx2Raw, raw)] {
                    if let Some(f) = f {
                        self.fanout_case(&what(transport), transport, wake, n, load, f);
                    }
                    self.step();
                }
            }
            for transport in [Transport::Uds, Transport::Udp] {
                for wake in [WakeMode::Poll, WakeMode::Event] {
                    self.env.check()?;
                    let what = format!(
                        "fan-out to {n} over {} ({}) at load {load}",
                        transport.label(),
                        wake.label()
                    );
                    let r = latency::fanout(self.env, transport, wake, n, samples, FANOUT_INTERVAL_NS);
                    if let Some(f) = self.outcome(&what, r)? {
                        self.fanout_case(&what, transport, wake, n, load, f);
                    }
                    self.step();
                }
            }
        }
        Ok(())
    }

    /// covey and bare iceoryx2 in alternating halves, covey, bare, bare, covey (so that a drift
    /// of the machine's speed during the pair falls on both alike), each half's results merged;
    /// a transport with a failed half gives nothing (the failure is reported).
    fn paired<T>(
        &mut self,
        mut run: impl FnMut(Transport, &Env) -> Result<T, BenchError>,
        merge: fn(&mut T, T),
        what: impl Fn(Transport) -> String,
    ) -> Result<[Option<T>; 2], BenchError> {
        let mut out: [Option<T>; 2] = [None, None];
        let mut failed = [false; 2];
        let order = [
            (0, Transport::Covey),
            (1, Transport::Iceoryx2Raw),
            (1, Transport::Iceoryx2Raw),
            (0, Transport::Covey),
        ];
        for (i, t) in order {
            self.env.check()?;
            if failed[i] {
                continue;
            }
            match self.outcome(&what(t), run(t, self.env))? {
                Some(r) => match &mut out[i] {
                    Some(sum) => merge(sum, r),
                    None => out[i] = Some(r),
                },
                None => {
                    failed[i] = true;
                    out[i] = None;
                }
            }
        }
        Ok(out)
    }

    fn ping_pong_case(&mut self, transport: Transport, wake: WakeMode, load: usize, p: latency::PingPong) {
        let mut s = p.settings.into_iter();
        self.note(format!("{} sender", transport.label()), s.next());
        self.note(format!("{} echo", transport.label()), s.next());
        self.push(Key::new(Metric::LatencyOneway, transport, wake, 1, load, None), p.oneway);
        self.push(Key::new(Metric::LatencyRtt, transport, wake, 1, load, None), p.rtt);
    }

    fn fanout_case(
        &mut self,
        what: &str,
        transport: Transport,
        wake: WakeMode,
        n: u32,
        load: usize,
        f: latency::Fanout,
    ) {
        if f.incomplete > 0 {
            let note = format!(
                "{what}: {} of {} samples missed some receiver (its buffer overflowed before it ran) and are not in the figures",
                f.incomplete, self.plan.fanout_samples
            );
            if !self.quiet {
                eprintln!("covey bench: {note}");
            }
            self.notes.push(note);
        }
        self.push(Key::new(Metric::LatencyOneway, transport, wake, n, load, None), f.to_last);
    }
}

fn merge_ping(sum: &mut latency::PingPong, half: latency::PingPong) {
    sum.oneway.add(&half.oneway);
    sum.rtt.add(&half.rtt);
    sum.lost += half.lost;
}

fn merge_fanout(sum: &mut latency::Fanout, half: latency::Fanout) {
    sum.to_last.add(&half.to_last);
    sum.incomplete += half.incomplete;
}
