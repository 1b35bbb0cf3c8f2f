//! `vlca bridge zenoh`: the actuators as a ROS 2 node through Zenoh (docs/ros2.md). The bus
//! side is `vlca stream`'s session: protocol check, confirmed enable, telemetry liveness and a
//! setpoint every cycle while ROS commands are fresh; a stale command stream stops the
//! setpoints (the firmware's watchdog would stop the node) and the host disables the nodes.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, Subcommand};
use vlca_host::bridge::{wire, Bridge, Tls, Topics, ZenohOptions};
use vlca_host::error::exit;
use vlca_host::multibus::MultiSession;
use vlca_host::robot::{BusMap, Target};
use vlca_host::session::{host_ns, Liveness};
use vlca_host::HostError;
use vlca_protocol::NmtCommand;

use super::stream::{setpoint, Mode};
use super::Ctx;

/// `vlca bridge` subcommands.
#[derive(Subcommand, Debug)]
pub enum BridgeCommand {
    /// The nodes as a ROS 2 node over Zenoh, in rmw_zenoh's wire format (ROS 2 Jazzy).
    Zenoh(ZenohArgs),
}

/// Arguments of `vlca bridge zenoh`.
#[derive(Args, Debug, Clone)]
pub struct ZenohArgs {
    /// Nodes, as `vlca stream --node` takes them (default: node 1, every joint with --robot).
    #[arg(long, short, value_delimiter = ',')]
    pub node: Vec<String>,
    /// ROS domain id (0..=232).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=232))]
    pub domain_id: u32,
    /// ROS node name.
    #[arg(long, default_value = "vlca")]
    pub node_name: String,
    /// ROS namespace (`/` for none).
    #[arg(long, default_value = "/")]
    pub namespace: String,
    /// Zenoh endpoints to listen on (repeat).
    #[arg(long, default_value = "tcp/127.0.0.1:0")]
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (repeat; default: the local rmw_zenohd router).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: Vec<String>,
    /// Find peers by multicast scouting (refused with --allow-commands).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// Accept commands on `~/<mode>_commands` (std_msgs/msg/Float64MultiArray, one value per
    /// joint in the mode's unit); without it the bridge publishes state only.
    #[arg(long)]
    pub allow_commands: bool,
    /// mTLS: the CA certificate (PEM) every peer's certificate must chain to; with
    /// --tls-cert and --tls-key it enables `tls/HOST:PORT` endpoints with client
    /// certificates required.
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// mTLS: the bridge's certificate (PEM), signed by --tls-ca.
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// mTLS: the private key (PEM) of --tls-cert.
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// With --allow-commands and mTLS: a certificate common name whose peers may publish
    /// commands (repeat); Zenoh's access control denies the command topic to every other
    /// peer. Needed for commands on a tls/ endpoint off loopback.
    #[arg(long, value_name = "CN")]
    pub command_peer: Vec<String>,
    /// Control mode of the commands (topic `~/force_commands`, `~/current_commands`,
    /// `~/joint_position_commands`, `~/motor_position_commands`, `~/impedance_commands`).
    #[arg(long, value_enum, default_value = "force")]
    pub mode: Mode,
    /// A ROS command older than this is stale: setpoints stop and the nodes are disabled, s.
    #[arg(long, default_value_t = 0.1)]
    pub command_timeout: f64,
    /// Bus cycle rate: setpoints while commands are fresh, and the liveness checks, Hz.
    #[arg(long, default_value_t = 500.0, value_parser = super::args::rate_hz)]
    pub rate_hz: f64,
    /// State publication rate (at most --rate-hz), Hz.
    #[arg(long, default_value_t = 100.0, value_parser = super::args::rate_hz)]
    pub publish_hz: f64,
    /// Joint stiffness for --mode impedance, N m/rad.
    #[arg(long, default_value_t = 50.0)]
    pub stiffness: f32,
    /// Joint damping for --mode impedance, N m s/rad.
    #[arg(long, default_value_t = 2.0)]
    pub damping: f32,
    /// Run this long, s (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Fail (exit 8) when a node's telemetry is silent this long, s.
    #[arg(long, default_value_t = 0.15)]
    pub telemetry_timeout: f64,
    /// Drive nodes whose protocol hash differs from this host's (refused otherwise, exit 7).
    #[arg(long)]
    pub force: bool,
}

