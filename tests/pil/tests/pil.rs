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
use std::path::PathBuf;
use vlca_pil::core::NativeCore;
use vlca_pil::qemu::{self, QemuTarget};
use vlca_pil::scenario::{self, Scenario};
use vlca_pil::update::{self, Demo, Tick};
use vlca_protocol::update_host::HostPhase;
use vlca_protocol::UpdateStatus;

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

/// The two versions of the update demo's image, and the bootloader (docs/flashing.md, "The QEMU
/// demo"): version 1 as a flat image for ACTIVE, version 2 as the host sends it.
/// `name` keeps the files of tests that run at once apart.
fn update_demo(name: &str) -> (PathBuf, PathBuf, update::Version) {
    let builds = update::build().expect("build the bootloader and the update image");
    let elf = std::fs::read(&builds.image).expect("read the update image");
    let v1 = update::make_version(&elf, [1, 0, 0]).expect("version 1");
    let v2 = update::make_version(&elf, [2, 0, 0]).expect("version 2");
    assert_ne!(v1.flat, v2.flat, "the versions differ in their headers");
    let dir = qemu::boards_dir().join("qemu-update/target");
    let v1_elf = update::write_image(&v1, &dir, &format!("{name}-v1")).expect("write v1");
    (builds.bootloader, v1_elf, v2)
}

fn version(v: [u8; 3]) -> vlca_protocol::FwVersion {
    vlca_protocol::FwVersion {
        major: v[0],
        minor: v[1],
        patch: v[2],
    }
}

/// Boots the bootloader with version 1, sends version 2 over the link, and returns the demo
/// once version 2 runs as a trial boot.
fn update_to_v2(boot: &std::path::Path, v1: &std::path::Path, v2: &update::Version) -> Demo {
    let wall = std::time::Instant::now();
    let mut demo = Demo::boot(boot, v1).expect("boot the bootloader with version 1");
    // A few ticks with plausible sensors: the node is ready, as a real one on its bus.
    assert_eq!(update::idle(&mut demo, 10).expect("idle"), Tick::Done);
    assert_eq!(demo.version().expect("version query"), version([1, 0, 0]));
    let run = update::update(&mut demo, v2, 60_000).expect("update over the link");
    println!(
        "update: {} bytes in {} frames, {:.3} s emulated, {:.2} s wall (boot included: {:.2} s)",
        v2.flat.len(),
        run.frames_sent,
        run.emulated_s,
        run.wall_s,
        wall.elapsed().as_secs_f64()
    );
    assert_eq!(run.phase, HostPhase::Done, "the node marked the image");
    assert!(run.reset, "the node reset for the swap");
    assert_eq!(demo.resets, 1);
    // Version 2 booted by the bootloader after the swap, as a trial.
    assert_eq!(demo.version().expect("version query"), version(v2.version));
    assert_eq!(update::idle(&mut demo, 5).expect("idle"), Tick::Done);
    let mut tx = Vec::new();
    demo.tick(&mut tx).expect("tick");
    let begin = vlca_protocol::Message::UpdateBegin {
        image_len: v2.flat.len() as u32,
        chip: update::CHIP as u8,
        protocol_hash: vlca_protocol::PROTOCOL_HASH,
    };
    let refused = demo.send(&begin).expect("begin during the trial");
    assert!(
        refused.iter().any(|f| matches!(
            vlca_protocol::decode(f),
            Ok((
                _,
                vlca_protocol::Message::UpdateAck {
                    status: UpdateStatus::TrialPending,
                    ..
                }
            ))
        )),
        "a trial boot refuses another update until confirmed"
    );
    demo
}

/// The update end to end in QEMU: the bootloader boots version 1, the host sends version 2 over
/// the emulated UART (SLCAN frames, in lockstep with the force ticks), the node marks it and
/// resets into the bootloader, which swaps; version 2 boots as a trial, is confirmed, and stays
/// after another reset.
#[test]
#[ignore = "needs qemu-system-arm; run by the QEMU stage of scripts/test.sh"]
fn qemu_update_swaps_confirms_and_stays() {
    let (boot, v1, v2) = update_demo("swap");
    let mut demo = update_to_v2(&boot, &v1, &v2);
    demo.confirm(100).expect("confirm the trial boot");
    demo.reset().expect("emulated reset");
    assert_eq!(demo.resets, 2);
    assert_eq!(update::idle(&mut demo, 5).expect("idle"), Tick::Done);
    assert_eq!(
        demo.version().expect("version query"),
        version(v2.version),
        "a confirmed update stays after a reset"
    );
    let log = demo.quit().expect("QEMU exits cleanly");
    println!("{log}");
    assert_eq!(log.matches("vlca-boot: swapped").count(), 1, "{log}");
    assert!(!log.contains("rolled back"), "{log}");
    assert!(!log.contains("invalid"), "{log}");
}

/// A failing self-check rolls back: version 2 boots as a trial, a sample trips a fault (an
/// over-current), the node reports `self_check_failed` and resets, and the bootloader restores
/// version 1.
#[test]
#[ignore = "needs qemu-system-arm; run by the QEMU stage of scripts/test.sh"]
fn qemu_update_rolls_back_a_failing_trial() {
    let (boot, v1, v2) = update_demo("rollback");
    let mut demo = update_to_v2(&boot, &v1, &v2);
    let fault = vlca_firmware::CurrentSample {
        i_a_a: 1000.0,
        ..update::idle_current_sample()
    };
    let mut reset = false;
    for _ in 0..20 {
        let mut tx = Vec::new();
        let tick = demo
            .tick_with(&fault, &update::idle_force_sample(), &mut tx)
            .expect("tick");
        if tick == Tick::Reset {
            reset = true;
            break;
        }
    }
    assert!(reset, "the failed trial resets: {:?}", demo.reports());
    assert!(
        demo.reports().contains(&UpdateStatus::SelfCheckFailed),
        "{:?}",
        demo.reports()
    );
    assert_eq!(update::idle(&mut demo, 5).expect("idle"), Tick::Done);
    assert_eq!(
        demo.version().expect("version query"),
        version([1, 0, 0]),
        "the bootloader rolled back to version 1"
    );
    let log = demo.quit().expect("QEMU exits cleanly");
    println!("{log}");
    assert!(log.contains("vlca-boot: rolled back"), "{log}");
}
