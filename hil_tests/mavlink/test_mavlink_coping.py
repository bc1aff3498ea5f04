"""The node against an autopilot that behaves like ArduPilot SITL (lock-step, deterministic).

The emulated autopilot's defaults are the real one's where the node depends on it (measured on
SITL, bridges/mavlink/autopilot.py): INITIALISING for ``init_time`` s (a mode asked then is
undone, arming refused), the RC mode switch setting MANUAL right after, arming refused until
``position_time``, stream intervals under 50 ms denied. The node must ask only after the
start-up, retry what is refused, fall back to the rates it can get, refuse to engage on inputs
too slow for its config, and keep a fault until the operator clears it.
"""

from __future__ import annotations

import math

from mavlink_hil import Platoon, run_lockstep
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.autopilot import RoverParams
from bridges.mavlink.engage import SETTLE
from bridges.mavlink.link import Link
from bridges.mavlink.protocol import GUIDED, HOLD

READY_TIMES = {"init_time": 0.0, "position_time": 0.0}  # past the start-up period
STREAM_IDS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR,
)


def one_follower(config, rate_hz: float, leader: dict | None = None):
    """The robot config with one follower, the controller and its sensor at ``rate_hz``."""
    config = config.replace("platoon", vehicles=1, rate_hz=rate_hz)
    simulation = {"sensor": {**config.raw["simulation"]["sensor"], "rate_hz": rate_hz}}
    if leader is not None:
        simulation["leader"] = leader
    return config.replace("simulation", **simulation)


def stopping_leader(leader_csv) -> dict:
    """0.3 m/s, stopping 3.5 s after its start (so a stopped follower's gap stays sane)."""
    return leader_csv([(0, 0.3), (3.0, 0.3), (3.5, 0.0), (60, 0.0)])


def test_nothing_is_asked_until_the_start_up_is_over(hil_config, platoon_factory):
    """Started together with an autopilot that is INITIALISING for 5 s (SITL: 1.37 s), whose RC
    mode switch sets MANUAL 0.42 s after that: the node asks for GUIDED and arming only once the
    start-up is over and settled, so nothing it asks is undone or refused."""
    config = one_follower(hil_config, 20.0)
    params = RoverParams(wp_speed=0.5, init_time=5.0, position_time=5.0)
    platoon: Platoon = platoon_factory(config, params=params)
    run_lockstep(platoon, 14.0)
    ap, node = platoon.plant.autopilots[0], platoon.nodes[0]
    assert ap.guided and ap.armed
    assert ap.denied == 0, node.reports  # no "System not initialised", no revert to fight
    assert not any("did not hold" in r or "FAILED" in r for r in node.reports), node.reports
    assert node.engaged_at is not None and node.engaged_at >= 5.0 + 0.42 + SETTLE
    platoon.assert_paper_guarantees()


def test_arming_retried_until_the_autopilot_has_a_position(hil_config, platoon_factory):
    """EKF3 without GPS yet (SITL: 41 s): GUIDED is accepted disarmed, arming is refused
    ("Arm: AHRS: waiting for home") until the position comes; every refusal is reported, the
    node retries with back-off and engages once armed."""
    config = one_follower(hil_config, 20.0)
    params = RoverParams(wp_speed=0.5, position_time=12.0)
    platoon: Platoon = platoon_factory(config, params=params)
    run_lockstep(platoon, 20.0)
    ap, node = platoon.plant.autopilots[0], platoon.nodes[0]
    assert ap.guided and ap.armed
    refusals = [r for r in node.reports if "arm FAILED: Arm: AHRS: waiting for home" in r]
    assert len(refusals) >= 2, node.reports
    assert ap.denied == len(refusals)  # every refusal reported
    assert any("arm done (attempt" in r for r in node.reports)
    assert node.engaged_at is not None and node.engaged_at >= 12.0
    platoon.assert_paper_guarantees()


def test_arm_request_given_up_after_its_deadline(hil_config, platoon_factory):
    config = one_follower(hil_config, 20.0)
    params = RoverParams(wp_speed=0.5, position_time=math.inf)
    platoon = platoon_factory(config, params=params, node_options=lambda i: {"arm_deadline": 3.0})
    run_lockstep(platoon, 9.0)
    ap, node = platoon.plant.autopilots[0], platoon.nodes[0]
    assert ap.guided and not ap.armed  # GUIDED held (disarmed: accepted without a position)
    gave_up = [r for r in node.reports if "arm gave up after" in r]
    assert len(gave_up) == 1, node.reports
    assert sum("arm FAILED" in r for r in node.reports) >= 2
    assert node.state == "standby" and node.engaged_at is None


def test_denied_stream_rates_fall_back_and_the_node_refuses_slow_inputs(
    hil_config, platoon_factory
):
    """A 50 Hz config on an autopilot that streams at most at 20 Hz: no engagement."""
    platoon = platoon_factory(hil_config, params=RoverParams(wp_speed=0.5, **READY_TIMES))
    run_lockstep(platoon, 6.0)
    for ap, node in zip(platoon.plant.autopilots, platoon.nodes, strict=True):
        assert all(ap.intervals[m] == 0.05 for m in STREAM_IDS)  # the fastest accepted
        assert node.stream_intervals == dict.fromkeys(STREAM_IDS, 0.05)
        assert any("DISTANCE_SENSOR at 20 Hz (faster denied)" in r for r in node.reports)
        assert 19.0 < node.input_rate("front") < 21.0  # measured, not assumed
        assert 19.0 < node.input_rate("speed") < 21.0
        refusals = [r for r in node.reports if "not engaging: front range at" in r]
        assert len(refusals) == 1 and "< 50 Hz" in refusals[0], node.reports
        assert node.engaged_at is None
        ticks = platoon.ticks[node.options.vehicle]
        assert all(r.state != "active" and r.command == 0.0 for r in ticks)


