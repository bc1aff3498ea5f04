"""Node side of V2V on CAN: the predecessor's frames into the controller, the node's own out.

The vehicle's V2V radio sits on the vehicle's CAN bus (emulated by the plant,
:mod:`bridges.can.plant`). It delivers the predecessor's state as ``V2VStateRx`` and the leader
state as ``V2VLeaderRx``: the leader's own (``Hops`` 0) within radio range, else as relayed in
the beacon of a vehicle ahead (its ``V2VLeader``, with its hop count), and the copy in the
predecessor's beacon (:mod:`ppc_embedded.sim.v2v`).
Each tick :meth:`V2VLink.tick`

1. passes every newly received state (of two leader states in one tick: the newer) to
   :meth:`~ppc_embedded.VehicleController.cooperate` with its stamp converted to the
   controller's time base: ``stamp = t - age``, ``age = now - Stamp`` in the platoon clock
   (:func:`~bridges.can.codec.stamp_age`); a stamp from the future (more than 1 ms) is counted
   in :attr:`V2VLink.rejected` and dropped;
2. returns the frames to send: the node's own ``V2VState`` (its speed, the backward difference
   of that speed over the tick as acceleration, stamped now) and, while the newest leader
   state it holds is at most ``cooperation.timeout`` old, that state relayed as ``V2VLeader``
   with ``Hops + 1`` and the leader's stamp unchanged (so every hop's delay shows in the age).

With ``cooperative.leader_distance_weight`` > 0 the radio also delivers the predecessor's
distance error to the leader as ``V2VDistanceRx`` (follower 1: the leader's, 0), passed on as
``cooperate(stamp, predecessor_distance=...)`` with the same stamp conversion and future-stamp
rejection, and each tick the link sends the node's own ``controller.distance_error`` as
``V2VDistance``. :meth:`V2VLink.tick` runs before ``controller.step``, so that is the value the
previous tick's step computed, stamped with the previous tick's time (one tick older than the
``V2VState`` beside it; the receiver brings it to now with its odometry, so the extra tick costs
nothing but age). It is sent only when that step computed it, i.e. when it is finite (the
controller holds NaN from ``reset`` until a step computes it, and after a safe-command tick).
With ``leader_distance`` 0 none of this exists: no filter, no frame.

The controller ages the information and degrades to its fallback (``Status.V2V_LOST``) when it
is too old; nothing here decides about safety. Without a ``cooperative:`` section the link is
inert: no filters, no frames. Frames may arrive on a receive thread while :meth:`tick` runs on
the tick thread: each is stored as one object reference, and only the tick thread reads them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import can

from bridges.can.codec import (
    STAMP_MODULUS,
    Codec,
    V2VDistance,
    V2VDistanceRx,
    V2VLeader,
    V2VLeaderRx,
    V2VState,
    V2VStateRx,
    stamp_age,
    stamp_ms,
)
from ppc_embedded import VehicleController

__all__ = ["FUTURE_TOLERANCE", "V2VLink"]

FUTURE_TOLERANCE = 1e-3  #: s; stamps are whole milliseconds, so rounding may look 0.5 ms ahead
MAX_HOPS = 255


class V2VLink:
    """V2V of follower ``vehicle``: see the module docstring.

    ``platoon_clock``: the clock the ``Stamp`` fields count in, shared by all vehicles (a
    GNSS/PTP-synchronised wall clock, e.g. ``time.time``); ``None`` (lock-step): the tick time
    ``t``, which is the plant's time.
    """

    def __init__(
        self,
        codec: Codec,
        vehicle: int,
        controller: VehicleController,
        *,
        platoon_clock: Callable[[], float] | None = None,
    ) -> None:
        self.codec = codec
        self.vehicle = vehicle
        self.controller = controller
        self.platoon_clock = platoon_clock
        cooperation = controller.cooperation
        self.enabled = cooperation is not None
        self.relay_timeout = cooperation.timeout if cooperation is not None else 0.0
        #: the config uses the distance error to the leader: V2VDistance out, V2VDistanceRx in
        self.distance_enabled = self.enabled and cooperation.leader_distance_weight > 0.0
        self._rx_types: tuple[type, ...] = (V2VStateRx, V2VLeaderRx) if self.enabled else ()
        if self.distance_enabled:
            self._rx_types += (V2VDistanceRx,)
        self.received = 0  #: V2V frames accepted from the radio
        self.state_received = 0  #: of which V2VStateRx (the predecessor's state)
        self.leader_received = 0  #: of which V2VLeaderRx
        self.distance_received = 0  #: of which V2VDistanceRx
        self.distance_sent = 0  #: V2VDistance frames returned by tick()
        self.rejected = 0  #: frames dropped for a stamp from the future
        self.leader_age = math.inf  #: age [s] of the newest leader state at the last tick
        self.leader_hops = -1  #: radio hops it took to reach this node (-1: none yet)
        self._ids = {codec.arbitration_id(cls, vehicle) for cls in self._rx_types}
        self._state: V2VStateRx | None = None  # newest received, written by on_message
        self._leader: V2VLeaderRx | None = None
        self._distance: V2VDistanceRx | None = None
        self._fed_state: V2VStateRx | None = None  # last passed to cooperate
        self._fed_leader: V2VLeaderRx | None = None
        self._fed_distance: V2VDistanceRx | None = None
        self._speed = math.nan  # own speed and tick time of the previous tick
        self._speed_t = math.nan
        self._previous_now = math.nan  # platoon clock of the previous tick (its step's stamp)

    def filters(self) -> list[dict[str, Any]]:
        """Acceptance filters of the frames the radio delivers to this node (two, or three with
        ``leader_distance``; none without cooperation)."""
        return [self.codec.acceptance_filter(cls, self.vehicle) for cls in self._rx_types]

    def on_message(self, msg: can.Message) -> bool:
        """Take ``msg`` if it is a V2V frame for this node (True: consumed, valid or not)."""
        if msg.arbitration_id not in self._ids or not msg.is_extended_id:
            return False
        frame = self.codec.decode(msg)
        if isinstance(frame, V2VStateRx):
            self._state = frame
            self.received += 1
            self.state_received += 1
        elif isinstance(frame, V2VLeaderRx):
            held = self._leader  # two paths may deliver it (leader, predecessor): the newest
            if held is None or _newer(frame.stamp, held.stamp):
                self._leader = frame
            self.received += 1
            self.leader_received += 1
        elif isinstance(frame, V2VDistanceRx):
            self._distance = frame
            self.received += 1
            self.distance_received += 1
        return True

    def tick(self, t: float, speed: float | None) -> list[V2VState | V2VLeader | V2VDistance]:
        """Feed the controller what arrived since the last tick; the frames to send now.

        ``t``: the tick time (the controller's time base); ``speed``: the node's own speed
        (measured, or in kinematic mode its velocity set-point), None or NaN if unknown.
        Call before ``controller.step``, and send the frames before the command (lock-step
        keeps them in order that way).
        """
        if not self.enabled:
            return []
        now = t if self.platoon_clock is None else self.platoon_clock()
        state, leader = self._state, self._leader
        if state is not None and state is not self._fed_state:
            self._fed_state = state
            stamp = self._stamp(t, now, state.stamp)
            if stamp is not None:
                self.controller.cooperate(
                    stamp, predecessor_speed=state.speed, predecessor_accel=state.accel
                )
        relay = None
        if leader is not None:
            new = leader is not self._fed_leader
            self._fed_leader = leader
            stamp = self._stamp(t, now, leader.stamp, count=new)
            if stamp is not None:
                if new:
                    self.controller.cooperate(
                        stamp, leader_speed=leader.speed, leader_accel=leader.accel
                    )
                self.leader_age = t - stamp
                self.leader_hops = min(leader.hops + 1, MAX_HOPS)
                if self.leader_age <= self.relay_timeout:
                    relay = V2VLeader(
                        self.vehicle, leader.speed, leader.accel, leader.stamp, self.leader_hops
                    )
        distance = self._distance
        if distance is not None and distance is not self._fed_distance:
            self._fed_distance = distance
            stamp = self._stamp(t, now, distance.stamp)
            if stamp is not None:
                self.controller.cooperate(stamp, predecessor_distance=distance.distance_error)
        frames: list[V2VState | V2VLeader | V2VDistance] = []
        if speed is not None and math.isfinite(speed):
            accel = (speed - self._speed) / (t - self._speed_t) if t > self._speed_t else 0.0
            self._speed, self._speed_t = speed, t
            frames.append(V2VState(self.vehicle, speed, accel, stamp_ms(now)))
        else:
            self._speed = self._speed_t = math.nan
        if relay is not None:
            frames.append(relay)
        if self.distance_enabled:
            own = self.controller.distance_error  # NaN: that step did not compute one
            if math.isfinite(own) and self._previous_now < now:
                frames.append(V2VDistance(self.vehicle, own, stamp_ms(self._previous_now)))
                self.distance_sent += 1
            self._previous_now = now
        return frames

    def _stamp(self, t: float, now: float, wire: int, count: bool = True) -> float | None:
        """The controller-time stamp of a wire ``Stamp``; None (counted) if from the future."""
        age = stamp_age(now, wire)
        if age < -FUTURE_TOLERANCE:
            self.rejected += count
            return None
        return t - max(age, 0.0)


def _newer(stamp: int, than: int) -> bool:
    """Is wire ``stamp`` later than ``than`` (modulo the wire's wrap, within half of it)?"""
    delta = (stamp - than) % STAMP_MODULUS
    return 0 < delta < STAMP_MODULUS // 2
