//! Processor in the loop: the unchanged core in QEMU (mps2-an386, `-icount shift=0`) against the
//! host plant over the emulated UART, compared with the same scenario run natively.
//!
//! Ignored by default (it needs `qemu-system-arm` and builds the thumbv7em image); the QEMU
//! stage of `scripts/test.sh` runs it with `--ignored`.
//!
//! Tolerance. Both builds run the same Rust source through the same sequence of IEEE-754
//! single-precision operations: Rust never contracts `a * b + c` into a fused multiply-add
//! unless the source asks for it, the x86-64 build uses SSE (no x87 extended precision), the
//! Cortex-M4F's FPv4-SP runs round-to-nearest without flush-to-zero after reset (FPSCR = 0), and
//! QEMU emulates it with IEEE-exact softfloat. The expected difference is therefore zero, bit for
//! bit. The test allows 1e-6 on a duty (about 8 ulp at 0.5) and 1e-3 N on the plant force (5e-6
//! of the 200 N step) so that a one-ulp difference in a transcendental routine, should the core
//! ever call a platform one, passes through the stable loop without failing the test; anything
//! larger is a real divergence (an uninitialised value, a target-dependent branch, a different
//! configuration) and fails it. The measured difference is printed.
use vlca_pil::core::NativeCore;
use vlca_pil::qemu::{self, QemuTarget};
use vlca_pil::scenario::{self, Scenario};

const DUTY_TOL: f32 = 1e-6;
const FORCE_TOL_N: f64 = 1e-3;

#[test]
#[ignore = "needs qemu-system-arm; run by the QEMU stage of scripts/test.sh"]
fn qemu_matches_native_in_closed_loop() {
    let sc = Scenario {
        duration_s: std::env::var("VLCA_PIL_SECONDS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(2.0),
        ..Scenario::default()
    };
    let image = qemu::build_image().expect("build and seal the QEMU image");
    let wall = std::time::Instant::now();
    let mut target = QemuTarget::boot(&image).expect("boot QEMU");
    let emulated = scenario::run(&mut target, &sc).expect("closed loop in QEMU");
    let log = target.quit().expect("QEMU exits cleanly");
    assert!(
        !log.contains("invalid"),
        "the image failed its header check: {log}"
    );
    let mut native_core =
        NativeCore::new(vlca_firmware::Node::new(vlca_firmware::Config::default()));
    let native = scenario::run(&mut native_core, &sc).expect("native closed loop");
    let d = scenario::compare(&emulated, &native);
    let peak = native.peak_force_n();
    println!(
        "PIL {} s ({} force steps) in {:.1} s wall: max |dF| = {:e} N, max |d duty| = {:e}, \
         {} records differ, frames equal = {}, native peak |F_k| = {peak:.1} N, {} frames",
        sc.duration_s,
        native.records.len(),
        wall.elapsed().as_secs_f64(),
        d.max_force_n,
        d.max_duty,
        d.differing_records,
        d.frames_equal,
        native.frames.len()
    );
    // The comparison only means something if the loop really ran: enabled, and tracking the
    // 200 N step (mean error over 1.0..1.5 s, after the transient, under 5 % of the step).
    let hold: Vec<_> = native
        .records
        .iter()
        .filter(|r| (1_000_000..1_500_000).contains(&r.t_us))
        .collect();
    if sc.duration_s >= 1.5 {
        let mean_err = hold
            .iter()
            .map(|r| (r.force_n - r.setpoint_n as f64).abs())
            .sum::<f64>()
            / hold.len().max(1) as f64;
        println!("mean |F_k - setpoint| over 1.0..1.5 s: {mean_err:.2} N");
        assert!(hold.iter().all(|r| r.duties.enabled), "node not enabled");
        assert!(
            mean_err < 0.05 * sc.force_amplitude_n as f64,
            "force loop does not track: {mean_err} N"
        );
    }
    assert!(d.same_length, "different numbers of records");
    assert!(d.frames_equal, "the two cores sent different frames");
    assert!(d.max_duty <= DUTY_TOL, "duties diverge by {}", d.max_duty);
    assert!(
        d.max_force_n <= FORCE_TOL_N,
        "force diverges by {} N",
        d.max_force_n
    );
}

/// The instruction counts docs/flashing.md quotes ("Instruction counts") are the ones the core
/// has now: QEMU counts instructions, not time, so the figures are exact and a change to the
/// core that moves them must refresh the docs (`cargo run -p vlca-pil --release --bin
/// vlca-pil-bench`).
#[test]
#[ignore = "needs qemu-system-arm; run by the QEMU stage of scripts/test.sh"]
fn documented_instruction_counts_are_current() {
    let c = vlca_pil::bench::run().expect("bench in QEMU");
    assert!(c.enabled, "the timed steps must take the enabled path");
    let doc = include_str!("../../../docs/flashing.md");
    // The means are exact. A longest single call is counted in whole SysTick ticks
    // (`Counts::per_tick` instructions), and where that tick falls against the call depends on
    // how long the image waited for the host's frames, so a call near a tick boundary reads one
    // tick apart between runs: the documented figure must match to within that resolution, which
    // the tables state ("to within 40"). A change of more than a tick still fails.
    let tick = c.per_tick;
    let worst = |prefix: &str, measured: f64| -> f64 {
        let documented = documented_number(doc, prefix)
            .unwrap_or_else(|| panic!("docs/flashing.md has no row \"{prefix} N |\""));
        assert!(
            (documented - measured).abs() <= tick + 0.5,
            "docs/flashing.md is stale: \"{prefix}\" says {documented:.0}, measured {measured:.0} \
             (resolution {tick:.0})"
        );
        documented
    };
    let documented = vlca_pil::bench::Counts {
        current_worst: worst("| current_step, worst | ", c.current_worst),
        force_worst: worst("| force_step, worst | ", c.force_worst),
        ..c.clone()
    };
    let rows = [
        format!("| current_step | {:.0} |", c.current_step),
        format!("| force_step | {:.0} |", c.force_step),
        format!(
            "| current + force (the tick that runs both, as the boards' interrupt does) | {:.0} |",
            c.current_step + c.force_step
        ),
    ];
    println!(
        "{rows:?}; worst {:.0} / {:.0}",
        c.current_worst, c.force_worst
    );
    for row in rows {
        assert!(
            doc.contains(&row),
            "docs/flashing.md is stale: it must contain \"{row}\""
        );
    }
    let perf = include_str!("../../../docs/performance.md");
    let table = documented.performance_table();
    assert!(
        perf.contains(&table),
        "docs/performance.md is stale: its `pil` section must be\n{}\n\
         (`cargo run -p vlca-tests --bin performance-report -- --only pil`)",
        c.performance_table()
    );
}

/// The number that follows `prefix` in `doc` (up to the next `|`), if the row is there.
fn documented_number(doc: &str, prefix: &str) -> Option<f64> {
    let rest = &doc[doc.find(prefix)? + prefix.len()..];
    rest[..rest.find('|')?].trim().replace(' ', "").parse().ok()
}
