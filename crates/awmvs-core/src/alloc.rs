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
//!
//! **Blocks above the `mmap` threshold.** glibc cannot keep blocks over 32 MiB on its heap: it
//! maps each one fresh and unmaps it on free, and the kernel clears every page of it again
//! when it is touched. At 1600x1200 a 32-channel map is 245 MB and a streaming slice makes
//! several; at 640x512 they are 42 MB. [`CountingAlloc`] therefore keeps up to
//! [`BLOCK_CACHE_SLOTS`] freed blocks of at least [`BLOCK_CACHE_MIN_BYTES`] and hands one out
//! again for an allocation of its alignment that it exceeds by at most a
//! [`BLOCK_CACHE_SLACK`]th of the allocation's size (the smallest that fits; zeroed with a
//! `memset` where zeroed memory is asked for). The oldest goes back to the system when the slots are full, and when
//! an allocation finds none and a fresh block is mapped, the oldest go back until the kept
//! and the live large blocks together are no more than the most that were live at once: so
//! the cache does not raise the large blocks' peak. [`release_cached_blocks`] hands them back
//! when a stage that makes them is done (the end of a prediction). The live and peak counts
//! are not changed by it: a kept block is not live.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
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
/// Freed blocks at least this large are kept for reuse (when tuning is on): the blocks glibc
/// serves with `mmap` ([`MMAP_THRESHOLD_BYTES`]).
pub const BLOCK_CACHE_MIN_BYTES: usize = MMAP_THRESHOLD_BYTES;
/// Most freed blocks kept for reuse at once (a streaming pass at 1600x1200 has about a dozen
/// such blocks live at once).
pub const BLOCK_CACHE_SLOTS: usize = 64;
/// A kept block serves an allocation it exceeds by at most `1 / BLOCK_CACHE_SLACK` of the
/// allocation's size (the network's large tensors come in many sizes: 8, 12, 16, 24, 32, 40,
/// 48, 64 and 96 planes).
pub const BLOCK_CACHE_SLACK: usize = 4;
/// The environment variable that switches the tuning off: `AWMVS_MALLOC=system`.
pub const MALLOC_ENV: &str = "AWMVS_MALLOC";

/// Whether [`CountingAlloc`] gives large blocks the huge-page hint (set by
/// [`tune_system_allocator`]).
static HUGE_PAGE_HINT: AtomicBool = AtomicBool::new(false);
/// Whether [`CountingAlloc`] keeps freed large blocks for reuse (set by
/// [`tune_system_allocator`]).
static BLOCK_CACHE_ON: AtomicBool = AtomicBool::new(false);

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
        BLOCK_CACHE_ON.store(true, Ordering::Relaxed);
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

/// A freed block kept for reuse: its start, size and alignment, and when it came in.
#[derive(Clone, Copy)]
struct Cached {
    ptr: *mut u8,
    size: usize,
    align: usize,
    stamp: u64,
}

/// The freed large blocks kept for reuse (see the module doc): at most
/// [`BLOCK_CACHE_SLOTS`] of them, and never more bytes than `peak − live`: the large blocks
/// live now and the most that were live at once. Fixed storage, so that nothing here
/// allocates.
struct BlockCache {
    slots: [Option<Cached>; BLOCK_CACHE_SLOTS],
    /// Bytes of the kept blocks.
    bytes: usize,
    /// Bytes of large blocks live now.
    live: usize,
    /// The most bytes of large blocks live at once.
    peak: usize,
    next_stamp: u64,
}

// SAFETY: the pointers are blocks no one else holds (freed by their owner, not yet handed out
// again); they are only handed out or freed under the cache's lock.
unsafe impl Send for BlockCache {}

/// Blocks the cache lets go of in one call, to be freed after its lock is released.
type Evicted = [Option<Cached>; BLOCK_CACHE_SLOTS];

impl BlockCache {
    const fn new() -> Self {
        Self {
            slots: [None; BLOCK_CACHE_SLOTS],
            bytes: 0,
            live: 0,
            peak: 0,
            next_stamp: 0,
        }
    }

    /// Takes out the smallest kept block that serves `layout` (its alignment, and a size from
    /// `layout.size()` to a [`BLOCK_CACHE_SLACK`]th more), if one is kept.
    fn take(&mut self, layout: Layout) -> Option<*mut u8> {
        let (want, most) = (
            layout.size(),
            layout.size() + layout.size() / BLOCK_CACHE_SLACK,
        );
        let hit = (0..BLOCK_CACHE_SLOTS)
            .filter(|&i| {
                self.slots[i]
                    .is_some_and(|c| (want..=most).contains(&c.size) && c.align == layout.align())
            })
            .min_by_key(|&i| self.slots[i].map_or(usize::MAX, |c| c.size));
        let c = hit.and_then(|i| self.slots[i].take())?;
        self.bytes -= c.size;
        self.live += c.size;
        Some(c.ptr)
    }

