"""The CAN codec: DBC round trips, and every kind of corrupted frame is counted and ignored."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridges.can.codec import (
    MAX_NODE,
    Codec,
    Command,
    ControllerStatus,
    FrontRange,
    Heartbeat,
    Mode,
    NodeState,
    PlantSync,
    RearRange,
    Speed,
    V2VDistance,
    V2VDistanceRx,
    V2VLeader,
    V2VLeaderRx,
    V2VState,
    V2VStateRx,
    crc8,
    markdown_table,
    stamp_age,
    stamp_ms,
)

ROOT = Path(__file__).resolve().parents[1]
CODEC = Codec()  # a template: tests copy its loaded database via fresh()


def fresh() -> tuple[Codec, Codec]:
    """A sender and a receiver with independent counters."""
    return Codec(), Codec()


nodes = st.integers(1, MAX_NODE)
ranges = st.floats(0.0, 1677.7215, allow_nan=False)
speeds = st.floats(-838.8608, 838.8607, allow_nan=False)
ticks16 = st.integers(0, 0xFFFF)
states = st.sampled_from(list(NodeState))
v2v_speeds = st.floats(-327.68, 327.67, allow_nan=False)
accels = st.floats(-20.48, 20.47, allow_nan=False)
stamps = st.integers(0, 0xFFFF)
v2v_frames = st.one_of(
    *(st.builds(cls, nodes, v2v_speeds, accels, stamps) for cls in (V2VState, V2VStateRx)),
    *(
        st.builds(cls, nodes, v2v_speeds, accels, stamps, st.integers(0, 255))
        for cls in (V2VLeader, V2VLeaderRx)
    ),
    *(
        st.builds(cls, nodes, st.floats(-32.768, 32.767, allow_nan=False), stamps)
        for cls in (V2VDistance, V2VDistanceRx)
    ),
)
frames = st.one_of(
    v2v_frames,
    st.builds(FrontRange, nodes, st.one_of(st.none(), ranges)),
    st.builds(RearRange, nodes, st.one_of(st.none(), ranges)),
    st.builds(Speed, nodes, st.one_of(st.none(), speeds)),
    st.builds(
        Command,
        nodes,
        st.floats(-1e6, 1e6, allow_nan=False, width=32),
        st.sampled_from(list(Mode)),
        ticks16,
        st.booleans(),
        st.booleans(),
    ),
    st.builds(
        ControllerStatus,
        nodes,
        st.integers(0, 0x1FF),
        st.floats(-32.768, 32.767, allow_nan=False),
        ticks16,
        states,
    ),
    st.builds(Heartbeat, nodes, st.integers(0, 0xFFFF), ticks16, ticks16, states),
    st.builds(PlantSync, st.integers(0, 2**32 - 1), st.booleans()),
)


RESOLUTION = {
    **dict.fromkeys((ControllerStatus, V2VDistance, V2VDistanceRx), 0.00051),
    **dict.fromkeys((V2VState, V2VStateRx, V2VLeader, V2VLeaderRx), 0.0051),
}


def close_to(a: object, b: object) -> bool:
    """Equal up to the DBC resolution of each field."""
    if type(a) is not type(b):
        return False
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and isinstance(y, float):
            if not math.isclose(x, y, abs_tol=RESOLUTION.get(type(a), 5.1e-5)):
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=300, deadline=None)
@given(st.lists(frames, min_size=1, max_size=20))
def test_round_trip(sequence):
    tx, rx = fresh()
    for frame in sequence:
        msg = tx.encode(frame)
        assert len(msg.data) == 8 and msg.is_extended_id and msg.arbitration_id < 1 << 29
        assert close_to(rx.decode(msg), frame)
    assert rx.rejected == 0 and rx.lost == 0


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.builds(FrontRange, nodes, ranges), v2v_frames), st.integers(0, 63))
def test_any_single_bit_flip_is_rejected(frame, bit):
    tx, rx = fresh()
    msg = tx.encode(frame)
    data = bytearray(msg.data)
    data[bit // 8] ^= 1 << (bit % 8)
    msg.data = data
    assert rx.decode(msg) is None
    assert rx.errors["checksum"] == 1


@settings(max_examples=100, deadline=None)
@given(st.one_of(st.builds(Speed, nodes, speeds), v2v_frames), st.integers(0, 7))
def test_wrong_length_is_rejected(frame, length):
    tx, rx = fresh()
    msg = tx.encode(frame)
    msg.data = msg.data[:length]
    msg.dlc = length
    assert rx.decode(msg) is None and rx.errors["length"] == 1


@given(st.binary(min_size=0, max_size=8), st.integers(0, 0x1FFFFFFF), st.booleans())
@settings(max_examples=300, deadline=None)
def test_garbage_never_raises(data, arbitration_id, extended):
    rx = Codec()
    arbitration_id &= 0x1FFFFFFF if extended else 0x7FF
    msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended)
    frame = rx.decode(msg)
    assert frame is None or rx.rejected == 0  # a 1-in-256 checksum collision decodes as valid


@pytest.mark.parametrize(
    "make",
    [
        lambda n: FrontRange(1, 1.0 + n),
        lambda n: V2VLeaderRx(150, 20.0, 0.5, n, 3),
        lambda n: V2VDistanceRx(150, 0.001 * n, n),
    ],
)
def test_repeated_and_backwards_counters(make):
    tx, rx = fresh()
    msgs = [tx.encode(make(n)) for n in range(20)]
    assert rx.decode(msgs[0]) is not None
    assert rx.decode(msgs[0]) is None and rx.errors["repeated"] == 1
    assert rx.decode(msgs[3]) is not None and rx.lost == 2  # two frames missing
    assert rx.decode(msgs[1]) is None and rx.errors["sequence"] == 1  # stale: from the past
    assert rx.decode(msgs[2]) is not None  # resynchronised on the stale one (a restarted sender)


def test_restarted_sender_is_accepted_again():
    tx, rx = fresh()
    for n in range(5):
        rx.decode(tx.encode(Speed(2, float(n))))
    restarted = Codec()  # counter 0 after 4: a jump of 12, i.e. backwards: stale
    assert rx.decode(restarted.encode(Speed(2, 0.0))) is None
    assert rx.decode(restarted.encode(Speed(2, 1.0))) == Speed(2, 1.0)
    rx.forget(Speed, 2)
    assert rx.decode(Codec().encode(Speed(2, 5.0))) == Speed(2, 5.0)


def test_counters_wrap_per_identifier():
    tx, rx = fresh()
    for n in range(40):
        assert rx.decode(tx.encode(Command(1, float(n), Mode.FORCE, n))) is not None
        assert rx.decode(tx.encode(Command(2, float(n), Mode.FORCE, n))) is not None
    assert rx.rejected == 0


def test_node_id_in_the_identifier():
    """29-bit identifiers, 8-bit node id: 255 vehicles on one bus (issue 9: N = 150)."""
    assert MAX_NODE == 255
    assert CODEC.arbitration_id(FrontRange, 5) == 0x205
    assert CODEC.arbitration_id(Command, 150) == 0x196
    assert CODEC.arbitration_id(V2VLeaderRx, 255) == 0x6FF
    assert CODEC.arbitration_id(PlantSync, 0) == 0x700
    assert CODEC.arbitration_id(V2VDistanceRx, 1) == 0x001
    assert CODEC.arbitration_id(V2VDistance, 255) == 0xBFF
    for bad in (0, 256):
        with pytest.raises(ValueError):
            CODEC.arbitration_id(Speed, bad)
    rx = Codec()
    unaddressed = can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=True)
    assert rx.decode(unaddressed) is None and rx.errors["unknown"] == 1
    node_zero = can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=True)
    assert rx.decode(node_zero) is None and rx.errors["unknown"] == 2  # V2VDistanceRx's base
    tx = Codec()
    standard = tx.encode(FrontRange(5, 1.0))
    standard.is_extended_id = False  # same number, the other identifier format: not ours
    assert rx.decode(standard) is None and rx.errors["unknown"] == 3


def test_priorities_keep_the_lock_step_order():
    """A lower identifier wins arbitration: the sensor and V2V frames of a tick go out before
    its PlantSync on a priority-ordered controller, and commands before everything but the
    distance error the radio delivers (base 0: no base below PlantSync was free); the nodes'
    own V2V frames follow the sync."""
    ids = {cls: CODEC.arbitration_id(cls, 0 if cls is PlantSync else 255) for cls in FRAME_ORDER}
    assert list(ids.values()) == sorted(ids.values())
    assert CODEC.arbitration_id(V2VDistanceRx, 255) < CODEC.arbitration_id(Command, 1)


FRAME_ORDER = (
    V2VDistanceRx,
    Command,
    FrontRange,
    RearRange,
    Speed,
    V2VStateRx,
    V2VLeaderRx,
    PlantSync,
    V2VState,
    V2VLeader,
    V2VDistance,
)


@pytest.mark.parametrize(
    "wanted",
    [FrontRange(7, 1.0), V2VStateRx(7, 1.0, 0.0, 5), V2VDistanceRx(7, 0.5, 5), PlantSync(1, True)],
)
def test_acceptance_filter_matches_only_its_frame(wanted):
    """The filter dict follows python-can's semantics (what SocketCAN installs in the kernel)."""
    bus = can.Bus(interface="virtual", channel="filter-test", receive_own_messages=True)
    try:
        bus.set_filters([CODEC.acceptance_filter(type(wanted), wanted.node)])
        tx = Codec()
        others = (FrontRange(8, 1.0), V2VState(7, 1.0, 0.0, 5), V2VDistance(7, 0.5, 5))
        for frame in (*others, Speed(7, 1.0), V2VDistanceRx(8, 0.5, 5), wanted):
            bus.send(tx.encode(frame))
        got = list(iter(lambda: bus.recv(0.05), None))  # recv(0) stops at a filtered frame
        assert [m.arbitration_id for m in got] == [tx.arbitration_id(type(wanted), wanted.node)]
    finally:
        bus.shutdown()


