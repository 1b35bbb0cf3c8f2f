"""Sweeps at scale (docs/sweeps.md): `Simulator.stream`, picklable simulators, the plant
parameter registry, `vlca.sweep` on process pools and on a Dask cluster.

The trials are short (0.3 to 1 s of simulated time, a few milliseconds of CPU each), so the
whole file stays within seconds on two cores; the Dask test starts a two-worker cluster.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import pickle
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import vlca
import vlca.sweep as vs


def python(code: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Runs `code` in a fresh interpreter (inheriting VLCA_BUS_PREFIX)."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)


def frames_of(sim: vlca.Simulator):
    """Every received frame as (id, bytes, time)."""
    return [(m.arbitration_id, bytes(m.data), m.timestamp) for m in sim.recv_all()]


def same_columns(a, b) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# -- deliverable 1: streaming in Rust ---------------------------------------------------------


def test_stream_sends_what_the_per_period_loop_sends() -> None:
    force = 300.0 + 100.0 * np.sin(np.arange(300) * 0.05)
    a = vlca.Simulator(seed=5, instance_seed=1)
    tm_a = a.stream("ForceSetpoint", rate_hz=1000.0, force_n=force)
    b = vlca.Simulator(seed=5, instance_seed=1)
    for k, f in enumerate(force):  # as `vlca stream` does: first setpoint, then Enable
        b.send(vlca.encode("ForceSetpoint", node=1, force_n=float(f)))
        if k == 0:
            b.send(vlca.encode("Nmt", node=1, command="enable"))
        b.step(1e-3)
    assert a.time_s == pytest.approx(0.3) and b.time_s == pytest.approx(0.3)
    same_columns(tm_a, b.telemetry())
    assert frames_of(a) == frames_of(b)
    # And it followed: enabled, tracking within 30 N at the end.
    assert tm_a["state"][-1] == vlca.NodeState.ENABLED
    assert abs(tm_a["force_n"][-1] - force[-1]) < 30.0


def test_stream_broadcasts_scalars_and_refuses_bad_arguments() -> None:
    sim = vlca.Simulator(seed=1)
    with pytest.raises(ValueError, match="duration_s"):
        sim.stream("ForceSetpoint", force_n=100.0)
    with pytest.raises(ValueError, match="10{6}|1000000"):
        sim.stream("ForceSetpoint", duration_s=1e4, force_n=100.0)  # 10^7 periods
    with pytest.raises(ValueError, match="rate_hz"):
        sim.stream("ForceSetpoint", rate_hz=-1.0, duration_s=1.0, force_n=100.0)
    with pytest.raises(ValueError, match="lengths"):
        sim.stream("ForceSetpoint", force_n=np.zeros(10), ff_n=np.zeros(11))
    with pytest.raises(vlca.EncodeError, match="forc_n"):
        sim.stream("ForceSetpoint", duration_s=0.1, forc_n=100.0)
    with pytest.raises(vlca.EncodeError, match="period 3"):
        sim.stream("ForceSetpoint", force_n=np.array([1.0, 2.0, 3.0, np.nan]))
    with pytest.raises(ValueError, match="parameter write"):
        sim.stream("ForceSetpoint", duration_s=0.1, force_n=1.0, params=[(0.2, "FORCE_KP", 4.0)])
    assert sim.time_s == 0.0, "a refused stream changes nothing"
    tm = sim.stream("CurrentSetpoint", duration_s=0.2, i_q_a=1.0)
    assert sim.time_s == pytest.approx(0.2)
    assert len(tm["time_s"]) >= 150
    assert tm["mode"][-1] == vlca.ControlMode.CURRENT


@pytest.mark.parametrize("kind, mode", [
    ("CurrentSetpoint", "CURRENT"), ("ForceSetpoint", "FORCE"),
    ("JointPositionSetpoint", "JOINT_POSITION"), ("MotorPositionSetpoint", "MOTOR_POSITION"),
    ("JointImpedanceSetpoint", "JOINT_IMPEDANCE"),
])
def test_every_per_node_setpoint_kind_streams(kind: str, mode: str) -> None:
    names = [f["name"] for f in vlca.MESSAGES[kind]["fields"] if f["name"] != "e2e_crc"]
    sim = vlca.Simulator(seed=1)
    tm = sim.stream(kind, duration_s=0.05, **{n: np.linspace(0.0, 0.1, 50) for n in names})
    assert tm["mode"][-1] == vlca.ControlMode[mode]
    assert tm["state"][-1] == vlca.NodeState.ENABLED


def test_a_group_setpoint_streams_after_a_per_node_setpoint_chose_the_mode() -> None:
    sim = vlca.Simulator(seed=1)
    sim.stream("ForceSetpoint", duration_s=0.05, force_n=100.0, params=[(0.0, "GROUP_SLOT", 0)])
    empty = -32768  # "no setpoint in this slot"
    tm = sim.stream("GroupSetpoint", node=0, group=0, slot0=np.full(300, 1200.0), slot1=empty,
                    slot2=empty, slot3=empty, enable=False)
    assert abs(tm["force_n"][-1] - 1200 * 0.25) < 5.0  # force mode: 0.25 N per count


def test_stream_sends_parameter_writes_at_their_time() -> None:
    sim = vlca.Simulator(seed=2)
    sim.stream("ForceSetpoint", duration_s=0.3, force_n=200.0,
               params=[(0.1, vlca.ParamId.FORCE_KP, 3.0), (0.2, "FORCE_KP", 5.0)])
    acks = [m for m in sim.messages() if m.kind == "ParamAck"]
    assert [a.fields["value"] for a in acks] == [3.0, 5.0]
    assert 0.1 <= acks[0].timestamp < 0.105 and 0.2 <= acks[1].timestamp < 0.205
    assert all(a.fields["status"] == vlca.ParamStatus.ACCEPTED for a in acks)


def test_the_leg_streams_to_both_nodes() -> None:
    leg = vlca.LegSimulator(seed=3)
    n = 200
    force = np.column_stack([np.full(n, 300.0), np.full(n, 200.0)])
    tm = leg.stream("ForceSetpoint", force_n=force)
    for node, f in [(1, 300.0), (2, 200.0)]:
        rows = tm["node"] == node
        assert rows.sum() >= 150
        assert tm["state"][rows][-1] == vlca.NodeState.ENABLED
        assert abs(np.median(tm["force_n"][rows][-50:]) - f) < 60.0


def test_a_long_stream_is_interrupted_by_ctrl_c() -> None:
    r = python("""
        import signal, threading, time
        import vlca
        sim = vlca.Simulator(seed=1)
        threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT)).start()
        t0 = time.monotonic()
        try:
            sim.stream("ForceSetpoint", duration_s=1000.0, force_n=100.0)
            print("finished")
        except KeyboardInterrupt:
            print(f"KeyboardInterrupt after {time.monotonic() - t0:.2f} s at t={sim.time_s:.3f}")
    """, timeout=60.0)
    m = re.search(r"KeyboardInterrupt after ([0-9.]+) s at t=([0-9.]+)", r.stdout)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) < 3.0 and 0.0 < float(m.group(2)) < 1000.0


# -- deliverable 2: picklable simulators ------------------------------------------------------


def _stream_in_worker(blob: bytes):
    sim = pickle.loads(blob)
    tm = sim.stream("ForceSetpoint", duration_s=0.3, force_n=250.0)
    msgs = sim.recv_all()
    frames = [(m.arbitration_id, bytes(m.data), m.timestamp, vlca.decode(m).kind) for m in msgs]
    return tm, frames


def test_a_pickled_simulator_is_bit_identical_in_another_process() -> None:
    sim = vlca.Simulator(seed=9, material="pu90a", plant={"drivetrain.coulomb_n": 5.0})
    sim.send(vlca.encode("ParamWrite", node=1, id=vlca.ParamId.FORCE_KP, value=3.0))
    blob = pickle.dumps(sim)
    # A fresh interpreter (spawn) draws its own instance nonce: the pickle must carry it.
    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        tm_other, frames_other = pool.submit(_stream_in_worker, blob).result(timeout=120)
    tm_here, frames_here = _stream_in_worker(pickle.dumps(sim))
    same_columns(tm_here, tm_other)
    assert frames_here == frames_other, "heartbeats (nonce) and every other frame"
    assert any(f[3] == "ParamAck" for f in frames_here), "the write before the first step arrived"
    # The original was never stepped, and pickling it did not step it.
    assert sim.time_s == 0.0
    tm_orig = sim.stream("ForceSetpoint", duration_s=0.3, force_n=250.0)
    same_columns(tm_orig, tm_here)


def test_a_stepped_simulator_refuses_to_pickle() -> None:
    sim = vlca.Simulator(seed=1)
    sim.step(0.01)
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(sim)
    leg = pickle.loads(pickle.dumps(vlca.LegSimulator(seed=1, payload_kg=12.0)))
    assert isinstance(leg, vlca.LegSimulator) and leg.node_ids == [1, 2]


# -- deliverable 3: the plant parameter registry ----------------------------------------------


REQUIRED = ["elastomer.k0_n_per_m", "elastomer.damping_ns_per_m", "drivetrain.b_m_nms",
            "drivetrain.coulomb_n", "motor.k_tau_nm_per_a", "motor.r_phase_ohm",
            "thermal.r_wh_k_per_w", "thermal.r_hc_k_per_w", "sensors.load_cell.noise_std",
            "sensors.phase_current.noise_std", "bus.drop_prob", "bus.corrupt_prob"]


def test_plant_parameters_have_defaults_and_sources() -> None:
    table = {p["path"]: p for p in vlca.plant_parameters()}
    for path in REQUIRED:
        p = table[path]
        assert p["min"] <= p["default"] <= p["max"], path
        assert "docs/" in p["source"], path
    assert table["elastomer.k0_n_per_m"]["default"] == 5.5e6
    assert table["motor.k_tau_nm_per_a"]["default"] == pytest.approx(0.0448)
    assert table["motor.r_phase_ohm"]["default"] == pytest.approx(0.515)


def test_plant_argument_reaches_the_plant() -> None:
    def iq(**plant):
        sim = vlca.Simulator(seed=4, ideal=True, plant=plant)
        sim.stream("ForceSetpoint", duration_s=0.4, force_n=400.0)
        return sim.run(0.05)["i_q_a"].mean()

    # Same force, a weaker motor: the current loop pushes 1/0.8 times the current.
    assert iq(**{"motor.k_tau_nm_per_a": 0.0448 * 0.8}) / iq() == pytest.approx(1.25, rel=0.03)


def test_plant_argument_refuses_unknown_paths_and_ranges_by_name() -> None:
    with pytest.raises(ValueError, match="motor.k_tau_typo"):
        vlca.Simulator(plant={"motor.k_tau_typo": 0.04})
    with pytest.raises(ValueError, match="bus.drop_prob"):
        vlca.Simulator(plant={"bus.drop_prob": 1.5})
    with pytest.raises(ValueError, match="thermal.r_wh_k_per_w"):
        vlca.LegSimulator(plant={"thermal.r_wh_k_per_w": float("nan")})


# -- deliverable 4 and 5: vlca.sweep on executors ----------------------------------------------


def small_specs(n: int = 4):
    plants = vs.spread(n, {"elastomer.k0_n_per_m": 5.5e6, "drivetrain.coulomb_n": 10.0}, 0.2,
                       entropy=11)
    specs = [vs.TrialSpec(plant=p, duration_s=1.0, tag={"i": i}) for i, p in enumerate(plants)]
    return vs.seeded(specs, entropy=7)


def comparable(df):
    return df.drop(columns=["wall_s", "cpu_s"]).reset_index(drop=True)


def test_metrics_recover_a_known_response() -> None:
    # A second-order closed loop, ω_n = 2π·40 Hz, ζ = 0.5: bandwidth 50.8 Hz; its unity
    # feedback loop L = ω_n² / (s (s + 2ζω_n)) has a 51.8° phase margin.
    wn, z = 2 * np.pi * 40.0, 0.5
    f = np.geomspace(2.0, 200.0, 60)
    s = 2j * np.pi * f
    m = vs.chirp_metrics(f, wn**2 / (s**2 + 2 * z * wn * s + wn**2))
    assert m["bandwidth_hz"] == pytest.approx(50.8, rel=0.02)
    assert m["phase_margin_deg"] == pytest.approx(51.8, abs=1.0)
    # And the estimator finds such a response in chirp data (a first-order lag at 20 Hz).
    t = np.arange(4000) / 1000.0
    u = vs.Chirp(f0_hz=1.0, f1_hz=200.0).values(4.0, 1000.0)
    y = np.zeros_like(u)
    a = np.exp(-2 * np.pi * 20.0 / 1000.0)
    for k in range(1, len(u)):
        y[k] = a * y[k - 1] + (1 - a) * u[k - 1]
    fc, H = vs.frequency_response(t, u, y, 2.0, 100.0)
    assert vs.chirp_metrics(fc, H)["bandwidth_hz"] == pytest.approx(20.0, rel=0.1)


def test_run_trials_gives_one_row_per_trial_and_keeps_failed_ones() -> None:
    specs = small_specs(2) + [vs.TrialSpec(plant={"motor.nope": 1.0}, duration_s=0.5)]
    seen = []
    df = vs.run_trials(specs, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (3, 3)
    assert list(df["trial"]) == [0, 1, 2]
    assert list(df["error"][:2]) == ["", ""]
    assert "motor.nope" in df["error"][2]
    ok = df[df["error"] == ""]
    # The PD_m + DOB loop of the paper's actuator: tens of hertz, a positive margin, no fault.
    assert (ok["bandwidth_hz"] > 10).all() and (ok["bandwidth_hz"] < 200).all()
    assert (ok["phase_margin_deg"] > 10).all()
    assert (ok["faults"] == 0).all() and (ok["tracking_rms_n"] < 100).all()
    assert (ok["peak_winding_c"] > 25).all()
    # Same seeds, same rows.
    again = vs.run_trials(specs[:2])
    pd.testing.assert_frame_equal(comparable(again), comparable(df.iloc[:2][again.columns]),
                                  check_dtype=False)


def test_run_trials_without_pandas_returns_numpy_arrays(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)
    out = vs.run_trials(small_specs(1))
    assert isinstance(out, dict) and isinstance(out["bandwidth_hz"], np.ndarray)
    assert out["error"][0] == ""


def test_a_process_pool_gives_the_in_process_rows() -> None:
    specs = small_specs(4)
    here = vs.run_trials(specs)
    with cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        there = vs.run_trials(specs, executor=pool)
    assert (there["error"] == "").all()
    assert comparable(there).equals(comparable(here))


def test_a_dask_cluster_gives_the_in_process_rows() -> None:
    distributed = pytest.importorskip("distributed")
    specs = small_specs(4)
    here = vs.run_trials(specs)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        there = vs.run_trials(specs, executor=client.get_executor())
    assert (there["error"] == "").all()
    assert comparable(there).equals(comparable(here))


# -- deliverable 6: the examples, each in its short form ---------------------------------------

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script, args, expect", [
    ("montecarlo_bandwidth.py", ["--trials", "4", "--duration-s", "1.0"], r"bandwidth_hz\s+\d"),
    ("elastomer_sweep.py", ["--materials", "paper", "spring-steel", "--seeds", "1",
                            "--duration-s", "1.0"], r"spring-steel\s+\d"),
    ("optuna_gains.py", ["--trials", "4", "--jobs", "2", "--duration-s", "0.8"],
     r"4 trials in .*best 5"),
])
def test_examples_print_a_table_and_draw_a_plot(tmp_path, script, args, expect) -> None:
    out = tmp_path / "plot.png"
    extra = ["--journal", str(tmp_path / "j.log")] if script == "optuna_gains.py" else []
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args, *extra, "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(expect, r.stdout, re.S), r.stdout
    assert out.stat().st_size > 5000


def test_a_step_profile_gives_tracking_metrics_and_a_tqdm_bar(capsys) -> None:
    step = np.where(np.arange(600) < 100, 0.0, 400.0)
    spec = vs.TrialSpec(profile=vs.Profile(fields={"force_n": step}), duration_s=0.6,
                        settle_s=0.3, sim={"seed": 2})
    df = vs.run_trials([spec], progress=True)
    row = df.iloc[0]
    assert row["error"] == "" and "bandwidth_hz" not in df
    # Settled on 400 N after 0.3 s: within the noise of the load cell and the loop.
    assert row["tracking_rms_n"] < 15.0 and row["faults"] == 0
    assert "1/1" in capsys.readouterr().err
