//! One VLCA: inverter, motor, drivetrain, elastomer and thermal network, stepped together.
//!
//! Chain (screw axis, `+x` = screw extends, the convention of docs/sim.md, "Sign convention and chain"):
//!
//! ```text
//! motor side (x_m = θ_m / N_m, mass M)  --[elastomer k_r, b_r]--  output (x_o)
//! x_r = x_m - x_o    F_k = elastomer force on the output (positive = compressed, pushes +x)
//! ```
//!
//! The output is held fixed ([`Output::Blocked`], identification), is a free mass
//! ([`Output::FreeMass`]), or is driven by the leg through its linkage ([`Output::External`]),
//! in which case its position and speed are set each step by the owner. The load cell reads the
//! force the elastomer transmits to the output.

use crate::drivetrain::DrivetrainParams;
use crate::elastomer::{Elastomer, ElastomerParams};
use crate::inverter::{BridgeOutput, Inverter, InverterParams};
use crate::motor::{abc_to_dq_sc, dq_to_abc_sc, Motor, MotorParams};
use crate::sensors::Snapshot;
use crate::thermal::{Cooling, Thermal, ThermalParams};
use vlca_firmware::PhaseDuties;

/// What the actuator's output is attached to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Output {
    /// Output fixed (the paper's identification and peak-force tests).
    Blocked,
    /// A free mass on the output (m ≥ 1 kg so the elastomer mode stays resolved at 20 kHz).
    FreeMass {
        /// Mass, kg.
        mass_kg: f64,
        /// Viscous damping to ground, N·s/m.
        damping_ns_per_m: f64,
        /// Moment arm used to report a joint angle `x_o / arm` on the joint encoder, m.
        arm_m: f64,
    },
    /// Driven by a mechanism (the leg): the owner sets position and speed every step.
    External,
}

/// A hammer striking the screw end (the load cell) along `-x`, into the actuator (the paper's
/// impact test, `docs/paper.md` §5). Contact is a linear spring that only pushes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hammer {
    /// Hammer mass, kg.
    pub mass_kg: f64,
    /// Contact stiffness of hammer face and load cell, N/m.
    pub contact_n_per_m: f64,
    /// Hammer position on the screw axis, m (contact while it is below the screw end).
    pub pos_m: f64,
    /// Hammer speed, m/s (negative = towards the actuator).
    pub vel_m_s: f64,
}

impl Hammer {
    /// A hammer of `mass_kg` arriving at `speed_m_s` just touching a screw end at `screw_m`.
    pub fn strike(mass_kg: f64, speed_m_s: f64, contact_n_per_m: f64, screw_m: f64) -> Self {
        Self {
            mass_kg,
            contact_n_per_m,
            pos_m: screw_m,
            vel_m_s: -speed_m_s.abs(),
        }
    }
}

/// Parameters of one actuator plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorParams {
    /// Motor.
    pub motor: MotorParams,
    /// Bridge.
    pub inverter: InverterParams,
    /// Drivetrain.
    pub drivetrain: DrivetrainParams,
    /// Elastomer.
    pub elastomer: ElastomerParams,
    /// Thermal network.
    pub thermal: ThermalParams,
    /// Output attachment.
    pub output: Output,
}

impl Default for ActuatorParams {
    fn default() -> Self {
        Self {
            motor: MotorParams::default(),
            inverter: InverterParams::default(),
            drivetrain: DrivetrainParams::default(),
            elastomer: ElastomerParams::paper_linear(),
            thermal: ThermalParams::default(),
            output: Output::Blocked,
        }
    }
}

