//! Motor and encoder commissioning: what a board measures before its first current step.
//!
//! An incremental encoder starts counting from zero wherever the rotor is at power-up, and a
//! motor's resistance and inductance differ from the data sheet's. [`Commissioner`] measures
//! them with the bridge driving bounded test currents in a frame of its own (the field angle it
//! commands, not the encoder's), one [`Commissioner::step`] per current period. The sequence
//! (docs/firmware.md "Commissioning"):
//!
//! 1. **Align**: the test current at field angle 0, ramped, then held; the rotor follows.
//! 2. **Resistance** on three axes 120° apart (each phase's own), at half and at the full test
//!    current: `R = ΔV / ΔI`. The difference cancels what does not scale with the current (the
//!    bridge's dead-time voltage, offsets). A current that the voltage limit cannot establish
//!    is an open phase; axes that disagree are a bad winding or connection.
//! 3. **Inductance** on axis 0: a square wave of ±`V_L` per period on top of the holding
//!    voltage. The current's peak-to-peak ripple of a first-order RL circuit under that wave is
//!    `2 (V_L/R) tanh(T/2τ)`, solved for `τ = L/R` exactly (no small-`T/τ` approximation:
//!    here `T/τ` is 0.25). The alternating sum of the current differences measures the ripple
//!    whatever the sensing and PWM delays.
//! 4. **Rotation**: the counts over one full electrical turn between two static holds give the
//!    encoder's direction and its counts per turn (checked against the configuration). Then one
//!    sweep forward and one back at constant speed, each over a whole electrical turn: the mean
//!    of `θ_field − θ_encoder` over both is the electrical offset. Friction, damping and the
//!    sensing delay lag the rotor by the same angle in both directions, with opposite signs, so
//!    they cancel; cogging cancels over the whole turn.
//!
//! The current-loop gains follow from the measured R and L by the same pole-zero cancellation
//! as the defaults (`K_p = L ω_c`, `K_i = R ω_c`). Every measurement is checked against the
//! configured plausible bounds, and a failure is a stable fault code.
//!
//! No division in the per-period step but one reciprocal at the end; no loop; the step is
//! bounded by the configured timeout.

pub mod hall;

use crate::config::Config;
use crate::fastmath;
use crate::foc::pi::{PiGains, PiState};
use crate::foc::svm;
use crate::foc::transforms::{self, Vec2};
use vlca_protocol::{CommissionStep, FaultCode};

/// Alignment: ramp time of the test current, s.
const ALIGN_RAMP_S: f32 = 0.1;
/// Alignment: hold after the ramp, s (the rotor's alignment oscillation, about 13 Hz with a
/// damping ratio of 1 with the run's damping, has decayed: docs/firmware.md "Commissioning").
const ALIGN_HOLD_S: f32 = 0.3;
/// A resistance level: settling before averaging, s (the current loop settles in 1 ms; the
/// rest lets the rotor come to rest after a level change).
const LEVEL_SETTLE_S: f32 = 0.05;
/// A resistance level: averaging, s.
const LEVEL_AVERAGE_S: f32 = 0.02;
/// Inductance: periods of square wave before averaging (the ripple's start transient decays
/// with τ = 0.2 ms), s.
const INDUCTANCE_WARM_S: f32 = 0.005;
/// Inductance: averaging, s.
const INDUCTANCE_AVERAGE_S: f32 = 0.02;
/// Hold after a move between axes, s.
const MOVE_SETTLE_S: f32 = 0.15;
/// Sweeps: the part of each sweep skipped before sampling, electrical turns (the start
/// transient; the sampled part is exactly one turn).
const SWEEP_SKIP_TURNS: f32 = 0.25;
/// Ramp-down of the test current at the end, s.
const RAMP_DOWN_S: f32 = 0.05;
/// One offset sample every this many periods of a sweep.
const SAMPLE_EVERY: u32 = 8;
/// Damping ratio the back-EMF damping gives the rotor in the field's alignment torque.
const DAMPING_RATIO: f32 = 1.0;
/// Cutoff of the back-EMF speed estimate, Hz (far above the 13 Hz alignment mode).
const SPEED_CUTOFF_HZ: f32 = 300.0;

