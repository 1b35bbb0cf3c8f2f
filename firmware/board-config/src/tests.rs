//! Every board's configuration against the rules, and each rule against a configuration that
//! breaks it (so that no rule can pass vacuously).

use super::*;

const ESC1: BoardConfig = BoardConfig::B_G431B_ESC1;

#[test]
fn every_board_validates() {
    for board in BOARDS {
        assert_eq!(board.validate(), Ok(()), "{}", board.name);
    }
}

#[test]
fn clocks_are_170_mhz_from_a_crystal() {
    for board in BOARDS {
        assert_eq!(board.clock.sysclk_hz(), 170_000_000, "{}", board.name);
        assert_eq!(board.clock.pllq_hz(), 170_000_000, "{}", board.name);
        assert!(
            matches!(board.clock.source, ClockSource::Hse { .. }),
            "{}",
            board.name
        );
    }
}

#[test]
fn dtg_encoding_matches_rm0440() {
    // Linear range, then the three scaled ranges, at their edges.
    assert_eq!(encode_dtg(0), Ok(0));
    assert_eq!(encode_dtg(127), Ok(127));
    assert_eq!(encode_dtg(128), Ok(0x80));
    assert_eq!(decode_dtg(0x80), 128);
    assert_eq!(encode_dtg(129), Ok(0x81));
    assert_eq!(decode_dtg(0x81), 130);
    assert_eq!(decode_dtg(0xBF), 254);
    assert_eq!(encode_dtg(255), Ok(0xC0));
    assert_eq!(decode_dtg(0xC0), 256);
    assert_eq!(decode_dtg(0xDF), 504);
    assert_eq!(encode_dtg(505), Ok(0xE0));
    assert_eq!(decode_dtg(0xE0), 512);
    assert_eq!(decode_dtg(0xFF), 1008);
    assert_eq!(encode_dtg(1009), Err(DeadTimeTooLong));
}

#[test]
fn dtg_never_shortens_and_is_tight() {
    for ticks in 0..=1008u32 {
        let dtg = encode_dtg(ticks).expect("in range");
        let got = decode_dtg(dtg);
        assert!(got >= ticks, "{ticks} -> {dtg:#x} -> {got}");
        // Within one step of the range it falls in.
        let step = if ticks <= 127 {
            1
        } else if ticks <= 254 {
            2
        } else if ticks <= 504 {
            8
        } else {
            16
        };
        assert!(got - ticks < step, "{ticks} -> {got}");
    }
}

#[test]
fn esc1_dead_time_register_value() {
    // 500 ns × 170 MHz = 85 clocks.
    assert_eq!(ESC1.bridge.dead_time_ticks(), 85);
    assert_eq!(ESC1.bridge.dtg(), Ok(85));
    let ns = ESC1.bridge.programmed_dead_time_ns().expect("fits");
    assert!((ns - 500.0).abs() < 1.0, "{ns}");
}

#[test]
fn zero_dead_time_is_refused() {
    let mut b = ESC1;
    b.bridge.dead_time_ns = 0;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::DeadTimeTooShort { .. })
    ));
    // Just below the switching figures' sum times the margin (217.5 ns) fails, at it passes.
    b.bridge.dead_time_ns = 210;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::DeadTimeTooShort { .. })
    ));
    b.bridge.dead_time_ns = 220;
    b.bridge.modulation_limit = 0.8;
    assert_eq!(b.validate(), Ok(()));
}

#[test]
fn dead_time_too_long_for_the_register_is_refused() {
    let mut b = ESC1;
    b.bridge.dead_time_ns = 7_000;
    assert_eq!(b.validate(), Err(ConfigError::DeadTimeTooLong));
}

