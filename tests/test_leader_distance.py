"""The relayed distance error to the leader (cooperative.leader_distance_weight): cooperate(), the
odometry that brings it to now, the fallback, the batch path, the channel, and what it does to
a string (E_ss of eq. metric2 invariant to N)."""

import copy
import math

import numpy as np
import pytest

from ppc_embedded import ConfigError, Funnel, Status, VehicleController, load_config, parse_config
from ppc_embedded.controller import ODOMETRY_TICKS, Cooperation
from ppc_embedded.sim.engine import simulate
from tests.conftest import CONFIG, traced_growth

FRONT = Funnel(desired_gap=4.0, m_lower=3.8, m_upper=3.8, rho_inf=0.2, decay=0.1)
LOST = Status.V2V_LOST


def make(beta=1.0, **cooperation):
    values = {
        "leader_speed_weight": 1.0,
        "timeout": 0.5,
        "leader_distance_weight": beta,
        **cooperation,
    }
    return VehicleController(FRONT, kp=2.0, kv=100.0, cooperation=Cooperation(**values))


def relay_config(vehicles: int, **simulation):
    data = copy.deepcopy(dict(load_config(CONFIG / "large_pf_relay_100hz.yaml").raw))
    data["platoon"]["vehicles"] = vehicles
    data["simulation"].update(simulation)
    return parse_config(data, "relay.yaml")


def test_received_distance_error_joins_the_gap_error_and_is_broadcast():
    c = make(0.5)
    c.cooperate(0.0, leader_speed=10.0, predecessor_distance=0.3)
    c.step(0.0, 4.1, None, 10.0)
    # no motion since the stamp: E_{i-1} as received; e_p = gap error + beta E_{i-1}
    assert c.e_p == pytest.approx(0.1 + 0.5 * 0.3, abs=1e-12)
    assert c.distance_error == pytest.approx(0.1 + 0.3, abs=1e-12)  # E_i, for the follower
    assert not c.status & LOST


def test_a_bad_first_sample_does_not_poison_the_odometry():
    """Regression (found by the property test with cooperation, issue 19): when the first tick
    was a safe command (a dropped gap), the odometry's first step took the gap change from NaN
    and every output after it was NaN (at N = 150 with 5 % dropout: 132 NaN commands at 0.01 s)."""
    c = make()
    c.cooperate(0.0, leader_speed=10.0, predecessor_distance=0.3)
    assert c.step(0.0, math.nan, None, 10.0) == 0.0 and c.status & Status.NOT_ENGAGED
    for k in range(1, 5):
        c.cooperate(0.01 * k, leader_speed=10.0)
        assert math.isfinite(c.step(0.01 * k, 4.1, None, 10.0))
        assert math.isfinite(c.distance_error) and not c.status & LOST
    assert c.distance_error == pytest.approx(0.1 + 0.3, abs=1e-12)  # W started at the 2nd tick


def test_odometry_brings_the_received_value_to_now():
    """E_{i-1}(t) = E_{i-1}(t_s) + integral (v_0 - v_i) - (gap(t) - gap(t_s))."""
    c = make()
    dt, v0, v = 0.01, 10.0, 9.0
    gaps = [4.0 + 0.01 * k for k in range(30)]
    for k, gap in enumerate(gaps):
        c.cooperate(k * dt, leader_speed=v0, leader_accel=0.0)
        if k == 20:  # a message stamped at tick 10, arriving late
            c.cooperate(10 * dt, predecessor_distance=0.25)
        c.step(k * dt, gap, None, v)
    moved = (v0 - v) * (29 - 10) * dt - (gaps[29] - gaps[10])
    assert c.distance_error == pytest.approx(gaps[29] - 4.0 + 0.25 + moved, abs=1e-9)


def test_funnel_takes_up_at_most_the_clamp_and_passes_the_rest_on():
    c = make(max_distance_error=0.5)
    c.cooperate(0.0, leader_speed=5.0, predecessor_distance=3.0)
    c.step(0.0, 4.2, None, 5.0)
    assert c.e_p == pytest.approx(0.2 + 0.5)
    assert c.distance_error == pytest.approx(0.2 + 3.0)


def test_bad_distance_values_are_rejected():
    c = make()
    c.cooperate(0.0, leader_speed=5.0, predecessor_distance=0.5)
    c.step(0.0, 4.0, None, 5.0)
    assert c.distance_error == pytest.approx(0.5)
    for stamp, value in ((0.0, math.inf), (math.nan, 0.1), (-1.0, 0.1)):
        before = c.v2v_rejected
        c.cooperate(stamp, predecessor_distance=value)
        assert c.v2v_rejected == before + 1
    c.step(0.01, 4.0, None, 5.0)
    assert c.distance_error == pytest.approx(0.5)  # nothing stored by the rejected calls


def test_distance_error_is_nan_until_a_step_computes_it_and_after_a_safe_command():
    """The bridges send it only when finite: NaN says "nothing computed" (reset, timeout)."""
    c = make()
    assert math.isnan(c.distance_error)
    c.step(0.0, math.nan, None, 5.0)  # not engaged: the safe command
    assert math.isnan(c.distance_error)
    c.step(0.01, 4.1, None, 5.0)
    assert c.distance_error == pytest.approx(0.1)
    c.step(0.5, math.nan, None, 5.0)  # front gap invalid for > input_timeout: safe command
    assert c.status & Status.INPUT_TIMEOUT and math.isnan(c.distance_error)
    c.step(0.51, 4.2, None, 5.0)
    assert c.distance_error == pytest.approx(0.2)
    c.reset()
    assert math.isnan(c.distance_error)


