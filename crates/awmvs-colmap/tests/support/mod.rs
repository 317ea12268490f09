//! A COLMAP model writer for tests, independent of the reader under test: it writes a synthetic
//! scene's GT cameras and surface samples as COLMAP would (PINHOLE with the +½ px principal
//! point, world-to-camera quaternions, points with tracks), in `.txt` or `.bin`.
//!
//! Shared by `awmvs-colmap`'s tests and the CLI tests (`#[path]`-included there).
#![allow(dead_code)]

use awmvs_core::{Camera, DVec3};
use awmvs_synth::{SynthConfig, SynthScene};
use std::fmt::Write as _;
use std::path::Path;

/// A small, quick scene: views with per-view intrinsics (principal point and aspect jitter).
pub fn small_config(views: usize, width: usize, height: usize) -> SynthConfig {
    let mut cfg = SynthConfig {
        seed: 11,
        num_views: views,
        width,
        height,
        ..SynthConfig::default()
    };
    cfg.render.samples_per_pixel = 1;
    cfg
}

/// What the model holds, for the assertions.
pub struct Written {
    /// Per synthetic view: its COLMAP image id and name.
    pub colmap_ids: Vec<u32>,
    pub names: Vec<String>,
    /// The 3-D points (index = dense id) and, per view, the sorted point indices it observes.
    pub points: Vec<DVec3>,
    pub visible: Vec<Vec<u32>>,
}

/// Image id of view `v`: descending and with gaps, so id order ≠ name order.
pub fn colmap_id(v: usize) -> u32 {
    1000 - 37 * v as u32
}

/// Point id of dense point `i`: with gaps.
fn point_id(i: usize) -> u64 {
    5 + 3 * i as u64
}

/// Name of view `v`: a subfolder, spaces and non-ASCII; sorted names follow `v`.
pub fn image_name(v: usize) -> String {
    format!("sub dir/shot ü {v:02}.png")
}

/// Name of an extra registered image without points (and without an image file).
pub const LONELY_NAME: &str = "zz lonely.png";

/// `(qw, qx, qy, qz)` of a rotation matrix (Shepperd's method), sign flipped for odd `v`
/// (q and −q are the same rotation) so that the reader cannot rely on qw ≥ 0.
fn quaternion(cam: &Camera, v: usize) -> [f64; 4] {
    let m = cam.rotation().transpose().to_cols_array_2d(); // rows
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            s / 4.0,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            s / 4.0,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            s / 4.0,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            s / 4.0,
        ]
    };
    if v % 2 == 1 { q.map(|x| -x) } else { q }
}

/// COLMAP camera of view `v`: (camera id, model name, model id, params in COLMAP's convention).
/// View 1 uses OPENCV with all-zero distortion (accepted as a pinhole), the others PINHOLE.
fn camera(cam: &Camera, v: usize) -> (u32, &'static str, i32, Vec<f64>) {
    let k = cam.k_rows();
    let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2] + 0.5, k[1][2] + 0.5);
    let id = 3 * v as u32 + 2;
    if v == 1 {
        (id, "OPENCV", 4, vec![fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0])
    } else {
        (id, "PINHOLE", 1, vec![fx, fy, cx, cy])
    }
}

/// (image id, qvec, tvec, camera id, name, keypoints (x, y, point id or -1)).
type ImageRecord = (u32, [f64; 4], [f64; 3], u32, String, Vec<(f64, f64, i64)>);

