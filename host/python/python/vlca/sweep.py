"""Sweeps: many simulated trials, each a picklable :class:`TrialSpec`, run on any executor.

>>> import vlca.sweep as vs
>>> specs = [vs.TrialSpec(plant={"drivetrain.coulomb_n": f}) for f in (0.0, 20.0)]
>>> table = vs.run_trials(vs.seeded(specs, entropy=1))   # pandas DataFrame, or numpy arrays

A trial builds a :class:`vlca.Simulator` from ``sim`` and ``plant``, streams its ``profile``
(by default a logarithmic force chirp) with :meth:`vlca.Simulator.stream`, and reduces the
telemetry to its metrics (:func:`chirp_metrics`, :func:`trial_metrics`). The same spec gives
the same row in any process: the simulator is seeded, and its instance seed is fixed too (the
heartbeat nonces take bus time, so they shift telemetry arrival by bit times).

``run_trials(specs, executor)`` takes any ``concurrent.futures.Executor``: ``None`` runs in this
process, a ``ProcessPoolExecutor`` on this machine, ``dask.distributed.Client.get_executor()``
on a cluster (docs/sweeps.md). A trial that raises becomes a row with its ``error``.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import time
import traceback
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "Chirp",
    "Profile",
    "TrialSpec",
    "chirp_metrics",
    "frequency_response",
    "run_trial",
    "run_trials",
    "seeded",
    "spread",
    "trial_metrics",
]


@dataclasses.dataclass(frozen=True)
class Chirp:
    """A logarithmic force chirp ``offset_n + amplitude_n sin(φ(t))`` from ``f0_hz`` to
    ``f1_hz`` (as ``host/python/examples/chirp_bode.py``), the profile that gives the
    frequency-response metrics."""

    f0_hz: float = 2.0
    f1_hz: float = 200.0
    offset_n: float = 200.0
    amplitude_n: float = 100.0
    kind: str = "ForceSetpoint"
    field: str = "force_n"

    def values(self, duration_s: float, rate_hz: float) -> np.ndarray:
        """The setpoint of every period."""
        t = np.arange(round(duration_s * rate_hz)) / rate_hz
        k = math.log(self.f1_hz / self.f0_hz) / duration_s
        phase = 2.0 * math.pi * self.f0_hz * (np.exp(k * t) - 1.0) / k
        return self.offset_n + self.amplitude_n * np.sin(phase)


@dataclasses.dataclass(frozen=True)
class Profile:
    """Any setpoint profile: ``kind`` with ``fields`` (scalars or one value per period), as
    :meth:`vlca.Simulator.stream` takes them. ``reference`` names the field the tracking error
    is measured against (``None``: no tracking error)."""

    kind: str = "ForceSetpoint"
    fields: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    reference: Optional[str] = "force_n"


@dataclasses.dataclass(frozen=True)
class TrialSpec:
    """One trial, picklable (plain values only).

    - ``sim``: :class:`vlca.Simulator` keyword arguments (``seed``, ``material``, ``output``,
      ``ideal``, ...); ``plant``: ``{path: value}`` of :func:`vlca.plant_parameters`;
    - ``params``: ``(t_s, param, value)`` firmware parameter writes during the stream (e.g.
      ``(0.0, "FORCE_KP", 3.0)``: at the start, before the enable takes effect);
    - ``profile``: a :class:`Chirp` (frequency-response metrics) or a :class:`Profile`;
    - ``duration_s``, ``rate_hz``: the stream; ``settle_s``: time left out of the tracking
      error and the frequency response at the start;
    - ``tag``: labels copied into the result row (``{"k_scale": 1.1}``).
    """

    sim: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    plant: Mapping[str, float] = dataclasses.field(default_factory=dict)
    params: Tuple[Tuple[float, Any, float], ...] = ()
    profile: Union[Chirp, Profile] = Chirp()
    duration_s: float = 2.0
    rate_hz: float = 1000.0
    settle_s: float = 0.1
    tag: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def with_seed(self, seed: int, instance_seed: Optional[int] = None) -> "TrialSpec":
        """The same trial with the simulator's ``seed`` (and ``instance_seed``) replaced."""
        sim = dict(self.sim, seed=int(seed))
        if instance_seed is not None:
            sim["instance_seed"] = int(instance_seed)
        return dataclasses.replace(self, sim=sim)


