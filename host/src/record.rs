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

use serde_json::{json, Map, Value};
use vlca_protocol::schema::{FieldKind, MessageDef, Mux};
use vlca_protocol::{decode, CanFrame, Message, TelemetrySnapshot};

use crate::client::{Instances, TelemetryBook};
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
    let num = |d: &str| json!({"type": ["number", "null"], "description": d});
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
            "time_to_derate_s": num("time before derating [s]; null = never"),
            "command_age_s": num("age of the last command [s]; null = none yet"),
            "sequence": {"type": "integer"},
            "state": {"type": "string"},
            "mode": {"type": "string"},
            "controller": {"type": "string"},
            "fault": {"type": "string"},
            "instance": {"type": ["integer", "null"], "description": "latest heartbeat instance nonce; null = no heartbeat yet"},
            "duplicate_id": {"type": "boolean", "description": "two heartbeat instance nonces seen for this id within 500 ms: two nodes share it"},
            "duplicate_instances": {"type": ["array", "null"], "items": {"type": "integer"}, "description": "the two nonces when duplicate_id"}
        },
        "required": ["node", "force_n", "joint_pos_rad"]
    })
}

/// A snapshot as JSON, with the node's heartbeat instance nonces when known (a duplicate id is
/// flagged in `duplicate_id`).
pub fn snapshot_json(node: u8, s: &TelemetrySnapshot, ids: Option<&Instances>) -> Value {
    let dup = ids.and_then(|i| i.duplicate);
    json!({
        "node": node,
        "force_n": finite(s.force_n),
        "load_cell_n": finite(s.load_cell_n),
        "motor_pos_rad": finite(s.motor_pos_rad),
        "motor_vel_rad_s": finite(s.motor_vel_rad_s),
        "joint_pos_rad": finite(s.joint_pos_rad),
        "joint_vel_rad_s": finite(s.joint_vel_rad_s),
        "i_q_a": finite(s.i_q_a),
        "bus_v": finite(s.bus_v),
        "winding_temp_c": finite(s.winding_temp_c),
        "housing_temp_c": finite(s.housing_temp_c),
        "time_to_derate_s": finite(s.time_to_derate_s),
        "command_age_s": finite(s.command_age_s),
        "sequence": s.sequence,
        "state": s.status.state.name(),
        "mode": s.status.mode.name(),
        "controller": s.status.controller.name(),
        "fault": s.status.fault.name(),
        "instance": ids.and_then(Instances::latest),
        "duplicate_id": dup.is_some(),
        "duplicate_instances": dup.map(|(a, b)| [a, b]),
    })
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

/// Writes an MCAP recording frame by frame.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    schemas: HashMap<&'static str, u16>,
    seq: u32,
    book: TelemetryBook,
    frames: u64,
}

fn mcap_err(path: &Path, e: mcap::McapError) -> HostError {
    HostError::file(path, format!("MCAP: {e}"))
}

impl Recorder {
    /// Creates (or truncates) `path`; `bus` is stored in the file's metadata.
    pub fn create(path: &Path, bus: &str) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| HostError::file(dir, e))?;
        }
        let file = File::create(path).map_err(|e| HostError::file(path, e))?;
        let opts = mcap::WriteOptions::new()
            .compression(None)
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
            path: path.to_path_buf(),
            writer,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            seq: 0,
            book: TelemetryBook::default(),
            frames: 0,
        })
    }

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

    /// Records one frame seen at `t_ns` (nanoseconds, any epoch; `vlca` uses Unix time).
    pub fn record(&mut self, t_ns: u64, frame: &CanFrame) -> Result<()> {
        self.frames += 1;
        let decoded = message_json(frame);
        let raw = json!({
            "id": frame.id().raw(),
            "fd": frame.is_fd(),
            "data": frame.data(),
            "message": decoded.as_ref().map(|(_, d, _)| d.name),
        });
        let ch = self.channel(FRAMES_TOPIC, "CanFrame", frame_schema)?;
        self.write(ch, t_ns, &raw)?;
        let Some((node, def, v)) = decoded else {
            return Ok(());
        };
        let topic = if node == 0 {
            format!("/vlca/broadcast/{}", def.name)
        } else {
            format!("/vlca/node{node}/{}", def.name)
        };
        let ch = self.channel(&topic, def.name, || message_schema(def))?;
        self.write(ch, t_ns, &v)?;
        if let Some(n) = self.book.update_at(frame, t_ns) {
            if let Some(s) = self.book.nodes.get(&n).copied() {
                let topic = format!("/vlca/node{n}/TelemetrySnapshot");
                let ch = self.channel(&topic, "TelemetrySnapshot", snapshot_schema)?;
                let v = snapshot_json(n, &s, self.book.instances.get(&n));
                self.write(ch, t_ns, &v)?;
            }
        }
        Ok(())
    }

    /// Frames recorded so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(|e| mcap_err(&self.path, e))?;
        Ok(())
    }
}

