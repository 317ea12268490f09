//! Timing of `eval_points` on millions of points (not a test):
//!
//! ```text
//! cargo run -p awmvs-eval --release --example eval_timing -- [POINTS_MILLIONS=3]
//! ```
//!
//! GT and prediction each hold POINTS_MILLIONS million points on a wavy 400 x 400 mm surface
//! (DTU scale); the prediction covers 85% of it with 0.3 mm noise. Thinning at the DTU
//! default 0.2 mm, max_dist 20, τ = 1, 2, 5.

use awmvs_eval::{PointEvalConfig, downsample, eval_points};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn surface(rng: &mut ChaCha8Rng, n: usize, x_max: f64, noise: f64) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| {
            let x = rng.random::<f64>() * x_max;
            let y = rng.random::<f64>() * 400.0;
            // Box–Muller-free noise: a sum of uniforms is close enough for timing.
            let e = (rng.random::<f64>() + rng.random::<f64>() - 1.0) * noise * 2.45;
            let z = 30.0 * (x / 40.0).sin() * (y / 30.0).cos() + e;
            [x as f32, y as f32, z as f32]
        })
        .collect()
}

/// CPU seconds (user + system) of this process so far, from /proc (Linux); wall time on a
/// shared machine says more about the neighbours than about us.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the ")" that closes the command name; utime and stime are fields 14, 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}

/// Runs `f`, printing wall and CPU seconds.
fn timed<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let (t, c) = (Instant::now(), cpu_seconds());
    let out = f();
    let cpu = c.zip(cpu_seconds()).map(|(a, b)| b - a);
    println!(
        "{what}: {:.2} s wall, {} s CPU",
        t.elapsed().as_secs_f64(),
        cpu.map_or("?".into(), |c| format!("{c:.2}"))
    );
    out
}

fn main() {
    let millions: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3.0);
    let n = (millions * 1e6) as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let gt = surface(&mut rng, n, 400.0, 0.0);
    let pred = surface(&mut rng, n, 340.0, 0.3);
    println!(
        "{} GT points, {} predicted points, {} rayon threads",
        gt.len(),
        pred.len(),
        rayon::current_num_threads()
    );
    let cfg = PointEvalConfig::default();

    let f: Vec<[f64; 3]> = pred.iter().map(|p| p.map(f64::from)).collect();
    let kept = timed("thinning alone", || {
        downsample(&f, cfg.downsample, cfg.seed)
    });
    println!(
        "  {} of {} points kept at {} mm",
        kept.len(),
        f.len(),
        cfg.downsample
    );

    let r = match timed("eval_points (thinning + 2 k-d trees + queries)", || {
        eval_points(&pred, &gt, &cfg, None, None)
    }) {
        Ok(e) => e.report,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    print!("{}", r.table());

    let no_thin = PointEvalConfig {
        downsample: 0.0,
        ..cfg
    };
    if let Err(e) = timed("eval_points without thinning (all points queried)", || {
        eval_points(&pred, &gt, &no_thin, None, None)
    }) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
