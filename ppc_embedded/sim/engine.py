"""Closed-loop simulation of a platoon: the controllers against the plant of ``sim.models``.

Two integration modes (``simulation.integrator``):

* ``sampled`` (what a vehicle sees): the controllers tick at ``platoon.rate_hz`` and their
  outputs are held (zero-order hold) while the plant is integrated with ``substeps`` RK4 steps
  per tick. Rate limits, clamping and sensor models all act as on the vehicle.
* ``accurate`` (the paper's continuous-time loop): the law is evaluated inside the integrator
  (scipy ``solve_ivp``, LSODA by default, tight tolerances), no sample-and-hold. Funnel clamping
  and the output limit still apply (so the right-hand side stays finite); rate limits and sensor
  models do not. Use it to tell what the design promises from what a sampled loop delivers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.controller import Status
from ppc_embedded.law import funnel_margin, performance
from ppc_embedded.sim.batch import BatchController
from ppc_embedded.sim.models import Plant, RangeSensor, build_plant
from ppc_embedded.sim.scenario import SimulationSpec, simulation_spec

__all__ = ["Metrics", "SimulationResult", "simulate"]

FUNNEL = int(Status.FUNNEL_VIOLATION)


@dataclass
class Metrics:
    """What a run guarantees, per vehicle (index 0 = follower 1), and the paper's E_ts, E_ss."""

    funnel_held: np.ndarray  # bool: position funnel (true gap) and velocity funnel never left
    position_margin: np.ndarray  # smallest funnel_margin of the true gap (< 0: left the funnel)
    first_violation: np.ndarray  # s, NaN if never (position or velocity funnel)
    min_gap: np.ndarray
    max_gap: np.ndarray
    max_abs_output: np.ndarray
    max_output_time: np.ndarray
    flags: np.ndarray  # OR of every tick's status flags
    e_ts: float  # eq. (metric)
    e_ss: float  # eq. (metric2)
    t_s: float

    def as_dict(self) -> dict:
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()
        }


