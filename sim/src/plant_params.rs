//! The plant parameters a Monte Carlo run varies, in one table: path, unit, default, accepted
//! range and source, with get and set by path on [`ActuatorSimConfig`] and [`LegSimConfig`].
//!
//! Every entry reads and writes a field the configuration already has (the elastomer through
//! [`ElastomerChoice::Custom`], so a material keeps its nonlinearity, relaxation and set and only
//! the varied number changes), so the table adds no model and changes no default: a
//! configuration whose parameters are all set to their defaults builds the same simulation.
//! The sources are those of `docs/sim.md` (its parameter tables) and `docs/paper.md`. The range
//! is what a setter accepts: a guard against unit slips (N/mm for N/m), not a tolerance.
//!
//! The values are the nominal plant. The seeded spread of `docs/sim.md` ("Spread": the thermal
//! network, the current sense, the elastomer's stiffness and the deflection sensors'
//! calibration) is drawn around them when the simulation is built, unless the configuration's
//! spread is [`crate::spread::Spread::IDEAL`]; its half-widths are rows too (`spread.*`).
//!
//! ```
//! use vlca_sim::plant_params::{set_param, get_param, PLANT_PARAMS};
//! use vlca_sim::ActuatorSimConfig;
//! let mut cfg = ActuatorSimConfig::default();
//! set_param(&mut cfg, "drivetrain.b_m_nms", 3.0e-5).unwrap();
//! assert_eq!(get_param(&cfg, "drivetrain.b_m_nms").unwrap(), 3.0e-5);
//! assert!(set_param(&mut cfg, "motor.k_tau_nm_per_a", -1.0).is_err());
//! assert!(PLANT_PARAMS.iter().any(|p| p.path == "elastomer.k0_n_per_m"));
//! ```

use crate::actuator_sim::{ActuatorSimConfig, ElastomerChoice};
use crate::bus::BusConfig;
use crate::drivetrain::{DrivetrainParams, Efficiency};
use crate::inverter::BusParams;
use crate::leg_sim::LegSimConfig;
use crate::motor::MotorParams;
use crate::scheduler::SimError;
use crate::sensors::SensorParams;
use crate::spread::Spread;
use crate::thermal::ThermalParams;

/// The parts of a configuration the table reaches; both simulations' configurations have them
/// (the leg's apply to both of its actuators).
pub trait PlantConfig {
    /// The elastomer choice.
    fn material_mut(&mut self) -> &mut ElastomerChoice;
    /// The motor.
    fn motor_mut(&mut self) -> &mut MotorParams;
    /// The drivetrain.
    fn drivetrain_mut(&mut self) -> &mut DrivetrainParams;
    /// The nominal thermal network.
    fn thermal_mut(&mut self) -> &mut ThermalParams;
    /// The sensor models.
    fn sensors_mut(&mut self) -> &mut SensorParams;
    /// The bus timing and fault rates.
    fn bus_mut(&mut self) -> &mut BusConfig;
    /// The DC supply.
    fn power_mut(&mut self) -> &mut BusParams;
    /// The seeded spread's half-widths.
    fn spread_mut(&mut self) -> &mut Spread;
}

macro_rules! plant_config {
    ($t:ty) => {
        impl PlantConfig for $t {
            fn material_mut(&mut self) -> &mut ElastomerChoice {
                &mut self.material
            }
            fn motor_mut(&mut self) -> &mut MotorParams {
                &mut self.motor
            }
            fn drivetrain_mut(&mut self) -> &mut DrivetrainParams {
                &mut self.drivetrain
            }
            fn thermal_mut(&mut self) -> &mut ThermalParams {
                &mut self.thermal
            }
            fn sensors_mut(&mut self) -> &mut SensorParams {
                &mut self.sensors
            }
            fn bus_mut(&mut self) -> &mut BusConfig {
                &mut self.bus
            }
            fn power_mut(&mut self) -> &mut BusParams {
                &mut self.power
            }
            fn spread_mut(&mut self) -> &mut Spread {
                &mut self.spread
            }
        }
    };
}
plant_config!(ActuatorSimConfig);
plant_config!(LegSimConfig);

