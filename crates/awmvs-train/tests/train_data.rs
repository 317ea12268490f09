//! Training data: loaders (MVSNet folder, DTU training layout), DTU's box downscale against
//! the camera convention, crops, sweep directions, splits, determinism; the config's defaults.

#[path = "common/synthetic.rs"]
mod synthetic;

use awmvs_core::{DVec2, DepthMap, Grid, RgbImage};
use awmvs_io::{DepthLine, LayoutKind, MvsCam, PairEntry, PairList};
use awmvs_net::batch::collate;
use awmvs_net::burn::tensor::Device;
use awmvs_net::loss::LossKind;
use awmvs_net::predict::RangeOptions;
use awmvs_synth::{SynthConfig, generate};
use awmvs_train::data::{
    CachedSource, HypothesisSpec, SampleConfig, SampleKey, SampleSet, SceneData, SceneSource,
    ValSplit, ViewData, crop_to_common_size, make_sample,
};
use awmvs_train::{DataConfig, DtuData, Schedule, TrainConfig, TrainData};
use std::path::Path;

fn synth(
    width: usize,
    height: usize,
    views: usize,
    seed: u64,
) -> (SynthConfig, awmvs_synth::SynthScene) {
    let cfg = SynthConfig {
        seed,
        num_views: views,
        width,
        height,
        ..SynthConfig::default()
    };
    let scene = generate(&cfg).unwrap();
    (cfg, scene)
}

#[test]
fn shrink_by_agrees_with_the_resized_camera() {
    // A ramp in u: after a 4x box mean each pixel holds the mean u of its block, which is where
    // Camera::resized puts the new pixel centre.
    let image = RgbImage::from_fn(160, 128, |c, r| [c as u8, r as u8, 7]);
    let small = awmvs_train::data::shrink_by(&image, 4).unwrap();
    assert_eq!(small.dims(), (40, 32));
    for r in 0..32 {
        for c in 0..40 {
            let px = small.at(c, r);
            assert!((f64::from(px[0]) - (4.0 * c as f64 + 1.5)).abs() <= 0.5);
            assert!((f64::from(px[1]) - (4.0 * r as f64 + 1.5)).abs() <= 0.5);
            assert_eq!(px[2], 7);
        }
    }
    let (_, scene) = synth(160, 128, 2, 1);
    let cam = scene.cameras[0];
    let small_cam = cam.resized((160, 128), (40, 32)).unwrap();
    let x = cam.back_project(DVec2::new(77.0, 51.0), 4.5);
    let (p, _) = cam.project(x).unwrap();
    let (q, _) = small_cam.project(x).unwrap();
    assert!((q.x - ((p.x + 0.5) / 4.0 - 0.5)).abs() < 1e-9);
    assert!((q.y - ((p.y + 0.5) / 4.0 - 0.5)).abs() < 1e-9);
    assert!(awmvs_train::data::shrink_by(&image, 3).is_err());
}

#[test]
fn views_of_different_sizes_are_centre_cropped_to_the_smallest_with_k_shifted() {
    let (_, scene) = synth(64, 48, 2, 3);
    let cam = scene.cameras[0];
    // View 0 is 67x50 (3 and 2 px larger), view 1 already 64x48.
    let big = RgbImage::from_fn(67, 50, |c, r| [c as u8, r as u8, 0]);
    let big_depth = DepthMap::from_fn(67, 50, |c, r| 1.0 + c as f32 + 100.0 * r as f32);
    let range = scene.depth_ranges[0];
    let mut views = vec![
        ViewData {
            image: big.clone(),
            camera: cam,
            depth: Some(big_depth),
            range,
        },
        ViewData {
            image: scene.images[1].clone(),
            camera: scene.cameras[1],
            depth: Some(scene.depths[1].clone()),
            range,
        },
    ];
    crop_to_common_size("test", &mut views);
    assert_eq!(views[0].image.dims(), (64, 48));
    assert_eq!(views[1].image, scene.images[1]);
    assert_eq!(views[1].camera, scene.cameras[1]);
    // Origin ((67 − 64)/2, (50 − 48)/2) = (1, 1): pixel (c, r) is the old (c + 1, r + 1), and
    // a world point lands one pixel up-left in the cropped camera.
    assert_eq!(*views[0].image.at(10, 20), [11, 21, 0]);
    let d = views[0].depth.as_ref().unwrap();
    assert_eq!(*d.at(10, 20), 1.0 + 11.0 + 2100.0);
    let x = cam.back_project(DVec2::new(30.0, 25.0), 4.0);
    let (p, _) = views[0].camera.project(x).unwrap();
    assert!(
        (p.x - 29.0).abs() < 1e-9 && (p.y - 24.0).abs() < 1e-9,
        "{p}"
    );
}