@dataclass
class SimulationResult:
    config: PlatoonConfig
    spec: SimulationSpec
    t: np.ndarray  # recorded times
    positions: np.ndarray  # (T, N+1), column 0 = leader
    speeds: np.ndarray  # (T, N+1)
    outputs: np.ndarray  # (T, N)
    flags: np.ndarray  # (T, N), OR over each recording interval
    metrics: Metrics
    integrator: str
    backend: str
    extra: dict = field(default_factory=dict)

    @property
    def gaps(self) -> np.ndarray:
        return self.positions[:, :-1] - self.positions[:, 1:]

    def funnel_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of e_p at the recorded times, (T, N), eq. (pp_inequalities)."""
        f = self.config.funnels
        rho = performance(
            self.t[:, None],
            1.0,
            np.array([x.floor for x in f]),
            np.array([x.decay for x in f]),
            xp=np,
        )
        return -np.array([x.m_lower for x in f]) * rho, np.array([x.m_upper for x in f]) * rho

    @property
    def e_p(self) -> np.ndarray:
        return self.gaps - np.array([x.desired_gap for x in self.config.funnels])


class _Tracker:
    """Running extremes and integrals at every tick (recording keeps only a decimated trace)."""

    def __init__(self, config: PlatoonConfig, t_s: float) -> None:
        f = config.funnels
        n = config.vehicles
        self.desired = np.array([x.desired_gap for x in f])
        self.offsets = np.cumsum(self.desired)  # Delta_{0,i}
        self.m_lower = np.array([x.m_lower for x in f])
        self.m_upper = np.array([x.m_upper for x in f])
        self.floor = np.array([x.floor for x in f])
        self.decay = np.array([x.decay for x in f])
        self.t_s = t_s
        self.margin = np.full(n, np.inf)
        self.first_violation = np.full(n, np.nan)
        self.min_gap = np.full(n, np.inf)
        self.max_gap = np.full(n, -np.inf)
        self.max_out = np.zeros(n)
        self.max_out_t = np.zeros(n)
        self.flags = np.zeros(n, dtype=np.int64)
        self.e_ts = 0.0
        self.e_ss = 0.0
        self.n = n

    def update(self, t: float, dt: float, p, v, output, flags) -> None:
        gaps = p[:-1] - p[1:]
        rho = performance(t, 1.0, self.floor, self.decay, xp=np)
        margin = funnel_margin((gaps - self.desired) / rho, self.m_lower, self.m_upper, xp=np)
        np.minimum(self.margin, margin, out=self.margin)
        violated = (margin <= 0.0) | ((flags & FUNNEL) != 0)
        if violated.any():
            new = violated & np.isnan(self.first_violation)
            self.first_violation[new] = t
        np.minimum(self.min_gap, gaps, out=self.min_gap)
        np.maximum(self.max_gap, gaps, out=self.max_gap)
        magnitude = np.abs(output)
        bigger = magnitude > self.max_out
        if bigger.any():
            self.max_out[bigger] = magnitude[bigger]
            self.max_out_t[bigger] = t
        self.flags |= flags
        e = p[0] - p[1:] - self.offsets  # e_{p0,i}
        de = v[0] - v[1:]
        energy = float(e @ e + de @ de) * dt / self.n
        if t < self.t_s:
            self.e_ts += energy
        else:
            self.e_ss += energy

    def metrics(self) -> Metrics:
        return Metrics(
            funnel_held=np.isnan(self.first_violation),
            position_margin=self.margin,
            first_violation=self.first_violation,
            min_gap=self.min_gap,
            max_gap=self.max_gap,
            max_abs_output=self.max_out,
            max_output_time=self.max_out_t,
            flags=self.flags,
            e_ts=self.e_ts,
            e_ss=self.e_ss,
            t_s=self.t_s,
        )


class _VehicleBackend:
    """N VehicleController objects: every guard exactly as on a vehicle (slower)."""

    def __init__(self, config: PlatoonConfig) -> None:
        self.controllers = [config.controller(i) for i in range(1, config.vehicles + 1)]
        self.flags = np.zeros(config.vehicles, dtype=np.int64)

    def step(self, t, front, rear, speeds) -> np.ndarray:
        out = np.empty(len(self.controllers))
        for k, c in enumerate(self.controllers):
            out[k] = c.step(t, float(front[k]), float(rear[k]), float(speeds[k]))
            self.flags[k] = c.flags
        return out


def simulate(
    config: PlatoonConfig,
    spec: SimulationSpec | None = None,
    *,
    backend: str = "auto",
    record_hz: float = 200.0,
    t_s: float = 10.0,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop of ``config`` in the world of its ``simulation`` section.

    ``backend``: ``batch`` (vectorised), ``vehicles`` (N VehicleController objects) or
    ``auto`` (batch unless the sensors can produce invalid samples, which only the per-vehicle
    guards handle). ``t_s`` splits E_ts from E_ss. ``progress(fraction)`` is called now and then.
    """
    spec = spec or simulation_spec(config)
    plant, sensor = build_plant(config, spec)
    if spec.integrator == "accurate":
        return _simulate_accurate(config, spec, plant, record_hz, t_s, progress)
    if backend == "auto":
        can_drop = (
            spec.sensor.dropout > 0
            or spec.sensor.min_range > 0
            or not math.isinf(spec.sensor.max_range)
        )
        backend = "vehicles" if can_drop else "batch"
    if backend not in ("batch", "vehicles"):
        raise ValueError(f"backend must be auto, batch or vehicles, got {backend!r}")
    controllers = BatchController(config) if backend == "batch" else _VehicleBackend(config)
    return _simulate_sampled(
        config, spec, plant, sensor, controllers, backend, record_hz, t_s, progress
    )


