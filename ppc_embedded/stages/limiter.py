"""The output limiter: ``|output| <= limit`` (``SATURATED``), ``|d output / dt| <= rate``
(``RATE_LIMITED``), the rate limit never on the safe command (a failsafe applies at once).
:class:`OutputLimiterArray` is its twin for a whole platoon.
"""

from __future__ import annotations

import math
from typing import Any

from ppc_embedded.status import RATE_LIMITED, SATURATED

__all__ = ["OutputLimiter", "OutputLimiterArray"]

_INF = math.inf


class OutputLimiter:
    """``apply(output, dt, safe)`` returns the limited output; ``flags`` says what limited it.
    ``rate`` None: no rate limit. ``previous`` is the last output (also the safe command's)."""

    __slots__ = ("limit", "lower", "rate", "previous", "flags")

    def __init__(self, limit: float, rate: float | None) -> None:
        self.limit = limit
        self.lower = -limit
        self.rate = rate
        self.reset()

    def reset(self) -> None:
        self.previous = 0.0
        self.flags = 0

    def apply(self, output: float, dt: float, safe: bool) -> float:
        flags = 0
        if output > self.limit:
            output = self.limit
            flags = SATURATED
        elif output < self.lower:
            output = self.lower
            flags = SATURATED
        if self.rate is not None and not safe:  # the failsafe applies at once
            max_step = self.rate * dt
            previous = self.previous
            if output > previous + max_step:
                output = previous + max_step
                flags |= RATE_LIMITED
            elif output < previous - max_step:
                output = previous - max_step
                flags |= RATE_LIMITED
        self.previous = output
        self.flags = flags
        return output


class OutputLimiterArray:
    """:class:`OutputLimiter` for N vehicles (its flags an int array; the batch path has no
    safe command)."""

    def __init__(self, xp: Any, limit: float, rate: float | None, n: int) -> None:
        self.xp, self.limit, self.rate, self.n = xp, limit, rate, n
        self.reset()

    def reset(self) -> None:
        self.previous = self.xp.zeros(self.n)
        self.flags = self.xp.zeros(self.n, dtype=self.xp.int64)

    def apply(self, output: Any, dt: float) -> Any:
        xp = self.xp
        flags = xp.zeros(self.n, dtype=xp.int64)
        if self.limit < _INF:
            limited = xp.minimum(xp.maximum(output, -self.limit), self.limit)
            flags |= (limited != output) * SATURATED
            output = limited
        if self.rate is not None:
            max_step = self.rate * dt
            rated = xp.minimum(
                xp.maximum(output, self.previous - max_step), self.previous + max_step
            )
            flags |= (rated != output) * RATE_LIMITED
            output = rated
        self.previous = output
        self.flags = flags
        return output
