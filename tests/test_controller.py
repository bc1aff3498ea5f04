"""VehicleController: the law through the class, the guards, the flags and introspection."""

import math

import pytest

from ppc_embedded import Funnel, Status, VehicleController, VelocityFunnel
from ppc_embedded.law import funnel_term, modulated_error, performance

FRONT = Funnel(desired_gap=4.0, m_lower=3.8, m_upper=3.8, rho_inf=0.05, decay=0.1)
REAR = Funnel(desired_gap=5.0, m_lower=4.8, m_upper=2.8, rho_inf=0.1, decay=0.2)


def make(**kwargs):
    kwargs.setdefault("kp", 0.1)
    kwargs.setdefault("kv", 100.0)
    return VehicleController(FRONT, **kwargs)


def test_pf_dynamic_matches_hand_computation():
    c = make()
    # t = 0: rho_p = 1, xi_p = e_p = 0.5; rho_v(0) = 2|e_v(0)| + 0.1 is latched
    v_d0 = 0.1 * (2 / 3.8) / ((1 + 0.5 / 3.8) * (1 - 0.5 / 3.8)) * math.log(4.3 / 3.3)
    e_v0 = 1.0 - v_d0
    rho_v0 = 2 * abs(e_v0) + 0.1
    xi_v0 = e_v0 / rho_v0
    u0 = -100 * 2 / ((1 + xi_v0) * (1 - xi_v0)) * math.log((1 + xi_v0) / (1 - xi_v0)) / rho_v0
    assert c.step(0.0, 4.5, None, 1.0) == pytest.approx(u0, rel=1e-13)
    # t = 10: rho_p = 0.37619681694550 (see test_law), e_p = 0.5
    u = c.step(10.0, 4.5, None, 0.3)
    rho_p = 0.3761968169455023
    xi = 0.5 / rho_p
    assert c.rho_p == pytest.approx(rho_p, rel=1e-13)
    assert c.xi_p == pytest.approx(xi, rel=1e-13)
    v_d = (
        0.1
        * (2 / 3.8)
        / ((1 + xi / 3.8) * (1 - xi / 3.8))
        * math.log((1 + xi / 3.8) / (1 - xi / 3.8))
        / rho_p
    )
    assert c.v_d == pytest.approx(v_d, rel=1e-13)
    assert c.eps_p == pytest.approx(math.log((1 + xi / 3.8) / (1 - xi / 3.8)), rel=1e-13)
    rho_v = 2 * abs(e_v0) * math.exp(-1.0) + 0.1
    xi_v = (0.3 - v_d) / rho_v
    assert c.rho_v == pytest.approx(rho_v, rel=1e-13)
    assert c.e_v == pytest.approx(0.3 - v_d, rel=1e-13)
    assert c.xi_v == pytest.approx(xi_v, rel=1e-13)
    assert c.eps_v == pytest.approx(math.log((1 + xi_v) / (1 - xi_v)), rel=1e-13)
    assert u == pytest.approx(-100 * 2 / ((1 + xi_v) * (1 - xi_v)) * c.eps_v / rho_v, rel=1e-12)
    assert c.output == u
    assert c.status == Status.OK


def test_bd_uses_followers_funnel_and_last_vehicle_only_its_own():
    bd = VehicleController(FRONT, kp=2.0, architecture="bd", rear=REAR, mode="kinematic")
    last = VehicleController(FRONT, kp=2.0, architecture="bd", rear=None, mode="kinematic")
    t, front, rear = 3.0, 4.3, 5.4
    bd.step(0.0, front, rear, None)
    last.step(0.0, front, None, None)
    rho_f = performance(t, 1.0, 0.05 / 3.8, 0.1)
    rho_r = performance(t, 1.0, 0.1 / 4.8, 0.2)
    own = funnel_term(0.3 / rho_f, rho_f, 3.8, 3.8)
    follower = funnel_term(0.4 / rho_r, rho_r, 4.8, 2.8)
    assert bd.step(t, front, rear, None) == pytest.approx(2.0 * (own - follower), rel=1e-13)
    assert last.step(t, front, 123.0, None) == pytest.approx(2.0 * own, rel=1e-13)


