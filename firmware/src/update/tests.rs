//! The update logic against a RAM stand-in for the flash: a whole transfer, every refusal with
//! its status (and that a refused image never reaches the update partition), the window, the
//! trial boot's self-check, and the node refusing enables and motion during a session.

use super::*;
use crate::io::{CurrentSample, ForceSample, Instant};
use crate::{Config, Node};
use std::vec;
use std::vec::Vec;
use vlca_image::{seal, HEADER_LEN, HEADER_OFFSET};
use vlca_protocol::{decode, encode, CanFrame, Message, NmtCommand, NodeId, NodeState};

const CHIP: ChipId = ChipId::Stm32g474re;
const KEY: [u8; 32] = [7; 32];
const SIG: [u8; 64] = [0x5A; 64];

/// A RAM update partition that "verifies" exactly [`SIG`] and records every job.
#[derive(Default)]
struct Ram {
    dfu: Vec<u8>,
    pages_written: u32,
    marked: bool,
    booted_marks: u32,
    trial: bool,
}

impl UpdateStorage for Ram {
    fn write_page(&mut self, offset: u32, data: &[u8]) -> Result<(), StorageError> {
        assert_eq!(offset as usize % PAGE_LEN, 0);
        assert_eq!(data.len() % 8, 0);
        let end = offset as usize + data.len();
        if self.dfu.len() < end {
            self.dfu.resize(end, 0xFF);
        }
        self.dfu[offset as usize..end].copy_from_slice(data);
        self.pages_written += 1;
        Ok(())
    }

    fn verify_and_mark(
        &mut self,
        key: &[u8; 32],
        signature: &[u8; 64],
        image_len: u32,
    ) -> Result<(), StorageError> {
        assert!(image_len as usize <= self.dfu.len());
        if key == &KEY && signature == &SIG {
            self.marked = true;
            Ok(())
        } else {
            Err(StorageError::BadSignature)
        }
    }

    fn boot_state(&mut self) -> Result<BootState, StorageError> {
        Ok(if self.trial {
            BootState::Trial
        } else {
            BootState::Confirmed
        })
    }

    fn mark_booted(&mut self) -> Result<(), StorageError> {
        self.booted_marks += 1;
        self.trial = false;
        Ok(())
    }
}

/// A sealed image of `len` bytes for `chip` speaking `hash`.
fn image(len: usize, chip: ChipId, hash: u64) -> Vec<u8> {
    let mut img: Vec<u8> = (0..len).map(|i| (i * 7 + 3) as u8).collect();
    let h = Header::unsealed(chip, hash, [0, 2, 0]);
    img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN].copy_from_slice(&h.to_bytes());
    seal(&mut img, len).unwrap();
    img
}

fn good_image(len: usize) -> Vec<u8> {
    image(len, CHIP, u64::from(PROTOCOL_HASH))
}

fn updater() -> Updater {
    let mut u = Updater::new();
    u.configure(UpdateConfig {
        chip: CHIP,
        public_key: KEY,
        max_image_len: 16 * 1024,
    });
    u
}

fn disabled() -> NodeView {
    NodeView {
        state: State::Disabled,
        fault: FaultCode::None,
        sensors_ok: true,
        energized: false,
    }
}

fn begin(u: &mut Updater, len: usize) -> Message {
    u.begin(0, &disabled(), len as u32, CHIP as u8, PROTOCOL_HASH)
}

fn status_of(m: &Message) -> UpdateStatus {
    match m {
        Message::UpdateAck { status, .. } | Message::UpdateReport { status, .. } => *status,
        other => panic!("not an update answer: {other:?}"),
    }
}

/// Streams `sig ‖ img` in classic blocks the way a host does: a window at a time, then one
/// `service` call per acknowledgement. Returns every answer.
fn transfer(u: &mut Updater, ram: &mut Ram, sig: &[u8; 64], img: &[u8]) -> Vec<Message> {
    let stream: Vec<u8> = sig.iter().chain(img.iter()).copied().collect();
    let blocks: Vec<[u8; 6]> = stream
        .chunks(6)
        .map(|c| {
            let mut b = [0u8; 6];
            b[..c.len()].copy_from_slice(c);
            b
        })
        .collect();
    let mut out = Vec::new();
    let mut window = match begin(u, img.len()) {
        Message::UpdateAck {
            window,
            status: UpdateStatus::Ok,
            ..
        } => window,
        m => return vec![m],
    };
    let mut next = 0usize;
    let mut end = window as usize;
    while next < blocks.len() {
        while next < end {
            if let Some(m) = u.block(0, BlockKind::Classic, next as u16, &blocks[next]) {
                out.push(m);
                match m {
                    Message::UpdateAck {
                        next_seq,
                        window,
                        status: UpdateStatus::Ok,
                    } => end = next_seq as usize + window as usize,
                    _ => return out,
                }
            }
            next += 1;
        }
        match u.service(0, &disabled(), ram) {
            Some(m @ Message::UpdateAck { window: w, .. }) => {
                out.push(m);
                window = w;
                end = next + window as usize;
            }
            other => panic!("expected an acknowledgement, got {other:?}"),
        }
    }
    out
}

