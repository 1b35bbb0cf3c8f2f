//! The protocol definition as data: every message, its CAN id kind, length, addressing and
//! fields (bit position, width, scaling, unit).
//!
//! The rows themselves (one per message, with their field constants) are written in
//! [`crate::table`]; this module holds the types they are made of. This one table drives the encoder and decoder ([`crate::message`]), the reserved-bit check,
//! the DBC generator, the generated tables in `docs/protocol.md` and [`PROTOCOL_HASH`], so they
//! cannot drift apart.
//!
//! Bit numbering is little-endian ("Intel" in DBC terms): bit `i` is bit `i % 8` of byte
//! `i / 8`, and multi-byte fields are little-endian.

use crate::fault::FaultCode;
use crate::param::PARAMS;
use crate::scale as s;

pub use crate::table::{fields, MessageKind, MESSAGES};

/// How a field's raw bits map to a value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FieldKind {
    /// A physical value: `raw * scale`. Encoders round, saturate and refuse non-finite values.
    Scaled,
    /// Like `Scaled` but unsigned, and the largest raw value means +infinity.
    ScaledInfMax,
    /// A plain integer (counters, ids, keys, group slots).
    Integer,
    /// An enumeration; the names are indexed by raw value and an empty name marks an invalid
    /// number (the decoder rejects it).
    Enum(&'static [&'static str]),
    /// Raw IEEE-754 single-precision bits (parameter values; NaN passes through so that the
    /// node's range check can reject it).
    Float32,
    /// An end-to-end check, 8 bits on a byte boundary: CRC-8/AUTOSAR ([`crc8_autosar`]) of the
    /// CAN id (11 bits, two bytes little-endian) and every payload byte before it. The encoder
    /// writes it and the decoder refuses a frame whose check does not match
    /// (`DecodeError::Checksum`): a setpoint corrupted past the bus's own CRC-15 is then
    /// dropped like a lost frame instead of followed (docs/protocol.md, "Encoding rules").
    Crc8,
}

/// CRC-8/AUTOSAR (polynomial 0x2F, initial value 0xFF, final XOR 0xFF, no reflection; the
/// AUTOSAR E2E library's CRC8H2F): its check value, over the ASCII digits "123456789", is 0xDF.
/// Chosen over SAE J1850 (0x1D) for its Hamming distance 4 up to 119 data bits: every error of
/// up to three bits in a setpoint frame is detected.
pub fn crc8_autosar(bytes: &[u8]) -> u8 {
    crc8_update(0xFF, bytes) ^ 0xFF
}

/// The CRC-8/AUTOSAR register after feeding `bytes` to `crc` (no final XOR), so that a check
/// can run over several slices without copying them together.
fn crc8_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &byte in bytes {
        crc ^= byte;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x2F
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// The end-to-end check of a payload whose check byte is at `at`: CRC-8/AUTOSAR of the CAN id
/// (two bytes, little-endian) and `data[..at]` (all of `data` if it is shorter).
pub fn e2e_check(id: u16, data: &[u8], at: usize) -> u8 {
    let covered = data.get(..at).unwrap_or(data);
    crc8_update(crc8_update(0xFF, &id.to_le_bytes()), covered) ^ 0xFF
}

/// The field's role in a multiplexed message (the classic telemetry frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mux {
    /// Always present.
    None,
    /// The multiplexer selector.
    Selector,
    /// Present when the selector equals this slot number.
    Slot(u8),
}

/// One field of a message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Field {
    /// Signal name (unit-suffixed, as in the Rust representation).
    pub name: &'static str,
    /// First bit (little-endian numbering, see the module docs).
    pub start: u16,
    /// Width in bits, 1..=32.
    pub bits: u8,
    /// Two's-complement signed.
    pub signed: bool,
    /// SI units per count (1 for integers and enums).
    pub scale: f32,
    /// Unit ("" for none).
    pub unit: &'static str,
    /// Interpretation.
    pub kind: FieldKind,
    /// Multiplexing role.
    pub mux: Mux,
    /// One-line description.
    pub doc: &'static str,
}

