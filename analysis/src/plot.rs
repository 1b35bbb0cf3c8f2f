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
    let (bold, light) = log_key_points(f0, f1);
    for (k, area) in [top, bottom].iter().enumerate() {
        let (lo, hi, label) = if k == 0 {
            // The legend sits in headroom above the data, never on it.
            let (lo, hi) = (m0 - 2.0, m1 + 2.0);
            (
                lo,
                with_headroom(lo, hi, curves.len(), 400),
                "magnitude [dB]",
            )
        } else {
            (p0 - 10.0, p1 + 10.0, "phase [deg]")
        };
        let mut cb = ChartBuilder::on(area);
        cb.margin(12).x_label_area_size(40).y_label_area_size(70);
        if k == 0 {
            cb.caption(title, (FONT, caption_px(title)));
        }
        let x = (f0..f1)
            .log_scale()
            .with_key_points(bold.clone())
            .with_light_points(light.clone());
        let mut chart = cb.build_cartesian_2d(x, lo..hi).map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("frequency [Hz]")
            .y_desc(label)
            .x_label_formatter(&|f| hz_label(*f))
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

/// The legend box every plot draws, in the upper right corner, where [`with_headroom`] keeps
/// the data out.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
}

/// A caption's font size: 22 px, smaller for a title that would not fit the 1000 px width
/// (DejaVu Sans averages about 0.55 em per character).
fn caption_px(title: &str) -> u32 {
    let chars = title.chars().count().max(1) as f64;
    (960.0 / (0.55 * chars)).clamp(11.0, 22.0) as u32
}

/// Height of one legend row, and the legend box's padding, px (14 px text).
const LEGEND_ROW_PX: f64 = 19.0;
const LEGEND_PAD_PX: f64 = 22.0;

/// The top of a y range `lo..hi` raised so that a legend of `rows` rows fits above the data
/// in a panel `panel_px` high (axis labels and caption included, about 110 px).
fn with_headroom(lo: f64, hi: f64, rows: usize, panel_px: u32) -> f64 {
    let plot_px = (f64::from(panel_px) - 110.0).max(100.0);
    let legend_px = rows as f64 * LEGEND_ROW_PX + LEGEND_PAD_PX;
    let frac = (legend_px / plot_px).min(0.6);
    hi + (hi - lo) * frac / (1.0 - frac)
}

/// Labelled (1, 2, 5 per decade) and grid-only (every integer multiple) frequencies within
/// `f0..=f1`, so that every decade of a Bode plot can be read.
fn log_key_points(f0: f64, f1: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    if !(f0 > 0.0 && f1 > f0 && f0.is_finite() && f1.is_finite()) {
        return (bold, light);
    }
    let (d0, d1) = (f0.log10().floor() as i32, f1.log10().ceil() as i32);
    for d in d0..=d1.min(d0 + 12) {
        let decade = 10f64.powi(d);
        for m in 1..10 {
            let f = decade * f64::from(m);
            if f < f0 * (1.0 - 1e-9) || f > f1 * (1.0 + 1e-9) {
                continue;
            }
            if matches!(m, 1 | 2 | 5) {
                bold.push(f);
            } else {
                light.push(f);
            }
        }
    }
    (bold, light)
}

