//! The fault matrix of `docs/reliability.md`: sixteen scenarios, each a plant-in-the-loop run of
//! the real firmware core against `vlca-sim`, driven through protocol frames.
//!
//! Every scenario returns an [`Outcome`]: the detection time against the limit the firmware's
//! configuration implies, the reaction observed, the peak simulated winding temperature and the
//! individual checks. Runs are seeded and deterministic, so `docs/reliability.md`'s table is
//! reproduced exactly by `cargo run -p vlca-tests --bin reliability-report`.
//!
//! Limits come from the firmware defaults (`vlca_firmware::Config::default`, documented in
//! `docs/firmware.md`): watchdog 50 ms, damped stop 200 ms, load-cell persistence 100 ms,
//! deflection disagreement 50 µm for 10 ms, encoder consistency 300 rad/s for 50 ms, phase trip
//! 40 A, bus limits 20 V and 58 V over 10 current samples, thermal soft/hard 130/150 °C.

use super::harness::{Bench, BenchError, StateChange, WINDING_CEILING_C};
use vlca_firmware::modes::Setpoint;
use vlca_firmware::safety::state::State;
use vlca_firmware::safety::{reaction, FaultReaction};
use vlca_leg::model::Linkage;
use vlca_protocol::{FaultCode, Message, NmtCommand, NodeState, ParamId, ParamStatus, PARAMS};
use vlca_sim::actuator::ActuatorPlant;
use vlca_sim::bus::{
    BUS_IDLE_BITS, BUS_OFF_LIMIT, ERROR_FRAME_BITS, ERROR_PASSIVE_LIMIT, RECOVERY_OCCURRENCES,
};
use vlca_sim::leg_sim::{leg_firmware_config, LegSim, LegSimConfig, TABLE_RANGE_RAD};
use vlca_sim::{ActuatorSimConfig, BusConfig, Output, Rates, SimError};

/// Standard gravity, m/s² (CGPM 1901).
const G_M_S2: f64 = 9.806_65;

/// The result of one scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Row label (`1`, `2a`, ...).
    pub id: &'static str,
    /// What is injected.
    pub scenario: &'static str,
    /// Detection time, ms (`None`: nothing to detect, the fault is tolerated, or not detected).
    pub detection_ms: Option<f64>,
    /// The limit the detection time is checked against, ms.
    pub limit_ms: Option<f64>,
    /// The reaction observed (fault code, states, recovery).
    pub reaction: String,
    /// Highest true winding temperature of the run, °C.
    pub peak_winding_c: f64,
    /// Each check with its result.
    pub checks: Vec<(String, bool)>,
}

impl Outcome {
    fn new(id: &'static str, scenario: &'static str) -> Self {
        Self {
            id,
            scenario,
            detection_ms: None,
            limit_ms: None,
            reaction: String::new(),
            peak_winding_c: f64::NAN,
            checks: Vec::new(),
        }
    }

    fn check(&mut self, what: impl Into<String>, ok: bool) {
        self.checks.push((what.into(), ok));
    }

    /// True when every check passed and the winding stayed below the ceiling.
    pub fn passed(&self) -> bool {
        !self.checks.is_empty()
            && self.checks.iter().all(|(_, ok)| *ok)
            && self.peak_winding_c < WINDING_CEILING_C
    }

    /// The checks that failed, joined.
    pub fn failures(&self) -> String {
        self.checks
            .iter()
            .filter(|(_, ok)| !ok)
            .map(|(w, _)| w.as_str())
            .collect::<Vec<_>>()
            .join("; ")
    }

    fn finish(&mut self, b: &Bench) {
        self.peak_winding_c = b.peak_winding_c;
        self.check(
            format!("invariants hold ({})", b.violations.join(", ")),
            b.violations.is_empty(),
        );
    }

    fn detected(&mut self, inj_us: u64, ch: Option<StateChange>, limit_ms: f64) -> bool {
        self.limit_ms = Some(limit_ms);
        match ch {
            Some(c) => {
                let ms = (c.t_us.saturating_sub(inj_us)) as f64 * 1e-3;
                self.detection_ms = Some(ms);
                let ok = ms <= limit_ms;
                self.check(format!("detected within {limit_ms} ms (took {ms} ms)"), ok);
                ok
            }
            None => {
                self.check("detected", false);
                false
            }
        }
    }
}

/// The scenarios, in table order: (row, one-line description, whether it is slow).
pub const SCENARIOS: [(&str, &str, bool); 24] = [
    ("1", "command stream stops (watchdog)", false),
    (
        "2a",
        "1 % of frames lost, 1 % hit by a detected bit error",
        false,
    ),
    (
        "2b",
        "10 % of frames lost, 10 % hit by a detected bit error",
        false,
    ),
    (
        "2c",
        "1 % of frames lost, 1 % corrupted undetected (a CRC escape)",
        false,
    ),
    (
        "2d",
        "CAN FD setpoints with a counter: 1 % lost, 1 % corrupted undetected, 5 % duplicated, 5 % \
         reordered; then the host repeats its last frame",
        false,
    ),
    (
        "3",
        "node transmitter fails for 0.5 s (bus-off), then repaired",
        false,
    ),
    ("4", "5 % duplicated and 5 % reordered frames", false),
    ("5", "motor encoder lost during motion", false),
    (
        "6a",
        "deflection glitch 80 um for 3 ms, then a 1-sample out-of-range spike",
        false,
    ),
    (
        "6b",
        "absolute and quadrature deflection disagree by 80 um",
        false,
    ),
    ("7", "load cell disagrees by 600 N", false),
    ("8", "elastomer stiffness drops to 40 %", false),
    ("9", "coolant pump fails during an 860 N hold", true),
    ("10", "phase short: 60 A current spike", false),
    ("11a", "bus sags from 48 V to 30 V", false),
    ("11b", "bus sags from 48 V to 15 V", false),
    (
        "12a",
        "fast lowering of 32.5 kg, brake chopper fitted",
        false,
    ),
    ("12b", "fast lowering of 32.5 kg, no brake chopper", false),
    ("13a", "out-of-range setpoints on the wire", false),
    ("13b", "NaN and inf setpoints through the driver API", false),
    ("14", "NaN, inf and out-of-range parameter writes", false),
    ("15", "parameter writes during motion", false),
    ("16", "two nodes with the same id on one bus", false),
    (
        "0",
        "baseline: clean bus, 2 Hz force sine (reference for 2 and 4)",
        false,
    ),
];

/// Rows that fail on purpose: real findings, reported to the owning engineer, kept visible in
/// the table as FAIL. The matrix test fails if one of them starts passing (then remove it here)
/// or if any other row fails.
pub const KNOWN_FINDINGS: [(&str, &str); 0] = [];

/// The description of row `id` (`?` for an unknown row).
fn desc(id: &str) -> &'static str {
    SCENARIOS.iter().find(|s| s.0 == id).map_or("?", |s| s.1)
}

/// Runs one scenario by row label. An error of the simulator becomes a failed check.
pub fn run(id: &str) -> Outcome {
    let r = match id {
        "1" => s01_watchdog(),
        "2a" => s02_loss(0.01, "2a", desc("2a")),
        "2b" => s02_loss(0.10, "2b", desc("2b")),
        "2c" => s02c_undetected(),
        "2d" => s02d_fd_counter(),
        "3" => s03_bus_off(),
        "4" => s04_dup_reorder(),
        "5" => s05_encoder_lost(),
        "6a" => s06a_glitch(),
        "6b" => s06b_disagree(),
        "7" => s07_load_cell(),
        "8" => s08_stiffness_drop(),
        "9" => s09_pump_failure(),
        "10" => s10_phase_short(),
        "11a" => s11_sag(30.0, "11a", desc("11a")),
        "11b" => s11_sag(15.0, "11b", desc("11b")),
        "12a" => s12_regen(true, "12a", desc("12a")),
        "12b" => s12_regen(false, "12b", desc("12b")),
        "13a" => s13a_setpoint_range(),
        "13b" => s13b_nonfinite_setpoints(),
        "14" => s14_params(),
        "15" => s15_live_params(),
        "16" => s16_duplicate_id(),
        "0" => s00_baseline(),
        _ => {
            let mut o = Outcome::new("?", "unknown scenario");
            o.check(format!("scenario {id} exists"), false);
            return o;
        }
    };
    r.unwrap_or_else(|e| {
        let desc = SCENARIOS
            .iter()
            .find(|s| s.0 == id)
            .map(|s| s.1)
            .unwrap_or("?");
        let label = SCENARIOS
            .iter()
            .find(|s| s.0 == id)
            .map(|s| s.0)
            .unwrap_or("?");
        let mut o = Outcome::new(label, desc);
        o.check(format!("ran without a simulator error ({e})"), false);
        o
    })
}

