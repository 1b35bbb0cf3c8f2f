//! Seeded sensor models: every reading is the true plant state some ticks ago, plus offset and
//! Gaussian noise, quantised to the resolution fixed for the project (the firmware `Config`
//! defaults use the same resolutions; common conventions):
//!
//! | sensor | resolution | default noise (1σ) | latency |
//! |---|---|---|---|
//! | motor quadrature + index | 2048 counts/rev, index at count 0 ([`MOTOR_INDEX_COUNT`]) | none (quantisation) | 0 |
//! | phase-current ADC | 12 bit over ±40 A (19.5 mA) | 30 mA | 0 (sampled at PWM centre) |
//! | bus voltage | 12 bit over 0-80 V (19.5 mV) | 50 mV | 0 |
//! | deflection, absolute | 1 µm/count, ±2000 valid, saturates at ±2047 | 0.3 µm | 1 tick |
//! | deflection, quadrature | 0.1 µm/count, relative to boot | none | 0 |
//! | joint absolute | 16384 counts/rev | 0.3 count | 1 tick |
//! | load cell | 0.1 N | 2 N | 2 ticks, after a first-order 500 Hz low-pass |
//! | housing temperature | 0.0625 °C | 0.1 °C | 20 ticks |
//! | motor thermistor (`motor_ntc`, off by default) | 0.0625 °C | 0.2 °C | 20 ticks |
//!
//! The noise figures are chosen (typical of the parts' data sheets, not stated by the paper).
//! A tick is one current-loop period.

use crate::rng::SimRng;
use vlca_firmware::{CurrentSample, ForceSample};

/// The motor encoder's index within each revolution, counts from the rotor's zero angle: 0,
/// so that the index is at the count where the revolution starts (chosen; a real encoder's
/// index is wherever its disc puts it, and the firmware only compares indexes with each other).
pub const MOTOR_INDEX_COUNT: i64 = 0;

/// Length of the history ring buffer in ticks (bounds every latency).
pub const HISTORY: usize = 64;

/// Noise, offset and latency of one analogue channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Channel {
    /// Gaussian noise standard deviation, in the channel's unit.
    pub noise_std: f64,
    /// Constant offset, in the channel's unit.
    pub offset: f64,
    /// Quantisation step, in the channel's unit (0 = none).
    pub lsb: f64,
    /// Latency in current-loop ticks (< [`HISTORY`]).
    pub latency_ticks: usize,
}

impl Channel {
    const fn new(noise_std: f64, lsb: f64, latency_ticks: usize) -> Self {
        Self {
            noise_std,
            offset: 0.0,
            lsb,
            latency_ticks,
        }
    }

    /// A perfect channel (no noise, offset, quantisation or latency).
    pub const fn ideal() -> Self {
        Self::new(0.0, 0.0, 0)
    }
}

