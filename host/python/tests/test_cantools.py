"""Frames captured from the simulator, decoded by cantools with the generated DBC
(`protocol/vlca.dbc`), agree exactly with what vlca-protocol decodes.

"Exactly" means: the same set of signals (the active multiplexed slot included), the same raw
counts for every scaled, integer and enum signal, the same enum names, bit-identical f32 values
for float signals, and physical values within one f32 ulp (vlca-protocol multiplies raw by scale
in f32 arithmetic, as the firmware does; cantools in f64 from the DBC's decimal scale).
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from pathlib import Path
from typing import List

import can
import cantools
import numpy as np
import pytest

import vlca

DBC = Path(__file__).resolve().parents[3] / "protocol" / "vlca.dbc"


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def field_def(kind: str, name: str, slot):
    for f in vlca.MESSAGES[kind]["fields"]:
        if f["name"] == name and (f["mux"] != "slot" or f["slot"] == slot):
            return f
    raise KeyError(name)


def assert_agrees(db, m: can.Message) -> int:
    """Compare one frame; returns the number of signals compared."""
    ours = vlca.decode(m)
    data = bytes(m.data)
    dbc_msg = db.get_message_by_frame_id(m.arbitration_id)
    assert dbc_msg.is_fd == m.is_fd or not dbc_msg.is_fd, dbc_msg.name
    assert dbc_msg.name.split("_")[0] == ours.kind
    raw = dbc_msg.decode(data, decode_choices=False, scaling=False)
    phys = dbc_msg.decode(data, decode_choices=True, scaling=True)
    names = set(ours.fields) - {"group"}
    # The end-to-end check byte is the codec's (written by encode, verified by decode): the DBC
    # carries it as a signal, vlca.decode does not return it.
    checks = {f["name"] for f in vlca.MESSAGES[ours.kind]["fields"] if f["kind"] == "crc8"}
    assert set(raw) - checks == names, (ours.kind, sorted(raw), sorted(names))
    slot = int(ours.fields["slot"]) if "slot" in ours.fields else None
    for name in names:
        f = field_def(ours.kind, name, slot)
        v, r, p = ours.fields[name], raw[name], phys[name]
        where = f"{dbc_msg.name}.{name}"
        if f["kind"] == "enum":
            assert r == int(v), where
            assert str(p) == v.name.lower(), where
        elif f["kind"] == "integer":
            assert r == v and isinstance(v, int), where
        elif f["kind"] == "float32":
            assert struct.pack("<f", r) == struct.pack("<f", v), where
        else:
            scale = f["scale"]
            if math.isinf(v):
                assert f["kind"] == "scaled_inf_max" and r == f["raw_max"], where
                continue
            assert r == round(v / scale), (where, r, v)
            # vlca-protocol computes raw * scale in f32 (the firmware's arithmetic), cantools in
            # f64 from the decimal scale: the products may differ in the last f32 bit only.
            assert abs(np.float32(p) - np.float32(v)) <= abs(np.spacing(np.float32(v))), (where, p, v)
    return len(names)


def capture(sim: vlca.Simulator, seconds: float, setpoint) -> List[can.Message]:
    """Stream a setpoint every 1 ms (the node's force-loop period) and capture both directions."""
    frames: List[can.Message] = []
    n = int(round(seconds * 1000))
    for k in range(n):
        cmd = setpoint(k * 1e-3)
        sim.send(cmd)
        frames.append(cmd)
        sim.step(1e-3)
        frames.extend(sim.recv_all())
    return frames


def test_simulator_frames_decode_identically_with_cantools(db) -> None:
    sim = vlca.Simulator(seed=3, material="pu90a")
    host = [vlca.encode("VersionQuery", node=1), vlca.encode("Nmt", node=1, command="enable"),
            vlca.encode("SelectController", node=1, controller="pd_m_dob")]
    for p in (vlca.ParamId.FORCE_KP, vlca.ParamId.WATCHDOG_TIMEOUT_S, vlca.ParamId.STIFFNESS_N_PER_M):
        host.append(vlca.encode("ParamRead", node=1, id=p))
    # Rejected while enabled: the ack says why.
    host.append(vlca.encode("ParamWrite", node=1, id=vlca.ParamId.CURRENT_LOOP_HZ, value=10000.0))
    frames: List[can.Message] = []
    for h in host:
        sim.send(h)
        frames.append(h)
        sim.step(0.002)
        frames.extend(sim.recv_all())
    # A force chirp, 0.5 s: telemetry carries real, changing values in every slot.
    frames += capture(sim, 0.5, lambda t: vlca.encode(
        "ForceSetpoint", node=1, force_n=200.0 + 150.0 * math.sin(2 * math.pi * (5 + 40 * t) * t)))
    # Silence: the watchdog fires, so the capture holds a fault frame as well.
    sim.step(0.2)
    frames.extend(sim.recv_all())

    kinds = Counter(vlca.decode(f).kind for f in frames)
    for k in ("Telemetry", "Heartbeat", "VersionReply", "ParamAck", "ForceSetpoint", "Fault"):
        assert kinds[k] > 0, kinds
    slots = {int(vlca.decode(f).slot) for f in frames if vlca.decode(f).kind == "Telemetry"}
    assert slots == set(range(11))
    forces = [vlca.decode(f).force_n for f in frames if vlca.decode(f).kind == "Telemetry"]
    assert max(forces) - min(forces) > 100.0, "telemetry should follow the chirp"

    compared = sum(assert_agrees(db, f) for f in frames)
    assert compared > 3 * len(frames)


def test_fd_telemetry_decodes_identically_with_cantools(db) -> None:
    sim = vlca.Simulator(seed=4, telemetry_fd=True)
    sim.send(vlca.encode("Nmt", node=1, command="enable"))
    frames = capture(sim, 0.2, lambda t: vlca.encode("ForceSetpoint", node=1, force_n=300.0 * t))
    fd = [f for f in frames if f.is_fd]
    assert fd and all(vlca.decode(f).kind == "TelemetryFd" for f in fd)
    for f in frames:
        assert_agrees(db, f)


def test_every_message_kind_agrees_with_cantools(db) -> None:
    """Frames vlca encodes for every kind (not only those the simulator emits)."""
    from test_protocol import node_for, sample_fields

    for kind, m in vlca.MESSAGES.items():
        for slot in range(11) if kind == "Telemetry" else [0]:
            frame = vlca.encode(kind, node=node_for(kind), is_fd=m["fd_only"],
                                **sample_fields(kind, slot))
            assert_agrees(db, frame)
