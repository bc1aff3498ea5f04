"""The funnel stages: a normalised error clamped inside its funnel and turned into the law's term.

:class:`PositionFunnelStage` is one gap's funnel, eqs. (performance_functions), (ksi_p),
(epsilon_p), (r_p): its :meth:`~PositionFunnelStage.term` is the ``rho^-1 r(xi) eps(xi)`` of
eqs. (v_d_predecessor_f) and (v_d_bidirectional). :class:`VelocityFunnelStage` is the velocity
loop: the funnel of Section V-A (``rho_v`` latched at the first engaged tick), the force of eq.
(u), and the integral action on the same error (``ki`` > 0, not in the paper): ``I <- I - ki
e_v dt`` (:func:`~ppc_embedded.law.integrated`) clamped to ``+-integral_limit`` (anti-windup by
clamping), which takes over the steady force (drag) that the P-type funnel could only hold with a
steady error. A normalised error that reaches an edge is clamped to ``1 - funnel_clamp`` of it
(``hit`` = ``FUNNEL_VIOLATION``), so ``log`` stays finite and the barrier keeps pushing back.

Each stage keeps its last ``e``, ``rho``, ``xi`` for introspection. The ``...Array`` twins do
the same for a whole platoon at once (arrays over the vehicles, ``xp`` = numpy, as in
:mod:`ppc_embedded.law`); tests/test_stages.py holds each pair equal.
"""

from __future__ import annotations

import math
from typing import Any

from ppc_embedded.law import funnel_term, integrated, performance
from ppc_embedded.parameters import Funnel, VelocityFunnel
from ppc_embedded.status import FUNNEL

__all__ = [
    "PositionFunnelStage",
    "PositionFunnelStageArray",
    "VelocityFunnelStage",
    "VelocityFunnelStageArray",
]

_INF = math.inf


class PositionFunnelStage:
    """One gap's position funnel: ``term(rho, e)``, ``rho = performance(tau, 1, floor, decay)``
    of eq. (performance_functions) with ``tau`` the time since the funnels (re)started: the
    caller computes it once per tick for the funnels that share it (a call fewer per tick)."""

    __slots__ = (
        "m_lower",
        "m_upper",
        "floor",
        "decay",
        "xi_min",
        "xi_max",
        "e",
        "rho",
        "xi",
        "hit",
    )

    def __init__(self, funnel: Funnel, funnel_clamp: float) -> None:
        inside = 1.0 - funnel_clamp
        self.m_lower = funnel.m_lower
        self.m_upper = funnel.m_upper
        self.floor = funnel.floor
        self.decay = funnel.decay
        self.xi_min = -funnel.m_lower * inside
        self.xi_max = funnel.m_upper * inside
        self.reset()

    def reset(self) -> None:
        self.e = self.xi = 0.0
        self.rho = 1.0
        self.hit = 0

    def shares_rho(self, other: PositionFunnelStage) -> bool:
        """Whether ``other`` has the same rho(t) (the same floor and decay)."""
        return self.floor == other.floor and self.decay == other.decay

    def term(self, rho: float, e: float) -> float:
        """``rho^-1 r(xi) eps(xi)`` of ``xi = e / rho`` clamped inside ``(-m_lower, m_upper)``,
        ``rho`` this tick's normalised performance function (or 1 for the degraded mode's
        whole band); ``hit`` is ``FUNNEL_VIOLATION`` if it was clamped, else 0."""
        xi = e / rho
        hit = 0
        if xi >= self.xi_max:
            xi = self.xi_max
            hit = FUNNEL
        elif xi <= self.xi_min:
            xi = self.xi_min
            hit = FUNNEL
        self.e = e
        self.rho = rho
        self.xi = xi
        self.hit = hit
        return funnel_term(xi, rho, self.m_lower, self.m_upper)


