"""The controller's parameters, validated and frozen: funnels, velocity funnel, cooperation.

Built from YAML by :mod:`ppc_embedded.config`; each ``ValueError`` names the parameter. The
design rationale of every parameter is in ``docs/controller.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ppc_embedded.law import performance, position_decay_floor, spacing_error

__all__ = ["ARCHITECTURES", "FALLBACKS", "MODES", "Cooperation", "Funnel", "VelocityFunnel"]

ARCHITECTURES = ("pf", "bd")
MODES = ("dynamic", "kinematic")
FALLBACKS = ("hold", "range_rate")  #: Cooperation.fallback: what replaces lost V2V


def require(ok: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``ok``."""
    if not ok:
        raise ValueError(message)


def finite_positive(name: str, value: float) -> None:
    require(math.isfinite(value) and value > 0.0, f"{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class Funnel:
    """Position funnel of one gap: ``-m_lower rho(t) < e < m_upper rho(t)``, eq. (pp_inequalities).

    ``rho`` follows eq. (performance_functions) with ``rho_inf`` [m] and ``decay`` = l [1/s].
    ``e = gap - desired_gap`` (the paper's constant spacing), or with a time ``headway`` h > 0
    [s] ``e = gap - (desired_gap + h v)``, v the follower's own speed
    (:func:`~ppc_embedded.law.spacing_error`; the bounds then hold at every admitted speed,
    :func:`~ppc_embedded.law.funnel_bounds`).
    """

    desired_gap: float
    m_lower: float
    m_upper: float
    rho_inf: float
    decay: float
    headway: float = 0.0

    def __post_init__(self) -> None:
        for name in ("desired_gap", "m_lower", "m_upper", "decay"):
            finite_positive(name, getattr(self, name))
        require(
            math.isfinite(self.headway) and self.headway >= 0.0,
            f"headway must be finite and >= 0, got {self.headway!r}",
        )
        m_max = max(self.m_lower, self.m_upper)
        require(
            0.0 < self.rho_inf < m_max,
            f"rho_inf must be > 0 and < max(m_lower, m_upper) = {m_max:g}, got {self.rho_inf!r}",
        )

    @property
    def floor(self) -> float:
        """Steady-state value of the normalised ``rho``."""
        return position_decay_floor(self.rho_inf, self.m_lower, self.m_upper)

    def rho(self, t: float) -> float:
        """Normalised performance function, eq. (performance_functions)."""
        return performance(t, 1.0, self.floor, self.decay)

    def contains(self, gap: float, t: float = 0.0, speed: float = 0.0) -> bool:
        """True when ``gap`` is strictly inside the funnel at time ``t`` and own ``speed``,
        eq. (pp_inequalities)."""
        e_p = spacing_error(gap, self.desired_gap, self.headway, speed)
        rho = self.rho(t)
        return -self.m_lower * rho < e_p < self.m_upper * rho


@dataclass(frozen=True)
class VelocityFunnel:
    """``rho_v(t) = (a |e_v(0)| + b) exp(-decay t) + c``, latched at the first tick (Sec. V-A)."""

    a: float = 2.0
    b: float = 0.0
    c: float = 0.1
    decay: float = 0.1

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.a) and self.a >= 1.0,
            f"a must be >= 1 so that rho_v(0) > |e_v(0)| for any e_v(0), got {self.a!r}",
        )
        require(math.isfinite(self.b) and self.b >= 0.0, f"b must be >= 0, got {self.b!r}")
        finite_positive("c", self.c)
        finite_positive("decay", self.decay)

    def initial(self, e_v0: float) -> float:
        """``rho_v(0)``, which exceeds ``|e_v0|`` because a >= 1 and c > 0."""
        return self.a * abs(e_v0) + self.b + self.c


