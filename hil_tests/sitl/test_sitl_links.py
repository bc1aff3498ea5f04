"""Links on real ArduPilot Rover SITL: losing them, and signing them.

e. While the platoon cruises, follower 1's UART to its autopilot is cut for 2 s, later the
   leader's radio for 5 s. ArduPilot keeps GUIDED and drives on at the last set-point (its
   velocity target times out only after 3 s: ``ModeGuided::update``, "target not received last
   3secs, stopping"; FS_GCS watches the ground station, not the node): its DataFlash log shows
   no GUIP target for the cut and THR.DesSpeed held at the last one. The node sees its
   autopilot's heartbeat go (zero set-points, which do not arrive), sees it return, asks for its
   streams again and engages again through its start-up checks by itself (a lost link is not an
   operator's decision). Without the leader's V2V the controller flags V2V_LOST and falls back
   (``cooperative.fallback``); when it returns the flag clears. No fault, no collision.
g. MAVLink 2 signing: SETUP_SIGNING on the autopilots; a node without the key gets nothing done
   on SERIAL1 (ArduPilot drops its unsigned commands; only SERIAL0 takes unsigned input); the
   signed node, connected while its autopilot powers up again (the key is kept), engages and
   follows.
"""

from __future__ import annotations

import itertools

from sitl_harness import dataflash, leader_profile
from test_sitl_operator import engaged_platoon
from test_sitl_startup import rover_config

from bridges.mavlink.protocol import GUIDED
from ppc_embedded import Status

KEY = bytes(range(32))
V2V_LOST = int(Status.V2V_LOST)


def test_link_losses_node_link_2s_then_v2v_5s(sitl_factory, nodes, tmp_path):
    config, platoon, node, _ = engaged_platoon(sitl_factory, nodes, tmp_path)
    follower = platoon.vehicles[1]
    platoon.drive_leader(leader_profile(wait=1.0, cruise=1.0, stop_at=27.0))
    platoon.wait(lambda: platoon.leader_time > 12.0, 30.0, "the platoon to cruise")
    cut = platoon.now()
    platoon.cut_node_link(1, 2.0)
    platoon.wait(lambda: node.state == "lost", 5.0, "node 1 to see its autopilot go")
    platoon.wait(lambda: node.state == "active", 15.0, "node 1 to engage again")
    platoon.wait(lambda: platoon.leader_time > 19.0, 20.0, "the platoon to cruise again")
    radio = node.driver.now()
    platoon.radio.cut(0, 5.0)  # the leader's radio: its V2V state reaches nobody
    platoon.wait(lambda: platoon.leader_time > 29.0, 30.0, "the leader to stop")
    nodes.stop()

    during = [m for m in follower.modes if cut <= m.t <= cut + 2.5]
    assert all(m.custom_mode == GUIDED and m.armed for m in during), during  # no failsafe
    # ArduPilot's own log: no target for the cut, and it kept the last one (under 3 s)
    targets = dataflash(follower, ["GUIP"])
    stamps = [m.TimeUS / 1e6 for m in targets]
    gaps = [(b - a, a) for a, b in itertools.pairwise(stamps)]
    silence, since = max(gaps)
    assert 1.5 < silence < 3.0, f"longest gap between set-points {silence:.2f} s"
    last = next(m.vX for m in reversed(targets) if m.TimeUS / 1e6 <= since)
    held = [
        m.DesSpeed for m in dataflash(follower, ["THR"]) if since < m.TimeUS / 1e6 < since + silence
    ]
    assert held and all(abs(v - last) < 1e-3 for v in held), (last, held)
    assert not any("target not received" in t for t in platoon.texts_from(follower.sysid, 1))
    texts = " | ".join(platoon.texts_from(follower.sysid, 191))
    assert "link restored" in texts and "PPC1: autopilot heartbeat lost, v=0" in node.reports
    assert texts.count("PPC1: engaged, front gap") == 2, texts
    ticks = nodes.ticks[1]
    lost = [r for r in ticks if r.state == "lost"]
    assert lost and all(r.command == 0.0 for r in lost)
    v2v_cut = [r for r in ticks if radio + 1.0 <= r.t <= radio + 4.5]
    assert v2v_cut and all(r.flags & V2V_LOST for r in v2v_cut), "V2V_LOST not flagged"
    after = [r for r in ticks if r.t >= radio + 6.5 and r.state == "active"]
    assert after and not any(r.flags & V2V_LOST for r in after), "V2V_LOST not cleared"
    assert not any(r.state == "fault" for r in ticks), list(node.reports)
    low, high = platoon.gap_range(1)
    assert config.collision_gap < low and high < config.connectivity_gap, (low, high)


def test_signed_platoon_runs_and_an_unsigned_node_is_refused(sitl_factory, nodes, tmp_path):
    """Signing set once from the ground station; an unsigned node gets nothing done; the signed
    node then powers up with its autopilot (the key survives the power cycle) and engages."""
    config = rover_config(1)
    platoon = sitl_factory(1, signing_key=KEY)
    follower = platoon.vehicles[1]
    platoon.wait_ready(0)
    platoon.wait_ready(1)
    platoon.setup_signing(KEY)  # on SERIAL0, as MAVProxy's `signing setup`
    platoon.wait(lambda: follower.heartbeat.signed, 5.0, "signed heartbeats")
    unsigned = nodes.start(platoon, config, 1, arm=True, set_mode=GUIDED, signing_key=None)
    platoon.sleep(8.0)
    assert unsigned.target_system == follower.sysid  # it hears its autopilot ...
    assert not (follower.heartbeat.armed or follower.heartbeat.custom_mode == GUIDED)
    assert unsigned.state == "engaging" and unsigned.engaged_at is None  # ... nothing it asks
    nodes.stop()
    node = nodes.start(platoon, config, 1, arm=True, set_mode=GUIDED, signing_key=KEY)
    platoon.reboot(1, down=0.5)  # power-up start of a signed rover
    platoon.wait(lambda: follower.boots == 2, 30.0, "the follower to boot again")
    platoon.wait(lambda: node.state == "active", 30.0, "the signed node to engage")
    assert follower.heartbeat.signed  # the key was kept
    platoon.engage_leader()
    platoon.drive_leader(leader_profile(wait=1.0, cruise=1.0, stop_at=6.0))
    platoon.wait(lambda: platoon.leader_time > 9.0, 30.0, "the leader's run")
    nodes.stop()
    assert node.v2v_received > 0  # the leader's signed state, routed
    assert not any(r.state == "fault" for r in nodes.ticks[1]), list(node.reports)
    speeds = [s.speed for s in follower.truth if s.t > platoon.now() - 10.0]
    assert max(speeds) > 0.8, f"the follower never drove: peak {max(speeds):.2f} m/s"
    low, high = platoon.gap_range(1)
    assert config.collision_gap < low and high < config.connectivity_gap, (low, high)
