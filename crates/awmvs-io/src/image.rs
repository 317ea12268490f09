//! PNG/JPEG images through the `image` crate (png and jpeg only, to keep the build lean).
//! Everything is converted to the two rasters the pipeline uses: 8-bit RGB for photos and
//! 16-bit grey for masks and quantised depth.

use crate::{IoError, write_atomic};
use awmvs_core::{Grid, RgbImage};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::PngEncoder;
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageReader};
use std::path::Path;

fn open(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>, IoError> {
    // Guess from the content, not the extension: datasets contain JPEGs named `.png`.
    ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| IoError::io(path, e))
}

fn decode(path: &Path) -> Result<DynamicImage, IoError> {
    open(path)?.decode().map_err(|source| IoError::Image {
        path: path.to_path_buf(),
        source,
    })
}

fn grid<T>(path: &Path, w: u32, h: u32, data: Vec<T>) -> Result<Grid<T>, IoError> {
    Grid::from_vec(w as usize, h as usize, data).ok_or_else(|| {
        IoError::invalid(
            path,
            format!("decoded {w}x{h} image has the wrong number of samples"),
        )
    })
}

/// Resizes an RGB image to `width x height`, the one resampler of training and prediction
/// ([`crate::prepare`]): an exact integer shrink (the same factor `s` on both axes, `s ≥ 2`) is
/// the mean of each `s`x`s` block, rounded (OpenCV's `INTER_AREA` at such factors); any other
/// size change is a triangle filter (bilinear, antialiased when shrinking).
///
/// Both map pixel centres as `u' + ½ = (u + ½)·s'` (the block mean of block `c` sits at
/// `s·c + (s − 1)/2`), the same map as `Camera::resized`, so a camera resized with the same
/// sizes stays consistent with the image. Returns `None` for a zero size.
pub fn resize_rgb8(image: &RgbImage, width: usize, height: usize) -> Option<RgbImage> {
    if width == 0 || height == 0 || image.width() == 0 || image.height() == 0 {
        return None;
    }
    if image.dims() == (width, height) {
        return Some(image.clone());
    }
    let (w, h) = image.dims();
    let s = w / width;
    if s >= 2 && w == s * width && h == s * height {
        return Some(box_shrink(image, s));
    }
    let flat: Vec<u8> = image.data().iter().flatten().copied().collect();
    let src = image::RgbImage::from_raw(image.width() as u32, image.height() as u32, flat)?;
    let out = image::imageops::resize(
        &src,
        width as u32,
        height as u32,
        image::imageops::FilterType::Triangle,
    );
    let px = out.pixels().map(|p| p.0).collect();
    Grid::from_vec(width, height, px)
}

/// A `s`-times smaller image (`s` divides both sides), each pixel the rounded mean of an
/// `s`x`s` block.
fn box_shrink(image: &RgbImage, s: usize) -> RgbImage {
    let n = (s * s) as u32;
    RgbImage::from_fn(image.width() / s, image.height() / s, |c, r| {
        let mut acc = [0u32; 3];
        for y in r * s..(r + 1) * s {
            for px in &image.row(y)[c * s..(c + 1) * s] {
                for (a, v) in acc.iter_mut().zip(px) {
                    *a += u32::from(*v);
                }
            }
        }
        acc.map(|a| ((a + n / 2) / n) as u8)
    })
}