#[test]
fn the_old_modulation_limit_leaves_no_window_for_the_current_samples() {
    // 0.95 sampling all three phases: (1 − 0.975) × 50 µs / 2 = 625 ns < 500 + 1300 ns.
    let mut b = ESC1;
    b.bridge.modulation_limit = 0.95;
    b.bridge.reconstruct_shortest_window = false;
    match b.validate() {
        Err(ConfigError::DutyWindow {
            window_ns,
            needed_ns,
        }) => {
            assert!((window_ns - 625.0).abs() < 1.0, "{window_ns}");
            assert!((needed_ns - 1800.0).abs() < 1.0, "{needed_ns}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn duty_window_grows_with_the_dead_time() {
    // A longer dead time needs a lower modulation limit.
    let mut b = ESC1;
    b.bridge.dead_time_ns = 1_000;
    assert!(matches!(b.validate(), Err(ConfigError::DutyWindow { .. })));
    b.bridge.modulation_limit = 0.9;
    assert_eq!(b.validate(), Ok(()));
    // Without the reconstruction the same dead time needs m ≤ 0.816.
    b.bridge.reconstruct_shortest_window = false;
    assert!(matches!(b.validate(), Err(ConfigError::DutyWindow { .. })));
    b.bridge.modulation_limit = 0.81;
    assert_eq!(b.validate(), Ok(()));
}

#[test]
fn bus_limits_are_inside_the_measurable_range() {
    for board in BOARDS {
        let fs = board.bus.full_scale_v(board.adc.vref_v);
        assert!(board.bus.over_v < fs * BUS_TRIP_HEADROOM, "{}", board.name);
        assert!(board.bus.under_v > 0.0, "{}", board.name);
    }
    let fs = ESC1.bus.full_scale_v(3.3);
    assert!((fs - 34.28).abs() < 0.05, "{fs}");
    assert!((ESC1.bus.v_per_v() - 10.39).abs() < 0.01);
}

#[test]
fn the_core_default_over_voltage_can_never_trip_on_the_esc1() {
    let mut b = ESC1;
    b.bus.over_v = 58.0;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::BusLimit { limit_v, .. }) if limit_v == 58.0
    ));
    // Right at full scale also fails: the reading saturates there.
    b.bus.over_v = 34.0;
    assert!(matches!(b.validate(), Err(ConfigError::BusLimit { .. })));
}

#[test]
fn an_over_voltage_trip_below_the_rated_supply_is_refused() {
    let mut b = ESC1;
    b.bus.over_v = 24.0;
    assert_eq!(b.validate(), Err(ConfigError::BusTripBelowRated));
    let mut b = ESC1;
    b.bus.under_v = 28.0;
    assert!(matches!(b.validate(), Err(ConfigError::BusLimit { .. })));
}

#[test]
fn the_braking_threshold_lies_between_the_rated_supply_and_the_trip() {
    for board in BOARDS {
        let b = board.bus;
        assert!(
            b.rated_max_v < b.brake_v && b.brake_v < b.over_v,
            "{}",
            board.name
        );
        assert_eq!(board.core_config().safety.bus_brake_v, b.brake_v);
        assert_eq!(board.core_config().validate(), Ok(()), "{}", board.name);
        // Never enabled on data-sheet guesses: commissioning comes first.
        assert!(!board.core_config().motor.commissioned, "{}", board.name);
        assert!(
            board.core_config().motor.encoder_incremental,
            "{}",
            board.name
        );
    }
    for brake_v in [25.0, 24.0, 27.0, 30.0] {
        let mut b = ESC1;
        b.bus.brake_v = brake_v;
        assert_eq!(b.validate(), Err(ConfigError::BusBrake), "{brake_v} V");
    }
    let mut b = ESC1;
    b.bus.brake_v = f32::NAN;
    assert!(matches!(b.validate(), Err(ConfigError::BusLimit { .. })));
    // Above what the divider reads: the range check names it first.
    let mut b = ESC1;
    b.bus.brake_v = 40.0;
    b.bus.over_v = 41.0;
    assert!(matches!(b.validate(), Err(ConfigError::BusLimit { .. })));
}

#[test]
fn can_timing_gives_1_mbit_with_an_80_percent_sample_point() {
    for board in BOARDS {
        let t = board.can.timing;
        assert_eq!(
            t.bitrate_at(board.clock.pllq_hz()),
            1_000_000,
            "{}",
            board.name
        );
        let sp = t.sample_point();
        assert!((0.78..=0.85).contains(&sp), "{} {sp}", board.name);
        assert!(
            t.tolerance_ppm() > 10.0 * board.clock.source.tolerance_ppm() as f32,
            "{}",
            board.name
        );
    }
    // 3 / (2 (13 × 17 − 3)) = 0.688 % against 3 / (20 × 17) = 0.88 %.
    let ppm = CAN_1M_170MHZ.tolerance_ppm();
    assert!((ppm - 6881.0).abs() < 2.0, "{ppm}");
}

