//! COLMAP sparse models: `cameras`, `images` and `points3D`, as `.bin` or `.txt`.
//!
//! The formats are COLMAP's own (`src/colmap/scene/reconstruction_io.cc`, mirrored by
//! `scripts/python/read_write_model.py`). Parsers take bytes or text and return
//! [`ParseError`] (with the 1-based line for text) so that they can be tested without files;
//! [`read_model`] attaches the file. Counts read from binary files are checked against the
//! bytes left before anything is allocated, so a garbled file is an error, never an abort.
//! Each module also has writers (`format_*_txt`, `encode_*_bin`) whose output the parsers read
//! back to the same values, bit for bit, for round-trip checks (`fuzz/`); they write only what
//! the model keeps, so keypoint coordinates and track elements are placeholders.

pub mod cameras;
pub mod images;
pub mod points3d;

use crate::ColmapError;
use awmvs_core::DVec3;
use awmvs_io::{IoError, ParseError};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

pub use cameras::{encode_cameras_bin, format_cameras_txt, parse_cameras_bin, parse_cameras_txt};
pub use images::{encode_images_bin, format_images_txt, parse_images_bin, parse_images_txt};
pub use points3d::{
    encode_points3d_bin, format_points3d_txt, parse_points3d_bin, parse_points3d_txt,
};

/// COLMAP's camera models (`src/colmap/sensor/models.h`), with their ids and parameter counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraModel {
    SimplePinhole,
    Pinhole,
    SimpleRadial,
    Radial,
    Opencv,
    OpencvFisheye,
    FullOpencv,
    Fov,
    SimpleRadialFisheye,
    RadialFisheye,
    ThinPrismFisheye,
    RadTanThinPrismFisheye,
}

const MODELS: [(CameraModel, i32, &str, usize); 12] = [
    (CameraModel::SimplePinhole, 0, "SIMPLE_PINHOLE", 3),
    (CameraModel::Pinhole, 1, "PINHOLE", 4),
    (CameraModel::SimpleRadial, 2, "SIMPLE_RADIAL", 4),
    (CameraModel::Radial, 3, "RADIAL", 5),
    (CameraModel::Opencv, 4, "OPENCV", 8),
    (CameraModel::OpencvFisheye, 5, "OPENCV_FISHEYE", 8),
    (CameraModel::FullOpencv, 6, "FULL_OPENCV", 12),
    (CameraModel::Fov, 7, "FOV", 5),
    (
        CameraModel::SimpleRadialFisheye,
        8,
        "SIMPLE_RADIAL_FISHEYE",
        4,
    ),
    (CameraModel::RadialFisheye, 9, "RADIAL_FISHEYE", 5),
    (CameraModel::ThinPrismFisheye, 10, "THIN_PRISM_FISHEYE", 12),
    (
        CameraModel::RadTanThinPrismFisheye,
        11,
        "RAD_TAN_THIN_PRISM_FISHEYE",
        16,
    ),
];

impl CameraModel {
    fn entry(self) -> (CameraModel, i32, &'static str, usize) {
        // Every variant is in the table; the fallback is never taken.
        MODELS
            .iter()
            .copied()
            .find(|m| m.0 == self)
            .unwrap_or(MODELS[0])
    }

    /// The model of a binary `model_id`.
    pub fn from_id(id: i32) -> Option<Self> {
        MODELS.iter().find(|m| m.1 == id).map(|m| m.0)
    }

    /// The model of a text name such as `PINHOLE`.
    pub fn from_name(name: &str) -> Option<Self> {
        MODELS.iter().find(|m| m.2 == name).map(|m| m.0)
    }

    pub fn id(self) -> i32 {
        self.entry().1
    }

