"""``ppc campaign CONFIG --campaign FILE.yaml``: a config over many drawn scenarios, on Dask.

The campaign file describes the scenario space; every run is one draw from it, made with its own
``numpy.random.SeedSequence(seed, spawn_key=(run,))``, so the same file and seed give the same
runs whatever the order they run in, and more runs extend a campaign without changing the first
ones::

    runs: 1000                      # draws (--runs overrides)
    seed: 1                         # campaign seed (--seed overrides)
    parameters:                     # dotted paths into the config, set in every run
      simulation.duration: 60.0                      # a value: fixed
      simulation.sensor.noise: {uniform: [0.0, 0.01]}    # a range: uniform
      simulation.sensor.dropout: {choice: [0.0, 0.05]}   # a list: one of them
      platoon.rate_hz: {choice: [50, 100]}
      simulation.initial.gaps: {uniform: [3.5, 4.5], per_vehicle: true}  # one draw per vehicle
    leaders:                        # one per run, uniformly; absent: the config's leader
      - {profile: paper}
      - {profile: constant, speed: 20.0}
      - {profile: random, max_speed: 30, max_accel: 2.0, max_jerk: 1.0}
    faults:                         # injected into the per-vehicle controllers' inputs
      - {kind: sensor_dropout, probability: 0.5, vehicle: {choice: [1, 5, 10]},
         sensor: front, start: {uniform: [10, 100]}, duration: {uniform: [0.05, 1.0]}}

Parameters are drawn in the order given (a ``per_vehicle`` list has as many entries as
``platoon.vehicles`` has by then). ``simulation.seed`` (the vehicles' masses, disturbances and
sensor noise) is drawn per run unless the file fixes it. ``random`` leaders are smooth profiles
within speed, acceleration and jerk bounds (:func:`random_leader_profile`), given to the
simulator as a ``csv`` leader. Every
run's config is re-validated (:func:`~ppc_embedded.config.parse_config` and the simulation
section) before anything runs: a bad draw is a :class:`ConfigError` naming the campaign file,
the run and the key. Results: one Parquet row per run (:data:`METRIC_COLUMNS` and one column per
drawn parameter), the report of :mod:`ppc_embedded.sim.report`, and the worst runs as YAML files
that ``ppc simulate`` replays.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import hashlib
import json
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ppc_embedded.config import ConfigError, PlatoonConfig, load_config, parse_config
from ppc_embedded.sim.leaders import PROFILES as ROAD_PROFILES
from ppc_embedded.sim.report import CONFIDENCE, DEFAULT_TARGET
from ppc_embedded.sim.scenario import simulation_spec

__all__ = [
    "METRIC_COLUMNS",
    "Campaign",
    "Fault",
    "RunCase",
    "add_arguments",
    "load_campaign",
    "random_leader_profile",
    "run",
    "simulate_case",
]

# column -> Arrow type name; one row per run besides the drawn parameters
METRIC_COLUMNS = {
    "run": "int64",
    "digest": "string",
    "held": "bool",  # every position and velocity funnel held
    "gaps_ok": "bool",  # Delta_col < gap < Delta_con throughout
    "first_violation_t": "float64",  # s, NaN if held
    "first_violation_vehicle": "int64",  # 1..N, null if held
    "margin": "float64",  # smallest funnel margin of the true gaps (< 0: left the funnel)
    "margin_vehicle": "int64",
    "collision": "bool",  # a gap reached Delta_col
    "min_gap": "float64",
    "min_gap_vehicle": "int64",  # whose gap it was (1..N)
    "max_gap": "float64",
    "peak_u": "float64",  # max |output| over vehicles and ticks
    "saturation": "float64",  # largest share of ticks with a vehicle's output at its limit
    "e_ts": "float64",
    "e_ss": "float64",
    "peak_error": "float64",  # max_i max |e_i| for t >= t_s (api item 3; NaN before it)
    "amplification_inf": "float64",
    "amplification_l2": "float64",
    "string_stable": "bool",
    "leader_peak_accel": "float64",  # m/s^2, the leader's largest acceleration
    "leader_peak_decel": "float64",  # m/s^2, its largest deceleration
    "mass_min": "float64",  # kg, the lightest and heaviest follower drawn (dynamic mode)
    "mass_max": "float64",
    "vehicle_seconds": "float64",  # N * simulated duration
    "wall_s": "float64",
    "error": "string",  # null unless the run failed
}
FAULT_KINDS = ("sensor_dropout",)
PROFILE_STEP = 0.05  # s between the samples of a random leader profile
RECORD_HZ = 1.0  # runs keep only their metrics (computed on every tick); replays record more
SCENARIO_COLUMNS = ("leader_peak_accel", "leader_peak_decel", "mass_min", "mass_max")
WORLD_KEYS = ("platoon.vehicles",)  # besides simulation.*: what a certifying campaign may vary
CERTIFY_FILE = "certify.yaml"  # in the shipped campaigns/: which campaigns certify which config


# --- the campaign file ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Draw:
    """A distribution of one value: ``fixed``, ``uniform`` [low, high] or ``choice`` [...]."""

    kind: str
    values: tuple
    per_vehicle: bool = False

    def sample(self, rng: np.random.Generator, vehicles: int) -> Any:
        if self.per_vehicle:
            return [self._one(rng) for _ in range(vehicles)]
        return self._one(rng)

    def _one(self, rng: np.random.Generator) -> Any:
        if self.kind == "uniform":
            return float(rng.uniform(*self.values))
        if self.kind == "choice":
            return copy.deepcopy(self.values[int(rng.integers(len(self.values)))])
        return copy.deepcopy(self.values[0])


@dataclass(frozen=True)
class Fault:
    """A sensor giving no reading to ``vehicle`` (1..N) during ``[start, start + duration)``."""

    kind: str
    vehicle: int
    sensor: str  # front | rear
    start: float
    duration: float

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    probability: float
    vehicle: Draw
    sensor: str
    start: Draw
    duration: Draw


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: the base config and the scenario space around it."""

    base: PlatoonConfig
    source: str  # the campaign file (or "<cli>")
    runs: int
    seed: int
    parameters: dict[str, Draw] = field(default_factory=dict)
    leaders: tuple[dict, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    raw: dict = field(default_factory=dict, repr=False)
    target: float = DEFAULT_TARGET  # the Clopper-Pearson bound an OK verdict needs

    @property
    def digest(self) -> str:
        """sha256 of the base config and the scenario space (not ``runs``: more runs extend; not
        ``target``: it judges the runs, it does not change them)."""
        text = json.dumps(
            {
                "config": self.base.raw,
                "campaign": {k: v for k, v in self.raw.items() if k not in ("runs", "target")},
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def case(self, index: int) -> RunCase:
        """Run ``index``: its drawn parameters and its validated config (as raw data)."""
        if not 0 <= index < self.runs:
            raise IndexError(f"run index must be in 0..{self.runs - 1}, got {index}")
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(index,)))
        n = self.base.vehicles
        raw = copy.deepcopy(dict(self.base.raw))
        simulation = raw.setdefault("simulation", {})
        leader_path = (simulation.get("leader") or {}).get("path")
        if leader_path and not Path(leader_path).is_absolute():  # keep it valid from anywhere
            resolved = (Path(self.base.source).parent / leader_path).resolve()
            simulation["leader"]["path"] = str(resolved)
        values: dict[str, Any] = {}
        if "simulation.seed" not in self.parameters:
            values["simulation.seed"] = int(rng.integers(2**31))
        random_leader = None
        if self.leaders:
            entry = self.leaders[int(rng.integers(len(self.leaders)))]
            values["leader"] = entry["profile"]
            if entry["profile"] == "random":
                random_leader = (copy.deepcopy(entry), int(rng.integers(2**63)))
                leader = {"profile": "csv", "path": "<random>"}
            else:
                leader = {}
                for key, value in entry.items():
                    if isinstance(value, Draw):  # a road profile's parameter, a column
                        value = values[f"leader.{key}"] = value.sample(rng, n)
                    leader[key] = copy.deepcopy(value)
            simulation["leader"] = leader
        for path, draw in self.parameters.items():  # in order: platoon.vehicles before lists
            vehicles = (raw.get("platoon") or {}).get("vehicles")
            values[path] = draw.sample(rng, vehicles if isinstance(vehicles, int) else n)
            try:
                _set_dotted(raw, path, values[path])
            except ConfigError as exc:
                raise ConfigError(f"{self.source}: parameters.{path}: {exc}") from None
        faults = []
        for k, spec in enumerate(self.faults):
            name = f"fault{k}.{spec.kind}"
            on = bool(rng.random() < spec.probability)
            fault = Fault(
                spec.kind,
                int(spec.vehicle.sample(rng, n)),
                spec.sensor,
                float(spec.start.sample(rng, n)),
                float(spec.duration.sample(rng, n)),
            )
            values[f"{name}.vehicle"] = fault.vehicle if on else None
            values[f"{name}.start"] = fault.start if on else math.nan
            values[f"{name}.duration"] = fault.duration if on else math.nan
            if on:
                faults.append(fault)
        if "simulation.seed" not in self.parameters:
            simulation["seed"] = values["simulation.seed"]
        case = RunCase(index, raw, self.base.source, values, random_leader, tuple(faults))
        try:
            config = case.config()
        except ConfigError as exc:
            raise ConfigError(f"{self.source}: run {index}: {exc}") from None
        for fault in faults:
            if not 1 <= fault.vehicle <= config.vehicles:
                raise ConfigError(
                    f"{self.source}: run {index}: faults: vehicle {fault.vehicle} is not in "
                    f"1..{config.vehicles}"
                )
        return case


def _set_dotted(raw: dict, path: str, value: Any) -> None:
    *parents, key = path.split(".")
    node = raw
    for name in parents:
        child = node.get(name)
        if child is None:
            child = node[name] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"{name} is {child!r}, not a mapping")
        node = child
    node[key] = value


