//! Firmware update over the bus, end to end on the simulated board: the real core's update
//! logic over embassy-boot's updater and bootloader on a flash that can lose power at any
//! write (docs/flashing.md, "Update over the bus").
//!
//! The power-cut sweeps cut at about 250 flash operations spread over the scenario by default
//! (about a second); with `VLCA_SLOW=1`, which CI's `.ci/run` sets, or `VLCA_UPDATE_SWEEP=all`
//! they cut at every single one (5692 each, about 7 s for both).

use vlca_image::ChipId;
use vlca_protocol::{Message, NodeId, UpdatePhase, UpdateStatus};
use vlca_sim::bus::BusConfig;
use vlca_sim::update::{
    host_update, sealed_image, BootOutcome, HostPhase, Layout, RunEnd, Signer, UpdateRig, RIG_NODE,
};

const CHIP: ChipId = ChipId::Stm32g431cb;
const V1: [u8; 3] = [0, 1, 0];
const V2: [u8; 3] = [0, 2, 0];
/// 12 KiB images on the 16 KiB layout: the last active page stays unused, as in a real layout.
const LEN: usize = 12 * 1024 + 100;

fn node() -> NodeId {
    NodeId::actuator(RIG_NODE).unwrap()
}

struct Setup {
    rig: UpdateRig,
    signer: Signer,
    v1: Vec<u8>,
    v2: Vec<u8>,
}

fn setup(seed: u64) -> Setup {
    let signer = Signer::from_seed([42; 32]);
    let v1 = sealed_image(LEN, CHIP, V1, 1);
    let v2 = sealed_image(LEN, CHIP, V2, 2);
    let rig = UpdateRig::new(Layout::SMALL, CHIP, signer.public_key(), &v1, seed);
    Setup {
        rig,
        signer,
        v1,
        v2,
    }
}

fn image(version: [u8; 3], trial: bool) -> BootOutcome {
    BootOutcome::Image { version, trial }
}

fn confirmed(s: &Setup, app: &mut vlca_sim::update::App) {
    let reports = s.rig.confirm(app, 5);
    assert!(
        reports.iter().any(|m| matches!(
            m,
            Message::UpdateReport {
                status: UpdateStatus::Ok,
                phase: UpdatePhase::Idle,
                ..
            }
        )),
        "{reports:?}"
    );
}

#[test]
fn an_update_over_the_bus_swaps_in_the_new_image_at_the_next_boot() {
    for fd in [false, true] {
        let s = setup(1);
        assert_eq!(s.rig.boot(), image(V1, false));
        let mut app = s.rig.app();
        let sig = s.signer.sign(&s.v2);
        let mut host = host_update(node(), &s.v2, &sig, fd).unwrap();
        let (end, t) = s
            .rig
            .run_bus(&mut app, &mut host, BusConfig::default(), 20_000);
        assert_eq!(end, RunEnd::Reset, "fd {fd}");
        assert_eq!(host.phase(), HostPhase::Done);
        assert_eq!(host.stats().naks, 0, "fd {fd}: {:?}", host.stats());
        assert!(t.frames as u32 >= host.total_blocks());
        // The old image still runs until the reset; the bootloader swaps.
        assert_eq!(s.rig.partitions().active.contents()[..LEN], s.v1[..]);
        assert_eq!(s.rig.boot(), image(V2, true));
        assert_eq!(s.rig.partitions().active.contents()[..LEN], s.v2[..]);
        let mut app = s.rig.app();
        confirmed(&s, &mut app);
        assert_eq!(s.rig.boot(), image(V2, false), "fd {fd}");
    }
}

