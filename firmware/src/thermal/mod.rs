//! Two-node winding-temperature observer, current derating and time-to-derate.
//!
//! Nodes: winding `T_w` (capacity C_w) and housing `T_h` (C_h). The winding is heated by the
//! copper loss of the FOC currents, `P = 1.5 R_ph(T_w) (i_d² + i_q²)` (amplitude-invariant dq),
//! with `R_ph(T) = R_ph,ref (1 + α (T − T_ref))`, α = 0.0039/K for copper; the boundary is the
//! measured housing (or coolant) temperature `T_b`:
//!
//! `C_w dT_w/dt = P − (T_w − T_h)/R_wh`,
//! `C_h dT_h/dt = (T_w − T_h)/R_wh − (T_h − T_b)/R_hb`.
//!
//! Integrated by forward Euler at about 100 Hz (every `divider()` force steps, with the mean i²
//! over them): the fastest time constant, C_w R_wh ≈ 3.9 s, is hundreds of steps, and the
//! 10 ms step keeps the increments well above the f32 resolution of the temperatures (at 1 ms
//! the housing node stalled 0.06 K short of its steady state). The current limit falls linearly from `i_max` at
//! the soft limit to 0 at the hard limit, where `WindingOverTemp` trips; and, on the measured
//! housing, linearly from `i_max` at [`HOUSING_DERATE_BAND_K`] below the housing limit to 0 at
//! it, where `HousingOverTemp` trips. The lower of the two holds.
//!
//! **Motor thermistor** (`Config::thermal.motor_ntc_fitted`). When the motor has a stator
//! thermistor, a third node models it, a first-order lag on the winding,
//! `dT_s/dt = (T_w − T_s)/τ_s` with τ_s = [`nominal::STATOR_NTC_TIME_CONSTANT_S`], and the
//! innovation `e = T_ntc − T_s` corrects all three nodes (Luenberger): `T_w += dt L_w e`,
//! `T_h += dt L_h e`, `T_s += dt L_s e` ([`NTC_GAIN_WINDING_PER_S`] and the others). The
//! innovation is bounded to ±[`NTC_INNOVATION_MAX_K`]. A reading outside
//! [`NTC_RANGE_C`], non-finite, or moving more than [`NTC_MAX_STEP_K`] in one observer step is
//! implausible: the observer drops the thermistor for good (until the next power-up) and runs
//! on the model alone, as a board without one does ([`NtcStatus::Failed`]); no fault is raised,
//! because the model is the protection every board without a thermistor already relies on.

pub mod nominal;

/// Width of the housing's derating band below `housing_limit_c`, K. With the motor's small
/// winding-to-housing resistance (`nominal`, 0.45 K/W) a winding held near its soft limit keeps
/// the housing within a few tens of kelvin of it, so under a sustained overload (a failed pump,
/// a long fast motion) the housing reaches its trip before the winding reaches its derating:
/// derating on the housing too turns that trip into reduced force. The band is wide enough
/// that the heat already stored in the winding, which flows into the housing after the
/// current falls, does not carry the housing past its trip (`docs/reliability.md`, row 9 and
/// the soak).
pub const HOUSING_DERATE_BAND_K: f32 = 15.0;

/// Correction gain of the winding node, 1/s (chosen 0.3/s ≈ 1.2/τ_w with τ_w = C_w R_wh =
/// 3.96 s). With the housing held, the winding–sensor error obeys
/// `s² + (1/τ_w + 1/τ_s + L_s) s + (1/τ_s + L_s)/τ_w + L_w/τ_s = 0`; with τ_s = 2 s and
/// [`NTC_GAIN_SENSOR_PER_S`] its roots are a near-critically damped pair (ζ ≈ 1) at about
/// 0.63/s: a steady offset goes in a few seconds, and the 0.2 K reading noise moves the estimate
/// by hundredths of a kelvin.
pub const NTC_GAIN_WINDING_PER_S: f32 = 0.3;
/// Correction gain of the housing node, 1/s (chosen 0.05/s = 0.5/(C_h R_hb), the housing's
/// 10 s to the measured boundary: it removes the slow part of the error, the coolant node the
/// observer lacks, without fighting the boundary measurement).
pub const NTC_GAIN_HOUSING_PER_S: f32 = 0.05;
/// Correction gain of the sensor node, 1/s (chosen 0.5/s = 1/τ_s: the sensor's own bandwidth,
/// so that an error of the sensor node alone decays twice as fast as the lag would).
pub const NTC_GAIN_SENSOR_PER_S: f32 = 0.5;
/// Bound of the innovation, K: a plausible but wrong reading moves the winding estimate by at
/// most `dt L_w` × this per step (0.06 K at 10 ms).
pub const NTC_INNOVATION_MAX_K: f32 = 20.0;
/// Plausible thermistor readings, °C (chosen: below −40 °C or above 200 °C is an open or a
/// shorted divider, not a motor: the winding's insulation class ends at 155 °C).
pub const NTC_RANGE_C: (f32, f32) = (-40.0, 200.0);
/// Largest plausible change of the reading between two observer steps, K (chosen: 5 K in
/// 10 ms is 500 K/s; the thermistor lags the winding by τ_s = 2 s, so even a 150 K difference
/// moves it at 75 K/s, and the 0.2 K noise is far below; a wire break or a spike is not).
pub const NTC_MAX_STEP_K: f32 = 5.0;