#[test]
fn a_whole_transfer_is_written_verified_and_marked() {
    let img = good_image(5000);
    let (mut u, mut ram) = (updater(), Ram::default());
    let acks = transfer(&mut u, &mut ram, &SIG, &img);
    // The first block's (the full classic window), then one per written page:
    // ceil(5000 / 2048) = 3.
    assert_eq!(acks.len(), 4);
    assert!(acks.iter().all(|m| status_of(m) == UpdateStatus::Ok));
    assert_eq!(ram.pages_written, 3);
    assert_eq!(&ram.dfu[..img.len()], &img[..]);
    // The padding after the image is erased flash.
    assert!(ram.dfu[img.len()..].iter().all(|&b| b == 0xFF));
    assert_eq!(u.phase(), UpdatePhase::Receiving);
    let crc = Header::parse(&img[HEADER_OFFSET..]).unwrap().crc32;
    assert_eq!(u.commit(0, crc), None);
    assert_eq!(u.phase(), UpdatePhase::Committing);
    let r = u.service(0, &disabled(), &mut ram).unwrap();
    assert_eq!(
        r,
        Message::UpdateReport {
            status: UpdateStatus::Ok,
            phase: UpdatePhase::Marked,
            // (64 + 5000) / 6 blocks, rounded up.
            next_seq: 844,
            written: 5000,
        }
    );
    assert!(ram.marked);
    assert_eq!(u.phase(), UpdatePhase::Marked);
    assert!(u.take_reset_request());
    assert!(!u.take_reset_request());
    // Marked: a new begin waits for the reset.
    assert_eq!(status_of(&begin(&mut u, 5000)), UpdateStatus::Busy);
}

#[test]
fn begin_is_refused_with_its_status_before_anything_is_buffered() {
    let mut u = updater();
    let enabled = NodeView {
        state: State::Enabled,
        ..disabled()
    };
    let h = PROTOCOL_HASH;
    let c = CHIP as u8;
    let cases = [
        (u.begin(0, &enabled, 4096, c, h), UpdateStatus::NotDisabled),
        (
            u.begin(
                0,
                &NodeView {
                    state: State::Calibrating,
                    ..disabled()
                },
                4096,
                c,
                h,
            ),
            UpdateStatus::NotDisabled,
        ),
        (
            u.begin(
                0,
                &NodeView {
                    state: State::Fault,
                    ..disabled()
                },
                4096,
                c,
                h,
            ),
            UpdateStatus::NotDisabled,
        ),
        (
            u.begin(0, &disabled(), 4096, ChipId::Stm32g431cb as u8, h),
            UpdateStatus::WrongChip,
        ),
        (
            u.begin(0, &disabled(), 4096, c, h ^ 1),
            UpdateStatus::WrongProtocol,
        ),
        (
            u.begin(0, &disabled(), 16 * 1024 + 1, c, h),
            UpdateStatus::TooLarge,
        ),
        (u.begin(0, &disabled(), 100, c, h), UpdateStatus::BadHeader),
    ];
    for (m, want) in cases {
        assert_eq!(status_of(&m), want);
        assert!(matches!(m, Message::UpdateAck { window: 0, .. }));
    }
    assert!(!u.is_open());
    let mut bare = Updater::new();
    assert_eq!(
        status_of(&begin(&mut bare, 4096)),
        UpdateStatus::NotSupported
    );
    // Ready is as good as disabled.
    let ready = NodeView {
        state: State::Ready,
        ..disabled()
    };
    assert_eq!(status_of(&u.begin(0, &ready, 4096, c, h)), UpdateStatus::Ok);
}

#[test]
fn unsigned_and_wrong_headers_are_refused_before_the_partition_is_touched() {
    let good = good_image(4096);
    let cases = [
        ([0u8; 64], good.clone(), UpdateStatus::Unsigned),
        (
            SIG,
            image(4096, ChipId::Stm32g431cb, u64::from(PROTOCOL_HASH)),
            UpdateStatus::WrongChip,
        ),
        (
            SIG,
            image(4096, CHIP, u64::from(PROTOCOL_HASH) + 1),
            UpdateStatus::WrongProtocol,
        ),
        (
            SIG,
            {
                let mut bad = good.clone();
                bad[HEADER_OFFSET] ^= 0xFF; // magic
                bad
            },
            UpdateStatus::BadHeader,
        ),
    ];
    for (sig, img, want) in cases {
        let (mut u, mut ram) = (updater(), Ram::default());
        let out = transfer(&mut u, &mut ram, &sig, &img);
        // At most the first block's acknowledgement, then the refusal.
        assert!(out.len() <= 2, "{want:?}: {out:?}");
        assert_eq!(status_of(out.last().unwrap()), want);
        assert_eq!(ram.pages_written, 0, "{want:?} wrote the partition");
        assert!(!u.is_open());
    }
}