/// All sensor parameters of one actuator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorParams {
    /// Motor encoder counts per mechanical revolution (2048).
    pub motor_counts_per_rev: u32,
    /// The motor encoder counts down when the rotor turns forward (its A and B channels
    /// swapped in the wiring; docs/sim.md "Bring-up").
    pub motor_reversed: bool,
    /// Motor encoder latency, ticks.
    pub motor_latency_ticks: usize,
    /// Phase currents, A.
    pub phase_current: Channel,
    /// Per-phase current-sense offsets, A, on top of `phase_current.offset` (the spread's draw,
    /// `crate::spread`; the firmware's zero-current calibration must remove them).
    pub phase_current_offset_a: [f64; 3],
    /// Per-phase current-sense gains (1 = exact; the spread's draw).
    pub phase_current_gain: [f64; 3],
    /// Bus voltage, V.
    pub bus_voltage: Channel,
    /// Absolute deflection sensor, m (resolution in `lsb`).
    pub deflection_abs: Channel,
    /// Absolute deflection saturation, counts.
    pub deflection_abs_saturation: i32,
    /// Quadrature deflection sensor resolution, m per count.
    pub deflection_quad_m_per_count: f64,
    /// Scale of both deflection sensors: they read `gain` times the true deflection (1 = exact;
    /// the spread's draw, `crate::spread`, against the firmware's nominal m per count).
    pub deflection_gain: f64,
    /// Joint encoder counts per revolution (16384).
    pub joint_counts_per_rev: u32,
    /// Joint encoder noise/latency, counts.
    pub joint: Channel,
    /// Load cell, N.
    pub load_cell: Channel,
    /// Bandwidth of the load cell and its amplifier, Hz: a first-order low-pass on the force
    /// before the channel's noise, latency and quantisation (chosen: 500 Hz, a strain-gauge
    /// amplifier's anti-alias filter for 1 kHz sampling, as the paper's impact test sampled it;
    /// 0 = none).
    pub load_cell_bandwidth_hz: f64,
    /// Housing temperature, °C.
    pub housing_temp: Channel,
    /// The motor's stator thermistor, °C (`thermal::ThermalState::stator_ntc_c` through this
    /// channel); `None`, the default, for a motor without one: the sample then carries NaN and
    /// no noise is drawn, so every existing run keeps its noise streams.
    pub motor_ntc: Option<Channel>,
    /// Motor Hall sensors.
    pub hall: HallParams,
    /// A bare motor on the bench (docs/firmware.md "Bench configuration"): the joint encoder,
    /// the deflection sensors and the load cell are not connected. The joint encoder reads 0,
    /// the absolute deflection input floats to its saturation code (outside the firmware's
    /// ±2000-count range), the quadrature counter stands still and the load cell reads 0.
    /// False by default: every sensor wired.
    pub unwired_bench: bool,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            motor_counts_per_rev: 2048,
            motor_reversed: false,
            motor_latency_ticks: 0,
            phase_current: Channel::new(0.03, 80.0 / 4096.0, 0),
            phase_current_offset_a: [0.0; 3],
            phase_current_gain: [1.0; 3],
            bus_voltage: Channel::new(0.05, 80.0 / 4096.0, 0),
            deflection_abs: Channel::new(0.3e-6, 1.0e-6, 1),
            deflection_abs_saturation: 2047,
            deflection_quad_m_per_count: 0.1e-6,
            deflection_gain: 1.0,
            joint_counts_per_rev: 16_384,
            joint: Channel::new(0.3, 1.0, 1),
            load_cell: Channel::new(2.0, 0.1, 2),
            load_cell_bandwidth_hz: 500.0,
            housing_temp: Channel::new(0.1, 0.0625, 20),
            motor_ntc: None,
            hall: HallParams::default(),
            unwired_bench: false,
        }
    }
}

/// A stator thermistor's channel (chosen: 0.2 °C noise, twice the housing sensor's, for a
/// thermistor on a longer cable through the motor's connector; the housing sensor's 0.0625 °C
/// resolution and 20-tick latency).
pub const STATOR_NTC_CHANNEL: Channel = Channel::new(0.2, 0.0625, 20);

impl SensorParams {
    /// These sensors with the motor's stator thermistor fitted ([`STATOR_NTC_CHANNEL`]).
    pub fn with_motor_ntc(self) -> Self {
        Self {
            motor_ntc: Some(STATOR_NTC_CHANNEL),
            ..self
        }
    }

    /// Noise-free sensors with the same resolutions, no latency and no load-cell dynamics
    /// (analytic tests).
    pub fn noiseless() -> Self {
        let mut p = Self::default();
        for c in [
            &mut p.phase_current,
            &mut p.bus_voltage,
            &mut p.deflection_abs,
            &mut p.joint,
            &mut p.load_cell,
            &mut p.housing_temp,
        ] {
            c.noise_std = 0.0;
            c.latency_ticks = 0;
        }
        if let Some(c) = p.motor_ntc.as_mut() {
            c.noise_std = 0.0;
            c.latency_ticks = 0;
        }
        p.load_cell_bandwidth_hz = 0.0;
        p.hall.jitter_rad = 0.0;
        p
    }
}

/// The true plant quantities the sensors observe at one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Snapshot {
    /// Motor mechanical angle, rad.
    pub motor_pos_rad: f64,
    /// Phase currents, A.
    pub i_abc_a: [f64; 3],
    /// Bus voltage, V.
    pub bus_v: f64,
    /// Elastomer deflection, m (positive = compressed).
    pub deflection_m: f64,
    /// Joint angle, rad.
    pub joint_pos_rad: f64,
    /// Force through the load cell, N.
    pub load_cell_n: f64,
    /// Housing temperature, °C.
    pub housing_c: f64,
    /// Electrical angle of the rotor's magnets, rad (what the Hall sensors see).
    pub electrical_rad: f64,
    /// The stator thermistor's temperature, °C.
    pub stator_ntc_c: f64,
}

