//! Times `generate` on the default 7-view 640x512 scene and a small 3-view 160x128 one.
//!
//! `cargo run -p awmvs-synth --release --example synth_bench [out_dir]` also writes PPM
//! previews of the images and depth maps of the large scene to `out_dir`.

use awmvs_synth::{SynthConfig, generate};
use std::io::Write;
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
        let holes: usize = scene.depths.iter().map(|d| d.data().iter().filter(|&&z| z <= 0.0).count()).sum();
        println!(
            "{views} views {w}x{h}: {dt:.2} s, {} GT points, holes {:.2}%, pairs[0] {:?}",
            scene.gt_points.len(),
            100.0 * holes as f64 / (views * w * h) as f64,
            &scene.pairs[0][..scene.pairs[0].len().min(3)]
        );
        for (v, r) in scene.depth_ranges.iter().enumerate() {
            println!("  view {v}: depth [{:.3}, {:.3}]", r.min(), r.max());
        }
        if let (Some(dir), true) = (&out, w == 640) {
            std::fs::create_dir_all(dir)?;
            for (v, (img, dep)) in scene.images.iter().zip(&scene.depths).enumerate() {
                let mut f = std::fs::File::create(format!("{dir}/img{v}.ppm"))?;
                write!(f, "P6\n{} {}\n255\n", img.width(), img.height())?;
                f.write_all(img.data().as_flattened())?;
                let r = scene.depth_ranges[v];
                let mut f = std::fs::File::create(format!("{dir}/dep{v}.pgm"))?;
                write!(f, "P5\n{} {}\n255\n", dep.width(), dep.height())?;
                let bytes: Vec<u8> = dep
                    .data()
                    .iter()
                    .map(|&z| if z > 0.0 { (255.0 * (f64::from(z) - r.min()) / (r.max() - r.min())) as u8 } else { 0 })
                    .collect();
                f.write_all(&bytes)?;
            }
        }
    }
    Ok(())
}
