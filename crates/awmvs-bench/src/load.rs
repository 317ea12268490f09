//! The machine's load average, printed beside every benchmark's numbers.

/// The one-minute load average (Linux).
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// A load average as `0.42`, `n/a` where unknown.
pub fn fmt_load(load: Option<f64>) -> String {
    load.map_or("n/a".into(), |l| format!("{l:.2}"))
}

/// The one-, five- and fifteen-minute load averages as `/proc/loadavg` writes them
/// (`0.42 0.37 0.30`), `unknown` off Linux.
pub fn load_averages() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn load_averages_are_formatted() {
        assert_eq!(fmt_load(Some(0.4249)), "0.42");
        assert_eq!(fmt_load(None), "n/a");
        if cfg!(target_os = "linux") {
            assert!(load_average().is_some());
            assert_eq!(load_averages().split(' ').count(), 3);
        }
    }
}
