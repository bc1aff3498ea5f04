"""Real ArduPilot Rover SITL for the HIL suite: a platoon of simulated rovers wired like real ones.

Vehicle k (0 = the leader, i >= 1 = follower i) is one ``ardurover`` process (the real flight
code over SITL's rover model), in its own temporary directory, with system id ``1 + k`` and its
own SITL instance (``-I``: every port + 10 I). Its serial ports, as on a real rover:

========  =================  ===============================================================
port      TCP (instance I)   what the harness connects there
========  =================  ===============================================================
SERIAL0   5760 + 10 I        the ground station (:class:`Vehicle.gcs`): boots the autopilot
                             (SITL waits for this first client), drives the leader, plays the
                             operator, reads the truth (``SIM_STATE``: SITL's own simulated
                             position and velocity, 20 Hz); unsigned input is accepted here
SERIAL1   5762 + 10 I        the companion computer's UART: the node connects to a
                             :class:`Wire` (a local port the harness forwards to SERIAL1 and can
                             cut); the leader's SERIAL1 carries the leader's V2V broadcaster
SERIAL2   5763 + 10 I        the telemetry radio: :class:`Radio` joins all vehicles' radios (a
                             mesh, optional latency, loss and cuts); ArduPilot's MAVLink routing
                             forwards broadcasts between SERIAL1 and SERIAL2 by itself
SERIAL4   5764 + 10 I        a MAVLink rangefinder (``RNGFND1_TYPE 10``, forward; BD also
                             ``RNGFND2``, backward): the harness feeds it the true distance to the
                             vehicle ahead (behind); a private port (``MAV4_OPTIONS`` bit 1: not
                             forwarded), so the node reads ``DISTANCE_SENSOR`` only from its
                             autopilot's own stream, as from a real rangefinder
========  =================  ===============================================================

The gap fed to the rangefinder is the straight-line distance between the two simulated
vehicles' reference points (SITL's rover is a point: no vehicle length is subtracted unless
``vehicle_length`` is given), from ``SIM_STATE.lat_int/lon_int`` (1e-7 deg, ~1 cm) converted
with ArduPilot's own scaling (``LOCATION_SCALING_FACTOR``), each position extrapolated with its
``SIM_STATE`` velocity to the moment the reading is sent (the two vehicles' samples are up to
50 ms apart). ``DISTANCE_SENSOR`` has a 1 cm resolution; no noise is added unless asked.

Homes lie on a straight line (heading ``heading`` deg from north): vehicle k starts ``k * gap``
metres behind the leader. Everything the harness starts is stopped by PID (each SITL in its
own process group) when :meth:`SitlPlatoon.stop` runs, also when a test fails; nothing here
sleeps unbounded. Every SITL run takes :func:`sitl_lock` (``flock /tmp/ppc-sitl.lock``).

Nothing here asserts on timing: waits are bounded and fail with what they waited for.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import math
import os
import random
import select
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import bridges.mavlink  # noqa: F401  (MAVLink 2 before pymavlink loads)
from bridges.mavlink.link import Link, TcpClient
from bridges.mavlink.protocol import (
    GUIDED,
    distance_message,
    forward_speed,
    setpoint_message,
    v2v_message,
)
from bridges.mavlink.v2v import AccelerationEstimate

ROOT = Path(__file__).resolve().parents[2]
SITL_ENV = "ARDUPILOT_SITL"
#: where the binary is looked for, after $ARDUPILOT_SITL (a user's own build)
SITL_PLACES = (
    ROOT.parent / "shared" / "ardupilot-sitl" / "ardurover",
    Path("/work/shared/ardupilot-sitl/ardurover"),
)
LOCK_PATH = Path("/tmp/ppc-sitl.lock")
LOCK_WAIT = 1800.0  # s to wait for another SITL run to end
DEG_TO_M = 0.011131884502145034 * 1e7  # ArduPilot's LOCATION_SCALING_FACTOR, m per degree
CMAC = (-35.363261, 149.165230, 584.0)  # SITL's default home (Canberra model aircraft club)
INITIALISING = 16  # Rover's custom_mode during boot
TRUTH_HZ = 20.0  # SIM_STATE rate (SITL denies intervals under 50 ms)
RADIO_SYSID, RADIO_COMPID = 51, 68  # a SiK radio's RADIO_STATUS ids
RANGEFINDER_COMPID = mavlink.MAV_COMP_ID_PERIPHERAL
GCS_SYSID, GCS_COMPID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER
LEADER_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
FIRST_INSTANCE = 60  # SITL instances tried from here up (ports 6360...)


# --- the binary and the lock ---------------------------------------------------------------------
def find_sitl() -> Path | None:
    """$ARDUPILOT_SITL, else ``<repo>/../shared/ardupilot-sitl/ardurover``, else the /work one."""
    named = os.environ.get(SITL_ENV)
    candidates = [Path(named)] if named else list(SITL_PLACES)
    for path in candidates:
        if path.is_file() and os.access(path, os.X_OK):
            return path
    return None


def sitl_or_skip() -> Path:
    """The SITL binary; without one the test skips (one line), or fails when CI is set."""
    path = find_sitl()
    if path is not None:
        return path
    where = os.environ.get(SITL_ENV) or " or ".join(str(p) for p in SITL_PLACES)
    message = f"no ArduPilot Rover SITL binary at {where} (set {SITL_ENV})"
    if os.environ.get("CI"):
        pytest.fail(f"CI: {message}", pytrace=False)
    pytest.skip(message)


def _ancestors() -> set[int]:
    pids, pid = set(), os.getpid()
    while pid > 1:
        pids.add(pid)
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return pids


def _lock_holder(path: Path) -> int | None:
    """The PID holding a flock on ``path`` (from /proc/locks), if any."""
    try:
        inode = path.stat().st_ino
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if len(fields) > 5 and fields[1] == "FLOCK" and fields[5].endswith(f":{inode}"):
            return int(fields[4])
    return None


@contextlib.contextmanager
def sitl_lock(path: Path = LOCK_PATH, wait: float = LOCK_WAIT) -> Iterator[None]:
    """Hold ``flock path`` while SITL runs, so that one agent runs real-time SITL at a time.

    Taken already by a caller of ours (``flock /tmp/ppc-sitl.lock pytest ...``): nothing to do.
    Held by someone else: wait (bounded, one line printed)."""
    fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if _lock_holder(path) in _ancestors():
                yield
                return
            print(f"waiting for {path} (another SITL run)", flush=True)
            end = time.monotonic() + wait
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > end:
                        pytest.fail(f"{path} still held after {wait:g} s", pytrace=False)
                    time.sleep(1.0)
        yield
    finally:
        os.close(fd)  # releases the lock if we took it


# --- geometry ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Home:
    lat: float
    lon: float
    alt: float
    yaw: float  # deg from north

    def arg(self) -> str:
        return f"{self.lat:.9f},{self.lon:.9f},{self.alt:.2f},{self.yaw:.3f}"

    def offset(self, north: float, east: float) -> Home:
        lat = self.lat + north / DEG_TO_M
        lon = self.lon + east / (DEG_TO_M * math.cos(math.radians(self.lat)))
        return Home(lat, lon, self.alt, self.yaw)

    def behind(self, distance: float) -> Home:
        """``distance`` m behind this home along its heading (same heading)."""
        yaw = math.radians(self.yaw)
        return self.offset(-distance * math.cos(yaw), -distance * math.sin(yaw))


def north_east(origin: Home, lat_e7: int, lon_e7: int) -> tuple[float, float]:
    """A position (1e-7 deg) in metres north and east of ``origin`` (ArduPilot's flat earth)."""
    north = (lat_e7 * 1e-7 - origin.lat) * DEG_TO_M
    east = (lon_e7 * 1e-7 - origin.lon) * DEG_TO_M * math.cos(math.radians(origin.lat))
    return north, east


# --- processes and ports -------------------------------------------------------------------------
def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as probe:
        try:
            probe.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def instance_ports(instance: int) -> dict[str, int]:
    base = 5760 + 10 * instance
    return {"gcs": base, "node": base + 2, "radio": base + 3, "rangefinder": base + 4}


def free_instances(count: int, first: int = FIRST_INSTANCE) -> list[int]:
    """``count`` consecutive SITL instances whose TCP ports and UDP RC-input port are free."""
    start = first
    while start < 5000:
        block = range(start, start + count)
        if all(
            all(_port_free(p, socket.SOCK_STREAM) for p in instance_ports(i).values())
            and _port_free(5501 + 10 * i, socket.SOCK_DGRAM)
            for i in block
        ):
            return list(block)
        start += count
    raise RuntimeError("no free SITL instances")


def stop_process(process: subprocess.Popen, grace: float = 3.0) -> None:
    """SIGTERM the process group, SIGKILL it after ``grace`` s; reap it."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(grace)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(grace)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)  # whatever it left in its group


def harness_params(*, front: bool, rear: bool, max_range: float, sensor_unsigned: bool) -> str:
    """The parameters the harness adds to ``rover.parm`` (and ``fast-start.parm``). The leader
    has no rangefinder (``front=False``): with arming checks on (EKF3 runs), a configured one
    without data refuses arming ("Arm: Rangefinder 1: No Data")."""
    lines = [
        "# written by hil_tests/sitl/harness.py",
        "SERIAL4_PROTOCOL 2",  # the rangefinder's port: MAVLink 2 (the 4th MAVLink port: MAV4)
        # bit 1: don't forward (the sensor's own messages stay off the other links);
        # bit 0: accept it unsigned once signing is on (a rangefinder has no key)
        f"MAV4_OPTIONS {3 if sensor_unsigned else 2}",
        # the radio (SERIAL2 = MAV3) carries the platoon's broadcasts, not telemetry streams
        *(f"MAV3_{group} 0" for group in STREAM_GROUPS),
    ]
    sensors = [(1, 0), (2, 4)] if rear else [(1, 0)]
    for number, orientation in sensors if front else []:
        lines += [
            f"RNGFND{number}_TYPE 10",
            f"RNGFND{number}_ORIENT {orientation}",
            f"RNGFND{number}_MIN 0.1",
            f"RNGFND{number}_MAX {max_range:g}",
        ]
    return "\n".join(lines) + "\n"


STREAM_GROUPS = (
    "RAW_SENS",
    "EXT_STAT",
    "RC_CHAN",
    "RAW_CTRL",
    "POSITION",
    "EXTRA1",
    "EXTRA2",
    "EXTRA3",
    "PARAMS",
)


class SitlProcess:
    """One ``ardurover`` in ``directory``: started, killed ("power cut") and started again."""

    def __init__(
        self,
        binary: Path,
        *,
        instance: int,
        sysid: int,
        directory: Path,
        defaults: Sequence[Path],
    ) -> None:
        self.binary = binary
        self.instance = instance
        self.sysid = sysid
        self.directory = directory
        self.defaults = list(defaults)
        self.ports = instance_ports(instance)
        self.process: subprocess.Popen | None = None
        self.starts = 0

    def start(self, home: Home, *, wipe: bool = True) -> None:
        """Start it (it boots once the ground station connects to SERIAL0)."""
        if self.alive:
            raise RuntimeError(f"SITL {self.sysid} is already running")
        command = [
            str(self.binary),
            *(["-w"] if wipe else []),
            "--model",
            "rover",
            "--speedup",
            "1",
            "-I",
            str(self.instance),
            "--sysid",
            str(self.sysid),
            "--home",
            home.arg(),
            "--defaults",
            ",".join(str(p) for p in self.defaults),
            "--serial4",
            "tcp:4",
        ]
        self.starts += 1
        log = open(self.directory / f"sitl-{self.starts}.log", "wb")  # noqa: SIM115
        try:
            self.process = subprocess.Popen(
                command,
                cwd=self.directory,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: stopped as one
            )
        finally:
            log.close()

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def kill(self) -> None:
        """A power cut: SIGKILL, no clean shutdown."""
        if self.process is not None and self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(5.0)

    def stop(self) -> None:
        if self.process is not None:
            stop_process(self.process)


# --- the links the harness plays -----------------------------------------------------------------
class Wire:
    """The companion computer's UART to SERIAL1, as a local TCP port the node connects to.

    Bytes pass both ways unchanged; :meth:`cut` loses them for a while (an unplugged cable: the
    node's socket stays open). The autopilot's side reconnects by itself when SITL restarts.
    """

    def __init__(self, upstream_port: int) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.upstream = TcpClient(f"127.0.0.1:{upstream_port}", source_system=0, source_component=0)
        self.client: socket.socket | None = None
        self.cut_until = -math.inf

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def cut(self, seconds: float) -> None:
        self.cut_until = time.monotonic() + seconds

    @property
    def is_cut(self) -> bool:
        return time.monotonic() < self.cut_until

    def fds(self) -> list[int]:
        fds = [self.listener.fileno()]
        if self.client is not None:
            fds.append(self.client.fileno())
        if self.upstream.fd is not None:
            fds.append(self.upstream.fd)
        return fds

    def pump(self) -> None:
        if self.client is None:
            try:
                self.client, _ = self.listener.accept()
                self.client.setblocking(False)
            except BlockingIOError:
                pass
        down = self.upstream.recv(65536)
        if down and self.client is not None and not self.is_cut:
            self._to_client(down)
        if self.client is None:
            return
        try:
            up = self.client.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            up = b""
        if not up:  # the node went away: accept the next one
            self.client.close()
            self.client = None
            return
        if not self.is_cut:
            self.upstream.write(up)

    def _to_client(self, data: bytes) -> None:
        with contextlib.suppress(BlockingIOError, OSError):
            assert self.client is not None
            self.client.sendall(data)

    def close(self) -> None:
        for sock in (self.client, self.listener):
            if sock is not None:
                sock.close()
        self.upstream.close()


@dataclass
class RadioOptions:
    """The telemetry-radio mesh: one-way latency [s], loss probability per frame, queue bound."""

    latency: float = 0.0
    loss: float = 0.0
    queue: int = 200  # frames waiting per receiver; the oldest is dropped beyond it
    seed: int = 1


class Radio:
    """Every frame a vehicle's autopilot sends on its radio port reaches every other vehicle's
    radio port (a mesh of telemetry radios), unchanged (source ids and signature kept), after
    ``latency``, unless lost or cut. Each radio also sends RADIO_STATUS at 1 Hz, as a SiK radio
    does: ArduPilot learns a route on the port from it, and only forwards broadcasts to ports
    with a learned route (``MAVLink_routing::check_and_forward``)."""

    def __init__(self, links: dict[int, Link], options: RadioOptions) -> None:
        self.links = links
        self.options = options
        self.random = random.Random(options.seed)
        self.queues: dict[int, deque[tuple[float, bytes]]] = {
            k: deque(maxlen=options.queue) for k in links
        }
        self.cut_until: dict[int, float] = dict.fromkeys(links, -math.inf)
        self.delivered = 0
        self.dropped = 0
        self._status = mavlink.MAVLink(None, RADIO_SYSID, RADIO_COMPID)
        self._next_status = 0.0

    def cut(self, vehicle: int, seconds: float) -> None:
        """Vehicle ``vehicle``'s radio hears and sends nothing for ``seconds``."""
        self.cut_until[vehicle] = time.monotonic() + seconds

    def is_cut(self, vehicle: int, now: float) -> bool:
        return now < self.cut_until[vehicle]

    def heard(self, source: int, frame: bytes, now: float) -> None:
        if self.is_cut(source, now):
            self.dropped += len(self.links) - 1
            return
        for k, queue in self.queues.items():
            if k == source:
                continue
            if self.is_cut(k, now) or self.random.random() < self.options.loss:
                self.dropped += 1
                continue
            if len(queue) == queue.maxlen:  # full: the oldest frame is lost
                self.dropped += 1
            queue.append((now + self.options.latency, frame))

    def flush(self, now: float) -> None:
        if now >= self._next_status:
            self._next_status = now + 1.0
            status = mavlink.MAVLink_radio_status_message(200, 200, 100, 0, 0, 0, 0)
            frame = status.pack(self._status)
            for link in self.links.values():
                link.forward(frame)
        for k, queue in self.queues.items():
            while queue and queue[0][0] <= now:
                _, frame = queue.popleft()
                if self.is_cut(k, now):
                    self.dropped += 1
                    continue
                self.links[k].forward(frame)
                self.delivered += 1


# --- what the harness records --------------------------------------------------------------------
@dataclass(frozen=True)
class TruthSample:
    t: float  # s since the platoon started (harness clock)
    north: float  # m from the leader's first home
    east: float
    yaw: float  # rad
    speed: float  # m/s along the heading (SIM_STATE vn, ve)
    vn: float
    ve: float


@dataclass(frozen=True)
class ModeSample:
    t: float
    custom_mode: int
    armed: bool
    system_status: int
    signed: bool = False  # the heartbeat carried a MAVLink 2 signature


@dataclass(frozen=True)
class Text:
    t: float
    sysid: int
    compid: int
    severity: int
    text: str


@dataclass
class Vehicle:
    """One SITL rover and the harness's links to it (index 0: the leader)."""

    index: int
    sysid: int
    process: SitlProcess
    home: Home
    gcs: Link
    radio: Link
    rangefinder: Link | None  # followers
    wire: Wire | None  # followers: the node's UART
    leader_link: Link | None  # the leader: its V2V broadcaster on SERIAL1
    truth: list[TruthSample] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)  #: (t, true front gap)
    modes: list[ModeSample] = field(default_factory=list)  #: heartbeats that changed something
    acks: deque = field(default_factory=lambda: deque(maxlen=50))  #: (t, COMMAND_ACK)
    last_heartbeat: float = -math.inf
    heartbeat: ModeSample | None = None
    truth_requested: float = -math.inf
    gcs_connects: int = 0
    boots: int = 0  #: INITIALISING heartbeats seen after one that was not (reboots + 1)
    down: bool = False  #: its SITL was killed on purpose (a reboot in progress)

    @property
    def latest(self) -> TruthSample | None:
        return self.truth[-1] if self.truth else None


def leader_profile(
    *,
    wait: float = 2.0,
    cruise: float = 1.0,
    accel: float = 1.0,
    change_at: float | None = None,
    change_to: float | None = None,
    stop_at: float | None = None,
) -> Callable[[float], float]:
    """v(t) of the leader [m/s], t from :meth:`SitlPlatoon.drive_leader`: stand ``wait`` s, ramp
    to ``cruise`` at ``accel``, change to ``change_to`` at ``change_at``, stop at ``stop_at``
    (ramps at ``accel``; ArduPilot's ATC_ACCEL_MAX / ATC_DECEL_MAX slew it too)."""
    points = [(0.0, 0.0), (wait, 0.0), (wait + cruise / accel, cruise)]
    speed = cruise
    for at, to in ((change_at, change_to), (stop_at, 0.0)):
        if at is None or to is None:
            continue
        points += [(at, speed), (at + abs(to - speed) / accel, to)]
        speed = to

    def profile(t: float) -> float:
        if t >= points[-1][0]:
            return points[-1][1]
        for (t0, v0), (t1, v1) in itertools.pairwise(points):
            if t0 <= t < t1:
                return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        return 0.0

    return profile


# --- the platoon ---------------------------------------------------------------------------------
class SitlPlatoon:
    """A leader and ``followers`` SITL rovers on a line, with every link a real rover has.

    ``start()`` boots them; the nodes are the caller's (see :meth:`node_options`). The harness's
    own thread serves every link; the test thread calls the operator methods (thread-safe sends)
    and reads the records.
    """

    def __init__(
        self,
        binary: Path,
        followers: int,
        *,
        gap: float = 2.3,
        heading: float = 0.0,
        ekf3: bool = False,
        rear: bool = False,
        max_range: float = 8.0,
        vehicle_length: float = 0.0,
        range_noise: float = 0.0,
        radio: RadioOptions | None = None,
        signing_key: bytes | None = None,
        leader_distance: bool = False,
        tlogs: bool = True,
        workdir: Path | None = None,
        keep: bool = False,
    ) -> None:
        if followers < 1:
            raise ValueError("a platoon needs at least one follower")
        self.binary = binary
        self.followers = followers
        self.gap = gap
        self.rear = rear
        self.max_range = max_range
        self.vehicle_length = vehicle_length
        self.range_noise = range_noise
        self.ekf3 = ekf3
        self.signing_key = signing_key
        self.leader_distance = leader_distance
        self.keep = keep
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix="ppc-sitl-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.origin = Home(*CMAC, heading)
        self._random = random.Random(7)
        sitl_dir = binary.parent
        defaults = [sitl_dir / "rover.parm"]
        if not ekf3:
            defaults.append(sitl_dir / "fast-start.parm")
        instances = free_instances(followers + 1)
        self.vehicles: list[Vehicle] = []
        for k, instance in enumerate(instances):
            directory = self.workdir / f"vehicle{k}"
            directory.mkdir(exist_ok=True)
            sysid = 1 + k
            params = directory / "harness.parm"
            params.write_text(
                harness_params(
                    front=k > 0,
                    rear=rear and k < followers,
                    max_range=max_range,
                    sensor_unsigned=True,
                )
            )
            process = SitlProcess(
                binary,
                instance=instance,
                sysid=sysid,
                directory=directory,
                defaults=[*defaults, params],
            )
            ports = process.ports
            tlog = directory / "gcs.tlog" if tlogs else None
            gcs = Link(
                f"tcp:127.0.0.1:{ports['gcs']}",
                source_system=GCS_SYSID,
                source_component=GCS_COMPID,
                tlog=tlog,
            )
            radio_link = Link(
                f"tcp:127.0.0.1:{ports['radio']}",
                source_system=RADIO_SYSID,
                source_component=RADIO_COMPID,
            )
            rangefinder = wire = leader_link = None
            if k > 0:
                rangefinder = Link(
                    f"tcp:127.0.0.1:{ports['rangefinder']}",
                    source_system=sysid,
                    source_component=RANGEFINDER_COMPID,
                )
                wire = Wire(ports["node"])
            else:
                leader_link = Link(
                    f"tcp:127.0.0.1:{ports['node']}",
                    source_system=sysid,
                    source_component=LEADER_COMPID,
                    signing_key=signing_key,
                )
            home = self.origin.behind(k * gap)
            self.vehicles.append(
                Vehicle(k, sysid, process, home, gcs, radio_link, rangefinder, wire, leader_link)
            )
        self.radio = Radio({v.index: v.radio for v in self.vehicles}, radio or RadioOptions())
        self.t0 = time.monotonic()
        self._profile: Callable[[float], float] | None = None
        self._profile_start: float | None = None
        self.leader_setpoints = 0
        self._leader_yaw: float | None = None
        self._leader_accel = AccelerationEstimate()  # as a node estimates its own
        self._next_beat = 0.0
        self._next_leader = 0.0
        self.texts: list[Text] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._started = False

    # --- life cycle ------------------------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic() - self.t0

    def start(self) -> None:
        """Start every SITL and the harness thread (the GCS connection boots each autopilot)."""
        self.t0 = time.monotonic()
        for vehicle in self.vehicles:
            vehicle.process.start(vehicle.home)
        self._started = True
        self._thread = threading.Thread(target=self._serve, name="sitl-harness", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and every SITL (by process group), close every link; idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
        for vehicle in self.vehicles:
            vehicle.process.stop()
            for link in (vehicle.gcs, vehicle.radio, vehicle.rangefinder, vehicle.leader_link):
                if link is not None:
                    link.close()
            if vehicle.wire is not None:
                vehicle.wire.close()
        if not self.keep:
            shutil.rmtree(self.workdir, ignore_errors=True)
        error, self._error = self._error, None
        if error is not None:
            raise error

    def check(self) -> None:
        """Raise what stopped the harness thread (a bug in the harness, not in the node)."""
        if self._error is not None:
            raise self._error
        for vehicle in self.vehicles:
            process = vehicle.process.process
            if process is not None and process.poll() is not None and not vehicle.down:
                raise RuntimeError(
                    f"SITL of vehicle {vehicle.index} exited with {process.returncode} "
                    f"(log: {vehicle.process.directory})"
                )

    # --- what the nodes need ---------------------------------------------------------------------
    def node_options(self, i: int) -> dict:
        """NodeOptions keywords for follower i's node on this platoon (URL, system ids, V2V)."""
        vehicle = self.vehicles[i]
        assert vehicle.wire is not None, "vehicle 0 is the leader (no node)"
        return {
            "vehicle": i,
            "url": vehicle.wire.url,
            "clock": "realtime",
            "target_system": vehicle.sysid,
            "source_system": vehicle.sysid,
            "v2v_broadcast": True,
            "v2v_leader": self.vehicles[0].sysid,
            "v2v_predecessor": self.vehicles[i - 1].sysid,
            "signing_key": self.signing_key,
        }

    # --- the harness thread ----------------------------------------------------------------------
    def _links(self) -> list[Link]:
        links = []
        for vehicle in self.vehicles:
            links += [vehicle.gcs, vehicle.radio]
            links += [link for link in (vehicle.rangefinder, vehicle.leader_link) if link]
        return links

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                fds = [link.fileno for link in self._links()]
                wires = [v.wire for v in self.vehicles if v.wire is not None]
                fds += [fd for wire in wires for fd in wire.fds()]
                ready = [fd for fd in fds if fd is not None]
                timeout = 0.005 if len(ready) < len(fds) else 0.01
                with contextlib.suppress(OSError, ValueError):
                    select.select(ready, [], [], timeout)
                now = self.now()
                for vehicle in self.vehicles:
                    self._pump(vehicle, now)
                for wire in wires:
                    wire.pump()
                self.radio.flush(time.monotonic())
                self._periodic(now)
        except BaseException as exc:  # re-raised by stop() / check()
            self._error = exc

    def _pump(self, vehicle: Vehicle, now: float) -> None:
        if vehicle.gcs.connects != vehicle.gcs_connects:  # (re)connected: a new boot
            vehicle.gcs_connects = vehicle.gcs.connects
            vehicle.truth_requested = -math.inf
        for msg in vehicle.gcs.receive():
            self._from_gcs_port(vehicle, msg, now)
        wall = time.monotonic()
        for msg in vehicle.radio.receive():
            self.radio.heard(vehicle.index, bytes(msg.get_msgbuf()), wall)
        if vehicle.rangefinder is not None:
            for _ in vehicle.rangefinder.receive():
                pass  # the autopilot's heartbeats and text on the sensor's port
        if vehicle.leader_link is not None:
            for msg in vehicle.leader_link.receive():
                self._leader_broadcast(vehicle, msg)

    def _from_gcs_port(self, vehicle: Vehicle, msg, now: float) -> None:
        kind, src = msg.get_type(), msg.get_srcSystem()
        if kind == "STATUSTEXT":
            if src == vehicle.sysid:  # (the other vehicles' come through the radio too)
                self.texts.append(Text(now, src, msg.get_srcComponent(), msg.severity, msg.text))
            return
        if src != vehicle.sysid or msg.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1:
            return  # other systems, forwarded by the autopilot's router
        if kind == "HEARTBEAT":
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            signed = bool(msg._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)
            sample = ModeSample(now, msg.custom_mode, armed, msg.system_status, signed)
            previous = vehicle.heartbeat
            if msg.custom_mode == INITIALISING and (
                previous is None or previous.custom_mode != INITIALISING
            ):
                vehicle.boots += 1
            if previous is None or (
                (previous.custom_mode, previous.armed, previous.system_status, previous.signed)
                != (sample.custom_mode, sample.armed, sample.system_status, sample.signed)
            ):
                vehicle.modes.append(sample)
            vehicle.heartbeat, vehicle.last_heartbeat = sample, now
            if now - vehicle.truth_requested > 2.0 and not self._truth_flowing(vehicle, now):
                vehicle.truth_requested = now
                self._command(
                    vehicle,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    mavlink.MAVLINK_MSG_ID_SIM_STATE,
                    1e6 / TRUTH_HZ,
                )
        elif kind == "SIM_STATE":
            self._truth(vehicle, msg, now)
        elif kind == "COMMAND_ACK":
            vehicle.acks.append((now, msg))

    def _truth_flowing(self, vehicle: Vehicle, now: float) -> bool:
        latest = vehicle.latest
        return latest is not None and now - latest.t < 1.0

    def _truth(self, vehicle: Vehicle, msg, now: float) -> None:
        north, east = north_east(self.origin, msg.lat_int, msg.lon_int)
        speed = forward_speed(msg.vn, msg.ve, msg.yaw)
        vehicle.truth.append(TruthSample(now, north, east, msg.yaw, speed, msg.vn, msg.ve))
        if vehicle.index > 0:
            self._feed_range(vehicle, self.vehicles[vehicle.index - 1], 0, now)
        if self.rear and 0 < vehicle.index < self.followers:
            self._feed_range(vehicle, self.vehicles[vehicle.index + 1], 4, now)

    def _distance(self, a: Vehicle, b: Vehicle, now: float) -> float | None:
        sa, sb = a.latest, b.latest
        if sa is None or sb is None or now - sb.t > 0.5:
            return None
        north = (sb.north + sb.vn * (now - sb.t)) - (sa.north + sa.vn * (now - sa.t))
        east = (sb.east + sb.ve * (now - sb.t)) - (sa.east + sa.ve * (now - sa.t))
        return math.hypot(north, east) - self.vehicle_length

    def _feed_range(self, vehicle: Vehicle, other: Vehicle, orientation: int, now: float) -> None:
        gap = self._distance(vehicle, other, now)
        if gap is None or vehicle.rangefinder is None:
            return
        if orientation == 0:
            vehicle.gaps.append((now, gap))
        measured = gap + (self._random.gauss(0.0, self.range_noise) if self.range_noise else 0.0)
        centimetres = min(max(round(measured * 100), 0), 65534)
        vehicle.rangefinder.send(
            mavlink.MAVLink_distance_sensor_message(
                round(now * 1000) & 0xFFFFFFFF,
                10,
                round(self.max_range * 100),
                centimetres,
                mavlink.MAV_DISTANCE_SENSOR_LASER,
                orientation,
                orientation,
                0,
            )
        )

    def _leader_broadcast(self, leader: Vehicle, msg) -> None:
        """The leader's companion computer: its state as V2V, encoded and estimated as a node
        does (:class:`~bridges.mavlink.v2v.AccelerationEstimate` on the autopilot's clock)."""
        if msg.get_srcSystem() != leader.sysid:
            return
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self._leader_yaw = msg.yaw
        elif kind == "LOCAL_POSITION_NED" and self._leader_yaw is not None:
            yaw = self._leader_yaw
            speed = forward_speed(msg.vx, msg.vy, yaw)
            along = forward_speed(msg.x, msg.y, yaw)
            accel = self._leader_accel.update(msg.time_boot_ms / 1000.0, speed)
            stamp = round(time.time() * 1e6)
            assert leader.leader_link is not None
            leader.leader_link.send(
                v2v_message(stamp, along, speed, math.nan if accel is None else accel)
            )
            if self.leader_distance:
                leader.leader_link.send(distance_message(stamp, 0.0))

    def _periodic(self, now: float) -> None:
        if now >= self._next_beat:
            self._next_beat = now + 1.0
            for vehicle in self.vehicles:
                vehicle.gcs.send(
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                    )
                )
            leader = self.vehicles[0]
            assert leader.leader_link is not None
            leader.leader_link.send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
                )
            )
            if leader.heartbeat is not None and leader.heartbeat.custom_mode != INITIALISING:
                for msg_id in (
                    mavlink.MAVLINK_MSG_ID_ATTITUDE,
                    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                ):  # on its own port; repeated every second: cheap, and survives a reboot
                    leader.leader_link.send(
                        mavlink.MAVLink_command_long_message(
                            leader.sysid,
                            1,
                            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                            0,
                            msg_id,
                            1e6 / TRUTH_HZ,
                            0,
                            0,
                            0,
                            0,
                            0,
                        )
                    )
        if self._profile is not None and now >= self._next_leader:
            self._next_leader = now + 1.0 / TRUTH_HZ
            assert self._profile_start is not None
            speed = self._profile(now - self._profile_start)
            leader = self.vehicles[0]
            leader.gcs.send(setpoint_message(leader.sysid, 1, round(now * 1000), speed))
            self.leader_setpoints += 1

    # --- operator (test thread) ------------------------------------------------------------------
    def _command(self, vehicle: Vehicle, command: int, *params: float) -> None:
        values = [*params, *[0.0] * (7 - len(params))]
        vehicle.gcs.send(
            mavlink.MAVLink_command_long_message(vehicle.sysid, 1, command, 0, *values)
        )

    def command(self, k: int, command: int, *params: float, timeout: float = 5.0) -> int:
        """A COMMAND_LONG from the ground station to vehicle k's autopilot; its ACK's result."""
        vehicle = self.vehicles[k]
        sent = self.now()
        self._command(vehicle, command, *params)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, ack in list(vehicle.acks):
                if t >= sent and ack.command == command:
                    return ack.result
            time.sleep(0.02)
        pytest.fail(f"vehicle {k}: no COMMAND_ACK for command {command} within {timeout:g} s")

    def set_mode(self, k: int, mode: int) -> int:
        """The operator switches vehicle k's mode (DO_SET_MODE from the ground station)."""
        return self.command(
            k, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )

    def arm(self, k: int, armed: bool = True) -> int:
        return self.command(k, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)

    def command_node(self, i: int, command: int, *params: float) -> None:
        """A COMMAND_LONG to follower i's node (component 191), routed by its autopilot."""
        vehicle = self.vehicles[i]
        values = [*params, *[0.0] * (7 - len(params))]
        vehicle.gcs.send(
            mavlink.MAVLink_command_long_message(
                vehicle.sysid, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER, command, 0, *values
            )
        )

    def setup_signing(self, key: bytes) -> None:
        """SETUP_SIGNING on every autopilot, as MAVProxy's ``signing setup`` does."""
        stamp = int((time.time() - 1420070400) * 1e5)  # 10 us since 2015-01-01
        for vehicle in self.vehicles:
            vehicle.gcs.send(
                mavlink.MAVLink_setup_signing_message(vehicle.sysid, 1, list(key), stamp)
            )

    def drive_leader(self, profile: Callable[[float], float]) -> None:
        """Start streaming the leader's set-points: v = profile(t since now)."""
        self._profile_start = self.now()
        self._profile = profile

    @property
    def leader_time(self) -> float | None:
        """Time since :meth:`drive_leader` [s] (None before)."""
        return None if self._profile_start is None else self.now() - self._profile_start

    def engage_leader(self, timeout: float = 90.0) -> None:
        """Put the leader in GUIDED and arm it, as its operator would (bounded; fails with why)."""
        self.wait_ready(0, timeout)
        self.engage(0, GUIDED, timeout)

    def engage(self, k: int, mode: int, timeout: float) -> None:
        """The operator puts vehicle k in ``mode`` and arms it, until both hold 2 s (bounded)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            beat = self.vehicles[k].heartbeat
            if beat is not None and beat.custom_mode == mode and beat.armed:
                if self.held(k, lambda b: b.custom_mode == mode and b.armed, 2.0):
                    return
                continue
            if beat is not None and beat.custom_mode != mode:
                self.set_mode(k, mode)
            elif beat is not None and not beat.armed:
                self.arm(k)
            time.sleep(1.0)
        who = "the leader" if k == 0 else f"vehicle {k}"
        pytest.fail(f"{who} was not armed in mode {mode} within {timeout:g} s: {self.texts[-5:]}")

    def held(self, k: int, condition: Callable[[ModeSample], bool], dwell: float) -> bool:
        """``condition`` holds on every heartbeat of vehicle k for ``dwell`` s (waits)."""
        end = time.monotonic() + dwell
        while time.monotonic() < end:
            beat = self.vehicles[k].heartbeat
            if beat is None or not condition(beat):
                return False
            time.sleep(0.05)
        return True

    def wait_ready(self, k: int, timeout: float = 60.0) -> None:
        """Vehicle k is past INITIALISING (heartbeat in another mode)."""
        self.wait(
            lambda: (b := self.vehicles[k].heartbeat) is not None and b.custom_mode != INITIALISING,
            timeout,
            f"vehicle {k} to finish booting",
        )

    def reboot(self, k: int, down: float = 1.0) -> None:
        """Vehicle k's autopilot loses power and boots again where its vehicle stands (SITL's
        world restarts with it: the home is set to its last true position and heading)."""
        vehicle = self.vehicles[k]
        latest = vehicle.latest
        assert latest is not None, f"no truth of vehicle {k} yet"
        vehicle.down = True
        vehicle.process.kill()
        time.sleep(down)
        here = self.origin.offset(latest.north, latest.east)
        vehicle.home = Home(here.lat, here.lon, here.alt, math.degrees(latest.yaw) % 360.0)
        vehicle.heartbeat = None
        vehicle.process.start(vehicle.home, wipe=False)  # parameters (and the signing key) kept
        vehicle.down = False

    def cut_node_link(self, i: int, seconds: float) -> None:
        wire = self.vehicles[i].wire
        assert wire is not None
        wire.cut(seconds)

    # --- waiting and reading ---------------------------------------------------------------------
    def wait(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Poll ``condition`` (bounded); fail with ``what`` (and the harness's state) if not."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.check()
            if condition():
                return
            time.sleep(0.05)
        modes = {v.index: v.heartbeat for v in self.vehicles}
        pytest.fail(
            f"timed out after {timeout:g} s waiting for {what}; heartbeats {modes}; "
            f"last texts {[t.text for t in self.texts[-6:]]}"
        )

    def sleep(self, seconds: float) -> None:
        """Let the platoon run ``seconds`` s (checking that the harness is alive)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.check()
            time.sleep(min(0.1, max(0.0, end - time.monotonic())))

    def texts_from(self, sysid: int, compid: int | None = None, since: float = 0.0) -> list[str]:
        return [
            t.text
            for t in list(self.texts)
            if t.sysid == sysid and (compid is None or t.compid == compid) and t.t >= since
        ]

    def gap_range(self, i: int, since: float = 0.0, until: float = math.inf) -> tuple[float, float]:
        gaps = [g for t, g in self.vehicles[i].gaps if since <= t <= until]
        assert gaps, f"no true gap of follower {i} between {since:g} and {until:g} s"
        return min(gaps), max(gaps)


