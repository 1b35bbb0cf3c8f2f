//! `vlca bridge zenoh`: the actuators as a ROS 2 node over Zenoh, in the wire format of
//! rmw_zenoh on ROS 2 Jazzy (docs/ros2.md). Feature `zenoh`.
//!
//! [`Bridge`] is the Zenoh side only: one peer session, the node's and each endpoint's
//! liveliness token, the state publishers and, when commands are allowed, one command
//! subscriber whose latest sample it keeps with its arrival time. The bus side (the session of
//! `vlca stream`: confirmed enable, liveness, the pacer) is the CLI's, so that commands from
//! ROS reach the nodes exactly as `vlca stream`'s do.

pub mod wire;

use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use zenoh::Wait;

use crate::error::{HostError, Result};
use wire::{Entity, NodeInfo};

/// How the bridge's Zenoh peer joins the network.
#[derive(Clone, Debug)]
pub struct ZenohOptions {
    /// Endpoints to listen on (`tcp/127.0.0.1:0`).
    pub listen: Vec<String>,
    /// Endpoints to connect to (the local `rmw_zenohd` router is `tcp/127.0.0.1:7447`).
    pub connect: Vec<String>,
    /// Multicast scouting (off by default, as rmw_zenoh's peer configuration has it).
    pub multicast_scouting: bool,
}

