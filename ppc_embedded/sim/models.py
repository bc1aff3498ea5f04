"""The simulated world: leader profiles, follower dynamics, range sensors, and the plant.

Shared by the batch simulator (:mod:`ppc_embedded.sim.engine`) and the plants on the bus
(``bridges``), so a HIL run and a simulation see the same vehicles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig
from ppc_embedded.sim.scenario import LeaderSpec, SensorSpec, SimulationSpec, simulation_spec

__all__ = [
    "ConstantLeader",
    "CsvLeader",
    "DynamicVehicles",
    "KinematicRobots",
    "Leader",
    "PaperLeader",
    "Plant",
    "RangeSensor",
    "build_plant",
    "make_leader",
]


class Leader(Protocol):
    def speed(self, t: float) -> float: ...


class PaperLeader:
    """The piecewise v_0(t) of Section V-A (0 -> 25 m/s, hold, 25 -> 15, hold, 15..20 wave)."""

    def speed(self, t: float) -> float:
        if t <= 50.0:
            return (75.0 * t * t - t**3) / 2500.0
        if t <= 70.0:
            return 25.0
        if t <= 80.0:
            return 0.02 * t**3 - 4.5 * t * t + 336.0 * t - 8305.0
        if t <= 90.0:
            return 15.0
        return 17.5 - 2.5 * math.cos((t - 90.0) / 2.0)


@dataclass(frozen=True)
class ConstantLeader:
    value: float

    def speed(self, t: float) -> float:
        return self.value


class CsvLeader:
    """Leader speed linearly interpolated from a CSV of ``t, v`` rows (header optional)."""

    def __init__(self, path: str | Path) -> None:
        rows = []
        for n, line in enumerate(Path(path).read_text().splitlines(), start=1):
            fields = [f.strip() for f in line.split(",")]
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            try:
                t, v = float(fields[0]), float(fields[1])
            except (ValueError, IndexError):
                if n == 1:
                    continue  # header
                raise ConfigError(f"{path}:{n}: expected 't, v', got {line!r}") from None
            if not (math.isfinite(t) and math.isfinite(v)):
                raise ConfigError(f"{path}:{n}: non-finite value in {line!r}")
            rows.append((t, v))
        if len(rows) < 2:
            raise ConfigError(f"{path}: a leader profile needs at least 2 rows")
        data = np.array(rows)
        if np.any(np.diff(data[:, 0]) <= 0):
            raise ConfigError(f"{path}: times must be strictly increasing")
        self.times, self.speeds = data[:, 0], data[:, 1]

    def speed(self, t: float) -> float:
        return float(np.interp(t, self.times, self.speeds))


def make_leader(spec: LeaderSpec) -> Leader:
    if spec.profile == "paper":
        return PaperLeader()
    if spec.profile == "constant":
        return ConstantLeader(spec.speed)
    return CsvLeader(spec.path or "")


class DynamicVehicles:
    """eq. (nonlinear_dynamics): ``m v' = -c1 v - c2 |v| v + u + A sin(omega t + phi)``."""

    kinematic = False

    def __init__(self, mass, drag_linear, drag_quadratic, amplitude, frequency, phase) -> None:
        self.mass = np.asarray(mass, dtype=float)
        self.drag_linear = np.broadcast_to(np.asarray(drag_linear, dtype=float), self.mass.shape)
        self.drag_quadratic = np.broadcast_to(
            np.asarray(drag_quadratic, dtype=float), self.mass.shape
        )
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.frequency = np.asarray(frequency, dtype=float)
        self.phase = np.asarray(phase, dtype=float)
        self._cache: list = [None, None, None, None]

    @classmethod
    def draw(cls, n: int, spec, rng: np.random.Generator) -> DynamicVehicles:
        """Parameters drawn uniformly from the spec's ranges (Section V-A)."""
        return cls(
            mass=rng.uniform(*spec.mass, n),
            drag_linear=spec.drag_linear,
            drag_quadratic=spec.drag_quadratic,
            amplitude=rng.uniform(*spec.disturbance_amplitude, n),
            frequency=rng.uniform(*spec.disturbance_frequency, n),
            phase=rng.uniform(*spec.disturbance_phase, n),
        )

    def drag(self, v: np.ndarray) -> np.ndarray:
        """f(v) = -c1 v - c2 |v| v."""
        return -(self.drag_linear + self.drag_quadratic * np.abs(v)) * v

    def disturbance(self, t: float) -> np.ndarray:
        """w(t) = A sin(omega t + phi); the last two times are cached (RK4 revisits them)."""
        cache = self._cache
        if t == cache[0]:
            return cache[1]
        if t == cache[2]:
            return cache[3]
        w = self.amplitude * np.sin(self.frequency * t + self.phase)
        cache[:] = [t, w, cache[0], cache[1]]
        return w

    def acceleration(self, t: float, v: np.ndarray, command: np.ndarray) -> np.ndarray:
        """v' for a force command [N], eq. (nonlinear_dynamics)."""
        return (self.drag(v) + command + self.disturbance(t)) / self.mass


