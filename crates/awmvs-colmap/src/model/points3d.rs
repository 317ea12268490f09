//! `points3D.txt` / `points3D.bin`: triangulated points and their tracks.
//!
//! ```text
//! # POINT3D_ID X Y Z R G B ERROR TRACK[] as (IMAGE_ID, POINT2D_IDX)
//! 4417 0.31 -1.2 5.5 200 180 170 0.62 1 0 7 12
//! ```
//! Binary: `u64` count, then per point `u64` id, 3 `f64`, 3 `u8`, `f64` error, `u64` track
//! length and per element `u32` image id, `u32` keypoint index.
//!
//! [`format_points3d_txt`] and [`encode_points3d_bin`] write points back so that the parsers
//! read the same [`ColmapPoint3D`]s, which is what the round-trip checks need.
//! [`ColmapPoint3D`] keeps the track's length but not its elements, so the writers make every
//! element `(0, 0)` (image 0, keypoint 0): the files read back to the same points, but are not
//! models to continue in COLMAP.

use super::{Bytes, ColmapPoint3D, data_lines, parse_f64, parse_num};
use awmvs_io::ParseError;
use std::collections::HashMap;
use std::fmt::Write as _;

fn insert(
    out: &mut HashMap<u64, ColmapPoint3D>,
    p: ColmapPoint3D,
    err: impl Fn(String) -> ParseError,
) -> Result<(), ParseError> {
    if out.insert(p.id, p).is_some() {
        return Err(err(format!("3-D point {} is listed twice", p.id)));
    }
    Ok(())
}

/// Parses `points3D.txt`.
pub fn parse_points3d_txt(text: &str) -> Result<HashMap<u64, ColmapPoint3D>, ParseError> {
    let mut out = HashMap::new();
    for (line, l) in data_lines(text) {
        let mut t = l.split_whitespace();
        let id: u64 = parse_num(t.next(), line, "POINT3D_ID (an integer)")?;
        let mut xyz = [0.0; 3];
        for (v, what) in xyz.iter_mut().zip(["X", "Y", "Z"]) {
            *v = parse_f64(t.next(), line, what)?;
        }
        let mut rgb = [0u8; 3];
        for (v, what) in rgb.iter_mut().zip(["R", "G", "B"]) {
            *v = parse_num(t.next(), line, &format!("{what} (an integer 0-255)"))?;
        }
        let error = parse_f64(t.next(), line, "ERROR")?;
        let track: Vec<&str> = t.collect();
        if !track.len().is_multiple_of(2) {
            return Err(ParseError::at(
                line,
                format!(
                    "expected TRACK as pairs IMAGE_ID POINT2D_IDX, found {} numbers (odd)",
                    track.len()
                ),
            ));
        }
        for (k, pair) in track.chunks_exact(2).enumerate() {
            parse_num::<u32>(
                Some(pair[0]),
                line,
                &format!("IMAGE_ID of track element {} (an integer)", k + 1),
            )?;
            parse_num::<u32>(
                Some(pair[1]),
                line,
                &format!("POINT2D_IDX of track element {} (an integer)", k + 1),
            )?;
        }
        let p = ColmapPoint3D {
            id,
            xyz,
            rgb,
            error,
            track_len: track.len() / 2,
        };
        insert(&mut out, p, |m| ParseError::at(line, m))?;
    }
    Ok(out)
}

/// Parses `points3D.bin`.
pub fn parse_points3d_bin(data: &[u8]) -> Result<HashMap<u64, ColmapPoint3D>, ParseError> {
    let mut b = Bytes::new(data);
    let n = b.count("the number of 3-D points", 8 + 24 + 3 + 8 + 8)?;
    let mut out = HashMap::with_capacity(n);
    for k in 0..n {
        let start = b.pos();
        let what = |s: &str| format!("{s} of 3-D point {} of {n}", k + 1);
        let id = b.u64(&what("the id"))?;
        let mut xyz = [0.0; 3];
        for (v, c) in xyz.iter_mut().zip(["x", "y", "z"]) {
            *v = b.f64(&what(c))?;
        }
        let mut rgb = [0u8; 3];
        for (v, c) in rgb.iter_mut().zip(["red", "green", "blue"]) {
            *v = b.u8(&what(c))?;
        }
        let error = b.f64(&what("the reprojection error"))?;
        let track_len = b.count(&what("the track length"), 8)?;
        for i in 0..track_len {
            b.u32(&what(&format!("the image id of track element {}", i + 1)))?;
            b.u32(&what(&format!(
                "the keypoint index of track element {}",
                i + 1
            )))?;
        }
        let p = ColmapPoint3D {
            id,
            xyz,
            rgb,
            error,
            track_len,
        };
        insert(&mut out, p, |m| {
            ParseError::new(format!("at byte {start}: {m}"))
        })?;
    }
    b.expect_end(n, "3-D points")?;
    Ok(out)
}

