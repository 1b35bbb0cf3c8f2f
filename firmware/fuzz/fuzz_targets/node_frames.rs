//! Fuzzes `vlca_firmware::Node` with SEQUENCES of frames interleaved with current and force
//! steps and time gaps.
//!
//! The input is a little program, one operation per leading byte (`op % 8`):
//!
//! | op | reads | does |
//! |---|---|---|
//! | 0 | id (2), flags (1), len (1), payload | `handle_frame` with a raw frame (any id/length/bytes) |
//! | 1 | kind (1), 8 value bytes | `handle_frame` with a well-formed message built from them (past the decoder) |
//! | 2 | 9 value bytes | `current_step` with an arbitrary sample (NaN/inf included) |
//! | 3 | 10 value bytes | `force_step` with an arbitrary sample |
//! | 4 | 2 | a time gap of up to 65 s |
//! | 5-7 | 1 | 1-8 force periods of a healthy plant at rest (20 current steps each) |
//!
//! At most 128 operations run per input (the script also caps inputs at 512 bytes), which keeps
//! one execution short enough for 10⁷ of them in a long run. Each run boots a node, feeds it a healthy plant so it becomes ready, then interprets the
//! program. After every operation it checks the invariants: duties finite in `[0, 1]` and zero
//! with the bridge off, `|i_q_ref|` within the present current limit, every state transition
//! legal (leaving `Fault` only through `ClearFaults`), the transmit queue bounded, and an
//! enabled node falling silent stops within the watchdog timeout.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vlca_firmware::safety::state::{legal, State};
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node, PhaseDuties};
use vlca_protocol::{
    encode, CanFrame, ControlMode, FaultCode, ForceController, Message, NmtCommand, NodeId,
    NodeState, NodeStatus, PARAM_SAVE_KEY,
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
const FORCE_DIV: u64 = 20;

struct Rig {
    node: Node,
    now_us: u64,
    state: State,
    /// The current limit at the last force step (a lowered limit acts from the next one).
    limit_a: f32,
    frames_out: u64,
}

fn healthy_current() -> CurrentSample {
    CurrentSample {
        bus_v: 48.0,
        ..CurrentSample::default()
    }
}

fn healthy_force() -> ForceSample {
    ForceSample {
        bus_v: 48.0,
        housing_temp_c: 25.0,
        ..ForceSample::default()
    }
}

fn f32_from(b: &[u8], scale: f32) -> f32 {
    // Mostly scaled i16 values; the top bit pattern 0x7FFF/0x8000 maps to the specials.
    let raw = i16::from_le_bytes([
        b.first().copied().unwrap_or(0),
        b.get(1).copied().unwrap_or(0),
    ]);
    match raw {
        i16::MAX => f32::NAN,
        i16::MIN => f32::INFINITY,
        -32767 => f32::NEG_INFINITY,
        r => r as f32 * scale,
    }
}

impl Rig {
    fn new() -> Self {
        let mut r = Self {
            node: Node::new(Config::default()),
            now_us: 0,
            state: State::Disabled,
            limit_a: Config::default().current.i_max_a,
            frames_out: 0,
        };
        r.healthy(1);
        r
    }

    fn now(&self) -> Instant {
        Instant::from_micros(self.now_us)
    }

    fn check_duties(&self, d: &PhaseDuties) {
        for x in [d.a, d.b, d.c] {
            assert!(x.is_finite() && (0.0..=1.0).contains(&x), "duty {x}");
            if !d.enabled {
                assert_eq!(x, 0.0, "bridge off with a duty");
            }
        }
    }

    fn after(&mut self, clear_sent: bool) {
        let t = *self.node.telemetry();
        let limit = t.current_limit_a.max(self.limit_a);
        assert!(
            t.i_q_ref_a.is_finite() && t.i_q_ref_a.abs() <= limit + 1e-3,
            "i_q_ref {} beyond {}",
            t.i_q_ref_a,
            limit
        );
        assert!(t.current_limit_a.is_finite() && t.current_limit_a >= 0.0);
        let s = self.node.state();
        assert!(legal_chain(self.state, s), "{:?} -> {s:?}", self.state);
        if self.state == State::Fault && s != State::Fault {
            assert!(clear_sent, "left Fault without ClearFaults");
        }
        if s == State::Fault {
            assert_ne!(self.node.fault(), FaultCode::None, "Fault without a code");
        }
        self.state = s;
        let mut n = 0;
        while self.node.poll_tx().is_some() {
            n += 1;
            assert!(n <= 64, "transmit queue unbounded");
        }
        self.frames_out += n;
    }

    fn current(&mut self, s: &CurrentSample) {
        self.now_us += TICK_US;
        let d = self.node.current_step(self.now(), s);
        self.check_duties(&d);
    }

    fn force(&mut self, s: &ForceSample) {
        self.node.force_step(self.now(), s);
        self.limit_a = self.node.telemetry().current_limit_a;
    }

    fn healthy(&mut self, periods: u64) {
        for _ in 0..periods {
            for _ in 0..FORCE_DIV {
                self.current(&healthy_current());
            }
            self.force(&healthy_force());
            self.after(false);
        }
    }

    fn frame(&mut self, f: &CanFrame) {
        let clear = matches!(
            vlca_protocol::decode(f),
            Ok((_, Message::Nmt(NmtCommand::ClearFaults)))
        );
        self.node.handle_frame(self.now(), f);
        self.after(clear);
    }
}

fn message(kind: u8, v: &[u8]) -> Message {
    let b = |i: usize| v.get(i).copied().unwrap_or(0);
    let f = |i: usize, s: f32| f32_from(v.get(i..).unwrap_or(&[]), s);
    let w32 = u32::from_le_bytes([b(1), b(2), b(3), b(4)]);
    match kind % 16 {
        0 => Message::Nmt(match b(0) % 4 {
            0 => NmtCommand::Enable,
            1 => NmtCommand::Disable,
            _ => NmtCommand::ClearFaults,
        }),
        1 => Message::EmergencyStop,
        2 => Message::CurrentSetpoint { i_q_a: f(0, 0.01) },
        3 => Message::ForceSetpoint {
            force_n: f(0, 0.25),
            ff_n: f(2, 0.25),
        },
        4 => Message::JointPositionSetpoint {
            pos_rad: f(0, 1e-4),
            vel_rad_s: f(2, 1e-3),
            ff_torque_nm: f(4, 0.01),
        },
        5 => Message::MotorPositionSetpoint {
            pos_rad: f(0, 0.01),
            vel_rad_s: f(2, 0.1),
            current_ff_a: f(4, 0.002),
        },
        6 => Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad: f(0, 0.1),
            damping_nms_per_rad: f(2, 0.01),
            setpoint_rad: f(4, 1e-4),
            ff_torque_nm: f(6, 0.01),
        },
        7 => Message::SelectController {
            controller: match b(0) % 4 {
                0 => ForceController::PdF,
                1 => ForceController::PdM,
                2 => ForceController::PidM,
                _ => ForceController::PdMDob,
            },
        },
        8 => Message::ParamRead { id: b(0) },
        9 | 10 => Message::ParamWrite {
            id: b(0),
            // Raw f32 bits: NaN payloads, denormals, huge values.
            value: f32::from_bits(w32),
        },
        11 => Message::ParamWrite {
            id: b(0),
            value: f(1, 0.01),
        },
        12 => Message::ParamSave {
            key: if b(0) & 1 == 0 { PARAM_SAVE_KEY } else { w32 },
        },
        13 => Message::GroupSetpoint {
            group: b(0) % 16,
            values: [
                i16::from_le_bytes([b(1), b(2)]),
                i16::from_le_bytes([b(3), b(4)]),
                i16::from_le_bytes([b(5), b(6)]),
                i16::from_le_bytes([b(7), b(0)]),
            ],
        },
        14 => Message::VersionQuery,
        _ => Message::Heartbeat {
            status: NodeStatus {
                state: NodeState::Ready,
                mode: ControlMode::Idle,
                controller: ForceController::PdMDob,
                fault: FaultCode::None,
            },
            bench: b(3) & 1 != 0,
            uptime_ms: w32,
            instance: u16::from_le_bytes([b(1), b(2)]),
        },
    }
}

