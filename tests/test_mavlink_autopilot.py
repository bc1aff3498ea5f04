"""The emulated ArduPilot Rover GUIDED behaviour (bridges.mavlink.autopilot), without sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.autopilot import RoverAutopilot, RoverParams
from bridges.mavlink.protocol import GUIDED, HOLD, IGNORE_ACCELERATION, setpoint_message

DT = 0.02


def command(cmd, *params, target=1):
    params = params + (0.0,) * (7 - len(params))
    return mavlink.MAVLink_command_long_message(target, 1, cmd, 0, *params)


def guided_armed(**params) -> RoverAutopilot:
    ap = RoverAutopilot(1, RoverParams(**params))
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), 0.0)
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert ap.guided and ap.armed
    return ap


def drive(ap: RoverAutopilot, t0: float, seconds: float) -> list[float]:
    return [ap.update(t0 + k * DT, DT) for k in range(round(seconds / DT))]


def test_commands_are_acked():
    ap = RoverAutopilot(1)
    [ack] = ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), 0.0)
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_DO_SET_MODE, 0)
    [ack] = ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99), 0.0)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    [ack] = ap.handle(command(mavlink.MAV_CMD_NAV_TAKEOFF), 0.0)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2), 0.0) == []
    assert not ap.armed
    [ack] = ap.handle(mavlink.MAVLink_set_mode_message(1, 1, HOLD), 0.0)
    assert ap.mode == HOLD and ack.result == 0


def test_message_interval():
    ap = RoverAutopilot(1)
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert ap.intervals[att] == 1.0  # 1 Hz until asked
    [ack] = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000), 0.0)
    assert ack.result == 0 and ap.intervals[att] == pytest.approx(0.02)
    ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1), 0.0)
    assert ap.intervals[att] == math.inf
    ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0), 0.0)
    assert ap.intervals[att] == 1.0
    [ack] = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 20000), 0.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_setpoints_ignored_outside_guided_without_origin_or_for_others():
    ap = RoverAutopilot(1)
    ap.handle(setpoint_message(1, 1, 0, 0.3), 0.0)
    assert (ap.accepted, ap.ignored) == (0, 1)
    no_origin = guided_armed(has_origin=False)
    no_origin.handle(setpoint_message(1, 1, 0, 0.3), 0.0)
    assert no_origin.ignored == 1 and drive(no_origin, 0.0, 0.1)[-1] == 0.0
    other = guided_armed()
    other.handle(setpoint_message(2, 1, 0, 0.3), 0.0)
    assert (other.accepted, other.ignored) == (0, 0)


def test_acceleration_bits_must_be_set():
    ap = guided_armed()
    msg = setpoint_message(1, 1, 0, 0.3)
    msg.type_mask &= ~IGNORE_ACCELERATION
    ap.handle(msg, 0.0)
    assert ap.ignored == 1 and drive(ap, 0.0, 0.1)[-1] == 0.0


def test_disarmed_rover_does_not_move():
    ap = guided_armed()
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0), 0.0)
    ap.handle(setpoint_message(1, 1, 0, 0.3), 0.0)
    assert drive(ap, 0.0, 0.1)[-1] == 0.0


def test_wp_speed_caps_and_three_second_timeout():
    ap = guided_armed(wp_speed=0.4)
    ap.handle(setpoint_message(1, 1, 0, 2.0), 0.0)
    speeds = drive(ap, 0.0, 3.5)
    assert max(speeds) == pytest.approx(0.4)
    assert speeds[round(2.9 / DT)] == pytest.approx(0.4)  # still driving before 3 s
    assert speeds[-1] == 0.0  # stopped about 3 s after the last set-point


def test_yaw_rate_zero_reverses_in_a_straight_line():
    ap = guided_armed()
    ap.handle(setpoint_message(1, 1, 0, -0.2, reversing=True), 0.0)
    speeds = drive(ap, 0.0, 1.0)
    assert all(s == pytest.approx(-0.2) for s in speeds)
    assert ap.heading == 0.0


def test_yaw_and_yaw_rate_ignored_turns_around():
    """The ArduPilot pitfall: a velocity-only mask with negative vx makes the rover U-turn."""
    ap = guided_armed()
    msg = setpoint_message(1, 1, 0, 0.2)
    msg.type_mask = 3527  # velocity only, yaw and yaw_rate ignored
    msg.vx = -0.2
    ap.handle(msg, 0.0)
    speeds = drive(ap, 0.0, 2.5)
    assert speeds[0] == 0.0  # pivots first
    assert abs(abs(ap.heading) - math.pi) < 1e-6  # now facing backwards
    assert speeds[-1] == pytest.approx(0.2)  # and drives forward, the other way


def test_leaving_guided_forgets_the_target():
    ap = guided_armed()
    ap.handle(setpoint_message(1, 1, 0, 0.3), 0.0)
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, HOLD), 0.0)
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), 0.0)
    assert drive(ap, 0.0, 0.1)[-1] == 0.0


def test_params_validated():
    with pytest.raises(ValueError, match="wp_speed"):
        RoverParams(wp_speed=0.0)
