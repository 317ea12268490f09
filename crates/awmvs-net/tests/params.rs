//! Parameter counts of docs/network.md, checked three ways: the stated numbers, the sum over the
//! layer list written out here, and the modules' actual counts.

use awmvs_net::burn::module::Module;
use awmvs_net::burn::tensor::Device;
use awmvs_net::{AwmvsNet, NetConfig};

const BACKBONE: usize = 198_706;
const OFFSET_HEAD: usize = 1_953;

fn conv(k: usize, c_in: usize, c_out: usize) -> usize {
    k * k * c_in * c_out + c_out
}
fn conv3d(c_in: usize, c_out: usize) -> usize {
    27 * c_in * c_out + c_out
}
fn gn(c: usize) -> usize {
    2 * c
}
fn convgnrelu(k: usize, c_in: usize, c_out: usize) -> usize {
    conv(k, c_in, c_out) + gn(c_out)
}

fn drenet_from_layer_list() -> usize {
    convgnrelu(3, 3, 16)            // conv0_0
        + convgnrelu(3, 16, 32)     // conv0_1
        + 6 * convgnrelu(3, 32, 32) // conv0_2, conv0_3, conv1_1, conv1_2, conv2_1, conv2_2
        + conv(3, 96, 32) // conv
}

fn gatenet_from_layer_list() -> usize {
    convgnrelu(3, 32, 4) + convgnrelu(1, 4, 4) + conv(1, 4, 4) + gn(4) + conv(1, 4, 1)
}

fn hu_lstm_from_layer_list() -> usize {
    // ConvLSTM cell in→h: Conv2d(in + h → 4h, 3x3).
    let cell = |i: usize, h: usize| conv(3, i + h, 4 * h);
    cell(32, 16) + cell(16, 16) + cell(16, 16) + cell(32, 16) + cell(32, 8)
        + 2 * (conv(3, 16, 16) + gn(16)) // deconv_0, deconv_1 (ConvTranspose2d has the same count)
        + conv(3, 8, 1) // conv_0
}

#[test]
fn parameter_counts_match_the_spec_the_layer_list_and_the_modules() {
    let device = Device::flex();
    let net = AwmvsNet::new(NetConfig::default(), &device).unwrap();

    // The layer list adds up to the stated totals.
    let backbone_list =
        drenet_from_layer_list() + gatenet_from_layer_list() + hu_lstm_from_layer_list();
    assert_eq!(backbone_list, BACKBONE);
    assert_eq!(conv3d(8, 8) + conv3d(8, 1), OFFSET_HEAD);

    // The modules have exactly those counts, block by block.
    assert_eq!(net.feature.num_params(), drenet_from_layer_list());
    assert_eq!(net.gatenet.num_params(), gatenet_from_layer_list());
    assert_eq!(
        net.cost_regularization.num_params(),
        hu_lstm_from_layer_list()
    );
    assert_eq!(net.backbone_params(), BACKBONE);
    assert_eq!(net.offset_head.num_params(), OFFSET_HEAD);
    assert_eq!(net.num_params(), BACKBONE + OFFSET_HEAD);
    assert_eq!(net.num_params(), 200_659);
}
