//! PNG plots (plotters, bitmap backend, embedded DejaVu Sans so no system fonts are needed).

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

pub fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            plotters::style::FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// One curve of an empirical CDF plot.
pub struct CdfSeries {
    pub label: String,
    pub values: Vec<f64>,
    pub color: RGBColor,
}

/// Colours for series, in order.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(127, 127, 127),
];

/// Empirical CDFs side by side in panels (one panel per `(title, series)`), written to `path`
/// atomically.
pub fn cdf_panels(path: &Path, x_label: &str, panels: &[(String, Vec<CdfSeries>)]) -> Result<()> {
    register_font();
    let (w, h) = (560 * panels.len() as u32, 440);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
        let areas = root.split_evenly((1, panels.len()));
        for (area, (title, series)) in areas.iter().zip(panels) {
            let all: Vec<f64> = series
                .iter()
                .flat_map(|s| s.values.iter().cloned())
                .filter(|v| v.is_finite())
                .collect();
            let (lo, hi) = all
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            let (lo, hi) = if lo.is_finite() && hi > lo {
                let pad = 0.05 * (hi - lo);
                (lo - pad, hi + pad)
            } else if lo.is_finite() {
                (lo - 1.0, lo + 1.0)
            } else {
                (0.0, 1.0)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d(lo..hi, 0.0..1.0)
                .map_err(|e| anyhow!("plot: {e}"))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc("CDF")
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(|e| anyhow!("plot: {e}"))?;
            for s in series {
                let mut v: Vec<f64> = s.values.iter().cloned().filter(|x| x.is_finite()).collect();
                v.sort_by(|a, b| a.total_cmp(b));
                let n = v.len().max(1) as f64;
                let mut pts = vec![(lo, 0.0)];
                for (i, x) in v.iter().enumerate() {
                    pts.push((*x, i as f64 / n));
                    pts.push((*x, (i + 1) as f64 / n));
                }
                pts.push((hi, 1.0));
                let color = s.color;
                chart
                    .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                    .map_err(|e| anyhow!("plot: {e}"))?
                    .label(&s.label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
            }
            draw_legend(&mut chart)?;
        }
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    let img = encode_png(&buf, w, h)?;
    crate::output::write_atomic(path, &img)
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The legend box, lower right, as every bhu plot draws it.
fn draw_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))
}

/// RGB buffer → PNG bytes.
fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let enc = image::codecs::png::PngEncoder::new(&mut out);
        image::ImageEncoder::write_image(enc, rgb, w, h, image::ColorType::Rgb8)?;
    }
    Ok(out)
}

/// One curve of an x–y line plot.
pub struct LineSeries2 {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
}

fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        (0.0, 1.0)
    } else if hi > lo {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        (lo - 1.0, hi + 1.0)
    }
}

/// Line plots side by side, one panel per `(title, y label, series)`, written atomically.
pub fn line_panels(
    path: &Path,
    x_label: &str,
    panels: &[(String, String, Vec<LineSeries2>)],
) -> Result<()> {
    register_font();
    let (w, h) = (560 * panels.len() as u32, 440);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
        for (area, (title, y_label, series)) in
            root.split_evenly((1, panels.len())).iter().zip(panels)
        {
            let (x0, x1) = range_of(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
            let (y0, y1) = range_of(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(56)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| anyhow!("plot: {e}"))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label.as_str())
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(|e| anyhow!("plot: {e}"))?;
            for s in series {
                let color = s.color;
                chart
                    .draw_series(LineSeries::new(s.points.clone(), color.stroke_width(2)))
                    .map_err(|e| anyhow!("plot: {e}"))?
                    .label(&s.label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(|e| anyhow!("plot: {e}"))?;
            }
            draw_legend(&mut chart)?;
        }
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    let img = encode_png(&buf, w, h)?;
    crate::output::write_atomic(path, &img)
}