#[test]
fn the_old_can_timing_on_hsi16_is_refused() {
    // 10 quanta, phase segment 2 and SJW of one quantum: 1 / (2 (130 − 1)) = 0.39 %, below the
    // internal oscillator's 1 %.
    let mut b = ESC1;
    b.clock = Clock {
        source: ClockSource::Hsi16,
        prediv: 4,
        mul: 85,
        divr: 2,
        divq: 2,
    };
    b.can.timing = CanBitTiming {
        bitrate: 1_000_000,
        prescaler: 17,
        tseg1: 8,
        tseg2: 1,
        sjw: 1,
    };
    assert!(matches!(
        b.validate(),
        Err(ConfigError::CanTolerance {
            source_ppm: 10_000,
            ..
        })
    ));
    let ppm = b.can.timing.tolerance_ppm();
    assert!((ppm - 3876.0).abs() < 2.0, "{ppm}");
    // The new timing on the same HSI16 passes neither: 0.69 % < 1 %.
    b.can.timing = CAN_1M_170MHZ;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::CanTolerance { .. })
    ));
    // With the crystal back it passes.
    b.clock = ESC1.clock;
    assert_eq!(b.validate(), Ok(()));
}

#[test]
fn a_can_timing_with_the_wrong_bitrate_or_sample_point_is_refused() {
    let mut b = ESC1;
    b.can.timing.prescaler = 9;
    assert!(matches!(b.validate(), Err(ConfigError::CanBitrate { .. })));
    let mut b = ESC1;
    b.can.timing = CanBitTiming {
        bitrate: 1_000_000,
        prescaler: 10,
        tseg1: 8,
        tseg2: 8,
        sjw: 3,
    };
    assert_eq!(b.validate(), Err(ConfigError::CanSamplePoint));
    let mut b = ESC1;
    b.can.timing.sjw = 4;
    assert_eq!(b.validate(), Err(ConfigError::CanField));
}

#[test]
fn slow_inputs_are_sampled_long_enough() {
    for board in BOARDS {
        for a in &board.analog {
            assert!(
                board.adc.max_source_ohm(a.sample) >= a.source_ohm,
                "{} {:?}",
                board.name,
                a.role
            );
        }
    }
    // At 42.5 MHz and 5 pF, 92.5 cycles charge up to about 44 kΩ.
    let r = ESC1.adc.max_source_ohm(SampleTime::Cycles92_5);
    assert!((40_000.0..50_000.0).contains(&r), "{r}");
    // The slow inputs are regular conversions, each done well inside one period (2.5 µs of
    // 50 µs), so the one started after an interrupt is ready at the next.
    for board in BOARDS {
        for a in &board.analog {
            let current = matches!(
                a.role,
                AnalogRole::CurrentU | AnalogRole::CurrentV | AnalogRole::CurrentW
            );
            assert_eq!(
                a.conversion == Conversion::Injected,
                current,
                "{} {:?}",
                board.name,
                a.role
            );
            if !current {
                let t = board.regular_conversion_s(a.role);
                assert!(t < 0.1 * board.bridge.period_s(), "{} {t}", board.name);
            }
        }
    }
    assert!((ESC1.regular_conversion_s(AnalogRole::BusVoltage) - 2.47e-6).abs() < 0.01e-6);
}

#[test]
fn the_injected_sequence_holds_only_the_currents_and_ends_within_a_microsecond() {
    for board in BOARDS {
        // ADC2: (6.5 + 12.5) × 2 cycles at 42.5 MHz = 0.89 µs; before, ADC1's sequence with
        // the three slow inputs after I_U ended 7.9 µs after the trigger.
        let t = board.injected_sequence_s();
        assert!((t - 0.894e-6).abs() < 0.01e-6, "{} {t}", board.name);
        // And its samples lie inside the low-side window at the largest sampled duty.
        assert!(t < board.bridge.low_side_half_window_s(), "{}", board.name);
    }
    // The bus divider back in the injected sequence: refused.
    let mut b = ESC1;
    b.analog[3].conversion = Conversion::Injected;
    assert_eq!(
        b.validate(),
        Err(ConfigError::Conversion(AnalogRole::BusVoltage))
    );
    // A phase current as a regular conversion: refused.
    let mut b = ESC1;
    b.analog[1].conversion = Conversion::Regular;
    assert_eq!(
        b.validate(),
        Err(ConfigError::Conversion(AnalogRole::CurrentV))
    );
    // 640.5 cycles (15 µs + conversion) would still fit half a period at 20 kHz; at 60 kHz it
    // does not.
    let mut b = ESC1;
    b.analog[4].sample = SampleTime::Cycles640_5;
    assert_eq!(b.validate(), Ok(()));
    b.bridge.pwm_hz = 60_000;
    b.bridge.modulation_limit = 0.5;
    b.iwdg_timeout_us = 200;
    assert_eq!(
        b.validate(),
        Err(ConfigError::RegularTooLong(AnalogRole::BoardTemperature))
    );
}

