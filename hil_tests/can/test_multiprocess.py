"""Plant and every node in its own process (``ppc plant can`` / ``ppc node can``) over
python-can ``udp_multicast`` confined to this machine (TTL 0, loopback interface)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
from can_hil import ROOT, assert_gaps_within, config_path, funnel_margins

from bridges.can.bus import DEFAULT_MULTICAST_GROUP, open_bus
from bridges.can.codec import NodeState
from bridges.can.recording import read_states
from ppc_embedded import Status, load_config


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def ppc(*args: str) -> list[str]:
    return [sys.executable, "-m", "ppc_embedded.cli", *args]


def test_udp_multicast_stays_on_loopback():
    bus = open_bus("udp_multicast", DEFAULT_MULTICAST_GROUP, port=free_udp_port())
    try:
        sock = bus._multicast._socket
        assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0
        interface = sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)
        assert socket.inet_ntoa(interface) == "127.0.0.1"
    finally:
        bus.shutdown()


def run_platoon(config_file: Path, vehicles: int, *plant_args: str, node_args=()):
    """``ppc plant can`` and one ``ppc node can`` per vehicle on one loopback multicast bus,
    lock-step; the nodes get SIGTERM after the plant. (plant result, node exit codes, stderr)."""
    bus = [
        "--interface", "udp_multicast", "--channel", DEFAULT_MULTICAST_GROUP,
        "--bus-arg", f"port={free_udp_port()}", "--lockstep",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    nodes = [
        subprocess.Popen(
            ppc("node", "can", "--config", str(config_file), "--vehicle", str(i), *bus, *node_args),
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        for i in range(1, vehicles + 1)
    ]
    try:
        plant = subprocess.run(
            ppc("plant", "can", "--config", str(config_file), *bus, *plant_args,
                "--start-delay", "3", "--wait-timeout", "10"),
            env=env, capture_output=True, text=True, timeout=240,
        )  # fmt: skip
    finally:
        for node in nodes:
            node.send_signal(signal.SIGTERM)
        codes = [node.wait(timeout=60) for node in nodes]
    return plant, codes, [node.stderr.read() for node in nodes]


def test_plant_and_nodes_in_separate_processes(tmp_path: Path):
    """The robot experiment, 6 s in lock-step, 1 plant + 4 node processes. The nodes get
    SIGTERM at the end and must exit 0 after sending their last (safe) command."""
    config_file = config_path("robots_hil.yaml")
    config = load_config(config_file)
    states = tmp_path / "states.csv"
    plant, codes, errors = run_platoon(
        config_file, config.vehicles, "--duration", "6", "--states", str(states),
        "--record", str(tmp_path / "bus.asc"),
    )  # fmt: skip
    assert plant.returncode == 0, plant.stderr
    assert codes == [0] * config.vehicles, errors
    s = read_states(states)
    assert len(s["t"]) == 300
    assert_gaps_within(config, s["gap"])
    assert funnel_margins(config, s["t"], s["gap"]).min() > 0.0
    assert np.all(s["state"][-1] == int(NodeState.ENGAGED))
    assert "missing {}" in plant.stderr and " 0 late" in plant.stderr
    assert (tmp_path / "bus.asc").stat().st_size > 0


def test_v2v_outage_across_processes(tmp_path: Path):
    """``ppc plant can --v2v-drop-at 1 --v2v-restore-at 2`` with 3 cooperative nodes (leader
    speed feed-forward, timeout 0.5 s): the nodes' status frames report V2V_LOST during the
    outage only, and the plant's log counts the V2V frames it delivered and lost."""
    config = load_config(config_path("paper_pf_100hz.yaml"))
    raw = {**config.raw, "cooperative": {"leader_speed_weight": 1.0, "timeout": 0.5}}
    raw["platoon"] = {**raw["platoon"], "vehicles": 3}
    config_file = tmp_path / "cooperative.yaml"
    config_file.write_text(yaml.safe_dump(raw), encoding="utf-8")
    states = tmp_path / "states.csv"
    plant, codes, errors = run_platoon(
        config_file, 3, "--duration", "3", "--states", str(states),
        "--v2v-drop-at", "1", "--v2v-restore-at", "2", node_args=("--check", "warn"),
    )  # fmt: skip
    assert plant.returncode == 0, plant.stderr
    assert codes == [0, 0, 0], errors
    s = read_states(states)
    lost = (s["flags"].astype(int) & int(Status.V2V_LOST)) != 0
    assert not lost[(s["t"] > 0.5) & (s["t"] < 1.0)].any()
    assert lost[(s["t"] > 1.6) & (s["t"] < 2.0)].all()
    assert not lost[s["t"] > 2.3].any()
    assert "V2V 0 delivered" not in plant.stderr and " 0 lost" not in plant.stderr
