//! The motor's Hall sensors: three switches 120 electrical degrees apart, each high over half
//! an electrical turn, so their state names one of six 60° sectors.
//!
//! Commissioning learns where the pattern sits ([`HallLearner`]: the mean field angle of each
//! state over both sweeps, which cancels the rotor's lag and the switches' hysteresis), and at
//! power-up an incremental encoder starts from it ([`HallPattern`]): the sector's centre gives
//! the angle to ±30° at once (enough to enable without an alignment move: at least cos 30° =
//! 87 % of the torque, in the right direction), and the first edge gives it exactly.

use crate::fastmath;

/// The states of the 120° pattern in field-forward order from its zero: sensor A (bit 0) high
/// over `[0°, 180°)`, B (bit 1) over `[120°, 300°)`, C (bit 2) over `[240°, 420°)`.
pub const SEQUENCE: [u8; 6] = [5, 1, 3, 2, 6, 4];

/// Largest deviation of a learned sector from the pattern, electrical degrees (the sensors'
/// placement is a few degrees; a miswired or stuck sensor moves a sector by 60° or more).
pub const HALL_TOLERANCE_DEG: f32 = 15.0;

/// Current steps in an impossible state (0 or 7) before `HallInvalid` (1 ms at 20 kHz: longer
/// than a switch's bounce).
pub const HALL_INVALID_PERSIST: u32 = 20;

/// The sector of a state (`None` for 0 and 7, which the pattern never shows).
pub const fn sector(state: u8) -> Option<u8> {
    match state & 7 {
        5 => Some(0),
        1 => Some(1),
        3 => Some(2),
        2 => Some(3),
        6 => Some(4),
        4 => Some(5),
        _ => None,
    }
}

/// Where the pattern sits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HallPattern {
    /// Electrical angle of the pattern's zero (where sector 0 starts), turns.
    pub offset_turns: f32,
    /// The sectors follow each other against the field.
    pub reversed: bool,
}

impl HallPattern {
    fn at(&self, x_sixths: f32) -> f32 {
        let dir = if self.reversed { -1.0 } else { 1.0 };
        self.offset_turns + dir * x_sixths * (1.0 / 6.0)
    }

    /// The electrical angle of a sector's centre, turns.
    pub fn center_turns(&self, sector: u8) -> f32 {
        self.at(f32::from(sector) + 0.5)
    }

    /// The electrical angle of the edge between two adjacent sectors, turns (`None` when they
    /// are not adjacent: a skipped sector is a glitch, not an edge).
    pub fn edge_turns(&self, from: u8, to: u8) -> Option<f32> {
        let boundary = if (from + 1) % 6 == to {
            to
        } else if (to + 1) % 6 == from {
            from
        } else {
            return None;
        };
        Some(self.at(f32::from(boundary)))
    }
}

/// Learns the pattern from (state, field angle) samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HallLearner {
    refs: [f32; 8],
    sums: [f32; 8],
    counts: [u32; 8],
}

fn wrap_half(x: f32) -> f32 {
    x - fastmath::floor(x + 0.5)
}

impl HallLearner {
    /// One sample: the Hall state and the field angle, turns.
    pub fn add(&mut self, state: u8, theta_turns: f32) {
        let i = usize::from(state & 7);
        if let (Some(r), Some(s), Some(n)) = (
            self.refs.get_mut(i),
            self.sums.get_mut(i),
            self.counts.get_mut(i),
        ) {
            if *n == 0 {
                *r = theta_turns;
            }
            *s += wrap_half(theta_turns - *r);
            *n += 1;
        }
    }

    /// The pattern, or `None` when the samples do not show it: a state of 0 or 7, a state
    /// missing or seen far less than its share, or sectors off the pattern by more than
    /// [`HALL_TOLERANCE_DEG`].
    pub fn finish(&self) -> Option<HallPattern> {
        let total: u32 = self.counts.iter().sum();
        let [n0, .., n7] = self.counts;
        if total == 0 || n0 + n7 > total / 100 {
            return None;
        }
        let mut centers = [0.0_f32; 6];
        for (c, &state) in centers.iter_mut().zip(SEQUENCE.iter()) {
            let i = usize::from(state);
            let n = *self.counts.get(i)?;
            // Each sector is a sixth of the turn: at least a third of its share.
            if n * 18 < total {
                return None;
            }
            *c = self.refs.get(i)? + self.sums.get(i)? / n as f32;
        }
        let tol = HALL_TOLERANCE_DEG / 360.0;
        [false, true]
            .into_iter()
            .filter_map(|reversed| {
                let dir = if reversed { -1.0 } else { 1.0 };
                let zero = |k: usize, c: f32| c - dir * (k as f32 + 0.5) * (1.0 / 6.0);
                let z0 = zero(0, centers[0]);
                let mut sum = 0.0;
                for (k, c) in centers.iter().enumerate() {
                    sum += wrap_half(zero(k, *c) - z0);
                }
                let mean = sum * (1.0 / 6.0);
                let worst = centers
                    .iter()
                    .enumerate()
                    .map(|(k, c)| (wrap_half(zero(k, *c) - z0) - mean).abs())
                    .fold(0.0_f32, f32::max);
                (worst <= tol).then(|| {
                    let off = z0 + mean;
                    HallPattern {
                        offset_turns: off - fastmath::floor(off),
                        reversed,
                    }
                })
            })
            .next()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The state of the ideal pattern at `turns` past its zero.
    fn state_at(turns: f32) -> u8 {
        let x = turns - fastmath::floor(turns);
        SEQUENCE[((x * 6.0) as usize).min(5)]
    }

    #[test]
    fn the_sequence_is_the_120_degree_pattern() {
        for (k, s) in SEQUENCE.iter().enumerate() {
            assert_eq!(sector(*s), Some(k as u8));
        }
        assert_eq!(sector(0), None);
        assert_eq!(sector(7), None);
    }

    #[test]
    fn learns_offset_and_direction_and_refuses_a_stuck_sensor() {
        for (off, reversed) in [(0.1_f32, false), (0.73, true), (0.95, false)] {
            let mut l = HallLearner::default();
            for i in 0..6000 {
                let theta = 1.0 + i as f32 / 6000.0;
                let x = if reversed { off - theta } else { theta - off };
                l.add(state_at(x), theta);
            }
            let p = l.finish().unwrap();
            assert_eq!(p.reversed, reversed);
            let err = wrap_half(p.offset_turns - off) * 360.0;
            assert!(err.abs() < 0.1, "{err} deg");
            // Edges and centres where the pattern puts them.
            let e = p.edge_turns(0, 1).unwrap();
            let want = if reversed {
                off - 1.0 / 6.0
            } else {
                off + 1.0 / 6.0
            };
            assert!((wrap_half(e - want) * 360.0).abs() < 0.1);
            assert_eq!(p.edge_turns(0, 2), None);
            assert_eq!(p.edge_turns(5, 0), p.edge_turns(0, 5));
        }
        // Sensor B stuck low: four states only.
        let mut l = HallLearner::default();
        for i in 0..6000 {
            let theta = i as f32 / 6000.0;
            l.add(state_at(theta) & !2, theta);
        }
        assert_eq!(l.finish(), None);
    }
}
