//! Frequency-response identification from time series, and the fits of the actuator's model.
//!
//! - [`dft_at`], [`fourier_at`]: the Fourier transform of a record at one frequency, by a
//!   rotating phasor (single bins at chosen frequencies, which an FFT's fixed grid does not
//!   give).
//! - [`ExpChirp`]: the exponential (logarithmic) sine sweep the paper uses (docs/paper.md §6: "an
//!   exponential chirp ... with a second-order fit").
//! - [`frf`]: the frequency response `Y/U` at chosen frequencies, as an H1 estimate
//!   `Σ Y U* / Σ |U|²` over a few neighbouring frequencies, with `U`, `Y` the Fourier
//!   transforms of the whole (baseline-removed) record. For a linear system whose response has
//!   died out by the end of the record this is exact; the quiet tail after the sweep ensures it.
//! - [`fit_second_order`]: `H(s) = g e^{-sτ} / (a s² + b s + 1)` by Sanathanan–Koerner
//!   iterations on the linearised (Levy) equations, with the pure delay `τ` found by a scalar
//!   search. For the blocked actuator `g = N`, `a = M/k_r`, `b = B/k_r` (docs/paper.md §1).
//! - [`frequency_response`] and [`fit_plant`] (what `vlca sysid` runs): single-bin responses
//!   of a recorded input/output pair, and a fit of the blocked actuator's physical model
//!   `x_r / i_q = N e^{-sτ} / (M s² + B s + k_r)` with the force per amp `N` known (η k_τ N_m,
//!   from the data sheet), so that the coefficients of `1/H` give `k_r`, `B` and `M`
//!   separately; the delay `τ` by search over a grid.

use crate::complex::{Complex, ComplexExt};
use crate::search::golden_section_min;
use core::f64::consts::PI;

/// An exponential chirp `sin(φ(t))` whose instantaneous frequency rises from `f0_hz` to
/// `f1_hz` in `duration_s` as `f0 (f1/f0)^{t/T}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpChirp {
    /// Start frequency, Hz.
    pub f0_hz: f64,
    /// End frequency, Hz.
    pub f1_hz: f64,
    /// Sweep duration, s.
    pub duration_s: f64,
}

impl ExpChirp {
    /// The sweep value at time `t_s` (0 outside `[0, duration]`).
    pub fn value(&self, t_s: f64) -> f64 {
        if !(0.0..=self.duration_s).contains(&t_s) {
            return 0.0;
        }
        let k = (self.f1_hz / self.f0_hz).ln() / self.duration_s;
        let phase = 2.0 * PI * self.f0_hz * ((k * t_s).exp() - 1.0) / k;
        phase.sin()
    }

    /// Instantaneous frequency at `t_s`, Hz.
    pub fn frequency_hz(&self, t_s: f64) -> f64 {
        self.f0_hz * (self.f1_hz / self.f0_hz).powf(t_s / self.duration_s)
    }

    /// A taper that fades the sweep in over its first cycle and out over the last few cycles, so
    /// that the record starts and ends quietly.
    pub fn envelope(&self, t_s: f64) -> f64 {
        let t_in = 0.25 / self.f0_hz;
        let t_out = 10.0 / self.f1_hz;
        let a = (t_s / t_in).clamp(0.0, 1.0);
        let b = ((self.duration_s - t_s) / t_out).clamp(0.0, 1.0);
        let s = |x: f64| 0.5 - 0.5 * (PI * x).cos();
        s(a) * s(b)
    }
}

