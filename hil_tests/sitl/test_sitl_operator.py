"""The operator and the autopilot's own life on real ArduPilot Rover SITL.

c. A ground station switches a follower to MANUAL mid-run: the node stops commanding at once
   (zero set-points from the first heartbeat that shows it), never asks for GUIDED or arming
   again by itself, and engages again only when the operator puts it back into GUIDED, armed.
d. The follower's autopilot loses power mid-run and boots again where its vehicle stands: the
   node sees the heartbeat go, commands zero, sees the reboot, asks for its streams again (they
   arrive at 20 Hz again), asks for no mode and no arming, and engages again only the same way.
"""

from __future__ import annotations

from sitl_harness import INITIALISING, NodeLog, leader_profile
from test_sitl_startup import rover_config

from bridges.mavlink.protocol import GUIDED, ROVER_MODES

MANUAL = ROVER_MODES["MANUAL"]
DO_SET_MODE, ARM, SET_MESSAGE_INTERVAL = 176, 400, 511


def engaged_platoon(sitl_factory, nodes, tmp_path, **node_options):
    """Leader + 1 follower, the node started with its autopilot (power-up), engaged."""
    config = rover_config(1)
    platoon = sitl_factory(1, start=False)
    tlog = tmp_path / "node1.tlog"
    node = nodes.start(
        platoon, config, 1, arm=True, set_mode=GUIDED, tlog=str(tlog), **node_options
    )
    platoon.start()
    platoon.wait(lambda: node.state == "active", 40.0, "node 1 to engage")
    platoon.engage_leader()
    return config, platoon, node, tlog


def test_operator_takeover_is_never_fought(sitl_factory, nodes, tmp_path):
    config, platoon, node, tlog = engaged_platoon(sitl_factory, nodes, tmp_path)
    follower = platoon.vehicles[1]
    platoon.drive_leader(leader_profile(wait=1.0, cruise=1.0, stop_at=7.0))
    platoon.wait(lambda: platoon.leader_time > 5.0, 20.0, "the platoon to cruise")
    assert node.state == "active"
    assert platoon.set_mode(1, MANUAL) == 0  # the operator takes over
    platoon.wait(lambda: node.state == "standby", 5.0, "node 1 to stand by")
    platoon.sleep(6.0)  # the autopilot stays in MANUAL: nobody asks for GUIDED
    assert follower.heartbeat.custom_mode == MANUAL
    assert platoon.set_mode(1, GUIDED) == 0  # the documented way back: GUIDED, armed
    platoon.wait(lambda: node.state == "active", 10.0, "node 1 to engage again")
    platoon.sleep(3.0)
    nodes.stop()

    log = NodeLog.read(tlog, follower.sysid)
    engaged = log.first_heartbeat(lambda mode, armed: mode == GUIDED and armed)
    took = log.first_heartbeat(lambda mode, armed: mode == MANUAL, after=engaged)
    back = log.first_heartbeat(lambda mode, armed: mode == GUIDED, after=took)
    # the tick thread reads the autopilot's state once per tick: the set-point of the tick under
    # way when the MANUAL heartbeat came in may still go out (seen once in CI: 0.74 m/s),
    # every later one is 0
    period = 1.0 / config.rate_hz
    in_flight = [vx for t, vx in log.setpoints if took < t <= took + period]
    between = [vx for t, vx in log.setpoints if took + period < t < back]
    assert len(in_flight) <= 1, in_flight
    assert between and all(vx == 0.0 for vx in between), "commanded while in MANUAL"
    assert not [c for t, c in log.commands if took < t and c in (DO_SET_MODE, ARM)], log.commands
    texts = " | ".join(platoon.texts_from(follower.sysid, 191))
    assert "PPC1: MANUAL armed by operator/failsafe, v=0" in texts, texts
    assert texts.count("PPC1: engaged, front gap") == 2, texts
    ticks = nodes.ticks[1]
    assert not any(r.state == "fault" for r in ticks), list(node.reports)
    low, high = platoon.gap_range(1)
    assert config.collision_gap < low and high < config.connectivity_gap, (low, high)


def test_autopilot_reboot_is_detected_and_not_re_armed(sitl_factory, nodes, tmp_path):
    config, platoon, node, tlog = engaged_platoon(sitl_factory, nodes, tmp_path)
    follower = platoon.vehicles[1]
    platoon.drive_leader(leader_profile(wait=1.0, cruise=1.0, stop_at=5.0))
    platoon.wait(lambda: platoon.leader_time > 4.0, 20.0, "the platoon to drive")
    platoon.reboot(1)  # power cut; boots again where the rover stands
    platoon.wait(lambda: node.state == "lost", 10.0, "node 1 to see the heartbeat go")
    platoon.wait(lambda: follower.boots == 2, 30.0, "the follower's autopilot to boot again")
    platoon.wait(lambda: node.state == "standby", 20.0, "node 1 to stand by after the reboot")
    platoon.wait(lambda: node.input_rate("front") > 18.0, 10.0, "the ranges at 20 Hz again")
    platoon.sleep(5.0)  # nobody arms it or asks for GUIDED
    assert follower.heartbeat.custom_mode == MANUAL and not follower.heartbeat.armed
    assert platoon.set_mode(1, GUIDED) == 0 and platoon.arm(1) == 0  # the operator re-engages
    platoon.wait(lambda: node.state == "active", 10.0, "node 1 to engage again")
    platoon.sleep(3.0)
    nodes.stop()

    log = NodeLog.read(tlog, follower.sysid)
    ready = log.first_heartbeat(lambda mode, armed: mode != INITIALISING)
    booted = log.first_heartbeat(lambda mode, armed: mode == INITIALISING, after=ready)
    operator = log.first_heartbeat(lambda mode, armed: mode == GUIDED, after=booted)
    asked = [c for t, c in log.commands if booted < t < operator]
    assert asked.count(SET_MESSAGE_INTERVAL) >= 3, asked  # the three streams, again
    assert DO_SET_MODE not in asked and ARM not in asked, asked
    gone = max(t for t, _, _ in log.heartbeats if t < booted)  # its last heartbeat
    lost = [vx for t, vx in log.setpoints if gone + 1.6 < t < operator]  # timeout 1.5 s
    assert lost and all(vx == 0.0 for vx in lost), "commanded after the heartbeat went"
    texts = " | ".join(platoon.texts_from(follower.sysid, 191))
    assert "PPC1: autopilot rebooted: v=0, streams again" in texts, texts
    assert "PPC1: autopilot heartbeat lost, v=0" in node.reports  # (sent into the dead link)
    assert texts.count("PPC1: engaged, front gap") == 2, texts
    assert not any(r.state == "fault" for r in nodes.ticks[1]), list(node.reports)
    low, high = platoon.gap_range(1)  # the rover stood where it lost power, and went on
    assert config.collision_gap < low and high < config.connectivity_gap, (low, high)