/// True state of an actuator, for assertions and telemetry comparisons.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorState {
    /// Motor angle, rad.
    pub motor_pos_rad: f64,
    /// Motor speed, rad/s.
    pub motor_vel_rad_s: f64,
    /// d-axis current, A.
    pub i_d_a: f64,
    /// q-axis current, A.
    pub i_q_a: f64,
    /// Motor torque, N·m.
    pub motor_torque_nm: f64,
    /// Elastomer deflection x_r, m.
    pub deflection_m: f64,
    /// Elastomer force on the output, N.
    pub elastomer_force_n: f64,
    /// The part of [`Self::elastomer_force_n`] that the elastomer's rate-independent hysteresis
    /// (its slip elements, docs/sim.md "Elastomer") holds, N: it depends on the deflection's
    /// history, so no static model of the firmware's can know it (0 without slip elements).
    pub elastomer_slip_force_n: f64,
    /// Load-cell force, N: the force through the output (= the elastomer force), or the
    /// hammer's contact force while a [`Hammer`] is set (the load cell sits at the screw end).
    pub load_cell_n: f64,
    /// Force the actuator puts on its ground link, N (the elastomer force: with a stiff
    /// `ElastomerParams::linear` it is the rigid mounting of the impact test).
    pub ground_force_n: f64,
    /// Output position x_o, m.
    pub output_pos_m: f64,
    /// Output speed, m/s.
    pub output_vel_m_s: f64,
    /// Winding temperature, °C.
    pub winding_c: f64,
    /// Housing temperature, °C.
    pub housing_c: f64,
    /// Coolant temperature, °C.
    pub coolant_c: f64,
    /// Highest winding temperature so far, °C.
    pub peak_winding_c: f64,
    /// Copper loss, W.
    pub copper_loss_w: f64,
    /// Electrical power into the motor terminals, W.
    pub electrical_power_w: f64,
    /// Mechanical power at the output (F_k · ẋ_o), W.
    pub output_power_w: f64,
    /// Current drawn from the DC bus, A.
    pub bus_current_a: f64,
}

/// The actuator plant.
#[derive(Clone, Debug)]
pub struct ActuatorPlant {
    /// Parameters.
    pub params: ActuatorParams,
    motor: Motor,
    inverter: Inverter,
    elastomer: Elastomer,
    /// Thermal network (public so tests can fail the pump).
    pub thermal: Thermal,
    n_m: f64,
    inv_mass: f64,
    theta_m: f64,
    omega_m: f64,
    x_o: f64,
    v_o: f64,
    f_k: f64,
    /// External force on a free-mass output, N (push, hammer).
    pub external_force_n: f64,
    /// A hammer in flight or in contact with the screw end (see [`Hammer`]).
    pub hammer: Option<Hammer>,
    hammer_contact_n: f64,
    duties: PhaseDuties,
    loss_acc_j: f64,
    loss_acc_s: f64,
    thermal_dt_s: f64,
    last_bus_a: f64,
    last_elec_w: f64,
    i_abc: [f64; 3],
    /// (sin, cos) of the electrical angle, refreshed whenever θ_m changes.
    sc: (f64, f64),
    /// The magnets' electrical angle at θ_m = 0, the power-up position where the incremental
    /// encoder starts counting, rad ([`ActuatorPlant::set_electrical_phase`]).
    electrical_phase_rad: f64,
    /// A phase left unconnected (0, 1, 2 = a, b, c; fault injection): no current flows in it.
    pub open_phase: Option<usize>,
}

impl ActuatorPlant {
    /// A plant at rest, everything at ambient.
    pub fn new(params: ActuatorParams, cooling: Cooling) -> Self {
        let n_m = params.drivetrain.n_m_rad_per_m();
        Self {
            motor: Motor::new(params.motor),
            inverter: Inverter::new(params.inverter),
            elastomer: Elastomer::new(params.elastomer),
            thermal: Thermal::new(params.thermal, cooling),
            n_m,
            inv_mass: 1.0 / params.drivetrain.reflected_mass_kg(),
            params,
            theta_m: 0.0,
            omega_m: 0.0,
            x_o: 0.0,
            v_o: 0.0,
            f_k: 0.0,
            external_force_n: 0.0,
            hammer: None,
            hammer_contact_n: 0.0,
            duties: PhaseDuties::default(),
            loss_acc_j: 0.0,
            loss_acc_s: 0.0,
            thermal_dt_s: 1e-3,
            last_bus_a: 0.0,
            last_elec_w: 0.0,
            i_abc: [0.0; 3],
            sc: (0.0, 1.0),
            electrical_phase_rad: 0.0,
            open_phase: None,
        }
    }