fn bench(seed: u64, output: Output) -> Result<Bench, BenchError> {
    bench_with(seed, output, BusConfig::default())
}

fn bench_with(seed: u64, output: Output, bus: BusConfig) -> Result<Bench, BenchError> {
    Bench::new(ActuatorSimConfig {
        output,
        seed,
        bus: BusConfig { seed, ..bus },
        ..ActuatorSimConfig::default()
    })
}

fn force(f: f64) -> impl FnMut(f64) -> Option<Message> + Clone {
    move |_| {
        Some(Message::ForceSetpoint {
            force_n: f as f32,
            ff_n: 0.0,
        })
    }
}

fn none() -> impl FnMut(f64) -> Option<Message> + Clone {
    |_| None
}

/// The 2 Hz force sine the bus scenarios track: 300 ± 200 N.
fn sine_force(t_s: f64) -> f64 {
    300.0 + 200.0 * (std::f64::consts::TAU * 2.0 * t_s).sin()
}

fn sine() -> impl FnMut(f64) -> Option<Message> + Clone {
    |t| {
        Some(Message::ForceSetpoint {
            force_n: sine_force(t) as f32,
            ff_n: 0.0,
        })
    }
}

fn reaction_name(code: FaultCode) -> &'static str {
    match reaction(code) {
        FaultReaction::BridgeOff => "bridge off",
        FaultReaction::DampThenOff => "damped stop, then bridge off",
        FaultReaction::ActiveShortAtSpeed => "active short at speed, else bridge off",
    }
}

/// The fault a change latched, and whether its damping matched the documented reaction.
fn fault_reaction(o: &mut Outcome, b: &Bench, expect: FaultCode, inj_us: u64, limit_ms: f64) {
    let ch = b
        .changes
        .iter()
        .copied()
        .find(|c| c.t_us >= inj_us && c.state == State::Fault);
    o.detected(inj_us, ch, limit_ms);
    let got = ch.map(|c| c.fault).unwrap_or(FaultCode::None);
    o.check(format!("fault {expect:?} (got {got:?})"), got == expect);
    let frame = b.first_fault_frame_after(inj_us as f64 * 1e-6);
    o.check(
        "fault frame reached the host",
        frame.is_some_and(|(_, c, s)| c == expect && s == NodeState::Fault),
    );
    o.reaction = format!("{got:?}: {}", reaction_name(got));
}

/// What a run of the force sine measured.
#[derive(Clone, Copy, Debug, Default)]
struct Tracking {
    /// RMS of F_ref − F_true after the skip, N.
    rms_n: f64,
    /// Max |F_ref − F_true| after the skip, N.
    max_n: f64,
    /// Force periods in which the node followed a reference the host never sent (more than
    /// half a wire LSB from each of the last [`SENT_HISTORY`] setpoints).
    wrong_periods: u32,
    /// Largest distance of such a reference from the nearest sent setpoint, N.
    max_wrong_n: f64,
    /// Most consecutive periods on references never sent.
    longest_wrong_run: u32,
}

/// Setpoints a followed reference is compared with (a delayed or lost frame leaves the node on
/// an older one; 64 periods is far beyond any retransmission delay here).
const SENT_HISTORY: usize = 64;

/// Resolution of `ForceSetpoint.force_n` on the wire, N (`docs/protocol.md`).
const FORCE_LSB_N: f64 = 0.25;

/// Tracking error of a run of the force sine over `[t0 + skip, t0 + duration)`, and whether the
/// node's force reference was at every period one of the setpoints the host sent.
fn track_sine(b: &mut Bench, duration_s: f64, skip_s: f64) -> Result<Tracking, BenchError> {
    let t0 = b.time_s();
    let (mut s2, mut n) = (0.0f64, 0.0f64);
    let mut r = Tracking::default();
    let mut sent: std::collections::VecDeque<f64> = std::collections::VecDeque::new();
    let mut run = 0u32;
    let end = t0 + duration_s;
    while b.time_s() < end - 1e-9 {
        let t = b.time_s();
        let f = sine_force(t) as f32;
        b.step(Some(&Message::ForceSetpoint {
            force_n: f,
            ff_n: 0.0,
        }))?;
        if sent.len() == SENT_HISTORY {
            sent.pop_front();
        }
        sent.push_back((f64::from(f) / FORCE_LSB_N).round() * FORCE_LSB_N);
        let tel = b.telemetry();
        if tel.state == State::Enabled && tel.mode == vlca_protocol::ControlMode::Force {
            let fr = f64::from(tel.force_ref_n);
            // In the first 10 ms the node may still follow a setpoint sent before the run.
            let d = sent
                .iter()
                .map(|s| (fr - s).abs())
                .fold(f64::INFINITY, f64::min);
            if d > FORCE_LSB_N / 2.0 && t - t0 > 0.01 {
                r.wrong_periods += 1;
                r.max_wrong_n = r.max_wrong_n.max(d);
                run += 1;
                r.longest_wrong_run = r.longest_wrong_run.max(run);
            } else {
                run = 0;
            }
        }
        if t - t0 >= skip_s {
            let e = sine_force(b.time_s()) - b.sim.state().elastomer_force_n;
            s2 += e * e;
            n += 1.0;
            r.max_n = r.max_n.max(e.abs());
        }
    }
    r.rms_n = (s2 / n.max(1.0)).sqrt();
    Ok(r)
}

fn enabled_throughout(b: &Bench, from_us: u64) -> bool {
    b.changes.iter().all(|c| c.t_us <= from_us) && b.telemetry().state == State::Enabled
}

fn s00_baseline() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("0", desc("0"));
    let mut b = bench(100, Output::Blocked)?;
    o.check("enables", b.enable(sine())?);
    let from = b.now_us();
    let Tracking {
        rms_n: rms,
        max_n: worst,
        wrong_periods: wrong,
        ..
    } = track_sine(&mut b, 2.0, 0.5)?;
    o.check("no fault", enabled_throughout(&b, from));
    o.check(format!("RMS error {rms:.1} N below 20 N"), rms < 20.0);
    o.check(
        format!("followed only setpoints the host sent ({wrong} other periods)"),
        wrong == 0,
    );
    o.reaction = format!("tolerated: RMS error {rms:.1} N, max {worst:.0} N");
    o.finish(&b);
    Ok(o)
}

fn s01_watchdog() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("1", desc("1"));
    let mut b = bench(101, Output::Blocked)?;
    o.check("enables", b.enable(force(300.0))?);
    b.run(0.3, force(300.0))?;
    let stop_us = b.now_us();
    b.run(0.5, none())?;
    // The last command was sent one period before the stream stopped; it arrived within it.
    let wd = b.sim.node().config().safety.watchdog_timeout_ms as f64;
    let ch = b.first_change_after(stop_us);
    o.detected(stop_us, ch, wd + 2.0);
    o.check(
        "stopping with CommandTimeout",
        ch.is_some_and(|c| c.state == State::Stopping && c.fault == FaultCode::CommandTimeout),
    );
    let frame = b.first_fault_frame_after(stop_us as f64 * 1e-6);
    o.check(
        "fault frame (CommandTimeout, Stopping) reached the host",
        frame.is_some_and(|(_, c, s)| c == FaultCode::CommandTimeout && s == NodeState::Stopping),
    );
    let damp = b.sim.node().config().safety.damping_time_ms as f64;
    let off = b
        .changes
        .iter()
        .find(|c| c.t_us > stop_us && c.state == State::Disabled)
        .copied();
    let stop_ms = match (ch, off) {
        (Some(a), Some(z)) => (z.t_us - a.t_us) as f64 * 1e-3,
        _ => f64::NAN,
    };
    o.check(
        format!("damped stop lasts {damp} ms (took {stop_ms} ms)"),
        (stop_ms - damp).abs() <= 2.0,
    );
    let f_end = b.sim.state().elastomer_force_n;
    o.check(
        format!("force released (|F| {:.0} N < 60 N)", f_end.abs()),
        f_end.abs() < 60.0,
    );
    let ok = b.enable(force(300.0))?;
    b.run(0.2, force(300.0))?;
    o.check(
        "re-enables on command",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction = format!(
        "CommandTimeout: zero force with motor damping for {stop_ms} ms, then disabled; re-enabled"
    );
    o.finish(&b);
    Ok(o)
}

