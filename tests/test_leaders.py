"""Road leader profiles (ppc_embedded.sim.leaders): their bounds, their YAML, their validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_embedded import ConfigError, load_config
from ppc_embedded.sim.leaders import PROFILES, profile_parameters, road_leader
from ppc_embedded.sim.models import make_leader
from ppc_embedded.sim.scenario import simulation_spec
from tests.conftest import CONFIG

STEP = 0.001


def sampled(leader, end: float = 120.0):
    t = np.arange(0.0, end, STEP)
    v = np.array([leader.speed(x) for x in t])
    a = np.diff(v) / STEP
    return t, v, a


@pytest.mark.parametrize(
    ("profile", "values", "decel", "accel", "final"),
    [
        ("emergency_stop", {}, 6.0, 1.0, 0.0),
        ("hard_brake", {"to_speed": 10.0}, 3.0, 1.0, 10.0),
        ("accelerate", {"accel": 2.0}, 0.0, 2.0, 25.0),
    ],
)
def test_speed_changes_reach_their_bounds_and_targets(profile, values, decel, accel, final):
    p = profile_parameters(profile, values)
    t, v, a = sampled(road_leader(profile, values), 80.0)
    assert v[0] == 0.0 and v[-1] == pytest.approx(final, abs=1e-9)
    assert a.min() == pytest.approx(-decel, abs=0.01) and a.max() == pytest.approx(accel, abs=0.01)
    jerk = np.diff(a) / STEP
    limit = max(p.get("jerk", 0.0), p["ramp_jerk"])
    assert np.abs(jerk).max() <= limit * 1.01  # jerk-limited: a brake builds up
    cruise = (t > p["at"] - 10) & (t < p["at"])
    assert np.allclose(v[cruise], p["speed"])  # settled before the manoeuvre
    assert (v >= 0).all()


def test_the_emergency_stop_stops_from_25_m_s_in_about_4_2_s():
    t, v, _ = sampled(road_leader("emergency_stop", {}), 60.0)
    stopped = t[np.argmax((v == 0.0) & (t > 40.0))]
    assert 40.0 + 25.0 / 6.0 < stopped < 40.0 + 25.0 / 6.0 + 0.31  # + the 0.3 s brake build-up


def test_traffic_wave_oscillates_at_its_frequency_and_amplitude():
    t, v, a = sampled(road_leader("traffic_wave", {"frequency": 0.2, "amplitude": 3.0}), 80.0)
    late = t[1:] > 50.0
    assert v[1:][late].max() == pytest.approx(23.0, abs=1e-3)
    assert v[1:][late].min() == pytest.approx(17.0, abs=1e-3)
    assert np.abs(a[late]).max() == pytest.approx(2 * math.pi * 0.2 * 3.0, rel=1e-3)
    assert abs(a[(t[1:] > 40.0) & (t[1:] < 40.01)]).max() < 0.05  # faded in: no step
    crossings = np.flatnonzero(np.diff(np.sign(v[1:][late] - 20.0)) > 0)
    assert np.diff(t[1:][late][crossings]).mean() == pytest.approx(5.0, abs=0.01)


def test_stop_and_go_stands_and_goes_again_to_the_end():
    p = PROFILES["stop_and_go"]
    t, v, _ = sampled(road_leader("stop_and_go", {}), 200.0)
    standing = v[t > p["at"]] == 0.0
    starts = np.flatnonzero(np.diff(standing.astype(int)) == 1)
    ends = np.flatnonzero(np.diff(standing.astype(int)) == -1)
    assert len(starts) >= 4
    assert np.allclose(
        (ends[: len(starts)] - starts[: len(ends)]) * STEP, p["stop_time"], atol=0.01
    )
    assert v.max() == pytest.approx(p["speed"])


@pytest.mark.parametrize(
    ("profile", "values", "key", "reason"),
    [
        ("emergency_stop", {"decel": 0}, "decel", "must be > 0"),
        ("emergency_stop", {"speed": -1}, "speed", "must be >= 0"),
        ("emergency_stop", {"to_speed": 5}, "to_speed", "unknown key"),
        ("hard_brake", {"to_speed": 30}, "to_speed", "must be below speed"),
        ("accelerate", {"to_speed": 1}, "to_speed", "must be above speed"),
        ("traffic_wave", {"amplitude": 25}, "amplitude", "must be <= speed"),
        ("traffic_wave", {"frequency": "fast"}, "frequency", "finite number"),
        ("stop_and_go", {"stop_time": math.nan}, "stop_time", "finite number"),
        ("emergency_stop", {"at": 10.0}, "at", "must be >= 27"),
    ],
)
def test_bad_parameters_are_config_errors_naming_the_key(profile, values, key, reason):
    config = load_config(CONFIG / "large_pf_100hz.yaml")
    leader = {"profile": profile, **values}
    with pytest.raises(ConfigError) as error:
        simulation_spec(config.replace("simulation", leader=leader))
    message = str(error.value)
    assert f"simulation.leader.{key}: " in message and reason in message, message


def test_a_road_profile_in_the_yaml_is_the_simulators_leader():
    config = load_config(CONFIG / "large_pf_100hz.yaml")
    spec = simulation_spec(config.replace("simulation", leader={"profile": "emergency_stop"}))
    assert spec.leader.profile == "emergency_stop"
    leader = make_leader(spec.leader)
    assert leader.speed(30.0) == 25.0 and leader.speed(50.0) == 0.0
    with pytest.raises(ConfigError, match=r"leader\.profile: must be one of"):
        simulation_spec(config.replace("simulation", leader={"profile": "brake"}))


@settings(max_examples=60, deadline=None)
@given(
    decel=st.floats(0.5, 10.0),
    jerk=st.floats(0.5, 50.0),
    speed=st.floats(1.0, 35.0),
    to_speed=st.floats(0.0, 1.0),
)
def test_any_brake_keeps_its_bounds(decel, jerk, speed, to_speed):
    values = {"decel": decel, "jerk": jerk, "speed": speed, "to_speed": to_speed * speed * 0.99}
    leader = road_leader("hard_brake", {**values, "at": 60.0})
    t = np.arange(59.0, 60.0 + speed / decel + decel / jerk + 2.0, 0.005)
    v = np.array([leader.speed(x) for x in t])
    a = np.diff(v) / 0.005
    assert a.min() >= -decel * 1.001 and a.max() <= 1e-9
    assert v[-1] == pytest.approx(values["to_speed"], abs=1e-9)