def test_resolution_and_range_of_gaps():
    """Issue 4: <= 1 mm resolution over >= 300 m."""
    tx, rx = fresh()
    for gap in (0.0, 0.0501, 0.6499, 4.0003, 299.9999, 300.0):
        assert abs(rx.decode(tx.encode(FrontRange(1, gap))).range - gap) <= 0.5e-3
    signal = CODEC.db.get_message_by_name("FrontRange").get_signal_by_name("Range")
    assert signal.scale <= 1e-3 and signal.maximum >= 300.0


def test_v2v_values_at_the_edges_of_the_dbc():
    """Speed +-327.67 m/s at 0.01, accel +-20.47 m/s^2 at 0.01 (saturating), hops <= 255;
    nothing non-finite is ever sent as a speed; an unknown acceleration is sent as 0."""
    tx, rx = fresh()
    for cls in (V2VState, V2VStateRx):
        with pytest.raises(ValueError):
            tx.encode(cls(1, math.nan, 0.0, 0))
        with pytest.raises(ValueError):
            tx.encode(cls(1, -math.inf, 0.0, 0))
    assert rx.decode(tx.encode(V2VState(1, 30.0, math.nan, 0))).accel == 0.0
    assert rx.decode(tx.encode(V2VState(1, 30.0, 35.0, 0))).accel == pytest.approx(20.47)
    assert rx.decode(tx.encode(V2VState(1, 400.0, -35.0, 0))) == V2VState(1, 327.67, -20.48, 0)
    leader = rx.decode(tx.encode(V2VLeader(1, 27.5, -3.25, 70_000, 300)))
    assert leader == V2VLeader(1, 27.5, -3.25, 70_000 % 65536, 255)
    with pytest.raises(ValueError):
        tx.encode(V2VLeader(1, math.inf, 0.0, 0, 0))


