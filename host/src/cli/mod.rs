//! Command-line definitions and dispatch.

pub mod args;
#[cfg(feature = "zenoh")]
mod bridge;
#[cfg(feature = "sim")]
mod calibrate;
mod demo;
mod flash_bus;
mod foxglove;
mod image;
mod monitor;
mod nmt;
mod param;
mod plot;
mod record;
mod replay;
mod scan;
#[cfg(feature = "sim")]
mod sim;
mod stream;
mod sysid;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Result;
use clap::{Parser, Subcommand};
use vlca_host::error::exit;
use vlca_host::robot::BusMap;
use vlca_host::transport::{self, BusSpec, Transport};
use vlca_host::HostError;

const AFTER_HELP: &str = "\
Buses (--bus [NAME=]SPEC; repeat NAME=SPEC for several, nodes are then BUS/NODE):
  iceoryx2:NAME                 the virtual bus that `vlca sim` serves (default iceoryx2:vlca)
  socketcan:IFACE               Linux SocketCAN, classic and FD (e.g. socketcan:can0)
  python-can:INTERFACE:CHANNEL  any python-can interface (pcan, kvaser, slcan, gs_usb, virtual, ...)

Environment:
  VLCA_BUS_PREFIX   service-name prefix of the iceoryx2 bus (separates parallel runs)
  VLCA_PYTHON_VENV  virtual environment holding python-can (else $VIRTUAL_ENV, else ./.venv)

Exit codes:
  0 ok, 1 failure, 2 bad usage, 3 bus error, 4 bad file, 5 node did not answer,
  6 node rejected a parameter or command, 7 check failed, 8 a node went silent during a run,
  9 a node is not enabled (did not enable, or left enabled during a run),
  130 interrupted by SIGINT, SIGTERM or SIGHUP (nodes disabled)";

/// vlca: host tools for viscoelastic liquid-cooled actuators (simulated or real).
#[derive(Parser, Debug)]
#[command(version, about, after_help = AFTER_HELP, propagate_version = true)]
pub struct Cli {
    /// The bus to use (default iceoryx2:vlca); NAME=SPEC names one, and may repeat for
    /// several buses (nodes are then BUS/NODE).
    #[arg(long, global = true, value_name = "[NAME=]SPEC")]
    bus: Vec<String>,
    /// A robot file (TOML): buses by name, and joints -> (bus, node, moment-arm table), so that
    /// `--node` takes joint names (docs/host.md, "Several buses").
    #[arg(long, global = true, value_name = "FILE")]
    robot: Option<std::path::PathBuf>,
    /// Service-name prefix of the iceoryx2 bus (sets VLCA_BUS_PREFIX for this process):
    /// letters, digits, `_`, `-`, `.`; with the bus name at most 247 bytes.
    #[arg(long, global = true, value_name = "PREFIX", value_parser = args::prefix)]
    prefix: Option<String>,
    /// Print machine-readable JSON instead of text.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The main demo: simulated 2-DOF leg with 10 kg, 1.7 Hz / 0.3 m up-down via OSC at 1 kHz.
    #[cfg(feature = "sim")]
    Demo(demo::DemoArgs),
    /// Serve simulated actuators (one actuator or the 2-DOF leg) on the virtual bus.
    #[cfg(feature = "sim")]
    Sim(sim::SimArgs),
    /// Stream setpoints at a fixed rate to one or more nodes.
    Stream(stream::StreamArgs),
    /// Show decoded live frames (candump-like) or a per-node table.
    Monitor(monitor::MonitorArgs),
    /// List the nodes with their firmware versions and protocol hashes.
    Scan(scan::ScanArgs),
    /// Read, write, save or list parameters.
    #[command(subcommand)]
    Param(param::ParamCommand),
    /// Commission a node's motor and encoder: R, L, direction, offset, current-loop gains.
    Calibrate(calibrate::CalibrateArgs),
    /// Enable nodes.
    Enable(nmt::NodesArgs),
    /// Disable nodes.
    Disable(nmt::NodesArgs),
    /// Clear faults on nodes.
    Clear(nmt::NodesArgs),
    /// Broadcast an emergency stop.
    Estop,
    /// Record the bus to an MCAP file.
    Record(record::RecordArgs),
    /// Replay an MCAP recording onto the bus.
    Replay(replay::ReplayArgs),
    /// Identify an actuator: chirp, frequency response, fit of k_r, b_r and reflected mass.
    Sysid(sysid::SysidArgs),
    /// Plot time series from an MCAP recording to PNG.
    Plot(plot::PlotArgs),
    /// Check a firmware image's header and flash it with probe-rs, or update nodes over the
    /// bus (`--node N|all --sig SIGFILE --key PUBKEY`).
    Flash(vlca_host::flash::FlashArgs),
    /// Update keys and image signatures: keygen, sign, verify.
    #[command(subcommand)]
    Image(image::ImageCommand),
    /// Bridges to other middleware: `zenoh`, the nodes in ROS 2 through rmw_zenoh
    /// (docs/ros2.md).
    #[cfg(feature = "zenoh")]
    #[command(subcommand)]
    Bridge(bridge::BridgeCommand),
}

