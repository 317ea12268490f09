//! Streaming inference keeps memory independent of D (Linux: the process high-water mark).

mod common;

use awmvs_net::burn::tensor::Device;
use awmvs_net::{AwmvsNet, NetConfig};
use common::random_batch;

/// Peak resident memory of this process so far, in bytes (`VmHWM`), where /proc has it.
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// One test only in this binary, so that nothing else moves the high-water mark.
#[test]
fn streaming_memory_does_not_grow_with_the_number_of_hypotheses() {
    let Some(_) = peak_rss() else {
        eprintln!("skipped: no /proc/self/status");
        return;
    };
    let device = Device::flex();
    let net = AwmvsNet::new(NetConfig::default(), &device).unwrap();
    let (v, h, w) = (3, 64, 80);
    // Warm up allocators and thread pools with a sweep, then measure one twice as long.
    let run = |d: usize| {
        let _ = net
            .infer_streaming(&random_batch(1, v, h, w, d, &device))
            .unwrap()
            .depth
            .into_data();
        peak_rss().unwrap()
    };
    let _ = run(8);
    let short = run(100);
    let d = 200;
    let long = run(d);
    // Keeping the stacked h4 states alone would add half this volume from D = 100 to 200.
    let volume = 8 * d * h * w * 4;
    let growth = long.saturating_sub(short);
    eprintln!("peak RSS {short} → {long} bytes (+{growth}); an 8-channel D-volume is {volume}");
    assert!(
        growth < volume / 4,
        "peak memory grew by {growth} bytes from D = 100 to {d}"
    );
}
