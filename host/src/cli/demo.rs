//! `vlca demo`: the README's main job. Starts the simulated two-DOF leg with a 10 kg payload on
//! a private iceoryx2 bus (a `vlca sim` serve loop on a thread of this process), then runs the
//! operational-space controller on the host at 1 kHz (the one OSC loop of `vlca-leg`, with its
//! velocity filtering and reference lag matching): joint positions and velocities come in as
//! telemetry frames, screw-force setpoints go out as protocol frames. The hip follows the
//! paper's 1.7 Hz, 0.3 m up-down motion (docs/paper.md section 7). Everything is recorded to MCAP;
//! the hip tracking error and the peak winding temperatures are printed, and plots written.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use indicatif::ProgressBar;
use nalgebra::Vector2;
use vlca_host::error::exit;
use vlca_host::plot::{time_series_png, Series};
use vlca_host::record::Recorder;
use vlca_host::serve::{self, ServeOptions, SimKind, SimSetup};
use vlca_host::session::Session;
use vlca_host::transport::iceoryx::IceoryxBus;
use vlca_host::HostError;
use vlca_leg::model::{LegModel, LegParams, Linkage, UP_DOWN_CENTER_M};
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_leg::osc_loop::{OscLoop, OscLoopState};
use vlca_protocol::{Message, NmtCommand, NodeId};
use vlca_sim::{Rates, ANKLE_NODE_ID, KNEE_NODE_ID};

use super::{print_json, Ctx};

/// Arguments of `vlca demo`.
#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Output directory (demo.mcap, demo.json, PNG plots).
    #[arg(long, short, default_value = "out/demo")]
    pub out: PathBuf,
    /// Up-down motion time, s (after a 0.5 s hold; the amplitude fades in over 0.6 s). The 10 kg
    /// up-down needs more than the continuous current of each joint (docs/sim.md), so a long
    /// enough run derates: the output and demo.json say when, on which node and why.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Payload at the hip, kg (the paper: 10).
    #[arg(long, default_value_t = 10.0)]
    pub payload_kg: f64,
    /// Motion frequency, Hz (the paper: 1.7).
    #[arg(long, default_value_t = 1.7)]
    pub freq_hz: f64,
    /// Peak-to-peak hip travel, m (the paper: 0.3).
    #[arg(long, default_value_t = 0.3)]
    pub travel_m: f64,
}

/// The hip centre of the motion: the simulator's initial hip, where both joints share the load
/// (`vlca_leg::model::UP_DOWN_CENTER_M`, chosen by the sim's leg design sweep).
const CENTER_M: [f64; 2] = UP_DOWN_CENTER_M;
/// Hold before the motion starts, s.
const HOLD_S: f64 = 0.5;
/// Rate of the host's OSC loop, Hz (the nodes' force-loop rate).
const LOOP_HZ: f64 = 1000.0;
/// The error statistics skip the fade-in, s.
const SKIP_S: f64 = FADE_IN_S;

