//! Warping: burn's grid_sample corner convention, analytic shifts, general pairs, behind-camera.

use awmvs_core::camera::mat3_from_rows;
use awmvs_core::{Camera, DMat3, DVec2, DVec3};
use awmvs_net::burn::tensor::{Device, Tensor, TensorData};
use awmvs_net::warp::{
    ProjectionRays, WarpGeometry, sample_bilinear_zeros, sampling_grid_px, warp_features,
};

const C: usize = 2;
const H: usize = 8;
const W: usize = 12;

fn k() -> DMat3 {
    mat3_from_rows([[100.0, 0.0, 5.5], [0.0, 100.0, 3.5], [0.0, 0.0, 1.0]])
}

fn reference() -> Camera {
    Camera::new(k(), DMat3::IDENTITY, DVec3::ZERO).unwrap()
}

fn translated(t: DVec3) -> Camera {
    Camera::new(k(), DMat3::IDENTITY, t).unwrap()
}

/// A known image: distinct, smooth-ish values per channel and pixel.
fn image_value(c: usize, x: usize, y: usize) -> f64 {
    (0.7 * x as f64 + 1.3 * c as f64).sin() + 0.05 * (y * y) as f64 + 0.01 * (x * y) as f64
}

fn image(device: &Device) -> Tensor<4> {
    let mut v = Vec::new();
    for c in 0..C {
        for y in 0..H {
            for x in 0..W {
                v.push(image_value(c, x, y) as f32);
            }
        }
    }
    Tensor::from_data(TensorData::new(v, [1, C, H, W]), device)
}

/// Bilinear sample of the known image at pixel coordinates, zeros outside (the definition).
fn bilinear(c: usize, px: f64, py: f64) -> f64 {
    let (x0, y0) = (px.floor(), py.floor());
    let (fx, fy) = (px - x0, py - y0);
    let tap = |x: f64, y: f64| {
        if x < 0.0 || y < 0.0 || x > (W - 1) as f64 || y > (H - 1) as f64 {
            0.0
        } else {
            image_value(c, x as usize, y as usize)
        }
    };
    tap(x0, y0) * (1.0 - fx) * (1.0 - fy)
        + tap(x0 + 1.0, y0) * fx * (1.0 - fy)
        + tap(x0, y0 + 1.0) * (1.0 - fx) * fy
        + tap(x0 + 1.0, y0 + 1.0) * fx * fy
}

