//! Photographs as textures: a folder of PNG/JPEG images laid on surfaces by tri-planar
//! projection (`scene.textures.photo_prob`), so training scenes carry the edges, gradients and
//! clutter of real images that procedural noise lacks.
//!
//! The lookup is a pure function of the surface point and normal (as every texture here), so a
//! surface shows the same photo patch from every view.

use crate::SynthError;
use awmvs_core::{DVec2, DVec3};
use std::path::Path;
use std::sync::Arc;

/// One photo in linear RGB, `[0, 1]`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Photo {
    width: usize,
    height: usize,
    /// Linear RGB per pixel (sRGB decoded with gamma 2.2, as the renderer encodes).
    texels: Vec<[f32; 3]>,
    /// Every pixel has equal channels (a grey photo: the texture tints it).
    pub gray: bool,
}

impl Photo {
    /// A photo from 8-bit sRGB pixels, row-major.
    ///
    /// # Shapes
    /// `srgb`: `width * height` pixels.
    pub fn from_srgb8(width: usize, height: usize, srgb: &[[u8; 3]]) -> Option<Self> {
        if width == 0 || height == 0 || srgb.len() != width * height {
            return None;
        }
        let lut: Vec<f32> = (0..256)
            .map(|v| (v as f64 / 255.0).powf(2.2) as f32)
            .collect();
        let texels = srgb.iter().map(|p| p.map(|c| lut[c as usize])).collect();
        let gray = srgb.iter().all(|p| p[0] == p[1] && p[1] == p[2]);
        Some(Self {
            width,
            height,
            texels,
            gray,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bilinear value at continuous pixel coordinates `uv` (pixel centres at `i + 0.5`), the
    /// photo repeated with mirroring so that the tiling has no seams.
    pub fn sample(&self, uv: DVec2) -> DVec3 {
        let x = mirror(uv.x, self.width) - 0.5;
        let y = mirror(uv.y, self.height) - 0.5;
        let x0 = x.floor();
        let y0 = y.floor();
        let (fx, fy) = (x - x0, y - y0);
        let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
        let (xa, xb) = (clamp(x0, self.width), clamp(x0 + 1.0, self.width));
        let (ya, yb) = (clamp(y0, self.height), clamp(y0 + 1.0, self.height));
        let at = |c: usize, r: usize| {
            let p = self.texels[r * self.width + c];
            DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
        };
        let top = at(xa, ya).lerp(at(xb, ya), fx);
        let bottom = at(xa, yb).lerp(at(xb, yb), fx);
        top.lerp(bottom, fy)
    }
}

/// `v` folded into `[0, n)` by mirrored repetition (period `2n`).
fn mirror(v: f64, n: usize) -> f64 {
    let n = n as f64;
    let m = v.rem_euclid(2.0 * n);
    if m >= n { 2.0 * n - m } else { m }
}

/// The photos of `scene.textures.photo_dir`, in file-name order (so a seed picks the same
/// photo on every machine).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhotoSet {
    photos: Vec<Arc<Photo>>,
}

impl PhotoSet {
    /// Every `.png`, `.jpg` and `.jpeg` file directly in `dir`, by file name.
    pub fn load(dir: &Path) -> Result<Self, SynthError> {
        let entries = std::fs::read_dir(dir).map_err(|e| {
            SynthError::Photos(format!("cannot list photo folder {}: {e}", dir.display()))
        })?;
        let mut paths = Vec::new();
        for entry in entries {
            let path = entry
                .map_err(|e| SynthError::Photos(format!("listing {}: {e}", dir.display())))?
                .path();
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) && path.is_file() {
                paths.push(path);
            }
        }
        paths.sort();
        if paths.is_empty() {
            return Err(SynthError::Photos(format!(
                "{} holds no .png, .jpg or .jpeg file (scene.textures.photo_dir)",
                dir.display()
            )));
        }
        let mut photos = Vec::with_capacity(paths.len());
        for path in &paths {
            let img = awmvs_io::read_rgb8(path)?;
            let photo = Photo::from_srgb8(img.width(), img.height(), img.data())
                .ok_or_else(|| SynthError::Photos(format!("{}: an empty image", path.display())))?;
            photos.push(Arc::new(photo));
        }
        Ok(Self { photos })
    }

    /// A set of photos built in memory (tests, callers with their own images).
    pub fn from_photos(photos: Vec<Photo>) -> Self {
        Self {
            photos: photos.into_iter().map(Arc::new).collect(),
        }
    }

    /// Number of photos.
    pub fn len(&self) -> usize {
        self.photos.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.photos.is_empty()
    }

    /// Photo `k` modulo the number of photos (`None` when empty).
    pub fn pick(&self, k: u64) -> Option<Arc<Photo>> {
        if self.photos.is_empty() {
            return None;
        }
        Some(self.photos[(k % self.photos.len() as u64) as usize].clone())
    }
}

/// How a photo lies on a surface: tri-planar projection, each axis plane with its own offset,
/// the image rotated in the plane and scaled to `texel` scene units per photo pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoMap {
    pub photo: Arc<Photo>,
    /// Scene units per photo pixel.
    pub texel: f64,
    /// Cosine and sine of the in-plane rotation.
    pub rotation: DVec2,
    /// Per axis plane (normal along x, y, z), offset in photo pixels.
    pub offsets: [DVec2; 3],
    /// Colour multiplier (a hue for grey photos, a print's brightness for colour ones).
    pub tint: DVec3,
}

