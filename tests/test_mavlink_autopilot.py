"""The emulated ArduPilot Rover GUIDED and PX4 OFFBOARD behaviour (bridges.mavlink.autopilot),
without sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.autopilot import INITIALISING, Px4Autopilot, RoverAutopilot, RoverParams
from bridges.mavlink.protocol import (
    GUIDED,
    HOLD,
    IGNORE_ACCELERATION,
    PX4_HOLD,
    PX4_OFFBOARD,
    set_mode_params,
    setpoint_message,
)

DT = 0.02
READY = {"init_time": 0.0, "position_time": 0.0}  # an autopilot past its start-up period
LATE = 20.0  # s after boot: past the default start-up period


def command(cmd, *params, target=1):
    params = params + (0.0,) * (7 - len(params))
    return mavlink.MAVLink_command_long_message(target, 1, cmd, 0, *params)


def guided_armed(**params) -> RoverAutopilot:
    ap = RoverAutopilot(1, RoverParams(**{**READY, **params}))
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), 0.0)
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert ap.guided and ap.armed
    return ap


def drive(ap: RoverAutopilot, t0: float, seconds: float) -> list[float]:
    return [ap.update(t0 + k * DT, DT) for k in range(round(seconds / DT))]


def test_commands_are_acked():
    ap = RoverAutopilot(1)
    [ack] = ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), LATE)
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_DO_SET_MODE, 0)
    [ack] = ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99), LATE)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    [ack] = ap.handle(command(mavlink.MAV_CMD_NAV_TAKEOFF), LATE)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2), LATE) == []
    assert not ap.armed
    [ack] = ap.handle(mavlink.MAVLink_set_mode_message(1, 1, HOLD), LATE)
    assert ap.mode == HOLD and ack.result == 0


def test_startup_revert_as_measured_on_sitl():
    """ArduPilot Rover 4.7 SITL at power-up (tests/data/sitl/, fast-start.parm): GUIDED asked
    while INITIALISING is ACCEPTED and shown, "Flight mode change failed" follows and the mode
    is MANUAL when the initialisation ends; the RC mode switch then sets MANUAL once more."""
    ap = RoverAutopilot(1)
    p = ap.params
    assert ap.custom_mode == INITIALISING and ap.poll(0.0) == []
    guided = command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    [ack] = ap.handle(guided, 0.02)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ap.custom_mode == GUIDED
    assert ap.mode_changed
    arm = command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    text, ack = ap.handle(arm, 0.3)
    assert ack.result == mavlink.MAV_RESULT_FAILED and text.text == "Arm: System not initialised"
    assert ap.poll(p.init_text_time - 0.01) == []
    [text] = ap.poll(p.init_text_time)
    assert text.text == "Flight mode change failed" and ap.custom_mode == GUIDED  # still shown
    assert ap.poll(p.init_time) == [] and ap.custom_mode == 0  # MANUAL, no text
    [ack] = ap.handle(guided, p.init_time + 0.2)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ap.guided
    ap.mode_changed = False
    ap.poll(p.init_time + p.mode_switch_delay)  # the RC mode switch (MODE1 = MANUAL)
    assert ap.mode == 0 and ap.mode_changed
    [ack] = ap.handle(guided, p.init_time + p.mode_switch_delay + 0.1)
    [ack] = ap.handle(arm, 2.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ap.guided and ap.armed
    for k in range(100):  # held from now on
        ap.poll(2.0 + 0.02 * k)
    assert ap.guided and ap.armed


def test_startup_without_a_position_yet():
    """EKF3 (no fast-start.parm): after the initialisation, disarmed GUIDED is accepted
    (ArduPilot skips the checks when disarmed), arming is refused until the position, and
    armed GUIDED is refused without one."""
    ap = RoverAutopilot(1, RoverParams(position_time=41.0))
    ap.poll(2.0)
    guided = command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    assert ap.handle(guided, 2.0)[-1].result == mavlink.MAV_RESULT_ACCEPTED and ap.guided
    arm = command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    text, ack = ap.handle(arm, 40.9)
    assert ack.result == mavlink.MAV_RESULT_FAILED and text.text.startswith("Arm: AHRS")
    assert ap.handle(arm, 41.0)[-1].result == mavlink.MAV_RESULT_ACCEPTED and ap.armed
    lost = RoverAutopilot(1, RoverParams(**READY))
    lost.handle(arm, 0.0)
    lost.params = RoverParams(position_time=math.inf)  # armed, the EKF lost its position
    text, ack = lost.handle(guided, 5.0)
    assert ack.result == mavlink.MAV_RESULT_FAILED and text.text == "Flight mode change failed"
    assert not lost.guided and lost.denied == 1
    text, ack = lost.handle(mavlink.MAVLink_set_mode_message(1, 1, GUIDED), 5.0)  # SET_MODE too
    assert ack.result == mavlink.MAV_RESULT_FAILED


def test_an_autopilot_past_its_startup_keeps_its_mode():
    """init_time 0: booted long ago, so no revert and no RC switch event."""
    ap = RoverAutopilot(1, RoverParams(**READY))
    ap.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED), 0.0)
    for k in range(200):
        assert ap.poll(0.02 * k) == []
    assert ap.guided and ap.custom_mode == GUIDED


def test_message_interval():
    ap = RoverAutopilot(1)
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert ap.intervals == {
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 1.0,  # SRx_EXTRA1
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,  # SRx_POSITION
        mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 1.0,  # SRx_EXTRA3
    }  # the stock rates until asked
    [ack] = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000), 0.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED and ap.intervals[att] == 1.0  # as SITL
    [ack] = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 50000), 0.0)
    assert ack.result == 0 and ap.intervals[att] == pytest.approx(0.05)
    ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1), 0.0)
    assert ap.intervals[att] == math.inf
    ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0), 0.0)
    assert ap.intervals[att] == 1.0
    [ack] = ap.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 50000), 0.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    fast = RoverAutopilot(1, RoverParams(min_interval=0.02))
    [ack] = fast.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000), 0.0)
    assert ack.result == 0 and fast.intervals[att] == pytest.approx(0.02)


def test_setpoints_ignored_outside_guided_without_position_or_for_others():
    ap = RoverAutopilot(1)
    ap.handle(setpoint_message(1, 1, 0, 0.3), LATE)
    assert (ap.accepted, ap.ignored) == (0, 1)
    no_position = guided_armed()
    no_position.params = RoverParams(position_time=math.inf)  # the EKF lost its position
    no_position.handle(setpoint_message(1, 1, 0, 0.3), 0.0)
    assert no_position.ignored == 1 and drive(no_position, 0.0, 0.1)[-1] == 0.0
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
    with pytest.raises(ValueError, match="init_time"):
        RoverParams(init_time=-1.0)
    with pytest.raises(ValueError, match="position_time"):
        RoverParams(position_time=math.nan)
    with pytest.raises(ValueError, match="min_interval"):
        RoverParams(min_interval=0.0)


def px4_mode(mode: int):
    return command(mavlink.MAV_CMD_DO_SET_MODE, *set_mode_params(mode))


def stream(ap: RoverAutopilot, t0: float, seconds: float, period: float = 0.05) -> float:
    """Set-points addressed to ``ap`` every ``period`` s; returns the time after the last."""
    n = round(seconds / period)
    for k in range(n):
        ap.handle(setpoint_message(1, 1, 0, 0.3), t0 + k * period)
        ap.update(t0 + k * period, period)
    return t0 + n * period


def test_px4_offboard_needs_a_setpoint_stream_first_and_leaves_when_it_stops():
    ap = Px4Autopilot(1, RoverParams(**READY))
    ap.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert ap.autopilot_type == mavlink.MAV_AUTOPILOT_PX4 and ap.custom_mode == 1 << 16
    _, ack = ap.handle(px4_mode(PX4_OFFBOARD), 0.0)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and not ap.guided
    t = stream(ap, 0.0, 0.9)  # 20 Hz, but for less than offboard_warmup = 1 s
    assert ap.handle(px4_mode(PX4_OFFBOARD), t)[-1].result != mavlink.MAV_RESULT_ACCEPTED
    t = stream(ap, t, 0.2)
    [ack] = ap.handle(px4_mode(PX4_OFFBOARD), t)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ap.guided
    t = stream(ap, t, 1.0)
    assert ap.guided and ap.accepted > 0
    assert ap.update(t + 0.9, DT) > 0  # still driving 0.9 s after the last set-point
    ap.update(t + 1.0, DT)
    assert ap.mode == PX4_HOLD and not ap.guided  # offboard loss: HOLD
    assert ap.update(t + 1.1, DT) == 0.0


def test_px4_offboard_refused_below_2_hz():
    ap = Px4Autopilot(1, RoverParams(**READY))
    t = stream(ap, 0.0, 5.0, period=0.6)
    assert ap.handle(px4_mode(PX4_OFFBOARD), t - 0.6)[-1].result != mavlink.MAV_RESULT_ACCEPTED
