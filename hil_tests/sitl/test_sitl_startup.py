"""Power-up start on real ArduPilot Rover SITL: nodes connected while their autopilots boot.

Issue 18 item 1: started with ``--arm --set-mode GUIDED`` as a systemd unit would, the node
took GUIDED during INITIALISING, saw it in one heartbeat and was done; ArduPilot then went back
to MANUAL at the end of its start-up, and the platoon never started. Here the node must wait for
the end of the start-up, ask, see GUIDED and arming hold, engage, and follow the leader.
"""

from __future__ import annotations

from pathlib import Path

from sitl_harness import INITIALISING, NodeLog, leader_profile

from bridges.mavlink.protocol import GUIDED
from ppc_embedded import load_config

ROOT = Path(__file__).resolve().parents[2]
ROVER = ROOT / "config" / "ardupilot_rover_20hz.yaml"


def rover_config(followers: int):
    return load_config(ROVER).replace(vehicles=followers)


def test_power_up_start_survives_the_boot_revert(sitl_factory, nodes, tmp_path):
    config = rover_config(1)
    platoon = sitl_factory(1, start=False)
    tlog = tmp_path / "node1.tlog"
    node = nodes.start(platoon, config, 1, arm=True, set_mode=GUIDED, tlog=str(tlog))
    platoon.start()  # the autopilots power up with the node already connected
    platoon.wait(lambda: node.state == "active", 40.0, "node 1 to engage")
    platoon.engage_leader()
    platoon.drive_leader(leader_profile(wait=1.0, cruise=1.0, stop_at=7.0))
    platoon.wait(lambda: platoon.leader_time > 10.0, 30.0, "the leader's run")
    nodes.stop()

    follower = platoon.vehicles[1]
    modes = [m.custom_mode for m in follower.modes]
    assert modes[0] == INITIALISING, f"the node was not connected during the start-up: {modes}"
    engaged = next(m.t for m in follower.modes if m.custom_mode == GUIDED and m.armed)
    after = [m for m in follower.modes if m.t >= engaged]
    assert all(m.custom_mode == GUIDED and m.armed for m in after), after  # it held
    log = NodeLog.read(tlog, follower.sysid)
    ready = log.first_heartbeat(lambda mode, armed: mode != INITIALISING)
    asked = [t for t, command in log.commands if command in (176, 400)]  # DO_SET_MODE, ARM
    assert asked and min(asked) > ready, "the node asked before the autopilot was ready"
    assert not any("gave up" in r for r in node.reports), list(node.reports)
    ticks = nodes.ticks[1]
    active = [r for r in ticks if r.state == "active"]
    assert active and not any(r.state == "fault" for r in ticks), list(node.reports)
    speeds = [s.speed for s in follower.truth if s.t > engaged]
    assert max(speeds) > 0.8, f"the follower never drove: peak {max(speeds):.2f} m/s"
    low, high = platoon.gap_range(1, since=engaged)
    assert config.collision_gap < low and high < config.connectivity_gap, (low, high)
    assert "PPC1: engaged, front gap" in " | ".join(platoon.texts_from(follower.sysid, 191))
