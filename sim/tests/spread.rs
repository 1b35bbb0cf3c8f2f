//! The default spread makes the plant differ from the nominal model the firmware assumes, and
//! the firmware's own measurements must then earn their keep (docs/sim.md, "Spread").

use vlca_protocol::{encode, Message, NmtCommand, NodeId, ParamId};
use vlca_sim::spread::Spread;
use vlca_sim::{ActuatorSim, ActuatorSimConfig};

/// Enables the node with no force commanded and returns the phase A and B offsets its
/// zero-current calibration measured, with the offsets the plant's current sense was given.
fn calibrated_offsets(spread: Spread, seed: u64) -> ([f32; 2], [f64; 3]) {
    let cfg = ActuatorSimConfig {
        seed,
        spread,
        ..ActuatorSimConfig::default()
    };
    let drawn = cfg.drawn().1.phase_current_offset_a;
    let mut sim = ActuatorSim::new(cfg).expect("sim");
    sim.step_until(0.05);
    let node = NodeId::actuator(1).expect("node id");
    let enable = encode(node, &Message::Nmt(NmtCommand::Enable), false).expect("encode");
    sim.send(enable).expect("send");
    sim.step_until(0.3);
    let n = sim.node();
    (
        [
            n.read_param(ParamId::CurrentOffsetA),
            n.read_param(ParamId::CurrentOffsetB),
        ],
        drawn,
    )
}

#[test]
fn the_current_offset_calibration_removes_the_spreads_offsets() {
    let mut largest = 0.0f64;
    for seed in 1..=4 {
        let (measured, drawn) = calibrated_offsets(Spread::TYPICAL, seed);
        for k in 0..2 {
            largest = largest.max(drawn[k].abs());
            assert!(
                (f64::from(measured[k]) - drawn[k]).abs() < 0.01,
                "seed {seed} phase {k}: calibrated {} A against the plant's {} A",
                measured[k],
                drawn[k]
            );
        }
    }
    // The draws were large enough for a missing calibration to fail the check above.
    assert!(largest > 0.02, "largest drawn offset {largest} A");
    let (ideal, zero) = calibrated_offsets(Spread::IDEAL, 1);
    assert_eq!(zero, [0.0; 3]);
    assert!(ideal.iter().all(|o| o.abs() < 0.01), "{ideal:?}");
}

#[test]
fn the_thermal_observer_is_not_the_plant() {
    // The spread moves the plant's winding node away from the observer's nominal one.
    let cfg = ActuatorSimConfig {
        seed: 5,
        ..ActuatorSimConfig::default()
    };
    let nominal = cfg.thermal;
    let drawn = cfg.drawn().0;
    assert_ne!(drawn, nominal);
    let ideal = ActuatorSimConfig {
        spread: Spread::IDEAL,
        ..cfg
    };
    assert_eq!(ideal.drawn().0, nominal);
}
