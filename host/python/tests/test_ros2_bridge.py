"""`vlca bridge zenoh` seen from an independent Zenoh peer (docs/ros2.md).

The peer is eclipse-zenoh's Python API and decodes with the `rosbags` CDR codec of ROS 2 Jazzy,
so nothing here shares code with the bridge: the key expressions, the liveliness tokens, the
attachment and the payloads must be what rmw_zenoh writes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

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


# --- Commands off loopback: mTLS and Zenoh's access control (docs/ros2.md) ---------------------

REPO = Path(__file__).resolve().parents[3]
CERTS_SCRIPT = REPO / "scripts" / "ros2-certs.sh"


@pytest.fixture
def certs(tmp_path):
    """The certificates as docs/ros2.md makes them: scripts/ros2-certs.sh DIR CN..."""
    if shutil.which("openssl") is None:
        pytest.skip("no `openssl` CLI on PATH")
    d = tmp_path / "certs"
    r = subprocess.run(["bash", str(CERTS_SCRIPT), str(d), "operator", "intruder"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r
    for name in ["ca", "bridge", "operator", "intruder"]:
        assert (d / f"{name}.pem").is_file() and (d / f"{name}.key").is_file(), name
    return d


@pytest.fixture
def foreign_certs(tmp_path, certs):
    """Another CA's `operator`: the right CN, the wrong CA."""
    d = tmp_path / "foreign"
    r = subprocess.run(["bash", str(CERTS_SCRIPT), str(d), "operator"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r
    # The peer trusts the bridge's CA, but offers the foreign certificate.
    shutil.copy(certs / "ca.pem", d / "ca.pem")
    return d


def tls_peer(certs, port, cn):
    """A peer that connects to the bridge's TLS listener, with the client certificate of `cn`
    (None: with the CA only, offering no certificate of its own, as a client without mTLS)."""
    tls = {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": cn is not None,
           "verify_name_on_connect": True}
    if cn is not None:
        tls.update(connect_certificate=str(certs / f"{cn}.pem"),
                   connect_private_key=str(certs / f"{cn}.key"))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["tls/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(conf)


def tcp_peer(port):
    """A plain TCP peer that connects to the bridge's loopback TCP listener."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def publish_force(ts, z, value, seconds, key=FORCE_KEY):
    """`value` N on the command topic at 200 Hz for `seconds`, as `ros2 topic pub -r 200`."""
    pub = z.declare_publisher(key)
    gid = [ext.UInt8(b) for b in range(16)]
    for k in range(int(seconds * 200)):
        att = ext.z_serialize((ext.Int64(k + 1), ext.Int64(time.time_ns()), gid))
        pub.put(force_command(ts, value), attachment=att)
        time.sleep(0.005)
    pub.undeclare()


def watched(ts, inbox, since):
    """The largest |force| and whether the node was ever enabled, in the samples after `since`."""
    forces, enabled = [], False
    for t, _, payload, _ in list(inbox.samples):
        if t < since:
            continue
        m = ts.deserialize_cdr(payload, "control_msgs/msg/DynamicJointState")
        v = dict(zip(m.interface_values[0].interface_names, m.interface_values[0].values))
        forces.append(abs(v["force"]))
        enabled = enabled or v["state"] == ENABLED
    return (max(forces) if forces else None), enabled


def test_mtls_commands_only_from_listed_peers(bridge_bin, bus_name, spawn, certs,
                                              foreign_certs):
    """On a TLS listener with client certificates required and `--command-peer operator`:
    (b) a valid certificate with another CN, (c) no certificate, and a plain TCP peer on
    loopback cannot command; (a) CN=operator can."""
    tls_port, tcp_port = free_port(), free_port()
    ts = typestore()
    sim = spawn([bridge_bin, "sim", "--bus", f"iceoryx2:{bus_name}", "--model", "actuator"])
    time.sleep(1.0)
    br = spawn([bridge_bin, "--bus", f"iceoryx2:{bus_name}", "bridge", "zenoh",
                "--listen", f"tls/127.0.0.1:{tls_port}", "--listen", f"tcp/127.0.0.1:{tcp_port}",
                "--tls-ca", str(certs / "ca.pem"), "--tls-cert", str(certs / "bridge.pem"),
                "--tls-key", str(certs / "bridge.key"), "--allow-commands", "--mode", "force",
                "--command-peer", "operator", "--duration", "40"])
    assert br.wait_for_output("bridge: authentication", 30.0), (sim.stop(), br.stop())
    assert br.wait_for_output("certificate CN operator", 1.0), br.stop()

    # A valid certificate of another CN connects and sees the state (default allow)...
    with tls_peer(certs, tls_port, "intruder") as intruder:
        inbox = Inbox()
        intruder.declare_subscriber("0/dynamic_joint_states/*/*", inbox)
        assert wait_until(lambda: len(inbox.samples) >= 5, 10.0), br.stop()
        # (b) ...but its commands are denied by the access control: the node stays idle.
        t0 = time.monotonic()
        publish_force(ts, intruder, 100.0, 1.5)
        # A wildcard put that intersects the topic escapes the rule on the topic's key
        # expression; the bridge takes only the topic's own key and counts the rest.
        publish_force(ts, intruder, 100.0, 0.1, key="0/vlca/**")
        time.sleep(0.2)
        force, enabled = watched(ts, inbox, t0)
        assert force is not None and force < 20.0 and not enabled, (force, enabled)

        # (c) No client certificate: the TLS handshake fails, so it sees nothing and its
        # commands go nowhere.
        with tls_peer(certs, tls_port, None) as anonymous:
            seen = Inbox()
            anonymous.declare_subscriber("0/dynamic_joint_states/*/*", seen)
            time.sleep(1.0)
            t0 = time.monotonic()
            publish_force(ts, anonymous, 100.0, 1.5)
            force, enabled = watched(ts, inbox, t0)
            assert force is not None and force < 20.0 and not enabled, (force, enabled)
            assert seen.samples == [], "a peer without a certificate reached the bridge"

        # CN=operator, but from another CA: the handshake fails too.
        with tls_peer(foreign_certs, tls_port, "operator") as forged:
            seen = Inbox()
            forged.declare_subscriber("0/dynamic_joint_states/*/*", seen)
            time.sleep(1.0)
            t0 = time.monotonic()
            publish_force(ts, forged, 100.0, 1.5)
            force, enabled = watched(ts, inbox, t0)
            assert force is not None and force < 20.0 and not enabled, (force, enabled)
            assert seen.samples == [], "a certificate of another CA reached the bridge"

        # A plain TCP peer on loopback is unauthenticated: not listed, so denied too.
        with tcp_peer(tcp_port) as plain:
            time.sleep(1.0)
            t0 = time.monotonic()
            publish_force(ts, plain, 100.0, 1.5)
            force, enabled = watched(ts, inbox, t0)
            assert force is not None and force < 20.0 and not enabled, (force, enabled)

        # (a) CN=operator, listed: followed.
        with tls_peer(certs, tls_port, "operator") as operator:
            time.sleep(1.0)
            publish_force(ts, operator, 0.0, 0.3)
            t0 = time.monotonic()
            publish_force(ts, operator, 100.0, 1.5)
            following = last_dynamic(ts, inbox)
            force, enabled = watched(ts, inbox, t0)
            assert enabled and following["state"] == ENABLED, following
            assert abs(following["force"] - 100.0) < 20.0, following

    assert br.wait_for_output("bridge: published", 60.0), br.stop()
    out, err = br.stop()
    m = re.search(r"(\d+) command samples rejected", out)
    assert m is not None, (out, err)
    # The bridge sees only the wildcard puts; what the access control denied never reached it.
    print(f"\nbridge: {m.group(0)} (the 20 wildcard puts; denied puts are not visible to it)")
    assert int(m.group(1)) == 20, out
    assert "certificate CN operator" in out, out


def test_mtls_refusals(bridge_bin, certs):
    """Exit 2 with a clear message: commands over plain TCP off loopback even with mTLS,
    mTLS commands without a --command-peer, a missing certificate, a key that is not one."""
    tls = ["--tls-ca", str(certs / "ca.pem"), "--tls-cert", str(certs / "bridge.pem"),
           "--tls-key", str(certs / "bridge.key")]
    cases = [
        (["--listen", "tcp/0.0.0.0:0", *tls, "--command-peer", "operator"], "plain TCP"),
        (["--listen", "tls/0.0.0.0:0", *tls], "--command-peer"),
        (["--listen", "tls/0.0.0.0:0", "--command-peer", "operator"], "needs mTLS"),
        (["--listen", "tls/0.0.0.0:0", *tls[:4], "--tls-key", str(certs / "absent.key"),
          "--command-peer", "operator"], "--tls-key"),
        (["--listen", "tls/0.0.0.0:0", *tls[:4], "--tls-key", str(certs / "ca.pem"),
          "--command-peer", "operator"], "--tls-key"),
    ]
    for extra, needle in cases:
        r = subprocess.run([str(bridge_bin), "bridge", "zenoh", "--allow-commands", *extra],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 2, (extra, r)
        assert needle in r.stderr, (needle, r.stderr)
