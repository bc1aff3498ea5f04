"""YAML configuration: parsed once into frozen, validated objects.

Every error is a :class:`ConfigError` naming the file, the key and the reason, e.g.
``config/x.yaml: funnel.rho_inf: must be > 0 and < max(m_lower, m_upper) = 3.8, got 5``.
Unknown keys are rejected (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import copy
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ppc_embedded.controller import VehicleController
from ppc_embedded.law import funnel_bounds
from ppc_embedded.parameters import (
    ARCHITECTURES,
    FALLBACKS,
    MODES,
    Cooperation,
    Funnel,
    VelocityFunnel,
)

__all__ = ["ConfigError", "Guards", "PlatoonConfig", "load_config", "parse_config", "read_yaml"]


class ConfigError(ValueError):
    """A configuration file or mapping is invalid; the message names file, key and reason."""


# key -> (default, description). ``REQUIRED`` marks keys without a default.
REQUIRED = object()
SCHEMA: dict[str, dict[str, Any]] = {
    "platoon": {
        "vehicles": REQUIRED,  # N followers
        "architecture": REQUIRED,  # pf | bd
        "mode": REQUIRED,  # dynamic | kinematic
        "rate_hz": REQUIRED,  # controller tick rate
        "desired_gap": REQUIRED,  # Delta_{i-1,i} [m]
        "collision_gap": REQUIRED,  # Delta_col [m]
        "connectivity_gap": REQUIRED,  # Delta_con [m]
        "headway": 0.0,  # h [s]: desired gap d_0 + h v_i (0: the paper's constant spacing)
    },
    "funnel": {"rho_inf": REQUIRED, "decay": REQUIRED, "m_lower": None, "m_upper": None},
    "velocity_funnel": {"a": 2.0, "b": 0.0, "c": 0.1, "decay": 0.1},
    # ki [N/m] (not in the paper): integral action on the velocity error, dynamic mode only,
    # see VehicleController; limits.integral [N] clamps its force (null: limits.output)
    "gains": {"kp": REQUIRED, "kv": 1.0, "ki": 0.0},
    "limits": {"output": None, "rate": None, "integral": None},
    "guards": {
        "input_timeout": 0.1,
        "safe_command": 0.0,
        "max_range": 1000.0,
        "max_speed": 100.0,
        "funnel_clamp": 1.0e-3,
    },
    # V2V feed-forward (not in the paper), see parameters.Cooperation; absent = the paper's law
    "cooperative": {
        "leader_speed_weight": 0.0,  # weight of v_0 in v_d, [0, 1]
        "predecessor_speed_weight": 0.0,  # weight of v_{i-1} in v_d, [0, 1]; sum <= 1
        "leader_accel_gain": 0.0,  # a_0 gain: kg on u (dynamic) or s on v_d (kinematic)
        "predecessor_accel_gain": 0.0,  # a_{i-1} gain, same units
        "timeout": 0.5,  # s: older V2V information is lost -> fallback, flag V2V_LOST
        "extrapolate": True,  # the leader's speed brought to now: v_0 + a_0 * age
        "fallback": "hold",  # hold | range_rate: what replaces lost V2V, see Cooperation
        "fallback_kp": 20.0,  # hold: kp of the wide funnel (rho = 1) while degraded
        "recovery_time": 0.0,  # hold: min s of wide funnel after V2V returns (and |e| <= rho_inf)
        "range_rate_filter": 0.05,  # s, low-pass time constant of the range rate
        "fallback_filter": 1.0,  # s, low-pass of the fallback's predecessor speed estimate
        "max_accel": 20.0,  # m/s^2: larger received |a| is rejected (counts 0)
        "blend_time": 0.0,  # s: a new message's change of v_ff fades in (0: at once)
        "leader_distance_weight": 0.0,  # of the predecessor's distance error to the leader, [0, 1]
        "max_distance_error": 1.0,  # m: the funnel takes up at most this of the received error
    },
}
#: keys renamed in 0.2 (issue 19: a weight is named as one) -> their new names
RENAMED = {
    "cooperative": {
        "leader_speed": "leader_speed_weight",
        "predecessor_speed": "predecessor_speed_weight",
        "leader_accel": "leader_accel_gain",
        "predecessor_accel": "predecessor_accel_gain",
        "leader_distance": "leader_distance_weight",
    }
}
OPTIONAL_SECTIONS = (
    "velocity_funnel",
    "limits",
    "guards",
    "vehicles",
    "simulation",
    "cooperative",
)
VEHICLE_OVERRIDES = ("desired_gap", "m_lower", "m_upper", "rho_inf", "decay", "kp", "kv")


@dataclass(frozen=True)
class Guards:
    """Input and output guards of :class:`VehicleController` (see its docstring)."""

    input_timeout: float = 0.1  # s
    safe_command: float = 0.0  # N (dynamic) or m/s (kinematic)
    max_range: float = 1000.0  # m, larger gaps are rejected as out of sensor range
    max_speed: float = 100.0  # m/s, larger |speed| is rejected
    funnel_clamp: float = 1.0e-3  # xi is clamped to (1 - funnel_clamp) of the funnel edge


@dataclass(frozen=True)
class PlatoonConfig:
    """A validated platoon: N followers, their funnels, gains, limits and guards."""

    source: str
    vehicles: int
    architecture: str
    mode: str
    rate_hz: float
    collision_gap: float
    connectivity_gap: float
    funnels: tuple[Funnel, ...]  # index 0 is follower 1
    kp: tuple[float, ...]
    kv: tuple[float, ...]
    velocity_funnel: VelocityFunnel
    output_limit: float  # |u| [N] or |v_d| [m/s]; inf when unlimited
    rate_limit: float | None
    guards: Guards
    raw: Mapping[str, Any] = field(repr=False, compare=False)
    cooperation: Cooperation | None = None  # the ``cooperative:`` section; None = paper's law
    headway: float = 0.0  # s, constant time headway of every funnel (0: constant spacing)
    ki: float = 0.0  # integral action on the velocity error (0: the paper's law)
    integral_limit: float = math.inf  # |integral force| [N]

    @property
    def unit(self) -> str:
        """Unit of the controller output."""
        return "N" if self.mode == "dynamic" else "m/s"

    def funnel(self, i: int) -> Funnel:
        """Position funnel of follower ``i`` (1..N)."""
        self._check_index(i)
        return self.funnels[i - 1]

    def controller(self, i: int, **kwargs: Any) -> VehicleController:
        """A fresh :class:`VehicleController` for follower ``i`` (1..N).

        Under BD, follower i < N also gets follower i+1's funnel (eq. v_d_bidirectional).
        ``kwargs`` are passed through (for example an injected ``clock``).
        """
        self._check_index(i)
        rear = self.funnels[i] if self.architecture == "bd" and i < self.vehicles else None
        g = self.guards
        return VehicleController(
            self.funnels[i - 1],
            kp=self.kp[i - 1],
            kv=self.kv[i - 1],
            architecture=self.architecture,
            mode=self.mode,
            rear=rear,
            velocity_funnel=self.velocity_funnel,
            output_limit=self.output_limit,
            rate_limit=self.rate_limit,
            input_timeout=g.input_timeout,
            safe_command=g.safe_command,
            max_range=g.max_range,
            max_speed=g.max_speed,
            funnel_clamp=g.funnel_clamp,
            cooperation=self.cooperation,
            ki=self.ki,
            integral_limit=self.integral_limit,
            **kwargs,
        )

    def check_initial_gaps(self, gaps: Sequence[float]) -> list[str]:
        """Problems that forbid engaging with these gaps (empty list: OK to engage).

        Checks Assumption A1 (``Delta_col < gap_i < Delta_con``) and that every initial error
        lies inside its funnel at t = 0, eq. (pp_t_zero), which overridden M's can make stricter
        (with a time headway: at standstill, where the desired gap is ``desired_gap``).
        """
        if len(gaps) != self.vehicles:
            return [f"expected {self.vehicles} gaps, got {len(gaps)}"]
        problems = []
        for i, (gap, funnel) in enumerate(zip(gaps, self.funnels, strict=True), start=1):
            if isinstance(gap, bool) or not (isinstance(gap, numbers.Real) and math.isfinite(gap)):
                problems.append(f"vehicle {i}: gap {gap!r} is not a finite number")
            elif not self.collision_gap < gap < self.connectivity_gap:
                problems.append(
                    f"vehicle {i}: gap {gap:.4g} m is outside (Delta_col, Delta_con) = "
                    f"({self.collision_gap:g}, {self.connectivity_gap:g}) m (Assumption A1)"
                )
            elif not funnel.contains(gap, 0.0):
                problems.append(
                    f"vehicle {i}: gap {gap:.4g} m is outside the initial funnel "
                    f"({funnel.desired_gap - funnel.m_lower:g}, "
                    f"{funnel.desired_gap + funnel.m_upper:g}) m (eq. pp_t_zero)"
                )
        return problems

    def check_vehicle_gaps(
        self, i: int, front_gap: float | None, rear_gap: float | None = None
    ) -> list[str]:
        """:meth:`check_initial_gaps` for what follower ``i``'s own sensors measure: its front
        gap and, under BD (i < N), its rear gap, i.e. follower i+1's front gap."""
        self._check_index(i)
        gaps: list[float | None] = [f.desired_gap for f in self.funnels]
        gaps[i - 1] = math.nan if front_gap is None else front_gap
        if self.architecture == "bd" and i < self.vehicles:
            gaps[i] = math.nan if rear_gap is None else rear_gap
        return self.check_initial_gaps(gaps)

    def replace(self, section: str = "platoon", **values: Any) -> PlatoonConfig:
        """A re-validated copy with ``values`` set in ``section`` (e.g. ``vehicles=25``)."""
        data = copy.deepcopy(dict(self.raw))
        data[section] = {**(data.get(section) or {}), **values}
        return parse_config(data, self.source)

    def _check_index(self, i: int) -> None:
        if not 1 <= i <= self.vehicles:
            raise IndexError(f"vehicle index must be in 1..{self.vehicles}, got {i}")


