//! MCAP recording and reading.
//!
//! A recording holds:
//! - `/vlca/frames`: every raw frame (`id`, `fd`, `data`, plus whether it decoded), the channel
//!   that [`read_frames`] and `vlca replay` use;
//! - `/vlca/node<N>/<Message>` (or `/vlca/broadcast/<Message>`): one channel per message type
//!   and node, each with a JSON Schema generated from the protocol's field table, so Foxglove and
//!   PlotJuggler show named, unit-documented fields;
//! - `/vlca/node<N>/TelemetrySnapshot`: the node's full telemetry as the host assembled it from
//!   classic telemetry frames, one message per telemetry frame (what `vlca plot` draws).
//!
//! Messages are JSON (`message_encoding = "json"`, `schema encoding = "jsonschema"`), the file
//! is uncompressed and chunked, with CRCs and a summary section.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde_json::{json, Map, Value};
use vlca_protocol::schema::{FieldKind, MessageDef, Mux, MESSAGES};
use vlca_protocol::{decode, CanFrame, Message, TelemetrySnapshot};

use crate::client::{Instances, Known, TelemetryBook};
use crate::error::{HostError, Result};

/// Topic of the raw-frames channel.
pub const FRAMES_TOPIC: &str = "/vlca/frames";

/// The JSON Schema of one message kind, generated from its field table.
pub fn message_schema(def: &MessageDef) -> Value {
    let mut props = Map::new();
    props.insert(
        "node".into(),
        json!({"type": "integer", "description": "node id (0 = broadcast) from the CAN id"}),
    );
    let mut required = vec![Value::from("node")];
    for f in def.fields {
        let desc = if f.unit.is_empty() {
            f.doc.to_string()
        } else {
            format!("{} [{}]", f.doc, f.unit)
        };
        let schema = match f.kind {
            FieldKind::Enum(names) => {
                let names: Vec<&str> = names.iter().copied().filter(|n| !n.is_empty()).collect();
                json!({"type": "string", "enum": names, "description": desc})
            }
            FieldKind::Integer | FieldKind::Crc8 => {
                json!({"type": "integer", "description": desc})
            }
            FieldKind::Scaled | FieldKind::Float32 => {
                json!({"type": "number", "description": desc})
            }
            FieldKind::ScaledInfMax => {
                json!({"type": ["number", "null"], "description": format!("{desc}; null = infinity")})
            }
        };
        props.insert(f.name.to_string(), schema);
        if matches!(f.mux, Mux::None | Mux::Selector) {
            required.push(Value::from(f.name));
        }
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": def.name,
        "description": def.doc,
        "type": "object",
        "properties": props,
        "required": required,
    })
}

/// The JSON of a decoded frame, field by field as the schema names them. `None` when the frame
/// is not a valid protocol message.
pub fn message_json(frame: &CanFrame) -> Option<(u8, &'static MessageDef, Value)> {
    let (node, msg) = decode(frame).ok()?;
    let def = msg.kind().def();
    let data = frame.data();
    let mut obj = Map::new();
    obj.insert("node".into(), Value::from(node.raw()));
    for (f, raw) in def.fields_in(data) {
        let v = match f.kind {
            FieldKind::Enum(names) => usize::try_from(raw)
                .ok()
                .and_then(|i| names.get(i))
                .map(|n| Value::from(*n))
                .unwrap_or(Value::Null),
            FieldKind::Integer | FieldKind::Crc8 => Value::from(raw),
            _ => finite(f.value(raw)),
        };
        obj.insert(f.name.to_string(), v);
    }
    Some((node.raw(), def, Value::Object(obj)))
}

fn finite(v: f32) -> Value {
    if v.is_finite() {
        // Print the f32 as its shortest decimal, not its f64 widening.
        format!("{v}")
            .parse::<f64>()
            .map(Value::from)
            .unwrap_or(Value::Null)
    } else {
        Value::Null
    }
}

/// The JSON Schema of the assembled telemetry snapshot.
pub fn snapshot_schema() -> Value {
    let num = |d: &str| json!({"type": ["number", "null"], "description": format!("{d}; null = not received yet")});
    let text = |d: &str| json!({"type": ["string", "null"], "description": format!("{d}; null = no status received yet")});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "TelemetrySnapshot",
        "description": "all telemetry of one node, assembled by the host from classic telemetry frames",
        "type": "object",
        "properties": {
            "node": {"type": "integer"},
            "force_n": num("elastomer force F_k [N]"),
            "load_cell_n": num("load-cell force [N]"),
            "motor_pos_rad": num("motor position [rad]"),
            "motor_vel_rad_s": num("motor velocity [rad/s]"),
            "joint_pos_rad": num("joint position [rad]"),
            "joint_vel_rad_s": num("joint velocity [rad/s]"),
            "i_q_a": num("q-axis current [A]"),
            "bus_v": num("bus voltage [V]"),
            "winding_temp_c": num("estimated winding temperature [degC]"),
            "housing_temp_c": num("housing temperature [degC]"),
            "time_to_derate_s": {"type": ["number", "null"], "description": "time before derating [s]; null = never, or not received yet"},
            "command_age_s": {"type": ["number", "null"], "description": "age of the last command [s]; null = no command yet, or not received yet"},
            "sequence": {"type": ["integer", "null"], "description": "telemetry frames sent (wraps); null = not received yet"},
            "state": text("node state"),
            "mode": text("control mode"),
            "controller": text("force controller"),
            "fault": text("latched fault"),
            "instance": {"type": ["integer", "null"], "description": "latest heartbeat instance nonce; null = no heartbeat yet"},
            "duplicate_id": {"type": "boolean", "description": "two heartbeat instance nonces seen for this id within 500 ms: two nodes share it"},
            "duplicate_instances": {"type": ["array", "null"], "items": {"type": "integer"}, "description": "the two nonces when duplicate_id"}
        },
        "required": ["node", "force_n", "joint_pos_rad"]
    })
}

