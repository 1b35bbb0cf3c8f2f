//! `vlca stream`: setpoints at a fixed rate to one or more nodes, with a live telemetry
//! summary; the nodes are disabled on the way out, whatever the way out is.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use vlca_host::error::exit;
use vlca_host::multibus::MultiSession;
use vlca_host::record::{Overwrite, Recorder};
use vlca_host::robot::{BusMap, Target};
use vlca_host::session::Liveness;
use vlca_host::waveform::{self, Waveform};
use vlca_host::HostError;
use vlca_protocol::{ForceController, Message, NmtCommand};

use super::foxglove::Live;
use super::{print_json, Ctx};

/// Control mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// q-axis current, A.
    Current,
    /// Elastomer force, N.
    Force,
    /// Joint position, rad.
    JointPosition,
    /// Motor position, rad.
    MotorPosition,
    /// Joint impedance around a joint-position setpoint, rad.
    Impedance,
}

/// The clap parser of a force-loop controller: the protocol's names
/// ([`ForceController::name`]), which `--help` lists.
fn controller_parser() -> impl clap::builder::TypedValueParser<Value = ForceController> {
    use clap::builder::{PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(ForceController::ALL.iter().map(|c| c.name())).try_map(|name| {
        ForceController::from_name(&name).ok_or_else(|| format!("unknown controller {name}"))
    })
}

/// Arguments of `vlca stream`.
#[derive(Args, Debug, Clone)]
pub struct StreamArgs {
    /// Nodes (repeat or comma-separate: --node 1,2): node ids on one bus, BUS/NODE on several
    /// (--node left/1,right/1), or joint names of the --robot file. Default: node 1 on one bus,
    /// every joint with a robot file.
    #[arg(long, short, value_delimiter = ',')]
    pub node: Vec<String>,
    /// Control mode (the unit of the waveform follows it: A, N or rad).
    #[arg(long, value_enum, default_value = "force")]
    pub mode: Mode,
    /// Force-loop controller to select before enabling.
    #[arg(long, value_parser = controller_parser())]
    pub controller: Option<ForceController>,
    /// Waveform: step:AMP[:AT_S[:OFFSET]], ramp:FROM:TO:DURATION_S, sine:AMP:FREQ_HZ[:OFFSET],
    /// chirp:AMP:F0_HZ:F1_HZ:DURATION_S[:OFFSET], square:AMP:FREQ_HZ[:OFFSET]. Default, in the
    /// mode's unit: sine:2:1 (current, A), sine:100:1 (force, N), sine:0.1:1 (positions and
    /// impedance, rad). Joint targets must stay within +-pi rad.
    #[arg(long)]
    pub wave: Option<String>,
    /// Take the setpoint from a CSV file of `time_s,value` rows instead of --wave.
    #[arg(long, conflicts_with = "mcap")]
    pub csv: Option<PathBuf>,
    /// Take the setpoint from an MCAP recording (with --topic and --field) instead of --wave.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// MCAP topic for --mcap.
    #[arg(long, default_value = "/vlca/node1/TelemetrySnapshot")]
    pub topic: String,
    /// MCAP JSON field for --mcap.
    #[arg(long, default_value = "force_n")]
    pub field: String,
    /// Stream length, s (default: the waveform's own length, else 5 s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Command rate, Hz (1..=10000; duration times rate at most 10^7 cycles).
    #[arg(long, default_value_t = 1000.0, value_parser = super::args::rate_hz)]
    pub rate_hz: f64,
    /// Joint stiffness for --mode impedance, N m/rad.
    #[arg(long, default_value_t = 50.0)]
    pub stiffness: f32,
    /// Joint damping for --mode impedance, N m s/rad.
    #[arg(long, default_value_t = 2.0)]
    pub damping: f32,
    /// Also record everything to this MCAP file (refused if it exists, unless --overwrite).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Overwrite the --record file if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// Do not enable the nodes first (they must already be enabled).
    #[arg(long)]
    pub no_enable: bool,
    /// Drive nodes whose protocol hash differs from this host's (refused otherwise, exit 7).
    #[arg(long)]
    pub force: bool,
    /// Fail (exit 8) when a node's telemetry is silent this long, s.
    #[arg(long, default_value_t = 0.15)]
    pub telemetry_timeout: f64,
    #[command(flatten)]
    pub live: super::foxglove::LiveArgs,
}

impl Mode {
    /// The waveform `vlca stream` sends when no `--wave` is given, in this mode's unit: a
    /// 1 Hz sine of 2 A, 100 N, or 0.1 rad (about 6 degrees) around zero.
    pub fn default_wave(self) -> &'static str {
        match self {
            Mode::Current => "sine:2:1",
            Mode::Force => "sine:100:1",
            Mode::JointPosition | Mode::MotorPosition | Mode::Impedance => "sine:0.1:1",
        }
    }

    /// The largest joint angle a setpoint of this mode may ask for, rad; `None` when the
    /// setpoint is not a joint angle. The firmware's joint range is per board
    /// (`vlca_firmware::Config::joint`, -pi..pi by default and narrower on the leg) and no
    /// parameter reports it, so the host refuses what no configuration accepts: beyond +-pi.
    pub fn joint_limit_rad(self) -> Option<f64> {
        match self {
            Mode::JointPosition | Mode::Impedance => Some(JOINT_LIMIT_RAD),
            Mode::Current | Mode::Force | Mode::MotorPosition => None,
        }
    }
}

