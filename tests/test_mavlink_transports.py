"""The MAVLink links the node can use besides UDP: TCP (loopback) and serial (a pty pair).

Every socket, pty and link a test opens is closed by it; every wait is bounded.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import bridges.mavlink  # noqa: F401  (MAVLink 2 before pymavlink loads)
from bridges.mavlink.link import Link
from bridges.mavlink.protocol import setpoint_message

HEARTBEAT = mavlink.MAVLink_heartbeat_message(
    mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, 3, 3
)


def receive(link: Link, kind: str, polls: int = 100) -> mavlink.MAVLink_message:
    """The first message of type ``kind`` within ``polls`` waits of at most 20 ms."""
    for _ in range(polls):
        link.wait(0.02)
        for msg in link.receive():
            if msg.get_type() == kind:
                return msg
    pytest.fail(f"no {kind} on {link.url}")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def closing(*links: Link) -> Iterator[tuple[Link, ...]]:
    try:
        yield links
    finally:
        for link in links:
            link.close()


def test_tcp_both_ways():
    """``tcpin:`` (the autopilot's side, e.g. SITL's 5760) and ``tcp:`` (the node's)."""
    port = free_port()
    server = Link(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
    with closing(server):
        client = Link(f"tcp:127.0.0.1:{port}", source_system=1, source_component=191)
        with closing(client):
            client.send(setpoint_message(1, 1, 1234, -0.25))
            got = receive(server, "SET_POSITION_TARGET_LOCAL_NED")
            assert (got.time_boot_ms, got.vx) == (1234, pytest.approx(-0.25))
            assert got.get_srcComponent() == 191
            server.send(HEARTBEAT)
            beat = receive(client, "HEARTBEAT")
            assert beat.custom_mode == 15 and beat.get_srcSystem() == 1


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    """(the far end's fd, the device path a Link opens), closed after the test."""
    far, near = os.openpty()
    try:
        yield far, os.ttyname(near)
    finally:
        os.close(far)
        os.close(near)


def read_frames(fd: int, polls: int = 100) -> list[mavlink.MAVLink_message]:
    parser = mavlink.MAVLink(None)
    for _ in range(polls):
        ready, _, _ = select.select([fd], [], [], 0.02)
        if ready:
            messages = parser.parse_buffer(os.read(fd, 4096)) or []
            if messages:
                return messages
    pytest.fail("nothing written to the serial port")


def test_serial_both_ways_and_garbage_counted(pty_pair):
    pytest.importorskip("serial", reason="pymavlink's serial link needs pyserial")
    far, device = pty_pair
    link = Link(device, baud=921600, source_system=1, source_component=191)
    with closing(link):
        assert link.fileno is not None  # select() works on it: no polling
        sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        os.write(far, b"\xfd\x09garbage" + HEARTBEAT.pack(sender) * 3)  # a frame may be eaten
        beat = receive(link, "HEARTBEAT")
        assert beat.custom_mode == 15
        assert link.bad_data > 0  # the garbage was dropped and counted
        link.send(setpoint_message(1, 1, 99, 0.4))
        [msg] = read_frames(far)
        assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and msg.vx == pytest.approx(0.4)
