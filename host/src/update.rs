//! `vlca flash --bus`: a firmware update over the bus to one node or to every node of a bus
//! (docs/flashing.md, "Update over the bus").
//!
//! Each node runs its own session ([`vlca_protocol::update_host::HostUpdate`], the one
//! implementation the simulator's update tests drive too). The nodes of one run share the data
//! blocks: while every open session wants the same block and every node's window grants it,
//! the block goes out once, broadcast (`UpdateData` to node 0); a node that lost a block (it
//! answers `sequence_gap`) or whose window is still closed falls behind and gets its blocks
//! addressed until it catches up, while the others wait. Windows end at the node's page
//! boundary, which is the same block for every node of one image, so the nodes write their
//! pages at the same time and the broadcast stream resumes after each page.
//!
//! After the transfer the host waits for each node's reboot (its `VersionReply` with the new
//! image's version) and, with [`Options::confirm`], confirms the trial boot. Success is only
//! the new version reported by the node. Until a commit marks the swap the old image stays
//! active, so an interrupted update is simply run again; with [`Options::resume`] each node
//! is first asked to resume (`UpdateResume`) from the last page it wrote, and begins at block
//! 0 only if it cannot. Nodes that resume at different blocks are served by the catch-up
//! above: the one furthest behind gets its blocks addressed until the others' block is its
//! own, then the broadcast stream goes on.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use vlca_protocol::update::MAX_IMAGE_LEN;
use vlca_protocol::update_host::{HostPhase, HostUpdate};
use vlca_protocol::{
    decode, encode, CanFrame, FwVersion, Message, NodeId, UpdateCommand, UpdateStatus,
};

use crate::error::{exit, HostError, Result};
use crate::transport::Transport;

/// The image to send: its bytes (flash contents from the application's start, the sealed
/// length), its header, and the signature over them.
#[derive(Clone, Debug)]
pub struct UpdateImage {
    /// The image's header.
    pub header: vlca_image::Header,
    /// The update bytes (what the update partition receives).
    pub bytes: Vec<u8>,
    /// The Ed25519 signature (`vlca image sign`).
    pub signature: [u8; 64],
}

/// How the update runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// CAN FD blocks (62 bytes) instead of classic ones (6 bytes).
    pub fd: bool,
    /// Frames the host sends per second at most: the bus's capacity less the nodes' telemetry
    /// (a classic data block takes about 130 µs at 1 Mbit/s).
    pub frames_per_s: f64,
    /// Share the data blocks between nodes (broadcast); false sends every block to each node.
    pub broadcast: bool,
    /// How long a node whose window is open waits for the others' windows before it is served
    /// alone: longer than a page write (43 ms on the STM32G4).
    pub hold: Duration,
    /// Silence after which a node counts as gone.
    pub give_up: Duration,
    /// How long the reboot (the bootloader's swap) may take before the node reports the new
    /// version.
    pub reboot_timeout: Duration,
    /// Send `UpdateControl confirm` after the reboot, so that the new image stays.
    pub confirm: bool,
    /// Ask each node to resume an interrupted update first (`vlca flash` unless
    /// `--no-resume`); false begins every node at block 0.
    pub resume: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            fd: false,
            frames_per_s: 4000.0,
            broadcast: true,
            hold: Duration::from_millis(60),
            give_up: Duration::from_secs(3),
            reboot_timeout: Duration::from_secs(15),
            confirm: false,
            resume: true,
        }
    }
}

/// How one node's update ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The node reports the new image's version (and, with `--confirm`, confirmed it).
    Updated,
    /// The node refused the update (its status says why); its image is unchanged.
    Refused,
    /// The node did not answer (before or during the transfer).
    Silent,
    /// The node marked the image but never reported the new version after its reset.
    NotRebooted,
    /// The node runs the new version but refused the confirm: the next reset rolls it back.
    NotConfirmed,
    /// The host was interrupted (Ctrl-C): the session was aborted, the old image stays.
    Interrupted,
}

impl Outcome {
    /// The exit code of a run whose worst outcome is this one.
    pub fn exit_code(self) -> i32 {
        match self {
            Outcome::Updated => exit::OK,
            Outcome::Refused | Outcome::NotConfirmed => exit::REJECTED,
            Outcome::Silent => exit::NO_NODE,
            Outcome::NotRebooted => exit::FAILURE,
            Outcome::Interrupted => exit::INTERRUPTED,
        }
    }

