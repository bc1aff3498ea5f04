"""The prescribed-performance control law of Verginis et al., standard library only.

Every function is written with arithmetic operators and ``xp.exp`` / ``xp.log`` so that the
same code serves one vehicle (``xp=math``, floats) and a whole platoon at once (``xp=numpy``,
arrays). Equation labels are the paper's ``\\label`` names.

Conventions: ``rho`` is the *normalised* performance function of eq. (performance_functions)
(``rho(0) = 1``); the funnel on the position error is ``-m_lower*rho < e_p < m_upper*rho``
(eq. pp_inequalities), so the normalised error ``xi = e_p / rho`` (eq. ksi_p) must stay in
``(-m_lower, m_upper)``. The velocity stage is the same construction with ``m_lower = m_upper = 1``
and ``rho = rho_v`` (eqs. ksi_v, r_v, epsilon_v).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "cooperative_feedforward",
    "extrapolated_speed",
    "funnel_bounds",
    "funnel_margin",
    "funnel_term",
    "integrated",
    "low_pass",
    "modulated_error",
    "performance",
    "position_decay_floor",
    "spacing_error",
    "transformation_gain",
]


def funnel_bounds(
    desired_gap: float,
    collision_gap: float,
    connectivity_gap: float,
    headway: float = 0.0,
    top_speed: float = 0.0,
) -> tuple[float, float]:
    """``(m_lower, m_upper)`` from the gap limits, eq. (M_upper+lower).

    With a time headway ``h`` (desired gap ``d_0 + h v``, see :func:`spacing_error`) the bounds
    hold for every speed ``|v| <= top_speed``: ``m_lower = d_0 - h top_speed - Delta_col``,
    ``m_upper = Delta_con - d_0 - h top_speed``.
    """
    reach = headway * top_speed
    return desired_gap - collision_gap - reach, connectivity_gap - desired_gap - reach


def spacing_error(gap: Any, desired_gap: Any, headway: Any, speed: Any) -> Any:
    """``e = gap - (d_0 + h v)``: the constant time-headway spacing error (floats or arrays).

    Not in the paper (``h = 0`` is its ``e_p``); the policy of Rajamani, *Vehicle Dynamics and
    Control*, ch. 7, and Ploeg et al. 2011. Not clamped at ``v < 0``: a vehicle rocking about
    standstill keeps the damping ``h`` gives (measured: with ``max(v, 0)`` the tail of an N = 150
    string oscillated at up to -2.5 m/s before the start wave reached it and lost a funnel).
    ``headway`` is one value; 0 gives exactly ``gap - d_0`` (``speed`` is then not used).
    """
    if not headway:
        return gap - desired_gap
    return gap - desired_gap - headway * speed


def position_decay_floor(rho_inf: float, m_lower: float, m_upper: float) -> float:
    """Steady-state value ``rho_inf / max(m_lower, m_upper)`` of eq. (performance_functions)."""
    return rho_inf / max(m_lower, m_upper)


def performance(t: Any, rho_0: Any, rho_inf: Any, decay: Any, xp: Any = math) -> Any:
    """``(rho_0 - rho_inf) exp(-decay t) + rho_inf``.

    With ``rho_0 = 1`` and ``rho_inf = position_decay_floor(...)`` this is eq.
    (performance_functions); with ``rho_0 = a|e_v(0)| + b + c`` and ``rho_inf = c`` it is the
    velocity funnel ``rho_v`` of Section V-A.
    """
    return (rho_0 - rho_inf) * xp.exp(-decay * t) + rho_inf


def modulated_error(xi: Any, m_lower: Any, m_upper: Any, xp: Any = math) -> Any:
    """``eps = ln((1 + xi/m_lower) / (1 - xi/m_upper))``, eqs. (epsilon_p), (epsilon_v)."""
    return xp.log((1.0 + xi / m_lower) / (1.0 - xi / m_upper))


def transformation_gain(xi: Any, m_lower: Any, m_upper: Any) -> Any:
    """``r = (1/m_lower + 1/m_upper) / ((1 + xi/m_lower)(1 - xi/m_upper))``, eqs. (r_p), (r_v).

    ``r`` is ``d eps / d xi``: positive inside the funnel, unbounded at its edges.
    """
    return (1.0 / m_lower + 1.0 / m_upper) / ((1.0 + xi / m_lower) * (1.0 - xi / m_upper))


def funnel_term(xi: Any, rho: Any, m_lower: Any, m_upper: Any, xp: Any = math) -> Any:
    """``rho^-1 r(xi) eps(xi)``: the building block of every output of the law.

    eq. (v_d_predecessor_f):  ``v_d_i = kp * funnel_term(xi_p_i, rho_p_i, M_i)``
    eq. (v_d_bidirectional):  ``v_d_i = kp * (funnel_term_i - funnel_term_{i+1})`` (row i of S^T)
    eq. (u):                  ``u_i = -kv * funnel_term(xi_v_i, rho_v_i, 1, 1)``

    Written out (not composed of the two functions above) because it runs on every tick, with
    both factors multiplied by ``m_lower m_upper``: ``r = (m_l + m_u) / ((m_l + xi)(m_u - xi))``,
    ``eps = ln(m_u (m_l + xi) / (m_l (m_u - xi)))`` (two divisions fewer).
    """
    below = m_lower + xi
    above = m_upper - xi
    return (m_lower + m_upper) * xp.log(m_upper * below / (m_lower * above)) / (below * above * rho)


def funnel_margin(xi: Any, m_lower: Any, m_upper: Any, xp: Any = math) -> Any:
    """Fraction of the funnel left on the nearer side: 1 at ``xi = 0``, 0 on an edge, < 0 outside.

    ``min((xi + m_lower)/m_lower, (m_upper - xi)/m_upper)``; for the velocity stage use 1, 1.
    """
    if xp is math:
        return min(1.0 + xi / m_lower, 1.0 - xi / m_upper)
    return xp.minimum(1.0 + xi / m_lower, 1.0 - xi / m_upper)


# --- cooperative (V2V) feed-forward, beside the paper's law ----------------------------------
# Not in the paper: the CACC literature's terms (Rajamani et al., PATH, leader + predecessor;
# Ploeg et al. 2011, predecessor) added to v_d of eq. (v_d_predecessor_f) / (v_d_bidirectional)
# and to u of eq. (u). With all gains 0 the law is the paper's.


def extrapolated_speed(speed: Any, accel: Any, age: Any, extrapolate: Any) -> Any:
    """A received speed brought to now: ``v + extrapolate * a * age`` (``extrapolate`` 0 or 1)."""
    return speed + extrapolate * accel * age


def cooperative_feedforward(
    leader: Any, predecessor: Any, leader_gain: Any, predecessor_gain: Any
) -> Any:
    """``w_0 x_0 + w_p x_{i-1}``: the leader/predecessor feed-forward of a speed or acceleration.

    Speeds (weights in [0, 1], sum <= 1) are added to v_d; accelerations (gains in kg for u,
    dynamic mode, or in s for v_d, kinematic mode) to the output.
    """
    return leader_gain * leader + predecessor_gain * predecessor


def low_pass(previous: Any, value: Any, dt: Any, time_constant: Any) -> Any:
    """One step of a first-order low-pass: ``y + dt / (tau + dt) * (x - y)``; tau = 0: x, also
    at dt = 0 (two ticks with one stamp), where the quotient would be 0 / 0."""
    if not time_constant:
        return previous + (value - previous)
    return previous + (value - previous) * dt / (time_constant + dt)


def integrated(integral: Any, e_v: Any, dt: Any, ki: Any) -> Any:
    """One step of integral action on the velocity error, ``I - ki e_v dt`` (not in the paper).

    A P-type velocity funnel needs a steady error to hold a steady force (drag at cruise
    speed); every follower then needs the same position correction, which adds up in the
    errors to the leader and, under BD (eq. v_d_bidirectional), in the front follower's funnel
    term. The integral takes that force over; the caller clamps it (anti-windup).
    """
    return integral - ki * e_v * dt