    pub fn name(self) -> &'static str {
        self.entry().2
    }

    /// Number of entries of `params`.
    pub fn num_params(self) -> usize {
        self.entry().3
    }

    /// Fisheye models project `r = f·θ(…)`: not a pinhole even with zero coefficients.
    pub fn is_fisheye(self) -> bool {
        matches!(
            self,
            Self::OpencvFisheye
                | Self::SimpleRadialFisheye
                | Self::RadialFisheye
                | Self::ThinPrismFisheye
                | Self::RadTanThinPrismFisheye
        )
    }

    /// All model names, for error messages.
    pub fn all_names() -> String {
        MODELS.iter().map(|m| m.2).collect::<Vec<_>>().join(", ")
    }
}

impl std::fmt::Display for CameraModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One camera (intrinsics, shared by the images that name it).
#[derive(Debug, Clone, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub model: CameraModel,
    pub width: u64,
    pub height: u64,
    /// As COLMAP stores them (pixel centres at +0.5), `model.num_params()` values.
    pub params: Vec<f64>,
}

/// The pinhole intrinsics of a camera in COLMAP's pixel convention (top-left pixel centre at
/// (0.5, 0.5)), or why the camera is not a pinhole.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeParams {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl ColmapCamera {
    /// Pinhole intrinsics for PINHOLE and SIMPLE_PINHOLE, and for the non-fisheye distorted
    /// models (SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, FOV) when every distortion parameter
    /// is exactly 0 (then they project like a pinhole). `None` otherwise.
    pub fn pinhole(&self) -> Option<PinholeParams> {
        let p = &self.params;
        if p.len() != self.model.num_params() || self.model.is_fisheye() {
            return None;
        }
        let zero = |from: usize| p[from..].iter().all(|&v| v == 0.0);
        match self.model {
            CameraModel::SimplePinhole => Some((p[0], p[0], p[1], p[2])),
            CameraModel::Pinhole => Some((p[0], p[1], p[2], p[3])),
            CameraModel::SimpleRadial | CameraModel::Radial => {
                zero(3).then_some((p[0], p[0], p[1], p[2]))
            }
            CameraModel::Opencv | CameraModel::FullOpencv | CameraModel::Fov => {
                zero(4).then_some((p[0], p[1], p[2], p[3]))
            }
            _ => None,
        }
        .map(|(fx, fy, cx, cy)| PinholeParams { fx, fy, cx, cy })
    }
}

/// One registered image: its pose and the 3-D points it observes.
#[derive(Debug, Clone, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    /// World-to-camera rotation `(qw, qx, qy, qz)`, as stored (not necessarily unit).
    pub qvec: [f64; 4],
    /// World-to-camera translation: `X_cam = R(q) X_world + t`.
    pub tvec: [f64; 3],
    pub camera_id: u32,
    /// File name relative to the image folder (may contain `/`, spaces, any Unicode).
    pub name: String,
    /// Number of 2-D keypoints listed, observed or not.
    pub num_points2d: usize,
    /// Ids of the 3-D points its keypoints observe, in keypoint order (COLMAP's -1 dropped).
    pub point3d_ids: Vec<u64>,
}

/// One 3-D point (the track is checked while parsing but not kept: images list their points).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColmapPoint3D {
    pub id: u64,
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub error: f64,
    pub track_len: usize,
}

/// A whole sparse model. Ids are COLMAP's (any values, not necessarily contiguous).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SparseModel {
    pub cameras: BTreeMap<u32, ColmapCamera>,
    pub images: BTreeMap<u32, ColmapImage>,
    pub points: HashMap<u64, ColmapPoint3D>,
}

/// Which files of a model to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelFormat {
    /// `.bin` when all three binary files exist, else `.txt` (COLMAP writes .bin by default).
    #[default]
    Auto,
    Bin,
    Txt,
}

impl std::str::FromStr for ModelFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "bin" => Ok(Self::Bin),
            "txt" => Ok(Self::Txt),
            other => Err(format!(
                "unknown model format '{other}': expected auto, bin or txt"
            )),
        }
    }
}

/// The three files of a model in one format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelFiles {
    pub cameras: PathBuf,
    pub images: PathBuf,
    pub points3d: PathBuf,
    /// `true` for `.bin`.
    pub binary: bool,
}

