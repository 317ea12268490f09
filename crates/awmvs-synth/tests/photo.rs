//! The photo-like effects: each changes what it should and nothing else, GT stays exact,
//! output is deterministic, the walk rig is usable, bad values are refused by name, and the
//! shipped preset loads and renders.

use awmvs_core::{DVec2, DVec3, DepthMap, RgbImage};
use awmvs_synth::camera_fx::{view_fx, vignetting_gain};
use awmvs_synth::shapes::Shape;
use awmvs_synth::{LightKind, RigKind, SynthConfig, SynthError, SynthScene, build_scene, generate};

const PRESET: &str = include_str!("../../../configs/synth_photo.toml");

fn base(seed: u64) -> SynthConfig {
    SynthConfig {
        seed,
        num_views: 2,
        width: 64,
        height: 48,
        ..SynthConfig::default()
    }
}

/// `cfg` with everything photo-like on (the preset's effects at a small size).
fn all_on(seed: u64) -> SynthConfig {
    let mut c = SynthConfig::from_toml(PRESET).unwrap();
    c.seed = seed;
    c.num_views = 3;
    c.width = 64;
    c.height = 48;
    c
}

fn linear(v: u8) -> f64 {
    (f64::from(v) / 255.0).powf(2.2)
}

#[test]
fn photo_preset_loads_validates_and_round_trips() {
    let c = SynthConfig::from_toml(PRESET).unwrap();
    c.validate().unwrap();
    assert_eq!((c.width, c.height, c.num_views), (160, 128, 7));
    assert_eq!(c.rig.kind, RigKind::Walk);
    assert_eq!(c.render.light.kind, LightKind::Disc);
    assert!(c.render.camera.jpeg_quality > 0 && c.scene.num_rods[1] > 0);
    assert_eq!(SynthConfig::from_toml(&c.to_toml().unwrap()).unwrap(), c);
    // Inside a larger table it parses the same (as `[data.synth]` of a training config).
    #[derive(serde::Deserialize)]
    struct Outer {
        synth: SynthConfig,
    }
    let nested: String = PRESET
        .lines()
        .map(|l| {
            if let Some(rest) = l.strip_prefix('[') {
                format!("[synth.{rest}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let outer: Outer = toml::from_str(&format!("[synth]\n{nested}")).unwrap();
    assert_eq!(outer.synth, c);
}

#[test]
fn photo_preset_scene_renders() {
    let mut c = SynthConfig::from_toml(PRESET).unwrap();
    c.num_views = 3;
    let s = generate(&c).unwrap();
    assert_eq!(s.images[0].dims(), (160, 128));
    assert!(s.gt_points.len() > 500);
}

/// Renders `cfg` and the same config with `edit` applied.
fn pair(cfg: &SynthConfig, edit: impl FnOnce(&mut SynthConfig)) -> (SynthScene, SynthScene) {
    let mut on = cfg.clone();
    edit(&mut on);
    (generate(cfg).unwrap(), generate(&on).unwrap())
}

#[test]
fn appearance_effects_change_the_image_but_not_the_geometry() {
    type Edit = fn(&mut SynthConfig);
    let edits: [(&str, Edit); 11] = [
        ("white balance", |c| {
            c.render.camera.white_balance_jitter = 0.1
        }),
        ("vignetting", |c| c.render.camera.vignetting = 0.3),
        ("blur", |c| c.render.camera.blur_sigma_px = [0.7, 1.0]),
        ("shot noise", |c| {
            c.render.camera.full_well_electrons = 2000.0
        }),
        ("read noise", |c| {
            c.render.camera.full_well_electrons = 1e9;
            c.render.camera.read_noise_electrons = 1e7;
        }),
        ("jpeg", |c| c.render.camera.jpeg_quality = 50),
        ("disc light", |c| c.render.light.kind = LightKind::Disc),
        ("rect light", |c| c.render.light.kind = LightKind::Rect),
        ("weak textures", |c| c.scene.textures.weak_prob = 0.5),
        ("repetitive textures", |c| {
            c.scene.textures.repetitive_prob = 0.5
        }),
        ("texture scales", |c| {
            c.scene.textures.size_factor = [0.3, 3.0]
        }),
    ];
    let cfg = base(3);
    for (name, edit) in edits {
        let (off, on) = pair(&cfg, edit);
        assert_eq!(off.depths, on.depths, "{name} changed the GT depth");
        assert_eq!(off.cameras, on.cameras, "{name} moved the cameras");
        assert_eq!(off.pairs, on.pairs, "{name} changed the view selection");
        for v in 0..cfg.num_views {
            let differing = off.images[v]
                .data()
                .iter()
                .zip(on.images[v].data())
                .filter(|(a, b)| a != b)
                .count();
            assert!(
                differing > 20,
                "{name} left view {v} (nearly) unchanged: {differing} pixels"
            );
        }
    }
}

#[test]
fn white_balance_gains_are_the_drawn_ones() {
    let mut cfg = base(5);
    cfg.render.noise_std = 0.0;
    let (off, on) = pair(&cfg, |c| c.render.camera.white_balance_jitter = 0.15);
    let mut on_cfg = cfg.clone();
    on_cfg.render.camera.white_balance_jitter = 0.15;
    let mut gains = Vec::new();
    for v in 0..cfg.num_views {
        let want = view_fx(&on_cfg, v).white_balance_gain;
        let (mut num, mut den) = (DVec3::ZERO, DVec3::ZERO);
        for (a, b) in off.images[v].data().iter().zip(on.images[v].data()) {
            // Unsaturated pixels well above the rounding: ratio of linear values.
            if a.iter().chain(b).all(|&x| (40..250).contains(&x)) {
                num += DVec3::new(linear(b[0]), linear(b[1]), linear(b[2]));
                den += DVec3::new(linear(a[0]), linear(a[1]), linear(a[2]));
            }
        }
        let got = num / den;
        assert!(
            (got - want).abs().max_element() < 0.01,
            "view {v}: {got} vs {want}"
        );
        assert!((want - DVec3::ONE).abs().max_element() <= 0.15);
        gains.push(want);
    }
    assert_ne!(gains[0], gains[1], "white balance should differ per view");
}

#[test]
fn vignetting_follows_the_cos4_law_on_the_rendered_image() {
    let mut cfg = base(8);
    cfg.render.noise_std = 0.0;
    let s = 0.4;
    let (off, on) = pair(&cfg, |c| c.render.camera.vignetting = s);
    let (w, h) = (cfg.width, cfg.height);
    let mut checked = 0;
    for v in 0..cfg.num_views {
        for r in 0..h {
            for c in 0..w {
                let (a, b) = (off.images[v].at(c, r), on.images[v].at(c, r));
                let g = vignetting_gain(s, w, h, c, r);
                for ch in 0..3 {
                    if (60..250).contains(&a[ch]) {
                        let ratio = linear(b[ch]) / linear(a[ch]);
                        assert!((ratio - g).abs() < 0.035, "({c}, {r}): {ratio} vs {g}");
                        checked += 1;
                    }
                }
            }
        }
        // The corners lose `s`: their rendered pixels are darker.
        let corner = linear(on.images[v].at(0, 0)[1]) / linear(off.images[v].at(0, 0)[1]);
        if off.images[v].at(0, 0)[1] > 60 {
            assert!((corner - (1.0 - s)).abs() < 0.035, "{corner}");
        }
    }
    assert!(checked > 2000, "{checked}");
}

fn roughness(img: &RgbImage) -> f64 {
    let (w, h) = img.dims();
    let mut sum = 0.0;
    for r in 0..h {
        for c in 1..w {
            sum += (0..3)
                .map(|i| (f64::from(img.at(c, r)[i]) - f64::from(img.at(c - 1, r)[i])).abs())
                .sum::<f64>();
        }
    }
    sum / (w * h) as f64
}

#[test]
fn blur_smooths_and_jpeg_stays_close() {
    let cfg = base(4);
    let (off, blurred) = pair(&cfg, |c| c.render.camera.blur_sigma_px = [1.0, 1.0]);
    assert!(roughness(&blurred.images[0]) < 0.7 * roughness(&off.images[0]));
    let mean_diff = |quality: u32| {
        let (_, jpeg) = pair(&cfg, |c| c.render.camera.jpeg_quality = quality);
        off.images[0]
            .data()
            .iter()
            .zip(jpeg.images[0].data())
            .map(|(a, b)| {
                (0..3)
                    .map(|i| (f64::from(a[i]) - f64::from(b[i])).abs())
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (3 * cfg.width * cfg.height) as f64
    };
    // Quality 100 (all steps 1) is nearly lossless; lower qualities lose more.
    let (q100, q90, q50) = (mean_diff(100), mean_diff(90), mean_diff(50));
    eprintln!("jpeg mean |diff|: q100 {q100:.3}, q90 {q90:.3}, q50 {q50:.3}");
    assert!(q100 < 0.5, "{q100}");
    assert!(q100 < q90 && q90 < q50 && q50 < 15.0, "{q100} {q90} {q50}");
}

/// The largest distance of a back-projected GT depth from every surface of the world.
fn worst_residual(cfg: &SynthConfig, s: &SynthScene) -> f64 {
    let (world, _, _) = build_scene(cfg).unwrap();
    let mut worst = 0.0f64;
    for (cam, depth) in s.cameras.iter().zip(&s.depths) {
        let (w, h) = depth.dims();
        for r in (0..h).step_by(2) {
            for c in (0..w).step_by(2) {
                let d = *depth.at(c, r);
                if !DepthMap::is_valid_depth(d) {
                    continue;
                }
                let p = cam.back_project(DVec2::new(c as f64, r as f64), f64::from(d));
                let res = world.surface_residual(p);
                worst = worst.max(res / (1.0 + p.length()));
            }
        }
    }
    worst
}

#[test]
fn thin_rod_depth_is_the_analytic_ray_cylinder_hit() {
    let mut cfg = base(2);
    cfg.width = 96;
    cfg.height = 80;
    cfg.scene.num_rods = [3, 3];
    cfg.scene.rod_radius_px = [1.5, 2.5];
    let s = generate(&cfg).unwrap();
    let (world, cameras, _) = build_scene(&cfg).unwrap();
    let num_rods = world
        .objects
        .iter()
        .filter(|o| matches!(o.shape, Shape::Rod { .. }))
        .count();
    assert_eq!(num_rods, 3);
    let mut on_rod = 0;
    for (v, cam) in cameras.iter().enumerate() {
        let o = cam.center();
        for r in 0..cfg.height {
            for c in 0..cfg.width {
                // The ray through the pixel centre, built independently of the renderer.
                let ray = (cam.rotation().transpose()
                    * (cam.k_inv() * DVec3::new(c as f64, r as f64, 1.0)))
                .normalize();
                let Some(hit) = world.trace(o, ray, f64::INFINITY) else {
                    continue;
                };
                let Shape::Rod {
                    base,
                    to_local,
                    radius,
                    length,
                } = world.objects[hit.object].shape
                else {
                    continue;
                };
                let axis = to_local.row(2);
                if hit.hit.normal.dot(axis).abs() > 0.5 {
                    continue; // an end cap
                }
                // Infinite cylinder |(o + t·ray − base) × axis| = radius, entering root.
                let (wv, dv) = ((o - base).cross(axis), ray.cross(axis));
                let (qa, qb, qc) = (dv.dot(dv), wv.dot(dv), wv.dot(wv) - radius * radius);
                let t = (-qb - (qb * qb - qa * qc).sqrt()) / qa;
                let p = o + ray * t;
                assert!((0.0..=length).contains(&(p - base).dot(axis)));
                let z = cam.cam_from_world(p).z;
                let d = f64::from(*s.depths[v].at(c, r));
                assert!(
                    (d - z).abs() < 1e-6 * z,
                    "view {v} ({c}, {r}): GT {d} vs analytic {z}"
                );
                on_rod += 1;
            }
        }
    }
    assert!(on_rod > 30, "too few pixels on rods: {on_rod}");
}

#[test]
fn geometry_effects_keep_gt_exact_and_add_depths() {
    let cfg = base(6);
    let plain = generate(&cfg).unwrap();
    let min_plain = plain
        .depths
        .iter()
        .flat_map(|d| d.data().iter().copied().filter(|&z| z > 0.0))
        .fold(f32::MAX, f32::min);

    let mut occ = cfg.clone();
    occ.scene.num_occluders = [2, 2];
    let s = generate(&occ).unwrap();
    assert!(worst_residual(&occ, &s) < 2e-6);
    let min_occ = s
        .depths
        .iter()
        .flat_map(|d| d.data().iter().copied().filter(|&z| z > 0.0))
        .fold(f32::MAX, f32::min);
    assert!(
        min_occ < 0.6 * min_plain,
        "no near occluder seen: {min_occ} vs {min_plain}"
    );

    let mut bg = cfg.clone();
    bg.scene.num_background = [4, 4];
    let s = generate(&bg).unwrap();
    assert!(worst_residual(&bg, &s) < 2e-6);
    assert_ne!(s.depths, plain.depths);
    let (world, _, _) = build_scene(&bg).unwrap();
    assert_eq!(
        world.objects.len(),
        build_scene(&cfg).unwrap().0.objects.len() + 4
    );
    // Panels stand in front of the wall: some pixels come nearer.
    let nearer: usize = s
        .depths
        .iter()
        .zip(&plain.depths)
        .map(|(a, b)| {
            a.data()
                .iter()
                .zip(b.data())
                .filter(|&(&x, &y)| x > 0.0 && x < 0.97 * y)
                .count()
        })
        .sum();
    assert!(nearer > 50, "background panels not seen: {nearer} pixels");
}

#[test]
fn everything_on_is_deterministic_at_any_thread_count() {
    let cfg = all_on(12);
    let a = generate(&cfg).unwrap();
    let b = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| generate(&cfg))
        .unwrap();
    assert_eq!(a, b);
    assert_ne!(a, generate(&all_on(13)).unwrap());
}

#[test]
fn walk_rig_views_are_valid_and_all_see_surface() {
    for seed in 0..6 {
        let mut cfg = base(seed);
        cfg.num_views = 5;
        cfg.rig.kind = RigKind::Walk;
        let s = match generate(&cfg) {
            Ok(s) => s,
            Err(SynthError::NoDepth { view }) => panic!("seed {seed}: view {view} sees nothing"),
            Err(e) => panic!("seed {seed}: {e}"),
        };
        let center = DVec3::new(0.0, 0.0, 0.3);
        let wk = &cfg.rig.walk;
        let eyes: Vec<DVec3> = s.cameras.iter().map(|c| c.center()).collect();
        for (v, (cam, eye)) in s.cameras.iter().zip(&eyes).enumerate() {
            assert!(
                (*eye - center).length() >= cfg.rig.distance[0] - wk.sway - 1e-9,
                "seed {seed} view {v} too near"
            );
            // Looking roughly at the scene: its centre projects inside the image.
            let (px, z) = cam.project(center).unwrap();
            assert!(z > 0.0);
            assert!(
                px.x > 0.0 && px.x < cfg.width as f64 && px.y > 0.0 && px.y < cfg.height as f64
            );
            let valid = s.depths[v].data().iter().filter(|&&d| d > 0.0).count();
            assert!(
                valid > cfg.width * cfg.height / 2,
                "seed {seed} view {v}: {valid}"
            );
        }
        // A smooth path: consecutive steps of about path_length / (n − 1).
        let step = wk.path_length / (cfg.num_views - 1) as f64;
        for i in 1..eyes.len() {
            let d = (eyes[i] - eyes[i - 1]).length();
            assert!(
                d > 0.3 * step && d < 1.8 * step,
                "seed {seed}: step {d} vs {step}"
            );
        }
        let total = (eyes[eyes.len() - 1] - eyes[0]).length();
        assert!(total > 0.6 * wk.path_length, "seed {seed}: {total}");
    }
}

#[test]
fn bad_photo_values_are_refused_by_name() {
    type Edit = fn(&mut SynthConfig);
    let cases: [(&str, Edit); 14] = [
        ("render.camera.vignetting", |c| {
            c.render.camera.vignetting = 1.0
        }),
        ("render.camera.white_balance_jitter", |c| {
            c.render.camera.white_balance_jitter = -0.1
        }),
        ("render.camera.blur_sigma_px", |c| {
            c.render.camera.blur_sigma_px = [1.0, 0.5]
        }),
        ("render.camera.full_well_electrons", |c| {
            c.render.camera.full_well_electrons = f64::NAN
        }),
        ("render.camera.read_noise_electrons", |c| {
            c.render.camera.read_noise_electrons = 3.0
        }),
        ("render.camera.jpeg_quality", |c| {
            c.render.camera.jpeg_quality = 101
        }),
        ("render.light.size", |c| {
            c.render.light.kind = LightKind::Disc;
            c.render.light.size = 0.0;
        }),
        ("render.light.samples", |c| {
            c.render.light.kind = LightKind::Rect;
            c.render.light.samples = 0;
        }),
        ("scene.num_rods", |c| c.scene.num_rods = [3, 1]),
        ("scene.num_occluders", |c| c.scene.num_occluders = [0, 1000]),
        ("scene.rod_radius_px", |c| {
            c.scene.rod_radius_px = [0.0, 1.0]
        }),
        ("scene.textures.weak_prob/repetitive_prob", |c| {
            c.scene.textures.weak_prob = 0.6;
            c.scene.textures.repetitive_prob = 0.6;
        }),
        ("rig.walk.heading_deg", |c| {
            c.rig.kind = RigKind::Walk;
            c.rig.walk.heading_deg = [0.0, 120.0];
        }),
        ("rig.walk.sway", |c| {
            c.rig.kind = RigKind::Walk;
            c.rig.walk.sway = 3.0;
        }),
    ];
    for (field, edit) in cases {
        let mut c = base(0);
        edit(&mut c);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
    assert!(SynthConfig::from_toml("[rig]\nkind = \"circle\"\n").is_err());
    assert!(SynthConfig::from_toml("[render.camera]\nvignette = 0.2\n").is_err());
    assert!(SynthConfig::from_toml("[render.light]\nkind = \"disc\"\n").is_ok());
}

#[test]
fn photo_textures_change_the_images_but_not_the_geometry_and_a_bad_folder_is_named() {
    let dir = tempfile::tempdir().unwrap();
    // A noisy colour "photo" (by a hash, so the test needs no file of its own).
    let px: Vec<[u8; 3]> = (0..48u64 * 40)
        .map(|i| {
            let h = awmvs_synth::noise::hash_words(&[i, 99]);
            [h as u8, (h >> 8) as u8, (h >> 16) as u8]
        })
        .collect();
    let img = RgbImage::from_vec(48, 40, px).unwrap();
    awmvs_io::write_png_rgb8(&dir.path().join("p.png"), &img).unwrap();
    let plain = base(21);
    let mut photo = plain.clone();
    photo.scene.textures.photo_prob = 1.0;
    photo.scene.textures.photo_dir = Some(dir.path().to_path_buf());
    let a = generate(&plain).unwrap();
    let b = generate(&photo).unwrap();
    assert_eq!(a.depths, b.depths, "textures must not move the geometry");
    assert_ne!(a.images, b.images);
    assert_eq!(
        generate(&photo).unwrap().images,
        b.images,
        "not deterministic"
    );
    // Relative folders resolve against the config's folder; a missing one is named.
    let mut rel = photo.clone();
    rel.scene.textures.photo_dir = Some("p".into());
    rel.resolve_paths(std::path::Path::new("/no/such"));
    let e = generate(&rel).unwrap_err().to_string();
    assert!(e.contains("/no/such/p"), "{e}");
    let mut none = photo;
    none.scene.textures.photo_dir = None;
    let e = none.validate().unwrap_err().to_string();
    assert!(e.contains("photo_dir"), "{e}");
}