#[test]
fn enables_and_motion_commands_during_an_update_are_refused_and_the_update_lands() {
    let s = setup(6);
    s.rig.boot();
    let mut app = s.rig.app();
    let sig = s.signer.sign(&s.v2);
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    // Half-way: a session is open.
    assert_eq!(
        s.rig.run_direct(&mut app, Some(&mut host), 3),
        RunEnd::TimedOut
    );
    assert!(app.node.updating());
    let before = app.node.status();
    let now = vlca_firmware::Instant::from_micros(app.t_us);
    for m in [
        Message::Nmt(vlca_protocol::NmtCommand::Enable),
        Message::ForceSetpoint {
            force_n: 200.0,
            ff_n: 0.0,
        },
        Message::CurrentSetpoint { i_q_a: 3.0 },
    ] {
        let f = vlca_protocol::encode(node(), &m, false).unwrap();
        app.node.handle_frame(now, &f);
    }
    let group = Message::GroupSetpoint {
        group: 0,
        values: [100, 100, 100, 100],
    };
    let f = vlca_protocol::encode(NodeId::BROADCAST, &group, false).unwrap();
    app.node.handle_frame(now, &f);
    assert_eq!(app.node.status(), before);
    assert_eq!(app.node.status().state, vlca_protocol::NodeState::Ready);
    assert_eq!(app.node.update_refusals(), 3);
    // The update goes on and lands.
    assert_eq!(
        s.rig.run_direct(&mut app, Some(&mut host), 5_000),
        RunEnd::Reset
    );
    assert_eq!(s.rig.boot(), image(V2, true));
}

#[test]
fn a_failing_self_check_rolls_back_at_the_next_reset() {
    let s = setup(2);
    s.rig.boot();
    let mut app = s.rig.app();
    let sig = s.signer.sign(&s.v2);
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    assert_eq!(
        s.rig.run_direct(&mut app, Some(&mut host), 5_000),
        RunEnd::Reset
    );
    assert_eq!(s.rig.boot(), image(V2, true));
    // The new image faults during its trial (an over-current at its first steps).
    let mut app = s.rig.app();
    s.rig.run_direct(&mut app, None, 2);
    app.node.report_fault(
        vlca_firmware::Instant::from_micros(app.t_us),
        vlca_protocol::FaultCode::OverCurrent,
    );
    assert_eq!(s.rig.run_direct(&mut app, None, 100), RunEnd::Reset);
    assert_eq!(s.rig.boot(), image(V1, false));
    assert_eq!(s.rig.partitions().active.contents()[..LEN], s.v1[..]);
    // A trial that nobody confirms rolls back too.
    let mut app = s.rig.app();
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    assert_eq!(
        s.rig.run_direct(&mut app, Some(&mut host), 5_000),
        RunEnd::Reset
    );
    assert_eq!(s.rig.boot(), image(V2, true));
    let mut app = s.rig.app();
    assert_eq!(s.rig.run_direct(&mut app, None, 50), RunEnd::TimedOut);
    assert_eq!(s.rig.boot(), image(V1, false));
}

/// The update partition's bytes now.
fn dfu(s: &Setup) -> Vec<u8> {
    s.rig.partitions().dfu.contents()
}

