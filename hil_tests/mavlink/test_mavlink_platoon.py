"""The paper's robot experiment (Section VI) over MAVLink: 4 rovers, emulated ArduPilot GUIDED.

Config: ``config/ir_robots_50hz.yaml``, the robot experiment (Delta* = 0.2 m, Delta_col =
0.05 m, Delta_con = 0.65 m, 50 Hz, |v| <= 0.5 m/s) tuned by ``ppc tune`` for 1 cm sensor noise
(kp about 0.01 and a wider steady-state bound than the paper's kp = 0.001, which is poor at
50 Hz with noise): leader at 0.3 m/s, infrared sensors 5-65 cm, and DISTANCE_SENSOR's 1 cm
resolution. The long scenarios run lock-step (deterministic, load-independent).
"""

from __future__ import annotations

import numpy as np
from mavlink_hil import Platoon, run_lockstep

ROVER_HOLD = 4
GUIDED = 15
RUN = 20.0  # s of plant time: ~3 s to arm/engage, then the paper's 18 s run (minus 1 s)


def test_robot_experiment_holds_funnels_and_requests_streams(hil_config, platoon_factory):
    platoon: Platoon = platoon_factory(hil_config)
    run_lockstep(platoon, RUN)
    platoon.assert_paper_guarantees()
    for ap in platoon.plant.autopilots:
        assert ap.mode == GUIDED and ap.armed
        assert all(interval == 1 / hil_config.rate_hz for interval in ap.intervals.values())
        assert ap.accepted > 0.8 * RUN * hil_config.rate_hz  # set-points at the control rate
    assert platoon.plant.lockstep_timeouts == 0
    final = platoon.steps[-1].v
    assert np.all(np.abs(final[1:] - 0.3) < 0.1), f"followers do not track 0.3 m/s: {final}"


def test_leader_braking_to_a_stop(hil_config, platoon_factory, leader_csv):
    leader = leader_csv([(0, 0.3), (6, 0.3), (8, 0.0), (30, 0.0)])
    config = hil_config.replace("simulation", leader=leader)
    platoon = platoon_factory(config)
    run_lockstep(platoon, 16.0)
    platoon.assert_paper_guarantees()
    # The platoon stands: over the last 2 s the followers only jitter with the sensor noise
    # (1 cm, amplified down the string: RMS 0.019-0.039 m/s, the largest of the 100 samples up
    # to 0.125 m/s at follower 4, about 3 sigma; a bound on that maximum held or not with the
    # noise's alignment, so the jitter is bounded by its RMS).
    last = np.array([s.v for s in platoon.steps[-2 * int(config.rate_hz) :]])
    assert np.all(np.abs(last.mean(axis=0)) < 0.01), f"not stopped: {last.mean(axis=0)}"
    rms = np.sqrt((last**2).mean(axis=0))
    assert np.all(rms < 0.05), f"not stopped: RMS speeds {rms} m/s"


def test_rover_reverses_when_predecessor_backs_up(hil_config, platoon_factory, leader_csv):
    leader = leader_csv([(0, 0.3), (4, 0.3), (6, -0.1), (9, -0.1), (11, 0.0), (30, 0.0)])
    config = hil_config.replace("simulation", leader=leader)
    platoon = platoon_factory(config)
    run_lockstep(platoon, 16.0)
    platoon.assert_paper_guarantees()
    v = np.array([s.v for s in platoon.after_leader_start()])
    assert v[:, 1:].min() < -0.05, "no follower backed up"
    headings = np.array([s.headings for s in platoon.steps])
    assert np.abs(headings).max() < 1e-9, "a rover turned around instead of reversing"


def test_funnel_violation_stops_and_holds(hil_config, platoon_factory):
    """Rover 2 is pushed 0.1 m behind its predecessor: outside its funnel, so v = 0 and HOLD."""

    def push(plant):
        started = plant.leader_started
        if started is not None and plant.t >= started + 3.0 and not pushed:
            pushed.append(plant.t)
            plant.plant.p[2] = plant.plant.p[1] - 0.1

    pushed: list[float] = []
    platoon = platoon_factory(
        hil_config, node_options=lambda i: {"failsafe_hold": True} if i == 2 else {}
    )
    platoon.hooks.append(push)
    run_lockstep(platoon, 10.0)
    assert pushed
    node = platoon.nodes[1]
    assert node.state == "standby"  # HOLD took it out of GUIDED: the fault is handed over
    assert any("funnel violation: v=0 then HOLD" in text for text in node.reports)
    assert platoon.plant.autopilots[1].mode == ROVER_HOLD
    faults = [r for r in platoon.ticks[2] if r.state == "fault"]
    assert faults and all(r.command == 0.0 for r in faults)
    assert abs(platoon.steps[-1].v[2]) < 0.01, "rover 2 did not stop"
