//! `cameras.txt` / `cameras.bin`: intrinsics.
//!
//! ```text
//! # CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]
//! 1 PINHOLE 3072 2304 2560.56 2560.56 1536 1152
//! ```
//! Binary: `u64` count, then per camera `u32` id, `i32` model id, `u64` width, `u64` height and
//! the model's `f64` parameters, all little-endian.
//!
//! [`format_cameras_txt`] and [`encode_cameras_bin`] write what the parsers read, losslessly
//! (floats in shortest round-trip form in text), so that the readers can be checked by round
//! trips.

use super::{Bytes, CameraModel, ColmapCamera, data_lines, parse_f64, parse_num, shorten};
use awmvs_io::ParseError;
use std::collections::BTreeMap;
use std::fmt::Write as _;

fn check(cam: &ColmapCamera) -> Result<(), String> {
    if cam.width == 0 || cam.height == 0 {
        return Err(format!(
            "camera {} is {}x{}: expected a positive width and height",
            cam.id, cam.width, cam.height
        ));
    }
    Ok(())
}

fn insert(
    out: &mut BTreeMap<u32, ColmapCamera>,
    cam: ColmapCamera,
    err: impl Fn(String) -> ParseError,
) -> Result<(), ParseError> {
    check(&cam).map_err(&err)?;
    let id = cam.id;
    if out.insert(id, cam).is_some() {
        return Err(err(format!("camera {id} is listed twice")));
    }
    Ok(())
}

