//! The run against a small motor model of its own (αβ RL circuit, back-EMF, a rotor with
//! inertia, viscous and Coulomb friction, an encoder with a power-up angle, a direction and a
//! count), independent of the simulator.

use super::*;

/// A motor on the bench with its output free.
struct Bench {
    r: f32,
    l: f32,
    psi: f32,
    j: f32,
    b: f32,
    coulomb: f32,
    /// Restoring torque per radian of rotor angle (a loaded output), N·m/rad.
    spring: f32,
    theta_m: f32,
    theta0: f32,
    omega: f32,
    i: Vec2,
    reversed: bool,
    cpr: f32,
    open_phase: Option<usize>,
    /// Voltage applied one period after it was commanded (the PWM update).
    pending: Vec2,
}

impl Bench {
    fn new(theta0: f32, reversed: bool) -> Self {
        Self {
            r: 0.515,
            l: 0.102e-3,
            psi: 0.0448 / 1.5,
            j: 3.8e-5,
            b: 0.002,
            coulomb: 0.005,
            spring: 0.0,
            theta_m: theta0,
            theta0,
            omega: 0.0,
            i: Vec2::default(),
            reversed,
            cpr: 2048.0,
            open_phase: None,
            pending: Vec2::default(),
        }
    }

    fn counts(&self) -> i32 {
        let c = fastmath::floor((self.theta_m - self.theta0) * self.cpr / fastmath::TAU) as i32;
        if self.reversed {
            -c
        } else {
            c
        }
    }

    /// The true electrical offset of the encoder (its zero at the power-up angle), turns.
    fn offset_turns(&self) -> f32 {
        let t = self.theta0 / fastmath::TAU;
        t - fastmath::floor(t)
    }

    fn step(&mut self, v: Vec2, dt: f32) {
        let v_now = self.pending;
        self.pending = v;
        let (s, c) = fastmath::sin_cos(self.theta_m);
        let e = Vec2 {
            x: -self.psi * self.omega * s,
            y: self.psi * self.omega * c,
        };
        let k = fastmath::exp(-self.r * dt / self.l);
        let ss = Vec2 {
            x: (v_now.x - e.x) / self.r,
            y: (v_now.y - e.y) / self.r,
        };
        self.i = Vec2 {
            x: ss.x + (self.i.x - ss.x) * k,
            y: ss.y + (self.i.y - ss.y) * k,
        };
        if let Some(p) = self.open_phase {
            let (us, uc) = fastmath::sin_cos_turns(p as f32 / 3.0);
            let along = self.i.x * uc + self.i.y * us;
            self.i.x -= along * uc;
            self.i.y -= along * us;
        }
        let torque = 1.5 * self.psi * (self.i.y * c - self.i.x * s);
        let friction = self.coulomb * (self.omega * 200.0).clamp(-1.0, 1.0);
        let load = self.spring * (self.theta_m - self.theta0);
        self.omega += (torque - self.b * self.omega - friction - load) / self.j * dt;
        self.theta_m += self.omega * dt;
    }
}

fn run(config: &Config, bench: &mut Bench) -> Outcome {
    let mut run = Commissioner::new(config, 25.0);
    let dt = 1.0 / config.rates.current_loop_hz as f32;
    for _ in 0..400_000 {
        match run.step(bench.i, bench.counts(), 0, 48.0) {
            Outcome::Drive(v) => bench.step(v, dt),
            done => return done,
        }
    }
    panic!("the run did not end");
}

fn wrap_deg(turns: f32) -> f32 {
    (turns - fastmath::floor(turns + 0.5)) * 360.0
}

#[test]
fn recovers_resistance_inductance_direction_and_offset() {
    let c = Config::default();
    for (k, &(theta0, reversed)) in [(0.3, false), (2.1, true), (4.0, false), (5.9, true)]
        .iter()
        .enumerate()
    {
        let mut b = Bench::new(theta0, reversed);
        // R and L apart from the configuration's data-sheet values.
        b.r *= 1.0 + 0.15 * (k as f32 - 1.5) / 1.5;
        b.l *= 1.0 - 0.12 * (k as f32 - 1.5) / 1.5;
        let Outcome::Done(r) = run(&c, &mut b) else {
            panic!("case {k} failed");
        };
        let r_err = r.resistance_ph_ph_ohm / (2.0 * b.r) - 1.0;
        let l_err = r.inductance_ph_ph_h / (2.0 * b.l) - 1.0;
        let off_err = wrap_deg(r.electrical_offset_rad / fastmath::TAU - b.offset_turns());
        assert!(r_err.abs() < 0.01, "case {k}: R error {r_err}");
        assert!(l_err.abs() < 0.03, "case {k}: L error {l_err}");
        assert!(off_err.abs() < 1.0, "case {k}: offset error {off_err} deg");
        assert_eq!(r.encoder_reversed, reversed, "case {k}");
        // Two static holds, each anywhere in the Coulomb band: ±asin(τ_c / k_τ I) = ±1.06°,
        // 6 counts, plus one count of quantisation at each end: up to 14 counts apart.
        let counted = r.counts_per_turn.unsigned_abs() as i32;
        assert!((counted - 2048).abs() <= 14, "case {k}: {counted} counts");
        assert_eq!(r.counts_per_turn < 0, reversed, "case {k}");
        let w = fastmath::TAU * c.current.bandwidth_hz;
        assert!((r.kp_v_per_a - b.l * w).abs() < 0.03 * b.l * w);
        assert!((r.ki_v_per_as - b.r * w).abs() < 0.01 * b.r * w);
    }
}

