"""The MAVLink rules the node and the plant share, as pure functions (no sockets, no clock).

Decoding: ``DISTANCE_SENSOR`` to a gap in metres (NaN when invalid), ``LOCAL_POSITION_NED`` and
``ATTITUDE.yaw`` to the signed forward speed, a ``HEARTBEAT`` to "is the vehicle in GUIDED /
OFFBOARD", a V2V distance error (``DEBUG_VECT`` "PPC_DIST"). Encoding: the kinematic command v_d
of eq. (v_d_predecessor_f) as a body-frame, velocity-only ``SET_POSITION_TARGET_LOCAL_NED``, the
type_mask rules ArduPilot Rover needs, and the V2V broadcasts (state, distance error).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ppc_embedded.config import ConfigError

__all__ = [
    "DISTANCE_MESSAGE",
    "DISTANCE_NAME",
    "GUIDED",
    "HOLD",
    "PX4_HOLD",
    "PX4_OFFBOARD",
    "ROVER_MODES",
    "V2V_MESSAGE",
    "SetpointMask",
    "add_signing_arguments",
    "check_lockstep_rate",
    "decode_type_mask",
    "distance_message",
    "forward_speed",
    "is_guided",
    "load_signing_key",
    "mode_name",
    "mode_reached",
    "parse_mode",
    "parse_orientation",
    "px4_custom_mode",
    "range_m",
    "received_distance",
    "set_mode_params",
    "setpoint_message",
    "signing_key_from",
    "statustext_message",
    "v2v_message",
    "velocity_type_mask",
]

#: ArduPilot Rover 4.x flight modes (``MODE`` parameter / HEARTBEAT.custom_mode).
ROVER_MODES: dict[str, int] = {
    "MANUAL": 0,
    "ACRO": 1,
    "STEERING": 3,
    "HOLD": 4,
    "LOITER": 5,
    "FOLLOW": 6,
    "SIMPLE": 7,
    "AUTO": 10,
    "RTL": 11,
    "SMART_RTL": 12,
    "GUIDED": 15,
}
GUIDED = ROVER_MODES["GUIDED"]
HOLD = ROVER_MODES["HOLD"]
PX4_MAIN_MODE_OFFBOARD = 6  # PX4 custom_mode bits 16..23 (px4_custom_mode.h)


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode: main mode in bits 16..23, sub mode in bits 24..31."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


PX4_OFFBOARD = px4_custom_mode(PX4_MAIN_MODE_OFFBOARD)  # ``--set-mode OFFBOARD``
PX4_HOLD = px4_custom_mode(4, 3)  # AUTO / LOITER: a PX4 rover's hold

UNKNOWN_DISTANCE = 65535  # DISTANCE_SENSOR.current_distance: "UINT16_MAX for unknown"
SIGNAL_INVALID = 1  # DISTANCE_SENSOR.signal_quality: 0 unknown, 1 invalid, 100 perfect

IGNORE_POSITION = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
IGNORE_VELOCITY = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
IGNORE_ACCELERATION = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
IGNORE_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
BODY_FRAMES = {
    "body_ned": mavlink.MAV_FRAME_BODY_NED,
    "body_offset_ned": mavlink.MAV_FRAME_BODY_OFFSET_NED,
}
STATUSTEXT_LEN = 50


def velocity_type_mask(reversing: bool) -> int:
    """type_mask of a velocity-only set-point: position, acceleration and yaw ignored.

    ArduPilot Rover drops a set-point whose acceleration bits are not all set. With yaw *and*
    yaw_rate ignored it steers to the velocity's direction, so a negative body vx turns the
    rover around; ``reversing=True`` un-ignores yaw_rate (sent as 0) so that it backs up.
    """
    mask = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW
    return mask if reversing else mask | IGNORE_YAW_RATE


@dataclass(frozen=True)
class SetpointMask:
    """Which groups of a SET_POSITION_TARGET_LOCAL_NED are *used* (not ignored)."""

    position: bool
    velocity: bool
    acceleration: bool
    yaw: bool
    yaw_rate: bool


def decode_type_mask(mask: int) -> SetpointMask:
    """Split a type_mask into used groups; a group counts as used if any of its bits is clear."""
    return SetpointMask(
        position=mask & IGNORE_POSITION != IGNORE_POSITION,
        velocity=mask & IGNORE_VELOCITY != IGNORE_VELOCITY,
        acceleration=mask & IGNORE_ACCELERATION != IGNORE_ACCELERATION,
        yaw=not mask & IGNORE_YAW,
        yaw_rate=not mask & IGNORE_YAW_RATE,
    )


def setpoint_message(
    target_system: int,
    target_component: int,
    time_boot_ms: int,
    speed: float,
    *,
    reversing: bool = True,
    frame: int = mavlink.MAV_FRAME_BODY_NED,
    stop_speed: float = 0.0,
) -> mavlink.MAVLink_set_position_target_local_ned_message:
    """The kinematic command v_d [m/s] along the body x axis (vy = vz = 0, yaw_rate = 0).

    Without ``reversing`` a negative speed would turn the rover around (see
    :func:`velocity_type_mask`), so it is sent as 0 instead, and so is any speed below
    ``stop_speed``: ArduPilot Rover runs a positive target through its speed PID
    (``AR_AttitudeControl::get_throttle_out_speed``, which may drive the rover backwards while
    it brakes: measured -0.08 m/s for 1.3 s on SITL), but a zero one through
    ``get_throttle_out_stop`` (brakes to ``ATC_STOP_SPEED``, then cuts the motor: never
    reverses).
    """
    if not math.isfinite(speed):
        raise ValueError(f"speed must be finite, got {speed!r}")
    if not reversing and speed < max(stop_speed, 0.0):
        speed = 0.0
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        frame,
        velocity_type_mask(reversing),
        0.0,
        0.0,
        0.0,
        speed,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )


V2V_MESSAGE = "LOCAL_POSITION_NED_COV"  # the vehicle-state broadcast of the V2V link
_NO_COVARIANCE = [math.nan] + [0.0] * 44  # "first element NaN if unknown"


def v2v_message(
    stamp_us: int, position: float, speed: float, accel: float
) -> mavlink.MAVLink_local_position_ned_cov_message:
    """A vehicle's longitudinal state for V2V: ``LOCAL_POSITION_NED_COV`` (id 64) with x the
    position along the track, vx the signed speed, ax the acceleration (NaN: unknown), and
    ``time_usec`` the time it is valid at. It is a broadcast (no target), so ArduPilot's and
    PX4's MAVLink routing forward it to every other link, with its source ids, unchanged."""
    return mavlink.MAVLink_local_position_ned_cov_message(
        max(0, int(stamp_us)),
        mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
        position,
        0.0,
        0.0,
        speed,
        0.0,
        0.0,
        accel,
        0.0,
        0.0,
        _NO_COVARIANCE,
    )


