"""The live Foxglove view: `vlca monitor --foxglove 127.0.0.1:0` on a served `vlca sim`, driven by
a plain WebSocket client on the `foxglove.sdk.v1` subprotocol (docs/host.md, "Live in Foxglove").

It subscribes to the channels a recording has, decodes their messages against the JSON schemas
the server advertises (the ones `vlca record` writes into MCAP files), reads parameters through
the node, and checks that writes are refused: all of them without --foxglove-allow-writes, an
out-of-range one by the node with it. It prints the round trip of a parameter get.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import time
from pathlib import Path
from typing import Dict, List, Optional

import pytest

websockets_sync = pytest.importorskip("websockets.sync.client")

SUBPROTOCOL = "foxglove.sdk.v1"
BANNER = re.compile(r"foxglove: live view on (ws://\S+)")
TIMEOUT_S = 30.0


def _json_type_ok(value, types) -> bool:
    if isinstance(types, str):
        types = [types]
    for t in types:
        if t == "null" and value is None:
            return True
        if t == "boolean" and isinstance(value, bool):
            return True
        if t == "integer" and isinstance(value, int) and not isinstance(value, bool):
            return True
        if t == "number" and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if t == "string" and isinstance(value, str):
            return True
        if t == "array" and isinstance(value, list):
            return True
        if t == "object" and isinstance(value, dict):
            return True
    return False


def check_against_schema(msg: dict, schema: dict) -> None:
    """The JSON Schema subset our schemas use: required keys, property types, enums."""
    assert schema["type"] == "object"
    for key in schema.get("required", []):
        assert key in msg, f"{schema['title']}: `{key}` missing in {msg}"
    for key, value in msg.items():
        prop = schema["properties"].get(key)
        assert prop is not None, f"{schema['title']}: `{key}` not in the schema"
        assert _json_type_ok(value, prop["type"]), f"{schema['title']}.{key} = {value!r}"
        if "enum" in prop:
            assert value in prop["enum"], f"{schema['title']}.{key} = {value!r}"


class Client:
    """A minimal foxglove.sdk.v1 client: JSON ops in text frames, messages in binary frames."""

    def __init__(self, url: str) -> None:
        self._conn = websockets_sync.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10)
        self.ws = self._conn.__enter__()
        assert self.ws.subprotocol == SUBPROTOCOL
        self.channels: Dict[int, dict] = {}
        self.statuses: List[dict] = []
        self.server_info: Optional[dict] = None
        self.messages: List[tuple] = []  # (subscription id, log time ns, payload)

    def close(self) -> None:
        self._conn.__exit__(None, None, None)

    def _take(self, raw) -> Optional[dict]:
        if isinstance(raw, bytes):
            assert raw[0] == 0x01, f"binary opcode {raw[0]}"
            sub, t_ns = struct.unpack_from("<IQ", raw, 1)
            self.messages.append((sub, t_ns, raw[13:]))
            return None
        op = json.loads(raw)
        if op["op"] == "serverInfo":
            self.server_info = op
        elif op["op"] == "advertise":
            for c in op["channels"]:
                self.channels[c["id"]] = c
        elif op["op"] == "status":
            self.statuses.append(op)
        return op

    def wait(self, pred, timeout: float = TIMEOUT_S, what: str = "") -> dict:
        """Reads until `pred(op)` holds for a JSON op (binary messages are kept); returns it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                raw = self.ws.recv(timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            op = self._take(raw)
            if op is not None and pred(op):
                return op
        pytest.fail(f"timed out waiting for {what}; statuses {self.statuses}")

    def channel(self, topic: str) -> dict:
        for c in self.channels.values():
            if c["topic"] == topic:
                return c
        self.wait(
            lambda op: op["op"] == "advertise" and any(c["topic"] == topic for c in op["channels"]),
            what=f"channel {topic}",
        )
        return self.channel(topic)

    def get(self, names: List[str], req: str) -> dict:
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names, "id": req}))
        return self.wait(
            lambda op: op["op"] == "parameterValues" and op.get("id") == req, what=f"get {req}"
        )

    def set(self, params: List[dict], req: str) -> dict:
        self.ws.send(json.dumps({"op": "setParameters", "parameters": params, "id": req}))
        return self.wait(
            lambda op: op["op"] == "parameterValues" and op.get("id") == req, what=f"set {req}"
        )


def values(reply: dict) -> Dict[str, float]:
    return {p["name"]: p["value"] for p in reply["parameters"]}


