"""`vlca bridge zenoh` seen from an independent Zenoh peer (docs/ros2.md).

The peer is eclipse-zenoh's Python API and decodes with the `rosbags` CDR codec of ROS 2 Jazzy,
so nothing here shares code with the bridge: the key expressions, the liveliness tokens, the
attachment and the payloads must be what rmw_zenoh writes.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")
rosbags_typesys = pytest.importorskip("rosbags.typesys")
from zenoh import ext  # noqa: E402

from conftest import wait_until  # noqa: E402

# Published RIHS01 hashes of ROS 2 Jazzy (docs/ros2.md, "Wire format").
JOINT_STATE_KEY = (
    "0/joint_states/sensor_msgs::msg::dds_::JointState_/"
    "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
)
FORCE_KEY = (
    "0/vlca/force_commands/std_msgs::msg::dds_::Float64MultiArray_/"
    "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
)
CONTROL_MSGS = {
    "control_msgs/msg/InterfaceValue": "string[] interface_names\nfloat64[] values\n",
    "control_msgs/msg/DynamicJointState": (
        "std_msgs/Header header\nstring[] joint_names\nInterfaceValue[] interface_values\n"
    ),
}


def typestore():
    ts = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
    types = {}
    for name, text in CONTROL_MSGS.items():
        types.update(rosbags_typesys.get_types_from_msg(text, name))
    ts.register(types)
    return ts


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def peer(port: int):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def has_bridge(binary) -> bool:
    r = subprocess.run([str(binary), "bridge", "zenoh", "--help"], capture_output=True)
    return r.returncode == 0


@pytest.fixture
def bridge_bin(vlca_sim_cmd):
    if not has_bridge(vlca_sim_cmd):
        msg = "this `vlca` has no `bridge zenoh` (build it with --features zenoh)"
        if os.environ.get("VLCA_REQUIRE_SIM") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return vlca_sim_cmd


def start(spawn, binary, bus_name, port, *extra):
    sim = spawn([binary, "sim", "--bus", f"iceoryx2:{bus_name}", "--model", "actuator"])
    time.sleep(1.0)
    br = spawn(
        [binary, "--bus", f"iceoryx2:{bus_name}", "bridge", "zenoh", "--listen",
         "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{port}", *extra]
    )
    assert br.wait_for_output("bridge: node", 30.0), (sim.stop(), br.stop())
    return sim, br


class Inbox:
    def __init__(self):
        self.samples = []

    def __call__(self, s):
        self.samples.append((time.monotonic(), str(s.key_expr), bytes(s.payload.to_bytes()),
                             s.attachment))


def test_joint_states_tokens_and_attachment(bridge_bin, bus_name, spawn):
    port = free_port()
    ts = typestore()
    with peer(port) as z:
        inbox = Inbox()
        sub = z.declare_subscriber("0/joint_states/*/*", inbox)
        _sim, br = start(spawn, bridge_bin, bus_name, port)
        assert wait_until(lambda: len(inbox.samples) >= 20, 10.0), br.stop()
        t0, n0 = time.monotonic(), len(inbox.samples)
        time.sleep(2.0)
        rate = (len(inbox.samples) - n0) / (time.monotonic() - t0)
        print(f"\nbridge joint_states rate: {rate:.1f} Hz (default --publish-hz 100)")
        assert 80.0 < rate < 120.0
        _, key, payload, att = inbox.samples[-1]
        assert key == JOINT_STATE_KEY
        msg = ts.deserialize_cdr(payload, "sensor_msgs/msg/JointState")
        assert list(msg.name) == ["node1"]
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 1
        assert abs(msg.header.stamp.sec - time.time()) < 5
        seqs = []
        for _, _, _, a in inbox.samples[-5:]:
            seq, stamp, gid = ext.z_deserialize(tuple[ext.Int64, ext.Int64, list[ext.UInt8]], a)
            seqs.append(seq)
            assert len(gid) == 16
            assert abs(stamp / 1e9 - time.time()) < 5
        assert seqs == list(range(seqs[0], seqs[0] + 5))
        tokens = [str(r.ok.key_expr) for r in z.liveliness().get("@ros2_lv/0/**", timeout=2.0)
                  if r.ok is not None]
        node = [t for t in tokens if "/NN/" in t]
        assert len(node) == 1 and node[0].endswith("/NN/%/%/vlca"), tokens
        assert any(t.endswith("/MP/%/%/vlca/%joint_states/sensor_msgs::msg::dds_::JointState_/"
                              + JOINT_STATE_KEY.split("/")[-1] + "/::,:,:,:,,") for t in tokens)
        assert any("/MP/%/%/vlca/%dynamic_joint_states/control_msgs::msg::dds_::"
                   "DynamicJointState_/RIHS01_" in t for t in tokens), tokens
        # State only: no subscriber without --allow-commands.
        assert not any("/MS/" in t for t in tokens), tokens
        del sub


def force_command(ts, value):
    T = ts.types
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    m = T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.array([value]))
    return bytes(ts.serialize_cdr(m, "std_msgs/msg/Float64MultiArray"))


def last_dynamic(ts, inbox):
    _, _, payload, _ = inbox.samples[-1]
    m = ts.deserialize_cdr(payload, "control_msgs/msg/DynamicJointState")
    iv = m.interface_values[0]
    return dict(zip(iv.interface_names, iv.values))


def command_run(bridge_bin, bus_name, spawn, allow):
    port = free_port()
    ts = typestore()
    with peer(port) as z:
        inbox = Inbox()
        z.declare_subscriber("0/dynamic_joint_states/*/*", inbox)
        _sim, br = start(spawn, bridge_bin, bus_name, port,
                         *(["--allow-commands"] if allow else []))
        assert wait_until(lambda: len(inbox.samples) >= 5, 10.0), br.stop()
        pub = z.declare_publisher(FORCE_KEY)
        gid = list(range(16))
        sent_at = None
        crossed = None
        for k in range(300):  # 1.5 s at 200 Hz
            att = ext.z_serialize((ext.Int64(k + 1), ext.Int64(time.time_ns()),
                                   [ext.UInt8(b) for b in gid]))
            pub.put(force_command(ts, 0.0 if k < 100 else 100.0), attachment=att)
            if k == 100:
                sent_at = time.monotonic()
            if sent_at and crossed is None and inbox.samples[-1][0] > sent_at:
                if last_dynamic(ts, inbox)["force"] > 50.0:
                    crossed = inbox.samples[-1][0]
            time.sleep(0.005)
        state_following = last_dynamic(ts, inbox)
        # Stale: the stream stops; the host's safe stop leaves the node not enabled.
        time.sleep(1.0)
        state_after = last_dynamic(ts, inbox)
        return br, state_following, state_after, sent_at, crossed


ENABLED = 2.0  # NodeState::Enabled


def test_commands_are_followed_then_a_stale_stream_stops(bridge_bin, bus_name, spawn):
    br, following, after, sent_at, crossed = command_run(bridge_bin, bus_name, spawn, True)
    out, err = br.stop()
    assert following["state"] == ENABLED, (following, err)
    assert abs(following["force"] - 100.0) < 20.0, following
    assert crossed is not None, following
    print(f"\ncommand-to-telemetry latency (force step to 50 % in dynamic_joint_states): "
          f"{(crossed - sent_at) * 1e3:.1f} ms")
    assert after["state"] != ENABLED, after
    assert "stale" in err, err


def test_commands_are_ignored_without_allow_commands(bridge_bin, bus_name, spawn):
    br, following, after, _, crossed = command_run(bridge_bin, bus_name, spawn, False)
    br.stop()
    assert following["state"] != ENABLED, following
    assert abs(following["force"]) < 20.0 and crossed is None, following


def test_allow_commands_off_loopback_is_refused(bridge_bin):
    r = subprocess.run([str(bridge_bin), "bridge", "zenoh", "--allow-commands", "--listen",
                        "tcp/0.0.0.0:0"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2, r
    assert "loopback" in r.stderr, r.stderr


def test_ros2_topic_echo_sees_the_bridge(bridge_bin, bus_name, spawn):
    if shutil.which("ros2") is None or shutil.which("rmw_zenohd") is None:
        pytest.skip("no `ros2` and `rmw_zenohd` on PATH (ROS 2 Jazzy with rmw_zenoh_cpp)")
    router = spawn(["rmw_zenohd"])
    time.sleep(2.0)
    spawn([bridge_bin, "--bus", f"iceoryx2:{bus_name}", "sim", "--model", "actuator"])
    time.sleep(1.0)
    spawn([bridge_bin, "--bus", f"iceoryx2:{bus_name}", "bridge", "zenoh"])
    env = dict(os.environ, RMW_IMPLEMENTATION="rmw_zenoh_cpp")
    r = subprocess.run(["ros2", "topic", "echo", "--once", "/joint_states"], env=env,
                       capture_output=True, text=True, timeout=60)
    router.stop()
    assert r.returncode == 0 and "node1" in r.stdout, r
