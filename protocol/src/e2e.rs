//! End-to-end protection of the setpoints beyond the frame check: the sequence counter of the
//! CAN FD setpoint forms (docs/protocol.md, "End-to-end protection").
//!
//! Every setpoint kind has a CAN FD form (`CurrentSetpointFd` ... `GroupSetpointFd`) that
//! carries the classic payload, an 8-bit counter and a CRC-8/AUTOSAR over id, payload and
//! counter. The sender adds 1 to the counter per frame of one kind to one node (or group); the
//! receiver judges each frame against the last counter it accepted of that kind with
//! [`check_counter`], in the manner of the AUTOSAR E2E profiles' counter check (a delta of 0
//! is a repetition, a delta up to a maximum is accepted, some frames maybe lost, a larger one
//! is a wrong sequence). Pure functions, no state: the node keeps the last counters.

use crate::message::Message;

/// The largest counter step still taken as "frames lost in between" rather than an old frame
/// delivered late: half the 8-bit circle. A frame whose counter is 128..=255 steps ahead of the
/// last accepted one is behind it (a reordered, delayed or replayed frame) and is refused. At
/// the 1 kHz command rate 127 lost frames are 127 ms, beyond the 50 ms default command
/// watchdog, whose expiry starts the sequence afresh anyway.
pub const MAX_COUNTER_STEP: u8 = 127;

/// The verdict on one received counter ([`check_counter`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CounterCheck {
    /// No counter of this kind accepted yet (after an enable or a watchdog expiry): accepted,
    /// whatever its value.
    First,
    /// The next counter (+1): accepted.
    Next,
    /// A step of 2..=[`MAX_COUNTER_STEP`]: accepted; this many frames are missing between.
    Lost(u8),
    /// The counter of the last accepted frame again: a repetition (a stuck sender, a looping
    /// gateway, a duplicated frame), refused, and it does not feed the command watchdog.
    Repeated,
    /// A counter behind the last accepted one: an old frame, refused like a repetition.
    Stale,
}

impl CounterCheck {
    /// Whether the frame is followed (and feeds the command watchdog).
    pub const fn accepted(self) -> bool {
        matches!(
            self,
            CounterCheck::First | CounterCheck::Next | CounterCheck::Lost(_)
        )
    }
}

/// Judges `received` against `last`, the counter of the last accepted frame of the same kind
/// (`None`: none yet).
pub const fn check_counter(last: Option<u8>, received: u8) -> CounterCheck {
    match last {
        None => CounterCheck::First,
        Some(l) => match received.wrapping_sub(l) {
            0 => CounterCheck::Repeated,
            1 => CounterCheck::Next,
            d if d <= MAX_COUNTER_STEP => CounterCheck::Lost(d - 1),
            _ => CounterCheck::Stale,
        },
    }
}

/// The number of setpoint kinds with a CAN FD form (the length of a receiver's table of last
/// counters, indexed by [`counter_slot`]).
pub const COUNTER_SLOTS: usize = 6;

/// Where a protected setpoint keeps its last counter in a receiver's table of
/// [`COUNTER_SLOTS`], and the counter it carries; `None` for every other message.
pub const fn counter_slot(msg: &Message) -> Option<(usize, u8)> {
    match *msg {
        Message::GroupSetpointFd { counter, .. } => Some((0, counter)),
        Message::CurrentSetpointFd { counter, .. } => Some((1, counter)),
        Message::ForceSetpointFd { counter, .. } => Some((2, counter)),
        Message::JointPositionSetpointFd { counter, .. } => Some((3, counter)),
        Message::MotorPositionSetpointFd { counter, .. } => Some((4, counter)),
        Message::JointImpedanceSetpointFd { counter, .. } => Some((5, counter)),
        _ => None,
    }
}

