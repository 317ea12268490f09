//! Input validation and the config format.

mod common;

use awmvs_net::burn::tensor::{Device, Tensor};
use awmvs_net::{AwmvsNet, CostMode, MvsBatch, NetConfig, NetError, OffsetRange};
use common::{random_batch, rig};

#[test]
fn sizes_that_are_not_multiples_of_4_are_refused_with_advice() {
    let device = Device::flex();
    let good = random_batch(1, 2, 8, 12, 3, &device);
    let images = Tensor::zeros([1, 2, 3, 10, 12], &device);
    let err = MvsBatch::new(images, good.cameras.clone(), good.hypotheses.clone()).unwrap_err();
    assert!(matches!(
        err,
        NetError::SizeNotMultipleOf4 {
            height: 10,
            width: 12
        }
    ));
    let msg = err.to_string();
    assert!(
        msg.contains("resize") && msg.contains("crop") && msg.contains("K"),
        "{msg}"
    );

    // The forward passes check a batch built by hand too.
    let net = AwmvsNet::new(NetConfig::default(), &device).unwrap();
    let mut bad = good.clone();
    bad.images = Tensor::zeros([1, 2, 3, 8, 14], &device);
    assert!(matches!(
        net.infer_streaming(&bad),
        Err(NetError::SizeNotMultipleOf4 { .. })
    ));
    assert!(matches!(
        net.forward_train(&bad),
        Err(NetError::SizeNotMultipleOf4 { .. })
    ));
}

#[test]
fn inconsistent_batches_are_refused() {
    let device = Device::flex();
    let good = random_batch(1, 3, 8, 8, 3, &device);
    // Too few cameras for the views.
    let err = MvsBatch::new(
        good.images.clone(),
        vec![rig(2, 8, 8, 0.0)],
        good.hypotheses.clone(),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            NetError::Shape {
                what: "cameras",
                ..
            }
        ),
        "{err}"
    );
    // One view only.
    let one = good.images.clone().narrow(1, 0, 1);
    assert!(MvsBatch::new(one, vec![rig(1, 8, 8, 0.0)], good.hypotheses.clone()).is_err());
    // Hypotheses for another batch size.
    let two = random_batch(2, 3, 8, 8, 3, &device);
    assert!(MvsBatch::new(good.images.clone(), good.cameras.clone(), two.hypotheses).is_err());
}

#[test]
fn config_defaults_are_the_paper_and_unknown_fields_are_refused() {
    let c = NetConfig::default();
    assert_eq!(c.cost, CostMode::Gated);
    assert_eq!(c.offset_range, OffsetRange::SymmetricHalf);
    assert!(c.use_offset);
    assert_eq!((c.num_hypotheses_train, c.num_hypotheses_test), (192, 512));
    let parsed: NetConfig =
        serde_json::from_str(r#"{"cost": "variance", "offset_range": "zero_to_one"}"#).unwrap();
    assert_eq!(parsed.cost, CostMode::Variance);
    assert_eq!(parsed.offset_range, OffsetRange::ZeroToOne);
    assert!(parsed.use_offset);
    assert!(serde_json::from_str::<NetConfig>(r#"{"costs": "gated"}"#).is_err());
    let json = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<NetConfig>(&json).unwrap(), c);
    let bad = NetConfig {
        num_hypotheses_test: 1,
        ..NetConfig::default()
    };
    assert!(AwmvsNet::new(bad, &Device::flex()).is_err());
}
