"""The V2V channel of the road: periodic beacons, latency, bursty loss, clocks and relays.

```yaml
simulation:
  v2v:                 # used when the config has a cooperative: section (and by CACC, Ploeg)
    rate_hz: 10.0      # beacons per second of every vehicle, each with its own phase;
                       #   null: one message per control tick (the channel before issue 20)
    delay: 0.0         # s, constant part of a message's latency (sender's stamp -> receiver)
    jitter: 0.0        # s, latency = delay + U(0, jitter), drawn per message
    loss: 0.0          # mean share of the messages lost on a link, [0, 1)
    burst: null        # mean length of a loss burst [messages], Gilbert-Elliott; null: i.i.d.
    clock_offset: 0.0  # s, every vehicle's clock is off by U(-x, x); stamps are the sender's
    range: null        # m, radio range for the leader's beacon; beyond it the leader state is
                       #   relayed; null: every follower hears the leader directly
    hop_delay: 0.0     # s, a relay forwards a leader state this long after it received it
    lost_after: null   # s: from then on nothing is delivered (null = never)
    restored_at: null  # s: from then on messages flow again (null = never)
```

**Beacons.** Every vehicle j (0 = the leader) broadcasts one message at ``phase_j + m /
rate_hz``, m = 0, 1, ..., with its own phase drawn uniformly in ``[0, 1 / rate_hz)`` (ETSI EN
302 637-2 CAMs: 1-10 Hz, each station on its own generation times; Plexe's platooning beacons:
``beaconingInterval`` 0.1 s with a random start per vehicle). In the sampled simulator a beacon
goes out at the first control tick at or after its instant (at most one per tick) and carries
that tick's state: speed, acceleration (the backward difference of the speed over the tick, what
a speed sensor's derivative gives), the sender's broadcast value (the distance error to the
leader of ``cooperative.leader_distance_weight``, as computed in that tick; the Ploeg CACC's desired
acceleration), and the tick's time in the sender's clock as its stamp.

**Who hears what.** Follower j+1 takes vehicle j's beacon as its predecessor's message. Every
beacon also carries the newest leader state its sender holds (as the CAN node's ``V2VLeader``
frames do; not older than ``relay_timeout``, the cooperation timeout; the leader's beacon its
own state). Follower i takes the leader state from two beacons, the newer of the two: its
predecessor's (which it receives anyway), and the leader's own when i is within ``range`` of
the leader (``p_0 - p_i <= range``), else the beacon of the foremost vehicle within its range:
a geographic relay in a few long hops, each costing the relay's wait for its next beacon (up to
``1 / rate_hz``), one latency and ``hop_delay``. With ``range`` null the leader's beacon reaches
everyone (Plexe's platoons: every member hears the leader), the predecessor's copy is a second,
older path that bridges a loss burst on the leader's link. Why not a relay by every vehicle
only (one hop per vehicle)? At 10 Hz and 200 ms it ages the leader state by about 0.25 s per
vehicle, 37 s at the tail of 150: no platoon would use the leader's state like that; ETSI
GeoNetworking forwards over the farthest receiver for the same reason.

**Latency** ``delay + U(0, jitter)`` per message, from the sender's stamp to the receiver; a
message is usable at the first control tick at or after its arrival, never in the tick it was
sent. With jitter above the beacon period messages arrive out of order (the controllers keep
the newest stamp).

**Loss** per link (sender, receiver), per message: i.i.d. with probability ``loss``, or with
``burst`` by a Gilbert-Elliott chain (the simplified Gilbert model: the good state delivers, the
bad state loses) that steps once per message on that link, ``P(bad -> good) = 1 / burst`` and
``P(good -> bad) = loss / (burst (1 - loss))``: the long-run loss is ``loss`` and burst lengths
are geometric with mean ``burst`` (i.i.d. loss is the special case ``burst = 1 / (1 - loss)``).
The chains start in their stationary distribution. What rides in one beacon (the predecessor's
state, its distance error and its copy of the leader state) is lost or delivered together.

**Clocks.** Vehicle j's clock reads ``t + o_j``, ``o_j ~ U(-clock_offset, clock_offset)`` (the
leader's too), and it stamps its messages in it; a relayed leader state keeps the leader's
stamp. The receiver compares a stamp with its own clock, so it sees every age off by ``o_i -
o_j``: the stamps the simulator hands to follower i's controller (whose clock is the
simulation's t) are ``t_sent + o_j - o_i``.

**Outage.** While ``lost_after <= t < restored_at`` nothing is delivered (messages due then are
lost).

What changed with issue 20: before, every vehicle sent a message every control tick
(``rate_hz: null`` keeps that), the leader's state reached follower i through i - 1 radio hops
forwarded on reception, each adding ``hop_delay`` (now: directly within ``range``, else relayed
in beacons; ``hop_delay`` is a relay's processing time, unused while every follower hears the
leader), loss was i.i.d. per delivery of one message (now per link, i.i.d. or bursty), and there
was neither jitter nor clock offsets. ``delay``, ``loss``, ``lost_after`` and ``restored_at``
keep their meaning.

:class:`Radio` is the model, per message; :class:`PlantRadio` is the bus plants' use of it (the
CAN and the MAVLink plant route their frames through it); :class:`Channel` is the simulator's
vectorised use of it.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig

__all__ = [
    "KEYS",
    "Channel",
    "PlantRadio",
    "Radio",
    "V2VSpec",
    "add_v2v_arguments",
    "v2v_from_args",
    "v2v_spec",
]

DEFAULT_RATE_HZ = 10.0
_TOLERANCE = 1e-9  # s: a time this close to a tick counts as on it


@dataclass(frozen=True)
class V2VSpec:
    """The channel of ``simulation.v2v`` (module docstring); ``None`` / ``inf`` as in the YAML's
    ``null``. Invalid values raise ValueError (:func:`v2v_spec` names the YAML key instead)."""

    rate_hz: float | None = DEFAULT_RATE_HZ
    delay: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    burst: float | None = None
    clock_offset: float = 0.0
    range: float = math.inf
    hop_delay: float = 0.0
    lost_after: float = math.inf
    restored_at: float = math.inf

    def __post_init__(self) -> None:
        for key, reason in _problems(self):
            raise ValueError(f"{key}: {reason}")

    @property
    def summary(self) -> str:
        """One line: ``10 Hz; 200 ms + 0-50 ms; 20% loss (bursts of 3); ...`` (no commas: it
        goes into CSV cells)."""
        parts = ["every tick" if self.rate_hz is None else f"{self.rate_hz:g} Hz"]
        latency = f"{1000 * self.delay:g} ms"
        if self.jitter:
            latency += f" + 0-{1000 * self.jitter:g} ms"
        parts.append(latency)
        if self.loss:
            kind = "i.i.d." if self.burst is None else f"bursts of {self.burst:g}"
            parts.append(f"{100 * self.loss:g}% loss ({kind})")
        if self.clock_offset:
            parts.append(f"clocks +-{1000 * self.clock_offset:g} ms")
        if math.isfinite(self.range):
            parts.append(f"range {self.range:g} m")
            if self.hop_delay:
                parts.append(f"{1000 * self.hop_delay:g} ms per relay hop")
        if math.isfinite(self.lost_after):
            parts.append(f"lost {self.lost_after:g}-{self.restored_at:g} s")
        return "; ".join(parts)


KEYS = tuple(f.name for f in fields(V2VSpec))
_OPTIONAL = {"rate_hz": None, "burst": None, "range": math.inf}  # null in the YAML
_NEVER = ("lost_after", "restored_at")  # null: never


def _problems(spec: V2VSpec) -> list[tuple[str, str]]:
    """(key, reason) of every invalid value of ``spec``, in the order of KEYS."""
    problems = []
    for key in KEYS:
        value = getattr(spec, key)
        if value is None and key in _OPTIONAL:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append((key, f"must be a number, got {value!r}"))
            continue
        if value == math.inf and (key in _NEVER or key == "range"):  # the YAML's null
            continue
        if not math.isfinite(value):
            problems.append((key, f"must be finite, got {value!r}"))
        elif key in ("rate_hz", "range", "burst") and not value > 0:
            problems.append((key, f"must be > 0, got {value!r}"))
        elif value < 0:
            problems.append((key, f"must be >= 0, got {value!r}"))
    if problems:
        return problems
    if not spec.loss < 1.0:
        problems.append(("loss", f"must be < 1, got {spec.loss:g}"))
    elif spec.burst is not None:
        if spec.burst < 1.0:
            problems.append(("burst", f"must be >= 1 message, got {spec.burst:g}"))
        elif spec.loss and spec.loss / (spec.burst * (1.0 - spec.loss)) > 1.0:
            low = spec.loss / (1.0 - spec.loss)
            reason = (
                f"must be >= loss / (1 - loss) = {low:.4g}, got {spec.burst:g} (a {spec.loss:g} "
                "loss needs bursts that long on average: between two bursts at least one "
                "message gets through)"
            )
            problems.append(("burst", reason))
    if spec.restored_at < spec.lost_after:
        problems.append(("restored_at", f"must be >= lost_after = {spec.lost_after:g}"))
    return problems


def v2v_spec(config: PlatoonConfig, values: Any = None) -> V2VSpec:
    """Validate ``values`` (default: ``config.raw["simulation"]["v2v"]``) into a V2VSpec; a bad
    value is a ConfigError naming ``CONFIG: simulation.v2v.KEY`` and why."""
    if values is None:
        values = (config.raw.get("simulation") or {}).get("v2v") or {}

    def error(key: str, reason: str) -> ConfigError:
        return ConfigError(f"{config.source}: simulation.v2v{key}: {reason}")

    if not isinstance(values, dict):
        raise error("", f"must be a mapping, got {type(values).__name__}")
    unknown = sorted(set(values) - set(KEYS), key=str)
    if unknown:
        raise error(f".{unknown[0]}", f"unknown key (allowed: {', '.join(KEYS)})")
    given = {}
    for key in KEYS:
        if key not in values:
            continue
        value = values[key]
        if value is None:
            if key not in _OPTIONAL and key not in _NEVER:
                raise error(f".{key}", "must be a number, got null")
            value = _OPTIONAL.get(key, math.inf)
        elif isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        given[key] = value
    try:
        return V2VSpec(**given)
    except ValueError as exc:  # the first problem, as "key: reason"
        key, _, reason = str(exc).partition(": ")
        raise error(f".{key}", reason) from None


class Radio:
    """The air between the leader (vehicle 0) and ``vehicles`` followers: when each beacons,
    which message reaches whom when, and the clocks (module docstring). Per message, for the
    bus plants; :class:`Channel` uses it for the whole string at once.

    A plant routing V2V frames calls, each step at plant time ``t`` (period ``dt``):
    ``due(t, dt)`` (whose beacon goes out now), ``relays(positions)`` (whose beacon carries the
    leader state to each follower), then per message ``link(j, i, t)`` (its arrival time, None
    if lost; deliver it at the first step at or after that, and not in this one), shifting the
    sender's stamp by ``stamp_shift(j, i)``; nothing is delivered while ``outage(t)``.
    """

    def __init__(self, spec: V2VSpec, vehicles: int, rng: np.random.Generator) -> None:
        self.spec = spec
        self.vehicles = vehicles
        self.rng = rng
        m = vehicles + 1
        self.period = None if spec.rate_hz is None else 1.0 / spec.rate_hz
        self.phase = np.zeros(m) if self.period is None else rng.uniform(0.0, self.period, m)
        c = spec.clock_offset
        self.offset = rng.uniform(-c, c, m) if c else np.zeros(m)
        self.bursty = spec.burst is not None and spec.loss > 0
        if self.bursty:
            self.recover = 1.0 / spec.burst  # P(bad -> good) per message
            self.fail = spec.loss / (spec.burst * (1.0 - spec.loss))  # P(good -> bad)
            self.bad = rng.random((m, m)) < spec.loss  # per link (sender, receiver): stationary

    def due(self, t: float, dt: float) -> np.ndarray:
        """(N+1,) bool: whose beacon instant fell in ``(t - dt, t]`` (all: ``rate_hz`` null or
        above the tick rate)."""
        if self.period is None or self.period <= dt:
            return np.ones(self.vehicles + 1, dtype=bool)
        now = np.floor((t - self.phase) / self.period + _TOLERANCE)
        before = np.floor((t - dt - self.phase) / self.period + _TOLERANCE)
        return now > before

    def transmit(self, senders, receivers, t: float) -> np.ndarray:
        """Arrival times of one message per (sender, receiver) pair, sent at ``t``; NaN: lost.
        Steps each pair's Gilbert-Elliott chain once (a pair at most once per call)."""
        senders = np.asarray(senders, dtype=np.int64)
        receivers = np.asarray(receivers, dtype=np.int64)
        count = senders.size
        spec = self.spec
        if self.bursty:
            draw = self.rng.random(count)
            bad = self.bad[senders, receivers]
            bad = np.where(bad, draw >= self.recover, draw < self.fail)
            self.bad[senders, receivers] = bad
            lost = bad
        elif spec.loss:
            lost = self.rng.random(count) < spec.loss
        else:
            lost = np.zeros(count, dtype=bool)
        latency = spec.delay + (spec.jitter * self.rng.random(count) if spec.jitter else 0.0)
        return np.where(lost, np.nan, t + latency)

    def link(self, sender: int, receiver: int, t: float) -> float | None:
        """When the message ``sender`` sends at ``t`` reaches ``receiver``; None if lost."""
        if not (0 <= sender <= self.vehicles and 0 <= receiver <= self.vehicles):
            raise ValueError(f"vehicles are 0..{self.vehicles}, got {sender} -> {receiver}")
        arrival = float(self.transmit([sender], [receiver], t)[0])
        return None if math.isnan(arrival) else arrival

    def stamp_shift(self, sender, receiver):
        """``o_j - o_i``: add to a stamp of ``sender``'s clock to read it in ``receiver``'s."""
        return self.offset[sender] - self.offset[receiver]

    def outage(self, t: float) -> bool:
        return self.spec.lost_after <= t < self.spec.restored_at

    def relays(self, positions: np.ndarray) -> np.ndarray:
        """(N,) per follower i = 1..N: the vehicle whose beacon carries the leader state to it,
        0 (the leader) within ``range``, else the foremost vehicle within range (at most i-1)."""
        n = self.vehicles
        if math.isinf(self.spec.range):
            return np.zeros(n, dtype=np.int64)
        p = np.asarray(positions, dtype=float)
        first = np.searchsorted(-p, -(p[1:] + self.spec.range), side="left")
        return np.minimum(first, np.arange(n))


