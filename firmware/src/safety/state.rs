//! The node state machine in the CiA 402 style.
//!
//! ```text
//!             checks ok              Enable              offsets ok
//!  Disabled ───────────▶ Ready ───────────▶ Calibrating ───────────▶ Enabled
//!     ▲   ◀─────────── (checks bad)    ▲         │ Disable                │ Disable / watchdog
//!     │                                │         ▼                        ▼
//!     │◀──────────────────────────────────── Ready ◀── ─ ─ ─       Stopping (zero force,
//!     │           stop done                                          motor damping)
//!     └──── ClearFaults ──── Fault ◀──── any fault, from every state ────┘
//!
//!  Ready ── Commission ──▶ Commissioning ── done / Disable / checks bad ──▶ Ready
//! ```
//!
//! `Calibrating` is reported as `Ready` on the wire (it lasts a few milliseconds). Leaving
//! `Fault` takes an explicit `ClearFaults`. `Commissioning` drives the bridge with test
//! currents in a frame of its own ([`crate::commission`]), never setpoints.

use vlca_protocol::FaultCode;

/// The states.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum State {
    /// Bridge off; waiting for valid sensors and bus voltage.
    Disabled,
    /// Bridge off; checks pass, an enable is accepted.
    Ready,
    /// Bridge off; measuring the phase-current offsets before enabling.
    Calibrating,
    /// Bridge on, following setpoints.
    Enabled,
    /// Bridge on, zero force with motor damping, then `Disabled`.
    Stopping,
    /// Bridge on with commissioning's test currents; then `Ready`. Beside the other
    /// bridge-on states, so that [`State::drives_bridge`] is one range test.
    Commissioning,
    /// Latched fault; bridge off (after the damped stop for faults that allow it).
    Fault,
}

/// What can happen to the state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// The readiness checks pass (valid sensors, bus voltage in range).
    ChecksOk,
    /// The readiness checks fail (bus voltage missing).
    ChecksBad,
    /// Enable command.
    Enable,
    /// Disable command.
    Disable,
    /// Offsets measured and accepted.
    CalibrationDone,
    /// The command watchdog expired.
    WatchdogExpired,
    /// The damped stop finished.
    StopDone,
    /// A fault was detected (emergency stop included).
    Fault(FaultCode),
    /// Clear-faults command.
    ClearFaults,
    /// Commission command.
    Commission,
    /// Commissioning finished and its results are in the configuration.
    CommissionDone,
}

impl State {
    /// The successor of `self` under `e`. Events that do not apply leave the state unchanged.
    pub const fn next(self, e: Event) -> State {
        use Event as E;
        use State as S;
        match (self, e) {
            (S::Fault, E::ClearFaults) => S::Disabled,
            (S::Fault, _) => S::Fault,
            (_, E::Fault(FaultCode::None)) => self,
            (_, E::Fault(_)) => S::Fault,
            (S::Disabled, E::ChecksOk) => S::Ready,
            (S::Ready, E::ChecksBad) => S::Disabled,
            (S::Ready, E::Enable) => S::Calibrating,
            (S::Ready, E::Commission) => S::Commissioning,
            (S::Commissioning, E::CommissionDone)
            | (S::Commissioning, E::Disable)
            | (S::Commissioning, E::ChecksBad) => S::Ready,
            (S::Calibrating, E::CalibrationDone) => S::Enabled,
            (S::Calibrating, E::Disable) | (S::Calibrating, E::ChecksBad) => S::Ready,
            (S::Enabled, E::Disable) | (S::Enabled, E::WatchdogExpired) => S::Stopping,
            (S::Stopping, E::StopDone) => S::Disabled,
            (s, _) => s,
        }
    }

    /// True when the bridge switches (current control runs).
    pub const fn bridge_active(self) -> bool {
        matches!(self, State::Enabled | State::Stopping)
    }

    /// True when the bridge switches for any reason: current control, or commissioning's test
    /// currents (the electrical checks arm the under-voltage trip on it).
    pub const fn drives_bridge(self) -> bool {
        matches!(
            self,
            State::Enabled | State::Stopping | State::Commissioning
        )
    }

    /// Every state.
    pub const ALL: [State; 7] = [
        State::Disabled,
        State::Ready,
        State::Calibrating,
        State::Enabled,
        State::Stopping,
        State::Fault,
        State::Commissioning,
    ];
}

