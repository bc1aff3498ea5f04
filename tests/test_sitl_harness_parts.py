"""The SITL harness's pure parts (hil_tests/sitl/sitl_harness.py), without SITL: the radio mesh,
the leader profile, the geometry, the binary look-up, the lock."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hil_tests.sitl import sitl_harness as h


class FakeLink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def forward(self, frame: bytes) -> None:
        self.frames.append(frame)


def frame(k: int) -> bytes:
    msg = mavlink.MAVLink_debug_vect_message(b"T", k, 0.0, 0.0, 0.0)
    return bytes(msg.pack(mavlink.MAVLink(None, 1, 1)))


def test_radio_delivers_to_every_other_vehicle_after_its_latency():
    links = {k: FakeLink() for k in range(3)}
    radio = h.Radio(links, h.RadioOptions(latency=0.2))
    radio._next_status = math.inf  # no RADIO_STATUS in this test
    radio.heard(0, frame(1), now=10.0)
    radio.flush(10.1)
    assert all(not link.frames for link in links.values())  # still in the air
    radio.flush(10.2)
    assert links[0].frames == [] and links[1].frames == links[2].frames == [frame(1)]
    assert radio.delivered == 2


def test_radio_loss_cuts_and_queue_bound():
    links = {k: FakeLink() for k in range(2)}
    lossy = h.Radio(links, h.RadioOptions(loss=0.5, seed=3))
    lossy._next_status = math.inf
    for k in range(1000):
        lossy.heard(0, frame(k), now=0.0)
        lossy.flush(0.0)
    assert 400 < len(links[1].frames) < 600 and lossy.dropped == 1000 - len(links[1].frames)
    links = {k: FakeLink() for k in range(2)}
    radio = h.Radio(links, h.RadioOptions(latency=1.0, queue=5))
    radio._next_status = math.inf
    for k in range(8):
        radio.heard(0, frame(k), now=0.0)
    radio.flush(1.0)
    assert links[1].frames == [frame(k) for k in range(3, 8)]  # the oldest dropped
    assert radio.dropped == 3
    radio.cut(1, 1e9)  # follower 1's radio hears nothing
    radio.heard(0, frame(9), now=radio.cut_until[1] - 1.0)
    radio.flush(radio.cut_until[1] - 1.0)
    assert links[1].frames[-1] == frame(7)


def test_radio_status_every_second_to_every_port():
    links = {k: FakeLink() for k in range(2)}
    radio = h.Radio(links, h.RadioOptions())
    radio.flush(0.0)
    radio.flush(0.5)
    radio.flush(1.0)
    parsed = [mavlink.MAVLink(None).parse_char(f) for f in links[0].frames]
    assert [m.get_type() for m in parsed] == ["RADIO_STATUS"] * 2
    assert (parsed[0].get_srcSystem(), parsed[0].get_srcComponent()) == (51, 68)


def test_leader_profile():
    v = h.leader_profile(
        wait=2.0, cruise=1.0, accel=0.5, change_at=10.0, change_to=0.5, stop_at=20.0
    )
    assert v(0.0) == v(1.9) == 0.0
    assert v(3.0) == pytest.approx(0.5) and v(4.0) == pytest.approx(1.0) and v(9.9) == 1.0
    assert v(11.0) == pytest.approx(0.5) and v(15.0) == 0.5
    assert v(21.0) == pytest.approx(0.0) and v(100.0) == 0.0


def test_homes_on_a_line_and_back_to_metres():
    origin = h.Home(*h.CMAC, 30.0)
    behind = origin.behind(4.6)
    north, east = h.north_east(origin, round(behind.lat * 1e7), round(behind.lon * 1e7))
    assert math.hypot(north, east) == pytest.approx(4.6, abs=0.02)  # 1e-7 deg ~ 1.1 cm
    assert math.degrees(math.atan2(-east, -north)) == pytest.approx(30.0, abs=0.5)


def test_the_binary_is_found_where_named(tmp_path, monkeypatch):
    binary = tmp_path / "ardurover"
    binary.write_text("#!/bin/sh\n")
    monkeypatch.setenv(h.SITL_ENV, str(binary))
    assert h.find_sitl() is None  # not executable
    binary.chmod(0o755)
    assert h.find_sitl() == binary
    monkeypatch.setenv(h.SITL_ENV, str(tmp_path / "missing"))
    assert h.find_sitl() is None
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="no ArduPilot Rover SITL binary"):
        h.sitl_or_skip()
    monkeypatch.setenv("CI", "1")
    with pytest.raises(pytest.fail.Exception, match="CI: no ArduPilot Rover SITL binary"):
        h.sitl_or_skip()


def test_the_lock_is_taken_or_inherited_from_a_flock_parent(tmp_path):
    """Free: taken. Held by an ancestor (``flock LOCK pytest ...``): not waited for."""
    lock = tmp_path / "sitl.lock"
    with h.sitl_lock(lock, wait=1.0):
        assert h._lock_holder(lock) == os.getpid()
    script = (
        "import sys; sys.path.insert(0, '.'); from pathlib import Path;"
        "from hil_tests.sitl import sitl_harness as h;"
        f"\nwith h.sitl_lock(Path({str(lock)!r}), wait=1.0): print('inside')"
    )
    inherited = subprocess.run(
        ["flock", str(lock), sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=h.ROOT,
    )
    assert inherited.returncode == 0 and "inside" in inherited.stdout, inherited.stderr
