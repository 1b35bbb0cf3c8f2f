//! Throughput: simulated seconds per wall second, with the firmware in the loop.
//!
//! `cargo bench -p vlca-sim --bench throughput` prints, in one run:
//! - one actuator (20 kHz current loop, 1 kHz force loop, blocked output, 500 N force setpoints
//!   streamed through the protocol at 1 kHz);
//! - the two-DOF leg with both nodes and the host OSC loop (10 kg, 1.7 Hz up-down);
//! - a plain RK4 integrating the same linear plant (RL winding + blocked second-order
//!   mechanics) at the same 50 µs step, and the ratio;
//! - where one actuator tick's time goes (each part timed alone).
//!
//! Goals (docs/sim.md "Throughput"): at least 200x real time for one actuator, 50x for the leg.

use std::hint::black_box;
use std::time::Instant;
use vlca_firmware::Instant as FwInstant;
use vlca_leg::osc::{OscGains, Trajectory};
use vlca_protocol::{encode, Message, NmtCommand, NodeId};
use vlca_sim::actuator::{ActuatorParams, ActuatorPlant};
use vlca_sim::bus::{BusConfig, CanBus};
use vlca_sim::leg_sim::{LegSim, LegSimConfig};
use vlca_sim::scheduler::{firmware_config, NodeSlot, Rates};
use vlca_sim::sensors::SensorParams;
use vlca_sim::thermal::Cooling;
use vlca_sim::{ActuatorSim, ActuatorSimConfig};

/// CPU time of this thread, s (from /proc/thread-self/schedstat; None where unavailable).
fn cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Wall and CPU clocks started together.
struct Clock {
    wall: Instant,
    cpu: Option<f64>,
}

impl Clock {
    fn start() -> Self {
        Self {
            wall: Instant::now(),
            cpu: cpu_s(),
        }
    }
    /// (simulated s per wall s, simulated s per CPU s).
    fn rates(&self, sim_s: f64) -> (f64, f64) {
        let wall = self.wall.elapsed().as_secs_f64();
        let cpu = match (self.cpu, cpu_s()) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => wall,
        };
        (sim_s / wall, sim_s / cpu)
    }
}

fn actuator_rate(sim_s: f64) -> (f64, f64) {
    let mut sim = ActuatorSim::new(ActuatorSimConfig::default()).expect("sim");
    let node = NodeId::actuator(1).expect("id");
    let enable = encode(node, &Message::Nmt(NmtCommand::Enable), false).expect("enc");
    let set = encode(
        node,
        &Message::ForceSetpoint {
            force_n: 500.0,
            ff_n: 0.0,
        },
        false,
    )
    .expect("enc");
    sim.send(enable).expect("send");
    let clock = Clock::start();
    let mut k = 0u64;
    while sim.time_s() < sim_s {
        k += 1;
        sim.step_until(k as f64 * 1e-3);
        sim.send(set).expect("send");
        while sim.recv().is_some() {}
    }
    let r = clock.rates(sim_s);
    let f = sim.state().elastomer_force_n;
    assert!((f - 500.0).abs() < 50.0, "the loop must be closed: {f} N");
    r
}

fn leg_rate(sim_s: f64) -> (f64, f64) {
    let mut sim = LegSim::new(LegSimConfig::default()).expect("leg");
    let h = sim.osc_for(
        Trajectory::up_down(nalgebra::Vector2::new(0.0, 0.62), 0.3, 1.7),
        OscGains::tracking(),
    );
    sim.set_host_osc(Some(h));
    sim.enable_nodes().expect("enable");
    let clock = Clock::start();
    let mut k = 0u64;
    while sim.time_s() < sim_s {
        k += 1;
        sim.step_until(k as f64 * 1e-3);
        while sim.recv().is_some() {}
    }
    clock.rates(sim_s)
}

