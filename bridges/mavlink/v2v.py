"""V2V on the MAVLink node: what is read from the routed broadcasts, and how it reaches the
controller.

The receive thread decodes the leader's and the predecessor's states (``LOCAL_POSITION_NED_COV``,
:func:`~bridges.mavlink.protocol.v2v_message`) and distance errors (``DEBUG_VECT`` "PPC_DIST")
into :class:`V2VSample` and posts them into a :class:`V2VInbox`; the tick thread drains it before
its step and is the only caller of ``VehicleController.cooperate`` (the controller's
cooperative state and its odometry ring are the tick thread's alone). The inbox is bounded: a
tick that stalls loses the oldest samples (counted in :attr:`V2VInbox.dropped`), never memory.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.protocol import DISTANCE_MESSAGE, V2V_MESSAGE, received_distance
from ppc_embedded.law import low_pass

__all__ = [
    "ACCEL_FILTER",
    "INBOX_SIZE",
    "AccelerationEstimate",
    "V2VInbox",
    "V2VSample",
    "decode_v2v",
]

INBOX_SIZE = 256  # samples waiting for the tick (20 Hz x 2 senders x ~6 s)
ACCEL_FILTER = 0.1  # s: time constant of the acceleration a vehicle broadcasts


class AccelerationEstimate:
    """A vehicle's acceleration for its V2V broadcast, from successive speed samples stamped by
    the autopilot (``LOCAL_POSITION_NED.time_boot_ms``, not their arrival: two samples read in
    one burst are still 50 ms apart): speed differences, low-passed with time constant ``tau``,
    ``a += dt / (tau + dt) * (dv / dt - a)`` (:func:`~ppc_embedded.law.low_pass`; one step
    moves it by at most ``dv / tau``). A sample that is not newer than the last (the autopilot
    rebooted, a repeat) starts afresh; an invalid speed (None) is skipped."""

    def __init__(self, tau: float = ACCEL_FILTER) -> None:
        self.tau = tau
        self.value: float | None = None
        self._last: tuple[float, float] | None = None  # (stamp, speed)

    def update(self, stamp: float, speed: float | None) -> float | None:
        last = self._last
        if speed is None or (last is not None and stamp == last[0]):
            return self.value
        self._last = (stamp, speed)
        if last is None or stamp < last[0]:
            if last is not None:
                self.value = None  # a new boot: its clock started again
            return self.value
        dt = stamp - last[0]
        raw = (speed - last[1]) / dt
        previous = raw if self.value is None else self.value
        self.value = low_pass(previous, raw, dt, self.tau)
        return self.value


@dataclass(frozen=True)
class V2VSample:
    """One V2V value for ``cooperate``: ``role`` "leader" / "predecessor" (speed, accel) or
    "distance" (the predecessor's distance error to the leader), valid at ``stamp`` (the
    node's time base)."""

    role: str
    stamp: float
    speed: float = math.nan
    accel: float = math.nan
    distance: float = math.nan


def decode_v2v(
    msg: mavlink.MAVLink_message,
    *,
    leader: int | None,
    predecessor: int | None,
    relays_distance: bool,
    stamp: Callable[[int], float],
) -> list[V2VSample]:
    """The V2V samples in one received message (none for anything else).

    A state from system ``leader`` and/or ``predecessor`` (follower 1: the same system) gives
    one sample per role; a PPC_DIST distance error from ``predecessor`` gives one when the
    config relays distances. ``stamp`` converts the sender's ``time_usec`` to the node's time.
    """
    kind, src = msg.get_type(), msg.get_srcSystem()
    if kind == V2V_MESSAGE:
        roles = [
            r for r, sysid in (("leader", leader), ("predecessor", predecessor)) if src == sysid
        ]
        if not roles:
            return []
        at = stamp(msg.time_usec)
        return [V2VSample(role, at, speed=msg.vx, accel=msg.ax) for role in roles]
    if kind == DISTANCE_MESSAGE and relays_distance and src == predecessor:
        distance = received_distance(msg)
        if distance is None:
            return []  # another debug vector of that system
        return [V2VSample("distance", stamp(msg.time_usec), distance=distance)]
    return []


class V2VInbox:
    """The hand-over of V2V samples from the receive thread to the tick thread."""

    def __init__(self, size: int = INBOX_SIZE) -> None:
        self._queue: deque[V2VSample] = deque()
        self._size = size
        self._lock = threading.Lock()
        self.posted = 0  #: samples posted (receive thread)
        self.dropped = 0  #: posted samples lost because the tick did not drain in time
        #: the latest sample delivered per role (tick thread), for :meth:`redeliver`
        self.latest: dict[str, V2VSample] = {}
        self.delivered = 0  #: states delivered (tick thread)
        self.distances = 0  #: finite distance errors delivered (tick thread)

    def post(self, sample: V2VSample) -> None:
        """Receive thread: queue a sample."""
        with self._lock:
            if len(self._queue) >= self._size:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(sample)
            self.posted += 1

    def take(self) -> list[V2VSample]:
        """Tick thread: everything posted since the last call, oldest first."""
        with self._lock:
            samples = list(self._queue)
            self._queue.clear()
        return samples

    def deliver(self, controller, samples: list[V2VSample]) -> None:
        """Tick thread: hand ``samples`` to ``controller.cooperate`` in order."""
        for sample in samples:
            self._cooperate(controller, sample)
            if sample.role == "distance":
                if math.isfinite(sample.distance):  # NaN / inf: given, not kept for a re-feed
                    self.latest["distance"] = sample
                    self.distances += 1
            else:
                self.latest[sample.role] = sample
                self.delivered += 1

    def redeliver(self, controller) -> None:
        """Tick thread: the latest samples again (after the controller's reset at engagement:
        they are still valid, and the controller ages them)."""
        for role in ("leader", "predecessor", "distance"):
            if role in self.latest:
                self._cooperate(controller, self.latest[role])

    @staticmethod
    def _cooperate(controller, sample: V2VSample) -> None:
        if sample.role == "leader":
            controller.cooperate(sample.stamp, leader_speed=sample.speed, leader_accel=sample.accel)
        elif sample.role == "predecessor":
            controller.cooperate(
                sample.stamp, predecessor_speed=sample.speed, predecessor_accel=sample.accel
            )
        else:
            controller.cooperate(sample.stamp, predecessor_distance=sample.distance)


def unix_to_node_time(now: Callable[[], float]) -> Callable[[int], float]:
    """Real time: a sender's Unix ``time_usec`` in the node's clock (synchronised clocks)."""

    def convert(time_usec: int) -> float:
        return now() - (time.time() - time_usec / 1e6)

    return convert
