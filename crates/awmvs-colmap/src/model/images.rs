//! `images.txt` / `images.bin`: registered images, their poses and observed 3-D points.
//!
//! ```text
//! # IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME
//! # POINTS2D[] as (X, Y, POINT3D_ID)
//! 1 0.99 0.01 0.02 0.03 -1.2 0.3 4.5 1 dir/IMG 0001.jpg
//! 1520.3 870.1 -1 1533.0 902.7 4417
//! ```
//! Two lines per image; the second may be empty (no keypoints) and is required anyway, as
//! COLMAP always writes it. The name is the rest of the first line after `CAMERA_ID`, so names
//! with spaces survive (COLMAP's own reader would cut them). Binary: `u64` count, then per image
//! `u32` id, 4+3 `f64`, `u32` camera id, the NUL-terminated name, `u64` number of keypoints and
//! per keypoint `f64` x, `f64` y, `u64` point id (`u64::MAX`, i.e. -1, for none). Text may
//! write none as `-1` or as `18446744073709551615` (`u64::MAX`), so that a value means the same
//! in both formats.
//!
//! [`format_images_txt`] and [`encode_images_bin`] write a model back so that the parsers read
//! the same [`ColmapImage`]s, which is what the round-trip checks need. [`ColmapImage`] keeps no
//! keypoint coordinates and not which keypoints are unobserved, so the writers put every
//! keypoint at (0, 0), the observed ones first (in order) and the unobserved ones (-1) after
//! them: the files read back to the same images, but are not models to continue in COLMAP.

use super::{Bytes, ColmapImage, parse_f64, parse_num, shorten};
use awmvs_io::ParseError;
use std::collections::BTreeMap;
use std::fmt::Write as _;

const NO_POINT: u64 = u64::MAX;

/// The first `n` whitespace-separated tokens and the trimmed rest of the line.
fn split_head(line: &str, n: usize) -> (Vec<&str>, &str) {
    let mut tokens = Vec::with_capacity(n);
    let mut rest = line.trim_start();
    while tokens.len() < n && !rest.is_empty() {
        let end = rest.find(char::is_whitespace).unwrap_or(rest.len());
        tokens.push(&rest[..end]);
        rest = rest[end..].trim_start();
    }
    (tokens, rest.trim_end())
}

fn insert(
    out: &mut BTreeMap<u32, ColmapImage>,
    image: ColmapImage,
    err: impl Fn(String) -> ParseError,
) -> Result<(), ParseError> {
    if image.name.is_empty() {
        return Err(err(format!("image {} has an empty NAME", image.id)));
    }
    let id = image.id;
    if out.insert(id, image).is_some() {
        return Err(err(format!("image {id} is listed twice")));
    }
    Ok(())
}

/// Parses `images.txt`.
pub fn parse_images_txt(text: &str) -> Result<BTreeMap<u32, ColmapImage>, ParseError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let mut out = BTreeMap::new();
    while let Some((line, l)) = lines.next() {
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let (head, name) = split_head(l, 9);
        let mut t = head.iter().copied();
        let id: u32 = parse_num(t.next(), line, "IMAGE_ID (an integer)")?;
        let mut q = [0.0; 4];
        for (v, what) in q.iter_mut().zip(["QW", "QX", "QY", "QZ"]) {
            *v = parse_f64(t.next(), line, what)?;
        }
        let mut tv = [0.0; 3];
        for (v, what) in tv.iter_mut().zip(["TX", "TY", "TZ"]) {
            *v = parse_f64(t.next(), line, what)?;
        }
        let camera_id: u32 = parse_num(t.next(), line, "CAMERA_ID (an integer)")?;
        if name.is_empty() {
            return Err(ParseError::at(
                line,
                "expected NAME after CAMERA_ID, found end of line",
            ));
        }
        if name.contains('\0') {
            // No file name holds one, and images.bin could not: it ends the name there.
            return Err(ParseError::at(
                line,
                format!(
                    "expected NAME of image {id} as a file name, found a NUL character in '{}'",
                    shorten(&name.replace('\0', "\\0"))
                ),
            ));
        }
        let Some((pline, points)) = lines.next() else {
            return Err(ParseError::at(
                line + 1,
                format!(
                    "expected the POINTS2D line (X Y POINT3D_ID ...) of image {id}, found end of file"
                ),
            ));
        };
        let tokens: Vec<&str> = points.split_whitespace().collect();
        if !tokens.len().is_multiple_of(3) {
            return Err(ParseError::at(
                pline,
                format!(
                    "expected POINTS2D of image {id} as triples X Y POINT3D_ID, found {} numbers (not a multiple of 3)",
                    tokens.len()
                ),
            ));
        }
        let mut point3d_ids = Vec::new();
        for (k, c) in tokens.chunks_exact(3).enumerate() {
            parse_f64(Some(c[0]), pline, &format!("X of point {}", k + 1))?;
            parse_f64(Some(c[1]), pline, &format!("Y of point {}", k + 1))?;
            if c[2] == "-1" {
                continue;
            }
            let pid: u64 = parse_num(
                Some(c[2]),
                pline,
                &format!("POINT3D_ID of point {} (an integer or -1)", k + 1),
            )?;
            // COLMAP's "no point" as an unsigned number, as images.bin stores it: also none.
            if pid != NO_POINT {
                point3d_ids.push(pid);
            }
        }
        let image = ColmapImage {
            id,
            qvec: q,
            tvec: tv,
            camera_id,
            name: name.to_string(),
            num_points2d: tokens.len() / 3,
            point3d_ids,
        };
        insert(&mut out, image, |m| ParseError::at(line, m))?;
    }
    Ok(out)
}

