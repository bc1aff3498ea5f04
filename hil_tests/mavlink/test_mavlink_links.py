"""Link faults over MAVLink: autopilot link loss (real time), signing, garbage bytes, the CLI."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mavlink_hil import HIL_CONFIG, Platoon, run_lockstep, wait_until
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.link import Link
from bridges.mavlink.node import STATES
from bridges.mavlink.protocol import setpoint_message
from ppc_embedded.sim.layout import column_names
from ppc_embedded.sim.runfile import read_run

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(32))


def test_autopilot_link_loss_commands_zero_and_recovers(hil_config, platoon_factory):
    """Real time: rover 2's radio is cut for 2 s; its node commands zero and resumes."""
    platoon: Platoon = platoon_factory(hil_config, clock="realtime")
    plant = platoon.plant
    for node in platoon.nodes:
        node.start()
    plant.start()
    wait_until(lambda: plant.leader_started is not None, 30, "the leader to start")
    wait_until(lambda: plant.t > plant.leader_started + 2.0, 30, "2 s of platoon driving")
    plant.blackout(2, 2.0)
    node = platoon.nodes[1]
    wait_until(lambda: node.state == "lost", 10, "node 2 to notice the heartbeat loss")
    wait_until(lambda: node.state == "active", 10, "node 2 to resume")
    resumed = plant.t
    wait_until(lambda: plant.t > resumed + 2.0, 30, "2 s of platoon driving after recovery")
    plant.stop()
    lost = [r for r in platoon.ticks[2] if r.state == "lost"]
    assert lost and all(r.command == 0.0 for r in lost)
    reports = " | ".join(node.reports)
    assert "autopilot heartbeat lost, v=0" in reports
    assert "sensor timeout, v=0" in reports
    assert "autopilot link restored" in reports
    platoon.assert_paper_guarantees()


def test_signing_rejects_unsigned_input(hil_config, platoon_factory):
    """Plant and nodes sign; an unsigned sender can neither arm a rover nor feed a node."""
    platoon = platoon_factory(
        hil_config, signing_key=KEY, node_options=lambda i: {"signing_key": KEY}
    )
    plant = platoon.plant
    intruder = Link(plant.urls[0], source_system=1, source_component=191)
    try:
        arm = mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        mode = mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0
        )
        plant.start(12.0)
        for msg in (arm, mode, setpoint_message(1, 1, 0, 0.5)):
            intruder.send(msg)
        rover = plant.rovers[0]
        wait_until(lambda: rover.link.bad_signature >= 3, 10, "the plant to reject 3 messages")
        ap = plant.autopilots[0]
        assert not ap.armed and ap.mode == 0 and ap.accepted == 0
        assert not rover.attached

        for node in platoon.nodes:
            node.start()
        node = platoon.nodes[0]
        wait_until(lambda: node.state == "active", 30, "node 1 to engage")
        fake = mavlink.MAVLink_distance_sensor_message(0, 5, 65, 6, 0, 0, 0, 0)
        spoofer = Link(
            f"udpout:127.0.0.1:{node.link.local_port}", source_system=1, source_component=1
        )
        try:
            before = node.link.bad_signature
            for _ in range(20):
                spoofer.send(fake)
            wait_until(lambda: node.link.bad_signature >= before + 20, 10, "node 1 to reject")
        finally:
            spoofer.close()
        assert plant.join(120)
        plant.stop()
    finally:
        intruder.close()
    platoon.assert_paper_guarantees()


