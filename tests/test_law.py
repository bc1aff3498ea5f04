"""Each equation of the law against values worked out by hand."""

import math

import numpy as np
import pytest

from ppc_embedded import law


def test_performance_function_paper_section_v():
    # rho_p = (1 - 0.05/3.8) exp(-0.1 t) + 0.05/3.8 at t = 10 s: 0.986842 e^-1 + 0.013158
    floor = law.position_decay_floor(0.05, 3.8, 3.8)
    assert floor == pytest.approx(0.05 / 3.8)
    assert law.performance(10.0, 1.0, floor, 0.1) == pytest.approx(0.3761968169455, rel=1e-12)
    assert law.performance(0.0, 1.0, floor, 0.1) == 1.0
    assert law.performance(1e6, 1.0, floor, 0.1) == pytest.approx(floor)


def test_performance_function_robot_experiment():
    # rho_p = 0.78 exp(-0.5 t) + 0.22 (Section VI) at t = 2 s: 0.78 e^-1 + 0.22
    floor = law.position_decay_floor(0.099, 0.15, 0.45)
    assert floor == pytest.approx(0.22)
    assert law.performance(2.0, 1.0, floor, 0.5) == pytest.approx(0.5069459641137, rel=1e-12)


def test_funnel_bounds_eq_m_upper_lower():
    assert law.funnel_bounds(4.0, 0.2, 7.8) == pytest.approx((3.8, 3.8))
    assert law.funnel_bounds(0.2, 0.05, 0.65) == pytest.approx((0.15, 0.45))


def test_modulated_error_and_gain_asymmetric():
    # xi = 0.1, M_lower = 0.15, M_upper = 0.45: (1 + 2/3)/(1 - 2/9) = 15/7
    assert law.modulated_error(0.1, 0.15, 0.45) == pytest.approx(math.log(15 / 7), rel=1e-14)
    # r = (20/3 + 20/9) / ((5/3)(7/9)) = 48/7
    assert law.transformation_gain(0.1, 0.15, 0.45) == pytest.approx(48 / 7, rel=1e-14)
    assert law.modulated_error(0.0, 0.15, 0.45) == 0.0


def test_velocity_stage_eqs_r_v_epsilon_v():
    # xi_v = 0.5: eps_v = ln 3, r_v = 2 / (1.5 * 0.5) = 8/3
    assert law.modulated_error(0.5, 1.0, 1.0) == pytest.approx(math.log(3.0), rel=1e-14)
    assert law.transformation_gain(0.5, 1.0, 1.0) == pytest.approx(8 / 3, rel=1e-14)
    # u = -kv rho_v^-1 r_v eps_v with kv = 100, rho_v = 2: -100 * 0.5 * 8/3 * ln 3
    u = -100.0 * law.funnel_term(0.5, 2.0, 1.0, 1.0)
    assert u == pytest.approx(-100 * 0.5 * (8 / 3) * math.log(3), rel=1e-14)


def test_funnel_term_is_r_times_eps_over_rho():
    for xi in (-0.14, -0.05, 0.0, 0.2, 0.44):
        expected = law.transformation_gain(xi, 0.15, 0.45) * law.modulated_error(xi, 0.15, 0.45)
        assert law.funnel_term(xi, 0.4, 0.15, 0.45) == pytest.approx(expected / 0.4, rel=1e-13)


def test_transformation_gain_is_derivative_of_modulated_error():
    h = 1e-7
    for xi in (-0.1, 0.0, 0.3):
        numeric = (
            law.modulated_error(xi + h, 0.15, 0.45) - law.modulated_error(xi - h, 0.15, 0.45)
        ) / (2 * h)
        assert law.transformation_gain(xi, 0.15, 0.45) == pytest.approx(numeric, rel=1e-6)


def test_funnel_margin():
    assert law.funnel_margin(0.0, 0.15, 0.45) == 1.0
    assert law.funnel_margin(-0.15, 0.15, 0.45) == pytest.approx(0.0)
    assert law.funnel_margin(0.45, 0.15, 0.45) == pytest.approx(0.0)
    assert law.funnel_margin(0.9, 0.15, 0.45) == pytest.approx(-1.0)
    assert law.funnel_margin(0.3, 0.15, 0.45) == pytest.approx(1 / 3)


def test_law_vectorises_with_numpy():
    xi = np.array([-0.1, 0.0, 0.3])
    rho = np.array([0.5, 0.7, 0.9])
    vec = law.funnel_term(xi, rho, 0.15, 0.45, xp=np)
    scalar = [law.funnel_term(float(x), float(r), 0.15, 0.45) for x, r in zip(xi, rho, strict=True)]
    np.testing.assert_allclose(vec, scalar, rtol=0, atol=0)
    np.testing.assert_array_equal(
        law.funnel_margin(xi, 0.15, 0.45, xp=np),
        [law.funnel_margin(float(x), 0.15, 0.45) for x in xi],
    )


def test_cooperative_terms_by_hand_and_vectorised():
    assert law.extrapolated_speed(10.0, 2.0, 0.25, 1.0) == 10.5
    assert law.extrapolated_speed(10.0, 2.0, 0.25, 0.0) == 10.0
    assert law.cooperative_feedforward(20.0, 10.0, 0.75, 0.25) == 17.5
    assert law.cooperative_feedforward(1.5, 0.5, 1000.0, 0.0) == 1500.0
    speeds = np.array([0.0, 5.0, 20.0])
    np.testing.assert_array_equal(
        law.cooperative_feedforward(speeds, speeds[::-1], 0.5, 0.5), [10.0, 5.0, 10.0]
    )


def test_low_pass_step_response_and_limits():
    # y + dt/(tau+dt) (x - y): one step of dt = 0.01 with tau = 0.09 moves 10 % of the way
    assert law.low_pass(1.0, 2.0, 0.01, 0.09) == pytest.approx(1.1, rel=1e-15)
    assert law.low_pass(1.0, 2.0, 0.01, 0.0) == 2.0  # no filter: the input
    assert law.low_pass(1.0, 2.0, 0.0, 0.0) == 2.0  # ... also at dt = 0 (0 / 0 before)
    assert law.low_pass(1.0, 2.0, 0.0, 0.09) == 1.0  # a filter at dt = 0: no move
    y = 0.0
    for _ in range(1000):  # 10 s with tau = 1 s: within exp(-10)-ish of the input
        y = law.low_pass(y, 1.0, 0.01, 1.0)
    assert 1.0 - y == pytest.approx(math.pow(1 / 1.01, 1000), rel=1e-9)
    np.testing.assert_allclose(
        law.low_pass(np.zeros(2), np.array([1.0, -1.0]), 0.01, 0.09), [0.1, -0.1], rtol=1e-15
    )