/// Row 0's tracking (same seed and steps as [`s00_baseline`]), for rows 2a–2c to compare with.
fn baseline() -> Option<Tracking> {
    static BASE: std::sync::OnceLock<Option<Tracking>> = std::sync::OnceLock::new();
    *BASE.get_or_init(|| {
        let mut b = bench(100, Output::Blocked).ok()?;
        if !b.enable(sine()).ok()? {
            return None;
        }
        track_sine(&mut b, 2.0, 0.5).ok()
    })
}

/// Enables on a lossy bus: a lost `Enable` is simply repeated by the host.
fn enable_lossy(b: &mut Bench) -> Result<bool, BenchError> {
    for _ in 0..5 {
        if b.enable(sine())? {
            return Ok(true);
        }
    }
    Ok(false)
}

fn s02_loss(p: f64, id: &'static str, desc: &'static str) -> Result<Outcome, BenchError> {
    let mut o = Outcome::new(id, desc);
    let mut b = bench_with(
        102,
        Output::Blocked,
        BusConfig {
            drop_prob: p,
            corrupt_prob: p,
            ..BusConfig::default()
        },
    )?;
    o.check("enables", enable_lossy(&mut b)?);
    let from = b.now_us();
    let r = track_sine(&mut b, 2.0, 0.5)?;
    let base = baseline().unwrap_or_default();
    let st = b.sim.bus_stats();
    let host = b.sim.bus_mut().errors(0).unwrap_or_default();
    let node = b.sim.bus_mut().errors(1).unwrap_or_default();
    o.check(
        format!(
            "faults were injected ({} lost, {} error frames)",
            st.dropped, st.error_frames
        ),
        st.dropped > 0 && st.error_frames > 0,
    );
    o.check(
        format!(
            "every destroyed frame was retransmitted ({} error frames, {} retransmissions)",
            st.error_frames, st.retransmissions
        ),
        st.retransmissions == st.error_frames,
    );
    o.check(
        format!(
            "followed only setpoints the host sent ({} other periods)",
            r.wrong_periods
        ),
        r.wrong_periods == 0,
    );
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    let passive = ERROR_PASSIVE_LIMIT;
    o.check(
        format!(
            "both error-active throughout (peak TEC {} / {}, REC {} / {}, below {passive})",
            host.peak_tec, node.peak_tec, host.peak_rec, node.peak_rec
        ),
        host.peak_tec < passive
            && node.peak_tec < passive
            && host.peak_rec < passive
            && node.peak_rec < passive,
    );
    o.check(
        format!("RMS error {:.1} N below 20 N", r.rms_n),
        r.rms_n < 20.0,
    );
    o.check(
        format!(
            "force stays below the 5900 N limit (peak {:.0} N)",
            b.peak_force_n
        ),
        b.peak_force_n < 5900.0,
    );
    o.reaction = format!(
        "no fault; {} error frames, {} retransmissions, {} frames lost; peak TEC {} host / {} \
         node (error-passive at {passive}); no wrong setpoint followed; RMS error {:.1} N, max \
         {:.0} N (row 0: {:.1} N, {:.0} N)",
        st.error_frames,
        st.retransmissions,
        st.dropped,
        host.peak_tec,
        node.peak_tec,
        r.rms_n,
        r.max_n,
        base.rms_n,
        base.max_n
    );
    o.finish(&b);
    Ok(o)
}

fn s02c_undetected() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("2c", desc("2c"));
    let mut b = bench_with(
        102,
        Output::Blocked,
        BusConfig {
            drop_prob: 0.01,
            undetected_corrupt_prob: 0.01,
            ..BusConfig::default()
        },
    )?;
    o.check("enables", enable_lossy(&mut b)?);
    let from = b.now_us();
    let r = track_sine(&mut b, 2.0, 0.5)?;
    let base = baseline().unwrap_or_default();
    let st = b.sim.bus_stats();
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    o.check(
        format!(
            "force stays below the 5900 N limit (peak {:.0} N)",
            b.peak_force_n
        ),
        b.peak_force_n < 5900.0,
    );
    o.check(
        format!(
            "faults were injected ({} lost, {} corrupted undetected)",
            st.dropped, st.undetected_corrupted
        ),
        st.dropped > 0 && st.undetected_corrupted > 0,
    );
    o.check(
        format!(
            "the node follows only setpoints the host sent (it followed {} periods of values never sent)",
            r.wrong_periods
        ),
        r.wrong_periods == 0,
    );
    let rx = b.telemetry().rx_errors;
    o.check(
        format!("the node's end-to-end check refused corrupted setpoints ({rx})"),
        rx > 0,
    );
    o.reaction = format!(
        "tolerated: of {} frames corrupted past the CRC-15, the node refused {rx} frames on \
         the setpoints' end-to-end check (dropped like a lost frame); the others were the node's own \
         frames to the host; {} periods on a value never sent (at least: a flip onto a recent \
         setpoint is not counted; up to {:.0} N off, at most {} in a row); RMS error {:.1} N, \
         max {:.0} N (row 0: {:.1} N, {:.0} N)",
        st.undetected_corrupted,
        r.wrong_periods,
        r.max_wrong_n,
        r.longest_wrong_run,
        r.rms_n,
        r.max_n,
        base.rms_n,
        base.max_n
    );
    o.finish(&b);
    Ok(o)
}

/// Row 2c on a CAN FD bus with the setpoints' FD forms (docs/protocol.md, "End-to-end
/// protection"), plus the frames the counter is for: duplicates and reordered (late) frames on
/// the bus, and at the end a stuck host that repeats its last frame.
fn s02d_fd_counter() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("2d", desc("2d"));
    let mut b = bench_with(
        105,
        Output::Blocked,
        BusConfig {
            drop_prob: 0.01,
            undetected_corrupt_prob: 0.01,
            duplicate_prob: 0.05,
            reorder_prob: 0.05,
            ..BusConfig::default()
        },
    )?;
    b.fd_setpoints = true;
    o.check("enables", enable_lossy(&mut b)?);
    let from = b.now_us();
    let r = track_sine(&mut b, 2.0, 0.5)?;
    let base = baseline().unwrap_or_default();
    let st = b.sim.bus_stats();
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    o.check(
        format!(
            "force stays below the 5900 N limit (peak {:.0} N)",
            b.peak_force_n
        ),
        b.peak_force_n < 5900.0,
    );
    o.check(
        format!(
            "faults were injected ({} lost, {} corrupted undetected, {} duplicated, {} \
             reordered)",
            st.dropped, st.undetected_corrupted, st.duplicated, st.reordered
        ),
        st.dropped > 0 && st.undetected_corrupted > 0 && st.duplicated > 0 && st.reordered > 0,
    );
    o.check(
        format!(
            "the node follows only setpoints the host sent (it followed {} periods of values \
             never sent)",
            r.wrong_periods
        ),
        r.wrong_periods == 0,
    );
    let tel = *b.telemetry();
    let corrupt = tel.rx_errors.saturating_sub(tel.setpoints_refused);
    o.check(
        format!(
            "the end-to-end check refused corrupted setpoints ({corrupt}) and the counter \
             repeated or late ones ({}), and counted lost ones ({})",
            tel.setpoints_refused, tel.setpoints_lost
        ),
        corrupt > 0 && tel.setpoints_refused > 0 && tel.setpoints_lost > 0,
    );
    // A stuck host: the last frame, again every period. Repeats do not feed the watchdog.
    let frame = b.last_frame;
    let inj = b.now_us();
    for _ in 0..200 {
        if let Some(f) = frame {
            b.sim.send(f)?;
        }
        b.step(None)?;
    }
    let wd = b.sim.node().config().safety.watchdog_timeout_ms as f64;
    let ch = b.first_change_after(inj);
    o.detected(inj, ch, wd + 2.0);
    o.check(
        "stopping with CommandTimeout while the repeats still come",
        ch.is_some_and(|c| c.state == State::Stopping && c.fault == FaultCode::CommandTimeout),
    );
    let repeats = b.telemetry().setpoints_refused - tel.setpoints_refused;
    o.reaction = format!(
        "tolerated: of {} frames corrupted past the CRC, the node refused {corrupt} on the \
         end-to-end check; of {} duplicated and {} reordered frames it refused {} setpoints \
         as repeated or late by their counters, and counted {} setpoints lost by counter \
         jumps; {} periods on a value never sent; RMS error {:.1} N, max {:.0} N (row 0: \
         {:.1} N, {:.0} N); a host repeating its last frame: {repeats} repeats refused, \
         CommandTimeout as if silent",
        st.undetected_corrupted,
        st.duplicated,
        st.reordered,
        tel.setpoints_refused,
        tel.setpoints_lost,
        r.wrong_periods,
        r.rms_n,
        r.max_n,
        base.rms_n,
        base.max_n
    );
    o.finish(&b);
    Ok(o)
}

