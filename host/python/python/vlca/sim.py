"""The simulator: one actuator, or the two-DOF leg, with real firmware nodes on a simulated CAN bus.

>>> import vlca
>>> sim = vlca.Simulator(seed=1)
>>> sim.send(vlca.encode("Nmt", node=1, command="enable"))
>>> data = sim.run(0.05)            # true plant state, numpy arrays
>>> tm = sim.telemetry()            # node telemetry, numpy arrays
"""

from __future__ import annotations

import enum

from typing import Any, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple, Union

import can
import numpy as np

from . import _vlca
from .frames import message_to_tuple, tuple_to_message
from .messages import ENUMS, Message, decode


class Simulator:
    """``vlca_sim::ActuatorSim``: one actuator with ``can.Message`` in and out.

    Keyword arguments are those of ``vlca._vlca.Sim.actuator`` (``output``, ``mass_kg``,
    ``damping_ns_per_m``, ``arm_m``, ``material``, ``cooling``, ``ambient_c``, ``seed``,
    ``node_id``, ``current_hz``, ``force_hz``, ``telemetry_fd``, ``ideal``: the nominal plant the
    firmware assumes instead of the seed's draw of the simulator's spread; ``instance_seed``: the
    heartbeat instance nonce's seed, drawn once per process by default; ``rx_queue_depth``: the
    received frames kept for :meth:`recv`, default 500 000; ``plant``: ``{path: value}`` of
    :func:`vlca.plant_parameters`, the nominal plant). ``material`` takes the names of
    ``vlca sim --material``: ``paper`` (default), ``spring-steel``, ``pu90a``,
    ``silicone70a-reinforced``, ``buna-n90a``, ``viton75a``, ``pu80a``, ``epdm80a``,
    ``silicone90a``. Time only advances in :meth:`step` and :meth:`run`; the run is
    deterministic for a given seed.
    """

    _FACTORY = "actuator"

    def __init__(self, **kwargs: Any) -> None:
        self._sim = getattr(_vlca.Sim, self._FACTORY)(**kwargs)
        # What a pickle carries: the arguments (with the instance seed the boards were given,
        # so that a copy sends the same heartbeat nonces) and what was applied through this
        # object's methods before the first step (not what went through ``native``).
        self._kwargs = dict(kwargs, instance_seed=self._sim.instance_seed)
        if "plant" in kwargs:
            self._kwargs["plant"] = dict(kwargs["plant"])
        self._applied: List[Tuple[str, tuple]] = []

    def __reduce__(self) -> Tuple[Any, ...]:
        if self._sim.time_s > 0.0:
            raise TypeError(
                f"{type(self).__name__} at t = {self._sim.time_s:.6f} s cannot be pickled: only a "
                "simulator that has not stepped pickles (as its arguments and what was sent "
                "before the first step); pickle it before step/run/stream, or ship a "
                "vlca.sweep.TrialSpec"
            )
        return (_rebuild, (type(self), self._kwargs, list(self._applied)))

    def _replay(self, applied: Iterable[Tuple[str, tuple]]) -> None:
        for name, args in applied:
            if name == "send":
                self._sim.send(*args)
            elif name == "external_force":
                self._sim.set_external_force_n(*args)
            elif name == "record_telemetry":
                self._sim.record_telemetry = args[0]
            self._applied.append((name, args))

    @property
    def instance_seed(self) -> int:
        """The boards' heartbeat instance seed (given, or drawn once per process)."""
        return self._sim.instance_seed

    @property
    def native(self) -> "_vlca.Sim":
        """The native simulation object (frames as tuples)."""
        return self._sim

    @property
    def node_id(self) -> int:
        """The (first) actuator's CAN node id."""
        return self._sim.node_ids[0]

    @property
    def node_ids(self) -> List[int]:
        """The CAN node ids of every simulated actuator."""
        return list(self._sim.node_ids)

    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return self._sim.time_s

    def send(self, msg: can.Message) -> None:
        """Send a frame from the host (a ``can.Message``, e.g. from :func:`vlca.encode`)."""
        t = message_to_tuple(msg)
        self._sim.send(*t)
        if self._sim.time_s == 0.0:
            self._applied.append(("send", (t[0], bytes(t[1]), t[2])))

    def recv(self) -> Optional[can.Message]:
        """The next frame the host received (timestamp = simulated arrival time), or ``None``."""
        got = self._sim.recv()
        if got is None:
            return None
        arbitration_id, data, is_fd, t_s = got
        return tuple_to_message((arbitration_id, data, is_fd), timestamp=t_s, channel="sim")

    def recv_all(self) -> List[can.Message]:
        """Every frame received and not yet read."""
        out = []
        while (m := self.recv()) is not None:
            out.append(m)
        return out

    def messages(self) -> Iterator[Message]:
        """Decode every frame received and not yet read (raises ``DecodeError`` on a bad one)."""
        while (m := self.recv()) is not None:
            yield decode(m)

    @property
    def dropped_frames(self) -> int:
        """Received frames dropped (oldest first) because :meth:`recv` was not called in time."""
        return self._sim.dropped_frames

    @property
    def rx_queue_depth(self) -> int:
        """The most received frames kept for :meth:`recv`."""
        return self._sim.rx_queue_depth

    def step(self, duration_s: float) -> None:
        """Advance by ``duration_s`` seconds of simulated time (Ctrl-C interrupts it)."""
        self._sim.step(float(duration_s))

    def run(self, duration_s: float, sample_hz: float = 1000.0) -> Dict[str, np.ndarray]:
        """Advance by ``duration_s`` and return the true plant state sampled at ``sample_hz``."""
        return self._sim.run(float(duration_s), float(sample_hz))

    def telemetry(self) -> Dict[str, np.ndarray]:
        """The node's telemetry received since the last call, as numpy arrays."""
        return self._sim.telemetry()

    def state(self) -> Dict[str, float]:
        """The true plant state now."""
        return self._sim.state()

    def set_external_force_n(self, force_n: float) -> None:
        """External force on a free-mass output, N."""
        self._sim.set_external_force_n(float(force_n))
        if self._sim.time_s == 0.0:
            self._applied.append(("external_force", (float(force_n),)))

    @property
    def record_telemetry(self) -> bool:
        """Whether received telemetry is recorded for :meth:`telemetry` (default true)."""
        return self._sim.record_telemetry

    @record_telemetry.setter
    def record_telemetry(self, on: bool) -> None:
        self._sim.record_telemetry = bool(on)
        if self._sim.time_s == 0.0:
            self._applied.append(("record_telemetry", (bool(on),)))

    def stream(
        self,
        kind: str = "ForceSetpoint",
        *,
        rate_hz: float = 1000.0,
        duration_s: Optional[float] = None,
        node: Union[None, int, Sequence[int]] = None,
        params: Iterable[Tuple[float, Any, float]] = (),
        enable: bool = True,
        is_fd: bool = False,
        **fields: Any,
    ) -> Dict[str, np.ndarray]:
        """Stream a setpoint profile at ``rate_hz`` in Rust, one frame per period and node, and
        return the telemetry received (as :meth:`telemetry`: since its last call).

        ``fields`` are the message's fields (``force_n=array``): a scalar (held), an array of
        one value per period, or, for several nodes, an array of shape ``(periods, nodes)``;
        a string is an enumeration member's name, held. The number of periods is the arrays'
        length, else ``round(duration_s * rate_hz)``. ``node``: the addressee(s), default
        every node of the simulation. ``params``: ``(t_s, param, value)`` parameter writes
        (``ParamWrite`` to every addressee, ``param`` a :class:`vlca.ParamId` member, name or
        number), sent before the setpoint of the first period at or after ``t_s`` from the
        start. ``enable``: first the first setpoint, then ``Nmt enable``, as ``vlca stream``
        does. At most 10^6 periods per call (``ValueError``); Ctrl-C interrupts it between
        50 ms slices (the simulation stays where it stopped; the telemetry so far waits for
        :meth:`telemetry`). The received frames also wait for :meth:`recv`, as after
        :meth:`step`.
        """
        from .messages import encode  # the package's encoder (enum names, checks)

        if node is None:
            nodes = self.node_ids
        elif isinstance(node, (int, np.integer)):
            nodes = [int(node)]
        else:
            nodes = [int(n) for n in node]
        if not nodes:
            raise ValueError("stream: no node")
        rate = float(rate_hz)
        if not (np.isfinite(rate) and rate > 0.0):
            raise ValueError(f"rate_hz {rate_hz}: must be a positive number")
        fixed: Dict[str, Any] = {}
        numeric: Dict[str, np.ndarray] = {}
        for name, v in fields.items():
            # Names, enumeration members and integers are held as given (an enumeration field
            # takes no float); every other value is a float array or scalar.
            if isinstance(v, (str, int, enum.Enum)) and not isinstance(v, float):
                fixed[name] = v
            else:
                numeric[name] = np.asarray(v, dtype=np.float64)
        lengths = {a.shape[0] for a in numeric.values() if a.ndim >= 1}
        if len(lengths) > 1:
            raise ValueError(f"stream: fields of different lengths {sorted(lengths)}")
        if lengths:
            n = lengths.pop()
            if duration_s is not None and n != round(float(duration_s) * rate):
                raise ValueError(
                    f"stream: {n} values but duration_s * rate_hz = {float(duration_s) * rate:g}"
                )
        elif duration_s is not None:
            d = float(duration_s)
            if not (np.isfinite(d) and d > 0.0):
                raise ValueError(f"duration_s {duration_s}: must be a positive number")
            n = round(d * rate)
        else:
            raise ValueError("stream: give duration_s, or one array of values per period")
        if not 1 <= n <= MAX_STREAM_PERIODS:
            raise ValueError(
                f"stream of {n} periods: must be 1..={MAX_STREAM_PERIODS} per call (split a "
                "longer profile into several calls)"
            )
        names = list(numeric)
        columns: List[np.ndarray] = []
        for i in range(len(nodes)):
            for name in names:
                a = numeric[name]
                if a.ndim == 2:
                    if a.shape[1] != len(nodes):
                        raise ValueError(
                            f"field {name}: shape {a.shape} for {len(nodes)} node(s)"
                        )
                    col = a[:, i]
                elif a.ndim <= 1:
                    col = np.broadcast_to(a, (n,))
                else:
                    raise ValueError(f"field {name}: {a.ndim} dimensions")
                columns.append(np.ascontiguousarray(col, dtype=np.float64))
        writes = []
        param_ids = ENUMS["ParamId"]
        for t_s, param, value in params:
            if isinstance(param, str):
                try:
                    param = param_ids[param.upper()]
                except KeyError:
                    raise ValueError(
                        f"unknown parameter {param!r} (vlca.ParamId: "
                        f"{', '.join(m.name for m in param_ids)})"
                    ) from None
            for nd in nodes:
                a_id, data, fd = message_to_tuple(
                    encode("ParamWrite", node=nd, id=param, value=float(value))
                )
                writes.append((float(t_s), a_id, bytes(data), fd))
        return self._sim.stream_native(
            kind, nodes, names, columns, n, rate, fixed or None, writes, bool(enable), bool(is_fd)
        )

    _COMMISSION_RESULTS = (
        "motor_resistance_ohm",
        "motor_inductance_h",
        "encoder_reversed",
        "electrical_offset_rad",
        "current_kp",
        "current_ki",
        "commissioned",
    )

    def calibrate(self, node: Optional[int] = None, timeout_s: float = 10.0) -> Dict[str, Any]:
        """Commission ``node``'s motor and encoder, as ``vlca calibrate`` does, through frames.

        Sends ``Nmt commission``, steps until the node's ``CommissionStatus`` says ``done``, then
        reads the results from the parameter table: ``{"motor_resistance_ohm": ...,
        "motor_inductance_h": ..., "encoder_reversed": ..., "electrical_offset_rad": ...,
        "current_kp": ..., "current_ki": ..., "commissioned": ..., "statuses": [(step,
        progress_pct), ...]}``. The output must be free (``output="free_mass"``): the motor
        turns. Raises ``SimError`` when the run fails (with the fault's name), is aborted, or
        does not end within ``timeout_s`` of simulated time.
        """
        node = self.node_id if node is None else int(node)
        from .messages import encode

        self.send(encode("Nmt", node=node, command="commission"))
        end = self.time_s + float(timeout_s)
        statuses: List[Tuple[str, int]] = []
        last = None
        while self.time_s < end:
            self.step(0.05)
            for m in self.messages():
                if m.kind == "CommissionStatus" and m.node == node:
                    last = m
                    statuses.append((m.step.name.lower(), int(m.progress_pct)))
            if last is not None and last.step.name.lower() in ("done", "failed", "aborted"):
                break
        if last is None or last.step.name.lower() != "done":
            why = "no status" if last is None else f"{last.step.name.lower()} ({last.fault.name.lower()})"
            raise _vlca.SimError(f"node {node}: commissioning did not finish: {why}")
        out: Dict[str, Any] = {}
        for name in self._COMMISSION_RESULTS:
            pid = int(ENUMS["ParamId"][name.upper()])
            self.send(encode("ParamRead", node=node, id=pid))
            self.step(0.005)
            ack = [m for m in self.messages() if m.kind == "ParamAck" and m.node == node and m.id == pid]
            if not ack:
                raise _vlca.SimError(f"node {node}: no answer to the read of {name}")
            out[name] = float(ack[-1].value)
        out["statuses"] = statuses
        return out

    def bus_stats(self) -> Dict[str, int]:
        """Counters of the simulated bus."""
        return self._sim.bus_stats()

    def __repr__(self) -> str:
        return repr(self._sim)