fn files(dir: &Path, ext: &str) -> ModelFiles {
    ModelFiles {
        cameras: dir.join(format!("cameras.{ext}")),
        images: dir.join(format!("images.{ext}")),
        points3d: dir.join(format!("points3D.{ext}")),
        binary: ext == "bin",
    }
}

fn complete(f: &ModelFiles) -> bool {
    f.cameras.is_file() && f.images.is_file() && f.points3d.is_file()
}

/// Finds the model files in `dir` (see [`ModelFormat`]); the error lists what is there and
/// points to `dir/0` when the user passed the parent of COLMAP's numbered model folders.
pub fn locate_model(dir: &Path, format: ModelFormat) -> Result<ModelFiles, ColmapError> {
    let (bin, txt) = (files(dir, "bin"), files(dir, "txt"));
    let found = match format {
        ModelFormat::Auto if complete(&bin) => Some(bin),
        ModelFormat::Auto if complete(&txt) => Some(txt),
        ModelFormat::Bin if complete(&bin) => Some(bin),
        ModelFormat::Txt if complete(&txt) => Some(txt),
        _ => None,
    };
    if let Some(f) = found {
        return Ok(f);
    }
    let expected = match format {
        ModelFormat::Auto => "cameras, images and points3D as .bin or .txt",
        ModelFormat::Bin => "cameras.bin, images.bin and points3D.bin",
        ModelFormat::Txt => "cameras.txt, images.txt and points3D.txt",
    };
    let mut present: Vec<String> = ["cameras", "images", "points3D"]
        .iter()
        .flat_map(|s| [format!("{s}.bin"), format!("{s}.txt")])
        .filter(|n| dir.join(n).is_file())
        .collect();
    if present.is_empty() {
        present.push("none of them".into());
    }
    let sub = dir.join("0");
    let hint = if complete(&files(&sub, "bin")) || complete(&files(&sub, "txt")) {
        format!(
            "; {} holds a model: pass that folder (COLMAP's mapper numbers its models)",
            sub.display()
        )
    } else {
        String::new()
    };
    Err(ColmapError::NoModel {
        dir: dir.to_path_buf(),
        message: format!(
            "expected a COLMAP sparse model ({expected}), found {}{hint}",
            present.join(", ")
        ),
    })
}

/// Reads a whole model; every parse error names its file (and line, for text).
pub fn read_model(
    dir: &Path,
    format: ModelFormat,
) -> Result<(SparseModel, ModelFiles), ColmapError> {
    let f = locate_model(dir, format)?;
    let read = |p: &Path| std::fs::read(p).map_err(|e| IoError::io(p, e));
    let text = |p: &Path| -> Result<String, IoError> {
        String::from_utf8(read(p)?).map_err(|e| {
            let valid = e.utf8_error().valid_up_to();
            let line = 1 + e.as_bytes()[..valid]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            IoError::Text {
                path: p.to_path_buf(),
                line,
                message: "expected UTF-8 text, found invalid bytes".into(),
            }
        })
    };
    let at = |p: &Path| {
        let p = p.to_path_buf();
        move |e: ParseError| ColmapError::Io(IoError::parse(p, e))
    };
    let model = if f.binary {
        SparseModel {
            cameras: parse_cameras_bin(&read(&f.cameras)?).map_err(at(&f.cameras))?,
            images: parse_images_bin(&read(&f.images)?).map_err(at(&f.images))?,
            points: parse_points3d_bin(&read(&f.points3d)?).map_err(at(&f.points3d))?,
        }
    } else {
        SparseModel {
            cameras: parse_cameras_txt(&text(&f.cameras)?).map_err(at(&f.cameras))?,
            images: parse_images_txt(&text(&f.images)?).map_err(at(&f.images))?,
            points: parse_points3d_txt(&text(&f.points3d)?).map_err(at(&f.points3d))?,
        }
    };
    Ok((model, f))
}

pub use awmvs_core::camera::quaternion_to_rotation;

impl ColmapPoint3D {
    pub fn position(&self) -> DVec3 {
        DVec3::from_array(self.xyz)
    }
}