class PlantRadio:
    """A bus plant's emulated radios on a :class:`Radio`, stepping every ``dt`` s: each
    vehicle's newest frames since its last beacon, the messages in flight, the counts.

    Each step at plant time ``t``: :meth:`arrivals` (what is due now, to hand to the receivers),
    then, once the nodes' frames of this step are in (:meth:`hold`), for each sender of
    :meth:`due` its :meth:`take` (the frames of its beacon) :meth:`send` to each receiver: one
    link draw per receiver, delivered at the first step at or after the arrival and after this
    one. A message is a sequence of frames, lost or delivered whole; the counts are frames.
    """

    def __init__(self, radio: Radio, dt: float) -> None:
        self.radio = radio
        self.dt = dt
        self.delivered = 0  #: frames delivered
        self.lost = 0  #: frames lost: the link's loss, the outage, a receiver that is down
        self._held: dict[int, dict[Hashable, Any]] = {}
        self._flight: list[tuple[int, int, int, int, Sequence[Any]]] = []  # heap, by step
        self._order = itertools.count()  # keeps the sending order within a step

    def _step(self, t: float) -> int:
        return round(t / self.dt)

    def hold(self, sender: int, kind: Hashable, frame: Any) -> None:
        """``sender``'s radio keeps ``frame`` as its newest of ``kind`` for its next beacon."""
        self._held.setdefault(sender, {})[kind] = frame

    def take(self, sender: int) -> dict[Hashable, Any]:
        """The frames ``sender`` holds, by kind (emptied: a beacon sends each once)."""
        return self._held.pop(sender, {})

    def due(self, t: float) -> list[int]:
        """The vehicles whose beacon goes out in the step at ``t`` (0 = the leader)."""
        return np.flatnonzero(self.radio.due(t, self.dt)).tolist()

    def send(self, t: float, sender: int, receiver: int, message: Sequence[Any]) -> bool:
        """``message`` from ``sender`` to ``receiver`` at ``t``; False if its link lost it."""
        arrival = self.radio.link(sender, receiver, t)
        if arrival is None:
            self.lost += len(message)
            return False
        step = max(self._step(t) + 1, math.ceil(arrival / self.dt - _TOLERANCE))
        heapq.heappush(self._flight, (step, next(self._order), sender, receiver, message))
        return True

    def arrivals(
        self, t: float, reachable: Callable[[int], bool] | None = None
    ) -> list[tuple[int, int, Sequence[Any]]]:
        """``(sender, receiver, message)`` due at or before the step at ``t``, in sending order;
        none during the outage, none to a receiver that is not ``reachable`` (counted lost)."""
        step, flight, out = self._step(t), self._flight, []
        outage = self.radio.outage(t)
        while flight and flight[0][0] <= step:
            _, _, sender, receiver, message = heapq.heappop(flight)
            if outage or (reachable is not None and not reachable(receiver)):
                self.lost += len(message)
            else:
                self.delivered += len(message)
                out.append((sender, receiver, message))
        return out

    def stamp_shift(self, sender: int, receiver: int) -> float:
        """Seconds to add to a stamp of ``sender``'s clock to read it in ``receiver``'s."""
        return float(self.radio.stamp_shift(sender, receiver))


