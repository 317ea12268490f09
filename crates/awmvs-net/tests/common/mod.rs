//! Shared test fixtures: a small random multi-view batch with a plausible camera rig.
#![allow(dead_code)]

use awmvs_core::camera::mat3_from_rows;
use awmvs_core::{Camera, DVec3, DepthHypotheses, DepthRange, DepthSampling};
use awmvs_net::burn::tensor::{Device, Distribution, Tensor};
use awmvs_net::{HypothesisPlanes, MvsBatch, standardize};

/// `v` cameras around the origin looking at it, for `w`x`h` images.
pub fn rig(v: usize, h: usize, w: usize, jitter: f64) -> Vec<Camera> {
    let f = 0.9 * w as f64;
    let k = mat3_from_rows([
        [f, 0.0, (w as f64 - 1.0) / 2.0],
        [0.0, f, (h as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    (0..v)
        .map(|i| {
            let a = i as f64 * 0.35 + jitter;
            let center = DVec3::new(a.sin() * 1.2, 0.3 * (i as f64 * 0.7).cos() - 0.3, -6.0);
            Camera::look_at(k, center, DVec3::new(0.0, 0.0, 0.5 * jitter), DVec3::Y).unwrap()
        })
        .collect()
}

/// A random standardised batch with `d` hypotheses per item (item 1 inverse and reversed).
pub fn random_batch(b: usize, v: usize, h: usize, w: usize, d: usize, device: &Device) -> MvsBatch {
    let images = standardize(Tensor::random(
        [b, v, 3, h, w],
        Distribution::Uniform(0.0, 255.0),
        device,
    ));
    let cameras = (0..b).map(|i| rig(v, h, w, 0.1 * i as f64)).collect();
    let range = DepthRange::new(4.5, 8.0).unwrap();
    let sets: Vec<DepthHypotheses> = (0..b)
        .map(|i| {
            let (sampling, reversed) = if i % 2 == 1 {
                (DepthSampling::InverseDepth, true)
            } else {
                (DepthSampling::Uniform, false)
            };
            DepthHypotheses::new(range, d, sampling, reversed).unwrap()
        })
        .collect();
    let hypotheses = HypothesisPlanes::from_hypotheses(&sets, device).unwrap();
    MvsBatch::new(images, cameras, hypotheses).unwrap()
}

pub fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
