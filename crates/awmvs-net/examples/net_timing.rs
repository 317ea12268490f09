//! Times one `forward_train` and one `infer_streaming` on the CPU backend.
//!
//! `cargo run --release -p awmvs-net --example net_timing -- [views] [width] [height] [depths]`
//! (default 3 views, 160x128, D = 48).

use awmvs_core::camera::mat3_from_rows;
use awmvs_core::{Camera, DVec3, DepthHypotheses, DepthRange, DepthSampling};
use awmvs_net::burn::tensor::{Device, Distribution, Tensor};
use awmvs_net::{AwmvsNet, HypothesisPlanes, MvsBatch, NetConfig, standardize};
use std::time::Instant;

fn batch(
    v: usize,
    w: usize,
    h: usize,
    d: usize,
    device: &Device,
) -> Result<MvsBatch, Box<dyn std::error::Error>> {
    let f = 0.9 * w as f64;
    let k = mat3_from_rows([
        [f, 0.0, (w as f64 - 1.0) / 2.0],
        [0.0, f, (h as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    let cams = (0..v)
        .map(|i| {
            let a = i as f64 * 0.3;
            Camera::look_at(k, DVec3::new(a.sin(), 0.0, -6.0), DVec3::ZERO, DVec3::Y)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let images = standardize(Tensor::random(
        [1, v, 3, h, w],
        Distribution::Uniform(0.0, 255.0),
        device,
    ));
    let hyp = DepthHypotheses::new(DepthRange::new(4.0, 8.0)?, d, DepthSampling::Uniform, false)?;
    Ok(MvsBatch::new(
        images,
        vec![cams],
        HypothesisPlanes::from_hypotheses(&[hyp], device)?,
    )?)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let get = |i: usize, default: usize| args.get(i).copied().unwrap_or(default);
    let (v, w, h, d) = (get(0, 3), get(1, 160), get(2, 128), get(3, 48));
    let device = Device::flex();
    device.seed(0);
    let net = AwmvsNet::new(NetConfig::default(), &device)?;
    let b = batch(v, w, h, d, &device)?;
    println!("{v} views, {w}x{h}, D = {d}, flex CPU");
    // Warm-up (allocations, thread pool).
    let _ = net
        .infer_streaming(&batch(v, w, h, 4, &device)?)?
        .depth
        .into_data();

    for _ in 0..2 {
        let t = Instant::now();
        let out = net.forward_train(&b)?;
        let _ = out.depth.into_data();
        println!(
            "forward_train (no tape):     {:8.1} ms",
            t.elapsed().as_secs_f64() * 1e3
        );

        let t = Instant::now();
        let out = net.infer_streaming(&b)?;
        let _ = out.depth.into_data();
        println!(
            "infer_streaming:             {:8.1} ms",
            t.elapsed().as_secs_f64() * 1e3
        );
    }

    let ad = Device::flex().autodiff();
    let net_ad = AwmvsNet::new(NetConfig::default(), &ad)?;
    let b_ad = batch(v, w, h, d, &ad)?;
    let t = Instant::now();
    let out = net_ad.forward_train(&b_ad)?;
    let loss = out.prob.clone().log().mean().neg() + out.offset_units.mean();
    let fwd = t.elapsed().as_secs_f64() * 1e3;
    let _grads = loss.backward();
    println!(
        "forward_train + backward:    {:8.1} ms (forward {fwd:.1} ms)",
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}
