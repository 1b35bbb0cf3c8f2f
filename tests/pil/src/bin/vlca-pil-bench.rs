//! Instruction counts of one `current_step` and one `force_step` of the unchanged core on the
//! emulated Cortex-M4F (QEMU mps2-an386, `-icount shift=0`), against the cycle budget of a
//! 170 MHz STM32G4 at 20 kHz and 40 kHz.
//!
//! `cargo run -p vlca-pil --release --bin vlca-pil-bench`
//!
//! Method: the image times `n` steps with SysTick, whose clock QEMU derives from the virtual
//! clock; under `-icount shift=0` that clock advances 1 ns per instruction, so ticks convert to
//! instructions exactly through a calibration block of known length (102 001 instructions). The
//! loop overhead is measured with an empty loop of the same length and subtracted. The core is
//! first run in closed loop against the host plant for 0.3 s so that the timed steps take the
//! paths of a running actuator.
use vlca_pil::qemu::{self, QemuTarget, CALIBRATION_INSTRUCTIONS};
use vlca_pil::scenario::{self, Scenario};

/// STM32G431/G474 maximum core clock, Hz (data sheets DS12589, DS12288).
const CORE_HZ: f64 = 170e6;
/// Goals (docs/flashing.md, "Instruction counts"): 10 % of a 40 kHz budget for the current step,
/// 2000 for force.
const CURRENT_GOAL: f64 = 425.0;
const FORCE_GOAL: f64 = 2000.0;
/// Steps timed per loop: both runs stay inside the node's 50 ms command watchdog
/// (`Config::default().safety.watchdog_timeout_ms`), so every timed step takes the enabled path.
const N_CURRENT: u16 = 800; // 40 ms at 20 kHz
const N_FORCE: u16 = 40; // 40 ms at 1 kHz

fn main() -> anyhow::Result<()> {
    let image = qemu::build_image()?;
    let mut target = QemuTarget::boot(&image)?;
    let warm = Scenario {
        duration_s: 0.3,
        ..Scenario::default()
    };
    let trace = scenario::run(&mut target, &warm)?;
    let (empty_c, cal0) = target.bench(2, N_CURRENT)?;
    let (current, cal1) = target.bench(0, N_CURRENT)?;
    // Back in closed loop for a moment, so the force steps start from a fresh command.
    let again = Scenario {
        duration_s: 0.01,
        ..warm
    };
    scenario::run(&mut target, &again)?;
    let (empty_f, cal3) = target.bench(2, N_FORCE)?;
    let (force, cal2) = target.bench(1, N_FORCE)?;
    let log = target.quit()?;
    print!("{log}");
    let cal = [cal0, cal1, cal2, cal3];
    anyhow::ensure!(
        cal.iter().all(|&c| c == cal0 && c > 0),
        "calibration not stable: {cal:?}"
    );
    let per_tick = CALIBRATION_INSTRUCTIONS as f64 / cal0 as f64;
    let per_step =
        |ticks: u32, empty: u32, n: u16| (ticks as f64 - empty as f64) * per_tick / n as f64;
    let enabled = trace.records.last().is_some_and(|r| r.duties.enabled);
    println!(
        "QEMU mps2-an386 Cortex-M4F, -icount shift=0: {per_tick:.2} instructions per SysTick tick, mean of {N_CURRENT} current / {N_FORCE} force steps, node {} after 0.3 s of closed loop (PD_m + DOB, 200 N)",
        if enabled { "enabled" } else { "disabled" }
    );
    println!(
        "| step | instructions | % of 20 kHz budget (8500) | % of 40 kHz budget (4250) | goal |"
    );
    println!("|---|---|---|---|---|");
    for (name, instr, goal) in [
        (
            "current_step",
            per_step(current, empty_c, N_CURRENT),
            CURRENT_GOAL,
        ),
        ("force_step", per_step(force, empty_f, N_FORCE), FORCE_GOAL),
    ] {
        let b20 = CORE_HZ / 20e3;
        let b40 = CORE_HZ / 40e3;
        println!(
            "| {name} | {instr:.0} | {:.1} % | {:.1} % | <= {goal:.0}: {} |",
            100.0 * instr / b20,
            100.0 * instr / b40,
            if instr <= goal { "met" } else { "MISSED" }
        );
    }
    let tick = per_step(current, empty_c, N_CURRENT) + per_step(force, empty_f, N_FORCE);
    println!(
        "| current + force (the tick that runs both, as the boards' interrupt does) | {tick:.0} | {:.1} % | {:.1} % | - |",
        100.0 * tick / (CORE_HZ / 20e3),
        100.0 * tick / (CORE_HZ / 40e3)
    );
    Ok(())
}