/// The damping gain, A per electrical rad/s: the field's alignment stiffness at the test
/// current is `k = 1.5 p² ψ I` per mechanical radian, the rotor and drivetrain inertia
/// `J = M / N_m²` from the configured reflected mass, and `b = 2 ζ √(k J)` is the damping
/// that a q current of `b / (1.5 p² ψ)` per electrical rad/s adds. Without it the rotor rings
/// in the alignment torque: the drivetrain alone damps it at a ratio of about 0.03.
fn damping_gain(c: &Config) -> f32 {
    let p = c.motor.pole_pairs.max(1) as f32;
    let kt = 1.5 * p * p * c.motor.flux_linkage_wb();
    let n = c.drivetrain.reduction_rad_per_m;
    let j = c.drivetrain.reflected_mass_kg / (n * n);
    let k = kt * c.commissioning.current_a;
    fastmath::finite_or(2.0 * DAMPING_RATIO * fastmath::sqrt(k * j) / kt, 0.0)
}

/// What commissioning measured. Resistances and inductances are phase-to-phase, like the data
/// sheet's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CommissionResult {
    /// Resistance referred to the configured reference temperature, Ω.
    pub resistance_ph_ph_ohm: f32,
    /// Resistance of each axis at the winding temperature of the run, Ω.
    pub resistance_axes_ohm: [f32; 3],
    /// Inductance, H.
    pub inductance_ph_ph_h: f32,
    /// The encoder counts down when the field turns forward.
    pub encoder_reversed: bool,
    /// Counts the encoder counted over one electrical turn (signed).
    pub counts_per_turn: i32,
    /// Electrical angle at zero counts (with the direction applied), rad in `[-π, π)`.
    pub electrical_offset_rad: f32,
    /// RMS deviation of the offset samples from their mean, rad.
    pub offset_rms_rad: f32,
    /// Current-loop K_p from the measured inductance, V/A.
    pub kp_v_per_a: f32,
    /// Current-loop K_i from the measured resistance, V/(A·s).
    pub ki_v_per_as: f32,
    /// Where the Hall pattern sits (when the board reads Halls).
    pub hall: Option<hall::HallPattern>,
}

impl CommissionResult {
    /// The configuration with these results in it, marked commissioned.
    pub fn apply(&self, c: &Config) -> Config {
        let mut n = *c;
        n.motor.resistance_ph_ph_ohm = self.resistance_ph_ph_ohm;
        n.motor.inductance_ph_ph_h = self.inductance_ph_ph_h;
        n.motor.encoder_reversed = self.encoder_reversed;
        n.motor.electrical_offset_rad = self.electrical_offset_rad;
        n.motor.commissioned = true;
        n.current.kp_v_per_a = self.kp_v_per_a;
        n.current.ki_v_per_as = self.ki_v_per_as;
        if let Some(h) = self.hall {
            let t = h.offset_turns - fastmath::floor(h.offset_turns + 0.5);
            n.motor.hall_offset_rad = t * fastmath::TAU;
            n.motor.hall_reversed = h.reversed;
        }
        n
    }
}

/// What one step asks of the bridge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// Apply this stationary-frame (α, β) voltage, V.
    Drive(Vec2),
    /// Finished: bridge off, results ready.
    Done(CommissionResult),
    /// Stopped: bridge off, nothing changed.
    Failed(FaultCode),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Align,
    Level { axis: u8, high: bool },
    Inductance,
    Move { axis: u8 },
    Settle { axis: u8 },
    Sweep { forward: bool },
    RampDown,
    Finished,
}