#[test]
fn a_wrong_key_chip_or_protocol_is_refused_and_the_old_image_stays() {
    let s = setup(3);
    s.rig.boot();
    let other = Signer::from_seed([7; 32]);
    let cases = [
        (
            "another key",
            s.v2.clone(),
            other.sign(&s.v2),
            UpdateStatus::BadSignature,
            true,
        ),
        (
            "unsigned",
            s.v2.clone(),
            [0; 64],
            UpdateStatus::Unsigned,
            false,
        ),
        (
            "another chip",
            sealed_image(LEN, ChipId::Stm32g474re, V2, 2),
            s.signer
                .sign(&sealed_image(LEN, ChipId::Stm32g474re, V2, 2)),
            UpdateStatus::WrongChip,
            false,
        ),
    ];
    for (what, img, sig, want, writes) in cases {
        let before = dfu(&s);
        let mut app = s.rig.app();
        let mut host = host_update(node(), &img, &sig, false).unwrap();
        let end = s.rig.run_direct(&mut app, Some(&mut host), 3_000);
        assert_eq!(end, RunEnd::HostFinished, "{what}");
        assert_eq!(host.phase(), HostPhase::Failed(want), "{what}");
        // Refused before the partition is touched, except the signature, which can only be
        // checked over the written image; nothing is marked either way.
        assert_eq!(dfu(&s) == before, !writes, "{what}");
        assert_eq!(s.rig.boot(), image(V1, false), "{what}");
    }
    // Another protocol hash: in the begin, refused at once.
    let mut app = s.rig.app();
    let f = vlca_protocol::encode(
        node(),
        &Message::UpdateBegin {
            image_len: LEN as u32,
            chip: CHIP as u8,
            protocol_hash: vlca_protocol::PROTOCOL_HASH ^ 0x8000_0000,
        },
        false,
    )
    .unwrap();
    app.node
        .handle_frame(vlca_firmware::Instant::from_micros(1), &f);
    let answer = app
        .node
        .poll_tx()
        .map(|f| vlca_protocol::decode(&f).unwrap().1);
    assert!(
        matches!(
            answer,
            Some(Message::UpdateAck {
                status: UpdateStatus::WrongProtocol,
                ..
            })
        ),
        "{answer:?}"
    );
}

#[test]
fn lost_and_corrupted_frames_are_retried_until_the_update_lands() {
    let s = setup(4);
    s.rig.boot();
    let mut app = s.rig.app();
    let sig = s.signer.sign(&s.v2);
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    host.max_restarts = 10;
    let bus = BusConfig {
        drop_prob: 0.01,
        corrupt_prob: 0.01,
        undetected_corrupt_prob: 0.0003,
        seed: 9,
        ..BusConfig::default()
    };
    let (end, _) = s.rig.run_bus(&mut app, &mut host, bus, 60_000);
    assert_eq!(end, RunEnd::Reset, "{:?} {:?}", host.phase(), host.stats());
    let st = host.stats();
    // Lost blocks were refused as gaps and sent again, or resent after a silence; a block
    // corrupted past the bus's CRC failed the image CRC at the commit, and the host began
    // again.
    assert!(st.naks + st.timeouts > 0, "{st:?}");
    println!("{st:?}; {} blocks in the transfer", host.total_blocks());
    assert_eq!(s.rig.boot(), image(V2, true));
}

#[test]
fn a_corrupted_image_is_never_marked() {
    // Every block corrupted past the CRC: the node's CRC check refuses the commit, and the
    // host gives up after its restarts; the old image stays.
    let s = setup(5);
    s.rig.boot();
    let mut app = s.rig.app();
    let sig = s.signer.sign(&s.v2);
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    host.max_restarts = 1;
    let bus = BusConfig {
        undetected_corrupt_prob: 0.05,
        seed: 3,
        ..BusConfig::default()
    };
    let (end, _) = s.rig.run_bus(&mut app, &mut host, bus, 30_000);
    assert_ne!(end, RunEnd::Reset);
    assert!(
        matches!(host.phase(), HostPhase::Failed(_)),
        "{:?}",
        host.phase()
    );
    assert_eq!(s.rig.boot(), image(V1, false));
}