/// What the observer does with the motor thermistor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NtcStatus {
    /// The configuration says there is none: the model alone.
    NotFitted,
    /// Fitted and plausible: it corrects the estimate.
    InUse,
    /// Fitted, but a reading was implausible: the model alone until the next power-up.
    Failed,
}

use crate::config::Config;
use crate::fastmath;

/// Thermal state published in telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ThermalEstimate {
    /// Estimated winding temperature, °C.
    pub winding_c: f32,
    /// Estimated housing-node temperature, °C.
    pub housing_c: f32,
    /// Copper loss, W.
    pub loss_w: f32,
    /// Current limit after derating, A.
    pub current_limit_a: f32,
    /// Time until the soft limit at the present current, s (0 when already derating,
    /// +∞ when the present current never reaches it).
    pub time_to_derate_s: f32,
}

/// The observer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThermalObserver {
    dt: f32,
    divider: u32,
    r_ref: f32,
    t_ref: f32,
    alpha: f32,
    inv_cw: f32,
    inv_ch: f32,
    r_wh: f32,
    inv_rwh: f32,
    inv_rhb: f32,
    soft: f32,
    hard: f32,
    inv_band: f32,
    housing_limit: f32,
    /// Last measured boundary (housing) temperature, °C (−∞ before the first sample).
    boundary_c: f32,
    i_max: f32,
    primed: bool,
    est: ThermalEstimate,
    /// Sensor node (the thermistor's lag), °C.
    sensor_c: f32,
    inv_tau_s: f32,
    ntc: NtcStatus,
    /// Last accepted reading, °C (NaN before the first).
    last_ntc_c: f32,
}

impl ThermalObserver {
    /// From the configuration, at the force-loop period.
    pub fn new(c: &Config) -> Self {
        let t = &c.thermal;
        let hz = c.rates.force_loop_hz.max(1);
        let divider = (hz / 100).max(1);
        Self {
            dt: divider as f32 / hz as f32,
            divider,
            r_ref: c.motor.phase_resistance_ohm(),
            t_ref: c.motor.resistance_ref_c,
            alpha: t.tempco_per_k,
            inv_cw: 1.0 / t.winding_capacity_j_per_k,
            inv_ch: 1.0 / t.housing_capacity_j_per_k,
            r_wh: t.winding_housing_k_per_w,
            inv_rwh: 1.0 / t.winding_housing_k_per_w,
            inv_rhb: 1.0 / t.housing_boundary_k_per_w,
            soft: t.soft_limit_c,
            hard: t.hard_limit_c,
            inv_band: 1.0 / (t.hard_limit_c - t.soft_limit_c),
            housing_limit: t.housing_limit_c,
            boundary_c: f32::NEG_INFINITY,
            i_max: c.current.i_max_a,
            primed: false,
            est: ThermalEstimate {
                current_limit_a: c.current.i_max_a,
                time_to_derate_s: f32::INFINITY,
                ..ThermalEstimate::default()
            },
            sensor_c: 0.0,
            inv_tau_s: 1.0 / nominal::STATOR_NTC_TIME_CONSTANT_S,
            ntc: if t.motor_ntc_fitted {
                NtcStatus::InUse
            } else {
                NtcStatus::NotFitted
            },
            last_ntc_c: f32::NAN,
        }
    }

