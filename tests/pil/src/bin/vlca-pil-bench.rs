//! Instruction counts of one `current_step` and one `force_step` of the unchanged core on the
//! emulated Cortex-M4F (QEMU mps2-an386, `-icount shift=0`): QEMU instruction counts, the mean
//! per call over a timed run, not cycles (the worst case per call is not measured yet).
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
/// Goals (docs/flashing.md, "Instruction counts"), in instructions: 425 for the current step
/// (a tenth of the core cycles in a 40 kHz period, for scale), 2000 for force.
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
    println!("| step | QEMU instruction count, mean per call | goal |");
    println!("|---|---|---|");
    for (name, instr, goal) in [
        (
            "current_step",
            per_step(current, empty_c, N_CURRENT),
            CURRENT_GOAL,
        ),
        ("force_step", per_step(force, empty_f, N_FORCE), FORCE_GOAL),
    ] {
        println!(
            "| {name} | {instr:.0} | <= {goal:.0}: {} |",
            if instr <= goal { "met" } else { "MISSED" }
        );
    }
    let tick = per_step(current, empty_c, N_CURRENT) + per_step(force, empty_f, N_FORCE);
    println!(
        "| current + force (the tick that runs both, as the boards' interrupt does) | {tick:.0} | - |"
    );
    // Instructions are not cycles (loads, divisions, branches and flash wait states cost more on
    // the chip), so the counts are not shares of a cycle budget; for scale only: a 170 MHz core
    // has this many cycles per 20 kHz / 40 kHz period.
    println!(
        "for scale, not a budget: {:.0} / {:.0} core cycles per 20 kHz / 40 kHz period at 170 MHz",
        CORE_HZ / 20e3,
        CORE_HZ / 40e3
    );
    Ok(())
}
