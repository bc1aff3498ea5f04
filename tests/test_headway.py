"""Constant time-headway spacing inside the funnels (``platoon.headway``, docs/headway.md)."""

import math

import numpy as np
import pytest

from ppc_embedded import ConfigError, parse_config
from ppc_embedded.controller import Funnel, VehicleController
from ppc_embedded.law import funnel_bounds, funnel_term, performance, spacing_error
from ppc_embedded.sim.batch import BatchController
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.metrics import Tracker


def document(headway=0.1, vehicles=3, cooperative=None, **platoon):
    data = {
        "platoon": {
            "vehicles": vehicles,
            "architecture": "pf",
            "mode": "dynamic",
            "rate_hz": 100,
            "desired_gap": 4.0,
            "collision_gap": 0.2,
            "connectivity_gap": 7.8,
            "headway": headway,
            **platoon,
        },
        "funnel": {"rho_inf": 0.5, "decay": 0.3},
        "gains": {"kp": 2.0, "kv": 5000.0},
        "guards": {"max_speed": 30.0},
    }
    if cooperative is not None:
        data["cooperative"] = cooperative
    return data


def test_spacing_error_by_hand():
    assert spacing_error(6.0, 4.0, 0.1, 15.0) == pytest.approx(0.5)  # 6 - (4 + 0.1 * 15)
    assert spacing_error(6.0, 4.0, 0.1, -3.0) == pytest.approx(2.3)  # reversing: 4 - 0.3
    assert spacing_error(6.0, 4.0, 0.0, 15.0) == 6.0 - 4.0
    got = spacing_error(np.array([6.0, 6.0]), 4.0, 0.1, np.array([15.0, -3.0]))
    np.testing.assert_allclose(got, [0.5, 2.3])


def test_funnel_bounds_with_headway_by_hand():
    m_lower, m_upper = funnel_bounds(4.0, 0.2, 7.8, 0.1, 30.0)
    assert m_lower == pytest.approx(0.8)  # binding at -30 m/s: gap > 4 - 3 - 0.8 = Delta_col
    assert m_upper == pytest.approx(0.8)  # binding at 30 m/s: gap < 4 + 3 + 0.8 = Delta_con
    assert funnel_bounds(4.0, 0.2, 7.8) == (4.0 - 0.2, 7.8 - 4.0)  # the paper's, unchanged


def test_config_headway_sets_bounds_from_the_speed_guard():
    config = parse_config(document(headway=0.1))
    assert config.headway == 0.1
    f = config.funnel(1)
    assert (f.headway, f.m_lower) == (0.1, pytest.approx(0.8))
    assert f.m_upper == pytest.approx(0.8)
    # every admitted speed keeps the funnel at rho = 1 inside (Delta_col, Delta_con)
    for v in (-30.0, 0.0, 10.0, 30.0):
        low = f.desired_gap + 0.1 * v - f.m_lower
        high = f.desired_gap + 0.1 * v + f.m_upper
        assert low >= 0.2 - 1e-12 and high <= 7.8 + 1e-12
    assert f.contains(4.5, 0.0, 0.0) and not f.contains(4.9, 0.0, 0.0)  # e = 0.9 > m_upper
    assert f.contains(3.5, 0.0, 0.0) and not f.contains(3.1, 0.0, 0.0)  # e = -0.9 < -m_lower
    assert f.contains(7.5, 0.0, 30.0) and not f.contains(7.9, 0.0, 30.0)


def test_headway_defaults_to_the_papers_constant_spacing():
    data = document()
    del data["platoon"]["headway"]
    config = parse_config(data)
    assert config.headway == 0.0 and config.funnel(1).headway == 0.0
    assert config.funnel(1).m_upper == 7.8 - 4.0


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"headway": -0.1}, "platoon.headway: must be >= 0"),
        ({"headway": math.nan}, "platoon.headway: must be finite"),
        ({"headway": math.inf}, "platoon.headway: must be finite"),
        ({"headway": "1s"}, "platoon.headway: must be a number"),
        ({"headway": 0.2}, "platoon.headway: platoon.desired_gap -+ headway * guards.max_speed"),
        ({"headway": 0.1, "architecture": "bd"}, "platoon.headway: a time headway needs"),
        ({"headway": 0.1, "mode": "kinematic"}, "platoon.headway: a time headway needs"),
    ],
)
def test_bad_headway_is_a_config_error(changes, message):
    with pytest.raises(ConfigError, match=message.replace("+", r"\+").replace("*", r"\*")):
        parse_config(document(**changes), "x.yaml")


