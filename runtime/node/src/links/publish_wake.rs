//! The realtime bridge's wake-up when a local robot publishes: a futex on a shared page, instead
//! of the bridge looking at its subscriptions every 50 us.
//!
//! A robot that finds the page (a run with a bridge on its host: the bridge makes the page
//! before the robots start) [counts](PublishWake::published) each state it publishes, and makes
//! the system call that wakes the bridge only while the bridge sleeps; the bridge
//! [marks](PublishWake::mark) the count before it looks and
//! [sleeps](PublishWake::sleep_unless_published) unless it moved since, with a limit (its other
//! duties: delayed states, the freshness samples, the heartbeat). Both sides use sequentially
//! consistent operations on the count and on the sleeper flag, so a publish between the mark and
//! the sleep is never slept through: either the bridge sees the count moved, or the robot sees
//! the flag and wakes it (the futex refuses to sleep on a count that moved). The first robot to
//! see the flag takes it down, so a burst of publishes costs one system call.
//!
//! The page is one file in /dev/shm named with the run's prefix, removed with the run's other
//! resources; zero is a valid state.

use super::shm_page::{futex, map, unmap, PAGE_LEN};
use super::{LinkError, Links};
use crate::transport::SHM_DIR;
use iceoryx2::service::Service;
use std::fs::OpenOptions;
use std::path::PathBuf;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

#[repr(C)]
struct Page {
    /// Counts the local robots' publishes (wrapping).
    published: AtomicU32,
    /// 1 while the bridge sleeps or is about to: only then does a publish cost a system call.
    sleeping: AtomicU32,
}

const _: () = assert!(std::mem::size_of::<Page>() as u64 <= PAGE_LEN);

/// The publish wake-up page of a run, mapped into this process.
#[derive(Debug)]
pub struct PublishWake {
    page: NonNull<Page>,
}

// SAFETY: the page holds atomics only, mapped shared for the life of the value.
#[allow(unsafe_code)]
unsafe impl Send for PublishWake {}
#[allow(unsafe_code)]
unsafe impl Sync for PublishWake {}

impl PublishWake {
    /// The path of the page of the run with iceoryx2 prefix `prefix`.
    pub fn path(prefix: &str) -> PathBuf {
        PathBuf::from(SHM_DIR).join(format!("{prefix}bridge.wake"))
    }

    /// Opens the page at `path`, creating it (zeroed) if `create`; None if it does not exist
    /// and is not to be made.
    ///
    /// # Errors
    /// The file cannot be created, sized or mapped.
    pub fn open(path: &std::path::Path, create: bool) -> Result<Option<PublishWake>, LinkError> {
        let fail =
            |e: std::io::Error| LinkError { what: "the bridge's wake page".into(), detail: e.to_string() };
        let file = match OpenOptions::new().read(true).write(true).create(create).truncate(false).open(path) {
            Ok(f) => f,
            Err(e) if !create && e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(fail(e)),
        };
        if file.metadata().map_err(fail)?.len() < PAGE_LEN {
            file.set_len(PAGE_LEN).map_err(fail)?;
        }
        Ok(Some(PublishWake { page: map(&file).map_err(fail)? }))
    }

    fn page(&self) -> &Page {
        // SAFETY: mapped for the life of `self`, and every field is an atomic.
        #[allow(unsafe_code)]
        unsafe {
            self.page.as_ref()
        }
    }

    /// A robot: one state published. A system call only if the bridge sleeps, and then only
    /// by the first robot after it fell asleep (it takes the flag down).
    pub fn published(&self) {
        let p = self.page();
        p.published.fetch_add(1, Ordering::SeqCst);
        if p.sleeping.swap(0, Ordering::SeqCst) != 0 {
            futex(&p.published, libc::FUTEX_WAKE, i32::MAX as u32, None);
        }
    }

    /// The bridge: the count before it looks at its subscriptions.
    pub fn mark(&self) -> u32 {
        self.page().published.load(Ordering::SeqCst)
    }

    /// The bridge: sleeps unless a robot published since `seen` (as [`PublishWake::mark`] gave
    /// it), for at most `limit`. True if a publish ended it (or came before it).
    pub fn sleep_unless_published(&self, seen: u32, limit: Duration) -> bool {
        let p = self.page();
        p.sleeping.store(1, Ordering::SeqCst);
        let woken = p.published.load(Ordering::SeqCst) != seen
            || futex(&p.published, libc::FUTEX_WAIT, seen, Some(limit)) != Some(libc::ETIMEDOUT);
        p.sleeping.store(0, Ordering::SeqCst);
        woken
    }
}

impl<S: Service> Links<S> {
    /// The bridge: this run's publish wake-up page, made if it is not there yet.
    ///
    /// # Errors
    /// The page cannot be made or mapped.
    pub fn publish_wake(&self) -> Result<PublishWake, LinkError> {
        let page = PublishWake::open(&PublishWake::path(self.prefix.as_str()), true)?;
        Ok(page.expect("a page that is created exists"))
    }

    /// A robot: the page if this run has a bridge on this host (None otherwise, and then a
    /// publish costs nothing more).
    ///
    /// # Errors
    /// The page exists but cannot be mapped.
    pub fn existing_publish_wake(&self) -> Result<Option<PublishWake>, LinkError> {
        PublishWake::open(&PublishWake::path(self.prefix.as_str()), false)
    }
}

impl Drop for PublishWake {
    fn drop(&mut self) {
        unmap(self.page);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn page(name: &str) -> (PathBuf, PublishWake) {
        let path = std::env::temp_dir().join(format!("covey-publish-wake-{}-{name}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let w = PublishWake::open(&path, true).unwrap().unwrap();
        (path, w)
    }

    #[test]
    fn a_robot_finds_the_page_only_once_the_bridge_made_it() {
        let path = std::env::temp_dir().join(format!("covey-publish-wake-{}-absent", std::process::id()));
        let _ = std::fs::remove_file(&path);
        assert!(PublishWake::open(&path, false).unwrap().is_none());
        let bridge = PublishWake::open(&path, true).unwrap().unwrap();
        let robot = PublishWake::open(&path, false).unwrap().expect("made by the bridge");
        let seen = bridge.mark();
        robot.published();
        assert_eq!(bridge.mark(), seen.wrapping_add(1), "one mapping, two views");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_publish_before_the_sleep_is_not_slept_through_and_a_quiet_sleep_times_out() {
        let (path, w) = page("before");
        let seen = w.mark();
        w.published();
        assert!(w.sleep_unless_published(seen, Duration::from_secs(5)));
        assert!(!w.sleep_unless_published(w.mark(), Duration::from_millis(5)), "nothing published");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_sleeping_bridge_is_woken_by_a_robot_of_another_mapping() {
        let (path, bridge) = page("woken");
        let robot = PublishWake::open(&path, false).unwrap().unwrap();
        let seen = bridge.mark();
        let t = std::thread::spawn(move || {
            // Publish once the bridge is asleep (or about to be): its flag is up.
            while robot.page().sleeping.load(Ordering::SeqCst) == 0 {
                std::thread::yield_now();
            }
            robot.published();
        });
        assert!(bridge.sleep_unless_published(seen, Duration::from_secs(30)), "woken, not timed out");
        t.join().unwrap();
        std::fs::remove_file(&path).unwrap();
    }
}