/// Writes the model of `scene` into `sparse` (`.txt` or `.bin`) and its images as PNG into
/// `images` under [`image_name`]. Surface samples are `awmvs_synth::gt::visible_samples` with
/// the config's pair stride and tolerance, i.e. exactly the points the generator's own pair.txt
/// was scored on.
pub fn write_model(
    scene: &SynthScene,
    cfg: &SynthConfig,
    sparse: &Path,
    images: &Path,
    binary: bool,
) -> Written {
    let (points, visible) = awmvs_synth::gt::visible_samples(
        &scene.cameras,
        &scene.depths,
        cfg.pair_point_stride,
        cfg.visibility_tolerance,
    );
    let n = scene.cameras.len();
    std::fs::create_dir_all(sparse).unwrap();
    for v in 0..n {
        let p = images.join(image_name(v));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        awmvs_io::write_png_rgb8(&p, &scene.images[v]).unwrap();
    }
    // Tracks: (image id, keypoint index). Keypoint 0 of every image is unobserved (-1).
    let mut tracks: Vec<Vec<(u32, u32)>> = vec![Vec::new(); points.len()];
    let mut keypoints: Vec<Vec<(f64, f64, i64)>> = Vec::new();
    for (v, seen) in visible.iter().enumerate() {
        let mut kp = vec![(1.5, 2.5, -1i64)];
        for &i in seen {
            let (px, _) = scene.cameras[v].project(points[i as usize]).unwrap();
            tracks[i as usize].push((colmap_id(v), kp.len() as u32));
            kp.push((px.x + 0.5, px.y + 0.5, point_id(i as usize) as i64));
        }
        keypoints.push(kp);
    }
    // An unused distorted camera must not matter; the lonely image reuses view 0's camera.
    let unused = (999u32, "SIMPLE_RADIAL", 2i32, vec![100.0, 40.0, 30.0, 0.1]);
    let mut cams: Vec<_> = (0..n).map(|v| camera(&scene.cameras[v], v)).collect();
    cams.push(unused);
    let lonely_id = 7u32;
    let mut imgs: Vec<ImageRecord> = (0..n)
        .map(|v| {
            let c = &scene.cameras[v];
            (
                colmap_id(v),
                quaternion(c, v),
                c.translation().to_array(),
                cams[v].0,
                image_name(v),
                keypoints[v].clone(),
            )
        })
        .collect();
    imgs.push((
        lonely_id,
        quaternion(&scene.cameras[0], 0),
        scene.cameras[0].translation().to_array(),
        cams[0].0,
        LONELY_NAME.to_string(),
        Vec::new(),
    ));
    let (w, h) = (cfg.width as u64, cfg.height as u64);

    if binary {
        let mut d = (cams.len() as u64).to_le_bytes().to_vec();
        for (id, _, model, params) in &cams {
            d.extend(id.to_le_bytes());
            d.extend(model.to_le_bytes());
            d.extend(w.to_le_bytes());
            d.extend(h.to_le_bytes());
            params.iter().for_each(|p| d.extend(p.to_le_bytes()));
        }
        std::fs::write(sparse.join("cameras.bin"), d).unwrap();
        let mut d = (imgs.len() as u64).to_le_bytes().to_vec();
        for (id, q, t, cam, name, kp) in &imgs {
            d.extend(id.to_le_bytes());
            q.iter().chain(t).for_each(|x| d.extend(x.to_le_bytes()));
            d.extend(cam.to_le_bytes());
            d.extend(name.as_bytes());
            d.push(0);
            d.extend((kp.len() as u64).to_le_bytes());
            for (x, y, p) in kp {
                d.extend(x.to_le_bytes());
                d.extend(y.to_le_bytes());
                d.extend(p.to_le_bytes());
            }
        }
        std::fs::write(sparse.join("images.bin"), d).unwrap();
        let mut d = (points.len() as u64).to_le_bytes().to_vec();
        for (i, p) in points.iter().enumerate() {
            d.extend(point_id(i).to_le_bytes());
            p.to_array().iter().for_each(|x| d.extend(x.to_le_bytes()));
            d.extend([128u8, 64, 32]);
            d.extend(0.5f64.to_le_bytes());
            d.extend((tracks[i].len() as u64).to_le_bytes());
            for (im, k) in &tracks[i] {
                d.extend(im.to_le_bytes());
                d.extend(k.to_le_bytes());
            }
        }
        std::fs::write(sparse.join("points3D.bin"), d).unwrap();
    } else {
        let mut s = String::from(
            "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
        );
        writeln!(s, "# Number of cameras: {}", cams.len()).unwrap();
        for (id, name, _, params) in &cams {
            write!(s, "{id} {name} {w} {h}").unwrap();
            params.iter().for_each(|p| write!(s, " {p}").unwrap());
            s.push('\n');
        }
        std::fs::write(sparse.join("cameras.txt"), s).unwrap();
        let mut s = String::from(
            "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
        );
        for (id, q, t, cam, name, kp) in &imgs {
            writeln!(
                s,
                "{id} {} {} {} {} {} {} {} {cam} {name}",
                q[0], q[1], q[2], q[3], t[0], t[1], t[2]
            )
            .unwrap();
            let line: Vec<String> = kp.iter().map(|(x, y, p)| format!("{x} {y} {p}")).collect();
            s.push_str(&line.join(" "));
            s.push('\n');
        }
        std::fs::write(sparse.join("images.txt"), s).unwrap();
        let mut s = String::from(
            "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
        );
        for (i, p) in points.iter().enumerate() {
            write!(s, "{} {} {} {} 128 64 32 0.5", point_id(i), p.x, p.y, p.z).unwrap();
            for (im, k) in &tracks[i] {
                write!(s, " {im} {k}").unwrap();
            }
            s.push('\n');
        }
        std::fs::write(sparse.join("points3D.txt"), s).unwrap();
    }
    Written {
        colmap_ids: (0..n).map(colmap_id).collect(),
        names: (0..n).map(image_name).collect(),
        points,
        visible,
    }
}
