"""The shipped rover config on real ArduPilot Rover SITL: 1, 2 and 4 followers behind a SITL
leader that starts, cruises, changes speed and stops (issue 18, scenario a).

Each follower runs its node (``MavlinkNode``, ``--no-reverse`` as the config's
``simulation.vehicle.reverse: false`` requires), started at power-up with ``--arm --set-mode
GUIDED``, on its autopilot's SERIAL1 (the node's UART); the ranges come from
the autopilot's own DISTANCE_SENSOR stream (a MAVLink rangefinder fed the true distance), the
leader's state over the telemetry radios (sitl_harness.py). The leader is driven with the
set-points of ``config/ardupilot_rover_leader_command.csv`` from the moment the last node
engaged, the time base of the config's simulation. Checked on the true gaps (SIM_STATE):

* every gap inside its prescribed funnel from engagement on, no fault latched;
* every gap within 2.3 +- 0.6 m, the steady cruise error (the last 3 s of each cruise) at most
  0.1 m, no reversing, no U-turn.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ppc_embedded import load_config
from ppc_embedded.sim.models import CsvLeader

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "ardupilot_rover_20hz.yaml"
COMMAND = ROOT / "config" / "ardupilot_rover_leader_command.csv"
STEADY = ((22.0, 25.0), (32.0, 35.0))  # s of the profile: the last 3 s at 1.0 and at 0.5 m/s
BAND = 0.6  # m around the desired gap
STEADY_ERROR = 0.1  # m
REVERSING = -0.02  # m/s: slower than this is backing up (SIM_STATE noise is ~1 mm/s)
U_TURN = math.radians(30.0)


def node_clock_offset(node, platoon) -> float:
    """Harness time of the node's t = 0 (both clocks are time.monotonic())."""
    return node.driver.ticker.t0 - platoon.t0


@pytest.mark.parametrize("followers", [1, 2, 4])
def test_shipped_rover_config_on_sitl(sitl_factory, nodes, followers):
    config = load_config(CONFIG).replace(vehicles=followers)
    command = CsvLeader(COMMAND)
    platoon = sitl_factory(followers, gap=config.funnels[0].desired_gap, start=False)
    started = [  # at power-up: the nodes connect while their autopilots boot
        nodes.start(platoon, config, i, arm=True, set_mode=15, reversing=False)
        for i in range(1, followers + 1)
    ]
    platoon.start()
    platoon.engage_leader()
    platoon.wait(lambda: all(n.engaged_at is not None for n in started), 60.0, "nodes engaged")
    offsets = [node_clock_offset(n, platoon) for n in started]
    engaged = [n.engaged_at + offset for n, offset in zip(started, offsets, strict=True)]
    elapsed = platoon.now() - max(engaged)
    platoon.drive_leader(lambda t: command.speed(t + elapsed))
    zero = platoon.now() - elapsed  # the profile's t = 0 on the harness clock
    end = float(command.times[-1])
    platoon.wait(lambda: platoon.now() - zero > end, end + 10.0, "the leader's profile")

    for i, node in enumerate(started, start=1):
        assert node.fault is None, f"follower {i}: {node.reports}"
        funnel = config.funnel(i)
        for t, gap in platoon.vehicles[i].gaps:
            if t >= engaged[i - 1]:
                assert funnel.contains(gap, t - engaged[i - 1]), (
                    f"follower {i}: true gap {gap:.3f} m outside its funnel at {t - zero:.2f} s"
                )
        gaps = np.array([(t - zero, g) for t, g in platoon.vehicles[i].gaps if t >= zero])
        assert np.all(np.abs(gaps[:, 1] - config.funnels[i - 1].desired_gap) <= BAND), (
            f"follower {i}: gaps {gaps[:, 1].min():.2f}..{gaps[:, 1].max():.2f} m"
        )
        for low, high in STEADY:
            steady = gaps[(gaps[:, 0] >= low) & (gaps[:, 0] <= high), 1]
            error = np.abs(steady - config.funnels[i - 1].desired_gap).max()
            assert error <= STEADY_ERROR, f"follower {i}: steady error {error:.3f} m at {low} s"
        truth = [s for s in platoon.vehicles[i].truth if s.t >= zero]
        slowest = min(s.speed for s in truth)
        assert slowest >= REVERSING, f"follower {i} backed up at {slowest:.3f} m/s"
        turn = max(abs(math.remainder(s.yaw - truth[0].yaw, math.tau)) for s in truth)
        assert turn < U_TURN, f"follower {i} turned by {math.degrees(turn):.0f} deg"
