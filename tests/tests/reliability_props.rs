//! Property test (`docs/reliability.md`, "Property test"): random command sequences — valid and
//! invalid frames, NaN/inf setpoints through the driver API, parameter writes,
//! enable/disable/clear/emergency stop and time gaps, interleaved with current and force steps —
//! never break the core's invariants:
//!
//! - every duty is finite and in `[0, 1]`, and zero when the bridge is off;
//! - `|i_q_ref|` stays within the present (derated) current limit;
//! - every state transition is legal, `Fault` is left only through `ClearFaults`, and a node in
//!   `Fault` has a fault code;
//! - the watchdog always fires on silence: an `Enabled` node that hears nothing for longer than
//!   its timeout is no longer `Enabled` one force period later.
//!
//! The node runs on its own (no plant): the samples are a healthy plant at rest or arbitrary
//! values, which is where invariants break if they break. The plant-in-the-loop versions of the
//! same faults are the fault matrix (`reliability_matrix`).

use proptest::prelude::*;
use vlca_firmware::modes::Setpoint;
use vlca_firmware::safety::state::{legal, State};
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_protocol::{
    decode, encode, CanFrame, ForceController, Message, NmtCommand, NodeId, ParamId, PARAMS,
    PARAM_SAVE_KEY,
};

/// `legal` over one or two transitions: a single call can chain two (an `Enable` frame takes a
/// ready `Disabled` node through `Ready` to `Calibrating`).
fn legal_chain(from: State, to: State) -> bool {
    legal(from, to)
        || State::ALL
            .iter()
            .any(|&mid| legal(from, mid) && legal(mid, to))
}

const TICK_US: u64 = 50;
const FORCE_DIV: u32 = 20;

#[derive(Clone, Debug)]
enum Op {
    Msg(Message),
    Raw(u16, Vec<u8>),
    Direct(Setpoint),
    Periods(u8),
    Current(CurrentSample),
    Force(ForceSample),
    GapMs(u16),
}

fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -100.0f32..100.0,
        2 => -1.0e4f32..1.0e4,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => any::<f32>(),
    ]
}

fn finite() -> impl Strategy<Value = f32> {
    prop_oneof![3 => -200.0f32..200.0, 1 => -1.0e4f32..1.0e4]
}

fn message() -> impl Strategy<Value = Message> {
    let param = (0u8..(PARAMS.len() as u8 + 3), value());
    prop_oneof![
        3 => prop_oneof![
            Just(NmtCommand::Enable),
            Just(NmtCommand::Disable),
            Just(NmtCommand::ClearFaults)
        ]
        .prop_map(Message::Nmt),
        1 => Just(Message::EmergencyStop),
        3 => (finite(), finite()).prop_map(|(f, ff)| Message::ForceSetpoint { force_n: f, ff_n: ff }),
        2 => finite().prop_map(|i| Message::CurrentSetpoint { i_q_a: i }),
        1 => (finite(), finite(), finite()).prop_map(|(p, v, t)| Message::JointPositionSetpoint {
            pos_rad: p * 0.01,
            vel_rad_s: v,
            ff_torque_nm: t,
        }),
        1 => (finite(), finite(), finite()).prop_map(|(p, v, i)| Message::MotorPositionSetpoint {
            pos_rad: p,
            vel_rad_s: v,
            current_ff_a: i,
        }),
        1 => (finite(), finite(), finite(), finite()).prop_map(|(k, d, q, t)| {
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: k.abs(),
                damping_nms_per_rad: d.abs() * 0.1,
                setpoint_rad: q * 0.01,
                ff_torque_nm: t,
            }
        }),
        1 => prop_oneof![
            Just(ForceController::PdF),
            Just(ForceController::PdM),
            Just(ForceController::PidM),
            Just(ForceController::PdMDob)
        ]
        .prop_map(|c| Message::SelectController { controller: c }),
        3 => param.prop_map(|(id, value)| Message::ParamWrite { id, value }),
        1 => (0u8..60).prop_map(|id| Message::ParamRead { id }),
        1 => prop_oneof![Just(PARAM_SAVE_KEY), any::<u32>()].prop_map(|key| Message::ParamSave { key }),
        1 => (0u8..4, any::<[i16; 4]>()).prop_map(|(group, values)| Message::GroupSetpoint { group, values }),
        1 => Just(Message::VersionQuery),
    ]
}

