"""The MAVLink node's pure parts: options, the input rates a config needs, its CSV rows, and
its V2V distance relay against a recording controller (no plant, nothing sent on a socket).

Messages reach the node as its receive thread hands them over (``node._handle``); V2V reaches the
controller when the tick thread drains the inbox (:func:`drain`, or a tick)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import bridges.mavlink  # noqa: F401  (MAVLink 2 before pymavlink loads)
from bridges.mavlink import node as node_module
from bridges.mavlink import v2v as v2v_module
from bridges.mavlink.node import (
    STATES,
    MavlinkNode,
    NodeOptions,
    NodeRunCsv,
    TickRecord,
    required_input_rates,
)
from bridges.mavlink.protocol import GUIDED, distance_message, v2v_message
from bridges.mavlink.v2v import AccelerationEstimate, V2VInbox, V2VSample
from ppc_embedded import PlatoonConfig, load_config
from ppc_embedded.config import ConfigError
from ppc_embedded.controller import Cooperation
from ppc_embedded.sim.runfile import read_run

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = load_config(ROOT / "config" / "ir_robots_50hz.yaml")


@pytest.mark.parametrize("name", ["heartbeat_timeout", "arm_deadline", "mode_deadline"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_options_reject_bad_times(name, value):
    with pytest.raises(ValueError, match=name):
        NodeOptions(vehicle=1, url="udpout:127.0.0.1:1", **{name: value})


@pytest.mark.parametrize("value", [-0.1, math.inf, math.nan])
def test_options_reject_a_bad_stop_speed(value):
    with pytest.raises(ValueError, match="stop_speed"):
        NodeOptions(vehicle=1, url="udpout:127.0.0.1:1", stop_speed=value)


@pytest.mark.parametrize("name", ["v2v_leader", "v2v_predecessor"])
@pytest.mark.parametrize("value", [0, 256, -1])
def test_options_reject_bad_v2v_system_ids(name, value):
    with pytest.raises(ValueError, match=name):
        NodeOptions(vehicle=1, url="udpout:127.0.0.1:1", **{name: value})


def test_required_input_rates():
    assert required_input_rates(ROBOTS) == {"front": 50.0}  # the kinematic law: gaps only
    sensor = {**ROBOTS.raw["simulation"]["sensor"], "rate_hz": 20}
    slower = ROBOTS.replace("simulation", sensor=sensor)
    assert required_input_rates(slower) == {"front": 20.0}
    bd = ROBOTS.replace("platoon", architecture="bd")
    assert required_input_rates(bd) == {"front": 50.0, "rear": 50.0}
    v2v = ROBOTS.replace("cooperative", predecessor_speed_weight=1.0)
    assert required_input_rates(v2v) == {"front": 50.0, "speed": 50.0}  # range-rate fallback


def test_required_input_rates_names_a_bad_sensor_rate():
    raw = {**ROBOTS.raw, "simulation": {**ROBOTS.raw["simulation"], "sensor": {"rate_hz": "x"}}}
    config = type(ROBOTS)(**{**ROBOTS.__dict__, "raw": raw})
    with pytest.raises(ConfigError, match=r"simulation\.sensor\.rate_hz"):
        required_input_rates(config)


def test_node_csv_rows_in_the_run_file_layout(tmp_path):
    path = tmp_path / "node2.csv"
    recorder = NodeRunCsv(str(path), ROBOTS, 2)
    recorder(TickRecord(0.0, "standby", None, None, None, 0.0, 0, math.nan))
    recorder(TickRecord(0.02, "active", 0.21, None, 0.3, 0.35, 2, 0.4, position=1.5))
    recorder.close()
    run = read_run(path)
    assert run["p"].shape == (2, 5) and run["state"][:, 1].tolist() == [
        STATES.index("standby"),
        STATES.index("active"),
    ]
    row = {k: v[1] for k, v in run.items() if k != "t"}
    assert row["p"][2] == 1.5 and row["p"][1] == pytest.approx(1.71)  # predecessor from range
    assert (row["v"][2], row["gap"][1], row["u"][1], row["flags"][1]) == (0.3, 0.21, 0.35, 2)
    assert row["margin"][1] == 0.4
    assert math.isnan(row["p"][0]) and row["flags"][0] == -1  # unknown to node 2
    assert math.isnan(run["p"][0][2])  # no position yet at the first tick


# --- the V2V distance relay (cooperative.leader_distance_weight) ------------------------------
LEADER, PREDECESSOR, OWN = 5, 1, 2  # system ids: the plant's leader, rover 1, rover 2 (node 2's)


class RecordingController:
    """Stands in for the VehicleController: records ``cooperate``, steps to a fixed output.

    (The real controller refuses ``leader_distance`` in kinematic mode, the node's only mode.)
    """

    def __init__(self, leader_distance: float) -> None:
        self.cooperation = Cooperation(
            leader_speed_weight=1.0, leader_distance_weight=leader_distance
        )
        self.rear = None  # PF
        self.calls: list[tuple[float, dict]] = []
        self.distance_error = 0.25
        self.flags = 0
        self.funnel_margin = 0.5

    def cooperate(self, stamp: float, **values: float) -> None:
        self.calls.append((stamp, values))

    def step(self, t, front, rear, speed) -> float:
        return 0.1

    def reset(self) -> None:
        self.calls.clear()

    def distances(self) -> list[tuple[float, float]]:
        return [
            (t, v["predecessor_distance"]) for t, v in self.calls if "predecessor_distance" in v
        ]


@pytest.fixture
def relay_node(monkeypatch):
    """``make(leader_distance, **options)``: node 2 (lock-step) with a RecordingController; what
    it sends is recorded in ``node.sent``. Its link is closed at teardown."""
    nodes = []
    config = ROBOTS.replace("cooperative", leader_speed_weight=1.0)

    def make(leader_distance: float = 1.0, **options) -> MavlinkNode:
        controller = RecordingController(leader_distance)
        monkeypatch.setattr(PlatoonConfig, "controller", lambda self, i, **kw: controller)
        options = {
            "clock": "lockstep",
            "v2v_broadcast": True,
            "v2v_leader": LEADER,
            "v2v_predecessor": PREDECESSOR,
            **options,
        }
        node = MavlinkNode(config, NodeOptions(vehicle=2, url="udpout:127.0.0.1:9", **options))
        nodes.append(node)
        node.sent = []
        node.link.send = node.sent.append
        return node

    yield make
    for node in nodes:
        node.close()


def received(src: int, msg):
    """``msg`` as the node's link hands it over: packed by system ``src`` and parsed."""
    data = msg.pack(mavlink.MAVLink(None, src, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER))
    return mavlink.MAVLink(None).parse_char(data)


def debug_vect(src: int, name: str, x: float, stamp_us: int = 1_500_000):
    return received(src, mavlink.MAVLink_debug_vect_message(name.encode(), stamp_us, x, 0, 0))


def drain(node: MavlinkNode) -> None:
    """What the tick thread does with V2V before its step."""
    node.inbox.deliver(node.controller, node.inbox.take())


def test_node_feeds_the_predecessor_distance(relay_node):
    node = relay_node()
    assert node.relays_distance
    node._handle(received(PREDECESSOR, distance_message(1_500_000, -0.125)))
    assert node.controller.distances() == []  # not on the receive thread ...
    drain(node)
    assert node.controller.distances() == [(1.5, -0.125)]  # ... lock-step: plant time
    node._handle(debug_vect(LEADER, "PPC_DIST", 0.0))  # not this node's predecessor
    node._handle(debug_vect(OWN, "PPC_DIST", 0.0))  # its own autopilot's
    node._handle(debug_vect(PREDECESSOR, "OTHER", 0.3))  # another debug vector
    drain(node)
    assert node.controller.distances() == [(1.5, -0.125)] and node.v2v_distances == 1
    for bad in (math.inf, math.nan):  # to the controller, which rejects (inf) or ignores them
        node._handle(debug_vect(PREDECESSOR, "PPC_DIST", bad, stamp_us=1_600_000))
    drain(node)
    assert [d for _, d in node.controller.distances()[1:]] == [
        math.inf,
        pytest.approx(math.nan, nan_ok=True),
    ]
    assert node.v2v_distances == 1  # ... and are not kept for a re-feed
    node.controller.reset()
    node.inbox.redeliver(node.controller)  # after the reset at engagement: the stored value
    assert node.controller.distances() == [(1.5, -0.125)]


def test_follower_one_takes_the_leaders_distance(relay_node):
    node = relay_node(v2v_predecessor=LEADER)
    node._handle(received(LEADER, distance_message(2_000_000, 0.0)))
    drain(node)
    assert node.controller.distances() == [(2.0, 0.0)]


def test_node_reads_no_distance_without_leader_distance(relay_node):
    node = relay_node(leader_distance=0.0)
    assert not node.relays_distance
    node._handle(received(PREDECESSOR, distance_message(1_500_000, -0.125)))
    drain(node)
    node.inbox.redeliver(node.controller)
    assert node.controller.distances() == [] and node.v2v_distances == 0


def test_realtime_distance_stamp_in_the_node_clock(relay_node, monkeypatch):
    node = relay_node(clock="realtime")
    monkeypatch.setattr(v2v_module.time, "time", lambda: 1000.0)  # the sender's Unix clock
    node._handle(received(PREDECESSOR, distance_message(999_800_000, 0.05)))  # sent 0.2 s ago
    drain(node)
    [(stamp, value)] = node.controller.distances()
    assert stamp == pytest.approx(node.driver.now() - 0.2) and value == pytest.approx(0.05)


def heartbeat(mode: int = GUIDED, armed: bool = True):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 4, 3
    )