/// True when `endpoint` (`tcp/HOST:PORT`) names a loopback address.
pub fn is_loopback(endpoint: &str) -> bool {
    let Some(rest) = endpoint.strip_prefix("tcp/") else {
        return false;
    };
    // Drop the port and any `#` or `?` metadata.
    let rest = rest.split(['#', '?']).next().unwrap_or("");
    let Some((host, _port)) = rest.rsplit_once(':') else {
        return false;
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

impl ZenohOptions {
    /// Refuses what the bridge cannot do safely or at all (exit 2): an endpoint that is not
    /// TCP (this build has only the TCP transport) and, when `commands` are accepted, any
    /// endpoint off loopback or multicast scouting: this build has no mTLS or access control
    /// to authenticate a commanding peer, so commands are taken only from this machine.
    pub fn check(&self, commands: bool) -> Result<()> {
        for e in self.listen.iter().chain(&self.connect) {
            if !e.starts_with("tcp/") {
                return Err(HostError::Input(format!(
                    "endpoint {e}: this build of the bridge speaks only tcp/HOST:PORT"
                )));
            }
            if commands && !is_loopback(e) {
                return Err(HostError::Input(format!(
                    "--allow-commands takes commands from loopback peers only (endpoint {e} is \
                     not loopback): this build has no mTLS or access control to authenticate \
                     a remote peer (docs/ros2.md, \"Safety\")"
                )));
            }
        }
        if commands && self.multicast_scouting {
            return Err(HostError::Input(
                "--allow-commands refuses --multicast-scouting: peers found on the network \
                 would be unauthenticated (docs/ros2.md, \"Safety\")"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The Zenoh configuration: peer mode, these endpoints, multicast scouting as asked.
    fn config(&self) -> Result<zenoh::Config> {
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let json = format!(
            "{{mode: \"peer\", listen: {{endpoints: {}}}, connect: {{endpoints: {}}}, \
             scouting: {{multicast: {{enabled: {}}}}}}}",
            list(&self.listen),
            list(&self.connect),
            self.multicast_scouting
        );
        zenoh::Config::from_json5(&json)
            .map_err(|e| HostError::Input(format!("zenoh configuration: {e}")))
    }
}

/// A command sample as it arrived.
#[derive(Clone, Debug)]
pub struct Command {
    /// One value per joint, in the bridge's joint order.
    pub values: Vec<f64>,
    /// When it arrived.
    pub at: Instant,
}

/// The latest command and the count of samples refused, shared with Zenoh's callback.
#[derive(Default)]
struct Inbox {
    latest: Option<Command>,
    rejected: u64,
    last_error: Option<String>,
}

/// One publisher with its sequence counter and GID.
struct Pub {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    _token: zenoh::liveliness::LivelinessToken,
}

impl Pub {
    fn put(&mut self, payload: Vec<u8>, stamp_ns: u64) -> Result<()> {
        self.sequence += 1;
        let att = wire::attachment(self.sequence, stamp_ns as i64, &self.gid);
        self.publisher
            .put(payload)
            .attachment(att)
            .wait()
            .map_err(|e| HostError::Check(format!("zenoh put: {e}")))
    }
}

/// The ROS 2 topics the bridge uses, as fully qualified names.
#[derive(Clone, Debug)]
pub struct Topics {
    /// `sensor_msgs/msg/JointState`.
    pub joint_states: String,
    /// `control_msgs/msg/DynamicJointState`.
    pub dynamic_joint_states: String,
    /// `std_msgs/msg/Float64MultiArray` of the control mode, when commands are accepted.
    pub commands: Option<String>,
}

/// The Zenoh side of `vlca bridge zenoh`.
pub struct Bridge {
    session: zenoh::Session,
    joint_states: Pub,
    dynamic: Pub,
    inbox: Arc<Mutex<Inbox>>,
    joints: usize,
    _node_token: zenoh::liveliness::LivelinessToken,
    _sub: Option<(
        zenoh::pubsub::Subscriber<()>,
        zenoh::liveliness::LivelinessToken,
    )>,
    /// The node's identity in the graph.
    pub node: NodeInfo,
}

fn zerr(what: &str) -> impl Fn(zenoh::Error) -> HostError + '_ {
    move |e| HostError::Check(format!("zenoh: {what}: {e}"))
}

impl Bridge {
    /// Opens the Zenoh peer and declares node `name` in `namespace` on `domain`: its token,
    /// the two state publishers and, with `topics.commands`, the command subscriber, which
    /// takes arrays of `joints` values only.
    pub fn open(
        opts: &ZenohOptions,
        domain: u32,
        namespace: &str,
        name: &str,
        topics: &Topics,
        joints: usize,
    ) -> Result<Self> {
        let session = zenoh::open(opts.config()?)
            .wait()
            .map_err(zerr("open the session"))?;
        let node = NodeInfo {
            domain,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: namespace.to_string(),
            name: name.to_string(),
        };
        let node_token = session
            .liveliness()
            .declare_token(wire::node_token(&node))
            .wait()
            .map_err(zerr("declare the node token"))?;
        let declare_pub = |eid: u32, topic: &str, ty: &str| -> Result<Pub> {
            let hash = wire::type_hash(ty)
                .ok_or_else(|| HostError::Check(format!("no type description of {ty}")))?;
            let key = wire::topic_keyexpr(domain, topic, ty, &hash);
            let publisher = session
                .declare_publisher(key)
                .wait()
                .map_err(zerr("declare a publisher"))?;
            let token = session
                .liveliness()
                .declare_token(wire::endpoint_token(
                    &node,
                    eid,
                    Entity::Publisher,
                    topic,
                    ty,
                    &hash,
                ))
                .wait()
                .map_err(zerr("declare a publisher token"))?;
            Ok(Pub {
                publisher,
                gid: wire::gid(&node.zid, eid),
                sequence: 0,
                _token: token,
            })
        };
        let joint_states = declare_pub(1, &topics.joint_states, "sensor_msgs/msg/JointState")?;
        let dynamic = declare_pub(
            2,
            &topics.dynamic_joint_states,
            "control_msgs/msg/DynamicJointState",
        )?;
        let inbox = Arc::new(Mutex::new(Inbox::default()));
        let sub = match &topics.commands {
            None => None,
            Some(topic) => {
                let ty = "std_msgs/msg/Float64MultiArray";
                let hash = wire::type_hash(ty)
                    .ok_or_else(|| HostError::Check(format!("no type description of {ty}")))?;
                let key = wire::topic_keyexpr(domain, topic, ty, &hash);
                let inbox2 = Arc::clone(&inbox);
                let subscriber = session
                    .declare_subscriber(key)
                    .callback(move |sample| {
                        let bytes = sample.payload().to_bytes();
                        let parsed = wire::from_cdr::<wire::Float64MultiArray>(&bytes);
                        let Ok(mut inbox) = inbox2.lock() else {
                            return;
                        };
                        match parsed {
                            Ok(m) => {
                                let start = (m.layout.data_offset as usize).min(m.data.len());
                                let values = m.data[start..].to_vec();
                                if values.len() == joints && values.iter().all(|v| v.is_finite()) {
                                    inbox.latest = Some(Command {
                                        values,
                                        at: Instant::now(),
                                    });
                                } else {
                                    inbox.rejected += 1;
                                    inbox.last_error = Some(format!(
                                        "{} values (finite ones for {joints} joints expected)",
                                        values.len()
                                    ));
                                }
                            }
                            Err(e) => {
                                inbox.rejected += 1;
                                inbox.last_error = Some(e.to_string());
                            }
                        }
                    })
                    .wait()
                    .map_err(zerr("declare the command subscriber"))?;
                let token = session
                    .liveliness()
                    .declare_token(wire::endpoint_token(
                        &node,
                        3,
                        Entity::Subscription,
                        topic,
                        ty,
                        &hash,
                    ))
                    .wait()
                    .map_err(zerr("declare the subscriber token"))?;
                Some((subscriber, token))
            }
        };
        Ok(Self {
            session,
            joint_states,
            dynamic,
            inbox,
            joints,
            _node_token: node_token,
            _sub: sub,
            node,
        })
    }

    /// The number of joints a command must carry.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Publishes one `sensor_msgs/msg/JointState`.
    pub fn publish_joint_state(&mut self, m: &wire::JointState, stamp_ns: u64) -> Result<()> {
        let b = wire::to_cdr(m).map_err(|e| HostError::Check(e.to_string()))?;
        self.joint_states.put(b, stamp_ns)
    }

    /// Publishes one `control_msgs/msg/DynamicJointState`.
    pub fn publish_dynamic(&mut self, m: &wire::DynamicJointState, stamp_ns: u64) -> Result<()> {
        let b = wire::to_cdr(m).map_err(|e| HostError::Check(e.to_string()))?;
        self.dynamic.put(b, stamp_ns)
    }

    /// The latest accepted command, if any.
    pub fn latest_command(&self) -> Option<Command> {
        self.inbox.lock().ok().and_then(|i| i.latest.clone())
    }

    /// Command samples refused so far (wrong length, not finite, not CDR), and the last
    /// reason.
    pub fn rejected(&self) -> (u64, Option<String>) {
        self.inbox
            .lock()
            .map(|i| (i.rejected, i.last_error.clone()))
            .unwrap_or((0, None))
    }

    /// Closes the session (the tokens go with it, so ROS sees the node leave).
    pub fn close(self) -> Result<()> {
        let Bridge { session, .. } = self;
        session.close().wait().map_err(zerr("close"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_endpoints() {
        assert!(is_loopback("tcp/127.0.0.1:7447"));
        assert!(is_loopback("tcp/[::1]:7447"));
        assert!(is_loopback("tcp/localhost:0"));
        assert!(!is_loopback("tcp/0.0.0.0:7447"));
        assert!(!is_loopback("tcp/192.168.1.2:7447"));
        assert!(!is_loopback("udp/127.0.0.1:7447"));
        let o = |l: &str, m: bool| ZenohOptions {
            listen: vec![l.into()],
            connect: vec![],
            multicast_scouting: m,
        };
        assert!(o("tcp/0.0.0.0:7447", false).check(false).is_ok());
        let e = o("tcp/0.0.0.0:7447", false).check(true).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("loopback"), "{e}");
        assert!(o("tcp/127.0.0.1:0", true).check(true).is_err());
        assert!(o("tcp/127.0.0.1:0", false).check(true).is_ok());
        assert!(o("quic/127.0.0.1:0", false).check(false).is_err());
    }
}
