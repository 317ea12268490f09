//! `awmvs bench kernels`: the network's conv2d kernels against burn-flex's and the GEMM peak
//! (see the command's help).

use anyhow::{Context, Result, bail};
use awmvs_net::kernel_bench::{gemm_peak_gflops, measure_conv, network_conv_cases};
use std::path::PathBuf;

/// Options of `awmvs bench kernels`.
#[derive(Debug, clap::Args)]
pub struct KernelsArgs {
    /// Thread counts to measure at, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Image width of the network's input.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Image height of the network's input.
    #[arg(long, default_value_t = 128)]
    pub height: usize,
    /// Views (DRENet runs on each).
    #[arg(long, default_value_t = 3)]
    pub views: usize,
    /// Keep calling each pass for at least this long (the fastest call counts).
    #[arg(long, default_value_t = 0.3, value_name = "S")]
    pub seconds: f64,
    /// Only the layers whose name contains this text (e.g. `logit`, `gate`, `DRENet`).
    #[arg(long, value_name = "TEXT")]
    pub layers: Option<String>,
    /// Also write the measurements as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

pub fn run(a: KernelsArgs) -> Result<()> {
    if a.threads.is_empty() || a.threads.contains(&0) {
        bail!("--threads: expected counts >= 1, found {:?}", a.threads);
    }
    if a.width < 8 || a.height < 8 || !a.width.is_multiple_of(4) || !a.height.is_multiple_of(4) {
        bail!(
            "--width/--height: expected multiples of 4 of at least 8, found {}x{}",
            a.width,
            a.height
        );
    }
    if a.views == 0 {
        bail!("--views: expected at least 1");
    }
    let mut cases = network_conv_cases(a.height, a.width, a.views);
    if let Some(text) = &a.layers {
        cases.retain(|c| c.name.contains(text.as_str()));
        if cases.is_empty() {
            bail!("--layers {text:?}: no layer of the network matches");
        }
    }
    let mut results = Vec::new();
    println!(
        "{:<24} {:<12} {:<9} {:>7} {:>9} {:>9} {:>8} {:>8} {:>7} {:>8} {:>9} {:>7} {:>10}",
        "layer",
        "pass",
        "kernel",
        "threads",
        "ours ms",
        "burn ms",
        "ours GF",
        "burn GF",
        "ours %",
        "floor ms",
        "of bound",
        "speedup",
        "vs im2col"
    );
    for &threads in &a.threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .context("building the thread pool")?;
        let peak = gemm_peak_gflops(threads, a.seconds.max(0.5));
        pool.install(|| {
            for case in &cases {
                for t in measure_conv(case, a.seconds) {
                    let vs_direct = t
                        .direct_seconds
                        .map_or("-".to_string(), |d| format!("{:.2}x", d / t.ours_seconds));
                    println!(
                        "{:<24} {:<12} {:<9} {:>7} {:>9.2} {:>9.2} {:>8.1} {:>8.1} {:>6.0}% {:>8.3} {:>8.0}% {:>6.2}x {:>10}",
                        t.case.name,
                        t.pass.name(),
                        t.kernel.name(),
                        threads,
                        1e3 * t.ours_seconds,
                        1e3 * t.burn_seconds,
                        t.ours_gflops,
                        t.burn_gflops,
                        100.0 * t.ours_gflops / peak,
                        1e3 * t.floor_seconds,
                        100.0 * t.of_bound(peak),
                        t.burn_seconds / t.ours_seconds,
                        vs_direct
                    );
                    results.push(t);
                }
            }
        });
        println!("GEMM peak at {threads} thread(s): {peak:.1} GFLOP/s");
    }
    println!("load average {}", awmvs_bench::load::load_averages());
    println!(
        "gemm microkernels: {}",
        awmvs_net::gemm_peak::gemm_microkernels()
    );
    println!(
        "narrow kernel: {}",
        awmvs_net::kernels::narrow::Path::best().name()
    );
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&results)?;
        awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
