//! Frequency-domain figures of merit: gain and phase margins, -3 dB bandwidth, resonant peak.
//!
//! All functions take a frequency response as a closure `f(ω) -> H(jω)` and search a dense
//! logarithmic grid, then refine each crossing by bisection. Phases are unwrapped along the grid
//! from the lowest frequency, so a loop with a delay `e^{-Ts}` gets its true phase below -180°.

use crate::complex::{Complex, ComplexExt};
use core::f64::consts::PI;

pub use vlca_analysis::complex::unwrap_near;
pub use vlca_analysis::ident::log_grid_hz;

/// Points per decade of the search grid.
const GRID_PER_DECADE: usize = 400;

/// Angular frequency of `hz`.
pub fn rad_s(hz: f64) -> f64 {
    2.0 * PI * hz
}

/// One point of a frequency response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Frequency, Hz.
    pub hz: f64,
    /// Magnitude, dB.
    pub mag_db: f64,
    /// Unwrapped phase, degrees.
    pub phase_deg: f64,
}

/// Samples `h` on a grid and unwraps the phase from the first point.
pub fn bode(h: impl Fn(f64) -> Complex, grid_hz: &[f64]) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(grid_hz.len());
    let mut prev: Option<f64> = None;
    for &hz in grid_hz {
        let z = h(rad_s(hz));
        let raw = z.arg().to_degrees();
        let phase = match prev {
            None => raw,
            Some(p) => unwrap_near(raw, p),
        };
        prev = Some(phase);
        out.push(Point {
            hz,
            mag_db: z.db(),
            phase_deg: phase,
        });
    }
    out
}

/// Stability margins of a loop gain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margins {
    /// Smallest phase margin over all gain crossovers, degrees (`None`: |L| never crosses 1).
    pub phase_margin_deg: Option<f64>,
    /// Gain-crossover frequency of that margin, Hz.
    pub crossover_hz: Option<f64>,
    /// Smallest gain margin over all phase crossovers (-180° + k·360°), dB.
    pub gain_margin_db: Option<f64>,
    /// Phase-crossover frequency of that margin, Hz.
    pub phase_crossover_hz: Option<f64>,
}

/// Bisection on `g(hz)` for a sign change between `a` and `b` (log spaced), 60 steps.
fn bisect(g: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let ga = g(a);
    for _ in 0..60 {
        let m = (a * b).sqrt();
        if (g(m) > 0.0) == (ga > 0.0) {
            a = m;
        } else {
            b = m;
        }
    }
    (a * b).sqrt()
}

/// Gain and phase margins of the loop gain `l(ω)` searched between `from_hz` and `to_hz`.
pub fn margins(l: impl Fn(f64) -> Complex, from_hz: f64, to_hz: f64) -> Margins {
    let grid = log_grid_hz(from_hz, to_hz, GRID_PER_DECADE);
    let pts = bode(&l, &grid);
    let mut out = Margins {
        phase_margin_deg: None,
        crossover_hz: None,
        gain_margin_db: None,
        phase_crossover_hz: None,
    };
    for w in pts.windows(2) {
        let (p0, p1) = (w[0], w[1]);
        if (p0.mag_db > 0.0) != (p1.mag_db > 0.0) {
            let hz = bisect(|f| l(rad_s(f)).db(), p0.hz, p1.hz);
            let ph = unwrap_near(l(rad_s(hz)).arg().to_degrees(), p0.phase_deg);
            let pm = 180.0 + ph;
            if out.phase_margin_deg.is_none_or(|m| pm < m) {
                out.phase_margin_deg = Some(pm);
                out.crossover_hz = Some(hz);
            }
        }
        // Phase crossings of -180 + k·360.
        let k0 = ((p0.phase_deg + 180.0) / 360.0).floor();
        let k1 = ((p1.phase_deg + 180.0) / 360.0).floor();
        if k0 != k1 {
            let target = -180.0 + 360.0 * k0.max(k1);
            let hz = bisect(
                |f| unwrap_near(l(rad_s(f)).arg().to_degrees(), p0.phase_deg) - target,
                p0.hz,
                p1.hz,
            );
            let gm = -l(rad_s(hz)).db();
            // Only crossings below unit gain count: a -180° crossing with |L| > 1 (the DOB's
            // and PID's low-frequency region) is a gain-reduction limit, not a margin.
            if gm > 0.0 && out.gain_margin_db.is_none_or(|m| gm < m) {
                out.gain_margin_db = Some(gm);
                out.phase_crossover_hz = Some(hz);
            }
        }
    }
    out
}

/// Number of closed-loop poles of `1 + L` in the right half plane, by the Nyquist criterion for
/// an open loop `l` with no right-half-plane poles and `origin_poles` poles at `s = 0`.
///
/// The contour runs up the imaginary axis from `from_hz` to `to_hz` (where `|L|` must be small)
/// and around the origin on a small arc to the right; the arc adds `-180°·origin_poles`.
pub fn unstable_closed_loop_poles(
    l: impl Fn(f64) -> Complex,
    origin_poles: u32,
    from_hz: f64,
    to_hz: f64,
) -> i64 {
    let grid = log_grid_hz(from_hz, to_hz, GRID_PER_DECADE * 4);
    let mut total = 0.0;
    let mut prev: Option<f64> = None;
    for &hz in &grid {
        let a = (l(rad_s(hz)) + 1.0).arg().to_degrees();
        if let Some(p) = prev {
            total += unwrap_near(a, p) - p;
        }
        prev = Some(a);
    }
    // Counter-clockwise winding of the closed contour; Z = P - winding with P = 0.
    let winding = (2.0 * total - 180.0 * f64::from(origin_poles)) / 360.0;
    -(winding.round() as i64)
}

