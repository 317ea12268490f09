//! `awmvs bench gemm`: the GEMM peak of this CPU (see the command's help).

use anyhow::{Context, Result, bail};
use awmvs_net::gemm_peak::{default_shapes, gemm_microkernels, measure_gemm};
use std::path::PathBuf;

/// Options of `awmvs bench gemm`.
#[derive(Debug, clap::Args)]
pub struct GemmArgs {
    /// Thread counts to measure at, comma-separated (1 runs without parallelism).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Keep calling each shape for at least this long (the fastest call counts).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub seconds: f64,
    /// Smaller shapes and 0.1 s each (a smoke run).
    #[arg(long)]
    pub quick: bool,
    /// Also write the measurements as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

pub fn run(a: GemmArgs) -> Result<()> {
    if a.threads.is_empty() || a.threads.contains(&0) {
        bail!("--threads: expected counts >= 1, found {:?}", a.threads);
    }
    if !(a.seconds.is_finite() && a.seconds >= 0.0) {
        bail!(
            "--seconds: expected a finite value >= 0, found {}",
            a.seconds
        );
    }
    let seconds = if a.quick {
        a.seconds.min(0.1)
    } else {
        a.seconds
    };
    let pool = rayon::current_num_threads();
    if let Some(&t) = a.threads.iter().find(|&&t| t > pool) {
        tracing::warn!("{t} threads asked for but rayon's pool has {pool} (RAYON_NUM_THREADS)");
    }
    let shapes = default_shapes(a.quick);
    let mut results = Vec::new();
    println!(
        "{:<24} {:>6} {:>6} {:>6} {:>7} {:>10} {:>8} {:>9}",
        "shape", "m", "n", "k", "threads", "best ms", "GFLOP/s", "of peak"
    );
    for &threads in &a.threads {
        let mut peak = None;
        for shape in &shapes {
            let r = measure_gemm(shape, threads, seconds);
            let of_peak = *peak.get_or_insert(r.gflops);
            println!(
                "{:<24} {:>6} {:>6} {:>6} {:>7} {:>10.3} {:>8.1} {:>8.0}%",
                shape.name,
                shape.m,
                shape.n,
                shape.k,
                threads,
                1e3 * r.best_seconds,
                r.gflops,
                100.0 * r.gflops / of_peak
            );
            results.push(r);
        }
    }
    println!(
        "peak = the square product at the same thread count; load average {}",
        awmvs_bench::load::load_averages()
    );
    println!("gemm microkernels: {}", gemm_microkernels());
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&results)?;
        awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
