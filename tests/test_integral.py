"""Integral action on the velocity error (gains.ki, limits.integral; not in the paper): the law,
the per-vehicle controller, the batch path, the config, and what it does for BD."""

import copy
import math

import numpy as np
import pytest

from ppc_embedded import ConfigError, Funnel, VehicleController, load_config, parse_config
from ppc_embedded.law import integrated
from ppc_embedded.sim.engine import simulate
from tests.conftest import CONFIG, traced_growth

FRONT = Funnel(desired_gap=4.0, m_lower=3.8, m_upper=3.8, rho_inf=0.2, decay=0.1)


def make(**kwargs):
    return VehicleController(FRONT, kp=2.0, kv=100.0, output_limit=1e4, **kwargs)


def test_integrated_is_one_euler_step():
    assert integrated(10.0, 0.5, 0.01, 2000.0) == pytest.approx(10.0 - 2000.0 * 0.5 * 0.01)
    np.testing.assert_allclose(integrated(np.zeros(2), np.array([1.0, -1.0]), 0.1, 10.0), [-1, 1])


def test_integral_adds_up_the_velocity_error_and_is_clamped():
    c = make(ki=1000.0, integral_limit=50.0)
    paper = make()
    c.step(0.0, 4.0, None, 1.0)
    paper.step(0.0, 4.0, None, 1.0)
    assert c.integral == 0.0  # the first tick has no dt
    for k in range(1, 4):
        out = c.step(0.01 * k, 4.0, None, 1.0)
        expected = paper.step(0.01 * k, 4.0, None, 1.0)
        assert c.integral == pytest.approx(-1000.0 * c.e_v * 0.01 * k, rel=1e-9)
        assert out == pytest.approx(expected + c.integral, rel=1e-12)
    for k in range(4, 200):
        c.step(0.01 * k, 4.0, None, 1.0)
    assert c.integral == -50.0  # clamped (anti-windup)
    c.reset()
    assert c.integral == 0.0


def test_integral_is_held_while_the_safe_command_is_out():
    c = make(ki=1000.0, input_timeout=0.05)
    for k in range(10):
        c.step(0.01 * k, 4.0, None, 1.0)
    k = 10
    while not c.status & c.status.INPUT_TIMEOUT:  # the speed input is gone: held, then lost
        c.step(0.01 * k, 4.0, None, None)
        k += 1
    held = c.integral
    for j in range(k, k + 20):
        c.step(0.01 * j, 4.0, None, None)
    assert c.output == 0.0 and c.integral == held != 0.0


def test_step_with_integral_allocates_nothing():
    c = make(ki=1000.0, integral_limit=50.0)

    def run(t0, ticks):
        for k in range(ticks):
            t = t0 + k * 1e-2
            c.step(t, 4.0 + 0.2 * math.sin(t), None, 1.0 + math.sin(t))

    run(0.0, 1000)
    assert traced_growth(lambda: run(30.0, 10000), warm=lambda: run(10.0, 1000)) <= 0


@pytest.mark.parametrize(
    ("gains", "limits", "key"),
    [
        ({"ki": -1.0}, {}, "gains.ki"),
        ({"ki": "x"}, {}, "gains.ki"),
        ({"ki": 10.0}, {"integral": 0}, "limits.integral"),
    ],
)
def test_config_errors(gains, limits, key):
    data = copy.deepcopy(dict(load_config(CONFIG / "large_bd_100hz.yaml").raw))
    data["gains"].update(gains)
    data["limits"].update(limits)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse_config(data, "x.yaml")


def test_kinematic_mode_refuses_ki_and_the_limit_defaults_to_the_output_limit():
    data = copy.deepcopy(dict(load_config(CONFIG / "paper_pf_100hz.yaml").raw))
    data["gains"]["ki"] = 100.0
    assert parse_config(data, "x.yaml").integral_limit == parse_config(data).output_limit
    data["platoon"]["mode"] = "kinematic"
    with pytest.raises(ConfigError, match="integral action needs mode: dynamic"):
        parse_config(data, "x.yaml")


def bd_config(ki: float, vehicles: int = 10, duration: float = 45.0):
    data = copy.deepcopy(dict(load_config(CONFIG / "large_bd_100hz.yaml").raw))
    data["gains"]["ki"] = ki
    data["platoon"]["vehicles"] = vehicles
    data["simulation"]["duration"] = duration
    return parse_config(data, "bd.yaml")


def test_batch_equals_vehicle_controllers_with_integral():
    config = bd_config(80000.0, vehicles=5, duration=10.0)
    batch = simulate(config, backend="batch", record_hz=100)
    vehicles = simulate(config, backend="vehicles", record_hz=100)
    np.testing.assert_allclose(batch.positions, vehicles.positions, rtol=0, atol=1e-9)


def test_bd_holds_at_100_hz_only_with_the_integral():
    """Without it each follower's steady correction against drag piles up in the front
    follower's BD term (measured: funnel lost at 39.9 s); with it every funnel holds."""
    without = simulate(bd_config(0.0), backend="batch", record_hz=10).metrics
    with_ki = simulate(bd_config(80000.0), backend="batch", record_hz=10).metrics
    assert not without.funnel_held.all()
    assert with_ki.funnel_held.all() and with_ki.peak_output.max() < 30000.0
