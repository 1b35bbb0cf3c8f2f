//! Instruction counts of one `current_step` and one `force_step` of the unchanged core on the
//! emulated Cortex-M4F (QEMU mps2-an386, `-icount shift=0`): the mean per call over a timed
//! run, and the longest single call over the closed-loop run, not cycles (docs/flashing.md,
//! "Instruction counts").
//!
//! Method: the image times `n` steps with SysTick, whose clock QEMU derives from the virtual
//! clock; under `-icount shift=0` that clock advances 1 ns per instruction, so ticks convert to
//! instructions exactly through a calibration block of known length
//! ([`crate::qemu::CALIBRATION_INSTRUCTIONS`]). The loop overhead is measured with an empty loop
//! of the same length and subtracted. The core is first run in closed loop against the host
//! plant for 0.3 s so that the timed steps take the paths of a running actuator. The counts are
//! deterministic (the emulator counts instructions, not time), so docs quote them exactly and
//! `tests/pil.rs` checks the quoted ones.

use crate::qemu::{self, QemuTarget, CALIBRATION_INSTRUCTIONS};
use crate::scenario::{self, Scenario};

/// Steps timed per loop: both runs stay inside the node's 50 ms command watchdog
/// (`Config::default().safety.watchdog_timeout_ms`), so every timed step takes the enabled path.
pub const N_CURRENT: u16 = 800; // 40 ms at 20 kHz
/// See [`N_CURRENT`].
pub const N_FORCE: u16 = 40; // 40 ms at 1 kHz

/// What one bench run measured.
#[derive(Clone, Debug)]
pub struct Counts {
    /// Instructions per SysTick tick (the calibration).
    pub per_tick: f64,
    /// Mean instructions of one `current_step`.
    pub current_step: f64,
    /// Mean instructions of one `force_step` (PD_m + DOB, force mode).
    pub force_step: f64,
    /// Instructions of the longest single `current_step` over the closed-loop run (boot,
    /// enable, calibration, tracking), to within one SysTick tick ([`Counts::per_tick`]).
    pub current_worst: f64,
    /// The same for `force_step`.
    pub force_worst: f64,
    /// Whether the node was enabled after the warm-up (the timed paths are the enabled ones).
    pub enabled: bool,
    /// The image's log.
    pub log: String,
}

/// Goal of the current step, QEMU instructions (docs/flashing.md, "Instruction counts"): a
/// tenth of the core cycles in a 40 kHz period, for scale.
pub const CURRENT_GOAL: f64 = 425.0;
/// Goal of the force step, QEMU instructions (same).
pub const FORCE_GOAL: f64 = 2000.0;

impl Counts {
    /// The instruction-count table of docs/performance.md (its `pil` section, written by
    /// `performance-report`); `documented_instruction_counts_are_current` looks for it.
    pub fn performance_table(&self) -> String {
        let goal = |v: f64, g: f64| format!("≤ {g:.0}: {}", if v <= g { "met" } else { "MISSED" });
        format!(
            "| QEMU mps2-an386 Cortex-M4F, `-icount shift=0` | instructions | goal |\n\
             |---|---|---|\n\
             | `current_step`, mean per call | {:.0} | {} |\n\
             | `current_step`, longest single call (to within {:.0}) | {:.0} | - |\n\
             | `force_step` (PD_m + DOB, force mode), mean per call | {:.0} | {} |\n\
             | `force_step`, longest single call (to within {:.0}) | {:.0} | - |\n",
            self.current_step,
            goal(self.current_step, CURRENT_GOAL),
            self.per_tick,
            self.current_worst,
            self.force_step,
            goal(self.force_step, FORCE_GOAL),
            self.per_tick,
            self.force_worst,
        )
    }
}

/// Builds and boots the QEMU image and measures the two steps.
pub fn run() -> anyhow::Result<Counts> {
    let image = qemu::build_image()?;
    let mut target = QemuTarget::boot(&image)?;
    let warm = Scenario {
        duration_s: 0.3,
        ..Scenario::default()
    };
    let trace = scenario::run(&mut target, &warm)?;
    let (empty_c, cal0, timing) = target.bench(2, N_CURRENT)?;
    let (current, cal1, worst_c) = target.bench(0, N_CURRENT)?;
    // Back in closed loop for a moment, so the force steps start from a fresh command.
    let again = Scenario {
        duration_s: 0.01,
        ..warm
    };
    scenario::run(&mut target, &again)?;
    let (empty_f, cal3, _) = target.bench(2, N_FORCE)?;
    let (force, cal2, worst_f) = target.bench(1, N_FORCE)?;
    let log = target.quit()?;
    let cal = [cal0, cal1, cal2, cal3];
    anyhow::ensure!(
        cal.iter().all(|&c| c == cal0 && c > 0),
        "calibration not stable: {cal:?}"
    );
    let per_tick = CALIBRATION_INSTRUCTIONS as f64 / cal0 as f64;
    let per_step =
        |ticks: u32, empty: u32, n: u16| (ticks as f64 - empty as f64) * per_tick / n as f64;
    Ok(Counts {
        per_tick,
        current_step: per_step(current, empty_c, N_CURRENT),
        force_step: per_step(force, empty_f, N_FORCE),
        current_worst: worst_c.saturating_sub(timing) as f64 * per_tick,
        force_worst: worst_f.saturating_sub(timing) as f64 * per_tick,
        enabled: trace.records.last().is_some_and(|r| r.duties.enabled),
        log,
    })
}
