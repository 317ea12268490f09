//! MVSNet `cam.txt`: a 4x4 world-to-camera extrinsic, a 3x3 K and a depth line.
//!
//! ```text
//! extrinsic                      line 1
//! r00 r01 r02 t0                 lines 2-5
//! ...
//!                                line 6 (blank)
//! intrinsic                      line 7
//! fx 0 cx                        lines 8-10
//! ...
//!                                line 11 (blank)
//! DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]   line 12
//! ```
//! Line numbers here are 1-based (what an editor shows); the MVSNet README counts from 0 and
//! calls the depth line "line 11". Positions are fixed because every MVSNet-family loader
//! indexes lines directly, so a shifted file would be misread there; we refuse it instead.

use crate::{IoError, ParseError, write_atomic};
use awmvs_core::{Camera, DepthRange, GeometryError};
use std::fmt::Write as _;
use std::path::Path;

/// 1-based line of the depth line.
pub const DEPTH_LINE: usize = 12;

/// How to read a two-value depth line. Never guessed: `425 2.5` (min, interval) and
/// `425 935` (min, max) are both plausible, and guessing wrong silently ruins a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CamFormat {
    /// MVSNet: `DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]`.
    Mvsnet,
    /// PatchmatchNet's unified format: `DEPTH_MIN DEPTH_MAX`.
    PatchmatchMinMax,
}

impl std::str::FromStr for CamFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "mvsnet" => Ok(Self::Mvsnet),
            "patchmatch" | "patchmatch-min-max" | "patchmatch_min_max" | "min-max" | "minmax" => {
                Ok(Self::PatchmatchMinMax)
            }
            other => Err(format!(
                "unknown cam format '{other}': expected 'mvsnet' (DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]) or 'patchmatch' (DEPTH_MIN DEPTH_MAX)"
            )),
        }
    }
}

/// The depth line, kept as written so that writing it back reproduces the file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DepthLine {
    /// `DEPTH_MIN DEPTH_INTERVAL` (MVSNet, 2 values): the number of planes comes from the config.
    MinInterval { min: f64, interval: f64 },
    /// `DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX` (MVSNet, 4 values).
    Full {
        min: f64,
        interval: f64,
        num: usize,
        max: f64,
    },
    /// `DEPTH_MIN DEPTH_MAX` (PatchmatchNet, 2 values).
    MinMax { min: f64, max: f64 },
}

impl DepthLine {
    /// The depth range. `default_num` planes are used for the 2-value MVSNet form
    /// (`max = min + interval·(num − 1)`); the other forms carry their maximum.
    pub fn range(&self, default_num: usize) -> Result<DepthRange, GeometryError> {
        match *self {
            Self::MinInterval { min, interval } => {
                DepthRange::from_min_interval(min, interval, default_num)
            }
            Self::Full { min, max, .. } | Self::MinMax { min, max } => DepthRange::new(min, max),
        }
    }

    pub fn min(&self) -> f64 {
        match *self {
            Self::MinInterval { min, .. } | Self::Full { min, .. } | Self::MinMax { min, .. } => {
                min
            }
        }
    }
}

/// One `cam.txt`: a validated camera and its depth line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MvsCam {
    pub camera: Camera,
    pub depth: DepthLine,
}

/// The lines of a text, 1-based, without line terminators and trailing whitespace.
pub(crate) fn text_lines(text: &str) -> Vec<(usize, &str)> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end()))
        .collect()
}

/// Parses a number, refusing NaN and infinities (they poison every later computation).
pub(crate) fn parse_f64(token: &str, line: usize, what: &str) -> Result<f64, ParseError> {
    let v: f64 = token.parse().map_err(|_| {
        ParseError::at(
            line,
            format!("expected a number ({what}), found '{}'", shorten(token)),
        )
    })?;
    if !v.is_finite() {
        return Err(ParseError::at(
            line,
            format!(
                "expected a finite number ({what}), found '{}'",
                shorten(token)
            ),
        ));
    }
    Ok(v)
}

/// Keeps fuzzed garbage from producing megabyte-long messages.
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

fn numbers<const N: usize>(line: usize, text: &str, what: &str) -> Result<[f64; N], ParseError> {
    let tokens: Vec<&str> = text.split_whitespace().collect();
    if tokens.len() != N {
        return Err(ParseError::at(
            line,
            format!("expected {N} numbers ({what}), found {}", tokens.len()),
        ));
    }
    let mut out = [0.0; N];
    for (o, t) in out.iter_mut().zip(&tokens) {
        *o = parse_f64(t, line, what)?;
    }
    Ok(out)
}

