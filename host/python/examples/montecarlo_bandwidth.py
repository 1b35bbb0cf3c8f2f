#!/usr/bin/env python3
"""Monte Carlo of the force loop (PD_m + DOB, the firmware's default controller): bandwidth
and phase margin over a ±20 % spread of elastomer stiffness, motor constant and friction.

    python host/python/examples/montecarlo_bandwidth.py --trials 200 --workers 2 --out mc.png

Each trial is a :class:`vlca.sweep.TrialSpec`: the simulated actuator (the real firmware node
on the simulated bus) with its plant drawn uniformly in ``nominal × (1 ± 0.2)`` for
``elastomer.k0_n_per_m``, ``motor.k_tau_nm_per_a`` and ``drivetrain.b_m_nms``, streamed a
logarithmic force chirp; the metrics come from the reported force (``vlca.sweep``). Prints a
table of the distribution and draws each metric against each parameter.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import time

import numpy as np

import vlca
import vlca.sweep as vs

VARIED = ["elastomer.k0_n_per_m", "motor.k_tau_nm_per_a", "drivetrain.b_m_nms"]
METRICS = ["bandwidth_hz", "phase_margin_deg", "tracking_rms_n", "peak_winding_c"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--spread", type=float, default=0.2, help="relative half-width")
    ap.add_argument("--duration-s", type=float, default=2.0, help="chirp length per trial")
    ap.add_argument("--workers", type=int, default=1, help="processes (1: this one)")
    ap.add_argument("--seed", type=int, default=2024, help="entropy of the SeedSequence")
    ap.add_argument("--out", default="montecarlo.png")
    args = ap.parse_args()

    defaults = {p["path"]: p["default"] for p in vlca.plant_parameters()}
    plants = vs.spread(args.trials, {k: defaults[k] for k in VARIED}, args.spread,
                       entropy=args.seed)
    specs = vs.seeded([vs.TrialSpec(plant=p, duration_s=args.duration_s) for p in plants],
                      entropy=args.seed)
    t0 = time.perf_counter()
    if args.workers > 1:
        with cf.ProcessPoolExecutor(args.workers) as pool:
            df = vs.run_trials(specs, executor=pool, progress=True)
    else:
        df = vs.run_trials(specs, progress=True)
    wall = time.perf_counter() - t0
    ok = df[df["error"] == ""]
    print(f"{len(df)} trials, {len(df) - len(ok)} failed, {wall:.1f} s wall "
          f"({len(df) / wall:.1f} trials/s, {args.workers} worker(s))")
    print(f"{'metric':20} {'mean':>9} {'std':>8} {'p5':>9} {'p95':>9}")
    for m in METRICS:
        v = ok[m].to_numpy(dtype=float)
        print(f"{m:20} {np.nanmean(v):9.2f} {np.nanstd(v):8.2f} {np.nanpercentile(v, 5):9.2f} "
              f"{np.nanpercentile(v, 95):9.2f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(VARIED), figsize=(4 * len(VARIED), 6), squeeze=False)
    for j, path in enumerate(VARIED):
        x = ok[f"plant.{path}"] / defaults[path]
        for i, m in enumerate(METRICS[:2]):
            axes[i][j].scatter(x, ok[m], s=6)
            axes[i][j].set_xlabel(f"{path} / nominal")
            axes[i][j].set_ylabel(m)
    fig.suptitle(f"PD_m + DOB over ±{100 * args.spread:.0f} % plant spread, {len(ok)} trials")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
