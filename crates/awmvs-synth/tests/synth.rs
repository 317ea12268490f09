//! End-to-end checks of the generator: determinism, exact and consistent ground truth, a
//! photometric self-test, and the files it writes.

use awmvs_core::{Camera, DVec2, DVec3, DepthMap, RgbImage};
use awmvs_synth::photo::PhotoSet;
use awmvs_synth::scene::build_world;
use awmvs_synth::{SynthConfig, SynthScene, generate, write_scene, write_training_set};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::path::Path;

fn cfg(seed: u64, views: usize, w: usize, h: usize) -> SynthConfig {
    SynthConfig {
        seed,
        num_views: views,
        width: w,
        height: h,
        ..SynthConfig::default()
    }
}

fn files_under(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_config_gives_byte_identical_files_whatever_the_thread_count() {
    let c = cfg(11, 3, 96, 80);
    let a = generate(&c).unwrap();
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = one_thread.install(|| generate(&c)).unwrap();
    assert_eq!(a, b);
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_scene(&a, da.path(), &c).unwrap();
    write_scene(&b, db.path(), &c).unwrap();
    let (fa, fb) = (files_under(da.path()), files_under(db.path()));
    let names: Vec<&String> = fa.keys().collect();
    assert_eq!(names.len(), 3 * 3 + 3, "{names:?}");
    assert_eq!(fa, fb);
}

#[test]
fn different_seeds_give_different_scenes() {
    let a = generate(&cfg(1, 2, 64, 48)).unwrap();
    let b = generate(&cfg(2, 2, 64, 48)).unwrap();
    assert_ne!(a.images[0], b.images[0]);
    assert_ne!(a.depths[0], b.depths[0]);
    assert_ne!(a.cameras[0], b.cameras[0]);
}

#[test]
fn intrinsics_vary_per_view_and_ranges_contain_all_gt() {
    let c = cfg(5, 5, 160, 128);
    let s = generate(&c).unwrap();
    let ks: Vec<[[f64; 3]; 3]> = s.cameras.iter().map(Camera::k_rows).collect();
    for i in 1..ks.len() {
        assert_ne!(ks[i][0][0], ks[0][0][0], "focal lengths should differ");
        assert_ne!(ks[i][0][2], ks[0][0][2], "principal points should differ");
    }
    for (v, (d, r)) in s.depths.iter().zip(&s.depth_ranges).enumerate() {
        let valid: Vec<f64> = d
            .data()
            .iter()
            .filter(|&&z| DepthMap::is_valid_depth(z))
            .map(|&z| f64::from(z))
            .collect();
        assert!(
            valid.len() as f64 > 0.9 * d.data().len() as f64,
            "view {v}: backdrop should cover most pixels"
        );
        let (lo, hi) = valid
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), &z| (a.min(z), b.max(z)));
        assert!(
            r.min() > 0.0 && r.min() < lo && r.max() > hi,
            "view {v}: {lo}..{hi} not inside {r:?}"
        );
        // The margin is the configured 3%, not more.
        assert!((r.min() - lo * (1.0 - c.depth_margin)).abs() < 1e-6 * lo);
        assert!((r.max() - hi * (1.0 + c.depth_margin)).abs() < 1e-6 * hi);
    }
    for (i, p) in s.pairs.iter().enumerate() {
        assert!(!p.is_empty(), "view {i} has no sources");
        assert!(p.iter().all(|&(j, sc)| j != i && sc > 0.0));
        assert!(p.windows(2).all(|w| w[0].1 >= w[1].1));
    }
}

#[test]
fn low_walls_leave_holes_and_stay_valid() {
    let mut c = cfg(3, 2, 96, 80);
    c.scene.wall_height = 0.2;
    c.rig.elevation_deg = [5.0, 10.0];
    let s = generate(&c).unwrap();
    let holes = s
        .depths
        .iter()
        .map(|d| d.data().iter().filter(|&&z| z == 0.0).count())
        .sum::<usize>();
    assert!(holes > 0);
    for (d, r) in s.depths.iter().zip(&s.depth_ranges) {
        assert!(
            d.data()
                .iter()
                .filter(|&&z| z > 0.0)
                .all(|&z| r.contains(f64::from(z)))
        );
    }
}

