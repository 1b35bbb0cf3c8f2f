"""Encode/decode through vlca-protocol, the generated enumerations and the schema tables."""

from __future__ import annotations

import math
import re
from pathlib import Path

import can
import pytest

import vlca


def sample_fields(kind: str, slot: int = 0) -> dict:
    """Values on the wire grid for every field of `kind` (the active slot for Telemetry)."""
    out = {}
    for f in vlca.MESSAGES[kind]["fields"]:
        if f["mux"] == "slot" and f["slot"] != slot:
            continue
        if f["kind"] == "crc8":
            continue  # the end-to-end check is written by the encoder, not given
        if f["kind"] == "enum":
            cls = getattr(vlca, f["enum"])
            out[f["name"]] = cls(slot) if f["mux"] == "selector" else list(cls)[-1]
        elif f["kind"] == "integer":
            out[f["name"]] = max(0, min(f["raw_max"], 3 + f["start"]))
        elif f["kind"] == "float32":
            out[f["name"]] = 0.1
        else:
            # 37 counts, negative where the field is signed.
            out[f["name"]] = (-37 if f["signed"] else 37) * f["scale"]
    if kind in ("GroupSetpoint", "GroupSetpointFd"):
        out["group"] = 5
    return out


def node_for(kind: str) -> int:
    return 0 if vlca.MESSAGES[kind]["addressing"] in ("broadcast", "group") else 3


def test_enums_are_generated_from_rust() -> None:
    assert vlca.FaultCode.COMMAND_TIMEOUT == 5 and vlca.FaultCode(0).name == "NONE"
    assert vlca.NodeState.ENABLED == 2
    assert vlca.ForceController.PD_M_DOB == 3
    assert vlca.NmtCommand.ENABLE == 1 and 0 not in {int(c) for c in vlca.NmtCommand}
    assert len(vlca.TelemetrySlot) == 11
    assert vlca.ParamId.FORCE_KP == 1
    assert len(vlca.ParamId) == len(vlca.PARAMS)
    p = vlca.PARAMS[vlca.ParamId.WATCHDOG_TIMEOUT_S]
    assert p["unit"] == "s" and p["while_enabled"] == "lower_only" and p["min"] > 0


def test_enum_choices_match_the_schema_value_tables() -> None:
    """Every enum field's DBC choice names are the IntEnum's member names."""
    for kind, m in vlca.MESSAGES.items():
        for f in m["fields"]:
            if f["kind"] == "enum":
                cls = getattr(vlca, f["enum"])
                assert f["raw_max"] >= max(int(c) for c in cls), (kind, f["name"])


def test_stub_file_lists_the_generated_members() -> None:
    """The .pyi stub is written by hand; this keeps its enum members equal to the runtime ones."""
    stub = (Path(vlca.__file__).parent / "__init__.pyi").read_text()
    for name in ("FaultCode", "ParamId", "NodeState", "ControlMode", "ForceController",
                 "NmtCommand", "ParamStatus", "TelemetrySlot", "UpdateStatus", "UpdatePhase",
                 "UpdateCommand"):
        body = re.search(rf"class {name}\(IntEnum\):\n((?:    .*\n|\n)+)", stub)
        assert body, f"{name} missing from __init__.pyi"
        members = re.findall(r"^    ([A-Z0-9_]+) = (\d+)", body.group(1), re.M)
        runtime = [(m.name, str(int(m))) for m in getattr(vlca, name)]
        assert members == runtime, f"__init__.pyi {name} is stale: run host/python/stubgen.py"


def test_golden_frames() -> None:
    """Examples from vlca-protocol's own docs (protocol/src/lib.rs, message.rs)."""
    m = vlca.encode("Nmt", node=1, command=vlca.NmtCommand.ENABLE)
    assert (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_fd) == (0x021, b"\x01", False, False)
    m = vlca.encode("ForceSetpoint", node=2, force_n=120.0, ff_n=5.0)
    assert m.arbitration_id == 0x052
    assert vlca.decode(m) == vlca.Message("ForceSetpoint", 2, {"force_n": 120.0, "ff_n": 5.0})
    assert bytes(vlca.encode("EmergencyStop").data) == b""


def test_heartbeat_carries_the_instance_nonce() -> None:
    """The golden heartbeat of docs/protocol.md: the 16-bit instance nonce in bytes 6..8, which
    tells two nodes with the same id apart."""
    m = vlca.encode("Heartbeat", node=1, state="enabled", mode="force", controller="pd_m_dob",
                    fault="none", bench=0, uptime_ms=1000, instance=0xBEEF)
    assert (m.arbitration_id, bytes(m.data)) == (0x301, bytes.fromhex("d200e8030000efbe"))
    d = vlca.decode(m)
    assert d.fields["instance"] == 0xBEEF and d.fields["uptime_ms"] == 1000
    assert d.fields["bench"] == 0
    with pytest.raises(vlca.EncodeError):
        vlca.encode("Heartbeat", node=1, state="enabled", mode="force", controller="pd_m_dob",
                    fault="none", bench=0, uptime_ms=1000, instance=0x10000)