fn setpoint() -> impl Strategy<Value = Setpoint> {
    prop_oneof![
        (value(), value()).prop_map(|(f, ff)| Setpoint::Force {
            force_n: f,
            feed_forward_n: ff
        }),
        value().prop_map(|i| Setpoint::Current { i_q_a: i }),
        (value(), value(), value()).prop_map(|(p, v, t)| Setpoint::JointPosition {
            pos_rad: p,
            vel_rad_s: v,
            torque_ff_nm: t,
        }),
        (value(), value(), value(), value()).prop_map(|(k, d, p, t)| Setpoint::JointImpedance {
            stiffness_nm_per_rad: k,
            damping_nms_per_rad: d,
            pos_rad: p,
            vel_rad_s: 0.0,
            torque_ff_nm: t,
        }),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        8 => message().prop_map(Op::Msg),
        2 => (0u16..0x800, proptest::collection::vec(any::<u8>(), 0..9)).prop_map(|(id, b)| Op::Raw(id, b)),
        1 => setpoint().prop_map(Op::Direct),
        6 => (1u8..30).prop_map(Op::Periods),
        1 => (value(), value(), value(), value(), any::<i32>()).prop_map(|(a, b, c, v, m)| {
            Op::Current(CurrentSample { i_a_a: a, i_b_a: b, i_c_a: c, bus_v: v, motor_counts: m, hall: m as u8 })
        }),
        1 => (any::<i32>(), -3000i32..3000, any::<i32>(), -9000i32..9000, value(), value(), value())
            .prop_map(|(m, da, dq, j, l, t, v)| Op::Force(ForceSample {
                motor_counts: m,
                motor_index_counts: None,
                deflection_abs_counts: da,
                deflection_quad_counts: dq,
                joint_abs_counts: j,
                load_cell_n: l,
                housing_temp_c: t,
                motor_ntc_c: f32::NAN,
                bus_v: v,
            })),
        1 => (0u16..3000).prop_map(Op::GapMs),
    ]
}

struct Rig {
    node: Node,
    id: NodeId,
    now_us: u64,
    state: State,
    /// The current limit at the last force step: a lowered `current_limit_a` takes effect at
    /// the next force step (the reference computed before stays for at most one period).
    limit_a: f32,
}

impl Rig {
    fn new() -> Self {
        let node = Node::new(Config::default());
        let id = NodeId::actuator(node.config().node_id).expect("default id");
        Self {
            node,
            id,
            now_us: 0,
            state: State::Disabled,
            limit_a: Config::default().current.i_max_a,
        }
    }

    fn check(&mut self, cleared: bool) -> Result<(), TestCaseError> {
        let t = *self.node.telemetry();
        let limit = t.current_limit_a.max(self.limit_a);
        prop_assert!(
            t.i_q_ref_a.is_finite() && t.i_q_ref_a.abs() <= limit + 1e-3,
            "i_q_ref {} A beyond the limit {} A",
            t.i_q_ref_a,
            limit
        );
        let s = self.node.state();
        prop_assert!(
            legal_chain(self.state, s),
            "illegal {:?} -> {:?}",
            self.state,
            s
        );
        if self.state == State::Fault && s != State::Fault {
            prop_assert!(cleared, "left Fault without ClearFaults");
        }
        if s == State::Fault {
            prop_assert_ne!(self.node.fault(), vlca_protocol::FaultCode::None);
        }
        self.state = s;
        let mut n = 0;
        while self.node.poll_tx().is_some() {
            n += 1;
            prop_assert!(n <= 64, "transmit queue does not drain");
        }
        Ok(())
    }

    fn current(&mut self, s: &CurrentSample) -> Result<(), TestCaseError> {
        self.now_us += TICK_US;
        let d = self.node.current_step(Instant::from_micros(self.now_us), s);
        for x in [d.a, d.b, d.c] {
            prop_assert!(x.is_finite() && (0.0..=1.0).contains(&x), "duty {}", x);
            if !d.enabled {
                prop_assert_eq!(x, 0.0);
            }
        }
        Ok(())
    }

    fn periods(&mut self, n: u32) -> Result<(), TestCaseError> {
        let c = CurrentSample {
            bus_v: 48.0,
            ..CurrentSample::default()
        };
        let f = ForceSample {
            bus_v: 48.0,
            housing_temp_c: 25.0,
            ..ForceSample::default()
        };
        for _ in 0..n {
            for _ in 0..FORCE_DIV {
                self.current(&c)?;
            }
            self.node.force_step(Instant::from_micros(self.now_us), &f);
            self.limit_a = self.node.telemetry().current_limit_a;
            self.check(false)?;
        }
        Ok(())
    }

