//! The `OUT/` folder round trip and the degenerate cases: every one gives a clear message.

mod common;

use awmvs_core::Grid;
use awmvs_fusion::{FusionConfig, FusionError, FusionView, fuse_scene, load_views, write_outputs};
use awmvs_io::PredictionFolder;
use awmvs_io::{
    DepthLine, MvsCam, PairEntry, PairList, read_gray16, read_ply, write_cam, write_pair,
    write_pfm, write_png_rgb8,
};
use common::*;
use std::path::Path;

/// The depth line of every view's cam.txt: 192 planes at 0.01 from 1.
const SWEEP_LINE: DepthLine = DepthLine::Full {
    min: 1.0,
    interval: 0.01,
    num: 192,
    max: 2.91,
};

/// Writes `views` in the layout `awmvs fuse` reads.
fn write_folder(out: &Path, views: &[FusionView], confidence: bool, images: bool) {
    for v in views {
        write_pfm(&PredictionFolder::new(out).depth(v.id), &v.depth).unwrap();
        if confidence && let Some(c) = &v.confidence {
            write_pfm(&PredictionFolder::new(out).confidence(v.id), c).unwrap();
        }
        if images && let Some(img) = &v.image {
            write_png_rgb8(&PredictionFolder::new(out).image(v.id), img).unwrap();
        }
        let cam = MvsCam {
            camera: v.camera,
            depth: SWEEP_LINE,
        };
        write_cam(&PredictionFolder::new(out).cam(v.id), &cam).unwrap();
    }
    let pairs = PairList {
        entries: views
            .iter()
            .map(|v| PairEntry {
                ref_id: v.id,
                sources: v.sources.iter().map(|&s| (s, 1.0)).collect(),
            })
            .collect(),
    };
    write_pair(&PredictionFolder::new(out).pair(), &pairs).unwrap();
}

fn err_text(e: FusionError) -> String {
    e.to_string()
}

