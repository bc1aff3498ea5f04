"""Leader speed profiles of real traffic: hard braking, an emergency stop, accelerations,
traffic waves and stop-and-go, as ``simulation.leader.profile`` (and in a campaign's
``leaders:``)::

    simulation:
      leader: {profile: emergency_stop, speed: 25.0, decel: 6.0, at: 40.0}

Every profile starts from standstill (the followers' initial speeds are 0 in the shipped
configs), accelerates to its cruise ``speed`` at ``ramp`` m/s^2 (jerk ``ramp_jerk``), cruises
until ``at`` seconds and then drives its manoeuvre (defaults in :data:`PROFILES`):

* ``hard_brake``: brakes at ``decel`` (3 m/s^2) to ``to_speed`` and holds it;
* ``emergency_stop``: brakes at ``decel`` (6 m/s^2) to a standstill and stands;
* ``accelerate``: accelerates at ``accel`` (2 m/s^2) to ``to_speed`` and holds it;
* ``traffic_wave``: oscillates, ``v = speed + amplitude sin(2 pi frequency (t - at))``, the
  amplitude faded in linearly over the first period (so the acceleration starts at 0);
* ``stop_and_go``: brakes at ``decel`` to a standstill, stands ``stop_time``, accelerates at
  ``accel`` back to ``speed``, cruises ``go_time``, and again, to the end.

Every speed change is jerk-limited (``jerk``, m/s^3): the acceleration ramps to its bound,
holds, and ramps back so that the target speed is reached exactly (a brake builds up 6 m/s^2
in 0.3 s at the emergency stop's 20 m/s^3). Speeds are exact piecewise polynomials, evaluated
in O(log pieces).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping

__all__ = ["PROFILES", "RoadLeader", "profile_parameters", "road_leader"]

_START = {"speed": 25.0, "ramp": 1.0, "ramp_jerk": 0.5, "at": 40.0}
#: profile -> its parameters and their defaults
PROFILES: dict[str, dict[str, float]] = {
    "hard_brake": {**_START, "to_speed": 5.0, "decel": 3.0, "jerk": 10.0},
    "emergency_stop": {**_START, "decel": 6.0, "jerk": 20.0},
    "accelerate": {**_START, "speed": 5.0, "to_speed": 25.0, "accel": 2.0, "jerk": 2.0},
    "traffic_wave": {**_START, "speed": 20.0, "amplitude": 2.0, "frequency": 0.1},
    "stop_and_go": {
        **_START,
        "speed": 15.0,
        "decel": 2.0,
        "accel": 1.5,
        "jerk": 2.0,
        "stop_time": 5.0,
        "go_time": 10.0,
    },
}
_POSITIVE = {"ramp", "ramp_jerk", "decel", "accel", "jerk", "frequency", "stop_time", "go_time"}
_HORIZON = 7200.0  # s: stop_and_go repeats its cycle this long


def profile_parameters(profile: str, values: Mapping[str, object]) -> dict[str, float]:
    """The validated parameters of ``profile`` (defaults where absent); ValueError ``(key,
    reason)`` names the first bad one."""
    defaults = PROFILES[profile]
    unknown = sorted(set(values) - set(defaults), key=str)
    if unknown:
        raise ValueError(unknown[0], f"unknown key for {profile} (allowed: {sorted(defaults)})")
    out = dict(defaults)
    for key, value in values.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise ValueError(key, f"must be a finite number, got {value!r}")
        if key in _POSITIVE and not value > 0:
            raise ValueError(key, f"must be > 0, got {value!r}")
        if value < 0:
            raise ValueError(key, f"must be >= 0, got {value!r}")
        out[key] = float(value)
    if profile == "hard_brake" and not out["to_speed"] < out["speed"]:
        raise ValueError("to_speed", f"must be below speed = {out['speed']:g} (it brakes)")
    if profile == "accelerate" and not out["to_speed"] > out["speed"]:
        raise ValueError("to_speed", f"must be above speed = {out['speed']:g} (it accelerates)")
    if profile == "traffic_wave" and out["amplitude"] > out["speed"]:
        raise ValueError("amplitude", f"must be <= speed = {out['speed']:g} (no reversing)")
    if profile in ("emergency_stop", "stop_and_go", "traffic_wave") and not out["speed"] > 0:
        raise ValueError("speed", "must be > 0")
    return out


class RoadLeader:
    """A leader speed ``v(t)`` of jerk-limited pieces (``v = v0 + a0 s + j s^2 / 2`` from each
    piece's start), optionally with a faded-in sine wave added from ``wave[0]`` on."""

    def __init__(self, profile: str, parameters: Mapping[str, float]) -> None:
        self.profile = profile
        self.parameters = dict(parameters)
        self._starts: list[float] = []
        self._pieces: list[tuple[float, float, float]] = []  # (v0, a0, jerk)
        self._wave: tuple[float, float, float] | None = None  # (start, amplitude, omega)
        self._build(profile, self.parameters)

    # --- construction ---------------------------------------------------------------------------
    def _piece(self, t: float, v: float, a: float, jerk: float) -> None:
        self._starts.append(t)
        self._pieces.append((v, a, jerk))

    def _change(self, t: float, v0: float, v1: float, accel: float, jerk: float) -> float:
        """Pieces from speed v0 at t to v1, |a| <= accel, |da/dt| <= jerk; the end time."""
        dv = v1 - v0
        if dv == 0:
            return t
        sign = math.copysign(1.0, dv)
        peak = min(accel, math.sqrt(abs(dv) * jerk))  # triangular if the bound is not reached
        ramp = peak / jerk
        hold = abs(dv) / peak - ramp
        self._piece(t, v0, 0.0, sign * jerk)
        v = v0 + sign * jerk * ramp * ramp / 2.0
        t += ramp
        if hold > 0:
            self._piece(t, v, sign * peak, 0.0)
            v += sign * peak * hold
            t += hold
        self._piece(t, v, sign * peak, -sign * jerk)
        return t + ramp

    def _hold(self, t: float, v: float) -> None:
        self._piece(t, v, 0.0, 0.0)

    def _build(self, profile: str, p: dict[str, float]) -> None:
        cruise = p["speed"]
        t = self._change(0.0, 0.0, cruise, p["ramp"], p["ramp_jerk"])
        if t > p["at"]:
            raise ValueError(
                "at",
                f"must be >= {t:.4g} s: the ramp to {cruise:g} m/s at {p['ramp']:g} m/s^2 ends "
                "then",
            )
        self._hold(t, cruise)
        t = p["at"]
        if profile in ("hard_brake", "accelerate", "emergency_stop"):
            target = 0.0 if profile == "emergency_stop" else p["to_speed"]
            bound = p["accel"] if profile == "accelerate" else p["decel"]
            self._hold(self._change(t, cruise, target, bound, p["jerk"]), target)
        elif profile == "traffic_wave":
            self._wave = (t, p["amplitude"], 2.0 * math.pi * p["frequency"])
        else:  # stop_and_go
            while t < _HORIZON:
                t = self._change(t, cruise, 0.0, p["decel"], p["jerk"])
                self._hold(t, 0.0)
                t = self._change(t + p["stop_time"], 0.0, cruise, p["accel"], p["jerk"])
                self._hold(t, cruise)
                t += p["go_time"]

    # --- evaluation -----------------------------------------------------------------------------
    def speed(self, t: float) -> float:
        k = max(0, bisect.bisect_right(self._starts, t) - 1)
        v0, a0, jerk = self._pieces[k]
        s = max(0.0, t - self._starts[k])
        v = v0 + s * (a0 + 0.5 * jerk * s)
        if self._wave is not None and t > self._wave[0]:
            start, amplitude, omega = self._wave
            fade = min(1.0, (t - start) * omega / (2.0 * math.pi))
            v += fade * amplitude * math.sin(omega * (t - start))
        return max(0.0, v)


def road_leader(profile: str, values: Mapping[str, object]) -> RoadLeader:
    """The leader of ``profile`` with ``values`` (validated; ValueError ``(key, reason)``)."""
    return RoadLeader(profile, profile_parameters(profile, values))
