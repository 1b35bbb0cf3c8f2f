//! The elastomer's rate-independent hysteresis and the deflection sensors' calibration spread
//! (docs/sim.md, "Elastomers" and "Spread"): the loop does not shrink at low rates, the ideal
//! world stays the firmware's nominal model, the calibration draws are per node and seeded, and
//! a force computed from deflection misses what the load cell sees.
//!
//! `cargo test -p vlca-sim --test hysteresis -- --nocapture` prints every figure.

use vlca_protocol::{encode, FaultCode, Message, NmtCommand, NodeId};
use vlca_sim::actuator_sim::ElastomerChoice;
use vlca_sim::elastomer::{
    Elastomer, ElastomerParams, Material, SlipElements, HYSTERESIS_FRACTION, INSTALLED_SPAN_M,
};
use vlca_sim::spread::Spread;
use vlca_sim::testbed::r_squared;
use vlca_sim::{ActuatorSim, ActuatorSimConfig, LegSim, LegSimConfig};

/// The installed PU 90A's slip elements at the nominal stiffness.
fn pu90a_slip() -> SlipElements {
    SlipElements::with_half_width(HYSTERESIS_FRACTION, 5.5e6, INSTALLED_SPAN_M)
}

/// One loop of `x = A sin(2π f t)` after a first cycle: (width at x = 0, loading minus
/// unloading force, N; energy ∮ F dx, J).
fn sine_loop(params: ElastomerParams, freq_hz: f64, p2p_m: f64) -> (f64, f64) {
    const N: usize = 20_000;
    let dt = 1.0 / (freq_hz * N as f64);
    let a = 0.5 * p2p_m;
    let w = std::f64::consts::TAU * freq_hz;
    let mut e = Elastomer::new(params);
    let (mut f_up, mut f_down, mut energy) = (f64::NAN, f64::NAN, 0.0);
    let (mut x_prev, mut f_prev) = (0.0, 0.0);
    for k in 0..=(2 * N) {
        let t = k as f64 * dt;
        let (x, v) = (a * (w * t).sin(), a * w * (w * t).cos());
        let f = e.force_n(x, v);
        e.step(dt, x);
        if k > N {
            energy += 0.5 * (f + f_prev) * (x - x_prev);
            // x = 0 going up at the cycle's end, going down at its middle.
            if k == 2 * N {
                f_up = f;
            }
            if k == N + N / 2 {
                f_down = f;
            }
        }
        x_prev = x;
        f_prev = f;
    }
    (f_up - f_down, energy)
}

#[test]
fn the_slip_loop_has_its_documented_width_at_0_01_hz_and_1_hz() {
    let slip = pu90a_slip();
    let p2p = INSTALLED_SPAN_M;
    // The documented figures: 55 N half-width at full slip, and for a 1 mm peak-to-peak cycle
    // (the 5.5 kN span) a 66 N wide loop dissipating 0.044 J.
    let (w_doc, e_doc) = (slip.loop_width_n(p2p), slip.loop_energy_j(p2p));
    println!(
        "slip elements: half-width {:.1} N at full slip, {:.0} N/m added at small amplitude \
         ({:.1} % of k_0); 1 mm peak-to-peak: width {w_doc:.1} N, energy {e_doc:.4} J",
        slip.half_width_n(),
        slip.stiffness_sum_n_per_m(),
        100.0 * slip.stiffness_sum_n_per_m() / 5.5e6
    );
    assert!((slip.half_width_n() - 55.0).abs() < 1e-9);
    assert!((w_doc - 66.0).abs() < 1e-9 && (e_doc - 0.044).abs() < 1e-12);

    // The element alone (a spring without damping): the same loop at both rates.
    let spring = ElastomerParams {
        slip,
        ..ElastomerParams::linear(5.5e6, 0.0)
    };
    let slow = sine_loop(spring, 0.01, p2p);
    let fast = sine_loop(spring, 1.0, p2p);
    println!("spring + slip: 0.01 Hz {slow:.4?}, 1 Hz {fast:.4?} (width N, energy J)");
    for (w, e) in [slow, fast] {
        assert!((w - w_doc).abs() < 0.01 * w_doc, "width {w} N");
        assert!((e - e_doc).abs() < 0.01 * e_doc, "energy {e} J");
    }
    assert!((slow.0 - fast.0).abs() < 1e-6 && (slow.1 - fast.1).abs() < 1e-9);

    // The paper's installed model: the viscous loop shrinks with the rate, the slip loop stays.
    let viscous = ElastomerParams::paper_linear();
    let with_slip = ElastomerParams { slip, ..viscous };
    for f in [0.01, 1.0] {
        let (wv, ev) = sine_loop(viscous, f, p2p);
        let (ws, es) = sine_loop(with_slip, f, p2p);
        println!(
            "paper-linear at {f} Hz: viscous alone {wv:.1} N / {ev:.4} J, with slip {ws:.1} N / \
             {es:.4} J"
        );
        assert!(
            (ws - wv - w_doc).abs() < 0.02 * w_doc,
            "{f} Hz: {ws} - {wv}"
        );
        assert!(
            (es - ev - e_doc).abs() < 0.02 * e_doc,
            "{f} Hz: {es} - {ev}"
        );
    }
    let (w_slow, _) = sine_loop(viscous, 0.01, p2p);
    assert!(w_slow < 0.05 * w_doc, "viscous loop at 0.01 Hz {w_slow} N");
}