// ---------------------------------------------------------------------------------------------
// Shared parsing helpers.

/// Little-endian reader over a binary model file; errors say what was expected where.
pub(crate) struct Bytes<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Bytes<'a> {
    pub(crate) fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.remaining() == 0
    }

    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    /// An error unless every byte was read: a file holding more than its `n` records of `what`.
    pub(crate) fn expect_end(
        &self,
        n: impl std::fmt::Display,
        what: &str,
    ) -> Result<(), ParseError> {
        if self.is_empty() {
            return Ok(());
        }
        Err(ParseError::new(format!(
            "at byte {}: expected the end of the file after {n} {what}, found {} more bytes",
            self.pos,
            self.remaining()
        )))
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], ParseError> {
        let end = self.pos.checked_add(N).filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                let mut out = [0u8; N];
                out.copy_from_slice(&self.data[self.pos..end]);
                self.pos = end;
                Ok(out)
            }
            None => Err(self.truncated(what, N)),
        }
    }

    pub(crate) fn truncated(&self, what: &str, need: usize) -> ParseError {
        ParseError::new(format!(
            "truncated at byte {}: expected {what} ({need} bytes), found {} byte{} left",
            self.pos,
            self.remaining(),
            if self.remaining() == 1 { "" } else { "s" }
        ))
    }

    pub(crate) fn u8(&mut self, what: &str) -> Result<u8, ParseError> {
        Ok(self.take::<1>(what)?[0])
    }

    pub(crate) fn u32(&mut self, what: &str) -> Result<u32, ParseError> {
        Ok(u32::from_le_bytes(self.take(what)?))
    }

    pub(crate) fn i32(&mut self, what: &str) -> Result<i32, ParseError> {
        Ok(i32::from_le_bytes(self.take(what)?))
    }

    pub(crate) fn u64(&mut self, what: &str) -> Result<u64, ParseError> {
        Ok(u64::from_le_bytes(self.take(what)?))
    }

    /// A finite f64 (NaN and infinities would poison every later computation).
    pub(crate) fn f64(&mut self, what: &str) -> Result<f64, ParseError> {
        let at = self.pos;
        let v = f64::from_le_bytes(self.take(what)?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ParseError::new(format!(
                "at byte {at}: expected a finite number ({what}), found {v}"
            )))
        }
    }

    /// A count of records of `record_bytes` bytes each, checked against the bytes left.
    pub(crate) fn count(&mut self, what: &str, record_bytes: usize) -> Result<usize, ParseError> {
        let at = self.pos;
        let n = self.u64(what)?;
        let fits = usize::try_from(n)
            .ok()
            .and_then(|n| n.checked_mul(record_bytes).map(|b| (n, b)))
            .filter(|&(_, b)| b <= self.remaining());
        match fits {
            Some((n, _)) => Ok(n),
            None => Err(ParseError::new(format!(
                "at byte {at}: {what} is {n}, but only {} bytes follow (at least {record_bytes} per entry): the file is truncated or garbled",
                self.remaining()
            ))),
        }
    }

    /// A NUL-terminated UTF-8 string (COLMAP image names).
    pub(crate) fn c_string(&mut self, what: &str) -> Result<String, ParseError> {
        let at = self.pos;
        let rest = &self.data[self.pos..];
        let Some(len) = rest.iter().position(|&b| b == 0) else {
            return Err(ParseError::new(format!(
                "truncated at byte {at}: expected {what} ending in a NUL byte, found end of file"
            )));
        };
        let s = std::str::from_utf8(&rest[..len]).map_err(|_| {
            ParseError::new(format!(
                "at byte {at}: expected {what} as UTF-8, found invalid bytes"
            ))
        })?;
        self.pos += len + 1;
        Ok(s.to_string())
    }
}

/// Keeps garbage from producing megabyte-long messages.
pub(crate) fn shorten(s: &str) -> String {
    const MAX: usize = 40;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(MAX).collect();
        t.push('…');
        t
    }
}

