//! Runs the PIL scenario in QEMU and natively and prints how far apart they are.
//!
//! `cargo run -p vlca-pil --release --bin vlca-pil-run -- [seconds]`
use anyhow::Context;
use vlca_pil::core::NativeCore;
use vlca_pil::qemu::{self, QemuTarget};
use vlca_pil::scenario::{self, Scenario};

fn main() -> anyhow::Result<()> {
    let seconds: f64 = match std::env::args().nth(1) {
        Some(s) => s.parse().context("seconds must be a number")?,
        None => Scenario::default().duration_s,
    };
    let sc = Scenario {
        duration_s: seconds,
        ..Scenario::default()
    };
    let image = qemu::build_image()?;
    let wall = std::time::Instant::now();
    let mut target = QemuTarget::boot(&image)?;
    let emulated = scenario::run(&mut target, &sc)?;
    let lines = target.lines;
    let log = target.quit()?;
    let qemu_wall_s = wall.elapsed().as_secs_f64();
    let mut native_core =
        NativeCore::new(vlca_firmware::Node::new(vlca_firmware::Config::default()));
    let native = scenario::run(&mut native_core, &sc)?;
    let d = scenario::compare(&emulated, &native);
    print!("{log}");
    println!(
        "scenario: {seconds} s simulated, {} force steps",
        native.records.len()
    );
    println!(
        "qemu: {qemu_wall_s:.1} s wall, {lines} lines ({:.0} lines/s)",
        lines as f64 / qemu_wall_s
    );
    let peak = native.peak_force_n();
    println!(
        "native peak |F_k| = {peak:.3} N, frames sent = {}",
        native.frames.len()
    );
    println!("max |dF| = {:e} N, max |d duty| = {:e}, records with differing duties = {}, frames equal = {}",
        d.max_force_n, d.max_duty, d.differing_records, d.frames_equal);
    for t_ms in [100u64, 250, 300, 500, 1000, 1400, 2000, 2400, 2900] {
        if let Some(r) = native.records.iter().find(|r| r.t_us == t_ms * 1000) {
            println!(
                "t = {:.3} s: setpoint {:.1} N, F_k {:.2} N, i_q {:.3} A, enabled {}",
                r.t_us as f64 * 1e-6,
                r.setpoint_n,
                r.force_n,
                r.i_q_a,
                r.duties.enabled
            );
        }
    }
    Ok(())
}