/// `text` with the `names` feature, `""` without: descriptions are host-only (DBC comments,
/// docs tables, CLI help), and a string that only reaches this `const fn` is never linked. The
/// protocol hash does not cover descriptions, so it is the same either way.
pub const fn host_only(text: &'static str) -> &'static str {
    if cfg!(feature = "names") {
        text
    } else {
        ""
    }
}

impl Field {
    /// A scaled physical field.
    pub const fn scaled(
        name: &'static str,
        start: u16,
        bits: u8,
        signed: bool,
        scale: f32,
        unit: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            name,
            start,
            bits,
            signed,
            scale,
            unit,
            kind: FieldKind::Scaled,
            mux: Mux::None,
            doc: host_only(doc),
        }
    }

    /// An unsigned scaled field whose largest raw value means +infinity.
    pub const fn inf_max(
        name: &'static str,
        start: u16,
        bits: u8,
        scale: f32,
        unit: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::ScaledInfMax,
            ..Self::scaled(name, start, bits, false, scale, unit, doc)
        }
    }

    /// An integer field.
    pub const fn integer(
        name: &'static str,
        start: u16,
        bits: u8,
        signed: bool,
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::Integer,
            ..Self::scaled(name, start, bits, signed, 1.0, "", doc)
        }
    }

    /// An enumeration field.
    pub const fn enumerated(
        name: &'static str,
        start: u16,
        bits: u8,
        names: &'static [&'static str],
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::Enum(names),
            ..Self::scaled(name, start, bits, false, 1.0, "", doc)
        }
    }

    /// The end-to-end check byte ([`FieldKind::Crc8`]) at bit `start` (a multiple of 8).
    pub const fn crc8(name: &'static str, start: u16, doc: &'static str) -> Self {
        Self {
            kind: FieldKind::Crc8,
            ..Self::scaled(name, start, 8, false, 1.0, "", doc)
        }
    }

    /// The 8-bit sequence counter of a setpoint's CAN FD form at bit `start` (a multiple of
    /// 8): +1 per frame of its kind to its node or group, wrapping (docs/protocol.md,
    /// "End-to-end protection"; the node's verdict is [`crate::e2e::check_counter`]).
    pub const fn counter(start: u16) -> Self {
        Self::integer(
            "e2e_counter",
            start,
            8,
            false,
            "sequence counter, +1 per frame (wraps)",
        )
    }

    /// A raw f32 field (32 bits).
    pub const fn float32(
        name: &'static str,
        start: u16,
        unit: &'static str,
        doc: &'static str,
    ) -> Self {
        Self {
            kind: FieldKind::Float32,
            ..Self::scaled(name, start, 32, false, 1.0, unit, doc)
        }
    }

    /// The same field as a multiplexed slot.
    pub const fn in_slot(self, slot: u8) -> Self {
        Self {
            mux: Mux::Slot(slot),
            ..self
        }
    }

    /// The same field as the multiplexer selector.
    pub const fn as_selector(self) -> Self {
        Self {
            mux: Mux::Selector,
            ..self
        }
    }

    /// Smallest and largest raw value.
    pub const fn raw_range(&self) -> (i64, i64) {
        let bits = self.bits as u32;
        if self.signed {
            (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
        } else {
            (0, (1i64 << bits) - 1)
        }
    }

    /// Writes `raw` (truncated to the field width, two's complement) into `buf`.
    ///
    /// Bytes beyond `buf` are skipped, so this never panics.
    pub fn put(&self, buf: &mut [u8], raw: i64) {
        let mask: u64 = (1u64 << self.bits) - 1;
        let shift = u32::from(self.start % 8);
        let first = usize::from(self.start / 8);
        let value = ((raw as u64) & mask) << shift;
        let clear = mask << shift;
        for k in 0..5usize {
            if let Some(b) = buf.get_mut(first + k) {
                let sh = 8 * k as u32;
                let keep = !((clear >> sh) as u8);
                *b = (*b & keep) | ((value >> sh) as u8);
            }
        }
    }

    /// Reads the raw value (sign-extended for signed fields). Bytes beyond `buf` read as 0.
    pub fn get(&self, buf: &[u8]) -> i64 {
        let shift = u32::from(self.start % 8);
        let first = usize::from(self.start / 8);
        let mut acc: u64 = 0;
        for k in 0..5usize {
            if let Some(b) = buf.get(first + k) {
                acc |= u64::from(*b) << (8 * k as u32);
            }
        }
        let mask: u64 = (1u64 << self.bits) - 1;
        let raw = (acc >> shift) & mask;
        if self.signed && (raw >> (self.bits - 1)) & 1 == 1 {
            raw as i64 - (1i64 << self.bits)
        } else {
            raw as i64
        }
    }

    /// The raw value for a physical value: rounded to the nearest count and saturated.
    ///
    /// Non-finite values are refused, except `+inf` in a [`FieldKind::ScaledInfMax`] field (the
    /// largest raw value) and anything in a [`FieldKind::Float32`] field (raw bits).
    pub fn quantize(&self, value: f32) -> Result<i64, crate::EncodeError> {
        let (lo, hi) = self.raw_range();
        match self.kind {
            FieldKind::Float32 => Ok(i64::from(value.to_bits())),
            FieldKind::ScaledInfMax if value == f32::INFINITY => Ok(hi),
            _ if !value.is_finite() => Err(crate::EncodeError::NonFinite(self.name)),
            _ => Ok(round_to_i64(value / self.scale).clamp(lo, hi)),
        }
    }

    /// The physical value of a raw value.
    pub fn value(&self, raw: i64) -> f32 {
        match self.kind {
            FieldKind::Float32 => f32::from_bits(raw as u32),
            FieldKind::ScaledInfMax if raw >= self.raw_range().1 => f32::INFINITY,
            _ => raw as f32 * self.scale,
        }
    }

    /// Smallest and largest physical value (for the docs and the DBC).
    pub fn value_range(&self) -> (f32, f32) {
        let (lo, hi) = self.raw_range();
        (lo as f32 * self.scale, hi as f32 * self.scale)
    }
}