fn get_line<'a>(
    lines: &[(usize, &'a str)],
    line: usize,
    expected: &str,
) -> Result<&'a str, ParseError> {
    lines
        .get(line - 1)
        .map(|&(_, l)| l)
        .ok_or_else(|| ParseError::at(line, format!("unexpected end of file: expected {expected}")))
}

fn expect_keyword(lines: &[(usize, &str)], line: usize, keyword: &str) -> Result<(), ParseError> {
    let l = get_line(lines, line, &format!("'{keyword}'"))?;
    if l.trim().eq_ignore_ascii_case(keyword) {
        Ok(())
    } else {
        Err(ParseError::at(
            line,
            format!("expected '{keyword}', found '{}'", shorten(l.trim())),
        ))
    }
}

fn expect_blank(lines: &[(usize, &str)], line: usize, before: &str) -> Result<(), ParseError> {
    let l = get_line(lines, line, &format!("a blank line before {before}"))?;
    if l.trim().is_empty() {
        Ok(())
    } else {
        Err(ParseError::at(
            line,
            format!(
                "expected a blank line before {before}, found '{}'",
                shorten(l.trim())
            ),
        ))
    }
}

/// A non-negative integer written either as `192` or as `192.000000` (colmap2mvsnet uses `%f`).
fn parse_count(token: &str, line: usize) -> Result<usize, ParseError> {
    if let Ok(n) = token.parse::<usize>() {
        return Ok(n);
    }
    let v = parse_f64(token, line, "DEPTH_NUM")?;
    if v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
        Ok(v as usize)
    } else {
        Err(ParseError::at(
            line,
            format!(
                "expected DEPTH_NUM to be a non-negative integer, found '{}'",
                shorten(token)
            ),
        ))
    }
}

fn parse_depth_line(text: &str, format: CamFormat) -> Result<DepthLine, ParseError> {
    let line = DEPTH_LINE;
    let tokens: Vec<&str> = text.split_whitespace().collect();
    let num = |i: usize, what: &str| parse_f64(tokens[i], line, what);
    match (tokens.len(), format) {
        (2, CamFormat::Mvsnet) => Ok(DepthLine::MinInterval {
            min: num(0, "DEPTH_MIN")?,
            interval: num(1, "DEPTH_INTERVAL")?,
        }),
        (2, CamFormat::PatchmatchMinMax) => Ok(DepthLine::MinMax {
            min: num(0, "DEPTH_MIN")?,
            max: num(1, "DEPTH_MAX")?,
        }),
        // Four values mean the same in both formats (PatchmatchNet reads the first and last).
        (4, _) => Ok(DepthLine::Full {
            min: num(0, "DEPTH_MIN")?,
            interval: num(1, "DEPTH_INTERVAL")?,
            num: parse_count(tokens[2], line)?,
            max: num(3, "DEPTH_MAX")?,
        }),
        (n, CamFormat::Mvsnet) => Err(ParseError::at(
            line,
            format!(
                "expected 2 or 4 numbers (DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]), found {n}"
            ),
        )),
        (n, CamFormat::PatchmatchMinMax) => Err(ParseError::at(
            line,
            format!(
                "expected 2 numbers (DEPTH_MIN DEPTH_MAX) or 4 (DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX), found {n}"
            ),
        )),
    }
}