/// Parses `images.bin`.
pub fn parse_images_bin(data: &[u8]) -> Result<BTreeMap<u32, ColmapImage>, ParseError> {
    let mut b = Bytes::new(data);
    // The smallest record: id, 7 f64, camera id, a one-byte name + NUL, a zero count.
    let n = b.count("the number of images", 4 + 56 + 4 + 2 + 8)?;
    let mut out = BTreeMap::new();
    for k in 0..n {
        let start = b.pos();
        let what = |s: &str| format!("{s} of image {} of {n}", k + 1);
        let id = b.u32(&what("the id"))?;
        let mut q = [0.0; 4];
        for (v, c) in q.iter_mut().zip(["qw", "qx", "qy", "qz"]) {
            *v = b.f64(&what(c))?;
        }
        let mut tv = [0.0; 3];
        for (v, c) in tv.iter_mut().zip(["tx", "ty", "tz"]) {
            *v = b.f64(&what(c))?;
        }
        let camera_id = b.u32(&what("the camera id"))?;
        let name = b.c_string(&what("the name"))?;
        let np = b.count(&what("the number of 2-D points"), 24)?;
        let mut point3d_ids = Vec::new();
        for i in 0..np {
            b.f64(&what(&format!("x of 2-D point {}", i + 1)))?;
            b.f64(&what(&format!("y of 2-D point {}", i + 1)))?;
            let pid = b.u64(&what(&format!("the 3-D point id of 2-D point {}", i + 1)))?;
            if pid != NO_POINT {
                point3d_ids.push(pid);
            }
        }
        let image = ColmapImage {
            id,
            qvec: q,
            tvec: tv,
            camera_id,
            name: name.clone(),
            num_points2d: np,
            point3d_ids,
        };
        insert(&mut out, image, |m| {
            ParseError::new(format!("at byte {start}: {m} ('{}')", shorten(&name)))
        })?;
    }
    b.expect_end(n, "images")?;
    Ok(out)
}

/// Why `image` cannot be written in text (`text`) or binary form, if it cannot: an empty name,
/// a name the format cannot hold (text: a line break or leading/trailing whitespace, as the
/// name is the trimmed rest of its line; binary: a NUL byte, which ends it), or an observed
/// point id of `u64::MAX` (COLMAP's "no point").
fn unwritable(image: &ColmapImage, text: bool) -> Option<String> {
    let name = &image.name;
    let why = if name.is_empty() {
        "an empty NAME"
    } else if text && name.contains('\n') {
        "a NAME with a line break"
    } else if text && name.trim() != name {
        "a NAME with leading or trailing whitespace"
    } else if !text && name.contains('\0') {
        "a NAME with a NUL byte"
    } else if image.point3d_ids.contains(&NO_POINT) {
        "an observed 3-D point id of 2^64-1 (COLMAP's 'no point')"
    } else {
        return None;
    };
    Some(format!(
        "image {} ('{}') has {why}: cannot write it as {}",
        image.id,
        shorten(name),
        if text { "text" } else { "binary" }
    ))
}

/// `num_points2d` keypoints: the observed point ids in order, then `None` for the rest.
fn keypoints(image: &ColmapImage) -> impl Iterator<Item = Option<u64>> + '_ {
    let unobserved = image.num_points2d.saturating_sub(image.point3d_ids.len());
    image
        .point3d_ids
        .iter()
        .map(|&p| Some(p))
        .chain(std::iter::repeat_n(None, unobserved))
}

