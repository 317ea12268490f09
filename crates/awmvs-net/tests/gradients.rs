//! The training pass is differentiable end to end: every block receives a gradient.

mod common;

use awmvs_net::burn::tensor::{Device, Tensor};
use awmvs_net::{AwmvsNet, NetConfig};
use common::{host, random_batch};

fn nonzero(t: Option<Tensor<4>>) -> bool {
    t.is_some_and(|g| host(g).iter().any(|v| *v != 0.0 && v.is_finite()))
}

/// One test only: the seeded RNG is global, so parallel tests in this binary would interleave.
#[test]
fn every_block_gets_a_gradient_and_checkpointing_gives_the_same() {
    let plain = check_gradients(Device::flex().autodiff());
    let again = check_gradients(Device::flex().autodiff());
    let checkpointed = check_gradients(Device::flex().autodiff().gradient_checkpointing());
    let scale = plain.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    let rerun = common::max_abs_diff(&plain, &again);
    let diff = common::max_abs_diff(&plain, &checkpointed);
    assert!(
        diff <= 1e-5 * scale,
        "gradients differ by {diff} (max |grad| {scale}, rerun diff {rerun})"
    );
}

/// Runs a loss through every output and returns the gradient of the first DRENet conv.
fn check_gradients(device: Device) -> Vec<f32> {
    device.seed(11);
    let net = AwmvsNet::new(NetConfig::default(), &device).unwrap();
    let batch = random_batch(1, 3, 8, 12, 4, &device);
    let out = net.forward_train(&batch).unwrap();
    let target = Tensor::<4>::ones_like(&out.prob).div_scalar(4.0);
    let loss = (out.prob.clone().log() * target).sum().neg()
        + out.offset_units.clone().powi_scalar(2).sum();
    let grads = loss.backward();
    assert!(
        nonzero(net.feature.conv0_0.conv.weight.grad(&grads)),
        "DRENet"
    );
    assert!(nonzero(net.gatenet.conv0.conv.weight.grad(&grads)), "gate");
    assert!(
        nonzero(
            net.cost_regularization.cell_list[0]
                .conv
                .weight
                .grad(&grads)
        ),
        "cell 0"
    );
    assert!(
        nonzero(
            net.cost_regularization.cell_list[2]
                .conv
                .weight
                .grad(&grads)
        ),
        "cell 2"
    );
    assert!(
        nonzero(net.cost_regularization.deconv_1.conv.weight.grad(&grads)),
        "deconv 1"
    );
    assert!(
        net.offset_head
            .conv1
            .weight
            .grad(&grads)
            .is_some_and(|g| host(g).iter().any(|v| *v != 0.0)),
        "offset head"
    );
    host(net.feature.conv0_0.conv.weight.grad(&grads).unwrap())
}