def test_headway_too_large_for_a_vehicle_override():
    data = document(headway=0.1)
    data["vehicles"] = {2: {"desired_gap": 5.0}}  # 5 + 0.1 * 30 = 8 > 7.8
    with pytest.raises(ConfigError, match=r"vehicles\.2\.desired_gap"):
        parse_config(data)


def test_m_upper_override_beyond_the_headway_bound_is_rejected():
    data = document(headway=0.1)
    data["funnel"]["m_upper"] = 1.0  # > 0.8 = 7.8 - 4 - 0.1 * 30
    with pytest.raises(ConfigError, match=r"funnel\.m_upper: 1 exceeds 0\.8"):
        parse_config(data)


def test_controller_rejects_headway_without_own_speed():
    funnel = Funnel(4.0, 0.8, 0.8, 0.5, 0.3, headway=0.1)
    with pytest.raises(ValueError, match="time headway needs"):
        VehicleController(funnel, kp=1.0, mode="kinematic")
    with pytest.raises(ValueError, match="headway must be finite"):
        Funnel(4.0, 0.8, 0.8, 0.5, 0.3, headway=-1.0)


def test_controller_step_by_hand():
    config = parse_config(document(headway=0.1))
    c = config.controller(1)
    f = config.funnel(1)
    gap, speed, t = 5.2, 10.0, 0.0
    u = c.step(t, gap, None, speed)
    e_p = gap - (4.0 + 0.1 * speed)
    assert c.e_p == pytest.approx(e_p) and c.e_p == pytest.approx(0.2)
    v_d = 2.0 * funnel_term(e_p, 1.0, f.m_lower, f.m_upper)
    assert c.v_d == pytest.approx(v_d)
    rho_v = config.velocity_funnel.initial(speed - v_d)
    assert u == pytest.approx(-5000.0 * funnel_term((speed - v_d) / rho_v, rho_v, 1.0, 1.0))
    # later tick: the funnel has shrunk, the spacing follows this tick's speed
    c.step(2.0, 5.8, None, 15.0)
    rho = performance(2.0, 1.0, f.floor, f.decay)
    assert c.e_p == pytest.approx(5.8 - 5.5) and c.rho_p == pytest.approx(rho)
    assert c.v_d == pytest.approx(2.0 * funnel_term(0.3 / rho, rho, f.m_lower, f.m_upper))


def test_zero_headway_is_bit_identical_to_constant_spacing():
    with_key = parse_config(document(headway=0.0))
    data = document()
    del data["platoon"]["headway"]
    without = parse_config(data)
    a, b = with_key.controller(1), without.controller(1)
    rng = np.random.default_rng(3)
    for k in range(200):
        gap, speed = float(4.0 + rng.normal(0, 1.0)), float(rng.normal(5, 5))
        assert a.step(0.01 * k, gap, None, speed) == b.step(0.01 * k, gap, None, speed)
        assert a.e_p == gap - 4.0  # the paper's e_p, exactly


def assert_batch_matches_vehicles(config, steps=80, seed=5, v2v=False):
    n = config.vehicles
    batch = BatchController(config)
    vehicles = [config.controller(i) for i in range(1, n + 1)]
    rng = np.random.default_rng(seed)
    desired = np.array([f.desired_gap for f in config.funnels])
    saw = 0
    for k in range(steps):
        t = 0.01 * k
        speeds = rng.normal(8.0, 6.0, n)
        gaps = desired + config.headway * speeds + rng.normal(0, 0.3, n)
        if k % 9 == 0:
            gaps = gaps + rng.normal(0, 3.0, n)  # far outside: clamped
        gaps = np.clip(gaps, 0.0, None)
        if v2v and (k < 30 or k > 60):  # V2V lost in between: the hold fallback
            batch.cooperate(t, leader_speed=10.0, leader_accel=0.1)
            for c in vehicles:
                c.cooperate(t, leader_speed=10.0, leader_accel=0.1)
        out = batch.step(t, gaps, None, speeds)
        expected = [
            c.step(t, float(gaps[i]), None, float(speeds[i])) for i, c in enumerate(vehicles)
        ]
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batch.e_p, [c.e_p for c in vehicles], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(batch.flags, [c.flags for c in vehicles])
        saw |= int(np.bitwise_or.reduce(batch.flags))
    return saw


