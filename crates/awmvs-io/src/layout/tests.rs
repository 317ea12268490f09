use super::*;
use crate::{
    DepthLine, PairEntry, write_cam, write_jpeg_rgb8, write_pair, write_pfm, write_png_rgb8,
};
use awmvs_core::camera::mat3_from_rows;
use awmvs_core::{Camera, DMat3, DVec3, DepthMap, RgbImage};

/// A camera whose K fits a `w`x`h` image, with the DTU depth line `425 2.5`.
fn cam(w: usize, h: usize, x: f64) -> MvsCam {
    let k = mat3_from_rows([
        [2.0 * w as f64, 0.0, (w as f64 - 1.0) / 2.0],
        [0.0, 2.0 * w as f64, (h as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    MvsCam {
        camera: Camera::new(k, DMat3::IDENTITY, DVec3::new(x, 0.0, 0.0)).unwrap(),
        depth: DepthLine::MinInterval {
            min: 425.0,
            interval: 2.5,
        },
    }
}

/// Everyone pairs with everyone else.
fn full_pairs(n: usize) -> PairList {
    PairList {
        entries: (0..n)
            .map(|r| PairEntry {
                ref_id: r,
                sources: (0..n)
                    .filter(|&s| s != r)
                    .map(|s| (s, 1.0 / (1 + s) as f64))
                    .collect(),
            })
            .collect(),
    }
}

fn rgb(w: usize, h: usize) -> RgbImage {
    RgbImage::from_fn(w, h, |c, r| [c as u8, r as u8, 7])
}

/// A generic MVSNet scene: `n` views of 8x6 PNGs with GT depths.
fn mvsnet_scene(root: &Path, n: usize) {
    for id in 0..n {
        write_png_rgb8(&mvsnet_image_path(root, id, "png"), &rgb(8, 6)).unwrap();
        write_cam(&mvsnet_cam_path(root, id), &cam(8, 6, id as f64)).unwrap();
        write_pfm(&mvsnet_depth_path(root, id), &DepthMap::filled(8, 6, 500.0)).unwrap();
    }
    write_pair(&mvsnet_pair_path(root), &full_pairs(n)).unwrap();
}

fn rel(e: &IoError, root: &Path) -> String {
    e.to_string().replace(&format!("{}/", root.display()), "")
}

fn errors(scene: &Scene) -> Vec<String> {
    validate(scene)
        .unwrap_err()
        .iter()
        .map(|e| rel(e, &scene.files.root))
        .collect()
}

#[test]
fn path_helpers() {
    let r = Path::new("/s");
    assert_eq!(
        mvsnet_image_path(r, 3, "jpg"),
        Path::new("/s/images/00000003.jpg")
    );
    assert_eq!(
        mvsnet_image_path(r, 3, ".png"),
        Path::new("/s/images/00000003.png")
    );
    assert_eq!(
        mvsnet_cam_path(r, 12),
        Path::new("/s/cams/00000012_cam.txt")
    );
    assert_eq!(mvsnet_depth_path(r, 0), Path::new("/s/depths/00000000.pfm"));
    assert_eq!(mvsnet_pair_path(r), Path::new("/s/pair.txt"));
}

#[test]
fn mvsnet_scene_is_detected_loaded_and_summarised() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 3);
    let files = locate(root, None).unwrap();
    assert_eq!(files.kind, LayoutKind::Mvsnet);
    assert_eq!(files.pair, root.join("pair.txt"));
    assert_eq!(files.views.len(), 3);
    assert_eq!(files.views[2].image, root.join("images/00000002.png"));
    assert_eq!(files.views[2].depth, Some(root.join("depths/00000002.pfm")));
    let scene = load_scene(&files, CamFormat::Mvsnet).unwrap();
    assert_eq!(scene.image_sizes, vec![(8, 6); 3]);
    assert_eq!(scene.depth_sizes, vec![Some((8, 6)); 3]);
    assert_eq!(scene.cams[1].camera.translation().x, 1.0);
    assert_eq!(scene.view_index(2), Some(2));
    assert_eq!(scene.cam_image_size(0), Some((8, 6)));
    let s = validate(&scene).unwrap();
    assert_eq!(s.num_views, 3);
    assert_eq!(s.image_size, (8, 6));
    assert_eq!(s.cam_image_size, (8, 6));
    assert_eq!(
        s.depth_ranges,
        vec![(0, 425.0, 902.5), (1, 425.0, 902.5), (2, 425.0, 902.5)]
    );
    assert_eq!((s.sources_min, s.sources_mean, s.sources_max), (2, 2.0, 2));
    assert_eq!(s.num_gt_depths, 3);
    let text = s.to_string();
    assert!(
        text.starts_with(&format!(
            "MVSNet scene at {}: 3 views, images 8x6, 3 GT depth maps",
            root.display()
        )),
        "{text}"
    );
    assert!(text.contains("depth range 425 .. 902.5"), "{text}");
    assert!(text.contains("min 2, mean 2.0, max 2"), "{text}");
}

#[test]
fn mvsnet_with_cams_pair_jpg_and_no_depths() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for id in 0..2 {
        write_jpeg_rgb8(&mvsnet_image_path(root, id, "jpg"), &rgb(16, 8), 90).unwrap();
        write_cam(&mvsnet_cam_path(root, id), &cam(16, 8, 0.0)).unwrap();
    }
    write_pair(&root.join("cams/pair.txt"), &full_pairs(2)).unwrap();
    let files = locate(root, None).unwrap();
    assert_eq!(files.pair, root.join("cams/pair.txt"));
    assert_eq!(files.views[1].image, root.join("images/00000001.jpg"));
    assert_eq!(files.views[1].depth, None);
    let s = validate(&load_scene(&files, CamFormat::Mvsnet).unwrap()).unwrap();
    assert_eq!(
        (s.image_size, s.num_gt_depths, s.sources_max),
        ((16, 8), 0, 1)
    );
}

#[test]
fn images_of_different_sizes_are_a_note_and_each_gt_follows_its_own_image() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 3);
    write_png_rgb8(&mvsnet_image_path(root, 1, "png"), &rgb(10, 6)).unwrap();
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap();
    let errs = errors(&scene);
    // (`errors` strips the temp root from paths.) The only problem: view 1's GT depth is
    // still 8x6, and is checked against its own image.
    assert_eq!(
        errs,
        vec!["depths/00000001.pfm: depth map is 8x6 but expected 10x6 (image images/00000001.png is 10x6)".to_string()]
    );
    // With its GT depth matching, the scene is valid and the summary notes both sizes.
    write_pfm(&mvsnet_depth_path(root, 1), &DepthMap::filled(10, 6, 500.0)).unwrap();
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap();
    let s = validate(&scene).unwrap();
    assert_eq!(s.image_size, (8, 6));
    assert_eq!(s.image_sizes, vec![((8, 6), 2), ((10, 6), 1)]);
    assert!(
        s.notes
            .iter()
            .any(|n| n.contains("2 sizes: 8x6 (2), 10x6 (1)")),
        "{:?}",
        s.notes
    );
    assert!(
        s.to_string().contains("images 8x6 and 1 other sizes"),
        "{s}"
    );
}