/// A snapshot as JSON, with the node's heartbeat instance nonces when known (a duplicate id is
/// flagged in `duplicate_id`). A field whose telemetry slot has not arrived yet (`known`) is
/// null, as the schema says, not the snapshot's default.
pub fn snapshot_json(
    node: u8,
    s: &TelemetrySnapshot,
    ids: Option<&Instances>,
    known: Known,
) -> Value {
    let dup = ids.and_then(|i| i.duplicate);
    let fast = |v: f32| {
        if known.has_fast() {
            finite(v)
        } else {
            Value::Null
        }
    };
    let slot = |index: u8, v: Value| {
        if known.has_slot(index) {
            v
        } else {
            Value::Null
        }
    };
    let status = |name: &'static str| slot(0, Value::from(name));
    json!({
        "node": node,
        "force_n": fast(s.force_n),
        "load_cell_n": slot(2, finite(s.load_cell_n)),
        "motor_pos_rad": slot(3, finite(s.motor_pos_rad)),
        "motor_vel_rad_s": slot(4, finite(s.motor_vel_rad_s)),
        "joint_pos_rad": fast(s.joint_pos_rad),
        "joint_vel_rad_s": fast(s.joint_vel_rad_s),
        "i_q_a": slot(5, finite(s.i_q_a)),
        "bus_v": slot(6, finite(s.bus_v)),
        "winding_temp_c": slot(7, finite(s.winding_temp_c)),
        "housing_temp_c": slot(8, finite(s.housing_temp_c)),
        "time_to_derate_s": slot(9, finite(s.time_to_derate_s)),
        "command_age_s": slot(10, finite(s.command_age_s)),
        "sequence": slot(1, Value::from(s.sequence)),
        "state": status(s.status.state.name()),
        "mode": status(s.status.mode.name()),
        "controller": status(s.status.controller.name()),
        "fault": status(s.status.fault.name()),
        "instance": ids.and_then(Instances::latest),
        "duplicate_id": dup.is_some(),
        "duplicate_instances": dup.map(|(a, b)| [a, b]),
    })
}

/// The unit of `field` on `topic` as the schema this host writes states it (`N`, `degC`,
/// `rad/s`, ...): the snapshot's or the message's schema, by the topic's last segment. `None`
/// for a field without a unit, or a topic this host does not write.
pub fn field_unit(topic: &str, field: &str) -> Option<String> {
    let name = topic.rsplit('/').next()?;
    let schema = if name == "TelemetrySnapshot" {
        snapshot_schema()
    } else {
        message_schema(MESSAGES.iter().find(|d| d.name == name)?)
    };
    let desc = schema["properties"][field]["description"].as_str()?;
    let open = desc.rfind('[')?;
    let close = desc[open..].find(']')? + open;
    Some(desc[open + 1..close].to_string()).filter(|u| !u.is_empty())
}

/// The raw-frames channel's schema.
pub fn frame_schema() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "CanFrame",
        "description": "one raw CAN frame as seen on the bus",
        "type": "object",
        "properties": {
            "id": {"type": "integer", "description": "11-bit CAN id"},
            "fd": {"type": "boolean", "description": "CAN FD framing"},
            "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}},
            "message": {"type": ["string", "null"], "description": "decoded message name, null when invalid"}
        },
        "required": ["id", "fd", "data"]
    })
}

/// Largest chunk, bytes before it is closed: about 250 ms of a busy bus (one node's 1 kHz
/// telemetry and setpoints make about 0.5 MB/s of JSON), so the time bound below usually
/// closes it first.
pub const CHUNK_BYTES: u64 = 256 * 1024;

/// A chunk is closed (and the file flushed to the OS) once it spans this much log time, or,
/// on a quiet bus, once its first message is this old ([`Recorder::flush_due`]). A recorder
/// killed mid-run loses at most the open chunk: this much of the recording plus one poll.
pub const CHUNK_SPAN_NS: u64 = 250_000_000;

/// What [`Recorder::create_new`] does with an existing file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overwrite {
    /// Refuse it (a [`HostError::File`] that says to pass `--force`).
    Refuse,
    /// Truncate it.
    Allow,
}

/// Writes an MCAP recording frame by frame, in chunks closed by size ([`CHUNK_BYTES`]) or log
/// time ([`CHUNK_SPAN_NS`]), so that a recorder killed mid-run leaves every closed chunk
/// readable ([`read_frames`] and the other readers recover them).
///
/// One file can record several buses: [`Recorder::on_bus`] gives a handle per bus, whose topics
/// carry the bus's name (`/vlca/<bus>/frames`, `/vlca/<bus>/node<N>/<Message>`); the handle of
/// the one unnamed bus writes today's topics (`/vlca/frames`, ...).
pub struct Recorder {
    inner: Arc<Mutex<Writer>>,
    bus: Option<String>,
}

/// The file the [`Recorder`] handles share.
struct Writer {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    schemas: HashMap<&'static str, u16>,
    seq: u32,
    /// Telemetry per bus (node ids repeat across buses).
    books: HashMap<Option<String>, TelemetryBook>,
    frames: u64,
    /// Log time of the first message of the open chunk.
    chunk_start_ns: Option<u64>,
}

/// The topic of `rest` (`frames`, `node1/Telemetry`) on bus `bus`: `/vlca/<bus>/<rest>`, or
/// `/vlca/<rest>` on the unnamed bus.
pub fn bus_topic(bus: Option<&str>, rest: &str) -> String {
    match bus {
        Some(b) => format!("/vlca/{b}/{rest}"),
        None => format!("/vlca/{rest}"),
    }
}

fn mcap_err(path: &Path, e: mcap::McapError) -> HostError {
    HostError::file(path, format!("MCAP: {e}"))
}

impl Recorder {
    /// Creates (or truncates) `path`; `bus` is stored in the file's metadata.
    pub fn create(path: &Path, bus: &str) -> Result<Self> {
        Self::create_new(path, bus, Overwrite::Allow)
    }

