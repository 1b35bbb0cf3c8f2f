"""Hostile inputs to the Python package: each ends in a normal Python exception (ValueError,
TypeError, KeyboardInterrupt), never an aborted interpreter or a PanicException; names agree
with the `vlca` command line; nothing is dropped without being counted.

The checks whose failure mode is an abort or a hang run in a subprocess with a timeout, so that
they fail as tests instead of taking pytest down.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

import vlca

# The names of `vlca sim --material` (vlca_sim::Material::name), in the table's order.
CLI_MATERIALS = ["paper", "spring-steel", "pu90a", "silicone70a-reinforced", "buna-n90a",
                 "viton75a", "pu80a", "epdm80a", "silicone90a"]


def python(code: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Runs `code` in a fresh interpreter (inheriting VLCA_BUS_PREFIX)."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)


def test_run_refuses_more_samples_than_memory_holds() -> None:
    r = python("""
        import vlca
        sim = vlca.Simulator(seed=1)
        try:
            sim.run(1e4, sample_hz=1e6)
        except ValueError as e:
            print("ValueError:", e)
        sim.run(0.01, sample_hz=1e3)   # the simulator is still usable
        print("ok")
    """)
    assert r.returncode == 0, r.stderr
    assert "ValueError:" in r.stdout and "samples" in r.stdout, r.stdout
    assert r.stdout.strip().endswith("ok")


def test_recv_timeouts_are_checked(bus_name: str) -> None:
    rx = vlca.IceoryxBus(bus_name)
    tx = vlca.IceoryxBus(bus_name)
    try:
        for bad in (-1.0, float("nan"), float("-inf")):
            with pytest.raises(ValueError):
                rx.recv(bad)
        # A timeout beyond what the clock holds waits like None: the frame sent later arrives.
        threading.Timer(0.2, tx.send, (0x123, b"\x01\x02", False)).start()
        got = rx.recv(1e19)
        assert got is not None and got[0] == 0x123 and bytes(got[1]) == b"\x01\x02"
        assert rx.recv(0.0) is None
    finally:
        rx.close()
        tx.close()


@pytest.mark.parametrize("how", ["raise_signal", "interrupt_main"])
def test_a_long_step_is_interrupted_by_ctrl_c(how: str) -> None:
    r = python(f"""
        import _thread, signal, threading, time
        import vlca
        sim = vlca.Simulator(seed=1)
        fire = {{"raise_signal": lambda: signal.raise_signal(signal.SIGINT),
                 "interrupt_main": _thread.interrupt_main}}["{how}"]
        threading.Timer(0.5, fire).start()
        t0 = time.monotonic()
        try:
            sim.step(1e9)
            print("finished")
        except KeyboardInterrupt:
            print(f"KeyboardInterrupt after {{time.monotonic() - t0:.2f}} s at t={{sim.time_s:.3f}}")
        sim.step(0.01)                  # the simulator goes on from where it stopped
    """, timeout=60.0)
    assert r.returncode == 0, r.stderr
    m = re.search(r"KeyboardInterrupt after ([0-9.]+) s at t=([0-9.]+)", r.stdout)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) < 5.0, r.stdout
    assert 0.0 < float(m.group(2)) < 1e9


def test_a_typo_names_the_unknown_field() -> None:
    with pytest.raises(vlca.EncodeError) as e:
        vlca.encode("ForceSetpoint", node=1, forc_n=100.0)
    text = str(e.value)
    assert "forc_n" in text and "force_n" in text, text
    assert "missing" not in text, text
    assert isinstance(e.value, ValueError)


def frames_sent_to_host(sim: vlca.Simulator) -> int:
    return sim.bus_stats()["frames"]


def test_dropped_frames_are_counted_and_the_depth_is_configurable() -> None:
    sim = vlca.Simulator(seed=1, rx_queue_depth=100)
    assert sim.rx_queue_depth == 100
    sim.step(0.5)
    sent = frames_sent_to_host(sim)
    got = len(sim.recv_all())
    assert got == 100
    assert sim.dropped_frames == sent - got > 300
    with pytest.raises(ValueError):
        vlca.Simulator(rx_queue_depth=0)


def test_a_long_step_loses_no_frame_silently() -> None:
    """More frames than the simulated host port holds (65 536) in one step: every frame is
    either received or counted in dropped_frames."""
    sim = vlca.Simulator(seed=1)
    sim.step(70.0)
    sent = frames_sent_to_host(sim)
    assert sent > 65_536
    got = len(sim.recv_all())
    assert got + sim.dropped_frames == sent, (got, sim.dropped_frames, sent)
    assert sim.dropped_frames == 0


def test_material_names_are_the_command_lines(vlca_sim_cmd: Path) -> None:
    for name in CLI_MATERIALS:
        vlca.Simulator(material=name)
    for alias in ("paper_linear", "steel", "bunan90a", "silicone70a"):
        vlca.Simulator(material=alias)
    with pytest.raises(vlca.SimError) as e:
        vlca.Simulator(material="unobtainium")
    listed = re.search(r"\(([^)]*)\)", str(e.value)).group(1).split(", ")
    assert listed == CLI_MATERIALS
    cli = subprocess.run([str(vlca_sim_cmd), "sim", "--material", "unobtainium"],
                         capture_output=True, text=True, timeout=30)
    assert cli.returncode == 2
    cli_listed = re.search(r"\(([^)]*)\)", cli.stderr).group(1).split(", ")
    assert cli_listed == listed


def heartbeat_instance(sim: vlca.Simulator) -> int:
    sim.step(0.3)
    for m in sim.messages():
        if m.kind == "Heartbeat":
            return m.fields["instance"]
    raise AssertionError("no heartbeat")


def test_each_process_draws_its_own_instance_nonce() -> None:
    code = """
        import vlca
        def inst(**kw):
            sim = vlca.Simulator(seed=1, **kw)
            sim.step(0.3)
            return next(m.fields["instance"] for m in sim.messages() if m.kind == "Heartbeat")
        print(inst(), inst(), inst(instance_seed=7))
    """
    a = python(code).stdout.split()
    b = python(code).stdout.split()
    assert len(a) == len(b) == 3
    assert a[0] == a[1] and b[0] == b[1], "one process: one identity for one seed"
    assert a[0] != b[0], "two processes, one seed: two identities"
    assert a[2] == b[2], "an explicit instance_seed is reproducible"
    # And in this process, the same seed gives the same run and identity.
    assert heartbeat_instance(vlca.Simulator(seed=2)) == heartbeat_instance(vlca.Simulator(seed=2))