/// `Σ (x[n] - offset) e^{-jω n dt}`: the discrete Fourier transform of a sampled record at one
/// frequency `hz`, with `offset` (a mean, a baseline) removed from every sample.
pub fn dft_at(x: &[f64], offset: f64, dt_s: f64, hz: f64) -> Complex {
    let w = 2.0 * PI * hz * dt_s;
    // Rotating phasor (a recurrence instead of sin/cos per sample), renormalised every 1024
    // samples to keep |rot| = 1 in f64.
    let step = Complex::from_polar(1.0, -w);
    let mut rot = Complex::real(1.0);
    let mut acc = Complex::default();
    for (n, &v) in x.iter().enumerate() {
        acc += rot * (v - offset);
        rot *= step;
        if n % 1024 == 1023 {
            rot = Complex::from_polar(1.0, -w * (n + 1) as f64);
        }
    }
    acc
}

/// `Σ x[n] e^{-jω n dt} dt`: the Fourier transform of a sampled record at one frequency.
pub fn fourier_at(x: &[f64], dt_s: f64, hz: f64) -> Complex {
    dft_at(x, 0.0, dt_s, hz) * dt_s
}

/// Log-spaced frequencies, `n` points from `f0` to `f1`.
pub fn log_space(f0: f64, f1: f64, n: usize) -> Vec<f64> {
    if n < 2 {
        return vec![f0];
    }
    (0..n)
        .map(|i| f0 * (f1 / f0).powf(i as f64 / (n - 1) as f64))
        .collect()
}

/// A logarithmic frequency grid in Hz, `per_decade` points per decade, both ends included.
pub fn log_grid_hz(from_hz: f64, to_hz: f64, per_decade: usize) -> Vec<f64> {
    let decades = (to_hz / from_hz).log10();
    let n = ((decades * per_decade as f64).ceil() as usize).max(1);
    (0..=n)
        .map(|k| from_hz * 10f64.powf(decades * k as f64 / n as f64))
        .collect()
}

/// One estimated point of a frequency response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrfPoint {
    /// Frequency, Hz.
    pub hz: f64,
    /// `Y/U`.
    pub h: Complex,
    /// Coherence-like quality in `[0, 1]`: `|Σ Y U*|² / (Σ|U|² Σ|Y|²)` over the sub-frequencies.
    pub quality: f64,
}

/// The frequency response `y/u` at each of `freqs_hz`, averaging `sub` sub-frequencies spread
/// over ±`rel_width` (relative) around each. `u` and `y` are sampled at `dt_s` and must have
/// their baselines (preload, offsets) removed.
pub fn frf(
    u: &[f64],
    y: &[f64],
    dt_s: f64,
    freqs_hz: &[f64],
    sub: usize,
    rel_width: f64,
) -> Vec<FrfPoint> {
    freqs_hz
        .iter()
        .map(|&hz| {
            let mut yu = Complex::default();
            let mut uu = 0.0;
            let mut yy = 0.0;
            let n = sub.max(1);
            for k in 0..n {
                let x = if n == 1 {
                    0.0
                } else {
                    -1.0 + 2.0 * k as f64 / (n - 1) as f64
                };
                let f = hz * (1.0 + rel_width * x);
                let uf = fourier_at(u, dt_s, f);
                let yf = fourier_at(y, dt_s, f);
                yu += yf * uf.conj();
                uu += uf.norm_sqr();
                yy += yf.norm_sqr();
            }
            FrfPoint {
                hz,
                h: yu / uu,
                quality: yu.norm_sqr() / (uu * yy),
            }
        })
        .collect()
}

/// A second-order model `g e^{-sτ} / (a s² + b s + 1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondOrder {
    /// Static gain g.
    pub gain: f64,
    /// `a` (s²): for the blocked actuator `M / k_r`.
    pub a: f64,
    /// `b` (s): for the blocked actuator `B / k_r`.
    pub b: f64,
    /// Pure delay τ, s.
    pub delay_s: f64,
}

impl SecondOrder {
    /// The model at `s`.
    pub fn eval(&self, s: Complex) -> Complex {
        (s * -self.delay_s).exp() * self.gain / (s * s * self.a + s * self.b + 1.0)
    }