class VelocityFunnelStage:
    """The velocity loop: ``force(tau, e_v, dt)`` is u of eq. (u) plus the integral action."""

    __slots__ = (
        "shape",
        "minus_kv",
        "ki",
        "integral_limit",
        "c",
        "decay",
        "xi_min",
        "xi_max",
        "rho_0",
        "e",
        "rho",
        "xi",
        "hit",
        "integral",
    )

    def __init__(
        self,
        shape: VelocityFunnel,
        funnel_clamp: float,
        kv: float,
        ki: float = 0.0,
        integral_limit: float = math.inf,
    ) -> None:
        self.shape = shape
        self.minus_kv = -kv  # eq. (u)'s factor
        self.ki = ki
        self.integral_limit = integral_limit
        self.c = shape.c
        self.decay = shape.decay
        self.xi_max = 1.0 - funnel_clamp
        self.xi_min = -self.xi_max
        self.reset()

    def reset(self) -> None:
        self.rho_0 = math.nan  # latched at the first term
        self.e = self.xi = self.integral = 0.0
        self.rho = 1.0
        self.hit = 0

    def force(self, tau: float, e_v: float, dt: float) -> float:
        """``-kv rho_v^-1 r eps + I`` of ``xi = e_v / rho_v(tau)`` clamped inside ``(-1, 1)``
        (``hit`` as :meth:`PositionFunnelStage.term`'s); the integral advances by one tick
        (none on the first, ``dt`` infinite)."""
        if self.rho_0 != self.rho_0:  # NaN until the first engaged tick latches it
            self.rho_0 = self.shape.initial(e_v)
        rho = performance(tau, self.rho_0, self.c, self.decay)
        # PositionFunnelStage.term's clamp with m = 1, written out: one method shared by both
        # classes made CPython 3.11's attribute caches polymorphic (+2,550 instructions per PF
        # tick, callgrind, 2026-12-21)
        xi = e_v / rho
        hit = 0
        if xi >= self.xi_max:
            xi = self.xi_max
            hit = FUNNEL
        elif xi <= self.xi_min:
            xi = self.xi_min
            hit = FUNNEL
        self.e = e_v
        self.rho = rho
        self.xi = xi
        self.hit = hit
        u = self.minus_kv * funnel_term(xi, rho, 1.0, 1.0)
        if self.ki:
            if dt < _INF:
                integral = integrated(self.integral, e_v, dt, self.ki)
                limit = self.integral_limit
                if integral > limit:
                    integral = limit
                elif integral < -limit:
                    integral = -limit
                self.integral = integral
            u += self.integral
        return u


class PositionFunnelStageArray:
    """:class:`PositionFunnelStage` for N gaps at once (parameters: one float where every
    vehicle shares it, else an array)."""

    def __init__(self, xp: Any, funnels: list[Funnel], funnel_clamp: float) -> None:
        self.xp = xp
        inside = 1.0 - funnel_clamp
        self.m_lower = _shared(xp, [f.m_lower for f in funnels])
        self.m_upper = _shared(xp, [f.m_upper for f in funnels])
        self.floor = _shared(xp, [f.floor for f in funnels])
        self.decay = _shared(xp, [f.decay for f in funnels])
        self.xi_min = -self.m_lower * inside
        self.xi_max = self.m_upper * inside
        self.n = len(funnels)
        self.reset()

    def reset(self) -> None:
        self.e = self.xi = self.xp.zeros(self.n)
        self.rho = self.xp.ones(self.n)
        self.hit = self.xp.zeros(self.n, dtype=bool)

    def rho_at(self, tau: Any, wide: Any = None) -> Any:
        """``performance(tau, 1, floor, decay)`` of eq. (performance_functions), 1 where ``wide``
        (the degraded mode)."""
        rho = performance(tau, 1.0, self.floor, self.decay, xp=self.xp)
        return rho if wide is None else self.xp.where(wide, 1.0, rho)

    def term(self, rho: Any, e: Any) -> Any:
        xp = self.xp
        raw = e / rho
        self.hit = (raw >= self.xi_max) | (raw <= self.xi_min)
        self.xi = xp.minimum(xp.maximum(raw, self.xi_min), self.xi_max)
        self.e, self.rho = e, rho
        return funnel_term(self.xi, rho, self.m_lower, self.m_upper, xp=xp)


class VelocityFunnelStageArray:
    """:class:`VelocityFunnelStage` for N vehicles at once (``kv`` one float or an array)."""

    def __init__(
        self,
        xp: Any,
        shape: VelocityFunnel,
        funnel_clamp: float,
        kv: Any,
        n: int,
        ki: float = 0.0,
        integral_limit: float = math.inf,
    ) -> None:
        self.xp, self.shape, self.n = xp, shape, n
        self.minus_kv = -kv  # eq. (u)'s factor
        self.ki, self.integral_limit = ki, integral_limit
        self.xi_max = 1.0 - funnel_clamp
        self.reset()

    def reset(self) -> None:
        xp = self.xp
        self.rho_0 = None
        self.e = self.xi = self.integral = xp.zeros(self.n)
        self.rho = xp.ones(self.n)
        self.hit = xp.zeros(self.n, dtype=bool)

    def force(self, tau: Any, e_v: Any, dt: float) -> Any:
        xp, shape = self.xp, self.shape
        if self.rho_0 is None:
            self.rho_0 = shape.a * xp.abs(e_v) + shape.b + shape.c
        rho = performance(tau, self.rho_0, shape.c, shape.decay, xp=xp)
        raw = e_v / rho
        self.hit = (raw >= self.xi_max) | (raw <= -self.xi_max)
        self.xi = xp.minimum(xp.maximum(raw, -self.xi_max), self.xi_max)
        self.e, self.rho = e_v, rho
        u = self.minus_kv * funnel_term(self.xi, rho, 1.0, 1.0, xp=xp)
        if self.ki:
            if dt < math.inf:
                integral = integrated(self.integral, e_v, dt, self.ki)
                self.integral = xp.clip(integral, -self.integral_limit, self.integral_limit)
            u = u + self.integral
        return u


def _shared(xp: Any, values: list[float]) -> Any:
    """One float where all vehicles share the value (cheaper per tick), else an array."""
    return values[0] if all(v == values[0] for v in values) else xp.asarray(values, dtype=float)