#[test]
fn the_loop_stays_inside_the_linearity_r2_of_the_papers_table() {
    // The testbed's linearity cycle (0 to the span and back in 2 s each way) on the installed
    // linear elastomer with slip: a line through both branches keeps R² above the table's.
    let mut e = Elastomer::new(ElastomerParams {
        slip: pu90a_slip(),
        ..ElastomerParams::linear(5.5e6, 0.0)
    });
    let (dt, n) = (1e-3, 2000);
    let (mut xs, mut fs) = (Vec::new(), Vec::new());
    for k in 0..(2 * n) {
        let u = (k + 1) as f64 / n as f64;
        let x = INSTALLED_SPAN_M * if k < n { u } else { 2.0 - u };
        let f = e.force_n(x, 0.0);
        e.step(dt, x);
        xs.push(x);
        fs.push(f);
    }
    let r2 = r_squared(&xs, &fs);
    let table = Material::Polyurethane90A.data().linearity_r2;
    println!(
        "both branches: 1 - R² = {:.5} (table's 1 - R² {:.3})",
        1.0 - r2,
        1.0 - table
    );
    assert!(1.0 - r2 > 1e-4, "the loop is visible: {r2}");
    assert!(r2 > table, "{r2}");
}

#[test]
fn the_ideal_world_is_the_nominal_elastomer_and_the_default_world_has_the_loop() {
    let cfg = ActuatorSimConfig {
        seed: 11,
        ..ActuatorSimConfig::default()
    };
    let nominal = cfg.material.params();
    let drawn = cfg.drawn_elastomer();
    let f = drawn.k0_n_per_m / nominal.k0_n_per_m;
    assert!(nominal.slip.is_none());
    assert!(
        (drawn.slip.half_width_n() - 55.0 * f).abs() < 1e-9,
        "{drawn:?}"
    );
    let ideal = ActuatorSimConfig {
        spread: Spread::IDEAL,
        ..cfg.clone()
    };
    assert_eq!(ideal.drawn_elastomer(), nominal);
    // Steel and custom links carry no friction hysteresis in any world.
    for material in [
        ElastomerChoice::Installed(Material::SpringSteel),
        ElastomerChoice::Custom(ElastomerParams::linear(5.0e8, 0.0)),
    ] {
        let c = ActuatorSimConfig {
            material,
            ..cfg.clone()
        };
        assert!(c.drawn_elastomer().slip.is_none(), "{material:?}");
    }
    // Every installed rubber has it.
    let c = ActuatorSimConfig {
        material: ElastomerChoice::Installed(Material::Viton75A),
        ..cfg.clone()
    };
    assert!(c.drawn_elastomer().slip.half_width_n() > 0.0);
    // The leg: both plants in the default world, neither in the ideal one.
    let mut leg = LegSim::new(LegSimConfig::default()).expect("leg");
    let mut ideal_leg = LegSim::new(LegSimConfig::ideal()).expect("ideal leg");
    for i in 0..2 {
        let p = leg.plant_mut(i).expect("plant").params.elastomer;
        assert!(p.slip.half_width_n() > 50.0, "{p:?}");
        let q = ideal_leg.plant_mut(i).expect("plant").params.elastomer;
        assert_eq!(q, ElastomerParams::paper_linear());
    }
}

