"""Sweep bench: how fast a trial streams from Python, against the Rust loop and honest peers.

    python host/python/bench/sweep_bench.py            # after `pip install ./host/python`

Prints one table, measured in this one run (median of ``--repeat`` runs each, wall clock):

- (a) ``vlca.Simulator.stream``: a 500 N force setpoint streamed at 1 kHz for ``--duration-s``,
  one call from Python;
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


def rate_stream(d: float) -> float:
    sim = vlca.Simulator(seed=0)
    t = time.perf_counter()
    sim.stream("ForceSetpoint", rate_hz=1000.0, duration_s=d, force_n=FORCE_N)
    return d / (time.perf_counter() - t)


def rate_loop(d: float) -> float:
    sim = vlca.Simulator(seed=0)
    t = time.perf_counter()
    sim.send(vlca.encode("ForceSetpoint", node=1, force_n=FORCE_N))
    sim.send(vlca.encode("Nmt", node=1, command="enable"))
    for _ in range(round(d * 1000)):
        sim.step(1e-3)
        sim.send(vlca.encode("ForceSetpoint", node=1, force_n=FORCE_N))
    sim.telemetry()
    return d / (time.perf_counter() - t)


def rate_rust(d: float) -> float:
    return _vlca.rust_stream_rate(d, FORCE_N, 0)


def pd_m(f_meas: float, w_meas: float) -> float:
    return (KP * (FORCE_N - f_meas) + FORCE_N - KD_M * w_meas) / N


def rate_solve_ivp(d: float) -> float:
    from scipy.integrate import solve_ivp

    def rhs(_t, y, i):
        x, v = y
        return [v, (N * i - B * v - K_R * x) / M]

    t = time.perf_counter()
    y = np.zeros(2)
    meas = (0.0, 0.0)  # one period old
    for k in range(round(d * 1000)):
        i = pd_m(*meas)
        meas = (K_R * y[0], N_M * y[1])
        y = solve_ivp(rhs, (k * 1e-3, (k + 1) * 1e-3), y, args=(i,), rtol=1e-6, atol=1e-9).y[:, -1]
    rate = d / (time.perf_counter() - t)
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


def rate_numpy(d: float) -> float:
    ad, bd = discretised()
    t = time.perf_counter()
    y = np.zeros(2)
    meas = (0.0, 0.0)
    for _ in range(round(d * 1000)):
        i = pd_m(*meas)
        meas = (K_R * y[0], N_M * y[1])
        y = ad @ y + bd * i
    rate = d / (time.perf_counter() - t)
    assert abs(K_R * y[0] - FORCE_N) < 0.05 * FORCE_N, K_R * y[0]
    return rate


def sweep_rate(n: int, workers: int, duration_s: float) -> float:
    import concurrent.futures as cf
    import multiprocessing as mp

    import vlca.sweep as vs

    defaults = {p["path"]: p["default"] for p in vlca.plant_parameters()}
    varied = ["elastomer.k0_n_per_m", "motor.k_tau_nm_per_a", "drivetrain.b_m_nms"]
    plants = vs.spread(n, {k: defaults[k] for k in varied}, 0.2, entropy=3)
    specs = vs.seeded([vs.TrialSpec(plant=p, duration_s=duration_s) for p in plants], entropy=3)
    with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(int, range(workers)))  # workers started before the clock
        t = time.perf_counter()
        df = vs.run_trials(specs, executor=pool)
        wall = time.perf_counter() - t
    failed = int((df["error"] != "").sum())
    if failed:
        raise SystemExit(f"{failed} trials failed: {df['error'][df['error'] != ''].iloc[0]}")
    return n / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ivp-duration-s", type=float, default=1.0,
                    help="simulated time of (d), which runs far slower")
    ap.add_argument("--trials", type=int, default=0,
                    help="also time this many sweep trials on 1 and 2 workers")
    ap.add_argument("--trial-duration-s", type=float, default=2.0)
    args = ap.parse_args()
    d = args.duration_s
    rows = []
    for label, f, dur in [
        ("(a) sim.stream from Python", rate_stream, d),
        ("(b) per-period Python loop (encode + send + step)", rate_loop, d),
        ("(c) Rust loop, timed in Rust", rate_rust, d),
        ("(d) linear plant + PD_m, scipy solve_ivp per period", rate_solve_ivp,
         args.ivp_duration_s),
        ("(e) linear plant + PD_m, ZOH-discretised, numpy", rate_numpy, d),
    ]:
        f(min(dur, 0.5))  # warm-up
        rates = sorted(f(dur) for _ in range(args.repeat))
        rows.append((label, statistics.median(rates), rates[0], rates[-1], dur))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    print(f"sweep bench: 1 actuator, 500 N force setpoints at 1 kHz; median of {args.repeat} "
          f"runs; load average {load:.1f} on {os.cpu_count()} CPUs")
    print(f"{'run':55} {'x real time':>12} {'min':>9} {'max':>9} {'sim s':>6}")
    for label, med, lo, hi, dur in rows:
        print(f"{label:55} {med:12.1f} {lo:9.1f} {hi:9.1f} {dur:6.1f}")
    a, b, c = rows[0][1], rows[1][1], rows[2][1]
    print(f"(a)/(c) Python stream over Rust: {a / c:.3f} (goal >= 0.80)")
    print(f"(a)/(b) stream over the per-period loop: {a / b:.1f}")
    if args.trials:
        r1 = sweep_rate(args.trials, 1, args.trial_duration_s)
        r2 = sweep_rate(args.trials, 2, args.trial_duration_s)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
        print(f"sweep: {args.trials} trials of {args.trial_duration_s:g} s (chirp, ±20 % spread); "
              f"load average {load:.1f} after")
        print(f"  1 worker:  {r1:7.2f} trials/s")
        print(f"  2 workers: {r2:7.2f} trials/s")
        print(f"  ratio 2/1: {r2 / r1:.2f} (goal >= 1.7 on 2 cores)")


if __name__ == "__main__":
    main()
