//! Link faults, since this kernel has no netem: what a bridge receives from another host can be
//! delayed (fixed + jitter), dropped, duplicated and reordered, each state on its own draw from a
//! seeded generator per link, so the same plan and seed give the same faults. A partition cuts a
//! host off for a window: its bridge drops everything it receives, and the others drop
//! everything from it.
//!
//! ```toml
//! seed = 7            # the fault plan's seed (default 1)
//! [[link]]            # faults on what host `to` receives from host `from`
//! from = 0            # default: every sender
//! to = 1              # default: every receiver
//! delay_ms = 2.0      # fixed part
//! jitter_ms = 1.0     # plus a uniform draw in [-jitter, +jitter] (never below 0 in all)
//! loss = 0.01         # probability that a state is dropped
//! duplicate = 0.0     # probability that a state is delivered twice (the copy on its own delay)
//! reorder = 0.0       # probability that a state is held back behind the link's next one
//! [[partition]]
//! host = 2            # cut off from every other host
//! from_s = 10.0       # seconds after the run's start
//! for_s = 10.0
//! ```
//!
//! The plan's other keys (the supervisor's faults) are ignored here, so one file serves both.

use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::path::Path;

/// The faults of one link (or of every link a `[[link]]` entry matches).
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFault {
    #[serde(default)]
    pub from: Option<u32>,
    #[serde(default)]
    pub to: Option<u32>,
    #[serde(default)]
    pub delay_ms: f64,
    #[serde(default)]
    pub jitter_ms: f64,
    #[serde(default)]
    pub loss: f64,
    #[serde(default)]
    pub duplicate: f64,
    #[serde(default)]
    pub reorder: f64,
}

/// A host cut off from the others for a window.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Partition {
    pub host: u32,
    pub from_s: f64,
    pub for_s: f64,
}

/// The link faults of a run: the `seed`, `[[link]]` and `[[partition]]` of a fault plan.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct LinkFaults {
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default, rename = "link")]
    pub links: Vec<LinkFault>,
    #[serde(default, rename = "partition")]
    pub partitions: Vec<Partition>,
}

/// Why link faults are not valid.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FaultError {
    #[error("cannot read the fault plan {path}: {detail}")]
    Read { path: String, detail: String },
    #[error("the fault plan {path} is not valid TOML for link faults: {detail}")]
    Parse { path: String, detail: String },
    #[error("link fault `{key}` must be {what}, got {value}")]
    Value { key: &'static str, what: &'static str, value: f64 },
    #[error("a link fault or partition names host {host}, the run has {hosts} hosts")]
    NoSuchHost { host: u32, hosts: usize },
}

impl LinkFaults {
    /// The link faults of the fault plan at `path`.
    ///
    /// # Errors
    /// The file cannot be read or its link tables are malformed.
    pub fn load(path: &Path) -> Result<LinkFaults, FaultError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| FaultError::Read { path: shown.clone(), detail: e.to_string() })?;
        toml::from_str(&text).map_err(|e| FaultError::Parse { path: shown, detail: e.message().to_string() })
    }

    /// Every number in range and every host in `0..hosts`.
    ///
    /// # Errors
    /// The first value out of range.
    pub fn validate(&self, hosts: usize) -> Result<(), FaultError> {
        let host = |h: Option<u32>| match h {
            Some(h) if h as usize >= hosts => Err(FaultError::NoSuchHost { host: h, hosts }),
            _ => Ok(()),
        };
        for l in &self.links {
            host(l.from)?;
            host(l.to)?;
            for (key, v) in [("delay_ms", l.delay_ms), ("jitter_ms", l.jitter_ms)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(FaultError::Value { key, what: "a finite number >= 0", value: v });
                }
            }
            for (key, v) in [("loss", l.loss), ("duplicate", l.duplicate), ("reorder", l.reorder)] {
                if !(0.0..=1.0).contains(&v) {
                    return Err(FaultError::Value { key, what: "a probability in [0, 1]", value: v });
                }
            }
        }
        for p in &self.partitions {
            host(Some(p.host))?;
            for (key, v) in [("from_s", p.from_s), ("for_s", p.for_s)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(FaultError::Value { key, what: "a finite number of seconds >= 0", value: v });
                }
            }
        }
        Ok(())
    }

    /// The faults on what `to` receives from `from`: the last matching `[[link]]` entry.
    pub fn on(&self, from: u32, to: u32) -> LinkFault {
        self.links
            .iter()
            .rev()
            .find(|l| l.from.is_none_or(|f| f == from) && l.to.is_none_or(|t| t == to))
            .copied()
            .unwrap_or_default()
    }

    /// Whether the link from `from` to `to` is cut at `t_s` seconds after the start.
    pub fn partitioned(&self, from: u32, to: u32, t_s: f64) -> bool {
        self.partitions
            .iter()
            .any(|p| (p.host == from || p.host == to) && t_s >= p.from_s && t_s < p.from_s + p.for_s)
    }
}

/// What becomes of one received state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    Dropped,
    /// Delivered after `delay_ns`; a second copy after `copy_ns` if duplicated; `held` if it
    /// waits behind the link's next state.
    Delivered {
        delay_ns: u64,
        copy_ns: Option<u64>,
        held: bool,
    },
}

/// One link's seeded draws.
#[derive(Debug, Clone)]
pub struct LinkDice {
    fault: LinkFault,
    rng: ChaCha8Rng,
}

