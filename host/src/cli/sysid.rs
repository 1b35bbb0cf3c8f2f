//! `vlca sysid`: chirp a node in current mode with its output blocked, compute the frequency
//! response of elastomer deflection to current, fit `N / (M s^2 + B s + k_r)`, write a Bode PNG
//! and a JSON report.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::Args;
use indicatif::ProgressBar;
use vlca_host::error::exit;
use vlca_host::plot::bode_png;
use vlca_host::record::Recorder;
use vlca_host::session::Session;
use vlca_host::sysid::{fit_plant, frequency_response, log_space, FreqPoint};
use vlca_host::waveform::Waveform;
use vlca_host::{client, HostError};
use vlca_protocol::{Message, NmtCommand, ParamId};

use super::{print_json, Ctx};

/// Force per amp N = eta k_tau N_m = 0.9 * 0.0448 N m/A * 3316 rad/m (docs/paper.md section 1).
pub const FORCE_PER_AMP: f64 = 133.7;
/// Reflected motor damping b_m N_m^2 = 2.0e-4 N m s * 3316^2 (docs/paper.md section 1).
pub const B_M_REFLECTED: f64 = 2199.0;

/// Arguments of `vlca sysid`.
#[derive(Args, Debug, Clone)]
pub struct SysidArgs {
    /// Node id.
    #[arg(long, short, default_value_t = 1)]
    pub node: u8,
    /// Chirp amplitude, A (q-axis current).
    #[arg(long, default_value_t = 2.0)]
    pub amplitude: f64,
    /// Start frequency, Hz.
    #[arg(long, default_value_t = 1.0)]
    pub f0: f64,
    /// End frequency, Hz.
    #[arg(long, default_value_t = 80.0)]
    pub f1: f64,
    /// Sweep time, s.
    #[arg(long, default_value_t = 12.0)]
    pub duration: f64,
    /// Output directory (bode.png, sysid.json, sysid.mcap).
    #[arg(long, short, default_value = "out/sysid")]
    pub out: PathBuf,
    /// Force per amp N of the actuator, N/A (default: docs/paper.md section 1).
    #[arg(long, default_value_t = FORCE_PER_AMP)]
    pub force_per_amp: f64,
    /// Command watchdog of the node during the sweep, s (restored afterwards). Longer than the
    /// default 50 ms so that a busy host does not trip it; the output is blocked.
    #[arg(long, default_value_t = 0.25)]
    pub watchdog_s: f32,
    /// Reflected motor damping b_m N_m^2, N s/m (default: docs/paper.md section 1).
    #[arg(long, default_value_t = B_M_REFLECTED)]
    pub b_m_reflected: f64,
    /// Drive a node whose protocol hash differs from this host's (refused otherwise, exit 7).
    #[arg(long)]
    pub force: bool,
    /// Largest acceptable fit rms relative error (0.2 = 20 %): above it the results are still
    /// written, with a warning and advice, and the command exits 7.
    #[arg(long, default_value_t = 0.2)]
    pub max_fit_error: f64,
}

/// What a fit's rms relative error says about it: below 10 % the model explains the response,
/// above 20 % the parameters are not to be trusted.
fn fit_quality(rms: f64) -> &'static str {
    if !rms.is_finite() {
        "failed"
    } else if rms <= 0.10 {
        "good"
    } else if rms <= 0.20 {
        "fair"
    } else {
        "poor"
    }
}

/// What to change when a fit is poor.
const FIT_ADVICE: &str = "a longer sweep (--duration) or a larger amplitude (--amplitude), for \
more signal over the noise; a narrower band (--f1), to stay below the loop's own dynamics; and a \
blocked output: the model assumes one, so a moving load or a slack mount fits badly";

