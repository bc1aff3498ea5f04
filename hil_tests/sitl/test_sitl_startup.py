"""Power-up start on real ArduPilot Rover SITL: nodes connected while their autopilots boot.

Issue 18 item 1: started with ``--arm --set-mode GUIDED`` as a systemd unit would, the node
took GUIDED during INITIALISING, saw it in one heartbeat and was done; ArduPilot then went back
to MANUAL at the end of its start-up, and the platoon never started. Here the node must wait for
the end of the start-up, ask, see GUIDED and arming hold, engage, and follow the leader.
"""

from __future__ import annotations

from pathlib import Path

from pymavlink import mavutil
from sitl_harness import INITIALISING, NodeLog, leader_profile

from bridges.mavlink.engage import engage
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


def test_engage_survives_the_boot_revert(sitl_factory):
    """``bridges.mavlink.engage.engage`` (the node's rule for other tools, e.g. ``ppc identify
    mavlink --arm``) on a pymavlink connection opened while the autopilot boots."""
    platoon = sitl_factory(1, start=False)
    follower = platoon.vehicles[1]
    assert follower.wire is not None
    conn = mavutil.mavlink_connection(
        follower.wire.url, source_system=255, source_component=190, dialect="ardupilotmega"
    )
    try:
        platoon.start()
        system = engage(
            conn,
            mode=GUIDED,
            arm=True,
            deadline=60.0,
            target_system=follower.sysid,  # the leader's heartbeats come in by radio too
            log=lambda text: None,
        )
        assert system == follower.sysid
        assert platoon.held(1, lambda beat: beat.custom_mode == GUIDED and beat.armed, 4.0)
    finally:
        conn.close()
    modes = [m.custom_mode for m in follower.modes]
    assert modes[0] == INITIALISING, modes


def test_identify_survives_the_boot_revert(sitl_factory):
    """Live ``ppc identify mavlink --arm`` started while the autopilot boots: a short step."""
    from ppc_embedded.sim.identify import step_test

    platoon = sitl_factory(1)  # booting now; identify connects at once
    follower = platoon.vehicles[1]
    assert follower.wire is not None
    recording = step_test(
        follower.wire.url,
        steps=(0.5,),
        hold=2.0,
        arm=True,
        max_speed=1.0,
        max_distance=10.0,
        target_system=follower.sysid,  # the leader's heartbeats come in by radio too
        log=lambda text: None,
    )
    assert len(recording.t) > 60 and max(recording.speed) > 0.3


def test_ekf3_platoon_waits_for_the_estimator(sitl_factory, nodes):
    """f. Without fast-start.parm (EKF3, as on a real rover): arming is refused until EKF3 uses
    the GPS (~40 s); two nodes started at power-up keep asking with back-off (no give-up at
    their 120 s deadline) and engage then; the leader starts; both followers drive."""
    config = rover_config(2)
    platoon = sitl_factory(2, start=False, ekf3=True)
    started = [nodes.start(platoon, config, i, arm=True, set_mode=GUIDED) for i in (1, 2)]
    platoon.start()
    platoon.wait(lambda: all(n.state == "active" for n in started), 150.0, "both to engage")
    engaged = platoon.now()
    platoon.engage_leader(timeout=60.0)
    platoon.drive_leader(leader_profile(wait=1.0, cruise=0.5, accel=0.5, stop_at=9.0))
    platoon.wait(lambda: platoon.leader_time > 12.0, 30.0, "the leader's run")
    nodes.stop()
    assert engaged > 30.0, f"engaged {engaged:.0f} s after power-up: not EKF3's start-up?"
    for node in started:
        reports = " | ".join(node.reports)
        assert "arm FAILED" in reports and "gave up" not in reports, reports
    for i in (1, 2):
        ticks = nodes.ticks[i]
        assert not any(r.state == "fault" for r in ticks), list(started[i - 1].reports)
        speeds = [s.speed for s in platoon.vehicles[i].truth if s.t > engaged]
        assert max(speeds) > 0.3, f"follower {i} never drove"
        low, high = platoon.gap_range(i, since=engaged)
        assert config.collision_gap < low and high < config.connectivity_gap, (i, low, high)