impl LinkDice {
    /// The draws of the link `from` -> `to` under `fault`, from the plan's `seed`.
    pub fn new(fault: LinkFault, seed: u64, from: u32, to: u32) -> LinkDice {
        let stream = (u64::from(from) << 32) | u64::from(to);
        LinkDice { fault, rng: ChaCha8Rng::seed_from_u64(seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15)) }
    }

    /// Whether the link has any fault at all (else states pass straight through).
    pub fn is_clean(&self) -> bool {
        let f = &self.fault;
        f.delay_ms == 0.0 && f.jitter_ms == 0.0 && f.loss == 0.0 && f.duplicate == 0.0 && f.reorder == 0.0
    }

    fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn delay_ns(&mut self) -> u64 {
        let f = self.fault;
        let jitter = if f.jitter_ms > 0.0 { (2.0 * self.uniform() - 1.0) * f.jitter_ms } else { 0.0 };
        ((f.delay_ms + jitter).max(0.0) * 1e6).round() as u64
    }

    /// The fate of the next state. Every draw is taken whether or not it matters, so the
    /// sequence of fates depends only on the seed and the order of states.
    pub fn roll(&mut self) -> Fate {
        let (lost, dup, held) = (self.uniform(), self.uniform(), self.uniform());
        let (delay_ns, copy_ns) = (self.delay_ns(), self.delay_ns());
        if lost < self.fault.loss {
            return Fate::Dropped;
        }
        Fate::Delivered {
            delay_ns,
            copy_ns: (dup < self.fault.duplicate).then_some(copy_ns),
            held: held < self.fault.reorder,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn faults(text: &str) -> LinkFaults {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn the_plan_reads_its_link_tables_and_ignores_the_supervisors() {
        let f = faults(
            "seed = 3\n[restart]\npolicy = 'always'\n[[fault]]\nat_s = 1.0\naction = 'kill'\nprocess = 'oracle'\n\
             [[link]]\ndelay_ms = 2.0\njitter_ms = 1.0\nloss = 0.01\n[[link]]\nfrom = 1\nto = 0\nloss = 0.5\n\
             [[partition]]\nhost = 2\nfrom_s = 10.0\nfor_s = 5.0\n",
        );
        f.validate(3).unwrap();
        assert_eq!(f.seed, Some(3));
        assert_eq!(f.on(0, 1).loss, 0.01);
        assert_eq!(f.on(1, 0).loss, 0.5, "the last matching entry wins");
        assert_eq!(f.on(1, 0).delay_ms, 0.0);
        assert!(f.partitioned(2, 0, 10.0) && f.partitioned(1, 2, 14.9));
        assert!(!f.partitioned(0, 1, 12.0) && !f.partitioned(2, 0, 15.0) && !f.partitioned(2, 0, 9.9));
    }

    #[test]
    fn bad_values_and_hosts_are_refused_in_one_sentence() {
        let e = faults("[[link]]\nloss = 1.5\n").validate(2).unwrap_err();
        assert_eq!(e.to_string(), "link fault `loss` must be a probability in [0, 1], got 1.5");
        let e = faults("[[link]]\njitter_ms = -1.0\n").validate(2).unwrap_err();
        assert!(e.to_string().starts_with("link fault `jitter_ms` must be a finite number >= 0"));
        let e = faults("[[partition]]\nhost = 4\nfrom_s = 1.0\nfor_s = 1.0\n").validate(2).unwrap_err();
        assert_eq!(e, FaultError::NoSuchHost { host: 4, hosts: 2 });
        assert!(toml::from_str::<LinkFaults>("[[link]]\nlatency = 3\n").is_err(), "unknown key");
    }

    #[test]
    fn draws_are_seeded_per_link_and_match_their_probabilities() {
        let fault =
            LinkFault { delay_ms: 2.0, jitter_ms: 1.0, loss: 0.1, duplicate: 0.05, ..Default::default() };
        let run = |seed, from| {
            let mut d = LinkDice::new(fault, seed, from, 1);
            (0..20_000).map(|_| d.roll()).collect::<Vec<_>>()
        };
        let a = run(7, 0);
        assert_eq!(a, run(7, 0), "same seed, same link: same fates");
        assert_ne!(a, run(8, 0));
        assert_ne!(a, run(7, 2), "another link draws apart");
        let lost = a.iter().filter(|f| **f == Fate::Dropped).count() as f64 / a.len() as f64;
        assert!((lost - 0.1).abs() < 0.01, "loss {lost}");
        let delays: Vec<u64> = a
            .iter()
            .filter_map(|f| match f {
                Fate::Delivered { delay_ns, .. } => Some(*delay_ns),
                Fate::Dropped => None,
            })
            .collect();
        assert!(delays.iter().all(|&d| (1_000_000..=3_000_000).contains(&d)));
        let mean = delays.iter().sum::<u64>() as f64 / delays.len() as f64;
        assert!((mean - 2e6).abs() < 2e4, "mean delay {mean}");
        let dups = a.iter().filter(|f| matches!(f, Fate::Delivered { copy_ns: Some(_), .. })).count();
        assert!((dups as f64 / delays.len() as f64 - 0.05).abs() < 0.01);
        let clean = LinkDice::new(LinkFault::default(), 1, 0, 1);
        assert!(clean.is_clean() && !LinkDice::new(fault, 1, 0, 1).is_clean());
    }
}