/// One scenario with the power cut at flash operation `cut` (or none): boot v1, update to v2,
/// reset, boot (the swap), confirm, reset, boot. After a cut the board reboots, runs a few
/// milliseconds unconfirmed, and reboots, three times (a trial nobody confirms rolls back);
/// with `second`, the power fails again that many operations after it came back (inside the
/// resumed swap or rollback, typically), and the board keeps rebooting. Every boot that
/// completes must hold exactly v1 or exactly v2. Returns the operations the scenario took and
/// whether the second cut happened (a recovery shorter than `second` never reaches it).
fn scenario(cut: Option<u64>, second: Option<u64>, fd: bool) -> (u64, bool) {
    let s = setup(cut.unwrap_or(0) ^ 0x55);
    let sig = s.signer.sign(&s.v2);
    s.rig.flash.borrow_mut().cut_at(cut);
    let valid = |b: BootOutcome, when: &str| match b {
        BootOutcome::Image { version, .. } if version == V1 || version == V2 => {
            let active = s.rig.partitions().active.contents();
            let want = if version == V1 { &s.v1 } else { &s.v2 };
            assert_eq!(
                &active[..LEN],
                &want[..],
                "cut {cut:?} then {second:?}, {when}: image bytes"
            );
        }
        other => panic!("cut {cut:?} then {second:?}, {when}: {other:?}"),
    };
    let after_cut = || {
        let flash = &s.rig.flash;
        flash.borrow_mut().power_on();
        if let Some(off) = second {
            let at = flash.borrow().ops() + off;
            flash.borrow_mut().cut_at(Some(at));
        }
        let mut again = false;
        for round in 0..3 {
            match s.rig.boot() {
                BootOutcome::PowerLost => {
                    again = true;
                    flash.borrow_mut().power_on();
                    continue;
                }
                b => valid(b, &format!("boot {round} after the cut")),
            }
            let mut app = s.rig.app();
            s.rig.run_direct(&mut app, None, 5);
            again |= !flash.borrow().powered();
            flash.borrow_mut().power_on();
        }
        valid(s.rig.boot(), "the last boot");
        (flash.borrow().ops(), again)
    };
    let steps = || -> Option<()> {
        if s.rig.boot() == BootOutcome::PowerLost {
            return None;
        }
        let mut app = s.rig.app();
        let mut host = host_update(node(), &s.v2, &sig, fd).unwrap();
        if s.rig.run_direct(&mut app, Some(&mut host), 5_000) != RunEnd::Reset {
            return None;
        }
        if s.rig.boot() != image(V2, true) {
            return None;
        }
        let mut app = s.rig.app();
        s.rig.confirm(&mut app, 5);
        if !s.rig.flash.borrow().powered() {
            return None;
        }
        assert_eq!(
            s.rig.boot(),
            image(V2, false),
            "cut {cut:?}: the confirmed image"
        );
        Some(())
    };
    match steps() {
        Some(()) => (s.rig.flash.borrow().ops(), false),
        None => {
            assert!(cut.is_some(), "the scenario failed without a cut");
            after_cut()
        }
    }
}

/// Every flash operation with `VLCA_SLOW=1` (CI) or `VLCA_UPDATE_SWEEP=all`, else about 250
/// cut points spread over the whole scenario, plus its last operations (the confirm's).
fn sweep(fd: bool) {
    let (total, _) = scenario(None, None, fd);
    let all = std::env::var("VLCA_UPDATE_SWEEP").is_ok_and(|v| v == "all")
        || std::env::var("VLCA_SLOW").is_ok_and(|v| v == "1");
    let step = if all { 1 } else { (total / 250).max(1) };
    let mut points = 0;
    let mut doubles = 0;
    for cut in (0..total).step_by(step as usize) {
        scenario(Some(cut), None, fd);
        points += 1;
        // Every 4th point also loses the power a second time, somewhere in the recovery
        // (a full swap takes about 4100 operations on this layout).
        if points % 4 == 0 && scenario(Some(cut), Some(cut * 7919 % 4200), fd).1 {
            doubles += 1;
        }
    }
    for cut in total.saturating_sub(4)..total {
        scenario(Some(cut), None, fd);
    }
    println!(
        "{}: power cut at {points} of {total} flash operations (every {step}th), {doubles} of \
         them cut a second time during the recovery: always the old or the new image",
        if fd { "CAN FD" } else { "classic" }
    );
    assert!(points >= 250, "{points}");
    assert!(doubles > 0, "no second cut reached a recovery");
}

#[test]
fn a_power_cut_at_any_flash_operation_leaves_a_bootable_valid_image() {
    sweep(false);
}

#[test]
fn a_power_cut_at_any_flash_operation_of_a_can_fd_update_leaves_a_valid_image() {
    sweep(true);
}