/// One field reached through [`PlantConfig`]: a read-write place of type f64.
type Place = fn(&mut dyn PlantConfig, Option<f64>) -> f64;

/// One row of [`PLANT_PARAMS`].
#[derive(Clone, Copy)]
pub struct PlantParam {
    /// Dotted path: the configuration's field, then the parameter's field
    /// (`drivetrain.b_m_nms`).
    pub path: &'static str,
    /// Unit of the value.
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Where the default comes from, as `docs/sim.md` cites it.
    pub source: &'static str,
    /// What the parameter is.
    pub doc: &'static str,
    place: Place,
}

impl PlantParam {
    /// The value in `cfg`.
    pub fn get(&self, cfg: &mut dyn PlantConfig) -> f64 {
        (self.place)(cfg, None)
    }

    /// The default: the value in [`ActuatorSimConfig::default`].
    pub fn default_value(&self) -> f64 {
        self.get(&mut ActuatorSimConfig::default())
    }

    /// Sets the value in `cfg`; a value outside `min..=max` (or NaN) is refused, naming the path.
    pub fn set(&self, cfg: &mut dyn PlantConfig, v: f64) -> Result<(), SimError> {
        if !(v >= self.min && v <= self.max) {
            return Err(SimError::InvalidConfig(format!(
                "plant parameter {} = {v} {}: outside {}..={}",
                self.path, self.unit, self.min, self.max
            )));
        }
        (self.place)(cfg, Some(v));
        Ok(())
    }
}

impl core::fmt::Debug for PlantParam {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PlantParam")
            .field("path", &self.path)
            .field("unit", &self.unit)
            .field("min", &self.min)
            .field("max", &self.max)
            .finish()
    }
}

/// Reads a place, and writes it first when given a value.
fn rw(p: &mut f64, v: Option<f64>) -> f64 {
    if let Some(v) = v {
        *p = v;
    }
    *p
}

/// The elastomer's parameters, written back as [`ElastomerChoice::Custom`] on a write (a
/// material keeps its nonlinearity, relaxation and set: only the written number changes).
fn elastomer(
    c: &mut dyn PlantConfig,
    v: Option<f64>,
    f: fn(&mut crate::ElastomerParams) -> &mut f64,
) -> f64 {
    let m = c.material_mut();
    let mut p = m.params();
    let out = rw(f(&mut p), v);
    if v.is_some() {
        *m = ElastomerChoice::Custom(p);
    }
    out
}

const PAPER_1: &str = "docs/paper.md §1";
const CHOSEN_SENSORS: &str = "chosen, typical parts (docs/sim.md, Sensors)";
const CHOSEN_BUS: &str = "0: no fault injected (docs/sim.md, CAN bus)";