fn scene_data(s: &awmvs_synth::SynthScene) -> SceneData {
    let src = CachedSource::new(1, {
        let s = s.clone();
        move |_| {
            Ok(SceneData::with_gt(
                "test".into(),
                &s.cameras,
                s.images.clone(),
                s.depths.clone(),
                &s.depth_ranges,
                &s.pairs,
            ))
        }
    });
    (*src.scene(0).unwrap()).clone()
}

#[test]
fn crops_shift_the_cameras_and_keep_the_geometry() {
    let (_, s) = synth(64, 48, 4, 2);
    let scene = scene_data(&s);
    let cfg = SampleConfig {
        views: 3,
        crop_width: 32,
        crop_height: 24,
        random_crop: true,
    };
    let hyp = HypothesisSpec {
        depth_num: 8,
        sampling: awmvs_core::DepthSampling::Uniform,
    };
    let key = SampleKey {
        scene: 0,
        reference: 1,
        reversed: false,
    };
    let (x0, y0) = (20, 13);
    let sample = make_sample(&scene, key, &cfg, &hyp, (x0, y0)).unwrap();
    assert_eq!(sample.images.len(), 3);
    assert_eq!(sample.gt.dims(), (32, 24));
    let full_gt = scene.views[1].depth.as_ref().unwrap();
    let sources = &scene.sources[1];
    for (r, c) in [(0, 0), (5, 17), (23, 31)] {
        assert_eq!(sample.gt.at(c, r), full_gt.at(x0 + c, y0 + r));
        for (i, view) in std::iter::once(1)
            .chain(sources.iter().copied().take(2))
            .enumerate()
        {
            assert_eq!(
                sample.images[i].at(c, r),
                scene.views[view].image.at(x0 + c, y0 + r)
            );
        }
        // A surface point seen at full-image pixel (x0 + c, y0 + r) is at (c, r) in the crop,
        // for the reference and (shifted the same way) for a source.
        let d = f64::from(*full_gt.at(x0 + c, y0 + r));
        if !DepthMap::is_valid_depth(d as f32) {
            continue;
        }
        let p = scene.views[1]
            .camera
            .back_project(DVec2::new((x0 + c) as f64, (y0 + r) as f64), d);
        let (q, _) = sample.cameras[0].project(p).unwrap();
        assert!((q.x - c as f64).abs() < 1e-9 && (q.y - r as f64).abs() < 1e-9);
        let (full, _) = scene.views[sources[0]].camera.project(p).unwrap();
        let (crop, _) = sample.cameras[1].project(p).unwrap();
        assert!((full.x - x0 as f64 - crop.x).abs() < 1e-9);
        assert!((full.y - y0 as f64 - crop.y).abs() < 1e-9);
    }
    // Hypotheses span the reference's range; the reversed sample sweeps far to near.
    let range = scene.views[1].range;
    assert_eq!(sample.hypotheses.depths()[0], range.min());
    assert_eq!(sample.hypotheses.depths()[7], range.max());
    let rev = make_sample(
        &scene,
        SampleKey {
            reversed: true,
            ..key
        },
        &cfg,
        &hyp,
        (x0, y0),
    )
    .unwrap();
    assert_eq!(rev.hypotheses.depths()[0], range.max());
    // Too large a crop is a clear error.
    let err = make_sample(&scene, key, &cfg, &hyp, (40, 0)).unwrap_err();
    assert!(err.to_string().contains("does not fit"), "{err}");

    // Collation: standardised images (zero mean per image and channel), GT as given.
    let (batch, gt) = collate(&[sample.clone(), rev], &Device::flex()).unwrap();
    assert_eq!(batch.images.dims(), [2, 3, 3, 24, 32]);
    assert_eq!(batch.hypotheses.dims(), (2, 8));
    let host = gt.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(&host[..32 * 24], sample.gt.data());
    let img = batch.images.into_data().try_to_vec::<f32>().unwrap();
    let mean: f32 = img[..32 * 24].iter().sum::<f32>() / (32.0 * 24.0);
    assert!(mean.abs() < 1e-4, "{mean}");
}