#[test]
fn pair_naming_a_missing_view_names_pair_txt_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 3);
    std::fs::remove_file(mvsnet_cam_path(root, 2)).unwrap();
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap();
    let errs = errors(&scene);
    let cams = "cams";
    assert!(
        errs.contains(&format!(
            "pair.txt:3: view 0 lists source view 2, which has no camera file in {cams}"
        )),
        "{errs:?}"
    );
    assert!(
        errs.contains(&format!(
            "pair.txt:5: view 1 lists source view 2, which has no camera file in {cams}"
        )),
        "{errs:?}"
    );
    assert!(
        errs.contains(&format!(
            "pair.txt:6: reference view 2 has no camera file in {cams}"
        )),
        "{errs:?}"
    );
    assert_eq!(errs.len(), 3, "{errs:?}");
}

#[test]
fn view_without_pair_entry() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 3);
    let mut p = full_pairs(2);
    p.entries[0].sources.clear();
    write_pair(&mvsnet_pair_path(root), &p).unwrap();
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap();
    let errs = errors(&scene);
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(errs[0].starts_with("pair.txt: view 2 ("), "{errs:?}");
    assert!(
        errs[0].ends_with("has no entry in the pair list"),
        "{errs:?}"
    );
}

#[test]
fn pair_id_out_of_range_fails_loading_with_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 2);
    std::fs::write(mvsnet_pair_path(root), "2\n0\n1 1 5.0\n1\n1 7 5.0\n").unwrap();
    let e = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap_err();
    assert_eq!(
        rel(&e, root),
        "pair.txt:5: view 1 lists source view 7, which is out of range: expected an id below the view count 2"
    );
}

