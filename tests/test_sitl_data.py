"""The SITL recordings kept as test data (tests/data/sitl/README.md) say what they are said to."""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink import mavutil

DATA = Path(__file__).resolve().parent / "data" / "sitl"
INITIALISING, MANUAL, GUIDED = 16, 0, 15


def entries(name: str) -> list:
    log = mavutil.mavlink_connection(str(DATA / name), dialect="ardupilotmega")
    found = []
    while (msg := log.recv_msg()) is not None:
        found.append(msg)
    log.close()
    return found


def test_the_start_up_recording_shows_the_boot_revert():
    """GUIDED asked during INITIALISING: ACCEPTED and shown, then 'Flight mode change failed'
    and MANUAL at the end of the start-up; the old node never asked again."""
    events = []
    for msg in entries("startup-old-node.tlog"):
        src, kind = (msg.get_srcSystem(), msg.get_srcComponent()), msg.get_type()
        if src == (2, 1) and kind == "HEARTBEAT":
            events.append(("mode", msg.custom_mode))
        elif src == (2, 1) and kind == "STATUSTEXT":
            events.append(("text", msg.text))
        elif src == (2, 191) and kind == "COMMAND_LONG" and msg.command == 176:
            events.append(("asked", int(msg.param2)))
    modes = [v for k, v in events if k == "mode"]
    assert modes[0] == INITIALISING and modes[-1] == MANUAL
    asked = events.index(("asked", GUIDED))
    failed = events.index(("text", "Flight mode change failed"))
    shown = events.index(("mode", GUIDED), asked)
    manual = events.index(("mode", MANUAL), failed)
    assert asked < shown < failed < manual  # shown in GUIDED, then undone
    assert events.count(("asked", GUIDED)) == 1  # never asked again


@pytest.mark.parametrize("vehicle", [1, 2])
def test_the_platoon_recording_has_the_node_streams_at_20_hz(vehicle):
    messages = entries(f"platoon-node{vehicle}.tlog")
    sysid = 1 + vehicle
    for kind in ("DISTANCE_SENSOR", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"):
        stamps = [m._timestamp for m in messages if m.get_type() == kind]
        assert len(stamps) > 600, kind
        rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        assert 18.0 < rate < 22.0, (kind, rate)
    truth = [m for m in entries(f"platoon-gcs{vehicle}.tlog") if m.get_type() == "SIM_STATE"]
    assert len(truth) > 600 and all(m.get_srcSystem() == sysid for m in truth)