#[test]
fn the_calibration_spread_is_drawn_per_node_and_reproducible_from_the_seed() {
    let t = Spread::TYPICAL;
    let (mut k_max, mut g_max, mut o_max) = (0.0f64, 0.0f64, 0.0f64);
    for seed in 0..100u64 {
        let at = |node: u8| ActuatorSimConfig {
            seed,
            node_id: node,
            ..ActuatorSimConfig::default()
        };
        let (a, b) = (at(1), at(2));
        let (ka, kb) = (
            a.drawn_elastomer().k0_n_per_m,
            b.drawn_elastomer().k0_n_per_m,
        );
        assert_ne!(ka, kb, "seed {seed}: both nodes drew the same stiffness");
        assert_eq!(ka, at(1).drawn_elastomer().k0_n_per_m, "seed {seed}");
        let s = a.drawn().1;
        assert_eq!(s, at(1).drawn().1);
        assert!((ka / 5.5e6 - 1.0).abs() <= t.elastomer_stiffness + 1e-12);
        assert!((s.deflection_gain - 1.0).abs() <= t.deflection_gain + 1e-12);
        assert!(s.deflection_abs.offset.abs() <= t.deflection_offset_m + 1e-15);
        k_max = k_max.max((ka / 5.5e6 - 1.0).abs());
        g_max = g_max.max((s.deflection_gain - 1.0).abs());
        o_max = o_max.max(s.deflection_abs.offset.abs());
        // The draws of the older quantities did not move: the same as a spread without the
        // calibration and hysteresis half-widths.
        let older = ActuatorSimConfig {
            spread: Spread {
                elastomer_stiffness: 0.0,
                deflection_gain: 0.0,
                deflection_offset_m: 0.0,
                hysteresis: 0.0,
                ..t
            },
            ..a.clone()
        };
        let (t_old, s_old) = older.drawn();
        assert_eq!(t_old, a.drawn().0);
        assert_eq!(s_old.phase_current_offset_a, s.phase_current_offset_a);
        assert_eq!(s_old.phase_current_gain, s.phase_current_gain);
        assert_eq!(s_old.hall, s.hall);
        assert_eq!(s_old.deflection_gain, 1.0);
    }
    println!(
        "largest draws over 100 seeds: stiffness {k_max:.4}, gain {g_max:.4}, offset {o_max:.2e} m"
    );
    // Large enough to matter: most of each half-width is reached.
    assert!(k_max > 0.025 && g_max > 0.008 && o_max > 2.5e-6);
    // The ideal world draws nothing.
    let ideal = ActuatorSimConfig {
        spread: Spread::IDEAL,
        ..ActuatorSimConfig::default()
    };
    let s = ideal.drawn().1;
    assert_eq!((s.deflection_gain, s.deflection_abs.offset), (1.0, 0.0));
}

/// Enables a blocked actuator, holds `high` then `low` N for 0.6 s each, and returns for each
/// hold the means over its last 0.2 s of (true force - setpoint, the firmware's deflection-based
/// force - its load-cell reading, true force - k_0 x), and the node's fault at the end.
fn force_steps(spread: Spread, high: f64, low: f64) -> ([[f64; 3]; 2], FaultCode) {
    let cfg = ActuatorSimConfig {
        seed: 21,
        spread,
        ..ActuatorSimConfig::default()
    };
    let k0 = cfg.drawn_elastomer().k0_n_per_m;
    let mut sim = ActuatorSim::new(cfg).expect("sim");
    let node = NodeId::actuator(1).expect("node id");
    let send = |sim: &mut ActuatorSim, m: Message| {
        sim.send(encode(node, &m, false).expect("encode"))
            .expect("send");
    };
    sim.step_until(0.05);
    send(&mut sim, Message::Nmt(NmtCommand::Enable));
    sim.step_until(0.1);
    let mut out = [[0.0; 3]; 2];
    let mut t = 0.1;
    for (i, f_set) in [high, low].into_iter().enumerate() {
        let mut acc = [0.0; 3];
        let mut n = 0.0;
        for k in 0..600 {
            t += 1e-3;
            send(
                &mut sim,
                Message::ForceSetpoint {
                    force_n: f_set as f32,
                    ff_n: 0.0,
                },
            );
            sim.step_until(t);
            while sim.recv().is_some() {}
            if k >= 400 {
                let s = sim.state();
                let tel = sim.node().telemetry();
                acc[0] += s.elastomer_force_n - f_set;
                acc[1] += f64::from(tel.force_n) - f64::from(tel.load_cell_n);
                acc[2] += s.elastomer_force_n - k0 * s.deflection_m;
                n += 1.0;
            }
        }
        out[i] = acc.map(|a| a / n);
    }
    (out, sim.node().fault())
}

