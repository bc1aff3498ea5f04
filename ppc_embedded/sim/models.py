"""The simulated world: leader profiles, follower dynamics, range sensors, and the plant.

Shared by the batch simulator (:mod:`ppc_embedded.sim.engine`) and the plants on the bus
(``bridges``), so a HIL run and a simulation see the same vehicles.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig
from ppc_embedded.sim.leaders import RoadLeader
from ppc_embedded.sim.scenario import (
    LeaderSpec,
    SensorSpec,
    SimulationSpec,
    VehicleSpec,
    simulation_spec,
)

__all__ = [
    "Actuation",
    "CommandDelay",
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
    "slew",
    "speed_response",
]

RESPONSE_PARAMETERS = (
    "motor_lag",
    "max_speed",
    "natural_frequency",
    "damping",
    "max_accel",
    "max_decel",
    "lead_time",
    "stop_speed",
    "coast_time",
)
TIME_TOLERANCE = 1e-9  # s: delayed-command changes closer than this to a step boundary snap to it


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
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read the leader profile: {exc.strerror}") from None
        for n, line in enumerate(text.splitlines(), start=1):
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
    if spec.parameters:
        return RoadLeader(spec.profile, dict(spec.parameters))
    return CsvLeader(spec.path or "")


def uniform_or_array(values: np.ndarray) -> float | np.ndarray:
    """``values`` as one float when all entries are equal (cheaper in per-tick arithmetic)."""
    values = np.asarray(values, dtype=float)
    if values.size and np.all(values == values.flat[0]):
        return float(values.flat[0])
    return values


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
        # per tick: floats where the platoon shares a coefficient, 1/m instead of a division
        self._c1 = uniform_or_array(self.drag_linear)
        self._c2 = uniform_or_array(self.drag_quadratic)
        self._inverse_mass = 1.0 / self.mass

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
        return -(self._c1 + self._c2 * np.abs(v)) * v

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
        return (self.drag(v) + command + self.disturbance(t)) * self._inverse_mass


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


class CommandDelay:
    """Dead time: a delay line of commands keyed on plant time.

    A command pushed at plant time ``t`` is in force from ``t + dead_time`` until the next one;
    before the first one arrives the ``initial`` command holds. Between two change times the
    delayed command is constant, so the plant integrates each piece with a held command.
    """

    def __init__(self, dead_time: float, initial: np.ndarray) -> None:
        self.dead_time = dead_time
        self.current = np.array(initial, dtype=float)
        self._queue: deque[tuple[float, np.ndarray]] = deque()

    def push(self, t: float, command) -> None:
        self._queue.append((t + self.dead_time, np.array(command, dtype=float)))

    def at(self, t: float) -> np.ndarray:
        """The command in force at ``t`` (times never go backwards)."""
        queue = self._queue
        while queue and queue[0][0] <= t + TIME_TOLERANCE:
            self.current = queue.popleft()[1]
        return self.current

    def next_change(self) -> float:
        return self._queue[0][0] if self._queue else math.inf


def slew(r: np.ndarray, target: np.ndarray, s: float, rise: float, fall: float) -> np.ndarray:
    """``r`` moved toward ``target`` for ``s`` seconds at ``rise`` per second while ``|r|`` grows
    and ``fall`` while it shrinks (through zero: ``fall`` down to 0, then ``rise``)."""
    if s == 0:
        return r
    direction = np.sign(target - r)
    with np.errstate(invalid="ignore"):
        towards_zero = direction * r < 0  # |r| shrinks first
        crossing = towards_zero & (r * target < 0)
        rate = np.where(towards_zero, fall, rise)
        moved = r + direction * np.minimum(np.abs(target - r), rate * s)
        to_zero = np.abs(r) / fall
        beyond = np.sign(target) * np.minimum(np.abs(target), rise * (s - to_zero))
        crossed = np.where(s <= to_zero, r - np.sign(r) * fall * s, beyond)
    return np.where(crossing, crossed, moved)


class Actuation:
    """What happens between a follower's command and its motion (``simulation.vehicle``).

    Kinematic (speed set-point) vehicles: dead time, ``|v| <= max_speed``, the set-point slewed
    at ``max_accel`` / ``max_decel`` (as ArduPilot's ATC_ACCEL_MAX / ATC_DECEL_MAX slew the
    desired speed), then a first-order (``v' = (r - v) / motor_lag``) or second-order speed
    response ``V/R = wn^2 (1 + lead s) / (s^2 + 2 zeta wn s + wn^2)`` (``lead`` > 0: the zero of
    a PI speed loop, overshoot with a slow return), optionally stopping at a zero set-point
    instead of reversing through it (``stop_at_zero``); ArduPilot's stop controller ends a stop
    below ``stop_speed`` (ATC_STOP_SPEED) by cutting the motor, and the vehicle then coasts,
    ``v' = -v / coast_time`` (AR_AttitudeControl::get_throttle_out_stop). ``reverse = False``
    is a node that never backs up: it sends 0 for set-points below 0, and below ``stop_speed``
    when the vehicle has one (ArduPilot's speed controller overshoots into reverse from a small
    positive target, its stop controller does not). Dynamic (force) vehicles: dead
    time, the force slewed at ``force_rate``, then a first-order actuator lag (none when 0) into
    eq. (nonlinear_dynamics). The defaults (no dead time, no limits, first order) are exactly the
    paper's vehicles.
    """

    def __init__(self, followers, vehicle: VehicleSpec, v0: np.ndarray) -> None:
        self.followers = followers
        self.kinematic = followers.kinematic
        self.dead_time = vehicle.dead_time
        if self.kinematic:
            self.max_speed = vehicle.max_speed
            self.rise, self.fall = vehicle.max_accel, vehicle.max_decel
            self.second_order = vehicle.response == "second"
            self.lag = vehicle.motor_lag
            self.wn, self.zeta = vehicle.natural_frequency, vehicle.damping
            self.lead = vehicle.lead_time
            self.stops = vehicle.stop_at_zero
            self.forward_only = not vehicle.reverse
            self.stop_speed = vehicle.stop_speed
            self.coast_time = vehicle.coast_time
            initial = np.array(v0, dtype=float)
            self.z = np.zeros_like(initial) if self.second_order else None  # acceleration
        else:
            self.rise = self.fall = vehicle.force_rate
            self.lag = vehicle.actuator_lag
            self.stops = False
            self.stop_speed = 0.0
            initial = -followers.drag(np.asarray(v0, dtype=float))  # holds the initial speeds
            self.z = initial.copy() if self.lag > 0 else None  # the applied force
        self.coasts = self.stops and bool(np.any(np.asarray(self.stop_speed) > 0))
        self.delay = CommandDelay(self.dead_time, initial)
        self.r = self.target(initial)
        self.direction = np.sign(self.r)  # of the last non-zero set-point (stop_at_zero)
        self.slewed = not (np.all(np.isinf(self.rise)) and np.all(np.isinf(self.fall)))
        self.coasting = False  # per vehicle while coasting (set each step when ``coasts``)

    def target(self, command: np.ndarray) -> np.ndarray:
        if not self.kinematic:
            return command
        target = np.clip(command, -self.max_speed, self.max_speed)
        if self.forward_only:  # below the stop speed (or backwards) the node sends 0
            return np.where(target < self.stop_speed, 0.0, target)
        return target

    def start_coasting(self, v: np.ndarray, target: np.ndarray) -> None:
        """Mark the vehicles whose stop ends now: zero set-point (slewed and target) at or
        below ``stop_speed``; their motor is cut, and the speed loop starts afresh after."""
        self.coasting = (self.r == 0) & (target == 0) & (np.abs(v) <= self.stop_speed)
        if self.z is not None:
            self.z = np.where(self.coasting, 0.0, self.z)

    def derivative(self, t: float, v: np.ndarray, z, r: np.ndarray):
        """(v', z') for speeds ``v``, extra state ``z`` and the slewed command ``r``."""
        if self.coasts:
            dv, dz = self._speed_derivative(v, z, r)
            coasting = self.coasting
            return np.where(coasting, -v / self.coast_time, dv), (
                None if dz is None else np.where(coasting, 0.0, dz)
            )
        if self.kinematic:
            return self._speed_derivative(v, z, r)
        if z is None:
            return self.followers.acceleration(t, v, r), None
        return self.followers.acceleration(t, v, z), (r - z) / self.lag

    def _speed_derivative(self, v: np.ndarray, z, r: np.ndarray):
        """(v', z') of the kinematic speed response."""
        if self.second_order:  # z = x' with v = x + lead x'
            jerk = self.wn * self.wn * (r - v + self.lead * z) - 2.0 * self.zeta * self.wn * z
            return z + self.lead * jerk, jerk
        return (r - v) / self.lag, None


def _step(x, h: float, k):
    return None if x is None else x + h * k


class Plant:
    """Leader (index 0) and N followers; RK4 integration with the command held constant.

    State: positions ``p`` and speeds ``v`` of length N+1, plus the followers' actuation state
    (:class:`Actuation`: delay line, slewed command, acceleration or applied force). The leader
    follows its profile exactly (``v_0 = leader.speed(t)``, ``p_0`` integrated with the same RK4).
    """

    def __init__(
        self, leader: Leader, followers, p: np.ndarray, v: np.ndarray, vehicle: VehicleSpec = None
    ) -> None:
        self.leader = leader
        self.followers = followers
        self.t = 0.0
        self.p = np.array(p, dtype=float)
        self.v = np.array(v, dtype=float)
        self.actuation = Actuation(followers, vehicle or VehicleSpec(), self.v[1:])

    @property
    def gaps(self) -> np.ndarray:
        """p_{i-1} - p_i for i = 1..N."""
        return self.p[:-1] - self.p[1:]

    def advance(self, dt: float, command: np.ndarray, substeps: int = 1) -> None:
        """Integrate over ``dt`` with the followers' command held (zero-order hold); the
        command takes effect after the dead time, and a sub-step is split where the delayed
        command changes."""
        h = dt / substeps
        delay = self.actuation.delay
        delay.push(self.t, command)
        for _ in range(substeps):
            end = self.t + h
            command_now = delay.at(self.t)
            change = delay.next_change()
            if change >= end - TIME_TOLERANCE:
                self._rk4(self.t, h, command_now)
                continue
            while change < end - TIME_TOLERANCE:  # pieces of constant delayed command
                self._rk4(self.t, change - self.t, command_now)
                command_now = delay.at(self.t)
                change = delay.next_change()
            self._rk4(self.t, end - self.t, command_now)

    def _rk4(self, t: float, h: float, command: np.ndarray) -> None:
        """One RK4 step of length ``h`` from ``t`` with the (delayed) command held."""
        act = self.actuation
        speed = self.leader.speed
        f = act.derivative
        target = act.target(command)
        if act.coasts:
            act.start_coasting(self.v[1:], target)
        if act.slewed:
            r1 = act.r
            r2 = slew(r1, target, 0.5 * h, act.rise, act.fall)
            r4 = slew(r1, target, h, act.rise, act.fall)
        else:
            r1 = r2 = r4 = target
        p, v, z = self.p, self.v, act.z
        v0, v0_mid, v0_end = speed(t), speed(t + 0.5 * h), speed(t + h)
        follower = v[1:]
        k1, j1 = f(t, follower, z, r1)
        v2, z2 = follower + (0.5 * h) * k1, _step(z, 0.5 * h, j1)
        k2, j2 = f(t + 0.5 * h, v2, z2, r2)
        v3, z3 = follower + (0.5 * h) * k2, _step(z, 0.5 * h, j2)
        k3, j3 = f(t + 0.5 * h, v3, z3, r2)
        v4, z4 = follower + h * k3, _step(z, h, j3)
        k4, j4 = f(t + h, v4, z4, r4)
        p[0] += (h / 6.0) * (v0 + 4.0 * v0_mid + v0_end)
        p[1:] += (h / 6.0) * (follower + 2.0 * (v2 + v3) + v4)
        speeds = follower + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        if z is not None:
            act.z = z + (h / 6.0) * (j1 + 2.0 * (j2 + j3) + j4)
        if act.stops:  # a zero set-point brakes to a standstill, never against the last one
            act.direction = np.where(r4 != 0, np.sign(r4), act.direction)
            stopped = (r4 == 0) & (speeds * act.direction < 0)
            speeds[stopped] = 0.0
            if act.z is not None:
                act.z[stopped] = 0.0
        v[1:] = speeds
        act.r = r4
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
    return Plant(leader, followers, p, v, spec.vehicle), RangeSensor(spec.sensor, rng)


def speed_response(
    vehicle: VehicleSpec, times: np.ndarray, commands: np.ndarray, v0: float = 0.0
) -> np.ndarray:
    """Speeds of a kinematic vehicle at ``times`` when ``commands[k]`` is sent at ``times[k]``
    and held until the next (the ``simulation.vehicle`` model, as in the plant).

    The response parameters of ``vehicle`` (all but ``dead_time``) may be arrays of M
    candidates; the result is then (len(times), M), one column per candidate.
    """
    times = np.asarray(times, dtype=float)
    columns = np.broadcast(
        *(np.asarray(getattr(vehicle, name)) for name in RESPONSE_PARAMETERS)
    ).shape
    m = columns[0] if columns else 1
    plant = Plant(
        ConstantLeader(0.0),
        KinematicRobots(m, vehicle.motor_lag, vehicle.max_speed),
        np.zeros(m + 1),
        np.concatenate([[0.0], np.full(m, v0)]),
        vehicle,
    )
    speeds = np.empty((len(times), m))
    speeds[0] = v0
    command = np.empty(m)
    for k in range(len(times) - 1):
        command[:] = commands[k]
        plant.advance(times[k + 1] - times[k], command)
        speeds[k + 1] = plant.v[1:]
    return speeds if columns else speeds[:, 0]
