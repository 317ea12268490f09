//! Row-major 2-D rasters: depth maps, confidence maps, images.

/// A `width x height` raster stored row by row (row 0 is the top of the image).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// z-depth per pixel; 0 or non-finite means "no depth".
pub type DepthMap = Grid<f32>;
/// 8-bit RGB image.
pub type RgbImage = Grid<[u8; 3]>;

impl<T: Clone> Grid<T> {
    /// A raster filled with `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// The `width x height` window whose top-left pixel is `(x0, y0)`; `None` if it does not
    /// fit inside this raster.
    pub fn crop(&self, x0: usize, y0: usize, width: usize, height: usize) -> Option<Self> {
        let fits = x0.checked_add(width).is_some_and(|e| e <= self.width)
            && y0.checked_add(height).is_some_and(|e| e <= self.height);
        fits.then(|| {
            let mut data = Vec::with_capacity(width * height);
            for r in y0..y0 + height {
                let start = r * self.width + x0;
                data.extend_from_slice(&self.data[start..start + width]);
            }
            Self {
                width,
                height,
                data,
            }
        })
    }
}

impl<T> Grid<T> {
    /// Wraps row-major `data`; `None` if its length is not `width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Option<Self> {
        (width.checked_mul(height) == Some(data.len())).then_some(Self {
            width,
            height,
            data,
        })
    }

    /// Builds a raster by calling `f(col, row)` for every pixel.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for r in 0..height {
            for c in 0..width {
                data.push(f(c, r));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// `(width, height)`.
    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Row-major samples.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The sample at column `c`, row `r`; `None` outside.
    pub fn get(&self, c: usize, r: usize) -> Option<&T> {
        (c < self.width && r < self.height).then(|| &self.data[r * self.width + c])
    }

    /// The sample at column `c`, row `r`. Panics outside (an indexing bug, not bad input).
    pub fn at(&self, c: usize, r: usize) -> &T {
        &self.data[r * self.width + c]
    }

    pub fn at_mut(&mut self, c: usize, r: usize) -> &mut T {
        &mut self.data[r * self.width + c]
    }

    /// Row `r` as a slice.
    pub fn row(&self, r: usize) -> &[T] {
        &self.data[r * self.width..(r + 1) * self.width]
    }

    /// A new raster with `f` applied to every sample.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Grid<U> {
        Grid {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(f).collect(),
        }
    }
}

impl DepthMap {
    /// Whether a depth value means "there is a depth here".
    pub fn is_valid_depth(d: f32) -> bool {
        d.is_finite() && d > 0.0
    }

    /// Bilinear sample at continuous pixel coordinates `(u, v)` (pixel centres at integers).
    /// Returns `None` if any of the four neighbours is outside or has no depth, so that
    /// depth is never interpolated across a hole.
    pub fn sample_bilinear(&self, u: f64, v: f64) -> Option<f64> {
        if !(u.is_finite() && v.is_finite()) || u < 0.0 || v < 0.0 {
            return None;
        }
        let (c0, r0) = (u.floor() as usize, v.floor() as usize);
        let (fu, fv) = (u - c0 as f64, v - r0 as f64);
        let c1 = if fu > 0.0 { c0 + 1 } else { c0 };
        let r1 = if fv > 0.0 { r0 + 1 } else { r0 };
        let mut acc = 0.0;
        for (c, r, w) in [
            (c0, r0, (1.0 - fu) * (1.0 - fv)),
            (c1, r0, fu * (1.0 - fv)),
            (c0, r1, (1.0 - fu) * fv),
            (c1, r1, fu * fv),
        ] {
            let d = *self.get(c, r)?;
            if !Self::is_valid_depth(d) {
                return None;
            }
            acc += w * f64::from(d);
        }
        Some(acc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_keeps_the_window_and_refuses_one_that_does_not_fit() {
        let g = Grid::from_fn(5, 4, |c, r| 10 * r + c);
        let w = g.crop(1, 2, 3, 2).unwrap();
        assert_eq!(w.dims(), (3, 2));
        assert_eq!(w.data(), &[21, 22, 23, 31, 32, 33]);
        assert_eq!(g.crop(0, 0, 5, 4).unwrap(), g);
        assert!(g.crop(3, 0, 3, 1).is_none());
        assert!(g.crop(0, 4, 1, 1).is_none());
        assert!(g.crop(usize::MAX, 0, 2, 1).is_none());
    }

    #[test]
    fn bilinear_interpolates_a_ramp_exactly() {
        let g = DepthMap::from_fn(4, 3, |c, r| 1.0 + c as f32 + 10.0 * r as f32);
        let v = g.sample_bilinear(1.25, 0.5).unwrap();
        assert!((v - (1.0 + 1.25 + 5.0)).abs() < 1e-9);
        assert_eq!(g.sample_bilinear(3.0, 2.0), Some(24.0));
        assert_eq!(g.sample_bilinear(3.5, 0.0), None);
        assert_eq!(g.sample_bilinear(-0.1, 0.0), None);
    }

    #[test]
    fn bilinear_refuses_holes() {
        let mut g = DepthMap::filled(3, 3, 2.0);
        *g.at_mut(1, 1) = 0.0;
        assert_eq!(g.sample_bilinear(0.5, 0.5), None);
        assert_eq!(g.sample_bilinear(0.0, 0.0), Some(2.0));
    }

    #[test]
    fn from_vec_checks_length() {
        assert!(Grid::from_vec(2, 2, vec![0u8; 3]).is_none());
        assert!(Grid::from_vec(2, 2, vec![0u8; 4]).is_some());
    }
}
