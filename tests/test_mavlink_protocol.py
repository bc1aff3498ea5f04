"""Pure rules of the MAVLink bridge: DISTANCE_SENSOR, signed speed, type_mask, modes, keys."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink import protocol as p

uint16 = st.integers(0, 65535)
finite = st.floats(-1e3, 1e3, allow_nan=False)


# --- DISTANCE_SENSOR -------------------------------------------------------------------------
def test_range_in_metres():
    assert p.range_m(20, 5, 65) == pytest.approx(0.20)
    assert p.range_m(5, 5, 65) == pytest.approx(0.05)
    assert p.range_m(65, 5, 65) == pytest.approx(0.65)


@pytest.mark.parametrize(
    ("current", "low", "high", "quality"),
    [
        (4, 5, 65, 0),  # below min_distance
        (66, 5, 65, 0),  # above max_distance
        (65535, 5, 65535, 0),  # UINT16_MAX: unknown
        (20, 65, 5, 0),  # the sensor's own range is empty
        (20, 5, 65, 1),  # signal_quality 1: invalid
    ],
)
def test_range_invalid_is_nan(current, low, high, quality):
    assert math.isnan(p.range_m(current, low, high, quality))


@given(uint16, uint16, uint16, st.integers(0, 100))
def test_range_is_nan_or_inside_the_sensor_range(current, low, high, quality):
    value = p.range_m(current, low, high, quality)
    if math.isnan(value):
        assert not (low <= current <= high and low < high) or current == 65535 or quality == 1
    else:
        assert low / 100 <= value <= high / 100
        assert value == current / 100


# --- signed speed --------------------------------------------------------------------------------
def test_forward_speed_sign_follows_heading():
    assert p.forward_speed(0.3, 0.0, 0.0) == pytest.approx(0.3)
    assert p.forward_speed(-0.3, 0.0, 0.0) == pytest.approx(-0.3)  # backing up, facing north
    assert p.forward_speed(0.3, 0.0, math.pi) == pytest.approx(-0.3)  # facing south
    assert p.forward_speed(0.0, 0.2, math.pi / 2) == pytest.approx(0.2)  # facing east


@given(finite, finite, st.floats(-10, 10, allow_nan=False))
def test_forward_speed_bounded_by_ground_speed(vx, vy, yaw):
    assert abs(p.forward_speed(vx, vy, yaw)) <= math.hypot(vx, vy) * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_forward_speed_nan_on_non_finite(bad):
    assert math.isnan(p.forward_speed(bad, 0.0, 0.0))
    assert math.isnan(p.forward_speed(0.1, 0.0, bad))


# --- type_mask and set-point ---------------------------------------------------------------------
def test_type_mask_values():
    # position (1|2|4), acceleration (64|128|256) and yaw (1024) ignored; yaw_rate used
    assert p.velocity_type_mask(reversing=True) == 0b0000_0101_1100_0111 == 1479
    assert p.velocity_type_mask(reversing=False) == 1479 | 2048 == 3527


@pytest.mark.parametrize("reversing", [True, False])
def test_type_mask_uses_velocity_only(reversing):
    used = p.decode_type_mask(p.velocity_type_mask(reversing))
    assert used.velocity and not used.position and not used.acceleration and not used.yaw
    assert used.yaw_rate is reversing


@given(st.integers(0, 0xFFFF))
def test_decode_type_mask_groups(mask):
    used = p.decode_type_mask(mask)
    assert used.position == (mask & 0b111 != 0b111)
    assert used.velocity == (mask & 0b111000 != 0b111000)
    assert used.acceleration == (mask & 0b111000000 != 0b111000000)
    assert used.yaw == (not mask & 1024)
    assert used.yaw_rate == (not mask & 2048)


def _roundtrip(msg):
    data = msg.pack(mavlink.MAVLink(None, 1, 191))
    return mavlink.MAVLink(None).parse_char(data)


@given(st.floats(-0.5, 0.5, allow_nan=False), st.integers(0, 2**32 - 1))
def test_setpoint_roundtrip(speed, ms):
    msg = _roundtrip(p.setpoint_message(3, 1, ms, speed))
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (msg.target_system, msg.target_component, msg.time_boot_ms) == (3, 1, ms)
    assert msg.coordinate_frame == mavlink.MAV_FRAME_BODY_NED
    assert msg.type_mask == 1479
    assert msg.vx == pytest.approx(speed, abs=1e-6)
    assert (msg.vy, msg.vz, msg.yaw_rate) == (0.0, 0.0, 0.0)


def test_setpoint_without_reversing_never_goes_negative():
    msg = _roundtrip(p.setpoint_message(1, 1, 0, -0.2, reversing=False))
    assert msg.vx == 0.0 and msg.type_mask == 3527


@pytest.mark.parametrize(
    ("speed", "reversing", "sent"),
    [
        (0.05, False, 0.0),  # below the stop speed: ArduPilot's stop path, not its speed PID
        (0.1, False, 0.1),
        (0.3, False, 0.3),
        (0.05, True, 0.05),  # reversing: the signed speed as it is
        (-0.05, True, -0.05),
    ],
)
def test_setpoint_below_the_stop_speed_is_a_stop_without_reversing(speed, reversing, sent):
    msg = _roundtrip(p.setpoint_message(1, 1, 0, speed, reversing=reversing, stop_speed=0.1))
    assert msg.vx == pytest.approx(sent, abs=1e-7)


def test_setpoint_frame_and_non_finite():
    msg = p.setpoint_message(1, 1, 0, 0.1, frame=mavlink.MAV_FRAME_BODY_OFFSET_NED)
    assert msg.coordinate_frame == mavlink.MAV_FRAME_BODY_OFFSET_NED
    with pytest.raises(ValueError, match="finite"):
        p.setpoint_message(1, 1, 0, math.nan)


# --- modes, orientations, text ------------------------------------------------------------------
def test_is_guided():
    ardupilot, px4 = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4
    assert p.is_guided(ardupilot, 15)
    assert not p.is_guided(ardupilot, 4)
    assert p.is_guided(px4, 6 << 16)
    assert not p.is_guided(px4, 15)
    assert p.mode_name(ardupilot, 4) == "HOLD"
    assert p.mode_name(px4, 6 << 16) == "OFFBOARD"


def test_parse_mode():
    assert p.parse_mode("guided") == 15
    assert p.parse_mode("4") == 4
    assert p.parse_mode("offboard") == p.PX4_OFFBOARD == 6 << 16
    with pytest.raises(ValueError, match="unknown mode"):
        p.parse_mode("LAND")


def test_set_mode_params_and_mode_reached():
    """ArduPilot: custom_mode in param2; PX4: main and sub mode in param2 and param3."""
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert p.set_mode_params(15) == (flag, 15.0, 0.0)
    assert p.set_mode_params(p.PX4_OFFBOARD) == (flag, 6.0, 0.0)
    assert p.set_mode_params(p.PX4_HOLD) == (flag, 4.0, 3.0)
    assert p.px4_custom_mode(4, 3) == p.PX4_HOLD == (4 << 16) | (3 << 24)
    ardupilot, px4 = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4
    assert p.mode_reached(ardupilot, 15, 15) and not p.mode_reached(ardupilot, 4, 15)
    assert not p.mode_reached(ardupilot, None, 15)
    assert p.mode_reached(px4, p.PX4_OFFBOARD | 1 << 24, p.PX4_OFFBOARD)  # sub mode ignored
    assert not p.mode_reached(px4, p.PX4_HOLD, p.PX4_OFFBOARD)


@given(
    st.integers(0, 2**63 - 1),
    finite,
    st.floats(-5, 5, allow_nan=False),
    st.one_of(st.floats(-20, 20, allow_nan=False), st.just(math.nan)),
)
def test_v2v_message_roundtrip(stamp_us, position, speed, accel):
    msg = _roundtrip(p.v2v_message(stamp_us, position, speed, accel))
    assert msg.get_type() == p.V2V_MESSAGE and msg.time_usec == stamp_us
    assert msg.x == pytest.approx(position, rel=1e-6, abs=1e-4)
    assert msg.vx == pytest.approx(speed, rel=1e-6, abs=1e-6)
    assert math.isnan(msg.ax) if math.isnan(accel) else msg.ax == pytest.approx(accel, abs=1e-5)
    assert math.isnan(msg.covariance[0])  # "unknown covariance"


# --- V2V distance error (DEBUG_VECT "PPC_DIST") ---------------------------------------------------
@given(st.integers(0, 2**63 - 1), st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_distance_message_roundtrip(stamp_us, distance):
    msg = _roundtrip(p.distance_message(stamp_us, distance))
    assert msg.get_type() == p.DISTANCE_MESSAGE == "DEBUG_VECT" and msg.time_usec == stamp_us
    assert p.received_distance(msg) == distance  # float32 values survive exactly
    assert math.isnan(msg.y) and math.isnan(msg.z)


@given(st.floats(-1.0, 1.0, allow_nan=False))
def test_distance_message_rounds_to_float32(distance):
    received = p.received_distance(_roundtrip(p.distance_message(0, distance)))
    assert received == pytest.approx(distance, rel=1e-7, abs=1e-12)


def test_distance_message_is_a_broadcast_with_the_state_stamp():
    assert "target_system" not in mavlink.MAVLink_debug_vect_message.fieldnames  # routed to all
    assert _roundtrip(p.distance_message(-5, 0.1)).time_usec == 0  # clamped as v2v_message is
    assert _roundtrip(p.v2v_message(-5, 0.0, 0.0, 0.0)).time_usec == 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e39])
def test_distance_message_refuses_what_it_cannot_carry(bad):
    with pytest.raises(ValueError, match="distance error"):
        p.distance_message(0, bad)


@given(
    st.text(st.characters(min_codepoint=32, max_codepoint=126), min_size=1, max_size=10),
    st.floats(width=32),
)
def test_received_distance_only_from_its_name(name, x):
    msg = _roundtrip(mavlink.MAVLink_debug_vect_message(name.encode(), 1, x, 0.0, 0.0))
    value = p.received_distance(msg)
    if name != p.DISTANCE_NAME:
        assert value is None  # someone else's debug vector
    elif math.isnan(x):
        assert math.isnan(value)  # passed on: the controller decides (NaN: nothing given)
    else:
        assert value == x


def test_parse_orientation():
    assert p.parse_orientation("YAW_180") == 4
    assert p.parse_orientation("pitch_180") == 12
    assert p.parse_orientation("MAV_SENSOR_ROTATION_NONE") == 0
    assert p.parse_orientation("25") == 25
    for bad in ("SIDEWAYS", "999"):
        with pytest.raises(ValueError, match="MAV_SENSOR_ORIENTATION"):
            p.parse_orientation(bad)


@given(st.text(max_size=200))
def test_statustext_fits_the_field(text):
    msg = p.statustext_message(mavlink.MAV_SEVERITY_WARNING, text)
    assert len(msg.text) <= 50
    assert _roundtrip(msg).get_type() == "STATUSTEXT"


# --- signing keys -----------------------------------------------------------------------------
def test_signing_key_hex_passphrase_env(tmp_path, monkeypatch):
    hex_file = tmp_path / "key.hex"
    hex_file.write_text("ab" * 32 + "\n")
    assert p.load_signing_key(hex_file) == bytes([0xAB] * 32)
    phrase = tmp_path / "phrase"
    phrase.write_text("correct horse\n")
    assert p.load_signing_key(phrase) == hashlib.sha256(b"correct horse").digest()
    monkeypatch.setenv("PPC_KEY", "correct horse")
    assert p.load_signing_key(env="PPC_KEY") == hashlib.sha256(b"correct horse").digest()
    assert p.load_signing_key() is None


def test_signing_key_missing_or_empty(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="cannot read"):
        p.load_signing_key(tmp_path / "absent")
    (tmp_path / "empty").write_text("  \n")
    with pytest.raises(ValueError, match="empty"):
        p.load_signing_key(tmp_path / "empty")
    monkeypatch.delenv("PPC_NO_KEY", raising=False)
    with pytest.raises(ValueError, match="unset"):
        p.load_signing_key(env="PPC_NO_KEY")


def test_lockstep_rate_is_limited_by_the_millisecond_sync():
    from bridges.mavlink.protocol import check_lockstep_rate
    from ppc_embedded import ConfigError, load_config

    robots = load_config(Path(__file__).resolve().parents[1] / "config" / "ir_robots.yaml")
    check_lockstep_rate(robots)  # 50 Hz
    with pytest.raises(ConfigError, match="time_boot_ms"):
        check_lockstep_rate(robots.replace(rate_hz=2000))
