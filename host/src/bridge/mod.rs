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
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use zenoh::Wait;

use crate::error::{HostError, Result};
use wire::{Entity, NodeInfo};

/// The bridge's own certificate and the CA that every peer's certificate must chain to: the
/// TLS links are mutually authenticated (mTLS), so a peer without a certificate from this CA
/// cannot connect, and a connected peer's certificate common name is what the access control
/// of [`ZenohOptions::command_peers`] matches.
#[derive(Clone, Debug)]
pub struct Tls {
    /// The CA certificate (PEM) that signs the bridge's and its peers' certificates.
    pub ca: PathBuf,
    /// The bridge's certificate (PEM), offered on `tls/` listeners and connections.
    pub cert: PathBuf,
    /// The bridge certificate's private key (PEM: PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
}

impl Tls {
    /// The three files together or none: a partial set is a usage error (exit 2), since mTLS
    /// needs the CA to check peers and the certificate and key to be checked by them.
    pub fn from_parts(
        ca: Option<PathBuf>,
        cert: Option<PathBuf>,
        key: Option<PathBuf>,
    ) -> Result<Option<Self>> {
        match (ca, cert, key) {
            (None, None, None) => Ok(None),
            (Some(ca), Some(cert), Some(key)) => Ok(Some(Self { ca, cert, key })),
            _ => Err(HostError::Input(
                "mTLS needs all of --tls-ca, --tls-cert and --tls-key".into(),
            )),
        }
    }

    /// Reads each file and checks it holds the PEM block it should, so that a missing or
    /// wrong file is a clear usage error here rather than a failed listener inside Zenoh.
    pub fn check_files(&self) -> Result<()> {
        let files = [
            ("--tls-ca", &self.ca, "CERTIFICATE-----"),
            ("--tls-cert", &self.cert, "CERTIFICATE-----"),
            ("--tls-key", &self.key, "PRIVATE KEY-----"),
        ];
        for (flag, path, marker) in files {
            let text = std::fs::read_to_string(path).map_err(|e| {
                HostError::Input(format!("{flag} {}: cannot read it: {e}", path.display()))
            })?;
            let pem = text
                .lines()
                .any(|l| l.trim_end().starts_with("-----BEGIN ") && l.trim_end().ends_with(marker));
            if !pem {
                return Err(HostError::Input(format!(
                    "{flag} {}: no PEM block ending in \"{marker}\" in it",
                    path.display()
                )));
            }
        }
        Ok(())
    }
}

/// How the bridge's Zenoh peer joins the network.
#[derive(Clone, Debug)]
pub struct ZenohOptions {
    /// Endpoints to listen on (`tcp/127.0.0.1:0`, or `tls/HOST:PORT` with [`Self::tls`]).
    pub listen: Vec<String>,
    /// Endpoints to connect to (the local `rmw_zenohd` router is `tcp/127.0.0.1:7447`).
    pub connect: Vec<String>,
    /// Multicast scouting (off by default, as rmw_zenoh's peer configuration has it).
    pub multicast_scouting: bool,
    /// mTLS on the `tls/` endpoints: without it only `tcp/` endpoints are allowed.
    pub tls: Option<Tls>,
    /// The certificate common names whose peers may publish on the command topic: Zenoh's
    /// access control denies the command topic to every other peer, on every link.
    pub command_peers: Vec<String>,
}

