"""The V2V estimate: what a vehicle knows of its leader and predecessor, and the feed-forward
it gives each tick (not in the paper; the CACC literature's terms, ``docs/controller.md``).

Like ArduPilot's ``AP_Follow`` estimator, :class:`V2VEstimate` owns the incoming messages
(:meth:`~V2VEstimate.receive`), their ages, their projection to now (the leader's speed
extrapolated with its acceleration) and their timeout; :meth:`~V2VEstimate.update` gives the
tick's speed feed-forward ``v_ff`` (for v_d), acceleration feed-forward ``a_ff`` (for the
output) and, with ``Cooperation.leader_distance_weight``, the predecessor's distance error to
the leader brought to now (``distance``) by the vehicle's distance odometer ``W = integral (v_0
- v_i) dt - gap_i``: its change since ``t_s`` is how much the predecessor's distance error to
the leader changed since then (its rate is ``v_0 - v_{i-1}``, and ``v_{i-1} = v_i + d gap /
dt``), so a value ``E(t_s)`` received by V2V is brought to now as ``E(t_s) + W(t) - W(t_s)``
and the message's age does not enter the gap loop. W is kept per tick for ODOMETRY_TICKS in a
ring. What replaces lost information is the fallback strategy: :class:`HoldFallback` or
:class:`RangeRateFallback`.

The ``...Array`` twins serve a whole platoon (``xp`` = numpy); tests/test_stages.py holds each
pair equal.
"""

from __future__ import annotations

import math
from typing import Any

from ppc_embedded.law import cooperative_feedforward, extrapolated_speed, low_pass
from ppc_embedded.parameters import Cooperation
from ppc_embedded.stages.degraded import NOMINAL, DegradedMode, DegradedModeArray
from ppc_embedded.status import TIMEOUT, V2V_LOST

__all__ = [
    "ODOMETRY_TICKS",
    "HoldFallback",
    "HoldFallbackArray",
    "RangeRateFallback",
    "RangeRateFallbackArray",
    "V2VEstimate",
    "V2VEstimateArray",
]

_INF = math.inf
ODOMETRY_TICKS = 1024  #: ticks of odometer readings kept to bring a received distance error to now


class HoldFallback:
    """``fallback: hold``: while V2V is lost the speed feed-forward keeps its last value, the
    acceleration term is 0 and the degraded mode (``mode``, a
    :class:`~ppc_embedded.stages.degraded.DegradedMode`) widens the funnel."""

    __slots__ = ("mode",)
    holds = True  #: keep v_ff and drop a_ff while lost, and degrade
    observes_gaps = False

    def __init__(self, recovery_time: float, settle_error: float, fallback_filter: float) -> None:
        self.mode = DegradedMode(recovery_time, settle_error, fallback_filter)

    def reset(self) -> None:
        self.mode.reset()

    def observe(self, t: float, gap: float) -> None:
        pass

    def predecessor_speed(self, previous: float, dt: float, speed: float, speed_flags: int):
        return 0.0  # unused: the feed-forward holds


class RangeRateFallback:
    """``fallback: range_rate``: a lost predecessor speed is own speed + the range rate
    (low-passed with ``range_rate_filter``), itself low-passed from the last value used with
    ``fallback_filter``; without an own speed (timed out; kinematic mode) the estimate holds.
    Predecessor-only following: string-unstable for long strings (docs/large-platoons.md)."""

    __slots__ = ("range_rate_filter", "estimate_filter", "range_rate", "last_gap", "last_t")
    holds = False
    observes_gaps = True
    mode = None  #: no degraded mode

    def __init__(self, range_rate_filter: float, estimate_filter: float) -> None:
        self.range_rate_filter = range_rate_filter
        self.estimate_filter = estimate_filter
        self.reset()

    def reset(self) -> None:
        self.range_rate = 0.0
        self.last_gap = math.nan
        self.last_t = -_INF

    def observe(self, t: float, gap: float) -> None:
        """A fresh gap sample: the range rate since the previous fresh one."""
        gap_dt = t - self.last_t
        if gap_dt > 0.0 and self.last_gap == self.last_gap:
            rate = (gap - self.last_gap) / gap_dt
            self.range_rate = low_pass(self.range_rate, rate, gap_dt, self.range_rate_filter)
        self.last_gap = gap
        self.last_t = t

    def predecessor_speed(self, previous: float, dt: float, speed: float, speed_flags: int):
        if not speed_flags & TIMEOUT and dt < _INF:
            return low_pass(previous, speed + self.range_rate, dt, self.estimate_filter)
        return previous