/// Fraction of pixels of view `a` (those landing on a valid pixel of `b`) whose back-projected
/// GT point has, in `b`, a GT depth equal to its z within `tol`; and the count considered.
fn agreement(s: &SynthScene, a: usize, b: usize, tol: f64) -> (f64, usize) {
    let (ca, cb) = (&s.cameras[a], &s.cameras[b]);
    let (mut ok, mut n) = (0usize, 0usize);
    let (w, h) = s.depths[a].dims();
    for r in (0..h).step_by(2) {
        for c in (0..w).step_by(2) {
            let d = *s.depths[a].at(c, r);
            if !DepthMap::is_valid_depth(d) {
                continue;
            }
            let x = ca.back_project(DVec2::new(c as f64, r as f64), f64::from(d));
            let Some((px, z)) = cb.project(x) else {
                continue;
            };
            let Some(db) = s.depths[b].sample_bilinear(px.x, px.y) else {
                continue;
            };
            n += 1;
            if (db - z).abs() <= tol * z {
                ok += 1;
            }
        }
    }
    (ok as f64 / n.max(1) as f64, n)
}

/// Fraction of the sampled pixels of view `a` whose GT point is exactly (1e-5 relative) the
/// first hit of view `b`'s ray through its projection, cast in the rebuilt world.
fn exact_agreement(s: &SynthScene, c: &SynthConfig, a: usize, b: usize) -> f64 {
    let world = build_world(
        &mut ChaCha8Rng::seed_from_u64(c.seed),
        c,
        &PhotoSet::default(),
    );
    let (ca, cb) = (&s.cameras[a], &s.cameras[b]);
    let (w, h) = s.depths[a].dims();
    let (mut ok, mut n) = (0usize, 0usize);
    for r in (0..h).step_by(2) {
        for col in (0..w).step_by(2) {
            let d = *s.depths[a].at(col, r);
            if !DepthMap::is_valid_depth(d) {
                continue;
            }
            let x = ca.back_project(DVec2::new(col as f64, r as f64), f64::from(d));
            let Some((px, z)) = cb.project(x) else {
                continue;
            };
            if s.depths[b].sample_bilinear(px.x, px.y).is_none() {
                continue;
            }
            n += 1;
            let o = cb.center();
            let dir = (cb.back_project(px, 1.0) - o).normalize();
            if let Some(hit) = world.trace(o, dir, f64::INFINITY) {
                let zb = cb.cam_from_world(o + dir * hit.hit.t).z;
                if (zb - z).abs() <= 1e-5 * z {
                    ok += 1;
                }
            }
        }
    }
    ok as f64 / n.max(1) as f64
}

#[test]
fn gt_depth_agrees_across_views() {
    let c = cfg(7, 4, 320, 256);
    let s = generate(&c).unwrap();
    for a in 0..4 {
        let b = s.pairs[a][0].0;
        let (frac_tight, n) = agreement(&s, a, b, 1e-3);
        let (frac_loose, _) = agreement(&s, a, b, 2e-2);
        let exact = exact_agreement(&s, &c, a, b);
        eprintln!(
            "views {a}->{b}: {n} px; GT depth of b within 1e-3: {frac_tight:.4}, within 2e-2: {frac_loose:.4}; b's ray first hits the point (1e-5): {exact:.4}"
        );
        assert!(n > 10_000);
        assert!(frac_tight > 0.8, "{frac_tight}");
        // Bilinear look-ups blur creases and edges (the gap between the two tolerances); the
        // exact ray-cast check has no such blur.
        assert!(
            frac_tight > 0.95 * frac_loose,
            "{frac_tight} vs {frac_loose}"
        );
        assert!(exact > frac_loose - 0.01, "{exact} vs {frac_loose}");
    }
}

#[test]
fn gt_points_lie_on_the_true_surfaces_and_are_seen() {
    let c = cfg(9, 4, 160, 128);
    let s = generate(&c).unwrap();
    // Rebuild the world exactly as `generate` does (the world is the first thing drawn).
    let world = build_world(
        &mut ChaCha8Rng::seed_from_u64(c.seed),
        &c,
        &PhotoSet::default(),
    );
    assert!(s.gt_points.len() > 1000);
    assert_eq!(s.gt_points.len(), s.gt_colors.len());
    let mut worst = 0.0f64;
    let mut multi = 0;
    for p in &s.gt_points {
        let p = DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let res = world.surface_residual(p);
        worst = worst.max(res / (1.0 + p.length()));
        let seen = (0..s.cameras.len())
            .filter(|&v| {
                s.cameras[v].project(p).is_some_and(|(px, z)| {
                    s.depths[v]
                        .sample_bilinear(px.x, px.y)
                        .is_some_and(|d| (d - z).abs() < 1e-3 * z)
                })
            })
            .count();
        assert!(seen >= 1);
        if seen >= 2 {
            multi += 1;
        }
    }
    // f32 storage of positions and depths: ~1e-7 relative.
    assert!(worst < 2e-6, "a GT point is {worst} off every surface");
    eprintln!(
        "GT points: {}, seen by >= 2 views: {multi}",
        s.gt_points.len()
    );
    assert!(multi as f64 > 0.3 * s.gt_points.len() as f64);
}

