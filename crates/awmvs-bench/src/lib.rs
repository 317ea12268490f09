//! awmvs's network benchmark as a library (`awmvs bench net` adapts it).
//!
//! - [`case`]: one case (kind, size, V, D) measured in this process: time per pass, peak RSS
//!   and peak live heap ([`measure`]); the hidden `awmvs bench net-case` prints its
//!   [`CaseOutput`] as one JSON line.
//! - [`runner`]: that command run in a child process of a given binary, so that each peak RSS
//!   is its own.
//! - `probe`: small probes fitted as `a + b·D` and extrapolated in the pixel count, as
//!   `benches/pytorch_net_bench.py` does.
//! - [`net`]: every case estimated, and run where the estimate fits the limits ([`run_net`]);
//!   progress as [`NetEvent`]s.
//! - [`report`] and [`table`]: the cases, the JSON both benches write, the comparison table.
//! - [`load`]: the load average printed beside every benchmark.

pub mod case;
mod error;
pub mod load;
mod memory;
pub mod net;
mod probe;
pub mod report;
pub mod runner;
pub mod table;
mod trace;

pub use case::{CaseConfig, CaseOutput, DepthRun, measure, measure_in_pool};
pub use error::BenchError;
pub use memory::peak_rss_mb;
pub use net::{NetBench, NetBenchConfig, NetEvent, run_net};
pub use report::{Case, CaseResult, How, Kind, Report, Tape};

/// The unit tests count the heap as the binary does.
#[cfg(test)]
#[global_allocator]
pub(crate) static TEST_HEAP: awmvs_core::alloc::CountingAlloc =
    awmvs_core::alloc::CountingAlloc::new();