def fallback_for(cooperation: Cooperation, settle_error: float) -> HoldFallback | RangeRateFallback:
    """The strategy of ``cooperation.fallback``; ``settle_error``: the front funnel's rho_inf."""
    co = cooperation
    if co.fallback == "range_rate":
        return RangeRateFallback(co.range_rate_filter, co.fallback_filter)
    return HoldFallback(co.recovery_time, settle_error, co.fallback_filter)


class V2VEstimate:
    """The V2V state of one follower (:class:`~ppc_embedded.parameters.Cooperation`)."""

    __slots__ = (
        # parameters
        "timeout",
        "extrapolate",
        "max_speed",
        "max_accel",
        "leader_speed_weight",
        "predecessor_speed_weight",
        "leader_accel_gain",
        "predecessor_accel_gain",
        "needs_leader",
        "needs_predecessor",
        "uses_predecessor",
        "relays",
        "distance_weight",
        "distance_limit",
        "fallback",
        "fallback_kp",
        "holds",
        "mode",
        # the distance odometer W and its ring of past readings
        "odometer",
        "odometer_gap",
        "odometer_times",
        "odometer_readings",
        "odometer_head",
        # the messages received
        "leader_speed",
        "leader_accel",
        "leader_stamp",
        "predecessor_speed",
        "predecessor_accel",
        "predecessor_stamp",
        "received_distance",
        "distance_stamp",
        "distance_anchor",
        "received_accel_ff",
        "rejected",
        # this tick's estimate
        "predecessor_estimate",
        "blend_time",
        "updated",
        "was_fresh",
        "raw_v_ff",
        "v_ff_slope",
        "v_ff_offset",
        "v_ff",
        "a_ff",
        "distance",
        "distance_term",
        "distance_error",
        "funnel_error",
        "degraded",
        "switch",
    )

    def __init__(self, cooperation: Cooperation, max_speed: float, settle_error: float) -> None:
        """``settle_error``: the front funnel's rho_inf (the degraded mode re-engages the
        nominal funnels once the gap error is within it)."""
        co = cooperation
        self.timeout = co.timeout
        self.extrapolate = 1.0 if co.extrapolate else 0.0
        self.max_speed = max_speed
        self.max_accel = co.max_accel
        self.leader_speed_weight = co.leader_speed_weight
        self.predecessor_speed_weight = co.predecessor_speed_weight
        self.leader_accel_gain = co.leader_accel_gain
        self.predecessor_accel_gain = co.predecessor_accel_gain
        self.needs_leader = co.needs_leader
        self.needs_predecessor = co.needs_predecessor
        self.fallback = fallback_for(co, settle_error)
        self.fallback_kp = co.fallback_kp
        self.holds = self.fallback.holds
        self.mode = self.fallback.mode
        # the predecessor's state is read by its feed-forward terms, and by a fallback that
        # does not hold (it replaces a lost leader speed with the predecessor's)
        self.uses_predecessor = co.needs_predecessor or not self.holds
        self.relays = co.needs_distance
        self.distance_weight = co.leader_distance_weight
        self.distance_limit = co.max_distance_error
        self.blend_time = co.blend_time
        self.odometer_times = [-_INF] * ODOMETRY_TICKS
        self.odometer_readings = [0.0] * ODOMETRY_TICKS
        self.reset()

    def reset(self) -> None:
        self.leader_speed = self.leader_accel = 0.0
        self.predecessor_speed = self.predecessor_accel = 0.0
        self.leader_stamp = self.predecessor_stamp = self.distance_stamp = -_INF
        self.received_distance = self.distance_anchor = 0.0
        self.received_accel_ff = 0.0
        self.rejected = 0
        self.predecessor_estimate = 0.0
        self.updated = self.was_fresh = False
        self.raw_v_ff = self.v_ff_slope = self.v_ff_offset = 0.0
        self.v_ff = self.a_ff = self.distance = self.distance_term = self.funnel_error = 0.0
        self.distance_error = math.nan  # what to broadcast: NaN until an update computes it
        self.degraded = False
        self.switch = 0
        self.fallback.reset()
        self.odometer = 0.0
        self.odometer_gap = math.nan
        for k in range(ODOMETRY_TICKS):
            self.odometer_times[k] = -_INF
            self.odometer_readings[k] = 0.0
        self.odometer_head = 0

    def odometer_at(self, stamp: float) -> float:
        """W of the newest kept tick at or before ``stamp`` (the oldest kept, if none)."""
        times = self.odometer_times
        k = self.odometer_head
        for _ in range(ODOMETRY_TICKS - 1):
            if times[k] <= stamp:
                return self.odometer_readings[k]
            previous = (k - 1) % ODOMETRY_TICKS
            if times[previous] == -_INF:  # k is the oldest tick kept
                break
            k = previous
        return self.odometer_readings[k]  # the oldest kept (also once the ring has wrapped)

    def receive(
        self,
        stamp: float,
        leader_speed: float = math.nan,
        leader_accel: float = math.nan,
        predecessor_speed: float = math.nan,
        predecessor_accel: float = math.nan,
        predecessor_distance: float = math.nan,
    ) -> None:
        """Store a message valid at ``stamp`` (NaN: not in it); see
        :meth:`VehicleController.cooperate <ppc_embedded.VehicleController.cooperate>`."""
        try:
            usable = -_INF < stamp < _INF
        except TypeError:
            usable = False
        stored = False
        given = False
        max_speed = self.max_speed
        max_accel = self.max_accel
        try:
            if leader_speed == leader_speed:
                given = True
                if (
                    usable
                    and stamp >= self.leader_stamp
                    and -max_speed <= leader_speed <= max_speed
                ):
                    self.leader_speed = leader_speed
                    self.leader_accel = (
                        leader_accel if -max_accel <= leader_accel <= max_accel else 0.0
                    )
                    self.leader_stamp = stamp
                    stored = self.updated = True
            if predecessor_speed == predecessor_speed:
                given = True
                if (
                    usable
                    and stamp >= self.predecessor_stamp
                    and -max_speed <= predecessor_speed <= max_speed
                ):
                    self.predecessor_speed = predecessor_speed
                    self.predecessor_accel = (
                        predecessor_accel if -max_accel <= predecessor_accel <= max_accel else 0.0
                    )
                    self.predecessor_stamp = stamp
                    stored = self.updated = True
            if predecessor_distance == predecessor_distance:
                given = True
                if usable and stamp >= self.distance_stamp and -_INF < predecessor_distance < _INF:
                    self.received_distance = predecessor_distance
                    self.distance_stamp = stamp
                    self.distance_anchor = self.odometer_at(stamp)
                    stored = True
        except TypeError:
            given = True
            stored = False
        if stored:  # the acceleration feed-forward of the stored messages, used while fresh
            self.received_accel_ff = cooperative_feedforward(
                self.leader_accel,
                self.predecessor_accel,
                self.leader_accel_gain,
                self.predecessor_accel_gain,
            )
        elif given or not usable:
            self.rejected += 1

    def update(
        self,
        t: float,
        dt: float,
        front_gap: float,
        fresh_gap: bool,
        speed: float,
        speed_flags: int,
        gap_error: float,
    ) -> int:
        """This tick's estimate; returns ``V2V_LOST`` if information the design needs is
        missing or older than the timeout.

        Sets ``v_ff``, ``a_ff``, the relay's ``distance`` (the predecessor's distance error to
        the leader brought to now, 0 when lost), ``distance_term`` (its clamped, weighted
        share), ``distance_error`` (``gap_error + distance``: what to broadcast),
        ``funnel_error`` (what the front funnel acts on: ``gap_error + distance_term``, the gap
        error alone while degraded) and, with the hold fallback, ``degraded`` and ``switch``
        (:class:`~ppc_embedded.stages.degraded.DegradedMode`'s bits).

        ``speed``: own speed (held while invalid); ``speed_flags``: the input guard's flags of
        it (with ``INPUT_TIMEOUT`` there is no speed: kinematic mode, where it is optional);
        information stamped more than the timeout ahead of ``t`` is discarded (clock skew).
        """
        flags = 0
        timeout = self.timeout
        skew = -timeout  # an age below it: stamped in the future (clock skew)
        if self.uses_predecessor:  # hold without predecessor terms: its state changes nothing
            fallback = self.fallback
            if fresh_gap and fallback.observes_gaps:
                fallback.observe(t, front_gap)
            age = t - self.predecessor_stamp
            if age < skew:  # stamped in the future (clock skew): discard, or it blocks others
                self.predecessor_stamp = -_INF
            if skew <= age <= timeout:
                predecessor = self.predecessor_speed
                predecessor_accel = self.predecessor_accel
            else:
                if self.needs_predecessor:
                    flags = V2V_LOST
                predecessor_accel = 0.0
                predecessor = fallback.predecessor_speed(
                    self.predecessor_estimate, dt, speed, speed_flags
                )
            self.predecessor_estimate = predecessor
        else:
            predecessor = predecessor_accel = 0.0
        age = t - self.leader_stamp
        if age < skew:
            self.leader_stamp = -_INF
        if skew <= age <= timeout:
            leader = extrapolated_speed(
                self.leader_speed, self.leader_accel, age if age > 0.0 else 0.0, self.extrapolate
            )
            leader_accel = self.leader_accel
            odometry_leader = leader
        else:
            if self.needs_leader:
                flags = V2V_LOST
            leader = predecessor
            leader_accel = 0.0
            odometry_leader = math.nan  # the distance is lost then anyway (needs_leader)
        if self.relays:  # W += (v_0 - v_i) dt - (gap change); leader lost: the gap change only
            odometer = self.odometer
            if self.odometer_gap == self.odometer_gap:  # none on the first tick that gets here
                if odometry_leader == odometry_leader:
                    odometer += (odometry_leader - speed) * dt
                odometer -= front_gap - self.odometer_gap
                self.odometer = odometer
            self.odometer_gap = front_gap
            head = self.odometer_head + 1
            if head == ODOMETRY_TICKS:
                head = 0
            self.odometer_head = head
            self.odometer_times[head] = t
            self.odometer_readings[head] = odometer
            if speed_flags & TIMEOUT:  # kinematic mode: no own speed, no odometry
                flags = V2V_LOST
            age = t - self.distance_stamp
            if age < skew:
                self.distance_stamp = -_INF
            if not skew <= age <= timeout:
                flags = V2V_LOST
            if flags:
                self.distance = self.distance_term = 0.0
            else:
                distance = odometer - self.distance_anchor + self.received_distance
                self.distance = distance
                limit = self.distance_limit
                if distance > limit:
                    distance = limit
                elif distance < -limit:
                    distance = -limit
                self.distance_term = self.distance_weight * distance
            self.distance_error = gap_error + self.distance  # lost: the gap error alone
        if self.holds:
            mode = self.mode
            self.switch = 0
            if flags or mode.mode or mode.offset:  # nominal and fresh: nothing changes
                self.switch = mode.update(t, dt, flags != 0, gap_error)
                self.degraded = mode.mode != NOMINAL
            # degraded: the gap alone, until the nominal funnels re-engage
            self.funnel_error = gap_error if self.degraded else gap_error + self.distance_term
            if flags:
                self.a_ff = self.v_ff_offset = 0.0  # v_ff holds its last value
                self.updated = self.was_fresh = False
                return flags
            self.a_ff = self.received_accel_ff  # all it needs is fresh: the stored messages'
        else:
            self.funnel_error = gap_error + self.distance_term
            self.a_ff = cooperative_feedforward(
                leader_accel, predecessor_accel, self.leader_accel_gain, self.predecessor_accel_gain
            )
        v_ff = cooperative_feedforward(
            leader, predecessor, self.leader_speed_weight, self.predecessor_speed_weight
        )
        if self.blend_time:  # a new message's change of v_ff fades in, from where it was
            offset = self.v_ff_offset
            if offset:
                offset = low_pass(offset, 0.0, dt, self.blend_time)
            if self.updated and self.was_fresh:
                offset += self.raw_v_ff + self.v_ff_slope * dt - v_ff
            self.v_ff_offset = offset
            self.raw_v_ff = v_ff
            self.v_ff_slope = self.leader_speed_weight * self.extrapolate * leader_accel
            v_ff += offset
        self.updated = False
        self.was_fresh = not flags
        self.v_ff = v_ff
        return flags

    def desired_speed(self, term: float, kp: float, previous: float) -> float:
        """v_d from the position funnels' ``term``: ``kp term + v_ff`` (``fallback_kp``
        while degraded); at a switch of the law (``BLEND``) v_d goes on from ``previous``, the
        last tick's v_d, with the degraded mode's offset fading out."""
        v_d = term * (self.fallback_kp if self.degraded else kp) + self.v_ff
        mode = self.mode
        if mode is not None:
            if self.switch:
                mode.offset = previous - v_d
            v_d += mode.offset
        return v_d


