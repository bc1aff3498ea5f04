"""Baseline longitudinal laws on the simulator's plant: the paper's linear laws (Section V-B) and
the Plexe controllers (ACC, PATH CACC, Ploeg's CACC), behind one interface.

Every law computes a desired acceleration ``a_i`` per follower; :class:`LongitudinalLaw` turns
it into a force through feedback linearisation with a wrong model, ``u_i = m_hat_i a_i -
f_hat_i(v_i)``, where mass and drag coefficients are each off by a factor drawn from ``[1 -
model_error, 1 + model_error]`` (the disturbance is not compensated), clipped to
``limits.output``. The laws, for ``p_i'' = a_i`` (gap_i = p_{i-1} - p_i, index 0 = leader):

* :class:`LinearBaseline`, PF: ``a_i = kp (gap_i - Delta_i) + kv (v_{i-1} - v_i)``; BD adds
  ``-kp e_{i+1} - kv (v_i - v_{i+1})`` (Hao and Barooah), the last vehicle keeps its own terms.
* :class:`ACC` (radar only: gap and range rate), constant time headway ``h``:
  ``a_i = -(1/h) (v_i - v_{i-1} + lambda (Delta_i + h v_i - gap_i))`` (Rajamani, *Vehicle
  Dynamics and Control*, 2nd ed., eq. 6.18; Plexe's ``MSCFModel_CC::_acc``, whose 2 m
  standstill distance is ``Delta_i`` here).
* :class:`CACC` (PATH, constant spacing), predecessor's and leader's speed and acceleration
  over V2V: ``a_i = a1 a_{i-1} + a2 a_0 + a3 (v_i - v_{i-1}) + a4 (v_i - v_0) + a5 (Delta_i -
  gap_i)`` with ``a1 = 1 - C1, a2 = C1, a3 = -(2 xi - C1 (xi + sqrt(xi^2 - 1))) omega_n,
  a4 = -C1 (xi + sqrt(xi^2 - 1)) omega_n, a5 = -omega_n^2`` (Rajamani eq. 7.39; Plexe's
  ``_cacc`` and ``recomputeParameters``).
* :class:`PloegCACC`, time headway ``h``, the predecessor's *desired* acceleration over V2V:
  ``h u_i' = -u_i + kp (gap_i - Delta_i - h v_i) + kd (v_{i-1} - v_i - h a_i) + u_{i-1}``
  integrated once per tick (Ploeg, Scheepers, van Nunen, van de Wouw and Nijmeijer, "Design
  and experimental evaluation of cooperative adaptive cruise control", ITSC 2011; Plexe's
  ``_ploeg``). The leader sends its acceleration as its ``u_0``.

Default gains (each law's ``default_gains``) are Plexe's defaults (``MSCFModel_CC``: C1 = 0.5,
xi = 1, omega_n = 0.2, lambda = 0.1, Ploeg h = 0.5 s, kp = 0.2, kd = 0.7). Other gain sets are
data (:func:`gain_set`:
``tuned`` = ``config/baselines/tuned_100hz.yaml``, found by ``benchmarks/tune_baselines.py``
for the Section V-A plant at 100 Hz, or a YAML file). Accelerations are measured as the speed
change over the last tick (an accelerometer). V2V goes through :class:`ppc_embedded.sim.v2v.
Channel` with the config's ``simulation.v2v`` (beacons, latency, loss, clocks, relays, outage;
``v2v_delay`` overrides the delay), as PPC's does: a message sent in a tick is used in the next
one at the earliest, and a lost one leaves the receiver with the newest it holds (as Plexe's
CACC keeps the last packet).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig, read_yaml
from ppc_embedded.controller import Status
from ppc_embedded.resources import shipped_path
from ppc_embedded.sim.models import DynamicVehicles, Plant
from ppc_embedded.sim.v2v import Channel, v2v_spec

__all__ = [
    "ACC",
    "CACC",
    "GAIN_SETS",
    "LAWS",
    "LINEAR_GAINS",
    "PLEXE_GAINS",
    "LinearBaseline",
    "LongitudinalLaw",
    "PloegCACC",
    "gain_set",
    "parse_gain_set",
]

# Tuned once at N = 10 on the Section V-A scenario at 1 kHz, seed 1, by `ppc compare
# --tune-baseline --rate 1000`: grid kp in {1, 2, 4, ..., 64}, kv in {2, 4, ..., 64}, minimising
# E_ts + E_ss among the gains that keep the gaps within limits and |u| <= 30 kN. Measured
# (2026-12-13): PF best kp = 64, kv = 64 (E_ts = 0.0155, E_ss = 0.645); BD best kp = 64,
# kv = 64 (E_ts = 0.314, E_ss = 26.0). Both sit at the grid's corner: larger gains keep
# improving E at N = 10; the grid stops at an 8 rad/s position loop, a realistic bandwidth for
# a vehicle's longitudinal control.
LINEAR_GAINS = {"pf": (64.0, 64.0), "bd": (64.0, 64.0)}
SATURATED = int(Status.SATURATED)


class _Inbox:
    """The newest V2V information each follower holds (held while nothing arrives): its
    predecessor's acceleration and broadcast value (Ploeg: its desired acceleration), the
    leader's speed and acceleration, through :class:`~ppc_embedded.sim.v2v.Channel`."""

    def __init__(self, config: PlatoonConfig, plant: Plant, seed: int, delay: float | None):
        spec = v2v_spec(config)
        if delay is not None:
            if not (math.isfinite(delay) and delay >= 0.0):
                raise ValueError(f"v2v_delay must be a finite delay >= 0 s, got {delay!r}")
            spec = dataclasses.replace(spec, delay=delay)
        n = config.vehicles
        self.channel = Channel(spec, n, 1.0 / config.rate_hz, np.random.default_rng([seed, 3]))
        self.leader_speed = np.full(n, plant.v[0])  # as if the state at t = 0 had arrived
        self.leader_accel = np.zeros(n)
        self.predecessor_accel = np.zeros(n)
        self.predecessor_value = np.zeros(n)

    def receive(self, k: int, t: float) -> None:
        leader, predecessor = self.channel.receive(k, t)
        got = np.isfinite(leader[0])
        self.leader_speed[got] = leader[1][got]
        self.leader_accel[got] = leader[2][got]
        got = np.isfinite(predecessor[0])
        self.predecessor_accel[got] = predecessor[2][got]
        self.predecessor_value[got] = predecessor[3][got]