    /// Natural frequency, Hz.
    pub fn natural_frequency_hz(&self) -> f64 {
        1.0 / (self.a.sqrt() * 2.0 * PI)
    }

    /// Damping ratio.
    pub fn damping_ratio(&self) -> f64 {
        self.b / (2.0 * self.a.sqrt())
    }
}

/// Solves the 3x3 system `m x = v` (Gaussian elimination with partial pivoting).
fn solve3(mut m: [[f64; 3]; 3], mut v: [f64; 3]) -> Option<[f64; 3]> {
    for c in 0..3 {
        let p = (c..3).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[p][c].abs() < 1e-300 {
            return None;
        }
        m.swap(c, p);
        v.swap(c, p);
        let pivot_row = m[c];
        let pivot_v = v[c];
        for (row, vr) in m.iter_mut().zip(v.iter_mut()).skip(c + 1) {
            let f = row[c] / pivot_row[c];
            for (x, p) in row.iter_mut().zip(pivot_row.iter()).skip(c) {
                *x -= f * p;
            }
            *vr -= f * pivot_v;
        }
    }
    let mut x = [0.0; 3];
    for r in (0..3).rev() {
        let mut acc = v[r];
        for k in (r + 1)..3 {
            acc -= m[r][k] * x[k];
        }
        x[r] = acc / m[r][r];
    }
    Some(x)
}

/// Fits `g / (a s² + b s + 1)` to `points` after removing a known delay `delay_s`; returns the
/// model and its cost (sum of squared relative errors).
///
/// Fits, by Sanathanan–Koerner
/// iterations (each a weighted linear least squares on `H (1 - aω² + jbω) = g`), with the
/// relative error weighted equally at every point.
pub fn fit_fixed_delay(
    points: &[FrfPoint],
    delay_s: f64,
    iterations: usize,
) -> Option<(SecondOrder, f64)> {
    let mut model = SecondOrder {
        gain: 1.0,
        a: 0.0,
        b: 0.0,
        delay_s,
    };
    let mut first = true;
    for _ in 0..iterations.max(1) {
        let mut ata = [[0.0; 3]; 3];
        let mut atb = [0.0; 3];
        for p in points {
            let w = 2.0 * PI * p.hz;
            let h = p.h * Complex::jw(w * delay_s).exp();
            // Residual r = g - H + H a ω² - j H b ω, unknowns x = (g, a, b).
            let den = if first {
                Complex::real(1.0)
            } else {
                Complex::new(1.0 - model.a * w * w, model.b * w)
            };
            // Weight: 1/|H · den_prev| gives the relative error of the model (SK).
            let weight = 1.0 / (h.norm() * den.norm()).max(1e-300);
            let cols = [Complex::real(1.0), h * (w * w), h * Complex::new(0.0, -w)];
            let rhs = h;
            for part in 0..2 {
                let get = |z: Complex| if part == 0 { z.re } else { z.im };
                let row = [
                    get(cols[0]) * weight,
                    get(cols[1]) * weight,
                    get(cols[2]) * weight,
                ];
                let b = get(rhs) * weight;
                for i in 0..3 {
                    for j in 0..3 {
                        ata[i][j] += row[i] * row[j];
                    }
                    atb[i] += row[i] * b;
                }
            }
        }
        let x = solve3(ata, atb)?;
        model = SecondOrder {
            gain: x[0],
            a: x[1],
            b: x[2],
            delay_s,
        };
        first = false;
    }
    let cost = points
        .iter()
        .map(|p| {
            let m = model.eval(Complex::jw(2.0 * PI * p.hz));
            ((p.h - m).norm() / p.h.norm()).powi(2)
        })
        .sum::<f64>();
    Some((model, cost))
}

