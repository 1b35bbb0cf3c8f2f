//! The force ceiling: bounds on the motor-force command that keep the *measured* elastomer
//! force within ±`force_max_n`, in every mode.
//!
//! Clamping the reference is not enough on a series-elastic drive: the motor's reflected mass
//! (419 kg, `docs/paper.md` §1) arrives at the limit with momentum, and the paper's PD_m gains leave
//! the closed loop lightly damped (about 6.7 dB of resonance near 40 Hz, `docs/paper.md` §2), so a
//! swing from one current limit to the other overshoots the limit by about 1.6 kN (reliability
//! row 13a before this module). Current and position modes bypass the force loop altogether.
//!
//! The bound is ballistic. With the output blocked (the stiffest and slowest case), and a motor
//! force u held from now on, the elastomer force oscillates about u with amplitude
//! `A = √((F − u)² + s²)`, `s = Ḟ / ω_n`, `ω_n = √(k_r / M)` (M the reflected mass). Requiring
//! `u + A ≤ L` and `u − A ≥ −L` gives
//!
//! - `u ≤ u_max = (L + F)/2 − s² / (2 (L − F))`,
//! - `u ≥ u_min = −(L − F)/2 + s² / (2 (L + F))`.
//!
//! Damping (drivetrain, elastomer, the loop's own K_d,m) only lowers the real peak, and a moving
//! load raises the relative mode's frequency (smaller s), so the bound is conservative. A held
//! force below L is never affected (`u_max ≥ F` while `Ḟ = 0`), and neither is small-signal
//! work far from L (at the zero crossing of a 40 Hz, ±500 N sine the bounds are −2.69 kN to
//! +3.0 kN; `cargo run -p vlca-firmware --example firmware_report` prints them).
//!
//! F is predicted one horizon ahead (one force period, for which the command holds, plus the
//! lag of the deflection-rate filter), since the command acts on a state that has moved on.
//! When the state already holds more energy than fits within ±L (`F² + s² > L²`, after an
//! external impact for example), no command can prevent the excursion and the bound of the side
//! being approached wins: the motor brakes as hard as its current limit allows.

use crate::config::Config;
use crate::fastmath;

/// The smallest margin used in the divisions, N (1 N: keeps the bound finite at the limit).
const MIN_MARGIN_N: f32 = 1.0;

/// Bounds on the motor-force command u, N.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorForceBounds {
    /// Lowest allowed u, N.
    pub min_n: f32,
    /// Highest allowed u, N.
    pub max_n: f32,
}

impl Default for MotorForceBounds {
    /// No bound.
    fn default() -> Self {
        Self {
            min_n: f32::MIN,
            max_n: f32::MAX,
        }
    }
}

impl MotorForceBounds {
    /// `u` within the bounds.
    #[inline]
    pub fn clamp(&self, u: f32) -> f32 {
        if u > self.max_n {
            self.max_n
        } else if u < self.min_n {
            self.min_n
        } else {
            u
        }
    }
}

/// The ceiling's constants, derived from the [`Config`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceCeiling {
    limit_n: f32,
    stiffness_n_per_m: f32,
    inv_omega_n: f32,
    horizon_s: f32,
}

impl ForceCeiling {
    /// From the force limit, the elastomer stiffness, the reflected mass, the force-loop period
    /// and the deflection-rate filter's cutoff.
    pub fn new(c: &Config) -> Self {
        let k = c.elastomer.stiffness_n_per_m;
        let m = c.drivetrain.reflected_mass_kg;
        let omega = fastmath::sqrt(k / m);
        let fc = c.force.pd_f_derivative_cutoff_hz;
        let lag = if fc > 0.0 {
            1.0 / (fastmath::TAU * fc)
        } else {
            0.0
        };
        Self {
            limit_n: c.force.force_max_n,
            stiffness_n_per_m: k,
            inv_omega_n: if omega > 0.0 { 1.0 / omega } else { 0.0 },
            horizon_s: c.force_dt_s() + lag,
        }
    }

    /// The limit L, N.
    pub fn limit_n(&self) -> f32 {
        self.limit_n
    }

    /// The blocked-output natural frequency ω_n = √(k_r / M), rad/s.
    pub fn omega_n_rad_s(&self) -> f32 {
        if self.inv_omega_n > 0.0 {
            1.0 / self.inv_omega_n
        } else {
            0.0
        }
    }

    /// The prediction horizon (one force period plus the rate filter's lag), s.
    pub fn horizon_s(&self) -> f32 {
        self.horizon_s
    }

