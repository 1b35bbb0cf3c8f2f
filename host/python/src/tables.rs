//! The protocol definition as Python data: message kinds with their fields, parameter ids with
//! their ranges, and the enumerations. Everything is read from `vlca_protocol` at import time.

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vlca_protocol::param::WhileEnabled;
use vlca_protocol::schema::{Addressing, Direction, FieldKind, MessageKind, Mux};
use vlca_protocol::PARAMS;

use crate::codec::EnumType;

fn addressing(a: Addressing) -> &'static str {
    match a {
        Addressing::Broadcast => "broadcast",
        Addressing::Group => "group",
        Addressing::NodeOrAll => "node_or_all",
        Addressing::Node => "node",
    }
}

fn direction(d: Direction) -> &'static str {
    match d {
        Direction::HostToNode => "host_to_node",
        Direction::NodeToHost => "node_to_host",
    }
}

/// The enumeration behind an enum field, found by its name table.
fn enum_of(names: &[&str]) -> Option<EnumType> {
    EnumType::of_names(names)
}

/// `[{name, kind, id_base, len, fd_only, addressing, direction, doc, fields: [...]}, ...]`.
pub fn messages(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for k in MessageKind::ALL {
        let def = k.def();
        let d = PyDict::new(py);
        d.set_item("name", def.name)?;
        d.set_item("kind", k as u8)?;
        d.set_item("id_base", k.can_id(0))?;
        d.set_item("len", def.len)?;
        d.set_item("fd_only", def.fd_only)?;
        d.set_item("addressing", addressing(def.addressing))?;
        d.set_item("direction", direction(def.direction))?;
        d.set_item("doc", def.doc)?;
        let fields = PyList::empty(py);
        for f in def.fields {
            let fd = PyDict::new(py);
            fd.set_item("name", f.name)?;
            fd.set_item("start", f.start)?;
            fd.set_item("bits", f.bits)?;
            fd.set_item("signed", f.signed)?;
            fd.set_item("scale", f64::from(f.scale))?;
            fd.set_item("unit", f.unit)?;
            let (kind, enum_name) = match f.kind {
                FieldKind::Scaled => ("scaled", None),
                FieldKind::ScaledInfMax => ("scaled_inf_max", None),
                FieldKind::Integer => ("integer", None),
                FieldKind::Enum(names) => ("enum", enum_of(names).map(EnumType::name)),
                FieldKind::Float32 => ("float32", None),
                FieldKind::Crc8 => ("crc8", None),
            };
            fd.set_item("kind", kind)?;
            fd.set_item("enum", enum_name)?;
            let (mux, slot) = match f.mux {
                Mux::None => ("none", None),
                Mux::Selector => ("selector", None),
                Mux::Slot(s) => ("slot", Some(s)),
            };
            fd.set_item("mux", mux)?;
            fd.set_item("slot", slot)?;
            let (lo, hi) = f.raw_range();
            fd.set_item("raw_min", lo)?;
            fd.set_item("raw_max", hi)?;
            fd.set_item("doc", f.doc)?;
            fields.append(fd)?;
        }
        d.set_item("fields", fields)?;
        out.append(d)?;
    }
    Ok(out)
}

/// `[{name, number, unit, min, max, integer, read_only, while_enabled, doc}, ...]`.
pub fn params(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for p in PARAMS.iter() {
        let d = PyDict::new(py);
        d.set_item("name", p.name)?;
        d.set_item("number", p.id.number())?;
        d.set_item("unit", p.unit)?;
        d.set_item("min", f64::from(p.min))?;
        d.set_item("max", f64::from(p.max))?;
        d.set_item("integer", p.integer)?;
        d.set_item("read_only", p.read_only)?;
        d.set_item(
            "while_enabled",
            match p.while_enabled {
                WhileEnabled::Never => "never",
                WhileEnabled::Any => "any",
                WhileEnabled::LowerOnly => "lower_only",
            },
        )?;
        d.set_item("doc", p.doc)?;
        out.append(d)?;
    }
    Ok(out)
}

/// `{EnumName: [(MEMBER_NAME, number), ...]}` for every enumeration a field can hold.
pub fn enums(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for t in EnumType::ALL {
        let members: Vec<(String, u8)> = t
            .members()
            .into_iter()
            .map(|(n, v)| (n.to_ascii_uppercase(), v))
            .collect();
        d.set_item(t.name(), members)?;
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vlca_protocol::schema::MESSAGES;

    #[test]
    fn every_enum_field_maps_to_an_enum_type() {
        for def in MESSAGES.iter() {
            for f in def.fields {
                if let FieldKind::Enum(names) = f.kind {
                    assert!(enum_of(names).is_some(), "{}.{}", def.name, f.name);
                }
            }
        }
    }
}