/// Fits `g e^{-sτ} / (a s² + b s + 1)` to `points`; `τ` is searched in
/// `[-max_delay_s, max_delay_s]` (a coarse grid of 41 values, then golden section around the
/// best, because the residual is not unimodal far from the optimum). `max_delay_s = 0` fits
/// without delay.
pub fn fit_second_order(points: &[FrfPoint], max_delay_s: f64) -> Option<SecondOrder> {
    const SK_ITERATIONS: usize = 8;
    if max_delay_s <= 0.0 {
        return fit_fixed_delay(points, 0.0, SK_ITERATIONS).map(|m| m.0);
    }
    let cost = |d: f64| {
        fit_fixed_delay(points, d, SK_ITERATIONS)
            .map(|m| m.1)
            .filter(|c| c.is_finite())
            .unwrap_or(f64::INFINITY)
    };
    let step = max_delay_s / 20.0;
    let best = (-20..=20)
        .map(|k| f64::from(k) * step)
        .map(|d| (d, cost(d)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?
        .0;
    let delay = golden_section_min(cost, best - step, best + step, 50);
    fit_fixed_delay(points, delay, SK_ITERATIONS).map(|m| m.0)
}

/// Largest magnitude (dB) and phase (degrees) differences between a measured response and a
/// model, over the points up to `to_hz`.
pub fn max_deviation(
    points: &[FrfPoint],
    model: impl Fn(f64) -> Complex,
    to_hz: f64,
) -> (f64, f64) {
    points
        .iter()
        .filter(|p| p.hz <= to_hz * (1.0 + 1e-9))
        .map(|p| {
            let m = model(2.0 * PI * p.hz);
            let ratio = p.h / m;
            (ratio.db().abs(), ratio.arg().to_degrees().abs())
        })
        .fold((0.0, 0.0), |a, b| (f64::max(a.0, b.0), f64::max(a.1, b.1)))
}

/// Simulates `a y'' + b y' + y = g u(t - τ)` by RK4 at `dt_s` (for tests of this module and as the
/// plain linear reference), returning y at each sample.
pub fn simulate_second_order(model: &SecondOrder, u: &[f64], dt_s: f64) -> Vec<f64> {
    let delay_samples = (model.delay_s / dt_s).round() as usize;
    let input = |n: usize| {
        if n >= delay_samples {
            u.get(n - delay_samples).copied().unwrap_or(0.0)
        } else {
            0.0
        }
    };
    let f = |y: f64, v: f64, uu: f64| (v, (model.gain * uu - y - model.b * v) / model.a);
    let (mut y, mut v) = (0.0, 0.0);
    let mut out = Vec::with_capacity(u.len());
    for n in 0..u.len() {
        out.push(y);
        let (u0, u1) = (input(n), input(n + 1));
        let um = 0.5 * (u0 + u1);
        let k1 = f(y, v, u0);
        let k2 = f(y + 0.5 * dt_s * k1.0, v + 0.5 * dt_s * k1.1, um);
        let k3 = f(y + 0.5 * dt_s * k2.0, v + 0.5 * dt_s * k2.1, um);
        let k4 = f(y + dt_s * k3.0, v + dt_s * k3.1, u1);
        y += dt_s / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        v += dt_s / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
    }
    out
}

/// One point of a measured frequency response, as `vlca sysid` reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct FreqPoint {
    /// Frequency, Hz.
    pub f_hz: f64,
    /// Y(f) / U(f).
    #[cfg_attr(
        feature = "serde",
        serde(serialize_with = "crate::complex::serialize_re_im")
    )]
    pub h: Complex,
    /// Magnitude, dB.
    pub mag_db: f64,
    /// Phase, degrees.
    pub phase_deg: f64,
}

impl FreqPoint {
    /// The point of response `h` at `f_hz`.
    pub fn new(f_hz: f64, h: Complex) -> Self {
        Self {
            f_hz,
            h,
            mag_db: h.db(),
            phase_deg: h.arg().to_degrees(),
        }
    }
}

