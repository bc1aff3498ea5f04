"""Cooperative (V2V) feed-forward: cooperate(), the cooperative: section, the fallback, the
batch path, the simulated V2V channel."""

import copy
import math

import numpy as np
import pytest

from ppc_embedded import ConfigError, Funnel, Status, VehicleController, parse_config
from ppc_embedded.controller import Cooperation
from ppc_embedded.law import funnel_term
from ppc_embedded.sim.batch import BatchController
from ppc_embedded.sim.v2v import V2VSpec, v2v_spec
from tests.conftest import traced_growth

FRONT = Funnel(desired_gap=4.0, m_lower=3.8, m_upper=3.8, rho_inf=0.2, decay=0.1)
LOST = Status.V2V_LOST


def make(mode="kinematic", **cooperation):
    return VehicleController(
        FRONT, kp=2.0, kv=100.0, mode=mode, cooperation=Cooperation(**cooperation)
    )


def with_cooperative(config, **values):
    data = copy.deepcopy(dict(config.raw))
    data["cooperative"] = values
    return parse_config(data, "x.yaml")


def test_status_bit_value():
    assert int(Status.V2V_LOST) == 512


def test_leader_feedforward_adds_extrapolated_speed_to_v_d():
    c = make(leader_speed_weight=1.0, leader_accel_gain=0.0)
    c.cooperate(0.9, leader_speed=10.0, leader_accel=2.0)
    out = c.step(1.0, 4.5, None, None)
    term = 2.0 * funnel_term(0.5 / c.rho_p, c.rho_p, 3.8, 3.8)
    assert out == pytest.approx(10.0 + 2.0 * 0.1 + term, rel=1e-12)
    assert c.v_ff == pytest.approx(10.2, rel=1e-12)
    assert not c.status & LOST


def test_without_extrapolation_the_received_speed_is_used_as_is():
    c = make(leader_speed_weight=1.0, extrapolate=False)
    c.cooperate(0.9, leader_speed=10.0, leader_accel=2.0)
    c.step(1.0, 4.0, None, None)
    assert c.v_ff == 10.0


def test_zero_gains_give_the_papers_law_exactly():
    paper = VehicleController(FRONT, kp=2.0, kv=100.0)
    cooperative = make("dynamic")
    for k in range(50):
        t = 0.01 * k
        cooperative.cooperate(t, 5.0, 1.0, 4.0, 0.5)
        args = (t, 4.0 + 0.3 * math.sin(t), None, 0.2 * k)
        assert cooperative.step(*args) == paper.step(*args)


def test_accel_feedforward_on_the_force_in_dynamic_mode():
    c = make("dynamic", predecessor_speed_weight=1.0, predecessor_accel_gain=800.0)
    plain = make("dynamic", predecessor_speed_weight=1.0)
    for controller in (c, plain):
        controller.cooperate(0.0, predecessor_speed=3.0, predecessor_accel=1.5)
        controller.step(0.0, 4.0, None, 3.0)
    assert c.output - plain.output == pytest.approx(800.0 * 1.5, rel=1e-9)
    assert c.v_d == pytest.approx(3.0)
    c.cooperate(0.05, predecessor_speed=3.0, predecessor_accel=-0.5)  # each message counts
    c.cooperate(0.06, leader_speed=9.0, leader_accel=4.0)  # not a term of this design
    c.step(0.07, 4.0, None, 3.0)
    assert c.a_ff == pytest.approx(800.0 * -0.5)
    c.cooperate(0.08, predecessor_speed=3.0)  # no acceleration in it: counts 0
    c.step(0.09, 4.0, None, 3.0)
    assert c.a_ff == 0.0


def test_lost_leader_falls_back_to_predecessor_then_range_rate_and_recovers():
    c = make(
        "dynamic",
        leader_speed_weight=1.0,
        timeout=0.5,
        range_rate_filter=0.0,
        fallback_filter=0.0,
        fallback="range_rate",
    )
    c.cooperate(0.0, leader_speed=10.0, predecessor_speed=9.0)
    c.step(0.0, 4.0, None, 9.0)
    assert c.v_ff == 10.0 and not c.status & LOST
    c.step(0.6, 4.0, None, 9.0)  # leader too old, predecessor too: range rate (0) + own speed
    assert c.status & LOST
    assert c.v_ff == pytest.approx(9.0)
    c.step(0.7, 4.1, None, 9.0)  # gap opening at 1 m/s: predecessor estimated at 10 m/s
    assert c.v_ff == pytest.approx(10.0)
    c.cooperate(0.7, predecessor_speed=8.0)
    c.step(0.75, 4.1, None, 9.0)  # predecessor fresh, leader still lost
    assert c.status & LOST and c.v_ff == pytest.approx(8.0)
    c.cooperate(0.75, leader_speed=12.0)
    c.step(0.8, 4.1, None, 9.0)
    assert not c.status & LOST and c.v_ff == pytest.approx(12.0)