#[test]
fn the_slow_round_refreshes_the_bus_every_second_period() {
    // Every slow input has its place; the bus comes every second slot, so its reading is at
    // most two periods old.
    for role in [
        AnalogRole::BusVoltage,
        AnalogRole::BoardTemperature,
        AnalogRole::Deflection,
    ] {
        assert!(SLOW_ROUND.contains(&role), "{role:?}");
    }
    for (i, role) in SLOW_ROUND.iter().enumerate() {
        assert_eq!(*role == AnalogRole::BusVoltage, i % 2 == 0, "{i}");
    }
    // A board without a deflection input cannot run the round.
    let mut b = ESC1;
    b.analog[5].role = AnalogRole::BoardTemperature;
    assert_eq!(
        b.validate(),
        Err(ConfigError::Conversion(AnalogRole::Deflection))
    );
}

#[test]
fn the_old_6_5_cycle_sample_time_is_refused_for_the_bus_divider() {
    let mut b = ESC1;
    b.analog[3].sample = SampleTime::Cycles6_5;
    assert_eq!(
        b.validate(),
        Err(ConfigError::SampleTime(AnalogRole::BusVoltage))
    );
}

#[test]
fn the_grounded_pga_mode_is_refused() {
    let mut b = ESC1;
    b.current.pga_mode = PgaMode::Grounded;
    assert_eq!(b.validate(), Err(ConfigError::Pga));
    let mut b = ESC1;
    b.current.pga_gain = 10;
    assert_eq!(b.validate(), Err(ConfigError::Pga));
}

#[test]
fn current_scale_matches_the_front_end() {
    // 1 / (3 mΩ × −9.14) = −36.47 A/V.
    let k = ESC1.current.a_per_v();
    assert!((k + 36.47).abs() < 0.01, "{k}");
    let mut b = ESC1;
    b.current.zero_tolerance_v = 1.6;
    assert_eq!(b.validate(), Err(ConfigError::CurrentZero));
}

#[test]
fn a_pin_with_two_roles_is_refused() {
    let mut b = ESC1;
    b.led = Pin::new('A', 8);
    assert_eq!(b.validate(), Err(ConfigError::PinReused(Pin::new('A', 8))));
    let mut b = ESC1;
    b.can.transceiver_shutdown = Some(Pin::new('A', 14));
    assert_eq!(b.validate(), Err(ConfigError::PinReused(Pin::new('A', 14))));
}

#[test]
fn a_clock_outside_rm0440_is_refused() {
    let mut b = ESC1;
    b.clock.mul = 90; // 360 MHz VCO, 180 MHz SYSCLK
    assert_eq!(b.validate(), Err(ConfigError::Clock));
    let mut b = ESC1;
    b.adc.prescaler = 2; // 85 MHz ADC clock
    assert_eq!(b.validate(), Err(ConfigError::Clock));
}

#[test]
fn the_watchdog_timeout_is_bounded() {
    let mut b = ESC1;
    b.iwdg_timeout_us = 50; // one period
    assert_eq!(b.validate(), Err(ConfigError::Watchdog));
    b.iwdg_timeout_us = 10_000; // 200 periods
    assert_eq!(b.validate(), Err(ConfigError::Watchdog));
}

#[test]
fn errors_display() {
    extern crate std;
    use std::string::ToString;
    let e = ConfigError::PinReused(Pin::new('C', 14));
    assert_eq!(e.to_string(), "pin PC14 has two roles");
}

#[test]
fn the_nucleo_led_collides_with_the_phase_v_bias_pin() {
    // PA5 is LD2 on the Nucleo and OPAMP2_VINM0 for the biased PGA: one pin, two roles.
    let mut b = BoardConfig::STM32G474;
    b.led = Pin::new('A', 5);
    assert_eq!(b.validate(), Err(ConfigError::PinReused(Pin::new('A', 5))));
}

