"""V2V on CAN: the node-side link (bridges/can/v2v.py) and the plant's emulated radio.

The unit tests drive :class:`~bridges.can.v2v.V2VLink` with frames and a recording stand-in for
the controller; the HIL tests run cooperative platoons in lock-step, cut V2V mid-run and run
the road channel (10 Hz beacons, latency, bursty loss, relays beyond the radio range) through
the DBC's frames. Tests about the frames' timing pin ``rate_hz: None`` (a beacon every tick).
"""

from __future__ import annotations

import contextlib
import math
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
from can_hil import assert_gaps_within, config_path, funnel_margins
from filtered_bus import FilteredVirtualBus

from bridges.can.bus import open_bus
from bridges.can.codec import (
    Codec,
    NodeState,
    V2VDistance,
    V2VDistanceRx,
    V2VLeader,
    V2VLeaderRx,
    V2VState,
    V2VStateRx,
    stamp_ms,
)
from bridges.can.node import CanNode
from bridges.can.plant import CanPlant
from bridges.can.recording import read_states
from bridges.can.v2v import V2VLink
from ppc_embedded import Status, load_config
from ppc_embedded.controller import Cooperation
from ppc_embedded.sim.v2v import V2VSpec

V2V_LOST = int(Status.V2V_LOST)
COOPERATIVE = {"leader_speed_weight": 1.0, "timeout": 0.5}  # leader speed feed-forward (issue 9)
WITH_DISTANCE = Cooperation(leader_speed_weight=1.0, leader_distance_weight=1.0)


@dataclass
class RecordingController:
    """What V2VLink uses of a VehicleController: ``cooperation``, ``cooperate`` and
    ``distance_error`` (set by the test as step() would; NaN, as after ``reset``)."""

    cooperation: Cooperation | None = field(
        default_factory=lambda: Cooperation(leader_speed_weight=1.0)
    )
    calls: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    distance_error: float = math.nan

    def cooperate(self, stamp: float, **values: float) -> None:
        self.calls.append((stamp, values))


def link_and_radio(vehicle: int = 3, **controller) -> tuple[V2VLink, RecordingController, Codec]:
    ctrl = RecordingController(**controller)
    return V2VLink(Codec(), vehicle, ctrl), ctrl, Codec()


def test_received_states_reach_the_controller_with_their_stamps():
    """A predecessor state measured 30 ms ago and a leader state 70 ms ago (two hops) arrive:
    at tick t the controller gets them stamped t - 0.03 and t - 0.07, once each."""
    link, ctrl, radio = link_and_radio()
    t = 12.34
    assert link.on_message(radio.encode(V2VStateRx(3, 20.0, 0.5, stamp_ms(t - 0.03))))
    assert link.on_message(radio.encode(V2VLeaderRx(3, 22.0, -1.0, stamp_ms(t - 0.07), 1)))
    link.tick(t, 19.0)
    (s1, v1), (s2, v2) = ctrl.calls
    assert s1 == pytest.approx(t - 0.03) and v1 == {
        "predecessor_speed": 20.0,
        "predecessor_accel": 0.5,
    }
    assert s2 == pytest.approx(t - 0.07) and v2 == {"leader_speed": 22.0, "leader_accel": -1.0}
    assert link.leader_age == pytest.approx(0.07) and link.leader_hops == 2
    link.tick(t + 0.01, 19.0)
    assert len(ctrl.calls) == 2  # nothing new arrived: nothing fed again


def test_own_state_and_relay():
    """Each tick: the node's own V2VState (speed, backward-difference acceleration, stamped now)
    and the leader state relayed with Hops + 1 and the leader's stamp, until it is older than the
    cooperation timeout (0.5 s)."""
    link, _, radio = link_and_radio()
    leader_stamp = stamp_ms(1.0)
    link.on_message(radio.encode(V2VLeaderRx(3, 22.0, 0.25, leader_stamp, 4)))
    first = link.tick(1.01, 10.0)
    assert first == [
        V2VState(3, 10.0, 0.0, stamp_ms(1.01)),
        V2VLeader(3, 22.0, 0.25, leader_stamp, 5),
    ]
    own, relay = link.tick(1.02, 10.1)
    assert own.accel == pytest.approx(10.0) and own.stamp == stamp_ms(1.02)
    assert relay == first[1]
    assert link.tick(1.6, 10.1) == [V2VState(3, 10.1, 0.0, stamp_ms(1.6))]  # too old to relay
    assert link.tick(1.61, None) == [] and link.tick(1.62, math.nan) == []