def seeded(specs: Iterable[TrialSpec], entropy: Optional[int] = None) -> List[TrialSpec]:
    """Gives each spec its own ``seed`` and ``instance_seed`` from
    ``numpy.random.SeedSequence(entropy).spawn`` (independent streams; ``entropy=None`` draws
    fresh entropy, printed by ``SeedSequence.entropy``). The same entropy gives the same seeds."""
    specs = list(specs)
    children = np.random.SeedSequence(entropy).spawn(len(specs))
    out = []
    for spec, child in zip(specs, children):
        seed, inst = (int(x) for x in child.generate_state(2, dtype=np.uint64))
        out.append(spec.with_seed(seed, inst))
    return out


def spread(
    n: int,
    nominal: Mapping[str, float],
    rel: Union[float, Mapping[str, float]],
    entropy: Optional[int] = None,
) -> List[Dict[str, float]]:
    """``n`` plant dicts, each parameter of ``nominal`` drawn uniformly in
    ``nominal * (1 ± rel)`` (``rel`` one half-width, or one per path), from
    ``numpy.random.SeedSequence(entropy)``. ``nominal`` may hold the defaults of
    :func:`vlca.plant_parameters`."""
    rng = np.random.default_rng(np.random.SeedSequence(entropy))
    out = []
    for _ in range(n):
        d = {}
        for path, v in nominal.items():
            h = rel[path] if isinstance(rel, Mapping) else rel
            d[path] = float(v) * (1.0 + h * (2.0 * rng.random() - 1.0))
        out.append(d)
    return out


def frequency_response(
    t_s: np.ndarray, u: np.ndarray, y: np.ndarray, f0_hz: float, f1_hz: float, bins: int = 40
) -> Tuple[np.ndarray, np.ndarray]:
    """``(f_hz, H)``: the response from ``u`` to ``y`` (uniformly sampled at ``t_s``) on
    ``bins`` logarithmic bands between ``f0_hz`` and ``f1_hz``, each
    ``Σ Y U* / Σ |U|²`` over the FFT lines of its band (the H1 estimate, with the means removed).
    A band with no line is NaN."""
    dt = float(np.median(np.diff(t_s)))
    uu = u - u.mean()
    yy = y - y.mean()
    U = np.fft.rfft(uu)
    Y = np.fft.rfft(yy)
    f = np.fft.rfftfreq(len(uu), dt)
    edges = np.geomspace(f0_hz, f1_hz, bins + 1)
    fc = np.sqrt(edges[:-1] * edges[1:])
    H = np.full(bins, np.nan + 0j)
    for i in range(bins):
        m = (f >= edges[i]) & (f < edges[i + 1])
        p = np.sum(np.abs(U[m]) ** 2)
        if m.any() and p > 0:
            H[i] = np.sum(Y[m] * np.conj(U[m])) / p
    return fc, H


def chirp_metrics(f_hz: np.ndarray, T: np.ndarray) -> Dict[str, float]:
    """Bandwidth and phase margin from a closed-loop response ``T`` (setpoint to force).

    - ``bandwidth_hz``: the first frequency where ``|T|`` falls 3 dB below its value at the
      lowest band (log-interpolated between bands; NaN if it never does in the band);
    - ``phase_margin_deg``, ``crossover_hz``: of the equivalent unity-feedback loop
      ``L = T / (1 - T)`` at its first gain crossover ``|L| = 1``. This is a documented estimate
      from the measured closed loop, not the margin of the firmware's open loop of
      docs/paper.md (eq. 10), which needs the controller's internal signals: for a loop that
      is unity feedback on the measured force the two agree;
    - ``peak_db``: the resonant peak of ``|T|`` relative to the lowest band.
    """
    ok = np.isfinite(T)
    f, T = f_hz[ok], T[ok]
    out = dict(bandwidth_hz=math.nan, phase_margin_deg=math.nan, crossover_hz=math.nan,
               peak_db=math.nan)
    if len(f) < 3:
        return out
    mag = 20 * np.log10(np.abs(T) / abs(T[0]))
    out["peak_db"] = float(mag.max())
    below = np.nonzero(mag < -3.0)[0]
    if len(below) and below[0] > 0:
        i = below[0]
        a, b = mag[i - 1] + 3.0, mag[i] + 3.0
        x = a / (a - b)
        out["bandwidth_hz"] = float(np.exp(np.log(f[i - 1]) + x * (np.log(f[i]) - np.log(f[i - 1]))))
    L = T / (1.0 - T)
    lm = np.log(np.abs(L))
    cross = np.nonzero((lm[:-1] >= 0.0) & (lm[1:] < 0.0))[0]
    if len(cross):
        i = cross[0]
        x = lm[i] / (lm[i] - lm[i + 1])
        ph = np.unwrap(np.angle(L))
        out["crossover_hz"] = float(np.exp(np.log(f[i]) + x * (np.log(f[i + 1]) - np.log(f[i]))))
        phase = ph[i] + x * (ph[i + 1] - ph[i])
        out["phase_margin_deg"] = float(180.0 + np.degrees(phase))
    return out


