"""The simulated V2V channel: every vehicle's broadcast state, delayed, lost and relayed.

```yaml
simulation:
  v2v:                 # used when the config has a ``cooperative:`` section
    delay: 0.0         # s, latency of one message (rounded up to ticks, at least one tick)
    hop_delay: 0.0     # s, added per relay hop to the leader's state (forward on reception)
    loss: 0.0          # probability that one delivery is lost, [0, 1)
    lost_after: null   # s: from then on every message is lost (null = never)
    restored_at: null  # s: from then on messages flow again (null = never)
```

Each tick, vehicle j broadcasts its speed and acceleration (the backward difference of its
speed over the tick, what a speed sensor's derivative gives) stamped with the tick's time, and
relays the newest leader state it holds with its hop count. Follower i receives

* its predecessor's state with latency ``delay``;
* the leader's state after i hops: latency ``delay + (i - 1) * hop_delay``, so the tail of a
  150-vehicle string sees the oldest leader information.

With ``cooperative.leader_distance`` the predecessor's message also carries its distance error
to the leader as it computed it at the sending tick (``VehicleController.distance_error``, the
leader's is 0), delivered and lost with the rest of that message: each vehicle recomputes it
from its own gap and what it received, so the chain's information is one message older per
vehicle (the receivers bring it to now with their odometry).

Both are rounded up to whole control ticks (a message sent at tick k is used at tick k + 1 at
the earliest). Each delivery is lost with probability ``loss``, independently per receiver and
tick; a lost delivery leaves the receiver with what it had, which then ages. Simplification:
loss is drawn per end-to-end delivery of the leader state, not compounded per hop (relays
rebroadcast the newest state they hold every tick, so one lost hop delays, not breaks, the
chain). During an outage (``lost_after`` <= t < ``restored_at``) nothing is delivered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig

__all__ = ["Channel", "V2VSpec", "v2v_spec"]

KEYS = ("delay", "hop_delay", "loss", "lost_after", "restored_at")


@dataclass(frozen=True)
class V2VSpec:
    delay: float = 0.0
    hop_delay: float = 0.0
    loss: float = 0.0
    lost_after: float = math.inf
    restored_at: float = math.inf


def v2v_spec(config: PlatoonConfig, values: Any = None) -> V2VSpec:
    """Validate ``values`` (default: ``config.raw["simulation"]["v2v"]``) into a V2VSpec."""
    if values is None:
        values = (config.raw.get("simulation") or {}).get("v2v") or {}

    def error(key: str, reason: str) -> ConfigError:
        return ConfigError(f"{config.source}: simulation.v2v{key}: {reason}")

    if not isinstance(values, dict):
        raise error("", f"must be a mapping, got {type(values).__name__}")
    unknown = sorted(set(values) - set(KEYS), key=str)
    if unknown:
        raise error(f".{unknown[0]}", f"unknown key (allowed: {', '.join(KEYS)})")
    out = {}
    for key in KEYS:
        value = values.get(key)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f".{key}", f"must be a number, got {value!r}")
        if not (math.isfinite(value) and value >= 0):
            raise error(f".{key}", f"must be finite and >= 0, got {value!r}")
        out[key] = float(value)
    if not out.get("loss", 0.0) < 1.0:
        raise error(".loss", f"must be < 1, got {out['loss']:g}")
    spec = V2VSpec(**out)
    if spec.restored_at < spec.lost_after:
        raise error(".restored_at", f"must be >= lost_after = {spec.lost_after:g}")
    return spec


class Channel:
    """Delivers the V2V state of ``n`` followers' predecessors and the leader, tick by tick.

    ``deliver(k, t, speeds)`` takes the speeds of leader and followers (N+1,) at tick ``k`` and
    returns ``(leader, predecessor)``: ``(stamp, speed, accel)`` and ``(stamp, speed, accel,
    distance error)`` arrays of shape (N,) with NaN where nothing arrives this tick (the
    controllers keep their stored information). The distance errors are those given to
    :meth:`sent_distance` at the sending tick (0 when never given).
    """

    def __init__(self, spec: V2VSpec, n: int, dt: float, rng: np.random.Generator) -> None:
        self.spec = spec
        self.n = n
        self.dt = dt
        self.rng = rng
        self.delay_ticks = max(1, math.ceil(spec.delay / dt - 1e-9))
        latency = spec.delay + np.arange(n) * spec.hop_delay
        self.leader_ticks = np.maximum(1, np.ceil(latency / dt - 1e-9)).astype(np.int64)
        depth = int(max(self.delay_ticks, self.leader_ticks.max())) + 1
        self.depth = depth
        self.speed = np.zeros((depth, n + 1))  # ring buffer of sent states, by tick % depth
        self.accel = np.zeros((depth, n + 1))
        self.stamp = np.full(depth, -math.inf)
        self.distance = np.zeros((depth, n + 1))  # column 0: the leader's, always 0
        self.previous: np.ndarray | None = None

    def sent_distance(self, k: int, distance_errors: np.ndarray) -> None:
        """The followers' distance errors to the leader computed at tick ``k`` (N,), sent now."""
        self.distance[k % self.depth, 1:] = distance_errors

    def deliver(self, k: int, t: float, speeds: np.ndarray):
        accel = (
            np.zeros(self.n + 1) if self.previous is None else (speeds - self.previous) / self.dt
        )
        self.previous = np.array(speeds, dtype=float)
        slot = k % self.depth
        self.speed[slot] = speeds
        self.accel[slot] = accel
        self.stamp[slot] = t
        spec = self.spec
        outage = spec.lost_after <= t < spec.restored_at
        nothing = np.full(self.n, np.nan)
        if outage:
            return (nothing, nothing, nothing), (nothing, nothing, nothing, nothing)
        # predecessor of follower i (index i-1) is column i-1
        sent = k - self.delay_ticks
        ok = np.full(self.n, sent >= 0)
        if spec.loss:
            ok &= self.rng.random(self.n) >= spec.loss
        s = sent % self.depth
        predecessor = (
            np.where(ok, self.stamp[s], np.nan),
            np.where(ok, self.speed[s, :-1], np.nan),
            np.where(ok, self.accel[s, :-1], np.nan),
            np.where(ok, self.distance[s, :-1], np.nan),
        )
        sent = k - self.leader_ticks
        ok = sent >= 0
        if spec.loss:
            ok &= self.rng.random(self.n) >= spec.loss
        s = sent % self.depth
        leader = (
            np.where(ok, self.stamp[s], np.nan),
            np.where(ok, self.speed[s, 0], np.nan),
            np.where(ok, self.accel[s, 0], np.nan),
        )
        return leader, predecessor
