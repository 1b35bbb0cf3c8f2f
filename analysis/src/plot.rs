//! Bode plots of measured against analytic responses, as PNG for `docs/img/` (plotters bitmap
//! backend; text in DejaVu Sans from the `dejavu` crate, so no system fonts are needed).

use crate::complex::Complex;
use crate::freq::unwrap_near;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT: &str = "sans-serif";
const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// One curve: legend, dashed (analytic) or solid (measured), points (Hz, response).
#[derive(Clone, Debug)]
pub struct Curve {
    /// Legend text.
    pub name: String,
    /// Drawn thin when true (the analytic model), thick otherwise (measured).
    pub model: bool,
    /// Index into the colour cycle (a measured curve and its model share one).
    pub color: usize,
    /// (frequency Hz, response).
    pub points: Vec<(f64, Complex)>,
}

/// Errors of the plotter.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {msg}")]
pub struct PlotError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub msg: String,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

/// Draws magnitude (dB) and unwrapped phase (degrees) of `curves` into a PNG at `path`.
pub fn bode_png(path: &Path, title: &str, curves: &[Curve]) -> Result<(), PlotError> {
    register_font();
    let data: Vec<Vec<(f64, f64, f64)>> = curves
        .iter()
        .map(|c| {
            let mut prev: Option<f64> = None;
            c.points
                .iter()
                .map(|&(hz, h)| {
                    let raw = h.arg().to_degrees();
                    let ph = prev.map_or(raw, |p| unwrap_near(raw, p));
                    prev = Some(ph);
                    (hz, h.db(), ph)
                })
                .collect()
        })
        .collect();
    let all = data.iter().flatten();
    let (mut f0, mut f1, mut m0, mut m1, mut p0, mut p1) = (
        f64::INFINITY,
        0.0f64,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(f, m, p) in all {
        f0 = f0.min(f);
        f1 = f1.max(f);
        m0 = m0.min(m);
        m1 = m1.max(m);
        p0 = p0.min(p);
        p1 = p1.max(p);
    }
    if !(f0.is_finite() && f1 > f0) {
        return Err(err(path, "no points"));
    }
    let root = BitMapBackend::new(path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (top, bottom) = root.split_vertically(400);
    for (k, area) in [top, bottom].iter().enumerate() {
        let (lo, hi, label) = if k == 0 {
            (m0 - 2.0, m1 + 2.0, "magnitude [dB]")
        } else {
            (p0 - 10.0, p1 + 10.0, "phase [deg]")
        };
        let mut cb = ChartBuilder::on(area);
        cb.margin(12).x_label_area_size(40).y_label_area_size(70);
        if k == 0 {
            cb.caption(title, (FONT, 22));
        }
        let mut chart = cb
            .build_cartesian_2d((f0..f1).log_scale(), lo..hi)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("frequency [Hz]")
            .y_desc(label)
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| err(path, e))?;
        for (c, d) in curves.iter().zip(&data) {
            let color = COLORS[c.color % COLORS.len()];
            let style = if c.model {
                color.stroke_width(1)
            } else {
                color.stroke_width(3)
            };
            let pts: Vec<(f64, f64)> = d
                .iter()
                .map(|&(f, m, p)| (f, if k == 0 { m } else { p }))
                .collect();
            let series = chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(|e| err(path, e))?;
            if k == 0 {
                series
                    .label(c.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            }
        }
        if k == 0 {
            chart
                .configure_series_labels()
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(path, e))?;
        }
    }
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}