@pytest.mark.parametrize(
    "rx, sent, signal, changed",
    [
        ("V2VStateRx", "V2VState", "(0.01,0) [-327.68|327.67]", "(0.02,0) [-655.36|655.34]"),
        ("V2VDistanceRx", "V2VDistance", "(0.001,0) [-32.768|32.767]", "(0.01,0) [-327.68|327.67]"),
    ],
)
def test_v2v_receive_layout_must_equal_the_send_layout(tmp_path, rx, sent, signal, changed):
    """The radio forwards V2VState as V2VStateRx (V2VDistance as V2VDistanceRx) unchanged: a
    DBC where they differ is refused."""
    text = (ROOT / "config" / "platoon.dbc").read_text(encoding="utf-8")
    head, rx_part = text.split(f"{rx}: 8 Radio", 1)
    assert signal in rx_part.split("BO_", 1)[0]
    rx_part = rx_part.replace(signal, changed, 1)
    bad = tmp_path / "bad.dbc"
    bad.write_text(head + f"{rx}: 8 Radio" + rx_part, encoding="utf-8")
    with pytest.raises(ValueError, match=f"signals must be those of {sent}$"):
        Codec(bad)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from((V2VDistance, V2VDistanceRx)),
    nodes,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(0, 2**20),
)
def test_v2v_distance_error_any_float(cls, node, value, stamp):
    """1 mm resolution over -32.768..32.767 m; beyond, it saturates (the receiving controller
    clamps to cooperative.max_distance_error anyway); NaN or inf is never sent (ValueError, as a
    V2V speed); the stamp wraps at 2^16 ms."""
    tx, rx = fresh()
    if not math.isfinite(value):
        with pytest.raises(ValueError, match="distance error must be finite"):
            tx.encode(cls(node, value, stamp))
        return
    got = rx.decode(tx.encode(cls(node, value, stamp)))
    assert type(got) is cls and got.node == node and got.stamp == stamp % 65536
    assert got.distance_error == pytest.approx(min(max(value, -32.768), 32.767), abs=0.00051)


