"""The rover configs through the MAVLink nodes on the emulated ArduPilot (lock-step): SITL's
start-up (INITIALISING, the two mode reverts), its 20 Hz stream limit, the leader's speed over
V2V, and the world the shipped rover config measured on SITL in its ``simulation`` section (the
rover's speed response and stop controller, the node path's dead time, a rover leader).

Before issue 18 this emulation ran the config's own model and passed 1, 2 and 4 followers with
the config that then failed on SITL; with the measured world it fails it the way SITL did.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from mavlink_hil import GUIDED, run_lockstep

from bridges.mavlink.autopilot import RoverParams
from ppc_embedded import load_config

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "ardupilot_rover_20hz.yaml"
ISSUE_18 = ROOT / "tests" / "data" / "sitl" / "ardupilot_rover_20hz_issue18.yaml"
# SITL's start-up and 50 ms fastest stream (the defaults), WP_SPEED above the leader's speed
SITL_LIKE = dataclasses.replace(RoverParams(), wp_speed=2.0)
START_UP = 10.0  # s of plant time for the start-up, engagement and the leader's delay
STANDING = 10.0  # s the leader's profile stands before it moves (ardupilot_rover_leader.csv)


def run_platoon(platoon_factory, config, reversing: bool):
    leader_sysid = 1 + config.vehicles  # the plant's: sysid_base + N

    def options(i: int) -> dict:
        return {
            "source_system": i,
            "v2v_broadcast": True,
            "v2v_leader": leader_sysid,
            "arm": True,
            "set_mode": GUIDED,
            "reversing": reversing,
        }

    platoon = platoon_factory(config, node_options=options, v2v=True, params=SITL_LIKE)
    run_lockstep(platoon, START_UP + config.raw["simulation"]["duration"])
    return platoon


@pytest.mark.parametrize("followers", [1, 2, 4])
def test_rover_config_holds_on_the_emulated_ardupilot(platoon_factory, followers):
    config = load_config(CONFIG).replace(vehicles=followers)
    platoon = run_platoon(platoon_factory, config, reversing=False)
    platoon.assert_paper_guarantees()
    gaps = np.array([s.gaps for s in platoon.after_leader_start()])
    assert np.all(np.abs(gaps - 2.3) <= 0.6), (gaps.min(), gaps.max())
    speeds = np.array([s.v[1:] for s in platoon.after_leader_start()])
    assert speeds.min() >= -0.02  # --no-reverse, and nothing below the stop speed


@pytest.mark.parametrize(("followers", "holds"), [(1, True), (2, False)])
def test_the_issue_18_config_fails_on_the_emulation_as_on_sitl(platoon_factory, followers, holds):
    """SITL (issue 18; and the harness run in docs/rover-platoon.md): with 2 followers follower 2
    lost its funnel a few seconds after the leader started, follower 1 held."""
    world = load_config(CONFIG).raw["simulation"]
    leader = {"profile": "csv", "path": str(CONFIG.parent / world["leader"]["path"])}
    config = load_config(ISSUE_18).replace(vehicles=followers)
    config = config.replace(
        "simulation", leader=leader, vehicle=world["vehicle"], duration=world["duration"]
    )
    platoon = run_platoon(platoon_factory, config, reversing=True)
    faults = [node.fault for node in platoon.nodes]
    assert faults[0] is None, platoon.nodes[0].reports
    if holds:
        platoon.assert_paper_guarantees()
    else:
        assert faults[-1] == "funnel violation", platoon.nodes[-1].reports
        lost = next(r.t for r in platoon.ticks[followers] if r.state == "fault")
        moving = platoon.plant.leader_started + STANDING  # SITL: lost 8.5 and 9.2 s after it
        assert 3.0 < lost - moving < 15.0
