//! PFM (portable float map): the depth-map format of the MVSNet family.
//!
//! Header: `Pf` (one channel) or `PF` (three), `W H`, then a scale whose sign gives the byte
//! order (negative = little endian), each separated by whitespace and the last by exactly one
//! whitespace byte; then `W·H·C` float32 values, rows stored **bottom to top**.

use crate::{IoError, ParseError, write_atomic};
use awmvs_core::{DepthMap, Grid};
use std::io::Read;
use std::path::Path;

/// A decoded PFM, rows top to bottom.
#[derive(Debug, Clone, PartialEq)]
pub enum PfmImage {
    Gray(Grid<f32>),
    Rgb(Grid<[f32; 3]>),
}

impl PfmImage {
    /// `(width, height)`.
    pub fn dims(&self) -> (usize, usize) {
        match self {
            Self::Gray(g) => g.dims(),
            Self::Rgb(g) => g.dims(),
        }
    }
}

/// The parsed header: channels, size, byte order, and where the data starts.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Header {
    channels: usize,
    width: usize,
    height: usize,
    little_endian: bool,
    data_offset: usize,
}

/// The longest header token we accept; keeps fuzzed input from making huge messages.
const MAX_TOKEN: usize = 64;

fn next_token<'a>(bytes: &'a [u8], pos: &mut usize, what: &str) -> Result<&'a str, ParseError> {
    while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    let start = *pos;
    while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() && *pos - start <= MAX_TOKEN {
        *pos += 1;
    }
    if start == *pos {
        return Err(ParseError::new(format!(
            "header: expected {what}, found the end of the file"
        )));
    }
    std::str::from_utf8(&bytes[start..*pos])
        .map_err(|_| ParseError::new(format!("header: expected {what}, found non-text bytes")))
}

fn parse_header(bytes: &[u8]) -> Result<Header, ParseError> {
    let mut pos = 0;
    let magic = next_token(bytes, &mut pos, "'Pf' or 'PF'")?;
    let channels = match magic {
        "Pf" => 1,
        "PF" => 3,
        other => {
            return Err(ParseError::new(format!(
                "header: expected 'Pf' (grey) or 'PF' (colour), found '{}'",
                crate::cam::shorten(other)
            )));
        }
    };
    let mut dim = |what: &str| -> Result<usize, ParseError> {
        let t = next_token(bytes, &mut pos, what)?;
        match t.parse::<usize>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(ParseError::new(format!(
                "header: expected {what} (a positive integer), found '{}'",
                crate::cam::shorten(t)
            ))),
        }
    };
    let width = dim("the width")?;
    let height = dim("the height")?;
    let t = next_token(bytes, &mut pos, "the scale")?;
    let scale: f64 = t.parse().unwrap_or(f64::NAN);
    if !scale.is_finite() || scale == 0.0 {
        return Err(ParseError::new(format!(
            "header: expected a non-zero scale (negative = little endian), found '{}'",
            crate::cam::shorten(t)
        )));
    }
    // Exactly one whitespace byte ends the header; the data may itself start with 0x0a or 0x20.
    match bytes.get(pos) {
        Some(b) if b.is_ascii_whitespace() => pos += 1,
        _ => {
            return Err(ParseError::new(
                "header: expected a whitespace byte after the scale, found the end of the file",
            ));
        }
    }
    Ok(Header {
        channels,
        width,
        height,
        little_endian: scale < 0.0,
        data_offset: pos,
    })
}

/// Parses a whole PFM file. Sizes are checked against the data length before anything is
/// allocated, so a header claiming 10⁹×10⁹ pixels costs nothing.
pub fn parse_pfm(bytes: &[u8]) -> Result<PfmImage, ParseError> {
    let h = parse_header(bytes)?;
    let values = h
        .width
        .checked_mul(h.height)
        .and_then(|n| n.checked_mul(h.channels));
    let expected = values.and_then(|n| n.checked_mul(4));
    let mut data = &bytes[h.data_offset..];
    // Tolerate a CRLF after the scale (a text-mode writer), but only when the size says so.
    if let (Some(exp), Some(b'\n')) = (expected, data.first())
        && bytes[h.data_offset - 1] == b'\r'
        && data.len() == exp + 1
    {
        data = &data[1..];
    }
    let (Some(values), Some(expected)) = (values, expected) else {
        return Err(ParseError::new(format!(
            "header: {}x{}x{} floats do not fit in memory",
            h.width, h.height, h.channels
        )));
    };
    if data.len() != expected {
        let what = if data.len() < expected {
            "truncated"
        } else {
            "too long"
        };
        return Err(ParseError::new(format!(
            "{what} data: a {}x{} {} PFM needs {expected} bytes after the header, found {}",
            h.width,
            h.height,
            if h.channels == 1 { "grey" } else { "colour" },
            data.len()
        )));
    }
    let decode = |c: &[u8]| {
        let b = [c[0], c[1], c[2], c[3]];
        if h.little_endian {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }
    };
    let mut floats = Vec::with_capacity(values);
    // File row i is image row H-1-i: walk the file rows from the last.
    let row_bytes = h.width * h.channels * 4;
    for row in data.chunks_exact(row_bytes).rev() {
        floats.extend(row.chunks_exact(4).map(decode));
    }
    let bad = || ParseError::new("internal error: raster size mismatch");
    Ok(if h.channels == 1 {
        PfmImage::Gray(Grid::from_vec(h.width, h.height, floats).ok_or_else(bad)?)
    } else {
        let px = floats.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        PfmImage::Rgb(Grid::from_vec(h.width, h.height, px).ok_or_else(bad)?)
    })
}

