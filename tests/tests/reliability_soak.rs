//! Soak (`docs/reliability.md`, "Soak"): the two-DOF leg with 10 kg doing the 2 Hz, 0.3 m up-down
//! motion under the host OSC, centred at the simulator's `UP_DOWN_CENTER_M`, both firmware nodes in
//! the loop, telemetry recorded to MCAP. It must finish with no fault, a bounded winding
//! temperature (below the 155 °C ceiling at every step, and no higher in the last window than in
//! the rest of the run) and no drift of the force estimate (the node's elastomer force against the
//! true one, compared at equal operating point between the first and last 10 s windows, within
//! 2 N: [`OperatingPointFit`]).
//!
//! Known limit (docs/reliability.md, docs/validation.md experiment 11): at 2 Hz with 10 kg the
//! joints are asked for more than their continuous force, so the firmware derates both and the
//! hip does not follow the motion (centimetres to decimetres of error). The soak then tests the
//! protection over time rather than the tracking; it prints the hip error and the lowest current
//! limit.
//!
//! CI runs 60 s simulated. The full hour is
//! `VLCA_SOAK_S=3600 cargo test --release -p vlca-tests --test reliability_soak -- --nocapture`.
//! The recording goes to `VLCA_SOAK_MCAP` (default: `soak.mcap` in Cargo's per-test temporary
//! directory); it holds every frame the host received during one millisecond in ten on
//! `/vlca/frames` (the host's raw-frame channel, so `vlca replay` reads it), and a 10 Hz summary
//! of the true plant on `/reliability/soak`.

use nalgebra::Vector2;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use vlca_leg::model::UP_DOWN_CENTER_M;
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_protocol::{decode, CanFrame, Message};
use vlca_sim::leg_sim::{LegSim, LegSimConfig};

/// Mean force offset over one window: Σ(F_node − F_true) / n per actuator.
#[derive(Default, Clone, Copy)]
struct Window {
    sum: [f64; 2],
    n: f64,
}

impl Window {
    fn mean(&self) -> [f64; 2] {
        [self.sum[0] / self.n.max(1.0), self.sum[1] / self.n.max(1.0)]
    }
}

/// The force offset at one operating point, separated from what the plant's own imperfections
/// explain: `e = F_node − (F_true − F_slip)`, the offset without the elastomer's hysteresis
/// force (history-dependent, which no static model of the firmware's can know), fitted in the
/// first window as `e ≈ a + b (F_true − F_slip)` (the calibration's zero and scale errors, which
/// are static: the seed's deflection-sensor zero and scale and the elastomer's stiffness,
/// docs/sim.md "Spread"). A drift of the firmware's estimate over the run is what is left in
/// the last window: the mean of `e − a − b F`. Without the drift the raw offset moves with the
/// operating point as the derating shifts the force range, while the estimate is unchanged.
#[derive(Default, Clone)]
struct OperatingPointFit {
    /// (F, e) samples of the first window.
    first: Vec<(f64, f64)>,
    /// Sum of the residual `e − a − b F` over the last window, and its count.
    last_sum: f64,
    last_n: f64,
    /// `(a, b)` once the first window is over.
    fit: Option<(f64, f64)>,
}

impl OperatingPointFit {
    fn fit_first(&mut self) {
        let n = self.first.len() as f64;
        let (sf, se) = self
            .first
            .iter()
            .fold((0.0, 0.0), |(a, b), (f, e)| (a + f, b + e));
        let (mf, me) = (sf / n.max(1.0), se / n.max(1.0));
        let (sff, sfe) = self.first.iter().fold((0.0, 0.0), |(a, b), (f, e)| {
            (a + (f - mf) * (f - mf), b + (f - mf) * (e - me))
        });
        let b = if sff > 0.0 { sfe / sff } else { 0.0 };
        self.fit = Some((me - b * mf, b));
    }

    fn residual_drift(&self) -> f64 {
        self.last_sum / self.last_n.max(1.0)
    }
}

struct Recording {
    w: mcap::Writer<BufWriter<File>>,
    frames: u16,
    summary: u16,
    seq: u32,
    count: u64,
}

