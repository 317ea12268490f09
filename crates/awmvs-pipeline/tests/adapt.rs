//! Self-supervised adaptation (`adapt_scene`): the pseudo-label filter on exact and corrupted
//! depth maps, and a few fine-tuning steps on a small synthetic scene without its GT.

use awmvs_core::DepthMap;
use awmvs_io::{
    DepthLine, MvsCam, PairEntry, PairList, PredictionFolder, read_depth_pfm, write_cam,
    write_pair, write_pfm, write_png_rgb8,
};
use awmvs_pipeline::adapt::{
    AdaptTrainConfig, PseudoLabelConfig, Supervision, write_pseudo_labels,
};
use awmvs_pipeline::{
    AdaptConfig, AdaptRun, PipelineConfig, PredictRun, adapt_scene, predict_scene,
};
use awmvs_synth::SynthConfig;
use awmvs_train::{Split, read_metrics};
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn small_scene(
    width: usize,
    height: usize,
    views: usize,
) -> (SynthConfig, awmvs_synth::SynthScene) {
    let cfg = SynthConfig {
        seed: 11,
        num_views: views,
        width,
        height,
        depth_num: 16,
        ..SynthConfig::default()
    };
    let scene = awmvs_synth::generate(&cfg).unwrap();
    (cfg, scene)
}

/// Writes the synthetic views as a prediction folder whose depth maps are `depths`.
fn write_folder(root: &Path, scene: &awmvs_synth::SynthScene, depths: &[DepthMap]) {
    let folder = PredictionFolder::new(root);
    let mut entries = Vec::new();
    for (i, d) in depths.iter().enumerate() {
        let r = scene.depth_ranges[i];
        write_pfm(&folder.depth(i), d).unwrap();
        write_png_rgb8(&folder.image(i), &scene.images[i]).unwrap();
        let cam = MvsCam {
            camera: scene.cameras[i],
            depth: DepthLine::Full {
                min: r.min(),
                interval: (r.max() - r.min()) / 15.0,
                num: 16,
                max: r.max(),
            },
        };
        write_cam(&folder.cam(i), &cam).unwrap();
        entries.push(PairEntry {
            ref_id: i,
            sources: scene.pairs[i].clone(),
        });
    }
    write_pair(&folder.pair(), &PairList { entries }).unwrap();
}

#[test]
fn pseudo_labels_keep_consistent_depths_exactly_and_drop_a_corrupted_block() {
    let (_, scene) = small_scene(64, 48, 4);
    let dir = tempfile::tempdir().unwrap();
    let mut depths = scene.depths.clone();
    // View 0: a 16x12 block pulled to 70% of its depth: points in the free space in front of
    // the surface, which no other view can confirm (a deeper error could land on a real
    // surface behind and be confirmed rightly).
    let block = |c: usize, r: usize| (20..36).contains(&c) && (16..28).contains(&r);
    depths[0] = DepthMap::from_fn(64, 48, |c, r| {
        let d = *scene.depths[0].at(c, r);
        if block(c, r) { d * 0.7 } else { d }
    });
    let pred = dir.path().join("pred");
    write_folder(&pred, &scene, &depths);
    let out = dir.path().join("labels");
    let cfg = PseudoLabelConfig::default();
    let kept = write_pseudo_labels(&pred, &out, &cfg, true, None).unwrap();
    assert_eq!(kept.len(), 4);
    let label0 = read_depth_pfm(&out.join("depths/00000000.pfm")).unwrap();
    let mut in_block = 0;
    let (mut valid, mut labelled) = (0, 0);
    for r in 0..48 {
        for c in 0..64 {
            let l = *label0.at(c, r);
            if block(c, r) {
                in_block += usize::from(l > 0.0);
                continue;
            }
            // Labels are the prediction itself where kept, 0 elsewhere.
            assert!(l == 0.0 || l == *depths[0].at(c, r), "({c}, {r}): {l}");
            if *depths[0].at(c, r) > 0.0 {
                valid += 1;
                labelled += usize::from(l > 0.0);
            }
        }
    }
    assert_eq!(in_block, 0, "corrupted pixels became labels");
    // Exact depths: most pixels are confirmed by some source (the rest are occluded or
    // outside every source view).
    assert!(
        labelled as f64 > 0.6 * valid as f64,
        "{labelled} of {valid} exact depths kept"
    );
    assert!(out.join("pair.txt").is_file() && out.join("cams/00000003_cam.txt").is_file());
    // Asking for more confirming sources than a view has keeps nothing of it.
    let strict = PseudoLabelConfig {
        min_sources: 10,
        ..cfg
    };
    let kept = write_pseudo_labels(&pred, &dir.path().join("strict"), &strict, true, None).unwrap();
    assert!(kept.iter().all(|(_, k)| *k == 0.0), "{kept:?}");
}