# --- the vectorised twins ---------------------------------------------------------------------


class HoldFallbackArray:
    holds = True
    observes_gaps = False

    def __init__(self, xp: Any, n: int, cooperation: Cooperation, settle_error: Any) -> None:
        self.xp, self.n = xp, n
        co = cooperation
        self.mode = DegradedModeArray(xp, co.recovery_time, settle_error, co.fallback_filter, n)

    def reset(self) -> None:
        self.mode.reset()

    def predecessor_speed(self, previous: Any, dt: float, speeds: Any) -> Any:
        return self.xp.zeros(self.n)


class RangeRateFallbackArray:
    holds = False
    observes_gaps = True
    mode = None

    def __init__(self, xp: Any, n: int, range_rate_filter: float, estimate_filter: float):
        self.xp, self.n = xp, n
        self.range_rate_filter, self.estimate_filter = range_rate_filter, estimate_filter
        self.reset()

    def reset(self) -> None:
        self.range_rate = self.xp.zeros(self.n)
        self.last_gap = None
        self.last_t = -_INF

    def observe(self, t: float, gaps: Any) -> None:
        gap_dt = t - self.last_t
        if gap_dt > 0.0 and self.last_gap is not None:
            rate = (gaps - self.last_gap) / gap_dt
            self.range_rate = low_pass(self.range_rate, rate, gap_dt, self.range_rate_filter)
        self.last_gap = self.xp.array(gaps, dtype=float)
        self.last_t = t

    def predecessor_speed(self, previous: Any, dt: float, speeds: Any) -> Any:
        if dt < _INF:
            return low_pass(previous, speeds + self.range_rate, dt, self.estimate_filter)
        return previous


