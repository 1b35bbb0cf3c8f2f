"""Sweep bench: how fast a trial streams from Python, against the Rust loop and honest peers.

    python host/python/bench/sweep_bench.py            # after `pip install ./host/python`

Prints one table, measured in this one run (median of ``--repeat`` runs each, wall clock):

- (a) ``vlca.Simulator.stream``: a 500 N force setpoint streamed at 1 kHz for ``--duration-s``,
  one call from Python;
- (a') the same call streaming a 2-200 Hz chirp around 200 N (a new value every period);
- (b) the per-period Python loop of docs/python.md: ``encode`` + ``send`` + ``step(1e-3)``;
- (c) the Rust loop of ``cargo bench -p vlca-sim --bench throughput`` for the same simulator,
  timed in Rust (``vlca._vlca.rust_stream_rate``);
- (d) the paper's linear plant with PD_m (docs/paper.md §1: ``M ẍ + B ẋ + k_r x = N i``, blocked
  output, ``i = (K_p (F_r - F_k) + F_r - K_d,m ω_m) / N`` every 1 ms with the firmware's default
  gains ``K_p = 4``, ``K_d,m = 15``, the measurement one period old) integrated with scipy
  ``solve_ivp`` (RK45) period by period, the controller's output held;
- (e) the same plant discretised exactly (zero-order hold, ``scipy.linalg.expm`` once) and
  stepped in numpy, one matrix-vector product per period.

(d) and (e) are what a Python user writes without the simulator: they have no motor
electrics, no current loop, no firmware, no bus, no thermal model, no sensor noise. The ratio
(a)/(c) is the goal of docs/performance.md ("Python sweeps").

``--trials N`` then runs N Monte Carlo trials (``vlca.sweep``, a 2 s chirp each, ±20 % spread of
elastomer stiffness, motor constant and friction) on a process pool of 1 and of 2 workers and
prints trials per second and their ratio.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from typing import List, Tuple

import numpy as np

import vlca
from vlca import _vlca

# docs/paper.md §1.
K_R = 5.5e6
M = 3.8e-5 * 3316.0**2 + 1.3
B = 2.0e-4 * 3316.0**2 + 2.0e4
N = 0.9 * 0.0448 * 3316.0
N_M = 3316.0
KP, KD_M = 4.0, 15.0  # firmware defaults (vlca_firmware::Config::default)
FORCE_N = 500.0


class Clock:
    """Wall clock and this thread's CPU time, started together (the simulation runs on the
    calling thread with the GIL released, so its CPU time is the thread's)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.thread_time()

    def rates(self, sim_s: float) -> Tuple[float, float]:
        """(simulated s per wall s, per CPU s)."""
        return (sim_s / (time.perf_counter() - self.wall),
                sim_s / max(time.thread_time() - self.cpu, 1e-9))


def rate_stream(d: float) -> Tuple[float, float]:
    sim = vlca.Simulator(seed=0)
    t = Clock()
    sim.stream("ForceSetpoint", rate_hz=1000.0, duration_s=d, force_n=FORCE_N)
    return t.rates(d)


def rate_stream_chirp(d: float) -> Tuple[float, float]:
    import vlca.sweep as vs

    force = vs.Chirp().values(d, 1000.0)  # a new value every period
    sim = vlca.Simulator(seed=0)
    t = Clock()
    sim.stream("ForceSetpoint", rate_hz=1000.0, force_n=force)
    return t.rates(d)


def rate_loop(d: float) -> Tuple[float, float]:
    sim = vlca.Simulator(seed=0)
    t = Clock()
    sim.send(vlca.encode("ForceSetpoint", node=1, force_n=FORCE_N))
    sim.send(vlca.encode("Nmt", node=1, command="enable"))
    for _ in range(round(d * 1000)):
        sim.step(1e-3)
        sim.send(vlca.encode("ForceSetpoint", node=1, force_n=FORCE_N))
    sim.telemetry()
    return t.rates(d)