@dataclass(frozen=True)
class Cooperation:
    """The ``cooperative:`` section: V2V feed-forward and the relayed distance error (not in
    the paper; ``docs/controller.md`` has the design and its measurements).

    * v_d gets ``leader_speed_weight * v_0 + predecessor_speed_weight * v_{i-1}`` (weights in
      [0, 1], sum <= 1; the leader's speed brought to now with its acceleration if
      ``extrapolate``) and the output ``leader_accel_gain * a_0 + predecessor_accel_gain *
      a_{i-1}`` (kg on the force in dynamic mode, s on v_d in kinematic mode).
    * ``leader_distance_weight`` beta in [0, 1]: the position funnel acts on ``e_i + beta
      clamp(E_{i-1}, +-max_distance_error)``, E_{i-1} the predecessor's distance error to the
      leader received by V2V and brought to now by the vehicle's odometry; the vehicle
      broadcasts its own ``E_i = e_i + E_{i-1}`` (needs ``leader_speed_weight`` > 0).
    * Information older than ``timeout`` [s] is lost (``Status.V2V_LOST``); then ``fallback``:
      ``hold`` (the speed feed-forward holds, the acceleration term is 0, the position funnel
      widens to the whole band with ``fallback_kp`` until V2V has been back for at least
      ``recovery_time`` s and the gap error is within ``rho_inf``; v_d moves between the laws
      with time constant ``fallback_filter``) or ``range_rate`` (a lost predecessor speed is
      own speed + the range rate low-passed with ``range_rate_filter``, then with
      ``fallback_filter``; a lost leader speed is replaced by the predecessor's).
    * Received accelerations beyond ``max_accel`` [m/s^2] count 0.
    """

    leader_speed_weight: float = 0.0
    predecessor_speed_weight: float = 0.0
    leader_accel_gain: float = 0.0
    predecessor_accel_gain: float = 0.0
    timeout: float = 0.5
    extrapolate: bool = True
    fallback: str = "hold"
    fallback_kp: float = 20.0
    recovery_time: float = 0.0
    range_rate_filter: float = 0.05
    fallback_filter: float = 1.0
    max_accel: float = 20.0
    blend_time: float = 0.0
    leader_distance_weight: float = 0.0
    max_distance_error: float = 1.0

    def __post_init__(self) -> None:
        for name in ("leader_speed_weight", "predecessor_speed_weight", "leader_distance_weight"):
            value = getattr(self, name)
            require(
                math.isfinite(value) and 0.0 <= value <= 1.0,
                f"{name} must be in [0, 1], got {value!r}",
            )
        total = self.leader_speed_weight + self.predecessor_speed_weight
        require(
            total <= 1.0 + 1e-12,
            f"leader_speed_weight + predecessor_speed_weight must be <= 1, got {total:g}",
        )
        for name in ("leader_accel_gain", "predecessor_accel_gain"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, f"{name} must be >= 0, got {value!r}")
        finite_positive("timeout", self.timeout)
        finite_positive("fallback_kp", self.fallback_kp)
        require(
            math.isfinite(self.recovery_time) and self.recovery_time >= 0.0,
            f"recovery_time must be finite and >= 0, got {self.recovery_time!r}",
        )
        require(self.fallback in FALLBACKS, f"fallback must be one of {FALLBACKS}")
        for name in ("range_rate_filter", "fallback_filter", "blend_time"):
            value = getattr(self, name)
            require(
                math.isfinite(value) and value >= 0.0,
                f"{name} must be finite and >= 0, got {value!r}",
            )
        finite_positive("max_accel", self.max_accel)
        finite_positive("max_distance_error", self.max_distance_error)
        require(
            self.leader_distance_weight == 0.0 or self.leader_speed_weight > 0.0,
            "leader_distance_weight needs leader_speed_weight > 0 (the leader's speed brings "
            "the received distance error to now)",
        )

    @property
    def needs_leader(self) -> bool:
        return self.leader_speed_weight > 0.0 or self.leader_accel_gain > 0.0

    @property
    def needs_predecessor(self) -> bool:
        return self.predecessor_speed_weight > 0.0 or self.predecessor_accel_gain > 0.0

    @property
    def needs_distance(self) -> bool:
        return self.leader_distance_weight > 0.0
