//! Seeded deviations of the plant from the nominal model the firmware is configured with.
//!
//! The firmware's observer and its current sense assume the motor's nominal model
//! (`vlca_firmware::thermal::nominal`, ideal shunts). A plant built from the same numbers can
//! only confirm the firmware's own assumptions, so by default every simulated actuator draws
//! its own deviations from its seed, and [`Spread::IDEAL`] turns them off (analytic checks,
//! calibration runs). The half-widths are chosen, not measured (docs/sim.md, "Spread"):
//!
//! | quantity | default spread | why |
//! |---|---|---|
//! | each thermal-network resistance and capacity | ±15 % | production spread of a motor's thermal data and of how it is mounted in the jacket |
//! | each phase's current-sense offset | ±50 mA | op-amp offset through a 3 mΩ shunt at ×16 gain |
//! | each phase's current-sense gain | ±1 % | shunt tolerance and gain-resistor mismatch |
//! | each Hall sensor's placement | ±3 electrical degrees | the sensors' position on the motor's circuit board |
//! | the elastomer's true stiffness (k_0, Prony branches, slip elements) | ±3 % | moulding and preload of the elastomer pair against the firmware's nominal k_r |
//! | the deflection sensors' scale (both, one mounting) | ±1 % | the sensor's lever and mounting against the firmware's nominal m per count |
//! | the absolute deflection sensor's zero | ±3 µm | where the sensor reads zero against the unloaded elastomer |
//!
//! Not a spread but part of the same world: the elastomer's rate-independent hysteresis
//! ([`crate::elastomer::SlipElements`], scaled by [`Spread::hysteresis`]) is on in
//! [`Spread::TYPICAL`] and off in [`Spread::IDEAL`], which stays the firmware's nominal model.
//!
//! Draws are uniform in the half-width, from a stream of their own, so a spread does not
//! change the noise of the sensors with the same seed. The elastomer and deflection-sensor
//! draws have a second stream, so adding them left the thermal, current-sense and Hall draws
//! of every seed unchanged.

use crate::elastomer::{ElastomerParams, SlipElements, INSTALLED_SPAN_M};
use crate::rng::SimRng;
use crate::sensors::SensorParams;
use crate::thermal::ThermalParams;

/// Stream of the spread's draws (the sensors use 1, the bus its own).
const STREAM: u64 = 0x5350_5245;
/// Stream of the elastomer and deflection-sensor draws ("ELAS").
const ELASTOMER_STREAM: u64 = 0x454C_4153;

/// One actuator's elastomer and deflection-sensor draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElastomerDraw {
    /// True stiffness over nominal (k_0, the Prony branches and the slip elements together).
    pub stiffness_factor: f64,
    /// Scale of both deflection sensors: counts read `gain` times the true deflection.
    pub deflection_gain: f64,
    /// Zero offset of the absolute deflection sensor, m.
    pub deflection_offset_m: f64,
}

/// Half-widths of the seeded deviations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    /// Relative half-width for each thermal-network parameter (R_wh, C_w, R_ha, C_h, R_hc, C_c,
    /// R_rad), each drawn on its own.
    pub thermal: f64,
    /// Half-width of each phase's current-sense offset, A.
    pub current_offset_a: f64,
    /// Relative half-width of each phase's current-sense gain error.
    pub current_gain: f64,
    /// Half-width of each Hall sensor's placement error, rad.
    pub hall_placement_rad: f64,
    /// Relative half-width of the elastomer's true stiffness against the nominal (the
    /// firmware's k_r is the nominal).
    pub elastomer_stiffness: f64,
    /// Relative half-width of the deflection sensors' scale error (one draw for both sensors).
    pub deflection_gain: f64,
    /// Half-width of the absolute deflection sensor's zero offset, m.
    pub deflection_offset_m: f64,
    /// Scale of the material's rate-independent hysteresis
    /// ([`ElastomerParams::hysteresis_fraction`]): 1 = the material's, 0 = none. Not drawn.
    pub hysteresis: f64,
}

impl Spread {
    /// No deviation: the plant is the nominal model the firmware assumes.
    pub const IDEAL: Self = Self {
        thermal: 0.0,
        current_offset_a: 0.0,
        current_gain: 0.0,
        hall_placement_rad: 0.0,
        elastomer_stiffness: 0.0,
        deflection_gain: 0.0,
        deflection_offset_m: 0.0,
        hysteresis: 0.0,
    };

    /// The default spread (module docs).
    pub const TYPICAL: Self = Self {
        thermal: 0.15,
        current_offset_a: 0.05,
        current_gain: 0.01,
        hall_placement_rad: 3.0 * std::f64::consts::PI / 180.0,
        elastomer_stiffness: 0.03,
        deflection_gain: 0.01,
        deflection_offset_m: 3.0e-6,
        hysteresis: 1.0,
    };

    /// Whether every half-width is zero.
    pub fn is_ideal(&self) -> bool {
        *self == Self::IDEAL
    }

