//! A heap-counting global allocator: live and peak bytes of every allocation in the process.
//!
//! The process's peak RSS (`VmHWM`) mixes what the program holds with what the system
//! allocator keeps cached or fragmented, and at 1600x1200 that part swings by hundreds of MB
//! from one run to the next. The live-heap count is what the algorithm itself holds, to the byte,
//! so "memory does not grow with D" can be checked exactly: the binary and the memory tests
//! install [`CountingAlloc`] with `#[global_allocator]`. The cost is two relaxed atomic updates
//! per allocation (tensors are few and large).
//!
//! **Page faults.** The network allocates fresh tensors of the same few sizes for every depth
//! slice, tens of MB each at 640x512. glibc serves such blocks with `mmap` and returns them to
//! the kernel on free, so every slice faulted its output pages in again, 4 KiB at a time: 1.7
//! million faults and a sixth of the time of a 640x512 streaming pass in the kernel
//! (docs/performance.md). [`tune_system_allocator`] (called first thing by the `awmvs` binary)
//! keeps blocks up to glibc's largest `mmap` threshold on the heap, the heap from being trimmed
//! and growing in large steps, and [`CountingAlloc`] asks for transparent huge pages on blocks of at least
//! [`HUGE_PAGE_HINT_BYTES`] (`madvise(MADV_HUGEPAGE)`, which the kernel honours in its default
//! `madvise` mode): one fault per 2 MiB instead of 512. `AWMVS_MALLOC=system` leaves glibc as
//! it is (for comparisons).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Blocks at least this large get the transparent-huge-page hint (when tuning is on); a huge
/// page needs an aligned 2 MiB inside the block, and neighbouring hinted blocks on the heap
/// join into one hinted range.
pub const HUGE_PAGE_HINT_BYTES: usize = 1 << 20;
/// glibc's `M_MMAP_THRESHOLD`: blocks up to this size come from the heap, not from `mmap` (its
/// largest allowed value on 64-bit targets).
pub const MMAP_THRESHOLD_BYTES: usize = 32 << 20;
/// glibc's `M_TRIM_THRESHOLD`: free memory at the heap's top kept before it is returned.
pub const TRIM_THRESHOLD_BYTES: usize = 1 << 30;
/// glibc's `M_TOP_PAD`: extra memory taken each time the heap grows, so that it grows in few,
/// large steps (room for huge pages) rather than block by block.
pub const TOP_PAD_BYTES: usize = 64 << 20;
/// The environment variable that switches the tuning off: `AWMVS_MALLOC=system`.
pub const MALLOC_ENV: &str = "AWMVS_MALLOC";

/// Whether [`CountingAlloc`] gives large blocks the huge-page hint (set by
/// [`tune_system_allocator`]).
static HUGE_PAGE_HINT: AtomicBool = AtomicBool::new(false);

/// Tunes glibc's allocator for the network's large, short-lived tensors (see the module doc):
/// heap blocks up to [`MMAP_THRESHOLD_BYTES`], trimming above [`TRIM_THRESHOLD_BYTES`], growth
/// by [`TOP_PAD_BYTES`], and the huge-page hint in [`CountingAlloc`]. Does nothing when `AWMVS_MALLOC=system`, or off Linux
/// with glibc. Returns whether it tuned. Call it once, before the heavy work starts.
pub fn tune_system_allocator() -> bool {
    if std::env::var(MALLOC_ENV).is_ok_and(|v| v == "system") {
        return false;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only sets glibc's malloc parameters; the values are in range.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES as libc::c_int);
            libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES as libc::c_int);
            libc::mallopt(libc::M_TOP_PAD, TOP_PAD_BYTES as libc::c_int);
        }
        HUGE_PAGE_HINT.store(true, Ordering::Relaxed);
        true
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// Asks the kernel to back the whole 4 KiB pages of `[p, p + len)` with transparent huge pages
/// where it can; a hint, whose failure changes nothing.
fn advise_huge_pages(p: *mut u8, len: usize) {
    #[cfg(target_os = "linux")]
    if len >= HUGE_PAGE_HINT_BYTES && HUGE_PAGE_HINT.load(Ordering::Relaxed) {
        const PAGE: usize = 4096;
        let start = (p as usize).next_multiple_of(PAGE);
        let end = (p as usize + len) / PAGE * PAGE;
        if end > start {
            // SAFETY: the range lies inside a block just allocated for the caller; MADV_HUGEPAGE
            // changes how the kernel backs it, never its contents.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (p, len);
}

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
            advise_huge_pages(p, layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            self.installed.store(true, Ordering::Relaxed);
            self.grow(layout.size());
            advise_huge_pages(p, layout.size());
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
            advise_huge_pages(p, new_size);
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

    #[test]
    fn tuning_keeps_large_blocks_intact_and_counted() {
        let tuned = tune_system_allocator();
        assert_eq!(
            tuned,
            cfg!(all(target_os = "linux", target_env = "gnu"))
                && std::env::var(MALLOC_ENV).map_or(true, |v| v != "system")
        );
        let a = CountingAlloc::new();
        // Unaligned sizes around the hint threshold, one far above glibc's mmap threshold.
        for size in [
            HUGE_PAGE_HINT_BYTES - 1,
            HUGE_PAGE_HINT_BYTES + 12345,
            40 << 20,
        ] {
            let layout = Layout::from_size_align(size, 16).unwrap();
            unsafe {
                let p = a.alloc_zeroed(layout);
                assert!(!p.is_null());
                let block = std::slice::from_raw_parts_mut(p, size);
                assert!(block.iter().all(|&b| b == 0), "zeroed ({size} bytes)");
                for (i, b) in block.iter_mut().enumerate() {
                    *b = (i % 251) as u8;
                }
                assert!(block.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
                assert_eq!(a.live_bytes(), size);
                a.dealloc(p, layout);
            }
        }
        assert_eq!(a.live_bytes(), 0);
    }
}