def load_campaign(
    config: PlatoonConfig,
    path: str | Path | None = None,
    *,
    runs: int | None = None,
    seed: int | None = None,
    duration: float | None = None,
    target: float | None = None,
) -> Campaign:
    """Read and validate a campaign file (``None``: vehicle draws only); see the module doc.
    ``runs``, ``seed``, ``duration`` (``simulation.duration`` of every run) and ``target`` (the
    bound an OK verdict needs) override it."""
    source = str(path) if path is not None else "<cli>"
    data: Any = {}
    if path is not None:
        try:
            data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
        except OSError as exc:
            raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
        except yaml.YAMLError as exc:
            raise ConfigError(f"{source}: not valid YAML: {exc}") from exc
    parser = _CampaignParser(source)
    if duration is not None and isinstance(data, Mapping):
        given = data.get("parameters") or {}
        data = {**data, "parameters": {**given} if isinstance(given, Mapping) else given}
        if isinstance(data["parameters"], dict):
            data["parameters"]["simulation.duration"] = duration
    campaign = parser.parse(config, data)
    overrides = {k: v for k, v in (("runs", runs), ("seed", seed)) if v is not None}
    if overrides:
        raw = {**campaign.raw, **overrides}
        campaign = replace(
            campaign,
            raw=raw,
            runs=parser.count(raw.get("runs"), "runs", 1),
            seed=parser.count(raw.get("seed"), "seed", 0),
        )
    if target is not None:
        campaign = replace(campaign, target=parser.target(target))
    campaign.case(0)  # a first validation of the space; every case validates itself
    return campaign


