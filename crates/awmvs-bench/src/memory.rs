//! The process's memory as Linux reports it (`/proc/self/status`) and the counting allocator's.

use awmvs_core::alloc::CountingAlloc;

/// The process's peak resident set size in MiB (`VmHWM` of /proc/self/status), `None` off Linux.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_vmhwm(&status)
}

fn parse_vmhwm(status: &str) -> Option<f64> {
    parse_status_mib(status, "VmHWM:")
}

/// A `kB` field of /proc/self/status in MiB.
fn parse_status_mib(status: &str, field: &str) -> Option<f64> {
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The process's current resident set (`VmRSS`), MiB.
pub(crate) fn rss_now_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_status_mib(&status, "VmRSS:")
}

/// Peak live heap of one D's runs, MiB: `infer_peak` for inference, the allocator's window
/// (reset at the start of the D) for training; `None` when the counting allocator is not the
/// global one.
pub(crate) fn heap_peak_mb(heap: &CountingAlloc, infer_peak: usize) -> Option<f64> {
    heap.is_installed()
        .then(|| mib(infer_peak.max(heap.peak_bytes())))
}

pub(crate) fn mib(bytes: usize) -> f64 {
    bytes as f64 / (1024.0 * 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vmhwm_is_read_in_mib() {
        let status = "Name:\tawmvs\nVmPeak:\t  999 kB\nVmHWM:\t    2048 kB\nVmRSS:\t 1024 kB\n";
        assert_eq!(parse_vmhwm(status), Some(2.0));
        assert_eq!(parse_vmhwm("Name: x\n"), None);
        if cfg!(target_os = "linux") {
            assert!(peak_rss_mb().unwrap() > 0.0);
        }
    }
}