/// The CAN FD form of a classic setpoint with `counter`; `None` for every other message.
pub const fn fd_form(msg: &Message, counter: u8) -> Option<Message> {
    Some(match *msg {
        Message::GroupSetpoint { group, values } => Message::GroupSetpointFd {
            group,
            values,
            counter,
        },
        Message::CurrentSetpoint { i_q_a } => Message::CurrentSetpointFd { i_q_a, counter },
        Message::ForceSetpoint { force_n, ff_n } => Message::ForceSetpointFd {
            force_n,
            ff_n,
            counter,
        },
        Message::JointPositionSetpoint {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
        } => Message::JointPositionSetpointFd {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
            counter,
        },
        Message::MotorPositionSetpoint {
            pos_rad,
            vel_rad_s,
            current_ff_a,
        } => Message::MotorPositionSetpointFd {
            pos_rad,
            vel_rad_s,
            current_ff_a,
            counter,
        },
        Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
        } => Message::JointImpedanceSetpointFd {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
            counter,
        },
        _ => return None,
    })
}

/// The classic setpoint a CAN FD form carries (its counter dropped); every other message
/// unchanged. What the receiver follows once the counter is judged.
pub const fn classic_form(msg: &Message) -> Message {
    match *msg {
        Message::GroupSetpointFd { group, values, .. } => Message::GroupSetpoint { group, values },
        Message::CurrentSetpointFd { i_q_a, .. } => Message::CurrentSetpoint { i_q_a },
        Message::ForceSetpointFd { force_n, ff_n, .. } => Message::ForceSetpoint { force_n, ff_n },
        Message::JointPositionSetpointFd {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
            ..
        } => Message::JointPositionSetpoint {
            pos_rad,
            vel_rad_s,
            ff_torque_nm,
        },
        Message::MotorPositionSetpointFd {
            pos_rad,
            vel_rad_s,
            current_ff_a,
            ..
        } => Message::MotorPositionSetpoint {
            pos_rad,
            vel_rad_s,
            current_ff_a,
        },
        Message::JointImpedanceSetpointFd {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
            ..
        } => Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad,
            damping_nms_per_rad,
            setpoint_rad,
            ff_torque_nm,
        },
        m => m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_verdicts_cover_the_circle() {
        assert_eq!(check_counter(None, 200), CounterCheck::First);
        assert_eq!(check_counter(Some(7), 7), CounterCheck::Repeated);
        assert_eq!(check_counter(Some(7), 8), CounterCheck::Next);
        assert_eq!(check_counter(Some(255), 0), CounterCheck::Next);
        assert_eq!(check_counter(Some(7), 10), CounterCheck::Lost(2));
        assert_eq!(check_counter(Some(250), 2), CounterCheck::Lost(7));
        assert_eq!(check_counter(Some(0), 127), CounterCheck::Lost(126));
        assert_eq!(check_counter(Some(0), 128), CounterCheck::Stale);
        assert_eq!(check_counter(Some(8), 7), CounterCheck::Stale);
        // Every (last, received) pair has one verdict; exactly 127 of 256 steps are accepted.
        for last in 0..=255u8 {
            let ok = (0..=255u8)
                .filter(|r| check_counter(Some(last), *r).accepted())
                .count();
            assert_eq!(ok, 127, "last {last}");
        }
    }

    #[test]
    fn every_setpoint_has_an_fd_form_and_back() {
        let classic = [
            Message::GroupSetpoint {
                group: 3,
                values: [1, 2, 3, 4],
            },
            Message::CurrentSetpoint { i_q_a: 1.5 },
            Message::ForceSetpoint {
                force_n: 10.0,
                ff_n: 1.0,
            },
            Message::JointPositionSetpoint {
                pos_rad: 0.1,
                vel_rad_s: 0.2,
                ff_torque_nm: 0.3,
            },
            Message::MotorPositionSetpoint {
                pos_rad: 1.0,
                vel_rad_s: 2.0,
                current_ff_a: 3.0,
            },
            Message::JointImpedanceSetpoint {
                stiffness_nm_per_rad: 1.0,
                damping_nms_per_rad: 2.0,
                setpoint_rad: 0.3,
                ff_torque_nm: 4.0,
            },
        ];
        let mut slots = [false; COUNTER_SLOTS];
        for m in classic {
            let fd = fd_form(&m, 9).unwrap();
            assert!(fd.kind().def().fd_only, "{}", fd.name());
            let (slot, c) = counter_slot(&fd).unwrap();
            assert_eq!(c, 9);
            slots[slot] = true;
            assert_eq!(classic_form(&fd), m);
            assert_eq!(counter_slot(&m), None);
        }
        assert!(slots.iter().all(|s| *s));
        assert_eq!(fd_form(&Message::EmergencyStop, 0), None);
    }
}
