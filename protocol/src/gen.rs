//! Generators (host side, `std` feature): the DBC file and the generated tables of
//! `docs/protocol.md`, all from [`crate::schema`].
//!
//! The repo command is `cargo run -p vlca-protocol --features std --example gen -- all`; tests
//! regenerate in memory and fail when the committed files are stale.

use core::fmt::Write as _;
use std::format;
use std::string::{String, ToString};
use std::vec::Vec;

use crate::busload::{self, Bus, TelemetryChoice};
use crate::message::{encode, Message, Telemetry, TelemetrySnapshot};
use crate::param::{WhileEnabled, PARAMS};
use crate::schema::{
    Addressing, Direction, Field, FieldKind, MessageDef, MessageKind, Mux, MESSAGES,
};
use crate::types::{ControlMode, ForceController, NodeId, NodeState, NodeStatus};
use crate::{FaultCode, PROTOCOL_HASH};

/// Number of decimals needed to print multiples of `scale` exactly.
fn decimals(scale: f32) -> usize {
    let s = format!("{scale}");
    s.split_once('.').map_or(0, |(_, frac)| frac.len())
}

/// `raw * scale`, printed with the scale's decimals.
fn scaled_text(raw: i64, scale: f32) -> String {
    let d = decimals(scale);
    let exact: f64 = format!("{scale}").parse().unwrap_or(f64::from(scale));
    format!("{:.*}", d, raw as f64 * exact)
}

fn node_name(n: u8) -> String {
    format!("Node{n}")
}

/// The ids a message occupies, with the DBC message-name suffix and the low id bits.
fn instances(def: &MessageDef) -> Vec<(String, u8)> {
    match def.addressing {
        Addressing::Broadcast => std::vec![(String::new(), 0)],
        Addressing::Group => (0..=NodeId::MAX).map(|g| (format!("_g{g}"), g)).collect(),
        Addressing::NodeOrAll => core::iter::once(("_all".to_string(), 0))
            .chain((1..=NodeId::MAX).map(|n| (format!("_n{n}"), n)))
            .collect(),
        Addressing::Node => (1..=NodeId::MAX).map(|n| (format!("_n{n}"), n)).collect(),
    }
}

fn all_nodes() -> String {
    (1..=NodeId::MAX)
        .map(node_name)
        .collect::<Vec<_>>()
        .join(",")
}

