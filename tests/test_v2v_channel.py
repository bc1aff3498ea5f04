"""The road V2V channel (ppc_embedded.sim.v2v): the YAML parser, and the statistics of beacons,
latency, bursty loss, clock offsets and relays, pinned with fixed seeds; the simulator's use."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_embedded import ConfigError, load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.v2v import KEYS, Channel, PlantRadio, Radio, V2VSpec, v2v_spec
from tests.conftest import CONFIG

DT = 0.01


@pytest.fixture
def config():
    return load_config(CONFIG / "large_pf_relay_100hz.yaml")


# --- the YAML --------------------------------------------------------------------------------
def test_defaults_and_null(config):
    assert v2v_spec(config) == V2VSpec()
    assert V2VSpec().rate_hz == 10.0  # road beacons unless the config says otherwise
    spec = v2v_spec(config, {"rate_hz": None, "burst": None, "range": None, "lost_after": None})
    assert (spec.rate_hz, spec.burst, spec.range, spec.lost_after) == (
        None,
        None,
        math.inf,
        math.inf,
    )
    road = {"rate_hz": 10, "delay": 0.2, "jitter": 0.05, "loss": 0.2, "burst": 3, "range": 300}
    spec = v2v_spec(config, {**road, "clock_offset": 0.002, "hop_delay": 0.01})
    assert spec == V2VSpec(10.0, 0.2, 0.05, 0.2, 3.0, 0.002, 300.0, 0.01)
    assert spec.summary == (
        "10 Hz; 200 ms + 0-50 ms; 20% loss (bursts of 3); clocks +-2 ms; range 300 m; "
        "10 ms per relay hop"
    )


@pytest.mark.parametrize(
    ("values", "key", "reason"),
    [
        ([1, 2], "", "must be a mapping"),
        ({"latency": 0.1}, "latency", "unknown key"),
        ({"rate_hz": 0}, "rate_hz", "must be > 0"),
        ({"rate_hz": -10}, "rate_hz", "must be > 0"),
        ({"rate_hz": "10 Hz"}, "rate_hz", "must be a number"),
        ({"delay": -0.1}, "delay", "must be >= 0"),
        ({"delay": None}, "delay", "got null"),
        ({"delay": math.inf}, "delay", "must be finite"),
        ({"jitter": math.nan}, "jitter", "must be finite"),
        ({"jitter": True}, "jitter", "must be a number"),
        ({"loss": 1.0}, "loss", "must be < 1"),
        ({"loss": -0.2}, "loss", "must be >= 0"),
        ({"burst": 0.5}, "burst", "must be >= 1 message"),
        ({"burst": 0}, "burst", "must be > 0"),
        ({"loss": 0.8, "burst": 2.0}, "burst", "loss / (1 - loss) = 4"),
        ({"clock_offset": -0.001}, "clock_offset", "must be >= 0"),
        ({"range": 0.0}, "range", "must be > 0"),
        ({"hop_delay": "fast"}, "hop_delay", "must be a number"),
        ({"lost_after": -1}, "lost_after", "must be >= 0"),
        ({"lost_after": 30, "restored_at": 20}, "restored_at", "must be >= lost_after = 30"),
    ],
)
def test_each_bad_value_is_one_error_naming_its_key(config, values, key, reason):
    with pytest.raises(ConfigError) as error:
        v2v_spec(config, values)
    message = str(error.value)
    assert f"simulation.v2v{'.' + key if key else ''}: " in message and reason in message, message


NUMBERS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 500),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3),
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from([*KEYS, "bogus"]), NUMBERS, max_size=5))
def test_the_parser_accepts_exactly_what_it_can_use(values):
    """Any mapping: a spec holding exactly the given values, or one ConfigError naming a key."""
    config = load_config(CONFIG / "paper_pf.yaml")
    try:
        spec = v2v_spec(config, values)
    except ConfigError as exc:
        assert str(exc).startswith(f"{config.source}: simulation.v2v.")
        assert str(exc).split("simulation.v2v.")[1].split(":")[0] in [*KEYS, "bogus"]
        return
    assert "bogus" not in values
    for key, value in values.items():
        got = getattr(spec, key)
        if value is None:
            assert got in (None, math.inf)
        else:
            assert got == value and not isinstance(value, bool)
    assert 0 <= spec.loss < 1 and spec.restored_at >= spec.lost_after


def test_the_simulation_section_validates_v2v(config):
    from ppc_embedded.sim.scenario import simulation_spec

    with pytest.raises(ConfigError, match=r"simulation\.v2v\.burst"):
        simulation_spec(config.replace("simulation", v2v={"loss": 0.2, "burst": 0.9}))


# --- beacons ---------------------------------------------------------------------------------
def test_ten_beacons_a_second_each_on_its_own_phase():
    radio = Radio(V2VSpec(), 20, np.random.default_rng(1))
    due = np.array([radio.due(k * DT, DT) for k in range(1, 1001)])  # ticks 1..1000: 10 s
    assert (due.sum(axis=0) == 100).all()  # every vehicle (the leader too) 10 per second
    for j in range(21):
        ticks = np.flatnonzero(due[:, j]) + 1
        assert (np.diff(ticks) == 10).all()  # every 100 ms, each on its own tick
        assert ticks[0] == math.ceil(radio.phase[j] / DT - 1e-9) or radio.phase[j] < DT
    assert len(set(np.round(radio.phase, 6))) == 21 and radio.phase.max() < 0.1
    assert len({int(np.flatnonzero(due[:, j])[0]) for j in range(21)}) > 5  # spread phases


def test_beacon_rate_null_or_above_the_tick_rate_is_every_tick():
    for rate in (None, 200.0):
        radio = Radio(V2VSpec(rate_hz=rate), 3, np.random.default_rng(0))
        assert all(radio.due(k * DT, DT).all() for k in range(50))


# --- loss ------------------------------------------------------------------------------------
def _runs(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive True in ``lost``."""
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_gilbert_elliott_mean_loss_and_geometric_bursts():
    radio = Radio(V2VSpec(loss=0.2, burst=3.0), 1, np.random.default_rng(7))
    lost = np.array([radio.link(0, 1, 0.0) is None for _ in range(200_000)])
    runs = _runs(lost)
    assert lost.mean() == pytest.approx(0.2, abs=0.01)
    assert runs.mean() == pytest.approx(3.0, rel=0.04)
    for k in (2, 4, 8):  # P(burst >= k) = (1 - 1/3)^(k - 1)
        assert (runs >= k).mean() == pytest.approx((2 / 3) ** (k - 1), rel=0.08)