class _CampaignParser:
    KEYS = ("runs", "seed", "target", "parameters", "leaders", "faults")

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(f"{self.source}: {key}: {reason}")

    def count(self, value: Any, key: str, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.error(key, f"must be an integer >= {low}, got {value!r}")
        return value

    def number(self, value: Any, key: str) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise self.error(key, f"must be a finite number, got {value!r}")
        return float(value)

    def draw(self, value: Any, key: str) -> Draw:
        if not isinstance(value, Mapping):
            return Draw("fixed", (value,))
        unknown = sorted(set(value) - {"uniform", "choice", "per_vehicle"}, key=str)
        kinds = [k for k in ("uniform", "choice") if k in value]
        if unknown or len(kinds) != 1:
            raise self.error(key, "a distribution is {uniform: [low, high]} or {choice: [...]}")
        kind = kinds[0]
        per_vehicle = value.get("per_vehicle", False)
        if not isinstance(per_vehicle, bool):
            raise self.error(f"{key}.per_vehicle", f"must be true or false, got {per_vehicle!r}")
        options = value[kind]
        if kind == "uniform":
            if not isinstance(options, list) or len(options) != 2:
                raise self.error(f"{key}.uniform", f"must be [low, high], got {options!r}")
            low, high = (self.number(v, f"{key}.uniform") for v in options)
            if low > high:
                raise self.error(f"{key}.uniform", f"low {low:g} > high {high:g}")
            return Draw(kind, (low, high), per_vehicle)
        if not isinstance(options, list) or not options:
            raise self.error(f"{key}.choice", f"must be a non-empty list, got {options!r}")
        return Draw(kind, tuple(options), per_vehicle)

    def parse(self, config: PlatoonConfig, data: Any) -> Campaign:
        if not isinstance(data, Mapping):
            raise self.error("<top level>", f"must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - set(self.KEYS), key=str)
        if unknown:
            raise self.error(str(unknown[0]), f"unknown key (allowed: {', '.join(self.KEYS)})")
        parameters = data.get("parameters") or {}
        if not isinstance(parameters, Mapping):
            raise self.error("parameters", "must be a mapping of dotted paths")
        draws = {}
        for path, value in parameters.items():
            if not isinstance(path, str) or not all(path.split(".")) or "." not in path:
                raise self.error(f"parameters.{path}", "must be a dotted path like simulation.x.y")
            if path.startswith("fault") or path == "leader":
                raise self.error(f"parameters.{path}", "reserved name (use faults: / leaders:)")
            draws[path] = self.draw(value, f"parameters.{path}")
        runs = self.count(data.get("runs", 100), "runs", 1)
        seed = self.count(data.get("seed", 1), "seed", 0)
        return Campaign(
            base=config,
            source=self.source,
            runs=runs,
            seed=seed,
            parameters=draws,
            leaders=tuple(
                self.leader(v, f"leaders.{k}") for k, v in enumerate(self.list("leaders", data))
            ),
            faults=tuple(
                self.fault(v, f"faults.{k}") for k, v in enumerate(self.list("faults", data))
            ),
            raw=json.loads(json.dumps({**data, "runs": runs, "seed": seed}, default=str)),
            target=self.target(data.get("target", DEFAULT_TARGET)),
        )

    def list(self, key: str, data: Mapping) -> list:
        value = data.get(key) or []
        if not isinstance(value, list):
            raise self.error(key, f"must be a list, got {type(value).__name__}")
        return value

    def target(self, value: Any) -> float:
        target = self.number(value, "target")
        if not 0 < target < 1:
            raise self.error("target", f"must be in (0, 1), got {target:g}")
        return target

    def leader(self, value: Any, key: str) -> dict:
        if not isinstance(value, Mapping) or "profile" not in value:
            raise self.error(key, "must be a mapping with a profile")
        leader = dict(value)
        if leader["profile"] in ROAD_PROFILES:  # each parameter a value or a distribution
            allowed = set(ROAD_PROFILES[leader["profile"]])
            unknown = sorted(set(leader) - allowed - {"profile"}, key=str)
            if unknown:
                raise self.error(f"{key}.{unknown[0]}", f"unknown key (allowed: {sorted(allowed)})")
            return {
                name: v if name == "profile" else self.draw(v, f"{key}.{name}")
                for name, v in leader.items()
            }
        if leader["profile"] != "random":
            return leader  # validated with each run's simulation section
        bounds = {"max_speed", "max_accel", "max_jerk", "min_speed", "start_speed", "hold"}
        unknown = sorted(set(leader) - bounds - {"profile"}, key=str)
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", f"unknown key (allowed: {sorted(bounds)})")
        for name in ("max_speed", "max_accel", "max_jerk"):
            if name not in leader or self.number(leader[name], f"{key}.{name}") <= 0:
                raise self.error(f"{key}.{name}", "a random profile needs a bound > 0")
        low = self.number(leader.get("min_speed", 0.0), f"{key}.min_speed")
        start = self.number(leader.get("start_speed", low), f"{key}.start_speed")
        if not low <= start <= leader["max_speed"] or low >= leader["max_speed"]:
            raise self.error(key, "needs min_speed <= start_speed <= max_speed, min < max")
        hold = leader.get("hold", [2.0, 10.0])
        if (
            not isinstance(hold, list)
            or len(hold) != 2
            or not 0 < self.number(hold[0], key) <= self.number(hold[1], key)
        ):
            raise self.error(
                f"{key}.hold", f"must be [low, high] seconds, 0 < low <= high, got {hold!r}"
            )
        return leader

    def fault(self, value: Any, key: str) -> FaultSpec:
        allowed = {"kind", "probability", "vehicle", "sensor", "start", "duration"}
        if not isinstance(value, Mapping):
            raise self.error(key, "must be a mapping")
        unknown = sorted(set(value) - allowed, key=str)
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", f"unknown key (allowed: {sorted(allowed)})")
        kind = value.get("kind")
        if kind not in FAULT_KINDS:
            raise self.error(
                f"{key}.kind", f"must be one of {', '.join(FAULT_KINDS)}, got {kind!r}"
            )
        probability = self.number(value.get("probability", 1.0), f"{key}.probability")
        if not 0 <= probability <= 1:
            raise self.error(f"{key}.probability", f"must be in [0, 1], got {probability:g}")
        sensor = value.get("sensor", "front")
        if sensor not in ("front", "rear"):
            raise self.error(f"{key}.sensor", f"must be front or rear, got {sensor!r}")
        draws = {}
        for name in ("vehicle", "start", "duration"):
            if name not in value:
                raise self.error(f"{key}.{name}", "required key is missing")
            draws[name] = self.draw(value[name], f"{key}.{name}")
            for option in draws[name].values:
                number = self.number(option, f"{key}.{name}")
                if number < 0 or (name == "vehicle" and number != int(number)):
                    raise self.error(
                        f"{key}.{name}", f"must be >= 0 (vehicle: 1..N), got {option!r}"
                    )
        return FaultSpec(
            kind, probability, draws["vehicle"], sensor, draws["start"], draws["duration"]
        )


# --- one run (on a worker) -----------------------------------------------------------------------
@dataclass(frozen=True)
class RunCase:
    """Everything a worker needs for run ``index`` (picklable, small)."""

    index: int
    raw: dict  # the run's config data; a random leader's path is filled in where it runs
    source: str
    values: dict  # the drawn parameters, one column each
    random_leader: tuple[dict, int] | None = None  # (bounds, seed)
    faults: tuple[Fault, ...] = ()

    def config(self, leader_path: str | Path | None = None) -> PlatoonConfig:
        raw = self.raw
        if self.random_leader is not None:
            raw = copy.deepcopy(raw)
            raw["simulation"]["leader"]["path"] = str(leader_path or "<random>")
        config = parse_config(raw, self.source)
        _check_simulation(config)
        return config

    def leader_csv(self, path: Path) -> Path:
        """Write this run's random leader profile as a ``t, v`` CSV (the ``csv`` leader)."""
        bounds, seed = self.random_leader
        duration = float((self.raw.get("simulation") or {}).get("duration", 120.0))
        t, v = random_leader_profile(np.random.default_rng(seed), duration, **_profile_args(bounds))
        path.write_text("t,v\n" + "".join(f"{a:.6g},{b:.9g}\n" for a, b in zip(t, v, strict=True)))
        return path


def _check_simulation(config: PlatoonConfig) -> None:
    """Validate the ``simulation`` section as the simulator will (``v2v`` by its own module)."""
    simulation = dict(config.raw.get("simulation") or {})
    if simulation.pop("v2v", None) is not None:
        from ppc_embedded.sim.v2v import v2v_spec

        v2v_spec(config)
    simulation_spec(parse_config({**config.raw, "simulation": simulation}, config.source))


def _profile_args(bounds: dict) -> dict:
    args = {k: float(v) for k, v in bounds.items() if k not in ("profile", "hold")}
    if "hold" in bounds:
        args["hold"] = tuple(float(x) for x in bounds["hold"])
    return args


def random_leader_profile(
    rng: np.random.Generator,
    duration: float,
    *,
    max_speed: float,
    max_accel: float,
    max_jerk: float,
    min_speed: float = 0.0,
    start_speed: float | None = None,
    hold: tuple[float, float] = (2.0, 10.0),
    step: float = PROFILE_STEP,
) -> tuple[np.ndarray, np.ndarray]:
    """A smooth random leader speed ``v(t)`` sampled every ``step`` s (linear in between).

    A target acceleration, uniform in ``[-max_accel, max_accel]``, is redrawn after a hold
    uniform in ``hold`` s; the acceleration follows it at most ``max_jerk`` fast. Speed bounds
    are kept exactly: whenever ramping the acceleration to zero at full jerk would no longer stop
    the speed inside ``[min_speed, max_speed]``, the acceleration is ramped towards zero now and
    the target redrawn pointing inwards. Between samples the acceleration is constant, so
    ``|dv/dt| <= max_accel`` and it changes by at most ``max_jerk * step`` per sample.
    """
    n = math.ceil(duration / step)
    jd = max_jerk * step
    v = np.empty(n + 1)
    v[0] = min_speed if start_speed is None else start_speed
    a, target, change = 0.0, 0.0, 0.0

    def stop_speed(speed: float, accel: float) -> float:  # a ramped to 0 at full jerk
        m = math.floor(abs(accel) / jd)
        return speed + math.copysign(step * (m * abs(accel) - jd * m * (m + 1) / 2), accel)

    for k in range(n):
        t = k * step
        if t >= change:
            target = rng.uniform(-max_accel, max_accel)
            change = t + rng.uniform(*hold)
        candidate = min(max_accel, max(-max_accel, a + min(jd, max(-jd, target - a))))
        speed = v[k] + candidate * step
        if candidate > 0 and stop_speed(speed, candidate) > max_speed:
            candidate = max(-max_accel, a - jd)
            target = rng.uniform(-max_accel, 0.0)
        elif candidate < 0 and stop_speed(speed, candidate) < min_speed:
            candidate = min(max_accel, a + jd)
            target = rng.uniform(0.0, max_accel)
        a = candidate
        v[k + 1] = v[k] + a * step
    return np.arange(n + 1) * step, v


class _FaultyInputs:
    """The per-vehicle controllers with the run's sensor faults applied to their inputs."""

    def __init__(self, config: PlatoonConfig, faults: tuple[Fault, ...]) -> None:
        from ppc_embedded.sim.engine import VehicleBackend

        self.inner = VehicleBackend(config)
        self.faults = faults

    def __getattr__(self, name: str):  # flags, and cooperate (V2V) where the engine has it
        return getattr(self.inner, name)

    def step(self, t, front, rear, speeds) -> np.ndarray:
        active = [f for f in self.faults if f.active(t)]
        if active:
            front = np.array(front, dtype=float)
            rear = np.append(front[1:], np.nan) if rear is None else np.array(rear, dtype=float)
            for fault in active:
                (front if fault.sensor == "front" else rear)[fault.vehicle - 1] = math.nan
        return self.inner.step(t, front, rear, speeds)


def simulate_run(case: RunCase, record_hz: float = RECORD_HZ, workdir: Path | None = None):
    """Simulate ``case`` (its random leader written into ``workdir`` or a temporary folder).
    ``result.extra["scenario"]``: the physical quantities of the run (:func:`scenario_values`)."""
    from ppc_embedded.sim.engine import simulate

    with tempfile.TemporaryDirectory(prefix="ppc-campaign-") as scratch:
        leader = None
        if case.random_leader is not None:
            folder = Path(workdir or scratch).resolve()  # the config resolves relative paths
            leader = case.leader_csv(folder / f"run_{case.index:05d}_leader.csv")
        config = case.config(leader)
        factory = None
        if case.faults:

            def factory(cfg, plant):
                return _FaultyInputs(cfg, case.faults)

        result = simulate(config, record_hz=record_hz, controllers=factory)
        result.extra["scenario"] = scenario_values(config, result.spec)
        return result


def scenario_values(config: PlatoonConfig, spec) -> dict[str, float]:
    """The leader's peak acceleration and deceleration (sampled every 10 ms) and the lightest
    and heaviest follower drawn (NaN in kinematic mode): what a run's margin is plotted against
    besides the drawn parameters."""
    from ppc_embedded.sim.models import build_plant, make_leader

    leader = make_leader(spec.leader)
    t = np.arange(0.0, spec.duration + 1e-9, 0.01)
    accel = np.diff([leader.speed(x) for x in t]) / 0.01
    plant, _ = build_plant(config, spec)
    masses = getattr(plant.followers, "mass", None)
    return {
        "leader_peak_accel": float(max(0.0, accel.max(initial=0.0))),
        "leader_peak_decel": float(max(0.0, -accel.min(initial=0.0))),
        "mass_min": math.nan if masses is None else float(np.min(masses)),
        "mass_max": math.nan if masses is None else float(np.max(masses)),
    }


def simulate_case(case: RunCase) -> dict:
    """Run ``case``; the metric columns of its row (module-level: it pickles for Dask)."""
    result = simulate_run(case)
    m = result.metrics
    config_n = len(m.funnel_held)
    held = bool(m.funnel_held.all())
    first = int(np.nanargmin(m.first_violation)) if not held else None
    worst = int(np.argmin(np.nan_to_num(m.position_margin, nan=-np.inf)))  # NaN: diverged
    closest = int(np.argmin(np.nan_to_num(m.min_gap, nan=-np.inf)))
    duration = float((case.raw.get("simulation") or {}).get("duration", 120.0))
    collision = case.raw["platoon"]["collision_gap"]
    connectivity = case.raw["platoon"]["connectivity_gap"]
    stable = getattr(m, "string_stable", None)
    peak_error = getattr(m, "peak_error", None)
    min_gap = float(m.min_gap[closest])
    return {
        "held": held,
        "gaps_ok": bool(min_gap > collision and m.max_gap.max() < connectivity),
        "first_violation_t": math.nan if first is None else float(m.first_violation[first]),
        "first_violation_vehicle": None if first is None else first + 1,
        "margin": float(m.position_margin[worst]),
        "margin_vehicle": worst + 1,
        "collision": not min_gap > collision,  # NaN (diverged) counts
        "min_gap": min_gap,
        "min_gap_vehicle": closest + 1,
        "max_gap": float(m.max_gap.max()),
        "peak_u": float(m.max_abs_output.max()),
        "saturation": float(m.saturated_fraction.max()),
        "e_ts": float(m.e_ts),
        "e_ss": float(m.e_ss),
        "peak_error": math.nan if peak_error is None else float(np.max(peak_error)),
        "amplification_inf": float(getattr(m, "amplification_inf", math.nan)),
        "amplification_l2": float(getattr(m, "amplification_l2", math.nan)),
        "string_stable": None if stable is None else bool(stable),
        **result.extra["scenario"],
        "vehicle_seconds": config_n * duration,
    }


# --- the results file ----------------------------------------------------------------------------
def _pyarrow():
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:
        from ppc_embedded.sim.runner import INSTALL_HINT, MissingDependency

        raise MissingDependency(f"pyarrow is not installed ({exc}): {INSTALL_HINT}") from None
    return pyarrow


def _arrow_type(values: list) -> str:
    """The Arrow column type of a drawn parameter (None / NaN: absent in that run)."""
    present = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if not present:
        return "float64"
    if all(isinstance(v, bool) for v in present):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int64"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return "float64"
    if all(isinstance(v, str) for v in present):
        return "string"
    return "json"  # lists (per-vehicle draws), mappings: stored as JSON text


class ResultStore:
    """The campaign's Parquet file: rows kept by (run, digest), rewritten atomically.

    New rows are streamed into ``NAME.partial`` (row groups of ``flush_every``) together with
    the rows already there; :meth:`close` moves it over the file, so an interrupted campaign
    keeps what finished and a killed one leaves the previous file intact.
    """

    def __init__(self, path: Path, columns: dict[str, str], flush_every: int = 25) -> None:
        pa = _pyarrow()
        self.path = path
        self.columns = columns
        kinds = {"int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_()}
        self.schema = pa.schema([(k, kinds.get(t, pa.string())) for k, t in columns.items()])
        self.flush_every = flush_every
        self.buffer: list[dict] = []
        self.writer = None
        self.partial = path.with_name(path.name + ".partial")

    def existing(self, digest: str) -> list[dict]:
        """Rows of this campaign already in the file; another campaign's rows are an error."""
        if not self.path.exists():
            return []
        table = _pyarrow().parquet.read_table(self.path)
        rows = table.to_pylist()
        others = {r.get("digest") for r in rows} - {digest}
        if others:
            raise ConfigError(
                f"{self.path}: holds another campaign (digest {sorted(others, key=str)[0]}, this "
                f"one is {digest}); choose another --out or remove the file"
            )
        return [{k: r.get(k) for k in self.columns} for r in rows]

    def add(self, row: dict) -> None:
        self.buffer.append(row)
        if len(self.buffer) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        if not self.buffer:
            return
        pa = _pyarrow()
        if self.writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = pa.parquet.ParquetWriter(self.partial, self.schema, compression="zstd")
        rows = [
            {k: _cell(row.get(k), self.columns[k]) for k in self.columns} for row in self.buffer
        ]
        self.writer.write_table(pa.Table.from_pylist(rows, schema=self.schema))
        self.buffer = []

    def close(self) -> None:
        self.flush()
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            os.replace(self.partial, self.path)


def _cell(value: Any, kind: str) -> Any:
    if kind == "json":
        return None if value is None else json.dumps(value)
    if kind == "float64":
        return math.nan if value is None else float(value)
    return value


# --- the command ---------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", help="platoon YAML to certify")
    parser.add_argument("--campaign", help="campaign YAML (scenario space); default: vehicle draws")
    parser.add_argument("--runs", type=int, help="override the campaign's runs")
    parser.add_argument("--seed", type=int, help="override the campaign's seed")
    parser.add_argument("--duration", type=float, help="simulated time of every run [s]")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local worker processes (default: cores)")
    where.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786")
    parser.add_argument("--out", type=Path, help="output folder (default out/campaign/<names>)")
    parser.add_argument("--resume", action="store_true", help="skip runs already in the file")
    parser.add_argument("--force", action="store_true", help="replace an existing results file")
    parser.add_argument("--margin", type=float, default=0.05, help="required funnel margin")
    parser.add_argument(
        "--target",
        type=float,
        help="the Clopper-Pearson bound on a violation an OK verdict needs (default: the "
        f"campaign's target:, else {DEFAULT_TARGET:g})",
    )
    parser.add_argument("--worst", type=int, default=5, help="worst runs written for replay")
    parser.add_argument("--retries", type=int, default=2, help="resubmissions of a lost run")
    parser.add_argument(
        "--keep-going",
        action="store_true",
        help="run every run even after one has made the verdict NO (default: stop there; "
        "with --certify also the config's remaining campaigns)",
    )
    parser.add_argument("--replay", type=int, metavar="RUN", help="simulate one run and plot it")
    parser.add_argument(
        "--verdict",
        action="store_true",
        help="write the verdict as the start-up record NAME.verdict.json beside CONFIG "
        "(replaces the one there)",
    )
    parser.add_argument(
        "--certify",
        nargs="*",
        metavar="NAME",
        help="run the campaigns of the shipped configs (all, or these) as "
        f"campaigns/{CERTIFY_FILE} defines them and rewrite their verdict records",
    )
    parser.add_argument("--no-progress", action="store_true")


def _output_folder(args: argparse.Namespace) -> Path:
    if args.out:
        return args.out
    name = Path(args.config).stem + (f"_{Path(args.campaign).stem}" if args.campaign else "")
    return Path("out") / "campaign" / name


def run(args: argparse.Namespace) -> int:
    from ppc_embedded.sim.runner import MissingDependency

    try:
        with _sigterm_as_ctrl_c():
            if args.certify is not None:
                return certify(args)
            if args.config is None:
                raise ConfigError("ppc campaign: give a CONFIG (or --certify)")
            return _run(args)
    except (MissingDependency, ConnectionError) as exc:
        print(f"ppc campaign: {exc}", file=sys.stderr)
        return 2


@contextlib.contextmanager
def _sigterm_as_ctrl_c():
    """SIGTERM (``kill``, systemd, a CI timeout) stops a campaign as Ctrl-C does, so the runs
    finished so far are kept in results.parquet for ``--resume`` (a background job of a
    non-interactive shell ignores SIGINT: SIGTERM is how it is stopped). Main thread only."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(args: argparse.Namespace) -> int:
    campaign = load_campaign(
        load_config(args.config),
        args.campaign,
        runs=args.runs,
        seed=args.seed,
        duration=args.duration,
        target=args.target,
    )
    out = _output_folder(args)
    if args.replay is not None:
        return replay(campaign, args.replay, out / "replay", campaign_file=args.campaign)
    summary = execute(campaign, out, args, args.config, args.campaign)
    if args.verdict:
        entry = campaign_entry(campaign, summary, args.campaign)
        if entry is not None:
            path = _write_record(campaign.base, [entry], "vehicle")
            print(f"wrote {path}")
    return 0 if summary.ok else 1


def execute(campaign: Campaign, out: Path, args, config_arg: str, campaign_arg: str | None):
    """Run ``campaign`` into ``out`` (Parquet rows, report, worst runs); its Summary. ``args``:
    the command's options (workers, scheduler, resume, force, margin, worst, retries, ...)."""
    from ppc_embedded.sim import report
    from ppc_embedded.sim.runner import run_many

    cases = [campaign.case(i) for i in range(campaign.runs)]
    columns = _columns(cases)
    store = ResultStore(out / "results.parquet", columns)
    if store.path.exists() and not (args.resume or args.force):
        raise ConfigError(f"{store.path}: exists; use --resume to continue it or --force")
    done = store.existing(campaign.digest) if args.resume else []  # all kept in the file
    seen = {row["run"] for row in done if row["run"] < campaign.runs}
    todo = [case for case in cases if case.index not in seen]
    print(
        f"campaign {campaign.digest}: {campaign.runs} runs of {config_arg}"
        f" ({len(seen)} already in {store.path}, {len(todo)} to run)",
        file=sys.stderr,
    )
    for row in done:
        store.add(row)

    def keep(result) -> None:
        case = todo[result.index]
        row = {"run": case.index, "digest": campaign.digest, **case.values}
        row.update(result.value or {})
        row["wall_s"] = result.wall_s
        row["error"] = result.error
        store.add(row)

    def fails(result) -> bool:  # this run makes the verdict NO: the others cannot change it
        row = result.value or {}
        return not (result.ok and row["held"] and row["gaps_ok"] and row["margin"] >= args.margin)

    started = time.perf_counter()
    try:
        if args.keep_going or not any(fails(_as_result(row)) for row in done):
            run_many(
                simulate_case,
                todo,
                scheduler=args.scheduler,
                workers=args.workers,
                progress=not args.no_progress,
                retries=args.retries,
                on_result=keep,
                stop=None if args.keep_going else fails,
            )
    finally:
        store.close()
    wall = time.perf_counter() - started
    rows = _pyarrow().parquet.read_table(store.path).to_pylist()
    rows = [row for row in rows if row["run"] < campaign.runs]  # the report covers --runs
    summary = report.summarise(
        rows, margin=args.margin, target=campaign.target, planned=campaign.runs
    )
    worst = [
        write_replay(campaign, cases[i], out / "worst", config_arg, campaign_arg)
        for i in summary.worst[: max(0, args.worst)]
    ]
    figures = []
    simulated = [i for i in summary.worst if i not in summary.errors]
    if simulated:  # the worst run again, recorded for its figures
        from ppc_embedded.sim.plots import plot_result

        result = simulate_run(cases[simulated[0]], record_hz=50.0, workdir=out / "worst")
        figures = plot_result(result, out / "worst", prefix=f"run_{simulated[0]:05d}_")
    drawn = [k for k in columns if k not in METRIC_COLUMNS]
    md = report.write_report(
        rows,
        summary,
        out,
        parameters=drawn + list(SCENARIO_COLUMNS),
        replays=worst,
        figures=figures,
        title=f"ppc campaign {config_arg}"
        + (f" --campaign {campaign_arg}" if campaign_arg else ""),
        wall_s=wall,
        collision_gap=campaign.base.collision_gap,
    )
    print(summary.format())
    for path, _ in worst:
        print(f"  replay: ppc simulate {path}")
    print(f"wrote {store.path}, {md}")
    return summary


# --- certification of the shipped configs --------------------------------------------------------
def certification(names: list[str] | None = None) -> dict[str, dict]:
    """The shipped configs' certification (``campaigns/certify.yaml``): config name -> ``{purpose,
    campaigns}``, validated (every shipped config has one; ``names``: only these)."""
    from ppc_embedded.resources import shipped_configs, shipped_path

    path = shipped_path(f"campaigns/{CERTIFY_FILE}")
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    source = str(path)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: must map config names to {{purpose, campaigns}}")
    shipped = shipped_configs()
    missing = sorted(set(shipped) - set(data))
    if missing:
        raise ConfigError(f"{source}: no certification for {', '.join(missing)}")
    out = {}
    for name, entry in data.items():
        if name not in shipped:
            raise ConfigError(f"{source}: {name}: not a shipped config")
        if not isinstance(entry, Mapping) or set(entry) != {"purpose", "campaigns"}:
            raise ConfigError(f"{source}: {name}: needs exactly purpose: and campaigns:")
        from ppc_embedded.verdict import PURPOSES

        if entry["purpose"] not in PURPOSES:
            raise ConfigError(f"{source}: {name}.purpose: must be one of {', '.join(PURPOSES)}")
        files = entry["campaigns"]
        if not isinstance(files, list) or not files:
            raise ConfigError(f"{source}: {name}.campaigns: a non-empty list of campaign files")
        for file in files:
            if not shipped_path(f"campaigns/{file}").is_file():
                raise ConfigError(f"{source}: {name}.campaigns: no campaigns/{file}")
        out[name] = {"purpose": entry["purpose"], "campaigns": list(files)}
    if names:
        unknown = sorted(set(names) - set(out))
        if unknown:
            raise ConfigError(f"--certify: {', '.join(unknown)}: not a shipped config")
        out = {name: out[name] for name in names}
    return out


def certify(args: argparse.Namespace) -> int:
    """``ppc campaign --certify [NAME ...]``: every campaign of every (named) shipped config,
    then its record from all of them (OK only if each is OK); exit 0 when all are OK."""
    from ppc_embedded.resources import shipped_path

    if args.target is not None or args.config is not None or args.campaign is not None:
        raise ConfigError(
            "--certify runs the campaigns and targets campaigns/certify.yaml names: no CONFIG, "
            "--campaign or --target with it"
        )
    names = [n if n.endswith(".yaml") else f"{n}.yaml" for n in args.certify]
    plan = certification(names)
    verdicts = {}
    for name, entry in plan.items():
        config = load_config(shipped_path(name))
        entries = []
        for file in entry["campaigns"]:
            if entries and entries[-1]["verdict"] == "NO" and not args.keep_going:
                entries.append(_skipped(file, entries[-1]["file"]))  # NO whatever it would give
                continue
            path = shipped_path(f"campaigns/{file}")
            campaign = load_campaign(config, path, runs=args.runs, seed=args.seed)
            out = (args.out or Path("out") / "certify") / Path(name).stem / Path(file).stem
            summary = execute(campaign, out, args, name, str(path))
            entries.append(campaign_entry(campaign, summary, file, certifying=True))
        record = _write_record(config, entries, entry["purpose"])
        verdicts[name] = json.loads(record.read_text())["verdict"]
        print(f"{name}: {verdicts[name]} ({entry['purpose']}) -> {record}")
    for name, verdict in verdicts.items():
        print(f"  {name:28s} {verdict}")
    return 0 if all(v == "OK" for v in verdicts.values()) else 1


def _as_result(row: dict):
    """A stored row as the Result its run gave (to judge the rows a --resume starts from)."""
    from ppc_embedded.sim.runner import Result

    return Result(row["run"], None if row["error"] else row, row["error"])


def _columns(cases: list[RunCase]) -> dict[str, str]:
    names: dict[str, list] = {}
    for case in cases:
        for k, v in case.values.items():
            names.setdefault(k, []).append(v)
    columns = dict(METRIC_COLUMNS)
    columns.update({k: _arrow_type(v) for k, v in names.items()})
    return columns


def write_replay(
    campaign: Campaign, case: RunCase, folder: Path, config_arg: str, campaign_arg: str | None
) -> tuple[Path, str]:
    """Write run ``case`` as a YAML ``ppc simulate`` replays; returns (path, note on faults)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"run_{case.index:05d}.yaml"
    raw = copy.deepcopy(case.raw)
    if case.random_leader is not None:
        csv = case.leader_csv(folder / f"run_{case.index:05d}_leader.csv")
        raw["simulation"]["leader"]["path"] = csv.name  # relative to the YAML
    note = ""
    if case.faults:
        note = "; ".join(
            f"{f.sensor} sensor of vehicle {f.vehicle} silent "
            f"{f.start:.3f}..{f.start + f.duration:.3f} s"
            for f in case.faults
        )
    header = (
        f"# run {case.index} of campaign {campaign.digest} ({campaign.source}) "
        f"on {campaign.base.source}\n"
        f"# replay: ppc simulate {path}\n"
    )
    if note:
        command = f"ppc campaign {config_arg}" + (
            f" --campaign {campaign_arg}" if campaign_arg else ""
        )
        header += (
            f"# injected fault not replayed by ppc simulate: {note}\n"
            f"# with the fault: {command} --replay {case.index} --runs {campaign.runs}\n"
        )
    path.write_text(header + yaml.safe_dump(_plain(raw), sort_keys=False))
    parse_config(yaml.safe_load(path.read_text()), str(path))  # what was written is valid
    return path, note


def _plain(value: Any) -> Any:
    """YAML-safe copy (tuples to lists, numpy scalars to Python)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def replay(campaign: Campaign, index: int, folder: Path, campaign_file: str | None = None) -> int:
    """Simulate one run (with its faults) as ``ppc simulate`` would; summary and figures."""
    from ppc_embedded.sim.cli_simulate import format_summary, summarise
    from ppc_embedded.sim.plots import plot_result

    case = campaign.case(index)
    folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    result = simulate_run(case, record_hz=100.0, workdir=folder)
    summary = summarise(result, time.perf_counter() - started)
    summary["files"] = [str(p) for p in plot_result(result, folder, prefix=f"run_{index:05d}_")]
    print(f"run {index}: " + ", ".join(f"{k}={v}" for k, v in case.values.items()))
    print(format_summary(summary))
    return 0 if summary["funnels_held"] else 1


def campaign_entry(
    campaign: Campaign, summary, file: str | None, certifying: bool = False
) -> dict | None:
    """What a verdict record keeps of one campaign: its outcome and scenario space (None, with
    a note, when it varied the controller's own settings: it says nothing about this config).
    ``platoon.vehicles`` may vary: the record says at which N the config was certified."""
    swept = [
        p for p in campaign.parameters if not p.startswith("simulation.") and p not in WORLD_KEYS
    ]
    if swept:
        if certifying:
            raise ConfigError(f"{file}: varies {', '.join(swept)}: it cannot certify a config")
        print(f"note: no verdict record: the campaign varies {', '.join(swept)} of the config")
        return None
    name = Path(file).name if file else "(vehicle draws)"
    space = {k: v for k, v in campaign.raw.items() if k not in ("runs", "seed", "target")}
    return {
        "file": name,
        "digest": campaign.digest,
        "seed": campaign.seed,
        "runs": summary.runs,
        "planned": summary.planned,
        "completed": summary.completed,
        "errors": len(summary.errors),
        "violations": len(summary.violations),
        "collisions": len(summary.collisions),
        "thin": len(summary.thin),
        "upper_95": summary.upper_95,
        "confidence": CONFIDENCE,
        "target": summary.target,
        "closest_margin": None if math.isnan(summary.closest) else summary.closest,
        "min_gap": None if math.isnan(summary.min_gap) else summary.min_gap,
        "verdict": summary.verdict,
        "summary": (
            f"{name}: {summary.verdict}, {summary.completed} runs"
            + (f" (stopped early, of {summary.planned})" if summary.stopped_early else "")
            + ", "
            f"{len(summary.violations)} violations ({len(summary.collisions)} at Delta_col), "
            f"bound {summary.upper_95:.3g} (target {summary.target:g}); " + describe_space(campaign)
        ),
        "space": space,
        "worst": [
            {"run": run, "margin": None if math.isnan(margin) else margin}
            for run, margin in zip(summary.worst[:5], summary.worst_margins, strict=False)
        ],
    }


def _skipped(file: str, failed: str) -> dict:
    """The record's entry of a campaign not run because the config failed ``failed``."""
    return {
        "file": file,
        "verdict": "NOT RUN",
        "runs": 0,
        "summary": f"{file}: not run ({failed} made the verdict NO; --keep-going runs it)",
        "worst": [],
    }


def describe_space(campaign: Campaign) -> str:
    """One line: the scenario space (N, leaders, every drawn or fixed parameter, faults)."""

    def draw(d: Draw) -> str:
        if d.kind == "uniform":
            return f"U[{d.values[0]:g}, {d.values[1]:g}]" + (
                " per vehicle" if d.per_vehicle else ""
            )
        if d.kind == "choice":
            return "one of " + "/".join(str(v) for v in d.values)
        return str(d.values[0])

    vehicles = campaign.parameters.get("platoon.vehicles")  # a campaign may set N
    parts = [f"N = {campaign.base.vehicles if vehicles is None else draw(vehicles)}"]
    if campaign.leaders:
        leaders = []
        for entry in campaign.leaders:
            extra = [f"{k} {draw(v)}" for k, v in entry.items() if isinstance(v, Draw)]
            leaders.append(entry["profile"] + (f" ({', '.join(extra)})" if extra else ""))
        parts.append("leaders: " + "; ".join(leaders))
    for path, d in campaign.parameters.items():
        if path != "platoon.vehicles":
            parts.append(f"{path.removeprefix('simulation.')} {draw(d)}")
    if campaign.faults:
        parts.append(f"{len(campaign.faults)} fault kinds")
    return ", ".join(parts)


def _write_record(config: PlatoonConfig, entries: list[dict], purpose: str) -> Path:
    """The record of ``config`` from its campaigns: OK if each is, NO if one is NO, else
    INSUFFICIENT; margins and seeds of the worst runs of each."""
    from ppc_embedded import verdict

    states = [e["verdict"] for e in entries]
    state = "NO" if "NO" in states else "INSUFFICIENT" if "INSUFFICIENT" in states else "OK"

    def said(e: dict) -> str:
        if e["verdict"] == "NOT RUN":
            return f"{e['file']} not run"
        counts = f"{e['completed']} runs, {e['violations']} violations, bound {e['upper_95']:.3g}"
        if e["verdict"] == "OK":
            return f"{e['file']} {counts} <= {e['target']:g}"
        return f"{e['file']} {e['verdict']}: {counts} (target {e['target']:g})"

    evidence = "ppc campaign: " + "; ".join(said(e) for e in entries)
    return verdict.write_verdict(
        config,
        ok=state == "OK",
        verdict=state,
        rate_hz=config.rate_hz,
        margins=[w["margin"] for e in entries for w in e["worst"] if w["margin"] is not None],
        seeds=[],
        evidence=evidence,
        kind="campaign",
        purpose=purpose,
        campaigns=entries,
    )
