//! PNG plots (time series and Bode plots), drawn by `vlca_analysis::plot` and reported as
//! [`HostError`]s.

use std::path::Path;

use vlca_analysis::plot::{self as analysis_plot, Curve, Style};

use crate::error::{HostError, Result};
use crate::sysid::FreqPoint;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> HostError {
    HostError::file(path, format!("plot: {e}"))
}

pub use analysis_plot::{Panel, Series};

/// Draws `panels` one above the other against time, each with its own y axis
/// (`vlca_analysis::plot::panels_png`).
pub fn panels_png(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    analysis_plot::panels_png(path, title, x_label, panels).map_err(|e| plot_err(path, e.msg))
}

/// Draws `series` against time into a PNG (`vlca_analysis::plot::time_series_png`).
pub fn time_series_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    analysis_plot::time_series_png(path, title, x_label, y_label, series)
        .map_err(|e| plot_err(path, e.msg))
}

/// A Bode plot (magnitude in dB and phase in degrees against log frequency) of a measured
/// response as dots and, optionally, a model as a line (`vlca_analysis::plot::bode_png`).
pub fn bode_png(
    path: &Path,
    title: &str,
    measured: &[FreqPoint],
    model: Option<&[FreqPoint]>,
) -> Result<()> {
    let curve = |name: &str, style, color, pts: &[FreqPoint]| Curve {
        name: name.to_string(),
        style,
        color,
        points: pts.iter().map(|p| (p.f_hz, p.h)).collect(),
    };
    let mut curves = vec![curve("measured", Style::Points, 0, measured)];
    if let Some(m) = model {
        curves.push(curve("fitted model", Style::Model, 1, m));
    }
    analysis_plot::bode_png(path, title, &curves).map_err(|e| plot_err(path, e.msg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_pngs_with_text() {
        let dir = std::env::temp_dir().join(format!("vlca-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("ts.png");
        let s = Series {
            name: "sine".into(),
            points: (0..100)
                .map(|i| (i as f64 * 0.01, (i as f64 * 0.1).sin()))
                .collect(),
        };
        time_series_png(&p, "test", "t [s]", "y", &[s]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let pts: Vec<FreqPoint> = crate::sysid::log_space(1.0, 100.0, 20)
            .into_iter()
            .map(|f| FreqPoint {
                f_hz: f,
                h: crate::sysid::Complex::new(1.0, 0.0),
                mag_db: -f.log10() * 20.0,
                phase_deg: -f,
            })
            .collect();
        let b = dir.join("bode.png");
        bode_png(&b, "bode", &pts, Some(&pts)).unwrap();
        assert!(std::fs::metadata(&b).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).ok();
    }
}
