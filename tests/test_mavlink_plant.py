"""The MAVLink plant takes its physics from ``ppc_embedded.sim.models`` (no sockets used: its
autopilot objects are driven directly, the plant's UDP ports only opened and closed)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import bridges.mavlink  # noqa: F401  (MAVLink 2 before pymavlink loads)
from bridges.mavlink.autopilot import RoverParams
from bridges.mavlink.plant import MavlinkRoverPlant, add_arguments, restamp, v2v_channel
from bridges.mavlink.protocol import (
    DISTANCE_MESSAGE,
    GUIDED,
    V2V_MESSAGE,
    distance_message,
    setpoint_message,
    v2v_message,
)
from ppc_embedded import load_config
from ppc_embedded.sim.v2v import V2VSpec

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = load_config(ROOT / "config" / "ir_robots_50hz.yaml").replace("platoon", vehicles=1)


def speeds_after_a_step(vehicle: dict, seconds: float = 1.5) -> np.ndarray:
    """Rover 1's true speed each 20 ms step after a 0.4 m/s set-point at t = 0."""
    config = ROBOTS.replace(
        "simulation", vehicle={**ROBOTS.raw["simulation"]["vehicle"], **vehicle}
    )
    plant = MavlinkRoverPlant(config, params=RoverParams(init_time=0.0, position_time=0.0))
    try:
        ap = plant.autopilots[0]
        ap.handle(mavlink.MAVLink_set_mode_message(1, 1, GUIDED), 0.0)
        ap.handle(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), 0.0)
        ap.handle(setpoint_message(1, 1, 0, 0.4), 0.0)
        out = []
        for _ in range(round(seconds / plant.dt)):
            plant._advance(plant.dt)
            out.append(float(plant.plant.v[1]))
        return np.array(out)
    finally:
        plant.close()


def test_dead_time_and_second_order_response_are_the_models():
    quick = speeds_after_a_step({})
    assert quick[0] > 0.0  # default: first order, no dead time
    late = speeds_after_a_step(
        {"dead_time": 0.3, "response": "second", "natural_frequency": 4.0, "damping": 0.4}
    )
    assert np.all(late[: round(0.28 / 0.02)] == 0.0) and late[round(0.4 / 0.02)] > 0.0
    assert late.max() > 0.4 * 1.2  # underdamped: overshoot, as the SITL trace shows
    assert late[-1] == pytest.approx(0.4, abs=0.08)


# --- V2V through the road channel (no sockets: the rovers' links are stand-ins) -------------------
V2V_ROBOTS = (
    load_config(ROOT / "config" / "ir_robots_50hz.yaml")
    .replace("platoon", vehicles=3)
    .replace("cooperative", leader_speed_weight=1.0, leader_distance_weight=0.5)
)
ONBOARD = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


class StandInLink:
    """What the plant uses of a rover's Link: frames to deliver, frames forwarded to it."""

    def __init__(self) -> None:
        self.incoming: list[mavlink.MAVLink_message] = []
        self.forwarded: list[tuple[float, mavlink.MAVLink_message]] = []
        self.t = 0.0
        self.parser = mavlink.MAVLink(None)

    def receive(self):
        messages, self.incoming = self.incoming, []
        return iter(messages)

    def send(self, msg) -> None:  # the autopilot's streams
        pass

    def forward(self, frame: bytes) -> None:
        self.forwarded.append((self.t, self.parser.decode(bytearray(frame))))

    def close(self) -> None:
        pass


def road_plant(config=V2V_ROBOTS, spec: V2VSpec | None = None) -> MavlinkRoverPlant:
    plant = MavlinkRoverPlant(config, params=RoverParams(), v2v=True, v2v_channel=spec)
    for rover in plant.rovers:
        rover.link.close()
        rover.link = StandInLink()
    return plant