/// Rounds half away from zero; saturates at the i64 range (no std needed).
fn round_to_i64(x: f32) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        (x - 0.5) as i64
    }
}

/// Which values the 4-bit low part of the CAN id may take for a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Addressing {
    /// Broadcast only: the low 4 bits are 0.
    Broadcast,
    /// The low 4 bits are a group number 0..=15.
    Group,
    /// To one node (1..=15) or to all (0).
    NodeOrAll,
    /// To or from one node (1..=15) only.
    Node,
}

/// Who sends a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// The host (or any controller) sends it.
    HostToNode,
    /// An actuator sends it.
    NodeToHost,
}

impl MessageKind {
    /// Decodes the 7-bit kind.
    pub fn from_u8(raw: u8) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| *k as u8 == raw)
    }

    /// The CAN id for this kind and a 4-bit low part (node or group).
    pub const fn can_id(self, low: u8) -> u16 {
        ((self as u16) << ID_LOW_BITS) | (low as u16 & 0x0F)
    }
}

/// Width of the low (node or group) part of the 11-bit CAN id.
pub const ID_LOW_BITS: u32 = 4;

/// One message's definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageDef {
    /// The kind (high 7 bits of the id).
    pub kind: MessageKind,
    /// Name (the `Message` variant).
    pub name: &'static str,
    /// Payload length in bytes (exact; the decoder rejects any other length).
    pub len: u8,
    /// Only valid in CAN FD framing.
    pub fd_only: bool,
    /// What the low 4 bits of the id mean.
    pub addressing: Addressing,
    /// Who sends it.
    pub direction: Direction,
    /// The fields.
    pub fields: &'static [Field],
    /// One-line description.
    pub doc: &'static str,
}

impl MessageDef {
    /// True when every payload bit not covered by a field is zero.
    pub fn reserved_bits_clear(&self, data: &[u8]) -> bool {
        let mut mask = [0u8; crate::frame::MAX_FD_LEN];
        for f in self.fields {
            f.put(&mut mask, -1);
        }
        data.iter().zip(mask.iter()).all(|(d, m)| d & !m == 0)
    }

    /// The fields present in `data` with their raw values, in schema order: every plain field,
    /// the multiplexer selector, and only the slot fields the selector chooses.
    ///
    /// This is how generic consumers (the MCAP recorder, the Python codec) read any message
    /// without knowing its variant. Bytes beyond `data` read as 0, so no input panics.
    pub fn fields_in<'a>(&'a self, data: &'a [u8]) -> impl Iterator<Item = (&'a Field, i64)> + 'a {
        let selector = self
            .fields
            .iter()
            .find(|f| f.mux == Mux::Selector)
            .map(|f| f.get(data));
        self.fields
            .iter()
            .filter(move |f| match f.mux {
                Mux::Slot(s) => selector == Some(i64::from(s)),
                Mux::None | Mux::Selector => true,
            })
            .map(move |f| (f, f.get(data)))
    }

    /// The field with this name, if any (the first one for multiplexed names).
    pub fn field(&self, name: &str) -> Option<&'static Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// Fault-code names indexed by code, for the enum fields.