#[test]
fn a_bad_signature_or_crc_is_never_marked() {
    let img = good_image(3000);
    let crc = Header::parse(&img[HEADER_OFFSET..]).unwrap().crc32;
    let (mut u, mut ram) = (updater(), Ram::default());
    transfer(&mut u, &mut ram, &[0x11; 64], &img);
    assert_eq!(u.commit(0, crc), None);
    let r = u.service(0, &disabled(), &mut ram).unwrap();
    assert_eq!(status_of(&r), UpdateStatus::BadSignature);
    assert!(!ram.marked && !u.take_reset_request());
    assert_eq!(u.phase(), UpdatePhase::Idle);

    // A commit that names another CRC, and a corrupted byte on the way.
    let (mut u, mut ram) = (updater(), Ram::default());
    transfer(&mut u, &mut ram, &SIG, &img);
    assert_eq!(
        status_of(&u.commit(0, crc ^ 1).unwrap()),
        UpdateStatus::CrcMismatch
    );
    let mut corrupt = img.clone();
    corrupt[2500] ^= 0x40;
    let (mut u, mut ram) = (updater(), Ram::default());
    transfer(&mut u, &mut ram, &SIG, &corrupt);
    assert_eq!(
        status_of(&u.commit(0, crc).unwrap()),
        UpdateStatus::CrcMismatch
    );
    assert!(!ram.marked);
}

#[test]
fn commit_before_the_end_is_refused_and_keeps_the_session() {
    let img = good_image(3000);
    let (mut u, _) = (updater(), Ram::default());
    begin(&mut u, img.len());
    u.block(0, BlockKind::Classic, 0, &SIG[..6]);
    assert_eq!(
        status_of(&u.commit(0, 0).unwrap()),
        UpdateStatus::Incomplete
    );
    assert!(u.is_open());
    let mut none = updater();
    assert_eq!(
        status_of(&none.commit(0, 0).unwrap()),
        UpdateStatus::NoSession
    );
}

#[test]
fn stale_gap_overflow_and_block_kind_are_refused_with_their_status() {
    let mut u = updater();
    let window = match begin(&mut u, 4096) {
        Message::UpdateAck { window, .. } => window,
        m => panic!("{m:?}"),
    };
    // Counted in CAN FD blocks until the first block: (64 + 2048) / 62, rounded up.
    assert_eq!(window, 35);
    let d = [0x5A; 6];
    // The first classic block widens it to (64 + 2048) / 6 = 352 blocks from block 0.
    assert_eq!(
        u.block(0, BlockKind::Classic, 0, &d),
        Some(Message::UpdateAck {
            next_seq: 1,
            window: 351,
            status: UpdateStatus::Ok
        })
    );
    assert_eq!(u.block(0, BlockKind::Classic, 1, &d), None);
    let stale = u.block(0, BlockKind::Classic, 0, &d).unwrap();
    assert_eq!(status_of(&stale), UpdateStatus::StaleSequence);
    assert!(matches!(
        stale,
        Message::UpdateAck {
            next_seq: 2,
            window: 350,
            ..
        }
    ));
    // A stale block is answered every time (the host lost the answer); the other refusals
    // once per expected block.
    assert_eq!(u.block(0, BlockKind::Classic, 0, &d), Some(stale));
    assert_eq!(u.block(0, BlockKind::Classic, 2, &d), None);
    let gap = u.block(0, BlockKind::Classic, 5, &d).unwrap();
    assert_eq!(status_of(&gap), UpdateStatus::SequenceGap);
    // The overflow for the same expected block is not sent: one refusal per value.
    assert_eq!(u.block(0, BlockKind::Classic, 352, &d), None);
    assert_eq!(u.block(0, BlockKind::Classic, 3, &d), None);
    // The window ends at block 351, the one that completes the first page.
    assert_eq!(
        u.block(0, BlockKind::Classic, 351, &d)
            .map(|m| status_of(&m)),
        Some(UpdateStatus::SequenceGap)
    );
    assert_eq!(u.block(0, BlockKind::Classic, 4, &d), None);
    let over = u.block(0, BlockKind::Classic, 352, &d).unwrap();
    assert_eq!(status_of(&over), UpdateStatus::WindowOverflow);
    assert!(matches!(
        over,
        Message::UpdateAck {
            next_seq: 5,
            window: 347,
            ..
        }
    ));
    assert_eq!(u.block(0, BlockKind::Classic, 5, &d), None);
    let fd = u.block(0, BlockKind::Fd, 6, &[0x5A; 62]).unwrap();
    assert_eq!(status_of(&fd), UpdateStatus::WrongBlockKind);
    assert!(u.is_open());
}