def read_yaml(path: str | Path) -> Any:
    """The YAML document at ``path``; unreadable or invalid YAML is one ConfigError naming it."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {' '.join(str(exc).split())}") from exc


def load_config(path: str | Path) -> PlatoonConfig:
    """Read and validate a YAML platoon configuration."""
    return parse_config(read_yaml(path), str(path))


def parse_config(data: Any, source: str = "<config>") -> PlatoonConfig:
    """Validate an already-loaded mapping (as from YAML) into a :class:`PlatoonConfig`."""
    return _Parser(source).parse(data)


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(f"{self.source}: {key}: {reason}")

    # --- typed accessors ----------------------------------------------------------------------
    def mapping(self, value: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.error(key, f"must be a mapping, got {type(value).__name__}")
        return value

    def section(self, data: Mapping[str, Any], name: str) -> dict[str, Any]:
        """The section with defaults filled in; unknown or missing required keys raise."""
        given = self.mapping(data.get(name) or {}, name)
        schema = SCHEMA[name]
        for old, new in RENAMED.get(name, {}).items():
            if old in given:
                raise self.error(f"{name}.{old}", f"renamed to {name}.{new} in 0.2.0")
        unknown = sorted(set(given) - set(schema), key=str)
        if unknown:
            raise self.error(f"{name}.{unknown[0]}", f"unknown key (allowed: {', '.join(schema)})")
        out = {}
        for key, default in schema.items():
            if key in given:
                out[key] = given[key]
            elif default is REQUIRED:
                raise self.error(f"{name}.{key}", "required key is missing")
            else:
                out[key] = default
        return out

    def number(
        self,
        value: Any,
        key: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        allow_inf: bool = False,
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, got {value!r}")
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise self.error(key, f"must be finite, got {value!r}")
        if gt is not None and not value > gt:
            raise self.error(key, f"must be > {gt:g}, got {value:g}")
        if ge is not None and not value >= ge:
            raise self.error(key, f"must be >= {ge:g}, got {value:g}")
        return value

    def choice(self, value: Any, key: str, options: Sequence[str]) -> str:
        if value not in options:
            raise self.error(key, f"must be one of {', '.join(options)}, got {value!r}")
        return value

    # --- the document ---------------------------------------------------------------------------
    def parse(self, data: Any) -> PlatoonConfig:
        data = self.mapping(data, "<top level>")
        allowed = (*SCHEMA, *OPTIONAL_SECTIONS)
        unknown = sorted(set(data) - set(allowed), key=str)
        if unknown:
            raise self.error(str(unknown[0]), f"unknown section (allowed: {', '.join(allowed)})")
        platoon = self.section(data, "platoon")
        vehicles = platoon["vehicles"]
        if isinstance(vehicles, bool) or not isinstance(vehicles, int) or vehicles < 1:
            raise self.error("platoon.vehicles", f"must be an integer >= 1, got {vehicles!r}")
        architecture = self.choice(platoon["architecture"], "platoon.architecture", ARCHITECTURES)
        mode = self.choice(platoon["mode"], "platoon.mode", MODES)
        rate_hz = self.number(platoon["rate_hz"], "platoon.rate_hz", gt=0)
        collision = self.number(platoon["collision_gap"], "platoon.collision_gap", gt=0)
        connectivity = self.number(platoon["connectivity_gap"], "platoon.connectivity_gap", gt=0)
        if not collision < connectivity:
            raise self.error(
                "platoon.connectivity_gap",
                f"must be > collision_gap = {collision:g}, got {connectivity:g}",
            )
        guard_values = self.section(data, "guards")
        guards = Guards(
            input_timeout=self.number(guard_values["input_timeout"], "guards.input_timeout", ge=0),
            safe_command=self.number(guard_values["safe_command"], "guards.safe_command"),
            max_range=self.number(guard_values["max_range"], "guards.max_range", gt=0),
            max_speed=self.number(guard_values["max_speed"], "guards.max_speed", gt=0),
            funnel_clamp=self.number(guard_values["funnel_clamp"], "guards.funnel_clamp", gt=0),
        )
        if not guards.funnel_clamp < 1:
            raise self.error("guards.funnel_clamp", f"must be < 1, got {guards.funnel_clamp:g}")
        headway = self.number(platoon["headway"], "platoon.headway", ge=0)
        if headway and (architecture != "pf" or mode != "dynamic"):
            raise self.error(
                "platoon.headway",
                "a time headway needs architecture: pf and mode: dynamic (the own speed is an "
                "input of the spacing; BD's rear term would need the follower's speed)",
            )
        spacing = (headway, guards.max_speed)
        funnel = self.section(data, "funnel")
        gains = self.section(data, "gains")
        base = {
            "desired_gap": platoon["desired_gap"],
            "m_lower": funnel["m_lower"],
            "m_upper": funnel["m_upper"],
            "rho_inf": funnel["rho_inf"],
            "decay": funnel["decay"],
            "kp": gains["kp"],
            "kv": gains["kv"],
        }
        keys = {
            "desired_gap": "platoon.desired_gap",
            "m_lower": "funnel.m_lower",
            "m_upper": "funnel.m_upper",
            "rho_inf": "funnel.rho_inf",
            "decay": "funnel.decay",
            "kp": "gains.kp",
            "kv": "gains.kv",
        }
        overrides = self.vehicle_overrides(data.get("vehicles"), vehicles)
        funnels, kps, kvs = [], [], []
        for i in range(1, vehicles + 1):
            values = dict(base)
            where = dict(keys)
            for key, value in overrides.get(i, {}).items():
                values[key] = value
                where[key] = f"vehicles.{i}.{key}"
            funnels.append(self.funnel(values, where, collision, connectivity, spacing))
            kps.append(self.number(values["kp"], where["kp"], gt=0))
            kvs.append(self.number(values["kv"], where["kv"], gt=0))

        vf = self.section(data, "velocity_funnel")
        velocity_funnel = self.build(
            VelocityFunnel,
            "velocity_funnel",
            {k: self.number(v, f"velocity_funnel.{k}") for k, v in vf.items()},
        )
        limits = self.section(data, "limits")
        output_limit = (
            math.inf
            if limits["output"] is None
            else self.number(limits["output"], "limits.output", gt=0)
        )
        rate_limit = (
            None if limits["rate"] is None else self.number(limits["rate"], "limits.rate", gt=0)
        )
        ki = self.number(gains["ki"], "gains.ki", ge=0)
        if ki and mode != "dynamic":
            raise self.error("gains.ki", "integral action needs mode: dynamic (a velocity stage)")
        integral_limit = (
            output_limit
            if limits["integral"] is None
            else self.number(limits["integral"], "limits.integral", gt=0)
        )
        widest = max(f.desired_gap for f in funnels)
        if not guards.max_range > widest:
            raise self.error(
                "guards.max_range",
                f"{guards.max_range:g} m does not exceed the desired gap {widest:g} m: every "
                "range sample would be rejected and the controller could never engage",
            )
        if abs(guards.safe_command) > output_limit:
            raise self.error(
                "guards.safe_command",
                f"|{guards.safe_command:g}| exceeds limits.output = {output_limit:g}",
            )
        cooperation = (
            self.cooperation(data, headway, architecture)
            if data.get("cooperative") is not None
            else None
        )
        if "simulation" in data:
            self.mapping(data["simulation"], "simulation")  # validated by ppc_embedded.sim
        return PlatoonConfig(
            source=self.source,
            vehicles=vehicles,
            architecture=architecture,
            mode=mode,
            rate_hz=rate_hz,
            collision_gap=collision,
            connectivity_gap=connectivity,
            funnels=tuple(funnels),
            kp=tuple(kps),
            kv=tuple(kvs),
            velocity_funnel=velocity_funnel,
            output_limit=output_limit,
            rate_limit=rate_limit,
            guards=guards,
            raw=copy.deepcopy(dict(data)),
            cooperation=cooperation,
            headway=headway,
            ki=ki,
            integral_limit=integral_limit,
        )

    def cooperation(
        self, data: Mapping[str, Any], headway: float, architecture: str
    ) -> Cooperation:
        """The ``cooperative:`` section (``leader_distance_weight`` needs PF and no headway)."""
        values = self.section(data, "cooperative")
        out: dict[str, Any] = {}
        for key, value in values.items():
            where = f"cooperative.{key}"
            if key == "extrapolate":
                if not isinstance(value, bool):
                    raise self.error(where, f"must be true or false, got {value!r}")
                out[key] = value
            elif key == "fallback":
                out[key] = self.choice(value, where, FALLBACKS)
            elif key in ("timeout", "max_accel", "fallback_kp", "max_distance_error"):
                out[key] = self.number(value, where, gt=0)
            else:
                out[key] = self.number(value, where, ge=0)
        for key in ("leader_speed_weight", "predecessor_speed_weight", "leader_distance_weight"):
            if out[key] > 1:
                raise self.error(f"cooperative.{key}", f"must be <= 1, got {out[key]:g}")
        if out["leader_distance_weight"] and not (headway == 0.0 and architecture == "pf"):
            raise self.error(
                "cooperative.leader_distance_weight",
                "needs architecture: pf and platoon.headway: 0",
            )  # (its need of leader_speed_weight > 0 is Cooperation's own check)
        return self.build(Cooperation, "cooperative", out)

    def vehicle_overrides(self, value: Any, vehicles: int) -> dict[int, dict[str, Any]]:
        if value is None:
            return {}
        value = self.mapping(value, "vehicles")
        out = {}
        for index, entry in value.items():
            if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= vehicles:
                raise self.error(
                    f"vehicles.{index}", f"no such follower (platoon.vehicles = {vehicles})"
                )
            entry = self.mapping(entry, f"vehicles.{index}")
            for key in entry:
                if key not in VEHICLE_OVERRIDES:
                    raise self.error(
                        f"vehicles.{index}.{key}",
                        f"not overridable per vehicle (allowed: {', '.join(VEHICLE_OVERRIDES)})",
                    )
            out[index] = dict(entry)
        return out

    def funnel(
        self,
        values: dict[str, Any],
        where: dict[str, str],
        collision: float,
        connectivity: float,
        spacing: tuple[float, float],
    ) -> Funnel:
        """One follower's funnel; ``spacing = (headway, top speed)`` (the speed guard)."""
        gap = self.number(values["desired_gap"], where["desired_gap"], gt=0)
        if not collision < gap < connectivity:
            raise self.error(
                where["desired_gap"],
                f"must lie strictly between collision_gap = {collision:g} and "
                f"connectivity_gap = {connectivity:g}, got {gap:g}",
            )
        headway, top_speed = spacing
        band = funnel_bounds(gap, collision, connectivity, headway, top_speed)
        if headway and not min(band) > 0.0:
            reach = headway * top_speed
            raise self.error(
                "platoon.headway",
                f"{where['desired_gap']} -+ headway * guards.max_speed = {gap:g} -+ {headway:g} "
                f"* {top_speed:g} = {gap - reach:g}..{gap + reach:g} m must lie inside "
                f"(collision_gap, connectivity_gap) = ({collision:g}, {connectivity:g}) m (the "
                "desired gap at every admitted speed; lower guards.max_speed to the platoon's "
                "top speed, or the headway)",
            )
        limits = dict(zip(("m_lower", "m_upper"), band, strict=True))
        bounds = {}
        for key, limit in limits.items():
            if values[key] is None:
                bounds[key] = limit
                continue
            bounds[key] = self.number(values[key], where[key], gt=0)
            if bounds[key] > limit * (1 + 1e-12):
                side = "collisions" if key == "m_lower" else "connectivity loss"
                raise self.error(
                    where[key],
                    f"{bounds[key]:g} exceeds {limit:g} (eq. M_upper+lower): the funnel would "
                    f"admit {side}",
                )
        rho_inf = self.number(values["rho_inf"], where["rho_inf"], gt=0)
        decay = self.number(values["decay"], where["decay"], gt=0)
        return self.build(
            Funnel,
            where["rho_inf"],
            {"desired_gap": gap, **bounds, "rho_inf": rho_inf, "decay": decay, "headway": headway},
        )

    def build(self, cls: type, key: str, values: dict[str, Any]) -> Any:
        """Construct ``cls(**values)``, turning its ValueError into a ConfigError at ``key``."""
        try:
            return cls(**values)
        except ValueError as exc:
            raise self.error(key, str(exc)) from None