/// Non-comment, non-blank lines with their 1-based numbers (BOM and CR tolerated).
pub(crate) fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

pub(crate) fn parse_num<T: std::str::FromStr>(
    token: Option<&str>,
    line: usize,
    what: &str,
) -> Result<T, ParseError> {
    let Some(token) = token else {
        return Err(ParseError::at(
            line,
            format!("expected {what}, found end of line"),
        ));
    };
    token
        .parse()
        .map_err(|_| ParseError::at(line, format!("expected {what}, found '{}'", shorten(token))))
}

pub(crate) fn parse_f64(token: Option<&str>, line: usize, what: &str) -> Result<f64, ParseError> {
    let v: f64 = parse_num(token, line, &format!("a number ({what})"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ParseError::at(
            line,
            format!("expected a finite number ({what}), found {v}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_rotations_are_proper_and_match_known_ones() {
        // 90° about z: (cos 45°, 0, 0, sin 45°) maps x to y.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let r = quaternion_to_rotation([h, 0.0, 0.0, h]).unwrap();
        let y = r * DVec3::X;
        assert!((y - DVec3::Y).length() < 1e-15, "{y}");
        // An unnormalised quaternion gives the same rotation.
        let r2 = quaternion_to_rotation([2.0 * h, 0.0, 0.0, 2.0 * h]).unwrap();
        assert!((r2 - r).to_cols_array().iter().all(|v| v.abs() < 1e-15));
        let r = quaternion_to_rotation([0.3, -0.5, 0.7, 0.2]).unwrap();
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        let e = r.transpose() * r - awmvs_core::DMat3::IDENTITY;
        assert!(e.to_cols_array().iter().all(|v| v.abs() < 1e-12));
        assert!(quaternion_to_rotation([0.0; 4]).is_none());
        assert!(quaternion_to_rotation([f64::NAN, 0.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn model_table_is_consistent() {
        for id in 0..12 {
            let m = CameraModel::from_id(id).unwrap();
            assert_eq!(m.id(), id);
            assert_eq!(CameraModel::from_name(m.name()), Some(m));
        }
        assert_eq!(CameraModel::from_id(12), None);
        assert_eq!(CameraModel::Opencv.num_params(), 8);
        assert_eq!(CameraModel::RadTanThinPrismFisheye.num_params(), 16);
    }

    #[test]
    fn zero_distortion_is_a_pinhole_but_fisheye_never() {
        let cam = |model, params: Vec<f64>| ColmapCamera {
            id: 1,
            model,
            width: 10,
            height: 10,
            params,
        };
        let p = cam(CameraModel::SimpleRadial, vec![100.0, 5.0, 6.0, 0.0])
            .pinhole()
            .unwrap();
        assert_eq!((p.fx, p.fy, p.cx, p.cy), (100.0, 100.0, 5.0, 6.0));
        assert!(
            cam(CameraModel::SimpleRadial, vec![100.0, 5.0, 6.0, 1e-9])
                .pinhole()
                .is_none()
        );
        let p = cam(
            CameraModel::Opencv,
            vec![100.0, 90.0, 5.0, 6.0, 0.0, 0.0, 0.0, 0.0],
        )
        .pinhole()
        .unwrap();
        assert_eq!((p.fx, p.fy), (100.0, 90.0));
        assert!(
            cam(
                CameraModel::OpencvFisheye,
                vec![100.0, 90.0, 5.0, 6.0, 0.0, 0.0, 0.0, 0.0]
            )
            .pinhole()
            .is_none()
        );
    }

    #[test]
    fn byte_counts_that_do_not_fit_are_errors_not_allocations() {
        let mut data = u64::MAX.to_le_bytes().to_vec();
        data.extend([0u8; 8]);
        let e = Bytes::new(&data)
            .count("number of cameras", 24)
            .unwrap_err();
        assert!(e.message.contains("truncated or garbled"), "{e}");
        let e = Bytes::new(&[1, 2]).u32("camera id").unwrap_err();
        assert!(e.message.contains("truncated at byte 0"), "{e}");
    }
}