/// The command topic of a control mode, private to the node.
fn command_topic(mode: Mode) -> &'static str {
    match mode {
        Mode::Current => "~/current_commands",
        Mode::Force => "~/force_commands",
        Mode::JointPosition => "~/joint_position_commands",
        Mode::MotorPosition => "~/motor_position_commands",
        Mode::Impedance => "~/impedance_commands",
    }
}

/// Where the bridge is in its command cycle.
enum Phase {
    /// No fresh command: no setpoints; nodes disabled (or never enabled).
    Idle,
    /// A fresh command stream: setpoints every cycle, the enable sent, not yet confirmed.
    Arming {
        sent_at: Vec<Instant>,
        deadline: Instant,
    },
    /// Enabled and following: setpoints every cycle and the following check.
    Following,
}

/// Each joint of the run: its bus position, node, name and moment-arm table.
struct JointRef {
    bus: usize,
    node: vlca_protocol::NodeId,
    name: String,
    arm: Option<vlca_host::robot::MomentArm>,
}

fn joints_of(ms: &MultiSession, map: &BusMap) -> Vec<JointRef> {
    let mut out = Vec::new();
    for (i, b) in ms.buses.iter().enumerate() {
        for n in &b.nodes {
            let j = map.joint_at(Target {
                bus: b.index,
                node: *n,
            });
            let name = match (j, &b.name) {
                (Some(j), _) => j.name.clone(),
                (None, Some(bus)) => format!("{bus}_node{}", n.raw()),
                (None, None) => format!("node{}", n.raw()),
            };
            out.push(JointRef {
                bus: i,
                node: *n,
                name,
                arm: j.and_then(|j| j.moment_arm.clone()),
            });
        }
    }
    out
}

/// The state messages of this cycle.
fn state(ms: &MultiSession, joints: &[JointRef]) -> (wire::JointState, wire::DynamicJointState) {
    let newest = joints
        .iter()
        .filter_map(|j| {
            ms.buses[j.bus]
                .session
                .last_seen
                .get(&j.node.raw())
                .copied()
        })
        .max()
        .unwrap_or_else(Instant::now);
    let header = wire::Header {
        stamp: wire::Time::from_unix_ns(host_ns(newest)),
        frame_id: String::new(),
    };
    let mut js = wire::JointState {
        header: header.clone(),
        ..Default::default()
    };
    let mut dyn_js = wire::DynamicJointState {
        header,
        ..Default::default()
    };
    for j in joints {
        let s = &ms.buses[j.bus].session;
        let t = s.book.nodes.get(&j.node.raw()).copied().unwrap_or_default();
        let q = f64::from(t.joint_pos_rad);
        // Torque from the elastomer force and the robot file's table; unknown without one.
        let effort = j
            .arm
            .as_ref()
            .map_or(f64::NAN, |a| f64::from(t.force_n) * a.at(q));
        js.name.push(j.name.clone());
        js.position.push(q);
        js.velocity.push(f64::from(t.joint_vel_rad_s));
        js.effort.push(effort);
        let temp_known = s
            .book
            .known(j.node.raw())
            .has_slot(vlca_host::client::Known::WINDING_TEMP);
        dyn_js.joint_names.push(j.name.clone());
        dyn_js.interface_values.push(wire::InterfaceValue {
            interface_names: DYNAMIC_INTERFACES.iter().map(|s| s.to_string()).collect(),
            values: vec![
                q,
                f64::from(t.joint_vel_rad_s),
                effort,
                f64::from(t.force_n),
                f64::from(t.load_cell_n),
                f64::from(t.i_q_a),
                if temp_known {
                    f64::from(t.winding_temp_c)
                } else {
                    f64::NAN
                },
                f64::from(t.status.state as u8),
                f64::from(t.status.fault.code()),
            ],
        });
    }
    (js, dyn_js)
}

/// The interfaces of each joint in `dynamic_joint_states`, in order (docs/ros2.md, "Topics").
pub const DYNAMIC_INTERFACES: [&str; 9] = [
    "position",
    "velocity",
    "effort",
    "force",
    "load_cell_force",
    "current",
    "winding_temperature",
    "state",
    "fault",
];