def test_iid_loss_has_the_bursts_of_chance():
    radio = Radio(V2VSpec(loss=0.2), 1, np.random.default_rng(7))
    lost = np.array([radio.link(0, 1, 0.0) is None for _ in range(100_000)])
    assert lost.mean() == pytest.approx(0.2, abs=0.01)
    assert _runs(lost).mean() == pytest.approx(1 / 0.8, rel=0.04)


def test_links_are_independent_chains():
    radio = Radio(V2VSpec(loss=0.3, burst=5.0), 2, np.random.default_rng(3))
    a = np.array([math.isnan(radio.transmit([0, 1], [1, 2], 0.0)[0]) for _ in range(20_000)])
    b = np.array([radio.link(0, 2, 0.0) is None for _ in range(20_000)])
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.03
    assert a.mean() == pytest.approx(0.3, abs=0.03)


# --- latency, clocks, the channel ------------------------------------------------------------
def _run_channel(spec: V2VSpec, n: int, ticks: int, seed: int = 0, positions=None):
    """Every delivery as (tick, receiver index, which, stamp, speed); speed = the send tick."""
    channel = Channel(spec, n, DT, np.random.default_rng(seed))
    got = []
    p = np.arange(n + 1) * -4.0 if positions is None else positions
    for k in range(ticks):
        t = k * DT
        leader, predecessor = channel.receive(k, t)
        for which, message in (("leader", leader), ("predecessor", predecessor)):
            for i in np.flatnonzero(np.isfinite(message[0])):
                got.append((k, i, which, message[0][i], message[1][i]))
        channel.broadcast(k, t, np.full(n + 1, float(k)), p, np.arange(n + 1) + 0.5)
    return channel, got


