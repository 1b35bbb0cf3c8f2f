//! Discrete filters used by the loops: a first-order low-pass, a low-pass differentiator and a
//! biquad designed from a continuous second-order transfer function by the bilinear transform.
//!
//! Coefficients are computed once (configuration time); the `step` functions are a handful of
//! multiply-adds with no division.

use crate::fastmath;

/// First-order low-pass `y += alpha (x - y)`, `alpha = 1 - exp(-2π f_c T)` (exact step
/// invariance of `1/(τ s + 1)`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LowPass {
    alpha: f32,
    y: f32,
    primed: bool,
}

impl LowPass {
    /// A filter with cutoff `cutoff_hz` sampled at `rate_hz`. A cutoff at or above the Nyquist
    /// frequency (or non-positive) gives a pass-through.
    pub fn new(cutoff_hz: f32, rate_hz: f32) -> Self {
        let alpha = if cutoff_hz > 0.0 && rate_hz > 0.0 && cutoff_hz < 0.5 * rate_hz {
            1.0 - fastmath::exp(-fastmath::TAU * cutoff_hz / rate_hz)
        } else {
            1.0
        };
        Self {
            alpha,
            y: 0.0,
            primed: false,
        }
    }

    /// The smoothing factor in `(0, 1]`.
    pub fn alpha(&self) -> f32 {
        self.alpha
    }

    /// Filters one sample; the first sample initialises the state (no start-up transient).
    #[inline]
    pub fn step(&mut self, x: f32) -> f32 {
        if self.primed {
            self.y += self.alpha * (x - self.y);
        } else {
            self.y = x;
            self.primed = true;
        }
        self.y
    }

    /// The last output.
    pub fn value(&self) -> f32 {
        self.y
    }

    /// Forgets the state; the next sample re-initialises it.
    pub fn reset(&mut self) {
        self.y = 0.0;
        self.primed = false;
    }
}

/// Low-pass differentiator `Q_d(s) = s ω_c / (s + ω_c)` (the paper's "low pass derivative
/// filter"): backward difference followed by [`LowPass`]. Coefficients and state together; the
/// loops that keep configuration apart from state use [`DerivativeCoeffs`] and
/// [`DerivativeState`], which this wraps.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LowPassDerivative {
    c: DerivativeCoeffs,
    s: DerivativeState,
}

impl LowPassDerivative {
    /// Derivative filter with cutoff `cutoff_hz` at sample rate `rate_hz`.
    pub fn new(cutoff_hz: f32, rate_hz: f32) -> Self {
        Self {
            c: DerivativeCoeffs::new(cutoff_hz, rate_hz),
            s: DerivativeState::default(),
        }
    }

    /// Feeds one sample of the signal; returns its filtered derivative (units per second).
    #[inline]
    pub fn step(&mut self, x: f32) -> f32 {
        self.c.step(&mut self.s, x)
    }

    /// The last output.
    pub fn value(&self) -> f32 {
        self.s.value()
    }

    /// Forgets the state.
    pub fn reset(&mut self) {
        self.s.reset();
    }
}

/// The coefficients of a [`LowPassDerivative`]: fixed by the cutoff and the sample rate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DerivativeCoeffs {
    rate_hz: f32,
    alpha: f32,
}

/// The state of a low-pass differentiator: the last input and the low-pass output.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DerivativeState {
    last: f32,
    y: f32,
    primed: bool,
}

impl DerivativeCoeffs {
    /// Cutoff `cutoff_hz` at sample rate `rate_hz` (the [`LowPass`] rules for the cutoff).
    pub fn new(cutoff_hz: f32, rate_hz: f32) -> Self {
        Self {
            rate_hz,
            alpha: LowPass::new(cutoff_hz, rate_hz).alpha(),
        }
    }

    /// Feeds one sample of the signal; returns its filtered derivative (units per second).
    #[inline]
    pub fn step(&self, s: &mut DerivativeState, x: f32) -> f32 {
        // The first sample primes both the difference and the low-pass (its output is 0).
        if s.primed {
            let d = (x - s.last) * self.rate_hz;
            s.y += self.alpha * (d - s.y);
        } else {
            s.y = 0.0;
            s.primed = true;
        }
        s.last = x;
        s.y
    }
}

