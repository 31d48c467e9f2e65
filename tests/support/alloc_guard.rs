//! A counting global allocator and "this closure allocated nothing" assertions.
//!
//! Counting is per thread (a `const`-initialised thread-local without destructor, which is safe
//! to touch from inside an allocator), so a test can run many threads and still ask what one
//! closure on one thread did, and tests running in parallel in one binary do not disturb each
//! other's counts.
//!
//! # Use in a test
//!
//! The binary's `main.rs` installs the allocator once (tests/core/main.rs, tests/runtime/main.rs):
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: support::alloc_guard::CountingAlloc = support::alloc_guard::CountingAlloc::new();
//! ```
//!
//! and a test asks:
//!
//! ```ignore
//! use crate::support::alloc_guard;
//!
//! #[test]
//! fn tick_allocates_nothing() {
//!     let mut state = build_everything(); // may allocate
//!     alloc_guard::assert_no_alloc(|| state.tick());
//! }
//! ```
//!
//! [`assert_no_alloc`] checks that the allocator is installed and panics otherwise, so a test in
//! a binary that forgot it fails instead of passing vacuously. Inside a long-running loop,
//! compare two [`thread_counts`] readings instead.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// What one thread allocated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AllocCounts {
    /// `alloc` + `alloc_zeroed` calls.
    pub allocs: u64,
    pub reallocs: u64,
    pub deallocs: u64,
    /// Bytes requested by allocs and reallocs.
    pub bytes: u64,
}

impl AllocCounts {
    /// Calls that obtained memory (allocations and reallocations).
    pub fn acquisitions(&self) -> u64 {
        self.allocs + self.reallocs
    }

    /// `self - earlier`, field by field.
    pub fn since(&self, earlier: &AllocCounts) -> AllocCounts {
        AllocCounts {
            allocs: self.allocs.wrapping_sub(earlier.allocs),
            reallocs: self.reallocs.wrapping_sub(earlier.reallocs),
            deallocs: self.deallocs.wrapping_sub(earlier.deallocs),
            bytes: self.bytes.wrapping_sub(earlier.bytes),
        }
    }

    /// No allocation, reallocation or free at all.
    pub fn is_zero(&self) -> bool {
        self.allocs == 0 && self.reallocs == 0 && self.deallocs == 0
    }
}

thread_local! {
    static COUNTS: Cell<AllocCounts> = const { Cell::new(AllocCounts { allocs: 0, reallocs: 0, deallocs: 0, bytes: 0 }) };
}

#[inline]
fn update(f: impl FnOnce(&mut AllocCounts)) {
    // `try_with`: during thread teardown the slot may be gone; then the call is not counted.
    let _ = COUNTS.try_with(|c| {
        let mut v = c.get();
        f(&mut v);
        c.set(v);
    });
}

/// A global allocator that forwards to [`System`] and counts per thread.
pub struct CountingAlloc {
    inner: System,
}

impl CountingAlloc {
    pub const fn new() -> Self {
        Self { inner: System }
    }
}

impl Default for CountingAlloc {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: every method forwards to `System` unchanged; counting touches only a thread-local Cell.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        update(|c| {
            c.allocs += 1;
            c.bytes += layout.size() as u64;
        });
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.inner.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        update(|c| {
            c.allocs += 1;
            c.bytes += layout.size() as u64;
        });
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.inner.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        update(|c| c.deallocs += 1);
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.inner.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        update(|c| {
            c.reallocs += 1;
            c.bytes += new_size as u64;
        });
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.inner.realloc(ptr, layout, new_size) }
    }
}

/// This thread's counts so far (all zero unless [`CountingAlloc`] is the global allocator).
pub fn thread_counts() -> AllocCounts {
    COUNTS.try_with(|c| c.get()).unwrap_or_default()
}

/// `true` if [`CountingAlloc`] is this binary's global allocator (checked by allocating once).
pub fn is_installed() -> bool {
    let before = thread_counts();
    let b = std::hint::black_box(Box::new(0u64));
    drop(b);
    thread_counts().allocs > before.allocs
}

/// Runs `f` and returns its result with what it allocated on this thread.
pub fn count_allocations<R>(f: impl FnOnce() -> R) -> (R, AllocCounts) {
    let before = thread_counts();
    let r = f();
    let after = thread_counts();
    (r, after.since(&before))
}

/// Runs `f` and panics if it allocated, reallocated or freed on this thread, or if the counting
/// allocator is not installed (the assertion would be vacuous).
#[track_caller]
pub fn assert_no_alloc<R>(f: impl FnOnce() -> R) -> R {
    assert!(is_installed(), "alloc_guard: CountingAlloc is not the #[global_allocator] of this binary");
    let (r, c) = count_allocations(f);
    assert!(c.is_zero(), "closure allocated: {c:?}");
    r
}