@pytest.mark.parametrize("fallback_filter", [1.0, 0.0])
def test_fallback_starts_from_the_last_value_and_low_passes_the_estimate(fallback_filter):
    c = make(
        "dynamic",
        predecessor_speed_weight=1.0,
        timeout=0.05,
        fallback_filter=fallback_filter,
        fallback="range_rate",
    )
    c.cooperate(0.0, predecessor_speed=10.0)
    c.step(0.0, 4.0, None, 9.0)
    c.step(0.1, 4.0, None, 9.0)  # lost: estimate 9 m/s (own speed, range rate 0), filtered
    assert c.status & LOST
    estimate = 10.0 + (9.0 - 10.0) * 0.1 / (fallback_filter + 0.1)
    assert c.v_ff == pytest.approx(estimate, rel=1e-12)
    # a repeated stamp (dt = 0) does not move it; unfiltered it was 0 / 0 out of step() (found
    # by test_properties on CI)
    assert math.isfinite(c.step(0.1, 4.0, None, 9.0))
    assert c.v_ff == pytest.approx(estimate, rel=1e-12)


def test_hold_fallback_widens_the_funnel_holds_v_ff_and_re_engages_on_recovery():
    c = make(
        "dynamic",
        leader_speed_weight=1.0,
        leader_accel_gain=500.0,
        timeout=0.5,
        fallback_kp=5.0,
        recovery_time=0.0,
    )
    c.cooperate(0.0, leader_speed=10.0, leader_accel=1.0)
    c.step(0.0, 4.0, None, 9.0)
    c.step(0.4, 4.15, None, 9.0)
    assert not c.status & LOST and c.v_ff == pytest.approx(10.4) and c.a_ff == 500.0
    c.step(0.6, 4.15, None, 9.0)  # lost: v_ff held, no accel term, rho = 1, kp = fallback_kp
    assert c.status & LOST
    assert c.v_ff == pytest.approx(10.4) and c.a_ff == 0.0
    assert c.rho_p == 1.0
    assert c.v_d == pytest.approx(10.4 + 5.0 * funnel_term(0.15, 1.0, 3.8, 3.8), rel=1e-12)
    c.step(20.0, 4.15, None, 9.0)  # still lost: the funnel does not shrink
    assert c.rho_p == 1.0 and c.v_ff == pytest.approx(10.4)
    degraded_v_d = c.v_d
    c.cooperate(20.0, leader_speed=12.0)
    c.step(20.0, 4.15, None, 9.0)  # back: nominal law, funnels re-engaged at t = 20,
    assert not c.status & LOST and c.rho_p == 1.0 and c.v_ff == 12.0
    assert c.v_d == pytest.approx(degraded_v_d, rel=1e-12)  # v_d continues, no step
    offset = degraded_v_d - 12.0 - 2.0 * funnel_term(0.15, 1.0, 3.8, 3.8)
    c.cooperate(30.0, leader_speed=12.0)
    c.step(30.0, 4.15, None, 9.0)
    rho = FRONT.rho(10.0)
    assert c.rho_p == pytest.approx(rho, rel=1e-12)
    nominal = 12.0 + 2.0 * funnel_term(0.15 / rho, rho, 3.8, 3.8)
    assert c.v_d == pytest.approx(nominal + offset / 11.0, rel=1e-12)  # the offset fades


