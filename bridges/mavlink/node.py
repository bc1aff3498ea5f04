"""``ppc node mavlink``: follower i's PPC controller on a rover's autopilot over MAVLink.

One sensor frame to one command frame:
``DISTANCE_SENSOR`` (front: orientation 0, rear: ``rear_orientation``) -> :func:`range_m`
-> :class:`bridges.runtime.Freshness` -> ``VehicleController.step`` (eq. v_d_predecessor_f /
v_d_bidirectional, kinematic mode) -> ``SET_POSITION_TARGET_LOCAL_NED`` (body frame, velocity
only, yaw_rate = 0 so that a negative v_d reverses) at the controller rate.

Two threads, one hand-over each way. The receive thread (:meth:`MavlinkNode.run`) reads the link:
inputs into :class:`~bridges.runtime.Freshness`, the autopilot's heartbeats into an
:class:`~bridges.mavlink.engage.AutopilotWatch`, V2V into a
:class:`~bridges.mavlink.v2v.V2VInbox`, operator commands into a queue; it runs the
:class:`~bridges.mavlink.commands.CommandQueue` (streams, mode, arming) and publishes one
immutable :class:`Control` after every heartbeat. The tick thread owns the controller (the only
caller of ``cooperate`` and ``step``), the :class:`~bridges.supervisor.FaultLatch` and the
state; it reads :class:`Control` and drains the inbox and the operator queue.

States, each tick (:data:`~bridges.mavlink.runlog.STATES`; every change and every fault is
logged and sent as STATUSTEXT):

* ``waiting``: no autopilot heartbeat yet, or it is still starting up (ArduPilot INITIALISING);
* ``lost``: its heartbeat is older than ``heartbeat_timeout``: zero velocity;
* ``engaging``: the node's own requests (``--set-mode``, ``--arm``) are under way, or the vehicle
  is armed in GUIDED but the start-up checks refuse (:class:`~bridges.supervisor.EngageGate`:
  Assumption A1 and eq. (pp_t_zero) on the measured gaps, and DISTANCE_SENSOR /
  LOCAL_POSITION_NED arriving at the rate the config needs, :func:`required_input_rates`);
  zero velocity;
* ``standby``: not armed in GUIDED/OFFBOARD and the node asks for nothing (an operator took
  over, the autopilot rebooted, or no ``--set-mode``/``--arm``): zero velocity, controller
  reset;
* ``active``: the controller's v_d (its own guards hold and time out inputs, eq. by eq.);
* ``fault``: a funnel violation, or a sensor timeout with ``failsafe_hold``: zero velocity, then
  HOLD if ``failsafe_hold``. Latched: cleared only by the operator, with ``MAV_CMD_USER_1`` to the
  node or by putting the vehicle back into GUIDED, armed, after it was out of it.

Start-up (power-up with the autopilot): mode and arming are asked only once the autopilot is
ready (not INITIALISING), retried with back-off until each holds (:data:`~bridges.mavlink.
engage.HOLD` s on two heartbeats; the autopilot's own revert and "Flight mode change failed" are
refusals: asked again, until ``mode_deadline`` / ``arm_deadline``), and once per run.
Afterwards every change away from GUIDED or armed is the operator's (or an autopilot failsafe's):
the node stops commanding at once (zero velocity), never asks for GUIDED or arming again by
itself, and engages again only when the operator puts the vehicle back into GUIDED, armed. A
reboot of the autopilot (a start-up seen after it was ready) is reported; streams are asked for
again; mode and arming are not (the operator re-engages as after a takeover).

V2V: with ``v2v_broadcast`` the node sends its vehicle's state every tick as
``LOCAL_POSITION_NED_COV`` (position, speed, acceleration, valid-at time; a broadcast, so the
autopilots' routing carries it to the platoon), and it feeds the states of the systems
``v2v_leader`` and ``v2v_predecessor`` into ``VehicleController.cooperate`` (docs/mavlink.md,
"V2V"). Time base: lock-step plant time, else Unix time (synchronised clocks). With
``cooperative.leader_distance_weight`` > 0 it also sends, each tick after a step that computed
it, the controller's finite ``distance_error`` as ``DEBUG_VECT`` "PPC_DIST" with the state's
stamp, and feeds the ``v2v_predecessor`` system's one as ``cooperate(stamp,
predecessor_distance=...)``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.background import Background
from bridges.mavlink.commands import CommandQueue
from bridges.mavlink.engage import (
    AutopilotWatch,
    Heartbeat,
    arm_command,
    mode_command,
)
from bridges.mavlink.link import Link
from bridges.mavlink.protocol import (
    HOLD,
    PX4_HOLD,
    check_lockstep_rate,
    distance_message,
    forward_speed,
    is_guided,
    range_m,
    set_mode_params,
    setpoint_message,
    statustext_message,
    v2v_message,
)
from bridges.mavlink.runlog import STATES, NodeRunCsv, TickRecord
from bridges.mavlink.v2v import AccelerationEstimate, V2VInbox, decode_v2v, unix_to_node_time
from bridges.runtime import Freshness, LockStepDriver, RealTimeDriver
from bridges.service import NodeService
from bridges.supervisor import EngageGate, FaultLatch
from ppc_embedded import PlatoonConfig, Status
from ppc_embedded.config import ConfigError

__all__ = [
    "STATES",
    "Control",
    "MavlinkNode",
    "NodeOptions",
    "NodeRunCsv",
    "TickRecord",
    "required_input_rates",
]

log = logging.getLogger(__name__)
CLOCKS = ("realtime", "lockstep")
STREAM_IDS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR,
)
INPUT_RATE_TOLERANCE = 0.9  # engage only if inputs arrive at >= 90% of the rate needed
RATE_WINDOW = 11  # arrivals per input over which the rate is measured
_START_UP = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)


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
    arm_deadline: float = 120.0  # s of retrying --arm before giving up
    mode_deadline: float = 120.0  # s of retrying --set-mode before giving up
    reversing: bool = True
    stop_speed: float = 0.1  # without reversing, v_d below this is sent as 0 (ATC_STOP_SPEED)
    frame: int = mavlink.MAV_FRAME_BODY_NED
    signing_key: bytes | None = field(default=None, repr=False)
    v2v_broadcast: bool = False  # send this vehicle's state (V2V_MESSAGE) every tick
    v2v_leader: int | None = None  # system id whose V2V_MESSAGE is the leader's state
    v2v_predecessor: int | None = None  # ... and the predecessor's (follower 1: the leader's)
    tlog: str | None = None  # record everything received and sent (telemetry-log format)

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {self.clock!r}")
        for name in ("heartbeat_timeout", "arm_deadline", "mode_deadline"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.stop_speed) and self.stop_speed >= 0):
            raise ValueError(f"stop_speed must be finite and >= 0, got {self.stop_speed!r}")
        for name in ("v2v_leader", "v2v_predecessor"):
            value = getattr(self, name)
            if value is not None and not 1 <= value <= 255:
                raise ValueError(f"{name} must be a system id in 1..255, got {value!r}")


@dataclass(frozen=True)
class Control:
    """What the receive thread knows of the autopilot, handed to the tick thread whole."""

    beat: Heartbeat  # the latest heartbeat
    ready: bool  # past its start-up
    starting: bool  # the node's own mode / arming requests are not achieved yet
    rebooted: int  # reboots seen

    @property
    def guided(self) -> bool:
        return is_guided(self.beat.autopilot, self.beat.custom_mode)

    @property
    def in_control(self) -> bool:
        """Armed in GUIDED/OFFBOARD, and nothing of the node's own start-up pending."""
        return self.beat.armed and self.guided and not self.starting