/// Runs `vlca bridge`.
pub fn run(ctx: &Ctx, c: BridgeCommand) -> Result<i32> {
    match c {
        BridgeCommand::Zenoh(a) => run_zenoh(ctx, a),
    }
}

fn run_zenoh(ctx: &Ctx, a: ZenohArgs) -> Result<i32> {
    let opts = ZenohOptions {
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        multicast_scouting: a.multicast_scouting,
        tls: Tls::from_parts(a.tls_ca.clone(), a.tls_cert.clone(), a.tls_key.clone())?,
        command_peers: a.command_peer.clone(),
    };
    opts.check(a.allow_commands)?;
    if !(a.telemetry_timeout.is_finite() && (0.005..=10.0).contains(&a.telemetry_timeout)) {
        return Err(
            HostError::Input("--telemetry-timeout must be within 0.005..=10 s".into()).into(),
        );
    }
    if !(a.command_timeout.is_finite() && (0.002..=10.0).contains(&a.command_timeout)) {
        return Err(
            HostError::Input("--command-timeout must be within 0.002..=10 s".into()).into(),
        );
    }
    if a.publish_hz > a.rate_hz {
        return Err(HostError::Input("--publish-hz must not exceed --rate-hz".into()).into());
    }
    if let Some(d) = a.duration {
        super::args::check_duration(d).map_err(|e| HostError::Input(format!("--duration: {e}")))?;
    }
    for (what, v) in [("--node-name", &a.node_name), ("--namespace", &a.namespace)] {
        let ok = !v.is_empty()
            && v.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/');
        if !ok || (what == "--node-name" && v.contains('/')) {
            return Err(HostError::Input(format!(
                "{what} {v:?}: letters, digits and _ only (a namespace may hold /)"
            ))
            .into());
        }
    }
    let which = ctx.buses.resolve_all(&a.node)?;
    let liveness = Liveness {
        telemetry_timeout: Duration::from_secs_f64(a.telemetry_timeout),
        ..Liveness::default()
    };
    let mut ms = MultiSession::open(&ctx.buses, &which, None)?;
    ms.each(|b| {
        vlca_host::client::require_protocol(
            b.session.bus.as_mut(),
            &b.nodes,
            Duration::from_secs(3),
            a.force,
        )
    })?;
    ms.wait_for_telemetry(Duration::from_secs(3))?;
    if a.allow_commands {
        ms.listen(Duration::from_millis(30))?;
        ms.check_no_foreign_commands()?;
    }
    let joints = joints_of(&ms, &ctx.buses);
    let ns = if a.namespace.starts_with('/') {
        a.namespace.clone()
    } else {
        format!("/{}", a.namespace)
    };
    let q = |t: &str| wire::qualify(t, &ns, &a.node_name);
    let topics = Topics {
        joint_states: q("joint_states"),
        dynamic_joint_states: q("dynamic_joint_states"),
        commands: a.allow_commands.then(|| q(command_topic(a.mode))),
    };
    let mut bridge = Bridge::open(&opts, a.domain_id, &ns, &a.node_name, &topics, joints.len())?;
    if !ctx.json {
        eprintln!(
            "bridge: node {}{} (zenoh id {}, domain {}, ROS 2 {}): {} and {}{}",
            if ns == "/" { "/" } else { &ns },
            a.node_name,
            bridge.node.zid,
            a.domain_id,
            wire::DISTRO,
            topics.joint_states,
            topics.dynamic_joint_states,
            match &topics.commands {
                Some(t) => format!("; commands on {t}"),
                None => "; state only (no --allow-commands)".into(),
            }
        );
        eprintln!(
            "bridge: authentication: {}",
            opts.auth_mode(a.allow_commands)
        );
    }
    let result = cycle_loop(ctx, &a, &mut ms, &mut bridge, &joints, &liveness);
    // Safe stop on every path, confirmed unless the nodes are gone.
    let disabled = if a.allow_commands {
        match result.as_ref().map_err(|e| e.inner()) {
            Err(HostError::Lost { .. }) => ms.nmt_all(NmtCommand::Disable),
            _ => ms.disable_and_confirm(Duration::from_millis(500)),
        }
    } else {
        Ok(())
    };
    let (rejected, why) = bridge.rejected();
    let _ = bridge.close();
    ms.finish()?;
    match result {
        Ok(published) => {
            disabled?;
            if ctx.json {
                super::print_json(&serde_json::json!({
                    "published": published, "commands_rejected": rejected,
                    "authentication": opts.auth_mode(a.allow_commands),
                }));
            } else {
                println!(
                    "bridge: published {published} state samples; {rejected} command samples \
                     rejected{}; authentication: {}",
                    why.map(|w| format!(" (last: {w})")).unwrap_or_default(),
                    opts.auth_mode(a.allow_commands)
                );
            }
            Ok(exit::OK)
        }
        Err(HostError::Interrupted) => {
            if disabled.is_err() {
                eprintln!("interrupted; the disable was not confirmed: use `vlca estop`");
            } else {
                eprintln!("interrupted; bridge closed");
            }
            Ok(exit::INTERRUPTED)
        }
        Err(e) => {
            if disabled.is_err() {
                eprintln!("warning: could not confirm the nodes disabled; use `vlca estop`");
            }
            Err(e.into())
        }
    }
}

