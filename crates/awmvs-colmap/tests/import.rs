//! Import of COLMAP models written (by `support`, independently of the reader) from synthetic
//! scenes with exact ground truth.

mod support;

use awmvs_colmap::{ColmapError, DepthNum, ImportConfig, ModelFormat, import_colmap};
use awmvs_io::{CamFormat, DepthLine, read_cam, read_pair};
use awmvs_synth::{SynthConfig, SynthScene};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use support::{LONELY_NAME, Written, small_config, write_model};

const VIEWS: usize = 6;

fn scene() -> &'static (SynthConfig, SynthScene) {
    static SCENE: OnceLock<(SynthConfig, SynthScene)> = OnceLock::new();
    SCENE.get_or_init(|| {
        let cfg = small_config(VIEWS, 96, 72);
        let scene = awmvs_synth::generate(&cfg).unwrap();
        (cfg, scene)
    })
}

struct Fixture {
    _tmp: tempfile::TempDir,
    root: PathBuf,
    sparse: PathBuf,
    images: PathBuf,
    written: Written,
}

/// A model (`.bin` or `.txt`) and its images under a path with spaces and non-ASCII.
fn fixture(binary: bool) -> Fixture {
    let (cfg, scene) = scene();
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("my prøject");
    let sparse = root.join("dense/sparse");
    let images = root.join("dense/images");
    let written = write_model(scene, cfg, &sparse, &images, binary);
    Fixture {
        _tmp: tmp,
        root,
        sparse,
        images,
        written,
    }
}

