//! `predict_view` on a tiny synthetic scene: shapes, ranges, files, and clear degenerate errors.

use awmvs_net::predict::{PredictConfig, predict_view, write_prediction};
use awmvs_net::{AwmvsNet, DeviceKind, NetConfig, device};

fn scene(dir: &std::path::Path) -> awmvs_io::Scene {
    let cfg = awmvs_synth::SynthConfig {
        num_views: 3,
        width: 42,
        height: 34,
        seed: 5,
        ..Default::default()
    };
    let s = awmvs_synth::generate(&cfg).unwrap();
    awmvs_synth::write_scene(&s, dir, &cfg).unwrap();
    let files = awmvs_io::locate(dir, None).unwrap();
    awmvs_io::load_scene(&files, awmvs_io::CamFormat::Mvsnet).unwrap()
}

#[test]
fn predicts_and_writes_every_file() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = scene(&tmp.path().join("scene"));
    let dev = device(DeviceKind::Cpu).unwrap();
    let net = AwmvsNet::new(NetConfig::default(), &dev).unwrap();
    let cfg = PredictConfig {
        views: 3,
        depth_num: 8,
        ..Default::default()
    };
    let p = predict_view(&net, &scene, 0, &cfg, &dev).unwrap();
    // 42x34 is centre-cropped to 40x32.
    assert_eq!(p.depth.dims(), (40, 32));
    assert_eq!(p.sources.len(), 2);
    let range = cfg.range(&scene.cams[0].depth).unwrap();
    let d = p.hypotheses.depths();
    assert_eq!((d[0], d[7]), (range.min(), range.max()));
    // Depth is the mode plane plus at most half a spacing; confidence is a probability.
    let spacing = (range.max() - range.min()) / 7.0;
    for (&z, &c) in p.depth.data().iter().zip(p.confidence.data()) {
        assert!(f64::from(z) >= range.min() - 0.5 * spacing - 1e-3, "{z}");
        assert!(f64::from(z) <= range.max() + 0.5 * spacing + 1e-3, "{z}");
        assert!(c > 0.0 && c <= 1.0 + 1e-6, "{c}");
    }
    let out = awmvs_io::PredictionFolder::new(tmp.path().join("out"));
    write_prediction(&out, &p).unwrap();
    let [conf, cam, image, dpng, cpng, depth] = out.view_files(0);
    assert_eq!(awmvs_io::read_depth_pfm(&depth).unwrap(), p.depth);
    assert_eq!(awmvs_io::read_depth_pfm(&conf).unwrap(), p.confidence);
    let c = awmvs_io::read_cam(&cam, awmvs_io::CamFormat::Mvsnet).unwrap();
    assert_eq!(c.camera.k_rows(), p.camera.k_rows());
    let r = c.depth.range(8).unwrap();
    assert!((r.min() - range.min()).abs() < 1e-9 && (r.max() - range.max()).abs() < 1e-9);
    assert_eq!(awmvs_io::read_rgb8(&image).unwrap().dims(), (40, 32));
    assert!(dpng.exists() && cpng.exists());
}

#[test]
fn a_view_without_sources_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("scene");
    let _ = scene(&dir);
    std::fs::write(dir.join("pair.txt"), "3\n0\n0\n1\n1 0 1.0\n2\n1 0 1.0\n").unwrap();
    let files = awmvs_io::locate(&dir, None).unwrap();
    let scene = awmvs_io::load_scene(&files, awmvs_io::CamFormat::Mvsnet).unwrap();
    let dev = device(DeviceKind::Cpu).unwrap();
    let net = AwmvsNet::new(NetConfig::default(), &dev).unwrap();
    let cfg = PredictConfig {
        depth_num: 4,
        ..Default::default()
    };
    let err = predict_view(&net, &scene, 0, &cfg, &dev)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("view 0") && err.contains("no source views"),
        "{err}"
    );
}

#[test]
fn the_feature_cache_gives_bit_identical_depth_maps_and_computes_each_view_once() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = scene(&tmp.path().join("scene"));
    let dev = device(DeviceKind::Cpu).unwrap();
    let net = AwmvsNet::new(NetConfig::default(), &dev).unwrap();
    let cfg = PredictConfig {
        views: 3,
        depth_num: 4,
        ..Default::default()
    };
    let mut cache = awmvs_net::FeatureCache::new(64);
    for i in 0..3 {
        let plain = predict_view(&net, &scene, i, &cfg, &dev).unwrap();
        let cached = awmvs_net::predict::predict_view_with(
            &net,
            &scene,
            i,
            &cfg,
            &dev,
            Some(&mut cache),
            |_, _| {},
        )
        .unwrap();
        assert_eq!(plain.depth.data(), cached.depth.data(), "view {i} depth");
        assert_eq!(
            plain.confidence.data(),
            cached.confidence.data(),
            "view {i}"
        );
    }
    // 3 references x 3 views. At 42x34 a reference is centre-cropped to 40x32 while a source is
    // resized to 40x32, so each view has two prepared images: 3 reference and 3 source images
    // are computed (misses) and the other 3 uses are hits.
    assert_eq!(cache.stats(), (3, 6));
}