/// After a first stop signal, how long further signals are absorbed while the safe stop runs.
const QUIT_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

/// Shared context of a command.
pub struct Ctx {
    /// The first bus of the map (the only one of a single-bus command).
    pub bus: BusSpec,
    /// Every bus of the command line (`--bus`, `--robot`).
    pub buses: BusMap,
    /// JSON output.
    pub json: bool,
    /// Set by Ctrl-C, SIGTERM or SIGHUP.
    pub stop: Arc<AtomicBool>,
}

impl Ctx {
    /// Opens the bus of a command that works on one bus; refuses a map of several.
    pub fn open(&self) -> Result<Box<dyn Transport>, HostError> {
        if self.buses.buses.len() > 1 {
            return Err(HostError::Input(format!(
                "this command works on one bus; the map has {} ({}): pick one with --bus",
                self.buses.buses.len(),
                self.buses.names().join(", ")
            )));
        }
        Ok(transport::open(&self.bus)?)
    }

    /// True once Ctrl-C was pressed.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// Prints `v` as JSON (pretty).
pub fn print_json(v: &serde_json::Value) {
    println!(
        "{}",
        serde_json::to_string_pretty(v).unwrap_or_else(|_| v.to_string())
    );
}

/// Runs the command line; returns the exit code.
pub fn run(cli: Cli) -> Result<i32> {
    if let Some(p) = &cli.prefix {
        // Before any thread is spawned: set_var is sound here.
        std::env::set_var(vlca_host::transport::iceoryx::PREFIX_ENV, p);
    }
    let buses = BusMap::from_args(&cli.bus, cli.robot.as_deref())?;
    let bus = buses.buses[0].spec.clone();
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        let first: std::sync::Mutex<Option<std::time::Instant>> = std::sync::Mutex::new(None);
        // SIGINT, SIGTERM and SIGHUP all ask for the safe stop (the nodes are disabled on the
        // way out). A repeat within QUIT_GRACE is absorbed, so that a double tap or a service
        // manager's SIGTERM-then-SIGINT still lets the disable out; a repeat after it quits.
        let _ = ctrlc::set_handler(move || {
            let mut first = first.lock().unwrap_or_else(|p| p.into_inner());
            match *first {
                None => {
                    *first = Some(std::time::Instant::now());
                    s.store(true, Ordering::SeqCst);
                    eprintln!(
                        "\nstopping: disabling the nodes (a second signal after {} s quits at once)...",
                        QUIT_GRACE.as_secs()
                    );
                }
                Some(t) if t.elapsed() < QUIT_GRACE => {}
                Some(_) => std::process::exit(exit::INTERRUPTED),
            }
        });
    }
    let ctx = Ctx {
        bus,
        buses,
        json: cli.json,
        stop,
    };
    match cli.command {
        #[cfg(feature = "sim")]
        Command::Demo(a) => demo::run(&ctx, a),
        #[cfg(feature = "sim")]
        Command::Sim(a) => sim::run(&ctx, a),
        Command::Stream(a) => stream::run(&ctx, a),
        Command::Monitor(a) => monitor::run(&ctx, a),
        Command::Scan(a) => scan::run(&ctx, a),
        Command::Param(a) => param::run(&ctx, a),
        Command::Calibrate(a) => calibrate::run(&ctx, a),
        Command::Enable(a) => nmt::run(&ctx, a, nmt::Action::Enable),
        Command::Disable(a) => nmt::run(&ctx, a, nmt::Action::Disable),
        Command::Clear(a) => nmt::run(&ctx, a, nmt::Action::Clear),
        Command::Estop => nmt::estop(&ctx),
        Command::Record(a) => record::run(&ctx, a),
        Command::Replay(a) => replay::run(&ctx, a),
        Command::Sysid(a) => sysid::run(&ctx, a),
        Command::Plot(a) => plot::run(&ctx, a),
        Command::Flash(a) => flash(&ctx, a),
        Command::Image(c) => image::run(&ctx, c),
        #[cfg(feature = "zenoh")]
        Command::Bridge(c) => bridge::run(&ctx, c),
    }
}

