//! Times `generate` on the default 7-view 640x512 scene and on a small 3-view 160x128 one.
//!
//! `cargo run -p awmvs-synth --release --example synth_bench [out_dir]` also writes the large
//! scene to `out_dir` in the MVSNet layout.

use awmvs_synth::{SynthConfig, generate, write_scene};
use std::path::Path;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1);
    for (views, w, h) in [(7, 640, 512), (3, 160, 128)] {
        let cfg = SynthConfig {
            num_views: views,
            width: w,
            height: h,
            ..SynthConfig::default()
        };
        let t = Instant::now();
        let scene = generate(&cfg)?;
        let dt = t.elapsed().as_secs_f64();
        let holes: usize = scene
            .depths
            .iter()
            .map(|d| d.data().iter().filter(|&&z| z <= 0.0).count())
            .sum();
        println!(
            "{views} views {w}x{h}: generate {dt:.2} s, {} GT points, holes {:.2}%",
            scene.gt_points.len(),
            100.0 * holes as f64 / (views * w * h) as f64,
        );
        if let (Some(dir), true) = (&out, w == 640) {
            let t = Instant::now();
            write_scene(&scene, Path::new(dir), &cfg)?;
            println!("  written to {dir} in {:.2} s", t.elapsed().as_secs_f64());
        }
    }
    Ok(())
}