class V2VEstimateArray:
    """:class:`V2VEstimate` for N vehicles (``xp`` = numpy); inputs are always valid here (the
    simulator's batch path), so ``update`` takes no input flags; it returns the V2V_LOST mask."""

    def __init__(
        self, xp: Any, cooperation: Cooperation, max_speed: float, settle_error: Any, n: int
    ) -> None:
        co = cooperation
        self.xp, self.co, self.n, self.max_speed = xp, co, n, max_speed
        self.extrapolate = 1.0 if co.extrapolate else 0.0
        if co.fallback == "range_rate":
            self.fallback: Any = RangeRateFallbackArray(
                xp, n, co.range_rate_filter, co.fallback_filter
            )
        else:
            self.fallback = HoldFallbackArray(xp, n, co, settle_error)
        self.mode = self.fallback.mode
        self.uses_predecessor = co.needs_predecessor or not self.fallback.holds
        self.reset()

    def reset(self) -> None:
        xp, n = self.xp, self.n
        self.leader_speed, self.leader_accel = xp.zeros(n), xp.zeros(n)
        self.predecessor_speed, self.predecessor_accel = xp.zeros(n), xp.zeros(n)
        self.leader_stamp, self.predecessor_stamp = xp.full(n, -_INF), xp.full(n, -_INF)
        self.received_distance, self.distance_anchor = xp.zeros(n), xp.zeros(n)
        self.distance_stamp = xp.full(n, -_INF)
        self.received_accel_ff = xp.zeros(n)
        self.predecessor_estimate = xp.zeros(n)
        self.v_ff, self.a_ff = xp.zeros(n), xp.zeros(n)
        self.distance, self.distance_term = xp.zeros(n), xp.zeros(n)
        self.distance_error, self.funnel_error = xp.zeros(n), xp.zeros(n)
        self.updated, self.was_fresh = xp.zeros(n, dtype=bool), xp.zeros(n, dtype=bool)
        self.raw_v_ff, self.v_ff_slope, self.v_ff_offset = xp.zeros(n), xp.zeros(n), xp.zeros(n)
        self.degraded = None  # hold: where the wide funnel is on
        self.switch = xp.zeros(n, dtype=xp.int64)
        self.fallback.reset()
        self.odometer, self.odometer_gap = xp.zeros(n), xp.zeros(n)
        self.odometer_times = xp.full(ODOMETRY_TICKS, -_INF)  # one ring of stamps
        self.odometer_readings = xp.zeros((ODOMETRY_TICKS, n))  # a column per vehicle
        self.odometer_head = 0

    def odometer_at(self, stamps: Any, columns: Any) -> Any:
        """W of vehicles ``columns`` at their ``stamps`` (as :meth:`V2VEstimate.odometer_at`)."""
        xp = self.xp
        order = (self.odometer_head + 1 + xp.arange(ODOMETRY_TICKS)) % ODOMETRY_TICKS
        kept = xp.searchsorted(self.odometer_times[order], stamps, side="right") - 1
        return self.odometer_readings[order[xp.maximum(kept, 0)], columns]

    def receive(
        self,
        stamp: Any,
        leader_speed: Any = math.nan,
        leader_accel: Any = math.nan,
        predecessor_speed: Any = math.nan,
        predecessor_accel: Any = math.nan,
        predecessor_distance: Any = math.nan,
    ) -> None:
        """:meth:`V2VEstimate.receive` per vehicle (scalars broadcast to (N,); rejected
        messages are not counted here)."""
        xp, n, co = self.xp, self.n, self.co
        stamp = xp.broadcast_to(xp.asarray(stamp, dtype=float), (n,))
        usable = xp.isfinite(stamp)
        for speed, accel, role in (
            (leader_speed, leader_accel, "leader"),
            (predecessor_speed, predecessor_accel, "predecessor"),
        ):
            speed = xp.broadcast_to(xp.asarray(speed, dtype=float), (n,))
            accel = xp.broadcast_to(xp.asarray(accel, dtype=float), (n,))
            stored_speed = getattr(self, f"{role}_speed")
            stored_stamp = getattr(self, f"{role}_stamp")
            take = usable & (stamp >= stored_stamp) & (xp.abs(speed) <= self.max_speed)
            stored_speed[take] = speed[take]
            self.updated |= take
            good_accel = xp.where(xp.abs(accel) <= co.max_accel, accel, 0.0)
            getattr(self, f"{role}_accel")[take] = good_accel[take]
            stored_stamp[take] = stamp[take]
        distance = xp.broadcast_to(xp.asarray(predecessor_distance, dtype=float), (n,))
        take = usable & (stamp >= self.distance_stamp) & xp.isfinite(distance)
        if take.any():
            self.received_distance[take] = distance[take]
            self.distance_stamp[take] = stamp[take]
            self.distance_anchor[take] = self.odometer_at(stamp[take], xp.flatnonzero(take))
        # the stored accelerations changed only where taken: the same as the scalar's update
        gains = co.leader_accel_gain, co.predecessor_accel_gain
        self.received_accel_ff = cooperative_feedforward(
            self.leader_accel, self.predecessor_accel, *gains
        )

    def update(self, t: float, dt: float, gaps: Any, speeds: Any, gap_errors: Any) -> Any:
        xp, co = self.xp, self.co
        timeout = co.timeout
        lost = xp.zeros(self.n, dtype=bool)
        fallback = self.fallback
        if self.uses_predecessor:
            if fallback.observes_gaps:
                fallback.observe(t, gaps)
            age = t - self.predecessor_stamp
            self.predecessor_stamp[age < -timeout] = -_INF
            fresh = (-timeout <= age) & (age <= timeout)
            if co.needs_predecessor:
                lost |= ~fresh
            estimate = fallback.predecessor_speed(self.predecessor_estimate, dt, speeds)
            predecessor = xp.where(fresh, self.predecessor_speed, estimate)
            predecessor_accel = xp.where(fresh, self.predecessor_accel, 0.0)
            self.predecessor_estimate = predecessor
        else:
            predecessor = predecessor_accel = 0.0
        age = t - self.leader_stamp
        self.leader_stamp[age < -timeout] = -_INF
        fresh = (-timeout <= age) & (age <= timeout)
        if co.needs_leader:
            lost |= ~fresh
        leader = xp.where(
            fresh,
            extrapolated_speed(
                self.leader_speed, self.leader_accel, xp.clip(age, 0.0, timeout), self.extrapolate
            ),
            predecessor,
        )
        leader_accel = xp.where(fresh, self.leader_accel, 0.0)
        if co.needs_distance:
            if dt < _INF:
                change = xp.where(fresh, leader - speeds, 0.0) * dt
                self.odometer = self.odometer + change - (gaps - self.odometer_gap)
            self.odometer_gap = xp.array(gaps, dtype=float)
            self.odometer_head = (self.odometer_head + 1) % ODOMETRY_TICKS
            self.odometer_times[self.odometer_head] = t
            self.odometer_readings[self.odometer_head] = self.odometer
            age = t - self.distance_stamp
            self.distance_stamp[age < -timeout] = -_INF
            lost |= ~((-timeout <= age) & (age <= timeout))
            distance = self.odometer - self.distance_anchor + self.received_distance
            self.distance = xp.where(lost, 0.0, distance)
            limit = co.max_distance_error
            self.distance_term = co.leader_distance_weight * xp.clip(self.distance, -limit, limit)
            self.distance_error = gap_errors + self.distance
        v_ff = cooperative_feedforward(
            leader, predecessor, co.leader_speed_weight, co.predecessor_speed_weight
        )
        if fallback.holds:
            self.switch = self.mode.update(t, dt, lost, gap_errors)
            self.degraded = self.mode.mode != NOMINAL
            self.funnel_error = gap_errors + xp.where(self.degraded, 0.0, self.distance_term)
        else:
            self.funnel_error = gap_errors + self.distance_term
        if co.blend_time:  # as the scalar's: a new message's change of v_ff fades in
            offset = self.v_ff_offset
            if dt < _INF:
                offset = low_pass(offset, 0.0, dt, co.blend_time)
                jump = self.updated & self.was_fresh
                offset = xp.where(
                    jump, offset + (self.raw_v_ff + self.v_ff_slope * dt - v_ff), offset
                )
            if fallback.holds:
                offset = xp.where(lost, 0.0, offset)
            self.v_ff_offset = offset
            self.raw_v_ff = v_ff
            self.v_ff_slope = co.leader_speed_weight * self.extrapolate * leader_accel
            v_ff = v_ff + offset
        self.updated = xp.zeros(self.n, dtype=bool)
        self.was_fresh = ~lost
        if fallback.holds:
            self.a_ff = xp.where(lost, 0.0, self.received_accel_ff)
            self.v_ff = xp.where(lost, self.v_ff, v_ff)
        else:
            self.a_ff = cooperative_feedforward(
                leader_accel, predecessor_accel, co.leader_accel_gain, co.predecessor_accel_gain
            )
            self.v_ff = v_ff
        return lost

    def desired_speed(self, term: Any, kp: Any, previous: Any) -> Any:
        """:meth:`V2VEstimate.desired_speed` per vehicle."""
        xp = self.xp
        if self.degraded is not None:
            kp = xp.where(self.degraded, self.co.fallback_kp, kp)
        v_d = kp * term + self.v_ff
        mode = self.mode
        if mode is not None:
            mode.offset = xp.where(self.switch != 0, previous - v_d, mode.offset)
            v_d = v_d + mode.offset
        return v_d