    /// Creates `path`, refusing an existing file (or symlink) unless `overwrite` allows it; the
    /// check and the creation are one step (`O_EXCL`), so no file appears in between.
    pub fn create_new(path: &Path, bus: &str, overwrite: Overwrite) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| HostError::file(dir, e))?;
        }
        let file = match overwrite {
            Overwrite::Allow => File::create(path),
            Overwrite::Refuse => File::options().write(true).create_new(true).open(path),
        }
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                HostError::file(
                    path,
                    "exists; pass --force to overwrite it, or remove it first",
                )
            } else {
                HostError::file(path, e)
            }
        })?;
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(concat!("vlca-host ", env!("CARGO_PKG_VERSION")));
        let mut writer = opts
            .create(BufWriter::new(file))
            .map_err(|e| mcap_err(path, e))?;
        let mut meta = BTreeMap::new();
        meta.insert("bus".to_string(), bus.to_string());
        meta.insert(
            "protocol_hash".to_string(),
            format!("0x{:08x}", vlca_protocol::PROTOCOL_HASH),
        );
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "vlca".to_string(),
                metadata: meta,
            })
            .map_err(|e| mcap_err(path, e))?;
        Ok(Self {
            inner: Arc::new(Mutex::new(Writer {
                path: path.to_path_buf(),
                writer,
                channels: HashMap::new(),
                schemas: HashMap::new(),
                seq: 0,
                books: HashMap::new(),
                frames: 0,
                chunk_start_ns: None,
            })),
            bus: None,
        })
    }

    /// A handle on the same file for bus `name` (`None`: the unnamed bus's topics). The file is
    /// finished by the last handle's [`Recorder::finish`].
    pub fn on_bus(&self, name: Option<&str>) -> Recorder {
        Recorder {
            inner: self.inner.clone(),
            bus: name.map(str::to_string),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Writer> {
        // A panic while holding it cannot leave a half-written record the next lock would see
        // as valid: the writer buffers whole records.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Records one frame seen at `t_ns` (nanoseconds, any epoch; `vlca` uses Unix time).
    pub fn record(&mut self, t_ns: u64, frame: &CanFrame) -> Result<()> {
        let bus = self.bus.clone();
        self.lock().record(bus.as_deref(), t_ns, frame)
    }

    /// Frames recorded so far, every bus's.
    pub fn frames(&self) -> u64 {
        self.lock().frames
    }

    /// Closes the open chunk and flushes the file to the OS once the chunk's first message is
    /// [`CHUNK_SPAN_NS`] older than `now_ns` (the recording's clock). Called before every
    /// message, and by `vlca record` between polls so that a quiet bus is flushed too. Returns
    /// whether it flushed.
    pub fn flush_due(&mut self, now_ns: u64) -> Result<bool> {
        self.lock().flush_due(now_ns)
    }

    /// Writes the summary and closes the file, once this is the last handle on it; another
    /// handle's `finish` does it otherwise.
    pub fn finish(self) -> Result<()> {
        match Arc::try_unwrap(self.inner) {
            Ok(m) => {
                let mut w = m.into_inner().unwrap_or_else(|p| p.into_inner());
                w.writer.finish().map_err(|e| mcap_err(&w.path, e))?;
                Ok(())
            }
            Err(_) => Ok(()),
        }
    }
}

impl Writer {
    fn channel(
        &mut self,
        topic: &str,
        schema_name: &'static str,
        schema: impl FnOnce() -> Value,
    ) -> Result<u16> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let sid = match self.schemas.get(schema_name) {
            Some(s) => *s,
            None => {
                let text =
                    serde_json::to_vec(&schema()).map_err(|e| HostError::file(&self.path, e))?;
                let s = self
                    .writer
                    .add_schema(schema_name, "jsonschema", &text)
                    .map_err(|e| mcap_err(&self.path, e))?;
                self.schemas.insert(schema_name, s);
                s
            }
        };
        let id = self
            .writer
            .add_channel(sid, topic, "json", &BTreeMap::new())
            .map_err(|e| mcap_err(&self.path, e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(&mut self, channel: u16, t_ns: u64, v: &Value) -> Result<()> {
        self.flush_due(t_ns)?;
        self.chunk_start_ns.get_or_insert(t_ns);
        self.seq = self.seq.wrapping_add(1);
        let data = serde_json::to_vec(v).map_err(|e| HostError::file(&self.path, e))?;
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: self.seq,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                &data,
            )
            .map_err(|e| mcap_err(&self.path, e))
    }

    fn record(&mut self, bus: Option<&str>, t_ns: u64, frame: &CanFrame) -> Result<()> {
        self.frames += 1;
        let decoded = message_json(frame);
        let raw = json!({
            "id": frame.id().raw(),
            "fd": frame.is_fd(),
            "data": frame.data(),
            "message": decoded.as_ref().map(|(_, d, _)| d.name),
        });
        let ch = self.channel(&bus_topic(bus, "frames"), "CanFrame", frame_schema)?;
        self.write(ch, t_ns, &raw)?;
        let Some((node, def, v)) = decoded else {
            return Ok(());
        };
        let topic = if node == 0 {
            bus_topic(bus, &format!("broadcast/{}", def.name))
        } else {
            bus_topic(bus, &format!("node{node}/{}", def.name))
        };
        let ch = self.channel(&topic, def.name, || message_schema(def))?;
        self.write(ch, t_ns, &v)?;
        let book = self.books.entry(bus.map(str::to_string)).or_default();
        if let Some(n) = book.update_at(frame, t_ns) {
            if let Some(s) = book.nodes.get(&n).copied() {
                let v = snapshot_json(n, &s, book.instances.get(&n), book.known(n));
                let topic = bus_topic(bus, &format!("node{n}/TelemetrySnapshot"));
                let ch = self.channel(&topic, "TelemetrySnapshot", snapshot_schema)?;
                self.write(ch, t_ns, &v)?;
            }
        }
        Ok(())
    }

    fn flush_due(&mut self, now_ns: u64) -> Result<bool> {
        match self.chunk_start_ns {
            Some(t0) if now_ns.saturating_sub(t0) >= CHUNK_SPAN_NS => {
                self.writer.flush().map_err(|e| mcap_err(&self.path, e))?;
                self.chunk_start_ns = None;
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

/// What a reader does with a chunk whose CRC or contents are bad.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OnCorrupt {
    /// Refuse the file with a [`HostError::File`] that names the chunk and its offset (exit 4),
    /// so that corrupted values never reach a plot, a replay or a stream.
    #[default]
    Refuse,
    /// Skip the chunk, read on, and list it in [`Damage::corrupt_chunks`].
    Skip,
}

/// A chunk a reader skipped.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct CorruptChunk {
    /// Its number in the file, from 0.
    pub index: u64,
    /// Byte offset of its record from the start of the file.
    pub offset: u64,
    /// Why it was refused (a CRC mismatch, a record cut short).
    pub reason: String,
}

/// What a reader could not read, and what it recovered, of a damaged recording. A clean file
/// has none.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Damage {
    /// The file ends without its summary and footer: the recorder was killed (or the disk
    /// filled). Every complete chunk before the end was read.
    pub truncated: bool,
    /// Messages read (all topics).
    pub messages_recovered: u64,
    /// Log time of the last message read, ns.
    pub last_log_time_ns: Option<u64>,
    /// Bytes from the start of the file to the end of the last complete record.
    pub readable_bytes: u64,
    /// Bytes after that: the record (chunk) that was being written, or a corrupted one after
    /// which nothing could be read.
    pub unreadable_bytes: u64,
    /// Chunks skipped for a bad CRC or bad contents ([`OnCorrupt::Skip`]).
    pub corrupt_chunks: Vec<CorruptChunk>,
    /// Messages whose channel was defined in a skipped chunk, so they could not be decoded.
    pub messages_unlinked: u64,
    /// Why reading stopped before the end, when it was not a truncation (a corrupted record
    /// outside a chunk, read with [`OnCorrupt::Skip`]).
    pub stopped_at: Option<String>,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = if self.truncated {
            "a truncated recording"
        } else {
            "a damaged recording"
        };
        write!(
            f,
            "recovered {} messages of {what} ({} bytes unreadable at the end",
            self.messages_recovered, self.unreadable_bytes
        )?;
        if let Some(t) = self.last_log_time_ns {
            write!(f, "; last message at log time {t} ns")?;
        }
        write!(f, ")")?;
        for c in &self.corrupt_chunks {
            write!(
                f,
                "; skipped corrupted chunk {} at byte offset {}: {}",
                c.index, c.offset, c.reason
            )?;
        }
        if self.messages_unlinked > 0 {
            write!(
                f,
                "; {} messages lost with their channel in a skipped chunk",
                self.messages_unlinked
            )?;
        }
        if let Some(s) = &self.stopped_at {
            write!(f, "; stopped: {s}")?;
        }
        Ok(())
    }
}

/// A reader's result with what it could not read.
#[derive(Clone, Debug, PartialEq)]
pub struct Recovered<T> {
    /// What was read.
    pub value: T,
    /// `None` for a clean file.
    pub damage: Option<Damage>,
}

impl<T> Recovered<T> {
    /// Prints the damage report, if any, as a warning on stderr (for commands that read a file
    /// and go on with what they recovered).
    pub fn warn(&self, path: &Path) {
        if let Some(d) = &self.damage {
            eprintln!("warning: {}: {d}", path.display());
        }
    }
}

/// Seconds from log time `t0_ns` to `t_ns`, negative when `t_ns` is earlier (log times of a
/// hostile or clock-stepped file need not increase).
pub fn seconds_since(t0_ns: u64, t_ns: u64) -> f64 {
    (i128::from(t_ns) - i128::from(t0_ns)) as f64 * 1e-9
}

/// Opens a file for reading: a regular file only, so that `/dev/zero`, a FIFO or a terminal
/// cannot feed a reader without end. Returns the file and its length, which bounds every read.
pub fn open_regular(path: &Path) -> Result<(File, u64)> {
    let file = File::open(path).map_err(|e| HostError::file(path, e))?;
    let meta = file.metadata().map_err(|e| HostError::file(path, e))?;
    if !meta.is_file() {
        return Err(HostError::file(
            path,
            "not a regular file (recordings and waveforms are read from files, not devices or pipes)",
        ));
    }
    Ok((file, meta.len()))
}

/// True when the last bytes of the file are the MCAP magic, i.e. the writer finished it.
fn ends_with_magic(file: &mut File, len: u64) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    let n = mcap::MAGIC.len() as u64;
    if len < 2 * n {
        return Ok(false);
    }
    let mut tail = [0u8; 8];
    file.seek(SeekFrom::Start(len - n))?;
    file.read_exact(&mut tail[..n as usize])?;
    file.seek(SeekFrom::Start(0))?;
    Ok(tail[..n as usize] == *mcap::MAGIC)
}

/// What [`scan`] found besides the messages.
struct Scan {
    damage: Option<Damage>,
    stats: Option<mcap::records::Statistics>,
    messages: u64,
    span_ns: Option<(u64, u64)>,
}

/// Reads every message of a recording in file order and hands it to `each` (topic, log time,
/// data), with the `mcap` crate's linear reader:
/// - chunk CRCs are checked (by the crate's chunk reader) before any message of a chunk is
///   used; with [`OnCorrupt::Refuse`] the data-section and summary CRCs are checked too;
/// - a file that ends early (no footer and end magic: the recorder was killed) yields every
///   complete chunk before the cut, and a [`Damage`] saying how much was read;
/// - a bad chunk is an error naming it, or skipped with [`OnCorrupt::Skip`].
fn scan(
    path: &Path,
    on_corrupt: OnCorrupt,
    mut each: impl FnMut(&str, u64, &[u8]) -> Result<()>,
) -> Result<Scan> {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    use std::io::Read;

    let (mut file, len) = open_regular(path)?;
    let finished = ends_with_magic(&mut file, len).map_err(|e| HostError::file(path, e))?;
    let strict = on_corrupt == OnCorrupt::Refuse;
    let limit = usize::try_from(len).unwrap_or(usize::MAX);
    // Whole chunk records, so that a chunk's CRC is checked before its messages are used and
    // each record's offset is known. A length field larger than the file is refused before
    // anything is allocated for it.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit)
            .with_validate_data_section_crc(strict)
            .with_validate_summary_section_crc(strict),
    );
    // When skipping, the channels come from the summary too, so that the messages after a
    // skipped chunk still decode when their channel was defined in it.
    let mut links = match on_corrupt {
        OnCorrupt::Skip if finished => summary_links(&mut file, len).unwrap_or_default(),
        _ => mcap::read::ChannelAccumulator::default(),
    };
    std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(0))
        .map_err(|e| HostError::file(path, e))?;
    let mut src = (&mut file).take(len);
    let mut damage = Damage::default();
    let mut stats = None;
    let mut messages = 0u64;
    let mut span: Option<(u64, u64)> = None;
    let mut chunk_index = 0u64;
    let mut after_data_end = false;
    // Offset of the next record: records start after the magic.
    let mut offset = mcap::MAGIC.len() as u64;
    let refuse = |what: String| HostError::file(path, what);

    let mut deliver = |links: &mcap::read::ChannelAccumulator<'static>,
                       header: &mcap::records::MessageHeader,
                       data: &[u8],
                       damage: &mut Damage|
     -> Result<()> {
        let Some(ch) = links.get(header.channel_id) else {
            damage.messages_unlinked += 1;
            return Ok(());
        };
        messages += 1;
        let t = header.log_time;
        span = Some(span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        each(&ch.topic, t, data)
    };

    loop {
        let event = match reader.next_event() {
            None => break,
            Some(e) => e,
        };
        let (opcode, body) = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let buf = reader.insert(need);
                let n = loop {
                    match src.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(HostError::file(path, e)),
                    }
                };
                reader.notify_read(n);
                continue;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => (opcode, data.to_vec()),
            Err(mcap::McapError::BadMagic) if offset == mcap::MAGIC.len() as u64 => {
                return Err(refuse("not an MCAP file (bad magic)".into()));
            }
            Err(e) => {
                // Nothing after this point can be read: either the writer never got there (no
                // end magic) or a record's framing is corrupt.
                damage.readable_bytes = offset;
                damage.unreadable_bytes = len.saturating_sub(offset);
                if finished {
                    let what = format!("corrupted record at byte offset {offset}: {e}");
                    if strict {
                        return Err(refuse(format!("MCAP: {what}{SKIP_HINT}")));
                    }
                    damage.stopped_at = Some(what);
                } else {
                    damage.truncated = true;
                }
                break;
            }
        };
        let at = offset;
        offset += 9 + body.len() as u64;
        if opcode == mcap::records::op::CHUNK {
            let index = chunk_index;
            chunk_index += 1;
            let records = match chunk_records(&body) {
                Ok(r) => r,
                Err(e) => {
                    bad_chunk(&mut damage, strict, path, index, at, &e)?;
                    continue;
                }
            };
            for r in records {
                match r {
                    Record::Schema { header, data } => links
                        .add_schema(header, data)
                        .map_err(|e| bad_link(path, index, at, e))?,
                    Record::Channel(c) => links
                        .add_channel(c)
                        .map_err(|e| bad_link(path, index, at, e))?,
                    Record::Message { header, data } => {
                        deliver(&links, &header, &data, &mut damage)?;
                    }
                    _ => {}
                }
            }
            continue;
        }
        let record = match mcap::parse_record(opcode, &body) {
            Ok(r) => r,
            Err(e) => {
                let what =
                    format!("corrupted record (opcode {opcode:#04x}) at byte offset {at}: {e}");
                if strict {
                    return Err(refuse(format!("MCAP: {what}{SKIP_HINT}")));
                }
                damage.stopped_at.get_or_insert(what);
                continue;
            }
        };
        match record {
            // The summary repeats schemas and channels; they were linked from the data section.
            Record::Schema { header, data } if !after_data_end => links
                .add_schema(header, std::borrow::Cow::Owned(data.into_owned()))
                .map_err(|e| mcap_err(path, e))?,
            Record::Channel(c) if !after_data_end => {
                links.add_channel(c).map_err(|e| mcap_err(path, e))?
            }
            Record::Message { header, data } => deliver(&links, &header, &data, &mut damage)?,
            Record::DataEnd(_) => after_data_end = true,
            Record::Statistics(s) => stats = Some(s),
            _ => {}
        }
    }
    damage.messages_recovered = messages;
    damage.last_log_time_ns = span.map(|s| s.1);
    let damaged = damage.truncated
        || damage.stopped_at.is_some()
        || !damage.corrupt_chunks.is_empty()
        || damage.messages_unlinked > 0;
    if !damaged {
        damage.readable_bytes = len;
    }
    Ok(Scan {
        damage: damaged.then_some(damage),
        stats,
        messages,
        span_ns: span,
    })
}