fn import(f: &Fixture, out: &str, cfg: &ImportConfig) -> Result<PathBuf, ColmapError> {
    let out = f.root.join(out);
    import_colmap(&f.sparse, &f.images, &out, cfg, false)?;
    Ok(out)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn imports_the_gt_cameras_depth_ranges_and_pairs() {
    let (_, scene) = scene();
    let f = fixture(false);
    // colmap2mvsnet's observed-point percentiles with a 5% margin (the default range policy is
    // checked below and in tests/range_policy.rs).
    let observed = ImportConfig {
        depth_margin: 0.05,
        ..ImportConfig::colmap2mvsnet()
    };
    let out = import(&f, "scene", &observed).unwrap();

    // Exactly the 6 views with points; the lonely image (no points, no file) is skipped.
    let cams: Vec<_> = std::fs::read_dir(out.join("cams")).unwrap().collect();
    assert_eq!(cams.len(), VIEWS);
    let (mut dk, mut dr, mut dt) = (0.0f64, 0.0f64, 0.0f64);
    for v in 0..VIEWS {
        let got = read_cam(&awmvs_io::mvsnet_cam_path(&out, v), CamFormat::Mvsnet).unwrap();
        let want = &scene.cameras[v];
        dk = dk.max(max_abs_diff(
            got.camera.k().to_cols_array().as_slice(),
            want.k().to_cols_array().as_slice(),
        ));
        dr = dr.max(max_abs_diff(
            got.camera.rotation().to_cols_array().as_slice(),
            want.rotation().to_cols_array().as_slice(),
        ));
        dt = dt.max(max_abs_diff(
            &got.camera.translation().to_array(),
            &want.translation().to_array(),
        ));

        // Depth range: the 1st/99th percentile of the z of the points view v observes (index
        // ⌊n·p⌋ of the sorted list), widened by 5% of the width each side, recomputed here.
        let mut z: Vec<f64> = f.written.visible[v]
            .iter()
            .map(|&i| want.cam_from_world(f.written.points[i as usize]).z)
            .collect();
        z.sort_by(f64::total_cmp);
        let n = z.len();
        let (lo, hi) = (z[n / 100], z[(n * 99) / 100]);
        let (lo, hi) = (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo));
        let DepthLine::Full {
            min,
            interval,
            num,
            max,
        } = got.depth
        else {
            panic!("expected a 4-value depth line, got {:?}", got.depth);
        };
        assert!((min - lo).abs() < 1e-9 * lo, "view {v}: {min} vs {lo}");
        assert!((max - hi).abs() < 1e-9 * hi, "view {v}: {max} vs {hi}");
        assert_eq!(num, 192);
        assert!((interval - (max - min) / 191.0).abs() < 1e-12 * max);
        // The sparse range covers the dense GT depth of the view almost entirely.
        let valid: Vec<f64> = scene.depths[v]
            .data()
            .iter()
            .filter(|&&d| d > 0.0)
            .map(|&d| f64::from(d))
            .collect();
        let inside = valid.iter().filter(|&&d| d >= min && d <= max).count();
        let share = inside as f64 / valid.len() as f64;
        assert!(
            share > 0.97,
            "view {v}: only {share} of GT depths in [{min}, {max}]"
        );
        eprintln!("view {v}: {n} points, range [{min:.4}, {max:.4}], GT depths inside {share:.4}");
    }
    eprintln!("max |dK| = {dk:e}, max |dR| = {dr:e}, max |dt| = {dt:e}");
    // Forgetting the ½ px shift would give |dK| = 0.5; a transposed R or a wrong q order ~1.
    assert!(dk <= 1e-6 && dr <= 1e-6 && dt <= 1e-6, "{dk} {dr} {dt}");

    // pair.txt against the generator's own (the same points, visibility and score).
    let pairs = read_pair(&out.join("pair.txt")).unwrap();
    assert_eq!(pairs.entries.len(), VIEWS);
    let (mut same_best, mut same_list, mut score_diff) = (0, 0, 0.0f64);
    for v in 0..VIEWS {
        let got = &pairs.get(v).unwrap().sources;
        let want = &scene.pairs[v];
        assert!(!got.is_empty(), "view {v} has no sources");
        same_best += usize::from(got[0].0 == want[0].0);
        let ids = |l: &[(usize, f64)]| l.iter().map(|e| e.0).collect::<Vec<_>>();
        if ids(got) == ids(want) {
            same_list += 1;
            for (a, b) in got.iter().zip(want) {
                score_diff = score_diff.max((a.1 - b.1).abs() / b.1.abs().max(1e-12));
            }
        }
    }
    eprintln!(
        "pairs: best source equal in {same_best}/{VIEWS}, whole ranking equal in {same_list}/{VIEWS}, max rel score diff {score_diff:e}"
    );
    assert_eq!(same_best, VIEWS);
    assert!(same_list >= VIEWS - 1, "{same_list}");
    assert!(score_diff < 1e-6, "{score_diff}");

    // Names map, byte-identical image copies, and the saved config.
    let names = std::fs::read_to_string(out.join("image_names.txt")).unwrap();
    let lines: Vec<&str> = names.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(lines.len(), VIEWS);
    assert_eq!(lines[0], "0 1000 sub dir/shot ü 00.png");
    assert_eq!(lines[5], "5 815 sub dir/shot ü 05.png");
    assert!(!names.contains(LONELY_NAME));
    for v in 0..VIEWS {
        assert_eq!(
            std::fs::read(awmvs_io::mvsnet_image_path(&out, v, "png")).unwrap(),
            std::fs::read(f.images.join(&f.written.names[v])).unwrap()
        );
    }
    let saved = std::fs::read_to_string(out.join("import.toml")).unwrap();
    assert_eq!(ImportConfig::from_toml(&saved).unwrap(), observed);
    assert!(saved.contains("(txt)"), "{saved}");

    // The result is a valid MVSNet scene (what `awmvs info` checks).
    let files = awmvs_io::locate(&out, None).unwrap();
    let loaded = awmvs_io::load_scene(&files, CamFormat::Mvsnet).unwrap();
    let summary = awmvs_io::validate(&loaded).unwrap();
    assert_eq!(summary.num_views, VIEWS);
    // No temp folders left beside the scene.
    let leftovers: Vec<_> = std::fs::read_dir(&f.root)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty());

    // The default range (every point in the frustum, outliers trimmed, 10% margin) holds every
    // GT depth of every view.
    let out = import(&f, "default", &ImportConfig::default()).unwrap();
    for v in 0..VIEWS {
        let got = read_cam(&awmvs_io::mvsnet_cam_path(&out, v), CamFormat::Mvsnet).unwrap();
        let (min, max) = (got.depth.min(), got.depth.range(192).unwrap().max());
        let valid = scene.depths[v].data().iter().filter(|&&d| d > 0.0);
        let outside = valid
            .filter(|&&d| f64::from(d) < min || f64::from(d) > max)
            .count();
        assert_eq!(outside, 0, "view {v}: range [{min}, {max}]");
    }
}

