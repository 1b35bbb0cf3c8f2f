#!/usr/bin/env python3
"""The elastomer choice as a sweep: every material of the library (and the paper's linear
model) in the same actuator, the force loop chirped, the metrics side by side.

    python host/python/examples/elastomer_sweep.py --out elastomers.png

One :class:`vlca.sweep.TrialSpec` per material (``sim={"material": name}``, the names of
``vlca sim --material``) and seed; prints the table (median over ``--seeds``) and draws
bandwidth and phase margin per material.
"""

from __future__ import annotations

import argparse

import numpy as np

import vlca.sweep as vs

MATERIALS = ["paper", "pu90a", "pu80a", "buna-n90a", "viton75a", "epdm80a", "silicone90a",
             "silicone70a-reinforced", "spring-steel"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--materials", nargs="*", default=MATERIALS)
    ap.add_argument("--seeds", type=int, default=3, help="trials per material")
    ap.add_argument("--duration-s", type=float, default=2.0)
    ap.add_argument("--out", default="elastomers.png")
    args = ap.parse_args()
    specs = [vs.TrialSpec(sim={"material": m}, duration_s=args.duration_s, tag={"material": m})
             for m in args.materials for _ in range(args.seeds)]
    df = vs.run_trials(vs.seeded(specs, entropy=5))
    cols = ["bandwidth_hz", "phase_margin_deg", "peak_db", "tracking_rms_n", "faults"]
    table = df.groupby("tag.material", sort=False)[cols].median()
    # The first fault a material's trials reported ("" for none).
    table["fault"] = df.groupby("tag.material", sort=False)["fault"].agg(
        lambda f: next((x for x in f if isinstance(x, str) and x), ""))
    errors = df[df["error"] != ""]
    print(table.to_string(float_format=lambda v: f"{v:.2f}"))
    if len(errors):
        print(f"{len(errors)} failed trials:")
        print(errors[["tag.material", "error"]].to_string())

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(table))
    for ax, col in zip(axes, ["bandwidth_hz", "phase_margin_deg"]):
        ax.bar(x, table[col])
        ax.set_xticks(x, table.index, rotation=45, ha="right")
        ax.set_ylabel(col)
    fig.suptitle("Force loop (PD_m + DOB) per elastomer")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
