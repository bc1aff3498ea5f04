"""The input guard: every input is validated, held while invalid, and timed out.

As ArduPilot's failsafes, every input has a timeout and a defined reaction: a sample outside
``[low, high]`` (NaN, inf, ``None`` fail the comparison too) is rejected and the last valid
one is held for ``timeout`` s; after that the controller outputs its safe command until valid
samples return. The simulator's batch path has no twin of this stage: it feeds valid inputs.
"""

from __future__ import annotations

import math

from ppc_embedded.status import TIMEOUT

__all__ = ["HeldInput"]


class HeldInput:
    """One input (a gap or a speed); :meth:`take` returns this tick's flags, ``value`` is
    the sample to use (this tick's or the held one)."""

    __slots__ = ("low", "high", "timeout", "invalid", "value", "stamp")

    def __init__(self, low: float, high: float, timeout: float, invalid: int) -> None:
        """``invalid``: the flags of a rejected sample (e.g. ``FRONT_GAP_INVALID | INPUT_HELD``);
        with ``INPUT_TIMEOUT`` added once the held sample is older than ``timeout`` s."""
        self.low = low
        self.high = high
        self.timeout = timeout
        self.invalid = invalid
        self.reset()

    def reset(self) -> None:
        self.value = 0.0
        self.stamp = -math.inf

    def take(self, t: float, sample: float | None) -> int:
        """0 if ``sample`` is valid (it becomes ``value``), else ``invalid`` while the held
        value is at most ``timeout`` old, then ``invalid | INPUT_TIMEOUT``."""
        try:
            if self.low <= sample <= self.high:
                self.value = sample
                self.stamp = t
                return 0
        except TypeError:  # None, or not a number
            pass
        if t - self.stamp <= self.timeout:
            return self.invalid
        return self.invalid | TIMEOUT