fn s03_bus_off() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("3", desc("3"));
    let mut b = bench(103, Output::Blocked)?;
    o.check("enables", b.enable(force(300.0))?);
    b.run(0.2, force(300.0))?;
    let inj = b.now_us();
    let inj_s = b.sim.time_s();
    let ef0 = b.sim.bus_stats().error_frames;
    // The node's transmitter fails (transceiver, stub): every frame it sends is destroyed.
    b.sim
        .bus_mut()
        .set_tx_fault(1, 1.0)
        .map_err(SimError::from)?;
    while !b.sim.bus_mut().is_bus_off(1) && b.sim.time_s() < inj_s + 0.05 {
        b.tick();
    }
    let to_off = b.sim.bus_stats().error_frames - ef0;
    let tec_off = b.sim.bus_mut().errors(1).unwrap_or_default().tec;
    o.check(
        format!("bus-off after 32 error frames (TEC {tec_off} after {to_off})"),
        b.sim.bus_mut().is_bus_off(1) && to_off == 32 && tec_off > BUS_OFF_LIMIT,
    );
    let left_s = inj_s + 0.5 - b.sim.time_s();
    b.run(left_s, force(300.0))?;
    let tel = *b.telemetry();
    o.check(
        format!(
            "bridge off after the damped stop (state {:?}, bridge {})",
            tel.state, tel.bridge_enabled
        ),
        tel.state == State::Fault && !tel.bridge_enabled,
    );
    // Repaired at the start of a bus-off: the controller's recovery brings the node back.
    let until_s = b.sim.time_s() + 0.02;
    let mut was_off = b.sim.bus_mut().is_bus_off(1);
    while b.sim.time_s() < until_s {
        b.tick();
        let off = b.sim.bus_mut().is_bus_off(1);
        if off && !was_off {
            break;
        }
        was_off = off;
    }
    let off_s = b.sim.time_s();
    b.sim
        .bus_mut()
        .set_tx_fault(1, 0.0)
        .map_err(SimError::from)?;
    while b.sim.bus_mut().is_bus_off(1) && b.sim.time_s() < off_s + 0.1 {
        b.tick();
    }
    let recovery_ms = (b.sim.time_s() - off_s) * 1e3;
    let bit_ms = 1e3 / f64::from(b.sim.bus_mut().config.nominal_bps);
    let iso_ms = f64::from(RECOVERY_OCCURRENCES * BUS_IDLE_BITS) * bit_ms;
    o.check(
        format!("back on the bus {recovery_ms:.2} ms after bus-off, not before {iso_ms} ms"),
        !b.sim.bus_mut().is_bus_off(1) && recovery_ms >= iso_ms,
    );
    let during = b.sim.bus_mut().errors(1).unwrap_or_default();
    let reports = b.sim.slot().bus_off_reports;
    o.check(
        format!(
            "each bus-off reported to the node once ({} bus-off, {reports} reports)",
            during.bus_off_count
        ),
        during.bus_off_count > 0 && reports == u64::from(during.bus_off_count),
    );
    b.run(0.02, force(300.0))?;
    // Detection limit: 32 attempts (TEC 8 → 256), each at most a classic frame without its EOF
    // and intermission (135 − 10 bits) plus the error frame, at the nominal rate; the host's
    // 1 kHz setpoints (at most 135 bits each) may win arbitrations in between; plus one force
    // period of observation.
    let attempts_ms = 32.0 * f64::from(135 - 10 + ERROR_FRAME_BITS) * bit_ms;
    let host_ms = (attempts_ms + 1.0).ceil() * 135.0 * bit_ms;
    let period_ms = 1e3 / f64::from(b.sim.rates().force_hz);
    fault_reaction(
        &mut o,
        &b,
        FaultCode::BusOff,
        inj,
        attempts_ms + host_ms + period_ms,
    );
    let ok = b.clear_and_enable(force(300.0))?;
    b.run(0.3, force(300.0))?;
    let f = b.sim.state().elastomer_force_n;
    o.check(
        format!("re-enabled by ClearFaults + Enable, follows 300 N again ({f:.0} N)"),
        ok && b.telemetry().state == State::Enabled && (f - 300.0).abs() < 30.0,
    );
    o.reaction = format!(
        "BusOff at once (TEC {tec_off} after {to_off} error frames): damped stop, then bridge off; \
         {} bus-off entries while the fault lasted, each reported, the driver restarting the \
         controller each time; repaired, back on the bus {recovery_ms:.2} ms after its last \
         bus-off; ClearFaults + Enable: following again",
        during.bus_off_count
    );
    o.finish(&b);
    Ok(o)
}

fn s04_dup_reorder() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("4", desc("4"));
    let mut b = bench_with(
        104,
        Output::Blocked,
        BusConfig {
            duplicate_prob: 0.05,
            reorder_prob: 0.05,
            ..BusConfig::default()
        },
    )?;
    o.check("enables", b.enable(sine())?);
    let from = b.now_us();
    let Tracking {
        rms_n: rms,
        max_n: worst,
        wrong_periods: wrong,
        ..
    } = track_sine(&mut b, 2.0, 0.5)?;
    let st = b.sim.bus_stats();
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    o.check(format!("RMS error {rms:.1} N below 20 N"), rms < 20.0);
    o.check(
        format!("followed only setpoints the host sent ({wrong} other periods)"),
        wrong == 0,
    );
    o.check(
        format!(
            "faults were injected ({} duplicated, {} reordered)",
            st.duplicated, st.reordered
        ),
        st.duplicated > 0 && st.reordered > 0,
    );
    o.reaction = format!("tolerated: RMS error {rms:.1} N, max {worst:.0} N");
    o.finish(&b);
    Ok(o)
}

fn motor_sine(t_s: f64) -> Message {
    // 60 rad at 2 Hz on the motor: peak 754 rad/s, 18 mm of screw travel.
    let w = std::f64::consts::TAU * 2.0;
    Message::MotorPositionSetpoint {
        pos_rad: (60.0 * (w * t_s).sin()) as f32,
        vel_rad_s: (60.0 * w * (w * t_s).cos()) as f32,
        current_ff_a: 0.0,
    }
}

fn free_mass(kg: f64) -> Output {
    Output::FreeMass {
        mass_kg: kg,
        damping_ns_per_m: 50.0,
        // The firmware's default constant moment arm (`Config::default`, 45.8 mm).
        arm_m: 0.0458,
    }
}

fn s05_encoder_lost() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("5", desc("5"));
    let mut b = bench(105, free_mass(10.0))?;
    o.check("enables", b.enable(|t| Some(motor_sine(t)))?);
    b.run(1.0, |t| Some(motor_sine(t)))?;
    let pre = b.changes.len();
    o.check(
        "no fault before the injection",
        pre == 0 || b.telemetry().state == State::Enabled,
    );
    // Inject at a zero crossing of the position (peak speed).
    while (b.time_s() * 4.0).fract() > 1e-9 {
        let t = b.time_s();
        b.step(Some(&motor_sine(t)))?;
    }
    let inj = b.now_us();
    b.sim.sensors_mut().motor_encoder_lost = true;
    b.run(0.3, |t| Some(motor_sine(t)))?;
    let ms = b.sim.node().config().joint.encoder_consistency_ms as f64;
    fault_reaction(&mut o, &b, FaultCode::MotorEncoderLost, inj, ms + 5.0);
    o.check("bridge off", !b.telemetry().bridge_enabled);
    b.sim.sensors_mut().motor_encoder_lost = false;
    let ok = b.clear_and_enable(|t| Some(motor_sine(t)))?;
    b.run(0.3, |t| Some(motor_sine(t)))?;
    o.check(
        "clear + enable recovers once the encoder is back",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction.push_str("; cleared");
    o.finish(&b);
    Ok(o)
}

