"""The simulator: one actuator, or the two-DOF leg, with real firmware nodes on a simulated CAN bus.

>>> import vlca
>>> sim = vlca.Simulator(seed=1)
>>> sim.send(vlca.encode("Nmt", node=1, command="enable"))
>>> data = sim.run(0.05)            # true plant state, numpy arrays
>>> tm = sim.telemetry()            # node telemetry, numpy arrays
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, List, Optional

import can
import numpy as np

from . import _vlca
from .frames import message_to_tuple, tuple_to_message
from .messages import Message, decode


class Simulator:
    """``vlca_sim::ActuatorSim``: one actuator with ``can.Message`` in and out.

    Keyword arguments are those of ``vlca._vlca.Sim.actuator`` (``output``, ``mass_kg``,
    ``damping_ns_per_m``, ``arm_m``, ``material``, ``cooling``, ``ambient_c``, ``seed``,
    ``node_id``, ``current_hz``, ``force_hz``, ``telemetry_fd``, ``ideal``: the nominal plant the
    firmware assumes instead of the seed's draw of the simulator's spread; ``instance_seed``: the
    heartbeat instance nonce's seed, drawn once per process by default; ``rx_queue_depth``: the
    received frames kept for :meth:`recv`, default 500 000). ``material`` takes the names of
    ``vlca sim --material``: ``paper`` (default), ``spring-steel``, ``pu90a``,
    ``silicone70a-reinforced``, ``buna-n90a``, ``viton75a``, ``pu80a``, ``epdm80a``,
    ``silicone90a``. Time only advances in :meth:`step` and :meth:`run`; the run is
    deterministic for a given seed.
    """

    def __init__(self, **kwargs: Any) -> None:
        self._sim = _vlca.Sim.actuator(**kwargs)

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
        self._sim.send(*message_to_tuple(msg))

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

    def bus_stats(self) -> Dict[str, int]:
        """Counters of the simulated bus."""
        return self._sim.bus_stats()

    def __repr__(self) -> str:
        return repr(self._sim)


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

    def __init__(self, **kwargs: Any) -> None:  # noqa: D107 - documented on the class
        self._sim = _vlca.Sim.leg(**kwargs)

    def set_external_force_n(self, fx_n: float, fy_n: float = 0.0) -> None:  # type: ignore[override]
        """External force on the hip, N."""
        self._sim.set_external_force_n(float(fx_n), float(fy_n))
