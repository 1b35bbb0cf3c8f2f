//! Three-phase bridge (average model) and the DC bus it draws from.
//!
//! Phase voltages to the star point, per PWM period average:
//!
//! ```text
//! v_x = V_bus (d_x - (d_a + d_b + d_c)/3) - sign(i_x) V_bus t_dead f_pwm    (x = a, b, c)
//! i_bus = Σ d_x i_x
//! ```
//!
//! In the active short (`PhaseDuties::active_short`: every low side on) the phase voltages are
//! zero and the bus current is zero; the plant ([`crate::actuator`]) applies it directly.
//!
//! With the bridge disabled the plant ([`crate::actuator`]) uses a rectifier model instead:
//! no current below the bus, and a q-axis clamp at `V_bus/√3` (six-pulse diode rectification,
//! averaged) when the back-EMF exceeds it. [`Inverter::output`] with `enabled = false` gives
//! the per-phase diode clamp for a decaying current, kept for tests.
//!
//! The bus is a source `V_s` behind a resistance `R_s` and a series diode (a bench supply does
//! not sink current), a capacitance `C` and an optional brake chopper:
//!
//! ```text
//! C dV/dt = max(0, (V_s - V)/R_s) - i_bus - i_brake,   i_brake = V/R_brake when V > V_on
//! ```
//!
//! integrated implicitly, so regeneration raises the bus and a stiff supply stays stable.

/// Bridge parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverterParams {
    /// PWM frequency, Hz (equal to the current-loop rate: one update per period).
    pub pwm_hz: f64,
    /// Dead time, s (0 turns the effect off; 200 ns is typical of the B-G431B-ESC1 gate driver
    /// setting, chosen).
    pub dead_time_s: f64,
}

impl Default for InverterParams {
    fn default() -> Self {
        Self {
            pwm_hz: 20_000.0,
            dead_time_s: 0.0,
        }
    }
}

/// DC bus parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusParams {
    /// Open-circuit supply voltage, V (48 V, the motor winding's nominal voltage, `docs/paper.md` §1).
    pub supply_v: f64,
    /// Supply source resistance, Ω (50 mΩ: bench supply plus 1 m of 2.5 mm² leads, chosen).
    pub source_resistance_ohm: f64,
    /// Bus capacitance, F (1 mF: electrolytic bank on the drive board, chosen).
    pub capacitance_f: f64,
    /// Brake chopper: switch-on voltage, V (`None` = no brake). Default 52 V: above the 48 V
    /// supply and below the firmware's 58 V over-voltage trip, because a bench supply cannot
    /// sink the regenerated power and 1 mF rises from 48 V to 58 V on 0.53 J (chosen).
    pub brake_on_v: Option<f64>,
    /// Brake resistor, Ω (2 Ω: 26 A at 52 V, more than the actuator's 1098 W short-term power,
    /// `docs/paper.md` §4).
    pub brake_resistance_ohm: f64,
}

impl Default for BusParams {
    fn default() -> Self {
        Self {
            supply_v: 48.0,
            source_resistance_ohm: 0.05,
            capacitance_f: 1.0e-3,
            brake_on_v: Some(52.0),
            brake_resistance_ohm: 2.0,
        }
    }
}

/// The DC bus: capacitor voltage and the supply behind it.
#[derive(Clone, Copy, Debug)]
pub struct DcBus {
    /// Parameters.
    pub params: BusParams,
    /// Capacitor voltage, V.
    pub bus_v: f64,
    /// Current drawn from the supply in the last step, A.
    pub supply_a: f64,
    /// Current dumped into the brake in the last step, A.
    pub brake_a: f64,
}

impl DcBus {
    /// A bus charged to the supply voltage.
    pub fn new(params: BusParams) -> Self {
        Self {
            bus_v: params.supply_v,
            params,
            supply_a: 0.0,
            brake_a: 0.0,
        }
    }

    /// Advances the bus by `dt_s` with `load_a` drawn by the inverters (negative = regenerating).
    pub fn step(&mut self, dt_s: f64, load_a: f64) {
        let p = &self.params;
        let a = dt_s / p.capacitance_f;
        let g_s = 1.0 / p.source_resistance_ohm;
        let g_b = match p.brake_on_v {
            Some(on) if self.bus_v > on => 1.0 / p.brake_resistance_ohm,
            _ => 0.0,
        };
        let mut v = (self.bus_v + a * (g_s * p.supply_v - load_a)) / (1.0 + a * (g_s + g_b));
        let mut src = g_s * (p.supply_v - v);
        if v > p.supply_v {
            v = (self.bus_v - a * load_a) / (1.0 + a * g_b);
            src = 0.0;
        }
        self.bus_v = v.max(0.0);
        self.supply_a = src;
        self.brake_a = g_b * self.bus_v;
    }
}