#[test]
fn the_core_accepts_every_boards_config_and_gets_its_limits() {
    for board in BOARDS {
        let c = board.core_config();
        assert_eq!(c.validate(), Ok(()), "{}", board.name);
        assert_eq!(c.safety.bus_over_v, board.bus.over_v);
        assert_eq!(c.safety.bus_under_v, board.bus.under_v);
        assert_eq!(c.current.modulation_limit, board.bridge.modulation_limit);
        assert_eq!(c.rates.current_loop_hz, board.bridge.pwm_hz);
        assert!(!c.load_cell.check_enabled);
        // The core's own default would never trip on this board.
        let d = vlca_firmware::Config::default();
        assert!(d.safety.bus_over_v > board.bus.full_scale_v(board.adc.vref_v));
    }
}

#[test]
fn a_parameter_write_cannot_move_a_bus_limit_out_of_the_measurable_range() {
    use vlca_protocol::{ParamId, ParamStatus};
    for board in BOARDS {
        let c = board.core_config();
        let measurable = board.bus.full_scale_v(board.adc.vref_v) * BUS_TRIP_HEADROOM;
        assert_eq!(c.safety.bus_measurable_max_v, measurable, "{}", board.name);
        let mut node = vlca_firmware::Node::new(c);
        // Above what the divider can read: refused, the limit unchanged.
        assert_eq!(
            node.write_param(ParamId::BusOverVoltageV, measurable + 1.0),
            ParamStatus::OutOfRange,
            "{}",
            board.name
        );
        assert_eq!(node.read_param(ParamId::BusOverVoltageV), board.bus.over_v);
        // Inside it: accepted.
        let inside = 0.5 * (board.bus.over_v + measurable);
        assert_eq!(
            node.write_param(ParamId::BusOverVoltageV, inside),
            ParamStatus::Accepted,
            "{}",
            board.name
        );
    }
}

#[test]
fn can_filters_pass_every_frame_the_node_consumes_and_stop_the_rest() {
    use vlca_protocol::schema::Direction;
    use vlca_protocol::MessageKind;
    // Every kind fits in the filter slots (one slot each).
    let needed = MessageKind::ALL
        .iter()
        .filter(|k| node_listens_to(**k))
        .count();
    assert!(needed <= CAN_STANDARD_FILTERS, "{needed}");
    assert_eq!(can_filters().iter().flatten().count(), needed);
    // All 2048 standard ids: accepted exactly when the id names a kind the node consumes.
    let mut accepted = 0;
    for id in 0..=0x7FFu16 {
        let kind = MessageKind::from_u8((id >> vlca_protocol::schema::ID_LOW_BITS) as u8);
        let wanted = kind.is_some_and(|k| {
            k.def().direction == Direction::HostToNode || k == MessageKind::Heartbeat
        });
        assert_eq!(can_filters_accept(id), wanted, "id {id:#05x}");
        accepted += usize::from(wanted);
    }
    assert_eq!(accepted, needed * 16);
    // Setpoints, emergency stop and heartbeats pass; telemetry does not.
    let id = |k: MessageKind, low: u16| ((k as u16) << 4) | low;
    assert!(can_filters_accept(id(MessageKind::EmergencyStop, 0)));
    assert!(can_filters_accept(id(MessageKind::ForceSetpoint, 3)));
    assert!(can_filters_accept(id(MessageKind::GroupSetpoint, 0)));
    assert!(can_filters_accept(id(MessageKind::Heartbeat, 7)));
    assert!(!can_filters_accept(id(MessageKind::Telemetry, 3)));
    assert!(!can_filters_accept(id(MessageKind::ParamAck, 3)));
}

/// The core's own min-max SVM duties (`vlca_firmware::foc::svm::modulate`) for a vector of `m`
/// times the inscribed circle at angle `theta`, on a unit bus.
fn svm_duties(m: f32, theta: f32) -> [f32; 3] {
    use vlca_firmware::foc::{svm, transforms::Vec2};
    let r = m * svm::INV_SQRT3;
    svm::modulate(
        Vec2 {
            x: r * theta.cos(),
            y: r * theta.sin(),
        },
        1.0,
    )
}