/// The motor's Hall sensors: three switches 120 electrical degrees apart, each high over half
/// an electrical turn (the EC-max 40 has them, data sheet part 283870; docs/sim.md "Bring-up").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HallParams {
    /// Whether the motor's Halls are read at all.
    pub present: bool,
    /// Each sensor's placement error, rad (drawn by the spread).
    pub placement_rad: [f64; 3],
    /// Hysteresis of each switch, rad (1 electrical degree, chosen).
    pub hysteresis_rad: f64,
    /// Edge jitter: Gaussian noise on the angle each switch sees, rad (0.3 electrical degree,
    /// chosen: smaller than the hysteresis, so an edge does not chatter).
    pub jitter_rad: f64,
}

impl Default for HallParams {
    fn default() -> Self {
        Self {
            present: true,
            placement_rad: [0.0; 3],
            hysteresis_rad: 1.0_f64.to_radians(),
            jitter_rad: 0.3_f64.to_radians(),
        }
    }
}

/// The RNG stream of the Hall jitter (its own, so the other sensors' noise is unchanged).
const HALL_STREAM: u64 = 0x4841_4C4C;

/// The sensor suite of one actuator.
#[derive(Clone, Debug)]
pub struct Sensors {
    /// Parameters.
    pub params: SensorParams,
    rng: SimRng,
    history: [Snapshot; HISTORY],
    head: usize,
    filled: usize,
    quad_origin_m: Option<f64>,
    last_rev: Option<i64>,
    /// A fault injected on the absolute deflection sensor: added counts (glitch / drift).
    pub deflection_abs_fault_counts: i32,
    /// Motor encoder lost: counts freeze at their last value.
    pub motor_encoder_lost: bool,
    /// Counts the motor encoder's counter gained (negative: lost) against the rotor, e.g. from
    /// missed edges (fault injection; 0 by default): added to every count it reports, the
    /// index's too, while the index itself stays where the rotor puts it.
    pub motor_count_slip: i32,
    /// Load-cell fault: reading = gain × true + offset (defaults 1 and 0).
    pub load_cell_fault_gain: f64,
    /// Load-cell fault offset, N.
    pub load_cell_fault_n: f64,
    /// Added to the phase-current readings, A (a failing shunt amplifier, or a fake short).
    pub phase_current_fault_a: [f64; 3],
    frozen_motor_counts: i32,
    /// A Hall sensor stuck at a level (fault injection; index 0, 1, 2 = A, B, C).
    pub hall_stuck: [Option<bool>; 3],
    hall_state: [bool; 3],
    hall_rng: SimRng,
    /// The load cell's own dynamics: its filtered force, N (`None` before the first tick).
    load_cell_state: Option<f64>,
    /// Current-loop tick, s (the load cell's low-pass is integrated per tick).
    tick_s: f64,
    /// The low-pass's per-tick factor with the bandwidth and tick it was computed for, so that
    /// the exponential is evaluated once, not every tick.
    load_cell_alpha: (f64, f64, f64),
}

/// Nearest integer, half away from zero, without a libm call (inputs are far inside i64).
fn round_i64(x: f64) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        (x - 0.5) as i64
    }
}

/// Largest integer not above `x`, without a libm call.
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

fn channel(rng: &mut SimRng, c: &Channel, x: f64) -> f64 {
    let mut y = x + c.offset;
    if c.noise_std > 0.0 {
        y += c.noise_std * rng.gaussian();
    }
    if c.lsb > 0.0 {
        y = round_i64(y / c.lsb) as f64 * c.lsb;
    }
    y
}

impl Sensors {
    /// A sensor suite drawing its noise from `(seed, stream)`.
    pub fn new(params: SensorParams, seed: u64, stream: u64) -> Self {
        Self {
            params,
            rng: SimRng::new(seed, stream),
            history: [Snapshot::default(); HISTORY],
            head: 0,
            filled: 0,
            quad_origin_m: None,
            last_rev: None,
            deflection_abs_fault_counts: 0,
            motor_encoder_lost: false,
            motor_count_slip: 0,
            load_cell_fault_gain: 1.0,
            load_cell_fault_n: 0.0,
            phase_current_fault_a: [0.0; 3],
            frozen_motor_counts: 0,
            hall_stuck: [None; 3],
            hall_state: [false; 3],
            hall_rng: SimRng::new(seed, HALL_STREAM ^ stream),
            load_cell_state: None,
            tick_s: 50e-6,
            load_cell_alpha: (f64::NAN, f64::NAN, 1.0),
        }
    }

