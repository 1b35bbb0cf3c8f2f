//! Cross-checks between redundant measurements, each with a persistence counter.

use crate::fastmath;
use vlca_protocol::FaultCode;

/// Counts consecutive violations and reports when `limit` is reached.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Persistence {
    count: u32,
    limit: u32,
}

impl Persistence {
    /// Trips after `limit` consecutive violations (at least 1).
    pub fn new(limit: u32) -> Self {
        Self {
            count: 0,
            limit: limit.max(1),
        }
    }

    /// Feeds one check; true when the violation has persisted long enough.
    #[inline]
    pub fn update(&mut self, violated: bool) -> bool {
        if violated {
            self.count = self.count.saturating_add(1);
        } else {
            self.count = 0;
        }
        self.count >= self.limit
    }

    /// Clears the counter.
    pub fn reset(&mut self) {
        self.count = 0;
    }
}

/// Elastomer force against the load cell: `|F_k − F_lc| > max(tol, frac·|F_lc|)` persisting
/// `persist_ms` gives `LoadCellDisagree`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadCellCheck {
    enabled: bool,
    tol_n: f32,
    frac: f32,
    p: Persistence,
}

impl LoadCellCheck {
    /// From the configuration at the force-loop rate.
    pub fn new(c: &crate::config::Config) -> Self {
        let l = &c.load_cell;
        Self {
            // Not on the bench: an unwired load-cell input is not a measurement.
            enabled: l.check_enabled && c.wiring.load_cell(),
            tol_n: l.tolerance_n,
            frac: l.tolerance_fraction,
            p: Persistence::new(l.persist_ms * c.rates.force_loop_hz / 1000),
        }
    }

    /// One comparison.
    pub fn update(&mut self, elastomer_n: f32, load_cell_n: f32) -> Option<FaultCode> {
        if !self.enabled {
            return None;
        }
        let tol = self.tol_n.max(self.frac * load_cell_n.abs());
        self.p
            .update((elastomer_n - load_cell_n).abs() > tol)
            .then_some(FaultCode::LoadCellDisagree)
    }
}

/// Motor encoder plausibility: a speed above the motor's maximum, or a persistent mismatch
/// between the motor velocity and the one implied by the joint and deflection rates
/// (`ω_m = N_m (r(q) q̇ + ẋ_r)`), gives `MotorEncoderLost`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorEncoderCheck {
    max_speed: f32,
    tol: f32,
    p: Persistence,
}

impl MotorEncoderCheck {
    /// From the configuration at the force-loop rate. The kinematic comparison needs the
    /// joint encoder and the deflection sensors: on the bench (either unwired) only the
    /// overspeed check runs.
    pub fn new(c: &crate::config::Config) -> Self {
        let w = c.wiring;
        Self {
            max_speed: c.motor.max_speed_rad_s,
            tol: if w.joint_encoder() && w.deflection() {
                c.joint.encoder_consistency_rad_s
            } else {
                0.0
            },
            p: Persistence::new(c.joint.encoder_consistency_ms * c.rates.force_loop_hz / 1000),
        }
    }

    /// One check with the measured and the kinematically implied motor velocity.
    pub fn update(&mut self, motor_rad_s: f32, implied_rad_s: f32) -> Option<FaultCode> {
        if motor_rad_s.abs() > self.max_speed {
            return Some(FaultCode::MotorEncoderLost);
        }
        if self.tol <= 0.0 {
            return None;
        }
        let diff = fastmath::finite_or(motor_rad_s - implied_rad_s, f32::MAX).abs();
        self.p
            .update(diff > self.tol)
            .then_some(FaultCode::MotorEncoderLost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn load_cell_disagreement_needs_persistence() {
        let c = Config::default();
        let mut chk = LoadCellCheck::new(&c);
        // A 50 ms impact transient passes.
        for _ in 0..50 {
            assert_eq!(chk.update(2000.0, 500.0), None);
        }
        assert_eq!(chk.update(500.0, 500.0), None);
        // Relative tolerance: 20 % of 3000 N = 600 N.
        for _ in 0..200 {
            assert_eq!(chk.update(3500.0, 3000.0), None);
        }
        let mut tripped_at = None;
        for k in 0..200 {
            if chk.update(1000.0, 0.0).is_some() {
                tripped_at = Some(k + 1);
                break;
            }
        }
        assert_eq!(tripped_at, Some(100));
    }

    #[test]
    fn encoder_check_trips_on_overspeed_and_mismatch() {
        let c = Config::default();
        let mut chk = MotorEncoderCheck::new(&c);
        assert_eq!(
            chk.update(2000.0, 2000.0),
            Some(FaultCode::MotorEncoderLost)
        );
        for _ in 0..49 {
            assert_eq!(chk.update(0.0, 500.0), None);
        }
        assert_eq!(chk.update(0.0, 500.0), Some(FaultCode::MotorEncoderLost));
        let mut chk = MotorEncoderCheck::new(&c);
        for _ in 0..1000 {
            assert_eq!(chk.update(400.0, 350.0), None);
        }
    }
}