/// Durations in periods and the per-period constants, from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Plan {
    gains: PiGains,
    i_test: f32,
    v_max: f32,
    v_l: f32,
    turns_per_period: f32,
    timeout: u32,
    align_ramp: u32,
    align_hold: u32,
    level_settle: u32,
    level_average: u32,
    l_warm: u32,
    l_average: u32,
    move_settle: u32,
    ramp_down: u32,
    expected: u32,
    period_s: f32,
    cpr: i32,
    mask: i32,
    pole_pairs: i32,
    modulation: f32,
    /// Damping: q current per electrical rad/s of the rotor's speed relative to the field.
    kd_a_s: f32,
    /// Back-EMF speed estimate: phase resistance, 1/ψ and the low-pass factor per period.
    r_phase: f32,
    inv_psi: f32,
    w_alpha: f32,
}

fn periods(s: f32, hz: f32) -> u32 {
    let n = fastmath::floor(s * hz + 0.5);
    if n >= 1.0 {
        n as u32
    } else {
        1
    }
}

impl Plan {
    fn new(c: &Config) -> Self {
        let hz = c.rates.current_loop_hz as f32;
        let k = &c.commissioning;
        let cpr = c.motor.encoder_counts_per_rev.clamp(1, 1 << 24) as i32;
        let speed = k.speed_turns_per_s;
        let level = periods(LEVEL_SETTLE_S, hz) + periods(LEVEL_AVERAGE_S, hz);
        let turn = periods(1.0 / speed, hz);
        let move_settle = periods(MOVE_SETTLE_S, hz);
        let l = periods(INDUCTANCE_WARM_S, hz) + periods(INDUCTANCE_AVERAGE_S, hz);
        let expected = periods(ALIGN_RAMP_S + ALIGN_HOLD_S, hz)
            + 6 * level
            + l
            + turn
            + 3 * move_settle
            + 2 * periods((1.0 + SWEEP_SKIP_TURNS) / speed, hz)
            + periods(RAMP_DOWN_S, hz);
        Self {
            gains: PiGains {
                kp: c.current.kp_v_per_a,
                ki_dt: c.current.ki_v_per_as / hz,
            },
            i_test: k.current_a,
            v_max: k.max_voltage_v,
            v_l: k.inductance_voltage_v,
            turns_per_period: speed / hz,
            timeout: periods(k.timeout_s, hz),
            align_ramp: periods(ALIGN_RAMP_S, hz),
            align_hold: periods(ALIGN_HOLD_S, hz),
            level_settle: periods(LEVEL_SETTLE_S, hz),
            level_average: periods(LEVEL_AVERAGE_S, hz),
            l_warm: periods(INDUCTANCE_WARM_S, hz),
            l_average: periods(INDUCTANCE_AVERAGE_S, hz),
            move_settle,
            ramp_down: periods(RAMP_DOWN_S, hz),
            expected,
            period_s: 1.0 / hz,
            cpr,
            mask: if (cpr as u32).is_power_of_two() {
                cpr - 1
            } else {
                0
            },
            pole_pairs: c.motor.pole_pairs.clamp(1, 50) as i32,
            modulation: c.current.modulation_limit * svm::INV_SQRT3,
            kd_a_s: damping_gain(c),
            r_phase: c.motor.phase_resistance_ohm(),
            inv_psi: 1.0 / c.motor.flux_linkage_wb(),
            w_alpha: 1.0 - fastmath::exp(-fastmath::TAU * SPEED_CUTOFF_HZ / hz),
        }
    }

    /// Counts within one mechanical revolution, `[0, cpr)`.
    fn within(&self, counts: i32) -> i32 {
        if self.mask != 0 {
            counts & self.mask
        } else {
            counts.checked_rem_euclid(self.cpr).unwrap_or(0)
        }
    }
}

/// Running sums of one resistance level.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Level {
    v: f32,
    i: f32,
}