    /// Sets where the magnets are at power-up: the electrical angle at θ_m = 0, where the
    /// motor encoder's count starts (a board's random rotor angle, docs/sim.md "Bring-up").
    pub fn set_electrical_phase(&mut self, rad: f64) {
        self.electrical_phase_rad = rad;
        self.refresh_angle();
    }

    /// The electrical angle at θ_m = 0, rad.
    pub fn electrical_phase_rad(&self) -> f64 {
        self.electrical_phase_rad
    }

    /// Replaces the output attachment mid-run, keeping the output where it is (the output
    /// freed for commissioning, then bolted to the test stand).
    pub fn set_output_attachment(&mut self, output: Output) {
        self.params.output = output;
        self.v_o = 0.0;
    }

    /// An open phase: the current component along that phase's axis cannot flow (with one
    /// phase open the other two carry the same current in series, which is the component
    /// orthogonal to the open phase's axis).
    fn constrain_open_phase(&mut self) {
        let Some(p) = self.open_phase.filter(|p| *p < 3) else {
            return;
        };
        let s = self.motor.state;
        let (sn, cs) = self.sc;
        let (a, b) = (s.i_d_a * cs - s.i_q_a * sn, s.i_d_a * sn + s.i_q_a * cs);
        let (us, uc) = (std::f64::consts::TAU * p as f64 / 3.0).sin_cos();
        let along = a * uc + b * us;
        let (a, b) = (a - along * uc, b - along * us);
        self.motor.state.i_d_a = a * cs + b * sn;
        self.motor.state.i_q_a = -a * sn + b * cs;
    }

    /// Sets the duties the bridge applies from the next step on.
    pub fn set_duties(&mut self, d: PhaseDuties) {
        self.duties = d;
    }

    /// Imposes the output position and speed ([`Output::External`]).
    pub fn set_output(&mut self, x_o_m: f64, v_o_m_s: f64) {
        self.x_o = x_o_m;
        self.v_o = v_o_m_s;
    }

    /// Places the motor so that the elastomer deflection is `x_r` with the output where it is
    /// (initial conditions, e.g. a preloaded leg at rest).
    /// The elastomer's slip elements come to rest there (a preload held long enough leaves no
    /// hysteresis memory).
    pub fn set_deflection(&mut self, x_r_m: f64) {
        self.theta_m = (self.x_o + x_r_m) * self.n_m;
        self.refresh_angle();
        self.elastomer.settle_at(x_r_m);
    }

    fn refresh_angle(&mut self) {
        self.sc = self.theta_e().sin_cos();
    }

    /// Replaces the elastomer's parameters mid-run, keeping its relaxation and set states
    /// (fault injection: a failing elastomer whose stiffness drops).
    /// Slip elements added where there were none start at rest at the present deflection.
    pub fn set_elastomer_params(&mut self, params: ElastomerParams) {
        let had_slip = !self.params.elastomer.slip.is_none();
        self.elastomer.set_params(params);
        self.params.elastomer = params;
        if !had_slip {
            self.elastomer.settle_at(self.theta_m / self.n_m - self.x_o);
        }
    }

    /// Elastomer force on the output from the last step, N.
    pub fn elastomer_force_n(&self) -> f64 {
        self.f_k
    }

    /// Current drawn from the bus in the last step, A.
    pub fn bus_current_a(&self) -> f64 {
        self.last_bus_a
    }