def trial_metrics(
    spec: TrialSpec, setpoints: np.ndarray, tm: Mapping[str, np.ndarray], peak_winding_c: float
) -> Dict[str, Any]:
    """The metrics of one trial from its setpoints and the telemetry ``tm`` of its node.

    ``tracking_rms_n``/``tracking_max_n``: reported force minus setpoint after ``settle_s``
    (each telemetry row against the setpoint in force when it was sent), for the ``Profile``'s
    reference field; ``peak_winding_c``: the plant's true peak, ``peak_winding_est_c`` the
    firmware's estimate; ``faults``: telemetry rows with a fault, ``fault``: the first code's
    name ("" for none); chirp profiles add :func:`chirp_metrics`.
    """
    import vlca

    out: Dict[str, Any] = {}
    t = tm["time_s"]
    faults = tm["fault"] != 0 if len(t) else np.zeros(0, bool)
    out["telemetry_rows"] = int(len(t))
    out["faults"] = int(np.count_nonzero(faults))
    out["fault"] = vlca.FaultCode(int(tm["fault"][faults][0])).name if faults.any() else ""
    out["peak_winding_c"] = float(peak_winding_c)
    out["peak_winding_est_c"] = float(np.max(tm["winding_temp_c"])) if len(t) else math.nan
    reference = "force_n" if isinstance(spec.profile, Chirp) else spec.profile.reference
    if reference is None or setpoints is None or len(t) == 0:
        return out
    # Period of each row: the last setpoint sent before it arrived (a trial's stream starts
    # with its simulator, at t = 0).
    start = 0.0
    k = np.clip(np.floor((t - start) * spec.rate_hz).astype(int), 0, len(setpoints) - 1)
    keep = t - start >= spec.settle_s
    err = tm["force_n"][keep] - setpoints[k[keep]]
    out["tracking_rms_n"] = float(np.sqrt(np.mean(err**2))) if err.size else math.nan
    out["tracking_max_n"] = float(np.max(np.abs(err))) if err.size else math.nan
    if isinstance(spec.profile, Chirp):
        # The response from setpoint to reported force, on the setpoint grid.
        grid = np.arange(len(setpoints)) / spec.rate_hz
        m = grid >= spec.settle_s
        y = np.interp(grid, t - start, tm["force_n"])
        f, T = frequency_response(grid[m], setpoints[m], y[m], spec.profile.f0_hz,
                                  spec.profile.f1_hz)
        out.update(chirp_metrics(f, T))
    return out