/// A commissioning run in progress. Built by [`Commissioner::new`] when the run starts (the
/// phase-current offsets are measured before, by the node, with the bridge open).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Commissioner {
    plan: Plan,
    phase: Phase,
    /// Periods in the present phase.
    n: u32,
    /// Periods since the start.
    total: u32,
    /// Field angle, electrical turns.
    theta: f32,
    pi_d: PiState,
    pi_q: PiState,
    /// The rotor's electrical speed from the back-EMF on the field's q axis, and the field's
    /// own speed, rad/s: their difference is damped (docs/firmware.md "Commissioning").
    w_est: f32,
    w_field: f32,
    /// Sums of the present level's averaging window.
    acc: Level,
    /// The low level of the present axis (mean voltage and current).
    low: Level,
    /// Mean holding voltages of axis 0 at the test current (the inductance step's base).
    hold: Vec2,
    /// Axis resistances (phase), Ω.
    r_axes: [f32; 3],
    /// Inductance sums: the alternating sum of current differences, and the last current.
    l_sum: f32,
    l_last: f32,
    l_phase_h: f32,
    /// Counts at the static hold on axis 0 and the signed counts per electrical turn.
    counts_start: i32,
    counts_per_turn: i32,
    /// Offset sums relative to the first sample, turns.
    e_ref: Option<f32>,
    e_sum: f32,
    e_sq: f32,
    e_n: u32,
    /// The Hall pattern's learner, when the board reads Halls.
    hall: Option<hall::HallLearner>,
    /// Winding temperature factor `1 + α (T_w − T_ref)` at the start.
    temp_factor: f32,
    bandwidth_rad_s: f32,
    range_r: [f32; 2],
    range_l: [f32; 2],
    spread: f32,
    counts_tolerance: f32,
    rms_max_rad: f32,
}

impl Commissioner {
    /// A run for the configuration `c`, with the winding at `winding_c` (the thermal
    /// observer's estimate, to refer the resistance to the configured reference temperature).
    pub fn new(c: &Config, winding_c: f32) -> Self {
        let k = &c.commissioning;
        let dt = fastmath::finite_or(winding_c - c.motor.resistance_ref_c, 0.0);
        Self {
            plan: Plan::new(c),
            phase: Phase::Align,
            n: 0,
            total: 0,
            theta: 0.0,
            pi_d: PiState::default(),
            pi_q: PiState::default(),
            w_est: 0.0,
            w_field: 0.0,
            acc: Level::default(),
            low: Level::default(),
            hold: Vec2::default(),
            r_axes: [0.0; 3],
            l_sum: 0.0,
            l_last: 0.0,
            l_phase_h: 0.0,
            counts_start: 0,
            counts_per_turn: 0,
            e_ref: None,
            e_sum: 0.0,
            e_sq: 0.0,
            e_n: 0,
            hall: c.motor.hall_sensors.then(hall::HallLearner::default),
            temp_factor: (1.0 + c.thermal.tempco_per_k * dt).max(0.1),
            bandwidth_rad_s: c.current.bandwidth_hz * fastmath::TAU,
            range_r: k.resistance_range_ohm,
            range_l: k.inductance_range_h,
            spread: k.resistance_spread,
            counts_tolerance: k.counts_tolerance,
            rms_max_rad: k.offset_rms_max_rad,
        }
    }

    /// The run's planned duration without a fault, s.
    pub fn planned_s(&self) -> f32 {
        self.plan.expected as f32 * self.plan.period_s
    }

    /// The damping gain, A per electrical rad/s.
    pub fn damping_gain(&self) -> f32 {
        self.plan.kd_a_s
    }

    /// The step running and the progress through the whole run, percent.
    pub fn progress(&self) -> (CommissionStep, u8) {
        let step = match self.phase {
            Phase::Align | Phase::Level { .. } => CommissionStep::Resistance,
            Phase::Move { axis } | Phase::Settle { axis } if axis < 3 => CommissionStep::Resistance,
            Phase::Inductance => CommissionStep::Inductance,
            Phase::Finished => CommissionStep::Done,
            _ => CommissionStep::Rotation,
        };
        let pct = (self.total as u64 * 100 / self.plan.expected.max(1) as u64).min(99);
        (step, pct as u8)
    }

