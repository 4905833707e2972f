//! A counting global allocator, for the tests that prove a hot path allocates nothing.
//!
//! Install it in a test binary, then count what one thread allocates while it runs the code
//! under test:
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: fuzzloop_rt::alloc_count::CountingAllocator = fuzzloop_rt::alloc_count::CountingAllocator;
//!
//! let ((), n) = fuzzloop_rt::alloc_count::allocations_during(|| controller_steps(1000));
//! assert_eq!(n, 0);
//! ```
//!
//! The count is per thread, so the test harness's other threads (and other tests running at the
//! same time) do not disturb it. Every call is forwarded to the system allocator unchanged.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    // `const` and destructor-free, so it is safe to touch from inside the allocator.
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn bump() {
    let _ = COUNT.try_with(|c| c.set(c.get() + 1));
}

/// The system allocator, counting every allocation and reallocation of the calling thread.
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to the system allocator; the wrapper only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: the caller's contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// How many allocations (and reallocations) the calling thread has made so far. Meaningful only
/// where [`CountingAllocator`] is the global allocator.
pub fn thread_allocations() -> u64 {
    COUNT.with(|c| c.get())
}

/// Runs `f` and returns its result with the number of allocations the calling thread made in it.
pub fn allocations_during<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = thread_allocations();
    let r = f();
    (r, thread_allocations() - before)
}