fn flash(ctx: &Ctx, a: vlca_host::flash::FlashArgs) -> Result<i32> {
    if a.node.is_some() {
        return flash_bus::run(ctx, &a);
    }
    let r = vlca_host::flash::run(&a)?;
    if ctx.json {
        print_json(&serde_json::json!({
            "chip": format!("{:?}", r.header.chip),
            "dry_run": r.dry_run,
            // What happened: a dry run flashed nothing and only names what it would flash.
            "flashed": (!r.dry_run).then_some(&r.flashed),
            "would_flash": r.dry_run.then_some(&r.flashed),
            "sealed_copy": r.sealed_copy.as_ref().map(|c| serde_json::json!({"path": c.path, "written": c.written})),
            "commands": r.commands,
        }));
    } else {
        println!(
            "image ok: {:?} ({}{})",
            r.header.chip,
            r.flashed.display(),
            match &r.sealed_copy {
                Some(c) if !c.written => ", sealed in memory only: a dry run writes nothing",
                _ => "",
            }
        );
        for c in &r.commands {
            println!(
                "{} probe-rs {}",
                if a.dry_run { "would run:" } else { "ran:" },
                c.join(" ")
            );
        }
    }
    Ok(exit::OK)
}

/// The exit code for an error that reached `main`.
pub fn exit_code_of(e: &anyhow::Error) -> i32 {
    for cause in e.chain() {
        if let Some(h) = cause.downcast_ref::<HostError>() {
            return h.exit_code();
        }
        if let Some(t) = cause.downcast_ref::<vlca_host::transport::TransportError>() {
            return HostError::Transport(clone_transport(t)).exit_code();
        }
        if let Some(f) = cause.downcast_ref::<vlca_host::flash::FlashError>() {
            use vlca_host::flash::FlashError as F;
            return match f {
                F::Io { .. } | F::Elf { .. } => exit::FILE,
                F::Image { .. } | F::Layout { .. } | F::Unsealed(_) | F::NotFlashable(_) => {
                    exit::CHECK
                }
                F::UnknownChip(_) => exit::USAGE,
                _ => exit::FAILURE,
            };
        }
    }
    exit::FAILURE
}

fn clone_transport(
    t: &vlca_host::transport::TransportError,
) -> vlca_host::transport::TransportError {
    use vlca_host::transport::TransportError as T;
    match t {
        T::BadSpec { spec, reason } => T::BadSpec {
            spec: spec.clone(),
            reason: reason.clone(),
        },
        other => T::Open {
            bus: String::new(),
            reason: other.to_string(),
        },
    }
}

/// Node ids from the command line (of a single-bus command).
#[allow(dead_code)] // kept for single-bus commands; the map's commands resolve `--node` per bus
pub fn node_ids(raw: &[u8]) -> Result<Vec<vlca_protocol::NodeId>, HostError> {
    raw.iter().map(|n| vlca_host::client::node_id(*n)).collect()
}
