//! `vlca replay`: frames of an MCAP recording back onto the bus, paced by their log times.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use indicatif::ProgressBar;
use vlca_host::error::exit;
use vlca_host::record::{self, OnCorrupt};
use vlca_host::HostError;
use vlca_protocol::schema::Direction;
use vlca_protocol::{Message, NmtCommand};

use super::{print_json, Ctx};

/// Arguments of `vlca replay`.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Replay speed (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Send every frame, including what the nodes sent (default: only host-to-node frames, so
    /// that a recording re-drives a live or simulated node).
    #[arg(long)]
    pub all: bool,
    /// Skip chunks with a bad CRC (reported) instead of refusing the file.
    #[arg(long)]
    pub skip_corrupt: bool,
    /// Of a recording of several buses, replay bus NAME's frames (`/vlca/NAME/frames`) onto
    /// --bus.
    #[arg(long, value_name = "NAME")]
    pub from_bus: Option<String>,
}

/// Refuses a recording of several buses without `--from-bus` (it has no `/vlca/frames`, so a
/// replay would send nothing and report success), naming its buses.
fn check_one_bus(a: &ReplayArgs, on_corrupt: OnCorrupt) -> Result<(), HostError> {
    let info = record::inspect(&a.file, on_corrupt)?;
    let wanted = record::bus_topic(a.from_bus.as_deref(), "frames");
    if info.topics.contains_key(&wanted) {
        return Ok(());
    }
    let buses: Vec<&str> = info
        .topics
        .keys()
        .filter_map(|t| t.strip_prefix("/vlca/")?.strip_suffix("/frames"))
        .collect();
    if buses.is_empty() {
        // No frames at all: an empty replay, as before.
        return Ok(());
    }
    Err(HostError::Input(format!(
        "{}: {} (buses in the recording: {}; pass --from-bus NAME)",
        a.file.display(),
        match &a.from_bus {
            Some(b) => format!("no bus `{b}` in the recording"),
            None => "a recording of several buses".to_string(),
        },
        buses.join(", ")
    )))
}

/// Runs `vlca replay`.
pub fn run(ctx: &Ctx, a: ReplayArgs) -> Result<i32> {
    if !(a.speed > 0.0 && a.speed.is_finite()) {
        return Err(HostError::Input("--speed must be > 0".into()).into());
    }
    let on_corrupt = if a.skip_corrupt {
        OnCorrupt::Skip
    } else {
        OnCorrupt::Refuse
    };
    if let Some(b) = &a.from_bus {
        vlca_host::robot::check_name("--from-bus", b)?;
    }
    check_one_bus(&a, on_corrupt)?;
    let read = record::read_bus_frames(&a.file, a.from_bus.as_deref(), on_corrupt)?;
    read.warn(&a.file);
    let damage = read.damage;
    let frames: Vec<_> = read
        .value
        .into_iter()
        .filter(|(_, f)| {
            a.all
                || vlca_protocol::decode(f)
                    .map(|(_, m)| m.kind().def().direction == Direction::HostToNode)
                    .unwrap_or(false)
        })
        .collect();
    // The nodes the replay enables: they are disabled on every way out (the end of a cut
    // recording, Ctrl-C, SIGTERM, a bus error), as `vlca stream` does.
    let mut enabled: Vec<vlca_protocol::NodeId> = Vec::new();
    for (_, f) in &frames {
        if let Ok((n, Message::Nmt(NmtCommand::Enable))) = vlca_protocol::decode(f) {
            if !enabled.contains(&n) {
                enabled.push(n);
            }
        }
    }
    let mut bus = ctx.open()?;
    if a.all {
        refuse_live_nodes(bus.as_mut(), &frames)?;
    }
    let result = send_paced(ctx, &a, &frames, bus.as_mut());
    let mut disabled = Ok(());
    for n in &enabled {
        let msg = Message::Nmt(NmtCommand::Disable);
        if let Err(e) = vlca_protocol::encode(*n, &msg, false)
            .map_err(|e| HostError::Protocol(e.to_string()))
            .and_then(|f| Ok(bus.send(&f)?))
        {
            disabled = Err(e);
        }
    }
    if !enabled.is_empty() && matches!(ctx.bus, vlca_host::transport::BusSpec::Iceoryx2 { .. }) {
        // Stay attached until the listeners have taken the disable (docs/host.md).
        std::thread::sleep(vlca_host::transport::iceoryx::LINGER);
    }
    if let Err(e) = &disabled {
        eprintln!("warning: could not disable the replayed nodes ({e}); use `vlca estop`");
    }
    let sent = result?;
    disabled?;
    if ctx.json {
        print_json(
            &serde_json::json!({"file": a.file, "frames_sent": sent, "damage": damage,
            "disabled_nodes": enabled.iter().map(|n| n.raw()).collect::<Vec<_>>()}),
        );
    } else {
        println!(
            "replayed {sent} frames from {} onto {}{}",
            a.file.display(),
            bus.describe(),
            if enabled.is_empty() {
                String::new()
            } else {
                format!("; disabled the nodes it enabled ({enabled:?})")
            }
        );
    }
    Ok(if ctx.stopped() {
        exit::INTERRUPTED
    } else {
        exit::OK
    })
}