def from_autopilot(msg):
    data = msg.pack(mavlink.MAVLink(None, OWN, mavlink.MAV_COMP_ID_AUTOPILOT1))
    return mavlink.MAVLink(None).parse_char(data)


def active_tick(node: MavlinkNode, t: float = 0.02) -> list:
    """One tick of an engaged node (armed in GUIDED, inputs fresh); the messages it sent."""
    node._handle(from_autopilot(heartbeat()))
    node.engaged_at = 0.0
    node.inputs.update("front", 0.2, t)
    node.inputs.update("speed", 0.3, t)
    node.own = node_module._Own(position=1.0)
    node.sent.clear()
    node._tick(1, t)
    return node.sent


def test_node_sends_its_distance_after_the_step(relay_node):
    node = relay_node()
    sent = active_tick(node)
    kinds = [m.get_type() for m in sent]
    assert kinds == ["SET_POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED_COV", "DEBUG_VECT"]
    state, distance = sent[1], received(OWN, sent[2])
    assert distance.name == "PPC_DIST" and distance.x == 0.25
    assert distance.time_usec == state.time_usec == 20_000  # valid at the tick, as the state


@pytest.mark.parametrize(
    ("leader_distance", "options", "value"),
    [
        (0.0, {}, 0.25),  # not configured: nothing new on the wire
        (1.0, {"v2v_broadcast": False}, 0.25),  # not broadcasting
        (1.0, {}, math.nan),  # nothing finite: the step gave its safe command
    ],
)
def test_node_sends_no_distance_unless_enabled_and_computed(
    relay_node, leader_distance, options, value
):
    node = relay_node(leader_distance, **options)
    node.controller.distance_error = value
    kinds = [m.get_type() for m in active_tick(node)]
    assert "DEBUG_VECT" not in kinds and "SET_POSITION_TARGET_LOCAL_NED" in kinds
    assert ("LOCAL_POSITION_NED_COV" in kinds) == options.get("v2v_broadcast", True)