    /// Follows a new configuration: every model constant and limit is re-derived from it; the
    /// estimate is state and stays (the winding does not cool down because a parameter
    /// changed), with the current limit re-evaluated at the present winding temperature.
    pub fn configure(&mut self, c: &Config) {
        let failed = self.ntc == NtcStatus::Failed;
        *self = Self {
            primed: self.primed,
            est: self.est,
            boundary_c: self.boundary_c,
            sensor_c: self.sensor_c,
            last_ntc_c: self.last_ntc_c,
            ..Self::new(c)
        };
        // A parameter write does not mend a wire.
        if failed && self.ntc == NtcStatus::InUse {
            self.ntc = NtcStatus::Failed;
        }
        self.est.current_limit_a = self.limit();
    }

    /// Takes new limits (current, soft, hard) from the configuration, keeping the temperatures.
    pub fn set_limits(&mut self, c: &Config) {
        let t = &c.thermal;
        self.soft = t.soft_limit_c;
        self.hard = t.hard_limit_c;
        self.inv_band = 1.0 / (t.hard_limit_c - t.soft_limit_c);
        self.housing_limit = t.housing_limit_c;
        self.i_max = c.current.i_max_a;
        self.est.current_limit_a = self.limit();
    }

    /// Continues from a previous estimate (after a reconfiguration or a fault clear: the
    /// winding does not cool down because the software restarted).
    pub fn restore(&mut self, temps: Option<(f32, f32)>) {
        if let Some((w, h)) = temps {
            if w.is_finite() && h.is_finite() {
                self.est.winding_c = w;
                self.est.housing_c = h;
                self.sensor_c = w;
                self.est.current_limit_a = self.limit();
                self.primed = true;
            }
        }
    }

    /// `(winding, housing)` temperatures once the observer has seen a sample.
    pub fn temperatures(&self) -> Option<(f32, f32)> {
        self.primed
            .then_some((self.est.winding_c, self.est.housing_c))
    }

    /// What the observer does with the motor thermistor.
    pub fn ntc_status(&self) -> NtcStatus {
        self.ntc
    }

    /// The sensor node's temperature, °C: what the model expects the thermistor to read.
    pub fn sensor_c(&self) -> f32 {
        self.sensor_c
    }

    /// The observer runs once every this many force steps.
    pub fn divider(&self) -> u32 {
        self.divider
    }

    /// The observer's time step, s.
    pub fn dt_s(&self) -> f32 {
        self.dt
    }

    /// The present estimate.
    pub fn estimate(&self) -> &ThermalEstimate {
        &self.est
    }

    /// Phase resistance at temperature `t_c`, Ω.
    pub fn phase_resistance_ohm(&self, t_c: f32) -> f32 {
        self.r_ref * (1.0 + self.alpha * (t_c - self.t_ref))
    }

    /// One step with the mean `i_d² + i_q²` over the step (A²) and the measured boundary
    /// temperature, without a thermistor reading. Returns true when the hard limit is reached.
    pub fn step(&mut self, i_sq_a2: f32, boundary_c: f32) -> bool {
        self.step_with_ntc(i_sq_a2, boundary_c, f32::NAN)
    }

    /// [`Self::step`] with the motor thermistor's reading, °C; the reading is ignored unless
    /// the configuration says a thermistor is fitted and it has stayed plausible.
    pub fn step_with_ntc(&mut self, i_sq_a2: f32, boundary_c: f32, ntc_c: f32) -> bool {
        let i2 = fastmath::finite_or(i_sq_a2, 0.0).max(0.0);
        let tb = fastmath::finite_or(boundary_c, self.est.housing_c);
        self.boundary_c = tb;
        if !self.primed {
            self.est.winding_c = tb;
            self.est.housing_c = tb;
            self.sensor_c = tb;
            self.primed = true;
        }
        let innovation = self.innovation(ntc_c);
        let tw = self.est.winding_c;
        let th = self.est.housing_c;
        let ts = self.sensor_c;
        let p = 1.5 * self.phase_resistance_ohm(tw).max(0.0) * i2;
        let q_wh = (tw - th) * self.inv_rwh;
        let q_hb = (th - tb) * self.inv_rhb;
        let dt = self.dt;
        self.est.winding_c = fastmath::clamp_sym(
            tw + dt * (self.inv_cw * (p - q_wh) + NTC_GAIN_WINDING_PER_S * innovation),
            1.0e4,
        );
        self.est.housing_c = fastmath::clamp_sym(
            th + dt * (self.inv_ch * (q_wh - q_hb) + NTC_GAIN_HOUSING_PER_S * innovation),
            1.0e4,
        );
        self.sensor_c = fastmath::clamp_sym(
            ts + dt * ((tw - ts) * self.inv_tau_s + NTC_GAIN_SENSOR_PER_S * innovation),
            1.0e4,
        );
        self.est.loss_w = p;
        self.est.current_limit_a = self.limit();
        // Derating on the housing is derating now, whatever the winding's time to its limit.
        self.est.time_to_derate_s = if self.housing_limit_at(tb) < self.i_max {
            0.0
        } else {
            self.time_to_derate(i2)
        };
        self.est.winding_c >= self.hard
    }

