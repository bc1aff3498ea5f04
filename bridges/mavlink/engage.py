"""Is the autopilot ready, and does a mode or arming hold: the rules the node and ``ppc identify``
share.

Ready: a heartbeat younger than ``timeout`` that is not the autopilot's start-up. ArduPilot Rover
reports ``custom_mode`` 16 (INITIALISING) and ``system_status`` MAV_STATE_CALIBRATING while
``Rover::init_ardupilot()`` runs (``GCS_MAVLINK_Rover::vehicle_system_status()``); PX4 reports
MAV_STATE_BOOT / UNINIT. Nothing is asked of an autopilot before it is ready: a GUIDED accepted
during INITIALISING is undone at the end of the start-up (``Rover::startup_ground()`` fails to
re-enter INITIALISING, "Flight mode change failed", and ``init_ardupilot()`` then sets
``INITIAL_MODE``, MANUAL, with ``ModeReason::INITIALISED``).

Settled: after a start-up it saw, the watch calls the autopilot ready only :data:`SETTLE` s after
its first ready heartbeat (ArduPilot changes its mode by itself right after its start-up: the RC
mode switch). An autopilot already running when the watch starts is ready at once.

Holds: the heartbeat shows the requested state on :data:`~bridges.mavlink.commands.HOLD_BEATS`
heartbeats over at least :data:`HOLD` s (:class:`~bridges.mavlink.commands.Command`).

Reboot: a start-up heartbeat after a ready one (the autopilot lost power or was reset).

:func:`engage` is the blocking form for a pymavlink connection (``ppc identify mavlink``): wait
until ready, ask for the mode (and arming), retry until each holds or the deadline passes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.commands import Command, CommandQueue
from bridges.mavlink.protocol import GUIDED, mode_name, mode_reached, set_mode_params

__all__ = [
    "HOLD",
    "INITIALISING",
    "SETTLE",
    "AutopilotWatch",
    "EngageError",
    "Heartbeat",
    "engage",
    "is_starting_up",
]

HOLD = 2.5  # s a requested mode / arming must hold before it counts (>= 2 heartbeats at 1 Hz)
#: s after the end of the start-up before anything is asked: ArduPilot applies its RC mode
#: switch once RC input has been decoded and debounced (``RC_Channel::read_mode_switch``);
#: SITL's RC8 is 1800 us (slot 6: MODE6 = MANUAL), applied 0.4 s after "ArduPilot Ready".
SETTLE = 2.0
INITIALISING = 16  # ArduPilot Rover's custom_mode during its start-up (Mode::Number)
_STARTING = {mavlink.MAV_STATE_UNINIT, mavlink.MAV_STATE_BOOT, mavlink.MAV_STATE_CALIBRATING}
NON_VEHICLES = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB,
    mavlink.MAV_TYPE_CAMERA,
}


@dataclass(frozen=True)
class Heartbeat:
    """One autopilot HEARTBEAT as the node keeps it (immutable: handed between threads whole)."""

    t: float  # when it arrived (the receiver's clock)
    system: int
    autopilot: int
    custom_mode: int
    armed: bool
    system_status: int

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)


def is_starting_up(beat: Heartbeat) -> bool:
    """The autopilot is still in its start-up (see the module docstring)."""
    if beat.system_status in _STARTING:
        return True
    return (
        beat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and beat.custom_mode == INITIALISING
    )


class AutopilotWatch:
    """The heartbeats of one autopilot (the first vehicle seen, or ``target_system``).

    :meth:`on_heartbeat` returns None for another system's heartbeat, else what changed (maybe
    nothing): ``"found"`` (first heartbeat), ``"back"`` (after
    more than ``timeout`` s without one), ``"rebooted"`` (a start-up after a ready heartbeat),
    ``"ready"`` (the first ready heartbeat since found / back / rebooted). :attr:`latest` is
    the newest :class:`Heartbeat` (replaced whole: safe to read from another thread).
    """

    def __init__(
        self, target_system: int | None = None, timeout: float = 1.5, settle: float = SETTLE
    ) -> None:
        self.target_system = target_system
        self.timeout = timeout
        self.settle = settle
        self._ready_since = math.inf
        self._saw_start_up = False
        self.latest: Heartbeat | None = None
        self.reboots = 0
        self._was_ready = False  # since found / back / rebooted
        self._ever_ready = False

    def on_heartbeat(self, msg: mavlink.MAVLink_heartbeat_message, now: float) -> list[str] | None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in NON_VEHICLES:
            return None
        src = msg.get_srcSystem()
        if self.target_system is None:
            self.target_system = src
        if src != self.target_system or msg.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1:
            return None
        previous = self.latest
        beat = Heartbeat(
            now,
            src,
            msg.autopilot,
            msg.custom_mode,
            bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            msg.system_status,
        )
        self.latest = beat
        events = []
        if previous is None:
            events.append("found")
        elif now - previous.t > self.timeout:
            events.append("back")
            self._was_ready = False
        starting = is_starting_up(beat)
        self._saw_start_up |= starting
        if starting and self._ever_ready and previous is not None and not is_starting_up(previous):
            self.reboots += 1
            self._was_ready = False
            events.append("rebooted")
        if not starting and not self._was_ready:
            self._was_ready = self._ever_ready = True
            self._ready_since = now if self._saw_start_up else -math.inf
            self._saw_start_up = False
            events.append("ready")
        return events

    def ready(self, now: float) -> bool:
        """Past its start-up for :attr:`settle` s, and heard from within ``timeout``."""
        beat = self.latest
        return (
            beat is not None
            and now - beat.t <= self.timeout
            and self._was_ready
            and now - self._ready_since >= self.settle
            and not is_starting_up(beat)
        )

    def lost(self, now: float) -> bool:
        return self.latest is not None and now - self.latest.t > self.timeout


class EngageError(RuntimeError):
    """:func:`engage` could not get the mode or arming to hold (the message says why)."""


def mode_command(watch: AutopilotWatch, mode: int, deadline: float, hold: float = HOLD) -> Command:
    """DO_SET_MODE ``mode`` until the heartbeat shows it for ``hold`` s (after ready)."""

    def reached() -> bool:
        beat = watch.latest
        return beat is not None and mode_reached(beat.autopilot, beat.custom_mode, mode)

    beat = watch.latest
    name = mode_name(beat.autopilot if beat else 0, mode)
    return Command(
        f"set mode {name}",
        mavlink.MAV_CMD_DO_SET_MODE,
        set_mode_params(mode),
        reached,
        deadline=deadline,
        hold=hold,
        gated=True,
    )


def arm_command(watch: AutopilotWatch, deadline: float, hold: float = HOLD) -> Command:
    """ARM until the heartbeat shows it armed for ``hold`` s (after ready)."""
    return Command(
        "arm",
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        (1.0,),
        lambda: watch.latest is not None and watch.latest.armed,
        deadline=deadline,
        hold=hold,
        gated=True,
    )


def engage(
    conn,
    *,
    mode: int = GUIDED,
    arm: bool = False,
    deadline: float = 120.0,
    hold: float = HOLD,
    target_system: int | None = None,
    on_message: Callable[[mavlink.MAVLink_message], None] | None = None,
    log: Callable[[str], None] = print,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Take the vehicle on pymavlink connection ``conn`` into ``mode`` (and arm it with ``arm``)
    as the node does: wait for its heartbeat and for the end of its start-up, ask, and retry
    (back-off) until the heartbeat shows each for ``hold`` s; raise :class:`EngageError` after
    ``deadline`` s (from the first request, or 30 s without a ready heartbeat). Sends a ground
    station heartbeat every second. Every message read goes to ``on_message`` too. Returns the
    autopilot's system id."""
    watch = AutopilotWatch(target_system)
    reports: list[str] = []

    def send(command: int, params: tuple[float, ...]) -> None:
        beat = watch.latest
        assert beat is not None
        conn.mav.command_long_send(beat.system, 1, command, 0, *params)

    def report(severity: int, text: str) -> None:
        reports.append(text)
        log(text)

    queue = CommandQueue(send, report, "engage")
    start, next_beat, queued = clock(), -math.inf, False
    while True:
        now = clock()
        if now >= next_beat:
            next_beat = now + 1.0
            conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        while (msg := conn.recv_match(blocking=False)) is not None:
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                watch.on_heartbeat(msg, clock())
                queue.on_heartbeat(clock())
            elif kind == "COMMAND_ACK":
                queue.on_ack(msg.command, msg.result)
            elif kind == "STATUSTEXT" and msg.get_srcSystem() == watch.target_system:
                queue.on_text(msg.text)
            if on_message is not None:
                on_message(msg)
        if not queued and watch.latest is not None:
            queue.add(mode_command(watch, mode, deadline, hold))
            if arm:
                queue.add(arm_command(watch, deadline, hold))
            queued = True
        if queued and not queue.commands:
            beat = watch.latest
            assert beat is not None
            if not mode_reached(beat.autopilot, beat.custom_mode, mode) or (arm and not beat.armed):
                raise EngageError(reports[-1] if reports else "not engaged")
            return beat.system
        if not watch.ready(now) and now - start > max(30.0, deadline if queued else 0.0):
            raise EngageError(f"no ready heartbeat within {now - start:.0f} s")
        queue.poll(now, watch.ready(now))
        time.sleep(0.02)