fuzz_target!(|input: &[u8]| {
    let mut r = Rig::new();
    let mut rest = input;
    let me = NodeId::actuator(1).unwrap_or(NodeId::BROADCAST);
    let mut steps = 0u32;
    while let [op, tail @ ..] = rest {
        steps += 1;
        if steps > 128 {
            break;
        }
        rest = tail;
        match op % 8 {
            0 => {
                let [lo, hi, flags, len, tail @ ..] = rest else {
                    break;
                };
                let n = (*len as usize).min(tail.len()).min(64);
                let id = u16::from_le_bytes([*lo, *hi]) & 0x7FF;
                if let Ok(f) = CanFrame::from_parts(id, &tail[..n], flags & 1 == 1) {
                    r.frame(&f);
                }
                rest = &tail[n..];
            }
            1 => {
                let [kind, node, tail @ ..] = rest else { break };
                let n = tail.len().min(8);
                let msg = message(*kind, &tail[..n]);
                // Mostly to this node, sometimes broadcast or another node.
                let to = match node % 8 {
                    0 => NodeId::BROADCAST,
                    1 => NodeId::actuator(2).unwrap_or(me),
                    _ => me,
                };
                for fd in [false, true] {
                    if let Ok(f) = encode(to, &msg, fd) {
                        r.frame(&f);
                        break;
                    }
                }
                rest = &tail[n..];
            }
            2 => {
                let n = rest.len().min(10);
                let v = &rest[..n];
                let s = CurrentSample {
                    i_a_a: f32_from(v, 0.01),
                    i_b_a: f32_from(v.get(2..).unwrap_or(&[]), 0.01),
                    i_c_a: f32_from(v.get(4..).unwrap_or(&[]), 0.01),
                    bus_v: f32_from(v.get(6..).unwrap_or(&[]), 0.01),
                    motor_counts: i32::from(v.get(8).copied().unwrap_or(0) as i8) * 64,
                    hall: v.get(9).copied().unwrap_or(0),
                };
                r.current(&s);
                r.after(false);
                rest = &rest[n..];
            }
            3 => {
                let n = rest.len().min(12);
                let v = &rest[..n];
                let g = |i: usize| v.get(i).copied().unwrap_or(0);
                let s = ForceSample {
                    motor_counts: i32::from(g(0) as i8) * 256,
                    // An index at a fuzzed count near the motor count: healthy or slipped.
                    motor_index_counts: (g(1) & 1 == 1)
                        .then(|| i32::from(g(0) as i8) * 256 + i32::from(g(1) as i8 >> 1)),
                    deflection_abs_counts: i32::from(i16::from_le_bytes([g(2), g(3)])) / 8,
                    deflection_quad_counts: i32::from(i16::from_le_bytes([g(4), g(5)])),
                    joint_abs_counts: i32::from(i16::from_le_bytes([g(6), g(7)])) / 4,
                    load_cell_n: f32_from(v.get(8..).unwrap_or(&[]), 0.25),
                    housing_temp_c: 25.0 + f32::from(g(10) as i8) * 0.5,
                    bus_v: 48.0 + f32::from(g(11) as i8) * 0.1,
                    motor_ntc_c: f32::NAN,
                };
                r.force(&s);
                r.after(false);
                rest = &rest[n..];
            }
            4 => {
                let [lo, hi, tail @ ..] = rest else { break };
                r.now_us += u64::from(u16::from_le_bytes([*lo, *hi])) * 1000;
                rest = tail;
            }
            _ => {
                let [n, tail @ ..] = rest else { break };
                r.healthy(u64::from(n % 8) + 1);
                rest = tail;
            }
        }
    }
    // The watchdog always fires on silence: after the program, a healthy but silent plant for
    // longer than the timeout leaves no node switching under `Enabled`.
    let was_enabled = r.node.state() == State::Enabled;
    let timeout_ms = u64::from(r.node.config().safety.watchdog_timeout_ms);
    r.now_us += (timeout_ms + 1) * 1000;
    r.healthy(2);
    if was_enabled {
        assert_ne!(r.node.state(), State::Enabled, "watchdog did not fire");
    }
    let _ = r.frames_out;
});
