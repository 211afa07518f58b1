//! What the firmware measures about itself: time in SysTick ticks, the heap (a counting wrapper
//! around embedded-alloc), and the stack (painted, then scanned for the deepest word touched).

use core::alloc::{GlobalAlloc, Layout};
use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::exception;
use embedded_alloc::LlffHeap;

// ---- time ---------------------------------------------------------------------------------

static WRAPS: AtomicU32 = AtomicU32::new(0);
const RELOAD: u32 = 0x00FF_FFFF;

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Starts SysTick on the core clock, free-running; wraps are counted by its exception.
pub fn start_clock(mut syst: SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

/// SysTick ticks since [`start_clock`]. Under QEMU's `-icount` the core clock is virtual time,
/// which advances by a fixed amount per instruction: the host turns ticks into instructions with
/// the calibration below.
#[inline(never)]
pub fn ticks() -> u64 {
    loop {
        let w = WRAPS.load(Ordering::SeqCst);
        let v = SYST::get_current();
        if WRAPS.load(Ordering::SeqCst) == w {
            return u64::from(w) * u64::from(RELOAD + 1) + u64::from(RELOAD - v);
        }
    }
}

/// Ticks taken by a loop of exactly `2 * n` instructions (`subs`, `bne`), plus the fixed cost of
/// reading the clock; two sizes let the host cancel that cost.
#[inline(never)]
pub fn calibrate(n: u32) -> u64 {
    let t0 = ticks();
    // SAFETY: a register-only count-down loop.
    unsafe {
        core::arch::asm!("2:", "subs {0}, {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
    ticks() - t0
}

// ---- heap ---------------------------------------------------------------------------------

/// The heap's size. covey-core needs it only in `Controller::new` (region, basis, cell buffers,
/// integration tables); the harness keeps its neighbour buffer there too.
pub const HEAP_SIZE: usize = 16 * 1024;

/// embedded-alloc's first-fit heap, counting allocations and the bytes in use.
pub struct CountingHeap {
    heap: LlffHeap,
    allocations: AtomicU32,
    in_use: AtomicUsize,
    peak: AtomicUsize,
}

#[global_allocator]
pub static HEAP: CountingHeap = CountingHeap {
    heap: LlffHeap::empty(),
    allocations: AtomicU32::new(0),
    in_use: AtomicUsize::new(0),
    peak: AtomicUsize::new(0),
};

impl CountingHeap {
    /// Gives the heap its memory; call once, first thing.
    pub fn init(&self) {
        static mut MEMORY: [MaybeUninit<u8>; HEAP_SIZE] = [MaybeUninit::uninit(); HEAP_SIZE];
        // SAFETY: called once, before any allocation; MEMORY is used by nothing else.
        unsafe { self.heap.init(core::ptr::addr_of_mut!(MEMORY) as usize, HEAP_SIZE) }
    }

    /// Allocations so far.
    pub fn allocations(&self) -> u32 {
        self.allocations.load(Ordering::Relaxed)
    }

    /// Bytes in use now (as requested).
    pub fn in_use(&self) -> usize {
        self.in_use.load(Ordering::Relaxed)
    }

    /// The most bytes in use at once.
    pub fn peak(&self) -> usize {
        self.peak.load(Ordering::Relaxed)
    }
}

// SAFETY: forwards to embedded-alloc's heap; the counters are atomics.
unsafe impl GlobalAlloc for CountingHeap {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.allocations.fetch_add(1, Ordering::Relaxed);
        let now = self.in_use.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        self.peak.fetch_max(now, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { self.heap.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        self.in_use.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { self.heap.dealloc(ptr, layout) }
    }
}

// ---- stack --------------------------------------------------------------------------------

const PAINT: u32 = 0xC0FF_EE5A;

extern "C" {
    static mut __sheap: u32;
    static mut _stack_start: u32;
}

fn lowest() -> *mut u32 {
    core::ptr::addr_of_mut!(__sheap)
}

/// The top of the stack (it grows down from here).
pub fn stack_top() -> usize {
    core::ptr::addr_of_mut!(_stack_start) as usize
}

/// The stack pointer now.
#[inline(always)]
pub fn sp() -> usize {
    cortex_m::register::msp::read() as usize
}

/// Paints the free stack, from the end of the static data up to a little below the caller's frame.
#[inline(never)]
pub fn paint_stack() {
    let end = (sp() - 64) as *mut u32;
    let mut p = lowest();
    while p < end {
        // SAFETY: between the end of .bss/.uninit and below the live stack is unused RAM.
        unsafe {
            p.write_volatile(PAINT);
            p = p.add(1);
        }
    }
}

/// The deepest address the stack reached since [`paint_stack`] (the first word not painted).
pub fn deepest() -> usize {
    let mut p = lowest();
    let top = stack_top() as *mut u32;
    // SAFETY: reads the same unused RAM that paint_stack wrote.
    unsafe {
        while p < top && p.read_volatile() == PAINT {
            p = p.add(1);
        }
    }
    p as usize
}