@dataclass(frozen=True)
class _Own:
    """The vehicle's own state for V2V (receive thread -> tick thread)."""

    position: float | None = None  # along the heading [m]
    accel: float | None = None  # from the speed samples, low-passed [m/s^2]


def required_input_rates(config: PlatoonConfig) -> dict[str, float]:
    """The rates [Hz] at which the inputs a config uses were certified (``ppc check`` simulates
    them): the gaps at ``simulation.sensor.rate_hz`` (if set, else every tick; the rear one
    under BD only), the own speed every tick when a ``cooperative:`` design uses it (the
    kinematic law itself does not)."""
    rate = config.rate_hz
    simulation = config.raw.get("simulation") or {}
    sensor = simulation.get("sensor") or {} if isinstance(simulation, dict) else {}
    gap_rate = sensor.get("rate_hz") if isinstance(sensor, dict) else None
    if gap_rate is not None:
        if (
            isinstance(gap_rate, bool)
            or not isinstance(gap_rate, (int, float))
            or not (math.isfinite(gap_rate) and gap_rate > 0)
        ):
            raise ConfigError(
                f"{config.source}: simulation.sensor.rate_hz: must be a number > 0, "
                f"got {gap_rate!r}"
            )
        rate = min(rate, float(gap_rate))
    needed = {"front": rate}
    if config.architecture == "bd":
        needed["rear"] = rate
    if config.cooperation is not None:
        needed["speed"] = config.rate_hz
    return needed