#[test]
fn the_results_drive_the_current_loop_at_the_true_angle() {
    // With the measured offset and direction, the firmware's electrical angle is the rotor's.
    let c = Config::default();
    let mut b = Bench::new(1.234, true);
    let Outcome::Done(r) = run(&c, &mut b) else {
        panic!("failed");
    };
    let cfg = r.apply(&c);
    let foc = crate::foc::CurrentController::new(&cfg);
    for step in 0..50 {
        b.theta_m += 0.37;
        let enc = foc.electrical_turns(b.counts());
        let truth = b.theta_m / fastmath::TAU;
        let err = wrap_deg(enc - truth);
        assert!(err.abs() < 1.0, "step {step}: {err} deg");
    }
}

#[test]
fn an_open_phase_is_detected_on_its_axis() {
    let c = Config::default();
    for p in 0..3 {
        let mut b = Bench::new(0.7, false);
        b.open_phase = Some(p);
        assert_eq!(
            run(&c, &mut b),
            Outcome::Failed(FaultCode::CommissionPhaseOpen),
            "phase {p}"
        );
    }
}

#[test]
fn a_wrong_counts_per_revolution_setting_is_detected() {
    let mut c = Config::default();
    c.motor.encoder_counts_per_rev = 4096;
    let mut b = Bench::new(0.7, false);
    assert_eq!(
        run(&c, &mut b),
        Outcome::Failed(FaultCode::CommissionEncoder)
    );
    // A dead encoder counts nothing.
    let c = Config::default();
    let mut b = Bench::new(0.7, false);
    b.cpr = 0.0;
    assert_eq!(
        run(&c, &mut b),
        Outcome::Failed(FaultCode::CommissionEncoder)
    );
}

#[test]
fn a_rotor_that_cannot_follow_is_refused() {
    // A loaded output: 0.3 N·m per radian holds the rotor within a fraction of a turn.
    let c = Config::default();
    let mut b = Bench::new(0.7, false);
    b.spring = 0.3;
    let out = run(&c, &mut b);
    assert!(
        matches!(
            out,
            Outcome::Failed(FaultCode::CommissionEncoder | FaultCode::CommissionMotion)
        ),
        "{out:?}"
    );
}

#[test]
fn the_timeout_bounds_the_run() {
    let mut c = Config::default();
    c.commissioning.timeout_s = 1.0;
    let mut b = Bench::new(0.7, false);
    assert_eq!(
        run(&c, &mut b),
        Outcome::Failed(FaultCode::CommissionTimeout)
    );
}

#[test]
fn a_resistance_out_of_its_range_is_refused() {
    let c = Config::default();
    let mut b = Bench::new(0.7, false);
    b.r = 0.2; // 0.4 Ω phase to phase, below the 0.515 Ω bound
    b.l = 0.2 * 0.102e-3 / 0.515;
    assert_eq!(
        run(&c, &mut b),
        Outcome::Failed(FaultCode::CommissionResistance)
    );
}

#[test]
fn inductance_inverts_the_ripple_of_an_rl_circuit() {
    // Simulate ±V on an RL circuit exactly and recover L.
    let (r, l, v, t) = (0.515_f32, 0.102e-3_f32, 2.0_f32, 50e-6_f32);
    let k = fastmath::exp(-r * t / l);
    let mut i = 0.0_f32;
    let mut last = 0.0;
    let mut sum = 0.0;
    let n = 400;
    for step in 0..(n + 100) {
        let sign = if step % 2 == 0 { 1.0 } else { -1.0 };
        if step >= 100 {
            sum += sign * (i - last);
        }
        last = i;
        let ss = sign * v / r;
        i = ss + (i - ss) * k;
    }
    let pp = sum.abs() / n as f32;
    let got = inductance(r, pp, v, t).unwrap();
    assert!((got / l - 1.0).abs() < 1e-3, "{got}");
    assert_eq!(inductance(r, 0.0, v, t), None);
    assert_eq!(inductance(r, 2.0 * v / r, v, t), None);
    assert_eq!(inductance(r, f32::NAN, v, t), None);
}

#[test]
fn progress_rises_to_done() {
    let c = Config::default();
    let mut run_ = Commissioner::new(&c, 25.0);
    let mut b = Bench::new(0.1, false);
    let dt = 1.0 / c.rates.current_loop_hz as f32;
    let mut last = 0;
    let mut steps = [false; 4];
    loop {
        let (step, pct) = run_.progress();
        assert!(pct >= last && pct <= 99);
        last = pct;
        steps[step.number().min(3) as usize] = true;
        match run_.step(b.i, b.counts(), 0, 48.0) {
            Outcome::Drive(v) => b.step(v, dt),
            Outcome::Done(_) => break,
            Outcome::Failed(f) => panic!("{f:?}"),
        }
    }
    assert!(last >= 95, "{last}");
    assert_eq!(steps, [false, true, true, true]);
}
