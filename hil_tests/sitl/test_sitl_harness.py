"""The harness itself on real SITL: what reaches a node's port is what a real rover would give.

Ranges come from the autopilot's own DISTANCE_SENSOR stream (the MAVLink rangefinder on SERIAL4
is private: its raw messages reach no other port) and equal the true distance between the two
simulated vehicles; the leader's V2V state reaches a follower's port through both autopilots'
routers and the radio mesh, with the leader's own source ids.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_harness import RANGEFINDER_COMPID

from bridges.mavlink.link import Link
from bridges.mavlink.protocol import V2V_MESSAGE

STREAMS = (mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


def test_ranges_and_v2v_reach_the_node_port_as_on_a_rover(sitl_factory):
    platoon = sitl_factory(1, gap=2.3)
    follower = platoon.vehicles[1]
    assert follower.wire is not None
    port = Link(follower.wire.url, source_system=follower.sysid, source_component=191)
    seen: dict[tuple[str, int, int], int] = {}
    ranges: list[tuple[float, float]] = []  # (harness time, metres)
    try:
        platoon.wait_ready(1, 30.0)
        platoon.wait(lambda: len(follower.gaps) > 20, 10.0, "true gaps")

        def pump(seconds: float, request: bool) -> None:
            end = platoon.now() + seconds
            beat = -math.inf
            while platoon.now() < end:
                if request and platoon.now() - beat > 1.0:  # a node's heartbeat and requests
                    beat = platoon.now()
                    port.send(
                        mavlink.MAVLink_heartbeat_message(
                            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3
                        )
                    )
                    for msg_id in STREAMS:
                        port.send(
                            mavlink.MAVLink_command_long_message(
                                follower.sysid, 1, 511, 0, msg_id, 50000, 0, 0, 0, 0, 0
                            )
                        )
                port.wait(0.05)
                for msg in port.receive():
                    key = (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent())
                    seen[key] = seen.get(key, 0) + 1
                    if key == ("DISTANCE_SENSOR", follower.sysid, 1):
                        ranges.append((platoon.now(), msg.current_distance / 100))

        pump(6.0, request=True)
    finally:
        port.close()
    assert seen.get(("DISTANCE_SENSOR", follower.sysid, 1), 0) > 60, seen  # ~20 Hz stream
    assert not any(k[0] == "DISTANCE_SENSOR" and k[2] == RANGEFINDER_COMPID for k in seen), seen
    truth = [g for _, g in follower.gaps[-50:]]
    assert all(abs(g - 2.3) < 0.05 for g in truth), truth  # standing where the homes put them
    assert all(abs(r - truth[-1]) <= 0.02 for _, r in ranges[-40:]), ranges[-40:]
    leader = platoon.vehicles[0].sysid
    assert seen.get((V2V_MESSAGE, leader, 191), 0) > 40, seen  # routed: leader -> radio -> here
    gcs_sources = {(t.sysid, t.compid) for t in platoon.texts}
    assert (follower.sysid, RANGEFINDER_COMPID) not in gcs_sources