def test_kinematic_mode_returns_v_d_and_ignores_speed():
    c = make(mode="kinematic")
    out = c.step(0.0, 4.4, None, None)
    assert out == c.v_d == pytest.approx(0.1 * funnel_term(0.4, 1.0, 3.8, 3.8))
    assert c.status == Status.OK
    assert c.velocity_margin == 1.0


def test_velocity_funnel_latched_at_first_tick_covers_initial_error():
    c = make(velocity_funnel=VelocityFunnel(a=2.0, b=0.0, c=0.1, decay=0.1))
    c.step(0.0, 4.0, None, 7.0)  # e_v(0) = 7 (v_d = 0 at zero error)
    assert c.rho_v == pytest.approx(14.1)
    assert abs(c.e_v) < c.rho_v
    c.step(5.0, 4.0, None, 0.0)
    assert c.rho_v == pytest.approx(14.0 * math.exp(-0.5) + 0.1)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -0.1, 1e9, None, "4.0"])
def test_invalid_front_gap_is_held_then_safe_command(bad):
    c = make(mode="kinematic", input_timeout=0.1, safe_command=-0.25, output_limit=1.0)
    reference = make(mode="kinematic", output_limit=1.0)  # sees the held sample as valid
    assert c.step(0.0, 4.4, None, None) == reference.step(0.0, 4.4, None, None)
    for t in (0.05, 0.1):  # within the timeout: the last valid sample is held
        assert c.step(t, bad, None, None) == reference.step(t, 4.4, None, None)
        assert c.status == Status.FRONT_GAP_INVALID | Status.INPUT_HELD
    assert c.step(0.11, bad, None, None) == -0.25  # timed out: the safe command
    assert c.status == Status.FRONT_GAP_INVALID | Status.INPUT_TIMEOUT
    # recovers as soon as a valid sample returns
    assert c.step(0.2, 4.4, None, None) == reference.step(0.2, 4.4, None, None)
    assert c.status == Status.OK


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e4, None])
def test_invalid_speed_is_held_then_safe(bad):
    c = make(input_timeout=0.05, safe_command=0.0)
    c.step(0.0, 4.0, None, 1.0)
    c.step(0.01, 4.0, None, bad)
    assert c.status == Status.SPEED_INVALID | Status.INPUT_HELD
    assert c.e_v == pytest.approx(1.0 - c.v_d)  # the held speed was used
    assert c.step(0.07, 4.0, None, bad) == 0.0
    assert c.status == Status.SPEED_INVALID | Status.INPUT_TIMEOUT


def test_invalid_rear_gap_under_bd():
    c = VehicleController(
        FRONT, kp=1.0, architecture="bd", rear=REAR, mode="kinematic", input_timeout=0.0
    )
    c.step(0.0, 4.0, 5.0, None)
    assert c.step(0.01, 4.0, math.nan, None) == 0.0
    assert c.status == Status.REAR_GAP_INVALID | Status.INPUT_TIMEOUT


def test_not_engaged_until_all_inputs_valid():
    c = make(safe_command=-10.0)
    assert c.step(0.0, math.nan, None, 0.0) == -10.0
    assert Status.NOT_ENGAGED in c.status and not c.engaged
    c.step(0.5, 4.0, None, 0.0)
    assert c.engaged and c.status == Status.OK
    assert c.rho_p == 1.0  # funnels start at engagement, not at the first call


def test_funnel_violation_is_clamped_and_flagged():
    c = make(mode="kinematic", funnel_clamp=1e-3)
    out = c.step(0.0, 7.9, None, None)  # e_p = 3.9 > M_upper * rho = 3.8
    assert math.isfinite(out)
    assert c.xi_p == pytest.approx(3.8 * (1 - 1e-3))
    assert Status.FUNNEL_VIOLATION in c.status
    assert c.position_margin < 0 and c.funnel_margin < 0
    c.step(0.0, 0.1, None, None)
    assert c.xi_p == pytest.approx(-3.8 * (1 - 1e-3)) and out > 0 > c.output


