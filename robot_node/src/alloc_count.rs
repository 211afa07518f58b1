//! A global allocator that counts heap allocations per thread, so that a robot can prove its
//! control loop allocates nothing: the `covey` executable installs [`CountingAllocator`] as its
//! `#[global_allocator]`, and the loop reads [`thread_allocations`] at its start and end.
//!
//! Counting costs one thread-local increment per allocation (a const-initialised `Cell`, which
//! itself never allocates and needs no destructor). Only allocations are counted (`alloc`,
//! `alloc_zeroed`, `realloc`), not frees.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Set by the first allocation through [`CountingAllocator`]: without it, a count of zero would
/// mean nothing.
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// The system allocator, counting each allocation on the calling thread.
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingAllocator;

impl CountingAllocator {
    pub const fn new() -> Self {
        CountingAllocator
    }
}

#[inline]
fn note() {
    // `try_with`: a thread being torn down may still free and allocate after its locals are gone.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
}

// SAFETY: every method delegates to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract (layouts, pointers, alignment) is exactly `System`'s; the bookkeeping
// touches only a const-initialised thread-local `Cell<u64>` and an atomic, neither of which
// allocates or can unwind.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged (see the impl).
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged (see the impl).
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged (see the impl).
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged (see the impl).
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made so far by the calling thread, or `None` if the process does not count (its
/// global allocator is not [`CountingAllocator`]).
pub fn thread_allocations() -> Option<u64> {
    // Something has allocated by the time anyone asks (the runtime's own start-up does), so an
    // installed counter has flagged itself.
    INSTALLED.load(Ordering::Relaxed).then(|| ALLOCATIONS.with(Cell::get))
}

#[cfg(test)]
#[global_allocator]
static TEST_ALLOCATOR: CountingAllocator = CountingAllocator::new();

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_deliberate_allocation_is_counted_on_its_thread_only() {
        let before = thread_allocations().expect("the test binary counts");
        let boxed = std::hint::black_box(Box::new([7u8; 64]));
        let after = thread_allocations().unwrap();
        assert!(after > before, "a Box::new was not counted ({before} -> {after})");
        drop(boxed);
        // Another thread's allocations are not this thread's.
        let mine = thread_allocations().unwrap();
        std::thread::scope(|s| {
            s.spawn(|| {
                let v: Vec<u64> = std::hint::black_box((0..100).collect());
                assert!(thread_allocations().unwrap() > 0);
                drop(v);
            });
        });
        // Spawning may allocate on this thread (the thread's bookkeeping); allocate nothing else and
        // compare with a quiet stretch instead.
        let quiet = thread_allocations().unwrap();
        let x = std::hint::black_box(3u64) * 2;
        assert_eq!(thread_allocations().unwrap(), quiet, "arithmetic allocated ({x})");
        assert!(quiet >= mine);
    }

    #[test]
    fn a_growing_vec_counts_each_reallocation() {
        let before = thread_allocations().unwrap();
        let mut v: Vec<u64> = Vec::new();
        for i in 0..1000 {
            v.push(std::hint::black_box(i));
        }
        let grew = thread_allocations().unwrap() - before;
        assert!(grew >= 5, "1000 pushes from empty reallocate several times, counted {grew}");
        let before = thread_allocations().unwrap();
        v.clear();
        for i in 0..1000 {
            v.push(std::hint::black_box(i));
        }
        assert_eq!(thread_allocations().unwrap(), before, "refilling within capacity allocated");
    }
}