#[test]
fn the_window_closes_while_a_page_waits_and_reopens_after_it_is_written() {
    let img = good_image(4096);
    let (mut u, mut ram) = (updater(), Ram::default());
    begin(&mut u, img.len());
    let stream: Vec<u8> = SIG.iter().chain(img.iter()).copied().collect();
    for (i, c) in stream.chunks(6).take(352).enumerate() {
        let mut b = [0u8; 6];
        b[..c.len()].copy_from_slice(c);
        let reply = u.block(0, BlockKind::Classic, i as u16, &b);
        assert_eq!(reply.is_some(), i == 0, "block {i}: {reply:?}");
    }
    // Block 352 is beyond the granted window: the page waits for `service`.
    let m = u.block(0, BlockKind::Classic, 352, &[0; 6]).unwrap();
    assert!(matches!(
        m,
        Message::UpdateAck {
            next_seq: 352,
            window: 0,
            status: UpdateStatus::WindowOverflow
        }
    ));
    let ack = u.service(0, &disabled(), &mut ram).unwrap();
    assert_eq!(ram.pages_written, 1);
    match ack {
        Message::UpdateAck {
            next_seq: 352,
            window,
            status: UpdateStatus::Ok,
        } => {
            // The rest of the image: (64 + 4096 - 2112) / 6 rounded up.
            assert_eq!(window, 342);
        }
        m => panic!("{m:?}"),
    }
}

#[test]
fn an_idle_session_times_out_and_an_abort_closes_it() {
    let (mut u, mut ram) = (updater(), Ram::default());
    begin(&mut u, 4096);
    assert_eq!(u.service(SESSION_TIMEOUT_US, &disabled(), &mut ram), None);
    let m = u
        .service(SESSION_TIMEOUT_US + 1, &disabled(), &mut ram)
        .unwrap();
    assert_eq!(status_of(&m), UpdateStatus::Aborted);
    assert!(!u.is_open());
    begin(&mut u, 4096);
    let m = u.control(&disabled(), UpdateCommand::Abort);
    assert_eq!(status_of(&m), UpdateStatus::Aborted);
    assert_eq!(
        status_of(&u.control(&disabled(), UpdateCommand::Abort)),
        UpdateStatus::NoSession
    );
}

fn trial() -> (Updater, Ram) {
    let mut u = updater();
    let mut ram = Ram {
        trial: true,
        ..Ram::default()
    };
    assert_eq!(u.service(0, &disabled(), &mut ram), None);
    assert_eq!(u.phase(), UpdatePhase::Trial);
    (u, ram)
}

#[test]
fn a_trial_boot_passes_after_two_seconds_enabled_and_is_marked_once_the_bridge_is_off() {
    let (mut u, mut ram) = trial();
    // A trial boot takes no update.
    assert_eq!(status_of(&begin(&mut u, 4096)), UpdateStatus::TrialPending);
    let on = NodeView {
        state: State::Enabled,
        energized: true,
        ..disabled()
    };
    assert_eq!(u.service(1_000_000, &on, &mut ram), None);
    // A disable restarts the stretch.
    assert_eq!(u.service(2_000_000, &disabled(), &mut ram), None);
    assert_eq!(u.service(2_500_000, &on, &mut ram), None);
    assert_eq!(u.service(4_400_000, &on, &mut ram), None);
    // Passed at 4.5 s, but the mark erases a flash page: not while the bridge drives, and a
    // fault after the pass does not fail it.
    assert_eq!(u.service(4_500_000, &on, &mut ram), None);
    assert_eq!(u.service(60_000_000, &on, &mut ram), None);
    let damping = NodeView {
        state: State::Fault,
        fault: FaultCode::OverCurrent,
        energized: true,
        ..disabled()
    };
    assert_eq!(u.service(60_000_100, &damping, &mut ram), None);
    assert_eq!(ram.booted_marks, 0);
    assert!(!u.take_reset_request());
    let open = NodeView {
        energized: false,
        ..damping
    };
    let m = u.service(60_000_200, &open, &mut ram).unwrap();
    assert_eq!(status_of(&m), UpdateStatus::Ok);
    assert_eq!(ram.booted_marks, 1);
    assert_eq!(u.phase(), UpdatePhase::Idle);
    assert!(!u.take_reset_request());
}

#[test]
fn a_fault_during_the_trial_fails_it_and_asks_for_the_rollback_reset() {
    let (mut u, mut ram) = trial();
    let faulted = NodeView {
        state: State::Fault,
        fault: FaultCode::OverCurrent,
        sensors_ok: true,
        energized: false,
    };
    let m = u.service(10, &faulted, &mut ram).unwrap();
    assert_eq!(status_of(&m), UpdateStatus::SelfCheckFailed);
    assert!(u.take_reset_request());
    assert_eq!(ram.booted_marks, 0);
    // Nothing marks it afterwards, not even a confirm.
    let m = u.control(&disabled(), UpdateCommand::Confirm);
    assert_eq!(status_of(&m), UpdateStatus::NotConfirmable);
    assert_eq!(u.service(5_000_000, &disabled(), &mut ram), None);
    assert_eq!(ram.booted_marks, 0);
}