fn bilinear_rgb(img: &RgbImage, u: f64, v: f64) -> Option<[f64; 3]> {
    let (w, h) = img.dims();
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
        return None;
    }
    let (c0, r0) = (u.floor() as usize, v.floor() as usize);
    let (c1, r1) = ((c0 + 1).min(w - 1), (r0 + 1).min(h - 1));
    let (fu, fv) = (u - c0 as f64, v - r0 as f64);
    let mut out = [0.0; 3];
    for (c, r, wt) in [
        (c0, r0, (1.0 - fu) * (1.0 - fv)),
        (c1, r0, fu * (1.0 - fv)),
        (c0, r1, (1.0 - fu) * fv),
        (c1, r1, fu * fv),
    ] {
        let px = img.at(c, r);
        for k in 0..3 {
            out[k] += wt * f64::from(px[k]);
        }
    }
    Some(out)
}

/// Mean absolute photometric error of warping `src` into `reference` with GT depth times each
/// scale, over the pixels valid (GT depth, inside the source, source GT depth) for all scales;
/// with `unoccluded`, only where the source sees the GT point (its GT depth matches, 1%).
fn warp_errors(
    s: &SynthScene,
    reference: usize,
    src: usize,
    scales: &[f64],
    unoccluded: bool,
) -> (Vec<f64>, usize) {
    let (cr, cs) = (&s.cameras[reference], &s.cameras[src]);
    let (w, h) = s.depths[reference].dims();
    let mut sums = vec![0.0; scales.len()];
    let mut n = 0;
    for r in 0..h {
        'pixel: for c in 0..w {
            let d = *s.depths[reference].at(c, r);
            if !DepthMap::is_valid_depth(d) {
                continue;
            }
            if unoccluded {
                let x = cr.back_project(DVec2::new(c as f64, r as f64), f64::from(d));
                let seen = cs.project(x).is_some_and(|(px, z)| {
                    s.depths[src]
                        .sample_bilinear(px.x, px.y)
                        .is_some_and(|zs| (zs - z).abs() < 0.01 * z)
                });
                if !seen {
                    continue;
                }
            }
            let mut errs = Vec::with_capacity(scales.len());
            for &k in scales {
                let x = cr.back_project(DVec2::new(c as f64, r as f64), f64::from(d) * k);
                let Some((px, _)) = cs.project(x) else {
                    continue 'pixel;
                };
                let (pc, pr) = (px.x.round(), px.y.round());
                if pc < 0.0
                    || pr < 0.0
                    || s.depths[src]
                        .get(pc as usize, pr as usize)
                        .is_none_or(|&z| z <= 0.0)
                {
                    continue 'pixel;
                }
                let Some(col) = bilinear_rgb(&s.images[src], px.x, px.y) else {
                    continue 'pixel;
                };
                let refc = s.images[reference].at(c, r);
                errs.push(
                    (0..3)
                        .map(|i| (col[i] - f64::from(refc[i])).abs())
                        .sum::<f64>()
                        / 3.0,
                );
            }
            for (acc, e) in sums.iter_mut().zip(errs) {
                *acc += e;
            }
            n += 1;
        }
    }
    (sums.iter().map(|s| s / n.max(1) as f64).collect(), n)
}

#[test]
fn photometric_self_test_prefers_gt_depth() {
    let s = generate(&cfg(0, 5, 320, 256)).unwrap();
    for reference in [0, 2] {
        let src = s.pairs[reference][0].0;
        for unoccluded in [false, true] {
            let (e, n) = warp_errors(&s, reference, src, &[1.0, 0.98, 1.02], unoccluded);
            eprintln!(
                "ref {reference} src {src} (unoccluded only: {unoccluded}): {n} px, mean |I_ref - warp(I_src)| = {:.2} (GT), {:.2} (x0.98), {:.2} (x1.02) [8-bit levels]",
                e[0], e[1], e[2]
            );
            assert!(n > 20_000);
            assert!(e[0] < 0.6 * e[1] && e[0] < 0.6 * e[2], "{e:?}");
        }
    }
}