fn spec() -> HypothesisSpec {
    HypothesisSpec {
        depth_num: 8,
        sampling: awmvs_core::DepthSampling::Uniform,
    }
}

fn sample_cfg(views: usize) -> SampleConfig {
    SampleConfig {
        views,
        crop_width: 32,
        crop_height: 24,
        random_crop: true,
    }
}

#[test]
fn splits_sweep_directions_and_sample_order() {
    let src = synthetic::synthetic_source(3, 4, 40, 32, 3);
    let (train, val) = SampleSet::split(
        src.clone(),
        ValSplit::Scenes { count: 1 },
        &sample_cfg(3),
        spec(),
        true,
    )
    .unwrap();
    assert!(val.keys().iter().all(|k| k.scene == 2 && !k.reversed));
    assert!(train.keys().iter().all(|k| k.scene < 2));
    // Every training reference twice, once per sweep direction (D²HC's `both`).
    for k in train.keys() {
        let twin = SampleKey {
            reversed: !k.reversed,
            ..*k
        };
        assert!(train.keys().contains(&twin));
    }
    assert_eq!(train.len() % 2, 0);

    let (train_v, val_v) = SampleSet::split(
        src.clone(),
        ValSplit::Views { every: 2 },
        &sample_cfg(3),
        spec(),
        false,
    )
    .unwrap();
    assert!(val_v.keys().iter().all(|k| k.reference % 2 == 1));
    assert!(
        train_v
            .keys()
            .iter()
            .all(|k| k.reference % 2 == 0 && !k.reversed)
    );

    // References need views − 1 sources: 4-view scenes cannot make 6-view samples.
    let err =
        SampleSet::split(src.clone(), ValSplit::None, &sample_cfg(6), spec(), true).unwrap_err();
    assert!(err.to_string().contains("no training samples"), "{err}");
    let err = SampleSet::split(
        src.clone(),
        ValSplit::Scenes { count: 3 },
        &sample_cfg(3),
        spec(),
        true,
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("nothing is left to train on"),
        "{err}"
    );

    // Order: a permutation, a function of (seed, epoch) only.
    let o = train.epoch_order(5, 0);
    let mut sorted = o.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..train.len()).collect::<Vec<_>>());
    assert_eq!(o, train.epoch_order(5, 0));
    assert_ne!(o, train.epoch_order(5, 1));
    assert_ne!(o, train.epoch_order(6, 0));

    // Crops: a function of (seed, step, slot); validation (no RNG) crops the centre.
    let a = train.sample(0, Some((5, 10, 0))).unwrap();
    let b = train.sample(0, Some((5, 10, 0))).unwrap();
    assert_eq!(a.images[0], b.images[0]);
    let differs =
        (11..20).any(|step| train.sample(0, Some((5, step, 0))).unwrap().images[0] != a.images[0]);
    assert!(differs, "random crops never moved");
    let centre = train.sample(0, None).unwrap();
    let scene = src.scene(train.keys()[0].scene).unwrap();
    let full = &scene.views[train.keys()[0].reference].image;
    assert_eq!(centre.images[0].at(0, 0), full.at(4, 4));
}

#[test]
fn mvsnet_folders_load_as_generated() {
    let tmp = tempfile::tempdir().unwrap();
    let (cfg, s) = synth(48, 32, 4, 11);
    awmvs_synth::write_scene(&s, tmp.path(), &cfg).unwrap();
    let src = CachedSource::folders(
        vec![(tmp.path().to_path_buf(), Some(LayoutKind::Mvsnet))],
        awmvs_io::CamFormat::Mvsnet,
        RangeOptions::default(),
    );
    let scene = src.scene(0).unwrap();
    assert_eq!(scene.views.len(), 4);
    for (i, v) in scene.views.iter().enumerate() {
        assert_eq!(v.image, s.images[i]);
        assert_eq!(v.depth.as_ref().unwrap(), &s.depths[i]);
        let sources: Vec<usize> = s.pairs[i].iter().map(|p| p.0).collect();
        assert_eq!(scene.sources[i], sources);
        assert!((v.range.min() - s.depth_ranges[i].min()).abs() < 1e-3);
    }
}