#[test]
fn a_host_confirm_needs_plausible_sensors_and_no_fault() {
    let (mut u, mut ram) = trial();
    let blind = NodeView {
        sensors_ok: false,
        ..disabled()
    };
    assert_eq!(
        status_of(&u.control(&blind, UpdateCommand::Confirm)),
        UpdateStatus::NotConfirmable
    );
    assert_eq!(
        status_of(&u.control(&disabled(), UpdateCommand::Confirm)),
        UpdateStatus::Ok
    );
    let m = u.service(1, &disabled(), &mut ram).unwrap();
    assert_eq!(status_of(&m), UpdateStatus::Ok);
    assert_eq!(ram.booted_marks, 1);
    // Not a trial any more.
    assert_eq!(
        status_of(&u.control(&disabled(), UpdateCommand::Confirm)),
        UpdateStatus::NotConfirmable
    );
}

// The node: enables and motion are refused during a session.

fn me() -> NodeId {
    NodeId::actuator(1).unwrap()
}

fn send(node: &mut Node, t_us: u64, to: NodeId, m: &Message) {
    let f: CanFrame = encode(to, m, false).unwrap();
    node.handle_frame(Instant::from_micros(t_us), &f);
}

fn drain(node: &mut Node) -> Vec<Message> {
    let mut v = Vec::new();
    while let Some(f) = node.poll_tx() {
        v.push(decode(&f).unwrap().1);
    }
    v
}

/// A configured node that has seen a sample (ready) at t = 1 ms.
fn ready_node() -> Node {
    let mut n = Node::new(Config::default());
    n.set_update_config(UpdateConfig {
        chip: CHIP,
        public_key: KEY,
        max_image_len: 16 * 1024,
    });
    let s = ForceSample {
        bus_v: 48.0,
        housing_temp_c: 25.0,
        ..ForceSample::default()
    };
    n.force_step(Instant::from_micros(1000), &s);
    drain(&mut n);
    n
}

fn open_session(n: &mut Node) {
    let begin = Message::UpdateBegin {
        image_len: 4096,
        chip: CHIP as u8,
        protocol_hash: PROTOCOL_HASH,
    };
    send(n, 2000, me(), &begin);
    let out = drain(n);
    assert!(
        matches!(
            out[..],
            [Message::UpdateAck {
                status: UpdateStatus::Ok,
                window: 35,
                ..
            }]
        ),
        "{out:?}"
    );
    assert!(n.updating());
}

#[test]
fn an_enable_during_a_session_is_refused_and_answered_busy() {
    let mut n = ready_node();
    open_session(&mut n);
    send(&mut n, 3000, me(), &Message::Nmt(NmtCommand::Enable));
    send(
        &mut n,
        3000,
        NodeId::BROADCAST,
        &Message::Nmt(NmtCommand::Enable),
    );
    let out = drain(&mut n);
    assert_eq!(n.status().state, NodeState::Ready);
    assert_eq!(n.update_refusals(), 2);
    assert!(out.iter().all(|m| matches!(
        m,
        Message::UpdateReport {
            status: UpdateStatus::Busy,
            ..
        }
    )));
    assert_eq!(out.len(), 2);
    // Abort, and the same enable is taken.
    send(
        &mut n,
        4000,
        me(),
        &Message::UpdateControl(UpdateCommand::Abort),
    );
    send(&mut n, 4000, me(), &Message::Nmt(NmtCommand::Enable));
    assert!(!n.updating());
    assert_ne!(n.status().state, NodeState::Disabled);
    assert_eq!(n.update_refusals(), 2);
}

#[test]
fn motion_commands_during_a_session_are_dropped() {
    let mut n = ready_node();
    open_session(&mut n);
    let before = *n.telemetry();
    send(&mut n, 3000, me(), &Message::CurrentSetpoint { i_q_a: 2.0 });
    send(
        &mut n,
        3000,
        me(),
        &Message::ForceSetpoint {
            force_n: 100.0,
            ff_n: 0.0,
        },
    );
    send(
        &mut n,
        3000,
        me(),
        &Message::JointPositionSetpoint {
            pos_rad: 0.1,
            vel_rad_s: 0.0,
            ff_torque_nm: 0.0,
        },
    );
    assert_eq!(n.update_refusals(), 3);
    assert_eq!(n.telemetry().mode, before.mode);
    assert_eq!(n.telemetry().command_age_s, before.command_age_s);
    // The current step keeps the bridge open.
    let d = n.current_step(
        Instant::from_micros(3050),
        &CurrentSample {
            bus_v: 48.0,
            ..CurrentSample::default()
        },
    );
    assert!(!d.enabled);
}

#[test]
fn an_enabled_node_refuses_a_begin() {
    let mut n = ready_node();
    send(&mut n, 2000, me(), &Message::Nmt(NmtCommand::Enable));
    drain(&mut n);
    send(
        &mut n,
        2500,
        me(),
        &Message::UpdateBegin {
            image_len: 4096,
            chip: CHIP as u8,
            protocol_hash: PROTOCOL_HASH,
        },
    );
    let out = drain(&mut n);
    assert!(
        out.iter().any(|m| matches!(
            m,
            Message::UpdateAck {
                status: UpdateStatus::NotDisabled,
                ..
            }
        )),
        "{out:?}"
    );
    assert!(!n.updating());
}