pub const FAULT_NAMES: [&str; FaultCode::ALL.len()] = {
    let mut n = [""; FaultCode::ALL.len()];
    let mut i = 0;
    while i < FaultCode::ALL.len() {
        n[i] = FaultCode::ALL[i].name();
        i += 1;
    }
    n
};

/// Names of the classic telemetry slots, indexed by selector value.
pub const TELEMETRY_SLOT_NAMES: [&str; 11] = [
    "status",
    "sequence",
    "load_cell",
    "motor_pos",
    "motor_vel",
    "i_q",
    "bus_v",
    "winding_temp",
    "housing_temp",
    "time_to_derate",
    "command_age",
];

use crate::fnv::{fnv_names, fnv_str, fnv_u32, FNV_OFFSET};

const fn hash_field(mut h: u32, f: &Field) -> u32 {
    h = fnv_str(h, f.name);
    h = fnv_u32(h, f.start as u32);
    h = fnv_u32(h, f.bits as u32);
    h = fnv_u32(h, f.signed as u32);
    h = fnv_u32(h, f.scale.to_bits());
    h = fnv_str(h, f.unit);
    h = match f.kind {
        FieldKind::Scaled => fnv_u32(h, 0),
        FieldKind::ScaledInfMax => fnv_u32(h, 1),
        FieldKind::Integer => fnv_u32(h, 2),
        FieldKind::Enum(names) => fnv_names(fnv_u32(h, 3), names),
        FieldKind::Float32 => fnv_u32(h, 4),
        FieldKind::Crc8 => fnv_u32(h, 5),
    };
    match f.mux {
        Mux::None => fnv_u32(h, 0),
        Mux::Selector => fnv_u32(h, 1),
        Mux::Slot(n) => fnv_u32(h, 0x100 | n as u32),
    }
}

const fn compute_hash() -> u32 {
    let mut h = fnv_str(FNV_OFFSET, "vlca-protocol v1");
    let mut m = 0;
    while m < MESSAGES.len() {
        let d = &MESSAGES[m];
        h = fnv_str(h, d.name);
        h = fnv_u32(h, d.kind as u32);
        h = fnv_u32(h, d.len as u32);
        h = fnv_u32(h, d.fd_only as u32);
        h = fnv_u32(h, d.addressing as u32);
        h = fnv_u32(h, d.direction as u32);
        let mut f = 0;
        while f < d.fields.len() {
            h = hash_field(h, &d.fields[f]);
            f += 1;
        }
        m += 1;
    }
    let mut p = 0;
    while p < PARAMS.len() {
        let i = &PARAMS[p];
        h = fnv_u32(h, i.id as u32);
        h = fnv_str(h, i.name);
        h = fnv_str(h, i.unit);
        h = fnv_u32(h, i.min.to_bits());
        h = fnv_u32(h, i.max.to_bits());
        h = fnv_u32(h, i.integer as u32);
        h = fnv_u32(h, i.read_only as u32);
        h = fnv_u32(h, i.while_enabled as u32);
        p += 1;
    }
    h = fnv_u32(h, crate::param::PARAM_SAVE_KEY);
    h = fnv_u32(h, crate::param::PARAM_ACK_SAVE_ID as u32);
    h = fnv_u32(h, s::GROUP_SLOT_EMPTY as u16 as u32);
    h
}