    /// The bounded innovation of a reading against the sensor node, K (0 when the thermistor
    /// is not fitted or not plausible); an implausible reading drops the thermistor.
    fn innovation(&mut self, ntc_c: f32) -> f32 {
        if self.ntc != NtcStatus::InUse {
            return 0.0;
        }
        let in_range = ntc_c >= NTC_RANGE_C.0 && ntc_c <= NTC_RANGE_C.1; // false for NaN
        let steady =
            !self.last_ntc_c.is_finite() || (ntc_c - self.last_ntc_c).abs() <= NTC_MAX_STEP_K;
        if !(in_range && steady) {
            self.ntc = NtcStatus::Failed;
            return 0.0;
        }
        self.last_ntc_c = ntc_c;
        (ntc_c - self.sensor_c).clamp(-NTC_INNOVATION_MAX_K, NTC_INNOVATION_MAX_K)
    }

    /// Current limit at winding temperature `t_c`.
    pub fn limit_at(&self, t_c: f32) -> f32 {
        let k = ((self.hard - t_c) * self.inv_band).clamp(0.0, 1.0);
        self.i_max * k
    }

    /// Current limit at measured housing temperature `t_c` ([`HOUSING_DERATE_BAND_K`]).
    pub fn housing_limit_at(&self, t_c: f32) -> f32 {
        let k = ((self.housing_limit - t_c) * (1.0 / HOUSING_DERATE_BAND_K)).clamp(0.0, 1.0);
        self.i_max * k
    }

    /// The lower of the winding's and the housing's limits at the present estimate.
    fn limit(&self) -> f32 {
        self.limit_at(self.est.winding_c)
            .min(self.housing_limit_at(self.boundary_c))
    }

