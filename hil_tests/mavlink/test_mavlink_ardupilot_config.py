"""config/ardupilot_rover_20hz.yaml through the MAVLink nodes on the emulated ArduPilot: the
identified rover dynamics (``simulation.vehicle``), SITL's start-up refusals and 20 Hz stream
limit, the leader's speed over V2V (LOCAL_POSITION_NED_COV); 1, 2 and 4 followers for 60 s."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from mavlink_hil import GUIDED, run_lockstep

from bridges.mavlink.autopilot import RoverParams
from ppc_embedded import load_config

CONFIG = Path(__file__).resolve().parents[2] / "config" / "ardupilot_rover_20hz.yaml"
# SITL's defaults (start-up period, 50 ms fastest stream) with WP_SPEED above the leader's 1 m/s
SITL_LIKE = dataclasses.replace(RoverParams(), wp_speed=2.0)


@pytest.mark.parametrize("followers", [1, 2, 4])
def test_rover_config_holds_on_the_emulated_ardupilot(platoon_factory, followers):
    config = load_config(CONFIG).replace(vehicles=followers)
    leader_sysid = 1 + followers  # the plant's: sysid_base + N

    def options(i: int) -> dict:
        return {
            "source_system": i,
            "v2v_broadcast": True,
            "v2v_leader": leader_sysid,
            "arm": True,
            "set_mode": GUIDED,
        }

    platoon = platoon_factory(config, node_options=options, v2v=True, params=SITL_LIKE)
    run_lockstep(platoon, 75.0)  # 10 s of start-up refusals, then 60 s behind the leader
    platoon.assert_paper_guarantees()
    for node in platoon.nodes:
        active = [r for r in platoon.ticks[node.options.vehicle] if r.state == "active"]
        assert active[-1].t - active[0].t > 60.0
        assert min(r.margin for r in active) > 0.05  # with margin, not just inside
