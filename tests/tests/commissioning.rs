//! After commissioning, a raw board's force loop meets the paper's bandwidth (docs/firmware.md
//! "Commissioning"): the board powers up at its own electrical angle with its own encoder
//! direction, R and L (docs/sim.md "Bring-up"); the firmware measures them with the output
//! free; the output is then bolted to the stand (blocked) and the PD_m closed loop is
//! measured by chirp, as experiment 2 measures the factory-commissioned board. The offset is
//! never handed to the firmware.
//!
//! `cargo test -p vlca-tests --test commissioning -- --nocapture` prints the bandwidths.

use vlca_protocol::{ForceController, Message, NmtCommand, NodeState};
use vlca_sim::{ActuatorSimConfig, BringUp, Output};
use vlca_tests::experiments::closed_loop::{self, measure_on};
use vlca_tests::experiments::exp02_closed_loop_fr::{measured_bandwidth_hz, PAPER_BANDWIDTH_HZ};
use vlca_tests::rig::Rig;

#[test]
fn a_commissioned_raw_board_meets_the_force_bandwidth() {
    let mut bws = Vec::new();
    // One board whose encoder counts with the field and one whose counts against it.
    let reversed = |seed: u64| {
        ActuatorSimConfig {
            seed,
            bring_up: BringUp::Raw,
            ..ActuatorSimConfig::default()
        }
        .board()
        .encoder_reversed
    };
    let seeds = [false, true].map(|want| (2_u64..).find(|s| reversed(*s) == want).unwrap());
    for seed in seeds {
        let cfg = ActuatorSimConfig {
            // Free while commissioning; no joint angle, so that blocking it later moves no
            // encoder.
            output: Output::FreeMass {
                mass_kg: 5.0,
                damping_ns_per_m: 200.0,
                arm_m: 0.0,
            },
            seed,
            bring_up: BringUp::Raw,
            ..ActuatorSimConfig::default()
        };
        let board = cfg.board();
        let mut rig = Rig::new(cfg).unwrap();
        rig.idle(0.02).unwrap();
        // Uncommissioned: the enable is refused.
        assert!(rig.enable().is_err());
        assert_eq!(rig.faults, [vlca_protocol::FaultCode::NotCommissioned]);
        rig.faults.clear();
        rig.send(&Message::Nmt(NmtCommand::ClearFaults)).unwrap();
        rig.idle(0.02).unwrap();
        rig.send(&Message::Nmt(NmtCommand::Commission)).unwrap();
        rig.wait_for("commissioning", 0.1, |s| {
            s.state == NodeState::Commissioning
        })
        .unwrap();
        rig.wait_for("commissioned", 7.0, |s| s.state == NodeState::Ready)
            .unwrap();
        rig.check_no_fault().unwrap();
        let r = *rig.sim.node().commission_result().unwrap();
        assert_eq!(r.encoder_reversed, board.encoder_reversed);
        // Bolted to the stand.
        rig.sim.plant_mut().set_output_attachment(Output::Blocked);
        let pts = measure_on(&mut rig, ForceController::PdM).unwrap();
        let bw = measured_bandwidth_hz(&pts).unwrap();
        println!(
            "seed {seed}: PD_m bandwidth {bw:.1} Hz (R x{:.3}, L x{:.3}, reversed {})",
            board.resistance_factor, board.inductance_factor, board.encoder_reversed
        );
        bws.push(bw);
    }
    let factory = measured_bandwidth_hz(
        closed_loop::measured(ForceController::PdM)
            .as_ref()
            .unwrap(),
    )
    .unwrap();
    println!("factory-commissioned board (experiment 2): {factory:.1} Hz");
    for bw in bws {
        // Experiment 2's gate (the paper's 70 Hz ± 10 %), and the factory board's within 3 %.
        assert!(
            (bw / PAPER_BANDWIDTH_HZ - 1.0).abs() < 0.1,
            "{bw} Hz against {PAPER_BANDWIDTH_HZ}"
        );
        assert!(
            (bw / factory - 1.0).abs() < 0.03,
            "{bw} Hz against {factory}"
        );
    }
}