@given(st.floats(0.0, 1e6, allow_nan=False), st.floats(-30.0, 30.0, allow_nan=False))
def test_stamp_age_is_the_signed_difference_modulo_the_wrap(t, age):
    measured = stamp_age(t + age, stamp_ms(t))
    assert measured == pytest.approx(age, abs=1.001e-3)


def test_invalid_values_are_sent_as_invalid():
    tx, rx = fresh()
    assert rx.decode(tx.encode(FrontRange(1, math.nan))).range is None
    assert rx.decode(tx.encode(FrontRange(1, -0.1))).range is None
    assert rx.decode(tx.encode(Speed(1, math.inf))).speed is None
    assert rx.decode(tx.encode(FrontRange(1, math.inf))).range is None
    assert rx.decode(tx.encode(FrontRange(1, 5000.0))).range is None  # beyond the DBC: no reading
    assert rx.decode(tx.encode(Speed(1, 1e4))).speed is None
    status = rx.decode(tx.encode(ControllerStatus(1, 0, -math.inf, 0, NodeState.ENGAGED)))
    assert status.funnel_margin == pytest.approx(-32.768)
    with pytest.raises(ValueError):
        tx.encode(Command(1, math.nan, Mode.FORCE, 0))


def test_non_finite_command_on_the_bus_is_rejected():
    tx, rx = fresh()
    message = CODEC.db.get_message_by_name("Command")
    msg = tx.encode(Command(3, 1.0, Mode.VELOCITY, 0))
    signals = message.decode(bytes(msg.data))
    signals["Value"] = math.inf
    data = bytearray(message.encode(signals, strict=False))
    data[7] = crc8(msg.arbitration_id, data, 7)
    msg.data = data
    assert rx.decode(msg) is None and rx.errors["value"] == 1


def test_docs_table_is_generated_from_the_dbc():
    page = (ROOT / "docs" / "can.md").read_text(encoding="utf-8")
    assert markdown_table(CODEC.db) in page
