//! # vlca-python
//!
//! The native part, `vlca._vlca`, of the `vlca` Python package (built by maturin from
//! `host/python/pyproject.toml`). It is a thin shell over the Rust crates, so that Python and
//! the Rust tools can never disagree on a byte:
//!
//! - [`frame`]: `(arbitration_id, data, is_fd)` tuples to and from `vlca_protocol::CanFrame`;
//! - [`codec`]: `vlca_protocol::Message` as named fields (the schema's signal names);
//! - [`tables`]: the message schema, parameter ids and enumerations as Python data, from which
//!   `vlca/__init__.py` builds `IntEnum`s;
//! - [`sim`]: `vlca_sim::ActuatorSim` and `vlca_sim::LegSim` with telemetry as numpy arrays;
//! - [`bus`]: the iceoryx2 virtual bus of `vlca-host`, behind the python-can interface;
//! - [`errors`]: the exception classes.
//!
//! The pure-Python layer (`python/vlca/`) turns tuples into `can.Message`s, builds the enums and
//! message objects, and implements python-can's `BusABC`.
//!
//! pyo3's `extension-module` feature is deliberately not enabled (it would break the linking of
//! workspace binaries that embed Python); maturin does not need it.
#![forbid(unsafe_code)]

pub mod bus;
pub mod codec;
pub mod errors;
pub mod frame;
pub mod sim;
pub mod tables;

use std::collections::HashMap;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString};
use vlca_protocol::NodeId;

use codec::{Input, Value};

/// Validates a frame the way vlca-protocol does and returns it as `(arbitration_id, data, is_fd)`.
///
/// Raises `FrameError` for an id above 0x7FF or a length that the framing does not allow.
#[pyfunction]
fn check_frame<'py>(
    py: Python<'py>,
    arbitration_id: u32,
    data: &[u8],
    is_fd: bool,
) -> PyResult<frame::FrameTuple<'py>> {
    let f = frame::frame_from_parts(arbitration_id, data, is_fd)?;
    Ok(frame::frame_to_tuple(py, &f))
}

/// One decoded field for Python: `(name, value, enum class name or None)`.
type FieldTuple<'py> = (&'static str, Bound<'py, PyAny>, Option<&'static str>);

/// Converts flattened fields to Python tuples.
pub fn fields_to_py<'py>(
    py: Python<'py>,
    fields: &[(&'static str, Value)],
) -> PyResult<Vec<FieldTuple<'py>>> {
    fields
        .iter()
        .map(|(name, v)| {
            Ok(match *v {
                Value::Float(x) => (*name, PyFloat::new(py, f64::from(x)).into_any(), None),
                Value::Int(i) => (*name, i.into_pyobject(py)?.into_any(), None),
                Value::Enum(t, n) => (*name, n.into_pyobject(py)?.into_any(), Some(t.name())),
            })
        })
        .collect()
}

/// Decodes a frame with `vlca_protocol::decode`.
///
/// Returns `(kind, node, [(field, value, enum name or None), ...])`; `node` is 0 for broadcast
/// messages. Raises `FrameError` for a frame that is not a valid CAN frame and `DecodeError`
/// (with the reason: wrong length, unknown id, out-of-range enum, reserved bits) for one that is
/// not a valid protocol message.
#[pyfunction]
fn decode_frame<'py>(
    py: Python<'py>,
    arbitration_id: u32,
    data: &[u8],
    is_fd: bool,
) -> PyResult<(&'static str, u8, Vec<FieldTuple<'py>>)> {
    let f = frame::frame_from_parts(arbitration_id, data, is_fd)?;
    let (node, msg) = vlca_protocol::decode(&f).map_err(|e| {
        errors::DecodeError::new_err(format!(
            "frame 0x{arbitration_id:03X} [{}]: {e} ({e:?})",
            data.len()
        ))
    })?;
    let fields = codec::frame_fields(msg.kind().def(), &f);
    Ok((msg.name(), node.raw(), fields_to_py(py, &fields)?))
}

