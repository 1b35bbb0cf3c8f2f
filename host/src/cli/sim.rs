//! `vlca sim`: serve simulated actuators on the virtual bus, paced to the wall clock.

use anyhow::Result;
use clap::{Args, ValueEnum};
use vlca_host::error::exit;
use vlca_host::serve::{self, ServeOptions, SimKind, SimSetup};
use vlca_host::transport::{iceoryx, BusSpec};
use vlca_host::HostError;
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
    /// What to simulate (default leg; --buses and --nodes serve actuators).
    #[arg(long, value_enum)]
    pub model: Option<Model>,
    /// Serve this many simulated buses (1..=8) at once, `bus1`..`busN` on `iceoryx2:bus1`..,
    /// each on its own thread and iceoryx2 service; hosts then pass `--bus bus1=iceoryx2:bus1
    /// ...` (printed at the start). A map of named buses (`--bus NAME=SPEC`, `--robot`) is
    /// served the same way without it.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub buses: Option<u8>,
    /// Actuators (outputs blocked) per bus, node ids 1..=N (1..=15; four fit classic CAN at
    /// 1 kHz). With a robot file, its joints say which node ids each bus has.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=15))]
    pub nodes: Option<u8>,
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
    /// Serve boards that take firmware updates over the bus (`vlca flash --bus`), trusting
    /// this Ed25519 public key file (`vlca image keygen`): each actuator gets a simulated
    /// STM32G431 flash (16 KiB active partition) holding a sealed image of version 1.0.0, and
    /// reboots through embassy-boot when an update asks for it. Actuators only.
    #[arg(long, value_name = "PUBKEY")]
    pub update_key: Option<std::path::PathBuf>,
}

impl SimArgs {
    /// The setup these arguments describe.
    pub fn setup(&self) -> Result<SimSetup, vlca_host::HostError> {
        vlca_host::client::node_id(self.node)?;
        if !(self.speed > 0.0 && self.speed.is_finite()) {
            return Err(vlca_host::HostError::Input("--speed must be > 0".into()));
        }
        if self.update_key.is_some()
            && self.nodes.is_none()
            && self.model != Some(Model::Actuator)
            && self.buses.is_none()
        {
            return Err(vlca_host::HostError::Input(
                "--update-key serves updatable actuators: add --nodes N or --model actuator".into(),
            ));
        }
        if self.model == Some(Model::Leg) && (self.buses.is_some() || self.nodes.is_some()) {
            return Err(vlca_host::HostError::Input(
                "--buses and --nodes serve actuators, not the leg (leave out --model leg)".into(),
            ));
        }
        Ok(SimSetup {
            kind: match (self.nodes, self.model.unwrap_or(Model::Leg)) {
                (Some(n), _) => SimKind::Actuators {
                    node_ids: (1..=n).collect(),
                },
                (None, Model::Leg) => SimKind::Leg {
                    payload_kg: self.payload_kg,
                },
                (None, Model::Actuator) => SimKind::Actuator { node_id: self.node },
                (None, Model::Bringup) => SimKind::Bringup { node_id: self.node },
            },
            cooling: !self.no_cooling,
            material: serve::parse_material(&self.material)?,
            seed: self.seed,
            ideal: self.ideal,
            instance_seed: Some(process_instance_seed()),
            update_key: match &self.update_key {
                Some(p) => Some(
                    vlca_host::image_sign::read_public_key(p)
                        .map_err(|e| vlca_host::HostError::file(p, e))?
                        .to_bytes(),
                ),
                None => None,
            },
        })
    }
}

fn announced_bus(spec: &BusSpec) -> String {
    match spec {
        BusSpec::Iceoryx2 { .. } => format!("{spec} (prefix {})", iceoryx::prefix()),
        other => other.to_string(),
    }
}

/// A bus to serve: its name, spec and node ids.
type Served = (String, BusSpec, Vec<u8>);

/// The buses to serve when there are several (or named ones); `None` for the one unnamed bus.
fn plan(ctx: &Ctx, a: &SimArgs) -> Result<Option<Vec<Served>>, HostError> {
    let per_bus: Vec<u8> = (1..=a.nodes.unwrap_or(1)).collect();
    if let Some(n) = a.buses {
        if !ctx.buses.is_single_unnamed() {
            return Err(HostError::Input(
                "--buses names its own buses; with --bus NAME=SPEC or --robot leave it out".into(),
            ));
        }
        return Ok(Some(
            (1..=n)
                .map(|i| {
                    let name = format!("bus{i}");
                    let spec = BusSpec::Iceoryx2 { name: name.clone() };
                    (name, spec, per_bus.clone())
                })
                .collect(),
        ));
    }
    if ctx.buses.is_single_unnamed() {
        return Ok(None);
    }
    let map = &ctx.buses;
    let mut out = Vec::new();
    for (i, b) in map.buses.iter().enumerate() {
        let mut ids: Vec<u8> = map
            .joints
            .iter()
            .filter(|j| j.bus == i)
            .map(|j| j.node.raw())
            .collect();
        if map.joints.is_empty() {
            ids = per_bus.clone();
        }
        if ids.is_empty() {
            continue; // a bus of the robot file without joints: nothing to simulate on it
        }
        ids.sort_unstable();
        out.push((map.label(i).to_string(), b.spec.clone(), ids));
    }
    Ok(Some(out))
}

