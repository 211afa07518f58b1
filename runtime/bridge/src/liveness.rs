//! Lockstep across hosts: which remote robots are gone, told by Zenoh, never by a timer.
//!
//! A lockstep swarm moves by step: a host that is slow (starved of CPU, stopped, on a slow
//! link) must slow every host, not be dropped, or the graphs stop being the simulator's. So
//! a remote robot is taken as gone only when its host says so or its host is gone itself:
//!
//! - each bridge declares a Zenoh liveliness token `covey/alive/<h>/<r>` for each robot r of
//!   its host h, and undeclares one when the robot's process is dead (seen by its pid, after
//!   it fell quiet without finishing; [`LocalTokens`]);
//! - every token of a host goes away when that host's Zenoh session closes: its bridge died
//!   (the kernel closes its connections at once) or Zenoh's lease (10 s without a word from
//!   the peer, keep-alives included) ran out;
//! - each bridge follows the other hosts' tokens and writes the robots whose token went away
//!   and stayed away for [`REOPEN_NS`] (a link reopened at once loses no host) into [`gone_path`] (`processes/bridge-<h>.gone`, a line of robot ids, replaced whole),
//!   which this host's discovery reads when a mirrored robot is quiet. A token that comes back
//!   (the session is open again) takes its robot off the list.
//!
//! Realtime does not use any of it: its discovery drops a robot silent for 500 ms anyway.

use crate::session::SessionError;
use covey_node::procfs;
use covey_wire::{RobotStateSample, STATE_FINISHED};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use zenoh::liveliness::LivelinessToken;
use zenoh::Wait;

/// The key expression every bridge follows.
pub const ALIVE_ALL: &str = "covey/alive/**";

/// A withdrawn token counts only once it has stayed away this long: a link that drops and is
/// reopened at once (Zenoh retries within 0.1 to 1 s and then declares the tokens again) loses
/// no host; a host whose session stays closed, or a robot whose bridge withdrew its token, does.
pub const REOPEN_NS: u64 = 3_000_000_000;
/// How long a local robot must be quiet before its process is looked up.
const QUIET_NS: u64 = 60_000_000;
/// How often quiet local robots are looked up.
const LOOK_EVERY_NS: u64 = 50_000_000;

/// The liveliness key of robot `robot` of host `host`.
pub fn alive_key(host: u32, robot: u32) -> String {
    format!("covey/alive/{host}/{robot}")
}

/// Host and robot of a liveliness key.
pub fn parse_alive_key(key: &str) -> Option<(u32, u32)> {
    let (h, r) = key.strip_prefix("covey/alive/")?.split_once('/')?;
    Some((h.parse().ok()?, r.parse().ok()?))
}

/// Where host `host`'s bridge lists the remote robots it knows gone, in that host's process
/// folder `dir` (its discovery reads it).
pub fn gone_path(dir: &Path, host: u32) -> PathBuf {
    dir.join(format!("bridge-{host}.gone"))
}

/// The remote robots' tokens as this bridge has heard them.
#[derive(Debug)]
pub struct RemoteTokens {
    me: u32,
    /// The owning host of each robot (index: robot id).
    owners: Vec<u32>,
    heard: Vec<bool>,
    /// Since when each heard robot's token has been away (CLOCK_MONOTONIC ns).
    away: Vec<Option<u64>>,
    gone: BTreeSet<u32>,
    path: PathBuf,
}

impl RemoteTokens {
    /// Follows the robots of every host but `me`; writes the (empty) list at `path` at once.
    ///
    /// # Errors
    /// The list cannot be written.
    pub fn new(me: u32, owners: Vec<u32>, path: PathBuf) -> std::io::Result<RemoteTokens> {
        let (heard, away) = (vec![false; owners.len()], vec![None; owners.len()]);
        let t = RemoteTokens { me, owners, heard, away, gone: BTreeSet::new(), path };
        t.write()?;
        Ok(t)
    }

    /// A token appeared (`alive`) or went away on `key` at `now_ns`. This host's own tokens
    /// (the subscriber sees them too) change nothing.
    ///
    /// # Errors
    /// The key is not a robot's, or names a robot the plan does not give the host it names
    /// (the ownership rule of the states, for tokens): the reason.
    pub fn saw(&mut self, key: &str, alive: bool, now_ns: u64) -> Result<(), &'static str> {
        let (host, robot) = parse_alive_key(key).ok_or("a liveliness token on a key of no robot")?;
        if host == self.me {
            return Ok(());
        }
        if self.owners.get(robot as usize) != Some(&host) {
            return Err("a liveliness token of a robot its host does not own");
        }
        let r = robot as usize;
        // Told on stderr with the wall clock, to lay beside the links' gaps and Zenoh's log.
        let at = crate::gaps::unix_ms();
        if alive {
            if self.away[r].is_some() {
                eprintln!(
                    "bridge-{}: at {at} ms the token of robot {robot} (host {host}) came back",
                    self.me
                );
            }
            self.heard[r] = true;
            self.away[r] = None;
        } else if self.heard[r] && self.away[r].is_none() {
            // A token never heard cannot go away (Zenoh tells a put first).
            eprintln!("bridge-{}: at {at} ms the token of robot {robot} (host {host}) went away", self.me);
            self.away[r] = Some(now_ns);
        }
        Ok(())
    }

    /// Takes as gone each robot whose token has been away for [`REOPEN_NS`] at `now_ns`, and
    /// as back each whose token came back. Whether the list changed.
    pub fn settle(&mut self, now_ns: u64) -> bool {
        let mut changed = false;
        for (r, away) in self.away.iter().enumerate() {
            let gone = away.is_some_and(|t| now_ns.saturating_sub(t) >= REOPEN_NS);
            changed |= if gone { self.gone.insert(r as u32) } else { self.gone.remove(&(r as u32)) };
        }
        changed
    }

    /// The robots taken as gone, ascending.
    pub fn gone(&self) -> impl Iterator<Item = u32> + '_ {
        self.gone.iter().copied()
    }

    /// Replaces the list file (written beside it, then renamed: a reader sees the old list or
    /// the new one).
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn write(&self) -> std::io::Result<()> {
        let mut line = self.gone.iter().map(u32::to_string).collect::<Vec<_>>().join(" ");
        line.push('\n');
        let tmp = self.path.with_extension("gone.tmp");
        std::fs::write(&tmp, line)?;
        std::fs::rename(&tmp, &self.path)
    }
}