pub(crate) fn input_of(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Input> {
    if v.is_instance_of::<PyBool>() {
        return Ok(Input::Int(i64::from(v.extract::<bool>()?)));
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().map(Input::Int).map_err(|_| {
            errors::EncodeError::new_err(format!("field `{name}`: integer out of range"))
        });
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(Input::Float(v.extract::<f64>()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Input::Name(v.extract::<String>()?));
    }
    // numpy scalars and other number-likes.
    if let Ok(x) = v.extract::<f64>() {
        return Ok(Input::Float(x));
    }
    Err(errors::EncodeError::new_err(format!(
        "field `{name}`: expected int, float or str, got {}",
        v.get_type().name()?
    )))
}

/// Encodes the message `kind` (a `Message` variant name such as `"ForceSetpoint"`) for `node`
/// from the named `fields`, with `vlca_protocol::encode`. Returns `(arbitration_id, data, is_fd)`.
///
/// `node` is the actuator (1..=15), 0 for broadcast or "all nodes" where the message allows it;
/// `GroupSetpoint` takes node 0 and its group in the field `group`. Raises `EncodeError` for an
/// unknown kind, a missing, unknown or mistyped field, a NaN or infinite value, a bad address, or
/// an FD-only message without `is_fd`.
#[pyfunction]
#[pyo3(signature = (kind, node, fields, is_fd=false))]
fn encode_message<'py>(
    py: Python<'py>,
    kind: &str,
    node: u8,
    fields: &Bound<'py, PyDict>,
    is_fd: bool,
) -> PyResult<frame::FrameTuple<'py>> {
    let mut map = HashMap::new();
    for (k, v) in fields.iter() {
        let name: String = k.extract()?;
        let input = input_of(&name, &v)?;
        map.insert(name, input);
    }
    let msg = codec::message_from_fields(kind, &map)
        .map_err(|e| errors::EncodeError::new_err(e.to_string()))?;
    let node_id = NodeId::new(node)
        .ok_or_else(|| errors::EncodeError::new_err(format!("node {node} is not 0..=15")))?;
    let f = vlca_protocol::encode(node_id, &msg, is_fd)
        .map_err(|e| errors::EncodeError::new_err(format!("{kind} to node {node}: {e}")))?;
    Ok(frame::frame_to_tuple(py, &f))
}

/// The message schema: one dict per message kind with its fields (see `vlca.MESSAGES`).
#[pyfunction]
fn message_table(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    tables::messages(py)
}

/// The parameters: one dict per `ParamId` with unit, range and write rules (see `vlca.PARAMS`).
#[pyfunction]
fn param_table(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    tables::params(py)
}

/// `{EnumName: [(MEMBER_NAME, number), ...]}` for FaultCode, NodeState, ControlMode,
/// ForceController, NmtCommand, ParamStatus, TelemetrySlot, CommissionStep, UpdateStatus,
/// UpdatePhase and UpdateCommand.
#[pyfunction]
fn enum_tables(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    tables::enums(py)
}

/// The extension module `vlca._vlca`.
/// The plant parameters a Monte Carlo run varies (`vlca_sim::plant_params::PLANT_PARAMS`): one
/// dict per row with `path`, `unit`, `default`, `min`, `max`, `source`, `doc`.
#[pyfunction]
fn plant_parameters(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for p in vlca_sim::PLANT_PARAMS {
        let d = PyDict::new(py);
        d.set_item("path", p.path)?;
        d.set_item("unit", p.unit)?;
        d.set_item("default", p.default_value())?;
        d.set_item("min", p.min)?;
        d.set_item("max", p.max)?;
        d.set_item("source", p.source)?;
        d.set_item("doc", p.doc)?;
        out.append(d)?;
    }
    Ok(out)
}

#[pymodule]
fn _vlca(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PROTOCOL_HASH", vlca_protocol::PROTOCOL_HASH)?;
    m.add("PARAM_SAVE_KEY", vlca_protocol::PARAM_SAVE_KEY)?;
    m.add("PARAM_ACK_SAVE_ID", vlca_protocol::PARAM_ACK_SAVE_ID)?;
    m.add("GROUP_SLOT_EMPTY", vlca_protocol::scale::GROUP_SLOT_EMPTY)?;
    m.add("MAX_CLASSIC_LEN", vlca_protocol::frame::MAX_CLASSIC_LEN)?;
    m.add("MAX_FD_LEN", vlca_protocol::frame::MAX_FD_LEN)?;
    m.add("FD_LENGTHS", vlca_protocol::frame::FD_LENGTHS.to_vec())?;
    m.add("BusError", py.get_type::<errors::BusError>())?;
    m.add("FrameError", py.get_type::<errors::FrameError>())?;
    m.add("DecodeError", py.get_type::<errors::DecodeError>())?;
    m.add("EncodeError", py.get_type::<errors::EncodeError>())?;
    m.add("SimError", py.get_type::<errors::SimError>())?;
    m.add_function(wrap_pyfunction!(check_frame, m)?)?;
    m.add_function(wrap_pyfunction!(decode_frame, m)?)?;
    m.add_function(wrap_pyfunction!(encode_message, m)?)?;
    m.add_function(wrap_pyfunction!(message_table, m)?)?;
    m.add_function(wrap_pyfunction!(param_table, m)?)?;
    m.add_function(wrap_pyfunction!(enum_tables, m)?)?;
    m.add_class::<bus::PyIceoryxBus>()?;
    m.add_class::<sim::PySim>()?;
    m.add_function(wrap_pyfunction!(sim::rust_stream_rate, m)?)?;
    m.add_function(wrap_pyfunction!(plant_parameters, m)?)?;
    Ok(())
}