    fn rank(self) -> u8 {
        match self {
            Outcome::Updated => 0,
            Outcome::NotConfirmed => 1,
            Outcome::NotRebooted => 2,
            Outcome::Silent => 3,
            Outcome::Refused => 4,
            Outcome::Interrupted => 5,
        }
    }
}

/// The exit code of a whole run: success only when every node was updated.
pub fn exit_code(results: &[NodeResult]) -> i32 {
    results
        .iter()
        .map(|r| r.outcome)
        .max_by_key(|o| o.rank())
        .map_or(exit::NO_NODE, Outcome::exit_code)
}

/// One node's result.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NodeResult {
    /// Node id.
    pub id: u8,
    /// Version before the update (its `VersionReply`), if it answered.
    pub old_version: Option<String>,
    /// Version it reported after the reboot, if it did.
    pub new_version: Option<String>,
    /// How it ended.
    pub outcome: Outcome,
    /// The node's refusal (`not_disabled`, `bad_signature`, ...), if any.
    pub status: Option<String>,
    /// Seconds from the start to the outcome.
    pub seconds: f64,
    /// Data blocks sent to this node (broadcast ones included), resends included.
    pub blocks_sent: u64,
    /// Blocks in the transfer.
    pub blocks: u32,
    /// The block the node resumed at (0: the transfer began at block 0).
    pub resumed_from: u32,
}

/// What the progress callback sees of a node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Node id.
    pub id: u8,
    /// Blocks the node acknowledged.
    pub acked: u32,
    /// Blocks in the transfer.
    pub total: u32,
    /// The block the node resumed at (0: it began at block 0).
    pub resumed_from: u32,
    /// Where it stands, in words (`streaming`, `rebooting`, `updated`, ...).
    pub stage: &'static str,
}

/// The host's checks of an image before anything is sent: a protocol hash other than this
/// host's, an image too long for the begin, or an unsealed header.
pub fn check_image(image: &UpdateImage) -> Result<()> {
    let h = &image.header;
    if h.protocol_hash != u64::from(vlca_protocol::PROTOCOL_HASH) {
        return Err(HostError::Check(format!(
            "the image speaks protocol 0x{:08x}, this host 0x{:08x}: rebuild one of them",
            h.protocol_hash,
            vlca_protocol::PROTOCOL_HASH
        )));
    }
    if image.bytes.len() > MAX_IMAGE_LEN as usize || image.bytes.len() != h.image_len as usize {
        return Err(HostError::Check(format!(
            "image of {} bytes: an update carries 1..={MAX_IMAGE_LEN} bytes, its sealed length",
            image.bytes.len()
        )));
    }
    if h.chip == vlca_image::ChipId::Mps2An386 {
        return Err(HostError::Check(
            "an image for the QEMU target: it has no bootloader to update".into(),
        ));
    }
    Ok(())
}

fn version_text(v: FwVersion) -> String {
    v.to_string()
}

/// Asks `nodes` for their versions for `window`; returns what each answered.
pub fn versions(
    bus: &mut dyn Transport,
    nodes: &[NodeId],
    window: Duration,
) -> Result<Vec<Option<FwVersion>>> {
    let mut out = vec![None; nodes.len()];
    for n in nodes {
        crate::client::send(bus, *n, &Message::VersionQuery)?;
    }
    let start = Instant::now();
    while start.elapsed() < window && out.iter().any(Option::is_none) {
        let Some(f) = bus.recv_timeout(window.saturating_sub(start.elapsed()))? else {
            break;
        };
        if let Ok((from, Message::VersionReply { firmware, .. })) = decode(&f) {
            if let Some(i) = nodes.iter().position(|n| *n == from) {
                out[i] = Some(firmware);
            }
        }
    }
    Ok(out)
}

/// The next frame of the shared stream: control frames first, then a broadcast block when
/// every open session wants it and may have it, else the block of the node furthest behind,
/// else a resend to a silent node ([`vlca_protocol::update_share`], which the simulator's
/// several-node figures drive too).
fn next_frame(
    sessions: &mut [HostUpdate],
    now_us: u64,
    held_since: &mut Option<u64>,
    opts: &Options,
) -> Option<CanFrame> {
    let sharing = vlca_protocol::update_share::Sharing {
        broadcast: opts.broadcast,
        hold_us: opts.hold.as_micros() as u64,
    };
    vlca_protocol::update_share::next_shared_frame(sessions, now_us, held_since, sharing)
}

/// Sends `msg` to `node`; a message that does not encode is a protocol error.
fn send(bus: &mut dyn Transport, node: NodeId, msg: &Message) -> Result<()> {
    let f = encode(node, msg, false)
        .map_err(|e| HostError::Protocol(format!("cannot encode {}: {e}", msg.name())))?;
    bus.send(&f)?;
    Ok(())
}