#[test]
fn bad_depth_range_and_bad_gt_depths_are_all_reported() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 4);
    let mut c = cam(8, 6, 1.0);
    c.depth = DepthLine::MinInterval {
        min: 425.0,
        interval: -1.0,
    };
    write_cam(&mvsnet_cam_path(root, 1), &c).unwrap();
    let bytes = std::fs::read(mvsnet_depth_path(root, 2)).unwrap();
    std::fs::write(mvsnet_depth_path(root, 2), &bytes[..bytes.len() - 4]).unwrap();
    std::fs::remove_file(mvsnet_depth_path(root, 3)).unwrap();
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap();
    assert_eq!(scene.depth_sizes[2], Some((8, 6)));
    assert_eq!(scene.depth_sizes[3], None);
    let errs = errors(&scene);
    assert_eq!(errs.len(), 3, "{errs:?}");
    assert!(
        errs[0].starts_with("cams/00000001_cam.txt:12: depth range [425, 234]"),
        "{errs:?}"
    );
    assert_eq!(
        errs[1],
        "depths/00000002.pfm: truncated data: a 8x6 grey PFM needs 192 bytes after the header, found 188"
    );
    assert!(
        errs[2].starts_with("depths/00000003.pfm: view 3 has no ground-truth depth map"),
        "{errs:?}"
    );
}

#[test]
fn principal_point_outside_the_image_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 2);
    // K for a 32x24 image next to 8x6 images.
    write_cam(&mvsnet_cam_path(root, 0), &cam(32, 24, 0.0)).unwrap();
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::Mvsnet).unwrap();
    let errs = errors(&scene);
    assert_eq!(
        errs,
        vec![
            "cams/00000000_cam.txt:8: principal point (15.5, 11.5) lies outside the 8x6 image the camera is for: is K for another resolution?"
        ]
    );
}

#[test]
fn missing_images_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 4);
    for id in [1, 3] {
        std::fs::remove_file(mvsnet_image_path(root, id, "png")).unwrap();
    }
    let e = locate(root, Some(LayoutKind::Mvsnet)).unwrap_err();
    assert_eq!(
        rel(&e, root),
        "images/00000001.png: view 1 has a camera but no image: expected images/NNNNNNNN.png, .jpg or .jpeg (1 other views lack images too)"
    );
}

#[test]
fn unknown_layouts_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let e = locate(dir.path(), None).unwrap_err().to_string();
    assert!(e.contains("not a recognised scene layout"), "{e}");
    let e = locate(&dir.path().join("nope"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected a scene directory"), "{e}");
    std::fs::create_dir_all(dir.path().join("cams")).unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    let e = locate(dir.path(), None).unwrap_err();
    assert_eq!(
        rel(&e, dir.path()),
        "pair.txt: expected pair.txt here or in cams/, found neither"
    );
    let e = locate(dir.path(), Some(LayoutKind::BlendedMvs)).unwrap_err();
    assert_eq!(
        rel(&e, dir.path()),
        "blended_images: expected the blended_images/ directory, found none"
    );
}

/// A DTU training tree: scans 2 and 10, 3 views, 16x12 images (light 0 and 3), cams and GT
/// depths for 4x3.
fn dtu_tree(root: &Path) {
    for id in 0..3 {
        write_cam(
            &root.join(format!("Cameras/train/{id:08}_cam.txt")),
            &cam(4, 3, id as f64),
        )
        .unwrap();
        for scan in [2, 10] {
            for light in [0, 3] {
                let p = root.join(format!(
                    "Rectified/scan{scan}_train/rect_{:03}_{light}_r5000.png",
                    id + 1
                ));
                write_png_rgb8(&p, &rgb(16, 12)).unwrap();
            }
            let d = root.join(format!("Depths/scan{scan}_train/depth_map_{id:04}.pfm"));
            write_pfm(&d, &DepthMap::filled(4, 3, 600.0)).unwrap();
        }
    }
    write_pair(&root.join("Cameras/pair.txt"), &full_pairs(3)).unwrap();
}

#[test]
fn dtu_auto_detect_picks_the_first_scan_and_light_3() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    dtu_tree(root);
    let files = locate(root, None).unwrap();
    assert_eq!(files.kind, LayoutKind::DtuTraining { scan: 2, light: 3 });
    assert_eq!(files.notes.len(), 1);
    assert!(
        files.notes[0].contains("using scan 2 (the first of 2 scans) and light 3"),
        "{:?}",
        files.notes
    );
    // 1-based image names, 0-based depth names.
    assert_eq!(
        files.views[0].image,
        root.join("Rectified/scan2_train/rect_001_3_r5000.png")
    );
    assert_eq!(
        files.views[2].depth,
        Some(root.join("Depths/scan2_train/depth_map_0002.pfm"))
    );
    assert_eq!(files.pair, root.join("Cameras/pair.txt"));
    let scene = load_scene(&files, CamFormat::Mvsnet).unwrap();
    assert_eq!(scene.cam_image_size(1), Some((4, 3)));
    let s = validate(&scene).unwrap();
    assert_eq!(
        (s.image_size, s.cam_image_size, s.num_gt_depths),
        ((16, 12), (4, 3), 3)
    );
    let text = s.to_string();
    assert!(
        text.contains("DTU training (scan 2, light 3) scene"),
        "{text}"
    );
    assert!(
        text.contains("images 16x12 (cameras for 4x3), 3 GT depth maps"),
        "{text}"
    );
    assert!(
        text.contains("note: DTU training layout detected"),
        "{text}"
    );
}