/// RK4 on x = [i_q, x_m, v_m]: L di/dt = v - R i - ψ N v_m; M dv/dt = η k N i - B v - k_r x.
fn rk4_rate(sim_s: f64) -> (f64, f64) {
    let (r, l, psi, n) = (0.515, 0.102e-3, 0.0448 / 1.5, 3316.0);
    let (m, b, k, fpa) = (419.1, 22_199.0, 5.5e6, 133.7);
    let f = |s: [f64; 3], u: f64| -> [f64; 3] {
        [
            (u - r * s[0] - psi * n * s[2]) / l,
            s[2],
            (fpa * s[0] - b * s[2] - k * s[1]) / m,
        ]
    };
    let dt = 5e-5;
    let steps = (sim_s / dt) as usize;
    let mut s = [0.0; 3];
    let clock = Clock::start();
    for i in 0..steps {
        let u = 2.0 * (i as f64 * dt * 60.0).sin();
        let k1 = f(s, u);
        let k2 = f([0, 1, 2].map(|j| s[j] + 0.5 * dt * k1[j]), u);
        let k3 = f([0, 1, 2].map(|j| s[j] + 0.5 * dt * k2[j]), u);
        let k4 = f([0, 1, 2].map(|j| s[j] + dt * k3[j]), u);
        for j in 0..3 {
            s[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        black_box(&s);
    }
    clock.rates(sim_s)
}

/// CPU ns per call (wall where the CPU clock is unavailable).
fn ns_per(n: usize, mut f: impl FnMut(usize)) -> f64 {
    let clock = Clock::start();
    for i in 0..n {
        f(i);
    }
    let (_, per_cpu_s) = clock.rates(1.0);
    1e9 / per_cpu_s / n as f64
}

fn breakdown() {
    // Long enough (about 0.1 s each) for the CPU clock's accounting granularity.
    let n = 2_000_000;
    let rates = Rates::default();
    let mut plant = ActuatorPlant::new(ActuatorParams::default(), Cooling::on());
    let p_plant = ns_per(n, |_| plant.step(5e-5, 48.0));
    let mut slot = NodeSlot::new(firmware_config(1, rates), SensorParams::default(), 1, 1);
    let snap = plant.snapshot(48.0, None);
    // Enable the node so that current_step runs the FOC (not the disabled shortcut).
    let mut bus = CanBus::new(BusConfig::default(), 2);
    let node = NodeId::actuator(1).expect("id");
    let enable = encode(node, &Message::Nmt(NmtCommand::Enable), false).expect("enc");
    slot.rx_isr(FwInstant::from_micros(0), &enable, &mut bus);
    for i in 0..2000u64 {
        slot.current_isr(FwInstant::from_micros(i * 50), snap);
        if i % 20 == 0 {
            slot.force_isr(FwInstant::from_micros(i * 50), &mut bus);
        }
    }
    let i_q = encode(node, &Message::CurrentSetpoint { i_q_a: 2.0 }, false).expect("enc");
    slot.rx_isr(FwInstant::from_micros(100_000), &i_q, &mut bus);
    let mut sensors = vlca_sim::sensors::Sensors::new(SensorParams::default(), 1, 1);
    let p_sens = ns_per(n, |_| {
        sensors.record(snap);
        black_box(sensors.current_sample());
    });
    let p_cur = ns_per(n, |i| {
        black_box(slot.current_isr(FwInstant::from_micros(100_000 + i as u64 * 50), snap));
    });
    let mut bus = CanBus::new(BusConfig::default(), 2);
    let p_force = ns_per(n / 20, |i| {
        slot.force_isr(FwInstant::from_micros(200_000 + i as u64 * 1000), &mut bus);
        bus.advance(i as u64 * 1_000_000 + 1_000_000, |d| {
            black_box(d);
        });
    });
    let tick = 1e9 / 20_000.0;
    let per_tick_force = p_force / 20.0;
    let total = p_plant + p_cur + per_tick_force;
    println!("where one actuator tick goes (each part timed alone, node enabled, CPU ns per 50 us tick):");
    println!(
        "  plant step (motor, bridge, drivetrain, elastomer, thermal): {p_plant:7.1} ns ({:4.1} %)",
        100.0 * p_plant / total
    );
    println!(
        "  current ISR (sensors {p_sens:.1} ns + Node::current_step):  {p_cur:7.1} ns ({:4.1} %)",
        100.0 * p_cur / total
    );
    println!("  force ISR + telemetry on the bus, per tick:               {per_tick_force:7.1} ns ({:4.1} %)", 100.0 * per_tick_force / total);
    println!(
        "  sum {total:.1} ns -> at most {:.0}x real time for one actuator",
        tick / total
    );
}

/// Runs of each measurement: the machines are shared, so one run says little.
const REPEATS: usize = 5;

/// Median, lowest and highest of a set of rates.
#[derive(Clone, Copy, Debug)]
struct Spread3 {
    median: f64,
    low: f64,
    high: f64,
}

impl std::fmt::Display for Spread3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:7.1} [{:.1}..{:.1}]", self.median, self.low, self.high)
    }
}

/// Wall-clock and CPU rates of a repeated run.
struct Rates2 {
    wall: Spread3,
    cpu: Spread3,
}

fn spread_of(mut v: Vec<f64>) -> Spread3 {
    v.sort_by(f64::total_cmp);
    Spread3 {
        median: v[v.len() / 2],
        low: v[0],
        high: v[v.len() - 1],
    }
}

/// [`REPEATS`] runs of `run` (wall rate, CPU rate).
fn repeated(mut run: impl FnMut() -> (f64, f64)) -> Rates2 {
    let runs: Vec<(f64, f64)> = (0..REPEATS).map(|_| run()).collect();
    Rates2 {
        wall: spread_of(runs.iter().map(|r| r.0).collect()),
        cpu: spread_of(runs.iter().map(|r| r.1).collect()),
    }
}

fn main() {
    // `-- profile-actuator` / `-- profile-leg`: one long run for a profiler (perf record).
    if std::env::args().any(|a| a == "profile-actuator") {
        println!("{:?}", actuator_rate(100.0));
        return;
    }
    if std::env::args().any(|a| a == "profile-leg") {
        println!("{:?}", leg_rate(30.0));
        return;
    }
    println!("simulated seconds per second: wall clock, and per CPU second of this thread");
    println!("(the two differ when other processes share the cores); median of {REPEATS} runs");
    println!("with the lowest and highest in brackets, each run 0.1 to 0.2 s of wall time");
    let a = repeated(|| actuator_rate(40.0));
    println!(
        "one actuator, firmware in the loop: {} x wall, {} x CPU (goal 200)",
        a.wall, a.cpu
    );
    let l = repeated(|| leg_rate(12.0));
    println!(
        "two-DOF leg, 2 nodes + OSC:         {} x wall, {} x CPU (goal 50)",
        l.wall, l.cpu
    );
    let r = repeated(|| rk4_rate(240.0));
    println!(
        "plain RK4, same linear plant:       {} x wall, {} x CPU",
        r.wall, r.cpu
    );
    for (name, r) in [("actuator", &a), ("leg", &l), ("rk4", &r)] {
        vlca_analysis::bench::report(&format!("{name}_cpu"), r.cpu.median);
        vlca_analysis::bench::report(&format!("{name}_wall"), r.wall.median);
    }
    println!(
        "ratio actuator / RK4 baseline (CPU medians): {:8.4}",
        a.cpu.median / r.cpu.median
    );
    println!(
        "ratio leg / RK4 baseline (CPU medians):      {:8.4}",
        l.cpu.median / r.cpu.median
    );
    breakdown();
}