#[test]
fn a_folder_of_synthetic_scenes_expands_to_its_scenes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        num_views: 4,
        width: 40,
        height: 32,
        ..SynthConfig::default()
    };
    awmvs_synth::write_training_set(&cfg, 3, tmp.path(), &|_| {}).unwrap();
    let data = DataConfig::Mvsnet(awmvs_train::FolderData {
        scenes: vec![tmp.path().to_path_buf()],
        ..Default::default()
    });
    let (src, split) = TrainData::folder_source(&data).unwrap();
    assert_eq!((src.len(), split), (3, ValSplit::Scenes { count: 1 }));
    let scene = src.scene(2).unwrap();
    assert!(scene.name.ends_with("scene_0002"), "{}", scene.name);
    let empty = tempfile::tempdir().unwrap();
    let data = DataConfig::Mvsnet(awmvs_train::FolderData {
        scenes: vec![empty.path().to_path_buf()],
        ..Default::default()
    });
    let err = TrainData::folder_source(&data).err().unwrap();
    assert!(err.to_string().contains("no cams/"), "{err}");
}

/// Writes a one-scan DTU training folder (light 3) from a synthetic scene: cams, depths and
/// pairs at the scene's size, images 4x larger (each pixel a 4x4 block, so the box downscale
/// gives the scene's images back), 2-value depth lines `min interval`.
fn write_dtu(root: &Path, s: &awmvs_synth::SynthScene, interval: f64) {
    let cams = root.join("Cameras/train");
    for (i, cam) in s.cameras.iter().enumerate() {
        let line = DepthLine::MinInterval {
            min: s.depth_ranges[i].min(),
            interval,
        };
        awmvs_io::write_cam(
            &cams.join(format!("{i:08}_cam.txt")),
            &MvsCam {
                camera: *cam,
                depth: line,
            },
        )
        .unwrap();
        let img = &s.images[i];
        let big = Grid::from_fn(img.width() * 4, img.height() * 4, |c, r| {
            *img.at(c / 4, r / 4)
        });
        awmvs_io::write_png_rgb8(
            &root.join(format!(
                "Rectified/scan1_train/rect_{:03}_3_r5000.png",
                i + 1
            )),
            &big,
        )
        .unwrap();
        awmvs_io::write_pfm(
            &root.join(format!("Depths/scan1_train/depth_map_{i:04}.pfm")),
            &s.depths[i],
        )
        .unwrap();
    }
    let pairs = PairList {
        entries: s
            .pairs
            .iter()
            .enumerate()
            .map(|(i, p)| PairEntry {
                ref_id: i,
                sources: p.clone(),
            })
            .collect(),
    };
    awmvs_io::write_pair(&root.join("Cameras/pair.txt"), &pairs).unwrap();
}

#[test]
fn dtu_training_layout_is_downscaled_to_the_cameras() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, s) = synth(40, 32, 4, 5);
    write_dtu(tmp.path(), &s, 0.01);
    let data = DataConfig::Dtu(DtuData {
        root: tmp.path().to_path_buf(),
        lights: vec![3],
        val: ValSplit::None,
        ..DtuData::default()
    });
    let (src, split) = TrainData::folder_source(&data).unwrap();
    assert_eq!((src.len(), split), (1, ValSplit::None));
    let scene = src.scene(0).unwrap();
    assert!(scene.name.contains("scan 1, light 3"), "{}", scene.name);
    for (i, v) in scene.views.iter().enumerate() {
        assert_eq!(v.image.dims(), (40, 32));
        assert_eq!(v.image, s.images[i], "view {i}");
        assert_eq!(v.camera, s.cameras[i]);
        // D²HC's DTU range: 192 planes of 1.06 x the interval.
        let expected = s.depth_ranges[i].min() + 0.01 * 1.06 * 191.0;
        assert!((v.range.max() - expected).abs() < 1e-9);
    }
    // Scenes-split counts scans: one scan held out of one leaves nothing to train on.
    let held_out = DataConfig::Dtu(DtuData {
        root: tmp.path().to_path_buf(),
        lights: vec![3],
        ..DtuData::default()
    });
    let (_, split) = TrainData::folder_source(&held_out).unwrap();
    assert_eq!(split, ValSplit::Scenes { count: 1 });
}