impl Recording {
    fn create(path: &std::path::Path) -> Self {
        let file = File::create(path).expect("create the MCAP file");
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library("vlca-tests reliability_soak")
            .create(BufWriter::new(file))
            .expect("MCAP writer");
        let frame_schema = br#"{"title":"CanFrame","type":"object","properties":{"id":{"type":"integer"},"fd":{"type":"boolean"},"data":{"type":"array","items":{"type":"integer"}},"message":{"type":["string","null"]}},"required":["id","fd","data"]}"#;
        let s1 = w
            .add_schema("CanFrame", "jsonschema", frame_schema)
            .expect("schema");
        let frames = w
            .add_channel(s1, "/vlca/frames", "json", &BTreeMap::new())
            .expect("channel");
        let soak_schema = br#"{"title":"SoakSample","type":"object","description":"true plant state of the soak, SI units"}"#;
        let s2 = w
            .add_schema("SoakSample", "jsonschema", soak_schema)
            .expect("schema");
        let summary = w
            .add_channel(s2, "/reliability/soak", "json", &BTreeMap::new())
            .expect("channel");
        Self {
            w,
            frames,
            summary,
            seq: 0,
            count: 0,
        }
    }

    fn put(&mut self, ch: u16, t_ns: u64, json: &str) {
        self.seq = self.seq.wrapping_add(1);
        self.count += 1;
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: self.seq,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                json.as_bytes(),
            )
            .expect("MCAP write");
    }

    fn frame(&mut self, t_ns: u64, f: &CanFrame) {
        let name = decode(f).ok().map(|(_, m)| format!("\"{:?}\"", m.kind()));
        let data: Vec<String> = f.data().iter().map(|b| b.to_string()).collect();
        let json = format!(
            "{{\"id\":{},\"fd\":{},\"data\":[{}],\"message\":{}}}",
            f.id().raw(),
            f.is_fd(),
            data.join(","),
            name.unwrap_or_else(|| "null".into())
        );
        let ch = self.frames;
        self.put(ch, t_ns, &json);
    }
}

