//! Fuzz checks for the awmvs-colmap parsers (`cameras`, `images`, `points3D`, each `.txt` and
//! `.bin`), shared by the cargo-fuzz targets (`fuzz/src/lib.rs`) and the plain regression test
//! (`crates/awmvs-colmap/tests/fuzz_regressions.rs`, which includes this file with `#[path]`).
//! Each check panics on a bug:
//!
//! * the parser must not panic on any input (a panic inside it is the finding);
//! * where it succeeds, the library's writer for the same format must write the result, and
//!   parsing that again must give the same value (floats as bit patterns, `-0` is not `0`), and
//!   writing again the same bytes;
//! * the same for the other format: text → binary must always work (binary holds everything
//!   the text reader accepts), binary → text may be refused by the writer only for an image
//!   name that text cannot hold (a line break, leading or trailing whitespace), so the two
//!   readers are checked against each other too.
//!
//! Text inputs that are not UTF-8 are fed through `String::from_utf8_lossy`. Each check returns
//! whether the input parsed.

use awmvs_colmap::ColmapCamera;
use awmvs_colmap::model::{
    ColmapImage, ColmapPoint3D, encode_cameras_bin, encode_images_bin, encode_points3d_bin,
    format_cameras_txt, format_images_txt, format_points3d_txt, parse_cameras_bin,
    parse_cameras_txt, parse_images_bin, parse_images_txt, parse_points3d_bin, parse_points3d_txt,
};
use awmvs_io::ParseError;
use std::collections::{BTreeMap, HashMap};
use std::fmt::Debug;

/// One file format of one model file: its writer and reader.
struct Format<M> {
    name: &'static str,
    write: fn(&M) -> Result<Vec<u8>, String>,
    read: fn(&[u8]) -> Result<M, ParseError>,
}

/// Parses `data` as `formats[0]`; where that succeeds, writes the model in each of `formats`
/// and reads it back. Only the second format's writer may refuse, and only where `may_refuse`
/// says its message is an expected limit of that format.
fn check<M, K: PartialEq + Debug>(
    data: &[u8],
    formats: [&Format<M>; 2],
    key: fn(&M) -> K,
    may_refuse: fn(&str) -> bool,
) -> bool {
    let Ok(model) = (formats[0].read)(data) else {
        return false;
    };
    let want = key(&model);
    for (i, f) in formats.iter().enumerate() {
        let trip = format!("{} -> {}", formats[0].name, f.name);
        let written = match (f.write)(&model) {
            Ok(w) => w,
            Err(m) if i == 1 && may_refuse(&m) => continue,
            Err(m) => panic!("{trip}: the writer refuses what the reader accepted: {m}"),
        };
        let shown = || String::from_utf8_lossy(&written[..written.len().min(2000)]).into_owned();
        let back = match (f.read)(&written) {
            Ok(b) => b,
            Err(e) => panic!(
                "{trip}: cannot read back what the writer wrote: {e}\n{}",
                shown()
            ),
        };
        assert_eq!(key(&back), want, "{trip}: round trip changed\n{}", shown());
        // Writing is deterministic: the second output is the first.
        match (f.write)(&back) {
            Ok(again) => assert!(again == written, "{trip}: writer not idempotent"),
            Err(m) => panic!("{trip}: the writer refuses what it wrote before: {m}"),
        }
    }
    true
}

fn text(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}

fn never(_: &str) -> bool {
    false
}

// ---------------------------------------------------------------------------------------------
// cameras

type Cameras = BTreeMap<u32, ColmapCamera>;

const CAMERAS_TXT: Format<Cameras> = Format {
    name: "cameras.txt",
    write: |m| Ok(format_cameras_txt(m).into_bytes()),
    read: |d| parse_cameras_txt(&text(d)),
};

const CAMERAS_BIN: Format<Cameras> = Format {
    name: "cameras.bin",
    write: |m| Ok(encode_cameras_bin(m)),
    read: parse_cameras_bin,
};

type CameraKey = Vec<(u32, u32, i32, u64, u64, Vec<u64>)>;