    /// Sets the current-loop tick the sensors are recorded at, s (20 kHz by default; the
    /// simulation sets its own rate).
    pub fn set_tick_s(&mut self, tick_s: f64) {
        if tick_s > 0.0 && tick_s.is_finite() {
            self.tick_s = tick_s;
        }
    }

    /// Records the plant state of the current tick.
    pub fn record(&mut self, mut s: Snapshot) {
        let bw = self.params.load_cell_bandwidth_hz;
        if bw > 0.0 && bw.is_finite() {
            let (a_bw, a_tick, mut alpha) = self.load_cell_alpha;
            if a_bw != bw || a_tick != self.tick_s {
                alpha = 1.0 - (-std::f64::consts::TAU * bw * self.tick_s).exp();
                self.load_cell_alpha = (bw, self.tick_s, alpha);
            }
            let y = match self.load_cell_state {
                Some(y) => y + alpha * (s.load_cell_n - y),
                None => s.load_cell_n,
            };
            self.load_cell_state = Some(y);
            s.load_cell_n = y;
        }
        self.head = (self.head + 1) % HISTORY;
        self.history[self.head] = s;
        self.filled = (self.filled + 1).min(HISTORY);
        if self.quad_origin_m.is_none() {
            self.quad_origin_m = Some(s.deflection_m);
        }
    }

    fn delayed(&self, latency: usize) -> Snapshot {
        let lag = latency.min(self.filled.saturating_sub(1)).min(HISTORY - 1);
        self.history[(self.head + HISTORY - lag) % HISTORY]
    }

    fn motor_counts(&mut self, pos_rad: f64) -> i32 {
        if self.motor_encoder_lost {
            return self.frozen_motor_counts;
        }
        let cpr = f64::from(self.params.motor_counts_per_rev);
        let c = floor_i64(pos_rad * cpr / std::f64::consts::TAU);
        let c = if self.params.motor_reversed { -c } else { c };
        // Accumulated counts wrap like a 32-bit timer.
        self.frozen_motor_counts = (c as i32).wrapping_add(self.motor_count_slip);
        self.frozen_motor_counts
    }

    /// The current-loop sample (phase currents, bus voltage, motor encoder).
    pub fn current_sample(&mut self) -> CurrentSample {
        let p = self.params;
        let s_i = self.delayed(p.phase_current.latency_ticks);
        let s_v = self.delayed(p.bus_voltage.latency_ticks);
        let s_m = self.delayed(p.motor_latency_ticks);
        let f = self.phase_current_fault_a;
        let sense =
            |k: usize| p.phase_current_gain[k] * s_i.i_abc_a[k] + p.phase_current_offset_a[k];
        CurrentSample {
            i_a_a: channel(&mut self.rng, &p.phase_current, sense(0) + f[0]) as f32,
            i_b_a: channel(&mut self.rng, &p.phase_current, sense(1) + f[1]) as f32,
            i_c_a: channel(&mut self.rng, &p.phase_current, sense(2) + f[2]) as f32,
            bus_v: channel(&mut self.rng, &p.bus_voltage, s_v.bus_v) as f32,
            motor_counts: self.motor_counts(s_m.motor_pos_rad),
            hall: self.hall(s_m.electrical_rad),
        }
    }

    /// The Hall state at electrical angle `theta_e` (bit k = sensor k), with placement,
    /// hysteresis, jitter and stuck sensors; 0 without Halls.
    fn hall(&mut self, theta_e: f64) -> u8 {
        let h = self.params.hall;
        if !h.present {
            return 0;
        }
        let tau = std::f64::consts::TAU;
        let mut bits = 0u8;
        for k in 0..3 {
            let seen = theta_e - tau * k as f64 / 3.0 - h.placement_rad[k]
                + h.jitter_rad * self.hall_rng.gaussian();
            // Signed distance from the nearest switching angle (0 or π), positive while high.
            let sn = seen.sin();
            let level = if sn > (0.5 * h.hysteresis_rad).sin() {
                true
            } else if sn < -(0.5 * h.hysteresis_rad).sin() {
                false
            } else {
                self.hall_state[k]
            };
            self.hall_state[k] = level;
            if self.hall_stuck[k].unwrap_or(level) {
                bits |= 1 << k;
            }
        }
        bits
    }