def test_future_stamps_wrong_frames_and_inert_link():
    link, ctrl, radio = link_and_radio()
    link.on_message(radio.encode(V2VStateRx(3, 20.0, 0.0, stamp_ms(5.0 + 0.2))))
    link.tick(5.0, 1.0)
    assert ctrl.calls == [] and link.rejected == 1
    other = radio.encode(V2VStateRx(4, 20.0, 0.0, 0))  # for the next vehicle
    assert not link.on_message(other)
    short = radio.encode(V2VStateRx(3, 20.0, 0.0, stamp_ms(5.0)))
    short.data = short.data[:7]
    short.dlc = 7
    assert link.on_message(short) and link.codec.errors["length"] == 1
    inert, ctrl, radio = link_and_radio(cooperation=None)
    assert inert.filters() == [] and inert.tick(1.0, 3.0) == []
    assert not inert.on_message(radio.encode(V2VStateRx(3, 20.0, 0.0, 0)))


def test_distance_error_goes_out_with_the_previous_ticks_stamp():
    """leader_distance > 0: each tick the node sends the distance error its previous step
    computed, stamped with that tick's time (tick() runs before step()); nothing on the first
    tick or when the error is not finite (the controller's NaN: no step since reset, or one
    that gave the safe command, tests/test_leader_distance.py)."""
    link, ctrl, _ = link_and_radio(cooperation=WITH_DISTANCE)
    assert link.tick(2.00, 10.0) == [V2VState(3, 10.0, 0.0, stamp_ms(2.00))]  # no step yet
    ctrl.distance_error = 0.25  # what step(2.00) computed
    own, distance = link.tick(2.01, 10.0)
    assert own.stamp == stamp_ms(2.01) and distance == V2VDistance(3, 0.25, stamp_ms(2.00))
    ctrl.distance_error = -0.125
    assert link.tick(2.02, None) == [V2VDistance(3, -0.125, stamp_ms(2.01))]  # without a speed
    ctrl.distance_error = math.nan
    assert link.tick(2.03, 10.0) == [V2VState(3, 10.0, 0.0, stamp_ms(2.03))]
    ctrl.distance_error = 0.5
    assert link.tick(2.04, 10.0)[1:] == [V2VDistance(3, 0.5, stamp_ms(2.03))]


def test_received_distance_error_reaches_the_controller_with_its_stamp():
    """The predecessor's V2VDistanceRx, 20 ms old, is passed once as predecessor_distance with
    the stamp in the controller's time base; one from the future is dropped and counted."""
    link, ctrl, radio = link_and_radio(cooperation=WITH_DISTANCE)
    assert len(link.filters()) == 3
    t = 7.5
    assert link.on_message(radio.encode(V2VDistanceRx(3, -0.4, stamp_ms(t - 0.02))))
    link.tick(t, 10.0)
    link.tick(t + 0.01, 10.0)  # nothing new: not fed again
    ((stamp, values),) = ctrl.calls
    assert stamp == pytest.approx(t - 0.02) and values == {"predecessor_distance": -0.4}
    assert link.on_message(radio.encode(V2VDistanceRx(3, 0.1, stamp_ms(t + 0.3))))
    link.tick(t + 0.02, 10.0)
    assert len(ctrl.calls) == 1 and link.rejected == 1 and link.received == 2
    assert not link.on_message(radio.encode(V2VDistanceRx(4, 0.1, stamp_ms(t))))  # not ours


def test_without_leader_distance_no_distance_frames():
    """leader_distance 0 (every existing config): no filter for V2VDistanceRx, a delivered one
    is not taken, and no V2VDistance goes out whatever distance_error holds."""
    link, ctrl, radio = link_and_radio()
    assert len(link.filters()) == 2
    assert not link.on_message(radio.encode(V2VDistanceRx(3, 0.2, stamp_ms(1.0))))
    ctrl.distance_error = 0.3
    link.tick(1.0, 10.0)
    assert all(type(f) is not V2VDistance for f in link.tick(1.01, 10.0))
    assert ctrl.calls == []


def cooperative(name: str = "paper_pf_100hz.yaml", **platoon):
    config = load_config(config_path(name))
    if platoon:
        config = config.replace("platoon", **platoon)
    return config.replace("cooperative", **COOPERATIVE)


