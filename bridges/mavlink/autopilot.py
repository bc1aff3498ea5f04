"""ArduPilot Rover 4.x GUIDED-mode behaviour, emulated for one simulated rover (no sockets).

What a companion computer meets on a real Rover, and this class reproduces:

* modes by number (MANUAL 0 at boot, HOLD 4, GUIDED 15, ...), changed by ``MAV_CMD_DO_SET_MODE``
  or ``SET_MODE``; arming by ``MAV_CMD_COMPONENT_ARM_DISARM``; every command is ACKed;
* the start-up of ArduPilot Rover 4.7 SITL, as measured (``RoverParams``; tests/data/sitl/):
  for ``init_time`` s after boot the mode is INITIALISING (custom_mode 16) and arming is refused
  (``MAV_RESULT_FAILED``, STATUSTEXT "Arm: System not initialised"); a mode requested then is
  ACCEPTED and shown in the heartbeats, STATUSTEXT "Flight mode change failed" follows at
  ``init_text_time`` and the mode falls back to MANUAL when the initialisation ends. The RC
  mode switch, read ``mode_switch_delay`` s later, sets MANUAL once more (no text). Before
  ``position_time`` (the EKF has a position and an origin) arming is refused ("Arm: AHRS:
  waiting for home"), GUIDED is refused while armed (``MAV_RESULT_FAILED``, "Flight mode
  change failed"; disarmed, ArduPilot skips the checks) and set-points are ignored. Every
  mode change is followed at once by a heartbeat (:attr:`RoverAutopilot.mode_changed`);
* ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511) sets a stream's rate; an interval shorter than
  ``min_interval`` is denied (``MAV_RESULT_DENIED``: Rover SITL denies 20 ms, accepts 50 ms);
  0 restores the stock rate, -1 stops the stream. The stock rates are ArduPilot Rover's
  ``SRx_`` defaults: 1 Hz for POSITION (LOCAL_POSITION_NED), EXTRA1 (ATTITUDE) and EXTRA3
  (DISTANCE_SENSOR), so a node that does not ask gets 1 Hz data;
* ``SET_POSITION_TARGET_LOCAL_NED`` is ignored unless the mode is GUIDED, the vehicle has a
  position and it is addressed to this system; body frames (BODY_NED, BODY_OFFSET_NED)
  are rotated by the heading; the set-point must ignore position and acceleration, and then:

  - yaw and yaw_rate ignored: steer to the velocity's course at ``|v|``, so a negative body vx
    turns the rover around (it pivots on the spot while the heading error exceeds
    ``pivot_angle``, then drives forward on the new course);
  - yaw_rate used (yaw ignored): drive at the signed body vx and turn at yaw_rate, so
    ``vx < 0, yaw_rate = 0`` reverses in a straight line;
  - yaw used (yaw_rate ignored): drive at the signed speed holding heading yaw;
  - anything else: ignored (counted in :attr:`RoverAutopilot.ignored`);

* speed is capped by ``WP_SPEED``; 3 s after the last accepted set-point the rover stops;
  disarmed or outside GUIDED it does not move.

:class:`Px4Autopilot` replaces the modes with PX4's (main mode in bits 16..23 of custom_mode):
OFFBOARD is accepted only after set-points have streamed at more than 2 Hz for
``offboard_warmup`` s, and left for HOLD (AUTO LOITER) ``offboard_loss`` s after they stop.
The speed dynamics are not here: the plant applies the returned target through
:mod:`ppc_embedded.sim.models`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.protocol import (
    GUIDED,
    PX4_HOLD,
    PX4_OFFBOARD,
    ROVER_MODES,
    decode_type_mask,
    px4_custom_mode,
    statustext_message,
)

__all__ = [
    "PX4_HOLD",
    "PX4_MANUAL",
    "PX4_OFFBOARD",
    "STREAMS",
    "Px4Autopilot",
    "RoverAutopilot",
    "RoverParams",
]

#: Messages the emulated autopilot streams, with their stock interval [s] (SRx_ = 1 Hz).
STREAMS = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 1.0,
}
_VELOCITY_FRAMES = {mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED}
_BODY_FRAMES = {mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED}
_ARM_MAGIC = 21196  # param2 of ARM_DISARM that forces it
INITIALISING = 16  # ArduPilot Rover's custom_mode during its initialisation
MODE_CHANGE_FAILED = "Flight mode change failed"


@dataclass(frozen=True)
class RoverParams:
    """The Rover parameters that matter here (ArduPilot names in the comments)."""

    wp_speed: float = 0.5  # WP_SPEED [m/s]: cap of GUIDED speed
    turn_rate: float = math.radians(90.0)  # max turn rate [rad/s] (ATC_STR_RAT_MAX)
    setpoint_timeout: float = 3.0  # s after the last set-point, the rover stops
    pivot_angle: float = math.radians(30.0)  # heading error above which it turns on the spot
    # start-up, measured on Rover 4.7 SITL with fast-start.parm (AHRS_EKF_TYPE 10); with EKF3
    # (no fast-start.parm) the position came after 41 s (the simulated GPS, then EKF3)
    init_time: float = 1.37  # s of INITIALISING (custom_mode 16): arming refused
    init_text_time: float = 0.75  # s: "Flight mode change failed" for a mode asked during init
    mode_switch_delay: float = 0.42  # s after init_time: the RC mode switch sets MANUAL (inf: no
    #   RC receiver; applied only after a start-up period, init_time > 0)
    position_time: float = 1.37  # s after boot: the EKF has a position, an origin (inf: never)
    min_interval: float = 0.05  # fastest stream interval SET_MESSAGE_INTERVAL accepts [s]
    offboard_warmup: float = 1.0  # PX4: s of > 2 Hz set-points before OFFBOARD is accepted
    offboard_loss: float = (
        1.0  # PX4: s without set-points before it leaves OFFBOARD (COM_OF_LOSS_T)
    )

    def __post_init__(self) -> None:
        for name in (
            "wp_speed",
            "turn_rate",
            "setpoint_timeout",
            "pivot_angle",
            "min_interval",
            "offboard_loss",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        for name in ("init_time", "init_text_time", "offboard_warmup"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if math.isnan(self.mode_switch_delay) or self.mode_switch_delay < 0:
            raise ValueError(
                f"mode_switch_delay must be >= 0 (inf: no RC), got {self.mode_switch_delay!r}"
            )
        if math.isnan(self.position_time) or self.position_time < 0:
            raise ValueError(f"position_time must be >= 0 (inf: never), got {self.position_time!r}")


def _wrap(angle: float) -> float:
    """Angle in (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


@dataclass
class _Target:
    kind: str  # "course" | "rate" | "heading"
    speed: float  # signed body speed [m/s] (course: >= 0)
    angle: float  # course / heading [rad], or turn rate [rad/s]
    stamp: float  # autopilot time of arrival [s]


@dataclass
class RoverAutopilot:
    """One rover's flight-control state; :meth:`handle` a message, :meth:`update` each step.

    Times ``t`` are seconds since the autopilot booted (the plant's time).
    """

    sysid: int
    params: RoverParams = field(default_factory=RoverParams)
    mode: int = ROVER_MODES["MANUAL"]
    armed: bool = False
    heading: float = 0.0  # yaw [rad], 0 = along the track (north)
    accepted: int = 0  #: set-points acted upon
    ignored: int = 0  #: set-points dropped (wrong mode, no position, unsupported mask/frame)
    last_setpoint_ms: int = -1  #: time_boot_ms of the newest set-point addressed to us (any)
    intervals: dict[int, float] = field(default_factory=lambda: dict(STREAMS))
    denied: int = 0  #: commands refused (FAILED, DENIED, TEMPORARILY_REJECTED)
    mode_changed: bool = False  #: the mode changed since the last heartbeat (send one now)
    _target: _Target | None = None
    _init_request: bool = False  # a mode was asked for during the initialisation
    _startup_done: set[str] = field(default_factory=set)  # start-up events that happened
    _texts: list = field(default_factory=list)  # STATUSTEXTs of the start-up, for poll()

    autopilot_type = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def guided(self) -> bool:
        """Takes external set-points (ArduPilot: GUIDED)."""
        return self.mode == GUIDED

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode (INITIALISING until the start-up ends or a mode is asked for)."""
        if self.initialising and not self._init_request:
            return INITIALISING
        return self.mode

    @property
    def initialising(self) -> bool:
        return "init" not in self._startup_done

    @property
    def system_status(self) -> int:
        """HEARTBEAT.system_status as SITL sends it: CALIBRATING while INITIALISING is shown,
        ACTIVE after (armed or not)."""
        if self.custom_mode == INITIALISING:
            return mavlink.MAV_STATE_CALIBRATING
        return mavlink.MAV_STATE_ACTIVE

    def has_position(self, t: float) -> bool:
        return t >= self.params.position_time

    def poll(self, t: float) -> list[mavlink.MAVLink_message]:
        """The start-up's own events due at ``t`` (module doc); returns the STATUSTEXTs to send.
        Called by the plant every step."""
        self._advance(t)
        texts, self._texts = self._texts, []
        return texts

    def _advance(self, t: float) -> None:
        """Run the start-up up to ``t`` (before any message is handled at ``t``)."""
        p, done = self.params, self._startup_done
        if self._init_request and "text" not in done and t >= p.init_text_time:
            done.add("text")
            self._texts.append(statustext_message(mavlink.MAV_SEVERITY_WARNING, MODE_CHANGE_FAILED))
        if "init" not in done and t >= p.init_time:
            done.add("init")
            self._enter(self._manual)
            if p.init_time == 0:  # past its start-up period: the RC switch was read long ago
                done.add("switch")
        if "switch" not in done and t >= p.init_time + p.mode_switch_delay:
            done.add("switch")
            self._enter(self._manual)

    # --- inbound -------------------------------------------------------------------------------
    def handle(self, msg: mavlink.MAVLink_message, t: float) -> list[mavlink.MAVLink_message]:
        """Act on one received message at autopilot time ``t``; returns the replies to send."""
        self._advance(t)
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.target_system not in (0, self.sysid):
                return []
            result, text = self._command(msg, t)
            return self._ack(msg.command, result, text)
        if kind == "SET_MODE":
            if msg.target_system != self.sysid:
                return []
            result, text = self._set_mode(msg.custom_mode, t)
            return self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, text)
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system == self.sysid:
            self.last_setpoint_ms = msg.time_boot_ms
            self._setpoint_arrived(t)
            if self._setpoint(msg, t):
                self.accepted += 1
            else:
                self.ignored += 1
        return []

    def _ack(self, command: int, result: int, text: str | None) -> list[mavlink.MAVLink_message]:
        replies = []
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self.denied += 1
        if text is not None:
            replies.append(statustext_message(mavlink.MAV_SEVERITY_CRITICAL, text))
        replies.append(mavlink.MAVLink_command_ack_message(command, result, 0, 0, 0, 0))
        return replies

    def _command(
        self, msg: mavlink.MAVLink_command_long_message, t: float
    ) -> tuple[int, str | None]:
        """(MAV_RESULT, STATUSTEXT or None) of one COMMAND_LONG."""
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 not in (0.0, 1.0):
                return mavlink.MAV_RESULT_DENIED, None
            if msg.param1 == 1.0 and self.initialising:
                return mavlink.MAV_RESULT_FAILED, "Arm: System not initialised"
            if msg.param1 == 1.0 and not self.has_position(t):  # a pre-arm check (ARMING_CHECK)
                return mavlink.MAV_RESULT_FAILED, "Arm: AHRS: waiting for home"
            self.armed = msg.param1 == 1.0
            if not self.armed:
                self._target = None
            return mavlink.MAV_RESULT_ACCEPTED, None
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_DENIED, None
            return self._set_mode(self._requested_mode(msg), t)
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(msg.param1), msg.param2), None
        return mavlink.MAV_RESULT_UNSUPPORTED, None

    @staticmethod
    def _requested_mode(msg: mavlink.MAVLink_command_long_message) -> int:
        """The custom_mode a DO_SET_MODE asks for (ArduPilot: param2)."""
        return int(msg.param2)

    def _set_mode(self, mode: int, t: float) -> tuple[int, str | None]:
        if mode not in ROVER_MODES.values():
            return mavlink.MAV_RESULT_FAILED, None
        if self.initialising:  # accepted, and undone when the initialisation ends
            self._init_request = True
        elif mode == GUIDED and self.armed and not self.has_position(t):
            return mavlink.MAV_RESULT_FAILED, MODE_CHANGE_FAILED  # Mode::enter(): position
        self._enter(mode)
        return mavlink.MAV_RESULT_ACCEPTED, None

    @property
    def _manual(self) -> int:
        return ROVER_MODES["MANUAL"]

    def _enter(self, mode: int) -> None:
        if mode != self.mode:
            self._target = None  # entering GUIDED starts stopped, leaving it forgets the target
            self.mode_changed = True
        self.mode = mode

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in STREAMS or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_DENIED
        if interval_us == 0:
            self.intervals[msg_id] = STREAMS[msg_id]
        elif interval_us < 0:
            self.intervals[msg_id] = math.inf  # -1: stop the stream
        elif interval_us < self.params.min_interval * 1e6 - 0.5:
            return mavlink.MAV_RESULT_DENIED  # faster than the autopilot's loop streams
        else:
            self.intervals[msg_id] = interval_us / 1e6
        return mavlink.MAV_RESULT_ACCEPTED

    def _setpoint_arrived(self, t: float) -> None:
        """Hook for autopilots that watch the set-point stream itself (PX4)."""

    def _setpoint(self, msg: mavlink.MAVLink_set_position_target_local_ned_message, t: float):
        if not (self.guided and self.has_position(t)):
            return False
        used = decode_type_mask(msg.type_mask)
        if used.position or used.acceleration or not used.velocity or (used.yaw and used.yaw_rate):
            return False
        values = (msg.vx, msg.vy, msg.yaw, msg.yaw_rate)
        if not all(math.isfinite(v) for v in values):
            return False
        if msg.coordinate_frame in _BODY_FRAMES:
            body_x = msg.vx
            c, s = math.cos(self.heading), math.sin(self.heading)
            north, east = c * msg.vx - s * msg.vy, s * msg.vx + c * msg.vy
        elif msg.coordinate_frame in _VELOCITY_FRAMES:
            north, east = msg.vx, msg.vy
            body_x = north * math.cos(self.heading) + east * math.sin(self.heading)
        else:
            return False
        magnitude = math.hypot(north, east)
        signed = math.copysign(magnitude, body_x)
        if not (used.yaw or used.yaw_rate):
            course = math.atan2(east, north) if magnitude > 0 else self.heading
            self._target = _Target("course", magnitude, course, t)
        elif used.yaw_rate:
            self._target = _Target("rate", signed, msg.yaw_rate, t)
        else:
            self._target = _Target("heading", signed, msg.yaw, t)
        return True

    # --- dynamics --------------------------------------------------------------------------------
    def update(self, t: float, dt: float) -> float:
        """Advance the steering over ``dt`` and return the body speed target [m/s] for now."""
        target = self._target
        if not (self.armed and self.guided) or target is None:
            return 0.0
        p = self.params
        if t - target.stamp > p.setpoint_timeout:
            self._target = None
            return 0.0
        speed = max(-p.wp_speed, min(p.wp_speed, target.speed))
        max_turn = p.turn_rate * dt
        if target.kind == "rate":
            self.heading = _wrap(self.heading + max(-max_turn, min(max_turn, target.angle * dt)))
            return speed
        error = _wrap(target.angle - self.heading)
        self.heading = _wrap(self.heading + max(-max_turn, min(max_turn, error)))
        return 0.0 if abs(error) > p.pivot_angle else speed


PX4_MANUAL = px4_custom_mode(1)
_PX4_MODES = {PX4_MANUAL, PX4_OFFBOARD, PX4_HOLD, px4_custom_mode(3)}  # + POSCTL
_PX4_MIN_RATE_GAP = 0.5  # s: set-points must come faster than 2 Hz


@dataclass
class Px4Autopilot(RoverAutopilot):
    """PX4 rover, for the node's PX4 path: OFFBOARD modes, set-point stream checks.

    ``mode`` holds PX4's custom_mode (main mode << 16 | sub mode << 24).
    ``MAV_CMD_DO_SET_MODE``: param2 main mode, param3 sub mode. OFFBOARD is refused
    (``MAV_RESULT_TEMPORARILY_REJECTED``) until set-points addressed to it have arrived with no
    gap of 0.5 s or more for ``offboard_warmup`` s; in OFFBOARD, ``offboard_loss`` s without a
    set-point switch it to HOLD (AUTO LOITER), before ArduPilot's 3 s timeout would.
    """

    mode: int = PX4_MANUAL
    _stream_since: float | None = None
    _last_arrival: float = -math.inf

    autopilot_type = mavlink.MAV_AUTOPILOT_PX4

    @property
    def guided(self) -> bool:
        return self.mode == PX4_OFFBOARD

    @property
    def custom_mode(self) -> int:
        return self.mode

    @property
    def system_status(self) -> int:
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    @property
    def _manual(self) -> int:
        return PX4_MANUAL

    def _advance(self, t: float) -> None:
        """PX4: no ArduPilot start-up (only arming refused until ``init_time``)."""
        if t >= self.params.init_time:
            self._startup_done.update(("init", "switch"))

    @staticmethod
    def _requested_mode(msg: mavlink.MAVLink_command_long_message) -> int:
        return px4_custom_mode(int(msg.param2), int(msg.param3))

    def _set_mode(self, mode: int, t: float) -> tuple[int, str | None]:
        if mode not in _PX4_MODES:
            return mavlink.MAV_RESULT_FAILED, None
        if mode == PX4_OFFBOARD and not self._streaming(t, self.params.offboard_warmup):
            return (
                mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                "Switching to Offboard is currently not available",
            )
        self._enter(mode)
        return mavlink.MAV_RESULT_ACCEPTED, None

    def _streaming(self, t: float, duration: float) -> bool:
        """Set-points at > 2 Hz for at least ``duration`` s up to ``t``."""
        fresh = t - self._last_arrival < _PX4_MIN_RATE_GAP
        return (
            fresh and self._stream_since is not None and t - self._stream_since >= duration - 1e-9
        )

    def _setpoint_arrived(self, t: float) -> None:
        if self._stream_since is None or t - self._last_arrival >= _PX4_MIN_RATE_GAP:
            self._stream_since = t
        self._last_arrival = t

    def update(self, t: float, dt: float) -> float:
        if self.guided and t - self._last_arrival >= self.params.offboard_loss:
            self._enter(PX4_HOLD)  # offboard loss failsafe
        return super().update(t, dt)