/// The table. Order: elastomer, friction and drivetrain, motor, thermal network, sensor noise,
/// bus error rates, supply.
pub static PLANT_PARAMS: &[PlantParam] = &[
    PlantParam {
        path: "elastomer.k0_n_per_m",
        unit: "N/m",
        min: 1.0e3,
        max: 1.0e10,
        source: "docs/paper.md §1 (k_r, the identified linear elastomer); a material's from its table (docs/sim.md, Elastomers)",
        doc: "elastomer stiffness at small deflection",
        place: |c, v| elastomer(c, v, |p| &mut p.k0_n_per_m),
    },
    PlantParam {
        path: "elastomer.damping_ns_per_m",
        unit: "N·s/m",
        min: 0.0,
        max: 1.0e6,
        source: "docs/paper.md §1 (b_r) plus the loss split's share of b_m N_m² (docs/sim.md, Drivetrain, Loss split)",
        doc: "elastomer damping",
        place: |c, v| elastomer(c, v, |p| &mut p.damping_ns_per_m),
    },
    PlantParam {
        path: "elastomer.hysteresis_fraction",
        unit: "1",
        min: 0.0,
        max: 0.1,
        source: "chosen: 1 % of k_0 · 1 mm for the rubbers, below the 2.6 % the table's R² allows (docs/sim.md, Elastomers; docs/paper.md §6)",
        doc: "rate-independent hysteresis: loop half-width at full slip over the force at the 1 mm span",
        place: |c, v| elastomer(c, v, |p| &mut p.hysteresis_fraction),
    },
    PlantParam {
        path: "spread.hysteresis",
        unit: "1",
        min: 0.0,
        max: 10.0,
        source: "1 in the default world, 0 in the ideal one (docs/sim.md, Spread)",
        doc: "scale of the material's rate-independent hysteresis in this world",
        place: |c, v| rw(&mut c.spread_mut().hysteresis, v),
    },
    PlantParam {
        path: "spread.elastomer_stiffness",
        unit: "1",
        min: 0.0,
        max: 0.5,
        source: "chosen: ±3 % (docs/sim.md, Spread)",
        doc: "half-width of the elastomer's true stiffness against the firmware's nominal k_r",
        place: |c, v| rw(&mut c.spread_mut().elastomer_stiffness, v),
    },
    PlantParam {
        path: "spread.deflection_gain",
        unit: "1",
        min: 0.0,
        max: 0.5,
        source: "chosen: ±1 % (docs/sim.md, Spread)",
        doc: "half-width of the deflection sensors' scale error",
        place: |c, v| rw(&mut c.spread_mut().deflection_gain, v),
    },
    PlantParam {
        path: "spread.deflection_offset_m",
        unit: "m",
        min: 0.0,
        max: 1.0e-3,
        source: "chosen: ±3 µm (docs/sim.md, Spread)",
        doc: "half-width of the absolute deflection sensor's zero offset",
        place: |c, v| rw(&mut c.spread_mut().deflection_offset_m, v),
    },
    PlantParam {
        path: "drivetrain.b_m_nms",
        unit: "N·m·s",
        min: 0.0,
        max: 1.0e-2,
        source: "docs/sim.md, Drivetrain, Loss split (LOSS_SPLIT_B_M_NMS; docs/paper.md §1 gives 2.0e-4 for the unsplit sum)",
        doc: "motor-side viscous friction",
        place: |c, v| rw(&mut c.drivetrain_mut().b_m_nms, v),
    },
    PlantParam {
        path: "drivetrain.coulomb_n",
        unit: "N",
        min: 0.0,
        max: 1.0e4,
        source: "docs/sim.md, Drivetrain (0: the paper identifies viscous friction only)",
        doc: "Coulomb friction on the screw axis",
        place: |c, v| rw(&mut c.drivetrain_mut().coulomb_n, v),
    },
    PlantParam {
        path: "drivetrain.efficiency",
        unit: "1",
        min: 0.05,
        max: 1.0,
        source: PAPER_1,
        doc: "constant ball-screw efficiency η (a write sets Efficiency::Constant; NaN when the model is power-flow)",
        place: |c, v| {
            let d = c.drivetrain_mut();
            if let Some(v) = v {
                d.efficiency = Efficiency::Constant(v);
            }
            match d.efficiency {
                Efficiency::Constant(e) => e,
                _ => f64::NAN,
            }
        },
    },
    PlantParam {
        path: "drivetrain.j_m_kg_m2",
        unit: "kg·m²",
        min: 1.0e-7,
        max: 1.0e-2,
        source: PAPER_1,
        doc: "motor-side inertia (rotor, pulley, nut)",
        place: |c, v| rw(&mut c.drivetrain_mut().j_m_kg_m2, v),
    },
    PlantParam {
        path: "drivetrain.m_r_kg",
        unit: "kg",
        min: 0.0,
        max: 100.0,
        source: PAPER_1,
        doc: "screw-side moving mass",
        place: |c, v| rw(&mut c.drivetrain_mut().m_r_kg, v),
    },
    PlantParam {
        path: "motor.k_tau_nm_per_a",
        unit: "N·m/A",
        min: 1.0e-3,
        max: 1.0,
        source: PAPER_1,
        doc: "motor torque constant k_τ",
        place: |c, v| rw(&mut c.motor_mut().k_tau_nm_per_a, v),
    },
    PlantParam {
        path: "motor.r_phase_ohm",
        unit: "Ω",
        min: 1.0e-3,
        max: 100.0,
        source: "docs/paper.md §1 (half of 1.03 Ω phase to phase)",
        doc: "winding resistance per phase at 25 °C",
        place: |c, v| rw(&mut c.motor_mut().r_phase_ohm, v),
    },
    PlantParam {
        path: "motor.l_phase_h",
        unit: "H",
        min: 1.0e-6,
        max: 1.0e-1,
        source: "docs/paper.md §1 (half of 0.204 mH)",
        doc: "winding inductance per phase",
        place: |c, v| rw(&mut c.motor_mut().l_phase_h, v),
    },
    PlantParam {
        path: "thermal.r_wh_k_per_w",
        unit: "K/W",
        min: 1.0e-3,
        max: 100.0,
        source: "chosen, the one free split of the winding's time constant (docs/sim.md, Thermal network)",
        doc: "winding to housing",
        place: |c, v| rw(&mut c.thermal_mut().r_wh_k_per_w, v),
    },
    PlantParam {
        path: "thermal.c_w_j_per_k",
        unit: "J/K",
        min: 1.0e-2,
        max: 1.0e5,
        source: "derived: 3.96 s / R_wh, data sheet winding time constant (docs/paper.md §1)",
        doc: "winding heat capacity",
        place: |c, v| rw(&mut c.thermal_mut().c_w_j_per_k, v),
    },
    PlantParam {
        path: "thermal.r_ha_k_per_w",
        unit: "K/W",
        min: 1.0e-3,
        max: 1.0e3,
        source: "chosen: the POM jacket (docs/sim.md, Thermal network)",
        doc: "housing to ambient",
        place: |c, v| rw(&mut c.thermal_mut().r_ha_k_per_w, v),
    },
    PlantParam {
        path: "thermal.c_h_j_per_k",
        unit: "J/K",
        min: 1.0e-1,
        max: 1.0e6,
        source: "derived: 1240 s / R_ha, data sheet motor time constant (docs/paper.md §1)",
        doc: "housing heat capacity",
        place: |c, v| rw(&mut c.thermal_mut().c_h_j_per_k, v),
    },
    PlantParam {
        path: "thermal.r_hc_k_per_w",
        unit: "K/W",
        min: 1.0e-3,
        max: 1.0e3,
        source: "calibrated: 860 N held with cooling settles at 115 °C (docs/paper.md §4, docs/sim.md, Thermal network)",
        doc: "housing to coolant (pump on)",
        place: |c, v| rw(&mut c.thermal_mut().r_hc_k_per_w, v),
    },
    PlantParam {
        path: "thermal.c_c_j_per_k",
        unit: "J/K",
        min: 1.0e-1,
        max: 1.0e6,
        source: "chosen: about 15 g of water in the jacket (docs/sim.md, Thermal network)",
        doc: "coolant heat capacity",
        place: |c, v| rw(&mut c.thermal_mut().c_c_j_per_k, v),
    },
    PlantParam {
        path: "thermal.r_rad_k_per_w",
        unit: "K/W",
        min: 1.0e-3,
        max: 1.0e3,
        source: "chosen: a 120 mm radiator (docs/sim.md, Thermal network)",
        doc: "coolant to ambient (radiator)",
        place: |c, v| rw(&mut c.thermal_mut().r_rad_k_per_w, v),
    },
    PlantParam {
        path: "sensors.phase_current.noise_std",
        unit: "A",
        min: 0.0,
        max: 10.0,
        source: CHOSEN_SENSORS,
        doc: "phase-current noise, 1σ",
        place: |c, v| rw(&mut c.sensors_mut().phase_current.noise_std, v),
    },
    PlantParam {
        path: "sensors.bus_voltage.noise_std",
        unit: "V",
        min: 0.0,
        max: 10.0,
        source: CHOSEN_SENSORS,
        doc: "bus-voltage noise, 1σ",
        place: |c, v| rw(&mut c.sensors_mut().bus_voltage.noise_std, v),
    },
    PlantParam {
        path: "sensors.deflection_abs.noise_std",
        unit: "m",
        min: 0.0,
        max: 1.0e-3,
        source: CHOSEN_SENSORS,
        doc: "absolute deflection sensor noise, 1σ",
        place: |c, v| rw(&mut c.sensors_mut().deflection_abs.noise_std, v),
    },
    PlantParam {
        path: "sensors.joint.noise_std",
        unit: "count",
        min: 0.0,
        max: 1.0e3,
        source: CHOSEN_SENSORS,
        doc: "joint encoder noise, 1σ",
        place: |c, v| rw(&mut c.sensors_mut().joint.noise_std, v),
    },
    PlantParam {
        path: "sensors.load_cell.noise_std",
        unit: "N",
        min: 0.0,
        max: 1.0e3,
        source: CHOSEN_SENSORS,
        doc: "load-cell noise, 1σ",
        place: |c, v| rw(&mut c.sensors_mut().load_cell.noise_std, v),
    },
    PlantParam {
        path: "sensors.load_cell_bandwidth_hz",
        unit: "Hz",
        min: 0.0,
        max: 1.0e5,
        source: "chosen: a strain-gauge amplifier's anti-alias filter (docs/sim.md, Sensors); 0 = no low-pass",
        doc: "load-cell first-order low-pass",
        place: |c, v| rw(&mut c.sensors_mut().load_cell_bandwidth_hz, v),
    },
    PlantParam {
        path: "sensors.housing_temp.noise_std",
        unit: "°C",
        min: 0.0,
        max: 10.0,
        source: CHOSEN_SENSORS,
        doc: "housing thermistor noise, 1σ",
        place: |c, v| rw(&mut c.sensors_mut().housing_temp.noise_std, v),
    },
    PlantParam {
        path: "bus.drop_prob",
        unit: "1",
        min: 0.0,
        max: 1.0,
        source: CHOSEN_BUS,
        doc: "probability that a frame is lost unsignalled",
        place: |c, v| rw(&mut c.bus_mut().drop_prob, v),
    },
    PlantParam {
        path: "bus.corrupt_prob",
        unit: "1",
        min: 0.0,
        max: 1.0,
        source: CHOSEN_BUS,
        doc: "probability of a detected bit error per attempt (error frame, retransmission)",
        place: |c, v| rw(&mut c.bus_mut().corrupt_prob, v),
    },
    PlantParam {
        path: "bus.undetected_corrupt_prob",
        unit: "1",
        min: 0.0,
        max: 1.0,
        source: CHOSEN_BUS,
        doc: "probability of an undetected one-bit payload corruption (a CRC escape)",
        place: |c, v| rw(&mut c.bus_mut().undetected_corrupt_prob, v),
    },
    PlantParam {
        path: "bus.duplicate_prob",
        unit: "1",
        min: 0.0,
        max: 1.0,
        source: CHOSEN_BUS,
        doc: "probability that a frame is delivered twice",
        place: |c, v| rw(&mut c.bus_mut().duplicate_prob, v),
    },
    PlantParam {
        path: "bus.reorder_prob",
        unit: "1",
        min: 0.0,
        max: 1.0,
        source: CHOSEN_BUS,
        doc: "probability that a frame is held behind the next one",
        place: |c, v| rw(&mut c.bus_mut().reorder_prob, v),
    },
    PlantParam {
        path: "power.supply_v",
        unit: "V",
        min: 1.0,
        max: 100.0,
        source: "docs/paper.md §1 (the winding's nominal voltage)",
        doc: "DC supply voltage",
        place: |c, v| rw(&mut c.power_mut().supply_v, v),
    },
];

