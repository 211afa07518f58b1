//! What the two futex pages share (the lockstep barrier, `lockstep`, and the realtime bridge's
//! publish wake, `publish_wake`): the page's size, its shared mapping, and one futex system call
//! on a word of it.

use std::ptr::NonNull;
use std::sync::atomic::AtomicU32;
use std::time::Duration;

/// The size of a page file; each page's layout asserts it fits.
pub(super) const PAGE_LEN: u64 = 4096;

/// One futex call on `word` (shared between processes: the page is a shared mapping, so not the
/// private variant); the error number if it failed (a wait: `ETIMEDOUT` after its limit,
/// `EAGAIN` if the word had changed already).
pub(super) fn futex(word: &AtomicU32, op: i32, val: u32, limit: Option<Duration>) -> Option<i32> {
    futex_bitset(word, op, val, limit, 0)
}

/// A futex call with a bitset (`FUTEX_WAIT_BITSET` with its limit a point on CLOCK_MONOTONIC,
/// or `FUTEX_WAKE_BITSET`; the other operations ignore `bits`); the error number if it failed,
/// as [`futex`].
#[allow(unsafe_code)]
pub(super) fn futex_bitset(
    word: &AtomicU32,
    op: i32,
    val: u32,
    limit: Option<Duration>,
    bits: u32,
) -> Option<i32> {
    let ts = limit.map(|d| libc::timespec {
        tv_sec: d.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(d.subsec_nanos() as i32),
    });
    let ts_ptr = ts.as_ref().map_or(std::ptr::null(), |t| t as *const libc::timespec);
    // SAFETY: `word` lives in a mapping valid for the call; the limit (if any) outlives it.
    let rc = unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), op, val, ts_ptr, std::ptr::null::<u32>(), bits)
    };
    (rc < 0).then(|| std::io::Error::last_os_error().raw_os_error().unwrap_or(0))
}

/// The shared mapping of a page file of at least [`PAGE_LEN`] bytes, as a `T` (a layout that
/// fits the page and whose every bit pattern is valid: atomics).
#[allow(unsafe_code)]
pub(super) fn map<T>(file: &std::fs::File) -> std::io::Result<NonNull<T>> {
    use std::os::fd::AsRawFd;
    // SAFETY: a shared mapping of a file of at least PAGE_LEN bytes; checked for failure.
    let ptr = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            PAGE_LEN as usize,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            file.as_raw_fd(),
            0,
        )
    };
    if ptr == libc::MAP_FAILED {
        return Err(std::io::Error::last_os_error());
    }
    NonNull::new(ptr.cast()).ok_or_else(|| std::io::Error::other("mmap gave a null page"))
}

/// Ends a mapping made by [`map`]; the page must not be used after.
#[allow(unsafe_code)]
pub(super) fn unmap<T>(page: NonNull<T>) {
    // SAFETY: the caller's mapping from `map`, not used after this.
    unsafe {
        libc::munmap(page.as_ptr().cast(), PAGE_LEN as usize);
    }
}