def drive(plant: MavlinkRoverPlant, seconds: float) -> dict[int, list]:
    """Lock-step steps, each rover's node sending its state and distance error every step
    (stamped with the step's time, as the nodes do); per receiver what reached it:
    ``(t, sender sysid, type, time_usec)``."""
    nodes = {r.index: mavlink.MAVLink(None, r.autopilot.sysid, ONBOARD) for r in plant.rovers}
    for _ in range(round(seconds / plant.dt)):
        t = plant.t
        for rover in plant.rovers:
            rover.link.t = t
        plant._emit(lockstep=True)
        for rover in plant.rovers:
            us = round(t * 1e6)
            for msg in (v2v_message(us, 0.0, 0.3, 0.0), distance_message(us, 0.01)):
                msg.pack(nodes[rover.index])
                rover.link.incoming.append(msg)
        plant._serve(0.0)
        plant._advance(plant.dt)
    return {
        r.index: [(t, m.get_srcSystem(), m.get_type(), m.time_usec) for t, m in r.link.forwarded]
        for r in plant.rovers
    }


def by_beacon(got: list) -> dict[tuple[int, int], set[str]]:
    """(sender, stamp) -> the message types of that beacon that arrived."""
    beacons: dict[tuple[int, int], set[str]] = {}
    for _, sender, kind, stamp in got:
        beacons.setdefault((sender, stamp), set()).add(kind)
    return beacons


def test_road_channel_routes_each_beacon_to_every_other_rover_after_its_latency():
    """10 Hz, 200 ms, no loss: each rover gets the beacons of every other rover and of the
    leader (sysid 4; state and distance error together), one every 5 steps of each sender,
    each exactly 200 ms after its stamp (the newest the sender had: this step's)."""
    plant = road_plant(spec=V2VSpec(rate_hz=10.0, delay=0.2))
    try:
        got = drive(plant, 3.0)
    finally:
        plant.close()
    for i, messages in got.items():
        beacons = by_beacon(messages)
        assert {sender for sender, _ in beacons} == {1, 2, 3, 4} - {i}
        assert all(kinds == {V2V_MESSAGE, DISTANCE_MESSAGE} for kinds in beacons.values())
        for t, _, _, stamp in messages:
            assert t - stamp / 1e6 == pytest.approx(0.2, abs=1e-6)
        for sender in {1, 2, 3, 4} - {i}:
            stamps = sorted(s for j, s in beacons if j == sender)
            assert len(stamps) >= 27 and set(np.diff(stamps)) == {100_000}  # 10 Hz
    frames = sum(len(m) for m in got.values())
    assert plant.v2v_delivered == plant.v2v_forwarded == frames and plant.v2v_lost == 0


def test_road_channel_loses_whole_beacons_per_link_and_nothing_flows_in_an_outage():
    """30 % Gilbert-Elliott loss, bursts of 2, outage 1.0-1.5 s: a beacon reaches a rover
    whole or not at all, nothing arrives in the outage, the counters add up."""
    spec = V2VSpec(rate_hz=10.0, delay=0.05, loss=0.3, burst=2.0, lost_after=1.0, restored_at=1.5)
    plant = road_plant(spec=spec)
    try:
        got = drive(plant, 6.0)
    finally:
        plant.close()
    for messages in got.values():
        assert all(len(kinds) == 2 for kinds in by_beacon(messages).values())
        assert not [t for t, *_ in messages if 1.0 - 1e-9 <= t < 1.5 - 1e-9]
        assert [t for t, *_ in messages if t >= 1.5 - 1e-9]  # and flows again
    lost, delivered = plant.v2v_lost, plant.v2v_delivered
    assert delivered == sum(len(m) for m in got.values())
    assert 0.3 < lost / (lost + delivered) < 0.5  # 30 % and the outage (0.5 of 5.8 s)


def test_beyond_range_the_leaders_beacon_reaches_no_rover():
    """range 0.3 m, gaps 0.2 m: the leader's beacon reaches rover 1 only (the nodes take the
    leader's state from its own broadcast: no relay); the rovers hear each other."""
    plant = road_plant(spec=V2VSpec(rate_hz=10.0, range=0.3))
    try:
        got = drive(plant, 1.0)
    finally:
        plant.close()
    heard = {i: {sender for _, sender, *_ in m} for i, m in got.items()}
    assert heard == {1: {2, 3, 4}, 2: {1, 3}, 3: {1, 2}}