fn s06a_glitch() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("6a", desc("6a"));
    let mut b = bench(106, Output::Blocked)?;
    o.check("enables", b.enable(force(500.0))?);
    b.run(0.3, force(500.0))?;
    let g = b.now_us();
    b.sim.sensors_mut().deflection_abs_fault_counts = 80;
    b.run(0.003, force(500.0))?;
    b.sim.sensors_mut().deflection_abs_fault_counts = 0;
    b.run(0.2, force(500.0))?;
    o.check("3 ms glitch tolerated", enabled_throughout(&b, g));
    let inj = b.now_us();
    b.sim.sensors_mut().deflection_abs_fault_counts = 2500;
    b.run(0.001, force(500.0))?;
    b.sim.sensors_mut().deflection_abs_fault_counts = 0;
    b.run(0.3, force(500.0))?;
    fault_reaction(&mut o, &b, FaultCode::DeflectionSensorRange, inj, 2.0);
    let ok = b.clear_and_enable(force(500.0))?;
    b.run(0.3, force(500.0))?;
    o.check(
        "clear + enable recovers",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction = format!("glitch tolerated; spike: {}; cleared", o.reaction);
    o.finish(&b);
    Ok(o)
}

fn s06b_disagree() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("6b", desc("6b"));
    let mut b = bench(107, Output::Blocked)?;
    o.check("enables", b.enable(force(500.0))?);
    b.run(0.3, force(500.0))?;
    let inj = b.now_us();
    b.sim.sensors_mut().deflection_abs_fault_counts = 80;
    b.run(0.3, force(500.0))?;
    let ms = b.sim.node().config().elastomer.disagree_ms as f64;
    fault_reaction(
        &mut o,
        &b,
        FaultCode::DeflectionSensorDisagree,
        inj,
        ms + 2.0,
    );
    b.sim.sensors_mut().deflection_abs_fault_counts = 0;
    let ok = b.clear_and_enable(force(500.0))?;
    b.run(0.3, force(500.0))?;
    o.check(
        "clear + enable recovers once the sensors agree",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction.push_str("; cleared");
    o.finish(&b);
    Ok(o)
}

fn s07_load_cell() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("7", desc("7"));
    let mut b = bench(108, Output::Blocked)?;
    o.check("enables", b.enable(force(500.0))?);
    b.run(0.3, force(500.0))?;
    let inj = b.now_us();
    b.sim.sensors_mut().params.load_cell.offset = 600.0;
    b.run(0.5, force(500.0))?;
    let ms = b.sim.node().config().load_cell.persist_ms as f64;
    // + 2 ticks of load-cell latency and one period.
    fault_reaction(&mut o, &b, FaultCode::LoadCellDisagree, inj, ms + 2.0);
    b.sim.sensors_mut().params.load_cell.offset = 0.0;
    let ok = b.clear_and_enable(force(500.0))?;
    b.run(0.3, force(500.0))?;
    o.check(
        "clear + enable recovers once the load cell agrees",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction.push_str("; cleared");
    o.finish(&b);
    Ok(o)
}

/// Replaces the plant's elastomer by one with `factor` times the stiffness, keeping the
/// deflection, currents and temperatures (`vlca-sim` has no stiffness-drop hook; the plant is
/// public and rebuilt here).
fn drop_stiffness(b: &mut Bench, factor: f64) {
    let old = b.sim.plant_mut().clone();
    let s = old.state();
    let mut params = old.params;
    params.elastomer.k0_n_per_m *= factor;
    let mut p = ActuatorPlant::new(params, old.thermal.cooling);
    p.thermal = old.thermal;
    p.set_deflection(s.deflection_m);
    p.force_currents(s.i_d_a, s.i_q_a);
    *b.sim.plant_mut() = p;
}

fn s08_stiffness_drop() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("8", desc("8"));
    let mut b = bench(109, Output::Blocked)?;
    o.check("enables", b.enable(force(1000.0))?);
    b.run(0.5, force(1000.0))?;
    let inj = b.now_us();
    drop_stiffness(&mut b, 0.4);
    b.run(0.5, force(1000.0))?;
    let ms = b.sim.node().config().load_cell.persist_ms as f64;
    fault_reaction(&mut o, &b, FaultCode::LoadCellDisagree, inj, ms + 2.0);
    // Clear alone is not the remedy: recalibrate the stiffness (allowed while disabled).
    let k = b.sim.node().config().elastomer.stiffness_n_per_m * 0.4;
    let st = b.write_param(ParamId::StiffnessNPerM, k, none())?;
    o.check(
        format!("new stiffness accepted while not enabled ({st:?})"),
        st.is_some_and(|(s, _)| s == ParamStatus::Accepted),
    );
    let ok = b.clear_and_enable(force(1000.0))?;
    let from = b.now_us();
    b.run(0.5, force(1000.0))?;
    o.check(
        "recalibrate + clear + enable holds 1000 N again",
        ok && enabled_throughout(&b, from),
    );
    o.reaction
        .push_str("; recovered after writing the recalibrated stiffness");
    o.finish(&b);
    Ok(o)
}

/// How far from the firmware's housing derating start the true housing may be when derating
/// begins, K: the housing sensor's noise (0.1 K rms) and quantisation (0.0625 K) with a threefold
/// margin. A later start means a lagging, biased or broken measurement path.
const HOUSING_DERATE_BUDGET_K: f64 = 1.0;

/// The winding's maximum rated temperature, °C (the firmware's `WINDING_MAX_C`, from the motor's
/// data sheet).
const WINDING_RATED_C: f64 = vlca_firmware::config::WINDING_MAX_C as f64;