    /// The draws of `seed`: the nominal parameters with their deviations applied.
    pub fn apply(
        &self,
        seed: u64,
        thermal: ThermalParams,
        sensors: SensorParams,
    ) -> (ThermalParams, SensorParams) {
        if self.is_ideal() {
            return (thermal, sensors);
        }
        let mut rng = SimRng::new(seed, STREAM);
        let mut u = |half: f64| half * (2.0 * rng.uniform() - 1.0);
        let t = self.thermal.abs().min(0.9);
        let th = ThermalParams {
            r_wh_k_per_w: thermal.r_wh_k_per_w * (1.0 + u(t)),
            c_w_j_per_k: thermal.c_w_j_per_k * (1.0 + u(t)),
            r_ha_k_per_w: thermal.r_ha_k_per_w * (1.0 + u(t)),
            c_h_j_per_k: thermal.c_h_j_per_k * (1.0 + u(t)),
            r_hc_k_per_w: thermal.r_hc_k_per_w * (1.0 + u(t)),
            c_c_j_per_k: thermal.c_c_j_per_k * (1.0 + u(t)),
            r_rad_k_per_w: thermal.r_rad_k_per_w * (1.0 + u(t)),
        };
        let mut s = sensors;
        for k in 0..3 {
            s.phase_current_offset_a[k] += u(self.current_offset_a.abs());
            s.phase_current_gain[k] *= 1.0 + u(self.current_gain.abs().min(0.5));
        }
        // Drawn after the others, so that adding it left their draws unchanged.
        for k in 0..3 {
            s.hall.placement_rad[k] += u(self.hall_placement_rad.abs().min(0.5));
        }
        let e = self.elastomer_draw(seed);
        s.deflection_gain *= e.deflection_gain;
        s.deflection_abs.offset += e.deflection_offset_m;
        (th, s)
    }

    /// The elastomer and deflection-sensor draws of `seed` (their own stream; all factors 1 and
    /// the offset 0 for zero half-widths).
    pub fn elastomer_draw(&self, seed: u64) -> ElastomerDraw {
        let mut rng = SimRng::new(seed, ELASTOMER_STREAM);
        let mut u = |half: f64| half * (2.0 * rng.uniform() - 1.0);
        ElastomerDraw {
            stiffness_factor: 1.0 + u(self.elastomer_stiffness.abs().min(0.5)),
            deflection_gain: 1.0 + u(self.deflection_gain.abs().min(0.5)),
            deflection_offset_m: u(self.deflection_offset_m.abs().min(1.0e-3)),
        }
    }

    /// The plant's elastomer of `seed`: `nominal` with the drawn stiffness and, when
    /// [`Spread::hysteresis`] is above 0, the material's slip elements sized on the drawn `k_0`
    /// and [`INSTALLED_SPAN_M`]. Elements the caller already gave are kept (scaled with the
    /// stiffness); [`Spread::IDEAL`] returns `nominal` unchanged.
    pub fn elastomer(&self, seed: u64, nominal: ElastomerParams) -> ElastomerParams {
        if self.is_ideal() {
            return nominal;
        }
        let f = self.elastomer_draw(seed).stiffness_factor;
        let mut p = nominal;
        p.k0_n_per_m *= f;
        for b in p.prony.iter_mut() {
            b.0 *= f;
        }
        p.slip = if !nominal.slip.is_none() {
            nominal.slip.scaled(f)
        } else {
            SlipElements::with_half_width(
                self.hysteresis * p.hysteresis_fraction,
                p.k0_n_per_m,
                INSTALLED_SPAN_M,
            )
        };
        p
    }
}

impl Default for Spread {
    fn default() -> Self {
        Self::TYPICAL
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_is_the_identity_and_typical_stays_within_its_half_widths() {
        let (t0, s0) = (ThermalParams::default(), SensorParams::default());
        assert_eq!(Spread::IDEAL.apply(7, t0, s0), (t0, s0));
        let mut moved = false;
        for seed in 0..200 {
            let (t, s) = Spread::TYPICAL.apply(seed, t0, s0);
            for (a, b) in [
                (t.r_wh_k_per_w, t0.r_wh_k_per_w),
                (t.c_w_j_per_k, t0.c_w_j_per_k),
                (t.r_ha_k_per_w, t0.r_ha_k_per_w),
                (t.c_h_j_per_k, t0.c_h_j_per_k),
                (t.r_hc_k_per_w, t0.r_hc_k_per_w),
                (t.c_c_j_per_k, t0.c_c_j_per_k),
                (t.r_rad_k_per_w, t0.r_rad_k_per_w),
            ] {
                assert!((a / b - 1.0).abs() <= 0.15 + 1e-12);
                moved |= (a / b - 1.0).abs() > 0.05;
            }
            for k in 0..3 {
                assert!(s.phase_current_offset_a[k].abs() <= 0.05 + 1e-12);
                assert!((s.phase_current_gain[k] - 1.0).abs() <= 0.01 + 1e-12);
            }
        }
        assert!(moved, "the draws never left ±5 %");
        // The elastomer: the ideal world leaves it as given, the typical one draws its
        // stiffness within ±3 % and adds the material's slip elements.
        let p0 = crate::elastomer::ElastomerParams::paper_linear();
        assert_eq!(Spread::IDEAL.elastomer(7, p0), p0);
        for seed in 0..50 {
            let p = Spread::TYPICAL.elastomer(seed, p0);
            assert!((p.k0_n_per_m / p0.k0_n_per_m - 1.0).abs() <= 0.03 + 1e-12);
            let h = p.slip.half_width_n() / (p.k0_n_per_m * 1e-3);
            assert!((h - 0.01).abs() < 1e-12, "{h}");
        }
        // Same seed, same plant; another seed, another plant.
        assert_eq!(
            Spread::TYPICAL.apply(3, t0, s0),
            Spread::TYPICAL.apply(3, t0, s0)
        );
        assert_ne!(
            Spread::TYPICAL.apply(3, t0, s0).0,
            Spread::TYPICAL.apply(4, t0, s0).0
        );
    }
}
