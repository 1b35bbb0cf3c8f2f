//! # vlca-analysis
//!
//! The analysis that `vlca sysid` and the plant-in-the-loop tests share, written once:
//!
//! - [`complex`]: `num-complex`'s `Complex64` with the constructors transfer functions need;
//! - [`ident`]: Fourier transforms at chosen frequencies, frequency responses (single-bin and
//!   H1 averaged), the exponential chirp, and the fits of the actuator's model (the physical
//!   `N / (M s² + B s + k_r)` of `vlca sysid`, and the paper's second-order fit);
//! - [`search`]: golden-section minimisation;
//! - [`bench`]: the figures a bench hands to `performance-report`;
//! - [`plot`] (feature `plot`): Bode plots as PNG.
//!
//! std and f64 (host side). Feature `serde` serializes the identification results.
//!
//! ```
//! use vlca_analysis::complex::{Complex, ComplexExt};
//! use vlca_analysis::ident::{frf, SecondOrder};
//!
//! // The paper's blocked actuator: 133.7 N/A static gain, resonance near 18 Hz.
//! let plant = SecondOrder { gain: 133.7, a: 419.1 / 5.5e6, b: 22_199.0 / 5.5e6, delay_s: 0.0 };
//! assert!((plant.eval(Complex::jw(0.0)).db() - 133.7f64.log10() * 20.0).abs() < 1e-9);
//! assert!((plant.natural_frequency_hz() - 18.2).abs() < 0.1);
//! // The response of a record to twice itself is 2 at every frequency.
//! let u: Vec<f64> = (0..1000).map(|k| (k as f64 * 0.37).sin()).collect();
//! let y: Vec<f64> = u.iter().map(|v| 2.0 * v).collect();
//! let pts = frf(&u, &y, 1e-3, &[5.0, 50.0], 3, 0.01);
//! assert!(pts.iter().all(|p| (p.h - Complex::real(2.0)).norm() < 1e-9));
//! ```

pub mod bench;
pub mod complex;
pub mod ident;
#[cfg(feature = "plot")]
pub mod plot;
pub mod search;