#[test]
fn dtu_explicit_scan_and_light_and_wrong_depth_size() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    dtu_tree(root);
    let files = locate(root, Some(LayoutKind::DtuTraining { scan: 10, light: 0 })).unwrap();
    assert!(files.notes.is_empty());
    assert_eq!(
        files.views[1].image,
        root.join("Rectified/scan10_train/rect_002_0_r5000.png")
    );
    let e = locate(root, Some(LayoutKind::DtuTraining { scan: 10, light: 5 })).unwrap_err();
    assert!(
        rel(&e, root).starts_with(
            "Rectified/scan10_train/rect_001_5_r5000.png: view 0 has a camera but no image"
        ),
        "{e}"
    );
    let e = locate(root, Some(LayoutKind::DtuTraining { scan: 7, light: 3 })).unwrap_err();
    assert!(e.to_string().contains("scans present: [2, 10]"), "{e}");
    // A full-resolution depth map where a quarter-resolution one belongs.
    write_pfm(
        &root.join("Depths/scan10_train/depth_map_0001.pfm"),
        &DepthMap::filled(16, 12, 1.0),
    )
    .unwrap();
    let errs = errors(&load_scene(&files, CamFormat::Mvsnet).unwrap());
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(
        errs[0].starts_with(
            "Depths/scan10_train/depth_map_0001.pfm: depth map is 16x12 but expected 4x3 (image "
        ),
        "{errs:?}"
    );
    assert!(errs[0].ends_with("is 16x12, GT depth at 1/4)"), "{errs:?}");
}

#[test]
fn blended_mvs_layout() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for id in 0..3 {
        write_jpeg_rgb8(
            &root.join(format!("blended_images/{id:08}.jpg")),
            &rgb(12, 8),
            90,
        )
        .unwrap();
        write_cam(
            &root.join(format!("cams/{id:08}_cam.txt")),
            &cam(12, 8, 0.0),
        )
        .unwrap();
        write_pfm(
            &root.join(format!("rendered_depth_maps/{id:08}.pfm")),
            &DepthMap::filled(12, 8, 3.0),
        )
        .unwrap();
    }
    // BlendedMVS lists fewer sources for some views.
    let mut p = full_pairs(3);
    p.entries[2].sources.truncate(1);
    write_pair(&root.join("cams/pair.txt"), &p).unwrap();
    let files = locate(root, None).unwrap();
    assert_eq!(files.kind, LayoutKind::BlendedMvs);
    assert_eq!(
        files.views[1].depth,
        Some(root.join("rendered_depth_maps/00000001.pfm"))
    );
    let s = validate(&load_scene(&files, CamFormat::Mvsnet).unwrap()).unwrap();
    assert_eq!(
        (s.num_views, s.image_size, s.num_gt_depths),
        (3, (12, 8), 3)
    );
    assert_eq!((s.sources_min, s.sources_max), (1, 2));
    assert!((s.sources_mean - 5.0 / 3.0).abs() < 1e-12);
}

#[test]
fn patchmatch_cams_load_with_the_explicit_format() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    mvsnet_scene(root, 2);
    let mut c = cam(8, 6, 0.0);
    c.depth = DepthLine::MinMax { min: 1.5, max: 9.0 };
    for id in 0..2 {
        write_cam(&mvsnet_cam_path(root, id), &c).unwrap();
    }
    let scene = load_scene(&locate(root, None).unwrap(), CamFormat::PatchmatchMinMax).unwrap();
    let s = validate(&scene).unwrap();
    assert_eq!(s.depth_ranges, vec![(0, 1.5, 9.0), (1, 1.5, 9.0)]);
}
