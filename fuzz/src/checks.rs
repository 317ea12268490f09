//! Fuzz checks for the awmvs-io parsers, shared by the cargo-fuzz targets (`fuzz/src/lib.rs`)
//! and the plain regression test (`crates/awmvs-io/tests/fuzz_regressions.rs`, which includes
//! this file with `#[path]`). Each check panics on a bug:
//!
//! * the parser must not panic on any input (a panic inside it is the finding);
//! * where it succeeds, writing the result and parsing that again must give the same value
//!   (bit patterns for floats; any NaN equals any NaN where the format cannot keep the payload
//!   or sign), so writer/reader mismatches are found too.
//!
//! Each returns whether the input parsed (in at least one format, for `cam.txt`).

use awmvs_io::{
    CamFormat, DepthLine, MvsCam, PfmImage, PlyFormat, PointCloud, encode_pfm, encode_ply,
    format_cam, format_pair, parse_cam, parse_pair, parse_pfm, parse_ply,
};

/// `cam.txt` in both formats: parse, and where that succeeds format, parse again, compare bits.
pub fn check_cam(data: &[u8]) -> bool {
    let mut parsed = false;
    let text = String::from_utf8_lossy(data);
    for format in [CamFormat::Mvsnet, CamFormat::PatchmatchMinMax] {
        let Ok(cam) = parse_cam(&text, format) else {
            continue;
        };
        let written = format_cam(&cam);
        let back = match parse_cam(&written, format) {
            Ok(b) => b,
            Err(e) => panic!("{format:?}: cannot read back what format_cam wrote: {e}\n{written}"),
        };
        assert_eq!(
            cam_bits(&back),
            cam_bits(&cam),
            "{format:?}: round trip changed\n{written}"
        );
        assert_eq!(back, cam, "{format:?}: round trip changed\n{written}");
        // Writing is deterministic: the second text is the first.
        assert_eq!(
            format_cam(&back),
            written,
            "{format:?}: format_cam not idempotent"
        );
        parsed = true;
    }
    parsed
}

fn cam_bits(cam: &MvsCam) -> Vec<u64> {
    let mut v: Vec<u64> = cam
        .camera
        .extrinsic_rows()
        .as_flattened()
        .iter()
        .map(|x| x.to_bits())
        .collect();
    v.extend(
        cam.camera
            .k_rows()
            .as_flattened()
            .iter()
            .map(|x| x.to_bits()),
    );
    match cam.depth {
        DepthLine::MinInterval { min, interval } => {
            v.extend([0, min.to_bits(), interval.to_bits()])
        }
        DepthLine::Full {
            min,
            interval,
            num,
            max,
        } => v.extend([
            1,
            min.to_bits(),
            interval.to_bits(),
            num as u64,
            max.to_bits(),
        ]),
        DepthLine::MinMax { min, max } => v.extend([2, min.to_bits(), max.to_bits()]),
    }
    v
}

/// `pair.txt`: parse, and where that succeeds format, parse again, compare (scores as bits).
pub fn check_pair(data: &[u8]) -> bool {
    let text = String::from_utf8_lossy(data);
    let Ok(pairs) = parse_pair(&text) else {
        return false;
    };
    if let Err(m) = pairs.check() {
        panic!("parse_pair accepted a list that PairList::check refuses: {m}");
    }
    let written = format_pair(&pairs);
    let back = match parse_pair(&written) {
        Ok(b) => b,
        Err(e) => panic!("cannot read back what format_pair wrote: {e}\n{written}"),
    };
    let bits = |p: &awmvs_io::PairList| -> Vec<(usize, Vec<(usize, u64)>)> {
        p.entries
            .iter()
            .map(|e| {
                (
                    e.ref_id,
                    e.sources.iter().map(|&(i, s)| (i, s.to_bits())).collect(),
                )
            })
            .collect()
    };
    assert_eq!(bits(&back), bits(&pairs), "round trip changed\n{written}");
    assert_eq!(format_pair(&back), written, "format_pair not idempotent");
    true
}