/// Parses the text of a `cam.txt`. Tolerates CRLF, trailing whitespace and blank lines at the
/// end; everything else (positions, counts, finiteness, a valid camera) is checked.
pub fn parse_cam(text: &str, format: CamFormat) -> Result<MvsCam, ParseError> {
    let lines = text_lines(text);
    expect_keyword(&lines, 1, "extrinsic")?;
    let mut extrinsic = [[0.0; 4]; 4];
    for (i, row) in extrinsic.iter_mut().enumerate() {
        let line = 2 + i;
        let l = get_line(&lines, line, &format!("extrinsic row {} of 4", i + 1))?;
        *row = numbers::<4>(line, l, &format!("extrinsic row {} of 4", i + 1))?;
    }
    expect_blank(&lines, 6, "'intrinsic'")?;
    expect_keyword(&lines, 7, "intrinsic")?;
    let mut k = [[0.0; 3]; 3];
    for (i, row) in k.iter_mut().enumerate() {
        let line = 8 + i;
        let l = get_line(&lines, line, &format!("intrinsic row {} of 3", i + 1))?;
        *row = numbers::<3>(line, l, &format!("intrinsic row {} of 3", i + 1))?;
    }
    expect_blank(&lines, 11, "the depth line")?;
    let l = get_line(&lines, DEPTH_LINE, "the depth line (DEPTH_MIN ...)")?;
    let depth = parse_depth_line(l, format)?;
    if let Some(&(line, extra)) = lines[DEPTH_LINE..]
        .iter()
        .find(|(_, l)| !l.trim().is_empty())
    {
        return Err(ParseError::at(
            line,
            format!(
                "expected nothing after the depth line, found '{}'",
                shorten(extra.trim())
            ),
        ));
    }
    let camera = Camera::from_matrices(extrinsic, k).map_err(|e| {
        let line = match e {
            GeometryError::SingularIntrinsics { .. } => 8,
            GeometryError::BadExtrinsicRow { .. } => 5,
            _ => 2,
        };
        ParseError::at(line, format!("invalid camera: {e}"))
    })?;
    Ok(MvsCam { camera, depth })
}

/// Reads and parses a `cam.txt`.
pub fn read_cam(path: &Path, format: CamFormat) -> Result<MvsCam, IoError> {
    let text = crate::error::read_text(path)?;
    parse_cam(&text, format).map_err(|e| IoError::parse(path, e))
}

fn join(values: &[f64]) -> String {
    let mut s = String::new();
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        // `{}` is Rust's shortest round-trip form: reading it back gives the same bits.
        let _ = write!(s, "{v}");
    }
    s
}

/// The text of a `cam.txt` (LF line ends, shortest round-trip numbers).
pub fn format_cam(cam: &MvsCam) -> String {
    let mut s = String::from("extrinsic\n");
    for row in cam.camera.extrinsic_rows() {
        s.push_str(&join(&row));
        s.push('\n');
    }
    s.push_str("\nintrinsic\n");
    for row in cam.camera.k_rows() {
        s.push_str(&join(&row));
        s.push('\n');
    }
    s.push('\n');
    match cam.depth {
        DepthLine::MinInterval { min, interval } => s.push_str(&join(&[min, interval])),
        DepthLine::Full {
            min,
            interval,
            num,
            max,
        } => {
            let _ = write!(s, "{} {num} {}", join(&[min, interval]), join(&[max]));
        }
        DepthLine::MinMax { min, max } => s.push_str(&join(&[min, max])),
    }
    s.push('\n');
    s
}