#[test]
fn folder_round_trip_writes_cloud_masks_and_config() {
    let s = scene(7, 4, 96, 80);
    let views = gt_views(&s);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path();
    write_folder(out, &views, true, true);
    let loaded = load_views(out).unwrap();
    // The sweep comes from the cam files: (2.91 − 1) / 191 and 192 planes.
    let interval = awmvs_fusion::layout::depth_interval(&SWEEP_LINE);
    assert!((interval.unwrap() - 0.01).abs() < 1e-12, "{interval:?}");
    let views: Vec<FusionView> = views
        .into_iter()
        .map(|v| FusionView {
            depth_interval: interval,
            depth_planes: Some(192),
            ..v
        })
        .collect();
    assert_eq!(loaded.views, views, "the folder reads back exactly");
    assert!(loaded.notes.is_empty(), "{:?}", loaded.notes);
    let cfg = FusionConfig::default();
    let r = fuse_scene(&loaded.views, &cfg, &|_| {}).unwrap();
    write_outputs(out, &r, &cfg).unwrap();
    let cloud = read_ply(&PredictionFolder::new(out).points()).unwrap();
    assert_eq!(cloud, r.cloud);
    assert_eq!(cloud.scalars[0].0, "num_views");
    let head = std::fs::read(PredictionFolder::new(out).points()).unwrap();
    assert!(head.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    for v in 0..4 {
        for kind in ["photo", "geo", "final"] {
            let m = read_gray16(&PredictionFolder::new(out).mask(v, kind)).unwrap();
            assert_eq!(m.dims(), (96, 80));
        }
        let fin = read_gray16(&PredictionFolder::new(out).mask(v, "final")).unwrap();
        let n = fin.data().iter().filter(|&&x| x == 65535).count();
        assert_eq!(n, r.views[v].final_px);
    }
    let text = std::fs::read_to_string(out.join("fusion.toml")).unwrap();
    assert_eq!(FusionConfig::from_toml(&text).unwrap(), cfg);
}

#[test]
fn without_confidence_and_images_the_filter_is_skipped_and_points_have_no_colour() {
    let s = scene(7, 4, 96, 80);
    let views = gt_views(&s);
    let dir = tempfile::tempdir().unwrap();
    write_folder(dir.path(), &views, false, false);
    let loaded = load_views(dir.path()).unwrap();
    let notes = loaded.notes.join("\n");
    assert!(notes.contains("photometric filter is skipped"), "{notes}");
    assert!(notes.contains("without colour"), "{notes}");
    let r = fuse_scene(&loaded.views, &FusionConfig::default(), &|_| {}).unwrap();
    assert!(r.cloud.colors.is_none());
    assert!(
        r.summary().contains("photometric filter was skipped"),
        "{}",
        r.summary()
    );
}

#[test]
fn a_partial_prediction_fuses_the_views_it_has_and_says_so() {
    let s = scene(7, 5, 96, 80);
    let views = gt_views(&s);
    let dir = tempfile::tempdir().unwrap();
    write_folder(dir.path(), &views, true, false);
    std::fs::remove_file(PredictionFolder::new(dir.path()).depth(4)).unwrap();
    let loaded = load_views(dir.path()).unwrap();
    assert_eq!(loaded.views.len(), 4);
    let notes = loaded.notes.join("\n");
    assert!(
        notes.contains("1 of the 5 views in pair.txt have no depth map"),
        "{notes}"
    );
    let r = fuse_scene(&loaded.views, &FusionConfig::default(), &|_| {}).unwrap();
    assert!(
        r.summary().contains("source view(s) 4 have no depth map"),
        "{}",
        r.summary()
    );
}

#[test]
fn one_view_scene_is_an_error() {
    let s = scene(7, 2, 64, 48);
    let views = gt_views(&s);
    let e = err_text(fuse_scene(&views[..1], &FusionConfig::default(), &|_| {}).unwrap_err());
    assert!(
        e.contains("at least 2 views") && e.contains("found 1"),
        "{e}"
    );
    // From a folder with one depth map, the message names the folder.
    let dir = tempfile::tempdir().unwrap();
    let mut one = views[..1].to_vec();
    one[0].sources.clear();
    write_folder(dir.path(), &one, true, false);
    let e = err_text(load_views(dir.path()).unwrap_err());
    assert!(e.contains("found 1") && e.contains("depth"), "{e}");
}

#[test]
fn nothing_left_after_filtering_says_which_filter_and_why() {
    let s = scene(7, 4, 96, 80);
    let mut views = gt_views(&s);
    for v in &mut views {
        let (w, h) = v.depth.dims();
        v.confidence = Some(Grid::filled(w, h, 0.1));
    }
    let e = err_text(fuse_scene(&views, &FusionConfig::default(), &|_| {}).unwrap_err());
    assert!(e.starts_with("nothing left after filtering"), "{e}");
    assert!(e.contains("photometric filter kept 0"), "{e}");
    assert!(
        e.contains("conf_threshold 0.25") && e.contains("highest is 0.1"),
        "{e}"
    );

    // Cameras that do not belong to the depth maps: the geometric check rejects everything.
    let mut views = gt_views(&s);
    let n = views.len();
    for (i, v) in views.iter_mut().enumerate() {
        v.camera = s.cameras[(i + 1) % n];
    }
    let e = err_text(fuse_scene(&views, &FusionConfig::default(), &|_| {}).unwrap_err());
    assert!(
        e.contains("geometric filter kept 0") || e.contains("no pixel is consistent"),
        "{e}"
    );
}

#[test]
fn views_without_sources_are_noted_and_all_without_sources_is_an_error() {
    let s = scene(7, 4, 96, 80);
    let mut views = gt_views(&s);
    views[1].sources.clear();
    views[2].sources = vec![0, 42];
    let r = fuse_scene(&views, &FusionConfig::default(), &|_| {}).unwrap();
    assert_eq!(r.views[1].points, 0);
    let notes = r.summary();
    assert!(notes.contains("view 1: has no source view"), "{notes}");
    assert!(
        notes.contains("view 2: source view(s) 42 have no depth map"),
        "{notes}"
    );
    assert!(
        notes.contains("view 2: has only 1 source view(s); its pixels are checked from level 1"),
        "{notes}"
    );
    assert!(r.views[2].points > 0);
    // The paper's rule skips a view with fewer sources than min_level.
    let r = fuse_scene(&views, &FusionConfig::paper(), &|_| {}).unwrap();
    assert_eq!(r.views[2].points, 0);
    assert!(
        r.summary()
            .contains("view 2: has only 1 source view(s); a pixel needs at least 2"),
        "{}",
        r.summary()
    );
    for v in &mut views {
        v.sources.clear();
    }
    let e = err_text(fuse_scene(&views, &FusionConfig::default(), &|_| {}).unwrap_err());
    assert!(e.contains("no view has enough source views"), "{e}");
}

#[test]
fn missing_and_mismatched_files_name_the_file() {
    let s = scene(7, 3, 64, 48);
    let views = gt_views(&s);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path();

    // No depth folder at all.
    let e = err_text(load_views(out).unwrap_err());
    assert!(e.contains("depth") && e.contains("missing"), "{e}");

    write_folder(out, &views, true, true);
    // A missing camera.
    std::fs::remove_file(PredictionFolder::new(out).cam(1)).unwrap();
    let e = err_text(load_views(out).unwrap_err());
    assert!(
        e.contains("00000001_cam.txt") && e.contains("camera of view 1"),
        "{e}"
    );
    write_folder(out, &views, true, true);

    // A missing pair.txt.
    std::fs::remove_file(PredictionFolder::new(out).pair()).unwrap();
    let e = err_text(load_views(out).unwrap_err());
    assert!(e.contains("pair.txt") && e.contains("missing"), "{e}");
    write_folder(out, &views, true, true);

    // A confidence map of another size.
    write_pfm(
        &PredictionFolder::new(out).confidence(2),
        &Grid::filled(32, 24, 1.0),
    )
    .unwrap();
    let e = err_text(load_views(out).unwrap_err());
    assert!(
        e.contains("confidence map of view 2 is 32x24 but its depth map is 64x48")
            && e.contains("00000002.pfm"),
        "{e}"
    );
    write_folder(out, &views, true, true);

    // A corrupt depth map: the reader's error names the file.
    std::fs::write(PredictionFolder::new(out).depth(0), b"Pf\n64 48\n-1\nshort").unwrap();
    let e = err_text(load_views(out).unwrap_err());
    assert!(e.contains("00000000.pfm"), "{e}");
}

#[test]
fn duplicate_ids_and_bad_configs_are_errors() {
    let s = scene(7, 3, 64, 48);
    let mut views = gt_views(&s);
    views[2].id = 0;
    let e = err_text(fuse_scene(&views, &FusionConfig::default(), &|_| {}).unwrap_err());
    assert!(e.contains("view id 0 is given twice"), "{e}");
    let views = gt_views(&s);
    let cfg = FusionConfig {
        conf_threshold: f32::NAN,
        ..FusionConfig::default()
    };
    let e = err_text(fuse_scene(&views, &cfg, &|_| {}).unwrap_err());
    assert!(e.contains("conf_threshold"), "{e}");
}