@pytest.fixture
def params(vlca_bin: Path) -> Dict[str, dict]:
    out = subprocess.run(
        [str(vlca_bin), "param", "list", "--json"], capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 0, out.stderr
    return {p["name"]: p for p in json.loads(out.stdout)}


@pytest.fixture
def served(vlca_sim_cmd: Path, bus_name: str, spawn) -> str:
    """`vlca sim` serving one actuator on `bus_name` (its heartbeat is waited for through the
    live view itself, so this needs no `vlca` Python package)."""
    spawn([vlca_sim_cmd, "sim", "--bus", f"iceoryx2:{bus_name}", "--model", "actuator"])
    return bus_name


def start_live(vlca_bin: Path, bus_name: str, spawn, *extra: str, command=None):
    """Starts `command` (default: `vlca monitor`) with `--foxglove 127.0.0.1:0` on `bus_name`
    and connects a client to the URL it prints."""
    command = command or ["monitor", "--format", "table"]
    proc = spawn(
        [vlca_bin, "--bus", f"iceoryx2:{bus_name}", *command,
         "--foxglove", "127.0.0.1:0", *extra]
    )
    if not proc.wait_for_output("foxglove: live view on", TIMEOUT_S):
        out, err = proc.stop()
        if "built without the live view" in err and os.environ.get("VLCA_REQUIRE_SIM") != "1":
            pytest.skip("this vlca has no `foxglove` feature")
        pytest.fail(f"no live view:\n{out}\n{err}")
    url = next(m.group(1) for line in proc.err if (m := BANNER.search(line)))
    client = Client(url)
    client.wait(lambda op: op["op"] == "serverInfo", what="serverInfo")
    return proc, client


def test_live_channels_match_the_recordings_and_parameters_go_through_the_node(
    vlca_bin: Path, served: str, spawn, params, capsys, tmp_path: Path
) -> None:
    proc, c = start_live(vlca_bin, served, spawn)
    try:
        assert "parameters" in c.server_info["capabilities"]
        assert "clientPublish" not in c.server_info["capabilities"]
        # Get: through the node (ParamRead), one name and every parameter of the nodes seen.
        c.channel("/vlca/node1/Heartbeat")
        name = "/vlca/node1/stiffness_n_per_m"
        got = values(c.get([name], "g1"))
        lo, hi = params["stiffness_n_per_m"]["min"], params["stiffness_n_per_m"]["max"]
        assert lo <= got[name] <= hi and got[name] > 0
        every = values(c.get([], "all"))
        assert set(every) == {f"/vlca/node1/{p}" for p in params}
        assert every[name] == got[name]
        # An unknown name: an error status, no value.
        assert values(c.get(["/vlca/node1/bogus"], "g2")) == {}
        assert any("unknown parameter" in s["message"] for s in c.statuses)

        # The round trip of a get: client -> live server -> node -> back (nothing subscribed yet).
        rtts = []
        for i in range(30):
            t0 = time.perf_counter()
            assert name in values(c.get([name], f"rt{i}"))
            rtts.append((time.perf_counter() - t0) * 1e3)
        rtts.sort()
        with capsys.disabled():
            print(f"\nfoxglove parameter get round trip (vlca monitor --foxglove, debug build, "
                  f"{len(rtts)} gets): median {rtts[len(rtts) // 2]:.2f} ms, "
                  f"min {rtts[0]:.2f} ms, max {rtts[-1]:.2f} ms")

        # The channels of an MCAP recording, with their schemas; subscribe and decode.
        topics = ["/vlca/node1/TelemetrySnapshot", "/vlca/node1/Heartbeat", "/vlca/frames"]
        chans = {t: c.channel(t) for t in topics}
        for i, t in enumerate(topics, start=1):
            assert chans[t]["encoding"] == "json" and chans[t]["schemaEncoding"] == "jsonschema"
        c.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": chans[t]["id"]} for i, t in enumerate(topics, start=1)]}))
        end = time.monotonic() + TIMEOUT_S
        while time.monotonic() < end and {m[0] for m in c.messages} != {1, 2, 3}:
            try:
                c._take(c.ws.recv(timeout=1.0))
            except TimeoutError:
                pass
        assert {m[0] for m in c.messages} == {1, 2, 3}, "a subscribed channel sent nothing"
        now_ns = time.time_ns()
        for sub, t_ns, payload in c.messages[:300]:
            topic = topics[sub - 1]
            check_against_schema(json.loads(payload), json.loads(chans[topic]["schema"]))
            assert abs(t_ns - now_ns) < 60e9, "log time is not Unix time"
        snaps = [json.loads(m[2]) for m in c.messages if m[0] == 1]
        assert snaps[-1]["node"] == 1 and snaps[-1]["state"] is not None
        assert isinstance(snaps[-1]["force_n"], float)

        # The same schemas as an MCAP file of the same bus (the `mcap` package reads it).
        mcap_reader = pytest.importorskip("mcap.reader")
        rec = tmp_path / "r.mcap"
        r = subprocess.run(
            [str(vlca_bin), "--bus", f"iceoryx2:{served}", "record", "--out", str(rec),
             "--duration", "0.5"], capture_output=True, text=True, timeout=60,
        )
        assert r.returncode == 0, r.stderr
        with open(rec, "rb") as f:
            summary = mcap_reader.make_reader(f).get_summary()
        recorded = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
        for t in topics:
            s = recorded[t]
            assert s.name == chans[t]["schemaName"], t
            assert json.loads(s.data) == json.loads(chans[t]["schema"]), t

        # Read-only: every set refused, before it reaches the node.
        c.statuses.clear()
        assert values(c.set([{"name": name, "value": got[name] * 0.9}], "s1")) == {}
        assert any(s["level"] == 2 and "--foxglove-allow-writes" in s["message"] for s in c.statuses)
        assert values(c.get([name], "g3"))[name] == got[name]
    finally:
        c.close()
    out, err = proc.stop()
    assert "panicked" not in err, err


def test_writes_need_the_flag_and_the_node_checks_them(
    vlca_bin: Path, served: str, spawn, params
) -> None:
    proc, c = start_live(vlca_bin, served, spawn, "--foxglove-allow-writes")
    try:
        c.channel("/vlca/node1/Heartbeat")  # the node is on the bus
        name = "/vlca/node1/force_kp"
        p = params["force_kp"]
        before = values(c.get([name], "g0"))[name]
        # Out of range: the node refuses it (ParamAck out_of_range) and the client is told.
        c.statuses.clear()
        assert values(c.set([{"name": name, "value": p["max"] * 10 + 1}], "s1")) == {}
        assert any(s["level"] == 2 and "out_of_range" in s["message"] for s in c.statuses), c.statuses
        assert values(c.get([name], "g1"))[name] == before
        # In range: accepted, read back, and put back.
        new = round((before + p["min"]) / 2 if before > p["min"] else before + 1e-3, 6)
        applied = values(c.set([{"name": name, "value": new}], "s2"))
        assert applied[name] == pytest.approx(new, rel=1e-5)
        assert values(c.get([name], "g2"))[name] == pytest.approx(new, rel=1e-5)
        assert values(c.set([{"name": name, "value": before}], "s3"))[name] == pytest.approx(before, rel=1e-6)
    finally:
        c.close()
    out, err = proc.stop()
    assert "panicked" not in err, err


def test_stream_serves_the_live_view_of_what_it_drives(vlca_bin: Path, served: str, spawn) -> None:
    """`vlca stream --foxglove`: the stream's own setpoints and the node's answers on the same
    channels, a parameter read through the node while it streams, and a clean exit."""
    proc, c = start_live(
        vlca_bin, served, spawn,
        command=["stream", "--mode", "force", "--wave", "step:80:0.2", "--duration", "4"],
    )
    try:
        snap = c.channel("/vlca/node1/TelemetrySnapshot")
        # The setpoints the stream sends (the virtual bus runs CAN FD: their FD form).
        setp = c.channel("/vlca/node1/ForceSetpointFd")
        c.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": snap["id"]}, {"id": 2, "channelId": setp["id"]}]}))
        name = "/vlca/node1/stiffness_n_per_m"
        assert values(c.get([name], "g1"))[name] > 0, "a parameter read while streaming"
        end = time.monotonic() + TIMEOUT_S
        followed = False
        while time.monotonic() < end and not followed:
            try:
                c._take(c.ws.recv(timeout=1.0))
            except TimeoutError:
                continue
            snaps = [json.loads(m[2]) for m in c.messages if m[0] == 1]
            followed = any(s["state"] == "enabled" and abs(s["force_n"] - 80.0) < 15.0
                           for s in snaps[-50:])
        sent = [json.loads(m[2]) for m in c.messages if m[0] == 2]
        check_against_schema(sent[-1], json.loads(setp["schema"]))
        assert sent and sent[-1]["force_n"] == pytest.approx(80.0), sent[-1:]
        assert followed, "the live view never showed the node enabled near the 80 N it was sent"
    finally:
        c.close()
    assert proc.p.wait(timeout=TIMEOUT_S) == 0, "".join(proc.err)
    out, err = proc.stop()
    assert "streamed" in out and "panicked" not in err, err