def test_v2v_reaches_the_controller_only_on_the_tick_thread():
    """Issue 18 item 4: a receive thread hammers the node with V2V states while its tick thread
    runs in real time. Every ``cooperate`` call runs on the tick thread (which also runs
    ``step``), in the order the states arrived, none lost, none twice, none rejected."""
    config = ROBOTS.replace("cooperative", leader_speed_weight=1.0)
    options = NodeOptions(
        vehicle=2, url="udpout:127.0.0.1:9", v2v_leader=LEADER, v2v_predecessor=PREDECESSOR
    )
    node = MavlinkNode(config, options)
    node.link.send = lambda msg: None
    calls: list[tuple[str, float]] = []

    class Recording:  # the real controller, its cooperate calls recorded with their thread
        def __init__(self, controller) -> None:
            self.controller = controller

        def __getattr__(self, name: str):
            return getattr(self.controller, name)

        def cooperate(self, stamp: float, **values: float) -> None:
            calls.append((threading.current_thread().name, values["leader_speed"]))
            self.controller.cooperate(stamp, **values)

    node.controller = Recording(node.controller)
    count = 2000
    speeds = [k / 8192 for k in range(count)]  # exact in the message's float32

    # Stamps 20 ms apart, sent ~1 ms apart (the sender's clock runs fast): the node converts a
    # sender's Unix stamp by reading two clocks, and a receive thread preempted between the two
    # reads shifts that stamp by the preemption (CI's arm64 emulation rejected 2 of 2000 stamps
    # 1 ms apart as late); 20 ms is beyond any preemption, so a rejection can only be reordering.
    start = round(time.time() * 1e6)

    def hammer() -> None:  # ~1 kHz: 20 states per 50 Hz tick, inside the inbox's bound
        for k, v in enumerate(speeds):
            node._handle(received(LEADER, v2v_message(start + 20_000 * k, 0.0, v, 0.0)))
            time.sleep(0.001)

    node.driver.start()  # the tick thread, at the config's 50 Hz
    try:
        receiver = threading.Thread(target=hammer, name="receive")
        receiver.start()
        receiver.join(30.0)
        end = time.monotonic() + 10.0
        while node.v2v_received < count and time.monotonic() < end:
            time.sleep(0.01)
    finally:
        node.driver.stop()
        node.close()
    assert {name for name, _ in calls} == {"mavlink-node-tick"}, "cooperate off the tick thread"
    assert [v for _, v in calls] == speeds  # in order, none lost, none twice
    assert node.inbox.dropped == 0 and node.controller.v2v_rejected == 0