/// The -3 dB bandwidth of a closed loop: the first frequency above `from_hz` where the
/// magnitude falls 3 dB below its value at `from_hz`. `None` if it never does below `to_hz`.
pub fn bandwidth_hz(t: impl Fn(f64) -> Complex, from_hz: f64, to_hz: f64) -> Option<f64> {
    let reference_db = t(rad_s(from_hz)).db();
    let g = |hz: f64| t(rad_s(hz)).db() - reference_db + 3.0;
    let grid = log_grid_hz(from_hz, to_hz, GRID_PER_DECADE);
    grid.windows(2)
        .find(|w| g(w[0]) > 0.0 && g(w[1]) <= 0.0)
        .map(|w| bisect(g, w[0], w[1]))
}

/// The largest magnitude of `t` between `from_hz` and `to_hz`: (peak dB, frequency Hz).
pub fn resonant_peak(t: impl Fn(f64) -> Complex, from_hz: f64, to_hz: f64) -> (f64, f64) {
    let grid = log_grid_hz(from_hz, to_hz, GRID_PER_DECADE * 4);
    grid.iter()
        .map(|&hz| (t(rad_s(hz)).db(), hz))
        .fold(
            (f64::NEG_INFINITY, from_hz),
            |a, b| if b.0 > a.0 { b } else { a },
        )
}

/// The largest phase lag (most negative phase, degrees) of `t` between `from_hz` and `to_hz`,
/// unwrapped from `from_hz`.
pub fn max_phase_lag_deg(t: impl Fn(f64) -> Complex, from_hz: f64, to_hz: f64) -> f64 {
    bode(t, &log_grid_hz(from_hz, to_hz, GRID_PER_DECADE))
        .iter()
        .map(|p| p.phase_deg)
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_with_delay_has_the_textbook_margins() {
        // L = ωc/s · e^{-Ts}: crossover at ωc, PM = 90° - ωc T, GM at ω = π/(2T).
        let wc = 100.0;
        let t = 1e-3;
        let l = |w: f64| Complex::real(wc) / Complex::jw(w) * Complex::jw(-w * t).exp();
        let m = margins(l, 0.1, 10_000.0);
        let pm = m.phase_margin_deg.unwrap_or(f64::NAN);
        assert!((pm - (90.0 - (wc * t).to_degrees())).abs() < 1e-6, "{pm}");
        assert!((m.crossover_hz.unwrap_or(0.0) - wc / (2.0 * PI)).abs() < 1e-6);
        let w180 = PI / (2.0 * t);
        let gm = -20.0 * (wc / w180).log10();
        assert!((m.gain_margin_db.unwrap_or(0.0) - gm).abs() < 1e-6);
    }

    #[test]
    fn nyquist_count_detects_instability() {
        // L = K/s e^{-sT} is stable for K T < π/2.
        let t = 1e-3;
        for (k, expect_stable) in [
            (100.0, true),
            (1500.0, true),
            (1700.0, false),
            (5000.0, false),
        ] {
            let l = |w: f64| Complex::real(k) / Complex::jw(w) * Complex::jw(-w * t).exp();
            let z = unstable_closed_loop_poles(l, 1, 1e-3, 1e6);
            assert_eq!(z == 0, expect_stable, "K = {k}: Z = {z}");
        }
        // A stable second-order loop without origin poles.
        let l2 = |w: f64| {
            let s = Complex::jw(w);
            Complex::real(4.0) / (s * s * 1e-4 + s * 0.01 + 1.0)
        };
        assert_eq!(unstable_closed_loop_poles(l2, 0, 1e-3, 1e5), 0);
    }

    #[test]
    fn first_order_bandwidth_is_its_pole() {
        let t = |w: f64| 1.0 / (Complex::jw(w) / rad_s(42.0) + 1.0);
        let bw = bandwidth_hz(t, 0.01, 1000.0).unwrap_or(0.0);
        // -3 dB of a first-order lag is at the pole to within 0.01 dB (|H| = 1/√2 is -3.0103 dB).
        assert!((bw - 42.0).abs() < 0.1, "{bw}");
    }

    #[test]
    fn second_order_peak_matches_formula() {
        let zeta: f64 = 0.2;
        let wn = rad_s(10.0);
        let t = |w: f64| {
            let s = Complex::jw(w);
            Complex::real(wn * wn) / (s * s + s * (2.0 * zeta * wn) + wn * wn)
        };
        let (peak_db, hz) = resonant_peak(t, 0.1, 100.0);
        let expect = -20.0 * (2.0 * zeta * (1.0 - zeta * zeta).sqrt()).log10();
        assert!((peak_db - expect).abs() < 1e-3);
        assert!((hz - 10.0 * (1.0 - 2.0 * zeta * zeta).sqrt()).abs() < 0.02);
    }
}