#[test]
fn a_force_step_shows_the_hysteresis_error_of_deflection_feedback_against_the_load_cell() {
    let hysteresis_only = Spread {
        hysteresis: 1.0,
        ..Spread::IDEAL
    };
    let h = pu90a_slip().half_width_n();
    let (ideal, f0) = force_steps(Spread::IDEAL, 3000.0, 1000.0);
    let (hyst, f1) = force_steps(hysteresis_only, 3000.0, 1000.0);
    let (typical, f2) = force_steps(Spread::TYPICAL, 3000.0, 1000.0);
    for (name, r) in [("ideal", ideal), ("hysteresis", hyst), ("default", typical)] {
        for (i, f) in [3000, 1000].into_iter().enumerate() {
            println!(
                "{name:>10} at {f} N: true - setpoint {:+7.1} N, firmware - load cell {:+7.1} N, \
                 slip force {:+7.1} N",
                r[i][0], r[i][1], r[i][2]
            );
        }
    }
    // No world trips the load-cell check in normal operation.
    assert_eq!([f0, f1, f2], [FaultCode::None; 3]);
    for i in 0..2 {
        // The ideal world tracks the true force within the sensors' resolution.
        assert!(
            ideal[i][0].abs() < 5.0 && ideal[i][1].abs() < 5.0,
            "{ideal:?}"
        );
        // With the loop the deflection-based force misses the slip elements' force, which the
        // load cell sees: the tracking error is that force, bounded by the half-width.
        assert!((hyst[i][0] - hyst[i][2]).abs() < 5.0, "{hyst:?}");
        assert!((hyst[i][1] + hyst[i][2]).abs() < 5.0, "{hyst:?}");
        assert!(hyst[i][2].abs() <= h + 1.0, "{hyst:?}");
    }
    // Loading from rest slips the elements forwards (the step's overshoot takes some back): the
    // true force stays above the setpoint by a sizeable part of the half-width. Coming down by
    // 2000 N (364 µm) puts it on the unloading branch, below the setpoint.
    assert!(hyst[0][0] > 0.4 * h, "{hyst:?}");
    assert!(hyst[1][0] < -0.1 * h, "{hyst:?}");
}

#[test]
fn the_load_cell_tolerance_covers_the_default_worlds_hysteresis_and_calibration() {
    // The firmware's force is k_nom (g x + o), the plant's k x + H: the error is
    // (k_nom g / k - 1)(F - H) + k_nom o - H. Its worst case over the spread's half-widths must
    // stay inside the load-cell check's max(tol, frac |F|) at every force up to the limit, so
    // the check does not trip in normal operation and needs no widening for this world.
    let t = Spread::TYPICAL;
    let c = vlca_firmware::Config::default();
    let k_nom = f64::from(c.elastomer.stiffness_n_per_m);
    let k_hi = k_nom * (1.0 + t.elastomer_stiffness);
    let h =
        SlipElements::with_half_width(t.hysteresis * HYSTERESIS_FRACTION, k_hi, INSTALLED_SPAN_M)
            .half_width_n();
    let ratio = ((1.0 + t.deflection_gain) / (1.0 - t.elastomer_stiffness) - 1.0)
        .max(1.0 - (1.0 - t.deflection_gain) / (1.0 + t.elastomer_stiffness));
    let offset_n = k_nom * t.deflection_offset_m;
    let (tol, frac) = (
        f64::from(c.load_cell.tolerance_n),
        f64::from(c.load_cell.tolerance_fraction),
    );
    let mut least_margin = f64::INFINITY;
    for step in 0..=590 {
        let f = 10.0 * f64::from(step);
        let worst = ratio * (f + h) + offset_n + h;
        let allowed = tol.max(frac * f);
        least_margin = least_margin.min(allowed - worst);
        if step == 150 || step == 590 {
            println!("at {f} N: worst error {worst:.1} N, allowed {allowed:.0} N");
        }
    }
    println!(
        "scale ratio {ratio:.4}, slip half-width {h:.1} N, offset {offset_n:.1} N; least margin \
         {least_margin:.1} N"
    );
    assert!(least_margin > 0.0, "least margin {least_margin} N");
}