#[test]
fn the_second_largest_svm_duty_stays_under_its_bound() {
    for m in [0.5f32, 0.85, 0.95, 1.0] {
        let (mut max1, mut max2) = (0f32, 0f32);
        for i in 0..3600 {
            let mut d = svm_duties(m, i as f32 * core::f32::consts::PI / 1800.0);
            d.sort_by(|a, b| b.partial_cmp(a).expect("finite"));
            max1 = max1.max(d[0]);
            max2 = max2.max(d[1]);
        }
        assert!((max1 - (0.5 + 0.5 * m)).abs() < 1e-3, "{m} {max1}");
        assert!(max2 <= 0.5 + SQRT3_4 * m + 1e-5, "{m} {max2}");
        assert!(max2 > 0.5 + SQRT3_4 * m - 1e-3, "{m} {max2}");
    }
}

#[test]
fn only_the_largest_duty_is_ever_above_the_settled_limit() {
    // With the ESC1's data at most one phase needs reconstructing at any angle.
    let limit = ESC1.settled_duty_limit();
    assert!((limit - 0.928).abs() < 1e-3, "{limit}");
    for i in 0..3600 {
        let d = svm_duties(
            ESC1.bridge.modulation_limit,
            i as f32 * core::f32::consts::PI / 1800.0,
        );
        assert!(d.iter().filter(|x| **x > limit).count() <= 1, "{d:?}");
    }
}

#[test]
fn the_unsettled_phase_is_rebuilt_from_the_other_two() {
    let i = [3.0, -1.0, 0.5]; // phase U's sample is wrong (should be 0.5)
                              // U has the largest duty, above the limit: rebuilt.
    assert_eq!(
        reconstruct_unsettled(i, [0.97, 0.5, 0.2], 0.928),
        [0.5, -1.0, 0.5]
    );
    // W largest: W rebuilt from U and V.
    assert_eq!(
        reconstruct_unsettled(i, [0.5, 0.2, 0.95], 0.928),
        [3.0, -1.0, -2.0]
    );
    // All below the limit: untouched.
    assert_eq!(reconstruct_unsettled(i, [0.9, 0.5, 0.1], 0.928), i);
}

#[test]
fn no_board_here_is_a_leg_joint_so_both_run_the_bench_configuration() {
    use vlca_firmware::config::{ConfigError, SensorWiring};
    for board in BOARDS {
        let mut c = board.core_config();
        assert!(!c.leg_joint, "{}", board.name);
        c.wiring = SensorWiring::MotorOnly;
        assert_eq!(c.validate(), Ok(()), "{}", board.name);
        // A leg-joint image marks the core's configuration, which then refuses the bench.
        let mut leg = *board;
        leg.leg_joint = true;
        let mut c = leg.core_config();
        assert!(c.leg_joint);
        c.wiring = SensorWiring::MotorOnly;
        assert_eq!(c.validate(), Err(ConfigError::BenchOnLeg), "{}", board.name);
    }
}

#[test]
fn the_over_current_cut_lies_between_the_software_trip_and_the_stage_rating() {
    for board in BOARDS {
        let (low, high) = board.over_current_span_a();
        let trip = board.core_config().current.i_trip_a;
        assert!(low > trip, "{} {low} <= {trip}", board.name);
        assert!(
            high < board.over_current.stage_rating_a,
            "{} {high}",
            board.name
        );
    }
    // 0.003 Ω × 9.14 / 16 = 1.714 mV/A at VINP; the spread (12.5 + 5) mV is ±10.2 A.
    assert!((ESC1.vinp_v_per_a() - 1.714e-3).abs() < 1e-6);
    let (low, high) = ESC1.over_current_span_a();
    assert!(
        (low - 44.79).abs() < 0.05 && (high - 65.21).abs() < 0.05,
        "{low} {high}"
    );
    // A limit whose spread reaches the software trip pre-empts it: refused.
    let mut b = ESC1;
    b.over_current.limit_a = 48.0;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::OverCurrentCut { .. })
    ));
    // One above the stage's rating protects nothing: refused.
    b.over_current.limit_a = 115.0;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::OverCurrentCut { .. })
    ));
    // A front end whose gain makes the input fall for a current into the low side (the
    // comparator would watch the wrong direction): refused.
    let mut b = ESC1;
    b.current.overall_gain_v_per_v = 9.14;
    assert!(matches!(
        b.validate(),
        Err(ConfigError::OverCurrentCut { .. })
    ));
}