def _frames() -> list[bytes]:
    """Valid, truncated and corrupted frames of the kinds the node and plant parse."""
    mav = mavlink.MAVLink(None, 1, 1)
    good = setpoint_message(1, 1, 0, 0.1).pack(mav)
    corrupt = bytearray(good)
    corrupt[12] ^= 0xFF  # CRC now wrong
    return [good[: len(good) // 2], bytes(corrupt), b"\xfd" + os.urandom(40), os.urandom(64)]


def test_garbage_bytes_on_the_links(hil_config, platoon_factory):
    """Random bytes, truncated and CRC-corrupted frames into every plant and node port."""
    platoon = platoon_factory(hil_config)
    plant = platoon.plant
    rng = np.random.default_rng(5)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def spray(p) -> None:
        if p.step_count % 10 == 0:
            for port in [*p.ports, *(n.link.local_port for n in platoon.nodes)]:
                for frame in _frames():
                    sock.sendto(frame, ("127.0.0.1", port))
                sock.sendto(rng.bytes(int(rng.integers(1, 300))), ("127.0.0.1", port))

    platoon.hooks.append(spray)
    try:
        run_lockstep(platoon, 14.0)
    finally:
        sock.close()
    assert all(r.link.bad_data > 0 for r in plant.rovers)
    assert all(n.link.bad_data > 0 for n in platoon.nodes)
    platoon.assert_paper_guarantees()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(garbage=st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=5))
def test_receive_never_raises_on_garbage(garbage: list[bytes]):
    """Whatever arrives, Link.receive yields only decoded messages and counts the rest."""
    receiver = Link("udpin:127.0.0.1:0", source_system=1, source_component=1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        heartbeat = mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 3, 3).pack(
            mavlink.MAVLink(None, 1, 1)
        )
        for chunk in [*garbage, heartbeat, heartbeat]:
            sender.sendto(chunk, ("127.0.0.1", receiver.local_port))
        received = []
        for _ in range(50):  # bounded: 50 polls of at most 20 ms
            receiver.wait(0.02)
            received += list(receiver.receive())
            if any(m.get_type() == "HEARTBEAT" for m in received):
                break
        assert all(m.get_type() != "BAD_DATA" for m in received)
        assert any(m.get_type() == "HEARTBEAT" for m in received)
    finally:
        sender.close()
        receiver.close()


def test_cli_plant_and_node(tmp_path):
    """``ppc plant mavlink`` and ``ppc node mavlink`` as processes, real time, a few seconds;
    both CSVs are in the run-file layout, and ``ppc plot`` judges the plant's."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    ppc = [sys.executable, "-m", "ppc_embedded.cli"]
    csv_path, node_csv = tmp_path / "plant.csv", tmp_path / "node.csv"
    plant = subprocess.Popen(
        [*ppc, "plant", "mavlink", "--config", str(HIL_CONFIG), "--port-base", "0",
         "--duration", "8", "--csv", str(csv_path),
         "--init-time", "0", "--position-time", "0", "--min-interval", "0.02"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    node = None
    try:
        line = plant.stdout.readline()
        match = re.search(r"--url (udpout:127\.0\.0\.1:\d+)", line)
        assert match, f"no rover URL in {line!r}"
        node = subprocess.run(
            [*ppc, "node", "mavlink", "--config", str(HIL_CONFIG), "--vehicle", "1",
             "--url", match.group(1), "--arm", "--set-mode", "GUIDED", "--duration", "5",
             "--csv", str(node_csv)],
            capture_output=True, text=True, env=env, cwd=ROOT, timeout=60,
        )  # fmt: skip
        assert node.returncode == 0, node.stderr
        assert "autopilot found: system 1" in node.stderr
        assert "engaged, front gap" in node.stderr
        assert plant.wait(timeout=60) == 0, plant.stderr.read()
    finally:
        if plant.poll() is None:
            plant.kill()
            plant.wait()
        plant.stdout.close()
        plant.stderr.close()
    rows = csv_path.read_text().splitlines()
    assert rows[0] == ",".join(column_names(4)) and len(rows) > 100
    recorded = read_run(node_csv)
    assert recorded["p"].shape[1] == 5 and np.any(recorded["state"][:, 0] == STATES.index("active"))
    assert np.all(np.isnan(recorded["gap"][:, 1:]))  # node 1 records only its own gap
    plot = subprocess.run(
        [*ppc, "plot", str(HIL_CONFIG), str(csv_path), "--out", str(tmp_path)],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert plot.returncode in (0, 1), plot.stderr  # 1: a funnel not held (3 of 4 never drove)
    assert list(tmp_path.glob("*.png")), plot.stdout