/// True for the transitions the design allows (self-loops included).
pub const fn legal(from: State, to: State) -> bool {
    use State as S;
    matches!(
        (from, to),
        (S::Disabled, S::Disabled | S::Ready | S::Fault)
            | (
                S::Ready,
                S::Ready | S::Disabled | S::Calibrating | S::Fault | S::Commissioning
            )
            | (S::Commissioning, S::Commissioning | S::Ready | S::Fault)
            | (
                S::Calibrating,
                S::Calibrating | S::Ready | S::Enabled | S::Fault
            )
            | (S::Enabled, S::Enabled | S::Stopping | S::Fault)
            | (S::Stopping, S::Stopping | S::Disabled | S::Fault)
            | (S::Fault, S::Fault | S::Disabled)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn every_transition() {
        use Event as E;
        use State as S;
        let f = E::Fault(FaultCode::OverCurrent);
        let table = [
            (S::Disabled, E::ChecksOk, S::Ready),
            (S::Disabled, E::Enable, S::Disabled),
            (S::Disabled, f, S::Fault),
            (S::Ready, E::ChecksBad, S::Disabled),
            (S::Ready, E::Enable, S::Calibrating),
            (S::Ready, E::Disable, S::Ready),
            (S::Ready, f, S::Fault),
            (S::Calibrating, E::CalibrationDone, S::Enabled),
            (S::Calibrating, E::Disable, S::Ready),
            (S::Calibrating, E::ChecksBad, S::Ready),
            (
                S::Calibrating,
                E::Fault(FaultCode::CurrentOffsetCalibration),
                S::Fault,
            ),
            (S::Enabled, E::Disable, S::Stopping),
            (S::Enabled, E::WatchdogExpired, S::Stopping),
            (S::Enabled, E::Enable, S::Enabled),
            (S::Enabled, f, S::Fault),
            (S::Stopping, E::StopDone, S::Disabled),
            (S::Stopping, E::Enable, S::Stopping),
            (S::Stopping, f, S::Fault),
            (S::Fault, E::ClearFaults, S::Disabled),
            (S::Fault, E::Enable, S::Fault),
            (S::Fault, E::ChecksOk, S::Fault),
            (S::Ready, E::Commission, S::Commissioning),
            (S::Disabled, E::Commission, S::Disabled),
            (S::Enabled, E::Commission, S::Enabled),
            (S::Commissioning, E::CommissionDone, S::Ready),
            (S::Commissioning, E::Disable, S::Ready),
            (S::Commissioning, E::ChecksBad, S::Ready),
            (S::Commissioning, E::Enable, S::Commissioning),
            (S::Commissioning, f, S::Fault),
            (S::Enabled, E::Fault(FaultCode::None), S::Enabled),
        ];
        for (from, ev, to) in table {
            assert_eq!(from.next(ev), to, "{from:?} --{ev:?}-->");
            assert!(legal(from, to));
        }
        assert!(!legal(State::Fault, State::Enabled));
        assert!(!legal(State::Disabled, State::Enabled));
        assert!(!legal(State::Commissioning, State::Enabled));
        assert!(!legal(State::Fault, State::Commissioning));
    }

    fn any_event() -> impl Strategy<Value = Event> {
        prop_oneof![
            Just(Event::ChecksOk),
            Just(Event::ChecksBad),
            Just(Event::Enable),
            Just(Event::Disable),
            Just(Event::CalibrationDone),
            Just(Event::WatchdogExpired),
            Just(Event::StopDone),
            Just(Event::ClearFaults),
            Just(Event::Commission),
            Just(Event::CommissionDone),
            (0u8..30)
                .prop_map(|c| Event::Fault(FaultCode::from_code(c).unwrap_or(FaultCode::None))),
        ]
    }

    proptest! {
        #[test]
        fn no_event_sequence_makes_an_illegal_transition(events in proptest::collection::vec(any_event(), 0..200)) {
            let mut s = State::Disabled;
            for e in events {
                let n = s.next(e);
                prop_assert!(legal(s, n), "{:?} --{:?}--> {:?}", s, e, n);
                if s == State::Fault && n != State::Fault {
                    prop_assert_eq!(e, Event::ClearFaults);
                }
                s = n;
            }
        }
    }
}