#[test]
fn the_over_current_dac_code_is_in_range_and_follows_the_front_end() {
    // 1.65 V + 55 A × 1.7138 mV/A = 1.7443 V; × 4095 / 3.3 V = 2164.46 -> 2164.
    let v = ESC1.over_current_threshold_v();
    assert!((v - 1.7443).abs() < 1e-3, "{v}");
    assert_eq!(ESC1.over_current_dac_code(), 2164);
    for board in BOARDS {
        let code = board.over_current_dac_code();
        assert!((1..4095).contains(&code), "{} {code}", board.name);
        // Above the zero-current level by the limit's rise, in codes.
        let zero = board.current.nominal_zero_v / board.adc.vref_v * 4095.0;
        assert!(f32::from(code) > zero + 50.0, "{} {code}", board.name);
    }
    // A shunt 33 times larger puts the threshold above VREF+: no code, refused.
    let mut b = ESC1;
    b.current.shunt_ohm = 0.1;
    b.over_current.stage_rating_a = 1_000.0;
    assert!(b.over_current_threshold_v() > b.adc.vref_v);
    assert!(matches!(
        b.validate(),
        Err(ConfigError::OverCurrentCut { .. })
    ));
}

#[test]
fn each_comparator_watches_its_phases_op_amp_input() {
    for board in BOARDS {
        for (comp, phase) in board
            .over_current
            .comparators
            .iter()
            .zip(&board.current.phases)
        {
            assert_eq!(
                board.chip.comp_inp0(*comp),
                Some(phase.vinp),
                "{}",
                board.name
            );
            assert!(comp_dac3_channel(*comp).is_some());
        }
    }
    // COMP3 sits on PA0 (the bus divider), not on phase W's PB0.
    let mut b = ESC1;
    b.over_current.comparators = [1, 2, 3];
    assert_eq!(b.validate(), Err(ConfigError::ComparatorPin(2)));
    // U and V swapped.
    let mut b = ESC1;
    b.over_current.comparators = [2, 1, 4];
    assert_eq!(b.validate(), Err(ConfigError::ComparatorPin(0)));
    // One comparator for two phases.
    let mut b = ESC1;
    b.over_current.comparators = [1, 1, 4];
    assert_eq!(b.validate(), Err(ConfigError::ComparatorPin(0)));
}

#[test]
fn each_phases_amplifier_pins_belong_to_its_op_amp() {
    for board in BOARDS {
        for (phase, (vinp, vinm0)) in board.current.phases.iter().zip(OPAMP_VINP0_VINM0) {
            assert_eq!((phase.vinp, phase.vinm0), (vinp, vinm0), "{}", board.name);
        }
    }
    // Phase V's shunt on OPAMP3's input: refused, although every pin has one role.
    let mut b = ESC1;
    b.current.phases.swap(1, 2);
    assert_eq!(b.validate(), Err(ConfigError::OpAmpPin(1)));
    // Bias on VINM1 (PB10) instead of VINM0 for phase W.
    let mut b = ESC1;
    b.current.phases[2].vinm0 = Pin::new('B', 10);
    assert_eq!(b.validate(), Err(ConfigError::OpAmpPin(2)));
}

#[test]
fn each_analog_input_has_an_adc1_channel_on_its_pin() {
    for board in BOARDS {
        for a in &board.analog {
            if let Some(pin) = a.pin {
                assert!(
                    board.chip.adc1_channel(pin).is_some(),
                    "{} {:?}",
                    board.name,
                    a.role
                );
            }
        }
    }
    assert_eq!(Chip::Stm32g431cb.adc1_channel(Pin::new('B', 14)), Some(5));
    assert_eq!(Chip::Stm32g474re.adc1_channel(Pin::new('C', 0)), Some(6));
    // The G474 board's temperature pin PC0 does not exist on the G431CB.
    let mut b = ESC1;
    b.analog[4].pin = Some(Pin::new('C', 0));
    assert_eq!(
        b.validate(),
        Err(ConfigError::AdcChannel(AnalogRole::BoardTemperature))
    );
    // PB6 (encoder A) has no ADC input at all.
    let mut b = BoardConfig::STM32G474;
    b.analog[3].pin = Some(Pin::new('B', 6));
    b.motor_encoder[0] = Pin::new('C', 7);
    assert_eq!(
        b.validate(),
        Err(ConfigError::AdcChannel(AnalogRole::BusVoltage))
    );
}