/// Averages the bridge output over one PWM period.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inverter {
    /// Parameters.
    pub params: InverterParams,
}

/// Output of the bridge for one period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BridgeOutput {
    /// Phase-to-star voltages, V.
    pub v_abc: [f64; 3],
    /// True when the bridge is open and every phase current is zero (no conduction).
    pub open: bool,
}

impl Inverter {
    /// A bridge with the given parameters.
    pub fn new(params: InverterParams) -> Self {
        Self { params }
    }

    /// Phase voltages for duties `d` (each clamped to [0, 1]) or, when `enabled` is false, the
    /// diode clamp, given the phase currents `i_abc` and the bus voltage.
    pub fn output(&self, d: [f64; 3], enabled: bool, i_abc: [f64; 3], bus_v: f64) -> BridgeOutput {
        let mut s = [0.0; 3];
        if enabled {
            let dt_err = self.params.dead_time_s * self.params.pwm_hz;
            for k in 0..3 {
                let dk = if d[k].is_finite() {
                    d[k].clamp(0.0, 1.0)
                } else {
                    0.0
                };
                s[k] = dk - dt_err * sign(i_abc[k]);
            }
        } else {
            if i_abc.iter().all(|i| i.abs() < 1e-4) {
                return BridgeOutput {
                    v_abc: [0.0; 3],
                    open: true,
                };
            }
            for k in 0..3 {
                s[k] = if i_abc[k] > 0.0 { 0.0 } else { 1.0 };
            }
        }
        let mean = (s[0] + s[1] + s[2]) / 3.0;
        BridgeOutput {
            v_abc: [
                bus_v * (s[0] - mean),
                bus_v * (s[1] - mean),
                bus_v * (s[2] - mean),
            ],
            open: false,
        }
    }

    /// Current drawn from the bus: `Σ d_x i_x` (power balance of the average model).
    pub fn bus_current_a(v_abc: [f64; 3], i_abc: [f64; 3], bus_v: f64) -> f64 {
        if bus_v <= 1e-9 {
            return 0.0;
        }
        (v_abc[0] * i_abc[0] + v_abc[1] * i_abc[1] + v_abc[2] * i_abc[2]) / bus_v
    }
}

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_sags_under_load_and_rises_under_regeneration() {
        let mut bus = DcBus::new(BusParams {
            brake_on_v: None,
            ..BusParams::default()
        });
        for _ in 0..2000 {
            bus.step(5e-5, 20.0);
        }
        // Steady state: V = V_s - R_s I.
        assert!(
            (bus.bus_v - (48.0 - 0.05 * 20.0)).abs() < 1e-3,
            "{}",
            bus.bus_v
        );
        let v0 = bus.bus_v;
        for _ in 0..20 {
            bus.step(5e-5, -10.0);
        }
        // Diode blocks the supply: the capacitor charges at I/C.
        assert!(bus.bus_v > 48.0, "{} from {v0}", bus.bus_v);
    }

    #[test]
    fn brake_clamps_regeneration() {
        let p = BusParams {
            brake_on_v: Some(52.0),
            brake_resistance_ohm: 5.0,
            ..BusParams::default()
        };
        let mut bus = DcBus::new(p);
        for _ in 0..20_000 {
            bus.step(5e-5, -10.0);
        }
        // 10 A into 5 Ω holds the bus at 50..53 V.
        assert!(bus.bus_v < 53.0 && bus.bus_v > 49.0, "{}", bus.bus_v);
    }

    #[test]
    fn centred_duties_give_zero_voltage() {
        let inv = Inverter::default();
        let o = inv.output([0.5; 3], true, [0.0; 3], 48.0);
        assert!(o.v_abc.iter().all(|v| v.abs() < 1e-12));
        let o = inv.output([1.0, 0.0, 0.0], true, [0.0; 3], 48.0);
        assert!((o.v_abc[0] - 32.0).abs() < 1e-12);
    }
}