#[test]
fn without_the_state_guard_a_torn_state_erase_mixes_the_images() {
    // Why `StateGuard` is there: embassy-boot 0.7 alone, on the same scenario, bricks the
    // node when the power fails during the state-page erase of `mark_booted` (the
    // sweep found it). Find that erase: the first operation of the confirm.
    let s = setup(0x55);
    let sig = s.signer.sign(&s.v2);
    let mut bare = s.rig;
    bare.guard = false;
    bare.boot();
    let mut app = bare.app();
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    assert_eq!(
        bare.run_direct(&mut app, Some(&mut host), 5_000),
        RunEnd::Reset
    );
    assert_eq!(bare.boot(), image(V2, true));
    // mark_booted: the progress-invalidation word, then the erase of the state page.
    let erase = bare.flash.borrow().ops() + 1;
    let after_torn_erase = |seed: u64, guard: bool, cut: u64| {
        let s = setup(seed);
        let mut rig = s.rig;
        rig.guard = guard;
        rig.boot();
        let mut app = rig.app();
        let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
        rig.run_direct(&mut app, Some(&mut host), 5_000);
        rig.boot();
        rig.flash.borrow_mut().cut_at(Some(cut));
        let mut app = rig.app();
        rig.confirm(&mut app, 5);
        rig.flash.borrow_mut().power_on();
        rig.boot()
    };
    let mut bricked = 0;
    for seed in 0..32u64 {
        if after_torn_erase(seed, false, erase) == BootOutcome::Invalid {
            bricked += 1;
        }
        // With the guard, its zeroing of the magic comes first and the erase one later: a cut
        // at either leaves a valid image.
        for cut in [erase, erase + 1] {
            let b = after_torn_erase(seed, true, cut);
            assert!(
                matches!(b, BootOutcome::Image { .. }),
                "seed {seed}, cut {cut}: {b:?}"
            );
        }
    }
    // With the guard the same cut leaves a valid image (the sweep above covers it).
    assert!(bricked > 0, "no torn erase bricked the bare bootloader");
    println!("bare embassy-boot: {bricked} of 32 torn state erases bricked the node");
}

/// Runs `host` against the served boards of `sim` (paced as a host would: a few frames per
/// millisecond) until it finishes or `max_s` pass.
fn serve_update(
    sim: &mut vlca_sim::update::UpdatableActuators,
    host: &mut vlca_sim::update::HostUpdate,
    max_s: f64,
) {
    let t0 = sim.time_s();
    while !host.finished() && sim.time_s() - t0 < max_s {
        let now_us = (sim.time_s() * 1e6) as u64;
        for _ in 0..4 {
            match host.poll(now_us) {
                Some(f) => sim.send(f).unwrap(),
                None => break,
            }
        }
        sim.step_until(sim.time_s() + 1e-3);
        let now_us = (sim.time_s() * 1e6) as u64;
        while let Some(f) = sim.recv() {
            host.on_frame(now_us, &f);
        }
    }
}

fn version_reply(sim: &mut vlca_sim::update::UpdatableActuators, id: u8) -> Option<[u8; 3]> {
    let to = NodeId::actuator(id).unwrap();
    let q = vlca_protocol::encode(to, &Message::VersionQuery, false).unwrap();
    while sim.recv().is_some() {}
    sim.send(q).unwrap();
    sim.step_until(sim.time_s() + 5e-3);
    std::iter::from_fn(|| sim.recv())
        .filter_map(|f| vlca_protocol::decode(&f).ok())
        .find_map(|(from, m)| match m {
            Message::VersionReply { firmware, .. } if from == to => {
                Some([firmware.major, firmware.minor, firmware.patch])
            }
            _ => None,
        })
}

