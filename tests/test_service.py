"""systemd integration of a node: sd_notify, watchdog only while ticks are on time, the unit."""

from __future__ import annotations

import errno
import gc
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid

import pytest

from bridges.service import NodeService, Notifier, apply_realtime, unit_file, watchdog_interval
from ppc_embedded import load_config
from ppc_embedded.cli import main
from tests.conftest import CONFIG, ROOT

CONFIG_OK = CONFIG / "paper_pf_100hz.yaml"  # a dynamic config at 100 Hz


@pytest.fixture
def startable(tmp_path):
    """A copy of CONFIG_OK with an OK quick-check record, so that a node passes its start-up
    gate (the shipped one's campaign certificate says NO, issue 20)."""
    from ppc_embedded.verdict import write_verdict

    path = tmp_path / "node.yaml"
    shutil.copy(CONFIG_OK, path)
    config = load_config(path)
    write_verdict(config, ok=True, rate_hz=config.rate_hz, margins=[], seeds=[], evidence="test")
    return path


@pytest.fixture
def notify_socket(tmp_path):
    """A fake systemd: a unix datagram socket in a tmp dir."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify"
    sock.bind(str(path))
    sock.settimeout(20.0)
    try:
        yield sock, str(path)
    finally:
        sock.close()


@pytest.fixture
def restore_gc():
    yield
    gc.unfreeze()
    gc.enable()


def receive(sock: socket.socket) -> list[str]:
    return sock.recv(4096).decode().split("\n")


def drain(sock: socket.socket) -> list[str]:
    sock.setblocking(False)
    messages = []
    try:
        while True:
            messages += sock.recv(4096).decode().split("\n")
    except BlockingIOError:
        pass
    finally:
        sock.setblocking(True)
        sock.settimeout(20.0)
    return messages


def test_notifier_speaks_to_a_path_and_to_the_abstract_namespace(notify_socket):
    sock, path = notify_socket
    assert Notifier(path).send("READY=1", "STATUS=x")
    assert receive(sock) == ["READY=1", "STATUS=x"]
    name = f"ppc-test-{uuid.uuid4().hex}"
    abstract = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    abstract.bind("\0" + name)
    abstract.settimeout(5.0)
    try:
        assert Notifier("@" + name).send("WATCHDOG=1")
        assert abstract.recv(100) == b"WATCHDOG=1"
    finally:
        abstract.close()


def test_without_notify_socket_nothing_is_sent_and_a_dead_socket_never_raises(tmp_path):
    assert not Notifier(None).enabled and not Notifier(None).send("READY=1")
    gone = Notifier(str(tmp_path / "nobody"))
    assert not gone.send("READY=1") and gone.failures == 1
    with pytest.raises(ValueError, match="NOTIFY_SOCKET"):
        Notifier("relative/path")


def test_watchdog_interval_is_half_of_watchdog_usec_for_this_process_only():
    assert watchdog_interval({"WATCHDOG_USEC": "2000000"}) == 1.0
    assert watchdog_interval({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}) is None
    mine = {"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid())}
    assert watchdog_interval(mine) == 0.25
    assert watchdog_interval({}) is None
    assert watchdog_interval({"WATCHDOG_USEC": "soon"}) is None


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0005  # off the 10 ms grid: no ping falls on a rounding boundary

    def __call__(self) -> float:
        return self.now


def test_pings_only_while_ticks_are_on_time(notify_socket, restore_gc):
    sock, path = notify_socket
    clock = FakeClock()
    service = NodeService(0.01, notifier=Notifier(path), watchdog=0.1, clock=clock)
    service.ready("test")
    assert receive(sock) == ["READY=1", "STATUS=test"]
    assert not gc.isenabled() and gc.get_freeze_count() > 0
    for _ in range(30):  # 0.3 s of on-time ticks: a ping every 0.1 s
        service.tick(0.002)
        clock.now += 0.01
    assert service.pings == 3 and drain(sock) == ["WATCHDOG=1"] * 3
    service.tick(0.05)  # a missed deadline: the next ping is withheld
    for _ in range(10):
        clock.now += 0.01
        service.tick(0.0)
    assert service.withheld == 1 and drain(sock) == []
    for _ in range(10):  # on time again: pings resume, one per 0.1 s
        clock.now += 0.01
        service.tick(0.0)
    assert drain(sock) == ["WATCHDOG=1"]
    service.stopping()
    assert receive(sock) == ["STOPPING=1"] and gc.isenabled()


class TickingNotifier:
    """Records what is sent; while READY=1 is on its way, the tick thread runs a tick."""

    def __init__(self) -> None:
        self.sent: list[str] = []
        self.service: NodeService | None = None

    def send(self, *fields: str) -> bool:
        if fields[0] == "READY=1" and self.service is not None:
            self.service.tick(0.0)
        self.sent.append(fields[0])
        return True


def test_no_watchdog_ping_can_precede_ready(restore_gc):
    notifier = TickingNotifier()
    service = NodeService(0.01, notifier=notifier, watchdog=0.1, clock=FakeClock())
    notifier.service = service
    service.tick(0.0)  # ticks before ready(): nothing is sent
    service.ready()
    service.tick(0.0)
    assert notifier.sent[0] == "READY=1" and notifier.sent.count("WATCHDOG=1") == 1


def test_a_stalled_tick_loop_withholds_the_watchdog(notify_socket, restore_gc):
    """In-process CAN node in real time: one tick stalls 0.3 s while the process lives on."""
    import can

    from bridges.can.node import CanNode

    sock, path = notify_socket
    config = load_config(CONFIG_OK)
    service = NodeService(1 / config.rate_hz, notifier=Notifier(path), watchdog=0.05)
    bus = can.Bus(interface="virtual", channel=f"ppc-stall-{uuid.uuid4().hex}")
    node = CanNode(config, 1, bus, service=service)
    stall = threading.Event()
    tick = node.driver.on_tick

    def stalling_tick(k: int, t: float) -> None:
        tick(k, t)
        if k == 50:
            stall.set()
            time.sleep(0.3)

    node.driver.on_tick = stalling_tick
    try:
        node.start()
        service.ready()
        assert receive(sock) == ["READY=1"]
        assert stall.wait(20.0)
        pings_before = service.pings
        deadline = time.monotonic() + 20.0
        while service.pings <= pings_before + 2 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        node.stop()
        bus.shutdown()
    assert node.driver.overruns >= 1
    assert service.withheld >= 1  # the late tick after the stall withheld a ping
    assert service.pings > pings_before  # and the pings resumed once ticks were on time


def test_realtime_options_that_are_not_permitted_are_one_warning(caplog, monkeypatch):
    def not_permitted(*args):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", not_permitted)
    before = os.sched_getaffinity(0)
    assert not apply_realtime(50, None)
    assert "SCHED_FIFO 50 not permitted (needs CAP_SYS_NICE" in caplog.text
    assert not apply_realtime(None, 4096)  # no such CPU
    assert "cannot pin to CPU 4096" in caplog.text
    assert os.sched_getaffinity(0) == before
    assert len(caplog.records) == 2  # one line each


def test_realtime_priority_outside_1_99_is_an_option_error(capsys):
    with pytest.raises(SystemExit):
        main(["node", "can", "--config", str(CONFIG_OK), "--vehicle", "1", "--realtime", "0"])
    assert "1..99" in capsys.readouterr().err


def assert_stops_cleanly(process: subprocess.Popen, sock: socket.socket) -> None:
    """SIGTERM: STOPPING=1 arrives (after at most 200 watchdog pings), then exit code 0."""
    process.send_signal(signal.SIGTERM)
    messages: list[str] = []
    for _ in range(200):  # bounded
        messages = receive(sock)
        if "STOPPING=1" in messages:
            break
    assert "STOPPING=1" in messages
    assert process.wait(20.0) == 0


def test_a_real_node_process_notifies_ready_pings_stops_pinging_when_stalled(
    notify_socket, startable
):
    sock, path = notify_socket
    env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"}
    env.pop("WATCHDOG_PID", None)
    command = [sys.executable, "-m", "ppc_embedded.cli", "node", "can", "--config", str(startable)]
    command += ["--vehicle", "1", "--interface", "virtual", "--channel", "ppc-notify"]
    process = subprocess.Popen(command, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    try:
        assert receive(sock)[0] == "READY=1"
        assert receive(sock) == ["WATCHDOG=1"] and receive(sock) == ["WATCHDOG=1"]
        process.send_signal(signal.SIGSTOP)  # the whole loop stalls
        time.sleep(0.1)
        drain(sock)  # anything sent before the stop
        time.sleep(0.6)  # three watchdog intervals
        assert drain(sock) == []
        process.send_signal(signal.SIGCONT)
        assert receive(sock) == ["WATCHDOG=1"]  # on time again
        assert_stops_cleanly(process, sock)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGCONT)
            process.kill()
            process.wait()
        process.stderr.close()


def unit_text(tmp_path, *words: str) -> str:
    out = tmp_path / "ppc-node.service"
    assert main(["service", "--write", str(out), *words]) == 0
    return out.read_text()


def test_the_unit_runs_the_node_as_a_notify_service_with_only_the_capabilities_it_needs(
    tmp_path,
):
    node = ["--config", str(CONFIG_OK), "--vehicle", "2", "--channel", "can1"]
    plain = unit_text(tmp_path, "can", *node)
    for line in (
        "Type=notify",
        "WatchdogSec=2s",
        "Restart=on-failure",
        "User=ppc",
        "StandardOutput=journal",
        "AmbientCapabilities=",
        "CapabilityBoundingSet=",
        "BindsTo=sys-subsystem-net-devices-can1.device",
    ):
        assert line + "\n" in plain, line
    assert f" --config {CONFIG_OK} " in plain
    assert "CAP_" not in plain.replace("CAP_NET_ADMIN and no CAP_NET_RAW", "")
    realtime = unit_text(tmp_path, "can", *node, "--realtime", "50", "--cpu", "1")
    assert "AmbientCapabilities=CAP_SYS_NICE\n" in realtime
    assert "CapabilityBoundingSet=CAP_SYS_NICE\n" in realtime
    assert "CAP_NET_RAW\n" not in realtime and "CAP_NET_ADMIN\n" not in realtime


def test_the_unit_paths_are_absolute_and_specifiers_are_escaped(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(CONFIG_OK, tmp_path / "100%.yaml")
    from argparse import Namespace

    node = Namespace(vehicle=1, config="100%.yaml", interface="udp_multicast", channel="x")
    text = unit_file("can", node, ["--config", "100%.yaml", "--vehicle", "1"])
    assert f"--config {tmp_path}/100%%.yaml --vehicle 1\n" in text
    assert "After=network-online.target" in text and "(100%%.yaml)" in text
    spaced = unit_file("can", node, ["--config", "my config.yaml"])
    assert f'--config "{tmp_path}/my config.yaml"\n' in spaced


def test_a_node_option_error_is_reported_before_any_unit_is_written(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["service", "--write", str(tmp_path / "x.service"), "can", "--vehicle", "1"])
    assert "--config" in capsys.readouterr().err and not (tmp_path / "x.service").exists()


@pytest.mark.skipif(
    shutil.which("systemd-analyze") is None and not os.environ.get("CI"),
    reason="systemd-analyze is not installed (.ci/run installs Debian's systemd package)",
)
@pytest.mark.parametrize("extra", [[], ["--realtime", "50", "--cpu", "0"]])
def test_the_unit_passes_systemd_analyze_verify(tmp_path, extra):
    name = "ppc-node-can-1.service"
    node = ["--config", str(CONFIG_OK), "--vehicle", "1", "--interface", "udp_multicast"]
    node += ["--channel", "239.74.163.2", *extra]
    assert main(["service", "--write", str(tmp_path / name), "can", *node]) == 0
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(tmp_path / name)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert name not in result.stderr, result.stderr  # no warnings about our unit


def test_a_mavlink_unit_on_a_serial_port_joins_dialout_and_needs_the_network_otherwise(tmp_path):
    node = ["--config", str(CONFIG / "ir_robots_50hz.yaml"), "--vehicle", "1"]
    serial = unit_text(tmp_path, "mavlink", *node, "--url", "/dev/ttyAMA0", "--baud", "921600")
    assert "SupplementaryGroups=dialout\n" in serial and "Type=notify\n" in serial
    udp = unit_text(tmp_path, "mavlink", *node, "--url", "udpout:127.0.0.1:14560")
    assert "dialout" not in udp and "After=network-online.target\n" in udp


def test_a_real_mavlink_node_process_notifies_ready_pings_and_stopping(notify_socket):
    sock, path = notify_socket
    env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"}
    env.pop("WATCHDOG_PID", None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    config = CONFIG / "ir_robots_50hz.yaml"
    command = [sys.executable, "-m", "ppc_embedded.cli", "node", "mavlink", "--config", str(config)]
    command += ["--vehicle", "1", "--url", f"udpin:127.0.0.1:{port}"]
    process = subprocess.Popen(command, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    try:
        assert receive(sock)[0] == "READY=1"  # the link is open; no autopilot is needed yet
        assert receive(sock) == ["WATCHDOG=1"] and receive(sock) == ["WATCHDOG=1"]
        assert_stops_cleanly(process, sock)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stderr.close()