    /// Time until the winding reaches the soft limit if `i²` stays constant and the housing
    /// node stays where it is: the winding node alone with the resistance linear in T,
    /// `C_w dT/dt = 1.5 i² R_ref (1 + α (T − T_ref)) − (T − T_h)/R_wh`, solved exactly.
    pub fn time_to_derate(&self, i_sq_a2: f32) -> f32 {
        let tw = self.est.winding_c;
        if tw >= self.soft {
            return 0.0;
        }
        let k = 1.5 * i_sq_a2 * self.r_ref; // W at T_ref
                                            // dT/dt = a − b T with a, b below; steady state a/b, time constant 1/b.
        let a =
            (k * (1.0 - self.alpha * self.t_ref) + self.est.housing_c * self.inv_rwh) * self.inv_cw;
        let b = (self.inv_rwh - k * self.alpha) * self.inv_cw;
        // T(t) = T_ss + (T_0 − T_ss) e^{−b t}, T_ss = a/b, for either sign of b (b < 0: the
        // loss grows faster with temperature than conduction removes it).
        if b.abs() < 1.0e-9 {
            let rate = a - b * tw;
            return if rate > 0.0 {
                (self.soft - tw) / rate
            } else {
                f32::INFINITY
            };
        }
        let t_ss = a / b;
        let ratio = (tw - t_ss) / (self.soft - t_ss);
        if !(ratio > 0.0) {
            return f32::INFINITY;
        }
        let t = fastmath::ln(ratio) / b;
        if t.is_finite() && t >= 0.0 {
            t.min(1.0e6)
        } else {
            f32::INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::default()
    }

    #[test]
    fn converges_to_the_analytic_steady_state() {
        let c = cfg();
        let mut o = ThermalObserver::new(&c);
        let i = 6.43_f32; // 860 N / 133.7 N/A (docs/paper.md §4)
        for _ in 0..200_000 {
            o.step(i * i, 40.0);
        }
        let t = &c.thermal;
        // Steady state: P (R_wh + R_hb) = T_w − T_b with P = 1.5 R(T_w) i².
        let r_ref = c.motor.phase_resistance_ohm();
        let k = 1.5 * i * i * r_ref;
        let r_tot = t.winding_housing_k_per_w + t.housing_boundary_k_per_w;
        let a = 0.0039;
        let tw = (40.0 + k * r_tot * (1.0 - a * 25.0)) / (1.0 - k * r_tot * a);
        assert!(
            (o.estimate().winding_c - tw).abs() < 0.05,
            "{} vs {tw}",
            o.estimate().winding_c
        );
        assert!(o.estimate().time_to_derate_s.is_infinite());
    }

    #[test]
    fn step_response_of_the_winding_has_the_data_sheet_time_constant() {
        // Housing node pinned by a huge boundary conductance: the winding alone responds with
        // τ = C_w R_wh (≈ 3.94 s); tempco 0 keeps it linear.
        let mut c = cfg();
        c.thermal.housing_boundary_k_per_w = 1e-4;
        c.thermal.tempco_per_k = 0.0;
        let mut o = ThermalObserver::new(&c);
        let i2 = 100.0;
        o.step(0.0, 25.0);
        let tau = c.thermal.winding_capacity_j_per_k * c.thermal.winding_housing_k_per_w;
        let steps = (tau / o.dt_s()).round() as usize;
        for _ in 0..steps {
            o.step(i2, 25.0);
        }
        let rise_ss = 1.5 * c.motor.phase_resistance_ohm() * i2 * c.thermal.winding_housing_k_per_w;
        let frac = (o.estimate().winding_c - 25.0) / rise_ss;
        assert!((frac - 0.632).abs() < 0.01, "{frac}");
    }

    #[test]
    fn derating_and_time_to_derate() {
        let c = cfg();
        let mut o = ThermalObserver::new(&c);
        assert_eq!(o.limit_at(100.0), 31.0);
        assert!((o.limit_at(145.0) - 15.5).abs() < 1e-4);
        assert_eq!(o.limit_at(150.0), 0.0);
        o.step(0.0, 25.0);
        let i2 = 30.0 * 30.0;
        let predicted = o.time_to_derate(i2);
        assert!(predicted.is_finite() && predicted > 0.1, "{predicted}");
        // Run it and compare: the housing node moves slowly, so the prediction is close.
        let mut t = 0.0;
        while o.estimate().winding_c < c.thermal.soft_limit_c && t < 100.0 {
            o.step(i2, 25.0);
            t += o.dt_s();
        }
        assert!(
            (t - predicted).abs() < 0.05 * predicted + 2.0 * o.dt_s(),
            "ran {t} predicted {predicted}"
        );
        assert_eq!(o.estimate().time_to_derate_s, 0.0);
        let mut tripped = false;
        for _ in 0..100_000 {
            tripped |= o.step(i2, 25.0);
        }
        assert!(tripped);
    }

    #[test]
    fn non_finite_inputs_do_not_poison_the_state() {
        let mut o = ThermalObserver::new(&cfg());
        o.step(1.0, 30.0);
        o.step(f32::NAN, f32::INFINITY);
        o.step(f32::INFINITY, f32::NAN);
        let e = o.estimate();
        assert!(e.winding_c.is_finite() && e.housing_c.is_finite());
    }

    #[test]
    fn the_housing_derates_below_its_limit() {
        let c = cfg();
        let mut o = ThermalObserver::new(&c);
        let lim = c.thermal.housing_limit_c;
        let i_max = c.current.i_max_a;
        o.step(0.0, lim - HOUSING_DERATE_BAND_K - 1.0);
        assert_eq!(o.estimate().current_limit_a, i_max);
        assert!(o.estimate().time_to_derate_s > 0.0);
        o.step(0.0, lim - 0.5 * HOUSING_DERATE_BAND_K);
        let half = o.estimate().current_limit_a;
        assert!((half - 0.5 * i_max).abs() < 1e-3 * i_max, "{half}");
        assert_eq!(o.estimate().time_to_derate_s, 0.0);
        o.step(0.0, lim + 1.0);
        assert_eq!(o.estimate().current_limit_a, 0.0);
        // The winding is cold: the housing alone set these limits.
        assert!(o.limit_at(o.estimate().winding_c) > 0.5 * i_max);
    }

    fn fitted() -> Config {
        let mut c = cfg();
        c.thermal.motor_ntc_fitted = true;
        c
    }

    #[test]
    fn the_thermistor_pulls_a_wrong_winding_estimate_at_the_gains_rate() {
        // The model believes 80 °C everywhere (a wrong history), the boundary agrees, no
        // current: the model alone stays at 80 °C; the thermistor reads 65 °C.
        let (t0, wrong, meas) = (80.0_f32, 80.0_f32, 65.0_f32);
        let run = |c: &Config, n: usize| {
            let mut o = ThermalObserver::new(c);
            o.restore(Some((wrong, t0)));
            let mut w = [0.0_f32; 2];
            for k in 0..n {
                o.step_with_ntc(0.0, t0, meas);
                if k == 0 {
                    w[0] = o.estimate().winding_c;
                }
            }
            w[1] = o.estimate().winding_c;
            (o, w)
        };
        let (o, [first, _]) = run(&fitted(), 1);
        // First step: the model terms are zero, so the move is dt L_w e exactly.
        let want = wrong + o.dt_s() * NTC_GAIN_WINDING_PER_S * (meas - wrong);
        assert!((first - want).abs() < 1e-4, "{first} vs {want}");
        // The boundary (80 °C) and the thermistor (65 °C) disagree: the estimate settles where
        // the gains weigh them, from the three nodes' steady state:
        // s = (w + a y)/(1 + a), a = τ_s L_s; w − h = τ_w L_w e; h − b = R_hb (τ_w L_w/R_wh
        // + C_h L_h) e; so w = (b + g y)/(1 + g), g = (τ_w L_w + R_hb (τ_w L_w/R_wh + C_h L_h))/(1 + a).
        let t = &fitted().thermal;
        let tau_w = t.winding_capacity_j_per_k * t.winding_housing_k_per_w;
        let a = nominal::STATOR_NTC_TIME_CONSTANT_S * NTC_GAIN_SENSOR_PER_S;
        let tl = tau_w * NTC_GAIN_WINDING_PER_S;
        let g = (tl
            + t.housing_boundary_k_per_w
                * (tl / t.winding_housing_k_per_w
                    + t.housing_capacity_j_per_k * NTC_GAIN_HOUSING_PER_S))
            / (1.0 + a);
        let settled = (t0 + g * meas) / (1.0 + g);
        let (o, [_, after]) = run(&fitted(), (5.0 / o.dt_s()) as usize);
        assert_eq!(o.ntc_status(), NtcStatus::InUse);
        // About 0.63/s: within 1.5 K of it after 5 s, at it after 60 s.
        assert!((after - settled).abs() < 1.5, "{after} vs {settled}");
        let (o, [_, end]) = run(&fitted(), (60.0 / o.dt_s()) as usize);
        assert!((end - settled).abs() < 0.05, "{end} vs {settled}");
        // Not fitted: the reading is ignored and the estimate stays.
        let (o, [_, alone]) = run(&cfg(), (60.0 / o.dt_s()) as usize);
        assert_eq!(o.ntc_status(), NtcStatus::NotFitted);
        assert!((alone - wrong).abs() < 1e-3, "{alone}");
    }

    #[test]
    fn an_implausible_thermistor_is_dropped_for_the_model() {
        for bad in [f32::NAN, -55.0, 230.0] {
            let mut o = ThermalObserver::new(&fitted());
            o.step_with_ntc(0.0, 25.0, 25.0);
            o.step_with_ntc(0.0, 25.0, bad);
            assert_eq!(o.ntc_status(), NtcStatus::Failed, "{bad}");
        }
        // A step faster than the sensor can move (a wire break to a plausible value).
        let mut o = ThermalObserver::new(&fitted());
        o.step_with_ntc(0.0, 25.0, 25.0);
        o.step_with_ntc(0.0, 25.0, 25.0 + 0.5 * NTC_MAX_STEP_K);
        assert_eq!(o.ntc_status(), NtcStatus::InUse);
        o.step_with_ntc(0.0, 25.0, 27.5 + 1.5 * NTC_MAX_STEP_K);
        assert_eq!(o.ntc_status(), NtcStatus::Failed);
        // From then on the model alone: a cold reading no longer pulls the estimate, and a
        // reconfiguration does not bring the thermistor back.
        let mut m = ThermalObserver::new(&cfg());
        m.restore(o.temperatures());
        for _ in 0..1000 {
            o.step_with_ntc(100.0, 25.0, 25.0);
            m.step(100.0, 25.0);
        }
        assert_eq!(o.estimate().winding_c, m.estimate().winding_c);
        o.configure(&fitted());
        assert_eq!(o.ntc_status(), NtcStatus::Failed);
    }
}
