"""vlca: Python bindings of the vlca actuator stack (PyO3 over the Rust crates).

- Enumerations built at import time from the Rust definitions, so names and numbers cannot
  drift: ``FaultCode``, ``ParamId``, ``NodeState``, ``ControlMode``, ``ForceController``,
  ``NmtCommand``, ``ParamStatus``, ``TelemetrySlot``, ``UpdateStatus``, ``UpdatePhase``,
  ``UpdateCommand``, ``CommissionStep``. ``MESSAGES`` and ``PARAMS`` describe the
  protocol schema and the parameters.
- ``encode(kind, node, **fields) -> can.Message`` and ``decode(can.Message) -> vlca.Message``,
  done by ``vlca-protocol`` itself.
- ``Simulator`` (one actuator) and ``LegSimulator`` (the two-DOF leg): the real firmware nodes
  against the plant models; telemetry as numpy arrays.
- ``plant_parameters()``: the plant parameters of a Monte Carlo run (``plant={path: value}``);
  ``vlca.sweep``: picklable trials run on any ``concurrent.futures`` executor (docs/sweeps.md).
- ``vlca.can_interface.VlcaBus``: the python-can interface ``vlca`` (``can.Bus(interface="vlca",
  channel="leg")``) on the iceoryx2 bus that ``vlca sim`` serves; ``IceoryxBus`` is the same bus
  without python-can.

See ``docs/python.md`` in the repository.
"""

from __future__ import annotations

from typing import Any, Dict, List

from . import _vlca
from ._vlca import (
    FD_LENGTHS,
    GROUP_SLOT_EMPTY,
    MAX_CLASSIC_LEN,
    MAX_FD_LEN,
    PARAM_ACK_SAVE_ID,
    PARAM_SAVE_KEY,
    PROTOCOL_HASH,
    BusError,
    DecodeError,
    EncodeError,
    FrameError,
    IceoryxBus,
    SimError,
)
from .messages import ENUMS, Message, decode, decode_frame, encode, encode_frame
from .sim import LegSimulator, Simulator


def plant_parameters() -> List[Dict[str, Any]]:
    """The plant parameters a Monte Carlo run varies (``vlca_sim::plant_params``), one dict
    per row: ``path`` (the key of the simulators' ``plant={...}`` argument), ``unit``,
    ``default``, ``min``/``max`` (what a write accepts), ``source`` (as docs/sim.md cites it)
    and ``doc``."""
    return list(_vlca.plant_parameters())


__version__: str = _vlca.__version__

FaultCode = ENUMS["FaultCode"]
ParamId = ENUMS["ParamId"]
NodeState = ENUMS["NodeState"]
ControlMode = ENUMS["ControlMode"]
ForceController = ENUMS["ForceController"]
NmtCommand = ENUMS["NmtCommand"]
ParamStatus = ENUMS["ParamStatus"]
TelemetrySlot = ENUMS["TelemetrySlot"]
UpdateStatus = ENUMS["UpdateStatus"]
UpdatePhase = ENUMS["UpdatePhase"]
UpdateCommand = ENUMS["UpdateCommand"]
CommissionStep = ENUMS["CommissionStep"]

#: The protocol schema, one dict per message kind (name, kind, id_base, len, fd_only,
#: addressing, direction, doc, fields: [{name, start, bits, signed, scale, unit, kind, enum,
#: mux, slot, raw_min, raw_max, doc}]), keyed by message name.
MESSAGES: Dict[str, Dict[str, Any]] = {m["name"]: m for m in _vlca.message_table()}

#: The parameters, keyed by ``ParamId`` member: name, number, unit, min, max, integer,
#: read_only, while_enabled ("never", "any", "lower_only"), doc.
PARAMS: Dict[Any, Dict[str, Any]] = {ParamId(p["number"]): p for p in _vlca.param_table()}

__all__: List[str] = [
    "FD_LENGTHS",
    "GROUP_SLOT_EMPTY",
    "MAX_CLASSIC_LEN",
    "MAX_FD_LEN",
    "MESSAGES",
    "PARAMS",
    "PARAM_ACK_SAVE_ID",
    "PARAM_SAVE_KEY",
    "PROTOCOL_HASH",
    "BusError",
    "ControlMode",
    "DecodeError",
    "EncodeError",
    "FaultCode",
    "ForceController",
    "FrameError",
    "IceoryxBus",
    "LegSimulator",
    "Message",
    "NmtCommand",
    "NodeState",
    "ParamId",
    "ParamStatus",
    "SimError",
    "Simulator",
    "TelemetrySlot",
    "CommissionStep",
    "UpdateCommand",
    "UpdatePhase",
    "UpdateStatus",
    "decode",
    "decode_frame",
    "encode",
    "encode_frame",
    "plant_parameters",
    "__version__",
]
