//! The `--trace` TSV: one row of memory figures per streaming step.

use crate::BenchError;
use crate::memory::{mib, peak_rss_mb, rss_now_mb};
use awmvs_core::alloc::CountingAlloc;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// One TSV row per streaming step (`step` 1..=D, then 2 ring flushes with the offset head, then
/// `end` after the outputs are read back): how memory evolves over the slices of one pass.
pub(crate) struct Trace {
    out: std::io::BufWriter<std::fs::File>,
    start: Instant,
}

impl Trace {
    pub(crate) const HEADER: &str =
        "d\tstep\tseconds\tlive_heap_mib\tstep_peak_heap_mib\trss_mib\thwm_mib";

    pub(crate) fn create(path: &Path) -> Result<Self, BenchError> {
        let file = std::fs::File::create(path)
            .map_err(|e| BenchError::file("creating the trace", path, e))?;
        let mut out = std::io::BufWriter::new(file);
        writeln!(out, "{}", Self::HEADER)?;
        Ok(Self {
            out,
            start: Instant::now(),
        })
    }

    /// Writes the row of the step that just ended (the caller starts the next peak window).
    pub(crate) fn row(
        &mut self,
        heap: &CountingAlloc,
        d: usize,
        step: &dyn std::fmt::Display,
    ) -> Result<(), BenchError> {
        let opt = |v: Option<f64>| v.map_or_else(|| "nan".to_string(), |m| format!("{m:.3}"));
        writeln!(
            self.out,
            "{d}\t{step}\t{:.3}\t{:.3}\t{:.3}\t{}\t{}",
            self.start.elapsed().as_secs_f64(),
            mib(heap.live_bytes()),
            mib(heap.peak_bytes()),
            opt(rss_now_mb()),
            opt(peak_rss_mb()),
        )?;
        self.out.flush()?;
        Ok(())
    }
}