def rate_rust(d: float) -> Tuple[float, float]:
    # The helper times its loop in Rust (wall clock); the thread's CPU time is taken around it.
    t = Clock()
    wall_rate = _vlca.rust_stream_rate(d, FORCE_N, 0)
    return wall_rate, t.rates(d)[1]


def pd_m(f_meas: float, w_meas: float) -> float:
    return (KP * (FORCE_N - f_meas) + FORCE_N - KD_M * w_meas) / N


def rate_solve_ivp(d: float) -> Tuple[float, float]:
    from scipy.integrate import solve_ivp

    def rhs(_t, y, i):
        x, v = y
        return [v, (N * i - B * v - K_R * x) / M]

    t = Clock()
    y = np.zeros(2)
    meas = (0.0, 0.0)  # one period old
    for k in range(round(d * 1000)):
        i = pd_m(*meas)
        meas = (K_R * y[0], N_M * y[1])
        y = solve_ivp(rhs, (k * 1e-3, (k + 1) * 1e-3), y, args=(i,), rtol=1e-6, atol=1e-9).y[:, -1]
    rate = t.rates(d)
    assert abs(K_R * y[0] - FORCE_N) < 0.05 * FORCE_N, K_R * y[0]
    return rate


def discretised():
    from scipy.linalg import expm

    a = np.array([[0.0, 1.0], [-K_R / M, -B / M]])
    b = np.array([[0.0], [N / M]])
    big = np.zeros((3, 3))
    big[:2, :2], big[:2, 2:] = a, b
    e = expm(big * 1e-3)
    return e[:2, :2], e[:2, 2]


def rate_numpy(d: float) -> Tuple[float, float]:
    ad, bd = discretised()
    t = Clock()
    y = np.zeros(2)
    meas = (0.0, 0.0)
    for _ in range(round(d * 1000)):
        i = pd_m(*meas)
        meas = (K_R * y[0], N_M * y[1])
        y = ad @ y + bd * i
    rate = t.rates(d)
    assert abs(K_R * y[0] - FORCE_N) < 0.05 * FORCE_N, K_R * y[0]
    return rate


def _warm_worker(_: int) -> int:
    """Imports the package in a worker and holds it long enough for every worker to get one."""
    import vlca.sweep  # noqa: F401

    time.sleep(0.3)
    return os.getpid()