    /// Counts a fresh large block of `bytes` as live and lets go of the oldest kept blocks
    /// until kept and live blocks together are within the peak again (into `evicted`).
    fn fresh(&mut self, bytes: usize, evicted: &mut Evicted) {
        self.live += bytes;
        self.peak = self.peak.max(self.live);
        let mut n = 0;
        while self.bytes + self.live > self.peak {
            let Some(oldest) = self.oldest() else { break };
            evicted[n] = self.slots[oldest].take();
            self.bytes -= evicted[n].map_or(0, |c| c.size);
            n += 1;
        }
    }

    /// The slot of the oldest kept block.
    fn oldest(&self) -> Option<usize> {
        (0..BLOCK_CACHE_SLOTS)
            .filter(|&i| self.slots[i].is_some())
            .min_by_key(|&i| self.slots[i].map_or(u64::MAX, |c| c.stamp))
    }

    /// A live large block of `bytes` went away without being kept (a failed allocation, or
    /// the old block of a reallocation).
    fn forget(&mut self, bytes: usize) {
        self.live = self.live.saturating_sub(bytes);
    }

    /// Lets go of every kept block (into `evicted`).
    fn take_all(&mut self, evicted: &mut Evicted) {
        for (slot, out) in self.slots.iter_mut().zip(evicted.iter_mut()) {
            *out = slot.take();
        }
        self.bytes = 0;
    }

    /// Keeps the freed block `ptr` of `layout`; when every slot is taken, the oldest kept
    /// block makes room (into `evicted`).
    fn put(&mut self, ptr: *mut u8, layout: Layout, evicted: &mut Option<Cached>) {
        let size = usable_size(ptr).max(layout.size());
        self.forget(size);
        let slot = match self.slots.iter().position(Option::is_none) {
            Some(i) => i,
            None => {
                let oldest = self.oldest().unwrap_or(0);
                *evicted = self.slots[oldest].take();
                self.bytes -= evicted.map_or(0, |c| c.size);
                oldest
            }
        };
        self.slots[slot] = Some(Cached {
            ptr,
            size,
            align: layout.align(),
            stamp: self.next_stamp,
        });
        self.next_stamp += 1;
        self.bytes += size;
    }
}

/// The usable size of the system block at `ptr` (at least the size it was allocated with).
fn usable_size(ptr: *mut u8) -> usize {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: `ptr` is a live block from `System` (glibc's malloc family).
        unsafe { libc::malloc_usable_size(ptr.cast()) }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        let _ = ptr;
        0
    }
}

/// Gives blocks the cache has let go back to the system.
fn free_all<'a>(evicted: impl IntoIterator<Item = &'a Option<Cached>>) {
    for c in evicted.into_iter().flatten() {
        // SAFETY: a block from `System` with this size and alignment (`Cached` is made from
        // the layout of a freed block only), which the cache held alone and has let go.
        unsafe { System.dealloc(c.ptr, Layout::from_size_align_unchecked(c.size, c.align)) };
    }
}

/// The allocator [`register_global`] was given, for [`release_cached_blocks`].
static GLOBAL: std::sync::OnceLock<&'static CountingAlloc> = std::sync::OnceLock::new();

/// Names `heap`, the process's `#[global_allocator]`, as the one whose kept blocks
/// [`release_cached_blocks`] hands back (the binary calls it first thing). A second call does
/// nothing.
pub fn register_global(heap: &'static CountingAlloc) {
    let _ = GLOBAL.set(heap);
}

/// Hands the kept large blocks of the registered global allocator back to the system (see the
/// module doc); for the end of a stage that made them, so that the next stage starts with
/// only what is live. Does nothing where none is registered.
pub fn release_cached_blocks() {
    if let Some(heap) = GLOBAL.get() {
        heap.release_cached();
    }
}

/// [`System`] plus counters; install it with
/// `#[global_allocator] static A: CountingAlloc = CountingAlloc::new();`.
pub struct CountingAlloc {
    live: AtomicUsize,
    peak: AtomicUsize,
    installed: AtomicBool,
    cache: Mutex<BlockCache>,
}

impl CountingAlloc {
    pub const fn new() -> Self {
        Self {
            live: AtomicUsize::new(0),
            peak: AtomicUsize::new(0),
            installed: AtomicBool::new(false),
            cache: Mutex::new(BlockCache::new()),
        }
    }

