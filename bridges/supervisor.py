"""The supervision rules the CAN and the MAVLink nodes share.

* :class:`EngageGate`: a node engages its controller only on measured gaps that satisfy
  Assumption A1 and eq. (pp_t_zero) (:meth:`~ppc_embedded.PlatoonConfig.check_vehicle_gaps`)
  and, where the node measures them, on inputs arriving at the rate the config was certified
  with; it reports each kind of refusal once (not every tick), and again only after it
  changed.
* :class:`FaultLatch`: a fault (a funnel violation; with ``failsafe_hold`` a sensor timeout)
  stops the vehicle until an operator clears it; it never clears by itself (not when the gap
  comes back, not after a link loss).

Where the two nodes differ (and why):

* The MAVLink node latches faults (:class:`FaultLatch`): its operator has a channel to clear
  them (``MAV_CMD_USER_1`` to the node, or taking the vehicle out of GUIDED and back). The CAN
  node does not latch: the DBC has no operator frame, so a latch could only be cleared by
  restarting the node; it reports the controller's FUNNEL_VIOLATION in ``ControllerStatus``
  and the vehicle's ECU owns the reaction.
* The MAVLink node engages only while its autopilot is armed in GUIDED/OFFBOARD (the autopilot's
  mode is the operator's consent); the CAN node engages as soon as its inputs are valid and
  the gate passes (no mode on the bus).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

__all__ = ["EngageGate", "FaultLatch"]


class EngageGate:
    """Whether follower ``vehicle`` may engage now; ``report(text)`` tells why not, once per kind.

    The kind of a reason is its text before " at " (the numbers change every tick)."""

    def __init__(self, config, vehicle: int, report: Callable[[str], None]) -> None:
        self.config = config
        self.vehicle = vehicle
        self.report = report
        self.problems: list[str] = []  #: why it refused last (empty: it passed)
        self._reported: str | None = None

    def check(self, front: float | None, rear: float | None, extra: Sequence[str] = ()) -> bool:
        """True if the controller may engage; ``extra``: the node's own reasons not to."""
        problems = [*extra, *self.config.check_vehicle_gaps(self.vehicle, front, rear)]
        self.problems = problems
        if not problems:
            self._reported = None
            return True
        kind = problems[0].split(" at ")[0]
        if kind != self._reported:
            self._reported = kind
            self.report(problems[0])
        return False

    def forget(self) -> None:
        """Report the next refusal even if it is of the kind reported last (a new attempt)."""
        self._reported = None


class FaultLatch:
    """A latched fault: set by :meth:`trip`, cleared only by :meth:`clear` (an operator)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.released = False  # the vehicle left the node's control since the fault

    @property
    def latched(self) -> bool:
        return self.reason is not None

    def trip(self, reason: str) -> None:
        self.reason, self.released = reason, False

    def release(self) -> None:
        """The vehicle left the node's control (out of GUIDED, disarmed): the operator's turn."""
        if self.reason is not None:
            self.released = True

    def clear(self) -> str | None:
        """Clear it; the reason it had (None if there was none)."""
        reason, self.reason, self.released = self.reason, None, False
        return reason
