//! # vlca-tests
//!
//! Plant-in-the-loop validation of vlca: each experiment of the paper, run with the real firmware
//! core against `vlca-sim`, commands sent through real protocol frames, plus the analytic
//! frequency-domain toolkit the experiments compare against, and the generator of
//! `docs/validation.md` (`cargo run -p vlca-tests --bin validation-report`).
//!
//! - [`paper_model`], [`freq`]: the paper's transfer functions (with the loop delay `e^{-Ts}`),
//!   margins, bandwidth, resonant peak;
//! - [`complex`], [`ident`], [`plot`]: complex numbers, chirp identification of a frequency
//!   response and the second-order fit, Bode plots (from `vlca-analysis`, shared with the host);
//! - [`experiments`]: one module per experiment, each returning a [`report::ExperimentResult`];
//! - [`rig`]: one simulated actuator driven through protocol frames;
//! - [`report`]: the paper-vs-ours table and its staleness check;
//! - [`perf`]: the generator's side of `docs/performance.md` (`--bin performance-report`).
//!
//! ```
//! use vlca_tests::complex::{Complex, ComplexExt};
//! use vlca_tests::paper_model::{Controller, ForceLoop};
//! let l = ForceLoop::PAPER_ANALYSIS;
//! let m = vlca_tests::freq::margins(|w| l.open_loop(Controller::PdM, Complex::jw(w)), 0.01, 2000.0);
//! assert!(m.phase_margin_deg.is_some_and(|pm| pm > 20.0));
//! ```

pub use vlca_analysis::{complex, ident, plot};
pub mod experiments;
pub mod freq;
pub mod paper_model;
pub mod perf;
pub mod reliability;
pub mod report;
pub mod rig;
pub mod signal;