@contextlib.contextmanager
def plant_and_radios(config, v2v: V2VSpec) -> Iterator[tuple[CanPlant, list]]:
    """A real-time (free-running, no Ticker) plant on one virtual bus per vehicle, and the
    nodes' ends of those buses, without nodes: the test plays them. Everything closed after."""
    prefix = f"radio-{uuid.uuid4().hex[:8]}"
    n = config.vehicles
    buses = [open_bus("virtual", f"{prefix}-{i % n + 1}") for i in range(2 * n)]
    try:
        plant = CanPlant(config, buses[:n], lockstep=False, v2v=v2v)
        try:
            yield plant, buses[n:]  # the nodes' ends of the same channels
        finally:
            plant.close()
    finally:
        for bus in buses:
            bus.shutdown()


def received(codec: Codec, bus, kinds: tuple[type, ...] = (V2VStateRx, V2VDistanceRx)) -> list:
    """The frames of ``kinds`` waiting on ``bus`` (default: the predecessor's message)."""
    frames = (codec.decode(msg) for msg in iter(lambda: bus.recv(0.0), None))
    return [f for f in frames if type(f) in kinds]


def distance_config(n: int = 3, leader_distance: float = 1.0):
    return cooperative(vehicles=n).replace("cooperative", leader_distance_weight=leader_distance)


def test_plant_carries_the_distance_error_with_the_state_message():
    """Node 2's V2VState and V2VDistance of one tick reach follower 3 together after the
    channel delay (50 ms = 5 ticks) as V2VStateRx + V2VDistanceRx; the leader's message to
    follower 1 carries DistanceError 0 with the leader's stamp."""
    node, rx = Codec(), [Codec() for _ in range(3)]  # one per bus: each gets the PlantSync
    with plant_and_radios(distance_config(), V2VSpec(rate_hz=None, delay=0.05)) as (plant, radios):
        radios[1].send(node.encode(V2VState(2, 10.0, 0.5, stamp_ms(0.0))))
        radios[1].send(node.encode(V2VDistance(2, 0.123, stamp_ms(-0.01))))
        got = []
        for _ in range(7):
            plant.step()
            got.append([received(codec, bus) for codec, bus in zip(rx, radios, strict=True)])
    assert all(frames == [[], [], []] for frames in got[:5])
    to_1, to_2, to_3 = got[5]
    assert to_3 == [V2VStateRx(3, 10.0, 0.5, 0), V2VDistanceRx(3, 0.123, stamp_ms(-0.01))]
    assert to_1 == [V2VStateRx(1, 0.0, 0.0, 0), V2VDistanceRx(1, 0.0, 0)]  # the leader's, t = 0
    assert got[6] == [[V2VStateRx(1, 0.0, 0.0, 10), V2VDistanceRx(1, 0.0, 10)], [], []]
    assert to_2 == []  # node 1 sent nothing
    assert all(codec.rejected == 0 for codec in rx)


def test_plant_loses_the_distance_error_with_its_state_and_in_an_outage():
    """20 % loss: each of node 2's messages reaches follower 3 whole (state and distance error)
    or not at all, drawn once per message; nothing arrives during the outage 0.5-1 s."""
    node, rx = Codec(), Codec()
    spec = V2VSpec(rate_hz=None, delay=0.01, loss=0.2, lost_after=0.5, restored_at=1.0)
    with plant_and_radios(distance_config(), spec) as (plant, radios):
        per_tick = []
        for k in range(150):
            radios[1].send(node.encode(V2VState(2, 10.0, 0.0, stamp_ms(k / 100))))
            radios[1].send(node.encode(V2VDistance(2, 0.001 * k, stamp_ms((k - 1) / 100))))
            plant.step()
            per_tick.append([type(f) for f in received(rx, radios[2])])
        lost = plant.counters.v2v_lost
    assert all(kinds in ([], [V2VStateRx, V2VDistanceRx]) for kinds in per_tick)
    whole = [k for k, kinds in enumerate(per_tick) if kinds]
    outage = range(50, 100)
    assert not set(whole) & set(outage) and lost > 0
    missing = [k for k in range(1, 150) if k not in outage and k not in whole]
    assert 0.1 < len(missing) / 99 < 0.3  # the loss, once per message


def test_plant_without_leader_distance_sends_no_distance_frames():
    """leader_distance 0: no V2VDistanceRx to follower 1, and a node's V2VDistance (a node
    with another config) is not forwarded."""
    node, rx = Codec(), [Codec() for _ in range(3)]
    spec = V2VSpec(rate_hz=None)
    with plant_and_radios(distance_config(leader_distance=0.0), spec) as (plant, radios):
        got = []
        for k in range(5):
            radios[1].send(node.encode(V2VState(2, 10.0, 0.0, stamp_ms(k / 100))))
            radios[1].send(node.encode(V2VDistance(2, 0.2, stamp_ms(k / 100))))
            plant.step()
            got += [f for codec, bus in zip(rx, radios, strict=True) for f in received(codec, bus)]
    assert got and {type(f) for f in got} == {V2VStateRx}