/// Runs `vlca sysid`.
pub fn run(ctx: &Ctx, a: SysidArgs) -> Result<i32> {
    let node = client::node_id(a.node)?;
    if !(a.max_fit_error > 0.0 && a.max_fit_error.is_finite()) {
        return Err(HostError::Input("--max-fit-error must be > 0".into()).into());
    }
    if !(a.f0 > 0.0 && a.f1 > a.f0 * 2.0 && a.duration >= 1.0 && a.amplitude > 0.0) {
        return Err(HostError::Input(
            "need 0 < f0, f1 > 2 f0, duration >= 1 s, amplitude > 0".into(),
        )
        .into());
    }
    std::fs::create_dir_all(&a.out).map_err(|e| HostError::file(&a.out, e))?;
    let rec = Recorder::create(&a.out.join("sysid.mcap"), &ctx.bus.to_string())?;
    let mut s = Session::new(ctx.open()?, Some(rec));
    s.wait_for_telemetry(&[node], Duration::from_secs(3))?;
    client::require_protocol(s.bus.as_mut(), &[node], Duration::from_secs(1), a.force)?;
    // The node turns deflection into force with its calibrated stiffness: undo it.
    let k_cal = client::param_read(s.bus.as_mut(), node, ParamId::StiffnessNPerM)?.value as f64;
    let old_watchdog = client::param_read(s.bus.as_mut(), node, ParamId::WatchdogTimeoutS)?.value;
    client::param_write(
        s.bus.as_mut(),
        node,
        ParamId::WatchdogTimeoutS,
        a.watchdog_s,
    )?;
    let chirp = Waveform::Chirp {
        amplitude: a.amplitude,
        f0_hz: a.f0,
        f1_hz: a.f1,
        duration_s: a.duration,
        offset: 0.0,
    };
    // 0.5 s settle before and after the sweep.
    let total = a.duration + 1.0;
    let n = (total * 1000.0) as usize;
    let (mut u, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let pb = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(n as u64)
    };
    // Lock-step with the node's 1 kHz telemetry: sample n of the record is telemetry frame n,
    // and the answer to it is the command for the next force-loop tick. The record is then on
    // the node's own clock, whatever the host's scheduling jitter (a constant lag is fitted).
    let res = lockstep(
        &mut s,
        node,
        n,
        &ctx.stop,
        |k| {
            let i = chirp.value(k as f64 * 1e-3 - 0.5);
            if k.is_multiple_of(100) {
                pb.set_position(k);
            }
            i
        },
        &mut u,
        &mut y,
        k_cal,
    );
    pb.finish_and_clear();
    // The watchdog may only be lowered while enabled: restore it once the node is disabled,
    // not while it is still stopping (interrupted or not).
    let stopped = s.disable_and_wait(&[node], Duration::from_secs(2));
    if let Err(e) = &stopped {
        eprintln!("warning: {e}; the watchdog stays at {} s", a.watchdog_s);
    }
    stopped?;
    client::param_write(
        s.bus.as_mut(),
        node,
        ParamId::WatchdogTimeoutS,
        old_watchdog,
    )?;
    let faults = s.faults.clone();
    s.finish()?;
    let pacing = res?;
    let pacing = serde_json::json!({"telemetry_driven_samples": pacing});
    if let Some(f) = faults.first() {
        return Err(HostError::Check(format!(
            "node {} faulted during the chirp: {}",
            f.node, f.code
        ))
        .into());
    }
    let freqs = log_space(a.f0 * 1.5, a.f1 / 1.25, 40);
    let pts = frequency_response(&u, &y, 1e-3, &freqs);
    let fit = fit_plant(&pts, a.force_per_amp, a.b_m_reflected)
        .map_err(|e| HostError::Check(e.to_string()))?;
    // Plot force per amp (N/A): what the node reports, k_cal times deflection.
    let to_force = |f_hz: f64, h: vlca_host::sysid::Complex| FreqPoint::new(f_hz, h * k_cal);
    let measured: Vec<FreqPoint> = pts.iter().map(|p| to_force(p.f_hz, p.h)).collect();
    let model: Vec<FreqPoint> = log_space(freqs[0], freqs[freqs.len() - 1], 200)
        .into_iter()
        .map(|f| to_force(f, fit.response(f)))
        .collect();
    let png = a.out.join("bode.png");
    bode_png(
        &png,
        &format!(
            "node {}: F_k / i_q, fit k_r {:.3e} N/m, M {:.0} kg, b_r {:.0} N s/m \
             ({:.1}-{:.0} Hz of the {}-{} Hz chirp)",
            node,
            fit.k_r_n_per_m,
            fit.reflected_mass_kg,
            fit.b_r_ns_per_m,
            freqs[0],
            freqs[freqs.len() - 1],
            a.f0,
            a.f1
        ),
        &measured,
        Some(&model),
    )?;
    let quality = fit_quality(fit.rms_relative_error);
    // A NaN error (a failed fit) is poor too.
    let poor = fit.rms_relative_error.is_nan() || fit.rms_relative_error > a.max_fit_error;
    let report = serde_json::json!({
        "fit_quality": quality,
        "fit_acceptable": !poor,
        "max_fit_error": a.max_fit_error,
        "node": node.raw(),
        "bus": ctx.bus.to_string(),
        "chirp": {"amplitude_a": a.amplitude, "f0_hz": a.f0, "f1_hz": a.f1, "duration_s": a.duration},
        "stiffness_calibration_n_per_m": k_cal,
        "fit": fit,
        "pacing": pacing,
        "points": measured,
        "bode_png": png,
    });
    std::fs::write(
        a.out.join("sysid.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .map_err(|e| HostError::file(&a.out.join("sysid.json"), e))?;
    if ctx.json {
        print_json(&report);
    } else {
        println!(
            "k_r {:.4e} N/m   b_r {:.0} N s/m (B {:.0})   M {:.1} kg   f_n {:.2} Hz   zeta {:.3}   delay {:.2} ms   fit rms {:.1} % ({})",
            fit.k_r_n_per_m,
            fit.b_r_ns_per_m,
            fit.damping_total_ns_per_m,
            fit.reflected_mass_kg,
            fit.natural_hz,
            fit.damping_ratio,
            fit.delay_s * 1e3,
            fit.rms_relative_error * 100.0,
            quality
        );
        println!(
            "wrote {} and {}",
            png.display(),
            a.out.join("sysid.json").display()
        );
    }
    if poor {
        eprintln!(
            "warning: the fit is {quality}: rms error {:.1} % above the accepted {:.1} % \
             (--max-fit-error); do not trust these parameters. Try {FIT_ADVICE}.",
            fit.rms_relative_error * 100.0,
            a.max_fit_error * 100.0
        );
        return Ok(exit::CHECK);
    }
    Ok(exit::OK)
}

/// Runs `n` telemetry-driven cycles: for each telemetry frame of `node`, records the input
/// and the measured deflection, then sends the next current setpoint. Returns the samples taken.
#[allow(clippy::too_many_arguments)]
fn lockstep(
    s: &mut Session,
    node: vlca_protocol::NodeId,
    n: usize,
    stop: &std::sync::atomic::AtomicBool,
    mut input: impl FnMut(u64) -> f64,
    u: &mut Vec<f64>,
    y: &mut Vec<f64>,
    k_cal: f64,
) -> Result<usize, HostError> {
    let mut k: u64 = 0;
    let mut cmd = input(0);
    s.send(node, &Message::CurrentSetpoint { i_q_a: cmd as f32 })?;
    s.send(node, &Message::Nmt(NmtCommand::Enable))?;
    let before = s.book.frames.get(&node.raw()).copied().unwrap_or(0);
    let mut seen = before;
    while u.len() < n {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(HostError::Interrupted);
        }
        let Some(f) = s.bus.recv_timeout(Duration::from_millis(200))? else {
            return Err(HostError::NoResponse {
                node: node.raw(),
                timeout_ms: 200,
            });
        };
        s.rx_frames += 1;
        if let Some(r) = s.recorder.as_mut() {
            r.record(vlca_host::session::unix_ns(), &f)?;
        }
        if let Ok((from, Message::Fault { code, .. })) = vlca_protocol::decode(&f) {
            s.faults.push(vlca_host::session::SeenFault {
                node: from.raw(),
                code,
            });
        }
        if s.book.update(&f) != Some(node.raw()) {
            continue;
        }
        let count = s.book.frames.get(&node.raw()).copied().unwrap_or(0);
        if count == seen {
            continue;
        }
        seen = count;
        let Some(t) = s.book.nodes.get(&node.raw()) else {
            continue;
        };
        if !matches!(
            vlca_protocol::decode(&f),
            Ok((_, Message::Telemetry(_) | Message::TelemetryFd(_)))
        ) {
            continue;
        }
        u.push(cmd);
        y.push(f64::from(t.force_n) / k_cal);
        k += 1;
        cmd = input(k);
        s.send(node, &Message::CurrentSetpoint { i_q_a: cmd as f32 })?;
    }
    Ok(u.len())
}