def test_clock_offsets_shift_the_stamps_into_the_receivers_clock():
    """clock_offset 50 ms: rover i reads sender j's stamps shifted by o_j - o_i (re-packed;
    ``time_usec`` is unsigned: a stamp before 0 arrives as 0)."""
    plant = road_plant(spec=V2VSpec(rate_hz=10.0, delay=0.1, clock_offset=0.05))
    try:
        got = drive(plant, 1.0)
        offset = plant.air.radio.offset
    finally:
        plant.close()
    for i, messages in got.items():
        assert messages
        for t, sender, _, stamp in messages:
            j = 0 if sender == 4 else sender
            shift = offset[j] - offset[i]
            assert stamp / 1e6 == pytest.approx(max(0.0, t - 0.1 + shift), abs=2e-6)


def test_without_a_channel_every_message_is_routed_at_once():
    """No simulation.v2v and no v2v_channel: today's routing, every frame to every other rover in
    the step it came in, unchanged; a config's simulation.v2v turns the channel on, and so do
    the ``--v2v-*`` options."""
    plant = road_plant()
    try:
        assert plant.air is None
        got = drive(plant, 0.1)  # 5 steps
    finally:
        plant.close()
    for messages in got.values():
        assert len([m for m in messages if m[1] != 4]) == 2 * 2 * 5  # 2 rovers x 2 kinds
        assert all(t == pytest.approx(stamp / 1e6) for t, _, _, stamp in messages)
    road = V2V_ROBOTS.replace("simulation", v2v={"delay": 0.2})
    plant = road_plant(road)
    try:
        assert plant.v2v_channel == V2VSpec(delay=0.2) and plant.air is not None
    finally:
        plant.close()
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    base = ["--config", "C", "--v2v"]
    assert v2v_channel(V2V_ROBOTS, parser.parse_args(base)) is None
    args = parser.parse_args([*base, "--v2v-loss", "0.2", "--v2v-burst", "3"])
    assert v2v_channel(V2V_ROBOTS, args) == V2VSpec(loss=0.2, burst=3.0)
    assert v2v_channel(road, parser.parse_args(base)) == V2VSpec(delay=0.2)


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["state", "distance"]),
    stamp=st.integers(0, 2**63),
    shift=st.integers(-(2**40), 2**40),
    signed=st.booleans(),
)
def test_restamp_moves_only_the_stamp_and_keeps_the_frame_valid(kind, stamp, shift, signed):
    """A V2V message re-packed with its stamp shifted decodes (signature checked) to the same
    source ids and fields, ``time_usec`` shifted (and clipped at 0)."""
    key = bytes(range(32)) if signed else None
    sender = mavlink.MAVLink(None, 7, ONBOARD)
    stamp = min(stamp, 2**64 - 1 - max(shift, 0))
    msg = (
        v2v_message(stamp, 1.5, -0.25, 0.125)
        if kind == "state"
        else distance_message(stamp, -0.375)
    )
    packer, reader = mavlink.MAVLink(None, 7, ONBOARD), mavlink.MAVLink(None)
    for mav in (packer, reader) if key else ():
        mav.signing.secret_key, mav.signing.link_id = key, 0
        mav.signing.timestamp = 1
    packer.signing.sign_outgoing = key is not None
    original = mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))
    moved = reader.decode(bytearray(restamp(original, shift, packer)))
    assert (moved.get_srcSystem(), moved.get_srcComponent()) == (7, ONBOARD)
    assert moved.time_usec == max(0, stamp + shift) and original.time_usec == stamp
    fields = [f for f in original.get_fieldnames() if f != "time_usec"]
    assert [str(getattr(moved, f)) for f in fields] == [str(getattr(original, f)) for f in fields]
    assert moved.get_signed() == signed