/// The schemas and channels of a finished file's summary section (read with the `mcap` crate's
/// summary reader), `None` when it cannot be read. Moves the file's position.
fn summary_links(file: &mut File, len: u64) -> Option<mcap::read::ChannelAccumulator<'static>> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read, Seek};
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(usize::try_from(len).unwrap_or(usize::MAX)),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).ok()?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(file.seek(to).ok()?),
        }
    }
    reader
        .finish()
        .map(|s| mcap::read::ChannelAccumulator::from_summary(&s))
}

/// The records of one chunk record (`body`: the record without opcode and length), read by the
/// `mcap` crate's linear reader with the chunk's CRC checked before any record is yielded
/// (`prevalidate_chunk_crcs`) and every length bounded by the chunk's, so a crafted chunk can
/// neither pass values before its CRC fails nor make the reader allocate beyond it.
fn chunk_records(body: &[u8]) -> mcap::McapResult<Vec<mcap::records::Record<'static>>> {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(body.len()),
    );
    let mut head = vec![mcap::records::op::CHUNK];
    head.extend_from_slice(&(body.len() as u64).to_le_bytes());
    let mut input: [&[u8]; 2] = [&head, body];
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(need) => {
                let n = fill_from(&mut input, reader.insert(need));
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                out.push(mcap::parse_record(opcode, data)?.into_owned());
            }
        }
    }
    Ok(out)
}

