//! Several actuators on one bus, commanded at 1 kHz through the protocol.

use vlca_protocol::{decode, encode, Message, NmtCommand, NodeId};
use vlca_sim::{ActuatorSimConfig, MultiActuatorSim};

#[test]
fn four_actuators_hold_their_forces_and_share_the_bus() {
    let ids = [1u8, 2, 3, 4];
    let mut sim = MultiActuatorSim::new(ActuatorSimConfig::default(), &ids).unwrap();
    for &id in &ids {
        let n = NodeId::actuator(id).unwrap();
        sim.send(encode(n, &Message::Nmt(NmtCommand::Enable), false).unwrap())
            .unwrap();
    }
    sim.bus_mut().take_load();
    let mut telemetry_from = [0u32; 5];
    for k in 1..=300u64 {
        sim.step_until(k as f64 * 1e-3);
        for &id in &ids {
            let n = NodeId::actuator(id).unwrap();
            let m = Message::ForceSetpoint {
                force_n: 100.0 * f32::from(id),
                ff_n: 0.0,
            };
            sim.send(encode(n, &m, false).unwrap()).unwrap();
        }
        while let Some(f) = sim.recv() {
            if let Ok((n, Message::Telemetry(_))) = decode(&f) {
                telemetry_from[usize::from(n.raw())] += 1;
            }
        }
    }
    let load = sim.bus_mut().take_load();
    println!("bus load {load:.3}, telemetry frames {telemetry_from:?}");
    for (i, &id) in ids.iter().enumerate() {
        let f = sim.state(i).unwrap().elastomer_force_n;
        assert!((f - 100.0 * f64::from(id)).abs() < 20.0, "node {id}: {f} N");
        assert!(
            telemetry_from[usize::from(id)] > 250,
            "node {id} reports at 1 kHz"
        );
    }
    // Per-node setpoints plus telemetry for four nodes: 8 classic frames per millisecond, plus
    // each node's heartbeat. The band comes from the frames' real lengths: at least their
    // unstuffed bits (`8n + 47`, interframe space included), at most their worst-case stuffed
    // bits (`busload::classic_frame_bits`). A lost or doubled frame stream falls outside it.
    let (lo, hi) = expected_load_band(&ids);
    println!("expected band {lo:.3} ..= {hi:.3}");
    assert!(
        load >= lo && load <= hi,
        "bus load {load} outside {lo}..={hi}"
    );
    assert_eq!(sim.bus_stats().queue_overflows, 0);
    // docs/sim.md quotes this figure: it must be the one the code produces (seeded, so exact).
    let quoted = format!("four nodes load the 1 Mbit/s bus to {load:.3}");
    let doc = include_str!("../../docs/sim.md").replace('\n', " ");
    assert!(
        doc.contains(&quoted),
        "docs/sim.md is stale: it must say \"{quoted}\""
    );
}

/// The bus-load band of the test's traffic over one millisecond: each node's `ForceSetpoint`
/// and telemetry frame, and its heartbeat averaged over the 1 ms cycle, at 1 Mbit/s.
fn expected_load_band(ids: &[u8]) -> (f64, f64) {
    use vlca_protocol::busload::classic_frame_bits;
    let cfg = vlca_firmware::Config::default();
    let n = NodeId::actuator(ids[0]).unwrap();
    let len = |m: &Message| encode(n, m, false).unwrap().data().len() as u32;
    let setpoint = len(&Message::ForceSetpoint {
        force_n: 1.0,
        ff_n: 0.0,
    });
    let telemetry = 8; // the classic multiplexed telemetry frame
    let heartbeat = vlca_protocol::busload::cycle_load(
        &vlca_protocol::busload::CLASSIC_1M,
        1,
        vlca_protocol::busload::TelemetryChoice::Fast,
        1000,
        cfg.rates.heartbeat_hz,
    )
    .unwrap()
    .heartbeat_len as u32;
    let hb_per_ms = f64::from(cfg.rates.heartbeat_hz) / 1000.0;
    let bits = |f: fn(u32) -> u32| {
        ids.len() as f64
            * (f64::from(f(setpoint))
                + f64::from(f(telemetry))
                + hb_per_ms * f64::from(f(heartbeat)))
    };
    // 1 Mbit/s: one bit is 1 us, the window is 1000 us.
    (
        bits(|n| 8 * n + 47) / 1000.0,
        bits(classic_frame_bits) / 1000.0,
    )
}