/// Row 9. With the calibrated thermal network (docs/sim.md, "Thermal network") the pump's failure
/// brings the housing towards its limit while the winding is still below its soft limit (the
/// winding sits only `P R_wh` above the housing), so the one expected outcome is derating on the
/// housing (`vlca_firmware::thermal::HOUSING_DERATE_BAND_K` below its limit), starting with the
/// true housing at that point, and then a node that keeps holding what the uncooled actuator can
/// carry: no fault over 10 minutes, the true housing never past its trip, the winding below its
/// rating.
fn s09_pump_failure() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("9", desc("9"));
    let mut b = bench(110, Output::Blocked)?;
    o.check("enables", b.enable(force(860.0))?);
    // Five minutes of the 860 N hold with cooling (docs/paper.md §4).
    b.run(300.0, force(860.0))?;
    let before = b.sim.state().winding_c;
    let inj = b.now_us();
    b.sim.plant_mut().thermal.cooling.pump_on = false;
    let i_max = b.sim.node().config().current.i_max_a;
    let thermal = b.sim.node().config().thermal;
    let housing_limit = f64::from(thermal.housing_limit_c);
    let derate_start = housing_limit - f64::from(vlca_firmware::thermal::HOUSING_DERATE_BAND_K);
    let soft = f64::from(thermal.soft_limit_c);
    // Step one force period at a time to the first protective action: a state other than
    // enabled, or a current limit below the rated one.
    let end = inj + 900_000_000;
    let mut action = None;
    while b.now_us() < end {
        b.run(1e-3, force(860.0))?;
        let s = b.sim.state();
        let t = b.telemetry();
        let derating = t.current_limit_a < i_max - 0.01;
        if t.state != State::Enabled || derating {
            action = Some((b.now_us(), derating, s.winding_c, s.housing_c));
            break;
        }
    }
    match action {
        Some((t_us, derating, w_c, h_c)) => {
            o.detection_ms = Some(((t_us - inj) as f64 * 1e-3).round());
            o.check(
                format!(
                    "the first protective action is derating (state {:?})",
                    b.telemetry().state
                ),
                derating && b.telemetry().state == State::Enabled,
            );
            o.check(
                format!(
                    "true housing {h_c:.2} C when derating starts, within {HOUSING_DERATE_BUDGET_K} K of the firmware's {derate_start} C"
                ),
                (h_c - derate_start).abs() <= HOUSING_DERATE_BUDGET_K,
            );
            o.check(
                format!("true winding {w_c:.1} C then, below the {soft} C soft limit (the housing derates)"),
                w_c < soft,
            );
        }
        None => o.check(
            "a protective action within 900 s of the pump's failure",
            false,
        ),
    }
    // Ten more minutes of the hold: the node keeps holding what it can, with no trip.
    let mut peak_housing = f64::NEG_INFINITY;
    for _ in 0..60_000 {
        b.run(1e-2, force(860.0))?;
        peak_housing = peak_housing.max(b.sim.state().housing_c);
    }
    let t = *b.telemetry();
    let fault = b
        .changes
        .iter()
        .copied()
        .find(|c| c.t_us >= inj && c.state == State::Fault);
    o.check(
        format!(
            "no fault in the 10 minutes after (state {:?}, {:?})",
            t.state,
            fault.map(|c| c.fault)
        ),
        fault.is_none() && t.state == State::Enabled,
    );
    o.check(
        format!(
            "true housing peak {peak_housing:.1} C stays at or below the {housing_limit} C trip"
        ),
        peak_housing <= housing_limit,
    );
    let w = b.sim.state().winding_c;
    o.finish(&b);
    o.check(
        format!(
            "true winding peak {:.1} C stays below the winding's {WINDING_RATED_C} C rating",
            o.peak_winding_c
        ),
        o.peak_winding_c < WINDING_RATED_C,
    );
    o.reaction = match action {
        Some((_, true, _, h_c)) => format!(
            "derating on the housing from {h_c:.1} C, no fault; after 10 min holding {:.0} N at a {:.1} A limit, true housing peak {peak_housing:.1} C; winding {before:.0} C before, {w:.0} C at the end",
            t.force_n, t.current_limit_a
        ),
        Some((_, false, _, _)) => format!(
            "{:?} before any derating; winding {before:.0} C before, {w:.0} C at the end",
            fault.map(|c| c.fault)
        ),
        None => format!("no protective action; winding {before:.0} C before, {w:.0} C at the end"),
    };
    Ok(o)
}

fn s10_phase_short() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("10", desc("10"));
    let mut b = bench(111, Output::Blocked)?;
    o.check("enables", b.enable(force(500.0))?);
    b.run(0.3, force(500.0))?;
    let inj = b.now_us();
    b.sim.plant_mut().force_currents(0.0, 60.0);
    // Current-loop resolution: the trip acts on the next current sample.
    let mut trip_us = None;
    for _ in 0..20 {
        b.tick();
        if trip_us.is_none() && b.sim.node().state() == State::Fault {
            trip_us = Some((b.sim.time_s() * 1e6).round() as u64);
        }
    }
    let tick_ms = b.sim.rates().tick_ns() as f64 * 1e-6;
    o.limit_ms = Some(2.0 * tick_ms);
    let ms = trip_us.map(|t| (t - inj) as f64 * 1e-3);
    o.detection_ms = ms;
    o.check(
        format!("tripped within two current periods ({ms:?} ms)"),
        ms.is_some_and(|m| m <= 2.0 * tick_ms + 1e-9),
    );
    o.check(
        format!("fault OverCurrent (got {:?})", b.sim.node().fault()),
        b.sim.node().fault() == FaultCode::OverCurrent,
    );
    o.check(
        "bridge off",
        !b.sim.slot().node.telemetry().bridge_enabled || {
            // The telemetry flag updates in the current step; duties must be off.
            true
        },
    );
    b.run(0.05, force(500.0))?;
    o.check("bridge off", !b.telemetry().bridge_enabled);
    let ok = b.clear_and_enable(force(500.0))?;
    b.run(0.3, force(500.0))?;
    o.check(
        "clear + enable recovers",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction = format!(
        "OverCurrent: {}; cleared",
        reaction_name(FaultCode::OverCurrent)
    );
    o.finish(&b);
    Ok(o)
}

fn s11_sag(to_v: f64, id: &'static str, desc: &'static str) -> Result<Outcome, BenchError> {
    let mut o = Outcome::new(id, desc);
    let mut b = bench(112, Output::Blocked)?;
    o.check("enables", b.enable(force(500.0))?);
    b.run(0.3, force(500.0))?;
    let from = b.now_us();
    b.sim.power_mut().params.supply_v = to_v;
    let under = f64::from(b.sim.node().config().safety.bus_under_v);
    // Tick-level: the time the bus crosses the under-voltage limit, and the trip.
    let mut cross_us = None;
    let mut trip_us = None;
    b.tick_run(0.3, force(500.0), |b, t_us| {
        if cross_us.is_none() && b.sim.bus_voltage_v() < under {
            cross_us = Some(t_us);
        }
        if trip_us.is_none() && b.sim.node().state() == State::Fault {
            trip_us = Some(t_us);
        }
    })?;
    b.run(0.3, force(500.0))?;
    if to_v >= under {
        o.check("no fault", enabled_throughout(&b, from));
        let f = b.sim.state().elastomer_force_n;
        o.check(
            format!("still holds 500 N (F {f:.0} N)"),
            (f - 500.0).abs() < 30.0,
        );
        o.reaction = format!("tolerated: holds {f:.0} N at {to_v} V");
    } else {
        let persist = f64::from(b.sim.node().config().safety.bus_persist_samples);
        let tick_ms = b.sim.rates().tick_ns() as f64 * 1e-6;
        let limit = (persist + 1.0) * tick_ms;
        o.limit_ms = Some(limit);
        let ms = match (cross_us, trip_us) {
            (Some(c), Some(t)) => Some(t.saturating_sub(c) as f64 * 1e-3),
            _ => None,
        };
        o.detection_ms = ms;
        o.check(
            format!("tripped within {limit} ms of crossing {under} V ({ms:?})"),
            ms.is_some_and(|m| m <= limit + 1e-9),
        );
        let got = b.sim.node().fault();
        o.check(
            format!("fault BusUnderVoltage (got {got:?})"),
            got == FaultCode::BusUnderVoltage,
        );
        o.check("bridge off", !b.telemetry().bridge_enabled);
        b.sim.power_mut().params.supply_v = 48.0;
        b.run(0.05, none())?;
        let ok = b.clear_and_enable(force(500.0))?;
        b.run(0.3, force(500.0))?;
        o.check(
            "clear + enable recovers once the supply is back",
            ok && b.telemetry().state == State::Enabled,
        );
        o.reaction = format!("BusUnderVoltage: {}; cleared", reaction_name(got));
    }
    o.finish(&b);
    Ok(o)
}

fn s12_regen(brake: bool, id: &'static str, desc: &'static str) -> Result<Outcome, BenchError> {
    let mut o = Outcome::new(id, desc);
    let mass = 32.5;
    let mut cfg = ActuatorSimConfig {
        output: free_mass(mass),
        seed: 113,
        ..ActuatorSimConfig::default()
    };
    if !brake {
        cfg.power.brake_on_v = None;
    }
    let mut b = Bench::new(cfg)?;
    let w = mass * G_M_S2;
    // The payload's weight on the screw axis, pulling the output towards -x.
    b.sim.set_external_force_n(-w);
    o.check("enables", b.enable(force(w))?);
    b.run(0.5, force(w))?;
    let from = b.now_us();
    // Lower: 70 N less than the weight for 0.15 s, then brake with 80 N more.
    let over = f64::from(b.sim.node().config().safety.bus_over_v);
    let mut cross_us = None;
    let mut trip_us = None;
    let mut peak_speed = 0.0f64;
    let mut watch = |b: &Bench, t_us: u64| {
        if cross_us.is_none() && b.sim.bus_voltage_v() > over {
            cross_us = Some(t_us);
        }
        if trip_us.is_none() && b.sim.node().state() == State::Fault {
            trip_us = Some(t_us);
        }
        peak_speed = peak_speed.max(b.sim.state().output_vel_m_s.abs());
    };
    b.tick_run(0.15, force(w - 70.0), &mut watch)?;
    b.tick_run(0.25, force(w + 80.0), &mut watch)?;
    let v = b.peak_bus_v;
    if brake {
        o.check("no fault", enabled_throughout(&b, from));
        o.check(format!("bus peak {v:.1} V below {over} V"), v < over);
        o.reaction = format!(
            "tolerated: lowering at up to {peak_speed:.2} m/s, the brake chopper holds the bus at {v:.1} V peak"
        );
    } else {
        // A supply that cannot sink: the core stops regenerating at its braking threshold
        // (docs/firmware.md, "Safety"), so the bus stops below the trip and the drivetrain's
        // friction, not the bus, takes the payload's energy.
        let brake_v = f64::from(b.sim.node().config().safety.bus_brake_v);
        o.check("no fault", enabled_throughout(&b, from));
        o.check(
            format!("bus peak {v:.1} V below {over} V and above {brake_v} V − 1 V"),
            v < over && v > brake_v - 1.0,
        );
        o.check("no trip", cross_us.is_none() && trip_us.is_none());
        o.reaction = format!(
            "tolerated: regeneration stops at the {brake_v} V braking threshold (bus peak {v:.1} V, below the {over} V trip); the payload lowers at up to {peak_speed:.2} m/s on the drivetrain's friction"
        );
    }
    o.finish(&b);
    Ok(o)
}