fn mean_abs_error(pred: &Path, gt: &[DepthMap]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, g) in gt.iter().enumerate() {
        let d = read_depth_pfm(&PredictionFolder::new(pred).depth(i)).unwrap();
        assert_eq!(d.dims(), g.dims());
        for (p, t) in d.data().iter().zip(g.data()) {
            if *t > 0.0 {
                sum += f64::from((p - t).abs());
                n += 1;
            }
        }
    }
    sum / n as f64
}

/// Adapts the built-in weights to a 64x48 synthetic scene for 12 steps with `supervision`;
/// returns the per-step values of the loss part `part` (or the total) and the mean depth error
/// against the GT before and after.
fn adapt_small_scene(supervision: Supervision, part: Option<&str>) -> (Vec<f64>, f64, f64) {
    let (cfg, scene) = small_scene(64, 48, 4);
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("scene");
    awmvs_synth::write_scene(&scene, &root, &cfg).unwrap();
    // The network predicts without the GT (the folder's depths/ is only read by this test).
    let files = awmvs_io::locate(&root, None).unwrap();
    let loaded = awmvs_io::load_scene(&files, awmvs_io::CamFormat::Mvsnet).unwrap();
    let mut pipeline = PipelineConfig::default();
    pipeline.predict.views = 3;
    pipeline.predict.depth_num = 16;
    pipeline.settle_weights(None).unwrap();
    let adapt = AdaptConfig {
        supervision,
        train: AdaptTrainConfig {
            steps: 12,
            crop_width: 64,
            crop_height: 48,
            depth_num: 16,
            checkpoint_every: 0,
            ..AdaptTrainConfig::default()
        },
        ..AdaptConfig::default()
    };
    let run = dir.path().join("run");
    let stop = AtomicBool::new(false);
    let adapt_once = || {
        adapt_scene(
            &loaded,
            &pipeline,
            &adapt,
            &run,
            &AdaptRun::default(),
            &stop,
            &mut |_| {},
        )
        .unwrap()
    };
    let result = adapt_once();
    assert_eq!(result.step, 12);
    let weights = result.weights.expect("the run finished");
    if supervision == Supervision::Photometric {
        assert!(
            result.kept.iter().all(|(_, k)| *k == 0.0),
            "{:?}",
            result.kept
        );
    } else {
        assert!(
            result.kept.iter().all(|(_, k)| *k > 0.1),
            "{:?}",
            result.kept
        );
    }
    let values: Vec<f64> = read_metrics(&run.join("metrics.jsonl"))
        .unwrap()
        .into_iter()
        .filter(|r| r.split == Split::Train)
        .map(|r| part.map_or(r.loss, |p| r.parts[p]))
        .collect();
    assert_eq!(values.len(), 12);

    let before = dir.path().join("before");
    let after = dir.path().join("after");
    predict_scene(
        &loaded,
        &pipeline,
        &before,
        &PredictRun::default(),
        &mut |_| {},
    )
    .unwrap();
    let mut adapted = pipeline.clone();
    adapted.weights = Some(awmvs_pipeline::Weights::File(weights));
    predict_scene(
        &loaded,
        &adapted,
        &after,
        &PredictRun::default(),
        &mut |_| {},
    )
    .unwrap();
    let errors = (
        mean_abs_error(&before, &scene.depths),
        mean_abs_error(&after, &scene.depths),
    );
    // A rerun finds the finished run and does no more steps.
    assert_eq!(adapt_once().step, 12);
    (values, errors.0, errors.1)
}

#[test]
fn a_few_pseudo_label_steps_lower_the_loss_and_do_not_raise_the_depth_error() {
    let (losses, e0, e1) = adapt_small_scene(Supervision::PseudoLabels, None);
    eprintln!("losses {losses:?}; depth error {e0} → {e1}");
    let first: f64 = losses[..4].iter().sum();
    let last: f64 = losses[8..].iter().sum();
    assert!(last < first, "loss did not fall: {losses:?}");
    assert!(e1 <= e0 * 1.05, "depth error grew: {e0} → {e1}");
}

#[test]
fn a_few_photometric_steps_lower_the_photometric_loss_and_do_not_raise_the_depth_error() {
    let (losses, e0, e1) = adapt_small_scene(Supervision::Photometric, Some("photometric"));
    eprintln!("photometric {losses:?}; depth error {e0} → {e1}");
    let first: f64 = losses[..4].iter().sum();
    let last: f64 = losses[8..].iter().sum();
    assert!(last < first, "photometric loss did not fall: {losses:?}");
    assert!(e1 <= e0 * 1.05, "depth error grew: {e0} → {e1}");
}