/// The node's own view: a trial that passes while the bridge drives is marked only once the
/// node is disabled, so that no state-page erase stalls a driving current loop.
#[test]
fn a_node_marks_its_passed_trial_only_after_it_is_disabled() {
    let mut n = ready_node();
    let mut ram = Ram {
        trial: true,
        ..Ram::default()
    };
    n.update_service(Instant::from_micros(1500), &mut ram);
    assert_eq!(n.update_phase(), UpdatePhase::Trial);
    send(&mut n, 2000, me(), &Message::Nmt(NmtCommand::Enable));
    let sample = ForceSample {
        bus_v: 48.0,
        housing_temp_c: 25.0,
        ..ForceSample::default()
    };
    // One millisecond of the node: 20 current steps (the default 20 kHz), then the force step.
    let step_ms = |n: &mut Node, t: u64, sample: &ForceSample| {
        for k in 0..20 {
            let c = CurrentSample {
                bus_v: 48.0,
                ..CurrentSample::default()
            };
            n.current_step(Instant::from_micros(t - 1000 + k * 50), &c);
        }
        n.force_step(Instant::from_micros(t), sample);
    };
    let mut enabled_ms = 0;
    for ms in 3..=3000u64 {
        let t = ms * 1000;
        if ms % 10 == 0 {
            // Commands keep the command watchdog fed.
            send(&mut n, t, me(), &Message::CurrentSetpoint { i_q_a: 0.0 });
        }
        step_ms(&mut n, t, &sample);
        n.update_service(Instant::from_micros(t), &mut ram);
        drain(&mut n);
        if n.status().state == NodeState::Enabled {
            enabled_ms += 1;
        }
    }
    // Enabled well past the 2 s the self-check asks for, and never marked meanwhile.
    assert!(enabled_ms > 2500, "enabled for {enabled_ms} ms");
    assert_eq!(n.status().state, NodeState::Enabled);
    assert_eq!(ram.booted_marks, 0);
    send(&mut n, 3_001_000, me(), &Message::Nmt(NmtCommand::Disable));
    let mut marked_at = None;
    for ms in 3002..=4000u64 {
        let t = ms * 1000;
        step_ms(&mut n, t, &sample);
        n.update_service(Instant::from_micros(t), &mut ram);
        drain(&mut n);
        if ram.booted_marks == 1 && marked_at.is_none() {
            marked_at = Some(ms);
            assert!(!matches!(
                n.status().state,
                NodeState::Enabled | NodeState::Stopping
            ));
        }
    }
    assert!(marked_at.is_some(), "never marked after the disable");
    assert_eq!(ram.booted_marks, 1);
    assert_eq!(n.update_phase(), UpdatePhase::Idle);
}

/// The transfer `sig ‖ img` in classic blocks.
fn classic_blocks(sig: &[u8; 64], img: &[u8]) -> Vec<[u8; 6]> {
    let stream: Vec<u8> = sig.iter().chain(img.iter()).copied().collect();
    stream
        .chunks(6)
        .map(|c| {
            let mut b = [0u8; 6];
            b[..c.len()].copy_from_slice(c);
            b
        })
        .collect()
}

/// Streams `blocks` from the acknowledgement `first` (a begin's or a resume's) on, as
/// [`transfer`] does, until every block is sent and written or `stop` blocks were sent.
/// Returns the blocks sent.
fn stream_from(
    u: &mut Updater,
    ram: &mut Ram,
    blocks: &[[u8; 6]],
    first: Message,
    stop: usize,
) -> usize {
    let (mut next, mut end) = match first {
        Message::UpdateAck {
            next_seq,
            window,
            status: UpdateStatus::Ok,
        } => (next_seq as usize, next_seq as usize + window as usize),
        m => panic!("not a grant: {m:?}"),
    };
    let mut sent = 0;
    while next < blocks.len() {
        while next < end {
            if sent == stop {
                return sent;
            }
            if let Some(m) = u.block(0, BlockKind::Classic, next as u16, &blocks[next]) {
                match m {
                    Message::UpdateAck {
                        next_seq,
                        window,
                        status: UpdateStatus::Ok,
                    } => end = next_seq as usize + window as usize,
                    m => panic!("block {next} refused: {m:?}"),
                }
            }
            next += 1;
            sent += 1;
        }
        match u.service(0, &disabled(), ram) {
            Some(Message::UpdateAck {
                next_seq, window, ..
            }) => end = next_seq as usize + window as usize,
            other => panic!("expected an acknowledgement, got {other:?}"),
        }
    }
    sent
}

fn crc_of(img: &[u8]) -> u32 {
    Header::parse(&img[HEADER_OFFSET..]).unwrap().crc32
}

fn resume(u: &mut Updater, img: &[u8]) -> Message {
    u.resume(0, &disabled(), img.len() as u32, crc_of(img))
}

