"""``ppc node mavlink``: follower i's PPC controller on a rover's autopilot over MAVLink.

One sensor frame to one command frame:
``DISTANCE_SENSOR`` (front: orientation 0, rear: ``rear_orientation``) -> :func:`range_m`
-> :class:`bridges.runtime.Freshness` -> ``VehicleController.step`` (eq. v_d_predecessor_f /
v_d_bidirectional, kinematic mode) -> ``SET_POSITION_TARGET_LOCAL_NED`` (body frame, velocity
only, yaw_rate = 0 so that a negative v_d reverses) at the controller rate.

The node heartbeats at 1 Hz, watches the autopilot's heartbeat (mode, armed), asks for its
streams with ``MAV_CMD_SET_MESSAGE_INTERVAL`` whenever the autopilot (re)appears, and only
arms or changes mode when told to (``--arm``, ``--set-mode``). States, each tick:

* ``waiting``: no autopilot heartbeat yet (nothing is sent but heartbeats);
* ``lost``: heartbeat older than ``heartbeat_timeout``: zero velocity;
* ``standby``: not armed or not in GUIDED/OFFBOARD: zero velocity (PX4 needs the stream before
  OFFBOARD), the controller is reset and re-engages, after checking Assumption A1 and
  eq. (pp_t_zero) on the measured gaps, when the vehicle is armed in GUIDED again;
* ``active``: the controller's v_d (its own guards hold and time out inputs, eq. by eq.);
* ``fault``: a funnel violation, or a sensor timeout with ``failsafe_hold``: zero velocity,
  then HOLD if ``failsafe_hold``; latched until the operator leaves GUIDED or disarms.

Every change of state and every fault is logged and sent as STATUSTEXT.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.background import Background
from bridges.mavlink.link import Link
from bridges.mavlink.protocol import (
    BODY_FRAMES,
    HOLD,
    add_signing_arguments,
    check_lockstep_rate,
    forward_speed,
    is_guided,
    mode_name,
    parse_mode,
    parse_orientation,
    range_m,
    setpoint_message,
    signing_key_from,
    statustext_message,
)
from bridges.runtime import (
    Freshness,
    LockStepDriver,
    RealTimeDriver,
    Shutdown,
    add_check_arguments,
    startup_check,
)
from ppc_embedded import PlatoonConfig, Status, load_config
from ppc_embedded.config import ConfigError

__all__ = ["MavlinkNode", "NodeOptions", "TickRecord", "add_arguments", "run"]

log = logging.getLogger(__name__)
CLOCKS = ("realtime", "lockstep")
STREAM_IDS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR,
)
RETRY_PERIOD = 1.0  # s of wall time between two attempts of a command
MAX_ATTEMPTS = 5
_NON_VEHICLES = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB,
}


@dataclass(frozen=True)
class NodeOptions:
    """Everything about the MAVLink side of one node (the control side is the YAML)."""

    vehicle: int
    url: str
    baud: int = 115200
    clock: str = "realtime"
    target_system: int | None = None  # None: the first vehicle heartbeat seen
    target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    source_system: int = 1
    source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    rear_orientation: int = mavlink.MAV_SENSOR_ROTATION_YAW_180
    arm: bool = False
    set_mode: int | None = None
    failsafe_hold: bool = False
    heartbeat_timeout: float = 1.5  # s; heartbeats come at 1 Hz
    reversing: bool = True
    frame: int = mavlink.MAV_FRAME_BODY_NED
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {self.clock!r}")
        if not (math.isfinite(self.heartbeat_timeout) and self.heartbeat_timeout > 0):
            raise ValueError("heartbeat_timeout must be finite and > 0")


@dataclass(frozen=True)
class TickRecord:
    """What one tick saw and did (for logs, CSV and tests)."""

    t: float
    state: str
    front: float | None
    rear: float | None
    speed: float | None
    command: float
    flags: int
    margin: float


class _Command:
    """A COMMAND_LONG, re-sent every RETRY_PERIOD until it succeeds, at most MAX_ATTEMPTS times.

    It succeeds when ``achieved()`` holds (e.g. the heartbeat shows the new mode) or, without
    ``achieved``, when it is ACKed as accepted; any other ACK result fails it at once.
    """

    def __init__(
        self,
        name: str,
        command: int,
        params: tuple[float, ...],
        achieved: Callable[[], bool] | None = None,
    ) -> None:
        self.name = name
        self.command = command
        self.params = params + (0.0,) * (7 - len(params))
        self.achieved = achieved
        self.attempts = 0
        self.next_try = -math.inf
        self.result: int | None = None  # last COMMAND_ACK result

    def outcome(self) -> str:
        """``done``, ``failed`` or ``pending``."""
        if self.achieved is not None and self.achieved():
            return "done"
        if self.result not in (None, mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            return "failed"
        if self.achieved is None and self.result == mavlink.MAV_RESULT_ACCEPTED:
            return "done"
        return "failed" if self.attempts >= MAX_ATTEMPTS and self.next_try <= _wall() else "pending"


def _wall() -> float:
    return time.monotonic()


class MavlinkNode(Background):
    """The node; :meth:`run` blocks, :meth:`start`/:meth:`stop` (Background) use a thread."""

    def __init__(
        self,
        config: PlatoonConfig,
        options: NodeOptions,
        *,
        on_tick: Callable[[TickRecord], None] | None = None,
    ) -> None:
        if config.mode != "kinematic":
            raise ConfigError(
                f"{config.source}: the MAVLink node sends velocity set-points: mode must be "
                "kinematic"
            )
        super().__init__()
        self._thread_name = f"mavlink-node-{options.vehicle}"
        self.config = config
        self.options = options
        self.controller = config.controller(options.vehicle)
        self.on_tick = on_tick
        self.rate_hz = config.rate_hz
        self.bidirectional = self.controller.rear is not None
        stale = 3.0 / config.rate_hz  # a sample stays fresh for 3 control periods
        self.inputs = Freshness({"front": stale, "rear": stale, "speed": stale, "yaw": stale})
        self.link = Link(
            options.url,
            source_system=options.source_system,
            source_component=options.source_component,
            baud=options.baud,
            signing_key=options.signing_key,
        )
        if options.clock == "lockstep":
            check_lockstep_rate(config)
            self.driver: LockStepDriver | RealTimeDriver = LockStepDriver(self.rate_hz, self._tick)
        else:
            self.driver = RealTimeDriver(self.rate_hz, self._tick, name="mavlink-node-tick")
        self.target_system = options.target_system
        self.autopilot_type: int | None = None
        self.custom_mode: int | None = None
        self.armed = False
        self.last_heartbeat = -math.inf  # driver time
        self.state = "waiting"
        self.fault: str | None = None
        self.engaged_at: float | None = None
        self.last_command = 0.0
        self.ticks = 0
        self.setpoints_sent = 0
        self.reports: deque[str] = deque(maxlen=200)  #: STATUSTEXTs sent, newest last
        self._reported: set[str] = set()
        self._engage_refused: str | None = None
        self._commands: list[_Command] = []
        self._startup_done = False
        self._next_heartbeat = -math.inf
        self._t0 = time.monotonic()

    # --- inbound -------------------------------------------------------------------------------
    def _now(self) -> float:
        return self.driver.now()

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            self._heartbeat(msg, src)
            return
        if src != self.target_system:
            return  # another system (GCS, other rovers on a shared link)
        now = self._now()
        if kind == "DISTANCE_SENSOR":
            gap = range_m(
                msg.current_distance, msg.min_distance, msg.max_distance, msg.signal_quality
            )
            value = gap if math.isfinite(gap) else None
            if msg.orientation == mavlink.MAV_SENSOR_ROTATION_NONE:
                self.inputs.update("front", value, now)
            elif msg.orientation == self.options.rear_orientation:
                self.inputs.update("rear", value, now)
        elif kind == "ATTITUDE":
            self.inputs.update("yaw", msg.yaw if math.isfinite(msg.yaw) else None, now)
        elif kind == "LOCAL_POSITION_NED":
            yaw = self.inputs.get("yaw", now)
            speed = math.nan if yaw is None else forward_speed(msg.vx, msg.vy, yaw)
            self.inputs.update("speed", speed if math.isfinite(speed) else None, now)
        elif kind == "COMMAND_ACK":
            if self._commands and self._commands[0].command == msg.command:
                self._commands[0].result = msg.result
        elif kind == "STATUSTEXT":
            log.info("autopilot %d: %s", src, msg.text)
        elif kind == "SYSTEM_TIME" and isinstance(self.driver, LockStepDriver):
            self.driver.sync(round(msg.time_boot_ms * self.rate_hz / 1000.0))

    def _heartbeat(self, msg: mavlink.MAVLink_heartbeat_message, src: int) -> None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in _NON_VEHICLES:
            return
        if self.target_system is None:
            self.target_system = src
            log.info("autopilot found: system %d", src)
        if src != self.target_system:
            return
        lost = self._now() - self.last_heartbeat > self.options.heartbeat_timeout
        self.last_heartbeat = self._now()
        self.autopilot_type = msg.autopilot
        self.custom_mode = msg.custom_mode
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if lost:  # first heartbeat, or back after a loss: streams may be at their defaults
            self._queue_startup()

    def _queue_startup(self) -> None:
        """Ask for the streams (again: an autopilot that rebooted is back at its defaults)."""
        interval_us = 1e6 / self.rate_hz
        streams = [
            _Command(
                f"stream {msg_id}", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us)
            )
            for msg_id in STREAM_IDS
        ]
        self._commands = streams + [
            c for c in self._commands if c.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        ]
        if self._startup_done:  # mode and arming: once per run, never re-asserted
            return
        self._startup_done = True
        mode = self.options.set_mode
        if mode is not None:
            self._commands.append(
                _Command(
                    f"set mode {mode_name(self.autopilot_type or 0, mode)}",
                    mavlink.MAV_CMD_DO_SET_MODE,
                    (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode),
                    lambda: self.custom_mode == mode,
                )
            )
        if self.options.arm:
            self._commands.append(
                _Command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), lambda: self.armed)
            )

    # --- housekeeping (receive thread, wall time) ----------------------------------------------
    def _housekeeping(self) -> None:
        wall = _wall()
        if wall >= self._next_heartbeat:
            self._next_heartbeat = wall + 1.0
            self.link.send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                    3,
                )
            )
        if self.target_system is None or not self._commands:
            return
        # One command in flight at a time: an ACK names the command, not which stream it was.
        head = self._commands[0]
        outcome = head.outcome()
        if outcome != "pending":
            self._commands.pop(0)
            if outcome == "failed":
                self._report(
                    mavlink.MAV_SEVERITY_ERROR,
                    f"PPC{self.options.vehicle}: {head.name} failed (result {head.result})",
                )
            return
        if wall >= head.next_try and head.attempts < MAX_ATTEMPTS:
            head.attempts += 1
            head.next_try = wall + RETRY_PERIOD
            self.link.send(
                mavlink.MAVLink_command_long_message(
                    self.target_system,
                    self.options.target_component,
                    head.command,
                    0,
                    *head.params,
                )
            )

    # --- the tick --------------------------------------------------------------------------------
    def _tick(self, k: int, t: float) -> None:
        self.ticks += 1
        inputs = self.inputs
        front = inputs.get("front", t)
        rear = inputs.get("rear", t) if self.bidirectional else None
        speed = inputs.get("speed", t)
        command, flags, margin = 0.0, 0, math.nan
        state = self._state(t)
        if state == "active" and self.engaged_at is None:
            state = self._engage(t, front, rear)
        if state == "active":
            command = self.controller.step(t, front, rear, speed)
            flags = self.controller.flags
            margin = self.controller.funnel_margin
            if flags & Status.FUNNEL_VIOLATION:
                state = self._fail(t, "funnel violation")
                command = 0.0
            elif flags & Status.INPUT_TIMEOUT:
                stale = "front" if flags & Status.FRONT_GAP_INVALID else "rear"
                if self.options.failsafe_hold:
                    state = self._fail(t, f"{stale} sensor timeout")
                else:
                    self._report_once(
                        mavlink.MAV_SEVERITY_WARNING, "timeout", f"{stale} sensor timeout, v=0"
                    )
            else:
                self._reported.discard("timeout")
        self._transition(state, t)
        if self.target_system is not None:
            self._send_setpoint(t, command)
        self.last_command = command
        if self.on_tick is not None:
            self.on_tick(TickRecord(t, state, front, rear, speed, command, flags, margin))

    def _state(self, t: float) -> str:
        if self.target_system is None or self.custom_mode is None:
            return "waiting"
        if t - self.last_heartbeat > self.options.heartbeat_timeout:
            return "lost"
        if not (self.armed and is_guided(self.autopilot_type or 0, self.custom_mode)):
            if self.engaged_at is not None or self.fault is not None:
                self.controller.reset()
                self.engaged_at = None
                self.fault = None
            self._engage_refused = None
            return "standby"
        return "fault" if self.fault is not None else "active"

    def _engage(self, t: float, front: float | None, rear: float | None) -> str:
        """Engage only with gaps that satisfy A1 and eq. (pp_t_zero) (else stay stopped)."""
        i = self.options.vehicle
        problems = self.config.check_vehicle_gaps(i, front, rear)
        if problems:
            reason = problems[0]
            if reason != self._engage_refused:
                self._engage_refused = reason
                self._report(mavlink.MAV_SEVERITY_WARNING, f"PPC{i}: not engaging: {reason}")
            return "standby"
        self.controller.reset()
        self.engaged_at = t
        self._report(mavlink.MAV_SEVERITY_INFO, f"PPC{i}: engaged, front gap {front:.2f} m")
        return "active"

    def _fail(self, t: float, reason: str) -> str:
        self.fault = reason
        hold = " then HOLD" if self.options.failsafe_hold else ""
        self._report(
            mavlink.MAV_SEVERITY_CRITICAL, f"PPC{self.options.vehicle}: {reason}: v=0{hold}"
        )
        if self.options.failsafe_hold and self.target_system is not None:
            self.link.send(
                mavlink.MAVLink_command_long_message(
                    self.target_system,
                    self.options.target_component,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    HOLD,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        return "fault"

    def _transition(self, state: str, t: float) -> None:
        if state == self.state:
            return
        previous, self.state = self.state, state
        i = self.options.vehicle
        if state == "lost":
            self._report(mavlink.MAV_SEVERITY_CRITICAL, f"PPC{i}: autopilot heartbeat lost, v=0")
        elif previous == "lost":
            self._report(mavlink.MAV_SEVERITY_NOTICE, f"PPC{i}: autopilot link restored")
        if state == "standby" and previous in ("active", "fault"):
            mode = mode_name(self.autopilot_type or 0, self.custom_mode or 0)
            armed = "armed" if self.armed else "disarmed"
            self._report(mavlink.MAV_SEVERITY_NOTICE, f"PPC{i}: standby ({mode}, {armed})")
        log.info("t=%.2f vehicle %d: %s -> %s", t, i, previous, state)

    def _send_setpoint(self, t: float, speed: float) -> None:
        if self.options.clock == "lockstep":
            ms = round(t * 1000)  # echoes the sync: the plant waits for this stamp
        else:
            ms = round((time.monotonic() - self._t0) * 1000)
        self.link.send(
            setpoint_message(
                self.target_system or 0,
                self.options.target_component,
                ms,
                speed,
                reversing=self.options.reversing,
                frame=self.options.frame,
            )
        )
        self.setpoints_sent += 1

    def _report(self, severity: int, text: str) -> None:
        """Log it and send it as STATUSTEXT (the autopilot forwards it to the GCS)."""
        level = logging.WARNING if severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO
        log.log(level, "%s", text)
        self.reports.append(text)
        self.link.send(statustext_message(severity, text))

    def _report_once(self, severity: int, key: str, text: str) -> None:
        if key not in self._reported:
            self._reported.add(key)
            self._report(severity, f"PPC{self.options.vehicle}: {text}")

    # --- running ---------------------------------------------------------------------------------
    def run(self, duration: float | None = None) -> None:
        """Serve the link and tick until :meth:`stop` or ``duration`` s of driver time."""
        end = math.inf if duration is None else duration
        self.driver.start()
        try:
            while not self._stop.is_set() and self._now() < end:
                if isinstance(self.driver, RealTimeDriver) and not self.driver.running:
                    break  # the tick thread died: stop() below re-raises its error
                self.link.wait(0.02)
                for msg in self.link.receive():
                    self._handle(msg)
                self._housekeeping()
        finally:
            self.driver.stop()
            if self.target_system is not None:  # leave the rover with a zero set-point
                self._send_setpoint(self._now(), 0.0)

    def close(self) -> None:
        self.link.close()


# --- CLI -----------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "PPC controller of one follower on a MAVLink rover (ArduPilot or PX4)."
    parser.add_argument("--config", required=True, help="platoon YAML (mode: kinematic)")
    parser.add_argument("--vehicle", type=int, required=True, help="follower index i = 1..N")
    add_check_arguments(parser)
    parser.add_argument(
        "--url",
        required=True,
        help="pymavlink connection: udpout:127.0.0.1:14560, udp:0.0.0.0:14550, tcp:HOST:5760, "
        "/dev/ttyAMA0 (with --baud)",
    )
    parser.add_argument("--baud", type=int, default=115200, help="serial baud rate")
    parser.add_argument("--clock", choices=CLOCKS, default="realtime")
    parser.add_argument("--target-system", type=int, help="autopilot sysid (default: first seen)")
    parser.add_argument("--source-system", type=int, default=1, help="our sysid")
    parser.add_argument(
        "--source-component", type=int, default=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    )
    parser.add_argument(
        "--rear-orientation",
        default="YAW_180",
        help="MAV_SENSOR_ORIENTATION of the rear rangefinder: YAW_180 (4, ArduPilot's usual) "
        "or PITCH_180 (12, the MAVLink text)",
    )
    parser.add_argument("--arm", action="store_true", help="arm the vehicle (never otherwise)")
    parser.add_argument("--set-mode", help="switch to this mode at start, e.g. GUIDED")
    parser.add_argument(
        "--failsafe-hold",
        action="store_true",
        help="after a fault's zero velocity, switch to HOLD",
    )
    parser.add_argument("--heartbeat-timeout", type=float, default=1.5, help="s")
    parser.add_argument(
        "--no-reverse",
        action="store_true",
        help="never command v < 0 (yaw_rate stays ignored; for rovers that must not back up)",
    )
    parser.add_argument("--frame", choices=sorted(BODY_FRAMES), default="body_ned")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--csv", help="write one row per tick")
    add_signing_arguments(parser)


def options_from(args: argparse.Namespace) -> NodeOptions:
    try:
        return NodeOptions(
            vehicle=args.vehicle,
            url=args.url,
            baud=args.baud,
            clock=args.clock,
            target_system=args.target_system,
            source_system=args.source_system,
            source_component=args.source_component,
            rear_orientation=parse_orientation(args.rear_orientation),
            arm=args.arm,
            set_mode=None if args.set_mode is None else parse_mode(args.set_mode),
            failsafe_hold=args.failsafe_hold,
            heartbeat_timeout=args.heartbeat_timeout,
            reversing=not args.no_reverse,
            frame=BODY_FRAMES[args.frame],
            signing_key=signing_key_from(args),
        )
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    config = load_config(args.config)
    try:
        config.controller(args.vehicle)
    except IndexError as exc:
        raise ConfigError(f"--vehicle: {exc}") from None
    if not startup_check(config, args.check, args.check_simulate, log):
        return 3
    shutdown = Shutdown()
    shutdown.install_signals()
    writer = None
    if args.csv:
        file = open(args.csv, "w", newline="", encoding="utf-8")  # noqa: SIM115
        shutdown.on_close(file.close)
        writer = csv.writer(file)
        writer.writerow(TickRecord.__dataclass_fields__)

    def record(row: TickRecord) -> None:
        writer.writerow(["" if v is None else v for v in row.__dict__.values()])

    node = MavlinkNode(config, options_from(args), on_tick=record if writer else None)
    shutdown.on_close(node.stop)
    node.start(args.duration)
    try:
        while node.running and not shutdown.wait(0.2):
            pass
    finally:
        shutdown.close()
    return 0