/// Serves several buses at once, one thread each, every one paced to the wall clock.
fn run_buses(ctx: &Ctx, a: &SimArgs, plan: Vec<Served>) -> Result<i32> {
    if a.model == Some(Model::Leg) {
        return Err(HostError::Input(
            "several buses serve actuators, not the leg (leave out --model leg)".into(),
        )
        .into());
    }
    let base = a.setup()?;
    let opts = ServeOptions {
        speed: a.speed,
        duration_s: a.duration,
        ..ServeOptions::default()
    };
    let instance = process_instance_seed();
    if !ctx.json {
        eprintln!(
            "vlca sim: serving {} buses (prefix {}) at {}x real time{}",
            plan.len(),
            iceoryx::prefix(),
            a.speed,
            if a.duration.is_none() {
                "; Ctrl-C to stop"
            } else {
                ""
            }
        );
        for (name, spec, ids) in &plan {
            eprintln!("  {name} = {spec}: actuators {ids:?}");
        }
        let args: Vec<String> = plan
            .iter()
            .map(|(n, spec, _)| format!("--bus {n}={spec}"))
            .collect();
        eprintln!("  hosts: vlca {} ...", args.join(" "));
    }
    let results: Vec<Result<vlca_host::serve::ServeStats, HostError>> = std::thread::scope(|sc| {
        let handles: Vec<_> = plan
            .iter()
            .enumerate()
            .map(|(i, (_, spec, ids))| {
                let setup = vlca_host::serve::SimSetup {
                    kind: SimKind::Actuators {
                        node_ids: ids.clone(),
                    },
                    // Each bus its own draw of the spread and its own board nonces.
                    seed: base.seed.wrapping_add(1000 * i as u64),
                    instance_seed: Some(instance.wrapping_add(i as u64)),
                    ..base.clone()
                };
                let stop = ctx.stop.clone();
                sc.spawn(move || {
                    let r = (|| {
                        let mut sim = serve::build(&setup)?;
                        let mut bus = vlca_host::transport::open_serving(spec)?;
                        serve::serve(sim.as_mut(), bus.as_mut(), &opts, &stop, |_| {})
                    })();
                    if r.is_err() {
                        // One bus failing ends the others: a robot runs whole or not at all.
                        stop.store(true, std::sync::atomic::Ordering::SeqCst);
                    }
                    r
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(HostError::Sim("a bus's thread failed".into())))
            })
            .collect()
    });
    let mut out = Vec::new();
    for ((name, spec, ids), r) in plan.iter().zip(results) {
        let stats = r.map_err(|e| e.on_bus(Some(name)))?;
        if !ctx.json {
            eprintln!(
                "{name}: served {:.2} s: {} frames in, {} frames out, {} dropped, max lag {:.1} ms",
                stats.sim_time_s,
                stats.frames_in,
                stats.frames_out,
                stats.frames_dropped,
                stats.max_lag_s * 1e3
            );
        }
        let mut v = serde_json::to_value(&stats)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("name".into(), name.clone().into());
            o.insert("bus".into(), spec.to_string().into());
            o.insert("nodes".into(), ids.clone().into());
        }
        out.push(v);
    }
    if ctx.json {
        print_json(&serde_json::json!({"prefix": iceoryx::prefix(), "buses": out}));
    }
    Ok(exit::OK)
}

/// Runs `vlca sim`.
pub fn run(ctx: &Ctx, a: SimArgs) -> Result<i32> {
    if let Some(plan) = plan(ctx, &a)? {
        return run_buses(ctx, &a, plan);
    }
    let setup = a.setup()?;
    let mut sim = serve::build(&setup)?;
    let mut bus = vlca_host::transport::open_serving(&ctx.bus)?;
    let nodes = sim.node_ids();
    if !ctx.json {
        eprintln!(
            "vlca sim: serving {} (nodes {:?}) on {} at {}x real time{}",
            match setup.kind {
                SimKind::Actuators { .. } => "actuators".to_string(),
                _ => format!("{:?}", a.model.unwrap_or(Model::Leg)),
            },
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