/// The text of an `images.txt`: COLMAP's header comment, then two lines per image in id order
/// (floats in shortest round-trip form), keypoints as the module docs say, so that
/// [`parse_images_txt`] reads back the same images bit for bit. An error, naming the image, for
/// an image the text cannot hold: an empty name or one with a line break or leading or trailing
/// whitespace (possible in `images.bin`), or an observed point id of `u64::MAX`.
pub fn format_images_txt(images: &BTreeMap<u32, ColmapImage>) -> Result<String, String> {
    let mut s = String::from(
        "# Image list with two lines of data per image:\n\
         #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
         #   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    // Writing into a String cannot fail.
    let _ = writeln!(s, "# Number of images: {}", images.len());
    for image in images.values() {
        if let Some(why) = unwritable(image, true) {
            return Err(why);
        }
        let _ = write!(s, "{}", image.id);
        for v in image.qvec.iter().chain(&image.tvec) {
            let _ = write!(s, " {v}");
        }
        let _ = writeln!(s, " {} {}", image.camera_id, image.name);
        let points: Vec<String> = keypoints(image)
            .map(|p| match p {
                Some(id) => format!("0 0 {id}"),
                None => "0 0 -1".to_string(),
            })
            .collect();
        s.push_str(&points.join(" "));
        s.push('\n');
    }
    Ok(s)
}

/// The bytes of an `images.bin`, images in id order (the layout is in the module docs,
/// keypoints as they say), which [`parse_images_bin`] reads back bit for bit. An error, naming
/// the image, for an empty name, a name with a NUL byte (which would end it) or an observed
/// point id of `u64::MAX` (which reads back as "no point").
pub fn encode_images_bin(images: &BTreeMap<u32, ColmapImage>) -> Result<Vec<u8>, String> {
    let mut d = (images.len() as u64).to_le_bytes().to_vec();
    for image in images.values() {
        if let Some(why) = unwritable(image, false) {
            return Err(why);
        }
        d.extend(image.id.to_le_bytes());
        for v in image.qvec.iter().chain(&image.tvec) {
            d.extend(v.to_le_bytes());
        }
        d.extend(image.camera_id.to_le_bytes());
        d.extend(image.name.as_bytes());
        d.push(0);
        let n = image.num_points2d.max(image.point3d_ids.len());
        d.extend((n as u64).to_le_bytes());
        for p in keypoints(image) {
            d.extend(0f64.to_le_bytes());
            d.extend(0f64.to_le_bytes());
            d.extend(p.unwrap_or(NO_POINT).to_le_bytes());
        }
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# Image list with two lines of data per image:\n\
        #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
        #   POINTS2D[] as (X, Y, POINT3D_ID)\n\
        # Number of images: 2, mean observations per image: 1\n\
        9 1 0 0 0 0.5 -1 2 3 dir/ünï cödé 01.jpg\n\
        10.5 20.5 -1 11.5 21.5 77 1 2 77\n\
        2 0.5 0.5 0.5 0.5 0 0 0 3 b.png\n\
        \n";

    #[test]
    fn parses_names_with_spaces_and_empty_point_lines() {
        let images = parse_images_txt(TEXT).unwrap();
        assert_eq!(images.len(), 2);
        let a = &images[&9];
        assert_eq!(a.name, "dir/ünï cödé 01.jpg");
        assert_eq!(a.tvec, [0.5, -1.0, 2.0]);
        assert_eq!(a.camera_id, 3);
        assert_eq!(a.num_points2d, 3);
        assert_eq!(a.point3d_ids, vec![77, 77]);
        let b = &images[&2];
        assert_eq!(b.qvec, [0.5; 4]);
        assert!(b.point3d_ids.is_empty());
    }

    #[test]
    fn text_errors_name_the_line() {
        // The POINTS2D line of the last image is missing.
        let cut = TEXT.trim_end_matches('\n').rsplit_once('\n').unwrap().0;
        let cut = format!("{cut}\n{}", "2 0.5 0.5 0.5 0.5 0 0 0 3 b.png");
        let e = parse_images_txt(&cut).unwrap_err();
        assert_eq!(e.line, Some(8), "{e}");
        assert!(e.message.contains("POINTS2D line"), "{e}");
        let e = parse_images_txt(&TEXT.replace("11.5 21.5 77", "11.5 21.5")).unwrap_err();
        assert_eq!(e.line, Some(6), "{e}");
        assert!(e.message.contains("multiple of 3"), "{e}");
        let e = parse_images_txt(&TEXT.replace(" 77 1 2 77", " 77 1 2 x7")).unwrap_err();
        assert!(e.message.contains("POINT3D_ID of point 3"), "{e}");
        let e = parse_images_txt(&TEXT.replace("9 1 0 0 0 0.5", "9 1 0 0 0 O.5")).unwrap_err();
        assert_eq!(e.line, Some(5));
        assert!(e.message.contains("a number (TX), found 'O.5'"), "{e}");
        let e = parse_images_txt("1 1 0 0 0 0 0 0 3\n\n").unwrap_err();
        assert!(e.message.contains("expected NAME"), "{e}");
        // Found by the images_txt fuzzer: images.bin cannot hold it.
        let e = parse_images_txt("\n1 9 0 0 0 1 3 5 1 a\0b\n\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("NUL character in 'a\\0b'"), "{e}");
        // Found by the images_txt fuzzer: u64::MAX is "no point" in images.bin, so here too.
        let images =
            parse_images_txt("9 1 0 0 0 0 0 0 3 a\n5 5 18446744073709551615 1 2 7\n").unwrap();
        assert_eq!(images[&9].point3d_ids, vec![7]);
        assert_eq!(images[&9].num_points2d, 2);
    }

    fn record(id: u32, name: &str, points: &[(f64, f64, u64)]) -> Vec<u8> {
        let mut d = id.to_le_bytes().to_vec();
        for v in [1.0f64, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0] {
            d.extend(v.to_le_bytes());
        }
        d.extend(4u32.to_le_bytes());
        d.extend(name.as_bytes());
        d.push(0);
        d.extend((points.len() as u64).to_le_bytes());
        for &(x, y, p) in points {
            d.extend(x.to_le_bytes());
            d.extend(y.to_le_bytes());
            d.extend(p.to_le_bytes());
        }
        d
    }

    #[test]
    fn binary_parses_and_every_truncation_is_an_error() {
        let mut data = 2u64.to_le_bytes().to_vec();
        data.extend(record(
            5,
            "a b.jpg",
            &[(1.0, 2.0, u64::MAX), (3.0, 4.0, 12)],
        ));
        data.extend(record(1, "c.jpg", &[]));
        let images = parse_images_bin(&data).unwrap();
        assert_eq!(images[&5].name, "a b.jpg");
        assert_eq!(images[&5].point3d_ids, vec![12]);
        assert_eq!(images[&5].tvec, [1.0, 2.0, 3.0]);
        assert_eq!(images[&1].num_points2d, 0);
        for cut in 0..data.len() {
            assert!(parse_images_bin(&data[..cut]).is_err(), "cut at {cut}");
        }
        // A garbled point count is refused before anything is allocated.
        let mut bad = data.clone();
        let at = 8 + 4 + 56 + 4 + "a b.jpg".len() + 1;
        bad[at..at + 8].copy_from_slice(&(1u64 << 60).to_le_bytes());
        let e = parse_images_bin(&bad).unwrap_err();
        assert!(e.message.contains("truncated or garbled"), "{e}");
    }

    #[test]
    fn writers_round_trip_and_refuse_what_the_format_cannot_hold() {
        let images = parse_images_txt(TEXT).unwrap();
        let written = format_images_txt(&images).unwrap();
        assert_eq!(parse_images_txt(&written).unwrap(), images);
        let bytes = encode_images_bin(&images).unwrap();
        assert_eq!(parse_images_bin(&bytes).unwrap(), images);
        // Observed keypoints first, then the unobserved one.
        assert!(written.contains("\n0 0 77 0 0 77 0 0 -1\n"), "{written}");
        let mut odd = images.clone();
        if let Some(image) = odd.get_mut(&2) {
            image.name = " b.png".into();
        }
        let e = format_images_txt(&odd).unwrap_err();
        assert!(
            e.contains("image 2 (' b.png') has a NAME with leading"),
            "{e}"
        );
        assert_eq!(
            parse_images_bin(&encode_images_bin(&odd).unwrap()).unwrap(),
            odd
        );
        if let Some(image) = odd.get_mut(&2) {
            image.name = "b\0.png".into();
        }
        let e = encode_images_bin(&odd).unwrap_err();
        assert!(e.contains("NUL"), "{e}");
    }
}