def v2v_lost(s, start: float = -np.inf, stop: float = np.inf) -> np.ndarray:
    window = (s["t"] >= start) & (s["t"] < stop)
    flags = s["flags"][window]
    return (flags >= 0) & ((flags.astype(int) & V2V_LOST) != 0)


def test_v2v_lost_mid_run_falls_back_and_recovers(platoon):
    """Leader-speed feed-forward, N = 10 at 100 Hz; V2V lost from t = 3 s to 5 s. Status frames
    of every follower report V2V_LOST once the information is older than the 0.5 s timeout,
    the gaps stay in (Delta_col, Delta_con) throughout, and the flag clears after V2V returns."""
    config = cooperative()
    p = platoon("", config=config, v2v=V2VSpec(lost_after=3.0, restored_at=5.0))
    p.run(7.0)
    s = p.states()
    assert_gaps_within(config, s["gap"])
    assert not v2v_lost(s, 1.0, 3.0).any()  # running normally before the cut
    assert v2v_lost(s, 3.6, 5.0).all(axis=0).all()  # every follower falls back
    assert not v2v_lost(s, 5.2).any()  # and recovers (status every tick here)
    assert p.plant.counters.v2v_lost > 0 and p.plant.counters.v2v_delivered > 0
    assert all(node.v2v.received > 0 and node.v2v.rejected == 0 for node in p.nodes.values())
    assert all(node.codec.rejected == 0 for node in p.nodes.values())


def test_road_v2v_10_hz_beacons_bursty_loss_through_the_frames(platoon):
    """Issue 20's road channel through the DBC's V2V frames, N = 10 at 100 Hz for 20 s: 10 Hz
    beacons (each vehicle its own phase), 200 ms latency, 20 % Gilbert-Elliott loss in bursts of
    3 beacons. Per node, the V2VStateRx frames arrive at about 10 Hz minus the losses (8 a
    second), the lost beacons come in runs (mean 2-4.5, i.i.d. loss would give 1.25), every
    delivered state is at least 200 ms old at its node, the leader's state reaches every
    follower directly (Hops 0 on the wire, one hop at the node), and the gaps stay in
    (Delta_col, Delta_con): the controllers fall back (V2V_LOST) in long bursts and come back.
    Measured: 80.8 % of the states arrived, 114 bursts of 3.07 beacons on average."""
    config = cooperative().replace("cooperative", timeout=1.0)
    spec = V2VSpec(rate_hz=10.0, delay=0.2, loss=0.2, burst=3.0)
    p = platoon("", config=config, v2v=spec)
    counts = []
    p.run(
        20.0, every_tick=lambda pl: counts.append([n.v2v.state_received for n in pl.nodes.values()])
    )
    s = p.states()
    assert_gaps_within(config, s["gap"])
    ages = [node.v2v.leader_age for node in p.nodes.values()]
    assert min(ages) >= 0.2 - 1e-9
    assert [node.v2v.leader_hops for node in p.nodes.values()] == [1] * 10
    arrivals = np.diff(np.array(counts), axis=0) > 0  # a tick in which a state arrived
    runs = []
    for follower in arrivals.T:
        ticks = np.flatnonzero(follower)
        beacons = np.rint(np.diff(ticks) / 10.0).astype(int)  # 10 ticks per beacon
        assert set(beacons) <= set(range(1, 40))  # one state per beacon at most
        runs += [b - 1 for b in beacons if b > 1]  # lost beacons in a row
    share = arrivals.sum() / (10 * 199)  # about 199 beacons per follower in 19.9 s
    assert 0.74 < share < 0.86, f"{share:.3f} of the states arrived"  # 20 % lost
    assert 2.0 < np.mean(runs) < 4.5, f"mean burst {np.mean(runs):.2f}"
    lost, delivered = p.plant.counters.v2v_lost, p.plant.counters.v2v_delivered
    assert 0.15 < lost / (lost + delivered) < 0.25
    assert all(node.v2v.rejected == 0 and node.codec.rejected == 0 for node in p.nodes.values())


