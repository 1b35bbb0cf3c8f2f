"""The simulator bindings: the real firmware node in the loop, telemetry as numpy arrays."""

from __future__ import annotations

import numpy as np
import pytest

import vlca


def enabled_sim(**kw) -> vlca.Simulator:
    sim = vlca.Simulator(**kw)
    sim.send(vlca.encode("Nmt", node=sim.node_id, command="enable"))
    sim.step(0.01)
    return sim


def hold_force(sim: vlca.Simulator, force_n: float, seconds: float) -> None:
    for _ in range(int(round(seconds * 1000))):
        sim.send(vlca.encode("ForceSetpoint", node=sim.node_id, force_n=force_n))
        sim.step(1e-3)


def test_force_step_is_tracked_and_reported() -> None:
    sim = enabled_sim(seed=1)
    hold_force(sim, 400.0, 0.3)
    truth = sim.state()
    assert truth["elastomer_force_n"] == pytest.approx(400.0, rel=0.05)
    tm = sim.telemetry()
    assert isinstance(tm["force_n"], np.ndarray) and tm["force_n"].dtype == np.float64
    n = len(tm["time_s"])
    assert 250 <= n <= 320, n  # one classic telemetry frame per 1 ms force step
    assert all(len(v) == n for v in tm.values())
    assert np.all(np.diff(tm["time_s"]) > 0)
    assert tm["force_n"][-1] == pytest.approx(400.0, abs=20.0)
    assert tm["state"][-1] == vlca.NodeState.ENABLED
    assert tm["mode"][-1] == vlca.ControlMode.FORCE
    assert sim.telemetry()["force_n"].size == 0, "telemetry() returns what came since last call"


def test_run_samples_the_plant_state() -> None:
    sim = vlca.Simulator(seed=2)
    d = sim.run(0.1, sample_hz=500.0)
    assert len(d["time_s"]) == 50
    assert d["time_s"][-1] == pytest.approx(0.1)
    assert np.allclose(np.diff(d["time_s"]), 0.002)
    for key in ("motor_pos_rad", "elastomer_force_n", "winding_c", "bus_v"):
        assert d[key].shape == (50,)
    assert d["bus_v"][-1] == pytest.approx(48.0, rel=0.05)


def test_same_seed_same_run() -> None:
    def go():
        sim = enabled_sim(seed=9, material="pu90a")
        hold_force(sim, 250.0, 0.1)
        return sim.telemetry()["force_n"]

    a, b = go(), go()
    assert np.array_equal(a, b)


def test_the_default_plant_differs_from_the_ideal_one() -> None:
    """By default the plant draws its own thermal network (docs/sim.md, "Spread"); ``ideal``
    builds the nominal one the firmware assumes. Same seed, same force: different heating."""

    def winding(**kw) -> float:
        sim = enabled_sim(seed=3, **kw)
        hold_force(sim, 2000.0, 1.0)
        return sim.state()["winding_c"]

    spread, ideal = winding(), winding(ideal=True)
    assert spread != ideal
    assert winding(ideal=True) == ideal


def test_watchdog_fault_is_reported_as_a_typed_message() -> None:
    sim = enabled_sim(seed=5)
    sim.step(0.5)  # no setpoints: the command watchdog expires
    faults = [m for m in sim.messages() if m.kind == "Fault"]
    assert faults and faults[0].code == vlca.FaultCode.COMMAND_TIMEOUT
    assert isinstance(faults[0].code, vlca.FaultCode)


def test_bad_configuration_raises_sim_error() -> None:
    with pytest.raises(vlca.SimError):
        vlca.Simulator(output="floating")
    with pytest.raises(vlca.SimError):
        vlca.Simulator(output="free_mass", mass_kg=0.1)
    with pytest.raises(vlca.SimError):
        vlca.Simulator(material="unobtainium")
    with pytest.raises(vlca.SimError):
        vlca.Simulator(current_hz=5000)
    with pytest.raises(vlca.SimError):
        vlca.Simulator(node_id=0)
    sim = vlca.Simulator()
    with pytest.raises(vlca.SimError):
        sim.step(float("nan"))


def test_leg_holds_its_payload_and_reports_both_nodes() -> None:
    leg = vlca.LegSimulator(payload_kg=10.0, seed=3)
    assert leg.node_ids == [1, 2]
    leg.step(1e-4)  # two plant ticks: the elastomer forces are computed
    start = leg.state()
    for node in leg.node_ids:
        leg.send(vlca.encode("Nmt", node=node, command="enable"))
    # Hold the gravity forces the leg starts with (its elastomers are pre-deflected for it).
    hold = {1: start["ankle_elastomer_force_n"], 2: start["knee_elastomer_force_n"]}
    assert abs(hold[1]) > 10.0 or abs(hold[2]) > 10.0
    for _ in range(300):
        for node in (1, 2):
            leg.send(vlca.encode("ForceSetpoint", node=node, force_n=hold[node]))
        leg.step(1e-3)
    end = leg.state()
    assert abs(end["hip_y_m"] - start["hip_y_m"]) < 0.05, (start["hip_y_m"], end["hip_y_m"])
    tm = leg.telemetry()
    assert set(np.unique(tm["node"])) == {1.0, 2.0}
    for node in (1, 2):
        rows = tm["node"] == node
        assert tm["state"][rows][-1] == vlca.NodeState.ENABLED
    d = leg.run(0.01, sample_hz=1000.0)
    assert {"hip_x_m", "hip_y_m", "ankle_q_rad", "knee_winding_c"} <= set(d)
    assert len(d["hip_y_m"]) == 10


def test_calibrate_commissions_a_raw_board_which_then_enables():
    """A raw board (docs/sim.md "Bring-up") refuses to enable until it is commissioned."""
    sim = vlca.Simulator(output="free_mass", mass_kg=5.0, damping_ns_per_m=200.0, arm_m=0.0458,
                         bring_up="raw", seed=4)
    sim.step(0.02)
    sim.send(vlca.encode("Nmt", node=1, command="enable"))
    sim.step(0.02)
    faults = [m.code.name.lower() for m in sim.messages() if m.kind == "Fault"]
    assert faults == ["not_commissioned"]
    sim.send(vlca.encode("Nmt", node=1, command="clear_faults"))
    sim.step(0.02)
    r = sim.calibrate()
    # The plant's R and L are the data sheet's (1.03 ohm, 0.204 mH) within +-20 %.
    assert 0.8 * 1.03 * 0.97 <= r["motor_resistance_ohm"] <= 1.2 * 1.03 * 1.03
    assert 0.8 * 0.204e-3 * 0.95 <= r["motor_inductance_h"] <= 1.2 * 0.204e-3 * 1.05
    assert r["commissioned"] == 1.0
    steps = [s for s, _ in r["statuses"]]
    assert steps[-1] == "done" and "rotation" in steps and "resistance" in steps
    sim.send(vlca.encode("Nmt", node=1, command="enable"))
    sim.step(0.02)
    states = [m.state.name.lower() for m in sim.messages() if m.kind == "Heartbeat"]
    assert states[-1] == "enabled"


def test_calibrate_reports_a_blocked_output():
    sim = vlca.Simulator(bring_up="raw", seed=4)
    sim.step(0.02)
    with pytest.raises(vlca.SimError, match="commission_motion"):
        sim.calibrate()


def test_an_unknown_bring_up_is_refused():
    with pytest.raises(vlca.SimError, match="bring_up"):
        vlca.Simulator(bring_up="half")