#[test]
fn config_defaults_are_the_papers_and_round_trip() {
    let cfg = TrainConfig::default();
    assert_eq!(cfg.optim.lr, 1e-3);
    assert_eq!(cfg.optim.schedule, Schedule::Exponential);
    assert_eq!(cfg.optim.gamma, 0.9);
    assert_eq!(cfg.optim.batch_size, 2);
    assert_eq!(cfg.optim.epsilon, 1e-8);
    assert_eq!(cfg.optim.grad_clip_norm, 0.0);
    assert_eq!(
        (
            cfg.sample.crop_width,
            cfg.sample.crop_height,
            cfg.sample.views
        ),
        (160, 128, 7)
    );
    assert_eq!(cfg.net.num_hypotheses_train, 192);
    assert!(cfg.net.train_reversed_sweep);
    assert_eq!(cfg.loss.kind, LossKind::AdaptiveWasserstein);
    cfg.validate().unwrap();
    // lr: ×0.9 per epoch; cosine from lr to min_lr.
    assert!((cfg.optim.lr_at(2, 10) - 1e-3 * 0.81).abs() < 1e-15);
    let mut cos = cfg.optim.clone();
    cos.schedule = Schedule::Cosine;
    assert_eq!(cos.lr_at(0, 10), 1e-3);
    assert!((cos.lr_at(10, 10) - 4e-5).abs() < 1e-15);
    assert!((cos.lr_at(5, 10) - (4e-5 + (1e-3 - 4e-5) * 0.5)).abs() < 1e-15);

    let text = cfg.to_toml().unwrap();
    assert_eq!(TrainConfig::from_toml(&text).unwrap(), cfg);
    let partial = TrainConfig::from_toml("epochs = 3\n[optim]\nschedule = \"cosine\"\n").unwrap();
    assert_eq!(
        (partial.epochs, partial.optim.schedule, partial.optim.lr),
        (3, Schedule::Cosine, 1e-3)
    );
    let err = TrainConfig::from_toml("[optim]\nlearning_rate = 0.1\n").unwrap_err();
    assert!(err.to_string().contains("learning_rate"), "{err}");
    let err =
        TrainConfig::from_toml("[data]\nkind = \"dtu\"\nroot = \"x\"\nscenes = []\n").unwrap_err();
    assert!(err.to_string().contains("scenes"), "{err}");
    let dtu = TrainConfig::from_toml(
        "[data]\nkind = \"dtu\"\nroot = \"x\"\nval = { by = \"views\", every = 5 }\n",
    )
    .unwrap();
    assert!(matches!(
        dtu.data,
        DataConfig::Dtu(DtuData {
            val: ValSplit::Views { every: 5 },
            ..
        })
    ));
    let mut bad = cfg.clone();
    bad.sample.crop_width = 42;
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("multiples of 4")
    );
}

#[test]
fn the_shipped_training_presets_parse_and_validate() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    for name in [
        "train_ship.toml",
        "train_photo.toml",
        "train_long.toml",
        "train_synthetic.toml",
        "train_tiny.toml",
    ] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        let cfg = TrainConfig::from_toml(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        cfg.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        if name == "train_long.toml" {
            // Issue 14's long run: >= 9,000 steps, 5 views, >= 64 planes, all checkpoints kept.
            assert_eq!(cfg.epochs * cfg.steps_per_epoch, 9000);
            assert_eq!(cfg.sample.views, 5);
            assert_eq!(cfg.net.num_hypotheses_train, 64);
            assert!(cfg.keep_checkpoints * cfg.checkpoint_every >= 9000);
        }
    }
}