/// Copies the start of `parts` (read one after the other) into `buf`, as far as it fits, and
/// drops what was copied; returns the bytes copied, 0 at the end.
fn fill_from(parts: &mut [&[u8]], buf: &mut [u8]) -> usize {
    let mut n = 0;
    for part in parts.iter_mut() {
        let k = part.len().min(buf.len() - n);
        buf[n..n + k].copy_from_slice(&part[..k]);
        *part = &part[k..];
        n += k;
    }
    n
}

/// The end of an error that a `--skip-corrupt` flag could get past.
const SKIP_HINT: &str = " (`vlca plot` and `vlca replay` take --skip-corrupt to read past it)";

fn bad_chunk(
    damage: &mut Damage,
    strict: bool,
    path: &Path,
    index: u64,
    offset: u64,
    e: &mcap::McapError,
) -> Result<()> {
    if strict {
        return Err(HostError::file(
            path,
            format!("MCAP: corrupted chunk {index} at byte offset {offset}: {e}{SKIP_HINT}"),
        ));
    }
    damage.corrupt_chunks.push(CorruptChunk {
        index,
        offset,
        reason: e.to_string(),
    });
    Ok(())
}

fn bad_link(path: &Path, index: u64, offset: u64, e: mcap::McapError) -> HostError {
    HostError::file(
        path,
        format!("MCAP: chunk {index} at byte offset {offset}: {e}"),
    )
}

/// Every raw frame of a recording with its log time (ns), in file order. A truncated file
/// yields every complete chunk, with the [`Damage`]; a corrupted chunk is refused or skipped as
/// `on_corrupt` says.
pub fn read_frames(path: &Path, on_corrupt: OnCorrupt) -> Result<Recovered<Vec<(u64, CanFrame)>>> {
    read_bus_frames(path, None, on_corrupt)
}

/// The raw frames of bus `bus` of a recording of several (`/vlca/<bus>/frames`); `None`: the
/// one unnamed bus's (`/vlca/frames`), as [`read_frames`]. Damage as there.
pub fn read_bus_frames(
    path: &Path,
    bus: Option<&str>,
    on_corrupt: OnCorrupt,
) -> Result<Recovered<Vec<(u64, CanFrame)>>> {
    let wanted = bus_topic(bus, "frames");
    let mut out = Vec::new();
    let scan = scan(path, on_corrupt, |topic, t, data| {
        if topic != wanted {
            return Ok(());
        }
        let v: Value = serde_json::from_slice(data)
            .map_err(|e| HostError::file(path, format!("bad frame JSON: {e}")))?;
        let id = v["id"].as_u64().unwrap_or(u64::MAX);
        let fd = v["fd"].as_bool().unwrap_or(false);
        let data: Vec<u8> = v["data"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|b| b.as_u64().map(|b| b as u8))
                    .collect()
            })
            .unwrap_or_default();
        let frame = u16::try_from(id)
            .ok()
            .and_then(|id| CanFrame::from_parts(id, &data, fd).ok())
            .ok_or_else(|| {
                HostError::file(path, format!("invalid frame id {id} len {}", data.len()))
            })?;
        out.push((t, frame));
        Ok(())
    })?;
    Ok(Recovered {
        value: out,
        damage: scan.damage,
    })
}

