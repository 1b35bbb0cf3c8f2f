//! Force-controller tests against the paper's fixed-output plant
//! `M ẍ + B ẋ + k_r x = N i + d`, `F_k = k_r x`, `ω_m = N_m ẋ` (`docs/paper.md` §1), with the
//! current held over each 1 ms step (one-sample delay, as in the paper's analysis).

use super::*;
use proptest::prelude::*;

struct Plant {
    x: f32,
    v: f32,
}

fn simulate(
    kind: ForceController,
    ms: usize,
    reference: impl Fn(f32) -> f32,
    disturbance: impl Fn(f32) -> f32,
) -> std::vec::Vec<(f32, f32)> {
    let cfg = Config::default();
    let ctl = ForceParams::from_config(&cfg);
    let mut st = ForceState::new(ForceController::PdMDob);
    st.select(&ctl, kind, 0.0);
    st.reset(&ctl, 0.0);
    let (m, b, k) = (
        cfg.drivetrain.reflected_mass_kg,
        cfg.drivetrain.reflected_damping_ns_per_m,
        cfg.elastomer.stiffness_n_per_m,
    );
    let n = cfg.force_per_amp();
    let nm = cfg.drivetrain.reduction_rad_per_m;
    let mut p = Plant { x: 0.0, v: 0.0 };
    let mut out = std::vec::Vec::new();
    let sub = 50;
    let dt = 1.0e-3 / sub as f32;
    for step in 0..ms {
        let t = step as f32 * 1.0e-3;
        let f_k = k * p.x;
        let o = ctl.step(
            &mut st,
            &ForceInput {
                reference_n: reference(t),
                feed_forward_n: 0.0,
                measured_n: f_k,
                motor_velocity_rad_s: nm * p.v,
                current_limit_a: 31.0,
                ..ForceInput::default()
            },
        );
        out.push((t, f_k));
        let d = disturbance(t);
        for _ in 0..sub {
            let a = (n * o.i_q_ref_a + d - b * p.v - k * p.x) / m;
            p.v += a * dt;
            p.x += p.v * dt;
        }
    }
    out
}

fn last(trace: &[(f32, f32)]) -> f32 {
    trace.last().map(|&(_, f)| f).unwrap_or(f32::NAN)
}

#[test]
fn pd_m_tracks_a_step_and_keeps_the_analytic_offset_under_disturbance() {
    // No disturbance: (K_p+1) F_r = (K_p+1) F_k at DC, zero steady error.
    let tr = simulate(ForceController::PdM, 1500, |_| 1000.0, |_| 0.0);
    assert!((last(&tr) - 1000.0).abs() < 1.0, "{}", last(&tr));
    // Constant disturbance d on the motor force: error d/(K_p+1).
    let tr = simulate(ForceController::PdM, 1500, |_| 1000.0, |_| 500.0);
    assert!(
        (last(&tr) - (1000.0 + 500.0 / 5.0)).abs() < 1.0,
        "{}",
        last(&tr)
    );
}

#[test]
fn pid_m_removes_a_constant_disturbance() {
    let tr = simulate(ForceController::PidM, 3000, |_| 1000.0, |_| 500.0);
    assert!((last(&tr) - 1000.0).abs() < 2.0, "{}", last(&tr));
}

#[test]
fn dob_cancels_a_constant_disturbance() {
    let tr = simulate(ForceController::PdMDob, 1500, |_| 1000.0, |_| 500.0);
    assert!((last(&tr) - 1000.0).abs() < 1.0, "{}", last(&tr));
}

#[test]
fn dob_attenuates_a_slow_disturbance_far_below_pd_m() {
    let dist = |t: f32| 800.0 * (crate::fastmath::TAU * 1.0 * t).sin();
    let err = |kind| {
        let tr = simulate(kind, 3000, |_| 0.0, dist);
        tr.iter()
            .skip(1000)
            .map(|&(_, f)| f.abs())
            .fold(0.0_f32, f32::max)
    };
    let pd = err(ForceController::PdM);
    let dob = err(ForceController::PdMDob);
    // PD_m: 800/(K_p+1) = 160 N; DOB with Q at 60 Hz rejects 1 Hz by roughly (1/60)·2ζ.
    assert!((pd - 160.0).abs() < 10.0, "pd {pd}");
    assert!(dob < 0.1 * pd, "dob {dob} vs pd {pd}");
}

#[test]
fn pd_f_is_stable_and_tracks() {
    let tr = simulate(ForceController::PdF, 2000, |_| 800.0, |_| 0.0);
    assert!((last(&tr) - 800.0).abs() < 2.0, "{}", last(&tr));
    assert!(tr.iter().all(|&(_, f)| f.abs() < 3000.0));
}