def test_hold_fallback_keeps_the_wide_funnel_for_recovery_time_after_v2v_returns():
    c = make("dynamic", leader_speed_weight=1.0, timeout=0.5, fallback_kp=5.0, recovery_time=5.0)
    c.step(0.0, 4.1, None, 0.0)  # nothing received yet: degraded
    assert c.status & LOST and c.rho_p == 1.0
    for t in (1.0, 5.9):
        c.cooperate(t, leader_speed=3.0)
        c.step(t, 4.1, None, 3.0)  # fresh feed-forward, still the wide funnel and fallback_kp
        assert not c.status & LOST and c.v_ff == 3.0 and c.rho_p == 1.0
    c.cooperate(6.0, leader_speed=3.0)
    c.step(6.0, 4.3, None, 3.0)  # 5 s after V2V returned, but |e| = 0.3 m > rho_inf: wide
    assert c.rho_p == 1.0
    c.cooperate(6.5, leader_speed=3.0)
    c.step(6.5, 4.1, None, 3.0)  # |e| = 0.1 m <= rho_inf = 0.2 m: nominal engaged at t = 6.5
    c.cooperate(7.5, leader_speed=3.0)
    c.step(7.5, 4.3, None, 3.0)
    assert c.rho_p == pytest.approx(FRONT.rho(1.0), rel=1e-12)


def test_bd_degraded_drops_the_rear_term_and_takes_it_back_when_v2v_returns():
    rear = Funnel(desired_gap=4.0, m_lower=3.8, m_upper=3.8, rho_inf=0.2, decay=0.1)
    c = VehicleController(
        FRONT,
        rear=rear,
        architecture="bd",
        kp=2.0,
        mode="kinematic",
        cooperation=Cooperation(
            leader_speed_weight=1.0, timeout=0.5, fallback_kp=5.0, recovery_time=0.0
        ),
    )
    c.cooperate(0.0, leader_speed=10.0)
    c.step(0.0, 4.1, 4.3, None)
    assert c.v_d == pytest.approx(
        10.0 + 2.0 * (funnel_term(0.1, 1.0, 3.8, 3.8) - funnel_term(0.3, 1.0, 3.8, 3.8))
    )
    c.step(1.0, 4.1, 4.3, None)  # lost: PF on the gap ahead, the follower's gap not used
    assert c.status & LOST
    assert c.v_d == pytest.approx(10.0 + 5.0 * funnel_term(0.1, 1.0, 3.8, 3.8), rel=1e-12)
    c.step(1.1, 4.1, 3.0, None)
    assert c.v_d == pytest.approx(10.0 + 5.0 * funnel_term(0.1, 1.0, 3.8, 3.8), rel=1e-12)
    c.cooperate(2.0, leader_speed=10.0)
    c.step(2.0, 4.1, 4.3, None)  # back: BD again (re-engaged at t = 2, the offset held)
    c.step(2.01, 4.1, 3.0, None)
    with_rear = c.v_d
    c.step(2.02, 4.1, 4.3, None)
    assert c.v_d != pytest.approx(with_rear)


def test_bd_keeps_the_gaps_in_the_band_when_v2v_is_lost():
    """config/large_bd_100hz.yaml at N = 25, V2V lost at 30 s: BD degrades to PF (measured
    before that: the leader gap opened to 110 m, connectivity lost)."""
    from ppc_embedded import load_config
    from ppc_embedded.sim.engine import simulate
    from tests.conftest import CONFIG

    config = load_config(CONFIG / "large_bd_100hz.yaml").replace(vehicles=25)
    result = simulate(config, backend="batch", v2v=V2VSpec(lost_after=30.0), record_hz=20)
    assert ((result.flags[result.t > 34.0] & int(LOST)) != 0).all()
    assert result.gaps.min() > 3.0 and result.gaps.max() < 5.5  # band (0.2, 7.8) m


def test_the_fallback_none_is_gone(paper_pf):
    """No config needed it (issue 19): a lost term must be replaced by something defined."""
    with pytest.raises(ValueError, match="fallback must be one of"):
        Cooperation(leader_speed_weight=1.0, fallback="none")
    with pytest.raises(
        ConfigError, match=r"cooperative\.fallback: must be one of hold, range_rate"
    ):
        with_cooperative(paper_pf, leader_speed_weight=1.0, fallback="none")


def test_unneeded_information_is_not_flagged():
    c = make(predecessor_speed_weight=1.0)
    c.cooperate(0.0, predecessor_speed=1.0)
    c.step(0.1, 4.0, None, None)  # no leader information ever: not needed
    assert not c.status & LOST


def test_kinematic_range_rate_fallback_holds_without_a_speed_input():
    c = make(predecessor_speed_weight=1.0, timeout=0.1, fallback_filter=0.0, fallback="range_rate")
    c.cooperate(0.0, predecessor_speed=2.0)
    c.step(0.0, 4.0, None, None)
    c.step(0.5, 4.0, None, None)
    assert c.status & LOST and c.v_ff == pytest.approx(2.0)  # the last estimate, held
    c.step(0.6, 4.0, None, 1.5)  # a measured speed: own speed + range rate
    assert c.v_ff == pytest.approx(1.5)