/// The widest joint range of any firmware configuration, rad (the default
/// `vlca_firmware::Config::joint` range, -pi..pi).
pub const JOINT_LIMIT_RAD: f64 = std::f64::consts::PI;

impl StreamArgs {
    /// The `--wave` text, or the mode's [`Mode::default_wave`].
    pub fn wave_text(&self) -> &str {
        self.wave.as_deref().unwrap_or(self.mode.default_wave())
    }
}

/// Checks the run `a` describes with setpoints `wave` before any bus is opened; returns its
/// duration, s (`--duration`, else the waveform's own length, else 5 s).
///
/// Refused (exit 2): more than [`super::args::MAX_STREAM_CYCLES`] cycles (the pacer's
/// statistics keep one sample per cycle), a duration outside the shared range (a CSV or MCAP
/// waveform's own length too), and a joint target beyond [`Mode::joint_limit_rad`] at any
/// cycle.
pub fn validate(a: &StreamArgs, wave: &Waveform) -> Result<f64, HostError> {
    use super::args::{check_duration, MAX_STREAM_CYCLES};
    let duration = a.duration.or(wave.natural_duration_s()).unwrap_or(5.0);
    let duration = check_duration(duration)
        .map_err(|e| HostError::Input(format!("--duration (or the waveform's length): {e}")))?;
    let cycles = (duration * a.rate_hz).round();
    if cycles > MAX_STREAM_CYCLES {
        return Err(HostError::Input(format!(
            "--duration {duration} s at --rate-hz {} makes {cycles:e} cycles; at most \
             {MAX_STREAM_CYCLES:e} are accepted (lower the duration or the rate)",
            a.rate_hz
        )));
    }
    if let Some(limit) = a.mode.joint_limit_rad() {
        // Every value the stream will send: the cycle times of the pacer.
        let worst = (0..cycles as u64)
            .map(|k| wave.value(k as f64 / a.rate_hz))
            .find(|v| v.is_nan() || v.abs() > limit);
        if let Some(v) = worst {
            return Err(HostError::Input(format!(
                "the waveform asks for a joint angle of {v} rad; joint targets must stay \
                 within +-{limit:.4} rad (a joint's range is at most -pi..pi; in radians, not \
                 degrees)"
            )));
        }
    }
    Ok(duration)
}

/// The setpoint message for `mode` at value `v`.
pub fn setpoint(mode: Mode, v: f64, stiffness: f32, damping: f32) -> Message {
    let v = v as f32;
    match mode {
        Mode::Current => Message::CurrentSetpoint { i_q_a: v },
        Mode::Force => Message::ForceSetpoint {
            force_n: v,
            ff_n: 0.0,
        },
        Mode::JointPosition => Message::JointPositionSetpoint {
            pos_rad: v,
            vel_rad_s: 0.0,
            ff_torque_nm: 0.0,
        },
        Mode::MotorPosition => Message::MotorPositionSetpoint {
            pos_rad: v,
            vel_rad_s: 0.0,
            current_ff_a: 0.0,
        },
        Mode::Impedance => Message::JointImpedanceSetpoint {
            stiffness_nm_per_rad: stiffness,
            damping_nms_per_rad: damping,
            setpoint_rad: v,
            ff_torque_nm: 0.0,
        },
    }
}