/// The frequency response `Y/U` of uniformly sampled `u`, `y` (period `dt_s`) at `freqs`,
/// by single-bin DFTs over the whole record (means removed).
pub fn frequency_response(u: &[f64], y: &[f64], dt_s: f64, freqs: &[f64]) -> Vec<FreqPoint> {
    let n = u.len().min(y.len());
    let (u, y) = (&u[..n], &y[..n]);
    let mu = u.iter().sum::<f64>() / n.max(1) as f64;
    let my = y.iter().sum::<f64>() / n.max(1) as f64;
    freqs
        .iter()
        .map(|&f| FreqPoint::new(f, dft_at(y, my, dt_s, f) / dft_at(u, mu, dt_s, f)))
        .collect()
}

/// The identified physical model of the blocked actuator.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PlantFit {
    /// Elastomer stiffness k_r, N/m.
    pub k_r_n_per_m: f64,
    /// Total damping B = b_m N_m^2 + b_r, N s/m.
    pub damping_total_ns_per_m: f64,
    /// Elastomer damping b_r = B - b_m N_m^2, N s/m.
    pub b_r_ns_per_m: f64,
    /// Reflected mass M = J_m N_m^2 + m_r, kg.
    pub reflected_mass_kg: f64,
    /// Natural frequency sqrt(k_r/M) / 2 pi, Hz.
    pub natural_hz: f64,
    /// Damping ratio B / (2 sqrt(k_r M)).
    pub damping_ratio: f64,
    /// Fitted pure delay, s.
    pub delay_s: f64,
    /// The force per amp used, N/A.
    pub force_per_amp_n_per_a: f64,
    /// RMS relative error of the fitted response over the fit points.
    pub rms_relative_error: f64,
}

impl PlantFit {
    /// The model's response at `f_hz` (deflection per amp, m/A), with the delay.
    pub fn response(&self, f_hz: f64) -> Complex {
        let w = 2.0 * PI * f_hz;
        let p = Complex::new(
            self.k_r_n_per_m - self.reflected_mass_kg * w * w,
            self.damping_total_ns_per_m * w,
        );
        Complex::real(self.force_per_amp_n_per_a) / p * Complex::from_polar(1.0, -w * self.delay_s)
    }
}

/// Why a fit failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Too few points.
    #[error("need at least 4 frequency points, got {0}")]
    TooFewPoints(usize),
    /// The fit gave a non-physical model (negative mass, stiffness or damping).
    #[error(
        "fit is not physical (k_r {k:.3e}, B {b:.3e}, M {m:.3e}): is the input exciting the plant?"
    )]
    NotPhysical {
        /// Stiffness.
        k: f64,
        /// Damping.
        b: f64,
        /// Mass.
        m: f64,
    },
}

