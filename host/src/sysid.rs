//! Frequency-response identification: the response of a recorded input/output pair at chosen
//! frequencies, and a fit of the actuator's open-loop model with its output blocked,
//!
//! ```text
//! x_r / i_q = N / (M s^2 + B s + k_r)      (F_k = k_r x_r, docs/paper.md section 1)
//! ```
//!
//! where `N` is the force per amp (eta k_tau N_m, known from the data sheet), `M` the reflected
//! mass, `B` the total damping and `k_r` the elastomer stiffness. With `N` known the three
//! coefficients of `1/H` give `k_r`, `B` and `M` separately. A pure delay (the 1 kHz loop and
//! the bus) is fitted alongside, by search over a grid.

use std::f64::consts::PI;

/// Complex number (re, im), kept minimal to avoid a dependency.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Complex {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl Complex {
    fn mul(self, o: Complex) -> Complex {
        Complex {
            re: self.re * o.re - self.im * o.im,
            im: self.re * o.im + self.im * o.re,
        }
    }
    fn div(self, o: Complex) -> Complex {
        let d = o.re * o.re + o.im * o.im;
        Complex {
            re: (self.re * o.re + self.im * o.im) / d,
            im: (self.im * o.re - self.re * o.im) / d,
        }
    }
    /// Magnitude.
    pub fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
    /// Angle, rad.
    pub fn arg(self) -> f64 {
        self.im.atan2(self.re)
    }
    fn cis(phi: f64) -> Complex {
        Complex {
            re: phi.cos(),
            im: phi.sin(),
        }
    }
}

/// One point of a frequency response.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FreqPoint {
    /// Frequency, Hz.
    pub f_hz: f64,
    /// Y(f) / U(f).
    pub h: Complex,
    /// Magnitude, dB.
    pub mag_db: f64,
    /// Phase, degrees.
    pub phase_deg: f64,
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

fn dft(x: &[f64], mean: f64, dt: f64, f: f64) -> Complex {
    let w = -2.0 * PI * f * dt;
    // Rotating phasor (recurrence) instead of sin/cos per sample; renormalised every 1024.
    let step = Complex::cis(w);
    let mut ph = Complex { re: 1.0, im: 0.0 };
    let mut acc = Complex { re: 0.0, im: 0.0 };
    for (k, v) in x.iter().enumerate() {
        let v = v - mean;
        acc.re += v * ph.re;
        acc.im += v * ph.im;
        ph = ph.mul(step);
        if k % 1024 == 1023 {
            ph = Complex::cis(w * (k + 1) as f64);
        }
    }
    acc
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
        .map(|&f| {
            let h = dft(y, my, dt_s, f).div(dft(u, mu, dt_s, f));
            FreqPoint {
                f_hz: f,
                h,
                mag_db: 20.0 * h.abs().log10(),
                phase_deg: h.arg().to_degrees(),
            }
        })
        .collect()
}

/// The identified model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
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
        let p = Complex {
            re: self.k_r_n_per_m - self.reflected_mass_kg * w * w,
            im: self.damping_total_ns_per_m * w,
        };
        Complex {
            re: self.force_per_amp_n_per_a,
            im: 0.0,
        }
        .div(p)
        .mul(Complex::cis(-w * self.delay_s))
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

/// Fits `x/i = N e^{-s tau} / (M s^2 + B s + k)` to deflection-per-amp points.
/// `b_m_reflected` (b_m N_m^2, N s/m) splits B into drivetrain and elastomer damping.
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
            let z = Complex {
                re: force_per_amp,
                im: 0.0,
            }
            .div(p.h.mul(Complex::cis(w * tau)));
            let wt = 1.0 / z.abs().max(1e-30);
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
    use crate::waveform::Waveform;

    /// Simulates the model with a semi-implicit Euler integrator at 20 kHz, sampled at 1 kHz,
    /// with a 1 ms input delay: an independent check of the DFT and the fit.
    fn simulate(k: f64, b: f64, m: f64, n_fpa: f64) -> (Vec<f64>, Vec<f64>) {
        let chirp = Waveform::Chirp {
            amplitude: 2.0,
            f0_hz: 1.0,
            f1_hz: 100.0,
            duration_s: 20.0,
            offset: 0.0,
        };
        let (mut x, mut v) = (0.0, 0.0);
        let (mut u, mut y) = (Vec::new(), Vec::new());
        let sub = 20;
        let dt = 1e-3 / sub as f64;
        let mut held = 0.0;
        for k_ms in 0..20_000 {
            let t = k_ms as f64 * 1e-3;
            let cmd = chirp.value(t);
            u.push(cmd);
            y.push(x);
            for _ in 0..sub {
                let a = (n_fpa * held - b * v - k * x) / m;
                v += a * dt;
                x += v * dt;
            }
            held = cmd; // applied one sample later
        }
        (u, y)
    }

    #[test]
    fn recovers_the_paper_plant_from_a_chirp() {
        // docs/paper.md section 1: k_r 5.5e6 N/m, B 22199 N s/m, M 419.1 kg, N 133.7 N/A.
        let (k, b, m, n) = (5.5e6, 22_199.0, 419.1, 133.7);
        let (u, y) = simulate(k, b, m, n);
        let pts = frequency_response(&u, &y, 1e-3, &log_space(2.0, 80.0, 40));
        let fit = fit_plant(&pts, n, 2199.0).unwrap();
        let rel = |a: f64, b: f64| (a - b).abs() / b;
        assert!(rel(fit.k_r_n_per_m, k) < 0.03, "{fit:?}");
        assert!(rel(fit.damping_total_ns_per_m, b) < 0.05, "{fit:?}");
        assert!(rel(fit.reflected_mass_kg, m) < 0.03, "{fit:?}");
        assert!((fit.natural_hz - 18.2).abs() < 0.5, "{fit:?}");
        // One sample of delay plus half a sample from the zero-order hold.
        assert!((fit.delay_s - 1.5e-3).abs() < 1e-4, "{fit:?}");
    }

    #[test]
    fn noise_only_gives_an_error_not_a_panic() {
        let u: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 13) as f64).collect();
        let y = vec![0.0; 1000];
        let pts = frequency_response(&u, &y, 1e-3, &log_space(2.0, 80.0, 10));
        assert!(fit_plant(&pts, 133.7, 0.0).is_err());
        assert!(fit_plant(&pts[..2], 133.7, 0.0).is_err());
    }
}