#: Most periods one :meth:`Simulator.stream` sends (as ``run``'s 10^6 samples).
MAX_STREAM_PERIODS = 1_000_000


def _rebuild(cls: type, kwargs: Dict[str, Any], applied: List[Tuple[str, tuple]]) -> "Simulator":
    """Unpickles a :class:`Simulator`: the same arguments, then what was applied before it
    first stepped."""
    sim = cls(**kwargs)
    sim._replay(applied)
    return sim


class LegSimulator(Simulator):
    """``vlca_sim::LegSim``: the two-DOF leg, ankle = node 1 and knee = node 2, on one bus.

    Keyword arguments: ``payload_kg`` (at the hip, default 10), ``material``, ``cooling``,
    ``ambient_c``, ``seed``, ``current_hz``, ``force_hz``, ``telemetry_fd``, ``ideal``,
    ``instance_seed``, ``rx_queue_depth``. :meth:`run` and
    :meth:`state` report the joint angles, the hip position, joint torques and powers, and every
    actuator field prefixed ``ankle_`` / ``knee_``. No host controller runs inside: you send
    every frame.
    """

    ANKLE = 1
    KNEE = 2

    _FACTORY = "leg"

    def set_external_force_n(self, fx_n: float, fy_n: float = 0.0) -> None:  # type: ignore[override]
        """External force on the hip, N."""
        self._sim.set_external_force_n(float(fx_n), float(fy_n))
        if self._sim.time_s == 0.0:
            self._applied.append(("external_force", (float(fx_n), float(fy_n))))
