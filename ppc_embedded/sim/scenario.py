"""The ``simulation`` section of a platoon YAML: the world the controllers are tested in.

```yaml
simulation:
  duration: 120.0          # s
  seed: 1                  # draws of masses, disturbances and sensor noise
  integrator: sampled      # sampled (ZOH controller at rate_hz, RK4 plant) | accurate
  substeps: 1              # RK4 sub-steps of the plant per control tick (sampled)
  leader: {profile: paper} # paper | constant (speed: m/s) | csv (path: file of t,v rows) |
                           # a road profile of ppc_embedded.sim.leaders (hard_brake,
                           # emergency_stop, accelerate, traffic_wave, stop_and_go) + its keys
  initial: {gaps: null, speeds: 0.0}  # followers' gaps and speeds at t = 0; null: desired gaps
  vehicle:                 # dynamic mode: eq. (nonlinear_dynamics), ranges drawn uniformly
    mass: [500, 1500]                 # kg
    drag_linear: 50.0                 # c1 in f(v) = -c1 v - c2 |v| v
    drag_quadratic: 25.0              # c2
    disturbance_amplitude: [1000, 1500]   # N, w = A sin(omega t + phi)
    disturbance_frequency: [6.2832, 12.5664]  # rad/s
    disturbance_phase: [0.0, 6.2832]  # rad
    dead_time: 0.0                    # s from a command to its first effect (both modes)
    # kinematic mode (speed set-points): |v_cmd| <= max_speed, slewed at max_accel/max_decel,
    # then a first- or second-order speed response
    motor_lag: 0.1                    # response first: v' = (r - v) / motor_lag [s]
    max_speed: 0.5                    # |v| the motor controller can reach [m/s]
    response: first                   # first | second: v'' = wn^2 (r - v) - 2 zeta wn v'
    natural_frequency: null           # wn [rad/s], response second only (required)
    damping: null                     # zeta [-], response second only (required)
    lead_time: 0.0                    # T [s] of a zero: V/R = wn^2 (1 + T s) / (s^2 + 2 zeta wn
                                      #   s + wn^2), response second only (a PI speed loop)
    stop_at_zero: false               # a zero set-point brakes to a standstill, never reverses
    stop_speed: 0.0                   # m/s (stop_at_zero only): braking ends below it, the motor
                                      #   is cut and the vehicle coasts (ArduPilot ATC_STOP_SPEED)
    coast_time: null                  # s, v' = -v / coast_time while coasting (stop_speed > 0)
    reverse: true                     # false: a node that never backs up (ppc node mavlink
                                      #   --no-reverse): set-points below 0, and below
                                      #   stop_speed if set, act as 0
    max_accel: null                   # m/s^2 while |r| grows; null = unlimited
    max_decel: null                   # m/s^2 while |r| shrinks; null = unlimited
    # dynamic mode (force commands): slewed at force_rate, then a first-order actuator lag
    actuator_lag: 0.0                 # s, 0 = none
    force_rate: null                  # N/s; null = unlimited
  sensor:                  # range sensors (front and rear), applied to the true gaps
    noise: 0.0             # standard deviation [m]
    quantisation: 0.0      # resolution [m], 0 = none
    dropout: 0.0           # probability that a sample is missing
    min_range: 0.0         # below: invalid (NaN)
    max_range: null        # above: invalid (NaN); null = unlimited
    rate_hz: null          # sample-and-hold rate; null = every control tick
```

The defaults are the paper's vehicles. ``ppc identify`` fits the vehicle response keys from a
recorded step response; the ``accurate`` integrator accepts only the defaults (it has no state
for a delay line or a second-order response).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ppc_embedded.config import ConfigError, PlatoonConfig
from ppc_embedded.sim.leaders import PROFILES as ROAD_PROFILES
from ppc_embedded.sim.leaders import road_leader

__all__ = [
    "LeaderSpec",
    "SensorSpec",
    "SimulationSpec",
    "VehicleSpec",
    "simulation_spec",
    "with_sensor",
]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class LeaderSpec:
    profile: str = "paper"  # paper | constant | csv | a road profile (sim.leaders.PROFILES)
    speed: float = 0.0  # constant
    path: str | None = None  # csv
    parameters: tuple[tuple[str, float], ...] = ()  # a road profile's, validated


@dataclass(frozen=True)
class VehicleSpec:
    mass: tuple[float, float] = (500.0, 1500.0)
    drag_linear: float = 50.0
    drag_quadratic: float = 25.0
    disturbance_amplitude: tuple[float, float] = (1000.0, 1500.0)
    disturbance_frequency: tuple[float, float] = (TWO_PI, 2 * TWO_PI)
    disturbance_phase: tuple[float, float] = (0.0, TWO_PI)
    motor_lag: float = 0.1
    max_speed: float = 0.5
    dead_time: float = 0.0
    response: str = "first"
    natural_frequency: float = math.nan
    damping: float = math.nan
    max_accel: float = math.inf
    max_decel: float = math.inf
    lead_time: float = 0.0
    stop_at_zero: bool = False
    stop_speed: float = 0.0
    coast_time: float = math.nan
    reverse: bool = True
    actuator_lag: float = 0.0
    force_rate: float = math.inf

    @property
    def paper(self) -> bool:
        """No dead time, no limits, first order: the vehicles of the paper (and of the
        ``accurate`` integrator)."""
        return (
            self.dead_time == 0
            and self.response == "first"
            and not self.stop_at_zero
            and self.reverse
            and math.isinf(self.max_accel)
            and math.isinf(self.max_decel)
            and self.actuator_lag == 0
            and math.isinf(self.force_rate)
        )


RESPONSES = ("first", "second")
KINEMATIC_ONLY = (
    "response",
    "natural_frequency",
    "damping",
    "lead_time",
    "max_accel",
    "max_decel",
    "stop_at_zero",
    "stop_speed",
    "coast_time",
    "reverse",
)
STOP_ONLY = ("stop_speed", "coast_time")
SECOND_ORDER_ONLY = ("natural_frequency", "damping", "lead_time")
DYNAMIC_ONLY = ("actuator_lag", "force_rate")


@dataclass(frozen=True)
class SensorSpec:
    noise: float = 0.0
    quantisation: float = 0.0
    dropout: float = 0.0
    min_range: float = 0.0
    max_range: float = math.inf
    rate_hz: float | None = None


@dataclass(frozen=True)
class SimulationSpec:
    duration: float = 120.0
    seed: int = 1
    integrator: str = "sampled"
    substeps: int = 1
    leader: LeaderSpec = LeaderSpec()
    initial_gaps: tuple[float, ...] = ()  # one per follower
    initial_speeds: tuple[float, ...] = ()  # one per follower
    vehicle: VehicleSpec = VehicleSpec()
    sensor: SensorSpec = SensorSpec()


INTEGRATORS = ("sampled", "accurate")
PROFILES = ("paper", "constant", "csv", *ROAD_PROFILES)
_SECTIONS = {
    "duration",
    "seed",
    "integrator",
    "substeps",
    "leader",
    "initial",
    "vehicle",
    "sensor",
    "v2v",  # the V2V channel: validated by ppc_embedded.sim.v2v.v2v_spec
}


def with_sensor(config: PlatoonConfig, **values: Any) -> PlatoonConfig:
    """A re-validated copy with ``values`` set in ``simulation.sensor`` (other keys kept)."""
    simulation = config.raw.get("simulation") or {}
    return config.replace("simulation", sensor={**(simulation.get("sensor") or {}), **values})


def simulation_spec(config: PlatoonConfig) -> SimulationSpec:
    """Validate ``config.raw["simulation"]`` (defaults where absent) into a SimulationSpec."""
    return _SpecParser(config).parse()


class _SpecParser:
    def __init__(self, config: PlatoonConfig) -> None:
        self.config = config
        self.data = dict(config.raw.get("simulation") or {})

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(f"{self.config.source}: simulation.{key}: {reason}")

    def number(self, value: Any, key: str, *, ge: float | None = None, gt: float | None = None):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise self.error(key, f"must be a finite number, got {value!r}")
        if gt is not None and not value > gt:
            raise self.error(key, f"must be > {gt:g}, got {value!r}")
        if ge is not None and not value >= ge:
            raise self.error(key, f"must be >= {ge:g}, got {value!r}")
        return float(value)

    def mapping(self, key: str, allowed: set[str]) -> dict[str, Any]:
        value = self.data.get(key) or {}
        if not isinstance(value, dict):
            raise self.error(key, f"must be a mapping, got {type(value).__name__}")
        unknown = sorted(set(value) - allowed, key=str)
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", f"unknown key (allowed: {sorted(allowed)})")
        return value

    def interval(self, value: Any, key: str, *, ge: float = 0.0) -> tuple[float, float]:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value, value]
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise self.error(key, f"must be a number or [low, high], got {value!r}")
        low, high = (self.number(v, key, ge=ge) for v in value)
        if low > high:
            raise self.error(key, f"low {low:g} > high {high:g}")
        return low, high

    def per_vehicle(self, value: Any, key: str, default: float) -> tuple[float, ...]:
        n = self.config.vehicles
        if value is None:
            value = default
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value] * n
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.error(key, f"must be a number or a list of {n} numbers, got {value!r}")
        return tuple(self.number(v, key) for v in value)

    def limit(self, v: dict[str, Any], key: str) -> float:
        value = v.get(key)
        return math.inf if value is None else self.number(value, f"vehicle.{key}", gt=0)

    def response(self, v: dict[str, Any]) -> dict[str, Any]:
        """The speed or actuator response keys of ``simulation.vehicle`` (module doc)."""
        wrong = DYNAMIC_ONLY if self.config.mode == "kinematic" else KINEMATIC_ONLY
        for key in wrong:
            if key in v:
                raise self.error(f"vehicle.{key}", f"not used in {self.config.mode} mode")
        found: dict[str, Any] = {
            "dead_time": self.number(v.get("dead_time", 0.0), "vehicle.dead_time", ge=0)
        }
        if self.config.mode == "dynamic":
            found["actuator_lag"] = self.number(
                v.get("actuator_lag", 0.0), "vehicle.actuator_lag", ge=0
            )
            found["force_rate"] = self.limit(v, "force_rate")
            return found
        response = v.get("response", "first")
        if response not in RESPONSES:
            raise self.error("vehicle.response", f"must be one of {', '.join(RESPONSES)}")
        found["response"] = response
        for key in SECOND_ORDER_ONLY:
            if response != "second":
                if key in v:
                    raise self.error(f"vehicle.{key}", "only with response: second")
            elif key == "lead_time":
                found[key] = self.number(v.get(key, 0.0), f"vehicle.{key}", ge=0)
            elif key not in v:
                raise self.error(f"vehicle.{key}", "required by response: second")
            else:
                found[key] = self.number(v[key], f"vehicle.{key}", gt=0)
        found["max_accel"] = self.limit(v, "max_accel")
        found["max_decel"] = self.limit(v, "max_decel")
        for key in ("stop_at_zero", "reverse"):
            value = v.get(key, key == "reverse")
            if not isinstance(value, bool):
                raise self.error(f"vehicle.{key}", f"must be true or false, got {value!r}")
            found[key] = value
        found.update(self.coasting(v, found["stop_at_zero"]))
        return found

    def coasting(self, v: dict[str, Any], stops: bool) -> dict[str, float]:
        """``stop_speed`` and ``coast_time``: how a stopping vehicle ends its stop."""
        if not stops:
            for key in STOP_ONLY:
                if key in v:
                    raise self.error(f"vehicle.{key}", "only with stop_at_zero: true")
            return {}
        speed = self.number(v.get("stop_speed", 0.0), "vehicle.stop_speed", ge=0)
        if speed == 0:
            if "coast_time" in v:
                raise self.error("vehicle.coast_time", "only with stop_speed > 0")
            return {"stop_speed": 0.0}
        if "coast_time" not in v:
            raise self.error("vehicle.coast_time", "required by stop_speed > 0")
        return {
            "stop_speed": speed,
            "coast_time": self.number(v["coast_time"], "vehicle.coast_time", gt=0),
        }

    def parse(self) -> SimulationSpec:
        unknown = sorted(set(self.data) - _SECTIONS, key=str)
        if unknown:
            raise self.error(unknown[0], f"unknown key (allowed: {sorted(_SECTIONS)})")
        from ppc_embedded.sim.v2v import v2v_spec

        v2v_spec(self.config)  # a bad simulation.v2v is an error wherever the section is read
        d = self.data
        duration = self.number(d.get("duration", 120.0), "duration", gt=0)
        seed = d.get("seed", 1)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise self.error("seed", f"must be an integer >= 0, got {seed!r}")
        integrator = d.get("integrator", "sampled")
        if integrator not in INTEGRATORS:
            raise self.error("integrator", f"must be one of {', '.join(INTEGRATORS)}")
        substeps = d.get("substeps", 1)
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise self.error("substeps", f"must be an integer >= 1, got {substeps!r}")

        road = {key for keys in ROAD_PROFILES.values() for key in keys}
        leader = self.mapping("leader", {"profile", "speed", "path", *road})
        profile = leader.get("profile", "paper")
        if profile not in PROFILES:
            raise self.error("leader.profile", f"must be one of {', '.join(PROFILES)}")
        if profile in ROAD_PROFILES:
            values = {k: v for k, v in leader.items() if k != "profile"}
            try:
                parameters = road_leader(profile, values).parameters
            except ValueError as exc:
                key, reason = exc.args
                raise self.error(f"leader.{key}", reason) from None
            road_spec = LeaderSpec(profile=profile, parameters=tuple(sorted(parameters.items())))
        path = leader.get("path")
        if profile == "csv":
            if not isinstance(path, str):
                raise self.error("leader.path", "a csv profile needs a path")
            resolved = Path(path)
            if not resolved.is_absolute():
                resolved = Path(self.config.source).parent / resolved
            path = str(resolved)
        leader_spec = (
            road_spec
            if profile in ROAD_PROFILES
            else LeaderSpec(
                profile=profile,
                speed=self.number(leader.get("speed", 0.0), "leader.speed"),
                path=path,
            )
        )

        initial = self.mapping("initial", {"gaps", "speeds"})
        desired = [f.desired_gap for f in self.config.funnels]
        gaps = initial.get("gaps")
        gaps = tuple(desired) if gaps is None else self.per_vehicle(gaps, "initial.gaps", 0.0)
        problems = self.config.check_initial_gaps(list(gaps))
        if problems:
            raise self.error("initial.gaps", "; ".join(problems))

        v = self.mapping("vehicle", set(VehicleSpec.__dataclass_fields__))
        defaults = VehicleSpec()
        vehicle = VehicleSpec(
            mass=self.interval(v.get("mass", defaults.mass), "vehicle.mass", ge=1e-9),
            drag_linear=self.number(
                v.get("drag_linear", defaults.drag_linear), "vehicle.drag_linear", ge=0
            ),
            drag_quadratic=self.number(
                v.get("drag_quadratic", defaults.drag_quadratic), "vehicle.drag_quadratic", ge=0
            ),
            disturbance_amplitude=self.interval(
                v.get("disturbance_amplitude", defaults.disturbance_amplitude),
                "vehicle.disturbance_amplitude",
            ),
            disturbance_frequency=self.interval(
                v.get("disturbance_frequency", defaults.disturbance_frequency),
                "vehicle.disturbance_frequency",
            ),
            disturbance_phase=self.interval(
                v.get("disturbance_phase", defaults.disturbance_phase), "vehicle.disturbance_phase"
            ),
            motor_lag=self.number(
                v.get("motor_lag", defaults.motor_lag), "vehicle.motor_lag", gt=0
            ),
            max_speed=self.number(
                v.get("max_speed", defaults.max_speed), "vehicle.max_speed", gt=0
            ),
            **self.response(v),
        )
        if vehicle.mass[0] <= 0:
            raise self.error("vehicle.mass", "must be > 0")
        co = self.config.cooperation
        if integrator == "accurate" and co is not None and co.needs_distance:
            raise self.error(
                "integrator",
                "accurate cannot relay cooperative.leader_distance_weight (it needs the ticks of a "
                "sampled loop): use sampled",
            )
        if integrator == "accurate" and not vehicle.paper:
            raise self.error(
                "integrator",
                "accurate needs the paper's vehicles (no dead_time, limits, second-order "
                "response or actuator lag): use sampled",
            )

        s = self.mapping("sensor", set(SensorSpec.__dataclass_fields__))
        max_range = s.get("max_range")
        rate = s.get("rate_hz")
        sensor = SensorSpec(
            noise=self.number(s.get("noise", 0.0), "sensor.noise", ge=0),
            quantisation=self.number(s.get("quantisation", 0.0), "sensor.quantisation", ge=0),
            dropout=self.number(s.get("dropout", 0.0), "sensor.dropout", ge=0),
            min_range=self.number(s.get("min_range", 0.0), "sensor.min_range", ge=0),
            max_range=math.inf
            if max_range is None
            else self.number(max_range, "sensor.max_range", gt=0),
            rate_hz=None if rate is None else self.number(rate, "sensor.rate_hz", gt=0),
        )
        if not sensor.dropout < 1:
            raise self.error("sensor.dropout", "must be < 1")
        if not sensor.min_range < sensor.max_range:
            raise self.error("sensor.max_range", "must be > min_range")
        return SimulationSpec(
            duration=duration,
            seed=seed,
            integrator=integrator,
            substeps=substeps,
            leader=leader_spec,
            initial_gaps=gaps,
            initial_speeds=self.per_vehicle(initial.get("speeds"), "initial.speeds", 0.0),
            vehicle=vehicle,
            sensor=sensor,
        )