class Channel:
    """The simulator's V2V: :class:`Radio` for a whole string, tick by tick.

    Each tick ``k`` at time ``t``: :meth:`receive` (before the controllers step) returns what
    arrived, ``(leader, predecessor)``: ``(stamp, speed, accel)`` and ``(stamp, speed, accel,
    value)`` arrays of shape (N,), NaN where nothing arrived this tick (the controllers keep what
    they hold); stamps in the receiver's time base. Then :meth:`broadcast` (after the step) with
    the tick's speeds and positions of leader and followers (N+1,) and the values the vehicles
    broadcast (N+1,: the distance errors to the leader, the leader's 0); the beacons due now go
    out. ``relay_timeout``: a vehicle relays a leader state at most that old (its own clock).
    """

    def __init__(
        self,
        spec: V2VSpec,
        n: int,
        dt: float,
        rng: np.random.Generator,
        relay_timeout: float = math.inf,
    ) -> None:
        self.spec = spec
        self.n = n
        self.dt = dt
        self.radio = Radio(spec, n, rng)
        self.relay_timeout = relay_timeout
        self.depth = math.ceil((spec.delay + spec.jitter) / dt - _TOLERANCE) + 2
        self.hop_ticks = max(0, math.ceil(spec.hop_delay / dt - _TOLERANCE))
        # in flight, by arrival tick % depth; per receiver the newest (NaN stamp: nothing)
        self._predecessor = np.full((self.depth, 4, n), np.nan)  # wire stamp, speed, accel, value
        self._leader = np.full((self.depth, 3, n), np.nan)  # the leader's stamp, speed, accel
        self._relayable = np.full((self.hop_ticks + 1, 3, n), np.nan)  # after the hop delay
        self.held = np.full((3, n + 1), np.nan)  # the leader state each vehicle can relay
        self.previous: np.ndarray | None = None
        self.sent = 0  #: messages sent (one per link and beacon)
        self.delivered = 0  #: of which delivered to the controllers

    def receive(self, k: int, t: float):
        slot = k % self.depth
        predecessor = self._predecessor[slot].copy()
        leader = self._leader[slot].copy()
        self._predecessor[slot] = np.nan
        self._leader[slot] = np.nan
        if self.radio.outage(t):
            predecessor[:] = np.nan
            leader[:] = np.nan
        self.delivered += int(np.isfinite(predecessor[0]).sum() + np.isfinite(leader[0]).sum())
        hop = self._relayable
        hop[(k + self.hop_ticks) % len(hop)] = leader
        ready = hop[k % len(hop)]
        newer = np.isfinite(ready[0]) & ~(ready[0] <= self.held[0, 1:])
        self.held[:, 1:] = np.where(newer, ready, self.held[:, 1:])
        shift = self.radio.offset[1:]  # into each receiver's clock
        return (
            (leader[0] - shift, leader[1], leader[2]),
            (predecessor[0] - shift, predecessor[1], predecessor[2], predecessor[3]),
        )

    def broadcast(self, k: int, t: float, speeds, positions, values=None) -> None:
        speeds = np.array(speeds, dtype=float)
        accel = (
            np.zeros_like(speeds) if self.previous is None else (speeds - self.previous) / self.dt
        )
        self.previous = speeds
        due = self.radio.due(t, self.dt)
        if not due.any():
            return
        values = np.zeros_like(speeds) if values is None else np.asarray(values, dtype=float)
        wire = t + self.radio.offset
        senders = np.flatnonzero(due[:-1])  # vehicle j -> follower j + 1
        arrival = self.radio.transmit(senders, senders + 1, t)
        self.sent += senders.size
        self._queue(
            self._predecessor,
            senders,
            arrival,
            k,
            (wire[senders], speeds[senders], accel[senders], values[senders]),
        )
        self.held[:, 0] = wire[0], speeds[0], accel[0]  # the leader's own state
        with np.errstate(invalid="ignore"):  # NaN: holds nothing
            fresh = wire - self.held[0] <= self.relay_timeout
        fresh[0] = True
        carries = due & fresh  # beacons with a leader state in them
        # the leader state in the predecessor's beacon (the leader's own for follower 1)
        along = senders[carries[senders]]
        self._queue(self._leader, along, arrival[carries[senders]], k, tuple(self.held[:, along]))
        # and in the beacon of the relay within range when that is not the predecessor
        source = self.radio.relays(positions)  # follower index -> its relay
        receivers = np.flatnonzero(carries[source] & (source != np.arange(self.n)))
        if receivers.size:
            relay = source[receivers]
            times = self.radio.transmit(relay, receivers + 1, t)
            self.sent += receivers.size
            self._queue(self._leader, receivers, times, k, tuple(self.held[:, relay]))

    def _queue(self, buffer, index, arrival, k: int, values) -> None:
        """Messages to followers ``index + 1`` arriving at ``arrival`` (NaN: lost)."""
        ok = np.isfinite(arrival)
        if not ok.any():
            return
        index, arrival = index[ok], arrival[ok]
        ticks = np.maximum(k + 1, np.ceil(arrival / self.dt - _TOLERANCE).astype(np.int64))
        slots = ticks % self.depth
        stamps = values[0][ok]
        newer = ~(stamps <= buffer[slots, 0, index])  # NaN there: nothing yet
        slots, index = slots[newer], index[newer]
        for row, value in enumerate(values):
            buffer[slots, row, index] = value[ok][newer]