fn live_line(ms: &MultiSession) -> String {
    let mut parts = Vec::new();
    for b in &ms.buses {
        for n in &b.nodes {
            // `n1` on the one unnamed bus, as before; `left/1` on a named one.
            let at = match &b.name {
                Some(_) => b.address(*n),
                None => format!("n{n}"),
            };
            parts.push(match b.session.book.nodes.get(&n.raw()) {
                Some(t) => format!(
                    "{}: {} F {:.0} N q {:.3} rad i {:.1} A T {:.0} C",
                    at, t.status.state, t.force_n, t.joint_pos_rad, t.i_q_a, t.winding_temp_c
                ),
                None => format!("{at}: silent"),
            });
        }
    }
    parts.join(" | ")
}

/// Runs `vlca stream`.
pub fn run(ctx: &Ctx, a: StreamArgs) -> Result<i32> {
    let which = ctx.buses.resolve_all(&a.node)?;
    let wave = match (&a.csv, &a.mcap) {
        (Some(p), _) => waveform::from_csv(p)?,
        (_, Some(p)) => waveform::from_mcap(p, &a.topic, &a.field)?,
        _ => a.wave_text().parse::<Waveform>()?,
    };
    let duration = validate(&a, &wave)?;
    if !(a.telemetry_timeout.is_finite() && (0.005..=10.0).contains(&a.telemetry_timeout)) {
        return Err(
            HostError::Input("--telemetry-timeout must be within 0.005..=10 s".into()).into(),
        );
    }
    let recorder = match &a.record {
        Some(p) => Some(Recorder::create_new(
            p,
            &ctx.buses.to_string(),
            if a.overwrite {
                Overwrite::Allow
            } else {
                Overwrite::Refuse
            },
        )?),
        None => None,
    };
    let liveness = Liveness {
        telemetry_timeout: Duration::from_secs_f64(a.telemetry_timeout),
        ..Liveness::default()
    };
    // Before any bus opens: a bad or non-loopback address is a usage error (exit 2). The live
    // view's buses are the streamed ones, in the sessions' order.
    let names: Vec<Option<String>> = which
        .iter()
        .map(|(i, _)| ctx.buses.buses.get(*i).and_then(|b| b.name.clone()))
        .collect();
    let live = a.live.start(&names)?.map(|l| Arc::new(Mutex::new(l)));
    let mut ms = MultiSession::open(&ctx.buses, &which, recorder.as_ref())?;
    // The live view sees what the sessions send and take, stamped as a recording is.
    if let Some(l) = &live {
        for (bus, b) in ms.buses.iter_mut().enumerate() {
            let l = Arc::clone(l);
            b.session.tap = Some(Box::new(move |t_ns, f| {
                if let Ok(mut l) = l.lock() {
                    l.frame(bus, t_ns, f);
                }
            }));
        }
    }
    // The buses' handles hold the file now; the last of them closes it.
    if let Some(r) = recorder {
        r.finish()?;
    }
    ms.each(|b| {
        vlca_host::client::require_protocol(
            b.session.bus.as_mut(),
            &b.nodes,
            Duration::from_secs(3),
            a.force,
        )
    })?;
    ms.wait_for_telemetry(Duration::from_secs(3))?;
    // Another host already streaming to these nodes shows within a few of its periods.
    ms.listen(Duration::from_millis(30))?;
    ms.check_no_foreign_commands()?;
    if let Some(c) = a.controller {
        ms.send_all(&Message::SelectController { controller: c })?;
    }
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let pb = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((duration * a.rate_hz).round() as u64)
    };
    pb.set_style(
        ProgressStyle::with_template("{bar:30} {elapsed_precise}/{duration_precise} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let (mode, k_s, d_s) = (a.mode, a.stiffness, a.damping);
    let enable = !a.no_enable;
    // Until every node reports enabled, the enable is resent to nodes still stopping from an
    // earlier run; after that every cycle checks that they follow.
    let mut confirmed = false;
    let mut sent_at = vec![Instant::now(); ms.buses.len()];
    let mut deadline = Instant::now() + liveness.enable_timeout;
    let result = ms.run_paced(
        period,
        Duration::from_secs_f64(duration),
        &ctx.stop,
        |ms, k, t| {
            // Every bus's setpoint of this cycle is queued before any check runs.
            ms.send_all(&setpoint(mode, wave.value(t), k_s, d_s))?;
            // Enable right after the first setpoint, so the node never runs without one.
            if k == 0 {
                if enable {
                    ms.nmt_all(NmtCommand::Enable)?;
                } else {
                    ms.check_following(&liveness)?;
                    confirmed = true;
                }
                sent_at.fill(Instant::now());
                deadline = Instant::now() + liveness.enable_timeout;
            }
            if confirmed {
                ms.check_following(&liveness)?;
            } else {
                ms.check_alive(&liveness)?;
                confirmed = ms.confirm_enabled(&mut sent_at, deadline)?;
            }
            if k.is_multiple_of(50) {
                pb.set_position(k);
                pb.set_message(live_line(ms));
            }
            if let Some(l) = &live {
                poll_live(l, ms)?;
            }
            Ok(())
        },
    );
    pb.finish_and_clear();
    // Safe stop on every path: normal end, Ctrl-C, a lost or faulted node, a transport error.
    // It is confirmed (the nodes report they left enabled) unless the nodes are gone.
    let disabled = match result.as_ref().map_err(HostError::inner) {
        Err(HostError::Lost { .. }) => ms.nmt_all(NmtCommand::Disable),
        _ => ms.disable_and_confirm(Duration::from_millis(500)),
    };
    let summary = live_line(&ms);
    let nodes_json = nodes_json(&ms, &ctx.buses);
    let mut faults_json = Vec::new();
    let mut faults = Vec::new();
    let (mut rx, mut tx, mut lost) = (0, 0, 0);
    let mut buses_json = Vec::new();
    for b in &ms.buses {
        for f in &b.session.faults {
            let mut v = serde_json::json!({"node": f.node, "code": f.code.name()});
            if let (Some(name), Some(o)) = (&b.name, v.as_object_mut()) {
                o.insert("bus".into(), name.clone().into());
            }
            faults_json.push(v);
            let at = vlca_protocol::NodeId::new(f.node)
                .map(|n| b.address(n))
                .unwrap_or_else(|| f.node.to_string());
            faults.push(format!("node {at}: {}", f.code));
        }
        let s = &b.session;
        rx += s.rx_frames;
        tx += s.tx_frames;
        lost += s.bus.lost_frames();
        buses_json.push(serde_json::json!({
            "bus": b.name, "frames_rx": s.rx_frames, "frames_tx": s.tx_frames,
            "frames_lost": s.bus.lost_frames(),
        }));
    }
    ms.finish()?;
    // The sessions, and with them the taps' references, are gone: the view can stop.
    if let Some(l) = live.and_then(|l| Arc::into_inner(l)?.into_inner().ok()) {
        l.stop();
    }
    let stats = match result {
        Ok(st) => st,
        Err(HostError::Interrupted) => {
            return match disabled {
                Ok(()) => {
                    eprintln!("interrupted; nodes disabled");
                    Ok(exit::INTERRUPTED)
                }
                Err(e) => {
                    eprintln!("interrupted; the disable was not confirmed ({e}): use `vlca estop`");
                    Ok(exit::INTERRUPTED)
                }
            };
        }
        Err(e) => {
            if disabled.is_err() {
                eprintln!("warning: could not confirm the nodes disabled; use `vlca estop`");
            }
            return Err(e.into());
        }
    };
    disabled?;
    if ctx.json {
        let mut v = serde_json::json!({
            "pacing": stats, "frames_rx": rx, "frames_tx": tx, "frames_lost": lost,
            "faults": faults_json, "nodes": nodes_json,
        });
        if !ctx.buses.is_single_unnamed() {
            if let Some(o) = v.as_object_mut() {
                o.insert("buses".into(), buses_json.into());
            }
        }
        print_json(&v);
    } else {
        println!(
            "streamed {} cycles at {} Hz{}: jitter p50 {:.1} us, p99 {:.1} us; {} frames out, {} in, {} lost",
            stats.cycles,
            a.rate_hz,
            if ctx.buses.buses.len() > 1 {
                format!(" on {} buses", ctx.buses.buses.len())
            } else {
                String::new()
            },
            stats.jitter_p50_us,
            stats.jitter_p99_us,
            tx,
            rx,
            lost
        );
        println!("{summary}");
        for f in &faults {
            println!("fault: {f}");
        }
    }
    Ok(if faults.is_empty() {
        exit::OK
    } else {
        exit::CHECK
    })
}

/// Serves the live view's queued parameter requests on the streamed buses (`--foxglove`,
/// docs/host.md "Live in Foxglove"). Its frames go to the transport directly: sent through
/// the session they would reach the view's own tap, whose lock this holds. The answers come
/// back through the sessions and their taps.
fn poll_live(live: &Mutex<Live>, ms: &mut MultiSession) -> vlca_host::Result<()> {
    let Ok(mut live) = live.lock() else {
        return Ok(());
    };
    live.poll(&mut |bus, f| match ms.buses.get_mut(bus) {
        Some(b) => Ok(b.session.bus.send(f)?),
        None => Err(HostError::Input(format!(
            "the live view addressed bus {bus}, which this stream does not drive"
        ))),
    })
}

/// Each node's last state and telemetry, as values (null where nothing arrived); with named
/// buses each carries its `bus`, and a joint of the robot file its `joint` name and, with a
/// moment-arm table, `torque_nm`: the elastomer force times the moment arm at its angle.
fn nodes_json(ms: &MultiSession, map: &BusMap) -> serde_json::Value {
    let mut out = Vec::new();
    for b in &ms.buses {
        let s = &b.session;
        for n in &b.nodes {
            let mut v = match s.book.nodes.get(&n.raw()) {
                Some(t) => serde_json::json!({
                    "node": n.raw(),
                    "state": t.status.state.name(),
                    "fault": t.status.fault.name(),
                    "force_n": t.force_n,
                    "joint_pos_rad": t.joint_pos_rad,
                    "i_q_a": t.i_q_a,
                    "winding_temp_c": s.book
                        .known(n.raw())
                        .has_slot(vlca_host::client::Known::WINDING_TEMP).then_some(t.winding_temp_c),
                }),
                None => serde_json::json!({"node": n.raw(), "state": null}),
            };
            if let (Some(name), Some(o)) = (&b.name, v.as_object_mut()) {
                o.insert("bus".into(), name.clone().into());
            }
            let at = Target {
                bus: b.index,
                node: *n,
            };
            if let (Some(j), Some(o)) = (map.joint_at(at), v.as_object_mut()) {
                o.insert("joint".into(), j.name.clone().into());
                if let (Some(arm), Some(t)) = (&j.moment_arm, s.book.nodes.get(&n.raw())) {
                    let torque = f64::from(t.force_n) * arm.at(f64::from(t.joint_pos_rad));
                    o.insert("torque_nm".into(), torque.into());
                }
            }
            out.push(v);
        }
    }
    out.into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: StreamArgs,
    }

    #[test]
    fn controller_names_are_the_protocols() {
        for c in ForceController::ALL {
            let cli = Cli::try_parse_from(["vlca", "--controller", c.name()]).unwrap();
            assert_eq!(cli.a.controller, Some(*c));
        }
        assert!(Cli::try_parse_from(["vlca", "--controller", "pid"]).is_err());
    }

    fn checked(args: &[&str]) -> Result<f64, HostError> {
        let a = Cli::try_parse_from([&["vlca"], args].concat()).unwrap().a;
        let wave = a.wave_text().parse::<Waveform>()?;
        validate(&a, &wave)
    }

    #[test]
    fn each_mode_has_a_default_in_its_own_unit() {
        let amplitude = |mode: &str| {
            let a = Cli::try_parse_from(["vlca", "--mode", mode]).unwrap().a;
            let w = a.wave_text().parse::<Waveform>().unwrap();
            (0..1000)
                .map(|k| w.value(k as f64 * 1e-3).abs())
                .fold(0.0, f64::max)
        };
        assert!((amplitude("current") - 2.0).abs() < 1e-3);
        assert!((amplitude("force") - 100.0).abs() < 1e-3);
        for m in ["joint-position", "motor-position", "impedance"] {
            assert!((amplitude(m) - 0.1).abs() < 1e-3, "{m}");
            assert!(checked(&["--mode", m]).is_ok(), "{m}");
        }
    }

    #[test]
    fn joint_targets_beyond_pi_are_refused() {
        for m in ["joint-position", "impedance"] {
            let e = checked(&["--mode", m, "--wave", "sine:100:1"]).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().contains("joint angle"), "{e}");
            // A step past the range late in the run is caught too.
            let late = ["--mode", m, "--wave", "step:4:4.5", "--duration", "5"];
            assert!(checked(&late).is_err());
            assert!(checked(&["--mode", m, "--wave", "step:3:1"]).is_ok());
        }
        // Motor positions are many turns through the screw: no joint limit.
        assert!(checked(&["--mode", "motor-position", "--wave", "sine:100:1"]).is_ok());
    }

    #[test]
    fn cycle_counts_are_bounded() {
        let e = checked(&["--duration", "1e6", "--rate-hz", "10000"]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("cycles"), "{e}");
        assert_eq!(
            checked(&["--duration", "1000", "--rate-hz", "10000"]).unwrap(),
            1000.0
        );
        // The waveform's own length is checked too (a chirp here, a CSV file alike).
        assert!(checked(&["--wave", "chirp:1:1:2:1e7"]).is_err());
    }
}
