"""Our rover design against what a user would pick instead, on real ArduPilot Rover SITL.

    PYTHONPATH=. python benchmarks/sitl_compare.py [--followers 1,2,4] [--laws ppc,follow,p]

Every run: a SITL leader and N SITL followers on the harness of hil_tests/sitl/sitl_harness.py,
the leader driven with ``config/ardupilot_rover_leader_command.csv`` (stand 10 s, 1 m/s, 0.5 m/s
at 25 s, stop at 35 s), started once every follower is in control. The followers:

* ``ppc``: our node (``MavlinkNode``) with ``config/ardupilot_rover_20hz.yaml``,
  ``--no-reverse`` (stop speed 0.1 m/s), the leader's speed and acceleration over V2V;
* ``follow``: ArduPilot's own FOLLOW mode (AP_Follow): ``FOLL_ENABLE 1``, ``FOLL_SYSID`` the
  predecessor, ``FOLL_OFS_X -2.3``, ``FOLL_OFS_TYPE 1`` (offset in the target's heading frame),
  the predecessor's GLOBAL_POSITION_INT at 20 Hz over the radio mesh; other FOLL_ defaults;
* ``p``: a plain proportional node, ``v = v_0 + k (gap - 2.3)``, ``k`` = 0.5 1/s (the largest
  round gain whose linear loop on the fitted rover model is string-stable, ``|T|`` <= 1, with
  an 80 degree phase margin), the leader's speed v_0 over V2V, the same ranges, the same
  ``--no-reverse`` rule, 20 Hz.

Measured on the true positions (SIM_STATE, 20 Hz) from the leader's start: min and max gap, the
steady cruise error (the last 3 s of each cruise phase), the slowest speed (< -0.02 m/s is
reversing), the largest heading change (> 90 degrees: a U-turn), each follower's peak speed (string
stability: the peaks must not grow down the chain), faults. One run per law and size; the table
is printed in markdown. Real time: note ``uptime``; it holds the SITL lock.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "hil_tests" / "sitl"))

import pytest  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402
from sitl_harness import SitlPlatoon, find_sitl, sitl_lock  # noqa: E402

from bridges.mavlink.link import Link  # noqa: E402
from bridges.mavlink.node import MavlinkNode, NodeOptions  # noqa: E402
from bridges.mavlink.protocol import V2V_MESSAGE, setpoint_message  # noqa: E402
from ppc_embedded import load_config  # noqa: E402
from ppc_embedded.sim.models import CsvLeader  # noqa: E402

CONFIG = ROOT / "config" / "ardupilot_rover_20hz.yaml"
COMMAND = ROOT / "config" / "ardupilot_rover_leader_command.csv"
GAP = 2.3
STEADY = ((22.0, 25.0), (32.0, 35.0))
FOLLOW = 6  # Rover mode number
GUIDED = 15
P_GAIN = 0.5  # 1/s
STOP_SPEED = 0.1  # m/s, ArduPilot's ATC_STOP_SPEED: below it the node sends 0
RATE = 20.0


def interval(system: int, message: int) -> mavlink.MAVLink_command_long_message:
    """SET_MESSAGE_INTERVAL: ``message`` at 20 Hz."""
    return mavlink.MAVLink_command_long_message(
        system, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, message, 1e6 / RATE, 0, 0, 0, 0, 0
    )


def load() -> str:
    return Path("/proc/loadavg").read_text().split(" ", 3)[:3].__str__()


class PlainP:
    """The plain proportional node: its own thread-free loop, stepped by :func:`run`."""

    def __init__(self, platoon: SitlPlatoon, i: int) -> None:
        vehicle = platoon.vehicles[i]
        assert vehicle.wire is not None
        self.sysid, self.leader = vehicle.sysid, platoon.vehicles[0].sysid
        self.link = Link(vehicle.wire.url, source_system=vehicle.sysid, source_component=191)
        self.gap: float | None = None
        self.leader_speed = 0.0
        self.next_beat = 0.0

    def tick(self, now: float) -> None:
        for msg in self.link.receive():
            kind, source = msg.get_type(), msg.get_srcSystem()
            if kind == "DISTANCE_SENSOR" and (source, msg.get_srcComponent()) == (self.sysid, 1):
                self.gap = msg.current_distance / 100.0
            elif kind == V2V_MESSAGE and source == self.leader:
                self.leader_speed = msg.vx
        if now >= self.next_beat:
            self.next_beat = now + 1.0
            self.link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            self.link.send(
                mavlink.MAVLink_command_long_message(
                    self.sysid,
                    1,
                    511,
                    0,
                    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR,
                    5e4,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        speed = 0.0 if self.gap is None else self.leader_speed + P_GAIN * (self.gap - GAP)
        speed = min(2.0, speed)
        self.link.send(
            setpoint_message(
                self.sysid, 1, round(now * 1000), speed, reversing=False, stop_speed=STOP_SPEED
            )
        )

    def close(self) -> None:
        self.link.close()


@dataclass
class Row:
    law: str
    followers: int
    gaps: tuple[float, float]
    steady: float
    slowest: float
    turn: float
    peaks: list[float]
    faults: int


def set_param(platoon: SitlPlatoon, k: int, name: str, value: float) -> None:
    vehicle = platoon.vehicles[k]
    vehicle.gcs.send(
        mavlink.MAVLink_param_set_message(
            vehicle.sysid, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32
        )
    )
    time.sleep(0.1)


def start_follow(platoon: SitlPlatoon, followers: int) -> None:
    """AP_Follow on every follower: the predecessor's GLOBAL_POSITION_INT over the radios."""
    for k, vehicle in enumerate(platoon.vehicles):
        vehicle.radio.send(
            mavlink.MAVLink_command_long_message(
                vehicle.sysid,
                1,
                511,
                0,
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                5e4,
                0,
                0,
                0,
                0,
                0,
            )
        )
        if k == 0:
            continue
        for name, value in (
            ("FOLL_ENABLE", 1),
            ("FOLL_SYSID", platoon.vehicles[k - 1].sysid),
            ("FOLL_OFS_X", -GAP),
            ("FOLL_OFS_Y", 0.0),
            ("FOLL_OFS_TYPE", 1),
        ):
            set_param(platoon, k, name, value)
    for k in range(1, followers + 1):
        platoon.engage(k, FOLLOW, 60.0)