/// Commits and runs the signature check: the report.
fn commit_and_verify(u: &mut Updater, ram: &mut Ram, img: &[u8]) -> Message {
    if let Some(m) = u.commit(0, crc_of(img)) {
        return m;
    }
    u.service(0, &disabled(), ram).unwrap()
}

/// How an interruption ends a session.
#[derive(Clone, Copy, Debug)]
enum Interruption {
    Timeout,
    Abort,
}

fn interrupt(u: &mut Updater, ram: &mut Ram, how: Interruption) {
    let m = match how {
        Interruption::Timeout => u.service(SESSION_TIMEOUT_US + 1, &disabled(), ram).unwrap(),
        Interruption::Abort => u.control(&disabled(), UpdateCommand::Abort),
    };
    assert_eq!(status_of(&m), UpdateStatus::Aborted, "{how:?}");
    assert!(!u.is_open());
}

#[test]
fn an_interrupted_session_resumes_at_its_last_written_page_and_commits() {
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    for how in [Interruption::Timeout, Interruption::Abort] {
        let (mut u, mut ram) = (updater(), Ram::default());
        let first = begin(&mut u, img.len());
        // 1000 blocks: 6000 transfer bytes, 5936 image bytes, 2 pages written and 1840 bytes
        // in the page buffer.
        assert_eq!(stream_from(&mut u, &mut ram, &blocks, first, 1000), 1000);
        assert_eq!(ram.pages_written, 2);
        interrupt(&mut u, &mut ram, how);
        let m = resume(&mut u, &img);
        // The block that holds transfer byte 64 + 4096 (the first not written).
        assert_eq!(
            m,
            Message::UpdateAck {
                next_seq: 693,
                window: 342,
                status: UpdateStatus::Ok
            },
            "{how:?}"
        );
        assert!(u.is_open());
        let sent = stream_from(&mut u, &mut ram, &blocks, m, usize::MAX);
        println!(
            "{how:?}: fresh {} blocks, resumed at block 693: {sent} blocks",
            blocks.len()
        );
        assert_eq!(sent, blocks.len() - 693);
        assert!(sent < blocks.len());
        // The interrupted session's 2 pages, then the other 3 of ceil(9000 / 2048).
        assert_eq!(ram.pages_written, 5);
        assert_eq!(&ram.dfu[..img.len()], &img[..]);
        // The CRC covers the whole image, and the signature (retained) verifies.
        let r = commit_and_verify(&mut u, &mut ram, &img);
        assert_eq!(
            r,
            Message::UpdateReport {
                status: UpdateStatus::Ok,
                phase: UpdatePhase::Marked,
                next_seq: blocks.len() as u16,
                written: 9000,
            },
            "{how:?}"
        );
        assert!(ram.marked);
    }
}

#[test]
fn a_session_interrupted_before_its_commit_resumes_at_its_last_block_and_commits() {
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    let (mut u, mut ram) = (updater(), Ram::default());
    let first = begin(&mut u, img.len());
    assert_eq!(
        stream_from(&mut u, &mut ram, &blocks, first, usize::MAX),
        blocks.len()
    );
    interrupt(&mut u, &mut ram, Interruption::Abort);
    // Every page is written: the block holding the last image byte is sent again, and its
    // acknowledgement (nothing left to write) says so.
    let m = resume(&mut u, &img);
    assert!(
        matches!(
            m,
            Message::UpdateAck {
                next_seq: 1510,
                window: 1,
                ..
            }
        ),
        "{m:?}"
    );
    assert_eq!(
        u.block(0, BlockKind::Classic, 1510, &blocks[1510]),
        Some(Message::UpdateAck {
            next_seq: 1511,
            window: 0,
            status: UpdateStatus::Ok
        })
    );
    assert_eq!(
        status_of(&commit_and_verify(&mut u, &mut ram, &img)),
        UpdateStatus::Ok
    );
    assert_eq!(ram.pages_written, 5);
}

#[test]
fn a_session_still_open_is_resumed_from_its_last_written_page() {
    // A host killed and started again within the session timeout.
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    let (mut u, mut ram) = (updater(), Ram::default());
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 1000);
    assert!(u.is_open());
    let m = resume(&mut u, &img);
    assert!(
        matches!(m, Message::UpdateAck { next_seq: 693, .. }),
        "{m:?}"
    );
    stream_from(&mut u, &mut ram, &blocks, m, usize::MAX);
    assert_eq!(
        status_of(&commit_and_verify(&mut u, &mut ram, &img)),
        UpdateStatus::Ok
    );
    assert!(ram.marked);
}