    /// Whether blocks of `layout` go through the block cache.
    fn cached(layout: Layout) -> bool {
        layout.size() >= BLOCK_CACHE_MIN_BYTES && BLOCK_CACHE_ON.load(Ordering::Relaxed)
    }

    /// A kept block for `layout`, if there is one ([`BlockCache::take`]).
    fn reuse(&self, layout: Layout) -> Option<*mut u8> {
        if !Self::cached(layout) {
            return None;
        }
        self.lock_cache().take(layout)
    }

    /// The cache's bookkeeping for the fresh system block `p` of `layout`: counted as live,
    /// and the oldest kept blocks freed until kept and live are within the peak again.
    fn note_fresh(&self, p: *mut u8, layout: Layout) {
        if Self::cached(layout) {
            let mut evicted = [None; BLOCK_CACHE_SLOTS];
            self.lock_cache()
                .fresh(usable_size(p).max(layout.size()), &mut evicted);
            free_all(&evicted);
        }
    }

    fn lock_cache(&self) -> std::sync::MutexGuard<'_, BlockCache> {
        self.cache.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Hands every kept block back to the system.
    pub fn release_cached(&self) {
        let mut evicted = [None; BLOCK_CACHE_SLOTS];
        self.lock_cache().take_all(&mut evicted);
        free_all(&evicted);
    }

