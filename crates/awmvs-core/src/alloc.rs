//! A heap-counting global allocator: live and peak bytes of every allocation in the process.
//!
//! The process's peak RSS (`VmHWM`) mixes what the program holds with what the system
//! allocator keeps cached or fragmented, and at 1600x1200 that part swings by hundreds of MB
//! from one run to the next. The live-heap count is what the algorithm itself holds, to the byte,
//! so "memory does not grow with D" can be checked exactly: the binary and the memory tests
//! install [`CountingAlloc`] with `#[global_allocator]`. The cost is two relaxed atomic updates
//! per allocation (tensors are few and large).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// [`System`] plus counters; install it with
/// `#[global_allocator] static A: CountingAlloc = CountingAlloc::new();`.
pub struct CountingAlloc {
    live: AtomicUsize,
    peak: AtomicUsize,
    installed: AtomicBool,
}

impl CountingAlloc {
    pub const fn new() -> Self {
        Self {
            live: AtomicUsize::new(0),
            peak: AtomicUsize::new(0),
            installed: AtomicBool::new(false),
        }
    }

    fn grow(&self, bytes: usize) {
        let now = self.live.fetch_add(bytes, Ordering::Relaxed) + bytes;
        self.peak.fetch_max(now, Ordering::Relaxed);
    }

    fn shrink(&self, bytes: usize) {
        self.live.fetch_sub(bytes, Ordering::Relaxed);
    }

    /// Whether this allocator has served an allocation (i.e. it is the global one).
    pub fn is_installed(&self) -> bool {
        self.installed.load(Ordering::Relaxed)
    }

    /// Bytes allocated and not yet freed.
    pub fn live_bytes(&self) -> usize {
        self.live.load(Ordering::Relaxed)
    }

    /// The most bytes live at once since the start or the last [`reset_peak`](Self::reset_peak).
    pub fn peak_bytes(&self) -> usize {
        self.peak.load(Ordering::Relaxed)
    }

    /// Starts a new peak window at the current live count; returns the old peak.
    pub fn reset_peak(&self) -> usize {
        self.peak.swap(self.live_bytes(), Ordering::Relaxed)
    }
}

impl Default for CountingAlloc {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: every call is forwarded to `System` with the caller's layout and pointer unchanged;
// the counters only observe sizes.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            self.installed.store(true, Ordering::Relaxed);
            self.grow(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            self.installed.store(true, Ordering::Relaxed);
            self.grow(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout (alloc/realloc above).
        unsafe { System.dealloc(ptr, layout) };
        self.shrink(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            // Grow before shrinking so the peak sees the moment both blocks may exist.
            self.grow(new_size);
            self.shrink(layout.size());
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_live_and_peak_bytes_of_direct_calls() {
        let a = CountingAlloc::new();
        assert!(!a.is_installed());
        let big = Layout::from_size_align(1 << 20, 64).unwrap();
        let small = Layout::from_size_align(100, 8).unwrap();
        unsafe {
            let p = a.alloc(big);
            let q = a.alloc_zeroed(small);
            assert!(!p.is_null() && !q.is_null());
            assert_eq!(*q, 0);
            assert_eq!(a.live_bytes(), (1 << 20) + 100);
            a.dealloc(p, big);
            assert_eq!(a.live_bytes(), 100);
            assert_eq!(a.peak_bytes(), (1 << 20) + 100);
            assert_eq!(a.reset_peak(), (1 << 20) + 100);
            assert_eq!(a.peak_bytes(), 100);
            let r = a.realloc(q, small, 300);
            assert!(!r.is_null());
            assert_eq!(a.live_bytes(), 300);
            assert_eq!(a.peak_bytes(), 400);
            a.dealloc(r, Layout::from_size_align(300, 8).unwrap());
        }
        assert_eq!(a.live_bytes(), 0);
        assert!(a.is_installed());
    }
}