/// The bridge's cycle until `--duration` or a stop; returns the state samples published.
fn cycle_loop(
    ctx: &Ctx,
    a: &ZenohArgs,
    ms: &mut MultiSession,
    bridge: &mut Bridge,
    joints: &[JointRef],
    liveness: &Liveness,
) -> Result<u64, HostError> {
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let publish_every = (a.rate_hz / a.publish_hz).round().max(1.0) as u64;
    let stale_after = Duration::from_secs_f64(a.command_timeout);
    let start = Instant::now();
    let end = a.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut phase = Phase::Idle;
    let mut published = 0u64;
    let limit = a.mode.joint_limit_rad();
    for k in 0u64.. {
        if ctx.stopped() {
            return Err(HostError::Interrupted);
        }
        let due = start + period.mul_f64(k as f64);
        if end.is_some_and(|e| due >= e) {
            break;
        }
        // Receive until the cycle is due.
        loop {
            let now = Instant::now();
            if now >= due {
                break;
            }
            if ms.poll()? == 0 {
                std::thread::sleep((due - now).min(Duration::from_micros(500)));
            }
        }
        ms.poll()?;
        let fresh = bridge
            .latest_command()
            .filter(|c| c.at.elapsed() < stale_after)
            .filter(|c| limit.is_none_or(|l| c.values.iter().all(|v| v.abs() <= l)));
        match (fresh, &mut phase) {
            (Some(c), phase_now) => {
                // One setpoint per node per cycle, as `vlca stream` sends them.
                for (j, v) in joints.iter().zip(&c.values) {
                    let m = setpoint(a.mode, *v, a.stiffness, a.damping);
                    ms.buses[j.bus].session.send(j.node, &m)?;
                }
                match phase_now {
                    Phase::Idle => {
                        ms.nmt_all(NmtCommand::Enable)?;
                        *phase_now = Phase::Arming {
                            sent_at: vec![Instant::now(); ms.buses.len()],
                            deadline: Instant::now() + liveness.enable_timeout,
                        };
                    }
                    Phase::Arming { sent_at, deadline } => {
                        ms.check_alive(liveness)?;
                        if ms.confirm_enabled(sent_at, *deadline)? {
                            *phase_now = Phase::Following;
                        }
                    }
                    Phase::Following => ms.check_following(liveness)?,
                }
            }
            (None, Phase::Idle) => ms.check_alive(liveness)?,
            (None, p) => {
                // Stale: no more setpoints (the firmware's watchdog would stop the node), and
                // the host's safe stop; a fresh stream enables again.
                ms.disable_and_confirm(Duration::from_millis(500))?;
                eprintln!(
                    "bridge: the ROS command stream is stale (none for {:.0} ms): setpoints \
                     stopped, nodes disabled",
                    a.command_timeout * 1e3
                );
                *p = Phase::Idle;
            }
        }
        if k.is_multiple_of(publish_every) {
            let (js, dyn_js) = state(ms, joints);
            let now = vlca_host::session::unix_ns();
            bridge.publish_joint_state(&js, now)?;
            bridge.publish_dynamic(&dyn_js, now)?;
            published += 1;
        }
    }
    Ok(published)
}
