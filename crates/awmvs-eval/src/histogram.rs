//! Error histograms and a plain raster rendering of them.
//!
//! The picture is for a glance at the shape (a long tail, a bimodal error, clipping at the
//! outlier cut); the exact bin counts are in the JSON report.

use awmvs_core::RgbImage;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use serde::{Deserialize, Serialize};
use std::sync::Once;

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

/// DejaVu Sans Mono, the font awmvs-net embeds for its training curves (Bitstream Vera
/// licence beside it): text without any system font at run time.
static FONT: &[u8] = include_bytes!("../../../assets/DejaVuSansMono.ttf");
static REGISTER: Once = Once::new();

/// Size of one panel in pixels.
const PANEL_W: u32 = 900;
const PANEL_H: u32 = 320;
const BAR: RGBColor = RGBColor(110, 110, 120);
const OVERFLOW: RGBColor = RGBColor(240, 150, 30);
const MARK: RGBColor = RGBColor(220, 30, 30);

/// Renders the histograms as panels stacked top to bottom with plotters: grey bars (linear
/// counts), red lines at the marks (labelled), the values ≥ `upper` as one orange bar at the
/// right, and the title, totals and axis labels as text.
pub fn render(histograms: &[&Histogram]) -> Result<RgbImage, String> {
    REGISTER.call_once(|| {
        // A font that does not parse leaves plotters without text; the bars still draw.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let n = histograms.len().max(1) as u32;
    let (w, h) = (PANEL_W, PANEL_H * n);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let panels = root.split_evenly((n as usize, 1));
        for (area, hist) in panels.iter().zip(histograms) {
            draw_panel(area, hist).map_err(|e| format!("drawing the histogram: {e}"))?;
        }
        root.present()
            .map_err(|e| format!("drawing the histogram: {e}"))?;
    }
    let pixels = buf
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect::<Vec<_>>();
    RgbImage::from_vec(w as usize, h as usize, pixels)
        .ok_or_else(|| "drawing the histogram: wrong buffer size".to_string())
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn draw_panel(area: &Area<'_>, h: &Histogram) -> Result<(), Box<dyn std::error::Error>> {
    let bins = h.counts.len().max(1) as f64;
    // Room for the overflow bar: two bin widths past `upper`, after a one-bin gap.
    let x_max = h.upper + 3.0 * h.bin_width;
    let y_max = h
        .counts
        .iter()
        .copied()
        .chain([h.overflow])
        .max()
        .unwrap_or(0)
        .max(1) as f64;
    let caption = format!(
        "{}: {} values ({} ≥ {}, orange)",
        h.what,
        h.total(),
        h.overflow,
        short(h.upper)
    );
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max * 1.05)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(WHITE)
        .x_desc(format!("{} bins of {}", bins, short(h.bin_width)))
        .y_desc("count")
        .x_label_formatter(&|x| short(*x))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .label_style(("sans-serif", 13))
        .draw()?;
    chart.draw_series(h.counts.iter().enumerate().map(|(i, &c)| {
        let x0 = i as f64 * h.bin_width;
        Rectangle::new(
            [(x0, 0.0), (x0 + h.bin_width * 0.92, c as f64)],
            BAR.filled(),
        )
    }))?;
    let ox = h.upper + h.bin_width;
    chart.draw_series(std::iter::once(Rectangle::new(
        [(ox, 0.0), (ox + 2.0 * h.bin_width, h.overflow as f64)],
        OVERFLOW.filled(),
    )))?;
    for &m in h
        .marks
        .iter()
        .filter(|m| m.is_finite() && **m >= 0.0 && **m <= h.upper)
    {
        chart.draw_series(LineSeries::new(
            [(m, 0.0), (m, y_max)],
            MARK.stroke_width(1),
        ))?;
        chart.draw_series(std::iter::once(Text::new(
            short(m),
            (m, y_max),
            ("sans-serif", 12).into_font().color(&MARK),
        )))?;
    }
    Ok(())
}

/// A compact number for labels: `5`, `0.25`, `1.2e-5`.
fn short(v: f64) -> String {
    if v == 0.0 || (1e-3..1e5).contains(&v.abs()) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.1e}")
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
    fn renders_bars_marks_overflow_and_text() {
        let mut h = Histogram::new("x", 4.0, 4, vec![2.0]);
        h.extend([0.5, 0.5, 5.0]);
        let img = render(&[&h, &h]).unwrap();
        assert_eq!(img.dims(), (PANEL_W as usize, 2 * PANEL_H as usize));
        let count = |c: RGBColor| img.data().iter().filter(|p| **p == [c.0, c.1, c.2]).count();
        assert!(count(BAR) > 1000, "bars drawn");
        assert!(count(OVERFLOW) > 200, "overflow bar drawn");
        assert!(count(MARK) > 100, "mark drawn");
        // Text: dark anti-aliased pixels that are neither bars nor axes.
        let grey = img
            .data()
            .iter()
            .filter(|p| p[0] == p[1] && p[1] == p[2] && p[0] > 30 && p[0] < 200)
            .count();
        assert!(grey > 200, "labels drawn ({grey} grey pixels)");
    }

    #[test]
    fn short_labels() {
        assert_eq!(short(5.0), "5");
        assert_eq!(short(0.25), "0.25");
        assert_eq!(short(0.0), "0");
        assert_eq!(short(1.2e-5), "1.2e-5");
    }
}