/// The DBC file (Vector format; CAN FD frames marked with `VFrameFormat`).
pub fn dbc() -> String {
    let mut o = String::new();
    let _ = writeln!(o, "VERSION \"vlca-protocol v1 {PROTOCOL_HASH:#010x}\"");
    o.push_str(
        "\n\nNS_ :\n\tCM_\n\tBA_DEF_\n\tBA_\n\tVAL_\n\tBA_DEF_DEF_\n\tSIG_VALTYPE_\n\nBS_:\n\n",
    );
    let _ = writeln!(o, "BU_: Host {}", all_nodes().replace(',', " "));
    o.push('\n');
    let mut comments = String::new();
    let mut vals = String::new();
    let mut valtypes = String::new();
    let mut attrs = String::new();
    for def in &MESSAGES {
        for (suffix, low) in instances(def) {
            let id = def.kind.can_id(low);
            let (sender, receivers) = match (def.direction, def.addressing) {
                (Direction::NodeToHost, _) => (node_name(low), "Host".to_string()),
                (Direction::HostToNode, Addressing::Node) => ("Host".to_string(), node_name(low)),
                (Direction::HostToNode, Addressing::NodeOrAll) if low != 0 => {
                    ("Host".to_string(), node_name(low))
                }
                (Direction::HostToNode, _) => ("Host".to_string(), all_nodes()),
            };
            let _ = writeln!(o, "BO_ {id} {}{suffix}: {} {sender}", def.name, def.len);
            for f in def.fields {
                let mux = match f.mux {
                    Mux::None => String::new(),
                    Mux::Selector => " M".to_string(),
                    Mux::Slot(n) => format!(" m{n}"),
                };
                let (lo, hi) = f.raw_range();
                let (scale, min, max) = match f.kind {
                    FieldKind::Float32 => ("1".to_string(), "0".to_string(), "0".to_string()),
                    _ => (
                        format!("{}", f.scale),
                        scaled_text(lo, f.scale),
                        scaled_text(hi, f.scale),
                    ),
                };
                let sign = if f.signed { '-' } else { '+' };
                let _ = writeln!(
                    o,
                    " SG_ {}{mux} : {}|{}@1{sign} ({scale},0) [{min}|{max}] \"{}\" {receivers}",
                    f.name, f.start, f.bits, f.unit
                );
                let _ = writeln!(comments, "CM_ SG_ {id} {} \"{}\";", f.name, f.doc);
                match f.kind {
                    FieldKind::Enum(names) => {
                        let mut line = format!("VAL_ {id} {}", f.name);
                        for (i, n) in names.iter().enumerate() {
                            if !n.is_empty() {
                                let _ = write!(line, " {i} \"{n}\"");
                            }
                        }
                        let _ = writeln!(vals, "{line} ;");
                    }
                    FieldKind::ScaledInfMax => {
                        let _ = writeln!(vals, "VAL_ {id} {} {hi} \"infinite\" ;", f.name);
                    }
                    FieldKind::Float32 => {
                        let _ = writeln!(valtypes, "SIG_VALTYPE_ {id} {} : 1;", f.name);
                    }
                    FieldKind::Scaled | FieldKind::Integer | FieldKind::Crc8 => {}
                }
            }
            o.push('\n');
            let _ = writeln!(comments, "CM_ BO_ {id} \"{}\";", def.doc);
            let _ = writeln!(
                attrs,
                "BA_ \"VFrameFormat\" BO_ {id} {};",
                if def.fd_only { 14 } else { 0 }
            );
        }
    }
    let _ = writeln!(
        o,
        "CM_ \"vlca CAN protocol v1, protocol hash {PROTOCOL_HASH:#010x}. Generated by \
         `cargo run -p vlca-protocol --features std --example gen -- dbc`; do not edit.\";"
    );
    o.push_str(&comments);
    o.push_str(
        "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\
         \"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\
         \"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\
         \"ExtendedCAN_FD\";\n",
    );
    o.push_str("BA_DEF_ \"BusType\" STRING ;\n");
    o.push_str("BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";\n");
    o.push_str("BA_DEF_DEF_ \"BusType\" \"CAN FD\";\n");
    o.push_str("BA_ \"BusType\" \"CAN FD\";\n");
    o.push_str(&attrs);
    o.push_str(&vals);
    o.push_str(&valtypes);
    o
}

/// One golden-bytes case: a message, its encoding, and the bytes it must produce.
#[derive(Clone, Copy, Debug)]
pub struct GoldenCase {
    /// Short label (docs table).
    pub label: &'static str,
    /// Node (or broadcast).
    pub node: NodeId,
    /// The message.
    pub msg: Message,
    /// CAN FD framing.
    pub fd: bool,
    /// Expected CAN id.
    pub id: u16,
    /// Expected payload, hex bytes separated by spaces.
    pub hex: &'static str,
}

/// The node status of the golden cases.
pub const STATUS: NodeStatus = NodeStatus {
    state: NodeState::Enabled,
    mode: ControlMode::Force,
    controller: ForceController::PdMDob,
    fault: FaultCode::None,
};

/// A representative full telemetry snapshot (golden cases, docs).
pub const SNAPSHOT: TelemetrySnapshot = TelemetrySnapshot {
    force_n: 860.0,
    load_cell_n: 855.5,
    motor_pos_rad: 123.4567,
    motor_vel_rad_s: -250.0,
    joint_pos_rad: 0.75,
    joint_vel_rad_s: -2.5,
    i_q_a: 6.5,
    bus_v: 48.2,
    winding_temp_c: 115.0,
    housing_temp_c: 41.25,
    time_to_derate_s: 42.0,
    command_age_s: 0.0012,
    sequence: 4660,
    status: STATUS,
};

/// The block of the `UpdateDataFd` golden case: bytes 0, 1, ..., 61.
pub const FD_BLOCK: [u8; crate::update::FD_BLOCK_LEN] = {
    let mut b = [0u8; crate::update::FD_BLOCK_LEN];
    let mut i = 0;
    while i < b.len() {
        b[i] = i as u8;
        i += 1;
    }
    b
};

/// The classic telemetry frame of [`SNAPSHOT`] for rotation `index` (golden cases).
pub fn tm(index: u32) -> Message {
    Message::Telemetry(Telemetry::from_snapshot(&SNAPSHOT, index))
}

/// Every golden case: at least one per message kind, every telemetry slot, FD framing. The
/// cases are written beside their messages in [`crate::table`].
pub fn golden_cases() -> Vec<GoldenCase> {
    crate::table::golden_cases()
}

/// Hex bytes separated by spaces.
pub fn hex(data: &[u8]) -> String {
    data.iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The golden-bytes table of `docs/protocol.md`, rendered from what the encoder produces.
pub fn golden_table() -> String {
    let mut o =
        String::from("| message | node | framing | id | payload (hex) |\n|---|---|---|---|---|\n");
    for c in golden_cases() {
        let (id, data) = match encode(c.node, &c.msg, c.fd) {
            Ok(f) => (format!("0x{:03x}", f.id().raw()), hex(f.data())),
            Err(e) => ("error".to_string(), e.to_string()),
        };
        let _ = writeln!(
            o,
            "| {} | {} | {} | {id} | `{data}` |",
            c.label,
            c.node,
            if c.fd { "FD" } else { "classic" }
        );
    }
    o
}

fn field_type(f: &Field) -> String {
    let base = if f.signed { "i" } else { "u" };
    match f.kind {
        FieldKind::Float32 => "f32".to_string(),
        FieldKind::Enum(_) => format!("enum u{}", f.bits),
        _ => format!("{base}{}", f.bits),
    }
}

fn field_row(f: &Field) -> String {
    let (lo, hi) = f.raw_range();
    let (res, range) = match f.kind {
        FieldKind::Scaled => (
            format!("{} {}", f.scale, f.unit),
            format!(
                "{} .. {}",
                scaled_text(lo, f.scale),
                scaled_text(hi, f.scale)
            ),
        ),
        FieldKind::ScaledInfMax => (
            format!("{} {}", f.scale, f.unit),
            format!("0 .. {}; {hi} = infinite", scaled_text(hi - 1, f.scale)),
        ),
        FieldKind::Integer => ("1".to_string(), format!("{lo} .. {hi}")),
        FieldKind::Enum(names) => (
            "-".to_string(),
            names
                .iter()
                .enumerate()
                .filter(|(_, n)| !n.is_empty())
                .map(|(i, n)| format!("{i} {n}"))
                .collect::<Vec<_>>()
                .join(", "),
        ),
        FieldKind::Float32 => ("IEEE-754".to_string(), "see parameter table".to_string()),
        FieldKind::Crc8 => (
            "-".to_string(),
            "CRC-8/AUTOSAR, written by the encoder, checked by the decoder".to_string(),
        ),
    };
    let slot = match f.mux {
        Mux::None => String::new(),
        Mux::Selector => " (selector)".to_string(),
        Mux::Slot(n) => format!(" [slot {n}]"),
    };
    format!(
        "| `{}`{slot} | {}..{} | {} | {} | {} | {} |",
        f.name,
        f.start,
        f.start + u16::from(f.bits) - 1,
        field_type(f),
        res.trim(),
        range,
        f.doc
    )
}

/// Per-message field tables for `docs/protocol.md`.
pub fn message_tables() -> String {
    let mut o = String::new();
    for def in &MESSAGES {
        let ids = match def.addressing {
            Addressing::Broadcast => format!("0x{:03x}", def.kind.can_id(0)),
            Addressing::Node => format!(
                "0x{:03x}..0x{:03x}",
                def.kind.can_id(1),
                def.kind.can_id(15)
            ),
            _ => format!(
                "0x{:03x}..0x{:03x}",
                def.kind.can_id(0),
                def.kind.can_id(15)
            ),
        };
        let addressing = match def.addressing {
            Addressing::Broadcast => "broadcast",
            Addressing::Group => "low bits = group 0..15",
            Addressing::NodeOrAll => "low bits = node 1..15, or 0 = all",
            Addressing::Node => "low bits = node 1..15",
        };
        let dir = match def.direction {
            Direction::HostToNode => "host -> node",
            Direction::NodeToHost => "node -> host",
        };
        let _ = writeln!(
            o,
            "#### {} (kind 0x{:02x}, id {ids})\n\n{}; {} bytes{}; {addressing}; {dir}.\n",
            def.name,
            def.kind as u8,
            def.doc,
            def.len,
            if def.fd_only { ", CAN FD only" } else { "" }
        );
        if def.fields.is_empty() {
            o.push_str("No payload.\n\n");
            continue;
        }
        o.push_str(
            "| field | bits | type | resolution | range | meaning |\n|---|---|---|---|---|---|\n",
        );
        for f in def.fields {
            o.push_str(&field_row(f));
            o.push('\n');
        }
        o.push('\n');
    }
    o
}

fn num(x: f32) -> String {
    if x.abs() >= 1.0e5 {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// The parameter table for `docs/protocol.md`.
pub fn param_table() -> String {
    let mut o = String::from(
        "| id | name | unit | min | max | integer | while enabled | description |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for p in &PARAMS {
        let we = if p.read_only {
            "read-only"
        } else {
            match p.while_enabled {
                WhileEnabled::Never => "no",
                WhileEnabled::Any => "yes",
                WhileEnabled::LowerOnly => "lower only",
            }
        };
        let _ = writeln!(
            o,
            "| {} | `{}` | {} | {} | {} | {} | {we} | {} |",
            p.id.number(),
            p.name,
            p.unit,
            num(p.min),
            num(p.max),
            if p.integer { "yes" } else { "no" },
            p.doc
        );
    }
    o
}

/// The frame-length rows of the bus-load table: messages of equal payload length (a test checks
/// that), lengths taken from the schema.
const BUSLOAD_ROWS: [&[MessageKind]; 5] = [
    &[
        MessageKind::Telemetry,
        MessageKind::GroupSetpoint,
        MessageKind::Fault,
        MessageKind::JointImpedanceSetpoint,
        MessageKind::Heartbeat,
    ],
    &[MessageKind::JointPositionSetpoint],
    &[MessageKind::ParamAck],
    &[MessageKind::ForceSetpoint],
    &[MessageKind::TelemetryFd],
];

/// The bus-load figures for `docs/protocol.md`.
pub fn busload_report() -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "Worst-case stuffed frame lengths used (from `protocol/src/busload.rs`):\n"
    );
    o.push_str("| frame | bytes | classic bits | FD nominal bits | FD data bits | classic 1 Mbit/s | FD 1/5 Mbit/s |\n|---|---|---|---|---|---|---|\n");
    for kinds in BUSLOAD_ROWS {
        let name = kinds
            .iter()
            .map(|k| k.def().name)
            .collect::<Vec<_>>()
            .join(", ");
        let len = kinds.first().map_or(0, |k| u32::from(k.def().len));
        let fdb = busload::fd_frame_bits(len);
        let classic = if len <= 8 {
            format!("{}", busload::classic_frame_bits(len))
        } else {
            "-".to_string()
        };
        let classic_us = if len <= 8 {
            format!(
                "{:.1} us",
                busload::CLASSIC_1M.frame_ns(len as usize) as f32 / 1000.0
            )
        } else {
            "-".to_string()
        };
        let _ = writeln!(
            o,
            "| {name} | {len} | {classic} | {} | {} | {classic_us} | {:.1} us |",
            fdb.nominal,
            fdb.data,
            busload::FD_1M_5M.frame_ns(len as usize) as f32 / 1000.0
        );
    }
    o.push_str(
        "\nPer 1 kHz cycle: `ceil(N/4)` group-setpoint frames + one telemetry frame per node, \
         plus heartbeats at 10 Hz (averaged):\n\n",
    );
    o.push_str("| bus | telemetry frame | actuators | frames per cycle | busy per 1 ms | worst-case load | max actuators under 80 % |\n|---|---|---|---|---|---|---|\n");
    let rows: [(&str, Bus, TelemetryChoice, &str, &[u32]); 4] = [
        (
            "classic 1 Mbit/s",
            busload::CLASSIC_1M,
            TelemetryChoice::Fast,
            "Telemetry (8 B)",
            &[2, 4, 5],
        ),
        (
            "CAN FD 1/5 Mbit/s",
            busload::FD_1M_5M,
            TelemetryChoice::Fast,
            "Telemetry (8 B)",
            &[8, 10, 11],
        ),
        (
            "CAN FD 1/5 Mbit/s",
            busload::FD_1M_5M,
            TelemetryChoice::Full,
            "TelemetryFd (32 B)",
            &[4, 6, 7],
        ),
        (
            "CAN FD 1/5 Mbit/s",
            busload::FD_1M_5M,
            TelemetryChoice::Alternate,
            "TelemetryFd / Telemetry alternating",
            &[8, 9],
        ),
    ];
    let mut summary = String::new();
    for (bus_name, bus, tmc, tname, counts) in rows {
        let max = busload::max_nodes(&bus, tmc, 1000, 10, 0.8).unwrap_or(0);
        for &nodes in counts {
            match busload::cycle_load(&bus, nodes, tmc, 1000, 10) {
                Ok(l) => {
                    let _ = writeln!(
                        o,
                        "| {bus_name} | {tname} | {nodes} | {} | {:.1} us | {:.1} % | {max} |",
                        l.group_frames + nodes,
                        l.busy_ns as f32 / 1000.0,
                        100.0 * l.load()
                    );
                }
                Err(e) => {
                    let _ = writeln!(o, "| {bus_name} | {tname} | {nodes} | error: {e} | | | |");
                }
            }
        }
        let _ = writeln!(
            summary,
            "- {bus_name}, {tname} from every actuator: **{max} actuators** at 1 kHz under 80 %."
        );
    }
    // Without group frames: per-node 8-byte command + 8-byte telemetry.
    let per_node = 2 * busload::CLASSIC_1M.frame_ns(8);
    let _ = writeln!(
        o,
        "\nSummary (max actuators is also limited to 15 by the 4-bit node id):\n\n{summary}\
         - For comparison, per-node 8-byte commands plus 8-byte telemetry on classic CAN need \
         {:.1} us per actuator per cycle: 4 actuators = {:.1} % before heartbeats, over the \
         80 % goal; the group frame is what makes 4 fit.",
        per_node as f32 / 1000.0,
        100.0 * (4 * per_node) as f32 / 1.0e6
    );
    o
}

/// The protocol hash line for the docs.
pub fn hash_line() -> String {
    format!("`PROTOCOL_HASH = {PROTOCOL_HASH:#010x}`\n")
}

/// Every generated docs block: (name, content).
pub fn docs_blocks() -> Vec<(&'static str, String)> {
    std::vec![
        ("hash", hash_line()),
        ("messages", message_tables()),
        ("golden", golden_table()),
        ("params", param_table()),
        ("busload", busload_report()),
    ]
}

/// Marker lines around a generated block.
pub fn markers(name: &str) -> (String, String) {
    (
        format!("<!-- BEGIN GENERATED {name}: cargo run -p vlca-protocol --features std --example gen -- docs -->"),
        format!("<!-- END GENERATED {name} -->"),
    )
}

/// Replaces every generated block of `text` with fresh content. Errors name a missing marker.
pub fn update_docs(text: &str) -> Result<String, String> {
    let mut out = text.to_string();
    for (name, content) in docs_blocks() {
        let (begin, end) = markers(name);
        let b = out
            .find(&begin)
            .ok_or_else(|| format!("missing marker: {begin}"))?;
        let e = out
            .find(&end)
            .ok_or_else(|| format!("missing marker: {end}"))?;
        if e < b {
            return Err(format!("markers of {name} out of order"));
        }
        let start = b + begin.len();
        out.replace_range(start..e, &format!("\n{content}"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode;

    fn manifest(path: &str) -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
    }

    #[test]
    fn busload_rows_have_equal_lengths() {
        for kinds in BUSLOAD_ROWS {
            let lens: Vec<u8> = kinds.iter().map(|k| k.def().len).collect();
            assert!(lens.windows(2).all(|w| w[0] == w[1]), "{kinds:?}: {lens:?}");
        }
    }

    #[test]
    fn golden_bytes() {
        let cases = golden_cases();
        let mut kinds: Vec<_> = cases.iter().map(|c| c.msg.kind()).collect();
        kinds.sort();
        kinds.dedup();
        assert_eq!(
            kinds.len(),
            MESSAGES.len(),
            "every message has a golden case"
        );
        for c in &cases {
            let f = encode(c.node, &c.msg, c.fd).unwrap();
            assert_eq!(f.id().raw(), c.id, "{}", c.label);
            assert_eq!(
                hex(f.data()),
                c.hex.split_whitespace().collect::<Vec<_>>().join(" "),
                "{}",
                c.label
            );
            assert_eq!(f.is_fd(), c.fd);
            let (node, back) = decode(&f).unwrap();
            assert_eq!(node, c.node, "{}", c.label);
            // Golden values are exact multiples of the resolution, so they come back exactly.
            let again = encode(node, &back, c.fd).unwrap();
            assert_eq!(again, f, "{}", c.label);
        }
    }

    #[test]
    fn docs_are_current() {
        let path = manifest("../docs/protocol.md");
        let text = std::fs::read_to_string(&path).expect("docs/protocol.md exists");
        let fresh = update_docs(&text).expect("markers present");
        assert!(
            fresh == text,
            "docs/protocol.md is stale: run `cargo run -p vlca-protocol --features std --example gen -- docs`"
        );
    }

    #[test]
    fn dbc_is_current() {
        let path = manifest("vlca.dbc");
        let text = std::fs::read_to_string(&path).expect("protocol/vlca.dbc exists");
        assert!(
            text == dbc(),
            "protocol/vlca.dbc is stale: run `cargo run -p vlca-protocol --features std --example gen -- dbc`"
        );
    }

    #[test]
    fn dbc_mentions_every_message_and_id() {
        let d = dbc();
        for def in &MESSAGES {
            for (suffix, low) in instances(def) {
                let needle = format!(
                    "BO_ {} {}{suffix}: {} ",
                    def.kind.can_id(low),
                    def.name,
                    def.len
                );
                assert!(d.contains(&needle), "{needle}");
            }
        }
        assert!(d.contains(" SG_ slot M : 44|4@1+"));
        assert!(d.contains(" SG_ load_cell_n m2 : 48|16@1- (0.25,0) [-8192.00|8191.75]"));
    }
}