fn load(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| HostError::file(path, e))
}

/// Every raw frame of a recording with its log time (ns), in file order.
pub fn read_frames(path: &Path) -> Result<Vec<(u64, CanFrame)>> {
    let buf = load(path)?;
    let mut out = Vec::new();
    let stream = mcap::MessageStream::new(&buf).map_err(|e| mcap_err(path, e))?;
    for m in stream {
        let m = m.map_err(|e| mcap_err(path, e))?;
        if m.channel.topic != FRAMES_TOPIC {
            continue;
        }
        let v: Value = serde_json::from_slice(&m.data)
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
        out.push((m.log_time, frame));
    }
    Ok(out)
}

/// Every message of one topic as (log time ns, JSON).
pub fn read_topic(path: &Path, topic: &str) -> Result<Vec<(u64, Value)>> {
    let buf = load(path)?;
    let mut out = Vec::new();
    let stream = mcap::MessageStream::new(&buf).map_err(|e| mcap_err(path, e))?;
    for m in stream {
        let m = m.map_err(|e| mcap_err(path, e))?;
        if m.channel.topic == topic {
            let v = serde_json::from_slice(&m.data)
                .map_err(|e| HostError::file(path, format!("bad JSON on {topic}: {e}")))?;
            out.push((m.log_time, v));
        }
    }
    Ok(out)
}

/// What [`inspect`] reports about a recording.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RecordingInfo {
    /// Messages per topic, from the summary's statistics.
    pub topics: BTreeMap<String, u64>,
    /// Total messages.
    pub messages: u64,
    /// First and last log time, ns.
    pub span_ns: (u64, u64),
}

/// Reads the summary (with its CRC) and streams every message (checking chunk CRCs).
pub fn inspect(path: &Path) -> Result<RecordingInfo> {
    let buf = load(path)?;
    let summary = mcap::Summary::read(&buf)
        .map_err(|e| mcap_err(path, e))?
        .ok_or_else(|| HostError::file(path, "MCAP file has no summary section"))?;
    let stats = summary
        .stats
        .as_ref()
        .ok_or_else(|| HostError::file(path, "MCAP summary has no statistics"))?;
    let mut topics = BTreeMap::new();
    for (id, n) in &stats.channel_message_counts {
        if let Some(ch) = summary.channels.get(id) {
            topics.insert(ch.topic.clone(), *n);
        }
    }
    let mut streamed = 0u64;
    for m in mcap::MessageStream::new(&buf).map_err(|e| mcap_err(path, e))? {
        m.map_err(|e| mcap_err(path, e))?;
        streamed += 1;
    }
    if streamed != stats.message_count {
        return Err(HostError::file(
            path,
            format!(
                "summary says {} messages, file holds {streamed}",
                stats.message_count
            ),
        ));
    }
    Ok(RecordingInfo {
        topics,
        messages: stats.message_count,
        span_ns: (stats.message_start_time, stats.message_end_time),
    })
}

/// Decodes a recorded frame to its message, for replay filters.
pub fn decode_frame(frame: &CanFrame) -> Option<Message> {
    decode(frame).ok().map(|(_, m)| m)
}

#[cfg(test)]
mod tests {
    use super::*;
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

        let frames = read_frames(&path).unwrap();
        assert_eq!(frames.iter().map(|(_, f)| *f).collect::<Vec<_>>(), sent);
        let info = inspect(&path).unwrap();
        assert_eq!(info.topics[FRAMES_TOPIC], 23);
        assert_eq!(info.topics["/vlca/node1/Telemetry"], 22);
        assert_eq!(info.topics["/vlca/node1/ForceSetpoint"], 1);
        let snaps = read_topic(&path, "/vlca/node1/TelemetrySnapshot").unwrap();
        assert_eq!(snaps.len(), 22);
        assert_eq!(snaps[21].1["force_n"], 120.5);
        assert_eq!(snaps[21].1["winding_temp_c"], 40.0);
        let sp = read_topic(&path, "/vlca/node1/ForceSetpoint").unwrap();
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
        assert!(matches!(read_frames(&path), Err(HostError::File { .. })));
        assert!(matches!(
            inspect(Path::new("/nonexistent/x.mcap")),
            Err(HostError::File { .. })
        ));
        std::fs::remove_file(&path).ok();
    }
}
