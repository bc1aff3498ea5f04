"""The controller's status flags (:class:`Status`), also sent in the CAN and MAVLink status frames.

The module-level ints are the same bits for the hot paths (an ``IntFlag`` operation costs more
than an ``int`` one).
"""

from __future__ import annotations

import enum

__all__ = ["Status"]


class Status(enum.IntFlag):
    """Bits of :attr:`VehicleController.flags <ppc_embedded.VehicleController.flags>`."""

    OK = 0
    FUNNEL_VIOLATION = 1  #: a normalised error reached a funnel edge and was clamped inside it
    SATURATED = 2  #: the output was clipped to +-output_limit
    RATE_LIMITED = 4  #: the output change was clipped to rate_limit * dt
    FRONT_GAP_INVALID = 8  #: this tick's front gap sample was rejected
    REAR_GAP_INVALID = 16  #: this tick's rear gap sample was rejected (BD only)
    SPEED_INVALID = 32  #: this tick's speed sample was rejected (dynamic mode only)
    INPUT_HELD = 64  #: a rejected sample was replaced by the last valid one
    INPUT_TIMEOUT = 128  #: an input has had no valid sample for input_timeout: safe command
    NOT_ENGAGED = 256  #: no tick with all inputs valid yet: safe command
    V2V_LOST = 512  #: V2V information the design needs is missing or too old: fallback


FUNNEL = int(Status.FUNNEL_VIOLATION)
SATURATED = int(Status.SATURATED)
RATE_LIMITED = int(Status.RATE_LIMITED)
FRONT_BAD = int(Status.FRONT_GAP_INVALID | Status.INPUT_HELD)
REAR_BAD = int(Status.REAR_GAP_INVALID | Status.INPUT_HELD)
SPEED_BAD = int(Status.SPEED_INVALID | Status.INPUT_HELD)
HELD = int(Status.INPUT_HELD)
TIMEOUT = int(Status.INPUT_TIMEOUT)
NOT_ENGAGED = int(Status.NOT_ENGAGED)
SAFE = TIMEOUT | NOT_ENGAGED  #: the flags under which the safe command is out
V2V_LOST = int(Status.V2V_LOST)