def run(law: str, followers: int) -> Row:
    config = load_config(CONFIG).replace(vehicles=followers)
    command = CsvLeader(COMMAND)
    nodes, plain = [], []
    with sitl_lock():
        platoon = SitlPlatoon(find_sitl(), followers, gap=GAP)
        try:
            platoon.start()
            for k in range(followers + 1):
                platoon.wait_ready(k, 60.0)
            platoon.sleep(2.5)  # past the RC mode switch of the start-up
            if law == "ppc":
                for i in range(1, followers + 1):
                    options = {**platoon.node_options(i), "arm": True, "set_mode": GUIDED}
                    node = MavlinkNode(config, NodeOptions(**options, reversing=False))
                    node.start()
                    nodes.append(node)
            elif law == "p":
                plain = [PlainP(platoon, i) for i in range(1, followers + 1)]
            platoon.engage_leader()
            if law == "follow":
                start_follow(platoon, followers)
            elif law == "p":
                for i in range(1, followers + 1):
                    engage_with(platoon, plain, i)
            else:
                platoon.wait(lambda: all(n.engaged_at for n in nodes), 90.0, "nodes engaged")
            zero = platoon.now()
            platoon.drive_leader(command.speed)
            end = float(command.times[-1])
            while platoon.now() - zero < end:
                for p in plain:
                    p.tick(platoon.now())
                platoon.sleep(1.0 / RATE)
            faults = sum(n.fault is not None for n in nodes)
            return measure(platoon, law, followers, zero, faults)
        finally:
            for node in nodes:
                node.stop()
            for p in plain:
                p.close()
            platoon.stop()


def engage_with(platoon: SitlPlatoon, plain: list[PlainP], i: int) -> None:
    """GUIDED and armed for the P node's vehicle, its set-points streaming meanwhile."""
    end = time.monotonic() + 60.0
    while time.monotonic() < end:
        for p in plain:
            p.tick(platoon.now())
        beat = platoon.vehicles[i].heartbeat
        if beat is not None and beat.custom_mode == GUIDED and beat.armed:
            return
        try:  # the harness fails a command without an ACK in 5 s: ask again, until the deadline
            if beat is not None and beat.custom_mode != GUIDED:
                platoon.set_mode(i, GUIDED)
            elif beat is not None:
                platoon.arm(i)
        except pytest.fail.Exception as exc:
            print(f"vehicle {i}: {exc}; asking again", flush=True)
    raise RuntimeError(f"vehicle {i} not armed in GUIDED")


def measure(platoon: SitlPlatoon, law: str, followers: int, zero: float, faults: int) -> Row:
    low, high, steady, slowest, turn, peaks = math.inf, -math.inf, 0.0, math.inf, 0.0, []
    for i in range(1, followers + 1):
        gaps = [(t - zero, g) for t, g in platoon.vehicles[i].gaps if t >= zero]
        low = min(low, *(g for _, g in gaps))
        high = max(high, *(g for _, g in gaps))
        for a, b in STEADY:
            steady = max(steady, *(abs(g - GAP) for t, g in gaps if a <= t <= b))
        truth = [s for s in platoon.vehicles[i].truth if s.t >= zero]
        slowest = min(slowest, *(s.speed for s in truth))
        turn = max(turn, *(abs(math.remainder(s.yaw - truth[0].yaw, math.tau)) for s in truth))
        peaks.append(max(s.speed for s in truth))
    return Row(law, followers, (low, high), steady, slowest, math.degrees(turn), peaks, faults)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--followers", default="1,2,4")
    parser.add_argument("--laws", default="ppc,follow,p")
    args = parser.parse_args()
    print(f"load: {load()}", flush=True)
    rows = []
    for law in args.laws.split(","):
        for n in (int(x) for x in args.followers.split(",")):
            row = run(law, n)
            rows.append(row)
            print(row, flush=True)
    print(
        "\n| law | N | gaps [m] | steady cruise error [m] | slowest [m/s] | largest turn [deg] | "
        "peak speed per follower [m/s] | faults |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r.law} | {r.followers} | {r.gaps[0]:.2f}-{r.gaps[1]:.2f} | {r.steady:.3f} | "
            f"{r.slowest:.2f} | {r.turn:.0f} | {', '.join(f'{p:.2f}' for p in r.peaks)} | "
            f"{r.faults} |"
        )
    print(f"load: {load()}")


if __name__ == "__main__":
    main()
