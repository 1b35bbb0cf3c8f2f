//! A live Foxglove view of the bus: a WebSocket server (the Foxglove SDK, subprotocol
//! `foxglove.sdk.v1`) that carries the channels and JSON schemas of our MCAP recordings
//! ([`crate::record`]), so that a layout built on a recording works live, and maps the nodes'
//! parameter tables to Foxglove's parameters (docs/host.md, "Live in Foxglove").
//!
//! - Channels: `/vlca/frames`, `/vlca/node<N>/<Message>`, `/vlca/node<N>/TelemetrySnapshot`
//!   (under `/vlca/<bus>/` on a named bus), created as their first frame arrives, with the
//!   schemas [`crate::record::frame_schema`], [`crate::record::message_schema`] and
//!   [`crate::record::snapshot_schema`]. A message is encoded only while a client subscribes.
//! - Parameters: `/vlca/node<N>/<parameter>` (`/vlca/<bus>/node<N>/<parameter>`), one per
//!   entry of the protocol's table for every node seen on the bus. A get is a `ParamRead` to the
//!   node; a set is a `ParamWrite`, which the node checks as it checks `vlca param set`'s (range,
//!   read-only, not while enabled): its refusal reaches the client as an error status (with the
//!   text of `vlca param set`'s), and the set's answer leaves that parameter out. Sets are
//!   refused unless [`LiveOptions::allow_writes`]; the server never offers client publishing.
//! - Binding: loopback only, unless [`LiveOptions::bind_any`] ([`check_addr`]).
//!
//! The server's handler threads never touch the bus: requests are queued to the command's loop,
//! which owns the transports and calls [`Live::frame`] for every frame and [`Live::poll`] between
//! frames.
//!
//! ```no_run
//! use vlca_host::foxglove::{check_addr, Live, LiveOptions};
//! let addr = check_addr("127.0.0.1:8765", false).unwrap();
//! let live = Live::start(&LiveOptions { addr, allow_writes: false, bind_any: false }, &[None]).unwrap();
//! println!("{}", live.url());
//! ```

use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use foxglove::websocket::{
    AnyClient, GetParametersResponder, Parameter, ParameterHandler, ParameterValue,
    SetParametersResponder,
};
use foxglove::{
    Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use serde_json::{json, Value};
use vlca_protocol::schema::MessageDef;
use vlca_protocol::{decode, encode, CanFrame, Message, NodeId, ParamId, ParamStatus, PARAMS};

use crate::client::{TelemetryBook, ANSWER_TIMEOUT};
use crate::error::{HostError, Result};
use crate::record::{
    bus_topic, frame_schema, message_json, message_schema, snapshot_json, snapshot_schema,
};
use crate::transport::TransportError;

/// How the live server is set up.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    /// The address to listen on (port 0: any free port).
    pub addr: SocketAddr,
    /// Accept parameter writes (`--foxglove-allow-writes`); otherwise every set is refused.
    pub allow_writes: bool,
    /// Whether `addr` may be beyond loopback (`--foxglove-bind-any`).
    pub bind_any: bool,
}

/// Parses `--foxglove ADDR` (`IP:PORT`, `[IPv6]:PORT` or `localhost:PORT`) and refuses an
/// address beyond loopback unless `bind_any`: the live view reads every node's parameters and,
/// with writes on, changes them, so it is not offered to the network by accident. Both errors
/// are [`HostError::Input`] (exit 2).
pub fn check_addr(text: &str, bind_any: bool) -> Result<SocketAddr> {
    let addr = match text.strip_prefix("localhost:") {
        Some(port) => port
            .parse::<u16>()
            .ok()
            .map(|p| SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), p)),
        None => text.parse::<SocketAddr>().ok(),
    }
    .ok_or_else(|| {
        HostError::Input(format!(
            "--foxglove `{text}`: not an address; give IP:PORT, e.g. 127.0.0.1:8765 ([::1]:8765, localhost:8765)"
        ))
    })?;
    if !addr.ip().is_loopback() && !bind_any {
        return Err(HostError::Input(format!(
            "--foxglove {addr} is beyond loopback: anyone who reaches it sees the bus and the \
             nodes' parameters; pass --foxglove-bind-any to serve it there"
        )));
    }
    Ok(addr)
}

/// A parameter of one node: its Foxglove name is `/vlca[/<bus>]/node<N>/<parameter>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct Target {
    bus: usize,
    node: u8,
    id: ParamId,
}