/// True when `endpoint` (`tcp/HOST:PORT` or `tls/HOST:PORT`) names a loopback address.
pub fn is_loopback(endpoint: &str) -> bool {
    let Some(rest) = endpoint
        .strip_prefix("tcp/")
        .or_else(|| endpoint.strip_prefix("tls/"))
    else {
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

/// The key expression that covers a command topic's data key (`<domain>/<topic>/<type>/<hash>`)
/// and anything else under the topic: what the access control denies to unlisted peers.
pub fn command_acl_keyexpr(command_key: &str) -> String {
    let mut chunks: Vec<&str> = command_key.split('/').collect();
    if chunks.len() > 3 {
        chunks.truncate(chunks.len() - 2);
    }
    format!("{}/**", chunks.join("/"))
}

/// Zenoh's `access_control` block: everything is allowed except `put` and `delete` on the
/// command topic arriving from a peer (ingress), which only the peers whose TLS certificate
/// common name is in `peers` may do. Zenoh takes the first subject that allows, so a listed
/// peer, which matches both subjects, is allowed, and every other one, on any link (TLS with
/// another name, TCP, no certificate), is denied.
pub fn access_control(command_key: &str, peers: &[String]) -> serde_json::Value {
    let key = command_acl_keyexpr(command_key);
    serde_json::json!({
        "enabled": true,
        "default_permission": "allow",
        "rules": [
            {
                "id": "commands_denied",
                "messages": ["put", "delete"],
                "flows": ["ingress"],
                "permission": "deny",
                "key_exprs": [key],
            },
            {
                "id": "commands_allowed",
                "messages": ["put", "delete"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [key],
            },
        ],
        "subjects": [
            { "id": "every_peer" },
            { "id": "command_peers", "cert_common_names": peers },
        ],
        "policies": [
            { "id": "no_commands", "rules": ["commands_denied"], "subjects": ["every_peer"] },
            { "id": "listed_commands", "rules": ["commands_allowed"], "subjects": ["command_peers"] },
        ],
    })
}

impl ZenohOptions {
    /// Refuses what the bridge cannot do safely or at all (exit 2). Endpoints are `tcp/`, or
    /// `tls/` with mTLS configured. With `commands`, a `tcp/` endpoint must be on loopback
    /// (TCP peers are unauthenticated) and multicast scouting is refused; a `tls/` endpoint
    /// off loopback needs mTLS and at least one `--command-peer`, and mTLS with commands
    /// always needs one, since Zenoh's access control then admits only those names.
    pub fn check(&self, commands: bool) -> Result<()> {
        if let Some(t) = &self.tls {
            t.check_files()?;
        }
        for p in &self.command_peers {
            if p.trim().is_empty() || p.trim() != p || p.chars().any(char::is_control) {
                return Err(HostError::Input(format!(
                    "--command-peer {p:?}: a certificate common name, not empty, without \
                     surrounding spaces or control characters"
                )));
            }
        }
        if !self.command_peers.is_empty() {
            if self.tls.is_none() {
                return Err(HostError::Input(
                    "--command-peer names certificate common names: it needs mTLS (--tls-ca, \
                     --tls-cert, --tls-key)"
                        .into(),
                ));
            }
            if !commands {
                return Err(HostError::Input(
                    "--command-peer needs --allow-commands (without it no peer may command)".into(),
                ));
            }
        }
        if commands && self.tls.is_some() && self.command_peers.is_empty() {
            return Err(HostError::Input(
                "--allow-commands with mTLS needs at least one --command-peer CN: Zenoh's \
                 access control takes commands only from the listed certificate common names"
                    .into(),
            ));
        }
        for e in self.listen.iter().chain(&self.connect) {
            let tls = e.starts_with("tls/");
            if !tls && !e.starts_with("tcp/") {
                return Err(HostError::Input(format!(
                    "endpoint {e}: this build of the bridge speaks only tcp/HOST:PORT and \
                     tls/HOST:PORT"
                )));
            }
            if tls && self.tls.is_none() {
                return Err(HostError::Input(format!(
                    "endpoint {e}: a tls/ endpoint needs mTLS (--tls-ca, --tls-cert, --tls-key)"
                )));
            }
            if commands && !tls && !is_loopback(e) {
                return Err(HostError::Input(format!(
                    "--allow-commands takes commands over plain TCP from loopback peers only \
                     (endpoint {e} is not loopback and TCP peers are unauthenticated): off \
                     loopback use a tls/ endpoint with mTLS (--tls-ca, --tls-cert, --tls-key) \
                     and --command-peer (docs/ros2.md, \"Safety\")"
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

    /// How peers are authenticated, for the bridge's summary: whether commands are taken,
    /// and from whom.
    pub fn auth_mode(&self, commands: bool) -> String {
        match (&self.tls, commands) {
            (None, false) => "no authentication (plain TCP), state only".into(),
            (None, true) => {
                "no authentication (plain TCP): commands from loopback peers only".into()
            }
            (Some(_), false) => "mTLS on tls/ endpoints, state only".into(),
            (Some(_), true) => format!(
                "mTLS on tls/ endpoints; Zenoh access control takes commands only from \
                 certificate CN {}",
                self.command_peers.join(", ")
            ),
        }
    }

    /// The Zenoh configuration: peer mode, these endpoints, multicast scouting as asked, the
    /// TLS link with client authentication required and, for `command_key` with command
    /// peers, the access control of [`access_control`].
    pub fn config(&self, command_key: Option<&str>) -> Result<zenoh::Config> {
        let mut v = serde_json::json!({
            "mode": "peer",
            "listen": { "endpoints": self.listen },
            "connect": { "endpoints": self.connect },
            "scouting": { "multicast": { "enabled": self.multicast_scouting } },
        });
        if let Some(t) = &self.tls {
            let path = |p: &PathBuf| p.to_string_lossy().into_owned();
            v["transport"] = serde_json::json!({ "link": { "tls": {
                "root_ca_certificate": path(&t.ca),
                "listen_certificate": path(&t.cert),
                "listen_private_key": path(&t.key),
                "connect_certificate": path(&t.cert),
                "connect_private_key": path(&t.key),
                "enable_mtls": true,
                "verify_name_on_connect": true,
            }}});
        }
        if let (Some(key), false) = (command_key, self.command_peers.is_empty()) {
            v["access_control"] = access_control(key, &self.command_peers);
        }
        zenoh::Config::from_json5(&v.to_string())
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
        let command_key = match &topics.commands {
            None => None,
            Some(topic) => {
                let ty = "std_msgs/msg/Float64MultiArray";
                let hash = wire::type_hash(ty)
                    .ok_or_else(|| HostError::Check(format!("no type description of {ty}")))?;
                Some(wire::topic_keyexpr(domain, topic, ty, &hash))
            }
        };
        let session = zenoh::open(opts.config(command_key.as_deref())?)
            .wait()
            .map_err(|e| {
                if opts.tls.is_some() {
                    // Zenoh loads the certificates when it opens the listeners.
                    HostError::Input(format!(
                        "zenoh: open the session (check the endpoints and the --tls-ca, \
                         --tls-cert, --tls-key files): {e}"
                    ))
                } else {
                    HostError::Check(format!("zenoh: open the session: {e}"))
                }
            })?;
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
                let exact = key.clone();
                let subscriber = session
                    .declare_subscriber(key)
                    .callback(move |sample| {
                        // A put on a wildcard key expression that intersects the command
                        // topic (`0/**`) is not covered by the access control's rule on the
                        // topic: only samples on the topic's own key are commands.
                        if sample.key_expr().as_str() != exact {
                            if let Ok(mut inbox) = inbox2.lock() {
                                inbox.rejected += 1;
                                inbox.last_error = Some(format!(
                                    "key expression {} is not the command topic's",
                                    sample.key_expr()
                                ));
                            }
                            return;
                        }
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

    /// Command samples refused so far (wrong length, not finite, not CDR, a wildcard key),
    /// and the last reason. Samples that Zenoh's access control denies never reach the
    /// bridge and are not counted here.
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
            tls: None,
            command_peers: vec![],
        };
        assert!(o("tcp/0.0.0.0:7447", false).check(false).is_ok());
        let e = o("tcp/0.0.0.0:7447", false).check(true).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("loopback"), "{e}");
        assert!(o("tcp/127.0.0.1:0", true).check(true).is_err());
        assert!(o("tcp/127.0.0.1:0", false).check(true).is_ok());
        assert!(o("quic/127.0.0.1:0", false).check(false).is_err());
    }

    /// PEM-looking files for the option checks (Zenoh is not opened here).
    fn pem_files(tag: &str) -> Tls {
        let dir =
            std::env::temp_dir().join(format!("vlca-bridge-tls-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cert = "-----BEGIN CERTIFICATE-----\nMIIB\n-----END CERTIFICATE-----\n";
        let key = "-----BEGIN PRIVATE KEY-----\nMIIE\n-----END PRIVATE KEY-----\n";
        for (name, text) in [("ca.pem", cert), ("bridge.pem", cert), ("bridge.key", key)] {
            std::fs::write(dir.join(name), text).unwrap();
        }
        Tls {
            ca: dir.join("ca.pem"),
            cert: dir.join("bridge.pem"),
            key: dir.join("bridge.key"),
        }
    }

    fn mtls(listen: &str, tls: Option<Tls>, peers: &[&str]) -> ZenohOptions {
        ZenohOptions {
            listen: vec![listen.into()],
            connect: vec![],
            multicast_scouting: false,
            tls,
            command_peers: peers.iter().map(|p| p.to_string()).collect(),
        }
    }

    fn refused(o: &ZenohOptions, commands: bool, needle: &str) {
        let e = o.check(commands).unwrap_err();
        assert_eq!(e.exit_code(), 2, "{e}");
        assert!(e.to_string().contains(needle), "{needle:?} not in: {e}");
    }

    #[test]
    fn commands_off_loopback_need_mtls_and_a_command_peer() {
        let t = pem_files("ok");
        assert!(is_loopback("tls/127.0.0.1:7448"));
        assert!(!is_loopback("tls/0.0.0.0:7448"));
        // Accepted: mTLS and a listed peer on a tls/ endpoint off loopback.
        let ok = mtls("tls/0.0.0.0:7448", Some(t.clone()), &["operator"]);
        assert!(ok.check(true).is_ok());
        // mTLS for state only, on any endpoint.
        assert!(mtls("tls/0.0.0.0:7448", Some(t.clone()), &[])
            .check(false)
            .is_ok());
        // Plain TCP off loopback with commands stays refused, mTLS or not.
        let mut tcp = ok.clone();
        tcp.connect = vec!["tcp/192.168.1.2:7447".into()];
        refused(&tcp, true, "plain TCP");
        // Loopback TCP beside the TLS listener is fine (the access control covers it).
        let mut lo = ok.clone();
        lo.connect = vec!["tcp/127.0.0.1:7447".into()];
        assert!(lo.check(true).is_ok());
        // tls/ without mTLS configured.
        refused(&mtls("tls/127.0.0.1:0", None, &[]), false, "needs mTLS");
        // mTLS with commands but nobody listed.
        refused(
            &mtls("tls/0.0.0.0:7448", Some(t.clone()), &[]),
            true,
            "--command-peer",
        );
        refused(
            &mtls("tls/127.0.0.1:0", Some(t.clone()), &[]),
            true,
            "--command-peer",
        );
        // --command-peer without mTLS, or without --allow-commands.
        refused(
            &mtls("tcp/127.0.0.1:0", None, &["operator"]),
            true,
            "needs mTLS",
        );
        refused(
            &mtls("tls/0.0.0.0:7448", Some(t.clone()), &["operator"]),
            false,
            "--allow-commands",
        );
        // Names Zenoh would refuse or could never match.
        refused(
            &mtls("tls/0.0.0.0:7448", Some(t.clone()), &[""]),
            true,
            "common name",
        );
        refused(
            &mtls("tls/0.0.0.0:7448", Some(t.clone()), &[" op"]),
            true,
            "common name",
        );
        // Multicast scouting stays refused with commands.
        let mut scout = ok.clone();
        scout.multicast_scouting = true;
        refused(&scout, true, "multicast");
    }

    #[test]
    fn bad_tls_files_are_usage_errors() {
        let t = pem_files("bad");
        assert!(Tls::from_parts(None, None, None).unwrap().is_none());
        let e = Tls::from_parts(Some(t.ca.clone()), Some(t.cert.clone()), None).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let mut missing = t.clone();
        missing.cert = t.cert.with_file_name("absent.pem");
        refused(
            &mtls("tls/0.0.0.0:7448", Some(missing), &["operator"]),
            true,
            "--tls-cert",
        );
        // A certificate where the key should be.
        let mut swapped = t.clone();
        swapped.key = t.cert.clone();
        refused(
            &mtls("tls/0.0.0.0:7448", Some(swapped), &["operator"]),
            true,
            "--tls-key",
        );
        let mut not_pem = t.clone();
        std::fs::write(t.ca.with_file_name("junk.pem"), "not a certificate").unwrap();
        not_pem.ca = t.ca.with_file_name("junk.pem");
        refused(
            &mtls("tls/0.0.0.0:7448", Some(not_pem), &["operator"]),
            true,
            "--tls-ca",
        );
    }

    #[test]
    fn the_access_control_denies_the_command_topic_to_unlisted_peers() {
        let key = "0/vlca/force_commands/std_msgs::msg::dds_::Float64MultiArray_/RIHS01_10";
        assert_eq!(command_acl_keyexpr(key), "0/vlca/force_commands/**");
        let acl = access_control(key, &["operator".into()]);
        assert_eq!(acl["default_permission"], "allow");
        assert_eq!(acl["rules"][0]["permission"], "deny");
        assert_eq!(acl["rules"][0]["flows"][0], "ingress");
        assert_eq!(acl["subjects"][1]["cert_common_names"][0], "operator");
        // Zenoh parses it, with the TLS link configuration.
        let o = mtls("tls/127.0.0.1:0", Some(pem_files("conf")), &["operator"]);
        let c = o.config(Some(key)).unwrap();
        let text = format!("{c}");
        assert!(text.contains("enable_mtls"), "{text}");
        assert!(text.contains("cert_common_names"), "{text}");
        // No access control without command peers.
        let plain = mtls("tcp/127.0.0.1:0", None, &[]);
        assert!(!format!("{}", plain.config(Some(key)).unwrap()).contains("cert_common_names"));
    }
}