def test_the_inbox_is_bounded_and_counts_what_it_drops():
    """A tick that stalls loses the oldest V2V samples, never memory; the newest survive."""
    inbox = V2VInbox(size=4)
    for k in range(10):
        inbox.post(V2VSample("leader", float(k), speed=0.1 * k))
    samples = inbox.take()
    assert [s.stamp for s in samples] == [6.0, 7.0, 8.0, 9.0]
    assert (inbox.posted, inbox.dropped) == (10, 6) and inbox.take() == []


def test_inputs_are_read_from_the_autopilot_component_only(relay_node):
    """A MAVLink rangefinder on a routed port shows up with the autopilot's system id and its own
    component: only the autopilot's stream (component 1) is the node's input."""
    node = relay_node()
    node._handle(from_autopilot(heartbeat()))

    def distance(component: int, cm: int):
        msg = mavlink.MAVLink_distance_sensor_message(0, 10, 800, cm, 0, 0, 0, 0)
        return mavlink.MAVLink(None).parse_char(msg.pack(mavlink.MAVLink(None, OWN, component)))

    node._handle(distance(mavlink.MAV_COMP_ID_PERIPHERAL, 123))
    assert node.inputs.get("front", node.driver.now()) is None
    node._handle(distance(mavlink.MAV_COMP_ID_AUTOPILOT1, 231))
    assert node.inputs.get("front", node.driver.now()) == 2.31


def test_the_broadcast_acceleration_uses_the_autopilots_clock():
    """Two speed samples read in one burst are still 50 ms apart on the autopilot's clock: the
    estimate is the low-passed slope over that, not over their arrival (~1 ms)."""
    estimate = AccelerationEstimate(tau=0.1)
    assert estimate.update(1.00, 1.0) is None  # one sample: no slope yet
    assert estimate.update(1.05, 1.05) == pytest.approx(1.0)  # 0.05 m/s in 50 ms
    assert estimate.update(1.10, 1.05) == pytest.approx(1.0 - 0.05 / 0.15 * 1.0)
    assert estimate.update(1.10, 2.0) == pytest.approx(2 / 3)  # a repeated stamp: ignored
    assert estimate.update(1.15, 1.05) == pytest.approx(2 / 3 * (1 - 1 / 3))  # from 1.05
    assert estimate.update(0.02, 0.0) is None  # the autopilot rebooted: afresh
    assert estimate.update(0.07, None) is None  # an invalid speed: skipped


def test_lock_step_requests_go_out_in_the_step_whatever_the_batching(relay_node):
    """A lock-step run is reproducible: the mode request a heartbeat makes due goes out before
    the set-point of the sync that follows it, whether the two datagrams reach the node in one
    batch or in two (before, the request followed the batch: one step later in one batch, the
    same step in two, and the HIL platoons engaged 0.00-0.04 s apart from run to run)."""

    def sync(node: MavlinkNode, k: int):  # the plant's SYSTEM_TIME of step k
        ms = round(k * 1000 / node.rate_hz)
        return from_autopilot(mavlink.MAVLink_system_time_message(0, ms))

    sequences = []
    for split in (False, True):
        node = relay_node(set_mode=GUIDED)
        node.driver.start()
        for k in range(1, round(2.4 * node.rate_hz)):  # 2.4 s: past the autopilot's settle time
            batch = [from_autopilot(heartbeat(mode=0, armed=False)), sync(node, k)]
            for part in [batch[:1], batch[1:]] if split else [batch]:
                node._serve(part)
        kinds = [m.get_type() for m in node.sent if m.get_type() != "HEARTBEAT"]
        sequences.append(kinds)
    assert "COMMAND_LONG" in sequences[0], "the node never asked for GUIDED"
    assert sequences[0] == sequences[1]
    first = sequences[0].index("COMMAND_LONG")
    assert sequences[0][first + 1] == "SET_POSITION_TARGET_LOCAL_NED"
