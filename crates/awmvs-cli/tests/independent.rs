//! Our readers and `awmvs info` against a scene written by an independent tool
//! (`tests/independent/write_mvsnet_scene.py`, standard library only, no shared code).
//!
//! The scene is the plane `n·X = 5` with `n = (0.1, -0.05, 1)`, textured by a smooth function of
//! world (x, y), seen by three cameras. If any convention differed (PFM row order, R/t direction,
//! pixel centres, image orientation) the checks below would fail.

use awmvs_core::{DVec2, DVec3, DepthMap};
use awmvs_io::{cam, image, pfm};
use std::path::PathBuf;
use std::process::Command;

fn scene() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/independent_scene")
}

const PLANE_N: [f64; 3] = [0.1, -0.05, 1.0];
const PLANE_D: f64 = 5.0;

fn texture(x: f64, y: f64) -> [f64; 3] {
    [
        255.0 * (0.5 + 0.5 * (3.0 * x + 1.0).sin()),
        255.0 * (0.5 + 0.5 * (2.5 * y - 0.5).sin()),
        255.0 * (0.5 + 0.5 * (2.0 * (x + y)).sin()),
    ]
}

#[test]
fn gt_depth_back_projects_onto_the_plane_in_every_view() {
    let n = DVec3::from_array(PLANE_N);
    for id in 0..3 {
        let c = cam::read_cam(
            &scene().join(format!("cams/{id:08}_cam.txt")),
            cam::CamFormat::Mvsnet,
        )
        .unwrap();
        let depth = pfm::read_depth_pfm(&scene().join(format!("depths/{id:08}.pfm"))).unwrap();
        let img = image::read_rgb8(&scene().join(format!("images/{id:08}.png"))).unwrap();
        assert_eq!(depth.dims(), (40, 32));
        assert_eq!(img.dims(), (40, 32));
        let mut worst_plane = 0.0f64;
        let mut worst_colour = 0.0f64;
        for r in 0..32 {
            for col in 0..40 {
                let d = f64::from(*depth.at(col, r));
                assert!(DepthMap::is_valid_depth(d as f32));
                let x = c.camera.back_project(DVec2::new(col as f64, r as f64), d);
                // f32 depth: relative precision ~6e-8 of 5 units.
                worst_plane = worst_plane.max((n.dot(x) - PLANE_D).abs());
                let want = texture(x.x, x.y);
                let got = img.at(col, r);
                for k in 0..3 {
                    worst_colour = worst_colour.max((want[k] - f64::from(got[k])).abs());
                }
            }
        }
        assert!(
            worst_plane < 1e-5,
            "view {id}: off the plane by {worst_plane}"
        );
        // Rounding to 8 bits: at most half a level.
        assert!(
            worst_colour <= 0.5 + 1e-9,
            "view {id}: colour off by {worst_colour}"
        );
        // The depth range written by the tool contains every GT depth.
        let range = c.depth.range(192).unwrap();
        assert!(depth.data().iter().all(|&d| range.contains(f64::from(d))));
    }
}

#[test]
fn awmvs_info_accepts_the_independent_scene() {
    let out = Command::new(env!("CARGO_BIN_EXE_awmvs"))
        .args(["info"])
        .arg(scene())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(stdout.contains("3 views"), "{stdout}");
    assert!(stdout.contains("40x32"), "{stdout}");
}