def test_velocity_funnel_violation_flagged():
    c = make()
    c.step(0.0, 4.0, None, 0.0)  # rho_v latched at c = 0.1
    u = c.step(0.001, 4.0, None, 5.0)
    assert Status.FUNNEL_VIOLATION in c.status and math.isfinite(u) and u < 0
    assert c.velocity_margin < 0


def test_output_saturation():
    c = make(output_limit=100.0)
    assert c.step(0.0, 4.0, None, 0.09) == -100.0
    assert c.status == Status.SATURATED
    c2 = make(output_limit=100.0)
    assert c2.step(0.0, 4.0, None, 0.0) == 0.0 and c2.status == Status.OK


def test_rate_limit():
    c = make(mode="kinematic", rate_limit=1.0)
    first = c.step(0.0, 7.0, None, None)  # no previous output: not rate limited
    assert c.status == Status.OK and first > 0.2
    assert c.step(0.1, 4.0, None, None) == pytest.approx(first - 0.1)
    assert c.status == Status.RATE_LIMITED


def test_time_must_be_finite_and_non_decreasing():
    c = make()
    c.step(1.0, 4.0, None, 0.0)
    for bad in (0.5, math.nan, math.inf):
        with pytest.raises(ValueError, match="non-decreasing"):
            c.step(bad, 4.0, None, 0.0)


def test_injected_clock_and_reset():
    now = [100.0]
    c = make(clock=lambda: now[0], mode="kinematic")
    c(4.5, None, None)
    now[0] = 102.0
    c(4.5, None, None)
    assert c.rho_p == pytest.approx(performance(2.0, 1.0, 0.05 / 3.8, 0.1))
    c.reset()
    assert not c.engaged and c.status == Status.NOT_ENGAGED
    c.step(0.0, 4.5, None, None)
    assert c.rho_p == 1.0


def test_eps_introspection_matches_law():
    c = make()
    c.step(0.0, 5.0, None, 0.3)
    assert c.eps_p == modulated_error(c.xi_p, 3.8, 3.8)
    assert c.eps_v == modulated_error(c.xi_v, 1.0, 1.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"architecture": "xy"}, "architecture"),
        ({"mode": "torque"}, "mode"),
        ({"rear": REAR}, "rear funnel"),
        ({"kp": 0.0}, "kp"),
        ({"kv": math.nan}, "kv"),
        ({"output_limit": 0.0}, "output_limit"),
        ({"rate_limit": -1.0}, "rate_limit"),
        ({"input_timeout": -1.0}, "input_timeout"),
        ({"safe_command": math.inf}, "safe_command"),
        ({"output_limit": 1.0, "safe_command": 2.0}, "safe_command"),
        ({"funnel_clamp": 1.0}, "funnel_clamp"),
        ({"max_range": 0.0}, "max_range"),
    ],
)
def test_constructor_rejects_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_funnel_and_velocity_funnel_validation():
    with pytest.raises(ValueError, match="rho_inf"):
        Funnel(4.0, 3.8, 3.8, 3.8, 0.1)
    with pytest.raises(ValueError, match="m_lower"):
        Funnel(4.0, -1.0, 3.8, 0.05, 0.1)
    with pytest.raises(ValueError, match="a must be >= 1"):
        VelocityFunnel(a=0.5)
    with pytest.raises(ValueError, match="c must be"):
        VelocityFunnel(c=0.0)


def test_safe_command_is_not_rate_limited():
    """A failsafe applies at once: the rate limit never ramps towards the safe command."""
    c = make(mode="kinematic", rate_limit=1.0, input_timeout=0.1, safe_command=0.0)
    fast = c.step(0.0, 7.5, None, None)
    assert fast > 0.5
    c.step(0.05, math.nan, None, None)  # held
    assert c.step(0.2, math.nan, None, None) == 0.0  # timed out: safe at once
    assert c.status == Status.FRONT_GAP_INVALID | Status.INPUT_TIMEOUT
    assert c.step(0.3, 7.5, None, None) == pytest.approx(0.1)  # back: ramps up again
    assert Status.RATE_LIMITED in c.status