class KinematicRobots:
    """Velocity-commanded robots: ``v' = (clip(v_cmd, +-max_speed) - v) / motor_lag``."""

    kinematic = True

    def __init__(self, n: int, motor_lag: float, max_speed: float) -> None:
        self.n = n
        self.motor_lag = motor_lag
        self.max_speed = max_speed

    def acceleration(self, t: float, v: np.ndarray, command: np.ndarray) -> np.ndarray:
        """v' for a velocity set-point [m/s]."""
        target = np.clip(command, -self.max_speed, self.max_speed)
        return (target - v) / self.motor_lag


class RangeSensor:
    """Gap measurements with noise, quantisation, dropouts, a valid range and a sample rate.

    Invalid samples (dropped or out of range) are NaN, which the controller rejects and holds.
    """

    def __init__(self, spec: SensorSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.period = 0.0 if spec.rate_hz is None else 1.0 / spec.rate_hz
        self._next_t = -math.inf
        self._held: np.ndarray | None = None

    @property
    def ideal(self) -> bool:
        s = self.spec
        return (
            s.noise == 0
            and s.quantisation == 0
            and s.dropout == 0
            and s.min_range == 0
            and math.isinf(s.max_range)
            and s.rate_hz is None
        )

    def measure(self, t: float, true_gaps: np.ndarray) -> np.ndarray:
        """The sensor reading at time t (sample-and-hold at ``rate_hz``)."""
        if self._held is not None and t < self._next_t - 1e-12:
            return self._held
        s = self.spec
        gaps = np.array(true_gaps, dtype=float)
        if s.noise:
            gaps += self.rng.normal(0.0, s.noise, gaps.shape)
        if s.quantisation:
            gaps = np.round(gaps / s.quantisation) * s.quantisation
        bad = (gaps < s.min_range) | (gaps > s.max_range)
        if s.dropout:
            bad |= self.rng.random(gaps.shape) < s.dropout
        gaps[bad] = np.nan
        self._held = gaps
        self._next_t = t + self.period
        return gaps


class Plant:
    """Leader (index 0) and N followers; RK4 integration with the command held constant.

    State: positions ``p`` and speeds ``v`` of length N+1. The leader follows its profile
    exactly (``v_0 = leader.speed(t)``, ``p_0`` integrated with the same RK4).
    """

    def __init__(self, leader: Leader, followers, p: np.ndarray, v: np.ndarray) -> None:
        self.leader = leader
        self.followers = followers
        self.t = 0.0
        self.p = np.array(p, dtype=float)
        self.v = np.array(v, dtype=float)

    @property
    def gaps(self) -> np.ndarray:
        """p_{i-1} - p_i for i = 1..N."""
        return self.p[:-1] - self.p[1:]

    def advance(self, dt: float, command: np.ndarray, substeps: int = 1) -> None:
        """Integrate over ``dt`` with the followers' command held (zero-order hold)."""
        h = dt / substeps
        speed = self.leader.speed
        accel = self.followers.acceleration
        p, v = self.p, self.v
        for _ in range(substeps):
            t = self.t
            v0, v0_mid, v0_end = speed(t), speed(t + 0.5 * h), speed(t + h)
            follower = v[1:]
            k1 = accel(t, follower, command)
            v2 = follower + (0.5 * h) * k1
            k2 = accel(t + 0.5 * h, v2, command)
            v3 = follower + (0.5 * h) * k2
            k3 = accel(t + 0.5 * h, v3, command)
            v4 = follower + h * k3
            k4 = accel(t + h, v4, command)
            p[0] += (h / 6.0) * (v0 + 4.0 * v0_mid + v0_end)
            p[1:] += (h / 6.0) * (follower + 2.0 * (v2 + v3) + v4)
            v[1:] = follower + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            v[0] = v0_end
            self.t = t + h


def build_plant(
    config: PlatoonConfig, spec: SimulationSpec | None = None, seed: int | None = None
) -> tuple[Plant, RangeSensor]:
    """The plant and the range sensor described by the config's ``simulation`` section."""
    spec = spec or simulation_spec(config)
    rng = np.random.default_rng(spec.seed if seed is None else seed)
    n = config.vehicles
    if config.mode == "dynamic":
        followers = DynamicVehicles.draw(n, spec.vehicle, rng)
    else:
        followers = KinematicRobots(n, spec.vehicle.motor_lag, spec.vehicle.max_speed)
    leader = make_leader(spec.leader)
    p = np.concatenate([[0.0], -np.cumsum(spec.initial_gaps)])
    v = np.concatenate([[leader.speed(0.0)], spec.initial_speeds])
    return Plant(leader, followers, p, v), RangeSensor(spec.sensor, rng)