/// Reads a PNG or JPEG as 8-bit RGB: grey is replicated, 16-bit is rounded to 8-bit,
/// alpha is dropped.
pub fn read_rgb8(path: &Path) -> Result<RgbImage, IoError> {
    let img = decode(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    let px = img
        .into_raw()
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    grid(path, w, h, px)
}

/// Reads a single-channel PNG as 16-bit; 8-bit values are scaled by 257 (255 → 65535).
/// Colour images are refused: a colour "mask" or "depth" is almost surely the wrong file.
pub fn read_gray16(path: &Path) -> Result<Grid<u16>, IoError> {
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    let data = match img {
        DynamicImage::ImageLuma16(b) => b.into_raw(),
        DynamicImage::ImageLuma8(b) => b
            .into_raw()
            .into_iter()
            .map(|v| u16::from(v) * 257)
            .collect(),
        other => {
            return Err(IoError::invalid(
                path,
                format!(
                    "expected a single-channel (grey) image, found {:?}",
                    other.color()
                ),
            ));
        }
    };
    grid(path, w, h, data)
}

/// `(width, height)` from the file header only, without decoding the pixels.
pub fn image_dims(path: &Path) -> Result<(usize, usize), IoError> {
    let (w, h) = open(path)?
        .into_dimensions()
        .map_err(|source| IoError::Image {
            path: path.to_path_buf(),
            source,
        })?;
    Ok((w as usize, h as usize))
}

fn dims_u32(path: &Path, w: usize, h: usize) -> Result<(u32, u32), IoError> {
    match (u32::try_from(w), u32::try_from(h)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
        _ => Err(IoError::invalid(
            path,
            format!("cannot encode a {w}x{h} image: expected positive sizes below 2^32"),
        )),
    }
}

/// Encodes in memory first, so that an encoder error is reported as such and never leaves a
/// partial file.
fn encode_and_write(
    path: &Path,
    encode: impl FnOnce(&mut Vec<u8>) -> image::ImageResult<()>,
) -> Result<(), IoError> {
    let mut bytes = Vec::new();
    encode(&mut bytes).map_err(|source| IoError::Image {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, |w| w.write_all(&bytes))
}

/// Writes an 8-bit RGB PNG atomically.
pub fn write_png_rgb8(path: &Path, image: &RgbImage) -> Result<(), IoError> {
    let (w, h) = dims_u32(path, image.width(), image.height())?;
    encode_and_write(path, |buf| {
        PngEncoder::new(buf).write_image(image.data().as_flattened(), w, h, ExtendedColorType::Rgb8)
    })
}

/// Writes an 8-bit grey PNG atomically (masks, visualisations).
pub fn write_png_gray8(path: &Path, image: &Grid<u8>) -> Result<(), IoError> {
    let (w, h) = dims_u32(path, image.width(), image.height())?;
    encode_and_write(path, |buf| {
        PngEncoder::new(buf).write_image(image.data(), w, h, ExtendedColorType::L8)
    })
}

/// Writes an 8-bit RGB JPEG atomically; `quality` is clamped to 1..=100.
pub fn write_jpeg_rgb8(path: &Path, image: &RgbImage, quality: u8) -> Result<(), IoError> {
    let (w, h) = dims_u32(path, image.width(), image.height())?;
    encode_and_write(path, |buf| {
        JpegEncoder::new_with_quality(buf, quality.clamp(1, 100)).write_image(
            image.data().as_flattened(),
            w,
            h,
            ExtendedColorType::Rgb8,
        )
    })
}

#[cfg(test)]
mod tests {

    #[test]
    fn resize_follows_the_pixel_centre_map() {
        // A linear ramp v = 3u: after halving, pixel c' sits at u = 2c' + ½, so v = 6c' + 1.5.
        let img = RgbImage::from_fn(64, 8, |c, _| [(3 * c) as u8, 0, 0]);
        let small = resize_rgb8(&img, 32, 4).unwrap();
        for c in 2..30 {
            let want = 6.0 * c as f64 + 1.5;
            let got = f64::from(small.at(c, 1)[0]);
            assert!((got - want).abs() <= 1.0, "pixel {c}: {got} vs {want}");
        }
        assert!(resize_rgb8(&img, 0, 4).is_none());
        assert_eq!(resize_rgb8(&img, 64, 8).unwrap(), img);
        // An integer shrink is the exact block mean (rounded): 4x4 blocks of a ramp in u and v.
        let img = RgbImage::from_fn(160, 128, |c, r| [c as u8, r as u8, 7]);
        let small = resize_rgb8(&img, 40, 32).unwrap();
        for r in 0..32 {
            for c in 0..40 {
                // The mean of 4c..4c+3 is 4c + 1.5, rounded half up.
                assert_eq!(small.at(c, r), &[(4 * c + 2) as u8, (4 * r + 2) as u8, 7]);
            }
        }
        // Other factors on the two axes fall back to the triangle filter.
        assert_eq!(resize_rgb8(&img, 40, 64).unwrap().dims(), (40, 64));
    }
    use super::*;

    fn test_image() -> RgbImage {
        RgbImage::from_fn(7, 5, |c, r| {
            [(c * 30) as u8, (r * 50) as u8, ((c + r) * 10) as u8]
        })
    }

    #[test]
    fn png_round_trip_is_exact_and_dims_are_cheap() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("images/00000000.png");
        let img = test_image();
        write_png_rgb8(&p, &img).unwrap();
        assert_eq!(image_dims(&p).unwrap(), (7, 5));
        assert_eq!(read_rgb8(&p).unwrap(), img);
    }

    #[test]
    fn jpeg_round_trip_is_close() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.jpg");
        let img = RgbImage::filled(16, 8, [120, 60, 200]);
        write_jpeg_rgb8(&p, &img, 95).unwrap();
        assert_eq!(image_dims(&p).unwrap(), (16, 8));
        let back = read_rgb8(&p).unwrap();
        assert_eq!(back.dims(), (16, 8));
        for (a, b) in back.data().iter().zip(img.data()) {
            for k in 0..3 {
                assert!(
                    (i16::from(a[k]) - i16::from(b[k])).abs() <= 4,
                    "{a:?} vs {b:?}"
                );
            }
        }
    }

    #[test]
    fn grey_and_16_bit_conversions() {
        let dir = tempfile::tempdir().unwrap();
        let g8 = dir.path().join("g8.png");
        let grey = Grid::from_vec(3, 1, vec![0u8, 128, 255]).unwrap();
        write_png_gray8(&g8, &grey).unwrap();
        assert_eq!(
            read_rgb8(&g8).unwrap().data(),
            &[[0; 3], [128; 3], [255; 3]]
        );
        assert_eq!(read_gray16(&g8).unwrap().data(), &[0, 128 * 257, 65535]);

        let g16 = dir.path().join("g16.png");
        let raw: Vec<u16> = vec![0, 1000, 65535];
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(3, 1, raw.clone())
            .unwrap()
            .save(&g16)
            .unwrap();
        assert_eq!(read_gray16(&g16).unwrap().data(), raw.as_slice());
        // 16-bit to 8-bit: 1000/257 = 3.9 → 4, 65535 → 255.
        assert_eq!(read_rgb8(&g16).unwrap().data(), &[[0; 3], [4; 3], [255; 3]]);

        let rgb = dir.path().join("c.png");
        write_png_rgb8(&rgb, &test_image()).unwrap();
        let e = read_gray16(&rgb).unwrap_err().to_string();
        assert!(
            e.contains("c.png") && e.contains("expected a single-channel"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("broken.png");
        std::fs::write(&p, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let e = read_rgb8(&p).unwrap_err().to_string();
        assert!(e.starts_with(&p.display().to_string()), "{e}");
        let e = image_dims(&dir.path().join("missing.jpg")).unwrap_err();
        assert!(matches!(e, IoError::Io { .. }), "{e}");
        let empty = RgbImage::filled(0, 3, [0; 3]);
        assert!(write_png_rgb8(&dir.path().join("e.png"), &empty).is_err());
    }
}