def _simulate_sampled(
    config: PlatoonConfig,
    spec: SimulationSpec,
    plant: Plant,
    sensor: RangeSensor,
    controllers,
    backend: str,
    record_hz: float,
    t_s: float,
    progress,
) -> SimulationResult:
    n = config.vehicles
    dt = 1.0 / config.rate_hz
    ticks = round(spec.duration * config.rate_hz)
    every = max(1, round(config.rate_hz / record_hz))
    records = ticks // every + 1
    rec_t = np.empty(records)
    rec_p = np.empty((records, n + 1))
    rec_v = np.empty((records, n + 1))
    rec_u = np.empty((records, n))
    rec_f = np.zeros((records, n), dtype=np.int64)
    tracker = _Tracker(config, t_s)
    ideal = sensor.ideal
    rear = np.zeros(n)
    flags_since = np.zeros(n, dtype=np.int64)
    r = 0
    report_every = max(1, ticks // 100)
    for k in range(ticks + 1):
        t = k * dt
        gaps = plant.p[:-1] - plant.p[1:]
        measured = gaps if ideal else sensor.measure(t, gaps)
        rear[:-1] = measured[1:]
        speeds = plant.v[1:]
        output = controllers.step(t, measured, rear, speeds)
        flags = controllers.flags
        flags_since |= flags
        tracker.update(t, dt, plant.p, plant.v, output, flags)
        if k % every == 0:
            rec_t[r] = t
            rec_p[r] = plant.p
            rec_v[r] = plant.v
            rec_u[r] = output
            rec_f[r] = flags_since
            flags_since[:] = 0
            r += 1
        if k == ticks:
            break
        plant.advance(dt, output, spec.substeps)
        if progress is not None and k % report_every == 0:
            progress(k / ticks)
    if progress is not None:
        progress(1.0)
    return SimulationResult(
        config=config,
        spec=spec,
        t=rec_t[:r],
        positions=rec_p[:r],
        speeds=rec_v[:r],
        outputs=rec_u[:r],
        flags=rec_f[:r],
        metrics=tracker.metrics(),
        integrator="sampled",
        backend=backend,
    )


def _simulate_accurate(config, spec, plant, record_hz, t_s, progress) -> SimulationResult:
    from scipy.integrate import solve_ivp

    n = config.vehicles
    law = BatchController(config)
    law.rate_limit = None  # a rate limit needs a sample period; none in continuous time
    leader = plant.leader
    followers = plant.followers
    y0 = np.concatenate([plant.p, plant.v[1:]])
    rear = np.zeros(n)

    def closed_loop(t: float, y: np.ndarray) -> np.ndarray:
        v = y[n + 1 :]
        u = _output_at(law, t, y, n, rear)
        return np.concatenate([[leader.speed(t)], v, followers.acceleration(t, v, u)])

    closed_loop(0.0, y0)  # latches rho_v(0) from the initial state
    t_eval = np.linspace(0.0, spec.duration, int(spec.duration * record_hz) + 1)
    solution = solve_ivp(
        closed_loop,
        (0.0, spec.duration),
        y0,
        method="LSODA",
        t_eval=t_eval,
        rtol=1e-8,
        atol=1e-10,
    )
    if not solution.success:
        raise RuntimeError(f"solve_ivp failed: {solution.message}")
    tracker = _Tracker(config, t_s)
    positions = solution.y[: n + 1].T
    speeds = np.column_stack([[leader.speed(t) for t in solution.t], solution.y[n + 1 :].T])
    outputs = np.empty((len(solution.t), n))
    flags = np.zeros((len(solution.t), n), dtype=np.int64)
    dt = solution.t[1] - solution.t[0]
    for j, t in enumerate(solution.t):
        outputs[j] = _output_at(law, t, solution.y[:, j], n, rear)
        flags[j] = law.flags
        tracker.update(t, dt, positions[j], speeds[j], outputs[j], flags[j])
    if progress is not None:
        progress(1.0)
    return SimulationResult(
        config=config,
        spec=spec,
        t=solution.t,
        positions=positions,
        speeds=speeds,
        outputs=outputs,
        flags=flags,
        metrics=tracker.metrics(),
        integrator="accurate",
        backend="batch",
        extra={"rhs_evaluations": int(solution.nfev)},
    )


def _output_at(law: BatchController, t: float, y: np.ndarray, n: int, rear: np.ndarray):
    """The law's outputs for the continuous state ``y = [p_0..p_N, v_1..v_N]``."""
    p, v = y[: n + 1], y[n + 1 :]
    gaps = p[:-1] - p[1:]
    rear[:-1] = gaps[1:]
    output = law.step(t, gaps, rear, v)
    law.last_t = -np.inf  # solver stages are not ticks
    return output