    /// Bytes of freed blocks kept for reuse.
    pub fn cached_bytes(&self) -> usize {
        self.lock_cache().bytes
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

// SAFETY: every call is forwarded to `System` with the caller's layout and pointer unchanged,
// except that a freed large block may be kept and handed out again, whole, for the same
// layout (or given back to `System` with that layout later); the counters only observe sizes.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if let Some(p) = self.reuse(layout) {
            self.grow(layout.size());
            return p;
        }
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            self.note_fresh(p, layout);
            self.installed.store(true, Ordering::Relaxed);
            self.grow(layout.size());
            advise_huge_pages(p, layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if let Some(p) = self.reuse(layout) {
            // SAFETY: a whole block of `layout.size()` bytes that no one else holds.
            unsafe { std::ptr::write_bytes(p, 0, layout.size()) };
            self.grow(layout.size());
            return p;
        }
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            self.note_fresh(p, layout);
            self.installed.store(true, Ordering::Relaxed);
            self.grow(layout.size());
            advise_huge_pages(p, layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        self.shrink(layout.size());
        if Self::cached(layout) {
            let mut evicted = None;
            self.lock_cache().put(ptr, layout, &mut evicted);
            free_all(&[evicted]);
            return;
        }
        // SAFETY: `ptr` came from `System` with this layout (alloc/realloc above; a reused
        // block came from `System` with the same layout).
        unsafe { System.dealloc(ptr, layout) };
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // The cache counts large live blocks at their usable size: the old one goes, the new
        // one is a fresh block to it.
        let old = Self::cached(layout).then(|| usable_size(ptr).max(layout.size()));
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            // Grow before shrinking so the peak sees the moment both blocks may exist.
            self.grow(new_size);
            self.shrink(layout.size());
            advise_huge_pages(p, new_size);
            if let Some(old) = old {
                self.lock_cache().forget(old);
            }
            // SAFETY: `new_size` with the old alignment is the layout the caller now holds.
            self.note_fresh(p, unsafe {
                Layout::from_size_align_unchecked(new_size, layout.align())
            });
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

    const PAGE: usize = 4096;

    /// Whether `kept` bytes are `n` blocks of `size` (at their usable size: up to a page more
    /// each), or nothing where the cache is off.
    fn kept_one(kept: usize, n: usize, size: usize, on: bool) -> bool {
        if !on {
            return kept == 0;
        }
        (n * size..=n * (size + PAGE)).contains(&kept)
    }

    /// Frees the blocks `ptrs` of `layout`; then the cache holds [`BLOCK_CACHE_SLOTS`] of them.
    fn free_kept_all(a: &CountingAlloc, ptrs: &[usize], layout: Layout) {
        for &p in ptrs {
            unsafe { a.dealloc(p as *mut u8, layout) };
        }
        assert!(kept_one(
            a.cached_bytes(),
            BLOCK_CACHE_SLOTS,
            layout.size(),
            true
        ));
    }

    #[test]
    fn freed_large_blocks_are_reused_by_size_oldest_evicted_first() {
        let on = tune_system_allocator();
        let a = CountingAlloc::new();
        let big = Layout::from_size_align(BLOCK_CACHE_MIN_BYTES + 4100, 16).unwrap();
        unsafe {
            let p = a.alloc(big);
            std::ptr::write_bytes(p, 7, big.size());
            a.dealloc(p, big);
            assert_eq!(a.live_bytes(), 0, "a kept block is not live");
            assert!(kept_one(a.cached_bytes(), 1, big.size(), on));
            // The same layout takes it, zeroed where asked.
            let r = a.alloc_zeroed(big);
            assert_eq!(r == p, on);
            let block = std::slice::from_raw_parts(r, big.size());
            assert!(block.iter().all(|&b| b == 0), "reused block not zeroed");
            assert_eq!(a.live_bytes(), big.size());
            assert_eq!(a.cached_bytes(), 0);
            let q = a.alloc(big);
            a.dealloc(r, big);
            a.dealloc(q, big);
            assert!(kept_one(a.cached_bytes(), 2, big.size(), on));
            // Another size or alignment does not take one; it lets go of kept blocks until
            // kept and live are within the peak of two blocks, here both (so the system may
            // give the same addresses again).
            for layout in [
                Layout::from_size_align(big.size() + big.size() / 2, 16).unwrap(),
                Layout::from_size_align(big.size(), 64).unwrap(),
            ] {
                let o = a.alloc(layout);
                assert!(!o.is_null() && (o as usize).is_multiple_of(layout.align()));
                assert_eq!(a.cached_bytes(), 0);
                a.dealloc(o, layout);
                assert!(kept_one(a.cached_bytes(), 1, layout.size(), on));
            }
        }
        if !on {
            return;
        }
        // A kept block serves a request up to a quarter smaller (best fit), not more.
        assert_eq!(BLOCK_CACHE_SLACK, 4);
        let two = Layout::from_size_align(2 * BLOCK_CACHE_MIN_BYTES, 16).unwrap();
        unsafe {
            let p = a.alloc(two);
            a.dealloc(p, two);
            let far = Layout::from_size_align(two.size() / 10 * 7, 16).unwrap();
            let near = Layout::from_size_align(two.size() / 10 * 9, 16).unwrap();
            let q = a.alloc(near);
            assert_eq!(q, p, "a block a ninth larger serves");
            a.dealloc(q, near);
            assert!(
                kept_one(a.cached_bytes(), 1, two.size(), true),
                "kept at its own size"
            );
            let f = a.alloc(far);
            assert_ne!(f, p);
            a.dealloc(f, far);
            a.release_cached();
        }
        // Slots: one block more than the cache holds; the first one freed is the one let go.
        let n = BLOCK_CACHE_SLOTS + 1;
        let ptrs: Vec<usize> = (0..n).map(|_| unsafe { a.alloc(big) } as usize).collect();
        free_kept_all(&a, &ptrs, big);
        let mut again: Vec<usize> = (0..BLOCK_CACHE_SLOTS)
            .map(|_| unsafe { a.alloc(big) } as usize)
            .collect();
        again.sort();
        let mut newest = ptrs[n - BLOCK_CACHE_SLOTS..].to_vec();
        newest.sort();
        assert_eq!(again, newest);
        free_kept_all(&a, &again, big);
        a.release_cached();
        assert_eq!(a.cached_bytes(), 0);
        assert_eq!(a.live_bytes(), 0);
    }

    #[test]
    fn kept_and_live_blocks_never_exceed_the_live_peak() {
        if !tune_system_allocator() {
            return;
        }
        let a = CountingAlloc::new();
        let sizes = [BLOCK_CACHE_MIN_BYTES, 40 << 20, 48 << 20, 48 << 20];
        let mut live: Vec<(usize, Layout)> = Vec::new();
        let (mut most, mut state, mut kept_most) = (0usize, 12345u64, 0usize);
        for _ in 0..400 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = (state >> 33) as usize;
            if live.len() < 6 && (!r.is_multiple_of(3) || live.is_empty()) {
                let layout = Layout::from_size_align(sizes[r / 3 % sizes.len()], 16).unwrap();
                live.push((unsafe { a.alloc(layout) } as usize, layout));
            } else {
                let (p, layout) = live.swap_remove(r / 3 % live.len());
                unsafe { a.dealloc(p as *mut u8, layout) };
            }
            let now: usize = live.iter().map(|(_, l)| l.size()).sum();
            most = most.max(now);
            assert_eq!(a.live_bytes(), now);
            kept_most = kept_most.max(a.cached_bytes());
            // Kept blocks are counted at their usable size (a page more at most).
            assert!(
                now + a.cached_bytes() <= most + BLOCK_CACHE_SLOTS * PAGE,
                "live {now} + kept {} over the live peak {most}",
                a.cached_bytes()
            );
        }
        for (p, layout) in live {
            unsafe { a.dealloc(p as *mut u8, layout) };
        }
        assert!(a.cached_bytes() <= most);
        assert!(
            kept_most >= 3 * BLOCK_CACHE_MIN_BYTES,
            "the cache kept little: {kept_most}"
        );
    }
}