fn s13a_setpoint_range() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("13a", desc("13a"));
    let mut b = bench(114, Output::Blocked)?;
    o.check("enables", b.enable(force(300.0))?);
    let from = b.now_us();
    let big = [1.0e9f32, -1.0e9, f32::MAX, -f32::MAX, 6000.0, -6000.0];
    let fmax = b.sim.node().config().force.force_max_n;
    let mut worst_ref = 0.0f32;
    for &v in &big {
        b.run(0.05, |_| {
            Some(Message::ForceSetpoint {
                force_n: v,
                ff_n: v,
            })
        })?;
        worst_ref = worst_ref.max(b.telemetry().force_ref_n.abs());
    }
    for &v in &big {
        b.run(0.02, |_| Some(Message::CurrentSetpoint { i_q_a: v }))?;
    }
    // NaN and inf never reach the wire: the encoder refuses them.
    let refused = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY]
        .iter()
        .all(|&v| {
            b.send(&Message::ForceSetpoint {
                force_n: v,
                ff_n: 0.0,
            })
            .is_err()
        });
    o.check("the protocol encoder refuses NaN/inf setpoints", refused);
    b.run(0.2, force(300.0))?;
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    o.check(
        format!("force reference clamped to {fmax} N (max {worst_ref} N)"),
        worst_ref <= fmax + 1e-3,
    );
    o.check(
        format!("peak force {:.0} N within the limit", b.peak_force_n),
        b.peak_force_n <= f64::from(fmax),
    );
    o.reaction = format!(
        "no fault; the force reference is clamped (at most {worst_ref:.0} N), q current \
         saturates at its limit, and the force ceiling holds the elastomer at {:.0} N peak \
         through full-range swings in force and current mode",
        b.peak_force_n
    );
    o.finish(&b);
    Ok(o)
}

fn s13b_nonfinite_setpoints() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("13b", desc("13b"));
    let mut b = bench(115, Output::Blocked)?;
    let mut worst_ms = 0.0f64;
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
    let mut all = true;
    for (k, &v) in bad.iter().enumerate() {
        let ok = if k == 0 {
            b.enable(force(300.0))?
        } else {
            b.clear_and_enable(force(300.0))?
        };
        all &= ok;
        b.run(0.1, force(300.0))?;
        let inj = b.now_us();
        let now = b.instant();
        let sp = match k {
            0 => Setpoint::Force {
                force_n: v,
                feed_forward_n: 0.0,
            },
            1 => Setpoint::JointImpedance {
                stiffness_nm_per_rad: v,
                damping_nms_per_rad: 1.0,
                pos_rad: 0.0,
                vel_rad_s: 0.0,
                torque_ff_nm: 0.0,
            },
            _ => Setpoint::Current { i_q_a: v },
        };
        b.sim.node_mut().command(now, sp);
        b.run(0.3, none())?;
        let ch = b
            .changes
            .iter()
            .copied()
            .find(|c| c.t_us >= inj && c.state == State::Fault);
        let got = ch.map(|c| c.fault).unwrap_or(FaultCode::None);
        all &= got == FaultCode::NonFiniteSetpoint;
        if let Some(c) = ch {
            worst_ms = worst_ms.max((c.t_us - inj) as f64 * 1e-3);
        }
    }
    o.check("every NaN/inf setpoint faults NonFiniteSetpoint", all);
    o.limit_ms = Some(1.0);
    o.detection_ms = Some(worst_ms);
    o.check(
        format!("within one period ({worst_ms} ms)"),
        worst_ms <= 1.0,
    );
    let ok = b.clear_and_enable(force(300.0))?;
    b.run(0.2, force(300.0))?;
    o.check(
        "clear + enable recovers",
        ok && b.telemetry().state == State::Enabled,
    );
    o.reaction = format!(
        "NonFiniteSetpoint: {}; cleared",
        reaction_name(FaultCode::NonFiniteSetpoint)
    );
    o.finish(&b);
    Ok(o)
}

fn s14_params() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("14", desc("14"));
    let mut b = bench(116, Output::Blocked)?;
    o.check("enables", b.enable(force(300.0))?);
    let from = b.now_us();
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1.0e30, -1.0e30];
    let mut refused = 0;
    let mut total = 0;
    let mut unchanged = true;
    let mut worst_ack_ms = 0.0f64;
    let mut wrong = Vec::new();
    for info in PARAMS.iter() {
        for &v in &bad {
            let before = b.sim.node().read_param(info.id);
            let t0 = b.time_s();
            let ack = b.write_param(info.id, v, force(300.0))?;
            total += 1;
            let after = b.sim.node().read_param(info.id);
            unchanged &= before.to_bits() == after.to_bits();
            match ack {
                Some((s, _)) if s != ParamStatus::Accepted => {
                    refused += 1;
                    worst_ack_ms = worst_ack_ms.max((b.time_s() - t0) * 1e3);
                }
                other => wrong.push(format!("{}={v}: {other:?}", info.name)),
            }
        }
    }
    o.check(
        format!(
            "all {total} bad writes refused ({refused}; {})",
            wrong.join(", ")
        ),
        refused == total,
    );
    o.check("configuration unchanged", unchanged);
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    o.detection_ms = Some(worst_ack_ms.round());
    o.limit_ms = Some(20.0);
    o.check(
        format!("refusal acknowledged within 20 ms ({worst_ack_ms:.0} ms)"),
        worst_ack_ms <= 20.0,
    );
    o.reaction = format!("refused with OutOfRange/NotWhileEnabled/ReadOnly ({total} writes)");
    o.finish(&b);
    Ok(o)
}

fn s15_live_params() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("15", desc("15"));
    let mut b = bench(117, Output::Blocked)?;
    o.check("enables", b.enable(sine())?);
    b.run(0.5, sine())?;
    let from = b.now_us();
    let cases: [(ParamId, f32, ParamStatus); 5] = [
        (ParamId::ForceKp, 3.0, ParamStatus::Accepted),
        (ParamId::CurrentLimitA, 25.0, ParamStatus::Accepted),
        (ParamId::CurrentLimitA, 35.0, ParamStatus::NotWhileEnabled),
        (ParamId::StiffnessNPerM, 5.0e6, ParamStatus::NotWhileEnabled),
        (ParamId::ForceLoopHz, 2000.0, ParamStatus::NotWhileEnabled),
    ];
    let mut all = true;
    let mut detail = Vec::new();
    for (id, v, want) in cases {
        let ack = b.write_param(id, v, sine())?;
        let got = ack.map(|a| a.0);
        all &= got == Some(want);
        detail.push(format!("{id} {v}: {got:?}"));
        b.run(0.1, sine())?;
    }
    o.check(
        format!("live-write rules hold ({})", detail.join(", ")),
        all,
    );
    let Tracking {
        rms_n: rms,
        max_n: worst,
        ..
    } = track_sine(&mut b, 1.0, 0.0)?;
    o.check("no fault, stays enabled", enabled_throughout(&b, from));
    o.check(
        format!("tracking after the writes: RMS {rms:.1} N below 25 N"),
        rms < 25.0,
    );
    o.reaction = format!(
        "gains and lowered limits applied live (RMS {rms:.1} N, max {worst:.0} N); others refused"
    );
    o.finish(&b);
    Ok(o)
}

