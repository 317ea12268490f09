//! The default config's output is frozen: other crates' tests, the held-out scenes of the
//! ablations (reused when their `synth.toml` matches) and the shipped weights' provenance
//! depend on it. New effects must default to off and draw no extra values from the layout rng.

use awmvs_synth::{SynthConfig, generate};

/// 64-bit FNV-1a.
fn fnv(bytes: impl IntoIterator<Item = u8>, mut h: u64) -> u64 {
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Hash of everything `generate` returns for a small default scene.
fn scene_hash(cfg: &SynthConfig) -> u64 {
    let s = generate(cfg).unwrap();
    let mut h = FNV_OFFSET;
    for img in &s.images {
        h = fnv(img.data().iter().flatten().copied(), h);
    }
    for d in &s.depths {
        h = fnv(d.data().iter().flat_map(|z| z.to_le_bytes()), h);
    }
    for c in &s.cameras {
        let k = c.k_rows();
        h = fnv(k.iter().flatten().flat_map(|x| x.to_le_bytes()), h);
        h = fnv(
            c.center().to_array().iter().flat_map(|x| x.to_le_bytes()),
            h,
        );
    }
    for r in &s.depth_ranges {
        h = fnv([r.min(), r.max()].iter().flat_map(|x| x.to_le_bytes()), h);
    }
    for p in &s.pairs {
        for &(v, score) in p {
            h = fnv(
                (v as u64)
                    .to_le_bytes()
                    .into_iter()
                    .chain(score.to_le_bytes()),
                h,
            );
        }
    }
    h = fnv(
        s.gt_points.iter().flatten().flat_map(|x| x.to_le_bytes()),
        h,
    );
    fnv(s.gt_colors.iter().flatten().copied(), h)
}

#[test]
fn default_output_is_byte_identical_to_before_the_photo_effects() {
    let cfg = SynthConfig {
        seed: 7,
        num_views: 3,
        width: 64,
        height: 48,
        ..SynthConfig::default()
    };
    let got = scene_hash(&cfg);
    println!("default scene hash: {got:#018x}");
    assert_eq!(got, 0xa838_51d7_5233_39b5, "the default scene changed");
    let other = SynthConfig {
        seed: 123,
        num_views: 2,
        width: 80,
        height: 64,
        ..SynthConfig::default()
    };
    let got = scene_hash(&other);
    println!("second scene hash: {got:#018x}");
    assert_eq!(got, 0x04d6_1fb9_b7f1_6cdf, "the default scene changed");
}

#[test]
fn default_config_toml_is_unchanged() {
    let text = SynthConfig::default().to_toml().unwrap();
    let got = fnv(text.bytes(), FNV_OFFSET);
    println!("default toml hash: {got:#018x}\n{text}");
    assert_eq!(
        got, 0x2938_5b78_be1c_4923,
        "the saved synth.toml of a default config changed"
    );
}