/// What the server's handler queues for the command's loop.
enum Request {
    Get {
        /// Empty: every parameter of every node seen.
        names: Vec<String>,
        responder: GetParametersResponder,
    },
    Set {
        parameters: Vec<Parameter>,
        client: AnyClient,
        responder: SetParametersResponder,
    },
}

/// The handler the server calls; it only queues (it must not block).
struct Handler {
    tx: Mutex<Sender<Request>>,
    allow_writes: bool,
}

impl Handler {
    fn queue(&self, r: Request) {
        let tx = self.tx.lock().unwrap_or_else(|p| p.into_inner());
        // A closed loop (the command is ending) drops the responder: the client gets an error.
        let _ = tx.send(r);
    }
}

impl ParameterHandler for Handler {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: GetParametersResponder,
    ) {
        self.queue(Request::Get { names, responder });
    }

    fn set(
        &self,
        client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        if !self.allow_writes {
            let names: Vec<&str> = parameters.iter().map(|p| p.name.as_str()).collect();
            client.send_error(format!(
                "refused: parameter writes are off in this live view (set of {}); start it with \
                 --foxglove-allow-writes",
                names.join(", ")
            ));
            responder.respond(Vec::new());
            return;
        }
        self.queue(Request::Set {
            parameters,
            client,
            responder,
        });
    }
}

/// One parameter exchange of a request.
struct Op {
    target: Target,
    /// `Some`: a write of this value.
    write: Option<f32>,
    /// The answer: the value in force, or why there is none.
    result: Option<std::result::Result<f32, String>>,
}

/// A request being served: its exchanges and who to answer.
struct Job {
    ops: Vec<Op>,
    /// Errors found before any exchange (an unknown name, a value that is not a number).
    errors: Vec<String>,
    reply: Reply,
}

enum Reply {
    Get(GetParametersResponder),
    Set(AnyClient, SetParametersResponder),
}

/// The exchange in flight with one node.
struct InFlight {
    job: u64,
    op: usize,
    since: Instant,
}

/// The live server and its state: channels, telemetry books, parameter exchanges.
pub struct Live {
    ctx: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    addr: SocketAddr,
    allow_writes: bool,
    /// The name of each bus of the command, by index (`None`: the unnamed bus).
    buses: Vec<Option<String>>,
    channels: HashMap<String, Arc<RawChannel>>,
    books: Vec<TelemetryBook>,
    rx: Receiver<Request>,
    jobs: HashMap<u64, Job>,
    next_job: u64,
    /// Exchanges waiting for their node, per (bus, node): one in flight each, as `vlca param`
    /// does, so a node never holds two requests.
    queued: HashMap<(usize, u8), VecDeque<(u64, usize)>>,
    in_flight: HashMap<(usize, u8), InFlight>,
}

/// The parameter's Foxglove value: the f32's shortest decimal, not its f64 widening.
fn value_of(v: f32) -> Option<ParameterValue> {
    v.is_finite()
        .then(|| format!("{v}").parse::<f64>().ok())
        .flatten()
        .map(ParameterValue::Float64)
}

impl Live {
    /// Starts the server on `o.addr` for the buses named `buses` (index = the bus index the
    /// command passes to [`Live::frame`] and [`Live::poll`]). A bind failure is a
    /// [`HostError::Transport`] (exit 3).
    pub fn start(o: &LiveOptions, buses: &[Option<String>]) -> Result<Live> {
        // The same check as the command line's, for library callers.
        check_addr(&o.addr.to_string(), o.bind_any)?;
        let ctx = Context::new();
        let (tx, rx) = channel();
        let handler = Arc::new(Handler {
            tx: Mutex::new(tx),
            allow_writes: o.allow_writes,
        });
        let host = match o.addr.ip() {
            IpAddr::V6(ip) => format!("[{ip}]"),
            IpAddr::V4(ip) => ip.to_string(),
        };
        let handle = WebSocketServer::new()
            .context(&ctx)
            .name(concat!("vlca ", env!("CARGO_PKG_VERSION")))
            .bind(host, o.addr.port())
            .parameter_handler(handler)
            .start_blocking()
            .map_err(|e| {
                HostError::Transport(TransportError::Open {
                    bus: format!("foxglove ws://{}", o.addr),
                    reason: e.to_string(),
                })
            })?;
        let addr = SocketAddr::new(o.addr.ip(), handle.port());
        Ok(Live {
            ctx,
            handle: Some(handle),
            addr,
            allow_writes: o.allow_writes,
            buses: buses.to_vec(),
            channels: HashMap::new(),
            books: buses.iter().map(|_| TelemetryBook::default()).collect(),
            rx,
            jobs: HashMap::new(),
            next_job: 0,
            queued: HashMap::new(),
            in_flight: HashMap::new(),
        })
    }