def run_trial(spec: TrialSpec) -> Dict[str, Any]:
    """Runs one trial; returns its row (metrics, ``wall_s`` and ``cpu_s`` of the trial,
    ``error`` = "" on success). Never raises for a failing trial: the error is the row's
    ``error``."""
    import vlca

    wall, cpu = time.perf_counter(), time.thread_time()
    row: Dict[str, Any] = {"error": ""}
    try:
        kwargs = dict(spec.sim)
        # A trial is reproducible in any process: the nonces' seed is the physics' seed unless
        # given (the spec never inherits the process's draw).
        kwargs.setdefault("instance_seed", int(kwargs.get("seed", 0)))
        if spec.plant:
            kwargs["plant"] = dict(spec.plant)
        sim = vlca.Simulator(**kwargs)
        prof = spec.profile
        if isinstance(prof, Chirp):
            setpoints = prof.values(spec.duration_s, spec.rate_hz)
            fields: Dict[str, Any] = {prof.field: setpoints}
            kind = prof.kind
        else:
            fields = dict(prof.fields)
            kind = prof.kind
            ref = fields.get(prof.reference) if prof.reference else None
            n = round(spec.duration_s * spec.rate_hz)
            setpoints = None if ref is None else np.broadcast_to(np.asarray(ref, float), (n,))
        has_array = any(np.ndim(v) >= 1 for v in fields.values())
        tm = sim.stream(kind, rate_hz=spec.rate_hz,
                        duration_s=None if has_array else spec.duration_s,
                        params=spec.params, **fields)
        row.update(trial_metrics(spec, setpoints, tm, sim.state()["peak_winding_c"]))
    except Exception as e:  # noqa: BLE001 - a failed trial is a row, not a lost sweep
        row["error"] = f"{type(e).__name__}: {e}"
        row["traceback"] = traceback.format_exc(limit=3)
    row["wall_s"] = time.perf_counter() - wall
    row["cpu_s"] = time.thread_time() - cpu
    return row


def _row_of(i: int, spec: TrialSpec, result: Dict[str, Any]) -> Dict[str, Any]:
    row: Dict[str, Any] = {"trial": i, "seed": int(spec.sim.get("seed", 0))}
    row.update({f"tag.{k}": v for k, v in spec.tag.items()})
    row.update({f"plant.{k}": v for k, v in spec.plant.items()})
    row.update(result)
    return row


def _table(rows: List[Dict[str, Any]]) -> Any:
    columns: List[str] = []
    for r in rows:
        columns.extend(c for c in r if c not in columns)
    try:
        import pandas as pd
    except ImportError:
        out = {}
        for c in columns:
            vals = [r.get(c) for r in rows]
            if all(isinstance(v, (int, float, np.number)) for v in vals):
                out[c] = np.asarray(vals)
            else:
                out[c] = np.asarray(["" if v is None else v for v in vals], dtype=object)
        return out
    return pd.DataFrame([{c: r.get(c) for c in columns} for r in rows], columns=columns)


def run_trials(
    specs: Sequence[TrialSpec],
    executor: Optional[cf.Executor] = None,
    *,
    progress: Union[None, bool, Callable[[int, int], None]] = None,
) -> Any:
    """Runs every spec and returns one row per spec, in the order of ``specs``: a pandas
    ``DataFrame`` when pandas is installed, else a dict of numpy arrays.

    ``executor``: ``None`` (this process, one after another) or any
    ``concurrent.futures.Executor`` (``ProcessPoolExecutor``, Dask's
    ``client.get_executor()``). ``progress``: a callable ``(done, total)``, or ``True`` for a
    tqdm bar when tqdm is installed. Columns: ``trial``, ``seed``, ``tag.*``, ``plant.*``, the
    metrics of :func:`trial_metrics`, ``wall_s``, ``cpu_s``, ``error`` ("" when the trial ran; a failed
    trial keeps its row; a trial whose worker was lost reports the executor's error).
    """
    specs = list(specs)
    total = len(specs)
    bar = None
    if progress is True:
        try:
            from tqdm.auto import tqdm

            bar = tqdm(total=total, unit="trial")
        except ImportError:
            bar = None
        callback: Optional[Callable[[int, int], None]] = None
    else:
        callback = progress or None
    results: List[Optional[Dict[str, Any]]] = [None] * total
    done = 0

    def tick() -> None:
        if bar is not None:
            bar.update(1)
        if callback is not None:
            callback(done, total)

    try:
        if executor is None:
            for i, s in enumerate(specs):
                results[i] = run_trial(s)
                done += 1
                tick()
        else:
            futures = {executor.submit(run_trial, s): i for i, s in enumerate(specs)}
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    results[i] = fut.result()
                except Exception as e:  # noqa: BLE001 - the worker died or could not unpickle
                    results[i] = {"error": f"{type(e).__name__}: {e}"}
                done += 1
                tick()
    finally:
        if bar is not None:
            bar.close()
    return _table([_row_of(i, s, r or {}) for i, (s, r) in enumerate(zip(specs, results))])
