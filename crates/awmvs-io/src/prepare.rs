//! One image preparation for training and prediction: resampling ([`resize_rgb8`]: a box mean
//! for an exact integer shrink, a triangle filter otherwise), cropping, and the camera that
//! follows both. Training's scene loading and crops and prediction's fit to the input size all
//! go through here, so a model sees images resampled the same way in both. Standardisation is
//! the network crate's, shared by both through its batch collation.

use crate::image::resize_rgb8;
use awmvs_core::{Camera, GeometryError, RgbImage};

/// Why an image cannot be prepared.
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    #[error("a {width}x{height} image is too small: at least 4x4 pixels are needed")]
    TooSmall { width: usize, height: usize },
    #[error("cannot resize an image to {width}x{height}")]
    Resize { width: usize, height: usize },
    #[error(
        "a {width}x{height} window at ({x0}, {y0}) does not fit the {image_width}x{image_height} image"
    )]
    Crop {
        x0: usize,
        y0: usize,
        width: usize,
        height: usize,
        image_width: usize,
        image_height: usize,
    },
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}

/// How an image of some size is mapped to the network's input: resized to `resized`, then the
/// window at `crop_origin` of size `input` is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputGeometry {
    pub resized: (usize, usize),
    pub crop_origin: (usize, usize),
    pub input: (usize, usize),
}

/// The largest shrink of `size` that fits `max` (never an enlargement), then a centre crop to
/// multiples of 4.
pub fn fit_input(size: (usize, usize), max: (usize, usize)) -> Result<InputGeometry, PrepareError> {
    let (w, h) = size;
    if w < 4 || h < 4 {
        return Err(PrepareError::TooSmall {
            width: w,
            height: h,
        });
    }
    let s = (max.0 as f64 / w as f64)
        .min(max.1 as f64 / h as f64)
        .min(1.0);
    let rw = ((w as f64 * s).round() as usize).max(4);
    let rh = ((h as f64 * s).round() as usize).max(4);
    let (iw, ih) = (rw - rw % 4, rh - rh % 4);
    Ok(InputGeometry {
        resized: (rw, rh),
        crop_origin: ((rw - iw) / 2, (rh - ih) / 2),
        input: (iw, ih),
    })
}

/// The window of `size` at `origin` of an image, and the camera of that window (principal
/// point minus the origin).
pub fn crop_view(
    image: &RgbImage,
    camera: &Camera,
    origin: (usize, usize),
    size: (usize, usize),
) -> Result<(RgbImage, Camera), PrepareError> {
    let ((x0, y0), (width, height)) = (origin, size);
    let cropped = image
        .crop(x0, y0, width, height)
        .ok_or(PrepareError::Crop {
            x0,
            y0,
            width,
            height,
            image_width: image.width(),
            image_height: image.height(),
        })?;
    Ok((cropped, camera.cropped(x0 as f64, y0 as f64)))
}

/// An image and its camera mapped to `geometry`: resized ([`resize_rgb8`], K follows), then
/// cropped ([`crop_view`]).
pub fn prepare_view(
    image: &RgbImage,
    camera: &Camera,
    geometry: &InputGeometry,
) -> Result<(RgbImage, Camera), PrepareError> {
    let (rw, rh) = geometry.resized;
    let resized = resize_rgb8(image, rw, rh).ok_or(PrepareError::Resize {
        width: rw,
        height: rh,
    })?;
    let cam = camera.resized(image.dims(), geometry.resized)?;
    crop_view(&resized, &cam, geometry.crop_origin, geometry.input)
}

#[cfg(test)]
mod tests {
    use super::*;
    use awmvs_core::{DVec2, DVec3, camera::mat3_from_rows};

    #[test]
    fn fit_input_shrinks_and_crops_to_multiples_of_4() {
        // DTU test images at the paper's 800x600 limit: exactly half, already multiples of 4.
        let g = fit_input((1600, 1200), (800, 600)).unwrap();
        assert_eq!(g.resized, (800, 600));
        assert_eq!(g.input, (800, 600));
        // Never enlarged; odd sizes are centre-cropped.
        let g = fit_input((163, 130), (800, 600)).unwrap();
        assert_eq!(g.resized, (163, 130));
        assert_eq!(g.input, (160, 128));
        assert_eq!(g.crop_origin, (1, 1));
        // The tighter of the two limits wins: 1920x1080 into 960x512 scales by 0.474.
        let g = fit_input((1920, 1080), (960, 512)).unwrap();
        assert_eq!(g.resized, (910, 512));
        assert_eq!(g.input, (908, 512));
        assert!(fit_input((3, 100), (800, 600)).is_err());
    }

    /// The world point seen at a prepared pixel projects in the original camera to the pixel
    /// whose colour the prepared image shows there (within the filter's blur).
    fn check_consistent(size: (usize, usize), max: (usize, usize)) {
        let (w, h) = size;
        let k = mat3_from_rows([
            [500.0, 0.0, w as f64 / 2.0],
            [0.0, 500.0, h as f64 / 2.0],
            [0.0, 0.0, 1.0],
        ]);
        let cam = Camera::look_at(k, DVec3::new(0.0, 0.0, -4.0), DVec3::ZERO, DVec3::Y).unwrap();
        // A ramp image: red = column, green = row.
        let img = RgbImage::from_fn(w, h, |c, r| [c as u8, r as u8, 0]);
        let g = fit_input(size, max).unwrap();
        let (small, small_cam) = prepare_view(&img, &cam, &g).unwrap();
        assert_eq!(small.dims(), g.input);
        for (u, v) in [(20usize, 30usize), (3, 5), (g.input.0 - 2, g.input.1 - 3)] {
            let x = small_cam.back_project(DVec2::new(u as f64, v as f64), 4.0);
            let (p, _) = cam.project(x).unwrap();
            let px = small.at(u, v);
            assert!(
                (f64::from(px[0]) - p.x).abs() < 1.0,
                "{size:?} {px:?} vs {p}"
            );
            assert!(
                (f64::from(px[1]) - p.y).abs() < 1.0,
                "{size:?} {px:?} vs {p}"
            );
        }
    }

    #[test]
    fn prepared_camera_sees_world_points_where_the_prepared_image_does() {
        // A non-integer shrink (triangle filter) and an exact halving (box mean).
        check_consistent((163, 130), (100, 100));
        check_consistent((200, 160), (100, 80));
    }

    #[test]
    fn crop_view_shifts_the_principal_point_and_refuses_windows_outside() {
        let k = mat3_from_rows([[100.0, 0.0, 20.0], [0.0, 100.0, 10.0], [0.0, 0.0, 1.0]]);
        let cam = Camera::look_at(k, DVec3::new(0.0, 0.0, -4.0), DVec3::ZERO, DVec3::Y).unwrap();
        let img = RgbImage::from_fn(40, 20, |c, r| [c as u8, r as u8, 7]);
        let (win, wcam) = crop_view(&img, &cam, (5, 3), (8, 4)).unwrap();
        assert_eq!(win.dims(), (8, 4));
        assert_eq!(*win.at(0, 0), [5, 3, 7]);
        let (p, _) = wcam
            .project(cam.back_project(DVec2::new(25.0, 13.0), 3.0))
            .unwrap();
        assert!((p - DVec2::new(20.0, 10.0)).length() < 1e-9, "{p}");
        assert!(crop_view(&img, &cam, (35, 0), (8, 4)).is_err());
    }
}