/// PFM: parse, and where that succeeds encode in both byte orders, parse again, compare bits
/// (PFM stores raw float32, so even NaN payloads must survive).
pub fn check_pfm(data: &[u8]) -> bool {
    let Ok(img) = parse_pfm(data) else {
        return false;
    };
    for big_endian in [false, true] {
        let bytes = encode_pfm(&img, big_endian);
        let back = match parse_pfm(&bytes) {
            Ok(b) => b,
            Err(e) => {
                panic!("big_endian={big_endian}: cannot read back what encode_pfm wrote: {e}")
            }
        };
        assert_eq!(
            back.dims(),
            img.dims(),
            "big_endian={big_endian}: dims changed"
        );
        assert_eq!(
            pfm_bits(&back),
            pfm_bits(&img),
            "big_endian={big_endian}: data changed"
        );
        assert_eq!(
            encode_pfm(&back, big_endian),
            bytes,
            "encode_pfm not idempotent"
        );
    }
    true
}

fn pfm_bits(img: &PfmImage) -> (u8, Vec<u32>) {
    match img {
        PfmImage::Gray(g) => (1, g.data().iter().map(|v| v.to_bits()).collect()),
        PfmImage::Rgb(g) => (3, g.data().iter().flatten().map(|v| v.to_bits()).collect()),
    }
}

/// PLY: parse, and where that succeeds encode in both formats, parse again, compare. Float
/// values compare as bits, except that NaNs compare equal to each other (the reader widens
/// float32 to f64 and back, and ascii `NaN` has no sign or payload). Scalar names must survive
/// when the cloud passes [`PointCloud::check`]; otherwise the writer renames them (documented),
/// and only the values are compared.
pub fn check_ply(data: &[u8]) -> bool {
    let Ok(cloud) = parse_ply(data) else {
        return false;
    };
    check_ply_consistent(&cloud, "parsed");
    let names_valid = cloud.check().is_ok();
    for format in [PlyFormat::BinaryLittleEndian, PlyFormat::Ascii] {
        let bytes = encode_ply(&cloud, format);
        let back = match parse_ply(&bytes) {
            Ok(b) => b,
            Err(e) => panic!(
                "{format:?}: cannot read back what encode_ply wrote: {e}\n{}",
                String::from_utf8_lossy(&bytes[..bytes.len().min(2000)])
            ),
        };
        check_ply_consistent(&back, "read back");
        if let Err(m) = back.check() {
            panic!("{format:?}: encode_ply wrote a cloud that PointCloud::check refuses: {m}");
        }
        assert_eq!(
            ply_values(&back),
            ply_values(&cloud),
            "{format:?}: values changed"
        );
        if names_valid {
            assert_eq!(
                ply_names(&back),
                ply_names(&cloud),
                "{format:?}: scalar names changed"
            );
        }
        // A second trip is exact, names included.
        let again = match parse_ply(&encode_ply(&back, format)) {
            Ok(b) => b,
            Err(e) => panic!("{format:?}: second round trip failed: {e}"),
        };
        assert_eq!(
            ply_values(&again),
            ply_values(&back),
            "{format:?}: second trip values"
        );
        assert_eq!(
            ply_names(&again),
            ply_names(&back),
            "{format:?}: second trip names"
        );
    }
    true
}

fn check_ply_consistent(cloud: &PointCloud, what: &str) {
    let n = cloud.positions.len();
    assert!(
        cloud.colors.as_ref().is_none_or(|c| c.len() == n),
        "{what}: colour count"
    );
    assert!(
        cloud.normals.as_ref().is_none_or(|c| c.len() == n),
        "{what}: normal count"
    );
    for (name, v) in &cloud.scalars {
        assert_eq!(v.len(), n, "{what}: scalar '{name}' count");
    }
}

/// Float bits with every NaN mapped to one value.
fn fbits(v: f32) -> u32 {
    if v.is_nan() { u32::MAX } else { v.to_bits() }
}

type PlyValues = (
    Vec<[u32; 3]>,
    Option<Vec<[u8; 3]>>,
    Option<Vec<[u32; 3]>>,
    Vec<Vec<u32>>,
);

fn ply_values(c: &PointCloud) -> PlyValues {
    let v3 = |v: &[f32; 3]| v.map(fbits);
    (
        c.positions.iter().map(v3).collect(),
        c.colors.clone(),
        c.normals.as_ref().map(|n| n.iter().map(v3).collect()),
        c.scalars
            .iter()
            .map(|(_, v)| v.iter().copied().map(fbits).collect())
            .collect(),
    )
}

fn ply_names(c: &PointCloud) -> Vec<&str> {
    c.scalars.iter().map(|(n, _)| n.as_str()).collect()
}