/// FNV-1a (32 bit) over a canonical description of every message, field, scale, enumeration
/// and parameter. Any change to the wire definition changes it; nodes report it in
/// `VersionReply` and the host refuses to drive a node whose hash differs.
pub const PROTOCOL_HASH: u32 = compute_hash();

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_autosar_has_its_published_check_value() {
        assert_eq!(crc8_autosar(b"123456789"), 0xDF);
        assert_eq!(crc8_autosar(&[]), 0x00);
        // Every single-bit error in a 5-byte covered span changes the check.
        let data = [0x52, 0x00, 0xe0, 0x01, 0x14];
        let c = crc8_autosar(&data);
        for byte in 0..data.len() {
            for bit in 0..8 {
                let mut d = data;
                d[byte] ^= 1 << bit;
                assert_ne!(crc8_autosar(&d), c, "byte {byte} bit {bit}");
            }
        }
    }

    #[test]
    fn table_is_in_kind_order_and_self_consistent() {
        for (i, k) in MessageKind::ALL.iter().enumerate() {
            let d = k.def();
            assert_eq!(d.kind, *k);
            assert_eq!(MESSAGES[i].kind, *k);
            assert_eq!(MessageKind::from_u8(*k as u8), Some(*k));
            for f in d.fields {
                assert!(f.bits >= 1 && f.bits <= 32, "{}.{}", d.name, f.name);
                let end = usize::from(f.start) + usize::from(f.bits);
                assert!(
                    end <= usize::from(d.len) * 8,
                    "{}.{} overflows",
                    d.name,
                    f.name
                );
            }
        }
        assert_eq!(MessageKind::from_u8(0x7F), None);
    }

    #[test]
    fn fields_do_not_overlap_within_a_mux_slot() {
        for d in &MESSAGES {
            for (i, a) in d.fields.iter().enumerate() {
                for b in d.fields.iter().skip(i + 1) {
                    let same_layer = match (a.mux, b.mux) {
                        (Mux::Slot(x), Mux::Slot(y)) => x == y,
                        _ => true,
                    };
                    let overlap = a.start < b.start + u16::from(b.bits)
                        && b.start < a.start + u16::from(a.bits);
                    assert!(
                        !(same_layer && overlap),
                        "{}: {} overlaps {}",
                        d.name,
                        a.name,
                        b.name
                    );
                }
            }
        }
    }

    #[test]
    fn put_get_round_trip_at_odd_offsets() {
        let f = Field::integer("x", 13, 15, true, "");
        let mut buf = [0xFFu8; 8];
        f.put(&mut buf, -12345);
        assert_eq!(f.get(&buf), -12345);
        // Neighbouring bits untouched.
        assert_eq!(buf[0], 0xFF);
        assert_eq!(buf[1] & 0x1F, 0x1F);
        let g = Field::integer("y", 32, 32, false, "");
        g.put(&mut buf, 0xDEAD_BEEF);
        assert_eq!(g.get(&buf), 0xDEAD_BEEF);
        // Out of the buffer: ignored, reads as 0.
        let h = Field::integer("z", 100, 8, false, "");
        h.put(&mut buf, 5);
        assert_eq!(h.get(&buf), 0);
    }

    #[test]
    fn quantize_saturates_and_rounds() {
        let f = fields::FORCE_SP;
        assert_eq!(f.quantize(1.0e9), Ok(32767));
        assert_eq!(f.quantize(-1.0e9), Ok(-32768));
        assert_eq!(f.quantize(0.13), Ok(1));
        assert_eq!(f.quantize(-0.13), Ok(-1));
        assert!(f.quantize(f32::NAN).is_err());
        assert!(f.quantize(f32::INFINITY).is_err());
        let t = fields::TM_TTD;
        assert_eq!(t.quantize(f32::INFINITY), Ok(65535));
        assert_eq!(t.value(65535), f32::INFINITY);
        assert_eq!(t.quantize(-3.0), Ok(0));
        assert!(t.quantize(f32::NAN).is_err());
    }

    #[test]
    fn hash_is_pinned_and_sensitive() {
        // Changing the wire definition must change this number: update it deliberately, and the
        // firmware, host and image-header owners learn of it from the failing test.
        assert_eq!(PROTOCOL_HASH, compute_hash());
        assert_eq!(PROTOCOL_HASH, 0x344f_7ec3);
        let f = fields::FORCE_SP;
        let h = hash_field(FNV_OFFSET, &f);
        let variants = [
            Field {
                start: f.start + 1,
                ..f
            },
            Field {
                bits: f.bits - 1,
                ..f
            },
            Field {
                signed: !f.signed,
                ..f
            },
            Field { scale: 0.5, ..f },
            Field { name: "force", ..f },
            Field { unit: "kN", ..f },
            f.in_slot(0),
        ];
        for v in variants {
            assert_ne!(hash_field(FNV_OFFSET, &v), h, "{v:?}");
        }
        // The doc string is not part of the contract.
        assert_eq!(hash_field(FNV_OFFSET, &Field { doc: "x", ..f }), h);
    }
}