fn host(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn warp_one(src: &Camera, depth: f64, device: &Device) -> Vec<f32> {
    let depths = Tensor::<1>::from_data(TensorData::new(vec![depth as f32], [1]), device);
    host(
        warp_features(
            image(device),
            &[reference()],
            std::slice::from_ref(src),
            depths,
        )
        .unwrap(),
    )
}

fn assert_close(got: &[f32], want: impl Fn(usize, usize, usize) -> f64, tol: f64) {
    for c in 0..C {
        for y in 0..H {
            for x in 0..W {
                let g = got[(c * H + y) * W + x] as f64;
                let w = want(c, x, y);
                assert!((g - w).abs() <= tol, "c {c} x {x} y {y}: got {g}, want {w}");
            }
        }
    }
}

#[test]
fn grid_sample_with_align_corners_true_puts_minus_one_and_one_on_the_outer_pixel_centres() {
    let device = Device::flex();
    // x_n = -1 → column 0, +1 → column W-1, the middle of two columns → their mean.
    let xn = |x: f64| (2.0 * x / (W - 1) as f64 - 1.0) as f32;
    let yn = |y: f64| (2.0 * y / (H - 1) as f64 - 1.0) as f32;
    let points = [
        (0.0, 0.0),
        ((W - 1) as f64, (H - 1) as f64),
        (3.5, 2.0),
        (-0.5, 1.0),
        (11.25, 6.75),
    ];
    let mut g = Vec::new();
    for (x, y) in points {
        g.extend([xn(x), yn(y)]);
    }
    let grid = Tensor::<4>::from_data(TensorData::new(g, [1, 1, points.len(), 2]), &device);
    let out = host(sample_bilinear_zeros(image(&device), grid));
    for c in 0..C {
        for (i, (x, y)) in points.iter().enumerate() {
            let got = out[c * points.len() + i] as f64;
            let want = bilinear(c, *x, *y);
            assert!(
                (got - want).abs() < 1e-5,
                "c {c} ({x}, {y}): {got} vs {want}"
            );
        }
    }
}

#[test]
fn pure_translation_gives_the_exact_integer_and_half_pixel_shifts() {
    let device = Device::flex();
    let depth = 10.0;
    // u_s = u + fx·tx/d: tx = 0.1 → one pixel right.
    let got = warp_one(&translated(DVec3::new(0.1, 0.0, 0.0)), depth, &device);
    assert_close(
        &got,
        |c, x, y| {
            if x + 1 < W {
                image_value(c, x + 1, y)
            } else {
                0.0
            }
        },
        1e-5,
    );
    // Half a pixel right and half a pixel up: the mean of four pixels, zeros outside.
    let got = warp_one(&translated(DVec3::new(0.05, -0.05, 0.0)), depth, &device);
    assert_close(
        &got,
        |c, x, y| {
            let tap = |xx: isize, yy: isize| {
                if xx < 0 || yy < 0 || xx >= W as isize || yy >= H as isize {
                    0.0
                } else {
                    image_value(c, xx as usize, yy as usize)
                }
            };
            let (x, y) = (x as isize, y as isize);
            0.25 * (tap(x, y) + tap(x + 1, y) + tap(x, y - 1) + tap(x + 1, y - 1))
        },
        1e-5,
    );
    // The same shift from a nearer plane is twice as large: two pixels.
    let got = warp_one(&translated(DVec3::new(0.1, 0.0, 0.0)), 5.0, &device);
    assert_close(
        &got,
        |c, x, y| {
            if x + 2 < W {
                image_value(c, x + 2, y)
            } else {
                0.0
            }
        },
        1e-5,
    );
}

fn general_pair() -> (Camera, Camera) {
    let k = mat3_from_rows([[40.0, 0.0, 6.0], [0.0, 42.0, 3.2], [0.0, 0.0, 1.0]]);
    let a = Camera::look_at(k, DVec3::new(0.0, 0.0, -6.0), DVec3::ZERO, DVec3::Y).unwrap();
    let b = Camera::look_at(
        k,
        DVec3::new(0.6, -0.2, -5.8),
        DVec3::new(0.05, 0.0, 0.0),
        DVec3::Y,
    )
    .unwrap();
    (a, b)
}

#[test]
fn sampling_grid_matches_back_projection_and_the_tensor_warp_matches_it() {
    let device = Device::flex();
    let (a, b) = general_pair();
    let depth = 5.5;
    let grid = sampling_grid_px(&a, &b, depth, H, W);
    for (i, p) in grid.iter().enumerate() {
        let (u, v) = ((i % W) as f64, (i / W) as f64);
        let x = a.back_project(DVec2::new(u, v), depth);
        let (want, _) = b.project(x).unwrap();
        let p = p.unwrap();
        assert!((DVec2::new(p[0], p[1]) - want).length() < 1e-9);
    }
    // Part of the grid must fall outside so that the zero padding is exercised.
    assert!(
        grid.iter()
            .flatten()
            .any(|p| p[0] < 0.0 || p[0] > (W - 1) as f64)
    );
    let depths = Tensor::<1>::from_data(TensorData::new(vec![depth as f32], [1]), &device);
    let got = host(warp_features(image(&device), &[a], &[b], depths).unwrap());
    assert_close(
        &got,
        |c, x, y| {
            let p = grid[y * W + x].unwrap();
            bilinear(c, p[0], p[1])
        },
        1e-4,
    );
}

#[test]
fn points_behind_the_source_camera_sample_zero() {
    let device = Device::flex();
    // z_s = d + t_z = 10 − 20 < 0: the mirrored projection lands inside the image, yet must read 0.
    let src = translated(DVec3::new(0.0, 0.0, -20.0));
    let rays = ProjectionRays::new(&reference(), &src, H, W);
    assert!(rays.project(0, 10.0).is_none());
    assert!(rays.project(0, 30.0).is_some());
    let got = warp_one(&src, 10.0, &device);
    assert!(got.iter().all(|v| *v == 0.0));
}

#[test]
fn geometry_batches_pairs_with_their_own_depths() {
    let device = Device::flex();
    let r = reference();
    let s1 = translated(DVec3::new(0.1, 0.0, 0.0));
    let s2 = translated(DVec3::new(-0.1, 0.0, 0.0));
    let geometry = WarpGeometry::new(&[(&r, &s1), (&r, &s2)], H, W, &device).unwrap();
    let src = Tensor::cat(vec![image(&device), image(&device)], 0);
    // Pair 0 at depth 10 (1 px right), pair 1 at depth 5 (2 px left).
    let depths = Tensor::<1>::from_data(TensorData::new(vec![10.0f32, 5.0], [2]), &device);
    let out = host(geometry.warp(src, depths));
    let (first, second) = out.split_at(C * H * W);
    assert_close(
        first,
        |c, x, y| {
            if x + 1 < W {
                image_value(c, x + 1, y)
            } else {
                0.0
            }
        },
        1e-5,
    );
    assert_close(
        second,
        |c, x, y| {
            if x >= 2 {
                image_value(c, x - 2, y)
            } else {
                0.0
            }
        },
        1e-5,
    );
}