def test_beyond_radio_range_the_leader_state_is_relayed_in_beacons(platoon):
    """range 8.5 m with 4 m gaps: followers 1-2 hear the leader's beacon, every other follower
    gets the leader state from the V2VLeader frame of the foremost node within its range (two
    vehicles ahead), one hop more each time: follower i's copy took ceil(i / 2) hops and (a
    beacon every tick, 20 ms latency, no loss) is 20 ms old per hop."""
    config = cooperative()
    p = platoon("", config=config, v2v=V2VSpec(rate_hz=None, delay=0.02, range=8.5))
    p.run(1.0)
    for i, node in p.nodes.items():
        hops = math.ceil(i / 2)
        assert node.v2v.leader_hops == hops
        assert node.v2v.leader_age == pytest.approx(0.02 * hops, abs=1e-6)


def funnels_held(s) -> np.ndarray:
    """Per follower: every status after engagement reports a positive funnel margin and no
    FUNNEL_VIOLATION (the controller's funnels; with leader_distance the position funnel is on
    e_i + beta E_{i-1}, not on the gap error alone)."""
    engaged = s["state"] == int(NodeState.ENGAGED)
    flags = np.where(engaged, s["flags"], 0).astype(int)
    return (np.where(engaged, s["margin"], 1.0) > 0).all(axis=0) & ~(
        (flags & int(Status.FUNNEL_VIOLATION)) != 0
    ).any(axis=0)


def distance_errors(config, s) -> np.ndarray:
    """True distance errors to the leader, ``p_0 - p_i - i d_0`` (T, N)."""
    places = np.arange(1, config.vehicles + 1) * config.funnels[0].desired_gap
    return s["p"][:, :1] - s["p"][:, 1:] - places


def test_distance_error_to_the_leader_in_lock_step(platoon):
    """cooperative.leader_distance_weight 1.0, N = 8 at 100 Hz for 20 s, 50 ms V2V delay and 10 %
    loss: every follower holds its funnels, the gaps stay in (Delta_col, Delta_con), distance
    frames went both ways at every node, each controller's E_i is the true distance error to
    the leader (to 3 mm) and the tail's is no larger than follower 1's: the errors do not add
    up (measured: 13.5 vs 14.3 mm; with leader_distance 0, 106 vs 14.2 mm)."""
    config = distance_config(8)
    p = platoon("", config=config, v2v=V2VSpec(rate_hz=None, delay=0.05, loss=0.1))
    ticks = 20 * 100
    p.run(20.0)
    s = p.states()
    assert_gaps_within(config, s["gap"])
    assert (s["state"][-1] == int(NodeState.ENGAGED)).all()
    assert funnels_held(s).all(), f"funnel lost: followers {np.flatnonzero(~funnels_held(s)) + 1}"
    assert not v2v_lost(s, 1.0).any()
    for node in p.nodes.values():
        link = node.v2v
        assert link.rejected == 0 and node.codec.rejected == 0
        assert 0.8 * ticks < link.distance_received < 0.95 * ticks  # 10 % lost
        assert link.distance_sent >= ticks - 2  # every tick once engaged
    true = distance_errors(config, s)
    own = [node.controller.distance_error for node in p.nodes.values()]
    assert own == pytest.approx(true[-1], abs=3e-3)
    steady = np.abs(true[s["t"] > 10.0]).max(axis=0)
    assert steady[-1] < 1.2 * steady[0], f"errors add up along the string: {steady}"


@pytest.mark.vcan
def test_distance_error_lost_mid_run_falls_back_and_recovers(platoon):
    """leader_distance 1.0, N = 8; V2V lost from 3 s to 5 s (distance frames with it): every
    follower reports V2V_LOST once the information is older than the 0.5 s timeout, the gaps
    stay in (Delta_col, Delta_con), distance frames flow again after the cut, the flag clears
    and each E_i is again the true distance error to the leader."""
    config = distance_config(8)
    p = platoon("", config=config, v2v=V2VSpec(rate_hz=None, lost_after=3.0, restored_at=5.0))
    received = []
    for seconds in (3.0, 2.0, 3.0):  # before, during and after the cut
        p.run(seconds)
        received.append(np.array([node.v2v.distance_received for node in p.nodes.values()]))
    s = p.states()
    assert_gaps_within(config, s["gap"])
    assert not v2v_lost(s, 1.0, 3.0).any()
    assert v2v_lost(s, 3.6, 5.0).all(axis=0).all()
    assert not v2v_lost(s, 5.2).any()
    before, during, after = received
    assert (before > 290).all() and (during == before).all() and (after - during == 300).all()
    own = [node.controller.distance_error for node in p.nodes.values()]
    assert own == pytest.approx(distance_errors(config, s)[-1], abs=3e-3)
    assert all(node.v2v.rejected == 0 and node.codec.rejected == 0 for node in p.nodes.values())


