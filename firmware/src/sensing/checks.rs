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

/// Largest difference, in encoder counts, between an index's phase within the revolution and
/// the reference phase that is not a slip: 5 counts. Derived from the capture, not measured:
///
/// - The boards capture on the index's rising edge in both directions (the glue's
///   `set_index_capture`). Turning forward that is the pulse's leading count, turning back its
///   trailing one, so the two directions' captures differ by the pulse's width: one count for a
///   gated index (a quarter of a quadrature cycle), up to 4 counts (one whole cycle, x4) for an
///   ungated one, the widest common encoder convention: 4.
/// - A gated index edge coincides with a quadrature edge, so the counter is latched just
///   before or just after that count: 1 more.
/// - The input filter (8 samples at f_DTS/4, 188 ns) is the same on the index and on A and B,
///   so it delays all three alike; even whole it is 0.1 count at the 1587 rad/s speed limit
///   with 2048 counts per revolution: nothing.
///
/// A slip of 5 counts is 0.9° of the rotor at 2048 counts per revolution: detected long
/// before the commutation error costs torque (cos(0.9° × 7 pole pairs) = 0.994).
pub const INDEX_TOLERANCE_COUNTS: i32 = 5;

/// Lost counts, from the motor encoder's index: the first index after power-up (or after the
/// encoder was re-referenced) stores the count it came at; every later one must come at that
/// count plus a whole number of revolutions (within [`INDEX_TOLERANCE_COUNTS`]), else the
/// counter gained or lost counts and the commutation angle is wrong by as many: a latched
/// `MotorEncoderCounts`. Constant time, integer arithmetic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IndexCheck {
    cpr: i32,
    /// The count at which the next index is expected, modulo `cpr`: the reference, moved by a
    /// whole number of revolutions at each index so that the difference to the next index
    /// stays small (the i32 count's wrap at 2^32 is not a multiple of every `cpr`).
    expected: Option<i32>,
    /// The last index's phase error against the reference, counts (signed).
    slip: i32,
}

impl IndexCheck {
    /// From the configuration's counts per mechanical revolution (quadrature x4, as the
    /// counts are kept; `Config::validate` keeps it within 16..=2^24).
    pub fn new(c: &crate::config::Config) -> Self {
        Self {
            cpr: i32::try_from(c.motor.encoder_counts_per_rev)
                .unwrap_or(i32::MAX)
                .max(1),
            expected: None,
            slip: 0,
        }
    }

    /// Forgets the reference: the next index stores a new one (the encoder was re-referenced).
    pub fn rereference(&mut self) {
        self.expected = None;
        self.slip = 0;
    }

    /// The last index's phase error against the reference, counts: what a user reads after a
    /// `MotorEncoderCounts` (also the `Fault` frame's detail).
    pub fn slip_counts(&self) -> i32 {
        self.slip
    }

    /// One force step with the count latched at the index since the last one, if any. Returns
    /// the slip in counts when it exceeds [`INDEX_TOLERANCE_COUNTS`].
    pub fn update(&mut self, index_counts: Option<i32>) -> Option<i32> {
        let count = index_counts?;
        let Some(expected) = self.expected else {
            self.expected = Some(count);
            self.slip = 0;
            return None;
        };
        // The difference is exact while under 2^31 counts, far more than one force period.
        let r = count
            .wrapping_sub(expected)
            .checked_rem_euclid(self.cpr)
            .unwrap_or(0);
        let e = if r > self.cpr / 2 { r - self.cpr } else { r };
        // The reference moved by whole revolutions to this index, so the next difference is
        // small again; `e` stays measured against the first index.
        self.expected = Some(count.wrapping_sub(e));
        self.slip = e;
        (e.unsigned_abs() > INDEX_TOLERANCE_COUNTS.unsigned_abs()).then_some(e)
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

    #[test]
    fn index_check_trips_on_slipped_counts_only() {
        let c = Config::default();
        let cpr = c.motor.encoder_counts_per_rev as i32;
        let mut chk = IndexCheck::new(&c);
        assert_eq!(chk.update(None), None);
        // The first index is the reference, wherever it is.
        assert_eq!(chk.update(Some(1234)), None);
        // Whole revolutions either way, the edge convention's few counts, and the i32 wrap.
        for k in [1, 2, -3, 100, -7] {
            assert_eq!(chk.update(Some(1234 + k * cpr)), None);
            assert_eq!(
                chk.update(Some(1234 + k * cpr + INDEX_TOLERANCE_COUNTS)),
                None
            );
            assert_eq!(
                chk.update(Some(1234 + k * cpr - INDEX_TOLERANCE_COUNTS)),
                None
            );
        }
        assert_eq!(chk.slip_counts(), -INDEX_TOLERANCE_COUNTS);
        // Six counts lost: a slip, signed, against the first index, not the last.
        assert_eq!(chk.update(Some(1234 + 5 * cpr - 6)), Some(-6));
        assert_eq!(chk.update(Some(1234 + 9 * cpr - 6)), Some(-6));
        assert_eq!(chk.update(Some(1234 + 9 * cpr + 40)), Some(40));
        assert_eq!(chk.slip_counts(), 40);
        // Half a revolution off is the largest slip it can tell.
        assert_eq!(chk.update(Some(1234 + cpr / 2)), Some(cpr / 2));
        chk.rereference();
        assert_eq!(chk.update(Some(77)), None);
        assert_eq!(chk.update(Some(77 + cpr)), None);
        // Across the accumulated count's wrap.
        let mut chk = IndexCheck::new(&c);
        assert_eq!(chk.update(Some(i32::MAX - 10)), None);
        assert_eq!(chk.update(Some((i32::MAX - 10).wrapping_add(cpr))), None);
        assert_eq!(
            chk.update(Some((i32::MAX - 10).wrapping_add(2 * cpr + 9))),
            Some(9)
        );
    }
}