def read_tlog(path: str | Path) -> list[tuple[float, mavlink.MAVLink_message]]:
    """A telemetry log as (Unix time of the entry, message), in order."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    entries = []
    try:
        while (msg := log.recv_msg()) is not None:
            if msg.get_type() != "BAD_DATA":
                entries.append((msg._timestamp, msg))
    finally:
        log.close()
    return entries


@dataclass
class NodeLog:
    """What a node's ``--tlog`` says it received from its autopilot and sent (Unix times)."""

    heartbeats: list[tuple[float, int, bool]]  #: (t, custom_mode, armed) from the autopilot
    setpoints: list[tuple[float, float]]  #: (t, vx) sent
    commands: list[tuple[float, int]]  #: (t, COMMAND_LONG number) sent to the autopilot
    texts: list[tuple[float, str]]  #: STATUSTEXTs sent

    @classmethod
    def read(cls, path: str | Path, sysid: int) -> NodeLog:
        log = cls([], [], [], [])
        for t, msg in read_tlog(path):
            kind, src, comp = msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent()
            if (src, comp) == (sysid, mavlink.MAV_COMP_ID_AUTOPILOT1) and kind == "HEARTBEAT":
                armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                log.heartbeats.append((t, msg.custom_mode, armed))
            elif (src, comp) == (sysid, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER):
                if kind == "SET_POSITION_TARGET_LOCAL_NED":
                    log.setpoints.append((t, msg.vx))
                elif kind == "COMMAND_LONG":
                    log.commands.append((t, msg.command))
                elif kind == "STATUSTEXT":
                    log.texts.append((t, msg.text))
        return log

    def first_heartbeat(self, condition: Callable[[int, bool], bool], after: float = 0.0) -> float:
        """Unix time of the first received heartbeat after ``after`` with condition(mode, armed)."""
        for t, mode, armed in self.heartbeats:
            if t >= after and condition(mode, armed):
                return t
        raise AssertionError(f"no such heartbeat after {after} in the node's tlog")


def dataflash(vehicle: Vehicle, types: Sequence[str]) -> list:
    """The messages of ``types`` in vehicle's newest DataFlash log (ArduPilot's own ``.BIN``;
    ``TimeUS`` is its boot clock)."""
    from pymavlink import DFReader

    logs = sorted((vehicle.process.directory / "logs").glob("*.BIN"))
    assert logs, f"no DataFlash log in {vehicle.process.directory / 'logs'}"
    log = DFReader.DFReader_binary(str(logs[-1]))
    messages = []
    while (msg := log.recv_match(type=list(types))) is not None:
        messages.append(msg)
    return messages


@contextlib.contextmanager
def sitl_platoon(binary: Path, followers: int, **options) -> Iterator[SitlPlatoon]:
    """A started :class:`SitlPlatoon`, stopped (every process) whatever happens."""
    platoon = SitlPlatoon(binary, followers, **options)
    try:
        platoon.start()
        yield platoon
    finally:
        platoon.stop()