/// How long an interrupted run waits for the nodes to answer its abort.
const ABORT_WAIT: Duration = Duration::from_millis(500);

/// Aborts the sessions of `nodes` and waits up to `wait` until each node answered the abort
/// (`aborted`, or `no_session` once it closed), sending it again every 50 ms: the process
/// exits right after an interruption, and a frame sent just before the exit may never reach
/// the bus (iceoryx2 discards what its subscribers have not taken when the publisher leaves;
/// a node may have missed it). Returns the nodes that never answered.
fn abort_sessions(
    bus: &mut dyn Transport,
    nodes: &[NodeId],
    wait: Duration,
) -> Result<Vec<NodeId>> {
    let mut pending = nodes.to_vec();
    let start = Instant::now();
    while !pending.is_empty() && start.elapsed() < wait {
        for n in &pending {
            send(bus, *n, &Message::UpdateControl(UpdateCommand::Abort))?;
        }
        let round = Instant::now();
        while !pending.is_empty() && round.elapsed() < Duration::from_millis(50) {
            let Some(f) = bus.recv_timeout(Duration::from_millis(5))? else {
                continue;
            };
            if let Ok((
                from,
                Message::UpdateReport {
                    status: UpdateStatus::Aborted | UpdateStatus::NoSession,
                    ..
                },
            )) = decode(&f)
            {
                pending.retain(|n| *n != from);
            }
        }
    }
    Ok(pending)
}