def test_a_20hz_config_engages_on_the_same_autopilot(hil_config, platoon_factory):
    config = one_follower(hil_config, 20.0)
    platoon = platoon_factory(config, params=RoverParams(wp_speed=0.5, **READY_TIMES))
    run_lockstep(platoon, 8.0)
    node = platoon.nodes[0]
    assert node.stream_intervals == dict.fromkeys(STREAM_IDS, 0.05)
    assert not any("faster denied" in r or "not engaging" in r for r in node.reports)
    platoon.assert_paper_guarantees()


def push_into_fault(platoon: Platoon, at: float, then=None) -> list[float]:
    """3 s after the leader starts, move rover 1 to 0.1 m behind the leader (funnel lost)."""
    pushed: list[float] = []

    def hook(plant) -> None:
        started = plant.leader_started
        if started is None:
            return
        if not pushed and plant.t >= started + at:
            pushed.append(plant.t)
            plant.plant.p[1] = plant.plant.p[0] - 0.1
        elif pushed and then is not None:
            then(plant, plant.t - pushed[0])

    platoon.hooks.append(hook)
    return pushed


def test_fault_is_kept_while_in_guided_and_cleared_by_mav_cmd_user_1(
    hil_config, platoon_factory, leader_csv
):
    platoon = platoon_factory(one_follower(hil_config, 50.0, stopping_leader(leader_csv)))
    node = platoon.nodes[0]
    sent: list[float] = []
    operators: list[Link] = []  # a GCS; made once the node's port is bound (after its first send)

    def clear(plant, since: float) -> None:
        if since >= 1.0 and not sent:
            sent.append(plant.t)
            url = f"udpout:127.0.0.1:{node.link.local_port}"
            operators.append(Link(url, source_system=255, source_component=190))
            operators[0].send(
                mavlink.MAVLink_command_long_message(
                    1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER, mavlink.MAV_CMD_USER_1, 0,
                    0, 0, 0, 0, 0, 0, 0,
                )
            )  # fmt: skip

    pushed = push_into_fault(platoon, 3.0, clear)
    try:
        run_lockstep(platoon, 12.0)
    finally:
        for operator in operators:
            operator.close()
    assert pushed and sent
    ticks = platoon.ticks[1]
    faults = [r for r in ticks if r.state == "fault"]
    assert faults and all(r.command == 0.0 for r in faults)
    assert platoon.plant.autopilots[0].guided  # it never left GUIDED: only the command cleared
    reports = " | ".join(node.reports)
    assert "funnel violation: v=0" in reports and "latched" in reports
    assert "fault cleared (MAV_CMD_USER_1)" in reports
    assert reports.count("engaged, front gap") == 2  # re-engaged after the start-up checks
    last_fault = max(r.t for r in faults)
    assert any(r.state == "active" and r.t > last_fault for r in ticks)
    assert ticks[-1].state == "active"


def test_fault_is_never_cleared_silently(hil_config, platoon_factory, leader_csv):
    """No operator action: the fault holds v = 0 to the end, though the gap is back in range."""
    platoon = platoon_factory(one_follower(hil_config, 50.0, stopping_leader(leader_csv)))
    pushed = push_into_fault(platoon, 3.0)
    run_lockstep(platoon, 10.0)
    assert pushed
    after = [r for r in platoon.ticks[1] if r.t > pushed[0] + 0.1]
    assert after and all(r.state == "fault" and r.command == 0.0 for r in after)
    assert abs(platoon.steps[-1].gaps[0] - 0.2) < 0.1  # the gap came back: still no resume
    assert not any("fault cleared" in r for r in platoon.nodes[0].reports)


def test_fault_cleared_by_re_entering_guided(hil_config, platoon_factory, leader_csv):
    """The operator switches to HOLD and, once the node saw it, back to GUIDED."""
    platoon = platoon_factory(one_follower(hil_config, 50.0, stopping_leader(leader_csv)))
    node = platoon.nodes[0]

    def operator(plant, since: float) -> None:  # mode changes as from a GCS
        ap = plant.autopilots[0]
        if since >= 0.3 and ap.mode == GUIDED and node.state == "fault":
            ap.handle(mavlink.MAVLink_set_mode_message(1, 1, HOLD), plant.t)
        elif ap.mode == HOLD and node.state == "standby":
            ap.handle(mavlink.MAVLink_set_mode_message(1, 1, GUIDED), plant.t)

    pushed = push_into_fault(platoon, 3.0, operator)
    run_lockstep(platoon, 12.0)
    assert pushed
    reports = " | ".join(node.reports)
    assert "fault cleared (re-entered GUIDED)" in reports
    assert reports.count("engaged, front gap") == 2
    assert platoon.ticks[1][-1].state == "active"