fn camera_key(cams: &Cameras) -> CameraKey {
    cams.iter()
        .map(|(&k, c)| {
            let params = c.params.iter().map(|v| v.to_bits()).collect();
            (k, c.id, c.model.id(), c.width, c.height, params)
        })
        .collect()
}

/// `cameras.txt`: parse; round trips through `format_cameras_txt` and `encode_cameras_bin`.
pub fn check_cameras_txt(data: &[u8]) -> bool {
    check(data, [&CAMERAS_TXT, &CAMERAS_BIN], camera_key, never)
}

/// `cameras.bin`: parse; round trips through `encode_cameras_bin` and `format_cameras_txt`.
pub fn check_cameras_bin(data: &[u8]) -> bool {
    check(data, [&CAMERAS_BIN, &CAMERAS_TXT], camera_key, never)
}

// ---------------------------------------------------------------------------------------------
// images

type Images = BTreeMap<u32, ColmapImage>;

const IMAGES_TXT: Format<Images> = Format {
    name: "images.txt",
    write: |m| format_images_txt(m).map(String::into_bytes),
    read: |d| parse_images_txt(&text(d)),
};

const IMAGES_BIN: Format<Images> = Format {
    name: "images.bin",
    write: encode_images_bin,
    read: parse_images_bin,
};

type ImageKey = Vec<(u32, u32, [u64; 4], [u64; 3], u32, String, usize, Vec<u64>)>;

fn image_key(images: &Images) -> ImageKey {
    images
        .iter()
        .map(|(&k, i)| {
            (
                k,
                i.id,
                i.qvec.map(f64::to_bits),
                i.tvec.map(f64::to_bits),
                i.camera_id,
                i.name.clone(),
                i.num_points2d,
                i.point3d_ids.clone(),
            )
        })
        .collect()
}

/// What the text writer may refuse of an image read from binary: names text cannot hold.
fn text_cannot_hold_name(message: &str) -> bool {
    message.contains("a NAME with a line break")
        || message.contains("a NAME with leading or trailing whitespace")
}

/// `images.txt`: parse; round trips through `format_images_txt` and `encode_images_bin`.
pub fn check_images_txt(data: &[u8]) -> bool {
    check(data, [&IMAGES_TXT, &IMAGES_BIN], image_key, never)
}

/// `images.bin`: parse; round trips through `encode_images_bin` and (names allowing)
/// `format_images_txt`.
pub fn check_images_bin(data: &[u8]) -> bool {
    check(
        data,
        [&IMAGES_BIN, &IMAGES_TXT],
        image_key,
        text_cannot_hold_name,
    )
}

// ---------------------------------------------------------------------------------------------
// points3D

type Points = HashMap<u64, ColmapPoint3D>;

const POINTS_TXT: Format<Points> = Format {
    name: "points3D.txt",
    write: |m| Ok(format_points3d_txt(m).into_bytes()),
    read: |d| parse_points3d_txt(&text(d)),
};

const POINTS_BIN: Format<Points> = Format {
    name: "points3D.bin",
    write: |m| Ok(encode_points3d_bin(m)),
    read: parse_points3d_bin,
};

type PointKey = Vec<(u64, u64, [u64; 3], [u8; 3], u64, usize)>;

fn point_key(points: &Points) -> PointKey {
    let mut v: PointKey = points
        .iter()
        .map(|(&k, p)| {
            (
                k,
                p.id,
                p.xyz.map(f64::to_bits),
                p.rgb,
                p.error.to_bits(),
                p.track_len,
            )
        })
        .collect();
    v.sort_unstable();
    v
}

/// `points3D.txt`: parse; round trips through `format_points3d_txt` and `encode_points3d_bin`.
pub fn check_points3d_txt(data: &[u8]) -> bool {
    check(data, [&POINTS_TXT, &POINTS_BIN], point_key, never)
}

/// `points3D.bin`: parse; round trips through `encode_points3d_bin` and `format_points3d_txt`.
pub fn check_points3d_bin(data: &[u8]) -> bool {
    check(data, [&POINTS_BIN, &POINTS_TXT], point_key, never)
}