    /// One current period: the phase currents in the stationary frame (offsets removed), the
    /// raw encoder counts, the Hall state and the bus voltage. Returns what the bridge must do.
    pub fn step(&mut self, i_ab: Vec2, counts: i32, hall_state: u8, bus_v: f32) -> Outcome {
        self.total = self.total.saturating_add(1);
        if self.total > self.plan.timeout {
            return self.fail(FaultCode::CommissionTimeout);
        }
        if !(i_ab.x.is_finite() && i_ab.y.is_finite() && bus_v > 1.0) {
            return self.fail(FaultCode::NonFiniteMeasurement);
        }
        let p = self.plan;
        let (s, c) = fastmath::sin_cos_turns(self.theta);
        let i = transforms::park(i_ab, s, c);
        let v_lim = p.v_max.min(p.modulation * bus_v);
        let n = self.n;
        self.n = n.saturating_add(1);
        let v = match self.phase {
            Phase::Align => {
                let ramp = (n as f32 / p.align_ramp as f32).min(1.0);
                let v = self.regulate(i, p.i_test * ramp, v_lim);
                if n + 1 >= p.align_ramp + p.align_hold {
                    self.enter(Phase::Level {
                        axis: 0,
                        high: false,
                    });
                }
                v
            }
            Phase::Level { axis, high } => {
                let target = if high { p.i_test } else { 0.5 * p.i_test };
                let v = self.regulate(i, target, v_lim);
                if n >= p.level_settle {
                    self.acc.v += v.x;
                    self.acc.i += i.x;
                }
                if n + 1 >= p.level_settle + p.level_average {
                    let k = 1.0 / p.level_average as f32;
                    let mean = Level {
                        v: self.acc.v * k,
                        i: self.acc.i * k,
                    };
                    if !(mean.i > 0.5 * target) {
                        return self.fail(FaultCode::CommissionPhaseOpen);
                    }
                    if !high {
                        self.low = mean;
                        self.enter(Phase::Level { axis, high: true });
                    } else {
                        let di = mean.i - self.low.i;
                        if !(di > 0.25 * p.i_test) {
                            return self.fail(FaultCode::CommissionPhaseOpen);
                        }
                        let r = (mean.v - self.low.v) / di;
                        if let Some(slot) = self.r_axes.get_mut(usize::from(axis)) {
                            *slot = r;
                        }
                        if axis == 0 {
                            self.hold = Vec2 {
                                x: mean.v,
                                y: self.pi_q.integ,
                            };
                            self.counts_start = counts;
                            self.l_last = i.x;
                            self.enter(Phase::Inductance);
                        } else {
                            self.enter(Phase::Move { axis: axis + 1 });
                        }
                    }
                }
                v
            }
            Phase::Inductance => {
                // The square wave: +V_L on even periods, −V_L on odd ones.
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                if n >= p.l_warm {
                    self.l_sum += sign * (i.x - self.l_last);
                }
                self.l_last = i.x;
                if n + 1 >= p.l_warm + p.l_average {
                    let pp = fastmath::finite_or(self.l_sum.abs() / p.l_average as f32, 0.0);
                    let [r, _, _] = self.r_axes;
                    match inductance(r, pp, p.v_l, p.period_s) {
                        Some(l) => self.l_phase_h = l,
                        None => return self.fail(FaultCode::CommissionInductance),
                    }
                    // Resume regulation from the holding voltage (bumpless).
                    self.pi_d.integ = self.hold.x;
                    self.pi_q.integ = self.hold.y;
                    self.enter(Phase::Move { axis: 1 });
                }
                Vec2 {
                    x: self.hold.x + sign * p.v_l,
                    y: self.hold.y,
                }
            }
            Phase::Move { axis } => {
                self.w_field = p.turns_per_period * fastmath::TAU / p.period_s;
                let goal = f32::from(axis) * (1.0 / 3.0);
                self.theta = (self.theta + p.turns_per_period).min(goal);
                let v = self.regulate(i, p.i_test, v_lim);
                if self.theta >= goal {
                    self.w_field = 0.0;
                    self.enter(Phase::Settle { axis });
                }
                v
            }
            Phase::Settle { axis } => {
                let v = self.regulate(i, p.i_test, v_lim);
                if n + 1 >= p.move_settle {
                    if axis < 3 {
                        self.enter(Phase::Level { axis, high: false });
                    } else {
                        let d = counts.wrapping_sub(self.counts_start);
                        let expected = p.cpr / p.pole_pairs;
                        let err = (d.unsigned_abs() as f32 - expected as f32).abs();
                        if !(err <= self.counts_tolerance * expected as f32) {
                            return self.fail(FaultCode::CommissionEncoder);
                        }
                        self.counts_per_turn = d;
                        self.enter(Phase::Sweep { forward: true });
                    }
                }
                v
            }
            Phase::Sweep { forward } => {
                // Forward from 1 to 2 + skip turns, sampling beyond 1 + skip; back to 1,
                // sampling below 2: one whole turn sampled each way.
                let w = p.turns_per_period * fastmath::TAU / p.period_s;
                self.w_field = if forward { w } else { -w };
                let (sampling, end) = if forward {
                    self.theta += p.turns_per_period;
                    (
                        self.theta >= 1.0 + SWEEP_SKIP_TURNS,
                        self.theta >= 2.0 + SWEEP_SKIP_TURNS,
                    )
                } else {
                    self.theta -= p.turns_per_period;
                    (self.theta <= 2.0, self.theta <= 1.0)
                };
                if sampling && n % SAMPLE_EVERY == 0 {
                    self.sample_offset(counts);
                    let theta = self.theta;
                    if let Some(h) = self.hall.as_mut() {
                        h.add(hall_state, theta);
                    }
                }
                let v = self.regulate(i, p.i_test, v_lim);
                if end {
                    self.enter(if forward {
                        Phase::Sweep { forward: false }
                    } else {
                        Phase::RampDown
                    });
                }
                v
            }
            Phase::RampDown => {
                self.w_field = 0.0;
                let left = 1.0 - (n as f32 / p.ramp_down as f32).min(1.0);
                let v = self.regulate(i, p.i_test * left, v_lim);
                if n + 1 >= p.ramp_down {
                    self.phase = Phase::Finished;
                    return self.finish();
                }
                v
            }
            Phase::Finished => return Outcome::Failed(FaultCode::None),
        };
        let (v, _) = svm::limit_circle(v, v_lim);
        Outcome::Drive(transforms::inverse_park(v, s, c))
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.n = 0;
        self.acc = Level::default();
    }