    /// Advances the plant by `dt_s` at bus voltage `bus_v`.
    pub fn step(&mut self, dt_s: f64, bus_v: f64) {
        // Bridge and motor (electrical).
        let s = self.motor.state;
        self.i_abc = {
            let (a, b, c) = dq_to_abc_sc(s.i_d_a, s.i_q_a, self.sc);
            [a, b, c]
        };
        let d = [
            f64::from(self.duties.a),
            f64::from(self.duties.b),
            f64::from(self.duties.c),
        ];
        let temp_c = self.thermal.state.winding_c;
        if self.duties.active_short {
            // All three low sides on, no switching (so no dead-time error): the phase
            // voltages are zero, the back-EMF drives the short-circuit current through the
            // winding, which brakes the rotor in its own resistance, and the bus sees nothing.
            self.motor.step(dt_s, 0.0, 0.0, self.omega_m, temp_c);
            self.last_bus_a = 0.0;
            self.last_elec_w = 0.0;
        } else if self.duties.enabled {
            let out: BridgeOutput = self.inverter.output(d, true, self.i_abc, bus_v);
            let (v_d, v_q) = abc_to_dq_sc(out.v_abc[0], out.v_abc[1], out.v_abc[2], self.sc);
            let before = self.motor.state;
            self.motor.step(dt_s, v_d, v_q, self.omega_m, temp_c);
            self.constrain_open_phase();
            self.last_bus_a = Inverter::bus_current_a(out.v_abc, self.i_abc, bus_v);
            self.last_elec_w = 1.5 * (v_d * before.i_d_a + v_q * before.i_q_a);
        } else {
            // Bridge off: the six freewheeling diodes form a rectifier. Below the bus the
            // winding current dies within a few L/R (0.2 ms) and is dropped at once; above it
            // the rectifier clamps the q-axis to the bus (V_bus/√3 phase amplitude) and the
            // back-EMF drives current into the bus.
            let e = self.motor.back_emf_v(self.omega_m);
            let v_lim = bus_v / 3f64.sqrt();
            if e.abs() <= v_lim {
                self.motor.state.i_d_a = 0.0;
                self.motor.state.i_q_a = 0.0;
                self.last_bus_a = 0.0;
                self.last_elec_w = 0.0;
            } else {
                let v_q = e.signum() * v_lim;
                let before = self.motor.state;
                self.motor.step(dt_s, 0.0, v_q, self.omega_m, temp_c);
                // Diodes block reverse current.
                if self.motor.state.i_q_a * e > 0.0 {
                    self.motor.state.i_q_a = 0.0;
                }
                self.motor.state.i_d_a = 0.0;
                let p = 1.5 * v_q * before.i_q_a;
                self.last_elec_w = p;
                self.last_bus_a = if bus_v > 1e-9 { p / bus_v } else { 0.0 };
            }
        }

        let tau = self.motor.torque_nm();
        self.step_mechanics(dt_s, tau);

        // Thermal at 1 kHz with the mean loss.
        self.loss_acc_j += self.motor.copper_loss_w(temp_c) * dt_s;
        self.loss_acc_s += dt_s;
        if self.loss_acc_s >= self.thermal_dt_s - 1e-12 {
            let p = self.loss_acc_j / self.loss_acc_s;
            self.thermal.step(self.loss_acc_s, p);
            self.loss_acc_j = 0.0;
            self.loss_acc_s = 0.0;
        }
    }

    /// Screw-axis mechanics, elastomer and output over `dt_s` with motor torque `tau`
    /// (semi-implicit Euler).
    fn step_mechanics(&mut self, dt_s: f64, tau: f64) {
        let v_m = self.omega_m / self.n_m;
        let x_m = self.theta_m / self.n_m;
        let x_r = x_m - self.x_o;
        let v_r = v_m - self.v_o;
        let f_k = self.elastomer.force_n(x_r, v_r);
        let f_drive = self.params.drivetrain.drive_force_n(tau, v_m);
        // Hammer on the screw end: contact force pushes the motor side towards -x.
        let mut f_hammer = 0.0;
        if let Some(h) = self.hammer.as_mut() {
            let pen = x_m - h.pos_m;
            f_hammer = if pen > 0.0 {
                h.contact_n_per_m * pen
            } else {
                0.0
            };
            h.vel_m_s += f_hammer / h.mass_kg * dt_s;
            h.pos_m += h.vel_m_s * dt_s;
        }
        self.hammer_contact_n = f_hammer;
        let a_m = (f_drive - f_k - f_hammer) * self.inv_mass;
        let v_m_new = v_m + a_m * dt_s;
        self.omega_m = v_m_new * self.n_m;
        self.theta_m += self.omega_m * dt_s;
        self.refresh_angle();
        if let Output::FreeMass {
            mass_kg,
            damping_ns_per_m,
            ..
        } = self.params.output
        {
            let a_o = (f_k - damping_ns_per_m * self.v_o + self.external_force_n) / mass_kg;
            self.v_o += a_o * dt_s;
            self.x_o += self.v_o * dt_s;
        }
        self.f_k = f_k;
        self.elastomer
            .step(dt_s, self.theta_m / self.n_m - self.x_o);
    }

