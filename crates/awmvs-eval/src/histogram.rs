//! Error histograms and a plain raster rendering of them.
//!
//! The PNG has no text on purpose (no font dependency in a metrics crate): bin edges, counts
//! and the marked thresholds are in the JSON report and on stdout, and the picture is for a
//! glance at the shape (a long tail, a bimodal error, clipping at the outlier cut).

use awmvs_core::RgbImage;
use serde::{Deserialize, Serialize};

/// Counts of values in equal bins over `[0, upper)`, plus the values at or above `upper`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// What is counted, e.g. "absolute depth error (scene units)".
    pub what: String,
    /// Upper edge of the last bin (scene units); bins are `[i·w, (i+1)·w)` with `w = upper/bins`.
    pub upper: f64,
    pub bin_width: f64,
    pub counts: Vec<u64>,
    /// Values ≥ `upper` (drawn as a separate orange bar at the right).
    pub overflow: u64,
    /// Thresholds drawn as red vertical lines (scene units).
    pub marks: Vec<f64>,
}

impl Histogram {
    /// Empty histogram with `bins ≥ 1` bins up to `upper > 0`.
    pub fn new(what: &str, upper: f64, bins: usize, marks: Vec<f64>) -> Self {
        let bins = bins.max(1);
        Self {
            what: what.to_string(),
            upper,
            bin_width: upper / bins as f64,
            counts: vec![0; bins],
            overflow: 0,
            marks,
        }
    }

    /// Counts one value (non-finite values count as overflow; negatives as bin 0).
    pub fn add(&mut self, v: f64) {
        if v.is_finite() && v < self.upper {
            let i = ((v.max(0.0) / self.bin_width) as usize).min(self.counts.len() - 1);
            self.counts[i] += 1;
        } else {
            self.overflow += 1;
        }
    }

    pub fn extend(&mut self, values: impl IntoIterator<Item = f64>) {
        for v in values {
            self.add(v);
        }
    }

    /// Total number of values counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum::<u64>() + self.overflow
    }
}

const PANEL_W: usize = 640;
const PANEL_H: usize = 200;
const MARGIN: usize = 16;
const GAP: usize = 12;
const OVERFLOW_W: usize = 16;

/// Renders the histograms as panels stacked top to bottom: grey bars (linear height, scaled
/// to each panel's largest bin), black axes, red lines at the marks, an orange overflow bar.
pub fn render(histograms: &[&Histogram]) -> RgbImage {
    let n = histograms.len().max(1);
    let mut img = RgbImage::filled(PANEL_W, PANEL_H * n, [255, 255, 255]);
    for (p, h) in histograms.iter().enumerate() {
        draw_panel(&mut img, p * PANEL_H, h);
    }
    img
}

fn fill(img: &mut RgbImage, x0: usize, x1: usize, y0: usize, y1: usize, c: [u8; 3]) {
    let (w, h) = img.dims();
    for y in y0.min(h)..y1.min(h) {
        for x in x0.min(w)..x1.min(w) {
            *img.at_mut(x, y) = c;
        }
    }
}

fn draw_panel(img: &mut RgbImage, top: usize, h: &Histogram) {
    let plot_x0 = MARGIN;
    let plot_x1 = PANEL_W - MARGIN - GAP - OVERFLOW_W;
    let base = top + PANEL_H - MARGIN;
    let plot_h = PANEL_H - 2 * MARGIN;
    let max = h
        .counts
        .iter()
        .copied()
        .chain([h.overflow])
        .max()
        .unwrap_or(0)
        .max(1);
    let height = |c: u64| ((c as f64 / max as f64) * plot_h as f64).round() as usize;
    let bins = h.counts.len().max(1);
    let span = plot_x1 - plot_x0;
    for (i, &c) in h.counts.iter().enumerate() {
        let x0 = plot_x0 + i * span / bins;
        let x1 = (plot_x0 + (i + 1) * span / bins).max(x0 + 1);
        // One-pixel gaps between bars when they are wide enough to afford it.
        let x1b = if x1 - x0 > 3 { x1 - 1 } else { x1 };
        fill(img, x0, x1b, base - height(c), base, [110, 110, 120]);
    }
    let ox = PANEL_W - MARGIN - OVERFLOW_W;
    fill(
        img,
        ox,
        ox + OVERFLOW_W,
        base - height(h.overflow),
        base,
        [240, 150, 30],
    );
    for &m in &h.marks {
        if m.is_finite() && m >= 0.0 && m <= h.upper {
            let x = plot_x0 + ((m / h.upper) * span as f64).round() as usize;
            fill(img, x, x + 1, top + MARGIN, base, [220, 30, 30]);
        }
    }
    // Axes: the baseline under the bars and a y axis at the left.
    fill(img, plot_x0, PANEL_W - MARGIN, base, base + 1, [0, 0, 0]);
    fill(img, plot_x0 - 1, plot_x0, top + MARGIN, base + 1, [0, 0, 0]);
    // Panel separator.
    if top > 0 {
        fill(img, 0, PANEL_W, top, top + 1, [200, 200, 200]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binning_and_overflow() {
        let mut h = Histogram::new("x", 4.0, 4, vec![1.0]);
        h.extend([0.0, 0.99, 1.0, 3.999, 4.0, f64::NAN, -1.0]);
        assert_eq!(h.counts, vec![3, 1, 0, 1]);
        assert_eq!(h.overflow, 2);
        assert_eq!(h.total(), 7);
    }

    #[test]
    fn renders_bars_marks_and_overflow() {
        let mut h = Histogram::new("x", 4.0, 4, vec![2.0]);
        h.extend([0.5, 0.5, 5.0]);
        let img = render(&[&h, &h]);
        assert_eq!(img.dims(), (PANEL_W, 2 * PANEL_H));
        // The tallest bar (bin 0) reaches the top of the plot area.
        assert_eq!(*img.at(MARGIN + 5, MARGIN + 1), [110, 110, 120]);
        // The red mark at 2.0 sits in the middle of the plot span.
        let span = PANEL_W - 2 * MARGIN - GAP - OVERFLOW_W;
        assert_eq!(*img.at(MARGIN + span / 2, PANEL_H / 2), [220, 30, 30]);
        // Overflow bar, half height.
        let ox = PANEL_W - MARGIN - OVERFLOW_W + 2;
        assert_eq!(*img.at(ox, PANEL_H - MARGIN - 2), [240, 150, 30]);
    }
}
