//! One module per experiment of `docs/validation.md` (1 to 15). Each `run` is
//! deterministic (seeded) and returns an [`ExperimentResult`]; the integration tests in
//! `tests/tests/` assert on it and `validation-report` writes it into `docs/validation.md`.

use crate::report::ExperimentResult;
use std::sync::OnceLock;

pub mod closed_loop;
pub mod exp01_open_loop_fr;
pub mod exp02_closed_loop_fr;
pub mod exp03_phase_margins;
pub mod exp04_low_frequency_error;
pub mod exp05_torque_ramp;
pub mod exp06_joint_position_step;
pub mod exp07_continuous_force;
pub mod exp08_peak_force;
pub mod exp09_impact;
pub mod exp10_osc_impedance;
pub mod exp11_osc_up_down;
pub mod exp12_motor_position;
pub mod exp13_heavy_lift;
pub mod exp14_efficiency;
pub mod exp15_materials;
pub mod exp16_beyond;
pub mod leg;

/// An experiment of the registry.
#[derive(Clone, Copy, Debug)]
pub struct Experiment {
    /// Number in `docs/validation.md` (1 to 15).
    pub id: u8,
    /// Runs only with `VLCA_SLOW=1` (CI sets it).
    pub slow: bool,
    /// Runs the experiment.
    pub run: fn() -> ExperimentResult,
}

/// Every experiment, in the order of `docs/validation.md`.
pub const ALL: &[Experiment] = &[
    Experiment {
        id: 1,
        slow: false,
        run: exp01_open_loop_fr::run,
    },
    Experiment {
        id: 2,
        slow: false,
        run: exp02_closed_loop_fr::run,
    },
    Experiment {
        id: 3,
        slow: false,
        run: exp03_phase_margins::run,
    },
    Experiment {
        id: 4,
        slow: false,
        run: exp04_low_frequency_error::run,
    },
    Experiment {
        id: 5,
        slow: false,
        run: exp05_torque_ramp::run,
    },
    Experiment {
        id: 6,
        slow: false,
        run: exp06_joint_position_step::run,
    },
    Experiment {
        id: 7,
        slow: false,
        run: exp07_continuous_force::run,
    },
    Experiment {
        id: 8,
        slow: false,
        run: exp08_peak_force::run,
    },
    Experiment {
        id: 9,
        slow: false,
        run: exp09_impact::run,
    },
    Experiment {
        id: 10,
        slow: false,
        run: exp10_osc_impedance::run,
    },
    Experiment {
        id: 11,
        slow: false,
        run: exp11_osc_up_down::run,
    },
    Experiment {
        id: 12,
        slow: false,
        run: exp12_motor_position::run,
    },
    Experiment {
        id: 13,
        slow: false,
        run: exp13_heavy_lift::run,
    },
    Experiment {
        id: 14,
        slow: false,
        run: exp14_efficiency::run,
    },
    Experiment {
        id: 15,
        slow: false,
        run: exp15_materials::run,
    },
    Experiment {
        id: 16,
        slow: false,
        run: exp16_beyond::run,
    },
];

/// True when the slow experiments should run (`VLCA_SLOW=1`).
pub fn slow_enabled() -> bool {
    std::env::var("VLCA_SLOW").is_ok_and(|v| v == "1")
}

const SLOTS: usize = 32;
static CACHE: [OnceLock<ExperimentResult>; SLOTS] = [const { OnceLock::new() }; SLOTS];

/// The result of experiment `id`, computed once per process (tests in one binary share it).
/// `None` when `id` is not in [`ALL`].
pub fn result(id: u8) -> Option<&'static ExperimentResult> {
    let e = ALL.iter().find(|e| e.id == id)?;
    let slot = CACHE.get(usize::from(id))?;
    Some(slot.get_or_init(e.run))
}

/// The experiments to run in this process: all of them with `VLCA_SLOW=1`, the fast ones
/// otherwise.
pub fn selected() -> impl Iterator<Item = &'static Experiment> {
    let slow = slow_enabled();
    ALL.iter().filter(move |e| slow || !e.slow)
}