#[test]
fn dob_leaves_the_nominal_step_response_close_to_pd_m() {
    let a = simulate(ForceController::PdM, 300, |_| 500.0, |_| 0.0);
    let b = simulate(ForceController::PdMDob, 300, |_| 500.0, |_| 0.0);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.1 - y.1).abs())
        .fold(0.0_f32, f32::max);
    // The DOB's nominal model has no loop delay; the paper's e^{-Ts} makes the two differ a
    // little during the transient (well under a quarter of the step).
    assert!(worst < 125.0, "worst {worst}");
}

#[test]
fn dob_filters_have_unit_dc_gain() {
    let d = dob::Dob::new(&Config::default()).unwrap();
    let (q, qp) = d.filters();
    assert!((q.dc_gain() - 1.0).abs() < 1e-4);
    assert!((qp.dc_gain() - 1.0).abs() < 1e-3, "{}", qp.dc_gain());
}

#[test]
fn pd_f_derivative_gain_is_normalised() {
    let c = Config::default();
    let p = ForceParams::from_config(&c);
    assert!((p.kd_f() - 15.0 * 3316.0 / 5.5e6).abs() < 1e-7);
}

#[test]
fn saturation_limits_current_and_force() {
    let c = Config::default();
    let ctl = ForceParams::from_config(&c);
    let mut st = ForceState::new(c.force.controller);
    for kind in [
        ForceController::PdF,
        ForceController::PdM,
        ForceController::PidM,
        ForceController::PdMDob,
    ] {
        st.select(&ctl, kind, 0.0);
        for _ in 0..100 {
            let o = ctl.step(
                &mut st,
                &ForceInput {
                    reference_n: 1e9,
                    feed_forward_n: 0.0,
                    measured_n: 0.0,
                    motor_velocity_rad_s: 0.0,
                    current_limit_a: 10.0,
                    ..ForceInput::default()
                },
            );
            assert!(o.i_q_ref_a.abs() <= 10.0 + 1e-4);
            assert!(o.saturated);
        }
    }
}

#[test]
fn the_ceiling_bounds_are_applied_and_count_as_saturation() {
    let cfg = Config::default();
    let ctl = ForceParams::from_config(&cfg);
    let mut st = ForceState::new(cfg.force.controller);
    st.select(&ctl, ForceController::PidM, 0.0);
    let bounds = ceiling::MotorForceBounds {
        min_n: -200.0,
        max_n: 150.0,
    };
    for _ in 0..50 {
        let o = ctl.step(
            &mut st,
            &ForceInput {
                reference_n: 3000.0,
                measured_n: 0.0,
                current_limit_a: 31.0,
                bounds,
                ..ForceInput::default()
            },
        );
        assert!((o.motor_force_n - 150.0).abs() < 1e-2, "{o:?}");
        assert!(o.saturated);
    }
    // The integrator did not wind up behind the bound: released, u starts from the PD part.
    let o = ctl.step(
        &mut st,
        &ForceInput {
            reference_n: 0.0,
            measured_n: 0.0,
            current_limit_a: 31.0,
            ..ForceInput::default()
        },
    );
    assert!(o.motor_force_n.abs() < 1.0, "{o:?}");
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -1.0e4_f32..1.0e4,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => proptest::num::f32::ANY,
    ]
}

proptest! {
    #[test]
    fn outputs_stay_finite_and_bounded(
        kind in 0u8..4,
        inputs in proptest::collection::vec((any_f32(), any_f32(), any_f32(), any_f32(), any_f32()), 1..200)
    ) {
        let c = Config::default();
        let ctl = ForceParams::from_config(&c);
        let mut st = ForceState::new(c.force.controller);
        let kind = [ForceController::PdF, ForceController::PdM, ForceController::PidM, ForceController::PdMDob][kind as usize % 4];
        st.select(&ctl, kind, 0.0);
        for (r, ff, m, w, lim) in inputs {
            let o = ctl.step(&mut st, &ForceInput { reference_n: r, feed_forward_n: ff, measured_n: m, motor_velocity_rad_s: w, current_limit_a: lim, ..ForceInput::default() });
            prop_assert!(o.i_q_ref_a.is_finite() && o.motor_force_n.is_finite() && o.disturbance_n.is_finite());
            prop_assert!(o.motor_force_n.abs() <= c.force.force_max_n + 1e-2);
            let lim_ok = if lim.is_finite() { lim.abs().min(1e3) } else if lim.is_nan() { 0.0 } else { 1e3 };
            prop_assert!(o.i_q_ref_a.abs() <= lim_ok + 1e-3);
        }
    }
}