def test_stale_distance_falls_back_and_recovers():
    c = make(fallback="hold")
    c.cooperate(0.0, leader_speed=5.0, predecessor_distance=0.2)
    c.step(0.0, 4.0, None, 5.0)
    assert not c.status & LOST
    for k in range(1, 80):  # the leader keeps talking, the predecessor falls silent
        c.cooperate(0.01 * k, leader_speed=5.0)
        c.step(0.01 * k, 4.0, None, 5.0)
    assert c.status & LOST
    assert c.e_p == 0.0 and c.distance_error == 0.0  # own gap error only, for the followers
    c.cooperate(0.8, predecessor_distance=0.2)
    c.step(0.8, 4.0, None, 5.0)
    assert not c.status & LOST and c.e_p == pytest.approx(0.2)


def test_distance_and_odometry_allocate_nothing():
    """(Their bytecode builds no containers: tests/test_allocation.py.)"""
    c = make()

    def run(t0, ticks):
        for k in range(ticks):
            t = t0 + k * 1e-2
            c.cooperate(t - 0.05, leader_speed=10.0, predecessor_distance=0.1 * math.sin(t))
            c.step(t, 4.0 + 0.2 * math.sin(t), None, 9.5)

    run(0.0, ODOMETRY_TICKS + 10)  # the odometry ring has wrapped
    # warmed while tracing: the ring's entries (and its head's int) are traced objects then
    growth = traced_growth(lambda: run(100.0, 5000), warm=lambda: run(20.0, 5000))
    assert growth <= 0, "memory grows with the ticks"


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (
            {"cooperative": {"leader_speed_weight": 1.0, "leader_distance_weight": 1.5}},
            "must be <= 1",
        ),
        (
            {"cooperative": {"leader_speed_weight": 0.0, "leader_accel_gain": 0.0}},
            "leader_speed_weight > 0",
        ),
        ({"platoon": {"architecture": "bd"}}, "needs architecture: pf"),
        ({"platoon": {"headway": 0.03}, "guards": {"max_speed": 30.0}}, "needs architecture: pf"),
        ({"cooperative": {"leader_speed_weight": 1.0, "max_distance_error": 0}}, "must be > 0"),
    ],
)
def test_config_errors(change, reason):
    data = copy.deepcopy(dict(load_config(CONFIG / "large_pf_relay_100hz.yaml").raw))
    for section, values in change.items():
        data[section] = {**data.get(section, {}), **values}
    with pytest.raises(ConfigError, match=reason):
        parse_config(data, "x.yaml")


def test_accurate_integrator_is_refused():
    with pytest.raises(ConfigError, match=r"simulation\.integrator: accurate cannot relay"):
        simulate(relay_config(3, integrator="accurate", duration=1.0))


@pytest.mark.parametrize(
    "v2v",
    [{"delay": 0.05, "loss": 0.3, "hop_delay": 0.01}, {"lost_after": 4.0, "restored_at": 10.0}],
)
def test_batch_equals_vehicle_controllers_with_delay_loss_and_outage(v2v):
    config = relay_config(6, duration=15.0, v2v=v2v)
    batch = simulate(config, backend="batch", record_hz=100)
    vehicles = simulate(config, backend="vehicles", record_hz=100)
    np.testing.assert_allclose(batch.positions, vehicles.positions, rtol=0, atol=1e-9)
    assert (batch.flags == vehicles.flags).all()


def test_relay_makes_e_ss_invariant_to_n():
    """Without the relay the followers' equal drag biases add up in the errors to the leader
    (E_ss ~ N^2); with it follower i regulates its own distance to the leader."""
    e_ss = {}
    for beta in (0.0, 1.0):
        for n in (5, 40):
            config = relay_config(n, duration=40.0)
            data = copy.deepcopy(dict(config.raw))
            data["cooperative"]["leader_distance_weight"] = beta
            data["gains"]["ki"] = 0.0  # the relay alone (the integral takes the bias over too)
            result = simulate(parse_config(data, "x.yaml"), backend="batch", record_hz=10)
            assert result.metrics.funnel_held.all()
            e_ss[beta, n] = result.metrics.e_ss
    assert e_ss[0.0, 40] / e_ss[0.0, 5] > 5
    assert e_ss[1.0, 40] / e_ss[1.0, 5] < 1.5


def test_kinematic_mode_uses_the_speed_input_and_loses_the_distance_without_it():
    values = {"leader_speed_weight": 1.0, "timeout": 0.5, "leader_distance_weight": 1.0}
    c = VehicleController(
        FRONT, kp=2.0, mode="kinematic", input_timeout=0.05, cooperation=Cooperation(**values)
    )
    for k in range(20):
        c.cooperate(0.01 * k, leader_speed=5.0, predecessor_distance=0.2)
        c.step(0.01 * k, 4.0, None, 5.0)
    assert not c.status & LOST and c.e_p == pytest.approx(0.2)
    for k in range(20, 40):  # the speed input stops: held for input_timeout, then lost
        c.cooperate(0.01 * k, leader_speed=5.0, predecessor_distance=0.2)
        c.step(0.01 * k, 4.0, None, None)
        assert bool(c.status & LOST) == (k >= 25)  # last speed at 0.19 s
    assert c.e_p == 0.0 and math.isfinite(c.v_d)