fn read_tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["cams", "images"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let e = e.unwrap();
            out.push((
                format!("{sub}/{}", e.file_name().to_string_lossy()),
                std::fs::read(e.path()).unwrap(),
            ));
        }
    }
    for name in ["pair.txt", "image_names.txt"] {
        out.push((name.into(), std::fs::read(dir.join(name)).unwrap()));
    }
    out.sort();
    out
}

#[test]
fn bin_and_txt_twins_import_identically_and_bin_is_preferred() {
    let txt = fixture(false);
    let bin = fixture(true);
    let a = import(&txt, "a", &ImportConfig::default()).unwrap();
    let b = import(&bin, "b", &ImportConfig::default()).unwrap();
    let (ta, tb) = (read_tree(&a), read_tree(&b));
    assert_eq!(ta.len(), 2 * VIEWS + 2);
    assert_eq!(ta, tb);
    assert!(
        std::fs::read_to_string(b.join("import.toml"))
            .unwrap()
            .contains("(bin)")
    );

    // Both formats in one folder, the .txt one garbled: auto reads .bin; --format txt fails
    // naming the file and line.
    let (cfg, scene) = scene();
    write_model(scene, cfg, &bin.sparse, &bin.images, false);
    let p = bin.sparse.join("points3D.txt");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[4] = lines[4].replacen(' ', " x", 2);
    std::fs::write(&p, lines.join("\n")).unwrap();
    let c = import(&bin, "c", &ImportConfig::default()).unwrap();
    assert_eq!(read_tree(&c), ta);
    let e = import(
        &bin,
        "d",
        &ImportConfig {
            format: ModelFormat::Txt,
            ..ImportConfig::default()
        },
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("points3D.txt:5: expected a number (X)"),
        "{msg}"
    );
    assert!(!bin.root.join("d").exists());
}

#[test]
fn auto_depth_num_follows_the_inverse_depth_rule() {
    let f = fixture(true);
    let cfg = ImportConfig {
        depth_num: DepthNum::Auto,
        ..ImportConfig::default()
    };
    let out = import(&f, "auto", &cfg).unwrap();
    for v in 0..VIEWS {
        let cam = read_cam(&awmvs_io::mvsnet_cam_path(&out, v), CamFormat::Mvsnet).unwrap();
        let DepthLine::Full { min, num, max, .. } = cam.depth else {
            panic!("{:?}", cam.depth)
        };
        // Zero skew: one pixel at depth dmin is dmin / fx.
        let fx = cam.camera.k_rows()[0][0];
        let want = (1.0 / min - 1.0 / max) / (1.0 / min - 1.0 / (min + min / fx));
        assert_eq!(num, want.ceil() as usize, "view {v}");
        assert!(num > 2 && num < 1024, "{num}");
    }
}

