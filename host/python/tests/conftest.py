"""Shared fixtures: a private iceoryx2 prefix per test run, and the `vlca` binary."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Iterator, List, Optional, Tuple

import pytest

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True, scope="session")
def _private_bus_prefix() -> Iterator[str]:
    """Give the run its own iceoryx2 service prefix, so parallel runs cannot meet (docs/host.md).

    Set before any bus is opened; subprocesses (``vlca sim``, ``can.logger``) inherit it.
    """
    prefix = f"vlca-pytest-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    old = os.environ.get("VLCA_BUS_PREFIX")
    os.environ["VLCA_BUS_PREFIX"] = prefix
    yield prefix
    if old is None:
        os.environ.pop("VLCA_BUS_PREFIX", None)
    else:
        os.environ["VLCA_BUS_PREFIX"] = old


@pytest.fixture
def bus_name() -> str:
    """A bus name no other test uses."""
    return f"t{uuid.uuid4().hex[:10]}"


def find_vlca_binary() -> Optional[Path]:
    """The `vlca` CLI: $VLCA_BIN, else the workspace's debug or release build, else $PATH."""
    env = os.environ.get("VLCA_BIN")
    if env:
        return Path(env)
    roots = [Path(os.environ["CARGO_TARGET_DIR"])] if os.environ.get("CARGO_TARGET_DIR") else []
    roots.append(REPO / "target")
    for root in roots:
        for profile in ("debug", "release"):
            p = root / profile / "vlca"
            if p.is_file() and os.access(p, os.X_OK):
                return p
    found = shutil.which("vlca")
    return Path(found) if found else None


@pytest.fixture(scope="session")
def vlca_bin() -> Path:
    """The `vlca` binary. Missing: skip, or fail when VLCA_REQUIRE_SIM=1 (scripts/test.sh sets it)."""
    p = find_vlca_binary()
    if p is None or not p.exists():
        msg = "no `vlca` binary: build it with `cargo build -p vlca-host` or set VLCA_BIN"
        if os.environ.get("VLCA_REQUIRE_SIM") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return p


class Proc:
    """A child process whose output is collected by threads; interrupted (SIGINT, then killed) at
    the end of the test."""

    def __init__(self, args: List[str], **kw) -> None:
        self.args = args
        env = dict(kw.pop("env", None) or os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.p = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            env=env,
            **kw,
        )
        self.out: List[str] = []
        self.err: List[str] = []
        self._threads = [
            threading.Thread(target=self._pump, args=(self.p.stdout, self.out), daemon=True),
            threading.Thread(target=self._pump, args=(self.p.stderr, self.err), daemon=True),
        ]
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream, into: List[str]) -> None:
        for line in stream:
            into.append(line)

    def wait_for_output(self, text: str, timeout: float) -> bool:
        """True once `text` appears in stdout or stderr; False on timeout or exit."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.out + self.err):
                return True
            if self.p.poll() is not None:
                time.sleep(0.1)
                return any(text in line for line in self.out + self.err)
            time.sleep(0.02)
        return False

    def stop(self, timeout: float = 10.0) -> Tuple[str, str]:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
        try:
            self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
        for t in self._threads:
            t.join(2.0)
        return "".join(self.out), "".join(self.err)


@pytest.fixture
def spawn() -> Iterator:
    procs: List[Proc] = []

    def _spawn(args: List[str], **kw) -> Proc:
        proc = Proc([str(a) for a in args], **kw)
        procs.append(proc)
        return proc

    yield _spawn
    for proc in procs:
        proc.stop()


PYTHON = sys.executable


def wait_until(pred, timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()


def _sim_help_ok(binary: Path) -> bool:
    try:
        r = subprocess.run([str(binary), "sim", "--help"], capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def wait_for_heartbeat(channel: str, timeout: float) -> bool:
    """True once a node heartbeat is seen on the iceoryx2 bus `channel`."""
    import vlca
    from vlca.can_interface import VlcaBus

    with VlcaBus(channel) as bus:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = bus.recv(0.1)
            if m is None:
                continue
            try:
                if vlca.decode(m).kind == "Heartbeat":
                    return True
            except (vlca.DecodeError, vlca.FrameError):
                pass
    return False


@pytest.fixture
def vlca_sim_cmd(vlca_bin: Path) -> Path:
    """The `vlca` binary, checked to have the `sim` command."""
    if not _sim_help_ok(vlca_bin):
        msg = f"`{vlca_bin} sim --help` fails: the host CLI has no `sim` command yet"
        if os.environ.get("VLCA_REQUIRE_SIM") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return vlca_bin


@pytest.fixture
def vlca_sim(vlca_sim_cmd: Path, bus_name: str, spawn) -> Iterator[str]:
    """`vlca sim` serving one actuator on the iceoryx2 bus `bus_name`; yields the bus name."""
    proc = spawn([vlca_sim_cmd, "sim", "--bus", f"iceoryx2:{bus_name}", "--model", "actuator"])
    if not wait_for_heartbeat(bus_name, 30.0):
        out, err = proc.stop()
        pytest.fail(f"`vlca sim` sent no heartbeat on {bus_name}:\n{out}\n{err}")
    yield bus_name


@pytest.fixture
def inproc_sim(bus_name: str) -> Iterator[str]:
    """The same, served from this process by vlca.serve.SimServer."""
    import vlca
    import vlca.serve

    with vlca.serve.SimServer(vlca.Simulator(seed=1), bus_name) as server:
        assert wait_for_heartbeat(bus_name, 10.0)
        yield bus_name
        assert server.error is None, server.error