@pytest.mark.parametrize(
    "args",
    [
        (math.nan, 1.0),
        (math.inf, 1.0),
        (None, 1.0),
        (0.0, math.inf),
        (0.0, 1e9),
        (0.0, "fast"),
        (0.0, math.nan, math.nan, None),
    ],
)
def test_bad_messages_are_rejected_counted_and_change_nothing(args):
    c = make(leader_speed_weight=1.0)
    c.cooperate(0.0, leader_speed=3.0)
    c.cooperate(*args)
    assert c.v2v_rejected == 1
    c.step(0.1, 4.0, None, None)
    assert c.v_ff == 3.0


def test_future_stamped_information_is_discarded_and_does_not_block_newer_messages():
    c = make(leader_speed_weight=1.0, timeout=0.5)
    c.cooperate(1e9, leader_speed=30.0)  # a sender's clock far ahead
    c.step(1.0, 4.0, None, None)
    assert c.status & LOST
    c.cooperate(1.0, leader_speed=3.0)
    c.step(1.01, 4.0, None, None)
    assert not c.status & LOST and c.v_ff == 3.0


def test_late_message_does_not_overwrite_a_newer_one_and_bad_accel_counts_zero():
    c = make(leader_speed_weight=1.0)
    c.cooperate(1.0, leader_speed=3.0, leader_accel=1e6)
    c.cooperate(0.5, leader_speed=7.0)
    assert c.v2v_rejected == 1
    c.step(1.5, 4.0, None, None)
    assert c.v_ff == 3.0  # accel 1e6 > max_accel counts 0: no extrapolation


def test_cooperate_and_step_allocate_nothing():
    """(Their bytecode builds no containers: tests/test_allocation.py.)"""
    c = make(
        "dynamic", leader_speed_weight=0.7, predecessor_speed_weight=0.3, leader_accel_gain=500.0
    )

    def run(t0, ticks):
        for k in range(ticks):
            t = t0 + k * 1e-2
            if k % 7:  # some ticks without V2V: aging and fallback exercised
                c.cooperate(t - 0.01, 10.0 + math.sin(t), 0.1, 9.0, 0.2)
            c.step(t, 4.0 + 0.2 * math.sin(t), None, 9.5)

    run(0.0, 1000)
    assert traced_growth(lambda: run(10.0, 20000)) <= 0


# --- the cooperative: section ------------------------------------------------------------------


def test_section_absent_means_the_papers_law(paper_pf):
    assert paper_pf.cooperation is None
    assert paper_pf.controller(1).cooperation is None


def test_section_parsed_and_passed_to_every_controller(paper_pf):
    config = with_cooperative(
        paper_pf, leader_speed_weight=0.8, predecessor_speed_weight=0.2, timeout=1.5
    )
    assert config.cooperation == Cooperation(
        leader_speed_weight=0.8, predecessor_speed_weight=0.2, timeout=1.5
    )
    assert config.controller(3).cooperation is config.cooperation


@pytest.mark.parametrize(
    ("values", "key", "reason"),
    [
        ({"leader_speed_weight": 1.5}, "cooperative.leader_speed_weight", "must be <= 1"),
        ({"leader_speed_weight": -0.1}, "cooperative.leader_speed_weight", "must be >= 0"),
        (
            {"leader_speed_weight": 0.7, "predecessor_speed_weight": 0.7},
            "cooperative",
            "predecessor_speed_weight must be <= 1, got 1.4",
        ),
        ({"timeout": 0}, "cooperative.timeout", "must be > 0"),
        ({"timeout": math.nan}, "cooperative.timeout", "finite"),
        ({"fallback": "brake"}, "cooperative.fallback", "must be one of"),
        ({"extrapolate": "yes"}, "cooperative.extrapolate", "true or false"),
        ({"leader_accel_gain": "x"}, "cooperative.leader_accel_gain", "must be a number"),
        ({"lead_speed": 1.0}, "cooperative.lead_speed", "unknown key"),
    ],
)
def test_section_errors_name_key_and_reason(paper_pf, values, key, reason):
    with pytest.raises(ConfigError) as error:
        with_cooperative(paper_pf, **values)
    message = str(error.value)
    assert message.startswith(f"x.yaml: {key}") and reason in message, message