/// Updates `nodes` on `bus` with `image`, and waits for their reboots. `old` holds each
/// node's version before (from [`versions`]); a node that did not answer it is not updated
/// ([`Outcome::Silent`]). `stop` (Ctrl-C) aborts the open sessions. `progress` is called
/// about every 100 ms and once at the end.
pub fn run(
    bus: &mut dyn Transport,
    nodes: &[NodeId],
    old: &[Option<FwVersion>],
    image: &UpdateImage,
    opts: &Options,
    stop: &AtomicBool,
    mut progress: impl FnMut(&[Progress]),
) -> Result<Vec<NodeResult>> {
    check_image(image)?;
    if opts.fd && !bus.supports_fd() {
        return Err(HostError::Input(format!(
            "--fd: {} carries classic frames only",
            bus.describe()
        )));
    }
    let t0 = Instant::now();
    let now_us = || t0.elapsed().as_micros() as u64;
    let h = &image.header;
    let mut results: Vec<NodeResult> = nodes
        .iter()
        .zip(old)
        .map(|(n, v)| NodeResult {
            id: n.raw(),
            old_version: v.map(version_text),
            new_version: None,
            outcome: Outcome::Silent,
            status: None,
            seconds: 0.0,
            blocks_sent: 0,
            blocks: 0,
            resumed_from: 0,
        })
        .collect();
    // Only the nodes that answered take part.
    let mut sessions: Vec<HostUpdate> = Vec::new();
    let mut index: Vec<usize> = Vec::new();
    for (i, (n, v)) in nodes.iter().zip(old).enumerate() {
        if v.is_none() {
            continue;
        }
        let mut s = HostUpdate::new(
            *n,
            &image.bytes,
            h.chip as u8,
            h.crc32,
            &image.signature,
            opts.fd,
        );
        s.give_up_us = opts.give_up.as_micros() as u64;
        s.set_resume(opts.resume);
        s.start_at(0);
        sessions.push(s);
        index.push(i);
    }
    let mut tokens = 0.0f64;
    let burst = 8.0;
    let mut last = t0;
    let mut held_since = None;
    let mut last_progress = t0;
    let mut interrupted = false;
    let stage = |s: &HostUpdate| match s.phase() {
        HostPhase::Begin => "beginning",
        HostPhase::Streaming => "sending",
        HostPhase::Committing => "verifying",
        HostPhase::Done => "rebooting",
        HostPhase::Failed(_) => "refused",
        HostPhase::Silent => "silent",
    };
    let report = |sessions: &[HostUpdate], progress: &mut dyn FnMut(&[Progress])| {
        let p: Vec<Progress> = sessions
            .iter()
            .map(|s| Progress {
                id: s.node().raw(),
                acked: s.acked_blocks(),
                total: s.total_blocks(),
                resumed_from: s.resumed_from(),
                stage: stage(s),
            })
            .collect();
        progress(&p);
    };
    while sessions.iter().any(|s| !s.finished()) {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let now = now_us();
        while let Some(f) = bus.try_recv()? {
            for s in sessions.iter_mut() {
                s.on_frame(now, &f);
            }
        }
        let t = Instant::now();
        tokens = (tokens + (t - last).as_secs_f64() * opts.frames_per_s).min(burst);
        last = t;
        while tokens >= 1.0 {
            match next_frame(&mut sessions, now, &mut held_since, opts) {
                Some(f) => {
                    bus.send(&f)?;
                    tokens -= 1.0;
                }
                None => break,
            }
        }
        if last_progress.elapsed() >= Duration::from_millis(100) {
            last_progress = Instant::now();
            report(&sessions, &mut progress);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    for (s, &i) in sessions.iter().zip(&index) {
        let r = &mut results[i];
        r.blocks = s.total_blocks();
        r.blocks_sent = s.stats().blocks_sent;
        r.resumed_from = s.resumed_from();
        r.seconds = t0.elapsed().as_secs_f64();
        match s.phase() {
            HostPhase::Failed(st) => {
                r.outcome = Outcome::Refused;
                r.status = Some(st.name().to_string());
            }
            HostPhase::Silent => r.outcome = Outcome::Silent,
            HostPhase::Done => r.outcome = Outcome::NotRebooted,
            _ => r.outcome = Outcome::Interrupted,
        }
    }
    if interrupted {
        // The node's session would close by itself after 5 s; abort it now, so that the node
        // can be enabled at once. The old image stays: nothing was marked.
        let open: Vec<NodeId> = sessions
            .iter()
            .filter(|s| !s.finished())
            .map(HostUpdate::node)
            .collect();
        abort_sessions(bus, &open, ABORT_WAIT)?;
        report(&sessions, &mut progress);
        return Ok(results);
    }
    // The reboots: the swap, then the new image answers with its version.
    let want = FwVersion {
        major: h.fw_version[0],
        minor: h.fw_version[1],
        patch: h.fw_version[2],
    };
    let mut waiting: Vec<usize> = index
        .iter()
        .copied()
        .filter(|&i| results[i].outcome == Outcome::NotRebooted)
        .collect();
    let deadline = Instant::now() + opts.reboot_timeout;
    let mut next_query = Instant::now();
    // Confirms sent, per node: (result index, when sent).
    let mut confirming: Vec<(usize, Instant)> = Vec::new();
    while !waiting.is_empty() || !confirming.is_empty() {
        if stop.load(Ordering::Relaxed) || Instant::now() >= deadline {
            break;
        }
        if Instant::now() >= next_query {
            next_query = Instant::now() + Duration::from_millis(200);
            for &i in &waiting {
                send(bus, nodes[i], &Message::VersionQuery)?;
            }
            for (i, sent) in confirming.iter_mut() {
                if sent.elapsed() >= Duration::from_millis(200) {
                    send(
                        bus,
                        nodes[*i],
                        &Message::UpdateControl(UpdateCommand::Confirm),
                    )?;
                    *sent = Instant::now();
                }
            }
        }
        let Some(f) = bus.recv_timeout(Duration::from_millis(20))? else {
            continue;
        };
        let Ok((from, msg)) = decode(&f) else {
            continue;
        };
        let Some(i) = nodes.iter().position(|n| *n == from) else {
            continue;
        };
        match msg {
            Message::VersionReply { firmware, .. } if waiting.contains(&i) => {
                results[i].new_version = Some(version_text(firmware));
                if firmware == want {
                    waiting.retain(|&w| w != i);
                    results[i].seconds = t0.elapsed().as_secs_f64();
                    if opts.confirm {
                        send(bus, from, &Message::UpdateControl(UpdateCommand::Confirm))?;
                        confirming.push((i, Instant::now()));
                        results[i].outcome = Outcome::NotConfirmed;
                    } else {
                        results[i].outcome = Outcome::Updated;
                    }
                }
            }
            Message::UpdateReport { status, .. } if confirming.iter().any(|c| c.0 == i) => {
                match status {
                    UpdateStatus::Ok => {
                        results[i].outcome = Outcome::Updated;
                        results[i].seconds = t0.elapsed().as_secs_f64();
                        confirming.retain(|c| c.0 != i);
                    }
                    // The self-check has not passed yet (sensors not seen): asked again.
                    UpdateStatus::NotConfirmable => {}
                    other => {
                        results[i].status = Some(other.name().to_string());
                        confirming.retain(|c| c.0 != i);
                    }
                }
            }
            _ => {}
        }
    }
    report(&sessions, &mut progress);
    Ok(results)
}
