//! `vlca sim`: serve simulated actuators on the virtual bus, paced to the wall clock.

use anyhow::Result;
use clap::{Args, ValueEnum};
use vlca_host::error::exit;
use vlca_host::serve::{self, ServeOptions, SimKind, SimSetup};
use vlca_host::transport::{iceoryx, BusSpec};
use vlca_sim::scheduler::process_instance_seed;

use super::{print_json, Ctx};

/// What to simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Model {
    /// The two-DOF leg: ankle = node 1, knee = node 2, payload at the hip.
    Leg,
    /// One actuator with its output blocked.
    Actuator,
    /// One raw, uncommissioned actuator with its output free (`vlca calibrate` it first).
    Bringup,
}

/// Arguments of `vlca sim`.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// What to simulate.
    #[arg(long, value_enum, default_value = "leg")]
    pub model: Model,
    /// Payload at the hip, kg (leg only; the paper uses 10, 23 and 32.5).
    #[arg(long, default_value_t = 10.0)]
    pub payload_kg: f64,
    /// Liquid cooling off (the pump stopped).
    #[arg(long)]
    pub no_cooling: bool,
    /// Elastomer: `paper` (identified linear model) or a material (spring-steel, pu90a,
    /// silicone70a-reinforced, buna-n90a, viton75a, pu80a, epdm80a, silicone90a: the names of
    /// `vlca_sim::Material::name`, also Python's).
    #[arg(long, default_value = "paper")]
    pub material: String,
    /// Node id of the single actuator.
    #[arg(long, default_value_t = 1)]
    pub node: u8,
    /// Seed of the sensor noise and of the plant's draw of the simulator's spread. It decides the
    /// physics, not the boards' identity: each `vlca sim` process draws its own heartbeat
    /// instance nonces, so two of them with one seed and node id show up as a duplicate in
    /// `vlca scan`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulate the nominal plant the firmware assumes: no spread of the thermal network and
    /// current sense (docs/sim.md, "Spread").
    #[arg(long)]
    pub ideal: bool,
    /// Stop after this many simulated seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

impl SimArgs {
    /// The setup these arguments describe.
    pub fn setup(&self) -> Result<SimSetup, vlca_host::HostError> {
        vlca_host::client::node_id(self.node)?;
        if !(self.speed > 0.0 && self.speed.is_finite()) {
            return Err(vlca_host::HostError::Input("--speed must be > 0".into()));
        }
        Ok(SimSetup {
            kind: match self.model {
                Model::Leg => SimKind::Leg {
                    payload_kg: self.payload_kg,
                },
                Model::Actuator => SimKind::Actuator { node_id: self.node },
                Model::Bringup => SimKind::Bringup { node_id: self.node },
            },
            cooling: !self.no_cooling,
            material: serve::parse_material(&self.material)?,
            seed: self.seed,
            ideal: self.ideal,
            instance_seed: Some(process_instance_seed()),
        })
    }
}

fn announced_bus(spec: &BusSpec) -> String {
    match spec {
        BusSpec::Iceoryx2 { .. } => format!("{spec} (prefix {})", iceoryx::prefix()),
        other => other.to_string(),
    }
}

/// Runs `vlca sim`.
pub fn run(ctx: &Ctx, a: SimArgs) -> Result<i32> {
    let setup = a.setup()?;
    let mut sim = serve::build(&setup)?;
    let mut bus = vlca_host::transport::open_serving(&ctx.bus)?;
    let nodes = sim.node_ids();
    if !ctx.json {
        eprintln!(
            "vlca sim: serving {:?} (nodes {:?}) on {} at {}x real time{}",
            a.model,
            nodes,
            announced_bus(&ctx.bus),
            a.speed,
            if a.duration.is_none() {
                "; Ctrl-C to stop"
            } else {
                ""
            }
        );
    }
    let opts = ServeOptions {
        speed: a.speed,
        duration_s: a.duration,
        ..ServeOptions::default()
    };
    let stats = serve::serve(sim.as_mut(), bus.as_mut(), &opts, &ctx.stop, |_| {})?;
    if ctx.json {
        let mut v = serde_json::to_value(&stats)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("bus".into(), ctx.bus.to_string().into());
            if matches!(ctx.bus, BusSpec::Iceoryx2 { .. }) {
                o.insert("prefix".into(), iceoryx::prefix().into());
            }
        }
        print_json(&v);
    } else {
        eprintln!(
            "served {:.2} s: {} frames in, {} frames out, {} dropped (senders that outran the bus), \
             max lag {:.1} ms, peak winding {:?} degC",
            stats.sim_time_s,
            stats.frames_in,
            stats.frames_out,
            stats.frames_dropped,
            stats.max_lag_s * 1e3,
            stats
                .peak_winding_c
                .iter()
                .map(|t| (t * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    Ok(exit::OK)
}
