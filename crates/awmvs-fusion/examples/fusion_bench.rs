//! Times filtering + fusion of one reference view against 10 source views (photometric filter,
//! dynamic consistency check, mean fusion, back-projection with colours) at 640x512 and
//! 1600x1200, on synthetic data, and writes the same inputs for `benches/numpy_fusion.py`.
//!
//! ```text
//! cargo run -p awmvs-fusion --release --example fusion_bench -- [--out DIR] [--sizes 640x512,1600x1200] [--repeat N]
//! ```
//!
//! Per size, an 11-view awmvs-synth scene is rendered (1 sample per pixel, no shadows: only the
//! geometry matters). Its exact depths get deterministic, realistic errors — Gaussian relative
//! noise (σ = 0.15 %) on every pixel and 5 % outliers (depth × U[0.7, 1.3]) — and a confidence
//! (inliers U[0.2, 1], outliers U[0, 0.3]). Under `DIR/WxH/` it writes the `awmvs fuse` layout
//! (`depth/`, `confidence/`, `cams/`, `images/`, `pair.txt`; the reference view lists all 10
//! others as sources), `ppm/%08d.ppm` copies of the images (numpy reads no PNG), and after
//! timing `rust_final.u8` (the reference view's final mask, one byte per pixel),
//! `rust_points.f32` (its points, little-endian x y z) and
//! `rust.json` (timings and counts). Existing data of a size is reused.
//!
//! The timed call is `fuse_view`, run `--repeat` times (median reported), once on one thread
//! and once on the default rayon pool (all cores; `RAYON_NUM_THREADS` overrides).

use awmvs_core::{DepthMap, Grid, RgbImage};
use awmvs_fusion::{FusionConfig, FusionView, MASK_FINAL, fuse_view, load_views};
use awmvs_io::PredictionFolder;
use awmvs_io::{
    DepthLine, MvsCam, PairEntry, PairList, write_atomic, write_cam, write_pair, write_pfm,
    write_png_rgb8,
};
use awmvs_synth::{SynthConfig, generate};
use std::path::{Path, PathBuf};
use std::time::Instant;

type Error = Box<dyn std::error::Error + Send + Sync>;

const VIEWS: usize = 11;
/// The reference view: the middle of the arc, so its sources lie on both sides.
const REF: usize = 5;

