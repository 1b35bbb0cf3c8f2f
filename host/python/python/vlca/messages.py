"""Protocol messages as Python objects, encoded and decoded by ``vlca-protocol`` itself.

``decode(can.Message) -> vlca.Message`` and ``encode("ForceSetpoint", node=1, force_n=100.0) ->
can.Message``. Field names are the signal names of the protocol schema (and so of the generated
DBC file); enumeration fields come back as the ``IntEnum`` members of ``vlca``.
"""

from __future__ import annotations

import enum
from typing import Any, Dict, Iterator, Mapping, Optional, Tuple, Type

import can

from . import _vlca
from .frames import message_to_tuple, tuple_to_message


def _build_enums() -> Dict[str, Type[enum.IntEnum]]:
    docs = {
        "FaultCode": "Fault codes (vlca_protocol::FaultCode); the numbers are stable wire values.",
        "NodeState": "The node state machine (vlca_protocol::NodeState), CiA 402 style.",
        "ControlMode": "What a node controls (vlca_protocol::ControlMode).",
        "ForceController": "The force-loop controllers (vlca_protocol::ForceController).",
        "NmtCommand": "Node-management commands (vlca_protocol::NmtCommand).",
        "ParamStatus": "Answers to parameter requests (vlca_protocol::ParamStatus).",
        "TelemetrySlot": "The slow field a classic Telemetry frame carries (its `slot`).",
        "CommissionStep": "Steps and outcomes of a commissioning run (vlca_protocol::CommissionStep).",
        "UpdateStatus": "Outcomes of firmware-update requests (vlca_protocol::UpdateStatus).",
        "UpdatePhase": "Where a node's firmware update stands (vlca_protocol::UpdatePhase).",
        "UpdateCommand": "UpdateControl commands (vlca_protocol::UpdateCommand).",
    }
    out: Dict[str, Type[enum.IntEnum]] = {}
    for name, members in _vlca.enum_tables().items():
        cls = enum.IntEnum(name, [(m, int(v)) for m, v in members], module="vlca")
        cls.__doc__ = docs.get(name, name)
        out[name] = cls
    params = _vlca.param_table()
    pid = enum.IntEnum(
        "ParamId", [(p["name"].upper(), int(p["number"])) for p in params], module="vlca"
    )
    pid.__doc__ = "Parameter ids (vlca_protocol::ParamId); details in vlca.PARAMS."
    out["ParamId"] = pid
    return out


ENUMS = _build_enums()


class Message:
    """A decoded (or to-be-encoded) protocol message.

    ``kind`` is the ``vlca_protocol::Message`` variant (``"Telemetry"``, ``"ForceSetpoint"``,
    ...), ``node`` the actuator it is from or to (0: broadcast / all), ``fields`` the named
    fields in SI units. Fields are also attributes: ``msg.force_n``.
    """

    __slots__ = ("kind", "node", "fields", "is_fd", "timestamp")

    def __init__(
        self,
        kind: str,
        node: int,
        fields: Mapping[str, Any],
        is_fd: bool = False,
        timestamp: Optional[float] = None,
    ) -> None:
        self.kind = kind
        self.node = node
        self.fields: Dict[str, Any] = dict(fields)
        self.is_fd = is_fd
        self.timestamp = timestamp

    def __getattr__(self, name: str) -> Any:
        try:
            return self.fields[name]
        except KeyError:
            raise AttributeError(f"{self.kind} has no field {name!r}") from None

    def __getitem__(self, name: str) -> Any:
        return self.fields[name]

    def __iter__(self) -> Iterator[Tuple[str, Any]]:
        return iter(self.fields.items())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Message):
            return NotImplemented
        return (self.kind, self.node, self.fields) == (other.kind, other.node, other.fields)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self.fields.items())
        return f"Message({self.kind}, node={self.node}{', ' if inner else ''}{inner})"

    def to_dict(self) -> Dict[str, Any]:
        """``{"kind", "node", **fields}`` with enum members as their names (JSON friendly)."""
        d: Dict[str, Any] = {"kind": self.kind, "node": self.node}
        for k, v in self.fields.items():
            d[k] = v.name.lower() if isinstance(v, enum.Enum) else v
        return d

    def to_can(self, is_fd: Optional[bool] = None) -> can.Message:
        """Encode again (``is_fd`` defaults to the framing it was decoded from)."""
        return encode(self.kind, self.node, is_fd=self.is_fd if is_fd is None else is_fd,
                      **self.fields)


def _wrap(kind: str, node: int, fields, is_fd: bool, timestamp: Optional[float]) -> Message:
    out: Dict[str, Any] = {}
    for name, value, enum_name in fields:
        out[name] = ENUMS[enum_name](value) if enum_name else value
    return Message(kind, node, out, is_fd=is_fd, timestamp=timestamp)


def decode(msg: can.Message) -> Message:
    """Decode a ``can.Message`` with ``vlca_protocol::decode``.

    Raises ``vlca.FrameError`` (not a valid standard-id frame) or ``vlca.DecodeError`` (wrong
    length, unknown id, out-of-range enum, reserved bits set), exactly when the Rust tools would
    reject the frame.
    """
    arbitration_id, data, is_fd = message_to_tuple(msg)
    kind, node, fields = _vlca.decode_frame(arbitration_id, data, is_fd)
    return _wrap(kind, node, fields, is_fd, msg.timestamp)


def decode_frame(frame: Tuple[int, bytes, bool], timestamp: Optional[float] = None) -> Message:
    """Decode an ``(arbitration_id, data, is_fd)`` tuple (as ``IceoryxBus.recv`` returns)."""
    kind, node, fields = _vlca.decode_frame(*frame)
    return _wrap(kind, node, fields, frame[2], timestamp)


def encode_frame(kind: str, node: int = 0, is_fd: bool = False, **fields: Any) -> Tuple[int, bytes, bool]:
    """Like :func:`encode`, returning ``(arbitration_id, data, is_fd)``."""
    return _vlca.encode_message(kind, int(node), fields, is_fd)


def encode(kind: str, node: int = 0, is_fd: bool = False, **fields: Any) -> can.Message:
    """Encode message ``kind`` for ``node`` with ``vlca_protocol::encode``; returns a ``can.Message``.

    Values are in SI units (rounded to the wire resolution and saturated); enumeration fields take
    an ``IntEnum`` member, a number or a name (``command="enable"``). Feed-forward terms and
    setpoint velocities default to 0; every other field is required and unknown names are errors.
    Raises ``vlca.EncodeError``.

    >>> encode("Nmt", node=1, command="enable").arbitration_id
    33
    """
    frame = _vlca.encode_message(kind, int(node), fields, is_fd)
    return tuple_to_message(frame, is_rx=False)