impl PhotoMap {
    /// Linear-RGB albedo at point `q` with unit normal `n`: the three axis projections blended
    /// by `|n|⁴`, so curved surfaces change plane smoothly.
    pub fn albedo(&self, q: DVec3, n: DVec3) -> DVec3 {
        let a = n.abs();
        let w = a * a * a * a;
        let w = w / w.element_sum().max(1e-12);
        let planes = [
            (w.x, DVec2::new(q.y, q.z)),
            (w.y, DVec2::new(q.x, q.z)),
            (w.z, DVec2::new(q.x, q.y)),
        ];
        let (c, s) = (self.rotation.x, self.rotation.y);
        let mut col = DVec3::ZERO;
        for (k, (wk, uv)) in planes.into_iter().enumerate() {
            if wk < 1e-3 {
                continue;
            }
            let r = DVec2::new(c * uv.x - s * uv.y, s * uv.x + c * uv.y) / self.texel;
            col += wk * self.photo.sample(r + self.offsets[k]);
        }
        col * self.tint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Photo {
        let px: Vec<[u8; 3]> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                [(x * 255 / (w - 1)) as u8, (y * 255 / (h - 1)) as u8, 128]
            })
            .collect();
        Photo::from_srgb8(w, h, &px).unwrap()
    }

    #[test]
    fn samples_hit_pixel_centres_interpolate_between_and_mirror_at_the_edges() {
        let p = ramp(5, 4);
        assert!(!p.gray);
        let lin = |v: u8| (v as f64 / 255.0).powf(2.2);
        // Pixel (2, 1)'s centre.
        let c = p.sample(DVec2::new(2.5, 1.5));
        assert!(
            (c.x - lin(127)).abs() < 1e-6 && (c.y - lin(85)).abs() < 1e-6,
            "{c}"
        );
        // Half-way between pixels 1 and 2 in x.
        let m = p.sample(DVec2::new(2.0, 1.5));
        assert!((m.x - 0.5 * (lin(63) + lin(127))).abs() < 1e-6, "{m}");
        // Mirrored: u and 2W - u (and −u) read the same value.
        for u in [0.3, 1.7, 4.2] {
            let a = p.sample(DVec2::new(u, 2.2));
            assert!((a - p.sample(DVec2::new(10.0 - u, 2.2))).length() < 1e-9);
            assert!((a - p.sample(DVec2::new(-u, 2.2))).length() < 1e-9);
            assert!((a - p.sample(DVec2::new(u + 10.0, 2.2))).length() < 1e-9);
        }
        assert!(Photo::from_srgb8(2, 2, &[[0; 3]; 3]).is_none());
        assert!(Photo::from_srgb8(1, 1, &[[9, 9, 9]]).unwrap().gray);
    }

    #[test]
    fn the_map_projects_along_the_normal_and_scales_by_the_texel() {
        let map = PhotoMap {
            photo: Arc::new(ramp(64, 64)),
            texel: 0.01,
            rotation: DVec2::new(1.0, 0.0),
            offsets: [DVec2::ZERO; 3],
            tint: DVec3::ONE,
        };
        // On a z-facing surface only x, y matter; 0.2 units = 20 photo pixels.
        let a = map.albedo(DVec3::new(0.2, 0.1, 0.0), DVec3::Z);
        let b = map.albedo(DVec3::new(0.2, 0.1, 5.0), DVec3::Z);
        assert!((a - b).length() < 1e-12);
        let want = map.photo.sample(DVec2::new(20.0, 10.0));
        assert!((a - want).length() < 1e-12, "{a} vs {want}");
        // An x-facing surface reads (y, z).
        let c = map.albedo(DVec3::new(3.0, 0.2, 0.1), -DVec3::X);
        assert!((c - want).length() < 1e-12);
        // A diagonal normal blends the planes with |n|^4 weights (here equal for x and z).
        let n = DVec3::new(1.0, 0.0, 1.0).normalize();
        let q = DVec3::new(0.05, 0.3, 0.15);
        let d = map.albedo(q, n);
        let want = 0.5 * map.photo.sample(DVec2::new(30.0, 15.0))
            + 0.5 * map.photo.sample(DVec2::new(5.0, 30.0));
        assert!((d - want).length() < 1e-12, "{d} vs {want}");
    }

    #[test]
    fn a_folder_loads_in_name_order_and_an_empty_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let e = PhotoSet::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("no .png") && e.contains(&dir.path().display().to_string()),
            "{e}"
        );
        for (name, v) in [("b.png", 200u8), ("a.PNG", 10)] {
            let img = awmvs_core::RgbImage::from_vec(2, 2, vec![[v; 3]; 4]).unwrap();
            awmvs_io::write_png_rgb8(&dir.path().join(name), &img).unwrap();
        }
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let set = PhotoSet::load(dir.path()).unwrap();
        assert_eq!(set.len(), 2);
        let first = set.pick(0).unwrap();
        assert!(first.gray && first.sample(DVec2::new(1.0, 1.0)).x < 0.01);
        assert!(set.pick(3).unwrap().sample(DVec2::new(1.0, 1.0)).x > 0.5);
        let e = PhotoSet::load(&dir.path().join("missing"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing"), "{e}");
    }
}
