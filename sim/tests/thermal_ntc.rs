//! The motor thermistor against the thermal observer: in the default world (the thermal
//! network drawn ±15 % and the coolant node the observer lacks), the thermistor's correction
//! brings the firmware's winding estimate closer to the plant's winding, and derating on the
//! corrected estimate still keeps the winding below its 155 °C class limit.
//!
//! The thermal loop alone, at the firmware's rates: the plant's network at 1 kHz, its sensors
//! (housing sensor and thermistor, with their noise and latency) sampled at the force-loop
//! rate, the firmware's `ThermalObserver` every tenth sample, and the commanded current cut to
//! the observer's limit, as the node does. `cargo test -p vlca-sim --test thermal_ntc -- --nocapture`
//! prints the figures of docs/sim.md ("Thermal network").

use vlca_firmware::thermal::{NtcStatus, ThermalObserver};
use vlca_sim::motor::MotorParams;
use vlca_sim::sensors::{SensorParams, Sensors, Snapshot};
use vlca_sim::thermal::{Cooling, Thermal};
use vlca_sim::ActuatorSimConfig;

/// Max |estimate − true| of the winding, K, the true peak, °C, and the lowest current limit, A.
struct Run {
    max_err_k: f64,
    peak_c: f64,
    min_limit_a: f32,
    status: NtcStatus,
}

fn run(seed: u64, fitted: bool) -> Run {
    let base = ActuatorSimConfig {
        seed,
        ..ActuatorSimConfig::default()
    };
    let sensors = if fitted {
        base.sensors.with_motor_ntc()
    } else {
        base.sensors
    };
    let cfg = ActuatorSimConfig { sensors, ..base };
    let (tp, sp) = cfg.drawn();
    let mut fw = vlca_sim::scheduler::firmware_config(1, cfg.rates);
    fw.thermal.motor_ntc_fitted = fitted;
    let mut obs = ThermalObserver::new(&fw);
    let mut th = Thermal::new(tp, Cooling::on());
    let mut sens = Sensors::new(sp, seed, 0);
    let motor = MotorParams::default();
    // Heating: 20 A, into derating; then 6.43 A (860 N) held; then cooling at 0 A.
    let profile = [(20.0_f64, 120.0_f64), (6.43, 120.0), (0.0, 120.0)];
    let mut out = Run {
        max_err_k: 0.0,
        peak_c: 0.0,
        min_limit_a: f32::INFINITY,
        status: obs.ntc_status(),
    };
    let mut limit = fw.current.i_max_a as f64;
    let mut i2_sum = 0.0;
    let mut k = 0u64;
    for (i_cmd, dur) in profile {
        for _ in 0..(dur * 1000.0) as u64 {
            let i = i_cmd.min(limit);
            th.step(1e-3, 1.5 * motor.resistance_ohm(th.state.winding_c) * i * i);
            sens.record(Snapshot {
                housing_c: th.state.housing_c,
                stator_ntc_c: th.state.stator_ntc_c,
                ..Snapshot::default()
            });
            let s = sens.force_sample();
            i2_sum += i * i;
            k += 1;
            if k % obs.divider() as u64 == 0 {
                obs.step_with_ntc(
                    (i2_sum / obs.divider() as f64) as f32,
                    s.housing_temp_c,
                    s.motor_ntc_c,
                );
                i2_sum = 0.0;
                let e = obs.estimate();
                limit = e.current_limit_a as f64;
                out.min_limit_a = out.min_limit_a.min(e.current_limit_a);
                out.max_err_k = out
                    .max_err_k
                    .max((e.winding_c as f64 - th.state.winding_c).abs());
            }
            out.peak_c = out.peak_c.max(th.state.winding_c);
        }
    }
    out.status = obs.ntc_status();
    out
}

#[test]
fn the_motor_thermistor_reduces_the_observers_winding_error_and_derating_still_protects() {
    for seed in [5, 11, 23] {
        let model = run(seed, false);
        let ntc = run(seed, true);
        println!(
            "seed {seed}: max |estimate - true| winding {:.2} K model alone, {:.2} K with the thermistor; \
             true peak {:.1} / {:.1} C; lowest limit {:.1} / {:.1} A",
            model.max_err_k, ntc.max_err_k, model.peak_c, ntc.peak_c, model.min_limit_a, ntc.min_limit_a
        );
        assert_eq!(model.status, NtcStatus::NotFitted);
        assert_eq!(
            ntc.status,
            NtcStatus::InUse,
            "the noisy reading stays plausible"
        );
        assert!(ntc.max_err_k < model.max_err_k, "seed {seed}");
        // The run reaches derating, and derating keeps the winding below its class limit.
        assert!(ntc.min_limit_a < 20.0, "{}", ntc.min_limit_a);
        assert!(ntc.peak_c < 155.0, "{}", ntc.peak_c);
        assert!(model.peak_c < 155.0, "{}", model.peak_c);
    }
}

#[test]
fn the_thermistor_reading_is_off_by_default_and_lags_the_winding() {
    assert_eq!(SensorParams::default().motor_ntc, None);
    assert!(Sensors::new(SensorParams::default(), 1, 0)
        .force_sample()
        .motor_ntc_c
        .is_nan());
    // A winding held 40 K above ambient: the thermistor reaches 63 % of it after τ_s.
    let mut th = Thermal::new(ActuatorSimConfig::default().thermal, Cooling::on());
    th.state.winding_c = 65.0;
    let tau = vlca_sim::thermal::STATOR_NTC_TIME_CONSTANT_S;
    for _ in 0..(tau * 1000.0) as usize {
        let w = th.state.winding_c;
        th.step(1e-3, 0.0);
        th.state.winding_c = w;
    }
    let frac = (th.state.stator_ntc_c - 25.0) / 40.0;
    assert!((frac - 0.632).abs() < 0.01, "{frac}");
    let mut p = SensorParams::noiseless();
    p.motor_ntc = Some(vlca_sim::sensors::Channel {
        noise_std: 0.0,
        latency_ticks: 0,
        ..vlca_sim::sensors::STATOR_NTC_CHANNEL
    });
    let mut s = Sensors::new(p, 1, 0);
    s.record(Snapshot {
        stator_ntc_c: 70.0,
        ..Snapshot::default()
    });
    assert_eq!(s.force_sample().motor_ntc_c, 70.0);
}

#[test]
fn an_actuator_with_the_thermistor_tells_its_firmware_and_feeds_it() {
    let base = ActuatorSimConfig {
        seed: 3,
        ..ActuatorSimConfig::default()
    };
    let mut with = vlca_sim::ActuatorSim::new(ActuatorSimConfig {
        sensors: base.sensors.with_motor_ntc(),
        ..base.clone()
    })
    .unwrap();
    let mut without = vlca_sim::ActuatorSim::new(base).unwrap();
    with.step_until(0.2);
    without.step_until(0.2);
    assert!(with.node().config().thermal.motor_ntc_fitted);
    assert_eq!(with.node().motor_ntc_status(), NtcStatus::InUse);
    let fs = with.slot().last_force_sample;
    assert!((fs.motor_ntc_c - 25.0).abs() < 1.0, "{}", fs.motor_ntc_c);
    assert!(!without.node().config().thermal.motor_ntc_fitted);
    assert_eq!(without.node().motor_ntc_status(), NtcStatus::NotFitted);
    assert!(without.slot().last_force_sample.motor_ntc_c.is_nan());
}
