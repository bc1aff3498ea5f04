"""Each stage of the controller on its own, and each equal to its vectorised twin, stage by stage.

The per-vehicle stages (:mod:`ppc_embedded.stages`) run on floats; their ``...Array`` twins run
the same stage for a platoon (the simulator's BatchController). Here every pair gets the same
random inputs (Hypothesis), one scalar stage per vehicle against one array stage, and must give
the same outputs and keep the same state: bit for bit where only arithmetic is involved, to
1e-12 (relative) where numpy's exp/log may round differently from libm's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_embedded.law import performance
from ppc_embedded.parameters import Cooperation, Funnel, VelocityFunnel
from ppc_embedded.stages.degraded import (
    BLEND,
    LOST,
    NOMINAL,
    RECOVERING,
    RESTART,
    DegradedMode,
    DegradedModeArray,
    degraded_transition,
)
from ppc_embedded.stages.funnels import (
    PositionFunnelStage,
    PositionFunnelStageArray,
    VelocityFunnelStage,
    VelocityFunnelStageArray,
)
from ppc_embedded.stages.inputs import HeldInput
from ppc_embedded.stages.limiter import OutputLimiter, OutputLimiterArray
from ppc_embedded.stages.v2v import ODOMETRY_TICKS, V2VEstimate, V2VEstimateArray
from ppc_embedded.status import FRONT_BAD, FUNNEL, RATE_LIMITED, SATURATED, TIMEOUT, V2V_LOST

N = 3  # vehicles per twin comparison
DT = 0.01
RTOL = 1e-12
small = st.floats(-5.0, 5.0, allow_nan=False)
ticks = st.integers(5, 40)


def close(scalar, array):
    np.testing.assert_allclose(np.asarray(scalar, dtype=float), array, rtol=RTOL, atol=1e-300)


# --- the input guard ------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -0.1, 1000.1, None, "4.0"])
def test_held_input_holds_a_bad_sample_then_times_out(bad):
    guard = HeldInput(0.0, 1000.0, 0.1, FRONT_BAD)
    assert guard.take(0.0, 4.0) == 0 and guard.value == 4.0
    assert guard.take(0.05, bad) == FRONT_BAD and guard.value == 4.0  # held
    assert guard.take(0.1, bad) == FRONT_BAD  # exactly the timeout: still held
    assert guard.take(0.11, bad) == FRONT_BAD | TIMEOUT and guard.value == 4.0
    assert guard.take(0.12, 3.9) == 0 and guard.value == 3.9  # a valid sample: back at once


def test_held_input_without_any_valid_sample_times_out_at_once():
    guard = HeldInput(-10.0, 10.0, 0.5, FRONT_BAD)
    assert guard.take(0.0, None) == FRONT_BAD | TIMEOUT and guard.value == 0.0
    guard.take(1.0, 2.0)
    guard.reset()
    assert guard.take(1.0, math.nan) & TIMEOUT


# --- the funnel stages ----------------------------------------------------------------------------


def funnels_strategy():
    one = st.builds(
        lambda m_lower, m_upper, share, decay: Funnel(
            4.0, m_lower, m_upper, share * max(m_lower, m_upper), decay
        ),
        st.floats(0.5, 4.0),
        st.floats(0.5, 4.0),
        st.floats(0.01, 0.9),
        st.floats(0.05, 3.0),
    )
    return st.lists(one, min_size=N, max_size=N)


@settings(max_examples=60, deadline=None)
@given(funnels=funnels_strategy(), steps=st.lists(st.tuples(small, st.booleans()), max_size=30))
def test_position_funnel_stage_equals_its_twin(funnels, steps):
    scalars = [PositionFunnelStage(f, 1e-3) for f in funnels]
    twin = PositionFunnelStageArray(np, funnels, 1e-3)
    for k, (e, wide) in enumerate(steps):
        tau = k * DT
        errors = np.array([e, -e * 0.7, e * 1.3])
        rhos = [1.0 if wide else performance(tau, 1.0, s.floor, s.decay) for s in scalars]
        terms = [s.term(r, float(x)) for s, r, x in zip(scalars, rhos, errors, strict=True)]
        close(terms, twin.term(twin.rho_at(tau, np.full(N, wide)), errors))
        close([s.rho for s in scalars], twin.rho)
        close([s.xi for s in scalars], twin.xi)
        assert [s.hit for s in scalars] == list(twin.hit * FUNNEL)


def test_position_funnel_stage_clamps_at_the_edge_and_flags_it():
    stage = PositionFunnelStage(Funnel(4.0, 3.8, 3.8, 0.1, 1.0), 1e-3)

    def rho(funnel: PositionFunnelStage, tau: float) -> float:  # as step() computes it
        return performance(tau, 1.0, funnel.floor, funnel.decay)

    assert rho(stage, 0.0) == 1.0 and rho(stage, 50.0) < 0.05  # eq. performance_functions
    inside = stage.term(rho(stage, 0.0), 1.0)
    assert stage.hit == 0 and inside > 0.0
    beyond = stage.term(1.0, 10.0)  # far outside: clamped to (1 - 1e-3) of the edge
    assert stage.hit == FUNNEL and stage.xi == pytest.approx(3.8 * 0.999) and math.isfinite(beyond)
    stage.term(1.0, 0.3)  # the degraded mode's whole band: a 0.3 m error is well inside
    assert stage.rho == 1.0 and stage.hit == 0
    same = PositionFunnelStage(Funnel(5.0, 3.8, 3.8, 0.1, 1.0), 0.1)  # another gap, same rho(t)
    assert stage.shares_rho(same) and rho(same, 7.0) == rho(stage, 7.0)
    assert not stage.shares_rho(PositionFunnelStage(Funnel(4.0, 3.8, 3.8, 0.1, 2.0), 1e-3))


@settings(max_examples=60, deadline=None)
@given(
    shape=st.builds(
        VelocityFunnel,
        st.floats(1.0, 3.0),
        st.floats(0.0, 1.0),
        st.floats(0.05, 2.0),
        st.floats(0.05, 2.0),
    ),
    errors=st.lists(small, min_size=1, max_size=30),
)
def test_velocity_funnel_stage_latches_and_equals_its_twin(shape, errors):
    scalars = [VelocityFunnelStage(shape, 1e-3, kv=100.0) for _ in range(N)]
    twin = VelocityFunnelStageArray(np, shape, 1e-3, 100.0, N)
    for k, e in enumerate(errors):
        e_v = np.array([e, 2 * e, -e])
        forces = [s.force(k * DT, float(x), DT) for s, x in zip(scalars, e_v, strict=True)]
        close(forces, twin.force(k * DT, e_v, DT))
        close([s.rho_0 for s in scalars], twin.rho_0)
        assert [s.hit for s in scalars] == list(twin.hit * FUNNEL)
    # rho_v(0) = a |e_v(0)| + b + c, latched at the first term
    assert scalars[0].rho_0 == shape.initial(errors[0])


# --- the output stages ----------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    kv=st.floats(1.0, 1e5),
    ki=st.floats(0.0, 1e5),
    limit=st.floats(1.0, 3e4),
    errors=st.lists(small, max_size=30),
)
def test_velocity_force_with_integral_action_equals_its_twin(kv, ki, limit, errors):
    shape = VelocityFunnel()
    scalars = [VelocityFunnelStage(shape, 1e-3, kv, ki, limit) for _ in range(N)]
    twin = VelocityFunnelStageArray(np, shape, 1e-3, kv, N, ki, limit)
    for k, e in enumerate(errors):
        dt = math.inf if k == 0 else DT  # the first tick integrates nothing
        e_v = np.array([e, -e, 0.5 * e])
        forces = [s.force(k * DT, float(x), dt) for s, x in zip(scalars, e_v, strict=True)]
        close(forces, twin.force(k * DT, e_v, dt))
        np.testing.assert_array_equal([s.integral for s in scalars], twin.integral)
        assert all(abs(s.integral) <= limit for s in scalars)


def test_the_integral_is_one_euler_step_per_tick_and_clamped():
    stage = VelocityFunnelStage(VelocityFunnel(c=1.0), 1e-3, kv=1.0, ki=100.0, integral_limit=2.0)
    stage.force(0.0, 0.5, math.inf)
    assert stage.integral == 0.0  # the first tick integrates nothing
    stage.force(0.01, 0.5, 0.01)
    assert stage.integral == pytest.approx(-0.5)  # I - ki e_v dt
    for _ in range(10):
        stage.force(0.02, 0.5, 0.01)
    assert stage.integral == -2.0  # clamped: anti-windup


@settings(max_examples=60, deadline=None)
@given(
    limit=st.floats(0.5, 10.0),
    rate=st.one_of(st.none(), st.floats(1.0, 500.0)),
    outputs=st.lists(st.floats(-20.0, 20.0), max_size=30),
)
def test_output_limiter_equals_its_twin(limit, rate, outputs):
    scalars = [OutputLimiter(limit, rate) for _ in range(N)]
    twin = OutputLimiterArray(np, limit, rate, N)
    for k, u in enumerate(outputs):
        dt = math.inf if k == 0 else DT
        wanted = np.array([u, -u, 0.1 * u])
        got = [s.apply(float(x), dt, False) for s, x in zip(scalars, wanted, strict=True)]
        np.testing.assert_array_equal(got, twin.apply(wanted, dt))
        assert [s.flags for s in scalars] == list(twin.flags)


def test_output_limiter_saturates_rate_limits_and_lets_the_safe_command_through():
    limiter = OutputLimiter(10.0, 100.0)
    assert limiter.apply(50.0, math.inf, False) == 10.0 and limiter.flags == SATURATED
    assert limiter.apply(-10.0, 0.01, False) == 9.0 and limiter.flags == RATE_LIMITED
    assert limiter.apply(-10.0, 0.01, True) == -10.0 and limiter.flags == 0  # a failsafe: at once
    assert limiter.previous == -10.0


# --- the degraded mode ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mode", "lost", "t", "recover_at", "settled", "expected"),
    [
        (NOMINAL, False, 1.0, 0.0, False, NOMINAL),
        (NOMINAL, True, 1.0, 0.0, True, LOST),
        (LOST, True, 1.0, 0.0, True, LOST),
        (LOST, False, 1.0, 1.0, True, NOMINAL),  # back with recovery_time 0 and settled
        (LOST, False, 1.0, 6.0, True, RECOVERING),  # back, the recovery time runs
        (LOST, False, 1.0, 1.0, False, RECOVERING),  # back, the error not settled yet
        (RECOVERING, False, 5.9, 6.0, True, RECOVERING),
        (RECOVERING, False, 6.0, 6.0, False, RECOVERING),
        (RECOVERING, False, 6.0, 6.0, True, NOMINAL),
        (RECOVERING, True, 6.0, 6.0, True, LOST),
    ],
)
def test_degraded_transition_table(mode, lost, t, recover_at, settled, expected):
    assert degraded_transition(mode, lost, t, recover_at, settled) == expected


def test_degraded_mode_switches_blend_and_restart():
    stage = DegradedMode(recovery_time=2.0, settle_error=0.1, fallback_filter=1.0)
    assert stage.update(0.0, math.inf, True, 0.0) == 0 and stage.mode == LOST
    assert stage.update(1.0, 0.01, False, 0.5) == BLEND and stage.mode == RECOVERING
    stage.offset = 0.4  # V2VEstimate.desired_speed sets it at a BLEND
    assert stage.update(3.0, 0.01, False, 0.5) == 0 and 0.0 < stage.offset < 0.4  # fades
    assert stage.update(3.01, 0.01, False, 0.05) == BLEND | RESTART and stage.mode == NOMINAL
    assert stage.update(3.02, 0.01, True, 0.0) == 0 and stage.offset == 0.0  # lost: dropped


@settings(max_examples=80, deadline=None)
@given(
    recovery_time=st.sampled_from([0.0, 0.03, 0.1]),
    steps=st.lists(
        st.tuples(
            st.lists(st.booleans(), min_size=N, max_size=N),
            st.lists(small, min_size=N, max_size=N),
        ),
        max_size=40,
    ),
)
def test_degraded_mode_equals_its_twin(recovery_time, steps):
    scalars = [DegradedMode(recovery_time, 0.5, 0.2) for _ in range(N)]
    twin = DegradedModeArray(np, recovery_time, 0.5, 0.2, N)
    for k, (lost, errors) in enumerate(steps):
        t, dt = k * DT, (math.inf if k == 0 else DT)
        switches = [s.update(t, dt, x, e) for s, x, e in zip(scalars, lost, errors, strict=True)]
        np.testing.assert_array_equal(
            switches, twin.update(t, dt, np.array(lost), np.array(errors))
        )
        for s, switch, e in zip(scalars, switches, errors, strict=True):
            if switch:
                s.offset = e  # as the controller: the v_d step at a switch
        twin.offset = np.where(np.array(switches) != 0, np.array(errors), twin.offset)
        assert [s.mode for s in scalars] == list(twin.mode)
        np.testing.assert_array_equal([s.offset for s in scalars], twin.offset)


# --- the V2V estimate -----------------------------------------------------------------------------


RELAY = Cooperation(leader_speed_weight=1.0, timeout=0.5, leader_distance_weight=1.0)


def test_the_distance_odometer_brings_a_received_error_to_now():
    estimate = V2VEstimate(RELAY, 100.0, 0.2)
    for k in range(5):  # the leader 1 m/s faster than us, gap constant: W grows 0.01 per tick
        estimate.receive(k * DT, leader_speed=11.0, leader_accel=0.0)
        estimate.update(k * DT, math.inf if k == 0 else DT, 4.0, True, 10.0, 0, 0.0)
    assert estimate.odometer == pytest.approx(0.04)
    assert estimate.odometer_at(0.025) == pytest.approx(0.02)  # the newest at or before
    assert estimate.odometer_at(-1.0) == 0.0  # older than anything kept: the oldest kept
    estimate.receive(0.02, predecessor_distance=0.3)  # E(t_s) = 0.3 m at t_s = 0.02 s
    assert estimate.update(0.05, DT, 4.0, True, 10.0, 0, 0.0) == 0
    # E(t) = E(t_s) + W(t) - W(t_s) = 0.3 + 0.05 - 0.02
    assert estimate.distance == pytest.approx(0.33)
    assert estimate.distance_term == pytest.approx(0.33)  # within max_distance_error 1 m


def test_the_odometer_ring_wraps_and_equals_its_twin():
    scalar, twin = V2VEstimate(RELAY, 100.0, 0.2), V2VEstimateArray(np, RELAY, 100.0, 0.2, 1)
    for k in range(ODOMETRY_TICKS + 37):
        t, dt = k * DT, (math.inf if k == 0 else DT)
        gap, speed = 4.0 + 0.1 * math.sin(t), 10.0 + math.cos(t)
        scalar.receive(t, leader_speed=10.0)
        twin.receive(t, leader_speed=10.0)
        scalar.update(t, dt, gap, True, speed, 0, gap - 4.0)
        twin.update(t, dt, np.array([gap]), np.array([speed]), np.array([gap - 4.0]))
        assert scalar.odometer == twin.odometer[0]
    for stamp in (0.0, 3.0, 10.0, 10.355, 10.36, 99.0):
        assert scalar.odometer_at(stamp) == twin.odometer_at(np.array([stamp]), np.array([0]))[0]


@pytest.mark.parametrize("blend_time", [0.0, 0.5])
def test_a_new_messages_step_of_the_feedforward_fades_in_over_blend_time(blend_time):
    """Issue 20: at 10 Hz beacons a braking leader's speed arrives in steps; with
    ``blend_time`` the speed feed-forward v_ff goes on from where it was and approaches the new
    value as a first-order lag of that time constant (without it, it steps)."""
    co = Cooperation(leader_speed_weight=1.0, timeout=1.0, extrapolate=False, blend_time=blend_time)
    estimate = V2VEstimate(co, 100.0, 0.2)
    v_ff = []
    for k in range(400):  # 10 m/s, then at t = 1 s a beacon says 7 m/s
        t = k * DT
        if k % 10 == 0:
            estimate.receive(t, leader_speed=10.0 if t < 1.0 else 7.0)
        estimate.update(t, math.inf if k == 0 else DT, 4.0, True, 10.0, 0, 0.0)
        v_ff.append(estimate.v_ff)
    arrival = 100  # the tick of t = 1 s
    assert v_ff[arrival - 1] == pytest.approx(10.0)
    if blend_time == 0.0:
        assert v_ff[arrival] == pytest.approx(7.0)
        return
    assert float(np.abs(np.diff(v_ff)).max()) < 0.1  # continuous: no 3 m/s step
    after = v_ff[arrival + 50]  # blend_time later: 1/e of the step is left
    assert after - 7.0 == pytest.approx(3.0 * math.exp(-1.0), rel=0.02)
    assert v_ff[-1] == pytest.approx(7.0, abs=0.01)


COOPERATIONS = {
    "hold-relay": Cooperation(
        leader_speed_weight=1.0,
        leader_accel_gain=500.0,
        timeout=0.05,
        leader_distance_weight=1.0,
        max_distance_error=0.3,
    ),
    "hold-mixed": Cooperation(
        leader_speed_weight=0.6,
        predecessor_speed_weight=0.4,
        leader_accel_gain=300.0,
        predecessor_accel_gain=100.0,
        timeout=0.05,
    ),
    "range_rate": Cooperation(
        leader_speed_weight=0.5,
        predecessor_speed_weight=0.5,
        predecessor_accel_gain=100.0,
        timeout=0.05,
        fallback="range_rate",
        range_rate_filter=0.02,
        fallback_filter=0.1,
    ),
    "hold-relay-blend": Cooperation(
        leader_speed_weight=1.0,
        leader_accel_gain=500.0,
        timeout=0.05,
        leader_distance_weight=1.0,
        blend_time=0.3,
    ),
    "range_rate-blend": Cooperation(
        leader_speed_weight=0.5,
        predecessor_speed_weight=0.5,
        timeout=0.05,
        fallback="range_rate",
        blend_time=0.2,
    ),
    "range_rate-relay": Cooperation(
        leader_speed_weight=1.0, timeout=0.05, fallback="range_rate", leader_distance_weight=1.0
    ),
}
value = st.one_of(
    st.just(math.nan), st.floats(-30.0, 30.0), st.sampled_from([math.inf, 150.0, 1e6])
)
message = st.tuples(
    st.sampled_from([0.0, -0.01, -0.03, -0.2, 0.1, math.nan]),  # stamp offset from t (NaN: bad)
    value,
    value,
    value,
    value,
    value,
)


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(sorted(COOPERATIONS)),
    steps=st.lists(
        st.tuples(st.lists(message, max_size=2), st.floats(3.0, 5.0), st.floats(-2.0, 20.0)),
        min_size=1,
        max_size=40,
    ),
)
def test_v2v_estimate_equals_its_twin(name, steps):
    """Messages (good, late, from the future, NaN, out of range) and ticks: per vehicle the same
    state and terms in the scalar estimate as in the array twin, and the same v_d from a funnel
    term (kp per vehicle; at a switch of the law from each one's last v_d)."""
    co = COOPERATIONS[name]
    scalars = [V2VEstimate(co, 100.0, 0.2) for _ in range(N)]
    twin = V2VEstimateArray(np, co, 100.0, 0.2, N)
    kp = np.array([0.5, 1.0, 2.0])
    v_d = np.zeros(N)
    for k, (messages, gap, speed) in enumerate(steps):
        t, dt = k * DT, (math.inf if k == 0 else DT)
        for j, (offset, *values) in enumerate(messages):
            stamp = t + offset
            # vehicle v gets the message only if (j + v) is even: the vehicles diverge
            for v, s in enumerate(scalars):
                if (j + v) % 2 == 0:
                    s.receive(stamp, *values)
            mask = np.array([(j + v) % 2 == 0 for v in range(N)])
            twin.receive(
                np.where(mask, stamp, math.nan),
                *(np.where(mask, x, math.nan) for x in values),
            )
        gaps = np.array([gap, gap + 0.1, gap - 0.1])
        speeds = np.array([speed, speed * 0.9, speed + 1.0])
        errors = gaps - 4.0
        flags = [
            s.update(t, dt, float(g), True, float(x), 0, float(e))
            for s, g, x, e in zip(scalars, gaps, speeds, errors, strict=True)
        ]
        lost = twin.update(t, dt, gaps, speeds, errors)
        assert flags == list(lost * V2V_LOST)
        if co.fallback == "hold":  # the degraded mode inside the hold strategy
            assert [s.degraded for s in scalars] == list(twin.degraded)
            assert [s.switch for s in scalars] == list(twin.switch)
        attributes = ("v_ff", "a_ff", "distance", "distance_term", "funnel_error", "v_ff_offset")
        for attribute in (*attributes, "received_accel_ff"):
            close([getattr(s, attribute) for s in scalars], getattr(twin, attribute))
        for attribute in ("leader_stamp", "predecessor_stamp", "distance_stamp"):
            np.testing.assert_array_equal(
                [getattr(s, attribute) for s in scalars], getattr(twin, attribute)
            )
        close([s.odometer for s in scalars], twin.odometer)
        terms = errors * 0.3
        scalar_v_d = [
            s.desired_speed(float(term), float(k), float(last))
            for s, term, k, last in zip(scalars, terms, kp, v_d, strict=True)
        ]
        v_d = twin.desired_speed(terms, kp, v_d)
        close(scalar_v_d, v_d)
        if twin.mode is not None:
            close([s.mode.offset for s in scalars], twin.mode.offset)


def test_desired_speed_takes_fallback_kp_while_degraded_and_goes_on_at_a_switch():
    co = Cooperation(leader_speed_weight=1.0, timeout=0.05, fallback_kp=20.0, recovery_time=1.0)
    estimate = V2VEstimate(co, 100.0, 0.2)
    estimate.receive(0.0, 10.0)
    estimate.update(0.0, math.inf, 4.0, True, 10.0, 0, 0.0)
    assert estimate.desired_speed(0.1, 2.0, 0.0) == pytest.approx(0.1 * 2.0 + 10.0)
    assert estimate.update(1.0, 0.01, 4.0, True, 10.0, 0, 0.0) == V2V_LOST
    assert estimate.degraded  # fallback_kp, the feed-forward held
    assert estimate.desired_speed(0.1, 2.0, 10.2) == pytest.approx(0.1 * 20.0 + 10.0)
    estimate.receive(1.01, 10.0)  # V2V back: a switch of the law, v_d goes on from the last
    assert estimate.update(1.01, 0.01, 4.0, True, 10.0, 0, 0.0) == 0
    assert estimate.switch == BLEND
    assert estimate.desired_speed(0.1, 2.0, 13.0) == pytest.approx(13.0)
    assert estimate.mode.offset == pytest.approx(1.0)  # fading from here on


def test_v2v_estimate_extrapolates_ages_and_times_out():
    estimate = V2VEstimate(Cooperation(leader_speed_weight=1.0, timeout=0.5), 100.0, 0.2)
    estimate.receive(0.9, leader_speed=10.0, leader_accel=2.0)
    assert estimate.update(1.0, DT, 4.0, True, 9.0, 0, 0.0) == 0
    assert estimate.v_ff == pytest.approx(10.0 + 2.0 * 0.1)  # brought to now
    assert estimate.update(1.41, DT, 4.0, True, 9.0, 0, 0.0) == V2V_LOST  # 0.51 s old
    assert estimate.v_ff == pytest.approx(10.2)  # hold: the last value kept
    assert estimate.a_ff == 0.0 and estimate.degraded  # and the wide funnel


def test_v2v_estimate_rejects_and_counts_bad_messages():
    estimate = V2VEstimate(Cooperation(leader_speed_weight=1.0), 100.0, 0.2)
    for bad in ((math.nan, 3.0), (0.0, math.inf), (0.0, 101.0), (math.inf, 3.0)):
        estimate.receive(bad[0], leader_speed=bad[1])
    estimate.receive(1.0, leader_speed=3.0, leader_accel=1e6)  # an implausible acceleration: 0
    estimate.receive(0.5, leader_speed=7.0)  # late: does not overwrite the newer one
    assert estimate.rejected == 5
    assert (estimate.leader_speed, estimate.leader_accel, estimate.leader_stamp) == (3.0, 0.0, 1.0)