    fn frame(&mut self, f: &CanFrame) -> Result<(), TestCaseError> {
        let cleared = matches!(decode(f), Ok((_, Message::Nmt(NmtCommand::ClearFaults))));
        self.node.handle_frame(Instant::from_micros(self.now_us), f);
        self.check(cleared)
    }

    fn apply(&mut self, op: &Op) -> Result<(), TestCaseError> {
        match op {
            Op::Msg(m) => {
                if let Ok(f) = encode(self.id, m, false).or_else(|_| encode(self.id, m, true)) {
                    self.frame(&f)?;
                }
            }
            Op::Raw(id, b) => {
                if let Ok(f) = CanFrame::from_parts(*id, b, false) {
                    self.frame(&f)?;
                }
            }
            Op::Direct(sp) => {
                self.node.command(Instant::from_micros(self.now_us), *sp);
                self.check(false)?;
            }
            Op::Periods(n) => self.periods(u32::from(*n))?,
            Op::Current(s) => {
                self.current(s)?;
                self.check(false)?;
            }
            Op::Force(s) => {
                self.node.force_step(Instant::from_micros(self.now_us), s);
                self.limit_a = self.node.telemetry().current_limit_a;
                self.check(false)?;
            }
            Op::GapMs(ms) => self.now_us += u64::from(*ms) * 1000,
        }
        Ok(())
    }

    /// Silence after the sequence: the watchdog must stop an enabled node.
    fn silence(&mut self) -> Result<(), TestCaseError> {
        if self.node.state() != State::Enabled {
            return Ok(());
        }
        let timeout = u64::from(self.node.config().safety.watchdog_timeout_ms);
        // One force period per millisecond: timeout + 1 periods is past the deadline.
        self.periods(timeout as u32 + 1)?;
        prop_assert_ne!(self.node.state(), State::Enabled, "watchdog did not fire");
        Ok(())
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    #[test]
    fn random_command_sequences_keep_the_invariants(ops in proptest::collection::vec(op(), 1..60)) {
        let mut r = Rig::new();
        r.periods(2)?;
        // Start enabled most of the time, so the sequences act on a running node.
        r.apply(&Op::Msg(Message::Nmt(NmtCommand::Enable)))?;
        r.periods(5)?;
        for op in &ops {
            r.apply(op)?;
        }
        r.silence()?;
    }

    #[test]
    fn the_watchdog_fires_on_silence_for_any_timeout(
        timeout_ms in 1u32..400,
        commands in 1u32..200,
        gap_us in 0u64..1000,
    ) {
        let mut r = Rig::new();
        r.periods(2)?;
        let status = r.node.write_param(ParamId::WatchdogTimeoutS, timeout_ms as f32 * 1e-3);
        prop_assert_eq!(status, vlca_protocol::ParamStatus::Accepted);
        r.apply(&Op::Msg(Message::Nmt(NmtCommand::Enable)))?;
        // Calibration takes 64 current steps (3.2 ms); command every period from the start so
        // that even a 1 ms watchdog is fed.
        for _ in 0..5 {
            r.apply(&Op::Msg(Message::ForceSetpoint { force_n: 10.0, ff_n: 0.0 }))?;
            r.periods(1)?;
        }
        prop_assert_eq!(r.node.state(), State::Enabled);
        let mut last_us = 0;
        for _ in 0..commands {
            last_us = r.now_us;
            r.apply(&Op::Msg(Message::ForceSetpoint { force_n: 10.0, ff_n: 0.0 }))?;
            r.periods(1)?;
        }
        prop_assert_eq!(r.node.state(), State::Enabled, "a fed watchdog must not fire");
        r.now_us += gap_us;
        // Silent from here: step until the node stops, at most timeout + 2 periods.
        let mut stopped_at = None;
        for _ in 0..(timeout_ms + 3) {
            r.periods(1)?;
            if r.node.state() != State::Enabled {
                stopped_at = Some(r.now_us);
                break;
            }
        }
        let t = stopped_at.ok_or_else(|| TestCaseError::fail("watchdog never fired"))?;
        let late_us = t.saturating_sub(last_us);
        prop_assert!(
            late_us <= u64::from(timeout_ms) * 1000 + 1000 + gap_us,
            "stopped {} us after the last command (timeout {} ms)",
            late_us,
            timeout_ms
        );
        prop_assert!(late_us > u64::from(timeout_ms) * 1000, "fired early: {} us", late_us);
        prop_assert_eq!(r.node.state(), State::Stopping);
    }
}