    /// The address the server listens on (the port chosen when 0 was asked).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The server's URL, `ws://ADDR`.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// The line the commands print on stderr when the server is up.
    pub fn banner(&self) -> String {
        format!(
            "foxglove: live view on {} (subprotocol foxglove.sdk.v1; parameter writes {})",
            self.url(),
            if self.allow_writes {
                "on"
            } else {
                "off: --foxglove-allow-writes"
            }
        )
    }

    fn channel(
        &mut self,
        topic: String,
        schema_name: &str,
        schema: impl FnOnce() -> Value,
    ) -> Option<Arc<RawChannel>> {
        if let Some(c) = self.channels.get(&topic) {
            return Some(c.clone());
        }
        let data = serde_json::to_vec(&schema()).ok()?;
        let c = self
            .ctx
            .channel_builder(topic.clone())
            .message_encoding("json")
            .schema(Schema::new(schema_name, "jsonschema", data))
            .build_raw()
            .ok()?;
        self.channels.insert(topic, c.clone());
        Some(c)
    }

    fn log(c: &RawChannel, t_ns: u64, v: impl FnOnce() -> Value) {
        // Nothing is encoded for a channel no client subscribes to: at 1 kHz per node that
        // would be most of the loop's work.
        if c.has_sinks() {
            if let Ok(data) = serde_json::to_vec(&v()) {
                c.log_with_meta(
                    &data,
                    PartialMetadata {
                        log_time: Some(t_ns),
                    },
                );
            }
        }
    }

    /// Logs one frame of bus `bus` seen at `t_ns` (Unix ns, [`crate::session::host_ns`]) on
    /// the channels a recording would write it to, and takes the node's parameter answers.
    pub fn frame(&mut self, bus: usize, t_ns: u64, frame: &CanFrame) {
        let Some(name) = self.buses.get(bus).cloned() else {
            return;
        };
        let name = name.as_deref();
        let decoded = message_json(frame);
        if let Some(c) = self.channel(bus_topic(name, "frames"), "CanFrame", frame_schema) {
            Self::log(&c, t_ns, || {
                json!({
                    "id": frame.id().raw(),
                    "fd": frame.is_fd(),
                    "data": frame.data(),
                    "message": decoded.as_ref().map(|(_, d, _)| d.name),
                })
            });
        }
        if let Some((node, def, v)) = decoded {
            let def: &'static MessageDef = def;
            let topic = if node == 0 {
                bus_topic(name, &format!("broadcast/{}", def.name))
            } else {
                bus_topic(name, &format!("node{node}/{}", def.name))
            };
            if let Some(c) = self.channel(topic, def.name, || message_schema(def)) {
                Self::log(&c, t_ns, || v);
            }
        }
        if let Some(n) = self.books[bus].update_at(frame, t_ns) {
            let book = &self.books[bus];
            if let Some(s) = book.nodes.get(&n).copied() {
                let topic = bus_topic(name, &format!("node{n}/TelemetrySnapshot"));
                if let Some(c) = self.channel(topic, "TelemetrySnapshot", snapshot_schema) {
                    let book = &self.books[bus];
                    Self::log(&c, t_ns, || {
                        snapshot_json(n, &s, book.instances.get(&n), book.known(n))
                    });
                }
            }
        }
        if let Ok((node, Message::ParamAck { id, status, value })) = decode(frame) {
            self.answer(bus, node.raw(), id, status, value);
        }
    }

    fn answer(&mut self, bus: usize, node: u8, id: u8, status: ParamStatus, value: f32) {
        let key = (bus, node);
        let Some(f) = self.in_flight.get(&key) else {
            return;
        };
        let Some(job) = self.jobs.get_mut(&f.job) else {
            self.in_flight.remove(&key);
            return;
        };
        let op = &mut job.ops[f.op];
        if op.target.id.number() != id {
            return;
        }
        let what = match op.write {
            Some(v) => format!("{} = {v}", op.target.id.name()),
            None => format!("read of {}", op.target.id.name()),
        };
        op.result = Some(if status == ParamStatus::Accepted {
            Ok(value)
        } else {
            // The text of `vlca param set`'s refusal (the node's ack echoes the refused value).
            Err(HostError::Rejected {
                node,
                what,
                reason: status.to_string(),
            }
            .to_string())
        });
        let job_id = f.job;
        self.in_flight.remove(&key);
        self.finish_if_done(job_id);
    }

    /// The parameter's Foxglove name.
    fn name_of(&self, t: Target) -> String {
        let bus = self.buses.get(t.bus).cloned().flatten();
        bus_topic(bus.as_deref(), &format!("node{}/{}", t.node, t.id.name()))
    }