class LongitudinalLaw:
    """A desired acceleration per follower, applied as a force with a wrong vehicle model.

    The simulator's controller interface: ``step(t, front, rear, speeds) -> outputs`` and
    ``flags``. Subclasses implement :meth:`acceleration` and name themselves: ``name`` (the
    row of a gain set and ``ppc compare``'s label), ``default_gains`` (the keyword arguments
    of their gains), ``headway`` (the spacing policy ``Delta_i + headway v_i``, 0: constant
    spacing, for the metrics), ``cooperative`` (uses V2V) and, for a law that prescribes a
    funnel of its own, :meth:`prescribed_funnel`.
    """

    name = ""
    default_gains: Mapping[str, float] = MappingProxyType({})
    headway = 0.0
    cooperative = False  # uses V2V

    @classmethod
    def prescribed_funnel(cls, gains: Mapping[str, float]) -> dict[str, float] | None:
        """The ``funnel:`` values (``rho_inf``, ``decay``) the law promises with ``gains``, by
        which ``ppc compare`` judges it; None: it promises only the gap limits."""
        return None

    def __init__(
        self,
        config: PlatoonConfig,
        plant: Plant,
        model_error: float = 0.15,
        seed: int = 0,
        v2v_delay: float | None = None,
    ) -> None:
        if not isinstance(plant.followers, DynamicVehicles):
            raise ValueError("the baseline laws need the dynamic (force) vehicle model")
        rng = np.random.default_rng([seed, 2])
        n = config.vehicles
        vehicles = plant.followers

        def wrong(x):
            return x * rng.uniform(1.0 - model_error, 1.0 + model_error, n)

        self.mass = wrong(vehicles.mass)
        self.drag = DynamicVehicles(
            self.mass, wrong(vehicles.drag_linear), wrong(vehicles.drag_quadratic), 0.0, 0.0, 0.0
        ).drag
        self.desired = np.array([f.desired_gap for f in config.funnels])
        self.bidirectional = config.architecture == "bd"
        self.plant = plant
        self.dt = 1.0 / config.rate_hz
        self.flags = np.zeros(n, dtype=np.int64)
        self.output_limit = config.output_limit
        self.inbox = _Inbox(config, plant, seed, v2v_delay) if self.cooperative else None
        self._last_speeds = plant.v.copy()

    def step(self, t, front_gaps, rear_gaps, speeds) -> np.ndarray:
        v = self.plant.v  # the neighbours' speeds: range rate (radar) or V2V
        measured = (v - self._last_speeds) / self.dt  # accelerometers, index 0 = leader
        self._last_speeds[:] = v
        k = round(t / self.dt)
        if self.inbox is not None:
            self.inbox.receive(k, t)
        accel = self.acceleration(front_gaps, v, measured)
        if self.inbox is not None:  # the beacons due now, with this tick's state
            self.inbox.channel.broadcast(k, t, v, self.plant.p, self.broadcast(measured))
        force = np.clip(
            self.mass * accel - self.drag(speeds), -self.output_limit, self.output_limit
        )
        self.flags[:] = np.where(np.abs(force) >= self.output_limit, SATURATED, 0)
        return force

    def acceleration(self, gaps: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Desired accelerations of the followers from their gaps, the speeds and measured
        accelerations of the whole string (each law uses only what its sensors give it)."""
        raise NotImplementedError

    def broadcast(self, a: np.ndarray) -> np.ndarray | None:
        """The value each vehicle (N+1, the leader first) sends in its beacons besides its
        speed and acceleration; None: nothing (cooperative laws only)."""
        return None


class LinearBaseline(LongitudinalLaw):
    """The paper's linear PF/BD baseline; needs the neighbours' speeds (relative-speed sensors),
    which PPC does not."""

    def __init__(self, config: PlatoonConfig, plant: Plant, kp: float, kv: float, **kw) -> None:
        super().__init__(config, plant, **kw)
        self.kp, self.kv = kp, kv

    def acceleration(self, gaps, v, a):
        e = gaps - self.desired
        de = v[:-1] - v[1:]
        accel = self.kp * e + self.kv * de
        if self.bidirectional:
            accel[:-1] -= self.kp * e[1:] + self.kv * de[1:]
        return accel


class ACC(LongitudinalLaw):
    """Constant time-headway ACC, radar only (Rajamani eq. 6.18, Plexe ``_acc``)."""

    name = "acc"
    default_gains = MappingProxyType({"headway": 1.2, "lam": 0.1})
    headway = 1.2

    def __init__(self, config, plant, headway: float = headway, lam: float = 0.1, **kw) -> None:
        super().__init__(config, plant, **kw)
        self.headway, self.lam = headway, lam

    def acceleration(self, gaps, v, a):
        h = self.headway
        return -(v[1:] - v[:-1] + self.lam * (self.desired + h * v[1:] - gaps)) / h


class CACC(LongitudinalLaw):
    """PATH CACC, constant spacing, predecessor + leader over V2V (Rajamani eq. 7.39)."""

    name = "cacc"
    default_gains = MappingProxyType({"c1": 0.5, "xi": 1.0, "omega_n": 0.2})
    cooperative = True

    def __init__(
        self, config, plant, c1: float = 0.5, xi: float = 1.0, omega_n: float = 0.2, **kw
    ) -> None:
        super().__init__(config, plant, **kw)
        root = xi + math.sqrt(xi * xi - 1.0)
        self.alpha = (
            1.0 - c1,
            c1,
            -(2.0 * xi - c1 * root) * omega_n,
            -c1 * root * omega_n,
            -omega_n * omega_n,
        )

    def acceleration(self, gaps, v, a):
        a1, a2, a3, a4, a5 = self.alpha
        inbox, own = self.inbox, v[1:]
        return (
            a1 * inbox.predecessor_accel
            + a2 * inbox.leader_accel
            + a3 * (own - v[:-1])
            + a4 * (own - inbox.leader_speed)
            + a5 * (self.desired - gaps)
        )


class PloegCACC(LongitudinalLaw):
    """Ploeg's time-headway CACC with the predecessor's desired acceleration over V2V."""

    name = "ploeg"
    default_gains = MappingProxyType({"headway": 0.5, "kp": 0.2, "kd": 0.7})
    headway = 0.5
    cooperative = True

    def __init__(
        self, config, plant, headway: float = headway, kp: float = 0.2, kd: float = 0.7, **kw
    ) -> None:
        super().__init__(config, plant, **kw)
        self.headway, self.kp, self.kd = headway, kp, kd
        self.u = np.zeros(config.vehicles)

    def acceleration(self, gaps, v, a):
        h = self.headway
        received = self.inbox.predecessor_value  # u_{i-1} as sent (the leader's: its a_0)
        own = v[1:]
        du = (
            -self.u
            + self.kp * (gaps - self.desired - h * own)
            + self.kd * (v[:-1] - own - h * a[1:])
            + received
        ) / h
        self.u += du * self.dt
        return self.u

    def broadcast(self, a):
        return np.append(a[:1], self.u)


LAWS = {law.name: law for law in (ACC, CACC, PloegCACC)}


# The gains of every baseline by row name (keyword arguments of the law): Plexe's defaults for the
# Plexe laws, LINEAR_GAINS for the linear ones. A gain set maps some of these rows to some keys.
PLEXE_GAINS: dict[str, dict[str, float]] = {
    **{name: dict(law.default_gains) for name, law in LAWS.items()},
    **{f"linear-{a}": {"kp": kp, "kv": kv} for a, (kp, kv) in LINEAR_GAINS.items()},
}
GAIN_SETS = {"plexe": None, "tuned": "baselines/tuned_100hz.yaml"}  # name -> shipped file


def parse_gain_set(
    data: Any, source: str = "<gains>", rows: Mapping[str, Mapping[str, float]] = PLEXE_GAINS
) -> dict[str, dict[str, float]]:
    """Validate a gain set (``{law: {key: value}}``, e.g. from YAML) into the full gains of every
    row of ``rows`` (default :data:`PLEXE_GAINS`; ``ppc compare`` adds the rows of the laws it
    imports); rows and keys it does not give keep their defaults.

    Raises :class:`ConfigError` naming ``source: law.key: reason`` for an unknown law or key, a
    value that is not a finite positive number, ``xi < 1`` or ``c1 > 1`` (CACC, eq. 7.39).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping law -> {{gain: value}}")
    gains = {law: dict(values) for law, values in rows.items()}
    for law, values in data.items():
        if law not in gains:
            raise ConfigError(f"{source}: {law}: unknown law (known: {', '.join(gains)})")
        if not isinstance(values, Mapping):
            raise ConfigError(f"{source}: {law}: expected a mapping gain -> value")
        for key, value in values.items():
            name = f"{source}: {law}.{key}"
            if key not in gains[law]:
                raise ConfigError(f"{name}: unknown gain (known: {', '.join(gains[law])})")
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{name}: expected a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name}: must be finite and > 0, got {value!r}")
            gains[law][key] = float(value)
    cacc = gains["cacc"]
    if cacc["xi"] < 1.0:
        raise ConfigError(f"{source}: cacc.xi: must be >= 1 (sqrt(xi^2 - 1)), got {cacc['xi']}")
    if cacc["c1"] > 1.0:
        raise ConfigError(f"{source}: cacc.c1: must be <= 1 (weight 1 - C1), got {cacc['c1']}")
    return gains


def gain_set(
    choice: str, rows: Mapping[str, Mapping[str, float]] = PLEXE_GAINS
) -> dict[str, dict[str, float]]:
    """The baselines' gains: ``plexe`` (Plexe's defaults, the 1 kHz linear gains), ``tuned``
    (the shipped ``baselines/tuned_100hz.yaml``) or the path of a YAML gain set; ``rows`` as
    :func:`parse_gain_set`'s."""
    if choice in GAIN_SETS and GAIN_SETS[choice] is None:
        return parse_gain_set({}, choice, rows)
    path = shipped_path(GAIN_SETS[choice]) if choice in GAIN_SETS else Path(choice)
    return parse_gain_set(read_yaml(path), str(path), rows)