    /// Bounds for the coming force period from the measured force F (N) and the measured
    /// deflection rate (m/s). Non-finite inputs give the static bound `|u| ≤ L`.
    pub fn bounds(&self, force_n: f32, deflection_rate_m_s: f32) -> MotorForceBounds {
        let l = self.limit_n;
        if !(force_n.is_finite() && deflection_rate_m_s.is_finite()) {
            return MotorForceBounds {
                min_n: -l,
                max_n: l,
            };
        }
        let f_dot = self.stiffness_n_per_m * deflection_rate_m_s;
        let f = force_n + f_dot * self.horizon_s;
        let s = f_dot * self.inv_omega_n;
        let s2 = s * s;
        let up = (l + f) * 0.5 - s2 / (2.0 * (l - f).max(MIN_MARGIN_N));
        let down = -(l - f) * 0.5 + s2 / (2.0 * (l + f).max(MIN_MARGIN_N));
        let (min_n, max_n) = if down <= up {
            (down, up)
        } else if f_dot >= 0.0 {
            (f32::MIN, up)
        } else {
            (down, f32::MAX)
        };
        MotorForceBounds {
            min_n: min_n.max(-l),
            max_n: max_n.min(l),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ceiling() -> (Config, ForceCeiling) {
        let c = Config::default();
        (c, ForceCeiling::new(&c))
    }

    #[test]
    fn a_held_force_below_the_limit_is_not_bounded() {
        let (c, g) = ceiling();
        for f in [-5800.0, -860.0, 0.0, 300.0, 4500.0, 5800.0] {
            let b = g.bounds(f, 0.0);
            assert!(b.max_n >= f && b.min_n <= f, "{f}: {b:?}");
            assert!(b.max_n <= c.force.force_max_n && b.min_n >= -c.force.force_max_n);
        }
    }

    #[test]
    fn approaching_the_limit_fast_brakes() {
        let (c, g) = ceiling();
        // 3 kN rising at 1 MN/s (a current-limit swing): stopping needs reverse force.
        let rate = 1.0e6 / c.elastomer.stiffness_n_per_m;
        let b = g.bounds(3000.0, rate);
        assert!(b.max_n < 0.0, "{b:?}");
        // The mirror image.
        let b = g.bounds(-3000.0, -rate);
        assert!(b.min_n > 0.0, "{b:?}");
    }

    #[test]
    fn small_signal_work_far_from_the_limit_keeps_its_authority() {
        let (c, g) = ceiling();
        // A 40 Hz, ±500 N sine at its zero crossing: Ḟ = 2π·40·500 N/s.
        let rate = fastmath::TAU * 40.0 * 500.0 / c.elastomer.stiffness_n_per_m;
        let b = g.bounds(0.0, rate);
        assert!(b.max_n > 2500.0 && b.min_n < -2500.0, "{b:?}");
    }

    #[test]
    fn beyond_the_limit_the_bound_pulls_back() {
        let (c, g) = ceiling();
        let l = c.force.force_max_n;
        let b = g.bounds(l + 500.0, 0.0);
        assert!(b.max_n < l + 500.0, "{b:?}");
        let b = g.bounds(-l - 500.0, 0.0);
        assert!(b.min_n > -l - 500.0, "{b:?}");
    }

    #[test]
    fn non_finite_inputs_give_the_static_bound() {
        let (c, g) = ceiling();
        let l = c.force.force_max_n;
        for (f, r) in [
            (f32::NAN, 0.0),
            (0.0, f32::INFINITY),
            (f32::NEG_INFINITY, 1.0),
        ] {
            assert_eq!(
                g.bounds(f, r),
                MotorForceBounds {
                    min_n: -l,
                    max_n: l
                }
            );
        }
    }

    /// The bound's promise on its own model: a blocked-output spring-mass with the configured
    /// stiffness and reflected mass, driven by the worst command the bounds allow (bang-bang
    /// between the current limits), never exceeds L by more than the one-period discretisation.
    #[test]
    fn the_undamped_model_stays_within_the_limit_under_bang_bang_commands() {
        let (c, g) = ceiling();
        let k = c.elastomer.stiffness_n_per_m;
        let m = c.drivetrain.reflected_mass_kg;
        let u_hw = c.current.i_max_a * c.force_per_amp();
        let l = c.force.force_max_n;
        let dt = c.force_dt_s();
        let sub = 100;
        let h = dt / sub as f32;
        let (mut x, mut v) = (0.0f32, 0.0f32);
        let mut peak = 0.0f32;
        for period in 0..2000 {
            let want = if (period / 60) % 2 == 0 { u_hw } else { -u_hw };
            let u = g.bounds(k * x, v).clamp(want);
            for _ in 0..sub {
                let a = (u - k * x) / m;
                v += a * h;
                x += v * h;
                peak = peak.max((k * x).abs());
            }
        }
        assert!(peak <= l * 1.01, "peak {peak} N, limit {l} N");
        assert!(peak > 0.5 * l, "the bang-bang swing reached only {peak} N");
    }
}