def add_v2v_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--v2v-rate``, ``--v2v-delay``, ... : one option per ``simulation.v2v`` key."""
    options = (
        ("--v2v-rate", "rate_hz", "beacons per second per vehicle (0: every control tick)"),
        ("--v2v-delay", "delay", "constant latency of a V2V message [s]"),
        ("--v2v-jitter", "jitter", "latency jitter: + U(0, JITTER) per message [s]"),
        ("--v2v-loss", "loss", "mean share of V2V messages lost per link"),
        ("--v2v-burst", "burst", "mean loss burst [messages] (Gilbert-Elliott; 0: i.i.d.)"),
        ("--v2v-clock-offset", "clock_offset", "vehicle clocks off by U(-X, X) [s]"),
        ("--v2v-range", "range", "radio range of the leader's beacon [m] (0: unlimited)"),
        ("--v2v-hop-delay", "hop_delay", "a relay's processing time per hop [s]"),
        ("--v2v-drop-at", "lost_after", "V2V lost from this time on [s]"),
        ("--v2v-restore-at", "restored_at", "V2V back from this time on [s]"),
    )
    for flag, key, text in options:
        parser.add_argument(flag, dest=f"v2v_{key}", type=float, default=None, help=text)


def v2v_from_args(config: PlatoonConfig, args: argparse.Namespace) -> V2VSpec:
    """The config's ``simulation.v2v`` with the ``--v2v-*`` options on top (validated alike;
    0 for ``--v2v-rate``, ``--v2v-burst`` and ``--v2v-range`` means the YAML's null)."""
    values = dict((config.raw.get("simulation") or {}).get("v2v") or {})
    for key in KEYS:
        value = getattr(args, f"v2v_{key}", None)
        if value is not None:
            values[key] = None if (key in _OPTIONAL and value == 0) else value
    return v2v_spec(config, values)
