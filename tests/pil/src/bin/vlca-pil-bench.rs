//! Instruction counts of one `current_step` and one `force_step` of the unchanged core on the
//! emulated Cortex-M4F (QEMU mps2-an386, `-icount shift=0`): QEMU instruction counts, the mean
//! per call over a timed run, and the longest single call over the closed-loop run; not cycles.
//!
//! `cargo run -p vlca-pil --release --bin vlca-pil-bench`
//!
//! Method: the image times `n` steps with SysTick, whose clock QEMU derives from the virtual
//! clock; under `-icount shift=0` that clock advances 1 ns per instruction, so ticks convert to
//! instructions exactly through a calibration block of known length (102 001 instructions). The
//! loop overhead is measured with an empty loop of the same length and subtracted. The core is
//! first run in closed loop against the host plant for 0.3 s so that the timed steps take the
//! paths of a running actuator.
use vlca_pil::bench::{self, CURRENT_GOAL, FORCE_GOAL, N_CURRENT, N_FORCE};

/// STM32G431/G474 maximum core clock, Hz (data sheets DS12589, DS12288).
const CORE_HZ: f64 = 170e6;

fn main() -> anyhow::Result<()> {
    let c = bench::run()?;
    print!("{}", c.log);
    let (per_tick, enabled) = (c.per_tick, c.enabled);
    println!(
        "QEMU mps2-an386 Cortex-M4F, -icount shift=0: {per_tick:.2} instructions per SysTick tick, mean of {N_CURRENT} current / {N_FORCE} force steps, node {} after 0.3 s of closed loop (PD_m + DOB, 200 N)",
        if enabled { "enabled" } else { "disabled" }
    );
    println!("| step | QEMU instruction count, mean per call | goal |");
    println!("|---|---|---|");
    for (name, instr, goal) in [
        ("current_step", c.current_step, CURRENT_GOAL),
        ("force_step", c.force_step, FORCE_GOAL),
    ] {
        println!(
            "| {name} | {instr:.0} | <= {goal:.0}: {} |",
            if instr <= goal { "met" } else { "MISSED" }
        );
    }
    let tick = c.current_step + c.force_step;
    println!(
        "| current + force (the tick that runs both, as the boards' interrupt does) | {tick:.0} | - |"
    );
    println!();
    println!(
        "| step | QEMU instruction count, longest single call over the 0.31 s closed-loop run (to within {per_tick:.0}) |"
    );
    println!("|---|---|");
    println!("| current_step, worst | {:.0} |", c.current_worst);
    println!("| force_step, worst | {:.0} |", c.force_worst);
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