/// Every message of one topic as (log time ns, JSON); damage as in [`read_frames`].
pub fn read_topic(
    path: &Path,
    topic: &str,
    on_corrupt: OnCorrupt,
) -> Result<Recovered<Vec<(u64, Value)>>> {
    let mut out = Vec::new();
    let scan = scan(path, on_corrupt, |t_topic, t, data| {
        if t_topic == topic {
            let v = serde_json::from_slice(data)
                .map_err(|e| HostError::file(path, format!("bad JSON on {topic}: {e}")))?;
            out.push((t, v));
        }
        Ok(())
    })?;
    Ok(Recovered {
        value: out,
        damage: scan.damage,
    })
}

/// What [`inspect`] reports about a recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RecordingInfo {
    /// Messages per topic (checked against the summary's statistics when the file has them).
    pub topics: BTreeMap<String, u64>,
    /// Total messages.
    pub messages: u64,
    /// First and last log time, ns.
    pub span_ns: (u64, u64),
    /// What could not be read; `None` for a clean file with its summary.
    pub damage: Option<Damage>,
}

/// Streams every message (checking chunk CRCs, the data-section and summary CRCs) and, for a
/// clean file, checks the summary's statistics against what was streamed. A truncated file is
/// reported with its [`Damage`] and counts of what was recovered.
pub fn inspect(path: &Path, on_corrupt: OnCorrupt) -> Result<RecordingInfo> {
    let mut topics: BTreeMap<String, u64> = BTreeMap::new();
    let scan = scan(path, on_corrupt, |topic, _, _| {
        *topics.entry(topic.to_string()).or_default() += 1;
        Ok(())
    })?;
    if scan.damage.is_none() {
        let stats = scan
            .stats
            .as_ref()
            .ok_or_else(|| HostError::file(path, "MCAP summary has no statistics"))?;
        if scan.messages != stats.message_count {
            return Err(HostError::file(
                path,
                format!(
                    "summary says {} messages, file holds {}",
                    stats.message_count, scan.messages
                ),
            ));
        }
    }
    Ok(RecordingInfo {
        topics,
        messages: scan.messages,
        span_ns: scan.span_ns.unwrap_or((0, 0)),
        damage: scan.damage,
    })
}

/// Decodes a recorded frame to its message, for replay filters.
pub fn decode_frame(frame: &CanFrame) -> Option<Message> {
    decode(frame).ok().map(|(_, m)| m)
}

#[cfg(test)]
mod tests {

    use super::*;