impl DerivativeState {
    /// The last output.
    pub fn value(&self) -> f32 {
        self.y
    }

    /// Forgets the state; the next sample re-initialises it.
    pub fn reset(&mut self) {
        self.y = 0.0;
        self.primed = false;
    }
}

/// A continuous second-order section `(n2 s² + n1 s + n0) / (d2 s² + d1 s + d0)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContinuousBiquad {
    /// Numerator coefficients `[n0, n1, n2]` (ascending powers of s).
    pub num: [f32; 3],
    /// Denominator coefficients `[d0, d1, d2]` (ascending powers of s).
    pub den: [f32; 3],
}

/// Biquad coefficients in the z domain, normalised so that `a0 = 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BiquadCoeffs {
    /// Feed-forward `b0, b1, b2`.
    pub b: [f32; 3],
    /// Feedback `a1, a2`.
    pub a: [f32; 2],
}

impl BiquadCoeffs {
    /// Bilinear transform `s = c (1 - z⁻¹)/(1 + z⁻¹)` with `c = ω_w / tan(ω_w T / 2)`, i.e.
    /// frequency pre-warped at `warp_hz` (exact response there). `None` when the design is
    /// degenerate (zero denominator, warp frequency at or above Nyquist).
    pub fn bilinear(h: &ContinuousBiquad, rate_hz: f32, warp_hz: f32) -> Option<Self> {
        if !(rate_hz > 0.0) || !(warp_hz > 0.0) || warp_hz >= 0.5 * rate_hz {
            return None;
        }
        let w = fastmath::TAU * warp_hz;
        let c = w / fastmath::tan(0.5 * w / rate_hz);
        let c2 = c * c;
        let [n0, n1, n2] = h.num;
        let [d0, d1, d2] = h.den;
        let a0 = d2 * c2 + d1 * c + d0;
        if !a0.is_finite() || a0.abs() < 1e-30 {
            return None;
        }
        let inv = 1.0 / a0;
        let coeffs = Self {
            b: [
                (n2 * c2 + n1 * c + n0) * inv,
                (2.0 * n0 - 2.0 * n2 * c2) * inv,
                (n2 * c2 - n1 * c + n0) * inv,
            ],
            a: [
                (2.0 * d0 - 2.0 * d2 * c2) * inv,
                (d2 * c2 - d1 * c + d0) * inv,
            ],
        };
        let all_finite = coeffs
            .b
            .iter()
            .chain(coeffs.a.iter())
            .all(|v| v.is_finite());
        all_finite.then_some(coeffs)
    }

    /// A second-order low-pass `ω²/(s² + 2ζω s + ω²)` (the DOB's Q filter) at `cutoff_hz`.
    pub fn low_pass(cutoff_hz: f32, zeta: f32, rate_hz: f32) -> Option<Self> {
        let w = fastmath::TAU * cutoff_hz;
        Self::bilinear(
            &ContinuousBiquad {
                num: [w * w, 0.0, 0.0],
                den: [w * w, 2.0 * zeta * w, 1.0],
            },
            rate_hz,
            cutoff_hz,
        )
    }

    /// Gain at DC, `Σb / (1 + Σa)`.
    pub fn dc_gain(&self) -> f32 {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        (b0 + b1 + b2) / (1.0 + a1 + a2)
    }
}

/// A transposed direct form II biquad: coefficients and state together. The loops that keep
/// configuration apart from state use [`BiquadCoeffs`] with a [`BiquadState`], which this wraps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad {
    c: BiquadCoeffs,
    s: BiquadState,
}

/// The two delay elements of a transposed direct form II biquad.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BiquadState {
    s1: f32,
    s2: f32,
}

impl BiquadCoeffs {
    /// The output the filter would give for input `x` now, without advancing (`b0 x + s1`).
    #[inline]
    pub fn peek(&self, s: &BiquadState, x: f32) -> f32 {
        self.b[0] * x + s.s1
    }