/// Parses `cameras.txt`.
pub fn parse_cameras_txt(text: &str) -> Result<BTreeMap<u32, ColmapCamera>, ParseError> {
    let mut out = BTreeMap::new();
    for (line, l) in data_lines(text) {
        let mut t = l.split_whitespace();
        let id: u32 = parse_num(t.next(), line, "CAMERA_ID (an integer)")?;
        let model_name = t.next().ok_or_else(|| {
            ParseError::at(line, "expected MODEL (e.g. PINHOLE), found end of line")
        })?;
        let model = CameraModel::from_name(model_name).ok_or_else(|| {
            ParseError::at(
                line,
                format!(
                    "expected a camera model ({}), found '{}'",
                    CameraModel::all_names(),
                    shorten(model_name)
                ),
            )
        })?;
        let width: u64 = parse_num(t.next(), line, "WIDTH (an integer)")?;
        let height: u64 = parse_num(t.next(), line, "HEIGHT (an integer)")?;
        let n = model.num_params();
        let params = (0..n)
            .map(|i| {
                parse_f64(
                    t.next(),
                    line,
                    &format!("{model} parameter {} of {n}", i + 1),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(extra) = t.next() {
            return Err(ParseError::at(
                line,
                format!(
                    "expected {n} parameters for {model}, found more ('{}')",
                    shorten(extra)
                ),
            ));
        }
        let cam = ColmapCamera {
            id,
            model,
            width,
            height,
            params,
        };
        insert(&mut out, cam, |m| ParseError::at(line, m))?;
    }
    Ok(out)
}

/// Parses `cameras.bin`.
pub fn parse_cameras_bin(data: &[u8]) -> Result<BTreeMap<u32, ColmapCamera>, ParseError> {
    let mut b = Bytes::new(data);
    // The smallest record: SIMPLE_PINHOLE, 4 + 4 + 8 + 8 + 3·8 bytes.
    let n = b.count("the number of cameras", 48)?;
    let mut out = BTreeMap::new();
    for k in 0..n {
        let start = b.pos();
        let what = |s: &str| format!("{s} of camera {} of {n}", k + 1);
        let id = b.u32(&what("the id"))?;
        let model_id = b.i32(&what("the model id"))?;
        let model = CameraModel::from_id(model_id).ok_or_else(|| {
            ParseError::new(format!(
                "at byte {}: camera {id} has model id {model_id}: expected 0..=11 ({})",
                start + 4,
                CameraModel::all_names()
            ))
        })?;
        let width = b.u64(&what("the width"))?;
        let height = b.u64(&what("the height"))?;
        let np = model.num_params();
        let params = (0..np)
            .map(|i| b.f64(&what(&format!("{model} parameter {} of {np}", i + 1))))
            .collect::<Result<Vec<_>, _>>()?;
        let cam = ColmapCamera {
            id,
            model,
            width,
            height,
            params,
        };
        insert(&mut out, cam, |m| {
            ParseError::new(format!("at byte {start}: {m}"))
        })?;
    }
    b.expect_end(n, "cameras")?;
    Ok(out)
}

/// The text of a `cameras.txt`: COLMAP's header comment, then one line per camera in id order,
/// floats in shortest round-trip form, so that [`parse_cameras_txt`] reads back the same bits.
/// Each camera must have `model.num_params()` parameters and a positive size, as the parsers
/// guarantee; otherwise the text is written all the same and will not read back.
pub fn format_cameras_txt(cameras: &BTreeMap<u32, ColmapCamera>) -> String {
    let mut s = String::from(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    // Writing into a String cannot fail.
    let _ = writeln!(s, "# Number of cameras: {}", cameras.len());
    for cam in cameras.values() {
        let _ = write!(
            s,
            "{} {} {} {}",
            cam.id,
            cam.model.name(),
            cam.width,
            cam.height
        );
        for p in &cam.params {
            let _ = write!(s, " {p}");
        }
        s.push('\n');
    }
    s
}

/// The bytes of a `cameras.bin`, cameras in id order (the layout is in the module docs); what
/// [`parse_cameras_bin`] reads back bit for bit, with the same requirements as
/// [`format_cameras_txt`].
pub fn encode_cameras_bin(cameras: &BTreeMap<u32, ColmapCamera>) -> Vec<u8> {
    let mut d = (cameras.len() as u64).to_le_bytes().to_vec();
    for cam in cameras.values() {
        d.extend(cam.id.to_le_bytes());
        d.extend(cam.model.id().to_le_bytes());
        d.extend(cam.width.to_le_bytes());
        d.extend(cam.height.to_le_bytes());
        for p in &cam.params {
            d.extend(p.to_le_bytes());
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_text_with_comments_and_multiple_models() {
        let text = "# Camera list\r\n# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n\n\
                    3 PINHOLE 640 480 500 510 320.5 240.5\n\
                    7 SIMPLE_PINHOLE 100 80 90 50 40\n";
        let cams = parse_cameras_txt(text).unwrap();
        assert_eq!(cams.len(), 2);
        assert_eq!(cams[&3].params, vec![500.0, 510.0, 320.5, 240.5]);
        assert_eq!(cams[&7].model, CameraModel::SimplePinhole);
        assert_eq!((cams[&7].width, cams[&7].height), (100, 80));
    }

    #[test]
    fn text_errors_name_the_line_and_what_was_expected() {
        let e = parse_cameras_txt("# c\n1 PINHOLE 640 480 500 510 320\n").unwrap_err();
        assert_eq!(e.line, Some(2));
        assert!(e.message.contains("PINHOLE parameter 4 of 4"), "{e}");
        assert!(e.message.contains("end of line"), "{e}");
        let e = parse_cameras_txt("1 PINHOLE 640 480 500 5x0 320 240\n").unwrap_err();
        assert_eq!(e.line, Some(1));
        assert!(e.message.contains("found '5x0'"), "{e}");
        let e = parse_cameras_txt("1 PINHOL 640 480 500 510 320 240\n").unwrap_err();
        assert!(e.message.contains("expected a camera model"), "{e}");
        let e = parse_cameras_txt("1 PINHOLE 640 480 1 2 3 4 5\n").unwrap_err();
        assert!(e.message.contains("found more"), "{e}");
        let e = parse_cameras_txt("1 SIMPLE_PINHOLE 6 4 1 2 3\n\n1 SIMPLE_PINHOLE 6 4 1 2 3\n")
            .unwrap_err();
        assert_eq!(e.line, Some(3));
        assert!(e.message.contains("listed twice"), "{e}");
        let e = parse_cameras_txt("1 SIMPLE_PINHOLE 0 4 1 2 3\n").unwrap_err();
        assert!(e.message.contains("positive width"), "{e}");
        let e = parse_cameras_txt("1 SIMPLE_PINHOLE 6 4 nan 2 3\n").unwrap_err();
        assert!(e.message.contains("finite"), "{e}");
    }

    #[test]
    fn binary_round_trip_and_truncation() {
        let mut data = 1u64.to_le_bytes().to_vec();
        data.extend(5u32.to_le_bytes());
        data.extend(1i32.to_le_bytes());
        data.extend(64u64.to_le_bytes());
        data.extend(48u64.to_le_bytes());
        for v in [50.0f64, 51.0, 32.0, 24.0] {
            data.extend(v.to_le_bytes());
        }
        let cams = parse_cameras_bin(&data).unwrap();
        assert_eq!(cams[&5].model, CameraModel::Pinhole);
        assert_eq!(cams[&5].params, vec![50.0, 51.0, 32.0, 24.0]);
        for cut in 0..data.len() {
            assert!(parse_cameras_bin(&data[..cut]).is_err(), "cut at {cut}");
        }
        let mut extra = data.clone();
        extra.push(0);
        assert!(
            parse_cameras_bin(&extra)
                .unwrap_err()
                .message
                .contains("1 more bytes")
        );
        let mut bad = data.clone();
        bad[12] = 99;
        let e = parse_cameras_bin(&bad).unwrap_err();
        assert!(e.message.contains("model id 99"), "{e}");
        assert_eq!(encode_cameras_bin(&cams), data);
    }

    #[test]
    fn writers_round_trip_bit_for_bit() {
        let text = "3 PINHOLE 640 480 500 510.25 -0 1e-300\n\
                    7 OPENCV 100 80 90 91 50 40 0.1 -0.2 1e300 2.5e-10\n";
        let cams = parse_cameras_txt(text).unwrap();
        let written = format_cameras_txt(&cams);
        assert!(written.starts_with("# Camera list"), "{written}");
        let back = parse_cameras_txt(&written).unwrap();
        assert_eq!(back, cams);
        assert!(back[&3].params[2].is_sign_negative());
        assert_eq!(parse_cameras_bin(&encode_cameras_bin(&cams)).unwrap(), cams);
    }
}
