"""ArduPilot Rover 4.x GUIDED-mode behaviour, emulated for one simulated rover (no sockets).

What a companion computer meets on a real Rover, and this class reproduces:

* modes by number (MANUAL 0 at boot, HOLD 4, GUIDED 15, ...), changed by ``MAV_CMD_DO_SET_MODE``
  or ``SET_MODE``; arming by ``MAV_CMD_COMPONENT_ARM_DISARM``; every command is ACKed;
* ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511) sets a stream's rate; the streams start at 1 Hz, as
  autopilots often default to, so a node that does not ask gets 1 Hz data;
* ``SET_POSITION_TARGET_LOCAL_NED`` is ignored unless the mode is GUIDED, the vehicle has a
  position origin and it is addressed to this system; body frames (BODY_NED, BODY_OFFSET_NED)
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.protocol import (
    GUIDED,
    ROVER_MODES,
    decode_type_mask,
)

__all__ = ["STREAMS", "RoverAutopilot", "RoverParams"]

#: Messages the emulated autopilot streams, with their boot-time interval [s].
STREAMS = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 1.0,
}
_VELOCITY_FRAMES = {mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED}
_BODY_FRAMES = {mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED}
_ARM_MAGIC = 21196  # param2 of ARM_DISARM that forces it


@dataclass(frozen=True)
class RoverParams:
    """The Rover parameters that matter here (ArduPilot names in the comments)."""

    wp_speed: float = 0.5  # WP_SPEED [m/s]: cap of GUIDED speed
    turn_rate: float = math.radians(90.0)  # max turn rate [rad/s] (ATC_STR_RAT_MAX)
    setpoint_timeout: float = 3.0  # s after the last set-point, the rover stops
    pivot_angle: float = math.radians(30.0)  # heading error above which it turns on the spot
    has_origin: bool = True  # EKF origin set (GPS fix or SET_GPS_GLOBAL_ORIGIN)

    def __post_init__(self) -> None:
        for name in ("wp_speed", "turn_rate", "setpoint_timeout", "pivot_angle"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")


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
    """One rover's flight-control state; :meth:`handle` a message, :meth:`update` each step."""

    sysid: int
    params: RoverParams = field(default_factory=RoverParams)
    mode: int = ROVER_MODES["MANUAL"]
    armed: bool = False
    heading: float = 0.0  # yaw [rad], 0 = along the track (north)
    accepted: int = 0  #: set-points acted upon
    ignored: int = 0  #: set-points dropped (wrong mode, no origin, unsupported mask/frame)
    last_setpoint_ms: int = -1  #: time_boot_ms of the newest set-point addressed to us (any)
    intervals: dict[int, float] = field(default_factory=lambda: dict(STREAMS))
    _target: _Target | None = None

    @property
    def guided(self) -> bool:
        return self.mode == GUIDED

    # --- inbound -------------------------------------------------------------------------------
    def handle(self, msg: mavlink.MAVLink_message, t: float) -> list[mavlink.MAVLink_message]:
        """Act on one received message at autopilot time ``t``; returns the replies to send."""
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.target_system not in (0, self.sysid):
                return []
            result = self._command(msg)
            return [mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, 0, 0)]
        if kind == "SET_MODE":
            if msg.target_system != self.sysid:
                return []
            result = self._set_mode(msg.custom_mode)
            return [mavlink.MAVLink_command_ack_message(mavlink.MAVLINK_MSG_ID_SET_MODE, result)]
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system == self.sysid:
            self.last_setpoint_ms = msg.time_boot_ms
            if self._setpoint(msg, t):
                self.accepted += 1
            else:
                self.ignored += 1
        return []

    def _command(self, msg: mavlink.MAVLink_command_long_message) -> int:
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 not in (0.0, 1.0):
                return mavlink.MAV_RESULT_DENIED
            self.armed = msg.param1 == 1.0
            if not self.armed:
                self._target = None
            return mavlink.MAV_RESULT_ACCEPTED
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_DENIED
            return self._set_mode(int(msg.param2))
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(msg.param1), msg.param2)
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, mode: int) -> int:
        if mode not in ROVER_MODES.values():
            return mavlink.MAV_RESULT_FAILED
        if mode != self.mode:
            self._target = None  # entering GUIDED starts stopped, leaving it forgets the target
        self.mode = mode
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in STREAMS or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_DENIED
        if interval_us == 0:
            self.intervals[msg_id] = STREAMS[msg_id]
        elif interval_us < 0:
            self.intervals[msg_id] = math.inf  # -1: stop the stream
        else:
            self.intervals[msg_id] = interval_us * 1e-6
        return mavlink.MAV_RESULT_ACCEPTED

    def _setpoint(self, msg: mavlink.MAVLink_set_position_target_local_ned_message, t: float):
        if not (self.guided and self.params.has_origin):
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
