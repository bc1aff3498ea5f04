"""The degraded mode of ``Cooperation.fallback: hold``: the whole band while V2V is lost.

Three modes, one pure transition (:func:`degraded_transition`, in the manner of openpilot's
``long_control_state_trans``):

* ``NOMINAL``: the nominal funnels and gain;
* ``LOST``: V2V information the design needs is missing: the position funnel widens to the
  whole band ``(Delta_col, Delta_con)`` (``rho = 1``) with ``fallback_kp``;
* ``RECOVERING``: V2V is back, the wide funnel stays until ``recovery_time`` has passed and
  the gap error is within the front funnel's ``rho_inf``; then the nominal funnels restart
  (``rho`` from 1).

:class:`DegradedMode` keeps the mode and the bumpless transfer of v_d across both switches
(V2V back, re-engaged): an ``offset`` = last v_d - new law's v_d, fading with time constant
``fallback_filter`` (a step in v_d would leave the velocity funnel). Why the mode is needed
and what it measured: ``docs/controller.md``.
"""

from __future__ import annotations

import math
from typing import Any

from ppc_embedded.law import low_pass

__all__ = [
    "BLEND",
    "LOST",
    "NOMINAL",
    "RECOVERING",
    "RESTART",
    "DegradedMode",
    "DegradedModeArray",
    "degraded_transition",
]

NOMINAL, LOST, RECOVERING = 0, 1, 2
BLEND = 1  #: a switch of the law: v_d continues from its last value (the offset fades)
RESTART = 2  #: the nominal funnels re-engage: their time restarts


def degraded_transition(mode: int, lost: bool, t: float, recover_at: float, settled: bool) -> int:
    """The next mode. ``recover_at``: when a recovering mode may re-engage (for ``mode`` LOST,
    this tick's ``t + recovery_time``); ``settled``: the gap error is within ``rho_inf``."""
    if lost:
        return LOST
    if mode == NOMINAL:
        return NOMINAL
    return NOMINAL if t >= recover_at and settled else RECOVERING


class DegradedMode:
    """``update(t, dt, lost, gap_error)`` advances the mode and returns the switch bits
    (``BLEND``, ``RESTART``); the caller sets ``offset`` at a ``BLEND`` from the two v_d."""

    __slots__ = ("recovery_time", "settle_error", "filter", "mode", "recover_at", "offset")

    def __init__(self, recovery_time: float, settle_error: float, fallback_filter: float) -> None:
        self.recovery_time = recovery_time
        self.settle_error = settle_error
        self.filter = fallback_filter
        self.reset()

    def reset(self) -> None:
        self.mode = NOMINAL
        self.recover_at = -math.inf
        self.offset = 0.0

    def update(self, t: float, dt: float, lost: bool, gap_error: float) -> int:
        """Fade (or, while lost, drop) the v_d offset, then take the transition."""
        if lost:
            self.offset = 0.0
        elif self.offset != 0.0:
            self.offset = low_pass(self.offset, 0.0, dt, self.filter)
        mode = self.mode
        if mode == LOST and not lost:
            self.recover_at = t + self.recovery_time
        settled = abs(gap_error) <= self.settle_error
        new = degraded_transition(mode, lost, t, self.recover_at, settled)
        self.mode = new
        if new != mode and new != LOST:  # V2V back (BLEND), re-engaged (BLEND | RESTART)
            return BLEND | RESTART if new == NOMINAL else BLEND
        return 0


class DegradedModeArray:
    """:class:`DegradedMode` for N vehicles (``xp`` = numpy): ``update`` returns the switch
    bits as an int array."""

    def __init__(
        self, xp: Any, recovery_time: float, settle_error: Any, fallback_filter: float, n: int
    ) -> None:
        self.xp, self.recovery_time, self.settle_error = xp, recovery_time, settle_error
        self.filter, self.n = fallback_filter, n
        self.reset()

    def reset(self) -> None:
        xp = self.xp
        self.mode = xp.full(self.n, NOMINAL)
        self.recover_at = xp.full(self.n, -math.inf)
        self.offset = xp.zeros(self.n)

    def update(self, t: float, dt: float, lost: Any, gap_error: Any) -> Any:
        xp = self.xp
        if dt < math.inf:  # low_pass(0, 0) = 0: the fade of the scalar's `offset != 0` branch
            self.offset = low_pass(self.offset, 0.0, dt, self.filter)
        self.offset = xp.where(lost, 0.0, self.offset)
        mode = self.mode
        back = (mode == LOST) & ~lost
        self.recover_at = xp.where(back, t + self.recovery_time, self.recover_at)
        settled = xp.abs(gap_error) <= self.settle_error
        recovered = (t >= self.recover_at) & settled
        new = xp.where(
            lost, LOST, xp.where(mode == NOMINAL, NOMINAL, xp.where(recovered, NOMINAL, RECOVERING))
        )
        self.mode = new
        switched = (new != mode) & (new != LOST)
        return switched * BLEND | (switched & (new == NOMINAL)) * RESTART