/// Runs `vlca demo`.
pub fn run(ctx: &Ctx, a: DemoArgs) -> Result<i32> {
    if !(a.duration > 0.0 && a.duration <= 50.0) {
        return Err(HostError::Input("--duration must be in (0, 50] s".into()).into());
    }
    std::fs::create_dir_all(&a.out).map_err(|e| HostError::file(&a.out, e))?;
    let bus_name = format!("demo-{}", std::process::id());
    let setup = SimSetup {
        kind: SimKind::Leg {
            payload_kg: a.payload_kg,
        },
        cooling: true,
        material: None,
        seed: 0,
        ideal: false,
        // A private bus: nothing else answers there.
        instance_seed: None,
        update_key: None,
    };
    let mut sim = serve::build(&setup)?;
    let sim_bus = IceoryxBus::open_serving(&bus_name)?;
    let host_bus = IceoryxBus::open(&bus_name)?;
    let sim_stop = Arc::new(AtomicBool::new(false));
    let sim_thread = {
        let stop = sim_stop.clone();
        std::thread::spawn(move || {
            let mut bus = sim_bus;
            serve::serve(
                sim.as_mut(),
                &mut bus,
                &ServeOptions::default(),
                &stop,
                |_| {},
            )
        })
    };
    let mcap = a.out.join("demo.mcap");
    let rec = Recorder::create(&mcap, &format!("iceoryx2:{bus_name}"))?;
    let mut s = Session::new(Box::new(host_bus), Some(rec));
    let result = drive(ctx, &a, &mut s);
    let nodes =
        [ANKLE_NODE_ID, KNEE_NODE_ID].map(|n| NodeId::actuator(n).unwrap_or(NodeId::BROADCAST));
    let _ = s.nmt_all(&nodes, NmtCommand::Disable);
    let _ = s.listen(Duration::from_millis(20));
    sim_stop.store(true, Ordering::Relaxed);
    let sim_stats = sim_thread
        .join()
        .map_err(|_| HostError::Sim("simulator thread panicked".into()))??;
    let faults = s.faults.clone();
    s.finish()?;
    let run = match result {
        Ok(r) => r,
        Err(HostError::Interrupted) => return Ok(exit::INTERRUPTED),
        Err(e) => return Err(e.into()),
    };
    // Statistics after the start-up transient.
    let errs: Vec<f64> = run
        .samples
        .iter()
        .filter(|p| p.t_s >= HOLD_S + SKIP_S)
        .map(|p| (p.ref_m - p.hip_m).norm())
        .collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    let max = errs.iter().copied().fold(0.0, f64::max);
    let noise = command_noise_n(&run.samples, NOISE_FROM_S);
    let derate = run.samples.iter().find_map(|p| {
        (0..2)
            .find(|i| p.derating[*i])
            .map(|i| (p.t_s, i, p.winding_c[i], p.housing_c[i]))
    });
    // The firmware derates on its winding estimate (from the soft limit) or on the measured
    // housing (the band below the housing limit, docs/firmware.md "Thermal").
    let thermal = vlca_sim::scheduler::firmware_config(ANKLE_NODE_ID, Rates::default()).thermal;
    let housing_band_c =
        f64::from(thermal.housing_limit_c) - f64::from(vlca_sim::thermal::HOUSING_DERATE_BAND_K);
    // (token for demo.json, sentence for the text output)
    let why = |h: f64| {
        if h >= housing_band_c {
            ("housing_derating_band", "the measured housing reached its derating band below the housing limit; the current limit falls from there")
        } else {
            ("winding_soft_limit", "the firmware's winding estimate reached its soft limit; the current limit falls from there")
        }
    };
    let derate_json = derate.map(|(t, i, w, h)| {
        let node = ["ankle", "knee"][i];
        serde_json::json!({
            "t_s": t,
            "node": node,
            "winding_estimated_c": w,
            "housing_measured_c": h,
            "why": why(h).0,
        })
    });
    let peak_est: Vec<f64> = (0..2)
        .map(|i| {
            run.samples
                .iter()
                .map(|p| p.winding_c[i])
                .fold(f64::MIN, f64::max)
        })
        .collect();
    // Plots.
    let t_series = |name: &str, f: &dyn Fn(&Sample) -> f64| Series {
        name: name.to_string(),
        points: run.samples.iter().map(|p| (p.t_s, f(p))).collect(),
    };
    time_series_png(
        &a.out.join("hip_y.png"),
        "hip height: reference and measured (from joint telemetry)",
        "time [s]",
        "hip y [m]",
        &[
            t_series("reference", &|p| p.ref_m[1]),
            t_series("measured", &|p| p.hip_m[1]),
        ],
    )?;
    time_series_png(
        &a.out.join("hip_error.png"),
        "hip tracking error |x_ref - x|",
        "time [s]",
        "error [mm]",
        &[t_series("error", &|p| (p.ref_m - p.hip_m).norm() * 1e3)],
    )?;
    time_series_png(
        &a.out.join("winding_temp.png"),
        "estimated winding temperature (telemetry)",
        "time [s]",
        "temperature [degC]",
        &[
            t_series("ankle", &|p| p.winding_c[0]),
            t_series("knee", &|p| p.winding_c[1]),
        ],
    )?;
    time_series_png(
        &a.out.join("force.png"),
        "screw force: command and elastomer force (telemetry)",
        "time [s]",
        "force [N]",
        &[
            t_series("ankle command", &|p| p.cmd_n[0]),
            t_series("ankle F_k", &|p| p.force_n[0]),
            t_series("knee command", &|p| p.cmd_n[1]),
            t_series("knee F_k", &|p| p.force_n[1]),
        ],
    )?;
    let report = serde_json::json!({
        "payload_kg": a.payload_kg,
        "motion": {"freq_hz": a.freq_hz, "travel_m": a.travel_m, "duration_s": a.duration},
        "statistics_from_s": HOLD_S + SKIP_S,
        "hip_error_rms_m": rms,
        "hip_error_max_m": max,
        "paper_hip_error_bound_m": 0.025,
        // Each node's command minus its 25 ms centred moving average, from `from_s`.
        "force_command_noise_rms_n": {"ankle": noise[0], "knee": noise[1], "from_s": NOISE_FROM_S},
        "derating": derate_json,
        "peak_winding_estimated_c": {"ankle": peak_est[0], "knee": peak_est[1]},
        "peak_winding_simulated_c": {"ankle": sim_stats.peak_winding_c.first(), "knee": sim_stats.peak_winding_c.get(1)},
        "pacing": run.pacing,
        "frames": {"host_tx": run.tx, "host_rx": run.rx, "sim_in": sim_stats.frames_in, "sim_out": sim_stats.frames_out},
        "faults": faults.iter().map(|f| serde_json::json!({"node": f.node, "code": f.code.name()})).collect::<Vec<_>>(),
        "wall_s": run.wall_s,
        "files": {"mcap": mcap, "plots": ["hip_y.png", "hip_error.png", "winding_temp.png", "force.png"]},
    });
    std::fs::write(
        a.out.join("demo.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .map_err(|e| HostError::file(&a.out.join("demo.json"), e))?;
    if ctx.json {
        print_json(&report);
    } else {
        println!(
            "hip tracking error (from {:.1} s: after the {HOLD_S} s hold and the {SKIP_S} s fade-in): rms {:.1} mm, max {:.1} mm (paper: under 25 mm)",
            HOLD_S + SKIP_S,
            rms * 1e3,
            max * 1e3
        );
        println!(
            "force-command noise (command minus its 25 ms moving average, from {NOISE_FROM_S:.1} s): ankle {:.0} N, knee {:.0} N rms",
            noise[0], noise[1]
        );
        match derate {
            None => println!("no derating during the run"),
            Some((t, i, w, h)) => println!(
                "derated at {t:.2} s: the {} node (winding estimate {w:.1} degC, housing {h:.1} degC): {}; the hip sags",
                ["ankle", "knee"][i],
                why(h).1
            ),
        }
        println!(
            "peak winding temperature: ankle {:.1} degC, knee {:.1} degC (firmware estimate); {:.1} / {:.1} degC (simulated)",
            peak_est[0],
            peak_est[1],
            sim_stats.peak_winding_c.first().copied().unwrap_or(f64::NAN),
            sim_stats.peak_winding_c.get(1).copied().unwrap_or(f64::NAN)
        );
        println!(
            "1 kHz command period jitter: p50 {:.1} us, p99 {:.1} us; {} frames out, {} in",
            run.pacing.jitter_p50_us, run.pacing.jitter_p99_us, run.tx, run.rx
        );
        for f in &faults {
            println!("fault: node {}: {}", f.node, f.code);
        }
        println!("wrote {}/{{demo.mcap, demo.json, hip_y.png, hip_error.png, winding_temp.png, force.png}}", a.out.display());
    }
    Ok(if faults.is_empty() {
        exit::OK
    } else {
        exit::CHECK
    })
}

/// The force-command noise statistic skips the first second (hold and enable).
const NOISE_FROM_S: f64 = 1.0;
/// Window of the moving average the noise is measured against, samples (25 ms at 1 kHz).
const NOISE_WINDOW: usize = 25;

/// RMS of each node's force command minus its centred 25 ms moving average, over the samples
/// from `from_s` (the high-frequency part of the command: what the motor's current has to follow
/// without moving the leg), N.
fn command_noise_n(samples: &[Sample], from_s: f64) -> [f64; 2] {
    let half = NOISE_WINDOW / 2;
    [0, 1].map(|i| {
        let x: Vec<f64> = samples.iter().map(|p| p.cmd_n[i]).collect();
        let (mut sum, mut n) = (0.0, 0usize);
        for k in half..x.len().saturating_sub(half) {
            if samples.get(k).is_none_or(|p| p.t_s < from_s) {
                continue;
            }
            let w = &x[k - half..=k + half];
            let avg = w.iter().sum::<f64>() / w.len() as f64;
            sum += (x[k] - avg).powi(2);
            n += 1;
        }
        (sum / n.max(1) as f64).sqrt()
    })
}

/// The amplitude of the motion fades in over this time, s (a smoothstep, so that the
/// reference's velocity and acceleration stay continuous at the start).
const FADE_IN_S: f64 = 0.6;

struct Sample {
    t_s: f64,
    ref_m: Vector2<f64>,
    hip_m: Vector2<f64>,
    cmd_n: [f64; 2],
    force_n: [f64; 2],
    winding_c: [f64; 2],
    /// Measured housing temperatures, °C (telemetry).
    housing_c: [f64; 2],
    /// The node reports that it is derating (time to derate 0).
    derating: [bool; 2],
}

struct RunOut {
    samples: Vec<Sample>,
    pacing: vlca_host::session::PacingStats,
    tx: u64,
    rx: u64,
    wall_s: f64,
}

fn drive(ctx: &Ctx, a: &DemoArgs, s: &mut Session) -> Result<RunOut, HostError> {
    let ids = [ANKLE_NODE_ID, KNEE_NODE_ID];
    let nodes: Vec<NodeId> = ids
        .iter()
        .map(|n| vlca_host::client::node_id(*n))
        .collect::<Result<_, _>>()?;
    s.wait_for_telemetry(&nodes, Duration::from_secs(5))?;
    let model = LegModel::new(LegParams {
        payload_kg: a.payload_kg,
        ..LegParams::default()
    });
    let center = Vector2::new(CENTER_M[0], CENTER_M[1]);
    let trajectory = Trajectory::FadeIn {
        center,
        hold_s: HOLD_S,
        fade_in_s: FADE_IN_S,
        motion: Box::new(Trajectory::up_down(center, a.travel_m, a.freq_hz)),
    };
    // The simulated nodes run the default firmware configuration: its joint-velocity filter is
    // the one the loop matches the reference's lag to.
    let node_cutoff_hz = ids.map(|id| {
        f64::from(
            vlca_sim::scheduler::firmware_config(id, Rates::default())
                .joint
                .velocity_cutoff_hz,
        )
    });
    let osc = OscLoop::new(
        model,
        [Linkage::ankle(), Linkage::knee()],
        trajectory,
        OscGains::tracking(),
        LOOP_HZ,
        node_cutoff_hz,
    );
    let mut osc_state = OscLoopState::default();
    let total = HOLD_S + a.duration;
    let pb = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((total * 1000.0) as u64)
    };
    let mut samples = Vec::with_capacity((total * 1000.0) as usize);
    let wall = Instant::now();
    let pacing = s.run_paced(
        Duration::from_secs_f64(1.0 / LOOP_HZ),
        Duration::from_secs_f64(total),
        &ctx.stop,
        |s, k, t| {
            let snap = |i: usize| s.book.nodes.get(&ids[i]).copied().unwrap_or_default();
            let (a0, a1) = (snap(0), snap(1));
            // A temperature is NaN (left out of the plots) until its telemetry slot arrived.
            let known = [s.book.known(ids[0]), s.book.known(ids[1])];
            let temp = |i: usize, slot: u8, v: f32| {
                if known[i].has_slot(slot) {
                    f64::from(v)
                } else {
                    f64::NAN
                }
            };
            let q = Vector2::new(f64::from(a0.joint_pos_rad), f64::from(a1.joint_pos_rad));
            let qd = Vector2::new(f64::from(a0.joint_vel_rad_s), f64::from(a1.joint_vel_rad_s));
            let out = osc.step(&mut osc_state, t, q, qd);
            for (node, f) in nodes.iter().zip(out.force_n) {
                s.send(
                    *node,
                    &Message::ForceSetpoint {
                        force_n: f as f32,
                        ff_n: 0.0,
                    },
                )?;
            }
            if k == 20 {
                s.nmt_all(&nodes, NmtCommand::Enable)?;
            }
            samples.push(Sample {
                t_s: t,
                ref_m: out.reference.pos,
                hip_m: out.hip,
                cmd_n: out.force_n,
                force_n: [f64::from(a0.force_n), f64::from(a1.force_n)],
                winding_c: [
                    temp(0, vlca_host::client::Known::WINDING_TEMP, a0.winding_temp_c),
                    temp(1, vlca_host::client::Known::WINDING_TEMP, a1.winding_temp_c),
                ],
                housing_c: [
                    temp(0, vlca_host::client::Known::HOUSING_TEMP, a0.housing_temp_c),
                    temp(1, vlca_host::client::Known::HOUSING_TEMP, a1.housing_temp_c),
                ],
                derating: [a0.time_to_derate_s <= 0.0, a1.time_to_derate_s <= 0.0],
            });
            if k.is_multiple_of(100) {
                pb.set_position(k);
                pb.set_message(format!("hip y {:.3} m", out.hip[1]));
            }
            Ok(())
        },
    )?;
    pb.finish_and_clear();
    Ok(RunOut {
        samples,
        pacing,
        tx: s.tx_frames,
        rx: s.rx_frames,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}
