//! `RUN/curves.png`: loss and depth error against the step, drawn with plotters into a
//! buffer and written as PNG through awmvs-io (atomically, so a viewer never sees half a file).
//!
//! Text uses DejaVu Sans Mono embedded in the binary (`assets/`, Bitstream Vera licence), so
//! the picture needs no system font at run time.

use crate::TrainError;
use crate::metrics::{MetricsRecord, Split};
use awmvs_core::RgbImage;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../../../assets/DejaVuSansMono.ttf");
static REGISTER: Once = Once::new();

/// Picture size in pixels.
const WIDTH: u32 = 1000;
const HEIGHT: u32 = 720;

fn series(
    history: &[MetricsRecord],
    split: Split,
    f: impl Fn(&MetricsRecord) -> f64,
) -> Vec<(f64, f64)> {
    history
        .iter()
        .filter(|r| r.split == split)
        .map(|r| (r.step as f64, f(r)))
        .filter(|(_, y)| y.is_finite())
        .collect()
}

/// Bounds of the y values (with a margin), `(0, 1)` if there are none.
fn y_range(all: &[&[(f64, f64)]]) -> (f64, f64) {
    let ys = all.iter().flat_map(|s| s.iter().map(|p| p.1));
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

fn plot_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> TrainError + '_ {
    move |e| TrainError::io(path, format!("drawing the curves: {e}"))
}

fn register() {
    REGISTER.call_once(|| {
        // A font that does not parse leaves plotters without text; the plot itself still works.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Writes an RGB8 plot buffer of `width x height` as PNG (atomically).
fn write_buffer(path: &Path, buf: &[u8], width: u32, height: u32) -> Result<(), TrainError> {
    let pixels = buf.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let image = RgbImage::from_vec(width as usize, height as usize, pixels)
        .ok_or_else(|| TrainError::io(path, "plot buffer has the wrong size"))?;
    awmvs_io::write_png_rgb8(path, &image).map_err(|e| TrainError::io(path, e))
}

/// Draws the loss (top) and the depth error in intervals (bottom) of `history` to `path`.
pub fn draw_curves(path: &Path, history: &[MetricsRecord]) -> Result<(), TrainError> {
    register();
    let err = plot_err(path);
    let mut buf = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let (top, bottom) = root.split_vertically(HEIGHT / 2);
        let max_step = history.iter().map(|r| r.step).max().unwrap_or(1).max(1) as f64;

        let train_loss = series(history, Split::Train, |r| r.loss);
        let epoch_loss = series(history, Split::TrainEpoch, |r| r.loss);
        let val_loss = series(history, Split::Val, |r| r.loss);
        let (lo, hi) = y_range(&[&train_loss, &epoch_loss, &val_loss]);
        let mut chart = ChartBuilder::on(&top)
            .caption("loss", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..max_step, lo..hi)
            .map_err(&err)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc("loss")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(&err)?;
        let light = RGBColor(150, 180, 230);
        chart
            .draw_series(LineSeries::new(train_loss, light.stroke_width(1)))
            .map_err(&err)?
            .label("train (step)")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], light));
        chart
            .draw_series(LineSeries::new(epoch_loss.clone(), BLUE.stroke_width(2)))
            .map_err(&err)?
            .label("train (epoch mean)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(epoch_loss.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
            .map_err(&err)?;
        chart
            .draw_series(LineSeries::new(val_loss.clone(), RED.stroke_width(2)))
            .map_err(&err)?
            .label("validation")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        chart
            .draw_series(val_loss.iter().map(|p| Circle::new(*p, 3, RED.filled())))
            .map_err(&err)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(&err)?;

        let val_err = series(history, Split::Val, |r| r.mae_intervals);
        let epoch_err = series(history, Split::TrainEpoch, |r| r.mae_intervals);
        let step_err = series(history, Split::Train, |r| r.mae_intervals);
        let (lo, hi) = y_range(&[&val_err, &epoch_err, &step_err]);
        let mut chart = ChartBuilder::on(&bottom)
            .caption(
                "mean absolute depth error (hypothesis intervals)",
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..max_step, lo..hi)
            .map_err(&err)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc("intervals")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(&err)?;
        chart
            .draw_series(LineSeries::new(step_err, light.stroke_width(1)))
            .map_err(&err)?
            .label("train (step)")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], light));
        chart
            .draw_series(LineSeries::new(epoch_err.clone(), BLUE.stroke_width(2)))
            .map_err(&err)?
            .label("train (epoch mean)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(epoch_err.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
            .map_err(&err)?;
        chart
            .draw_series(LineSeries::new(val_err.clone(), RED.stroke_width(2)))
            .map_err(&err)?
            .label("validation")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        chart
            .draw_series(val_err.iter().map(|p| Circle::new(*p, 3, RED.filled())))
            .map_err(&err)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(&err)?;
        root.present().map_err(&err)?;
    }
    write_buffer(path, &buf, WIDTH, HEIGHT)
}