    fn theta_e(&self) -> f64 {
        self.theta_m * f64::from(self.params.motor.pole_pairs) + self.electrical_phase_rad
    }

    /// Joint angle the joint encoder would read, rad (0 when blocked).
    fn joint_angle_rad(&self) -> f64 {
        match self.params.output {
            Output::FreeMass { arm_m, .. } if arm_m > 0.0 => self.x_o / arm_m,
            _ => 0.0,
        }
    }

    /// What the sensors see now; `joint_rad` overrides the joint angle (the leg).
    pub fn snapshot(&self, bus_v: f64, joint_rad: Option<f64>) -> Snapshot {
        let s = self.motor.state;
        let (a, b, c) = dq_to_abc_sc(s.i_d_a, s.i_q_a, self.sc);
        Snapshot {
            motor_pos_rad: self.theta_m,
            i_abc_a: [a, b, c],
            bus_v,
            deflection_m: self.theta_m / self.n_m - self.x_o,
            joint_pos_rad: joint_rad.unwrap_or_else(|| self.joint_angle_rad()),
            load_cell_n: self.load_cell_n(),
            housing_c: self.thermal.state.housing_c,
            electrical_rad: self.theta_e(),
            stator_ntc_c: self.thermal.state.stator_ntc_c,
        }
    }

    fn load_cell_n(&self) -> f64 {
        if self.hammer.is_some() {
            self.hammer_contact_n
        } else {
            self.f_k
        }
    }

    /// The true state.
    pub fn state(&self) -> ActuatorState {
        let s = self.motor.state;
        let t = self.thermal.state;
        ActuatorState {
            motor_pos_rad: self.theta_m,
            motor_vel_rad_s: self.omega_m,
            i_d_a: s.i_d_a,
            i_q_a: s.i_q_a,
            motor_torque_nm: self.motor.torque_nm(),
            deflection_m: self.theta_m / self.n_m - self.x_o,
            elastomer_force_n: self.f_k,
            elastomer_slip_force_n: self
                .elastomer
                .slip_force_n(self.theta_m / self.n_m - self.x_o),
            load_cell_n: self.load_cell_n(),
            ground_force_n: self.f_k,
            output_pos_m: self.x_o,
            output_vel_m_s: self.v_o,
            winding_c: t.winding_c,
            housing_c: t.housing_c,
            coolant_c: t.coolant_c,
            peak_winding_c: self.thermal.peak_winding_c,
            copper_loss_w: self.motor.copper_loss_w(t.winding_c),
            electrical_power_w: self.last_elec_w,
            output_power_w: self.f_k * self.v_o,
            bus_current_a: self.last_bus_a,
        }
    }

    /// Overrides the q- and d-axis currents (open-loop plant tests that bypass the bridge).
    pub fn force_currents(&mut self, i_d_a: f64, i_q_a: f64) {
        self.motor.state.i_d_a = i_d_a;
        self.motor.state.i_q_a = i_q_a;
    }

    /// Advances only the mechanics and heat with the currents imposed (no bridge), for
    /// current-driven identification (`i_q` is held over the step).
    pub fn step_current_driven(&mut self, dt_s: f64, i_q_a: f64) {
        self.force_currents(0.0, i_q_a);
        let tau = self.motor.torque_nm();
        self.step_mechanics(dt_s, tau);
    }
}
