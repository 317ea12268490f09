//! Hypothesis tensors from awmvs-core's DepthHypotheses: uniform, inverse, reversed.

use awmvs_core::{DepthHypotheses, DepthRange, DepthSampling};
use awmvs_net::HypothesisPlanes;
use awmvs_net::burn::tensor::{Device, Tensor};

fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn planes_and_spacing_follow_the_core_hypotheses_in_every_order() {
    let device = Device::flex();
    let range = DepthRange::new(2.0, 50.0).unwrap();
    let mut sets = Vec::new();
    for sampling in [DepthSampling::Uniform, DepthSampling::InverseDepth] {
        for reversed in [false, true] {
            sets.push(DepthHypotheses::new(range, 7, sampling, reversed).unwrap());
        }
    }
    let planes = HypothesisPlanes::from_hypotheses(&sets, &device).unwrap();
    assert_eq!(planes.dims(), (4, 7));
    let depths = host(planes.depths.clone());
    let spacing = host(planes.spacing.clone());
    for (b, set) in sets.iter().enumerate() {
        for d in 0..7 {
            let got = depths[b * 7 + d] as f64;
            assert!(
                (got - set.depths()[d]).abs() <= 1e-6 * got,
                "item {b} plane {d}"
            );
            let s = spacing[b * 7 + d] as f64;
            assert!(
                (s - set.spacing(d)).abs() <= 1e-6 * s.max(1.0),
                "item {b} spacing {d}"
            );
            assert!(s > 0.0);
        }
    }
    // Inverse sampling: spacing grows with depth; reversed sweeps start far.
    assert!(spacing[2 * 7 + 5] > spacing[2 * 7 + 1]);
    assert_eq!(depths[7], 50.0);
    assert_eq!(depths[0], 2.0);

    // `reversed()` is the reversed core set.
    let rev = planes.reversed();
    let rev_depths = host(rev.depths);
    let rev_spacing = host(rev.spacing);
    for d in 0..7 {
        assert_eq!(rev_depths[d], depths[7 + d], "uniform reversed, plane {d}");
        assert_eq!(
            rev_spacing[2 * 7 + d],
            spacing[3 * 7 + d],
            "inverse reversed spacing {d}"
        );
    }
}

#[test]
fn bad_hypotheses_are_refused() {
    let device = Device::flex();
    assert!(HypothesisPlanes::from_depths(&[vec![1.0]], &device).is_err());
    assert!(
        HypothesisPlanes::from_depths(&[vec![1.0, 2.0], vec![1.0, 2.0, 3.0]], &device).is_err()
    );
    assert!(HypothesisPlanes::from_depths(&[vec![1.0, -2.0]], &device).is_err());
    assert!(HypothesisPlanes::from_depths(&[vec![1.0, 1.0, 2.0]], &device).is_err());
    assert!(HypothesisPlanes::from_depths(&[vec![1.0, f64::NAN]], &device).is_err());
    assert!(HypothesisPlanes::from_depths(&[], &device).is_err());
}