/// One bar of a [`BarPanel`]: a value (`None`: nothing to draw, e.g. an empty cloud) with a
/// whisker of `± err` (a standard deviation over seeds; 0 draws none).
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    pub label: String,
    pub value: Option<f64>,
    pub err: f64,
}

/// One panel of [`draw_bars`]: horizontal bars, one per label, top to bottom in order.
#[derive(Debug, Clone, PartialEq)]
pub struct BarPanel {
    pub title: String,
    /// Unit of the value axis.
    pub unit: String,
    pub bars: Vec<Bar>,
}

/// Draws `panels` as a grid of `columns` horizontal bar charts with error whiskers to `path`
/// (e.g. the ablation's metrics per variant). Horizontal bars leave room for long labels.
pub fn draw_bars(path: &Path, panels: &[BarPanel], columns: usize) -> Result<(), TrainError> {
    register();
    let err = plot_err(path);
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let (pw, ph) = (
        520u32,
        60 + 40 * panels.iter().map(|p| p.bars.len()).max().unwrap_or(1) as u32 + 60,
    );
    let (width, height) = (pw * columns as u32, ph * rows as u32);
    let mut buf = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let areas = root.split_evenly((rows, columns));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            let n = panel.bars.len().max(1);
            let hi = panel
                .bars
                .iter()
                .filter_map(|b| b.value.map(|v| v + b.err.max(0.0)))
                .filter(|v| v.is_finite())
                .fold(0.0f64, f64::max);
            let hi = if hi > 0.0 { hi * 1.1 } else { 1.0 };
            let labels: Vec<String> = panel.bars.iter().map(|b| b.label.clone()).collect();
            // The segmented range is inclusive: n − 1 gives n rows (one bar keeps two rows,
            // since a range of one value has no extent).
            let top = if n > 1 { n - 1 } else { 1 };
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(170)
                .build_cartesian_2d(0.0..hi, (0..top).into_segmented())
                .map_err(&err)?;
            let label_of = |v: &SegmentValue<usize>| match v {
                // Segment i is drawn from the top: bar 0 first.
                SegmentValue::CenterOf(i) | SegmentValue::Exact(i) if *i < n => {
                    labels.get(n - 1 - *i).cloned().unwrap_or_default()
                }
                SegmentValue::CenterOf(_) | SegmentValue::Exact(_) => String::new(),
                SegmentValue::Last => String::new(),
            };
            chart
                .configure_mesh()
                .disable_y_mesh()
                .x_desc(&panel.unit)
                .y_labels(n)
                .y_label_formatter(&label_of)
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(&err)?;
            for (k, bar) in panel.bars.iter().enumerate() {
                let Some(v) = bar.value.filter(|v| v.is_finite()) else {
                    continue;
                };
                let i = n - 1 - k;
                let colour = Palette99::pick(k).to_rgba();
                let mut rect = Rectangle::new(
                    [
                        (0.0, SegmentValue::Exact(i)),
                        (v.max(0.0), SegmentValue::Exact(i + 1)),
                    ],
                    colour.filled(),
                );
                rect.set_margin(6, 6, 0, 0);
                chart.draw_series(std::iter::once(rect)).map_err(&err)?;
                if bar.err > 0.0 && bar.err.is_finite() {
                    let y = SegmentValue::CenterOf(i);
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            [((v - bar.err).max(0.0), y.clone()), (v + bar.err, y)],
                            BLACK.stroke_width(2),
                        )))
                        .map_err(&err)?;
                }
            }
        }
        root.present().map_err(&err)?;
    }
    write_buffer(path, &buf, width, height)
}