    fn fail(&mut self, code: FaultCode) -> Outcome {
        self.phase = Phase::Finished;
        Outcome::Failed(code)
    }

    /// The d/q PI of the field frame: d to `target`, q to the damping current. The damping
    /// opposes the rotor's speed relative to the field, estimated from the back-EMF the q
    /// axis needs (`v_q − R i_q = ψ ω_e` with the rotor near the field), so it needs neither
    /// the encoder's direction nor its offset, which the run is measuring.
    fn regulate(&mut self, i: Vec2, target: f32, v_lim: f32) -> Vec2 {
        let p = self.plan;
        let g = p.gains;
        let i_q = fastmath::clamp_sym(-p.kd_a_s * (self.w_est - self.w_field), 0.5 * p.i_test);
        let (e_d, e_q) = (target - i.x, i_q - i.y);
        let (vd, int_d) = self.pi_d.propose(&g, e_d, v_lim);
        let (vq, int_q) = self.pi_q.propose(&g, e_q, v_lim);
        let (v, limited) = svm::limit_circle(Vec2 { x: vd, y: vq }, v_lim);
        self.pi_d.commit(int_d, e_d, limited);
        self.pi_q.commit(int_q, e_q, limited);
        let w = (v.y - p.r_phase * i.y) * p.inv_psi;
        self.w_est = fastmath::finite_or(self.w_est + p.w_alpha * (w - self.w_est), 0.0);
        v
    }