    /// Filters one sample.
    #[inline]
    pub fn step(&self, s: &mut BiquadState, x: f32) -> f32 {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let y = b0 * x + s.s1;
        s.s1 = b1 * x - a1 * y + s.s2;
        s.s2 = b2 * x - a2 * y;
        y
    }

    /// Sets `s` to the steady state for a constant input `x` (bumpless start).
    pub fn settle(&self, s: &mut BiquadState, x: f32) {
        let [_, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let y = self.dc_gain() * x;
        s.s2 = b2 * x - a2 * y;
        s.s1 = b1 * x - a1 * y + s.s2;
    }
}

impl BiquadState {
    /// The part of the next output that does not depend on the next input (`s1`).
    #[inline]
    pub fn pending(&self) -> f32 {
        self.s1
    }

    /// Zeroes the state.
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

impl Biquad {
    /// A filter at rest.
    pub fn new(c: BiquadCoeffs) -> Self {
        Self {
            c,
            s: BiquadState::default(),
        }
    }

    /// The coefficients.
    pub fn coeffs(&self) -> &BiquadCoeffs {
        &self.c
    }

    /// The output the filter would give for input `x` now, without advancing (`b0 x + s1`).
    #[inline]
    pub fn peek(&self, x: f32) -> f32 {
        self.c.peek(&self.s, x)
    }

    /// The part of the next output that does not depend on the next input (`s1`).
    #[inline]
    pub fn pending(&self) -> f32 {
        self.s.pending()
    }

    /// Filters one sample.
    #[inline]
    pub fn step(&mut self, x: f32) -> f32 {
        self.c.step(&mut self.s, x)
    }

    /// Sets the state to the steady state for a constant input `x` (bumpless start).
    pub fn settle_to(&mut self, x: f32) {
        self.c.settle(&mut self.s, x);
    }

    /// Zeroes the state.
    pub fn reset(&mut self) {
        self.s.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn low_pass_step_reaches_63_percent_after_tau() {
        let rate = 10_000.0;
        let mut lp = LowPass::new(10.0, rate);
        lp.step(0.0);
        let tau_samples = (rate / (fastmath::TAU * 10.0)) as usize;
        let mut y = 0.0;
        for _ in 0..tau_samples {
            y = lp.step(1.0);
        }
        assert!((y - 0.632).abs() < 0.01, "{y}");
    }

    #[test]
    fn derivative_of_ramp_is_slope() {
        let mut d = LowPassDerivative::new(50.0, 1000.0);
        let mut y = 0.0;
        for k in 0..500 {
            y = d.step(3.0 * k as f32 / 1000.0);
        }
        assert!((y - 3.0).abs() < 1e-3, "{y}");
    }

    #[test]
    fn q_filter_dc_gain_and_cutoff() {
        let c = BiquadCoeffs::low_pass(60.0, core::f32::consts::FRAC_1_SQRT_2, 1000.0).unwrap();
        assert!((c.dc_gain() - 1.0).abs() < 1e-5);
        // Drive a 60 Hz sine; amplitude must be 1/sqrt(2) (prewarped Butterworth).
        let mut f = Biquad::new(c);
        let mut peak = 0.0_f32;
        for k in 0..4000 {
            let x = (fastmath::TAU * 60.0 * k as f32 / 1000.0).sin();
            let y = f.step(x);
            if k > 2000 {
                peak = peak.max(y.abs());
            }
        }
        assert!(
            (peak - core::f32::consts::FRAC_1_SQRT_2).abs() < 0.02,
            "{peak}"
        );
    }

    #[test]
    fn settle_to_is_a_fixed_point() {
        let c = BiquadCoeffs::low_pass(30.0, 0.7, 1000.0).unwrap();
        let mut f = Biquad::new(c);
        f.settle_to(2.5);
        for _ in 0..10 {
            assert!((f.step(2.5) - 2.5).abs() < 1e-4);
        }
    }

    #[test]
    fn degenerate_designs_are_rejected() {
        assert!(BiquadCoeffs::low_pass(600.0, 0.7, 1000.0).is_none());
        assert!(BiquadCoeffs::low_pass(-1.0, 0.7, 1000.0).is_none());
    }
}