/// Fits `x/i = N e^{-s tau} / (M s^2 + B s + k)` to deflection-per-amp points, the delay on a
/// grid of 25 µs steps up to 3 ms. `b_m_reflected` (b_m N_m^2, N s/m) splits B into drivetrain
/// and elastomer damping.
pub fn fit_plant(
    points: &[FreqPoint],
    force_per_amp: f64,
    b_m_reflected: f64,
) -> Result<PlantFit, FitError> {
    if points.len() < 4 {
        return Err(FitError::TooFewPoints(points.len()));
    }
    let mut best: Option<(f64, f64, f64, f64, f64)> = None; // (resid, tau, c0, c1, c2)
    for step in 0..=120 {
        let tau = step as f64 * 25e-6; // 0 .. 3 ms
                                       // Z = N / (H e^{j w tau}) = c0 - c2 w^2 + j c1 w, weighted by 1/|Z| (relative error).
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut s_ww, mut s_wi) = (0.0, 0.0);
        let mut zs = Vec::with_capacity(points.len());
        for p in points {
            let w = 2.0 * PI * p.f_hz;
            let z = Complex::real(force_per_amp) / (p.h * Complex::from_polar(1.0, w * tau));
            let wt = 1.0 / z.norm().max(1e-30);
            let (r1, r2) = (wt, -w * w * wt);
            a11 += r1 * r1;
            a12 += r1 * r2;
            a22 += r2 * r2;
            b1 += r1 * z.re * wt;
            b2 += r2 * z.re * wt;
            s_ww += (w * wt) * (w * wt);
            s_wi += (w * wt) * (z.im * wt);
            zs.push((w, z, wt));
        }
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-300 || s_ww <= 0.0 {
            continue;
        }
        let c0 = (b1 * a22 - b2 * a12) / det;
        let c2 = (a11 * b2 - a12 * b1) / det;
        let c1 = s_wi / s_ww;
        let resid: f64 = zs
            .iter()
            .map(|(w, z, wt)| {
                let er = (c0 - c2 * w * w - z.re) * wt;
                let ei = (c1 * w - z.im) * wt;
                er * er + ei * ei
            })
            .sum();
        if best.is_none_or(|b| resid < b.0) {
            best = Some((resid, tau, c0, c1, c2));
        }
    }
    let Some((resid, tau, k, b, m)) = best else {
        return Err(FitError::TooFewPoints(points.len()));
    };
    if !(k > 0.0 && b > 0.0 && m > 0.0) {
        return Err(FitError::NotPhysical { k, b, m });
    }
    Ok(PlantFit {
        k_r_n_per_m: k,
        damping_total_ns_per_m: b,
        b_r_ns_per_m: b - b_m_reflected,
        reflected_mass_kg: m,
        natural_hz: (k / m).sqrt() / (2.0 * PI),
        damping_ratio: b / (2.0 * (k * m).sqrt()),
        delay_s: tau,
        force_per_amp_n_per_a: force_per_amp,
        rms_relative_error: (resid / points.len() as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chirp_sweeps_its_band() {
        let c = ExpChirp {
            f0_hz: 0.1,
            f1_hz: 200.0,
            duration_s: 20.0,
        };
        assert!((c.frequency_hz(0.0) - 0.1).abs() < 1e-12);
        assert!((c.frequency_hz(20.0) - 200.0).abs() < 1e-9);
        assert_eq!(c.value(-1.0), 0.0);
        assert!(c.envelope(0.0).abs() < 1e-12 && (c.envelope(10.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn chirp_identification_recovers_a_known_plant() {
        // The paper's blocked-output plant: g = N = 133.7 N/A, a = M/k_r, b = B/k_r, 0.5 ms delay.
        let truth = SecondOrder {
            gain: 133.7,
            a: 419.1 / 5.5e6,
            b: 22_199.0 / 5.5e6,
            delay_s: 0.5e-3,
        };
        let dt = 1e-4;
        let c = ExpChirp {
            f0_hz: 0.1,
            f1_hz: 200.0,
            duration_s: 20.0,
        };
        let n = (20.5 / dt) as usize;
        let u: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                c.value(t) * c.envelope(t)
            })
            .collect();
        let y = simulate_second_order(&truth, &u, dt);
        let grid = log_grid_hz(0.3, 200.0, 12);
        let pts = frf(&u, &y, dt, &grid, 3, 0.005);
        let (db, deg) = max_deviation(&pts, |w| truth.eval(Complex::jw(w)), 200.0);
        assert!(db < 0.1 && deg < 1.0, "{db} dB, {deg}°");
        let fit = fit_second_order(&pts, 2e-3);
        let Some(fit) = fit else {
            panic!("fit failed");
        };
        assert!((fit.gain / truth.gain - 1.0).abs() < 0.01, "{fit:?}");
        assert!((fit.a / truth.a - 1.0).abs() < 0.01, "{fit:?}");
        assert!((fit.b / truth.b - 1.0).abs() < 0.02, "{fit:?}");
        assert!((fit.delay_s - truth.delay_s).abs() < 5e-5, "{fit:?}");
    }
}