# --- batch path -------------------------------------------------------------------------------


@pytest.mark.parametrize("fallback", ["hold", "range_rate"])
@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
@pytest.mark.parametrize("architecture", ["pf", "bd"])
def test_batch_equals_vehicle_controllers_with_v2v(paper_pf, mode, architecture, fallback):
    config = with_cooperative(
        paper_pf.replace(mode=mode, architecture=architecture),
        fallback=fallback,
        leader_speed_weight=0.6,
        predecessor_speed_weight=0.4,
        leader_accel_gain=300.0,
        predecessor_accel_gain=100.0,
        timeout=0.05,
    )
    n = config.vehicles
    batch = BatchController(config)
    singles = [config.controller(i) for i in range(1, n + 1)]
    rng = np.random.default_rng(3)
    for k in range(200):
        t = 0.01 * k
        if k % 9 < 5:  # runs of ticks without V2V: both lose it and recover together
            stamp = t - 0.01 * rng.integers(0, 3, n)
            speeds = rng.uniform(0, 20, (2, n))
            accels = rng.uniform(-2, 2, (2, n))
            batch.cooperate(stamp, speeds[0], accels[0], speeds[1], accels[1])
            for i, c in enumerate(singles):
                c.cooperate(stamp[i], speeds[0, i], accels[0, i], speeds[1, i], accels[1, i])
        gaps = 4.0 + 0.3 * rng.standard_normal(n)
        own = rng.uniform(0, 20, n)
        rear = np.append(gaps[1:], np.nan)
        out = batch.step(t, gaps, None, own)
        expected = [c.step(t, gaps[i], rear[i], own[i]) for i, c in enumerate(singles)]
        np.testing.assert_allclose(out, expected, rtol=1e-10, atol=1e-9)
        assert batch.flags.tolist() == [c.flags for c in singles]


# --- the simulated channel (its statistics: tests/test_v2v_channel.py) -----------------------


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"delay": -1}, "delay"),
        ({"loss": 1.0}, "loss"),
        ({"loss": "some"}, "loss"),
        ({"lost_after": 30, "restored_at": 20}, "restored_at"),
        ({"jiter": 0.1}, "jiter"),
    ],
)
def test_v2v_spec_errors(paper_pf, values, key):
    with pytest.raises(ConfigError, match=f"simulation.v2v.{key}"):
        v2v_spec(paper_pf, values)


def test_every_reader_of_the_simulation_section_accepts_and_validates_v2v(paper_pf):
    from ppc_embedded.sim.scenario import simulation_spec

    good = paper_pf.replace("simulation", v2v={"delay": 0.1, "loss": 0.2})
    assert simulation_spec(good).duration == simulation_spec(paper_pf).duration
    with pytest.raises(ConfigError, match=r"simulation\.v2v\.loss"):
        simulation_spec(paper_pf.replace("simulation", v2v={"loss": 2.0}))


def test_simulation_with_v2v_outage_flags_degrades_and_recovers(paper_pf):
    from ppc_embedded.sim.engine import simulate

    config = with_cooperative(
        paper_pf.replace(vehicles=3).replace("simulation", duration=6.0),
        leader_speed_weight=1.0,
        timeout=0.2,
    )
    v2v = V2VSpec(rate_hz=None, delay=0.05, lost_after=2.0, restored_at=4.0)  # every tick
    result = simulate(config, backend="batch", v2v=v2v, record_hz=100)
    lost = (result.flags & int(LOST)) != 0
    t = result.t
    # the last message before the outage left at 1.94 s: lost once older than 0.2 s
    assert not lost[(t > 0.5) & (t < 2.1)].any()
    assert lost[(t > 2.2) & (t < 4.0)].all()  # degraded during the outage
    assert not lost[t > 4.05].any()  # recovered
    vehicles = simulate(config, backend="vehicles", v2v=v2v, record_hz=100)
    np.testing.assert_allclose(vehicles.positions, result.positions, rtol=0, atol=1e-9)
    assert (vehicles.flags == result.flags).all()


def test_v2v_section_in_the_yaml_is_used(paper_pf):
    from ppc_embedded.sim.engine import simulate

    config = with_cooperative(
        paper_pf.replace(vehicles=2).replace("simulation", duration=1.0, v2v={"lost_after": 0.0}),
        leader_speed_weight=1.0,
    )
    result = simulate(config, backend="batch", record_hz=100)
    assert ((result.flags & int(LOST)) != 0).all()  # never received