class MavlinkNode(Background):
    """The node; :meth:`run` blocks, :meth:`start`/:meth:`stop` (Background) use a thread."""

    def __init__(
        self,
        config: PlatoonConfig,
        options: NodeOptions,
        *,
        on_tick: Callable[[TickRecord], None] | None = None,
        service: NodeService | None = None,
    ) -> None:
        """``service``: told the end of every tick (systemd watchdog, garbage collection; see
        :mod:`bridges.service`)."""
        if config.mode != "kinematic":
            raise ConfigError(
                f"{config.source}: the MAVLink node sends velocity set-points: mode must be "
                "kinematic"
            )
        super().__init__()
        self._thread_name = f"mavlink-node-{options.vehicle}"
        self.config = config
        self.options = options
        self.label = f"PPC{options.vehicle}"
        self.controller = config.controller(options.vehicle)
        self.on_tick = on_tick
        self.service = service
        self.rate_hz = config.rate_hz
        self.bidirectional = self.controller.rear is not None
        stale = 3.0 / config.rate_hz  # a sample stays fresh for 3 control periods
        self.inputs = Freshness({"front": stale, "rear": stale, "speed": stale, "yaw": stale})
        self.input_rates_needed = required_input_rates(config)
        self._arrivals = {name: deque(maxlen=RATE_WINDOW) for name in ("front", "rear", "speed")}
        self._arrivals_lock = threading.Lock()
        self.own = _Own()
        self._accel = AccelerationEstimate()  # receive thread
        cooperation = self.controller.cooperation
        #: relay the distance error to the leader (``Cooperation.leader_distance`` > 0)
        self.relays_distance = cooperation is not None and cooperation.needs_distance
        self.inbox = V2VInbox()
        self.link = Link(
            options.url,
            source_system=options.source_system,
            source_component=options.source_component,
            baud=options.baud,
            signing_key=options.signing_key,
            tlog=options.tlog,
        )
        if options.clock == "lockstep":
            check_lockstep_rate(config)
            self.driver: LockStepDriver | RealTimeDriver = LockStepDriver(self.rate_hz, self._tick)
            self._stamp: Callable[[int], float] = lambda usec: usec / 1e6
        else:
            self.driver = RealTimeDriver(self.rate_hz, self._tick, name="mavlink-node-tick")
            self._stamp = unix_to_node_time(self._now)
        # receive thread
        self.watch = AutopilotWatch(options.target_system, options.heartbeat_timeout)
        self.commands = CommandQueue(
            self._send_command, self._report, self.label, self._describe_autopilot
        )
        self.control: Control | None = None  #: published by the receive thread
        self.takeovers = 0  #: changes away from GUIDED / armed the node did not ask for
        self._mode_held = self._armed_held = False
        self._startup_queued = False
        self._operator: deque[str] = deque(maxlen=8)  # receive -> tick: "clear"
        self._next_heartbeat = -math.inf
        self._sent_hold = False  # tick -> receive: the node itself switched to HOLD
        # tick thread
        self.latch = FaultLatch()
        self.gate = EngageGate(config, options.vehicle, self._not_engaging)
        self.state = "waiting"
        self.engaged_at: float | None = None
        self.last_command = 0.0
        self.ticks = 0
        self.setpoints_sent = 0
        self.reports: deque[str] = deque(maxlen=200)  #: STATUSTEXTs sent, newest last
        self._reported: set[str] = set()
        self._t0 = time.monotonic()

    # --- what the autopilot is doing (any thread; read-only) -------------------------------------
    @property
    def target_system(self) -> int | None:
        return self.watch.target_system

    @property
    def custom_mode(self) -> int | None:
        beat = self.watch.latest
        return None if beat is None else beat.custom_mode

    @property
    def armed(self) -> bool:
        beat = self.watch.latest
        return beat is not None and beat.armed

    @property
    def autopilot_type(self) -> int | None:
        beat = self.watch.latest
        return None if beat is None else beat.autopilot

    @property
    def fault(self) -> str | None:
        return self.latch.reason

    @property
    def stream_intervals(self) -> dict[int, float]:
        """Accepted interval per stream [s]."""
        return self.commands.stream_intervals

    @property
    def v2v_received(self) -> int:
        """V2V states handed to the controller (one per role: follower 1's leader counts twice)."""
        return self.inbox.delivered

    @property
    def v2v_distances(self) -> int:
        """Finite predecessor distance errors handed to the controller."""
        return self.inbox.distances

    # --- receive thread --------------------------------------------------------------------------
    def _now(self) -> float:
        return self.driver.now()

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            self._heartbeat(msg)
            return
        if kind == "COMMAND_LONG":  # from a GCS (any system), addressed to this node
            self._operator_command(msg)
            return
        if src != self.target_system:  # the autopilot's own states are not V2V
            o = self.options
            for sample in decode_v2v(
                msg,
                leader=o.v2v_leader,
                predecessor=o.v2v_predecessor,
                relays_distance=self.relays_distance,
                stamp=self._stamp,
            ):
                self.inbox.post(sample)
            return  # another system (GCS, other rovers on a shared link)
        if msg.get_srcComponent() != self.options.target_component:
            return  # e.g. a MAVLink rangefinder's own DISTANCE_SENSOR, routed: the autopilot's
        now = self._now()
        if kind == "DISTANCE_SENSOR":
            gap = range_m(
                msg.current_distance, msg.min_distance, msg.max_distance, msg.signal_quality
            )
            value = gap if math.isfinite(gap) else None
            if msg.orientation == mavlink.MAV_SENSOR_ROTATION_NONE:
                self._input("front", value, now)
            elif msg.orientation == self.options.rear_orientation:
                self._input("rear", value, now)
        elif kind == "ATTITUDE":
            self.inputs.update("yaw", msg.yaw if math.isfinite(msg.yaw) else None, now)
        elif kind == "LOCAL_POSITION_NED":
            yaw = self.inputs.get("yaw", now)
            speed = math.nan if yaw is None else forward_speed(msg.vx, msg.vy, yaw)
            speed_value = speed if math.isfinite(speed) else None
            self._input("speed", speed_value, now)
            # the same projection of the position: the along-track coordinate on a straight track
            along = math.nan if yaw is None else forward_speed(msg.x, msg.y, yaw)
            accel = self._accel.update(msg.time_boot_ms / 1000.0, speed_value)
            self.own = _Own(along if math.isfinite(along) else None, accel)
        elif kind == "COMMAND_ACK":
            self.commands.on_ack(msg.command, msg.result)
        elif kind == "STATUSTEXT":
            self.commands.on_text(msg.text)
            log.info("autopilot %d: %s", src, msg.text)
        elif kind == "SYSTEM_TIME" and isinstance(self.driver, LockStepDriver):
            # lock-step: the requests go out before this step's set-point, so the plant takes
            # them in this step however the datagrams were batched (a run is reproducible)
            self._poll_commands()
            self.driver.sync(round(msg.time_boot_ms * self.rate_hz / 1000.0))

    def _input(self, name: str, value: float | None, now: float) -> None:
        self.inputs.update(name, value, now)
        with self._arrivals_lock:
            self._arrivals[name].append(now)

    def input_rate(self, name: str) -> float:
        """Measured arrival rate [Hz] of an input over its last RATE_WINDOW messages (0: < 2)."""
        with self._arrivals_lock:
            times = list(self._arrivals[name])
        if len(times) < 2:
            return 0.0
        span = times[-1] - times[0]
        return math.inf if span <= 0 else (len(times) - 1) / span

    def _operator_command(self, msg: mavlink.MAVLink_command_long_message) -> None:
        """``MAV_CMD_USER_1`` to this node clears a latched fault (ACKed; DENIED if none)."""
        o = self.options
        if msg.target_system not in (0, o.source_system) or msg.target_component not in (
            0,
            o.source_component,
        ):
            return
        if msg.command != mavlink.MAV_CMD_USER_1:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif not self.latch.latched:
            result = mavlink.MAV_RESULT_DENIED
        else:
            self._operator.append("clear")
            result = mavlink.MAV_RESULT_ACCEPTED
        self.link.send(
            mavlink.MAVLink_command_ack_message(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _heartbeat(self, msg: mavlink.MAVLink_heartbeat_message) -> None:
        now = self._now()
        events = self.watch.on_heartbeat(msg, now)
        if events is None:
            return  # not our autopilot's
        if "found" in events:
            log.info("autopilot found: system %d", self.target_system)
            self._queue_startup()
        if {"found", "back", "rebooted"} & set(events):  # streams are at their defaults again
            self.commands.request_streams(STREAM_IDS, self.rate_hz)
        if "rebooted" in events:
            self._mode_held = self._armed_held = False
            self._report(
                mavlink.MAV_SEVERITY_CRITICAL,
                f"{self.label}: autopilot rebooted: v=0, streams again",
            )
        self.commands.on_heartbeat(now)
        self._watch_takeover()
        self._publish()

    def _queue_startup(self) -> None:
        """``--set-mode`` and ``--arm``: once per run, asked when the autopilot is ready."""
        if self._startup_queued:
            return
        self._startup_queued = True
        o = self.options
        if o.set_mode is not None:
            self.commands.add(mode_command(self.watch, o.set_mode, o.mode_deadline))
        if o.arm:
            self.commands.add(arm_command(self.watch, o.arm_deadline))

    def _describe_autopilot(self) -> str:
        beat = self.watch.latest
        if beat is None:
            return "unknown"
        return f"{beat.mode}, {'armed' if beat.armed else 'disarmed'}"

    def _starting(self) -> bool:
        """The node's own mode / arming requests are queued (not achieved yet)."""
        return any(self.commands.waiting(c) for c in _START_UP)

    def _watch_takeover(self) -> None:
        """A change away from GUIDED or armed that the node did not ask for: never fight it."""
        beat = self.watch.latest
        if beat is None or not self.watch.ready(self._now()):
            return
        guided = is_guided(beat.autopilot, beat.custom_mode)
        if guided and not self.commands.pending(mavlink.MAV_CMD_DO_SET_MODE):
            self._mode_held = True
        if beat.armed and not self.commands.pending(mavlink.MAV_CMD_COMPONENT_ARM_DISARM):
            self._armed_held = True
        left = (self._mode_held and not guided) or (self._armed_held and not beat.armed)
        if not left:
            return
        self._mode_held = self._armed_held = False
        self.takeovers += 1
        cancelled = [c.name for c in self.commands.cancel(_START_UP)]
        armed = "armed" if beat.armed else "disarmed"
        by = "the node's failsafe" if self._sent_hold else "operator/failsafe"
        self._report(
            mavlink.MAV_SEVERITY_WARNING, f"{self.label}: {beat.mode} {armed} by {by}, v=0"
        )
        if cancelled:
            self._report(mavlink.MAV_SEVERITY_WARNING, f"{self.label}: cancelled {cancelled}")

    def _publish(self) -> None:
        beat = self.watch.latest
        if beat is not None:
            self.control = Control(
                beat, self.watch.ready(self._now()), self._starting(), self.watch.reboots
            )

    def _serve(self, batch: Iterable[mavlink.MAVLink_message]) -> None:
        """Receive thread: one batch of received messages, then the periodic sends (in
        lock-step the command queue runs at each sync instead: see :meth:`_handle`)."""
        for msg in batch:
            self._handle(msg)
        self._heartbeat_due()
        if isinstance(self.driver, RealTimeDriver):
            self._poll_commands()

    def _heartbeat_due(self) -> None:
        """Receive thread: the node's own 1 Hz heartbeat, on wall time."""
        wall = time.monotonic()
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

    def _poll_commands(self) -> None:
        """Receive thread: the command queue on driver time (sends, retries, give-ups)."""
        if self.target_system is None:
            return
        starting = self._starting()
        self.commands.poll(self._now(), self.watch.ready(self._now()))
        if starting != self._starting():  # a start-up request was done or given up
            self._watch_takeover()
            self._publish()

    def _send_command(self, command: int, params: tuple[float, ...]) -> None:
        self.link.send(
            mavlink.MAVLink_command_long_message(
                self.target_system or 0, self.options.target_component, command, 0, *params
            )
        )

    # --- the tick (tick thread) ------------------------------------------------------------------
    def _tick(self, k: int, t: float) -> None:
        self.ticks += 1
        self._operator_requests()
        self.inbox.deliver(self.controller, self.inbox.take())
        inputs = self.inputs
        front = inputs.get("front", t)
        rear = inputs.get("rear", t) if self.bidirectional else None
        speed = inputs.get("speed", t)
        command, flags, margin = 0.0, 0, math.nan
        state = self._supervise(t, front, rear)
        if state == "active":
            command = self.controller.step(t, front, rear, speed)
            flags = self.controller.flags
            margin = self.controller.funnel_margin
            if flags & Status.FUNNEL_VIOLATION:
                state = self._fail("funnel violation")
                command = 0.0
            elif flags & Status.INPUT_TIMEOUT:
                stale = "front" if flags & Status.FRONT_GAP_INVALID else "rear"
                if self.options.failsafe_hold:
                    state = self._fail(f"{stale} sensor timeout")
                else:
                    self._report_once(
                        mavlink.MAV_SEVERITY_WARNING, "timeout", f"{stale} sensor timeout, v=0"
                    )
            else:
                self._reported.discard("timeout")
        self._transition(state, t)
        if self.target_system is not None:
            self._send_setpoint(t, command)
            if self.options.v2v_broadcast:
                self._broadcast(t, speed, stepped=state == "active")
        self.last_command = command
        if self.on_tick is not None:
            self.on_tick(
                TickRecord(t, state, front, rear, speed, command, flags, margin, self.own.position)
            )
        if self.service is not None:
            self.service.tick(self.driver.lateness)

    def _operator_requests(self) -> None:
        while self._operator:
            self._operator.popleft()  # "clear" (MAV_CMD_USER_1)
            if self.latch.latched:
                self.latch.clear()
                self.engaged_at = None  # engage afresh, after the start-up checks
                self._report(
                    mavlink.MAV_SEVERITY_NOTICE, f"{self.label}: fault cleared (MAV_CMD_USER_1)"
                )

    def _supervise(self, t: float, front: float | None, rear: float | None) -> str:
        control = self.control
        if control is None:
            return "waiting"
        if t - control.beat.t > self.options.heartbeat_timeout:
            self._disengage()
            return "lost"
        if not control.ready:
            self._disengage()
            return "waiting"
        if not control.in_control:
            self._disengage()
            self.latch.release()
            return "engaging" if control.starting else "standby"
        self._sent_hold = False
        if self.latch.latched:
            if not self.latch.released:
                return "fault"
            self.latch.clear()
            self._report(
                mavlink.MAV_SEVERITY_NOTICE,
                f"{self.label}: fault cleared (re-entered {control.beat.mode})",
            )
        if self.engaged_at is None:
            return self._engage(t, front, rear)
        return "active"

    def _disengage(self) -> None:
        if self.engaged_at is not None:
            self.controller.reset()
            self.engaged_at = None
        self.gate.forget()

    def _engage(self, t: float, front: float | None, rear: float | None) -> str:
        """Engage only with gaps that satisfy A1 and eq. (pp_t_zero) (else stay stopped)."""
        if not self.gate.check(front, rear, self._slow_inputs()):
            return "engaging"
        self.controller.reset()
        self.inbox.redeliver(self.controller)
        self.engaged_at = t
        self._report(mavlink.MAV_SEVERITY_INFO, f"{self.label}: engaged, front gap {front:.2f} m")
        return "active"

    def _not_engaging(self, reason: str) -> None:
        self._report(mavlink.MAV_SEVERITY_WARNING, f"{self.label}: not engaging: {reason}")

    def _slow_inputs(self) -> list[str]:
        """Inputs arriving slower than the config needs (measured over their last messages)."""
        label = {"front": "front range", "rear": "rear range", "speed": "LOCAL_POSITION_NED"}
        problems = []
        for name, needed in self.input_rates_needed.items():
            if name == "rear" and not self.bidirectional:
                continue  # the last follower has no one behind
            rate = self.input_rate(name)
            if rate < INPUT_RATE_TOLERANCE * needed:
                problems.append(f"{label[name]} at {rate:.1f} Hz < {needed:g} Hz")
        return problems

    def _fail(self, reason: str) -> str:
        self.latch.trip(reason)
        hold = " then HOLD" if self.options.failsafe_hold else ""
        self._report(mavlink.MAV_SEVERITY_CRITICAL, f"{self.label}: {reason}: v=0{hold}")
        self._report(
            mavlink.MAV_SEVERITY_CRITICAL, f"{self.label}: latched: MAV_CMD_USER_1 or re-GUIDED"
        )
        if self.options.failsafe_hold and self.target_system is not None:
            px4 = self.autopilot_type == mavlink.MAV_AUTOPILOT_PX4
            self._sent_hold = True
            self._send_command(
                mavlink.MAV_CMD_DO_SET_MODE,
                (*set_mode_params(PX4_HOLD if px4 else HOLD), 0, 0, 0, 0),
            )
        return "fault"

    def _transition(self, state: str, t: float) -> None:
        if state == self.state:
            return
        previous, self.state = self.state, state
        if state == "lost":
            self._report(
                mavlink.MAV_SEVERITY_CRITICAL, f"{self.label}: autopilot heartbeat lost, v=0"
            )
        elif previous == "lost":
            self._report(mavlink.MAV_SEVERITY_NOTICE, f"{self.label}: autopilot link restored")
        if state == "standby" and previous in ("active", "fault", "engaging"):
            control = self.control
            if control is not None:
                armed = "armed" if control.beat.armed else "disarmed"
                self._report(
                    mavlink.MAV_SEVERITY_NOTICE,
                    f"{self.label}: standby ({control.beat.mode}, {armed})",
                )
        log.info("t=%.2f vehicle %d: %s -> %s", t, self.options.vehicle, previous, state)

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
                stop_speed=self.options.stop_speed,
            )
        )
        self.setpoints_sent += 1

    def _broadcast(self, t: float, speed: float | None, *, stepped: bool) -> None:
        """This tick's V2V: the state, and the distance error if this tick's step computed it."""
        stamp_us = round(self._v2v_stamp(t) * 1e6)
        own = self.own
        if speed is not None and own.position is not None:
            accel = math.nan if own.accel is None else own.accel
            self.link.send(v2v_message(stamp_us, own.position, speed, accel))
        distance = self.controller.distance_error
        if self.relays_distance and stepped and math.isfinite(distance):
            self.link.send(distance_message(stamp_us, distance))

    def _v2v_stamp(self, t: float) -> float:
        """Our time in the V2V time base: lock-step plant time, else Unix time."""
        return t if self.options.clock == "lockstep" else time.time()

    # --- both threads ----------------------------------------------------------------------------
    def _report(self, severity: int, text: str) -> None:
        """Log it and send it as STATUSTEXT (the autopilot forwards it to the GCS)."""
        level = logging.WARNING if severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO
        log.log(level, "%s", text)
        self.reports.append(text)
        self.link.send(statustext_message(severity, text))

    def _report_once(self, severity: int, key: str, text: str) -> None:
        if key not in self._reported:
            self._reported.add(key)
            self._report(severity, f"{self.label}: {text}")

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
                self._serve(self.link.receive())
        finally:
            self.driver.stop()
            if self.target_system is not None:  # leave the rover with a zero set-point
                self._send_setpoint(self._now(), 0.0)

    def close(self) -> None:
        self.link.close()