#[test]
fn written_scene_loads_back_exactly() {
    let c = cfg(4, 3, 80, 64);
    let s = generate(&c).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_scene(&s, dir.path(), &c).unwrap();
    let files = awmvs_io::locate(dir.path(), None).unwrap();
    let scene = awmvs_io::load_scene(&files, awmvs_io::CamFormat::Mvsnet).unwrap();
    let summary = awmvs_io::validate(&scene).unwrap();
    assert_eq!(summary.num_views, 3);
    assert_eq!(summary.num_gt_depths, 3);
    for i in 0..3 {
        assert_eq!(scene.cams[i].camera, s.cameras[i]);
        let awmvs_io::DepthLine::Full {
            min,
            interval,
            num,
            max,
        } = scene.cams[i].depth
        else {
            panic!("expected a 4-value depth line");
        };
        assert_eq!(
            (min, max, num),
            (s.depth_ranges[i].min(), s.depth_ranges[i].max(), 192)
        );
        assert!((interval - (max - min) / 191.0).abs() < 1e-15 * max);
        let depth = awmvs_io::read_depth_pfm(&awmvs_io::mvsnet_depth_path(dir.path(), i)).unwrap();
        assert_eq!(depth, s.depths[i]);
        let img = awmvs_io::read_rgb8(&awmvs_io::mvsnet_image_path(dir.path(), i, "png")).unwrap();
        assert_eq!(img, s.images[i]);
        assert_eq!(scene.pairs.get(i).unwrap().sources, s.pairs[i]);
    }
    let text = std::fs::read_to_string(awmvs_io::mvsnet_cam_path(dir.path(), 0)).unwrap();
    // MVSNet's "line 11" counts from 0: extrinsic (5 lines), blank, intrinsic (4), blank, depth.
    assert_eq!(text.lines().nth(11).unwrap().split_whitespace().count(), 4);
    let cloud = awmvs_io::read_ply(&dir.path().join("gt_points.ply")).unwrap();
    assert_eq!(cloud.positions, s.gt_points);
    assert_eq!(cloud.colors.as_deref(), Some(&s.gt_colors[..]));
    let saved =
        SynthConfig::from_toml(&std::fs::read_to_string(dir.path().join("synth.toml")).unwrap())
            .unwrap();
    assert_eq!(saved, c);
    assert_eq!(
        generate(&saved).unwrap(),
        s,
        "the saved config regenerates the scene"
    );
}

#[test]
fn training_sets_have_distinct_reproducible_scenes() {
    let c = cfg(21, 2, 64, 48);
    let dir = tempfile::tempdir().unwrap();
    let calls = std::cell::RefCell::new(Vec::new());
    write_training_set(&c, 3, dir.path(), &|k| calls.borrow_mut().push(k)).unwrap();
    assert_eq!(*calls.borrow(), vec![1, 2, 3]);
    let list = std::fs::read_to_string(dir.path().join("scenes.txt")).unwrap();
    assert_eq!(list, "scene_0000\nscene_0001\nscene_0002\n");
    let mut images = Vec::new();
    for k in 0..3 {
        let sub = dir.path().join(format!("scene_{k:04}"));
        let saved =
            SynthConfig::from_toml(&std::fs::read_to_string(sub.join("synth.toml")).unwrap())
                .unwrap();
        assert_eq!(saved, awmvs_synth::write::training_scene_config(&c, k));
        images.push(std::fs::read(awmvs_io::mvsnet_image_path(&sub, 0, "png")).unwrap());
    }
    assert_ne!(images[0], images[1]);
    assert_ne!(images[1], images[2]);
    // Scene k does not depend on how many scenes are written.
    let dir2 = tempfile::tempdir().unwrap();
    write_training_set(&c, 1, dir2.path(), &|_| {}).unwrap();
    assert_eq!(
        files_under(&dir.path().join("scene_0000")),
        files_under(&dir2.path().join("scene_0000"))
    );
}

#[test]
fn invalid_configs_are_refused_before_work() {
    let mut c = cfg(0, 0, 64, 48);
    assert!(generate(&c).unwrap_err().to_string().contains("num_views"));
    c.num_views = 2;
    c.render.samples_per_pixel = 0;
    assert!(
        generate(&c)
            .unwrap_err()
            .to_string()
            .contains("samples_per_pixel")
    );
}