#[test]
fn a_served_board_reboots_into_the_update_and_an_unconfirmed_trial_rolls_back() {
    use vlca_sim::update::{updatable_actuators, FactoryImage};
    let signer = Signer::from_seed([42; 32]);
    let factory = FactoryImage {
        layout: Layout::SMALL,
        chip: CHIP,
        public_key: signer.public_key(),
        image_len: 4096,
        version: V1,
    };
    let mut sim =
        updatable_actuators(vlca_sim::ActuatorSimConfig::default(), &[1, 2], factory).unwrap();
    sim.step_until(0.05);
    assert_eq!(version_reply(&mut sim, 1), Some(V1));
    let v2 = sealed_image(6000, CHIP, V2, 9);
    let mut host = host_update(node(), &v2, &signer.sign(&v2), false).unwrap();
    serve_update(&mut sim, &mut host, 5.0);
    assert_eq!(host.phase(), HostPhase::Done, "{:?}", host.stats());
    // The node asked for the reset with its report; the swap stalls it for a while.
    sim.step_until(sim.time_s() + 2.0);
    let b = sim.core(0).unwrap();
    assert_eq!((b.version(), b.boots()), (V2, 2));
    assert_eq!(sim.core(1).unwrap().version(), V1, "node 2 was not updated");
    assert_eq!(version_reply(&mut sim, 1), Some(V2));
    assert_eq!(version_reply(&mut sim, 2), Some(V1));
    // Nobody confirmed the trial: the next reset rolls it back.
    let now = sim.now();
    sim.core_mut(0).unwrap().reset(now);
    sim.step_until(sim.time_s() + 2.0);
    assert_eq!(sim.core(0).unwrap().version(), V1);
    assert_eq!(version_reply(&mut sim, 1), Some(V1));
}

/// Several boards on one bus under the host's shared stream (`FleetRig`, the algorithm of
/// `vlca flash --bus`): every node marks the image and boots it, and broadcasting the blocks
/// takes clearly less time than sending each node its own.
#[test]
fn a_fleet_rig_updates_every_node_and_broadcast_beats_one_stream_per_node() {
    use vlca_sim::update::{FleetRig, Sharing};
    let signer = Signer::from_seed([9; 32]);
    let v1 = sealed_image(4096, ChipId::Stm32g431cb, [1, 0, 0], 1);
    let v2 = sealed_image(8192, ChipId::Stm32g431cb, [2, 0, 0], 2);
    let sig = signer.sign(&v2);
    let rigs = |n: usize| -> Vec<UpdateRig> {
        (0..n)
            .map(|i| {
                UpdateRig::new(
                    Layout::SMALL,
                    ChipId::Stm32g431cb,
                    signer.public_key(),
                    &v1,
                    i as u64,
                )
            })
            .collect()
    };
    let mut seconds = Vec::new();
    for broadcast in [true, false] {
        let sharing = Sharing {
            broadcast,
            hold_us: 60_000,
        };
        let mut f = FleetRig::new(rigs(3), &v2, &sig, false, sharing, BusConfig::default())
            .expect("three boards");
        let t = f.run(60_000);
        assert!(f.finished(), "broadcast {broadcast}: {t:?}");
        for s in f.sessions() {
            assert_eq!(s.phase(), HostPhase::Done, "node {}", s.node());
        }
        for (o, swap_s) in f.boot_all() {
            assert_eq!(o, image([2, 0, 0], true));
            assert!(swap_s > 0.0);
        }
        assert!(t.bus_load() > 0.0 && t.bus_load() <= 1.0, "{t:?}");
        seconds.push(t.elapsed_s);
    }
    println!(
        "3 nodes, 8 KiB, classic CAN: broadcast {:.2} s, one stream per node {:.2} s",
        seconds[0], seconds[1]
    );
    assert!(seconds[0] < 0.6 * seconds[1], "{seconds:?}");
    // No boards, or more than the node ids: refused, not a panic.
    let sharing = Sharing {
        broadcast: true,
        hold_us: 60_000,
    };
    assert!(FleetRig::new(Vec::new(), &v2, &sig, false, sharing, BusConfig::default()).is_err());
    assert!(FleetRig::new(rigs(16), &v2, &sig, false, sharing, BusConfig::default()).is_err());
}