/// Streams `force(t)` for `duration_s` at 1 kHz and returns the mean of true force minus
/// setpoint over the last `tail_s`.
fn stream(sim: &mut ActuatorSim, duration_s: f64, tail_s: f64, force: impl Fn(f64) -> f64) -> f64 {
    let node = NodeId::actuator(1).expect("node id");
    let t0 = sim.time_s();
    let steps = (duration_s * 1000.0).round() as usize;
    let tail = (tail_s * 1000.0).round() as usize;
    let (mut acc, mut n) = (0.0, 0.0f64);
    for k in 0..steps {
        let f = force(k as f64 * 1e-3);
        let m = Message::ForceSetpoint {
            force_n: f as f32,
            ff_n: 0.0,
        };
        sim.send(encode(node, &m, false).expect("encode"))
            .expect("send");
        sim.step_until(t0 + (k + 1) as f64 * 1e-3);
        while sim.recv().is_some() {}
        if k + tail >= steps {
            acc += sim.state().elastomer_force_n - f;
            n += 1.0;
        }
    }
    acc / n.max(1.0)
}

#[test]
fn the_stiffness_calibration_removes_the_scale_error_but_not_the_hysteresis() {
    let k_nom = 5.5e6;
    // The first seed whose plant differs from the firmware's k_r by more than 3 % in the
    // force-per-count the firmware sees (k over the sensors' gain).
    let cfg = (0..200u64)
        .map(|seed| ActuatorSimConfig {
            seed,
            ..ActuatorSimConfig::default()
        })
        .find(|c| {
            let k = c.drawn_elastomer().k0_n_per_m / c.drawn().1.deflection_gain;
            (k / k_nom - 1.0).abs() > 0.03
        })
        .expect("a seed with a large draw");
    let k_eff = cfg.drawn_elastomer().k0_n_per_m / cfg.drawn().1.deflection_gain;
    let h = cfg.drawn_elastomer().slip.half_width_n();
    let slip_share =
        cfg.drawn_elastomer().slip.stiffness_sum_n_per_m() / cfg.drawn_elastomer().k0_n_per_m;
    let offset_n = k_eff * cfg.drawn().1.deflection_abs.offset;
    let seed = cfg.seed;
    let mut sim = ActuatorSim::new(cfg).expect("sim");
    let node = NodeId::actuator(1).expect("node id");
    let nmt = |sim: &mut ActuatorSim, c: NmtCommand| {
        sim.send(encode(node, &Message::Nmt(c), false).expect("encode"))
            .expect("send");
    };
    sim.step_until(0.05);
    nmt(&mut sim, NmtCommand::Enable);
    let before = stream(&mut sim, 0.6, 0.2, |_| 2500.0);
    // The calibration run: a 1 Hz sine of ±1000 N around 1500 N, then disabled to write k.
    sim.node_mut().start_stiffness_calibration();
    stream(&mut sim, 3.0, 0.0, |t| {
        1500.0 + 1000.0 * (std::f64::consts::TAU * t).sin()
    });
    nmt(&mut sim, NmtCommand::Disable);
    sim.step_until(sim.time_s() + 0.3);
    let (fit, status) = sim
        .node_mut()
        .finish_stiffness_calibration()
        .expect("a fit");
    nmt(&mut sim, NmtCommand::Enable);
    let after = stream(&mut sim, 0.6, 0.2, |_| 2500.0);
    let k_fit = f64::from(fit.stiffness_n_per_m);
    println!(
        "seed {seed}: plant k / gain {k_eff:.4e} N/m ({:+.2} % off the nominal), fit {k_fit:.4e} \
         N/m ({:+.2} % off the plant, R² {:.5}, offset {:.1} N), {status:?}; slip half-width \
         {h:.1} N, zero offset {offset_n:+.1} N; 2500 N hold: true - setpoint {before:+.1} N \
         before, {after:+.1} N after",
        100.0 * (k_eff / k_nom - 1.0),
        100.0 * (k_fit / k_eff - 1.0),
        fit.r_squared,
        fit.offset_n
    );
    assert_eq!(status, vlca_protocol::ParamStatus::Accepted);
    assert_eq!(sim.node().fault(), FaultCode::None);
    // The fit lands inside the loop's stiffness band: above the plant's large-amplitude slope,
    // below its slope with every slip element stuck (a ±1000 N run slips only the first).
    let stuck = k_eff * (1.0 + slip_share);
    assert!(
        k_fit > k_eff && k_fit < stuck,
        "fit {k_fit}: band {k_eff}..{stuck}"
    );
    // It removes most of the scale error; what is left is the loop's (its half-width and its
    // stiffness band) and the zero offset, which the firmware does not take from the fit.
    assert!(before.abs() > 60.0, "before {before}");
    assert!(after.abs() < 0.5 * before.abs(), "{before} -> {after}");
    assert!(
        after.abs() <= h + offset_n.abs() + slip_share * 2500.0,
        "after {after}"
    );
}