    /// The force-loop sample (encoders, deflection sensors, load cell, temperature, bus).
    pub fn force_sample(&mut self) -> ForceSample {
        let p = self.params;
        let s_m = self.delayed(p.motor_latency_ticks);
        let motor_counts = self.motor_counts(s_m.motor_pos_rad);
        let rev = floor_i64(s_m.motor_pos_rad / std::f64::consts::TAU);
        // The index is one count wide at [`MOTOR_INDEX_COUNT`] of each revolution: crossing the
        // revolution's boundary either way, the counter reads that count at the index's rising
        // edge (entered from below turning forward, from above turning back), so the capture
        // is the boundary's count in both directions, plus any injected slip.
        let motor_index_counts = match self.last_rev {
            Some(r) if r != rev && !self.motor_encoder_lost => {
                let at = r.max(rev) * i64::from(p.motor_counts_per_rev) + MOTOR_INDEX_COUNT;
                let at = if p.motor_reversed { -at } else { at };
                Some((at as i32).wrapping_add(self.motor_count_slip))
            }
            _ => None,
        };
        self.last_rev = Some(rev);

        let s_d = self.delayed(p.deflection_abs.latency_ticks);
        let abs_m = channel(
            &mut self.rng,
            &p.deflection_abs,
            p.deflection_gain * s_d.deflection_m,
        );
        let lsb = p.deflection_abs.lsb.max(1e-12);
        let sat = p.deflection_abs_saturation;
        let abs_counts = round_i64(abs_m / lsb).clamp(-i64::from(sat), i64::from(sat)) as i32
            + self.deflection_abs_fault_counts;

        let now = self.delayed(0);
        let origin = self.quad_origin_m.unwrap_or(0.0);
        let quad_counts = floor_i64(
            p.deflection_gain * (now.deflection_m - origin) / p.deflection_quad_m_per_count,
        ) as i32;

        let s_j = self.delayed(p.joint.latency_ticks);
        let jcpr = f64::from(p.joint_counts_per_rev);
        let joint_counts = channel(
            &mut self.rng,
            &p.joint,
            s_j.joint_pos_rad * jcpr / std::f64::consts::TAU,
        )
        .round() as i32;

        let s_l = self.delayed(p.load_cell.latency_ticks);
        let s_t = self.delayed(p.housing_temp.latency_ticks);
        let s_v = self.delayed(p.bus_voltage.latency_ticks);
        let mut sample = ForceSample {
            motor_counts,
            motor_index_counts,
            deflection_abs_counts: abs_counts,
            deflection_quad_counts: quad_counts,
            joint_abs_counts: joint_counts,
            load_cell_n: channel(
                &mut self.rng,
                &p.load_cell,
                self.load_cell_fault_gain * s_l.load_cell_n + self.load_cell_fault_n,
            ) as f32,
            housing_temp_c: channel(&mut self.rng, &p.housing_temp, s_t.housing_c) as f32,
            bus_v: channel(&mut self.rng, &p.bus_voltage, s_v.bus_v) as f32,
            motor_ntc_c: f32::NAN,
        };
        // Last, so that the draws above are those of a motor without a thermistor.
        if let Some(c) = p.motor_ntc {
            let s_n = self.delayed(c.latency_ticks);
            sample.motor_ntc_c = channel(&mut self.rng, &c, s_n.stator_ntc_c) as f32;
        }
        if p.unwired_bench {
            // After the draws above, so that the noise streams stay those of a wired suite.
            sample.joint_abs_counts = 0;
            sample.deflection_abs_counts = sat;
            sample.deflection_quad_counts = 0;
            sample.load_cell_n = 0.0;
        }
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolutions_follow_the_conventions() {
        let mut s = Sensors::new(SensorParams::noiseless(), 1, 0);
        s.record(Snapshot {
            motor_pos_rad: std::f64::consts::PI,
            deflection_m: 1.2345e-4,
            joint_pos_rad: -std::f64::consts::FRAC_PI_2,
            ..Snapshot::default()
        });
        let f = s.force_sample();
        assert_eq!(f.motor_counts, 1024);
        assert_eq!(f.deflection_abs_counts, 123);
        assert_eq!(f.deflection_quad_counts, 0);
        assert_eq!(f.joint_abs_counts, -4096);
        s.record(Snapshot {
            deflection_m: 1.2345e-4 + 1.05e-6,
            ..Snapshot::default()
        });
        assert_eq!(s.force_sample().deflection_quad_counts, 10);
    }

    #[test]
    fn latency_delays_the_reading() {
        let mut p = SensorParams::noiseless();
        p.load_cell.latency_ticks = 2;
        let mut s = Sensors::new(p, 1, 0);
        for k in 0..5 {
            s.record(Snapshot {
                load_cell_n: f64::from(k),
                ..Snapshot::default()
            });
        }
        assert!((s.force_sample().load_cell_n - 2.0).abs() < 1e-6);
    }

    #[test]
    fn index_pulse_on_each_revolution_and_saturation() {
        let mut s = Sensors::new(SensorParams::noiseless(), 1, 0);
        let mut pulses = 0;
        for k in 0..100 {
            s.record(Snapshot {
                motor_pos_rad: 0.2 * f64::from(k),
                deflection_m: 5e-3,
                ..Snapshot::default()
            });
            let f = s.force_sample();
            if let Some(c) = f.motor_index_counts {
                pulses += 1;
                assert_eq!(c, 2048 * pulses);
            }
            assert_eq!(f.deflection_abs_counts, 2047);
        }
        // 0 .. 19.8 rad crosses 3 revolution boundaries.
        assert_eq!(pulses, 3);
    }

    #[test]
    fn the_index_count_is_the_same_both_ways_and_carries_a_slip() {
        let mut s = Sensors::new(SensorParams::noiseless(), 1, 0);
        let mut seen = Vec::new();
        // Forward over the boundary at 2 pi, back over it, forward again with 3 counts lost.
        for (k, pos) in [6.0, 6.4, 6.0, 6.4].into_iter().enumerate() {
            if k == 3 {
                s.motor_count_slip = -3;
            }
            s.record(Snapshot {
                motor_pos_rad: pos,
                ..Snapshot::default()
            });
            let f = s.force_sample();
            seen.push(f.motor_index_counts);
        }
        assert_eq!(seen, [None, Some(2048), Some(2048), Some(2045)]);
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let mut s = Sensors::new(SensorParams::default(), 5, 0);
        let n = 5000;
        let mut sum2 = 0.0;
        for _ in 0..n {
            s.record(Snapshot {
                load_cell_n: 100.0,
                ..Snapshot::default()
            });
            let e = f64::from(s.force_sample().load_cell_n) - 100.0;
            sum2 += e * e;
        }
        let sd = (sum2 / n as f64).sqrt();
        assert!((sd - 2.0).abs() < 0.15, "{sd}");
    }

    #[test]
    fn the_load_cell_follows_a_step_with_its_own_time_constant() {
        let mut s = Sensors::new(
            SensorParams {
                load_cell: Channel::ideal(),
                ..SensorParams::default()
            },
            1,
            0,
        );
        s.set_tick_s(50e-6);
        s.record(Snapshot::default());
        // A 1000 N step: after one time constant (1 / (2π 500 Hz) = 318 µs, about 6.4 ticks)
        // the reading is at 1 − 1/e of it.
        let mut readings = Vec::new();
        for _ in 0..40 {
            s.record(Snapshot {
                load_cell_n: 1000.0,
                ..Snapshot::default()
            });
            readings.push(f64::from(s.force_sample().load_cell_n));
        }
        let tau_ticks = 1.0 / (std::f64::consts::TAU * 500.0 * 50e-6);
        let k = tau_ticks.round() as usize;
        let expected = 1000.0 * (1.0 - (-(k as f64) / tau_ticks).exp());
        assert!(
            (readings[k - 1] - expected).abs() < 15.0,
            "{} vs {expected}",
            readings[k - 1]
        );
        assert!(readings[0] < 200.0 && readings[39] > 995.0, "{readings:?}");
    }
}