    #[test]
    fn each_bus_handle_names_its_bus_in_the_topics() {
        let dir = std::env::temp_dir().join(format!("vlca-rec-bus-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("two.mcap");
        let base = Recorder::create(&path, "left=iceoryx2:l right=iceoryx2:r").unwrap();
        let (mut left, mut right) = (base.on_bus(Some("left")), base.on_bus(Some("right")));
        base.finish().unwrap();
        let n = vlca_protocol::NodeId::actuator(2).unwrap();
        let sp = vlca_protocol::encode(
            n,
            &Message::ForceSetpoint {
                force_n: 5.0,
                ff_n: 0.0,
            },
            false,
        )
        .unwrap();
        left.record(1_000, &sp).unwrap();
        right.record(2_000, &sp).unwrap();
        right.record(3_000, &sp).unwrap();
        left.finish().unwrap();
        right.finish().unwrap();
        let info = inspect(&path, OnCorrupt::Refuse).unwrap();
        assert_eq!(info.damage, None, "the last handle closed the file");
        assert_eq!(info.topics["/vlca/left/frames"], 1);
        assert_eq!(info.topics["/vlca/right/frames"], 2);
        assert_eq!(info.topics["/vlca/left/node2/ForceSetpoint"], 1);
        assert_eq!(info.topics["/vlca/right/node2/ForceSetpoint"], 2);
        assert!(!info.topics.contains_key(FRAMES_TOPIC), "{:?}", info.topics);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn field_units_come_from_the_schema_the_host_writes() {
        let snap = "/vlca/node1/TelemetrySnapshot";
        assert_eq!(field_unit(snap, "force_n").as_deref(), Some("N"));
        assert_eq!(field_unit(snap, "winding_temp_c").as_deref(), Some("degC"));
        assert_eq!(
            field_unit(snap, "joint_vel_rad_s").as_deref(),
            Some("rad/s")
        );
        assert_eq!(field_unit(snap, "sequence"), None);
        assert_eq!(
            field_unit("/vlca/node1/ForceSetpoint", "force_n").as_deref(),
            Some("N")
        );
        assert_eq!(field_unit("/elsewhere/Unknown", "force_n"), None);
    }
    use vlca_protocol::{encode, MessageKind, NodeId, Telemetry};

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("vlca-rec-{}-{name}.mcap", std::process::id()))
    }

    #[test]
    fn records_and_reads_back_with_summary() {
        let path = tmp("rt");
        let node = NodeId::actuator(1).unwrap();
        let mut rec = Recorder::create(&path, "test").unwrap();
        let snap = TelemetrySnapshot {
            force_n: 120.5,
            winding_temp_c: 40.0,
            ..TelemetrySnapshot::default()
        };
        let mut sent = Vec::new();
        for i in 0..22u32 {
            let f = encode(
                node,
                &Message::Telemetry(Telemetry::from_snapshot(&snap, i)),
                false,
            )
            .unwrap();
            rec.record(u64::from(i) * 1_000_000, &f).unwrap();
            sent.push(f);
        }
        let sp = encode(
            node,
            &Message::ForceSetpoint {
                force_n: 10.0,
                ff_n: 0.0,
            },
            false,
        )
        .unwrap();
        rec.record(30_000_000, &sp).unwrap();
        sent.push(sp);
        rec.finish().unwrap();

        let frames = read_frames(&path, OnCorrupt::Refuse).unwrap();
        assert_eq!(frames.damage, None);
        let frames = frames.value;
        assert_eq!(frames.iter().map(|(_, f)| *f).collect::<Vec<_>>(), sent);
        let info = inspect(&path, OnCorrupt::Refuse).unwrap();
        assert_eq!(info.damage, None);
        assert_eq!(info.topics[FRAMES_TOPIC], 23);
        assert_eq!(info.topics["/vlca/node1/Telemetry"], 22);
        assert_eq!(info.topics["/vlca/node1/ForceSetpoint"], 1);
        let snaps = read_topic(&path, "/vlca/node1/TelemetrySnapshot", OnCorrupt::Refuse)
            .unwrap()
            .value;
        assert_eq!(snaps.len(), 22);
        assert_eq!(snaps[21].1["force_n"], 120.5);
        assert_eq!(snaps[21].1["winding_temp_c"], 40.0);
        let sp = read_topic(&path, "/vlca/node1/ForceSetpoint", OnCorrupt::Refuse)
            .unwrap()
            .value;
        assert_eq!(sp[0].1["force_n"], 10.0);
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn every_schema_is_an_object_schema_naming_its_fields() {
        for k in MessageKind::ALL {
            let def = k.def();
            let s = message_schema(def);
            assert_eq!(s["type"], "object");
            for f in def.fields {
                assert!(
                    s["properties"].get(f.name).is_some(),
                    "{}.{}",
                    def.name,
                    f.name
                );
            }
        }
    }

    #[test]
    fn bad_file_is_a_file_error() {
        let path = tmp("bad");
        std::fs::write(&path, b"not an mcap").unwrap();
        let e = read_frames(&path, OnCorrupt::Refuse).unwrap_err();
        assert!(matches!(e, HostError::File { .. }), "{e}");
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
        assert!(matches!(
            inspect(Path::new("/nonexistent/x.mcap"), OnCorrupt::Refuse),
            Err(HostError::File { .. })
        ));
        std::fs::remove_file(&path).ok();
    }

    /// One node's 1 kHz classic telemetry (slots rotating) and a setpoint every 10 ms, from
    /// log time 0 for `ms` milliseconds; `at` is called before each millisecond.
    fn record_run(rec: &mut Recorder, ms: u64, mut at: impl FnMut(&mut Recorder, u64)) {
        let node = NodeId::actuator(1).unwrap();
        let snap = TelemetrySnapshot {
            force_n: 120.5,
            bus_v: 24.0,
            winding_temp_c: 40.0,
            ..TelemetrySnapshot::default()
        };
        for i in 0..ms {
            at(rec, i);
            let t = i * 1_000_000;
            let f = encode(
                node,
                &Message::Telemetry(Telemetry::from_snapshot(&snap, i as u32)),
                false,
            )
            .unwrap();
            rec.record(t, &f).unwrap();
            if i % 10 == 0 {
                let sp = Message::ForceSetpoint {
                    force_n: i as f32,
                    ff_n: 0.0,
                };
                rec.record(t + 1000, &encode(node, &sp, false).unwrap())
                    .unwrap();
            }
        }
    }

    #[test]
    fn a_killed_recorder_leaves_every_closed_chunk_readable() {
        // What SIGKILL leaves: the file as the OS holds it while the recorder is still running
        // (the recorder flushes each chunk it closes), without summary or footer.
        let path = tmp("live");
        let cut = tmp("cut");
        let mut rec = Recorder::create(&path, "test").unwrap();
        let kill_ms = 1900;
        record_run(&mut rec, kill_ms + 1, |_, i| {
            if i == kill_ms {
                std::fs::copy(&path, &cut).unwrap();
            }
        });
        rec.finish().unwrap();
        let whole = read_frames(&path, OnCorrupt::Refuse).unwrap();
        assert_eq!(whole.damage, None);

        let got = read_frames(&cut, OnCorrupt::Refuse).unwrap();
        let d = got.damage.clone().expect("a truncated file is reported");
        assert!(d.truncated, "{d:?}");
        assert!(d.corrupt_chunks.is_empty(), "{d:?}");
        let last_ms = got.value.last().unwrap().0 / 1_000_000;
        // At most the open chunk is lost: one chunk span of log time.
        assert!(
            kill_ms - last_ms <= CHUNK_SPAN_NS / 1_000_000,
            "last recovered frame at {last_ms} ms, killed at {kill_ms} ms"
        );
        // What was recovered is exactly the start of the whole recording.
        assert_eq!(got.value[..], whole.value[..got.value.len()]);
        println!(
            "killed at log time {kill_ms} ms: recovered {} of the {} frames recorded by then, \
             the last at {last_ms} ms; {} bytes readable, {} unreadable",
            got.value.len(),
            whole
                .value
                .iter()
                .filter(|(t, _)| *t < kill_ms * 1_000_000)
                .count(),
            d.readable_bytes,
            d.unreadable_bytes
        );
        assert!(d.unreadable_bytes > 0 && d.readable_bytes > 0, "{d:?}");
        let len = std::fs::metadata(&cut).unwrap().len();
        assert_eq!(d.readable_bytes + d.unreadable_bytes, len);
        let text = d.to_string();
        assert!(
            text.starts_with(&format!(
                "recovered {} messages of a truncated recording",
                d.messages_recovered
            )),
            "{text}"
        );
        let info = inspect(&cut, OnCorrupt::Refuse).unwrap();
        assert_eq!(info.damage, Some(d.clone()));
        assert_eq!(info.topics[FRAMES_TOPIC], got.value.len() as u64);
        // A recorder killed before its first chunk closed leaves a readable, empty recording.
        let tiny = tmp("tiny");
        let mut rec = Recorder::create(&path, "test").unwrap();
        record_run(&mut rec, 50, |_, i| {
            if i == 49 {
                std::fs::copy(&path, &tiny).unwrap();
            }
        });
        drop(rec);
        let got = read_frames(&tiny, OnCorrupt::Refuse).unwrap();
        assert!(got.value.is_empty());
        assert!(got.damage.unwrap().truncated);
        for p in [&path, &cut, &tiny] {
            std::fs::remove_file(p).ok();
        }
    }

    #[test]
    fn a_quiet_bus_is_flushed_by_time() {
        let path = tmp("quiet");
        let cut = tmp("quiet-cut");
        let mut rec = Recorder::create(&path, "test").unwrap();
        record_run(&mut rec, 20, |_, _| {});
        // Nothing more arrives; the recorder's poll loop flushes once the chunk is old enough.
        assert!(!rec.flush_due(100_000_000).unwrap());
        assert!(rec.flush_due(20_000_000 + CHUNK_SPAN_NS).unwrap());
        std::fs::copy(&path, &cut).unwrap();
        let got = read_frames(&cut, OnCorrupt::Refuse).unwrap();
        assert_eq!(got.value.len(), 22, "every frame is on disk");
        drop(rec);
        std::fs::remove_file(&path).ok();
        std::fs::remove_file(&cut).ok();
    }

    /// Byte offset of the first occurrence of `needle` in `hay`.
    fn find(hay: &[u8], needle: &[u8]) -> usize {
        hay.windows(needle.len())
            .position(|w| w == needle)
            .expect("pattern in the file")
    }

    #[test]
    fn a_flipped_chunk_byte_is_refused_or_skipped() {
        let path = tmp("crc");
        let mut rec = Recorder::create(&path, "test").unwrap();
        record_run(&mut rec, 1000, |_, _| {});
        rec.finish().unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        // A setpoint's value inside the first chunk: 10.0 N becomes 90.0 N.
        let at = find(&bytes, b"\"force_n\":10.0") + b"\"force_n\":".len();
        bytes[at] = b'9';
        let bad = tmp("crc-bad");
        std::fs::write(&bad, &bytes).unwrap();
        let topic = "/vlca/node1/ForceSetpoint";
        let e = read_topic(&bad, topic, OnCorrupt::Refuse).unwrap_err();
        let text = e.to_string();
        println!("flipped byte at offset {at}: {text}");
        assert!(matches!(e, HostError::File { .. }), "{text}");
        assert!(
            text.contains("corrupted chunk 0 at byte offset") && text.contains("CRC"),
            "{text}"
        );
        assert!(read_frames(&bad, OnCorrupt::Refuse).is_err());
        assert!(inspect(&bad, OnCorrupt::Refuse).is_err());
        // Skipping: the corrupted value never appears, the chunk is reported, the rest is read.
        let got = read_topic(&bad, topic, OnCorrupt::Skip).unwrap();
        let d = got.damage.expect("reported");
        assert_eq!(d.corrupt_chunks.len(), 1, "{d:?}");
        assert_eq!(d.corrupt_chunks[0].index, 0);
        // The channels defined in the skipped chunk come from the summary.
        assert_eq!(d.messages_unlinked, 0, "{d:?}");
        assert!(d.corrupt_chunks[0].offset < at as u64);
        assert!(got.value.iter().all(|(_, v)| v["force_n"] != 90.0));
        assert!(!got.value.is_empty());
        assert!(d.to_string().contains("skipped corrupted chunk 0"), "{d}");
        std::fs::remove_file(&path).ok();
        std::fs::remove_file(&bad).ok();
    }

    #[test]
    fn damaged_files_never_panic() {
        // A cheap deterministic fuzz: byte flips, cut lengths and overwritten length fields of
        // a real recording through every reader, in both modes.
        let path = tmp("fuzz");
        let mut rec = Recorder::create(&path, "test").unwrap();
        record_run(&mut rec, 600, |_, _| {});
        rec.finish().unwrap();
        let clean = std::fs::read(&path).unwrap();
        let bad = tmp("fuzz-bad");
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for round in 0..200 {
            let mut b = clean.clone();
            let at = (next() % b.len() as u64) as usize;
            match round % 4 {
                0 => b[at] ^= 1 << (next() % 8),
                1 => b.truncate(at),
                // A length field gone wild: eight bytes of 0xFF.
                2 => b[at..(at + 8).min(clean.len())].fill(0xFF),
                _ => {
                    b[at] ^= 0x80;
                    b.truncate(b.len() - (next() % 64) as usize);
                }
            }
            std::fs::write(&bad, &b).unwrap();
            for mode in [OnCorrupt::Refuse, OnCorrupt::Skip] {
                let _ = read_frames(&bad, mode);
                let _ = read_topic(&bad, "/vlca/node1/TelemetrySnapshot", mode);
                let _ = inspect(&bad, mode);
            }
        }
        std::fs::remove_file(&path).ok();
        std::fs::remove_file(&bad).ok();
    }

    #[test]
    fn a_device_or_pipe_is_not_read() {
        for p in ["/dev/zero", "/dev/null", "/tmp"] {
            let e = read_topic(Path::new(p), "/x", OnCorrupt::Refuse).unwrap_err();
            assert!(e.to_string().contains("not a regular file"), "{p}: {e}");
            assert!(read_frames(Path::new(p), OnCorrupt::Skip).is_err());
            assert!(inspect(Path::new(p), OnCorrupt::Skip).is_err());
        }
    }

    #[test]
    fn an_existing_file_is_not_overwritten_unless_allowed() {
        let path = tmp("exists");
        std::fs::write(&path, b"precious").unwrap();
        let e = Recorder::create_new(&path, "test", Overwrite::Refuse)
            .err()
            .expect("refused");
        assert!(e.to_string().contains("--force"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"precious");
        Recorder::create_new(&path, "test", Overwrite::Allow)
            .unwrap()
            .finish()
            .unwrap();
        assert_eq!(inspect(&path, OnCorrupt::Refuse).unwrap().messages, 0);
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn snapshot_fields_are_null_until_their_slot_arrives() {
        let path = tmp("nulls");
        let mut rec = Recorder::create(&path, "test").unwrap();
        record_run(&mut rec, 30, |_, _| {});
        rec.finish().unwrap();
        let snaps = read_topic(&path, "/vlca/node1/TelemetrySnapshot", OnCorrupt::Refuse)
            .unwrap()
            .value;
        // Slot i arrives with frame i (Telemetry::from_snapshot(_, i) carries slot i % 11).
        let first = &snaps[0].1;
        assert_eq!(first["force_n"], 120.5);
        assert_eq!(first["state"], "disabled");
        for field in [
            "bus_v",
            "winding_temp_c",
            "load_cell_n",
            "i_q_a",
            "sequence",
        ] {
            assert!(first[field].is_null(), "{field}: {first}");
        }
        assert!(snaps[5].1["bus_v"].is_null(), "{}", snaps[5].1);
        assert_eq!(snaps[6].1["bus_v"], 24.0);
        assert!(snaps[6].1["winding_temp_c"].is_null());
        assert_eq!(snaps[7].1["winding_temp_c"], 40.0);
        // Once every slot has come round, nothing is null but "never derate".
        let last = &snaps[29].1;
        for (k, v) in last.as_object().unwrap() {
            if ![
                "time_to_derate_s",
                "command_age_s",
                "instance",
                "duplicate_instances",
            ]
            .contains(&k.as_str())
            {
                assert!(!v.is_null(), "{k}: {last}");
            }
        }
        std::fs::remove_file(&path).ok();
    }
}