def test_latency_is_delay_plus_jitter_and_a_tick_at_least():
    spec = V2VSpec(delay=0.2, jitter=0.05)
    _, got = _run_channel(spec, 5, 1000)
    # arrival tick - send tick of the predecessors' messages (a relayed leader state is older)
    ages = np.array([k - sent for k, _, which, _, sent in got if which == "predecessor"]) * DT
    assert ages.min() >= 0.2 - 1e-9 and ages.max() <= 0.25 + DT + 1e-9
    assert ages.min() < 0.215 and ages.max() > 0.245  # the jitter spreads over its range
    _, got = _run_channel(V2VSpec(rate_hz=None), 3, 20)
    assert {k - sent for k, _, _, _, sent in got} == {1.0}  # never in the tick it was sent


def test_the_receiver_sees_the_senders_clock():
    spec = V2VSpec(rate_hz=None, delay=0.05, clock_offset=0.02)
    channel, got = _run_channel(spec, 4, 100)
    o = channel.radio.offset
    assert np.abs(o).max() <= 0.02 and len(set(o)) == 5
    for _, i, which, stamp, sent in got:
        sender = 0 if which == "leader" else i  # the predecessor of follower i + 1 is vehicle i
        assert stamp == pytest.approx(sent * DT + o[sender] - o[i + 1], abs=1e-12)


def test_predecessor_message_carries_speed_accel_and_the_broadcast_value():
    channel = Channel(V2VSpec(rate_hz=None, delay=0.03), 4, DT, np.random.default_rng(0))
    for k in range(20):
        _, predecessor = channel.receive(k, k * DT)
        if k >= 4:  # sent at tick k - 3 with speed k - 3, value j + 0.5 from vehicle j
            assert predecessor[1].tolist() == [k - 3] * 4
            assert predecessor[2].tolist() == pytest.approx([1 / DT] * 4)
            assert predecessor[3].tolist() == [0.5, 1.5, 2.5, 3.5]
        channel.broadcast(k, k * DT, np.full(5, float(k)), -4.0 * np.arange(5), np.arange(5) + 0.5)


def test_outage_delivers_nothing_and_flow_resumes():
    spec = V2VSpec(rate_hz=None, delay=0.02, lost_after=0.5, restored_at=1.0)
    _, got = _run_channel(spec, 3, 150)
    ticks = {k for k, *_ in got}
    assert not ticks & set(range(50, 100)) and set(range(100, 150)) <= ticks


def test_plant_radio_holds_the_newest_frames_and_delivers_them_after_their_latency():
    """The bus plants' radios: a beacon takes the newest frame of each kind once; a message is
    due at the first step at or after its arrival, never in the step it was sent, whole, in
    sending order; messages due in skipped steps still come; outage and unreachable receivers
    lose them (counted in frames)."""
    air = PlantRadio(Radio(V2VSpec(rate_hz=None, delay=0.025), 3, np.random.default_rng(0)), DT)
    air.hold(2, "state", "old")
    air.hold(2, "state", "new")
    air.hold(2, "distance", "d")
    assert air.take(2) == {"state": "new", "distance": "d"} and air.take(2) == {}
    assert air.due(0.0) == [0, 1, 2, 3]
    assert air.send(0.10, 2, 3, ["a", "b"]) and air.send(0.10, 1, 2, ["c"])
    assert [air.arrivals(k * DT) for k in (10, 11, 12)] == [[], [], []]
    assert air.arrivals(0.13) == [(2, 3, ["a", "b"]), (1, 2, ["c"])]  # 0.125 -> step 13
    assert air.delivered == 3 and air.lost == 0
    air.send(0.2, 0, 1, ["x"])
    assert air.arrivals(0.3) == [(0, 1, ["x"])]  # steps 23-29 skipped (a late real-time plant)
    no_delay = PlantRadio(Radio(V2VSpec(rate_hz=None), 3, np.random.default_rng(0)), DT)
    no_delay.send(0.5, 0, 1, ["y"])
    assert no_delay.arrivals(0.5) == [] and no_delay.arrivals(0.51) == [(0, 1, ["y"])]
    air.send(0.4, 1, 2, ["e", "f"])
    air.send(0.4, 1, 3, ["g"])
    assert air.arrivals(0.43, reachable=lambda i: i != 2) == [(1, 3, ["g"])]
    assert air.lost == 2
    cut = PlantRadio(Radio(V2VSpec(rate_hz=None, lost_after=1.0), 3, np.random.default_rng(0)), DT)
    cut.send(0.99, 0, 1, ["z"])
    assert cut.arrivals(1.0) == [] and (cut.lost, cut.delivered) == (1, 0)
    lossy = PlantRadio(Radio(V2VSpec(loss=0.5), 3, np.random.default_rng(1)), DT)
    sent = [lossy.send(0.0, 0, 1, ["s", "d"]) for _ in range(200)]
    assert lossy.lost == 2 * sent.count(False) and 60 < sent.count(False) < 140


