"""Commands to an autopilot: one ``COMMAND_LONG`` in flight at a time, retried until it holds.

A :class:`Command` succeeds when its ``achieved()`` holds (e.g. the heartbeat shows the new
mode) for ``hold`` s on at least :data:`HOLD_BEATS` heartbeats, or, without ``achieved``, when
it is ACKed as accepted. Once achieved it leaves the queue for :attr:`CommandQueue.holding`, so
the next command goes out meanwhile (GUIDED and arming hold side by side); one that does not
hold goes back to the head of the queue as refused. ``deadline`` (s) makes a command
persistent: refusals (FAILED, DENIED, TEMPORARILY_REJECTED), no answer, an ACCEPTED without
effect and an effect that did not hold are retried with back-off (0.5 s doubling to 4 s), each
reported with the autopilot's last STATUSTEXT as the reason, until the deadline. Without a
deadline an unanswered command is re-sent every :data:`RETRY_PERIOD`, at most
:data:`MAX_ATTEMPTS` times (streams). A ``gated`` command waits until the autopilot is ready
(:class:`bridges.mavlink.engage.AutopilotWatch`), and so does its deadline.

Why "holds", and not "seen once": ArduPilot Rover accepts ``MAV_CMD_DO_SET_MODE`` GUIDED while
it is still INITIALISING (ACK ACCEPTED, the next heartbeat shows GUIDED) and undoes it at the
end of its start-up: ``Rover::startup_ground()`` fails to re-enter INITIALISING
(``ModeInitializing::_enter()`` returns false; ``Rover::set_mode()`` sends "Flight mode change
failed") and ``Rover::init_ardupilot()`` then sets ``INITIAL_MODE`` (MANUAL) with
``ModeReason::INITIALISED`` (Rover/system.cpp, Rover/mode.h). Measured on Rover 4.7-dev SITL:
GUIDED in the heartbeat at 1.94 s, the text at 2.67 s, MANUAL at 3.30 s with "ArduPilot Ready".

Stream negotiation: ``MAV_CMD_SET_MESSAGE_INTERVAL`` at the control period; a DENIED interval
falls back to the next slower one of :data:`INTERVAL_LADDER_MS` (Rover SITL denies < 50 ms).

Pure: no sockets, no clock. The owner calls :meth:`CommandQueue.poll` with its time and feeds it
the autopilot's COMMAND_ACKs, STATUSTEXTs and heartbeats; ``send`` and ``report`` are callbacks.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "BACKOFF_FIRST",
    "BACKOFF_MAX",
    "HOLD_BEATS",
    "INTERVAL_LADDER_MS",
    "MAX_ATTEMPTS",
    "RETRY_PERIOD",
    "Command",
    "CommandQueue",
    "result_name",
]

RETRY_PERIOD = 1.5  # s to wait for an ACK, or for the 1 Hz heartbeat to show it
MAX_ATTEMPTS = 5  # unanswered stream requests before giving up on a stream
BACKOFF_FIRST = 0.5  # s after the first refusal of an arm / mode request ...
BACKOFF_MAX = 4.0  # ... doubling up to this
HOLD_BEATS = 2  # heartbeats that must show an achieved command before it counts as done
#: Stream intervals tried, fastest first, after the control period is denied [ms].
INTERVAL_LADDER_MS = (10, 20, 25, 40, 50, 100, 200, 250, 500, 1000)
_REFUSALS = {
    mavlink.MAV_RESULT_DENIED,
    mavlink.MAV_RESULT_FAILED,
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
}


def result_name(result: int | None) -> str:
    if result is None:
        return "no answer"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry else f"result {result}"


class Command:
    """A COMMAND_LONG to send until it is done (see the module docstring)."""

    def __init__(
        self,
        name: str,
        command: int,
        params: tuple[float, ...],
        achieved: Callable[[], bool] | None = None,
        *,
        deadline: float | None = None,
        hold: float = 0.0,
        gated: bool = False,
    ) -> None:
        self.name = name
        self.command = command
        self.params = params + (0.0,) * (7 - len(params))
        self.achieved = achieved
        self.deadline = deadline
        self.hold = hold
        self.gated = gated
        self.attempts = 0
        self.started: float | None = None  # time of the first attempt
        self.next_try = -math.inf
        self.result: int | None = None  # COMMAND_ACK result of the current attempt
        self.last_result: int | None = None  # the latest answer of any attempt
        self.refused = False  # the current attempt was refused (its retry is scheduled)
        self.since: float | None = None  # achieved continuously since
        self.beats = 0  # heartbeats seen since
        self.reverted: str | None = None  # achieved, then lost within ``hold``: why
        self.requested = 0.0  # streams: the interval asked for first [s]

    def observe(self, now: float, heartbeat: bool) -> None:
        """Track ``achieved()`` (called on every heartbeat, and before each decision)."""
        if self.achieved is None:
            return
        if self.achieved():
            if self.since is None:
                self.since, self.beats = now, 0
            self.beats += heartbeat
        elif self.since is not None:
            self.since, self.beats = None, 0
            self.reverted = "did not hold"

    def done(self, now: float) -> bool:
        if self.achieved is None:
            return self.result == mavlink.MAV_RESULT_ACCEPTED
        return self.since is not None and now - self.since >= self.hold and self.beats >= HOLD_BEATS


class CommandQueue:
    """The commands of one node to its autopilot, one in flight (an ACK names the command, not
    which stream it was), in the order queued; stream requests go first."""

    def __init__(
        self,
        send: Callable[[int, tuple[float, ...]], None],
        report: Callable[[int, str], None],
        label: str,
        describe: Callable[[], str] | None = None,
    ) -> None:
        """``describe()``: the autopilot's state for a report (e.g. "MANUAL, armed")."""
        self._send = send
        self._report = report
        self._describe = describe
        self.label = label  # e.g. "PPC2": the prefix of every report
        self.commands: list[Command] = []  #: waiting, in order; the head is in flight
        self.holding: list[Command] = []  #: achieved, not yet for ``hold`` s
        self.stream_intervals: dict[int, float] = {}  #: accepted interval per stream [s]
        self._text: str | None = None  # the autopilot's last STATUSTEXT (why it refused)

    # --- what the owner queues --------------------------------------------------------------
    def request_streams(self, stream_ids: tuple[int, ...], rate_hz: float) -> None:
        """Ask for ``stream_ids`` at ``rate_hz`` (again: a rebooted autopilot is at its
        defaults), before anything else waiting."""
        interval_us = round(1e6 / rate_hz)
        streams = [
            Command(
                f"stream {mavlink.mavlink_map[msg_id].msgname}",
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                (msg_id, interval_us),
            )
            for msg_id in stream_ids
        ]
        for stream in streams:
            stream.requested = interval_us / 1e6
        others = [c for c in self.commands if c.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
        self.commands = streams + others

    def add(self, command: Command) -> None:
        self.commands.append(command)

    def cancel(self, commands: tuple[int, ...]) -> list[Command]:
        """Drop the waiting and holding commands of these numbers (an operator took over)."""
        dropped = [c for c in self.commands + self.holding if c.command in commands]
        self.commands = [c for c in self.commands if c.command not in commands]
        self.holding = [c for c in self.holding if c.command not in commands]
        return dropped

    def waiting(self, command: int) -> bool:
        """A command of this number is queued (not achieved yet)."""
        return any(c.command == command for c in self.commands)

    def pending(self, command: int) -> bool:
        """... queued, or achieved and not held long enough yet."""
        return self.waiting(command) or any(c.command == command for c in self.holding)

    # --- what the autopilot says ------------------------------------------------------------
    def on_ack(self, command: int, result: int) -> None:
        if self.commands and self.commands[0].command == command:
            self.commands[0].result = result

    def on_text(self, text: str) -> None:
        """The autopilot's STATUSTEXT: the reason given with the next refusal."""
        self._text = text

    def on_heartbeat(self, now: float) -> None:
        for command in self.holding + self.commands[:1]:
            command.observe(now, heartbeat=True)

    # --- deciding ---------------------------------------------------------------------------
    def poll(self, now: float, ready: bool = True) -> None:
        """Confirm or re-queue the holding commands; send, retry or retire the queue's head."""
        self._confirm(now)
        if not self.commands:
            return
        head = self.commands[0]
        if head.gated and not ready:
            if head.started is not None:  # the autopilot restarted under it: start over
                head.started, head.attempts, head.next_try = None, 0, -math.inf
            return
        head.observe(now, heartbeat=False)
        if head.done(now):
            self.commands.pop(0)
            self._done(head)
            return
        if head.since is not None and head.hold > 0:  # achieved: hold it, send the next
            self.commands.pop(0)
            self.holding.append(head)
            return
        result, head.result = head.result, None
        if result is not None:
            head.last_result = result
        if head.reverted is not None:
            why, head.reverted = head.reverted, None
            head.refused = True
            if head.attempts:
                self._backoff(head, mavlink.MAV_RESULT_FAILED, now, retry_now=False, why=why)
        elif result in _REFUSALS or result == mavlink.MAV_RESULT_UNSUPPORTED:
            head.refused = True
            self._refused(head, result, now)
        elif now >= head.next_try and (head.since is None or not head.attempts):
            unanswered = head.attempts and not head.refused  # or accepted without effect
            if unanswered and not self._may_retry(head, head.last_result, now):
                return
            self._send_command(head, now)

    def _confirm(self, now: float) -> None:
        for command in list(self.holding):
            command.observe(now, heartbeat=False)
            if command.done(now):
                self.holding.remove(command)
                self._done(command)
            elif command.since is None:  # it did not hold: a refusal, asked again first
                self.holding.remove(command)
                if self._describe is not None:
                    command.reverted = f"did not hold (now {self._describe()})"
                command.refused = True
                self.commands.insert(0, command)

    def _done(self, command: Command) -> None:
        if command.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._stream_accepted(command)
        elif command.attempts > 1:
            self._report(
                mavlink.MAV_SEVERITY_NOTICE,
                f"{self.label}: {command.name} done (attempt {command.attempts})",
            )

    def _send_command(self, head: Command, now: float) -> None:
        head.attempts += 1
        head.started = now if head.started is None else head.started
        head.next_try = now + RETRY_PERIOD
        head.refused, head.last_result, head.reverted = False, None, None
        self._text = None
        self._send(head.command, head.params)

    def _may_retry(self, head: Command, result: int | None, now: float) -> bool:
        """An attempt went unanswered (or accepted without effect): retry, or give up."""
        if head.deadline is not None:
            return self._backoff(head, result, now, retry_now=True)
        if head.attempts < MAX_ATTEMPTS:
            return True
        self._give_up(head, f"failed ({result_name(result)})")
        return False

    def _refused(self, head: Command, result: int, now: float) -> None:
        if head.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and result == (
            mavlink.MAV_RESULT_DENIED
        ):
            slower = [ms for ms in INTERVAL_LADDER_MS if ms * 1000 > head.params[1]]
            if slower:  # the next slower interval, sent at once
                head.params = (head.params[0], slower[0] * 1000.0, *head.params[2:])
                head.attempts, head.next_try = 0, -math.inf
                return
        if head.deadline is None or result == mavlink.MAV_RESULT_UNSUPPORTED:
            self._give_up(head, f"failed ({result_name(result)})")
            return
        self._backoff(head, result, now, retry_now=False)

    def _backoff(
        self,
        head: Command,
        result: int | None,
        now: float,
        *,
        retry_now: bool,
        why: str | None = None,
    ) -> bool:
        """Schedule the next attempt of a persistent command; False when its deadline passed."""
        assert head.deadline is not None
        delay = min(BACKOFF_MAX, BACKOFF_FIRST * 2 ** (head.attempts - 1))
        elapsed = now - (now if head.started is None else head.started)
        if elapsed + (0.0 if retry_now else delay) > head.deadline:
            self._give_up(
                head,
                f"gave up after {head.attempts} attempts in {elapsed:.0f} s "
                f"({result_name(result)})",
            )
            return False
        if why is None:
            why = result_name(result)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                why = "accepted, not in the heartbeat"
        if self._text:
            why += f": {self._text}"
        if retry_now:
            self._report(
                mavlink.MAV_SEVERITY_WARNING,
                f"{self.label}: {head.name} {why}, attempt {head.attempts + 1}",
            )
        else:
            head.next_try = now + delay
            self._report(
                mavlink.MAV_SEVERITY_WARNING,
                f"{self.label}: {head.name} {why}, retry in {delay:g} s",
            )
        return True

    def _give_up(self, head: Command, what: str) -> None:
        self.commands.remove(head)
        self._report(mavlink.MAV_SEVERITY_ERROR, f"{self.label}: {head.name} {what}")

    def _stream_accepted(self, head: Command) -> None:
        msg_id, interval = int(head.params[0]), head.params[1] / 1e6
        self.stream_intervals[msg_id] = interval
        if interval > head.requested + 1e-9:
            self._report(
                mavlink.MAV_SEVERITY_WARNING,
                f"{self.label}: {head.name.removeprefix('stream ')} at {1 / interval:g} Hz "
                "(faster denied)",
            )