#[test]
fn a_resume_of_another_length_or_crc_is_not_resumable() {
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    let (mut u, mut ram) = (updater(), Ram::default());
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 1000);
    interrupt(&mut u, &mut ram, Interruption::Abort);
    let (len, crc) = (img.len() as u32, crc_of(&img));
    for (l, c) in [(len + 1, crc), (len - 1, crc), (len, crc ^ 1)] {
        let m = u.resume(0, &disabled(), l, c);
        assert_eq!(
            m,
            Message::UpdateAck {
                next_seq: 0,
                window: 0,
                status: UpdateStatus::NotResumable
            },
            "{l} {c:x}"
        );
        assert!(!u.is_open());
    }
    // An enabled node refuses it as it refuses a begin, and keeps what it retained.
    let enabled = NodeView {
        state: State::Enabled,
        ..disabled()
    };
    assert_eq!(
        status_of(&u.resume(0, &enabled, len, crc)),
        UpdateStatus::NotDisabled
    );
    // The matching resume still continues.
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::Ok);
}

#[test]
fn a_new_begin_or_a_completed_update_leaves_nothing_to_resume() {
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    let (mut u, mut ram) = (updater(), Ram::default());
    // Nothing was ever interrupted.
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 1000);
    interrupt(&mut u, &mut ram, Interruption::Timeout);
    // A begin discards it, even one the node refuses (another image: here another chip).
    let other = u.begin(
        0,
        &disabled(),
        img.len() as u32,
        CHIP as u8 ^ 1,
        PROTOCOL_HASH,
    );
    assert_eq!(status_of(&other), UpdateStatus::WrongChip);
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
    // And a session begun anew leaves nothing once it is interrupted before a page.
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 1000);
    interrupt(&mut u, &mut ram, Interruption::Timeout);
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 10);
    interrupt(&mut u, &mut ram, Interruption::Abort);
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
    // A completed (marked) update.
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 1000);
    interrupt(&mut u, &mut ram, Interruption::Abort);
    let m = resume(&mut u, &img);
    stream_from(&mut u, &mut ram, &blocks, m, usize::MAX);
    assert_eq!(
        status_of(&commit_and_verify(&mut u, &mut ram, &img)),
        UpdateStatus::Ok
    );
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
    // A reset: a new updater, RAM lost.
    let mut u = updater();
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
}

#[test]
fn a_failed_commit_leaves_nothing_to_resume() {
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    let (mut u, mut ram) = (updater(), Ram::default());
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, usize::MAX);
    assert_eq!(
        status_of(&u.commit(0, crc_of(&img) ^ 1).unwrap()),
        UpdateStatus::CrcMismatch
    );
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
}

#[test]
fn a_partly_filled_page_buffer_is_not_counted() {
    let img = good_image(9000);
    let blocks = classic_blocks(&SIG, &img);
    let (mut u, mut ram) = (updater(), Ram::default());
    // 300 blocks: 1736 image bytes, all in the page buffer: nothing to resume.
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 300);
    assert_eq!(ram.pages_written, 0);
    interrupt(&mut u, &mut ram, Interruption::Abort);
    assert_eq!(status_of(&resume(&mut u, &img)), UpdateStatus::NotResumable);
    // 500 blocks: 2936 image bytes, one page written, 888 bytes buffered: resumed at the
    // page, block (64 + 2048) / 6.
    let first = begin(&mut u, img.len());
    stream_from(&mut u, &mut ram, &blocks, first, 500);
    assert_eq!(ram.pages_written, 1);
    assert!(matches!(
        u.report(UpdateStatus::Ok),
        Message::UpdateReport {
            next_seq: 500,
            written: 2048,
            ..
        }
    ));
    interrupt(&mut u, &mut ram, Interruption::Timeout);
    let m = resume(&mut u, &img);
    assert!(
        matches!(m, Message::UpdateAck { next_seq: 352, .. }),
        "{m:?}"
    );
    assert!(matches!(
        u.report(UpdateStatus::Ok),
        Message::UpdateReport {
            next_seq: 352,
            written: 2048,
            ..
        }
    ));
    stream_from(&mut u, &mut ram, &blocks, m, usize::MAX);
    assert_eq!(&ram.dfu[..img.len()], &img[..]);
    assert_eq!(
        status_of(&commit_and_verify(&mut u, &mut ram, &img)),
        UpdateStatus::Ok
    );
}

#[test]
fn an_update_resume_frame_reaches_the_update_logic() {
    let mut n = ready_node();
    open_session(&mut n);
    send(
        &mut n,
        0,
        me(),
        &Message::UpdateControl(UpdateCommand::Abort),
    );
    drain(&mut n);
    // Nothing written: not resumable, answered over the bus.
    send(
        &mut n,
        0,
        me(),
        &Message::UpdateResume {
            image_len: 4096,
            image_crc: 0,
        },
    );
    let out = drain(&mut n);
    assert!(
        out.iter().any(|m| matches!(
            m,
            Message::UpdateAck {
                status: UpdateStatus::NotResumable,
                ..
            }
        )),
        "{out:?}"
    );
}

#[test]
fn what_an_interruption_retains_is_a_small_fixed_record() {
    let retained = core::mem::size_of::<Option<Retained>>();
    println!(
        "retained for a resume: {retained} bytes; the update logic: {} bytes",
        core::mem::size_of::<Updater>()
    );
    // Length, kind, signature, header, written count and CRC state: no page buffer.
    assert!(retained < 200, "{retained}");
}
