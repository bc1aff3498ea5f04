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
    markdown_table,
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
frames = st.one_of(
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


def close_to(a: object, b: object) -> bool:
    """Equal up to the DBC resolution of each field."""
    if type(a) is not type(b):
        return False
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and isinstance(y, float):
            if not math.isclose(
                x, y, abs_tol=0.00051 if isinstance(a, ControllerStatus) else 5.1e-5
            ):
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
        assert len(msg.data) == 8 and not msg.is_extended_id
        assert close_to(rx.decode(msg), frame)
    assert rx.rejected == 0 and rx.lost == 0


@settings(max_examples=200, deadline=None)
@given(
    st.builds(FrontRange, nodes, ranges),
    st.integers(0, 63),
)
def test_any_single_bit_flip_is_rejected(frame, bit):
    tx, rx = fresh()
    msg = tx.encode(frame)
    data = bytearray(msg.data)
    data[bit // 8] ^= 1 << (bit % 8)
    msg.data = data
    assert rx.decode(msg) is None
    assert rx.errors["checksum"] == 1


@settings(max_examples=100, deadline=None)
@given(st.builds(Speed, nodes, speeds), st.integers(0, 7))
def test_wrong_length_is_rejected(frame, length):
    tx, rx = fresh()
    msg = tx.encode(frame)
    msg.data = msg.data[:length]
    msg.dlc = length
    assert rx.decode(msg) is None and rx.errors["length"] == 1


@given(st.binary(min_size=0, max_size=8), st.integers(0, 0x7FF))
@settings(max_examples=300, deadline=None)
def test_garbage_never_raises(data, arbitration_id):
    rx = Codec()
    msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    frame = rx.decode(msg)
    assert frame is None or rx.rejected == 0  # a 1-in-256 checksum collision decodes as valid


def test_repeated_and_backwards_counters():
    tx, rx = fresh()
    msgs = [tx.encode(FrontRange(1, 1.0 + n)) for n in range(20)]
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
    assert CODEC.arbitration_id(FrontRange, 5) == 0x0C5
    assert CODEC.arbitration_id(Command, 63) == 0x0BF
    assert CODEC.arbitration_id(PlantSync, 0) == 0x040
    with pytest.raises(ValueError):
        CODEC.arbitration_id(Speed, 0)
    rx = Codec()
    unaddressed = can.Message(arbitration_id=0x0C0, data=bytes(8), is_extended_id=False)
    assert rx.decode(unaddressed) is None and rx.errors["unknown"] == 1


def test_resolution_and_range_of_gaps():
    """Issue 4: <= 1 mm resolution over >= 300 m."""
    tx, rx = fresh()
    for gap in (0.0, 0.0501, 0.6499, 4.0003, 299.9999, 300.0):
        assert abs(rx.decode(tx.encode(FrontRange(1, gap))).range - gap) <= 0.5e-3
    signal = CODEC.db.get_message_by_name("FrontRange").get_signal_by_name("Range")
    assert signal.scale <= 1e-3 and signal.maximum >= 300.0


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
    from bridges.can.codec import crc8

    data[7] = crc8(msg.arbitration_id, data, 7)
    msg.data = data
    assert rx.decode(msg) is None and rx.errors["value"] == 1


def test_docs_table_is_generated_from_the_dbc():
    page = (ROOT / "docs" / "can.md").read_text(encoding="utf-8")
    assert markdown_table(CODEC.db) in page