/// The row of `path`, or an error naming it.
pub fn param(path: &str) -> Result<&'static PlantParam, SimError> {
    PLANT_PARAMS
        .iter()
        .find(|p| p.path == path)
        .ok_or_else(|| SimError::InvalidConfig(format!("unknown plant parameter `{path}`")))
}

/// The value of `path` in `cfg`.
pub fn get_param<C: PlantConfig + Clone>(cfg: &C, path: &str) -> Result<f64, SimError> {
    // The places are read-write; a clone keeps `cfg` untouched by a read.
    Ok(param(path)?.get(&mut cfg.clone()))
}

/// Sets `path` to `v` in `cfg` (unknown path or value out of range: an error naming it).
pub fn set_param<C: PlantConfig>(cfg: &mut C, path: &str, v: f64) -> Result<(), SimError> {
    param(path)?.set(cfg, v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActuatorSim, LegSim};

    #[test]
    fn paths_are_unique_and_defaults_lie_in_their_ranges() {
        for (i, p) in PLANT_PARAMS.iter().enumerate() {
            assert!(
                PLANT_PARAMS[..i].iter().all(|q| q.path != p.path),
                "{} twice",
                p.path
            );
            let d = p.default_value();
            assert!(d >= p.min && d <= p.max, "{} default {d}", p.path);
            assert!(p.source.contains("docs/"), "{} cites no doc", p.path);
        }
        assert_eq!(
            param("elastomer.k0_n_per_m").unwrap().default_value(),
            5.5e6
        );
        assert_eq!(
            param("motor.k_tau_nm_per_a").unwrap().default_value(),
            0.0448
        );
    }

    #[test]
    fn every_path_writes_its_field_and_only_it() {
        for p in PLANT_PARAMS {
            let mut cfg = ActuatorSimConfig::default();
            let v = if p.max > p.min * 2.0 && p.min > 0.0 {
                p.min * 2.0
            } else {
                0.5 * (p.min + p.max.min(1.0))
            };
            set_param(&mut cfg, p.path, v).unwrap();
            assert_eq!(get_param(&cfg, p.path).unwrap(), v, "{}", p.path);
            for q in PLANT_PARAMS.iter().filter(|q| q.path != p.path) {
                let a = get_param(&cfg, q.path).unwrap();
                assert_eq!(a, q.default_value(), "{} moved {}", p.path, q.path);
            }
            let mut leg = LegSimConfig::default();
            set_param(&mut leg, p.path, v).unwrap();
            assert_eq!(get_param(&leg, p.path).unwrap(), v, "leg {}", p.path);
        }
    }

    #[test]
    fn bad_paths_and_values_are_refused_by_name() {
        let mut cfg = ActuatorSimConfig::default();
        let e = set_param(&mut cfg, "motor.k_tau", 0.04).unwrap_err();
        assert!(e.to_string().contains("motor.k_tau"), "{e}");
        for v in [f64::NAN, -1.0, 2.0] {
            let e = set_param(&mut cfg, "motor.k_tau_nm_per_a", v).unwrap_err();
            assert!(e.to_string().contains("motor.k_tau_nm_per_a"), "{e}");
        }
        assert_eq!(get_param(&cfg, "motor.k_tau_nm_per_a").unwrap(), 0.0448);
    }

    #[test]
    fn defaults_written_back_build_the_same_run_and_the_motor_reaches_the_plant() {
        let run = |cfg: ActuatorSimConfig| {
            let mut s = ActuatorSim::new(cfg).unwrap();
            s.step_until(0.02);
            s.state()
        };
        let base = ActuatorSimConfig {
            seed: 3,
            ..ActuatorSimConfig::default()
        };
        let mut same = base.clone();
        for p in PLANT_PARAMS {
            set_param(&mut same, p.path, p.default_value()).unwrap();
        }
        assert_eq!(run(base.clone()), run(same));
        // The motor reaches the plant (it was not part of the configuration before the table).
        let mut other = base.clone();
        set_param(&mut other, "motor.k_tau_nm_per_a", 0.05).unwrap();
        let mut sim = ActuatorSim::new(other).unwrap();
        assert_eq!(sim.plant_mut().params.motor.k_tau_nm_per_a, 0.05);
        let mut leg = LegSimConfig::default();
        set_param(&mut leg, "motor.r_phase_ohm", 0.6).unwrap();
        let mut leg = LegSim::new(leg).unwrap();
        for i in 0..2 {
            assert_eq!(leg.plant_mut(i).unwrap().params.motor.r_phase_ohm, 0.6);
        }
    }
}