def sweep_rate(n: int, workers: int, duration_s: float) -> Tuple[float, float, float]:
    """(trials per wall second, mean CPU s per trial in the workers, parent CPU s per trial)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    import vlca.sweep as vs

    try:  # the result table's import (a quarter of a second) stays out of the clock
        import pandas  # noqa: F401
    except ImportError:
        pass
    defaults = {p["path"]: p["default"] for p in vlca.plant_parameters()}
    varied = ["elastomer.k0_n_per_m", "motor.k_tau_nm_per_a", "drivetrain.b_m_nms"]
    plants = vs.spread(n, {k: defaults[k] for k in varied}, 0.2, entropy=3)
    specs = vs.seeded([vs.TrialSpec(plant=p, duration_s=duration_s) for p in plants], entropy=3)
    with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        pids = set(pool.map(_warm_worker, range(workers)))  # started before the clock
        assert len(pids) == workers, pids
        t, parent = time.perf_counter(), time.process_time()
        df = vs.run_trials(specs, executor=pool)
        wall, parent = time.perf_counter() - t, time.process_time() - parent
    failed = int((df["error"] != "").sum())
    if failed:
        raise SystemExit(f"{failed} trials failed: {df['error'][df['error'] != ''].iloc[0]}")
    return n / wall, float(df["cpu_s"].mean()), parent / n


def report(runs, got, repeat: int, load0: float, load1: float) -> None:
    """Prints the table of the streaming runs and the ratios of deliverable (a)/(c)."""
    print(f"sweep bench: 1 actuator, force setpoints at 1 kHz; median of {repeat} rounds; "
          f"load average {load0:.1f} before, {load1:.1f} after, {os.cpu_count()} CPUs")
    print(f"{'run (x real time)':55} {'CPU':>8} {'min':>8} {'max':>8} {'wall':>8} {'sim s':>6}")
    for (label, _, dur), rates in zip(runs, got):
        cpu = [r[1] for r in rates]
        wall = [r[0] for r in rates]
        print(f"{label:55} {statistics.median(cpu):8.1f} {min(cpu):8.1f} {max(cpu):8.1f} "
              f"{statistics.median(wall):8.1f} {dur:6.1f}")
    for clock, j in (("CPU", 1), ("wall", 0)):
        ratios = [a[j] / c[j] for a, c in zip(got[0], got[3])]
        print(f"(a)/(c) Python stream over Rust, {clock} time, median of the rounds' ratios: "
              f"{statistics.median(ratios):.3f} (goal >= 0.80); per round: "
              f"{' '.join(f'{r:.3f}' for r in ratios)}")
    ab = statistics.median(a[1] / b[1] for a, b in zip(got[0], got[2]))
    print(f"(a)/(b) stream over the per-period loop, CPU time: {ab:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=5, help="rounds; 0: the sweep part only")
    ap.add_argument("--ivp-duration-s", type=float, default=1.0,
                    help="simulated time of (d), which runs far slower")
    ap.add_argument("--trials", type=int, default=0,
                    help="also time this many sweep trials on 1 and 2 workers")
    ap.add_argument("--trial-duration-s", type=float, default=2.0)
    ap.add_argument("--sweep-repeat", type=int, default=3)
    args = ap.parse_args()
    d = args.duration_s
    runs = [
        ("(a) sim.stream from Python", rate_stream, d),
        ("(a') sim.stream of a 2-200 Hz force chirp", rate_stream_chirp, d),
        ("(b) per-period Python loop (encode + send + step)", rate_loop, d),
        ("(c) Rust loop, timed in Rust", rate_rust, d),
        ("(d) linear plant + PD_m, scipy solve_ivp per period", rate_solve_ivp,
         args.ivp_duration_s),
        ("(e) linear plant + PD_m, ZOH-discretised, numpy", rate_numpy, d),
    ]
    if args.repeat == 0:  # the sweep part only
        runs = []
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    for _, f, dur in runs:
        f(min(dur, 0.5))  # warm-up
    # Rounds: every run once per round, so that a change of the machine's load between rounds
    # falls on every run alike and the ratios of one round compare like with like.
    got: List[List[Tuple[float, float]]] = [[] for _ in runs]
    for _ in range(args.repeat):
        for i, (_, f, dur) in enumerate(runs):
            got[i].append(f(dur))
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    if runs:
        report(runs, got, args.repeat, load0, load1)
    if args.trials:
        r1: List[Tuple[float, float, float]] = []
        r2: List[Tuple[float, float, float]] = []
        for _ in range(args.sweep_repeat):
            r1.append(sweep_rate(args.trials, 1, args.trial_duration_s))
            r2.append(sweep_rate(args.trials, 2, args.trial_duration_s))
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
        print(f"sweep: {args.trials} trials of {args.trial_duration_s:g} s (chirp, ±20 % spread), "
              f"{args.sweep_repeat} rounds of 1 then 2 workers; load average {load:.1f} after")
        for label, r in (("1 worker: ", r1), ("2 workers:", r2)):
            print(f"  {label} {statistics.median(x[0] for x in r):7.2f} trials/s (rounds: "
                  f"{' '.join(f'{x[0]:.1f}' for x in r)}); CPU per trial "
                  f"{1e3 * statistics.median(x[1] for x in r):.1f} ms in a worker, "
                  f"{1e3 * statistics.median(x[2] for x in r):.2f} ms in the parent")
        ratios = [b[0] / a[0] for a, b in zip(r1, r2)]
        print(f"  ratio 2/1: {statistics.median(ratios):.2f} median of the rounds' "
              f"({' '.join(f'{r:.2f}' for r in ratios)}; goal >= 1.7 on 2 cores)")


if __name__ == "__main__":
    main()