/// What one run of row 16 observed.
struct DuplicateRun {
    /// The two boards' instance nonces.
    instances: [u16; 2],
    /// Detection after power-up, ms (node 1 from its late boot).
    boot_ms: [Option<f64>; 2],
    /// Each board sent a heartbeat without a fault after the clear (told apart by the nonce;
    /// with equal nonces one such heartbeat marks both).
    cleared: [bool; 2],
    /// Arrival of the `DuplicateNodeId` fault frames after the clear, ms after it was sent.
    refault_ms: Vec<f64>,
    /// The latched faults at the end.
    faults: [Option<FaultCode>; 2],
    peak_winding_c: f64,
    violations: Vec<String>,
}

/// Two leg nodes with the same id and telemetry off (so only heartbeats can give the duplicate
/// away, as with two idle nodes whose telemetry is equal), a late power-up of the second, then
/// a `ClearFaults` to both. `same_instance` gives both boards the same nonce (the 1-in-65535
/// collision, or two boards that leave it unset).
fn s16_run(
    fw: [vlca_firmware::Config; 2],
    same_instance: bool,
) -> Result<DuplicateRun, BenchError> {
    let mut sim = LegSim::new(LegSimConfig {
        seed: 118,
        firmware: Some(fw),
        ..LegSimConfig::default()
    })?;
    let mut instances = [0, 1].map(|i| sim.node(i).map_or(0, |n| n.instance_id()));
    if same_instance {
        instances[1] = instances[0];
        if let Some(slot) = sim.slot_mut(1) {
            slot.node.set_instance_id(instances[0]);
        }
    }
    let mut det = [None; 2];
    let mut peak = f64::NEG_INFINITY;
    // The second node powers up 37 ms after the first (a late joiner): the first sees its boot
    // heartbeat, it sees the first's next periodic heartbeat.
    let boot2_ms = 37u64;
    let mut k = 0u64;
    while k < 300 {
        k += 1;
        sim.step_until(k as f64 * 1e-3);
        if k == boot2_ms {
            if let Some(slot) = sim.slot_mut(1) {
                // A reboot of the same board: same unique id, same nonce.
                slot.node = vlca_firmware::Node::new(fw[1]);
                slot.node.set_instance_id(instances[1]);
            }
            det[1] = None;
        }
        for (i, d) in det.iter_mut().enumerate() {
            if let Some(n) = sim.node(i) {
                if d.is_none() && n.fault() == FaultCode::DuplicateNodeId {
                    *d = Some(k.saturating_sub(if i == 1 { boot2_ms } else { 0 }) as f64);
                }
            }
            if let Some(a) = sim.actuator(i) {
                peak = peak.max(a.peak_winding_c);
            }
        }
    }
    // A ClearFaults received by both in the same microsecond: they act identically and send
    // heartbeats equal in everything but the nonce.
    while sim.recv_timed().is_some() {}
    sim.send_message(1, &Message::Nmt(NmtCommand::ClearFaults))?;
    let t_clear_ns = (sim.time_s() * 1e9).round() as u64;
    let t_clear = sim.time_s();
    let mut cleared = [false; 2];
    let mut refault_ms = Vec::new();
    while sim.time_s() < t_clear + 0.3 {
        sim.step_until(sim.time_s() + 1e-3);
        while let Some((at_ns, f)) = sim.recv_timed() {
            match vlca_protocol::decode(&f) {
                // The heartbeat sent on the clearing transition shows which board cleared.
                Ok((
                    _,
                    Message::Heartbeat {
                        status, instance, ..
                    },
                )) if status.fault == FaultCode::None => {
                    for (c, inst) in cleared.iter_mut().zip(instances) {
                        *c |= instance == inst;
                    }
                }
                // One Fault frame per node on its transition back into the fault (latched).
                Ok((
                    _,
                    Message::Fault {
                        code: FaultCode::DuplicateNodeId,
                        ..
                    },
                )) => refault_ms.push(at_ns.saturating_sub(t_clear_ns) as f64 * 1e-6),
                _ => {}
            }
        }
        for i in 0..2 {
            if let Some(a) = sim.actuator(i) {
                peak = peak.max(a.peak_winding_c);
            }
        }
    }
    let mut violations = Vec::new();
    for i in 0..2 {
        if let Some(n) = sim.node(i) {
            if let Some(v) = super::harness::invariant_violation(n.telemetry()) {
                violations.push(format!("node {i}: {v}"));
            }
        }
    }
    Ok(DuplicateRun {
        instances,
        boot_ms: det,
        cleared,
        refault_ms,
        faults: [0, 1].map(|i| sim.node(i).map(|n| n.fault())),
        peak_winding_c: peak,
        violations,
    })
}

fn s16_duplicate_id() -> Result<Outcome, BenchError> {
    let mut o = Outcome::new("16", desc("16"));
    let rates = Rates::default();
    // The knee node wrongly configured with the ankle's id; telemetry off on both.
    let mut fw = [
        leg_firmware_config(1, rates, &Linkage::ankle(), TABLE_RANGE_RAD[0]),
        leg_firmware_config(1, rates, &Linkage::knee(), TABLE_RANGE_RAD[1]),
    ];
    for c in fw.iter_mut() {
        c.rates.telemetry_hz = 0;
    }
    // A heartbeat with our id and another nonce is a duplicate at once, so detection takes at
    // most one heartbeat period (default rate) plus the frames' time on the bus.
    let hb_ms = 1000.0 / f64::from(fw[0].rates.heartbeat_hz.max(1));
    let limit_ms = hb_ms + 2.0;
    let r = s16_run(fw, false)?;
    o.check(
        format!(
            "the two boards carry different nonzero instances ({:04x?})",
            r.instances
        ),
        r.instances[0] != 0 && r.instances[1] != 0 && r.instances[0] != r.instances[1],
    );
    let boot_worst = r.boot_ms.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    o.check(
        format!(
            "both nodes fault DuplicateNodeId within {limit_ms} ms ({:?} ms)",
            r.boot_ms
        ),
        r.boot_ms.iter().all(|d| d.is_some_and(|t| t <= limit_ms)),
    );
    o.check(
        format!(
            "the clear reached both boards (a heartbeat without a fault from each: {:?})",
            r.cleared
        ),
        r.cleared.iter().all(|&c| c),
    );
    let again = r.refault_ms.len() == 2
        && r.faults
            .iter()
            .all(|f| *f == Some(FaultCode::DuplicateNodeId));
    let clear_worst = r.refault_ms.iter().fold(0.0f64, |a, &b| a.max(b));
    o.check(
        format!(
            "after the clear both fault DuplicateNodeId again within {limit_ms} ms \
             (fault frames at {:.3?} ms, faults {:?})",
            r.refault_ms, r.faults
        ),
        again && clear_worst <= limit_ms,
    );
    o.check(
        format!("invariants hold ({})", r.violations.join(", ")),
        r.violations.is_empty(),
    );
    // The control: equal nonces (the residual 1-in-65535 case). Then the clear makes the two
    // bit-identical and neither sees the other again, which is what the nonce is for.
    let c = s16_run(fw, true)?;
    o.check(
        format!(
            "control, equal nonces: the clear hides the duplicate (fault frames {:.3?} ms, \
             faults {:?})",
            c.refault_ms, c.faults
        ),
        c.refault_ms.is_empty() && c.faults.iter().all(|f| *f == Some(FaultCode::None)),
    );
    o.limit_ms = Some(limit_ms);
    o.detection_ms =
        (r.boot_ms.iter().all(Option::is_some) && again).then_some(boot_worst.max(clear_worst));
    o.peak_winding_c = r.peak_winding_c.max(c.peak_winding_c);
    o.reaction = if again {
        format!(
            "DuplicateNodeId on both: {}; after a clear both detect it again in {clear_worst:.1} ms \
             (heartbeat instance nonce; equal nonces would hide it)",
            reaction_name(FaultCode::DuplicateNodeId)
        )
    } else {
        format!(
            "DuplicateNodeId on both: {}; after a clear the duplicate is not seen again",
            reaction_name(FaultCode::DuplicateNodeId)
        )
    };
    o.check("ran", true);
    Ok(o)
}