def test_batch_equals_vehicle_controllers_with_headway():
    data = document(headway=0.1, vehicles=12)
    data["vehicles"] = {i: {"desired_gap": 3.6 + 0.1 * i, "kp": 0.5 + 0.2 * i} for i in (2, 5, 9)}
    data["limits"] = {"output": 3000.0, "rate": 2e5}
    saw = assert_batch_matches_vehicles(parse_config(data))
    assert saw & 1 and saw & 2 and saw & 4  # clamping, saturation and rate limit exercised


def test_batch_equals_vehicle_controllers_with_headway_and_v2v_fallback():
    co = {
        "leader_speed_weight": 1.0,
        "leader_accel_gain": 1000.0,
        "timeout": 0.05,
        "fallback_kp": 5.0,
    }
    config = parse_config(document(headway=0.1, vehicles=6, cooperative=co))
    saw = assert_batch_matches_vehicles(config, steps=100, v2v=True)
    assert saw & 512  # V2V_LOST: the degraded mode (and its recovery) ran


def test_tracker_margin_uses_the_headway_spacing():
    config = parse_config(document(headway=0.1, vehicles=2))
    tracker = Tracker(config, t_s=0.0)
    v = np.array([[20.0, 20.0, 20.0]])
    p = np.array([[0.0, -6.0, -12.0]])  # gaps 6 = 4 + 0.1 * 20: centred in the funnel
    tracker.update([0.0], 0.01, p, v, np.zeros((1, 2)), np.zeros((1, 2), dtype=np.int64))
    np.testing.assert_allclose(tracker.metrics().position_margin, 1.0)
    np.testing.assert_allclose(tracker.metrics().peak_error, 0.0, atol=1e-12)


def steady_run(headway, leader_csv):
    data = document(headway=headway, vehicles=3)
    data["guards"] = {"max_speed": 12.0}  # M <= 7.8 - 4 - 0.2 * 12 = 1.4 on both sides
    data["funnel"] = {"rho_inf": 1.2, "decay": 0.3, "m_lower": 1.4, "m_upper": 1.4}  # both runs
    data["gains"] = {"kp": 9.0, "kv": 50000.0}
    data["velocity_funnel"] = {"c": 3.5}
    data["simulation"] = {
        "duration": 60.0,
        "leader": {"profile": "csv", "path": str(leader_csv)},
        "initial": {"gaps": 4.5, "speeds": 0.0},  # 0.5 m above d_0: a transient to damp
        "vehicle": {"mass": [1000, 1000], "disturbance_amplitude": [0, 0]},
    }
    result = simulate(parse_config(data), backend="batch", t_s=30.0)
    assert result.metrics.funnel_held.all()
    return result.gaps[-1], result.speeds[-1, 1:], result.metrics.max_abs_output


def test_at_steady_speed_the_gap_opens_by_h_v(tmp_path):
    """Same funnel, same gains: in steady state the headway adds exactly h v to every gap
    (the error e_p settles where it would at constant spacing)."""
    leader = tmp_path / "leader.csv"
    leader.write_text("t,v\n0,0\n20,10\n60,10\n")  # 0 -> 10 m/s in 20 s, then constant
    gaps_0, speeds_0, peak_0 = steady_run(0.0, leader)
    gaps_h, speeds_h, peak_h = steady_run(0.2, leader)
    np.testing.assert_allclose(speeds_0, 10.0, atol=1e-3)
    np.testing.assert_allclose(speeds_h, 10.0, atol=1e-3)
    np.testing.assert_allclose(gaps_h - gaps_0, 0.2 * 10.0, atol=1e-3)
    # and the reason for it: the initial 0.5 m error grows along even 3 identical vehicles at
    # constant spacing (peak force 4.4 kN at the first, 92 kN at the third); with h = 0.2 s not
    assert peak_0[2] > 10 * peak_0[0]
    assert peak_h.max() < 1.5 * peak_h[0]


def test_simulation_result_errors_follow_the_headway():
    data = document(headway=0.1, vehicles=2)
    data["simulation"] = {"duration": 2.0, "leader": {"profile": "constant", "speed": 5.0}}
    result = simulate(parse_config(data), backend="batch", t_s=1.0)
    expected = result.gaps - (4.0 + 0.1 * result.speeds[:, 1:])
    np.testing.assert_allclose(result.e_p, expected, atol=1e-12)