/// Reads a list written by [`RemoteTokens::write`] (missing or unreadable: none gone).
pub fn read_gone(path: &Path) -> Vec<u32> {
    std::fs::read_to_string(path)
        .map(|t| t.split_whitespace().filter_map(|w| w.parse().ok()).collect())
        .unwrap_or_default()
}

/// This host's robots' tokens: one each from the start, undeclared when the robot's process
/// is found dead before it finished.
pub struct LocalTokens {
    tokens: Vec<Option<LivelinessToken>>,
    last_look_ns: u64,
}

impl LocalTokens {
    /// Declares a token for each of `robots` (this host's, in order).
    ///
    /// # Errors
    /// Zenoh refused a declaration.
    pub fn declare(session: &zenoh::Session, host: u32, robots: &[u32]) -> Result<LocalTokens, SessionError> {
        let tokens = robots
            .iter()
            .map(|&r| session.liveliness().declare_token(alive_key(host, r)).wait().map(Some))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| SessionError::Declare { what: "liveliness token", detail: e.to_string() })?;
        Ok(LocalTokens { tokens, last_look_ns: 0 })
    }

    /// Undeclares the token of each robot (by position in `newest`, its newest state picked
    /// up) quiet for a while whose process is dead though it had not finished. Returns how
    /// many went.
    pub fn look(&mut self, newest: &[Option<RobotStateSample>], now_ns: u64) -> usize {
        if now_ns < self.last_look_ns + LOOK_EVERY_NS {
            return 0;
        }
        self.last_look_ns = now_ns;
        let mut went = 0;
        for (token, s) in self.tokens.iter_mut().zip(newest) {
            let Some(s) = s else { continue };
            let dead = token.is_some()
                && s.flags & STATE_FINISHED == 0
                && now_ns.saturating_sub(s.publish_time_ns) > QUIET_NS
                && !procfs::alive(s.pid);
            if dead {
                if let Some(t) = token.take() {
                    let _ = t.undeclare().wait();
                    went += 1;
                }
            }
        }
        went
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tokens(dir: &Path) -> RemoteTokens {
        // Robots 0 and 2 on host 0 (this one), robot 1 on host 1, robot 3 on host 2.
        RemoteTokens::new(0, vec![0, 1, 0, 2], gone_path(dir, 0)).unwrap()
    }

    #[test]
    fn a_remote_robot_is_gone_only_after_its_token_was_heard_and_stayed_away() {
        let dir = std::env::temp_dir().join(format!("covey-liveness-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut t = tokens(&dir);
        assert_eq!(read_gone(&gone_path(&dir, 0)), Vec::<u32>::new(), "the list starts empty");
        let s = REOPEN_NS;
        assert_eq!(t.saw(&alive_key(1, 1), false, 0), Ok(()));
        assert!(!t.settle(2 * s), "a token never heard does not go away");
        t.saw(&alive_key(1, 1), true, 0).unwrap();
        t.saw(&alive_key(2, 3), true, 0).unwrap();
        t.saw(&alive_key(2, 3), false, s).unwrap();
        t.saw(&alive_key(2, 3), true, s + s / 2).unwrap();
        assert!(!t.settle(3 * s), "host 2's link reopened at once: nothing gone");
        t.saw(&alive_key(2, 3), false, 3 * s).unwrap();
        t.saw(&alive_key(1, 1), false, 3 * s).unwrap();
        t.saw(&alive_key(1, 1), false, 4 * s).unwrap();
        assert!(!t.settle(4 * s - 1), "not away long enough");
        assert!(t.settle(4 * s), "both stayed away");
        assert!(!t.settle(5 * s));
        t.write().unwrap();
        assert_eq!(read_gone(&gone_path(&dir, 0)), vec![1, 3]);
        t.saw(&alive_key(2, 3), true, 5 * s).unwrap();
        assert!(t.settle(5 * s), "host 2 is back");
        t.write().unwrap();
        assert_eq!(read_gone(&gone_path(&dir, 0)), vec![1]);
        // This host's own tokens change nothing; refused: a robot host 1 does not own, keys of
        // no robot.
        t.saw(&alive_key(0, 0), true, 0).unwrap();
        t.saw(&alive_key(0, 0), false, 0).unwrap();
        assert!(!t.settle(9 * s));
        for key in [alive_key(1, 3), alive_key(1, 9), "covey/alive/x/1".into()] {
            assert!(t.saw(&key, false, 0).is_err(), "{key}");
        }
        assert_eq!(t.gone().collect::<Vec<_>>(), vec![1]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn keys_round_trip() {
        assert_eq!(parse_alive_key(&alive_key(3, 17)), Some((3, 17)));
        assert_eq!(parse_alive_key("covey/state/1"), None);
        assert_eq!(parse_alive_key("covey/alive/1"), None);
        assert_eq!(read_gone(Path::new("/nonexistent/bridge-0.gone")), Vec::<u32>::new());
    }
}