/// A frequency label without trailing zeros: 0.5, 2, 10, 200.
fn hz_label(f: f64) -> String {
    if f >= 1.0 {
        format!("{f:.0}")
    } else {
        let s = format!("{f:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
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

/// One panel of a [`panels_png`] figure: the series that share a unit, and the y-axis label
/// that names it.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// The y-axis label with its unit, such as `force [N]`.
    pub y_label: String,
    /// The series drawn in it.
    pub series: Vec<Series>,
}

/// Height of one [`panels_png`] panel, px.
const PANEL_PX: u32 = 420;

/// Draws `series` (x against y, usually time) into a PNG, the axes 5 % wider than the data:
/// one panel, so every series must share the unit `y_label` names.
pub fn time_series_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    panels_png(
        path,
        title,
        x_label,
        &[Panel {
            y_label: y_label.to_string(),
            series: series.to_vec(),
        }],
    )
}

/// Draws `panels` one above the other on a shared x axis (usually time): each panel has its own
/// y axis, so quantities in different units never share one. Non-finite points are left out,
/// every point lies inside its panel's frame, and the legend sits in headroom above the data.
pub fn panels_png(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> Result<(), PlotError> {
    register_font();
    if panels.is_empty()
        || panels
            .iter()
            .all(|p| p.series.iter().all(|s| s.points.is_empty()))
    {
        return Err(err(path, "no points"));
    }
    let n = u32::try_from(panels.len()).map_err(|e| err(path, e))?;
    let root = BitMapBackend::new(path, (1000, CAPTION_PX + PANEL_PX * n)).into_drawing_area();
    draw_panels(&root, title, x_label, panels).map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

/// Height of the figure's caption, px.
const CAPTION_PX: u32 = 40;

/// A plotting area in pixels: (x range, y range).
type PixelArea = (std::ops::Range<i32>, std::ops::Range<i32>);

/// Draws [`panels_png`]'s figure on `root`; returns each panel's plotting area, the frame that
/// every point must lie in.
fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> Result<Vec<PixelArea>, String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, (FONT, caption_px(title))).map_err(e)?;
    let all: Vec<Series> = panels.iter().flat_map(|p| p.series.clone()).collect();
    let (x0, x1) = range(&all, |p| p.0);
    let areas = root.split_evenly((panels.len(), 1));
    let mut frames = Vec::with_capacity(panels.len());
    let mut color = 0usize;
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let (y0, y1) = range(&panel.series, |p| p.1);
        let y1 = with_headroom(y0, y1, panel.series.len(), PANEL_PX);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label.as_str())
            .label_style((FONT, 14))
            .draw()
            .map_err(e)?;
        for s in &panel.series {
            let c = COLORS[color % COLORS.len()];
            color += 1;
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite());
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(e)?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        draw_legend(&mut chart).map_err(e)?;
        frames.push(chart.plotting_area().get_pixel_range());
    }
    Ok(frames)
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

    #[test]
    fn every_decade_of_a_bode_axis_is_labelled() {
        // A 1.5-64 Hz fit band: labels at 2 and 5 below 10 Hz, not only 10-60.
        let (bold, light) = log_key_points(1.5, 64.0);
        assert_eq!(bold, [2.0, 5.0, 10.0, 20.0, 50.0]);
        assert!(light.contains(&3.0) && light.contains(&60.0) && !light.contains(&1.0));
        let (bold, _) = log_key_points(0.2, 3.0);
        assert_eq!(bold, [0.2, 0.5, 1.0, 2.0]);
        assert_eq!(hz_label(0.5), "0.5");
        assert_eq!(hz_label(20.0), "20");
        assert!(log_key_points(0.0, 10.0).0.is_empty());
    }

    #[test]
    fn the_legend_has_room_above_the_data() {
        // Four legend rows in a 420 px panel: the data keeps the lower part of the axis.
        let top = with_headroom(0.0, 1.0, 4, PANEL_PX);
        let legend_px = 4.0 * LEGEND_ROW_PX + LEGEND_PAD_PX;
        let plot_px = f64::from(PANEL_PX) - 110.0;
        // The data's top (1.0) lies below the legend's bottom edge.
        assert!(1.0 / top <= 1.0 - legend_px / plot_px + 1e-9, "top {top}");
        assert!(top < 2.0, "not more headroom than needed: {top}");
    }

    #[test]
    fn every_trace_stays_inside_its_panels_frame() {
        register_font();
        // A spike, a NaN, an infinity and a far outlier in x: all finite points set the axes,
        // the rest are left out, so no series pixel may lie outside a plotting area.
        let spiky = Series {
            name: "spiky".into(),
            points: (0..200)
                .map(|i| {
                    let x = f64::from(i) * 1e-2;
                    let y = match i {
                        50 => 1e4,
                        60 => f64::NAN,
                        70 => f64::INFINITY,
                        _ => (x * 9.0).sin(),
                    };
                    (x, y)
                })
                .chain([(50.0, 0.0)])
                .collect(),
        };
        let panels = [
            Panel {
                y_label: "a [N]".into(),
                series: vec![spiky.clone()],
            },
            Panel {
                y_label: "b [degC]".into(),
                series: vec![Series {
                    name: "flat".into(),
                    points: vec![(0.0, 25.0), (1.0, 25.0)],
                }],
            },
        ];
        let (w, h) = (1000u32, CAPTION_PX + 2 * PANEL_PX);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        let frames = {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let f = draw_panels(&root, "frame", "t [s]", &panels).unwrap();
            root.present().unwrap();
            f
        };
        assert_eq!(frames.len(), 2);
        let series_colors = [COLORS[0], COLORS[1]];
        let mut inside = 0usize;
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let i = ((y as u32 * w + x as u32) * 3) as usize;
                let px = RGBColor(buf[i], buf[i + 1], buf[i + 2]);
                if !series_colors.contains(&px) {
                    continue;
                }
                let in_frame = frames
                    .iter()
                    .any(|(fx, fy)| fx.contains(&x) && fy.contains(&y));
                // The legend's sample lines are drawn in the series colours too, inside the frame.
                assert!(
                    in_frame,
                    "a trace pixel at ({x}, {y}) lies outside every frame"
                );
                inside += 1;
            }
        }
        assert!(inside > 500, "the traces were not drawn: {inside} pixels");
    }

    #[test]
    fn writes_one_panel_per_unit_and_refuses_nothing_to_draw() {
        let dir = std::env::temp_dir().join(format!("vlca-analysis-panels-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s = |name: &str, k: f64| Series {
            name: name.into(),
            points: (0..100)
                .map(|i| (f64::from(i) * 1e-2, k * f64::from(i)))
                .collect(),
        };
        let p = dir.join("panels.png");
        panels_png(
            &p,
            "t",
            "time [s]",
            &[
                Panel {
                    y_label: "force [N]".into(),
                    series: vec![s("force_n", 10.0), s("load_cell_n", 9.0)],
                },
                Panel {
                    y_label: "temperature [degC]".into(),
                    series: vec![Series {
                        name: "with a gap".into(),
                        points: vec![(0.0, 25.0), (0.5, f64::NAN), (1.0, 26.0)],
                    }],
                },
            ],
        )
        .unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // Two panels: the image is two panel heights tall (PNG IHDR height, big-endian).
        let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
        assert_eq!(h, CAPTION_PX + 2 * PANEL_PX);
        assert!(panels_png(&dir.join("none.png"), "t", "x", &[]).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
