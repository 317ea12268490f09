//! Training and streaming inference are two forward modes of one set of weights: same depth,
//! confidence and expectation.

mod common;

use awmvs_net::burn::tensor::Device;
use awmvs_net::{AwmvsNet, CostMode, NetConfig, OffsetRange};
use common::{host, max_abs_diff, random_batch};

fn check(config: NetConfig, b: usize, v: usize, h: usize, w: usize, d: usize, seed: u64) {
    let device = Device::flex();
    device.seed(seed);
    let net = AwmvsNet::new(config.clone(), &device).unwrap();
    let batch = random_batch(b, v, h, w, d, &device);
    let train = net.forward_train(&batch).unwrap();
    let infer = net.infer_streaming(&batch).unwrap();
    assert_eq!(train.logits.dims(), [b, d, h, w]);
    assert_eq!(train.prob.dims(), [b, d, h, w]);
    assert_eq!(train.offset_units.dims(), [b, d, h, w]);
    assert_eq!(infer.depth.dims(), [b, h, w]);
    for (name, t, s) in [
        ("depth", train.depth.clone(), infer.depth.clone()),
        (
            "confidence",
            train.confidence.clone(),
            infer.confidence.clone(),
        ),
        (
            "expectation",
            train.expectation.clone(),
            infer.expectation.clone(),
        ),
    ] {
        let diff = max_abs_diff(&host(t), &host(s));
        assert!(diff <= 1e-4, "{config:?} D={d}: {name} differs by {diff}");
    }
    // The probabilities sum to one and the offsets stay in their bounds.
    let (lo, hi) = config.offset_range.bounds();
    for u in host(train.offset_units) {
        assert!(u as f64 >= lo - 1e-6 && u as f64 <= hi + 1e-6);
    }
    let prob = host(train.prob);
    for p in 0..b * h * w {
        let (bi, rest) = (p / (h * w), p % (h * w));
        let s: f32 = (0..d).map(|k| prob[(bi * d + k) * h * w + rest]).sum();
        assert!((s - 1.0).abs() < 1e-4);
    }
}

#[test]
fn streaming_equals_training_with_the_default_config() {
    check(NetConfig::default(), 2, 3, 16, 20, 7, 1);
}

#[test]
fn streaming_equals_training_for_every_option_and_short_sweeps() {
    let variance = NetConfig {
        cost: CostMode::Variance,
        offset_range: OffsetRange::ZeroToOne,
        ..NetConfig::default()
    };
    check(variance, 1, 2, 8, 12, 5, 2);
    let no_offset = NetConfig {
        use_offset: false,
        ..NetConfig::default()
    };
    check(no_offset, 1, 3, 8, 12, 4, 3);
    // D = 2 and 3: the offset ring flushes slices that never had two successors.
    check(NetConfig::default(), 1, 3, 8, 8, 2, 4);
    check(NetConfig::default(), 2, 2, 8, 8, 3, 5);
}
