//! Streaming inference keeps memory independent of D: the live heap, counted to the byte by
//! [`CountingAlloc`], and (on Linux) the process high-water mark.

mod common;

use awmvs_core::alloc::CountingAlloc;
use awmvs_net::burn::tensor::Device;
use awmvs_net::{AwmvsNet, MvsBatch, NetConfig};
use common::random_batch;

#[global_allocator]
static HEAP: CountingAlloc = CountingAlloc::new();

/// Peak resident memory of this process so far, in bytes (`VmHWM`), where /proc has it.
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Live heap after each step and the heap peak of the whole pass (outputs read back).
fn trace(net: &AwmvsNet, batch: &MvsBatch) -> (Vec<usize>, usize) {
    HEAP.reset_peak();
    let mut s = net.streaming(batch).unwrap();
    let mut live = Vec::new();
    while s.step() {
        live.push(HEAP.live_bytes());
    }
    let depth = s.finish().unwrap().depth.into_data();
    assert!(depth.num_elements() > 0);
    (live, HEAP.peak_bytes())
}

/// One test only in this binary, so that nothing else moves the counters or the high-water mark.
#[test]
fn streaming_memory_does_not_grow_with_the_number_of_hypotheses() {
    assert!(HEAP.is_installed());
    let device = Device::flex();
    let net = AwmvsNet::new(NetConfig::default(), &device).unwrap();
    let (v, h, w) = (3, 64, 80);
    // Warm up allocators and thread pools with a sweep.
    let _ = trace(&net, &random_batch(1, v, h, w, 8, &device));
    let (live_short, heap_short) = trace(&net, &random_batch(1, v, h, w, 100, &device));
    let rss_short = peak_rss();
    let d = 200;
    let (live_long, heap_long) = trace(&net, &random_batch(1, v, h, w, d, &device));

    // Between steps the same tensors are alive at every slice: once the rings are full (step 3),
    // the live heap is the same to within a few small host buffers, and it does not drift.
    let one_map = h * w * 4;
    for live in [&live_short, &live_long] {
        let steady = &live[3..live.len() - 2];
        let (lo, hi) = (*steady.iter().min().unwrap(), *steady.iter().max().unwrap());
        eprintln!(
            "live heap between steps: {lo}..{hi} bytes over {} steps",
            steady.len()
        );
        assert!(
            hi - lo < one_map / 4,
            "live heap between steps varies by {} bytes (a 1-channel map is {one_map})",
            hi - lo
        );
    }
    let drift = live_long[live_long.len() - 3] as i64 - live_long[3] as i64;
    assert!(
        drift.unsigned_abs() < one_map as u64 / 4,
        "live heap drifted by {drift} bytes over D = {d}"
    );

    // The pass's peak: keeping the stacked h4 states alone would add half an 8-channel D-volume
    // from D = 100 to 200; what may differ is the hypothesis vectors (a few hundred floats).
    let volume = 8 * d * h * w * 4;
    let growth = heap_long.saturating_sub(heap_short);
    eprintln!(
        "peak heap {heap_short} → {heap_long} bytes (+{growth}); 8-channel D-volume {volume}"
    );
    assert!(
        growth < one_map,
        "peak heap grew by {growth} bytes from D = 100 to {d} (a 1-channel map is {one_map})"
    );
    assert!(
        heap_short > 8 * h * w * 4,
        "the peak must hold the features"
    );

    // The same on the resident set, which also counts what the allocator keeps.
    if let (Some(short), Some(long)) = (rss_short, peak_rss()) {
        let grown = long.saturating_sub(short);
        eprintln!("peak RSS {short} → {long} bytes (+{grown})");
        assert!(
            grown < volume / 4,
            "peak RSS grew by {grown} bytes from D = 100 to {d}"
        );
    }
}