#[test]
fn the_g474_has_a_motor_thermistor_input_and_the_esc1_none() {
    let g = BoardConfig::STM32G474;
    let ntc = g.motor_ntc.expect("the G474 board carries one");
    assert_eq!(ntc.role, AnalogRole::MotorTemperature);
    assert_eq!(ntc.pin, Some(Pin::new('B', 11)));
    assert_eq!(g.chip.adc1_channel(Pin::new('B', 11)), Some(14));
    assert!(g.pins().contains(&Some(Pin::new('B', 11))));
    assert_eq!(ESC1.motor_ntc, None);
    // Checked like the other slow inputs: a pin without ADC1, a pin with a role, a short
    // sample time are refused.
    let mut b = g;
    b.motor_ntc = Some(AnalogInput {
        pin: Some(Pin::new('B', 6)),
        ..ntc
    });
    b.motor_encoder[0] = Pin::new('C', 7);
    assert_eq!(
        b.validate(),
        Err(ConfigError::AdcChannel(AnalogRole::MotorTemperature))
    );
    let mut b = g;
    b.motor_ntc = Some(AnalogInput {
        pin: Some(Pin::new('C', 0)),
        ..ntc
    });
    assert_eq!(b.validate(), Err(ConfigError::PinReused(Pin::new('C', 0))));
    let mut b = g;
    b.motor_ntc = Some(AnalogInput {
        sample: SampleTime::Cycles6_5,
        ..ntc
    });
    assert_eq!(
        b.validate(),
        Err(ConfigError::SampleTime(AnalogRole::MotorTemperature))
    );
    // Not converted yet by the glue: the core is told there is none.
    assert!(!g.core_config().thermal.motor_ntc_fitted);
}

#[test]
fn hall_and_index_pins_have_one_role_each() {
    // J8's pins carry the encoder and its index: Halls on the same pins are a second role.
    let mut b = ESC1;
    b.motor_hall = Some([Pin::new('B', 6), Pin::new('B', 7), Pin::new('B', 8)]);
    assert_eq!(b.validate(), Err(ConfigError::PinReused(Pin::new('B', 6))));
    // The index on the LED's pin.
    let mut b = ESC1;
    b.motor_index = Some(Pin::new('C', 6));
    assert_eq!(b.validate(), Err(ConfigError::PinReused(Pin::new('C', 6))));
    // Halls on three free pins pass, and the core is told to read them.
    let mut b = BoardConfig::STM32G474;
    b.motor_hall = Some([Pin::new('C', 10), Pin::new('C', 11), Pin::new('C', 12)]);
    assert_eq!(b.validate(), Ok(()));
    assert!(b.core_config().motor.hall_sensors);
    for board in BOARDS {
        assert_eq!(
            board.core_config().motor.hall_sensors,
            board.motor_hall.is_some(),
            "{}",
            board.name
        );
    }
}

#[test]
fn the_boot_check_of_the_op_amp_inputs_enforces_the_thresholds_assumption() {
    // 0.2 V / 16 = 12.5 mV, the figure the cut's spread counts.
    assert!((ESC1.vinp_zero_tolerance_v() - 0.0125).abs() < 1e-6);
    assert!(ESC1.vinp_zeros_ok([1.65, 1.66, 1.64]));
    // One input 20 mV off (an 11.7 A shift of that phase's cut): refused at boot.
    assert!(!ESC1.vinp_zeros_ok([1.65, 1.67, 1.65]));
    assert!(!ESC1.vinp_zeros_ok([1.65, f32::NAN, 1.65]));
    // Every phase's input can be read: PA1 and PB0 on ADC1, PA7 on ADC2.
    for board in BOARDS {
        for phase in &board.current.phases {
            assert!(
                board.chip.adc12_channel(phase.vinp).is_some(),
                "{} {}",
                board.name,
                phase.vinp
            );
        }
    }
    assert_eq!(
        Chip::Stm32g431cb.adc12_channel(Pin::new('A', 1)),
        Some((1, 2))
    );
    assert_eq!(
        Chip::Stm32g431cb.adc12_channel(Pin::new('B', 0)),
        Some((1, 15))
    );
    assert_eq!(
        Chip::Stm32g431cb.adc12_channel(Pin::new('A', 7)),
        Some((2, 4))
    );
    assert_eq!(Chip::Stm32g431cb.adc12_channel(Pin::new('B', 6)), None);
}
