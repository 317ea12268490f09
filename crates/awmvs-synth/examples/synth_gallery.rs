//! Renders the pictures of `docs/synth.md`: one small scene with each photo-like effect alone,
//! then with all of them (the `configs/synth_photo.toml` preset), as PNGs.
//!
//! `cargo run -p awmvs-synth --release --example synth_gallery -- OUTDIR [PHOTO_DIR]`
//!
//! With `PHOTO_DIR` (a folder of photos, `tools/photo_textures.py`) it also renders
//! `photo_textures.png` (`scene.textures.photo_prob = 0.6`) and `all_photos.png` (the
//! `configs/synth_phototex.toml` preset with those photos).
//!
//! Single effects use a demonstration strength (stronger than the preset where the preset's
//! would be hard to see at this size); docs/synth.md lists both.

use awmvs_core::colormap::colorize_depth;
use awmvs_synth::{LightKind, RigKind, SynthConfig, SynthScene, generate};
use std::path::{Path, PathBuf};
use std::time::Instant;

const PRESET: &str = include_str!("../../../configs/synth_photo.toml");
const PHOTO_PRESET: &str = include_str!("../../../configs/synth_phototex.toml");

type Edit = fn(&mut SynthConfig);

/// (file stem, what changes) for each picture; every one starts from `base`.
const EFFECTS: [(&str, Edit); 15] = [
    ("plain", |_| {}),
    ("white_balance", |c| {
        c.render.camera.white_balance_jitter = 0.15
    }),
    ("vignetting", |c| c.render.camera.vignetting = 0.5),
    ("blur", |c| c.render.camera.blur_sigma_px = [1.2, 1.2]),
    ("sensor_noise", |c| {
        c.render.camera.full_well_electrons = 400.0;
        c.render.camera.read_noise_electrons = 4.0;
    }),
    ("jpeg", |c| c.render.camera.jpeg_quality = 25),
    ("area_light", |c| {
        c.render.light.kind = LightKind::Disc;
        c.render.light.size = 1.0;
        c.render.light.samples = 24;
    }),
    ("weak_textures", |c| c.scene.textures.weak_prob = 0.6),
    ("repetitive_textures", |c| {
        c.scene.textures.repetitive_prob = 0.6;
    }),
    ("texture_scales", |c| {
        c.scene.textures.size_factor = [0.3, 3.0]
    }),
    ("rods", |c| c.scene.num_rods = [4, 4]),
    ("occluders", |c| c.scene.num_occluders = [2, 2]),
    ("background", |c| c.scene.num_background = [3, 3]),
    ("walk", |c| c.rig.kind = RigKind::Walk),
    ("all", |_| {}),
];

/// Effects whose GT depth is worth a picture too.
const WITH_DEPTH: [&str; 4] = ["rods", "occluders", "background", "all"];

fn base(seed: u64) -> SynthConfig {
    SynthConfig {
        seed,
        num_views: 2,
        width: 160,
        height: 128,
        ..SynthConfig::default()
    }
}

/// The view to show: 0, or for occluders the one that sees the nearest surface.
fn shown_view(name: &str, scene: &SynthScene) -> usize {
    if name != "occluders" {
        return 0;
    }
    (0..scene.depths.len())
        .min_by(|&a, &b| {
            let near = |v: usize| {
                scene.depths[v]
                    .data()
                    .iter()
                    .copied()
                    .filter(|&z| z > 0.0)
                    .fold(f32::MAX, f32::min)
            };
            near(a).total_cmp(&near(b))
        })
        .unwrap_or(0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: synth_gallery OUTDIR")?,
    );
    std::fs::create_dir_all(&out)?;
    let seed = 3;
    for (name, edit) in EFFECTS {
        let cfg = if name == "all" {
            SynthConfig {
                seed,
                num_views: 2,
                ..SynthConfig::from_toml(PRESET)?
            }
        } else {
            let mut c = base(seed);
            edit(&mut c);
            c
        };
        let t = Instant::now();
        let scene = generate(&cfg)?;
        let v = shown_view(name, &scene);
        write(&out.join(format!("{name}.png")), &scene.images[v])?;
        if WITH_DEPTH.contains(&name) {
            let depth = colorize_depth(&scene.depths[v], None);
            write(&out.join(format!("{name}_depth.png")), &depth)?;
        }
        println!("{name}: {:.2} s", t.elapsed().as_secs_f64());
    }
    if let Some(dir) = std::env::args().nth(2) {
        let mut photo = base(seed);
        photo.scene.textures.photo_prob = 0.6;
        photo.scene.textures.photo_dir = Some(dir.clone().into());
        let mut all = SynthConfig {
            seed,
            num_views: 2,
            ..SynthConfig::from_toml(PHOTO_PRESET)?
        };
        all.scene.textures.photo_dir = Some(dir.into());
        for (name, cfg) in [("photo_textures", photo), ("all_photos", all)] {
            let scene = generate(&cfg)?;
            write(&out.join(format!("{name}.png")), &scene.images[0])?;
            println!("{name}");
        }
    }
    Ok(())
}

fn write(path: &Path, image: &awmvs_core::RgbImage) -> Result<(), awmvs_io::IoError> {
    awmvs_io::write_png_rgb8(path, image)
}
