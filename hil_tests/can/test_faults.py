"""Fault injection on the robot experiment (lock-step): what the platoon and the status report."""

from __future__ import annotations

import numpy as np
import pytest
from can_hil import assert_gaps_within, config_path, funnel_margins

from bridges.can.codec import NodeState
from bridges.can.plant import Dropout, Faults
from ppc_embedded import Status

HELD = int(Status.INPUT_HELD)
TIMEOUT = int(Status.INPUT_TIMEOUT)
FRONT_INVALID = int(Status.FRONT_GAP_INVALID)


def flags_of(s, vehicle, start=-np.inf, stop=np.inf):
    window = (s["t"] >= start) & (s["t"] < stop)
    column = s["flags"][window, vehicle - 1]
    return column[column >= 0].astype(int)


@pytest.mark.vcan
def test_frame_loss(platoon):
    """10 % of sensor and command frames lost, 12 s: every guarantee holds (gaps within
    [Delta_col, Delta_con], true gaps inside the funnels) and the nodes count the lost frames
    from the rolling counters."""
    p = platoon("robots_hil.yaml", faults=Faults(frame_loss=0.1))
    p.run(12.0)
    s = p.states()
    assert_gaps_within(p.config, s["gap"])
    assert funnel_margins(p.config, s["t"], s["gap"]).min() > 0.0
    assert p.plant.counters.dropped > 0.05 * p.plant.counters.commands
    assert all(node.codec.lost > 0 for node in p.nodes.values())
    assert all(node.state == NodeState.ENGAGED for node in p.nodes.values())


def test_delay_50ms(platoon):
    """Range frames arrive 50 ms late, 12 s. Measured: the gaps stay well inside [0.05, 0.65] m
    (0.15-0.40 m) and followers 1-2 keep their funnels, but followers 3-4 leave theirs (the
    paper's analysis has no delay; kp = 0.02 at 50 Hz has no margin for a 50 ms loop delay).
    What must hold: the constraints, no input timeout (late is not missing), and the status
    frames of every follower that left its funnel report FUNNEL_VIOLATION and a margin < 0."""
    p = platoon("robots_hil.yaml", faults=Faults(sensor_delay=0.05))
    p.run(12.0)
    s = p.states()
    assert_gaps_within(p.config, s["gap"])
    margins = funnel_margins(p.config, s["t"], s["gap"])
    assert margins[:, :2].min() > 0.0
    engaged = s["t"] > 0.2
    for vehicle in range(1, 5):
        assert not np.any(flags_of(s, vehicle, 0.2) & TIMEOUT)
        if margins[engaged, vehicle - 1].min() < 0.0:
            assert np.any(flags_of(s, vehicle) & int(Status.FUNNEL_VIOLATION))
            assert s["margin"][engaged, vehicle - 1].min() < 0.0
    assert margins[:, 3].min() < 0.0  # the measured finding above; update if tuning improves


@pytest.mark.vcan
def test_sensor_dropout_times_out_and_recovers(platoon):
    """Follower 2's front sensor is silent for 1 s from t = 5 s. Status must report the input
    held (FRONT_GAP_INVALID | INPUT_HELD) and then timed out (INPUT_TIMEOUT: safe command
    0 m/s), and the timeout must clear after the sensor returns; the gaps never leave
    [0.05, 0.65] m and the funnels are held again 3 s after."""
    p = platoon("robots_hil.yaml", faults=Faults(dropouts=(Dropout(2, 5.0, 1.0),)))
    p.run(12.0)
    s = p.states()
    assert_gaps_within(p.config, s["gap"])
    during = flags_of(s, 2, 5.0, 6.1)
    assert np.any(during & HELD) and np.any(during & FRONT_INVALID)
    assert np.any(during & TIMEOUT)
    command = s["u"][(s["t"] > 5.5) & (s["t"] < 6.0), 1]
    assert np.all(command == p.config.guards.safe_command)
    assert not np.any(flags_of(s, 2, 6.5) & TIMEOUT)  # held single dropouts (2 %) remain
    assert not np.any(flags_of(s, 1) & TIMEOUT)  # the others never time out
    late = s["t"] > 9.0
    assert funnel_margins(p.config, s["t"][late], s["gap"][late]).min() > 0.0


@pytest.mark.vcan
def test_garbage_frames_are_counted_and_ignored(platoon):
    """A garbage frame on 30 % of ticks (bad checksum, wrong length, replayed counter, unknown
    id): nodes count and ignore them, never crash, and the platoon keeps its guarantees."""
    p = platoon("robots_hil.yaml", faults=Faults(garbage=0.3))
    p.run(10.0)
    s = p.states()
    assert_gaps_within(p.config, s["gap"])
    assert funnel_margins(p.config, s["t"], s["gap"]).min() > 0.0
    sent = p.plant.counters.garbage
    assert sent["checksum"] and sent["length"] and sent["replay"]
    errors = sum((node.codec.errors for node in p.nodes.values()), start=type(sent)())
    assert errors["checksum"] and errors["length"] and errors["repeated"]
    assert all(node.callback_errors == 0 for node in p.nodes.values())
    assert all(node.state == NodeState.ENGAGED for node in p.nodes.values())


def test_node_restarted_mid_run(platoon):
    """Node 3 stops at t = 6 s and a fresh node takes over 1 s later. While it is gone, the
    plant stops waiting for it and its actuator falls back to the safe command; the new node
    re-engages (A1 holds), and the gaps never leave [0.05, 0.65] m."""
    p = platoon("robots_hil.yaml", wait_timeout=0.2)
    p.run(6.0)
    p.stop_node(3)
    p.run(1.0)
    assert p.plant.counters.missing[3] >= 1
    node = p.start_node(3)
    p.run(6.0)
    s = p.states()
    assert_gaps_within(p.config, s["gap"])
    gone = (s["t"] > 6.5) & (s["t"] < 7.0)
    assert np.all(s["u"][gone, 2] == p.config.guards.safe_command)
    assert node.state == NodeState.ENGAGED
    assert s["state"][-1, 2] == int(NodeState.ENGAGED)


def test_node_refuses_to_engage_while_a1_fails(platoon, caplog):
    """A measured front gap beyond Delta_con at engagement (ideal sensors here, so the reading is
    valid): the node sends the safe command with State = refused and logs why; once the gap is
    inside (Delta_col, Delta_con) it engages."""
    from ppc_embedded import load_config

    config = load_config(config_path("robots_hil.yaml")).replace("simulation", sensor={})
    p = platoon("", config=config)
    node = p.nodes[1]
    world = p.plant.world
    world.p[1:] -= 0.5  # follower 1 starts 0.8 m behind the leader
    with caplog.at_level("WARNING", logger="bridges.can.node"):
        p.run(0.2)
    assert node.state == NodeState.REFUSED and not node.controller.engaged
    assert "Assumption A1" in caplog.text and "vehicle 1" in caplog.text
    assert p.plant.applied[0] == config.guards.safe_command
    world.p[1:] += world.p[0] - world.p[1] - 0.2
    p.run(0.2)
    assert node.state == NodeState.ENGAGED and node.refusal == []
    s = p.states()
    assert int(NodeState.REFUSED) in s["state"][:, 0]
    assert s["state"][-1, 0] == int(NodeState.ENGAGED)