LARGE = "large_pf_relay_100hz.yaml"  # large_pf_100hz.yaml plus the relayed distance error


@pytest.mark.large
def test_large_platoon_150_nodes_on_one_bus(request, tmp_path):
    """Issue 9's HIL target: the large config (N = 150, 100 Hz, |u| <= 30 kN; the relay variant,
    which also carries each node's distance error to the leader as V2VDistance) lock-step for
    its first 20 s, 150 CanNode objects and the plant on ONE bus in this process.

    Bus: ``--can-channel`` if given (e.g. vcan0, kernel filters), else a FilteredVirtualBus
    (python-can's ``virtual`` copies every frame to all 151 members: 3.4 ms per send, hours for
    this run). Status frames at 10 Hz instead of 100 (OR-ed flags: no event lost) keep the frames
    per tick down. Every command of every tick must arrive; the guarantees must hold.
    """
    config = load_config(config_path(LARGE))
    assert config.vehicles == 150 and config.rate_hz == 100.0
    shared = request.config.getoption("--can-channel")
    interface = request.config.getoption("--can-interface")
    name = f"large-{tmp_path.name}"

    def bus():
        return open_bus(interface, shared) if shared else FilteredVirtualBus(name)

    buses = [bus() for _ in range(151)]
    states = tmp_path / "states.csv"
    plant = CanPlant(
        config,
        buses[:1],
        lockstep=True,
        states_csv=states,
        record_every=10,
        wait_timeout=10.0,
        v2v=V2VSpec(rate_hz=None),  # ideal V2V: a message every tick (the road: issue 20)
    )
    nodes = [
        CanNode(config, i, buses[i], lockstep=True, status_rate_hz=10.0) for i in range(1, 151)
    ]
    try:
        for node in nodes:
            node.start()
        plant.run(20.0)
    finally:
        for node in nodes:
            node.stop()
        plant.close()
        for b in buses:
            b.shutdown()
    c = plant.counters
    assert c.commands == 150 * 2000 and not c.missing and c.late == 0
    assert all(node.codec.rejected == 0 and node.callback_errors == 0 for node in nodes)
    # every node's distance error reached its follower (ideal V2V: one message per tick)
    assert min(node.v2v.distance_received for node in nodes) >= 2000 - 5
    s = read_states(states)
    assert np.all(s["state"][-1] == int(NodeState.ENGAGED))  # last status before the stop
    assert_gaps_within(config, s["gap"])
    margins = funnel_margins(config, s["t"], s["gap"])
    worst = margins.min(axis=0)
    assert worst.min() > 0.0, f"funnel left: min {worst.min():.3f}, follower {worst.argmin() + 1}"
    flags = s["flags"][s["flags"] >= 0].astype(int)
    assert not np.any(flags & int(Status.FUNNEL_VIOLATION))


def test_plant_v2v_options_override_the_config():
    """``ppc plant can --v2v-*`` on top of ``simulation.v2v``, validated like the config."""
    import argparse

    from bridges.can.plant import add_arguments, v2v_from_args
    from ppc_embedded import ConfigError

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    config = cooperative().replace("simulation", v2v={"delay": 0.05, "loss": 0.1})
    base = ["--config", "C"]
    assert v2v_from_args(config, parser.parse_args(base)) == V2VSpec(delay=0.05, loss=0.1)
    args = parser.parse_args([*base, "--v2v-loss", "0.2", "--v2v-drop-at", "30"])
    assert v2v_from_args(config, args) == V2VSpec(delay=0.05, loss=0.2, lost_after=30.0)
    args = parser.parse_args([*base, "--v2v-rate", "0", "--v2v-burst", "3", "--v2v-range", "300"])
    assert v2v_from_args(config, args) == V2VSpec(
        rate_hz=None, delay=0.05, loss=0.1, burst=3.0, range=300.0
    )
    with pytest.raises(ConfigError, match=r"simulation\.v2v\.loss"):
        v2v_from_args(config, parser.parse_args([*base, "--v2v-loss", "1.5"]))
    with pytest.raises(ConfigError, match=r"simulation\.v2v\.burst"):
        v2v_from_args(config, parser.parse_args([*base, "--v2v-burst", "0.5"]))