/// With `--all`, the recording's node frames go out too: a live node that hears its own id
/// from another station faults with `duplicate_node_id`. Listens for 150 ms (more than one
/// heartbeat period) and refuses, exit 7, when a node whose frames the recording holds answers.
fn refuse_live_nodes(
    bus: &mut dyn vlca_host::transport::Transport,
    frames: &[(u64, vlca_protocol::CanFrame)],
) -> Result<(), HostError> {
    let mut recorded = std::collections::BTreeSet::new();
    for (_, f) in frames {
        if let Ok((n, m)) = vlca_protocol::decode(f) {
            if m.kind().def().direction == Direction::NodeToHost && !n.is_broadcast() {
                recorded.insert(n.raw());
            }
        }
    }
    if recorded.is_empty() {
        return Ok(());
    }
    let end = Instant::now() + Duration::from_millis(150);
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        let Some(f) = bus.recv_timeout(left)? else {
            break;
        };
        if let Ok((n, Message::Heartbeat { .. })) = vlca_protocol::decode(&f) {
            if recorded.contains(&n.raw()) {
                return Err(HostError::Check(format!(
                    "node {n} is live on this bus, and the recording holds its own frames: \
                     replaying them (--all) would make it fault with duplicate_node_id. Replay \
                     without --all (host frames only), or on a bus without that node"
                )));
            }
        }
    }
    Ok(())
}

/// Sends `frames` at their log times (scaled by `--speed`) until the end or a stop; returns how
/// many were sent.
fn send_paced(
    ctx: &Ctx,
    a: &ReplayArgs,
    frames: &[(u64, vlca_protocol::CanFrame)],
    bus: &mut dyn vlca_host::transport::Transport,
) -> Result<u64, HostError> {
    let pb = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(frames.len() as u64)
    };
    let t0 = frames.first().map(|f| f.0).unwrap_or(0);
    let start = Instant::now();
    let mut sent = 0u64;
    for (t, f) in frames {
        if ctx.stopped() {
            break;
        }
        // A log time before the first one (a clock step) is due at once; one absurdly far
        // ahead (a crafted file) waits in short sleeps, so Ctrl-C still stops the replay.
        let wait = Duration::try_from_secs_f64(record::seconds_since(t0, *t).max(0.0) / a.speed)
            .unwrap_or(Duration::ZERO);
        let due = start.checked_add(wait);
        while due.is_none_or(|d| Instant::now() < d) && !ctx.stopped() {
            let left = due.map_or(Duration::MAX, |d| {
                d.saturating_duration_since(Instant::now())
            });
            if left > Duration::from_micros(300) {
                std::thread::sleep(
                    (left - Duration::from_micros(200)).min(Duration::from_millis(50)),
                );
            } else {
                std::hint::spin_loop();
            }
        }
        if ctx.stopped() {
            break;
        }
        bus.send(f)?;
        sent += 1;
        if sent.is_multiple_of(100) {
            pb.set_position(sent);
        }
    }
    pb.finish_and_clear();
    Ok(sent)
}
