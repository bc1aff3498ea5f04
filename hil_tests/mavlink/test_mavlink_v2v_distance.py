"""The distance error to the leader over MAVLink V2V (``cooperative.leader_distance_weight``): every
node broadcasts its controller's ``distance_error`` as DEBUG_VECT "PPC_DIST", the plant routes it
as ArduPilot's routing would and sends follower 1 the leader's 0, and each follower feeds its
predecessor's into ``VehicleController.cooperate(stamp, predecessor_distance=...)`` (lock-step)."""

from __future__ import annotations

import numpy as np
import pytest
from mavlink_hil import Platoon, run_lockstep
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_mavlink_v2v import v2v_platoon

from ppc_embedded import Status
from ppc_embedded.config import ConfigError

#: The leader's speed fed forward (needed to bring a received distance error to now), the
#: predecessor's distance error relayed with weight 1; on loss the range-rate fallback.
COOPERATIVE = {
    "leader_speed_weight": 1.0,
    "leader_distance_weight": 1.0,
    "timeout": 0.5,
    "fallback": "range_rate",
}
SETTLE = 1.0  # s after engagement before the relayed chain is complete (one hop per tick)
COMPARED = 5.0  # s after SETTLE compared with the truth: while the start-up error is large


def distance_platoon(hil_config, platoon_factory, cooperative: dict) -> Platoon:
    """The V2V platoon of test_mavlink_v2v with ``cooperative``, recording each active tick's
    ``controller.distance_error`` in ``platoon.distances[i]`` and the type of every message
    the nodes send (``platoon.sent[i]``) and the leader broadcasts (``platoon.sent[0]``)."""
    try:
        platoon = v2v_platoon(hil_config, platoon_factory, cooperative=cooperative)
    except ConfigError as exc:
        if "leader_distance_weight: needs architecture" in str(exc):
            pytest.skip(f"the controller refuses leader_distance_weight in kinematic mode: {exc}")
        raise
    platoon.distances, platoon.sent = {}, {0: []}
    for node in platoon.nodes:
        i = node.options.vehicle
        platoon.distances[i], platoon.sent[i] = [], []
        node.on_tick = _recording_ticks(node, platoon.distances[i])
        node.link.send = _recording_sends(node.link.send, platoon.sent[i])
    route, parser = platoon.plant._route, mavlink.MAVLink(None)

    def leader_route(source, frame: bytes) -> None:
        if source is None:
            platoon.sent[0].append(parser.parse_char(frame).get_type())
        route(source, frame)

    platoon.plant._route = leader_route
    return platoon


def _recording_ticks(node, rows: list[tuple[float, float]]):
    ticks = node.on_tick

    def on_tick(record) -> None:
        ticks(record)
        if record.state == "active":
            rows.append((record.t, node.controller.distance_error))

    return on_tick


def _recording_sends(send, types: list[str]):
    def recorded(msg) -> None:
        types.append(msg.get_type())
        send(msg)

    return recorded


def test_distance_errors_reach_every_follower(hil_config, platoon_factory):
    """Started 0.07 m behind the desired gap each, follower i is 0.07 i m behind the leader (a
    start ``ppc check`` passes with this relay; 0.1 m loses the funnel in simulation): its
    relayed distance error follows the true sum of gap errors 1..i, with no bias and no more
    noise than one range sample per hop (simulation.sensor.noise, 0.01 m: RMS 0.01 sqrt(i))."""
    started_apart = hil_config.replace("simulation", initial={"gaps": 0.27, "speeds": 0.0})
    platoon = distance_platoon(started_apart, platoon_factory, COOPERATIVE)
    run_lockstep(platoon, 16.0)
    platoon.assert_paper_guarantees()
    assert platoon.sent[0].count("DEBUG_VECT") == platoon.sent[0].count("LOCAL_POSITION_NED_COV")
    true_gaps = {round(s.t, 6): s.gaps for s in platoon.steps}
    nodes = platoon.nodes
    d0 = np.array([platoon.config.funnel(node.options.vehicle).desired_gap for node in nodes])
    noise = platoon.config.raw["simulation"]["sensor"]["noise"]
    for node in nodes:
        i = node.options.vehicle
        assert node.relays_distance and node.v2v_distances > 0, f"node {i}"
        active = [r for r in platoon.ticks[i] if r.state == "active"]
        settled = [r for r in active if r.t >= node.engaged_at + SETTLE]
        assert settled and not any(r.flags & Status.V2V_LOST for r in settled), f"node {i}"
        assert platoon.sent[i].count("DEBUG_VECT") >= len(settled), f"node {i}"
        assert node.controller.v2v_rejected == 0
        rows = [
            (e, float(np.sum(true_gaps[round(t, 6)][:i] - d0[:i])))
            for t, e in platoon.distances[i]
            if 0 <= t - node.engaged_at - SETTLE <= COMPARED and round(t, 6) in true_gaps
        ]
        relayed, true = np.array(rows).T
        assert len(rows) > 100 and true.mean() > 0.004 * i, f"node {i}: the check sees no error"
        error = relayed - true
        rms = float(np.sqrt(np.mean(error**2)))
        assert abs(error.mean()) < 0.005, f"node {i}: relayed distance biased {error.mean():.4f} m"
        assert rms < 1.5 * noise * np.sqrt(i), f"node {i}: RMS {rms:.4f} m off the true one"


def test_a_stale_distance_is_a_lost_v2v(hil_config, platoon_factory):
    """Node 2's distance errors stop for 1 s (its states go on): node 3 falls back from 0.5 s
    (cooperative.timeout) after, and is back when they are; node 4 keeps receiving node 3's."""
    platoon = distance_platoon(hil_config, platoon_factory, COOPERATIVE)
    plant, cut = platoon.plant, []

    def cut_after_start(plant) -> None:
        if plant.leader_started is not None and plant.t >= plant.leader_started + 6 and not cut:
            cut.append(plant.t)

    platoon.hooks.append(cut_after_start)
    send = platoon.nodes[1].link.send

    def drop_distances(msg) -> None:
        if not (cut and plant.t < cut[0] + 1.0 and msg.get_type() == "DEBUG_VECT"):
            send(msg)

    platoon.nodes[1].link.send = drop_distances
    run_lockstep(platoon, 12.0)
    platoon.assert_paper_guarantees()
    lost = {
        i: [r.t for r in ticks if r.flags & Status.V2V_LOST] for i, ticks in platoon.ticks.items()
    }
    late = {i: [t for t in times if t > cut[0]] for i, times in lost.items()}
    assert late[3] and min(late[3]) > cut[0] + 0.45 and max(late[3]) < cut[0] + 1.1
    assert not late[1] and not late[2] and not late[4], late


def test_no_distance_on_the_wire_without_leader_distance(hil_config, platoon_factory):
    """leader_distance 0: the same V2V platoon sends and reads no DEBUG_VECT at all."""
    plain = {key: value for key, value in COOPERATIVE.items() if key != "leader_distance_weight"}
    platoon = distance_platoon(hil_config, platoon_factory, plain)
    run_lockstep(platoon, 6.0)
    assert "DEBUG_VECT" not in platoon.sent[0] and "LOCAL_POSITION_NED_COV" in platoon.sent[0]
    for node in platoon.nodes:
        i = node.options.vehicle
        assert "DEBUG_VECT" not in platoon.sent[i], f"node {i}"
        assert node.v2v_received > 0 and node.v2v_distances == 0  # the states still flow