def test_beyond_range_the_leader_state_is_relayed_one_hop_per_range():
    radio = Radio(V2VSpec(range=10.0), 8, np.random.default_rng(0))
    p = -4.0 * np.arange(9)
    assert radio.relays(p).tolist() == [0, 0, 1, 2, 3, 4, 5, 6]  # foremost vehicle within 10 m
    assert Radio(V2VSpec(), 8, np.random.default_rng(0)).relays(p).tolist() == [0] * 8
    assert Radio(V2VSpec(range=1.0), 3, np.random.default_rng(0)).relays(p[:4]).tolist() == [
        0,
        1,
        2,
    ]  # nobody in range: the predecessor
    spec = V2VSpec(rate_hz=None, delay=0.02, range=10.0)
    _, got = _run_channel(spec, 8, 200, positions=p)
    age = {}
    for k, i, which, _, sent in got:
        if which == "leader" and k > 100:
            age.setdefault(i, set()).add(round((k - sent) * DT, 6))
    hops = [1, 1, 2, 2, 3, 3, 4, 4]  # followers 1-2 direct, then one relay per two vehicles
    assert [min(age[i]) for i in range(8)] == pytest.approx([0.02 * h for h in hops])


def test_the_predecessors_copy_bridges_a_burst_on_the_leaders_link():
    """20 % bursty loss at 10 Hz: the age of the leader state at the followers stays below what
    the leader's link alone would give (the newest of leader and predecessor copy)."""
    n = 30
    spec = V2VSpec(loss=0.2, burst=3.0, delay=0.1)
    channel = Channel(spec, n, DT, np.random.default_rng(5))
    newest = np.full(n, -np.inf)
    direct_gap = []
    for k in range(3000):
        t = k * DT
        leader, _ = channel.receive(k, t)
        newest = np.fmax(newest, np.nan_to_num(leader[0], nan=-np.inf))
        if k > 200:
            direct_gap.append(t - newest)
        channel.broadcast(k, t, np.zeros(n + 1), -4.0 * np.arange(n + 1))
    worst = np.max(direct_gap)
    radio = Radio(spec, 1, np.random.default_rng(5))  # one link alone, as many beacons
    lost = np.array([radio.link(0, 1, 0.0) is None for _ in range(n * 280)])
    alone = 0.1 + 0.1 * (_runs(lost).max() + 1)
    assert worst < alone, (worst, alone)


@pytest.mark.parametrize(
    "v2v",
    [
        {"delay": 0.2, "jitter": 0.05, "loss": 0.2, "burst": 3.0},
        {"clock_offset": 0.01, "range": 12.0, "hop_delay": 0.02, "loss": 0.1},
    ],
)
def test_batch_equals_vehicle_controllers_on_the_road_channel(v2v):
    config = load_config(CONFIG / "large_pf_relay_100hz.yaml").replace(vehicles=6)
    config = config.replace("simulation", duration=12.0, v2v=v2v, leader={"profile": "paper"})
    batch = simulate(config, backend="batch", record_hz=100)
    vehicles = simulate(config, backend="vehicles", record_hz=100)
    np.testing.assert_allclose(batch.positions, vehicles.positions, rtol=0, atol=1e-9)
    assert (batch.flags == vehicles.flags).all()