    /// The target a Foxglove name means, or why none.
    fn target_of(&self, name: &str) -> std::result::Result<Target, String> {
        let bad = || {
            format!(
                "unknown parameter `{name}`: the names are /vlca[/<bus>]/node<N>/<parameter> (see `vlca param list`)"
            )
        };
        let rest = name.strip_prefix("/vlca/").ok_or_else(bad)?;
        let parts: Vec<&str> = rest.split('/').collect();
        let (bus, node, param) = match parts.as_slice() {
            [node, param] => (None, *node, *param),
            [bus, node, param] => (Some(*bus), *node, *param),
            _ => return Err(bad()),
        };
        let bus = self
            .buses
            .iter()
            .position(|b| b.as_deref() == bus)
            .ok_or_else(bad)?;
        let node = node
            .strip_prefix("node")
            .and_then(|n| n.parse::<u8>().ok())
            .and_then(NodeId::actuator)
            .ok_or_else(bad)?;
        let id = ParamId::from_name(param).ok_or_else(bad)?;
        Ok(Target {
            bus,
            node: node.raw(),
            id,
        })
    }

    /// Takes the server's queued requests, sends the exchanges that may go (one in flight per
    /// node) through `send(bus, frame)`, and fails the ones whose node did not answer within
    /// [`ANSWER_TIMEOUT`]. A send error is returned (the command's bus failed).
    pub fn poll(&mut self, send: &mut dyn FnMut(usize, &CanFrame) -> Result<()>) -> Result<()> {
        while let Ok(r) = self.rx.try_recv() {
            self.accept(r);
        }
        let now = Instant::now();
        let expired: Vec<((usize, u8), u64, usize)> = self
            .in_flight
            .iter()
            .filter(|(_, f)| now.duration_since(f.since) >= ANSWER_TIMEOUT)
            .map(|(k, f)| (*k, f.job, f.op))
            .collect();
        for (key, job, op) in expired {
            self.in_flight.remove(&key);
            if let Some(j) = self.jobs.get_mut(&job) {
                j.ops[op].result = Some(Err(HostError::NoResponse {
                    node: key.1,
                    timeout_ms: ANSWER_TIMEOUT.as_millis() as u64,
                }
                .to_string()));
            }
            self.finish_if_done(job);
        }
        let idle: Vec<(usize, u8)> = self
            .queued
            .iter()
            .filter(|(k, q)| !q.is_empty() && !self.in_flight.contains_key(k))
            .map(|(k, _)| *k)
            .collect();
        for key in idle {
            let Some((job, op)) = self.queued.get_mut(&key).and_then(VecDeque::pop_front) else {
                continue;
            };
            let Some(o) = self.jobs.get(&job).map(|j| &j.ops[op]) else {
                continue;
            };
            let msg = match o.write {
                Some(value) => Message::ParamWrite {
                    id: o.target.id.number(),
                    value,
                },
                None => Message::ParamRead {
                    id: o.target.id.number(),
                },
            };
            let node = NodeId::actuator(key.1)
                .ok_or_else(|| HostError::Input(format!("node id {} not in 1..=15", key.1)))?;
            let frame = encode(node, &msg, false)
                .map_err(|e| HostError::Protocol(format!("cannot encode {}: {e}", msg.name())))?;
            send(key.0, &frame)?;
            self.in_flight.insert(
                key,
                InFlight {
                    job,
                    op,
                    since: Instant::now(),
                },
            );
            // The command's own frame is on the bus too, as another recorder would see it.
            self.frame(key.0, crate::session::unix_ns(), &frame);
        }
        Ok(())
    }

