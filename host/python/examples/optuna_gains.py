#!/usr/bin/env python3
"""Optuna search of the force loop's PD_m gains (K_p = ``FORCE_KP``, K_d,m = ``FORCE_KD_M``,
with the firmware's DOB on), several processes sharing one journal file.

    python host/python/examples/optuna_gains.py --trials 40 --jobs 2 --journal gains.log

Each Optuna trial writes the two gains at the start of a stream (``ParamWrite`` before the
enable takes effect) and chirps the loop; the objective is the force bandwidth, maximised
(minimised negated) with a penalty of 2 Hz per degree below a 45° phase margin. ``--jobs`` processes run ``study.optimize`` on the
same study through ``JournalStorage`` on a file (``JournalFileBackend``; safe across processes
and machines that share the file system). Prints the best trials and plots the search.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import math

import vlca.sweep as vs

MIN_PHASE_MARGIN_DEG = 45.0


def storage(path: str):
    import optuna
    from optuna.storages import JournalStorage

    try:
        from optuna.storages.journal import JournalFileBackend
    except ImportError:  # optuna < 4
        from optuna.storages import JournalFileStorage as JournalFileBackend
    return JournalStorage(JournalFileBackend(path)), optuna


def objective(trial, duration_s: float) -> float:
    kp = trial.suggest_float("force_kp", 0.5, 12.0)
    kd = trial.suggest_float("force_kd_m", 2.0, 40.0)
    spec = vs.TrialSpec(sim={"seed": 1}, duration_s=duration_s,
                        params=((0.0, "FORCE_KP", kp), (0.0, "FORCE_KD_M", kd)))
    row = vs.run_trial(spec)
    if row["error"] or row["faults"]:
        return math.inf
    for k in ("bandwidth_hz", "phase_margin_deg", "tracking_rms_n"):
        trial.set_user_attr(k, row[k])
    bw, pm = row["bandwidth_hz"], row["phase_margin_deg"]
    if not (math.isfinite(bw) and math.isfinite(pm)):
        return math.inf
    return -bw + 2.0 * max(0.0, MIN_PHASE_MARGIN_DEG - pm)


def worker(journal: str, study: str, n: int, duration_s: float, seed: int) -> int:
    st, optuna = storage(journal)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = optuna.load_study(study_name=study, storage=st,
                          sampler=optuna.samplers.TPESampler(seed=seed))
    s.optimize(lambda t: objective(t, duration_s), n_trials=n)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=40, help="in total, over every job")
    ap.add_argument("--jobs", type=int, default=2, help="processes")
    ap.add_argument("--journal", default="optuna_gains.log")
    ap.add_argument("--study", default="pd_m_gains")
    ap.add_argument("--duration-s", type=float, default=1.5)
    ap.add_argument("--out", default="optuna_gains.png")
    args = ap.parse_args()
    st, optuna = storage(args.journal)
    study = optuna.create_study(study_name=args.study, storage=st, direction="minimize",
                                load_if_exists=True)
    per_job = [args.trials // args.jobs + (i < args.trials % args.jobs) for i in range(args.jobs)]
    with cf.ProcessPoolExecutor(args.jobs) as pool:
        list(pool.map(worker, [args.journal] * args.jobs, [args.study] * args.jobs, per_job,
                      [args.duration_s] * args.jobs, range(args.jobs)))
    df = study.trials_dataframe()
    done = df[df["state"] == "COMPLETE"].sort_values("value")
    print(f"{len(df)} trials in {args.journal}; best 5:")
    cols = ["number", "value", "params_force_kp", "params_force_kd_m",
            "user_attrs_bandwidth_hz", "user_attrs_phase_margin_deg"]
    print(done[[c for c in cols if c in done]].head(5).to_string(index=False,
                                                                 float_format=lambda v: f"{v:.2f}"))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    sc = ax.scatter(done["params_force_kp"], done["params_force_kd_m"],
                    c=done["value"].clip(upper=done["value"].quantile(0.9)), s=14)
    best = done.iloc[0]
    ax.plot(best["params_force_kp"], best["params_force_kd_m"], "r*", ms=14, label="best")
    ax.plot(4.0, 15.0, "kx", ms=10, label="firmware default")
    ax.legend()
    ax.set_xlabel("K_p (FORCE_KP)")
    ax.set_ylabel("K_d,m (FORCE_KD_M)")
    fig.colorbar(sc, label="objective: -bandwidth Hz (+ margin penalty)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
