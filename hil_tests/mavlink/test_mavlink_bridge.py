"""The rest of the MAVLink bridge: BD over MAVLink, the node's run-file CSV, the PX4 path.

Lock-step runs on the emulated autopilots of ``config/ir_robots_50hz.yaml`` and of its BD
variant (``ir_robots_bd_50hz.yaml`` here: the PF gains do not hold BD funnels even in the
simulator, so BD has its own ``ppc tune`` result).
"""

from __future__ import annotations

import math

import numpy as np
from mavlink_hil import HERE, Platoon, run_lockstep

from bridges.mavlink.autopilot import RoverParams
from bridges.mavlink.node import STATES, NodeRunCsv
from bridges.mavlink.protocol import PX4_HOLD, PX4_OFFBOARD
from ppc_embedded import load_config
from ppc_embedded.cli import main
from ppc_embedded.sim.runfile import read_run

BD_CONFIG = HERE / "ir_robots_bd_50hz.yaml"  # the robot experiment, BD, tuned by `ppc tune`


def test_bidirectional_platoon_over_mavlink_with_a_node_csv(platoon_factory, tmp_path):
    """BD: followers 1..3 also use their rear rangefinder (YAW_180); node 2 records a CSV."""
    config = load_config(BD_CONFIG)
    platoon: Platoon = platoon_factory(config)
    paths = [tmp_path / f"node{i}.csv" for i in range(1, 5)]
    recorders = [NodeRunCsv(str(p), config, i) for i, p in enumerate(paths, start=1)]
    for i, (node, recorder) in enumerate(zip(platoon.nodes, recorders, strict=True), start=1):
        node.on_tick = lambda row, ticks=platoon.ticks[i], recorder=recorder: (
            ticks.append(row),
            recorder(row),
        )
    path, ticks = paths[1], platoon.ticks[2]
    truth: list[tuple[float, float, float]] = []  # plant t, p1, p2 (the positions it streamed)
    platoon.hooks.append(lambda plant: truth.append((plant.t, *plant.plant.p[1:3])))
    try:
        run_lockstep(platoon, 16.0)
    finally:
        for recorder in recorders:
            recorder.close()
    platoon.assert_paper_guarantees()
    for i, n in enumerate(platoon.nodes, start=1):
        assert n.bidirectional == (i < 4)
        rear = [r.rear for r in platoon.ticks[i] if r.state == "active"]
        if i < 4:
            assert all(g is not None for g in rear), f"node {i} lost its rear range"
            assert n.input_rate("rear") > 45.0
        else:
            assert all(g is None for g in rear)

    run = read_run(path)
    assert run["p"].shape == (len(ticks), 5) and run["gap"].shape == (len(ticks), 4)
    active = run["state"][:, 1] == STATES.index("active")
    assert active.sum() > 0.5 * len(ticks)
    p = run["p"][active]
    assert np.all(np.isnan(p[:, [0, 4]]))  # node 2 knows p1, p2 (its own) and p3 only
    assert np.allclose(p[:, 1] - p[:, 2], run["gap"][active, 1])
    assert np.all(np.isfinite(p[:, 3]))  # from its rear range
    assert np.allclose(run["u"][active, 1], [r.command for r in ticks if r.state == "active"])
    assert np.all(run["flags"][:, [0, 2, 3]] == -1)
    # its own position is the autopilot's LOCAL_POSITION_NED: the plant's p2 of a recent step
    t_true, p2_true = np.array(truth)[:, 0], np.array(truth)[:, 2]
    index = np.searchsorted(t_true, run["t"][active]) - 1
    assert np.all(np.abs(p[:, 2] - p2_true[np.clip(index, 0, None)]) < 0.02)

    # the nodes' logs of this lock-step run, merged, are judged like a simulation by ppc plot
    out = tmp_path / "plot"
    assert main(["plot", str(BD_CONFIG), *map(str, paths), "--out", str(out)]) == 0
    assert (out / "errors.png").stat().st_size > 10_000
    assert main(["plot", str(BD_CONFIG), str(path)]) == 2  # one node's log: followers missing


def test_px4_offboard_path(hil_config, platoon_factory, leader_csv):
    """PX4: the node streams before asking for OFFBOARD, retries until PX4 accepts it, drives,
    and after a 2 s radio loss PX4 has left OFFBOARD for HOLD: the node stands by."""
    leader = leader_csv([(0, 0.3), (3.0, 0.3), (3.5, 0.0), (60, 0.0)])
    config = hil_config.replace("platoon", vehicles=1).replace("simulation", leader=leader)
    params = RoverParams(wp_speed=0.5, init_time=0.0, position_time=0.0, min_interval=0.02)
    platoon = platoon_factory(
        config, autopilot="px4", params=params, node_options=lambda i: {"set_mode": PX4_OFFBOARD}
    )
    plant, node = platoon.plant, platoon.nodes[0]
    cut: list[float] = []

    def radio_loss(p) -> None:
        if p.leader_started is not None and p.t >= p.leader_started + 5.0 and not cut:
            cut.append(p.t)
            p.blackout(1, 2.0)

    platoon.hooks.append(radio_loss)
    run_lockstep(platoon, 14.0)
    ap = plant.autopilots[0]
    reports = " | ".join(node.reports)
    assert "set mode OFFBOARD TEMPORARILY_REJECTED" in reports  # asked before 1 s of stream
    assert "set mode OFFBOARD done" in reports and "engaged, front gap" in reports
    active = [r for r in platoon.ticks[1] if r.state == "active"]
    assert len(active) > 5 * config.rate_hz and all(r.margin > 0 for r in active)
    assert cut and ap.mode == PX4_HOLD and ap.armed  # offboard loss: HOLD
    assert node.state == "standby" and node.custom_mode == PX4_HOLD  # it saw the HOLD
    assert "autopilot link restored" in reports
    assert all(r.command == 0.0 for r in platoon.ticks[1] if r.t > cut[0] + 2.5)
    assert math.isfinite(platoon.steps[-1].gaps[0])