    fn accept(&mut self, r: Request) {
        let mut errors = Vec::new();
        let mut ops = Vec::new();
        let reply = match r {
            Request::Get { names, responder } => {
                if names.is_empty() {
                    // Every parameter of every node seen so far.
                    for (bus, book) in self.books.iter().enumerate() {
                        for node in book.nodes.keys().chain(book.instances.keys()) {
                            for p in PARAMS.iter() {
                                let t = Target {
                                    bus,
                                    node: *node,
                                    id: p.id,
                                };
                                if !ops.iter().any(|o: &Op| o.target == t) {
                                    ops.push(Op {
                                        target: t,
                                        write: None,
                                        result: None,
                                    });
                                }
                            }
                        }
                    }
                } else {
                    for n in &names {
                        match self.target_of(n) {
                            Ok(target) => ops.push(Op {
                                target,
                                write: None,
                                result: None,
                            }),
                            Err(e) => errors.push(e),
                        }
                    }
                }
                Reply::Get(responder)
            }
            Request::Set {
                parameters,
                client,
                responder,
            } => {
                for p in &parameters {
                    let value = match &p.value {
                        Some(ParameterValue::Float64(v)) => Some(*v as f32),
                        Some(ParameterValue::Integer(v)) => Some(*v as f32),
                        _ => None,
                    };
                    match (self.target_of(&p.name), value) {
                        (Ok(target), Some(v)) => ops.push(Op {
                            target,
                            write: Some(v),
                            result: None,
                        }),
                        (Err(e), _) => errors.push(e),
                        (Ok(_), None) => errors.push(format!(
                            "{}: the value must be a number in the parameter's SI unit",
                            p.name
                        )),
                    }
                }
                Reply::Set(client, responder)
            }
        };
        let id = self.next_job;
        self.next_job += 1;
        for (i, o) in ops.iter().enumerate() {
            self.queued
                .entry((o.target.bus, o.target.node))
                .or_default()
                .push_back((id, i));
        }
        self.jobs.insert(id, Job { ops, errors, reply });
        self.finish_if_done(id);
    }

    /// Answers a request once every exchange of it has a result.
    fn finish_if_done(&mut self, id: u64) {
        if !self
            .jobs
            .get(&id)
            .is_some_and(|j| j.ops.iter().all(|o| o.result.is_some()))
        {
            return;
        }
        let Some(job) = self.jobs.remove(&id) else {
            return;
        };
        let mut errors = job.errors;
        let mut values = Vec::new();
        let mut applied = Vec::new();
        for o in &job.ops {
            let name = self.name_of(o.target);
            match &o.result {
                Some(Ok(v)) => {
                    let p = Parameter {
                        name,
                        r#type: Some(foxglove::websocket::ParameterType::Float64),
                        value: value_of(*v),
                    };
                    if o.write.is_some() {
                        applied.push(p.clone());
                    }
                    values.push(p);
                }
                Some(Err(e)) => errors.push(format!("{name}: {e}")),
                None => {}
            }
        }
        match job.reply {
            Reply::Get(responder) => {
                if !errors.is_empty() {
                    responder.client().send_error(errors.join("; "));
                }
                responder.respond(values);
            }
            Reply::Set(client, responder) => {
                if !errors.is_empty() {
                    client.send_error(errors.join("; "));
                }
                if let (Some(h), false) = (&self.handle, applied.is_empty()) {
                    h.publish_parameter_values(applied.clone());
                }
                responder.respond(applied);
            }
        }
    }

    /// Stops the server (clients are disconnected).
    pub fn stop(mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binding_beyond_loopback_needs_the_flag() {
        for ok in ["127.0.0.1:0", "[::1]:8765", "localhost:8765", "127.1.2.3:9"] {
            assert!(check_addr(ok, false).is_ok(), "{ok}");
        }
        for far in ["0.0.0.0:8765", "[::]:8765", "192.0.2.7:8765"] {
            let e = check_addr(far, false).unwrap_err();
            assert_eq!(e.exit_code(), crate::error::exit::USAGE, "{far}");
            assert!(e.to_string().contains("--foxglove-bind-any"), "{e}");
            assert!(check_addr(far, true).is_ok(), "{far}");
        }
        for bad in ["8765", "host:1", "127.0.0.1", "127.0.0.1:99999", ""] {
            let e = check_addr(bad, true).unwrap_err();
            assert_eq!(e.exit_code(), crate::error::exit::USAGE, "{bad}");
        }
    }

    #[test]
    fn parameter_names_follow_the_topics() {
        let o = LiveOptions {
            addr: check_addr("127.0.0.1:0", false).unwrap(),
            allow_writes: false,
            bind_any: false,
        };
        let live = Live::start(&o, &[Some("left".into()), Some("right".into())]).unwrap();
        assert_ne!(live.addr().port(), 0);
        let t = live.target_of("/vlca/right/node4/force_kp").unwrap();
        assert_eq!((t.bus, t.node, t.id), (1, 4, ParamId::ForceKp));
        assert_eq!(live.name_of(t), "/vlca/right/node4/force_kp");
        for bad in [
            "/vlca/node4/force_kp", // two buses: the bus is needed
            "/vlca/torso/node4/force_kp",
            "/vlca/left/node16/force_kp",
            "/vlca/left/node0/force_kp",
            "/vlca/left/node4/nope",
            "force_kp",
        ] {
            assert!(live.target_of(bad).is_err(), "{bad}");
        }
        live.stop();
    }
}
