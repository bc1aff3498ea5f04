"""Sampled-data (zero-order-hold) funnel control from the sampled gap alone: a study, measured
and not adopted (studies/sampled_funnel/README.md).

After Lanza, "On derivative-free sample-and-hold control with prescribed performance", arXiv
2402.05688, and Lanza, Dennstaedt, Worthmann et al., "Sampled-data funnel control and its use
for safe continual learning", arXiv 2303.00523. :class:`SampledFunnel` is a
:class:`~ppc_embedded.sim.baseline.LongitudinalLaw`, so ``ppc compare`` runs it from a checkout
like any baseline: ``--methods studies.sampled_funnel.law:SampledFunnel`` (row ``sampled`` of
a gain set); :func:`sampling_bound` is its sufficient sampling time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.law import performance
from ppc_embedded.sim.baseline import LongitudinalLaw
from ppc_embedded.sim.models import make_leader
from ppc_embedded.sim.scenario import simulation_spec

__all__ = [
    "DEFAULT_GAINS",
    "SampledFunnel",
    "SamplingBound",
    "plant_sampling_bound",
    "sampling_bound",
]

#: beta [m/s^2], activation threshold lam, prediction horizon [s], rho_inf [m], decay [1/s]
DEFAULT_GAINS = MappingProxyType(
    {"beta": 8.0, "lam": 0.1, "horizon": 1.0, "rho_inf": 0.1, "decay": 2.0}
)
METHOD = "studies.sampled_funnel.law:SampledFunnel"  #: its ``ppc compare --methods`` name


class SampledFunnel(LongitudinalLaw):
    """Sampled-data funnel control of the gap error from the sampled gap alone (no derivative,
    no V2V, no relative-speed sensor): the structure of Lanza's derivative-free sample-and-hold
    controller for relative degree two (arXiv 2402.05688, Sec. 1: output samples only,
    piecewise-constant input, a sufficient uniform sampling rate) and of the sampled-data
    funnel controller of Lanza, Dennstaedt, Worthmann et al. (arXiv 2303.00523: an activation
    threshold ``lam`` inside the funnel, zero input below it, a bounded feedback above it).

    Only those papers' abstracts and introductions could be read here, so the equations are
    this module's reconstruction, not copied from the papers (studies/sampled_funnel/README.md).
    Per follower and sample ``t_k = k tau``, with ``e_k = gap_k - Delta_i``:

    * funnel ``psi_k = M rho(t_k)``, ``M = m_upper`` for ``e >= 0`` and ``m_lower`` below
      (eq. pp_inequalities), ``rho`` of eq. (performance_functions) with the gains' ``rho_inf``
      [m] and ``decay``;
    * derivative-free prediction ``p_k = e_k + horizon (e_k - e_{k-1}) / tau`` (the difference
      quotient of two samples stands in for ``e'``); ``w_k = e_k / psi_k``, ``xi_k = p_k /
      psi_k`` (``psi`` of ``p_k``'s sign);
    * input, held over ``[t_k, t_{k+1})``: ``a_k = beta sat(xi_k)`` if ``max(|w_k|, |xi_k|) >=
      lam``, else 0 (``sat`` clips to [-1, 1]: ``|a_k| <= beta``).

    A gap that is not finite holds the previous sample's command and leaves ``e_{k-1}``
    unchanged (the hold continues; the next valid sample resumes).
    """

    name = "sampled"
    default_gains = DEFAULT_GAINS

    @classmethod
    def prescribed_funnel(cls, gains):
        """Judged by its own funnel: its gains' ``rho_inf`` [m] and ``decay``."""
        return {"rho_inf": gains["rho_inf"], "decay": gains["decay"]}

    def __init__(
        self,
        config,
        plant,
        beta: float = 8.0,
        lam: float = 0.1,
        horizon: float = 1.0,
        rho_inf: float = 0.1,
        decay: float = 2.0,
        **kw,
    ) -> None:
        super().__init__(config, plant, **kw)
        if not 0.0 < lam < 1.0:
            raise ValueError(f"sampled.lam: the activation threshold must be in (0, 1), got {lam}")
        self.m_lower = np.array([f.m_lower for f in config.funnels])
        self.m_upper = np.array([f.m_upper for f in config.funnels])
        widest = np.maximum(self.m_lower, self.m_upper)
        if not 0.0 < rho_inf < widest.min():
            raise ValueError(
                f"sampled.rho_inf: must be > 0 and < max(m_lower, m_upper) = {widest.min():g}, "
                f"got {rho_inf}"
            )
        self.beta, self.lam, self.horizon, self.decay = beta, lam, horizon, decay
        self.floor = rho_inf / widest  # law.position_decay_floor, per follower
        self.previous = np.full(config.vehicles, np.nan)  # e_{k-1}; NaN before the first sample
        self.command = np.zeros(config.vehicles)
        self.tick = 0

    def funnel(self, t: float, e: np.ndarray) -> np.ndarray:
        """``psi(t)`` on the side of ``e``: ``m_upper rho`` for ``e >= 0``, else ``m_lower rho``."""
        rho = performance(t, 1.0, self.floor, self.decay, xp=np)
        return np.where(e >= 0.0, self.m_upper, self.m_lower) * rho

    def acceleration(self, gaps, v, a):
        t = self.tick * self.dt
        self.tick += 1
        e = gaps - self.desired
        previous = np.where(np.isnan(self.previous), e, self.previous)
        predicted = e + self.horizon * (e - previous) / self.dt
        w, xi = e / self.funnel(t, e), predicted / self.funnel(t, predicted)
        active = np.maximum(np.abs(w), np.abs(xi)) >= self.lam
        command = np.where(active, self.beta * np.clip(xi, -1.0, 1.0), 0.0)
        valid = np.isfinite(e)
        self.command = np.where(valid, command, self.command)
        self.previous = np.where(valid, e, self.previous)
        return self.command.copy()


@dataclasses.dataclass(frozen=True)
class SamplingBound:
    """:func:`sampling_bound`'s answer for one follower."""

    tau: float  # sufficient sampling time of the zero-input samples [s]
    drift: float  # bound on |e''| with zero input [m/s^2]
    beta_needed: float  # smallest beta with (1 - model_error) beta >= drift (inf: none)
    beta_allowed: float  # largest beta the input bound allows at top speed, heaviest vehicle

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.tau

    @property
    def authority(self) -> bool:
        """The input dominates the drift within the input bound (the second condition)."""
        return self.beta_needed <= self.beta_allowed


def sampling_bound(
    *,
    mass: tuple[float, float],
    drag_linear: float,
    drag_quadratic: float,
    disturbance: float,
    leader_accel: float,
    top_speed: float,
    u_max: float,
    model_error: float,
    m_lower: float,
    m_upper: float,
    beta: float,
    lam: float,
    horizon: float,
    rho_inf: float,
    decay: float,
    follower: int = 1,
) -> SamplingBound:
    """Sufficient sampling time of :class:`SampledFunnel` for the Section V-A plant (derived in
    studies/sampled_funnel/README.md, in the form of the papers' bounds: one sample must not carry
    the error from the activation threshold to the funnel boundary).

    With zero input the feedback-linearised follower accelerates by at most ``R = (model_error
    drag(top_speed) + disturbance) / m_min``; its predecessor by ``leader_accel`` (follower 1)
    or ``(1 + model_error) beta + R`` (a follower running the same law): ``|e''| <= A =
    predecessor + R``, and ``B = A + (1 + model_error) beta / 2`` bounds the error of the
    two-sample prediction over one sample (``B tau^2``). A zero-input sample keeps the error
    inside ``psi`` if ``tau <= horizon``, ``tau <= (1 - lam) / decay`` and ``B tau^2 <= (1 -
    lam) psi_inf`` with ``psi_inf = min(m_lower, m_upper) rho_inf / max(m_lower, m_upper)``.
    The second condition, ``(1 - model_error) beta >= A`` within ``m_max (1 + model_error) beta
    + (1 + model_error) drag(top_speed) <= u_max``, is :attr:`SamplingBound.authority`.
    """
    numbers = (drag_linear, drag_quadratic, disturbance, leader_accel, top_speed, u_max)
    numbers += (model_error, m_lower, m_upper, beta, horizon, rho_inf, decay, *mass)
    if not all(math.isfinite(x) and x >= 0.0 for x in numbers):
        raise ValueError(f"sampling_bound: every bound must be finite and >= 0, got {numbers}")
    if not (0.0 < lam < 1.0 and 0.0 < mass[0] <= mass[1] and rho_inf > 0.0 and follower >= 1):
        raise ValueError(
            "sampling_bound: need 0 < lam < 1, 0 < m_min <= m_max, rho_inf > 0, follower >= 1"
        )
    drag = (drag_linear + drag_quadratic * top_speed) * top_speed
    residual = (model_error * drag + disturbance) / mass[0]
    gain = 1.0 + model_error
    predecessor = leader_accel if follower == 1 else gain * beta + residual
    drift = predecessor + residual
    margin = (1.0 - lam) * min(m_lower, m_upper) * rho_inf / max(m_lower, m_upper)
    tau = math.sqrt(margin / (drift + gain * beta / 2.0))
    tau = min(tau, horizon, (1.0 - lam) / decay if decay > 0.0 else math.inf)
    # (1 - eps) beta >= predecessor + R; the predecessor's own beta counts for follower >= 2
    spare = 1.0 - model_error - (gain if follower > 1 else 0.0)
    fixed = residual + (leader_accel if follower == 1 else residual)
    needed = fixed / spare if spare > 0.0 else math.inf
    allowed = (u_max - gain * drag) / (gain * mass[1])
    return SamplingBound(tau, drift, needed, allowed)


def plant_sampling_bound(
    config: PlatoonConfig,
    gains: Mapping[str, float],
    model_error: float = 0.15,
    follower: int = 1,
) -> SamplingBound:
    """:func:`sampling_bound` with the plant bounds of ``config``'s ``simulation`` section (mass
    and disturbance ranges, drag, the leader's largest speed and acceleration, sampled at 1 ms
    over the run), its input bound and follower 1's funnel limits; ``gains`` as the law's."""
    spec = simulation_spec(config)
    leader = make_leader(spec.leader)
    t = np.arange(0.0, spec.duration + 1e-3, 1e-3)
    speed = np.array([leader.speed(x) for x in t])
    vehicle, funnel = spec.vehicle, config.funnels[0]
    return sampling_bound(
        mass=vehicle.mass,
        drag_linear=vehicle.drag_linear,
        drag_quadratic=vehicle.drag_quadratic,
        disturbance=vehicle.disturbance_amplitude[1],
        leader_accel=float(np.abs(np.diff(speed)).max() / 1e-3),
        top_speed=float(np.abs(speed).max()),
        u_max=config.output_limit,
        model_error=model_error,
        m_lower=funnel.m_lower,
        m_upper=funnel.m_upper,
        follower=follower,
        **{k: gains[k] for k in DEFAULT_GAINS},
    )