/// The points in id order, for deterministic output.
fn sorted(points: &HashMap<u64, ColmapPoint3D>) -> Vec<&ColmapPoint3D> {
    let mut v: Vec<&ColmapPoint3D> = points.values().collect();
    v.sort_by_key(|p| p.id);
    v
}

/// The text of a `points3D.txt`: COLMAP's header comment, then one line per point in id order
/// (floats in shortest round-trip form, track elements as the module docs say), so that
/// [`parse_points3d_txt`] reads back the same points bit for bit. The map's keys are not
/// written: each point is written under its own `id`, as the parsers key them.
pub fn format_points3d_txt(points: &HashMap<u64, ColmapPoint3D>) -> String {
    let mut s = String::from(
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    // Writing into a String cannot fail.
    let _ = writeln!(s, "# Number of points: {}", points.len());
    for p in sorted(points) {
        let [x, y, z] = p.xyz;
        let [r, g, b] = p.rgb;
        let _ = write!(s, "{} {x} {y} {z} {r} {g} {b} {}", p.id, p.error);
        for _ in 0..p.track_len {
            s.push_str(" 0 0");
        }
        s.push('\n');
    }
    s
}

/// The bytes of a `points3D.bin`, points in id order (the layout is in the module docs, track
/// elements as they say), which [`parse_points3d_bin`] reads back bit for bit.
pub fn encode_points3d_bin(points: &HashMap<u64, ColmapPoint3D>) -> Vec<u8> {
    let mut d = (points.len() as u64).to_le_bytes().to_vec();
    for p in sorted(points) {
        d.extend(p.id.to_le_bytes());
        for v in p.xyz {
            d.extend(v.to_le_bytes());
        }
        d.extend(p.rgb);
        d.extend(p.error.to_le_bytes());
        d.extend((p.track_len as u64).to_le_bytes());
        for _ in 0..p.track_len {
            d.extend([0u8; 8]);
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_text_and_names_bad_lines() {
        let text = "# 3D point list\n# Number of points: 2\n\
                    4417 0.25 -1.5 5 200 180 170 0.62 1 0 7 12\n\
                    3 1 2 3 0 0 0 0\n";
        let pts = parse_points3d_txt(text).unwrap();
        assert_eq!(pts[&4417].xyz, [0.25, -1.5, 5.0]);
        assert_eq!(pts[&4417].rgb, [200, 180, 170]);
        assert_eq!(pts[&4417].track_len, 2);
        assert_eq!(pts[&3].track_len, 0);
        let e = parse_points3d_txt(&text.replace(" 7 12", " 7")).unwrap_err();
        assert_eq!(e.line, Some(3));
        assert!(e.message.contains("odd"), "{e}");
        let e = parse_points3d_txt(&text.replace("200 180", "256 180")).unwrap_err();
        assert!(e.message.contains("R (an integer 0-255)"), "{e}");
        let e = parse_points3d_txt("7 1 2\n").unwrap_err();
        assert!(e.message.contains("a number (Z), found end of line"), "{e}");
    }

    #[test]
    fn binary_parses_and_every_truncation_is_an_error() {
        let mut data = 1u64.to_le_bytes().to_vec();
        data.extend(9u64.to_le_bytes());
        for v in [1.0f64, 2.0, 3.0] {
            data.extend(v.to_le_bytes());
        }
        data.extend([10u8, 20, 30]);
        data.extend(0.5f64.to_le_bytes());
        data.extend(2u64.to_le_bytes());
        for v in [1u32, 0, 4, 8] {
            data.extend(v.to_le_bytes());
        }
        let pts = parse_points3d_bin(&data).unwrap();
        assert_eq!(pts[&9].xyz, [1.0, 2.0, 3.0]);
        assert_eq!(pts[&9].rgb, [10, 20, 30]);
        assert_eq!(pts[&9].track_len, 2);
        for cut in 0..data.len() {
            assert!(parse_points3d_bin(&data[..cut]).is_err(), "cut at {cut}");
        }
        let mut nan = data.clone();
        nan[16..24].copy_from_slice(&f64::NAN.to_le_bytes());
        let e = parse_points3d_bin(&nan).unwrap_err();
        assert!(
            e.message.contains("finite number (x of 3-D point 1 of 1)"),
            "{e}"
        );
    }

    #[test]
    fn writers_round_trip_bit_for_bit() {
        let text = "4417 0.25 -1.5 5e-320 200 180 170 0.62 1 0 7 12\n\
                    3 1e300 -0 3 0 0 0 0\n";
        let pts = parse_points3d_txt(text).unwrap();
        let written = format_points3d_txt(&pts);
        // In id order, the track as placeholders of its length.
        assert!(written.contains("\n3 1000"), "{written}");
        assert!(written.ends_with(" 0.62 0 0 0 0\n"), "{written}");
        let back = parse_points3d_txt(&written).unwrap();
        assert_eq!(back, pts);
        assert!(back[&3].xyz[1].is_sign_negative());
        assert_eq!(parse_points3d_bin(&encode_points3d_bin(&pts)).unwrap(), pts);
    }
}