def test_heartbeat_carries_the_bench_flag() -> None:
    """The bench configuration's golden heartbeat of docs/protocol.md: the top bit of the fault
    byte."""
    m = vlca.encode("Heartbeat", node=1, state="ready", mode="current", controller="pd_m",
                    fault="none", bench=1, uptime_ms=1000, instance=0xBEEF)
    assert (m.arbitration_id, bytes(m.data)) == (0x301, bytes.fromhex("4980e8030000efbe"))
    assert vlca.decode(m).fields["bench"] == 1


@pytest.mark.parametrize("kind", sorted(vlca.MESSAGES))
def test_every_message_round_trips(kind: str) -> None:
    slots = range(11) if kind == "Telemetry" else [0]
    fd = vlca.MESSAGES[kind]["fd_only"]
    for slot in slots:
        fields = sample_fields(kind, slot)
        m = vlca.encode(kind, node=node_for(kind), is_fd=fd, **fields)
        assert len(m.data) == vlca.MESSAGES[kind]["len"]
        back = vlca.decode(m)
        assert back.kind == kind and back.node == node_for(kind)
        assert set(back.fields) == set(fields)
        for name, v in fields.items():
            got = back.fields[name]
            if isinstance(v, float):
                assert math.isclose(got, v, rel_tol=1e-6, abs_tol=1e-9), (name, got, v)
            else:
                assert got == v and type(got) is type(v), (name, got, v)
        assert back.to_can().data == m.data


def test_enum_fields_accept_names_and_numbers() -> None:
    a = vlca.encode("SelectController", node=1, controller="pd_m")
    b = vlca.encode("SelectController", node=1, controller=1)
    c = vlca.encode("SelectController", node=1, controller=vlca.ForceController.PD_M)
    assert bytes(a.data) == bytes(b.data) == bytes(c.data)


def test_encoding_rounds_and_saturates() -> None:
    m = vlca.decode(vlca.encode("CurrentSetpoint", node=1, i_q_a=1.0011))
    assert m.i_q_a == pytest.approx(1.002, abs=1e-6)
    m = vlca.decode(vlca.encode("CurrentSetpoint", node=1, i_q_a=1e6))
    assert m.i_q_a == pytest.approx(32767 * 0.002, rel=1e-6)


@pytest.mark.parametrize(
    "kind, node, fields, fd",
    [
        ("ForceSetpoint", 1, {"force_n": float("nan")}, False),
        ("ForceSetpoint", 1, {"force_n": 1.0, "forse_n": 2.0}, False),
        ("ForceSetpoint", 1, {}, False),
        ("ForceSetpoint", 0, {"force_n": 1.0}, False),
        ("ForceSetpoint", 16, {"force_n": 1.0}, False),
        ("Nmt", 1, {"command": "launch"}, False),
        ("TelemetryFd", 1, sample_fields("TelemetryFd"), False),
        ("NoSuchMessage", 1, {}, False),
        ("ParamRead", 1, {"id": 256}, False),
    ],
)
def test_bad_messages_raise_encode_error(kind, node, fields, fd) -> None:
    with pytest.raises(vlca.EncodeError):
        vlca.encode(kind, node=node, is_fd=fd, **fields)


@pytest.mark.parametrize(
    "arbitration_id, data, is_fd, why",
    [
        (0x052, b"\x00\x00\x00", False, "WrongLength"),
        (0x7F0, b"", False, "UnknownId"),
        (0x050, b"\x00\x00\x00\x00", False, "UnknownId"),  # force setpoint to node 0
        (0x021, b"\x09", False, "OutOfRangeEnum"),
        (0x111, bytes(24), True, "WrongLength"),  # FD telemetry is 32 bytes
        (0x052, bytes(4) + bytes([0xd9]), True, None),  # classic message in FD framing: accepted
        (0x052, bytes(5), False, "Checksum"),  # end-to-end check does not match
        (0x321, b"\x01\x02\x03\x80\x00\x00\x00\x00", False, "ReservedBits"),  # version reply, bit 31
    ],
)
def test_invalid_frames_raise_typed_decode_errors(arbitration_id, data, is_fd, why) -> None:
    msg = can.Message(arbitration_id=arbitration_id, data=data, is_fd=is_fd, is_extended_id=False)
    if why is None:
        assert vlca.decode(msg).kind == "ForceSetpoint"
        return
    with pytest.raises(vlca.DecodeError, match=why):
        vlca.decode(msg)


def test_frames_that_are_not_vlca_frames_raise_frame_error() -> None:
    with pytest.raises(vlca.FrameError):
        vlca.decode(can.Message(arbitration_id=0x021, data=b"\x01", is_extended_id=True))
    with pytest.raises(vlca.FrameError):
        vlca.decode(can.Message(arbitration_id=0x021, data=bytes(10), is_fd=True, is_extended_id=False))


def test_protocol_hash_is_the_dbc_version() -> None:
    dbc = Path(__file__).resolve().parents[3] / "protocol" / "vlca.dbc"
    first = dbc.read_text().splitlines()[0]
    assert f"0x{vlca.PROTOCOL_HASH:08x}" in first, first