/// Sends `m` to the rig's node.
fn send_to_node(app: &mut vlca_sim::update::App, m: &Message) {
    let f = vlca_protocol::encode(node(), m, false).unwrap();
    app.node
        .handle_frame(vlca_firmware::Instant::from_micros(app.t_us), &f);
}

/// Half a transfer, then the host goes away: silent for the session timeout, or aborting
/// (Ctrl-C). Returns the application with the interrupted session.
fn interrupted(s: &Setup, fd: bool, abort: bool) -> vlca_sim::update::App {
    assert_eq!(s.rig.boot(), image(V1, false));
    let mut app = s.rig.app();
    let sig = s.signer.sign(&s.v2);
    let mut host = host_update(node(), &s.v2, &sig, fd).unwrap();
    assert_eq!(
        s.rig.run_direct(&mut app, Some(&mut host), 3),
        RunEnd::TimedOut
    );
    assert!(app.node.updating());
    assert!(host.acked_blocks() > 0 && host.acked_blocks() < host.total_blocks());
    if abort {
        send_to_node(
            &mut app,
            &Message::UpdateControl(vlca_protocol::UpdateCommand::Abort),
        );
    }
    // Nobody on the bus for longer than the session timeout.
    s.rig.run_direct(&mut app, None, 5_100);
    assert!(!app.node.updating());
    app
}

#[test]
fn an_interrupted_update_resumes_at_the_last_written_page_and_boots_the_new_image() {
    for (fd, abort) in [(false, false), (false, true), (true, false)] {
        let s = setup(21);
        let mut app = interrupted(&s, fd, abort);
        let sig = s.signer.sign(&s.v2);
        let mut host = host_update(node(), &s.v2, &sig, fd).unwrap();
        host.set_resume(true);
        host.start_at(app.t_us);
        host.start_at(app.t_us);
        assert_eq!(
            s.rig.run_direct(&mut app, Some(&mut host), 5_000),
            RunEnd::Reset,
            "fd {fd}, abort {abort}"
        );
        assert_eq!(host.phase(), HostPhase::Done);
        let (from, sent, total) = (
            host.resumed_from(),
            host.stats().blocks_sent,
            host.total_blocks(),
        );
        println!(
            "{}, {}: resumed at block {from}, {sent} blocks sent of the transfer's {total}",
            if fd { "CAN FD" } else { "classic" },
            if abort { "aborted" } else { "timed out" },
        );
        assert!(from > 0, "fd {fd}, abort {abort}");
        assert!(
            sent < u64::from(total),
            "fd {fd}, abort {abort}: {sent} of {total}"
        );
        assert_eq!(sent, u64::from(total - from), "fd {fd}, abort {abort}");
        assert_eq!(s.rig.boot(), image(V2, true), "fd {fd}, abort {abort}");
        let mut app = s.rig.app();
        confirmed(&s, &mut app);
        assert_eq!(s.rig.boot(), image(V2, false));
    }
}

#[test]
fn a_reset_between_the_interruption_and_the_resume_makes_the_host_begin_again() {
    let s = setup(22);
    let _ = interrupted(&s, false, false);
    // The power goes (a reset): RAM, and with it what the node retained, is lost.
    assert_eq!(s.rig.boot(), image(V1, false));
    let mut app = s.rig.app();
    let sig = s.signer.sign(&s.v2);
    let mut host = host_update(node(), &s.v2, &sig, false).unwrap();
    host.set_resume(true);
    host.start_at(app.t_us);
    assert_eq!(
        s.rig.run_direct(&mut app, Some(&mut host), 5_000),
        RunEnd::Reset
    );
    assert_eq!(host.phase(), HostPhase::Done);
    assert_eq!(host.resumed_from(), 0);
    // Refused (`not_resumable`), not a silence the host gave up on.
    assert_eq!(host.stats().timeouts, 0, "{:?}", host.stats());
    assert!(host.stats().blocks_sent >= u64::from(host.total_blocks()));
    assert_eq!(s.rig.boot(), image(V2, true));
}