/// Reads a PFM file.
pub fn read_pfm(path: &Path) -> Result<PfmImage, IoError> {
    let bytes = crate::error::read_bytes(path)?;
    parse_pfm(&bytes).map_err(|e| IoError::parse(path, e))
}

/// Reads a single-channel PFM as a depth map; a colour PFM is refused (it is not a depth map).
pub fn read_depth_pfm(path: &Path) -> Result<DepthMap, IoError> {
    match read_pfm(path)? {
        PfmImage::Gray(g) => Ok(g),
        PfmImage::Rgb(g) => Err(IoError::invalid(
            path,
            format!(
                "expected a single-channel ('Pf') depth map, found a {}x{} colour ('PF') PFM",
                g.width(),
                g.height()
            ),
        )),
    }
}

/// `(width, height)` of a PFM from its header only (reads at most 4 KiB).
pub fn pfm_dims(path: &Path) -> Result<(usize, usize), IoError> {
    let mut head = Vec::with_capacity(4096);
    std::fs::File::open(path)
        .and_then(|f| f.take(4096).read_to_end(&mut head))
        .map_err(|e| IoError::io(path, e))?;
    let h = parse_header(&head).map_err(|e| IoError::parse(path, e))?;
    Ok((h.width, h.height))
}

/// Encodes a PFM (scale `-1` for little endian, `1` for big endian).
pub fn encode_pfm(image: &PfmImage, big_endian: bool) -> Vec<u8> {
    let (w, h) = image.dims();
    let (magic, channels) = match image {
        PfmImage::Gray(_) => ("Pf", 1),
        PfmImage::Rgb(_) => ("PF", 3),
    };
    let scale = if big_endian { "1" } else { "-1" };
    let mut out = format!("{magic}\n{w} {h}\n{scale}\n").into_bytes();
    out.reserve(w * h * channels * 4);
    let mut put = |v: f32| {
        out.extend_from_slice(&if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    for r in (0..h).rev() {
        match image {
            PfmImage::Gray(g) => g.row(r).iter().for_each(|&v| put(v)),
            PfmImage::Rgb(g) => g.row(r).iter().flatten().for_each(|&v| put(v)),
        }
    }
    out
}

/// Writes a depth map as a little-endian grey PFM, atomically.
pub fn write_pfm(path: &Path, depth: &DepthMap) -> Result<(), IoError> {
    let bytes = encode_pfm(&PfmImage::Gray(depth.clone()), false);
    write_atomic(path, |w| w.write_all(&bytes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn flips_rows_little_endian_by_hand() {
        // 2x2, file rows bottom to top: bottom row (1, 2), top row (3, 4).
        let mut f = b"Pf\n2 2\n-1.000000\n".to_vec();
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            f.extend_from_slice(&v.to_le_bytes());
        }
        let PfmImage::Gray(g) = parse_pfm(&f).unwrap() else {
            panic!("not gray")
        };
        assert_eq!(g.dims(), (2, 2));
        assert_eq!(g.data(), &[3.0, 4.0, 1.0, 2.0]);
        assert_eq!(*g.at(0, 1), 1.0);
        // And encoding writes the very same bytes (modulo the scale text).
        let enc = encode_pfm(&PfmImage::Gray(g), false);
        assert_eq!(&enc[..], [b"Pf\n2 2\n-1\n".as_slice(), &f[17..]].concat());
    }

    #[test]
    fn colour_big_endian_by_hand_with_odd_whitespace() {
        // 1x2 colour, big endian, header tokens separated by tabs and spaces.
        let mut f = b"PF \t1\n  2\r\n1.0\n".to_vec();
        for v in [0.5f32, 1.5, 2.5, -7.0, 8.0, 9.25] {
            f.extend_from_slice(&v.to_be_bytes());
        }
        let PfmImage::Rgb(g) = parse_pfm(&f).unwrap() else {
            panic!("not rgb")
        };
        assert_eq!(g.dims(), (1, 2));
        assert_eq!(*g.at(0, 0), [-7.0, 8.0, 9.25]);
        assert_eq!(*g.at(0, 1), [0.5, 1.5, 2.5]);
    }

    #[test]
    fn crlf_after_scale_is_tolerated() {
        let mut f = b"Pf\r\n1 1\r\n-1\r\n".to_vec();
        f.extend_from_slice(&3.5f32.to_le_bytes());
        assert_eq!(
            parse_pfm(&f).unwrap(),
            PfmImage::Gray(Grid::filled(1, 1, 3.5))
        );
    }

    #[test]
    fn truncated_data_says_expected_and_found() {
        let mut f = b"Pf\n4 3\n-1\n".to_vec();
        f.extend_from_slice(&[0u8; 40]);
        let e = parse_pfm(&f).unwrap_err();
        assert_eq!(e.line, None);
        assert_eq!(
            e.message,
            "truncated data: a 4x3 grey PFM needs 48 bytes after the header, found 40"
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("depth_map_0003.pfm");
        std::fs::write(&p, &f).unwrap();
        let e = read_depth_pfm(&p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: truncated data", p.display())),
            "{e}"
        );
        assert!(e.contains("48 bytes") && e.contains("found 40"), "{e}");
    }

    #[test]
    fn absurd_sizes_do_not_allocate() {
        let e = parse_pfm(b"Pf\n4000000000 4000000000\n-1\n\0\0\0\0").unwrap_err();
        assert!(
            e.message.contains("needs 64000000000000000000") || e.message.contains("do not fit"),
            "{e}"
        );
        let e = parse_pfm(b"PF\n18446744073709551615 18446744073709551615\n-1\n").unwrap_err();
        assert!(e.message.contains("do not fit"), "{e}");
    }

    #[test]
    fn bad_headers() {
        for (bytes, needle) in [
            (
                &b"P6\n1 1\n-1\n"[..],
                "'Pf' (grey) or 'PF' (colour), found 'P6'",
            ),
            (b"Pf\n0 1\n-1\n", "width (a positive integer), found '0'"),
            (b"Pf\n1 x\n-1\n", "height"),
            (b"Pf\n1 1\n0\n", "non-zero scale"),
            (b"Pf\n1 1\nnan\n", "non-zero scale"),
            (b"Pf\n1 1\n-1", "whitespace byte after the scale"),
            (b"", "found the end of the file"),
        ] {
            let e = parse_pfm(bytes).unwrap_err();
            assert!(e.message.contains(needle), "{e} lacks {needle}");
        }
        let mut long = b"Pf\n1 1\n-1\n".to_vec();
        long.extend_from_slice(&[0; 8]);
        assert!(
            parse_pfm(&long)
                .unwrap_err()
                .message
                .starts_with("too long data")
        );
    }

    #[test]
    fn depth_reader_refuses_colour_and_reads_dims() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.pfm");
        let img = PfmImage::Rgb(Grid::filled(3, 2, [1.0, 2.0, 3.0]));
        std::fs::write(&p, encode_pfm(&img, true)).unwrap();
        assert_eq!(read_pfm(&p).unwrap(), img);
        let e = read_depth_pfm(&p).unwrap_err().to_string();
        assert!(e.contains("expected a single-channel"), "{e}");
        assert_eq!(pfm_dims(&p).unwrap(), (3, 2));

        let d = DepthMap::from_fn(5, 4, |c, r| (c * 10 + r) as f32);
        let q = dir.path().join("d/x.pfm");
        write_pfm(&q, &d).unwrap();
        assert_eq!(read_depth_pfm(&q).unwrap(), d);
        assert!(std::fs::read(&q).unwrap().starts_with(b"Pf\n5 4\n-1\n"));
    }

    fn bits_gray(g: &Grid<f32>) -> Vec<u32> {
        g.data().iter().map(|v| v.to_bits()).collect()
    }

    proptest! {
        #[test]
        fn gray_round_trip_is_bit_exact(w in 1usize..7, h in 1usize..7, seed in prop::collection::vec(any::<u32>(), 49), be: bool) {
            let g = Grid::from_fn(w, h, |c, r| f32::from_bits(seed[r * 7 + c]));
            let back = parse_pfm(&encode_pfm(&PfmImage::Gray(g.clone()), be)).unwrap();
            let PfmImage::Gray(b) = back else { return Err(TestCaseError::fail("not gray")) };
            prop_assert_eq!(b.dims(), (w, h));
            prop_assert_eq!(bits_gray(&b), bits_gray(&g));
        }

        #[test]
        fn rgb_round_trip_is_bit_exact(w in 1usize..6, h in 1usize..6, seed in prop::collection::vec(any::<u32>(), 75), be: bool) {
            let g = Grid::from_fn(w, h, |c, r| {
                let i = 3 * (r * 5 + c);
                [f32::from_bits(seed[i]), f32::from_bits(seed[i + 1]), f32::from_bits(seed[i + 2])]
            });
            let back = parse_pfm(&encode_pfm(&PfmImage::Rgb(g.clone()), be)).unwrap();
            let PfmImage::Rgb(b) = back else { return Err(TestCaseError::fail("not rgb")) };
            let flat = |g: &Grid<[f32; 3]>| g.data().iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(b.dims(), (w, h));
            prop_assert_eq!(flat(&b), flat(&g));
        }

        #[test]
        fn garbage_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..64), prefix in "(Pf|PF)[ \\n]{1,2}[0-9]{0,3} [0-9]{0,3}\\n-?[0-9.]{0,3}[\\r\\n ]") {
            let _ = parse_pfm(&bytes);
            let _ = parse_pfm(&[prefix.as_bytes(), &bytes].concat());
        }
    }
}