/// splitmix64: a deterministic hash, so the inputs depend only on (view, pixel, stream).
fn hash(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

fn unit(view: usize, pixel: usize, stream: u64) -> f64 {
    let h = hash(hash(hash(view as u64) ^ pixel as u64) ^ stream);
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Noisy depth and confidence of a view (see the module docs).
fn corrupt(view: usize, gt: &DepthMap) -> (DepthMap, Grid<f32>) {
    let (w, h) = gt.dims();
    let mut depth = gt.clone();
    let mut conf = Grid::filled(w, h, 0.0f32);
    for i in 0..w * h {
        if !DepthMap::is_valid_depth(gt.data()[i]) {
            continue;
        }
        let d = f64::from(gt.data()[i]);
        let outlier = unit(view, i, 1) < 0.05;
        let (nd, c) = if outlier {
            (d * (0.7 + 0.6 * unit(view, i, 2)), 0.3 * unit(view, i, 3))
        } else {
            // Box–Muller.
            let (u1, u2) = (unit(view, i, 4).max(1e-300), unit(view, i, 5));
            let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            (d * (1.0 + 0.0015 * g), 0.2 + 0.8 * unit(view, i, 6))
        };
        depth.data_mut()[i] = nd as f32;
        conf.data_mut()[i] = c as f32;
    }
    (depth, conf)
}

fn write_ppm(path: &Path, img: &RgbImage) -> Result<(), Error> {
    let (w, h) = img.dims();
    write_atomic(path, |f| {
        f.write_all(format!("P6\n{w} {h}\n255\n").as_bytes())?;
        f.write_all(img.data().as_flattened())
    })?;
    Ok(())
}

fn make_data(dir: &Path, w: usize, h: usize) -> Result<(), Error> {
    let mut cfg = SynthConfig {
        seed: 2024,
        num_views: VIEWS,
        width: w,
        height: h,
        ..SynthConfig::default()
    };
    cfg.render.samples_per_pixel = 1;
    cfg.render.shadows = false;
    cfg.gt_point_stride = 16;
    let t = Instant::now();
    let scene = generate(&cfg)?;
    eprintln!(
        "  rendered {VIEWS} views {w}x{h} in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    for v in 0..VIEWS {
        let (depth, conf) = corrupt(v, &scene.depths[v]);
        write_pfm(&PredictionFolder::new(dir).depth(v), &depth)?;
        write_pfm(&PredictionFolder::new(dir).confidence(v), &conf)?;
        write_png_rgb8(&PredictionFolder::new(dir).image(v), &scene.images[v])?;
        write_ppm(
            &dir.join("ppm").join(format!("{v:08}.ppm")),
            &scene.images[v],
        )?;
        let cam = MvsCam {
            camera: scene.cameras[v],
            depth: DepthLine::MinInterval {
                min: scene.depth_ranges[v].min(),
                interval: (scene.depth_ranges[v].max() - scene.depth_ranges[v].min()) / 191.0,
            },
        };
        write_cam(&PredictionFolder::new(dir).cam(v), &cam)?;
    }
    // Every view lists all others, best pair score first (views without a score last).
    let entries = (0..VIEWS)
        .map(|v| {
            let mut sources: Vec<(usize, f64)> = scene.pairs[v].clone();
            for o in 0..VIEWS {
                if o != v && !sources.iter().any(|&(s, _)| s == o) {
                    sources.push((o, 0.0));
                }
            }
            PairEntry { ref_id: v, sources }
        })
        .collect();
    write_pair(&PredictionFolder::new(dir).pair(), &PairList { entries })?;
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_view(
    views: &[FusionView],
    cfg: &FusionConfig,
    repeat: usize,
) -> Result<(f64, awmvs_fusion::ViewFusion), Error> {
    let reference = &views[REF];
    let sources: Vec<&FusionView> = reference
        .sources
        .iter()
        .take(cfg.max_sources)
        .map(|&s| &views[s])
        .collect();
    let mut times = Vec::with_capacity(repeat);
    let mut last = None;
    for _ in 0..repeat {
        let t = Instant::now();
        let out = fuse_view(reference, &sources, cfg, true)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(out);
    }
    let out = last.ok_or("--repeat must be at least 1")?;
    Ok((median(times), out))
}

fn main() -> Result<(), Error> {
    let mut out = PathBuf::from("target/bench-fusion");
    let mut sizes = vec![(640usize, 512usize), (1600, 1200)];
    let mut repeat = 5usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--out" => out = PathBuf::from(value()?),
            "--repeat" => repeat = value()?.parse()?,
            "--sizes" => {
                sizes = value()?
                    .split(',')
                    .map(|s| -> Result<(usize, usize), Error> {
                        let (w, h) = s.split_once('x').ok_or("sizes look like 640x512")?;
                        Ok((w.parse()?, h.parse()?))
                    })
                    .collect::<Result<_, _>>()?
            }
            "-h" | "--help" => {
                println!("fusion_bench [--out DIR] [--sizes 640x512,1600x1200] [--repeat N]");
                return Ok(());
            }
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    // The paper's thresholds: what benches/numpy_fusion.py implements.
    let cfg = FusionConfig::paper();
    let threads = rayon::current_num_threads();
    println!(
        "fusion of one reference view with {} sources (photometric + dynamic check + mean fusion + back-projection), median of {repeat}",
        VIEWS - 1
    );
    println!(
        "{:>10} {:>12} {:>14} {:>10} {:>10}",
        "size",
        "1 thread ms",
        format!("{threads} threads ms"),
        "kept %",
        "points"
    );
    for (w, h) in sizes {
        let dir = out.join(format!("{w}x{h}"));
        if !PredictionFolder::new(&dir).pair().is_file() {
            eprintln!("  writing inputs to {}", dir.display());
            make_data(&dir, w, h)?;
        }
        let views = load_views(&dir)?.views;
        if views.len() != VIEWS {
            return Err(format!("{}: expected {VIEWS} views", dir.display()).into());
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        let (t1, out1) = pool.install(|| time_view(&views, &cfg, repeat))?;
        let (tn, outn) = time_view(&views, &cfg, repeat)?;
        if out1 != outn {
            return Err("results differ between 1 and N threads".into());
        }
        let r = &outn.report;
        println!(
            "{:>10} {:>12.1} {:>14.1} {:>10.2} {:>10}",
            format!("{w}x{h}"),
            t1,
            tn,
            100.0 * r.kept_fraction(),
            r.points
        );
        let mask: Vec<u8> = outn
            .mask
            .data()
            .iter()
            .map(|&m| u8::from(m & MASK_FINAL != 0))
            .collect();
        write_atomic(&dir.join("rust_final.u8"), |f| f.write_all(&mask))?;
        let xyz: Vec<u8> = outn
            .points
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        write_atomic(&dir.join("rust_points.f32"), |f| f.write_all(&xyz))?;
        let json = format!(
            "{{\"width\": {w}, \"height\": {h}, \"reference\": {REF}, \"sources\": {}, \"ms_1_thread\": {t1:.3}, \"ms_n_threads\": {tn:.3}, \"threads\": {threads}, \"final_px\": {}, \"valid_px\": {}, \"points\": {}}}\n",
            r.sources.len(),
            r.final_px,
            r.valid_px,
            r.points
        );
        write_atomic(&dir.join("rust.json"), |f| f.write_all(json.as_bytes()))?;
    }
    Ok(())
}