DISTANCE_MESSAGE = "DEBUG_VECT"  # the distance-error broadcast of the V2V link ...
DISTANCE_NAME = "PPC_DIST"  # ... told from other debug vectors by its name
FLOAT32_MAX = 3.4028234663852886e38


def distance_message(stamp_us: int, distance: float) -> mavlink.MAVLink_debug_vect_message:
    """A vehicle's distance error to the leader for V2V (``Cooperation.leader_distance``):
    ``DEBUG_VECT`` (id 250) named :data:`DISTANCE_NAME` with x the distance error [m], y = z =
    NaN (unused), and ``time_usec`` the time it is valid at, in the time base of
    :func:`v2v_message`. A broadcast (no target) like the state, so routers forward it alike.
    ValueError unless ``distance`` is finite and fits the float32 field."""
    if not (math.isfinite(distance) and abs(distance) <= FLOAT32_MAX):
        raise ValueError(f"distance error must be a finite float32, got {distance!r}")
    return mavlink.MAVLink_debug_vect_message(
        DISTANCE_NAME.encode("ascii"), max(0, int(stamp_us)), distance, math.nan, math.nan
    )


def received_distance(msg: mavlink.MAVLink_debug_vect_message) -> float | None:
    """The distance error a ``DEBUG_VECT`` carries [m]: None when it is another debug vector
    (another name), else x as received (the controller rejects a non-finite one)."""
    if msg.name != DISTANCE_NAME:
        return None
    return msg.x


def range_m(current_cm: int, min_cm: int, max_cm: int, signal_quality: int = 0) -> float:
    """A DISTANCE_SENSOR reading in metres, or NaN when the sensor says it is not valid.

    Invalid: ``current_distance`` is UINT16_MAX (unknown) or outside ``[min, max]_distance``,
    the sensor's own range is empty, or ``signal_quality`` is 1 (invalid).
    """
    if signal_quality == SIGNAL_INVALID or current_cm == UNKNOWN_DISTANCE:
        return math.nan
    if not 0 <= min_cm < max_cm or not min_cm <= current_cm <= max_cm:
        return math.nan
    return current_cm / 100.0


def forward_speed(vx: float, vy: float, yaw: float) -> float:
    """Signed speed along the heading: the NED ground velocity projected on ATTITUDE.yaw.

    NaN when an input is not finite. (VFR_HUD.groundspeed is unsigned: it cannot tell a
    rover backing up from one driving forward.)
    """
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(yaw)):
        return math.nan
    return vx * math.cos(yaw) + vy * math.sin(yaw)