    /// One offset sample: the field angle minus the encoder's electrical angle (with the
    /// counted direction), relative to the first sample and wrapped to half a turn.
    fn sample_offset(&mut self, counts: i32) {
        let p = &self.plan;
        let sign = if self.counts_per_turn < 0 { -1.0 } else { 1.0 };
        let enc = sign * p.within(counts) as f32 * p.pole_pairs as f32 / p.cpr as f32;
        let e = self.theta - enc;
        let r = *self.e_ref.get_or_insert(e);
        let d = e - r;
        let d = d - fastmath::floor(d + 0.5);
        self.e_sum += d;
        self.e_sq += d * d;
        self.e_n += 1;
    }

    fn finish(&mut self) -> Outcome {
        let [a, b, c] = self.r_axes;
        let mean = (a + b + c) * (1.0 / 3.0);
        let (lo, hi) = (a.min(b).min(c), a.max(b).max(c));
        let r_ph_ph = 2.0 * mean;
        let [r_min, r_max] = self.range_r;
        if !(r_ph_ph >= r_min && r_ph_ph <= r_max && hi - lo <= self.spread * mean) {
            return Outcome::Failed(FaultCode::CommissionResistance);
        }
        let l_ph_ph = 2.0 * self.l_phase_h;
        let [l_min, l_max] = self.range_l;
        if !(l_ph_ph >= l_min && l_ph_ph <= l_max) {
            return Outcome::Failed(FaultCode::CommissionInductance);
        }
        let n = self.e_n.max(1) as f32;
        let m = self.e_sum / n;
        let rms = fastmath::sqrt((self.e_sq / n - m * m).max(0.0)) * fastmath::TAU;
        if !(self.e_n > 0 && rms <= self.rms_max_rad) {
            return Outcome::Failed(FaultCode::CommissionMotion);
        }
        let hall = match self.hall.as_ref().map(hall::HallLearner::finish) {
            Some(None) => return Outcome::Failed(FaultCode::HallInvalid),
            Some(found) => found,
            None => None,
        };
        let off = self.e_ref.unwrap_or(0.0) + m;
        let off = off - fastmath::floor(off + 0.5);
        let r_ref = r_ph_ph / self.temp_factor;
        let w = self.bandwidth_rad_s;
        Outcome::Done(CommissionResult {
            resistance_ph_ph_ohm: r_ref,
            resistance_axes_ohm: [2.0 * a, 2.0 * b, 2.0 * c],
            inductance_ph_ph_h: l_ph_ph,
            encoder_reversed: self.counts_per_turn < 0,
            counts_per_turn: self.counts_per_turn,
            electrical_offset_rad: off * fastmath::TAU,
            offset_rms_rad: rms,
            kp_v_per_a: 0.5 * l_ph_ph * w,
            ki_v_per_as: 0.5 * r_ref * w,
            hall,
        })
    }
}

/// The phase inductance from the peak-to-peak ripple `pp` of a ±`v_l` square wave of period
/// `t` per half-wave through a phase resistance `r`: `pp = 2 (V_L/R) tanh(T/2τ)`, so
/// `τ = T / (2 atanh(R pp / 2 V_L))` and `L = R τ`. `None` when the ripple is impossible for
/// the resistance (no current response, or more than the resistance allows).
pub fn inductance(r: f32, pp: f32, v_l: f32, t: f32) -> Option<f32> {
    let x = r * pp / (2.0 * v_l);
    if !(x > 0.0 && x < 0.999 && r > 0.0) {
        return None;
    }
    let atanh = 0.5 * fastmath::ln((1.0 + x) / (1.0 - x));
    let l = r * t / (2.0 * atanh);
    l.is_finite().then_some(l)
}

#[cfg(test)]
mod tests;