#[test]
fn soak_leg_2hz_10kg() {
    let duration_s: f64 = std::env::var("VLCA_SOAK_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60.0);
    let path = std::env::var("VLCA_SOAK_MCAP")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("soak.mcap"));
    let mut rec = Recording::create(&path);

    let mut sim = LegSim::new(LegSimConfig {
        payload_kg: 10.0,
        seed: 2026,
        ..LegSimConfig::default()
    })
    .expect("leg");
    let center = Vector2::new(UP_DOWN_CENTER_M[0], UP_DOWN_CENTER_M[1]);
    sim.hold_and_enable(sim.state().hip_m, OscGains::tracking())
        .expect("enable");
    sim.step_until(1.0);
    let motion = sim.osc_for(Trajectory::up_down(center, 0.3, 2.0), OscGains::tracking());
    sim.set_host_osc(Some(motion));
    let t0 = sim.time_s();
    let end = t0 + duration_s;
    let soft_c: [f64; 2] =
        [0, 1].map(|i| f64::from(sim.node(i).expect("node").config().thermal.soft_limit_c));

    let window_s = 10.0f64.min(duration_s / 3.0);
    let (mut first, mut last) = (Window::default(), Window::default());
    let mut op = [OperatingPointFit::default(), OperatingPointFit::default()];
    let mut slip_max = [0.0f64; 2];
    let mut faults: Vec<String> = Vec::new();
    let mut peak = [f64::NEG_INFINITY; 2];
    let mut peak_last = [f64::NEG_INFINITY; 2];
    let mut peak_before = [f64::NEG_INFINITY; 2];
    let mut lowest_limit = [f32::INFINITY; 2];
    let mut k: u64 = 0;
    let mut hip_err2 = 0.0f64;
    let mut hip_n = 0.0f64;
    while sim.time_s() < end - 1e-9 {
        k += 1;
        sim.step_until(t0 + k as f64 * 1e-3);
        let t = sim.time_s();
        let t_ns = (t * 1e9).round() as u64;
        let keep = k % 10 == 0;
        while let Some(f) = sim.recv() {
            if let Ok((node, Message::Fault { code, .. })) = decode(&f) {
                if faults.len() < 8 {
                    faults.push(format!("t {t:.3} s node {}: {code:?}", node.raw()));
                }
            }
            if keep {
                rec.frame(t_ns, &f);
            }
        }
        let mut off = [0.0; 2];
        let mut wind = [0.0; 2];
        let since = t - t0;
        for i in 0..2 {
            let a = sim.actuator(i).expect("actuator");
            let n = sim.node(i).expect("node").telemetry();
            off[i] = f64::from(n.force_n) - a.elastomer_force_n;
            let f_static = a.elastomer_force_n - a.elastomer_slip_force_n;
            let e = f64::from(n.force_n) - f_static;
            slip_max[i] = slip_max[i].max(a.elastomer_slip_force_n.abs());
            if since <= window_s {
                op[i].first.push((f_static, e));
            } else if since > duration_s - window_s {
                if op[i].fit.is_none() {
                    op[i].fit_first();
                }
                if let Some((fa, fb)) = op[i].fit {
                    op[i].last_sum += e - fa - fb * f_static;
                    op[i].last_n += 1.0;
                }
            }
            wind[i] = a.winding_c;
            peak[i] = peak[i].max(a.peak_winding_c);
            lowest_limit[i] = lowest_limit[i].min(n.current_limit_a);
            if t - t0 > duration_s - window_s {
                peak_last[i] = peak_last[i].max(a.winding_c);
            } else {
                peak_before[i] = peak_before[i].max(a.winding_c);
            }
            if n.fault != vlca_protocol::FaultCode::None && faults.len() < 8 {
                faults.push(format!("t {t:.3} s node {i} latched {:?}", n.fault));
            }
        }
        for (w, inside) in [
            (&mut first, since <= window_s),
            (&mut last, since > duration_s - window_s),
        ] {
            if inside {
                w.sum[0] += off[0];
                w.sum[1] += off[1];
                w.n += 1.0;
            }
        }
        let s = sim.state();
        if let Some(r) = s.hip_ref_m {
            if since > 1.0 {
                hip_err2 += (r - s.hip_m).norm_squared();
                hip_n += 1.0;
            }
        }
        if k % 100 == 0 {
            let json = format!(
                "{{\"t_s\":{t:.3},\"hip_m\":[{:.5},{:.5}],\"winding_c\":[{:.3},{:.3}],\"force_offset_n\":[{:.3},{:.3}],\"bus_v\":{:.3}}}",
                s.hip_m[0],
                s.hip_m[1],
                wind[0],
                wind[1],
                off[0],
                off[1],
                sim.bus_voltage_v()
            );
            let ch = rec.summary;
            rec.put(ch, t_ns, &json);
        }
    }
    let messages = rec.count;
    rec.w.finish().expect("MCAP finish");
    let (a, b) = (first.mean(), last.mean());
    let drift = [b[0] - a[0], b[1] - a[1]];
    let fits = [op[0].fit.unwrap_or_default(), op[1].fit.unwrap_or_default()];
    let estimate_drift = [op[0].residual_drift(), op[1].residual_drift()];
    let hip_rms_cm = (hip_err2 / hip_n.max(1.0)).sqrt() * 100.0;
    println!(
        "soak {duration_s} s: faults {faults:?}; peak winding {:.1} / {:.1} C (soft limit {} / {} C); \
         last window {:.1} / {:.1} C; lowest current limit {:.1} / {:.1} A; \
         force offset first {:.2} / {:.2} N, last {:.2} / {:.2} N, change {:.2} / {:.2} N; \
         largest hysteresis force {:.1} / {:.1} N; first window's calibration fit: zero {:.2} / {:.2} N, \
         scale {:.5} / {:.5}; drift of the estimate at equal operating point {:.2} / {:.2} N; \
         hip RMS error {hip_rms_cm:.2} cm; {messages} MCAP messages in {}",
        peak[0], peak[1], soft_c[0], soft_c[1], peak_last[0], peak_last[1],
        lowest_limit[0], lowest_limit[1], a[0], a[1], b[0], b[1], drift[0], drift[1],
        slip_max[0], slip_max[1], fits[0].0, fits[1].0, fits[0].1, fits[1].1,
        estimate_drift[0], estimate_drift[1],
        path.display()
    );
    assert!(faults.is_empty(), "faults during the soak: {faults:?}");
    for i in 0..2 {
        assert!(
            peak[i] < 155.0,
            "actuator {i}: winding peaked at {:.1} C, above the 155 C ceiling",
            peak[i]
        );
        assert!(
            peak_last[i] <= peak_before[i] + 1.0,
            "actuator {i}: still heating in the last window ({:.1} C after {:.1} C)",
            peak_last[i],
            peak_before[i]
        );
        assert!(
            estimate_drift[i].abs() < 2.0,
            "actuator {i}: the force estimate drifted {:.2} N at equal operating point \
             (raw offset change {:.2} N)",
            estimate_drift[i],
            drift[i]
        );
        assert!(
            op[i].last_n > 0.0,
            "actuator {i}: no sample in the last window"
        );
    }
    assert!(messages > 0, "nothing recorded");
    // The recording reads back: every message is a complete MCAP record.
    let bytes = std::fs::read(&path).expect("read back");
    let n = mcap::MessageStream::new(&bytes).expect("MCAP").count();
    assert_eq!(n as u64, messages, "MCAP message count");
}