def is_guided(autopilot: int, custom_mode: int) -> bool:
    """True when an autopilot HEARTBEAT says it takes external set-points.

    ArduPilot: custom_mode == GUIDED (15); PX4: main mode (bits 16..23) == OFFBOARD (6).
    """
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return (custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD
    return custom_mode == GUIDED


def mode_name(autopilot: int, custom_mode: int) -> str:
    """Human-readable mode for logs."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        main = (custom_mode >> 16) & 0xFF
        return "OFFBOARD" if main == PX4_MAIN_MODE_OFFBOARD else f"PX4 main mode {main}"
    for name, number in ROVER_MODES.items():
        if number == custom_mode:
            return name
    return f"mode {custom_mode}"


def set_mode_params(custom_mode: int) -> tuple[float, float, float]:
    """param1..3 of ``MAV_CMD_DO_SET_MODE``: ArduPilot takes the custom_mode in param2, PX4 its
    main and sub mode in param2 and param3 (a custom_mode >= 2**16 is PX4's)."""
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if custom_mode >= 1 << 16:
        return flag, float((custom_mode >> 16) & 0xFF), float((custom_mode >> 24) & 0xFF)
    return flag, float(custom_mode), 0.0


def mode_reached(autopilot: int, current: int | None, wanted: int) -> bool:
    """True when HEARTBEAT.custom_mode ``current`` is the mode ``wanted`` (PX4: its main mode)."""
    if current is None:
        return False
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return (current >> 16) & 0xFF == (wanted >> 16) & 0xFF
    return current == wanted


def parse_mode(text: str) -> int:
    """A Rover mode given by name (``GUIDED``) or number (``15``), or PX4's ``OFFBOARD``."""
    key = text.strip().upper()
    if key == "OFFBOARD":
        return PX4_OFFBOARD
    if key in ROVER_MODES:
        return ROVER_MODES[key]
    if key.isdigit() and int(key) in ROVER_MODES.values():
        return int(key)
    raise ValueError(f"unknown mode {text!r} (Rover: {', '.join(ROVER_MODES)}; PX4: OFFBOARD)")


def parse_orientation(text: str) -> int:
    """A MAV_SENSOR_ORIENTATION by number (``4``) or name (``YAW_180``, ``PITCH_180``)."""
    names = {
        number: entry.name
        for number, entry in mavlink.enums["MAV_SENSOR_ORIENTATION"].items()
        if not entry.name.endswith("_ENUM_END")
    }
    key = text.strip().upper()
    if key.isdigit() and int(key) in names:
        return int(key)
    prefixed = key if key.startswith("MAV_SENSOR_ROTATION_") else f"MAV_SENSOR_ROTATION_{key}"
    for number, name in names.items():
        if name == prefixed:
            return number
    raise ValueError(f"unknown MAV_SENSOR_ORIENTATION {text!r} (e.g. 0, 4 = YAW_180, 12)")


def statustext_message(severity: int, text: str) -> mavlink.MAVLink_statustext_message:
    """A STATUSTEXT, ASCII, cut to the 50 characters the field holds."""
    data = text.encode("ascii", "replace")[:STATUSTEXT_LEN]
    return mavlink.MAVLink_statustext_message(severity, data, 0, 0)


def load_signing_key(path: str | Path | None = None, env: str | None = None) -> bytes | None:
    """The 32-byte MAVLink 2 signing key from a file or an environment variable, else None.

    The text is either 64 hex digits (the key itself) or a passphrase, hashed with SHA-256 as
    MAVProxy's ``signing setup PASSPHRASE`` and Mission Planner do. Raises ValueError when the
    named source is missing or empty.
    """
    if path is not None:
        try:
            text = Path(path).read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise ValueError(f"cannot read signing key file {path}: {exc.strerror}") from None
        where = f"signing key file {path}"
    elif env is not None:
        text = os.environ.get(env, "").strip()
        where = f"environment variable {env}"
    else:
        return None
    if not text:
        raise ValueError(f"{where} is empty or unset")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


def add_signing_arguments(parser: argparse.ArgumentParser) -> None:
    """``--signing-key-file`` / ``--signing-key-env`` (the node and the plant share them)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--signing-key-file", help="MAVLink 2 signing: 64 hex digits or passphrase")
    group.add_argument("--signing-key-env", help="... or the environment variable holding it")


def signing_key_from(args: argparse.Namespace) -> bytes | None:
    """The key named by ``--signing-key-file`` / ``--signing-key-env`` (ConfigError if bad)."""
    try:
        return load_signing_key(args.signing_key_file, args.signing_key_env)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


MAX_LOCKSTEP_RATE_HZ = 1000.0  # the lock-step sync is SYSTEM_TIME.time_boot_ms: 1 ms steps


def check_lockstep_rate(config) -> None:
    """ConfigError unless ``rate_hz`` fits the millisecond sync of the MAVLink lock-step."""
    if config.rate_hz > MAX_LOCKSTEP_RATE_HZ:
        raise ConfigError(
            f"{config.source}: platoon.rate_hz = {config.rate_hz:g}: MAVLink lock-step syncs on "
            f"time_boot_ms (1 ms), so it runs at most {MAX_LOCKSTEP_RATE_HZ:g} Hz"
        )
