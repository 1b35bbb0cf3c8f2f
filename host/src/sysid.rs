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
//!
//! The code lives in `vlca-analysis` (shared with the plant-in-the-loop tests); this module
//! names what the CLI uses.

pub use vlca_analysis::complex::Complex;
pub use vlca_analysis::ident::{
    fit_plant, frequency_response, log_space, FitError, FreqPoint, PlantFit,
};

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