fn replace_in(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{from}");
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

#[test]
fn distorted_cameras_are_refused_with_the_undistorter_command() {
    let f = fixture(false);
    let p = f.sparse.join("cameras.txt");
    let text = std::fs::read_to_string(&p).unwrap();
    // View 1's OPENCV camera with a non-zero k1.
    let line = text.lines().find(|l| l.starts_with("5 OPENCV")).unwrap();
    let mut t: Vec<&str> = line.split(' ').collect();
    t[8] = "0.01";
    replace_in(&p, line, &t.join(" "));
    let msg = import(&f, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("cameras.txt"), "{msg}");
    assert!(msg.contains("camera 5 (OPENCV"), "{msg}");
    assert!(msg.contains("not undistorted"), "{msg}");
    assert!(msg.contains("colmap image_undistorter"), "{msg}");
    assert!(!f.root.join("s").exists());
}

#[test]
fn missing_and_mismatched_images_are_named() {
    let f = fixture(true);
    let gone = f.images.join(&f.written.names[3]);
    std::fs::remove_file(&gone).unwrap();
    let msg = import(&f, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains(&gone.display().to_string()), "{msg}");
    assert!(msg.contains("COLMAP image 889"), "{msg}");
    assert!(msg.contains("not found"), "{msg}");
    // An image of another size (e.g. the distorted original).
    let img = awmvs_core::RgbImage::filled(50, 40, [0u8; 3]);
    awmvs_io::write_png_rgb8(&gone, &img).unwrap();
    let msg = import(&f, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("image is 50x40 but its COLMAP camera 11 is 96x72"),
        "{msg}"
    );
    assert!(!f.root.join("s").exists());
}

#[test]
fn truncated_and_garbled_files_are_errors_naming_file_and_place() {
    let f = fixture(true);
    let p = f.sparse.join("points3D.bin");
    let data = std::fs::read(&p).unwrap();
    std::fs::write(&p, &data[..data.len() - 5]).unwrap();
    let msg = import(&f, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("points3D.bin"), "{msg}");
    assert!(
        msg.contains("at byte") && msg.contains("truncated"),
        "{msg}"
    );
    std::fs::write(&p, &data).unwrap();
    // Garbage of every length is an error (never a panic).
    let c = f.sparse.join("images.bin");
    let good = std::fs::read(&c).unwrap();
    for len in [0, 3, 8, 17, 100] {
        let junk: Vec<u8> = (0..len).map(|i| (i * 37 + 11) as u8).collect();
        std::fs::write(&c, junk).unwrap();
        let msg = import(&f, "s", &ImportConfig::default())
            .unwrap_err()
            .to_string();
        assert!(msg.contains("images.bin"), "{msg}");
    }
    std::fs::write(&c, good).unwrap();

    let t = fixture(false);
    // The first image header is line 4; garble its TZ.
    let p = t.sparse.join("images.txt");
    let original = std::fs::read_to_string(&p).unwrap();
    let line4 = std::fs::read_to_string(&p)
        .unwrap()
        .lines()
        .nth(3)
        .unwrap()
        .to_string();
    let mut tok: Vec<&str> = line4.split(' ').collect();
    tok[7] = "1.2.3";
    replace_in(&p, &line4, &tok.join(" "));
    let msg = import(&t, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("images.txt:4: expected a number (TZ), found '1.2.3'"),
        "{msg}"
    );
    // A zero quaternion is not a rotation.
    let mut tok: Vec<&str> = line4.split(' ').collect();
    tok[1..5].copy_from_slice(&["0", "0", "0", "0"]);
    std::fs::write(&p, original.replacen(&line4, &tok.join(" "), 1)).unwrap();
    let msg = import(&t, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains(
            "image 1000 ('sub dir/shot ü 00.png'): qvec [0.0, 0.0, 0.0, 0.0] is not a rotation"
        ),
        "{msg}"
    );
    // A file cut after an image header: the POINTS2D line is missing.
    let keep: Vec<&str> = original.lines().take(6).collect();
    std::fs::write(&p, keep.join("\n")).unwrap();
    let msg = import(&t, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("images.txt:7: expected the POINTS2D line"),
        "{msg}"
    );
}

#[test]
fn missing_model_existing_output_and_overwrite() {
    let f = fixture(false);
    let msg = import_colmap(
        &f.root.join("dense"),
        &f.images,
        &f.root.join("s"),
        &ImportConfig::default(),
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(msg.contains("expected a COLMAP sparse model"), "{msg}");
    assert!(msg.contains("found none of them"), "{msg}");
    std::fs::remove_file(f.sparse.join("images.txt")).unwrap();
    let msg = import(&f, "s", &ImportConfig::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("found cameras.txt, points3D.txt"), "{msg}");

    let f = fixture(false);
    let out = import(&f, "s", &ImportConfig::default()).unwrap();
    let e = import(&f, "s", &ImportConfig::default()).unwrap_err();
    assert!(e.to_string().contains("--overwrite"), "{e}");
    std::fs::write(out.join("stale.txt"), "x").unwrap();
    let cfg = ImportConfig {
        depth_num: DepthNum::Fixed(64),
        ..ImportConfig::default()
    };
    import_colmap(&f.sparse, &f.images, &out, &cfg, true).unwrap();
    assert!(!out.join("stale.txt").exists());
    let cam = read_cam(&awmvs_io::mvsnet_cam_path(&out, 0), CamFormat::Mvsnet).unwrap();
    assert!(matches!(cam.depth, DepthLine::Full { num: 64, .. }));
}
