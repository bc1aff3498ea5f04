"""Closed-loop simulation of a platoon: the controllers against the plant of ``sim.models``.

Two integration modes (``simulation.integrator``):

* ``sampled`` (what a vehicle sees): the controllers tick at ``platoon.rate_hz`` and their
  outputs are held (zero-order hold) while the plant is integrated with ``substeps`` RK4 steps
  per tick. Rate limits, clamping and sensor models all act as on the vehicle.
* ``accurate`` (the paper's continuous-time loop): the law is evaluated inside the integrator
  (scipy ``solve_ivp``, LSODA by default, tight tolerances), no sample-and-hold. Funnel clamping
  and the output limit still apply (so the right-hand side stays finite); rate limits and sensor
  models do not. Use it to tell what the design promises from what a sampled loop delivers.

With a ``cooperative:`` section the controllers get V2V information from the channel of
:mod:`ppc_embedded.sim.v2v` (``simulation.v2v``: beacons, latency, loss, clocks, relays, outage)
in the sampled mode: each tick first what arrived (``cooperate``), then the step, then the
beacons due in that tick go out with its state (and each vehicle's distance error to the leader
with ``cooperative.leader_distance_weight``). The accurate mode gives them ideal, current speeds of
leader and predecessor.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.law import performance, spacing_error
from ppc_embedded.sim.batch import BatchController
from ppc_embedded.sim.metrics import Metrics, Tracker
from ppc_embedded.sim.models import Plant, RangeSensor, build_plant
from ppc_embedded.sim.scenario import SimulationSpec, simulation_spec
from ppc_embedded.sim.v2v import Channel, V2VSpec, v2v_spec

__all__ = ["Metrics", "SimulationResult", "VehicleBackend", "simulate"]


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
        """Spacing errors (T, N): ``gap - d_0``, or ``gap - (d_0 + h v_i)`` with a headway."""
        desired = np.array([x.desired_gap for x in self.config.funnels])
        return spacing_error(self.gaps, desired, self.config.headway, self.speeds[:, 1:])


class VehicleBackend:
    """N VehicleController objects: every guard exactly as on a vehicle (slower)."""

    def __init__(self, config: PlatoonConfig) -> None:
        self.controllers = [config.controller(i) for i in range(1, config.vehicles + 1)]
        self.flags = np.zeros(config.vehicles, dtype=np.int64)

    def cooperate(
        self,
        stamp,
        leader_speed=np.nan,
        leader_accel=np.nan,
        predecessor_speed=np.nan,
        predecessor_accel=np.nan,
        predecessor_distance=np.nan,
    ) -> None:
        """``VehicleController.cooperate`` of each vehicle with its entries of the arrays."""
        n = len(self.controllers)
        columns = [
            np.broadcast_to(np.asarray(x, dtype=float), (n,)).tolist()
            for x in (
                stamp,
                leader_speed,
                leader_accel,
                predecessor_speed,
                predecessor_accel,
                predecessor_distance,
            )
        ]
        for c, values in zip(self.controllers, zip(*columns, strict=True), strict=True):
            c.cooperate(*values)

    @property
    def distance_error(self) -> np.ndarray:
        """Each vehicle's distance error to the leader, as it broadcasts it (NaN: unknown)."""
        return np.array([c.distance_error for c in self.controllers])

    def step(self, t, front, rear, speeds) -> np.ndarray:
        if rear is None:  # one ideal sensor per gap: the rear gap is the follower's front gap
            rear = np.append(front[1:], np.nan)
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
    controllers: Callable[[PlatoonConfig, Plant], object] | None = None,
    v2v: V2VSpec | None = None,
) -> SimulationResult:
    """Run the closed loop of ``config`` in the world of its ``simulation`` section.

    ``backend``: ``batch`` (vectorised), ``vehicles`` (N VehicleController objects) or
    ``auto`` (batch unless the sensors can produce invalid samples, which only the per-vehicle
    guards handle). ``t_s`` splits E_ts from E_ss. ``progress(fraction)`` is called now and then.
    ``controllers(config, plant)`` replaces the PPC controllers (e.g. a baseline law) in the
    sampled mode: an object with ``step(t, front, rear, speeds) -> outputs`` and ``flags``;
    if it also has ``cooperate`` (as BatchController), it gets the V2V channel's deliveries.
    ``v2v`` overrides ``simulation.v2v``.
    """
    spec = spec or simulation_spec(config)
    v2v = v2v or v2v_spec(config)
    plant, sensor = build_plant(config, spec)
    if controllers is not None:
        return _simulate_sampled(
            config,
            spec,
            plant,
            sensor,
            controllers(config, plant),
            "custom",
            record_hz,
            t_s,
            progress,
            v2v,
        )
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
    ppc = BatchController(config) if backend == "batch" else VehicleBackend(config)
    return _simulate_sampled(
        config, spec, plant, sensor, ppc, backend, record_hz, t_s, progress, v2v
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
    v2v: V2VSpec,
) -> SimulationResult:
    n = config.vehicles
    dt = 1.0 / config.rate_hz
    ticks = round(spec.duration * config.rate_hz)
    every = max(1, round(config.rate_hz / record_hz))
    chunk = 1024
    buf_t = np.empty(chunk)
    buf_p = np.empty((chunk, n + 1))
    buf_v = np.empty((chunk, n + 1))
    buf_u = np.empty((chunk, n))
    buf_f = np.zeros((chunk, n), dtype=np.int64)
    recorded: list[tuple[np.ndarray, ...]] = []
    tracker = Tracker(config, t_s, spec.duration)
    ideal = sensor.ideal
    # the rear sensors are separate devices: independent noise and dropouts
    rear_sensor = RangeSensor(spec.sensor, np.random.default_rng([spec.seed, 1]))
    bidirectional = config.architecture == "bd"
    rear = None
    report_every = max(1, ticks // 100)
    pending = np.zeros(n, dtype=np.int64)
    cooperate = getattr(controllers, "cooperate", None)
    channel = None
    co = config.cooperation
    if cooperate is not None and (co is not None or backend == "custom"):
        timeout = math.inf if co is None else co.timeout  # relays forward no older leader state
        channel = Channel(v2v, n, dt, np.random.default_rng([spec.seed, 2]), timeout)
    relay_distance = channel is not None and co is not None and co.needs_distance
    j = 0
    for k in range(ticks + 1):
        t = k * dt
        p, v = plant.p, plant.v
        gaps = p[:-1] - p[1:]
        measured = gaps if ideal else sensor.measure(t, gaps)
        if bidirectional and not ideal:
            rear = np.append(rear_sensor.measure(t, gaps[1:]), np.nan)
        if channel is not None:
            leader, predecessor = channel.receive(k, t)
            cooperate(leader[0], leader_speed=leader[1], leader_accel=leader[2])
            cooperate(
                predecessor[0],
                predecessor_speed=predecessor[1],
                predecessor_accel=predecessor[2],
                predecessor_distance=predecessor[3],
            )
        output = controllers.step(t, measured, rear, v[1:])
        if channel is not None:  # the beacons due now, with the state of this tick
            values = np.append(0.0, controllers.distance_error) if relay_distance else None
            channel.broadcast(k, t, v, p, values)
        buf_t[j] = t
        buf_p[j] = p
        buf_v[j] = v
        buf_u[j] = output
        buf_f[j] = controllers.flags
        j += 1
        if j == chunk or k == ticks:
            tracker.update(buf_t[:j], dt, buf_p[:j], buf_v[:j], buf_u[:j], buf_f[:j])
            samples, pending = _decimate(
                k - j + 1, every, pending, buf_t[:j], buf_p[:j], buf_v[:j], buf_u[:j], buf_f[:j]
            )
            recorded.append(samples)
            j = 0
        if k == ticks:
            break
        plant.advance(dt, output, spec.substeps)
        if progress is not None and k % report_every == 0:
            progress(k / ticks)
    if progress is not None:
        progress(1.0)
    rec_t, rec_p, rec_v, rec_u, rec_f = (np.concatenate(a) for a in zip(*recorded, strict=True))
    return SimulationResult(
        config=config,
        spec=spec,
        t=rec_t,
        positions=rec_p,
        speeds=rec_v,
        outputs=rec_u,
        flags=rec_f,
        metrics=tracker.metrics(),
        integrator="sampled",
        backend=backend,
    )


def _decimate(first_tick: int, every: int, pending: np.ndarray, t, p, v, u, f):
    """Every ``every``-th tick of a chunk starting at global tick ``first_tick``.

    A sample's flags are the OR of every tick since the previous sample, so a one-tick flag is
    never lost to decimation; ``pending`` carries the ticks after a chunk's last sample.
    """
    ticks = np.arange(first_tick, first_tick + len(t))
    keep = ticks % every == 0
    kept = int(keep.sum())
    slot = np.cumsum(keep) - keep  # the sample at or after each tick
    flags = np.zeros((kept + 1, f.shape[1]), dtype=np.int64)
    np.bitwise_or.at(flags, slot, f)
    if kept:
        flags[0] |= pending
        pending[:] = 0
    pending |= flags[kept]
    return (t[keep], p[keep], v[keep], u[keep], flags[:kept]), pending


def _simulate_accurate(config, spec, plant, record_hz, t_s, progress) -> SimulationResult:
    from scipy.integrate import solve_ivp

    n = config.vehicles
    law = BatchController(config, rate_limit=False)  # continuous time has no sample period
    leader = plant.leader
    followers = plant.followers
    y0 = np.concatenate([plant.p, plant.v[1:]])
    rear = np.zeros(n)

    def closed_loop(t: float, y: np.ndarray) -> np.ndarray:
        v = y[n + 1 :]
        _ideal_v2v(law, t, leader, v)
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
    tracker = Tracker(config, t_s, spec.duration)
    positions = solution.y[: n + 1].T
    speeds = np.column_stack([[leader.speed(t) for t in solution.t], solution.y[n + 1 :].T])
    outputs = np.empty((len(solution.t), n))
    flags = np.zeros((len(solution.t), n), dtype=np.int64)
    dt = solution.t[1] - solution.t[0]
    for j, t in enumerate(solution.t):
        _ideal_v2v(law, t, leader, solution.y[n + 1 :, j])
        outputs[j] = _output_at(law, t, solution.y[:, j], n, rear)
        flags[j] = law.flags
    tracker.update(solution.t, dt, positions, speeds, outputs, flags)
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


def _ideal_v2v(law: BatchController, t: float, leader, speeds: np.ndarray) -> None:
    """Current leader speed and acceleration and predecessor speeds (accurate mode)."""
    if law.cooperation is None:
        return
    h = 1e-4
    accel = (leader.speed(t + h) - leader.speed(max(t - h, 0.0))) / (t + h - max(t - h, 0.0))
    predecessor = np.concatenate([[leader.speed(t)], speeds[:-1]])
    law.forget_v2v_stamps()  # solver stages may go back
    law.cooperate(t, leader_speed=leader.speed(t), leader_accel=accel)
    law.cooperate(t, predecessor_speed=predecessor)


def _output_at(law: BatchController, t: float, y: np.ndarray, n: int, rear: np.ndarray):
    """The law's outputs for the continuous state ``y = [p_0..p_N, v_1..v_N]``."""
    p, v = y[: n + 1], y[n + 1 :]
    gaps = p[:-1] - p[1:]
    rear[:-1] = gaps[1:]
    output = law.step(t, gaps, rear, v)
    law.last_t = -np.inf  # solver stages are not ticks
    return output