/// Writes a `cam.txt` atomically.
pub fn write_cam(path: &Path, cam: &MvsCam) -> Result<(), IoError> {
    let text = format_cam(cam);
    write_atomic(path, |w| w.write_all(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use awmvs_core::DVec3;
    use awmvs_core::camera::mat3_from_rows;
    use proptest::prelude::*;

    const GOOD: &str = "extrinsic\n\
        0.970263 0.00747983 0.241939 -191.02\n\
        -0.0147429 0.999493 0.0282234 3.28832\n\
        -0.241605 -0.030951 0.969881 22.5401\n\
        0.0 0.0 0.0 1.0\n\
        \n\
        intrinsic\n\
        361.54125 0.0 82.900625\n\
        0.0 360.3975 66.383875\n\
        0.0 0.0 1.0\n\
        \n\
        425.0 2.5\n";

    fn replace_line(text: &str, line: usize, with: &str) -> String {
        let mut lines: Vec<&str> = text.lines().collect();
        lines[line - 1] = with;
        lines.join("\n") + "\n"
    }

    #[test]
    fn parses_a_dtu_camera() {
        let cam = parse_cam(GOOD, CamFormat::Mvsnet).unwrap();
        assert_eq!(
            cam.depth,
            DepthLine::MinInterval {
                min: 425.0,
                interval: 2.5
            }
        );
        let r = cam.depth.range(192).unwrap();
        assert_eq!((r.min(), r.max()), (425.0, 425.0 + 2.5 * 191.0));
        assert_eq!(cam.camera.k_rows()[0], [361.54125, 0.0, 82.900625]);
        assert_eq!(cam.camera.extrinsic_rows()[2][3], 22.5401);
        // The same line read as PatchmatchNet min/max.
        let pm = parse_cam(GOOD, CamFormat::PatchmatchMinMax).unwrap();
        assert_eq!(
            pm.depth,
            DepthLine::MinMax {
                min: 425.0,
                max: 2.5
            }
        );
        assert!(pm.depth.range(192).is_err());
    }

    #[test]
    fn tolerates_crlf_trailing_space_and_blank_tail() {
        let crlf = GOOD.replace('\n', "  \r\n") + "\r\n\r\n   \n";
        let a = parse_cam(&crlf, CamFormat::Mvsnet).unwrap();
        assert_eq!(a, parse_cam(GOOD, CamFormat::Mvsnet).unwrap());
    }

    #[test]
    fn four_value_line_and_percent_f_count() {
        let t = replace_line(GOOD, 12, "425.000000 2.500000 192.000000 902.500000");
        let cam = parse_cam(&t, CamFormat::Mvsnet).unwrap();
        assert_eq!(
            cam.depth,
            DepthLine::Full {
                min: 425.0,
                interval: 2.5,
                num: 192,
                max: 902.5
            }
        );
        assert_eq!(cam.depth.range(7).unwrap().max(), 902.5);
        let t = replace_line(GOOD, 12, "425 2.5 19.5 902.5");
        let e = parse_cam(&t, CamFormat::Mvsnet).unwrap_err();
        assert_eq!(e.line, Some(12));
        assert!(e.message.contains("DEPTH_NUM"), "{e}");
    }

    #[test]
    fn wrong_depth_line_count_names_the_line() {
        let t = replace_line(GOOD, 12, "425 2.5 192");
        let e = parse_cam(&t, CamFormat::Mvsnet).unwrap_err();
        assert_eq!(
            IoError::parse("cams/00000003_cam.txt", e).to_string(),
            "cams/00000003_cam.txt:12: expected 2 or 4 numbers (DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]), found 3"
        );
        let e = parse_cam(&t, CamFormat::PatchmatchMinMax).unwrap_err();
        assert_eq!(e.line, Some(12));
        assert!(e.message.contains("DEPTH_MIN DEPTH_MAX"), "{e}");
    }

    #[test]
    fn nan_and_inf_name_their_line() {
        for (line, text) in [
            (3, "-0.0147429 NaN 0.0282234 3.28832"),
            (9, "0.0 360.3975 inf"),
            (12, "425.0 -infinity"),
        ] {
            let t = replace_line(GOOD, line, text);
            let e = parse_cam(&t, CamFormat::Mvsnet).unwrap_err();
            assert_eq!(e.line, Some(line), "{e}");
            assert!(e.message.contains("finite"), "{e}");
        }
    }

    #[test]
    fn singular_k_and_bad_rotation_are_refused() {
        let t = replace_line(GOOD, 8, "0.0 0.0 82.9");
        let e = parse_cam(&t, CamFormat::Mvsnet).unwrap_err();
        assert_eq!(e.line, Some(8));
        assert!(e.message.contains("not invertible"), "{e}");
        let e = read_cam_from_str(&t);
        assert!(e.starts_with("c/00000001_cam.txt:8: invalid camera"), "{e}");

        let t = replace_line(GOOD, 2, "2.0 0.0 0.0 1.0");
        let e = parse_cam(&t, CamFormat::Mvsnet).unwrap_err();
        assert_eq!(e.line, Some(2));
        assert!(e.message.contains("not a rotation"), "{e}");

        let t = replace_line(GOOD, 5, "0.0 0.0 0.5 1.0");
        assert_eq!(parse_cam(&t, CamFormat::Mvsnet).unwrap_err().line, Some(5));
    }

    fn read_cam_from_str(text: &str) -> String {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c/00000001_cam.txt");
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        let e = read_cam(&p, CamFormat::Mvsnet).unwrap_err();
        e.to_string()
            .replace(&format!("{}/", dir.path().display()), "")
    }

    #[test]
    fn structural_errors() {
        let cases: [(&str, usize, &str); 6] = [
            ("", 1, "'extrinsic'"),
            (&GOOD[..GOOD.find("intrinsic").unwrap()], 7, "end of file"),
            (
                &replace_line(GOOD, 3, "1 2 3"),
                3,
                "expected 4 numbers (extrinsic row 2 of 4), found 3",
            ),
            (&replace_line(GOOD, 6, "x"), 6, "blank line"),
            (&replace_line(GOOD, 10, "0 0 one"), 10, "found 'one'"),
            (&(GOOD.to_string() + "\n17 4\n"), 14, "nothing after"),
        ];
        for (text, line, needle) in cases {
            let e = parse_cam(text, CamFormat::Mvsnet).unwrap_err();
            assert_eq!(e.line, Some(line), "{e}");
            assert!(e.message.contains(needle), "{e} lacks {needle}");
        }
    }

    fn bits(d: &DepthLine) -> Vec<u64> {
        match *d {
            DepthLine::MinInterval { min, interval } => vec![min.to_bits(), interval.to_bits()],
            DepthLine::Full {
                min,
                interval,
                num,
                max,
            } => {
                vec![min.to_bits(), interval.to_bits(), num as u64, max.to_bits()]
            }
            DepthLine::MinMax { min, max } => vec![min.to_bits(), max.to_bits()],
        }
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
            -1e4f64..1e4,
        ]
    }

    fn camera() -> impl Strategy<Value = Camera> {
        (
            (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, 0.1f64..1.0),
            (any_f64(), any_f64(), any_f64()),
            (
                10.0f64..1e6,
                10.0f64..1e6,
                -1e4f64..1e4,
                -1e4f64..1e4,
                -1.0f64..1.0,
            ),
        )
            .prop_map(|((x, y, z, w), (tx, ty, tz), (fx, fy, cx, cy, skew))| {
                // Any non-zero quaternion (normalised inside) gives a rotation.
                let r = awmvs_core::camera::quaternion_to_rotation([w, x, y, z]).unwrap();
                let k = mat3_from_rows([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]);
                Camera::new(k, r, DVec3::new(tx, ty, tz)).unwrap()
            })
    }

    fn depth_line(format: CamFormat) -> BoxedStrategy<DepthLine> {
        let full = (any_f64(), any_f64(), 0usize..100_000, any_f64()).prop_map(
            |(min, interval, num, max)| DepthLine::Full {
                min,
                interval,
                num,
                max,
            },
        );
        match format {
            CamFormat::Mvsnet => prop_oneof![
                (any_f64(), any_f64())
                    .prop_map(|(min, interval)| DepthLine::MinInterval { min, interval }),
                full,
            ]
            .boxed(),
            CamFormat::PatchmatchMinMax => prop_oneof![
                (any_f64(), any_f64()).prop_map(|(min, max)| DepthLine::MinMax { min, max }),
                full,
            ]
            .boxed(),
        }
    }

    fn check_round_trip(cam: MvsCam, format: CamFormat) -> Result<(), TestCaseError> {
        let text = format_cam(&cam);
        let back =
            parse_cam(&text, format).map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        let flat = |c: &Camera| {
            let mut v: Vec<u64> = c
                .extrinsic_rows()
                .as_flattened()
                .iter()
                .map(|x| x.to_bits())
                .collect();
            v.extend(c.k_rows().as_flattened().iter().map(|x| x.to_bits()));
            v
        };
        prop_assert_eq!(flat(&back.camera), flat(&cam.camera));
        prop_assert_eq!(bits(&back.depth), bits(&cam.depth));
        Ok(())
    }

    proptest! {
        #[test]
        fn mvsnet_round_trip_is_bit_exact(camera in camera(), depth in depth_line(CamFormat::Mvsnet)) {
            check_round_trip(MvsCam { camera, depth }, CamFormat::Mvsnet)?;
        }

        #[test]
        fn patchmatch_round_trip_is_bit_exact(camera in camera(), depth in depth_line(CamFormat::PatchmatchMinMax)) {
            check_round_trip(MvsCam { camera, depth }, CamFormat::PatchmatchMinMax)?;
        }

        #[test]
        fn garbage_never_panics(text in "(extrinsic|intrinsic|[0-9 .e\\-\\n]|nan|inf){0,200}") {
            let _ = parse_cam(&text, CamFormat::Mvsnet);
            let _ = parse_cam(&text, CamFormat::PatchmatchMinMax);
        }
    }

    #[test]
    fn write_then_read_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cams/00000000_cam.txt");
        let cam = parse_cam(GOOD, CamFormat::Mvsnet).unwrap();
        write_cam(&p, &cam).unwrap();
        assert_eq!(read_cam(&p, CamFormat::Mvsnet).unwrap(), cam);
    }

    #[test]
    fn cam_format_from_str() {
        assert_eq!("mvsnet".parse::<CamFormat>().unwrap(), CamFormat::Mvsnet);
        assert_eq!(
            "PatchMatch".parse::<CamFormat>().unwrap(),
            CamFormat::PatchmatchMinMax
        );
        assert!("colmap".parse::<CamFormat>().is_err());
    }
}
