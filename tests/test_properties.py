"""Property tests: any feasible configuration, any inputs, any V2V messages -> a finite output
within limits."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_embedded import Funnel, Status, VehicleController, VelocityFunnel
from ppc_embedded.parameters import Cooperation

positive = st.floats(min_value=1e-3, max_value=1e3)
gain = st.floats(min_value=1e-6, max_value=1e6)
anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, 1e300, -1e300, None]),
)


@st.composite
def funnels(draw):
    desired = draw(positive)
    m_lower = draw(st.floats(min_value=1e-3, max_value=0.999)) * desired
    m_upper = draw(positive)
    rho_inf = draw(st.floats(min_value=1e-3, max_value=0.99)) * max(m_lower, m_upper)
    return Funnel(desired, m_lower, m_upper, rho_inf, draw(st.floats(1e-3, 1e2)))


@st.composite
def cooperations(draw, architecture):
    leader = draw(st.floats(0.0, 1.0))
    return Cooperation(
        leader_speed_weight=leader,
        predecessor_speed_weight=draw(st.floats(0.0, 1.0)) * (1.0 - leader),
        leader_accel_gain=draw(st.floats(0.0, 1e3)),
        predecessor_accel_gain=draw(st.floats(0.0, 1e3)),
        timeout=draw(st.floats(1e-3, 5.0)),
        extrapolate=draw(st.booleans()),
        fallback=draw(st.sampled_from(["hold", "range_rate"])),
        fallback_kp=draw(positive),
        recovery_time=draw(st.floats(0.0, 5.0)),
        range_rate_filter=draw(st.floats(0.0, 1.0)),
        fallback_filter=draw(st.floats(0.0, 2.0)),
        leader_distance_weight=(
            draw(st.floats(0.0, 1.0)) if architecture == "pf" and leader > 0.0 else 0.0
        ),
        max_distance_error=draw(positive),
    )


@st.composite
def controllers(draw):
    architecture = draw(st.sampled_from(["pf", "bd"]))
    limit = draw(st.one_of(st.just(math.inf), positive))
    mode = draw(st.sampled_from(["dynamic", "kinematic"]))
    return VehicleController(
        draw(funnels()),
        kp=draw(gain),
        kv=draw(gain),
        architecture=architecture,
        mode=mode,
        rear=draw(funnels()) if architecture == "bd" and draw(st.booleans()) else None,
        velocity_funnel=VelocityFunnel(
            a=draw(st.floats(1.0, 10.0)),
            b=draw(st.floats(0.0, 10.0)),
            c=draw(st.floats(1e-3, 10.0)),
            decay=draw(st.floats(1e-3, 10.0)),
        ),
        output_limit=limit,
        rate_limit=draw(st.one_of(st.none(), positive)),
        input_timeout=draw(st.floats(0.0, 1.0)),
        safe_command=draw(st.floats(-1.0, 1.0)) * min(limit, 1e3),
        funnel_clamp=draw(st.floats(1e-9, 0.5)),
        cooperation=draw(st.one_of(st.none(), cooperations(architecture))),
        ki=draw(st.floats(0.0, 1e5)) if mode == "dynamic" else 0.0,
        integral_limit=draw(st.one_of(st.just(math.inf), positive)),
    )


inputs = st.tuples(
    st.floats(min_value=0.0, max_value=10.0),  # time increment
    st.one_of(anything, st.floats(0.0, 2e3)),  # front gap
    st.one_of(anything, st.floats(0.0, 2e3)),  # rear gap
    st.one_of(anything, st.floats(-200.0, 200.0)),  # speed
    st.one_of(  # a V2V message before the tick: stamp offset, then the five values
        st.none(),
        st.tuples(st.one_of(anything, st.floats(-10.0, 1.0)), *[anything] * 5),
    ),
)


@settings(max_examples=300, deadline=None)
@given(controllers(), st.lists(inputs, min_size=1, max_size=40))
def test_output_always_finite_and_within_limits(controller, ticks):
    t = 0.0
    previous = None
    for dt, front, rear, speed, message in ticks:
        t_previous, t = t, t + dt
        if message is not None:
            offset, *values = message
            try:
                stamp = t + offset
            except TypeError:
                stamp = offset
            controller.cooperate(stamp, *values)
        out = controller.step(t, front, rear, speed)
        assert isinstance(out, float) and math.isfinite(out)
        assert abs(out) <= controller.output_limit
        assert out == controller.output
        status = controller.status
        if status & (Status.INPUT_TIMEOUT | Status.NOT_ENGAGED):
            assert out == controller.safe_command  # the failsafe is exact, never ramped
            assert not status & Status.RATE_LIMITED
        elif controller.rate_limit is not None and previous is not None:
            allowed = controller.rate_limit * (t - t_previous)
            assert abs(out - previous) <= allowed + 1e-12 * max(1.0, abs(out))
        assert math.isfinite(controller.v_d) and math.isfinite(controller.integral)
        distance = controller.distance_error  # NaN (nothing to send) or a finite value
        assert distance != distance or math.isfinite(distance)
        previous = out
    assert math.isfinite(controller.funnel_margin)
