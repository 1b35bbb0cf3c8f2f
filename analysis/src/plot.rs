//! Bode plots of measured against model responses as PNG: the validation report's figures in
//! `docs/img/` and `vlca sysid`'s `bode.png` (plotters bitmap backend; text in DejaVu Sans from
//! the `dejavu` crate, registered with plotters' `ab_glyph` font backend, so no system fonts
//! are needed), and time series ([`time_series_png`], the host's `vlca plot` and `vlca demo`).

use crate::complex::{unwrap_near, Complex, ComplexExt};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// The font family every plot uses (registered by [`register_font`]).
const FONT: &str = "sans-serif";

/// The colour cycle of the curves.
const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// Registers DejaVu Sans as [`FONT`] (once per process) before anything is drawn.
fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font shipped by the dejavu crate.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// How a curve is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// A thin line: an analytic or fitted model.
    Model,
    /// A thick line: a measured response on a dense grid.
    Measured,
    /// Dots: a measured response at a few frequencies.
    Points,
}

/// One curve: legend, style, colour, points (Hz, response).
#[derive(Clone, Debug)]
pub struct Curve {
    /// Legend text.
    pub name: String,
    /// How it is drawn.
    pub style: Style,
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
            let pts: Vec<(f64, f64)> = d
                .iter()
                .map(|&(f, m, p)| (f, if k == 0 { m } else { p }))
                .collect();
            if c.style == Style::Points {
                let series = chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(|e| err(path, e))?;
                if k == 0 {
                    series
                        .label(c.name.clone())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
                }
                continue;
            }
            let style = if c.style == Style::Model {
                color.stroke_width(1)
            } else {
                color.stroke_width(3)
            };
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
            draw_legend(&mut chart).map_err(|e| err(path, e))?;
        }
    }
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// The legend box every plot draws.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

/// One named line.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

fn range(series: &[Series], pick: impl Fn(&(f64, f64)) -> f64) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in series {
        for p in &s.points {
            let v = pick(p);
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Draws `series` (x against y, usually time) into a PNG, the axes 5 % wider than the data.
pub fn time_series_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    register_font();
    let root = BitMapBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (x0, x1) = range(series, |p| p.0);
    let (y0, y1) = range(series, |p| p.1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FONT, 14))
        .draw()
        .map_err(|e| err(path, e))?;
    for (i, s) in series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
            .map_err(|e| err(path, e))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    draw_legend(&mut chart).map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_bode_png() {
        let dir = std::env::temp_dir().join(format!("vlca-analysis-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let h = |hz: f64| Complex::real(1.0) / (Complex::jw(hz / 10.0) + 1.0);
        let grid = crate::ident::log_space(1.0, 100.0, 20);
        let curves = [Style::Points, Style::Model, Style::Measured].map(|style| Curve {
            name: format!("{style:?}"),
            style,
            color: 0,
            points: grid.iter().map(|&f| (f, h(f))).collect(),
        });
        let b = dir.join("bode.png");
        bode_png(&b, "bode", &curves).unwrap();
        let bytes = std::fs::read(&b).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 1000);
        assert!(bode_png(&dir.join("empty.png"), "none", &[]).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
