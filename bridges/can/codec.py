"""CAN frames <-> plain state objects through `config/platoon.dbc` (cantools); nothing hand-packed.

Every frame carries a 4-bit rolling ``Counter`` and an 8-bit ``Checksum`` (CRC-8/SAE-J1850 over
the four identifier bytes and data bytes 0-6), and :class:`Codec` is the one place where both are
written (:meth:`Codec.encode`) and checked (:meth:`Codec.decode`). A frame that is not ours, has
the wrong length, a bad checksum, a repeated or backwards counter or a non-finite value is
counted in :attr:`Codec.errors` under its reason and ``decode`` returns ``None``: the caller
never sees it, and never crashes on it.

Identifiers: 29-bit extended, ``base + node`` with the node id (follower index 1..255) in bits
0-7 (DBC attribute ``NodeIdBits``); ``PlantSync`` has node id 0 only;
:meth:`Codec.acceptance_filter` gives the matching (kernel) acceptance filter. V2V
(:class:`V2VState`, :class:`V2VLeader`, :class:`V2VDistance`): a node's own state, the leader
state it relays and its distance error to the leader, sent to its V2V radio; the radio delivers
the predecessor's frames as :class:`V2VStateRx` / :class:`V2VLeaderRx` /
:class:`V2VDistanceRx` (same signals, the receiver's node id; the codec checks at load that the
DBC keeps the layouts equal). ``Stamp`` is the measurement time in milliseconds of the platoon
clock modulo 2^16 (:func:`stamp_ms`, :func:`stamp_age`). ``python -m bridges.can.codec`` prints
the layout as a Markdown table.
"""

from __future__ import annotations

import collections
import enum
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import can
import cantools

from ppc_embedded.resources import shipped_path

__all__ = [
    "DEFAULT_DBC",
    "Codec",
    "Command",
    "ControllerStatus",
    "Frame",
    "FrontRange",
    "Heartbeat",
    "Mode",
    "NodeState",
    "PlantSync",
    "RearRange",
    "Speed",
    "V2VDistance",
    "V2VDistanceRx",
    "V2VLeader",
    "V2VLeaderRx",
    "V2VState",
    "V2VStateRx",
    "markdown_table",
    "stamp_age",
    "stamp_ms",
]

DEFAULT_DBC = Path(os.environ.get("PPC_CAN_DBC") or shipped_path("platoon.dbc"))
MAX_NODE = 255
STAMP_MODULUS = 1 << 16  #: V2V ``Stamp`` wraps after 65.536 s


class Mode(enum.IntEnum):
    """``Command.Mode``: what the command value is (config ``platoon.mode``)."""

    FORCE = 0  #: dynamic mode: force u [N], eq. (u)
    VELOCITY = 1  #: kinematic mode: velocity set-point v_d [m/s]

    @classmethod
    def of(cls, mode: str) -> Mode:
        return cls.FORCE if mode == "dynamic" else cls.VELOCITY


class NodeState(enum.IntEnum):
    """``State`` of the status and heartbeat frames."""

    WAITING = 0  #: not engaged yet: inputs missing or invalid
    REFUSED = 1  #: inputs valid but Assumption A1 / eq. (pp_t_zero) fails: will not engage
    ENGAGED = 2
    STOPPED = 3  #: shutting down: the last frames before the node goes silent


@dataclass(frozen=True, slots=True)
class _Range:
    node: int
    range: float | None  #: metres; None: no valid reading

    MESSAGE: ClassVar[str]

    def signals(self) -> dict[str, Any]:
        r = self.range
        valid = r is not None and 0.0 <= r < math.inf  # NaN fails too; see Codec.encode
        return {"Range": r if valid else 0.0, "Valid": int(valid)}

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> _Range:
        return cls(node, s["Range"] if s["Valid"] else None)


class FrontRange(_Range):
    """Gap to the predecessor, ``p_{i-1} - p_i`` [m]."""

    __slots__ = ()

    MESSAGE = "FrontRange"


class RearRange(_Range):
    """Gap to the follower, ``p_i - p_{i+1}`` [m] (BD)."""

    __slots__ = ()

    MESSAGE = "RearRange"


@dataclass(frozen=True, slots=True)
class Speed:
    """Own speed ``v_i`` [m/s]; None: no valid reading."""

    node: int
    speed: float | None

    MESSAGE: ClassVar[str] = "Speed"

    def signals(self) -> dict[str, Any]:
        v = self.speed
        valid = v is not None and math.isfinite(v)
        return {"Speed": v if valid else 0.0, "Valid": int(valid)}

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> Speed:
        return cls(node, s["Speed"] if s["Valid"] else None)


@dataclass(frozen=True, slots=True)
class Command:
    """The controller output of tick ``tick`` (low 16 bits are sent)."""

    node: int
    value: float
    mode: Mode
    tick: int
    safe: bool = False  #: value is the safe command
    engaged: bool = True

    MESSAGE: ClassVar[str] = "Command"

    def signals(self) -> dict[str, Any]:
        if not math.isfinite(self.value):
            raise ValueError(f"command value must be finite, got {self.value!r}")
        return {
            "Value": self.value,
            "Tick": self.tick & 0xFFFF,
            "Mode": int(self.mode),
            "Safe": int(self.safe),
            "Engaged": int(self.engaged),
        }

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> Command:
        return cls(
            node, float(s["Value"]), Mode(s["Mode"]), s["Tick"], bool(s["Safe"]), bool(s["Engaged"])
        )


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """``VehicleController.flags`` and ``funnel_margin`` of tick ``tick``, and the node state."""

    node: int
    flags: int
    funnel_margin: float
    tick: int
    state: NodeState

    MESSAGE: ClassVar[str] = "ControllerStatus"

    def signals(self) -> dict[str, Any]:
        return {
            "Flags": self.flags & 0xFFFF,
            "FunnelMargin": self.funnel_margin,
            "Tick": self.tick & 0xFFFF,
            "State": int(self.state),
        }

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> ControllerStatus:
        return cls(node, s["Flags"], s["FunnelMargin"], s["Tick"], NodeState(s["State"]))


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Node liveness: uptime [s] and saturating error / overrun counts."""

    node: int
    uptime: int
    rx_errors: int
    overruns: int
    state: NodeState

    MESSAGE: ClassVar[str] = "Heartbeat"

    def signals(self) -> dict[str, Any]:
        return {
            "Uptime": self.uptime,
            "RxErrors": self.rx_errors,
            "Overruns": self.overruns,
            "State": int(self.state),
        }

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> Heartbeat:
        return cls(node, s["Uptime"], s["RxErrors"], s["Overruns"], NodeState(s["State"]))


@dataclass(frozen=True, slots=True)
class PlantSync:
    """The plant's clock: all sensor frames of tick ``tick`` have been sent."""

    tick: int
    lockstep: bool

    MESSAGE: ClassVar[str] = "PlantSync"
    node: ClassVar[int] = 0

    def signals(self) -> dict[str, Any]:
        return {"Tick": self.tick & 0xFFFFFFFF, "LockStep": int(self.lockstep)}

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> PlantSync:
        return cls(s["Tick"], bool(s["LockStep"]))


def stamp_ms(t: float) -> int:
    """The wire ``Stamp`` of platoon time ``t`` [s]: milliseconds modulo 2^16."""
    return round(t * 1000.0) % STAMP_MODULUS


def stamp_age(now: float, stamp: int) -> float:
    """Age [s] at platoon time ``now`` of a state stamped ``stamp`` (wire ms), read as signed.

    In ``[-32.768, 32.767)`` s: a stamp up to half a wrap in the future is negative (the
    receiver rejects it), anything older than half a wrap aliases (V2V timeouts are far shorter).
    """
    delta = (stamp_ms(now) - stamp) % STAMP_MODULUS
    return (delta - STAMP_MODULUS if delta >= STAMP_MODULUS // 2 else delta) / 1000.0


def _v2v_signals(speed: float, accel: float, stamp: int) -> dict[str, Any]:
    """The signals every V2V frame shares: a finite speed (else ValueError), a non-finite
    acceleration as 0 (no feed-forward), the stamp modulo the wire's range."""
    if not math.isfinite(speed):
        raise ValueError(f"V2V speed must be finite, got {speed!r}")
    return {
        "Speed": speed,
        "Accel": accel if math.isfinite(accel) else 0.0,
        "Stamp": stamp % STAMP_MODULUS,
    }


@dataclass(frozen=True, slots=True)
class V2VState:
    """A vehicle's own speed [m/s] and acceleration [m/s^2], measured at ``stamp`` (wire ms).

    ``node``: the sender (to its radio); in :class:`V2VStateRx` the receiver. A non-finite
    speed is refused at encoding (``ValueError``: nothing to send); a non-finite acceleration
    is sent as 0 (no feed-forward), an out-of-range one saturates at +-20.47 m/s^2.
    """

    node: int
    speed: float
    accel: float
    stamp: int

    MESSAGE: ClassVar[str] = "V2VState"

    def signals(self) -> dict[str, Any]:
        return _v2v_signals(self.speed, self.accel, self.stamp)

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> V2VState:
        return cls(node, s["Speed"], s["Accel"], s["Stamp"])


@dataclass(frozen=True, slots=True)
class V2VLeader:
    """The leader's state as relayed by ``node``: ``hops`` radio hops from the leader to it.

    ``stamp`` is the leader's (unchanged by relays). Same value rules as :class:`V2VState`;
    ``hops`` saturates at 255.
    """

    node: int
    speed: float
    accel: float
    stamp: int
    hops: int

    MESSAGE: ClassVar[str] = "V2VLeader"

    def signals(self) -> dict[str, Any]:
        return {
            **_v2v_signals(self.speed, self.accel, self.stamp),
            "Hops": self.hops,
        }

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> V2VLeader:
        return cls(node, s["Speed"], s["Accel"], s["Stamp"], s["Hops"])


@dataclass(frozen=True, slots=True)
class V2VDistance:
    """``node``'s distance error to the leader ``E_i = (gap_i - d_0) + E_{i-1}`` [m] (positive:
    further behind the leader than its place ``i d_0``), computed at ``stamp`` (wire ms).

    In :class:`V2VDistanceRx` ``node`` is the receiver. As a V2V speed, a non-finite distance
    error is refused at encoding (``ValueError``: nothing to send); as an acceleration, an
    out-of-range one saturates at -32.768 or 32.767 m (the receiving controller clamps it to
    ``cooperative.max_distance_error`` anyway).
    """

    node: int
    distance_error: float
    stamp: int

    MESSAGE: ClassVar[str] = "V2VDistance"

    def signals(self) -> dict[str, Any]:
        if not math.isfinite(self.distance_error):
            raise ValueError(f"V2V distance error must be finite, got {self.distance_error!r}")
        return {"DistanceError": self.distance_error, "Stamp": self.stamp % STAMP_MODULUS}

    @classmethod
    def from_signals(cls, node: int, s: dict[str, Any]) -> V2VDistance:
        return cls(node, s["DistanceError"], s["Stamp"])


class V2VStateRx(V2VState):
    """The predecessor's :class:`V2VState`, delivered by node ``node``'s radio."""

    __slots__ = ()

    MESSAGE = "V2VStateRx"
    LAYOUT_OF: ClassVar[str] = "V2VState"


class V2VLeaderRx(V2VLeader):
    """The predecessor's :class:`V2VLeader`, delivered by node ``node``'s radio."""

    __slots__ = ()

    MESSAGE = "V2VLeaderRx"
    LAYOUT_OF: ClassVar[str] = "V2VLeader"


class V2VDistanceRx(V2VDistance):
    """The predecessor's :class:`V2VDistance`, delivered by node ``node``'s radio."""

    __slots__ = ()

    MESSAGE = "V2VDistanceRx"
    LAYOUT_OF: ClassVar[str] = "V2VDistance"


Frame = (
    FrontRange
    | RearRange
    | Speed
    | Command
    | ControllerStatus
    | Heartbeat
    | PlantSync
    | V2VState
    | V2VLeader
    | V2VDistance
)
FRAME_TYPES: tuple[type, ...] = (
    FrontRange,
    RearRange,
    Speed,
    Command,
    ControllerStatus,
    Heartbeat,
    PlantSync,
    V2VState,
    V2VLeader,
    V2VStateRx,
    V2VLeaderRx,
    V2VDistance,
    V2VDistanceRx,
)


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8(arbitration_id: int, data: bytes | bytearray, checksum_byte: int) -> int:
    """CRC-8/SAE-J1850 over the identifier (4 bytes, little-endian) and data except the checksum."""
    crc = 0xFF
    for shift in (0, 8, 16, 24):
        crc = _CRC8[crc ^ ((arbitration_id >> shift) & 0xFF)]
    for index, byte in enumerate(data):
        if index != checksum_byte:
            crc = _CRC8[crc ^ byte]
    return crc ^ 0xFF


def _node_bits(db: Any, message: Any) -> int:
    """Width of the node id field of ``message`` (DBC attribute ``NodeIdBits``)."""
    attributes = message.dbc.attributes if message.dbc else {}
    if "NodeIdBits" in attributes:
        return int(attributes["NodeIdBits"].value)
    return int(db.dbc.attribute_definitions["NodeIdBits"].default_value)


@dataclass(frozen=True)
class _Binding:
    cls: type
    message: Any  # cantools Message
    node_bits: int
    checksum_byte: int
    limits: tuple[tuple[str, float, float], ...]  # (signal, minimum, maximum)

    def invalidate_unrepresentable(self, signals: dict[str, Any]) -> None:
        """A reading outside its DBC range is sent as no reading (Valid = 0), not clamped."""
        if not signals.get("Valid"):
            return
        for name, low, high in self.limits:
            if name != "Valid" and not low <= signals[name] <= high:
                signals["Valid"] = 0
                return

    def saturate(self, signals: dict[str, Any]) -> None:
        """Clamp every signal into its DBC range (NaN goes to the minimum), in place."""
        for name, low, high in self.limits:
            value = signals[name]
            if not value <= high:
                signals[name] = low if value != value else high
            elif value < low:
                signals[name] = low


class Codec:
    """Encode state objects to frames and decode frames to state objects, checking integrity.

    One instance per node or plant: it owns the transmit counters (one per identifier) and the
    receive counter state. ``errors`` counts rejected frames by reason (``unknown``, ``length``,
    ``checksum``, ``repeated``, ``sequence``, ``value``); ``lost`` counts frames inferred missing
    from counter jumps. A counter that moves by 1..``max_counter_jump`` is accepted; 0 is a
    repeat; anything else is a stale or reordered frame: rejected, and the receiver resynchronises
    on it so that a restarted sender is accepted again from its next frame.
    """

    def __init__(self, dbc: str | Path | None = None, *, max_counter_jump: int = 7) -> None:
        if not 1 <= max_counter_jump <= 14:
            raise ValueError("max_counter_jump must be in 1..14")
        self.path = Path(dbc) if dbc is not None else DEFAULT_DBC
        self.db = cantools.database.load_file(str(self.path))
        self.max_counter_jump = max_counter_jump
        self.errors: collections.Counter[str] = collections.Counter()
        self.lost = 0
        self._bindings: dict[type, _Binding] = {}
        self._by_id: dict[tuple[int, bool], tuple[_Binding, int]] = {}
        self._tx: dict[int, int] = {}
        self._rx: dict[int, int] = {}
        for cls in FRAME_TYPES:
            binding = self._bind(cls)
            self._bindings[cls] = binding
            base = binding.message.frame_id
            nodes = range(1, MAX_NODE + 1) if binding.node_bits else (0,)
            extended = binding.message.is_extended_frame
            for node in nodes:
                self._by_id[base + node, extended] = (binding, node)

    def _bind(self, cls: type) -> _Binding:
        message = self.db.get_message_by_name(cls.MESSAGE)
        where = f"{self.path}: {message.name}"
        counter = message.get_signal_by_name("Counter")
        checksum = message.get_signal_by_name("Checksum")
        if message.length != 8:
            raise ValueError(f"{where}: must be a frame of 8 bytes")
        if counter.length != 4 or checksum.length != 8 or checksum.start % 8:
            raise ValueError(f"{where}: needs a 4-bit Counter and a byte-aligned 8-bit Checksum")
        node_bits = _node_bits(self.db, message)
        if message.frame_id & ((1 << node_bits) - 1):
            raise ValueError(f"{where}: base identifier has node id bits set")
        if (1 << node_bits) - 1 < (MAX_NODE if node_bits else 0):
            raise ValueError(f"{where}: {node_bits} node id bits cannot hold node {MAX_NODE}")
        layout_of = getattr(cls, "LAYOUT_OF", None)
        if layout_of is not None and _layout(message) != _layout(
            self.db.get_message_by_name(layout_of)
        ):
            raise ValueError(f"{where}: signals must be those of {layout_of}")
        limits = tuple(
            (sig.name, sig.minimum, sig.maximum)
            for sig in message.signals
            if sig.name not in ("Counter", "Checksum")
        )
        return _Binding(cls, message, node_bits, checksum.start // 8, limits)

    # --- identifiers ---------------------------------------------------------------------------
    def arbitration_id(self, cls: type, node: int) -> int:
        """Identifier of message ``cls`` for ``node``."""
        binding = self._bindings[cls]
        if binding.node_bits and not 1 <= node <= MAX_NODE:
            raise ValueError(f"node id must be in 1..{MAX_NODE}, got {node}")
        return binding.message.frame_id + (node if binding.node_bits else 0)

    def acceptance_filter(self, cls: type, node: int) -> dict[str, Any]:
        """The python-can / SocketCAN filter that accepts exactly message ``cls`` of ``node``."""
        extended = self._bindings[cls].message.is_extended_frame
        return {
            "can_id": self.arbitration_id(cls, node),
            "can_mask": 0x1FFFFFFF if extended else 0x7FF,
            "extended": extended,
        }

    # --- transmit ------------------------------------------------------------------------------

    def encode(self, frame: Frame, timestamp: float = 0.0) -> can.Message:
        """The CAN message of ``frame`` with the next rolling counter and its checksum."""
        binding = self._bindings[type(frame)]
        arbitration_id = self.arbitration_id(type(frame), frame.node)
        counter = self._tx.get(arbitration_id, 0)
        self._tx[arbitration_id] = (counter + 1) & 0xF
        signals = frame.signals()
        binding.invalidate_unrepresentable(signals)
        binding.saturate(signals)
        signals["Counter"] = counter
        signals["Checksum"] = 0
        data = bytearray(binding.message.encode(signals, scaling=True, strict=False))
        data[binding.checksum_byte] = crc8(arbitration_id, data, binding.checksum_byte)
        return can.Message(
            arbitration_id=arbitration_id,
            data=data,
            is_extended_id=binding.message.is_extended_frame,
            timestamp=timestamp,
        )

    # --- receive -------------------------------------------------------------------------------
    def decode(self, msg: can.Message) -> Frame | None:
        """The state object of ``msg``, or None (counted in ``errors``) if it must be ignored."""
        entry = (
            None
            if msg.is_remote_frame or msg.is_error_frame
            else self._by_id.get((msg.arbitration_id, msg.is_extended_id))
        )
        if entry is None:
            self.errors["unknown"] += 1
            return None
        binding, node = entry
        data = msg.data
        if len(data) != 8 or msg.dlc != 8:
            self.errors["length"] += 1
            return None
        if data[binding.checksum_byte] != crc8(msg.arbitration_id, data, binding.checksum_byte):
            self.errors["checksum"] += 1
            return None
        signals = binding.message.decode(bytes(data), decode_choices=False, scaling=True)
        if not self._counter_ok(msg.arbitration_id, signals["Counter"]):
            return None
        try:
            frame = binding.cls.from_signals(node, signals)
        except ValueError:  # an enum value the DBC reserves
            self.errors["value"] += 1
            return None
        if isinstance(frame, Command) and not math.isfinite(frame.value):
            self.errors["value"] += 1
            return None
        return frame

    def _counter_ok(self, arbitration_id: int, counter: int) -> bool:
        last = self._rx.get(arbitration_id)
        self._rx[arbitration_id] = counter
        if last is None:
            return True
        delta = (counter - last) & 0xF
        if delta == 0:
            self.errors["repeated"] += 1
            return False
        if delta > self.max_counter_jump:
            self.errors["sequence"] += 1
            return False
        self.lost += delta - 1
        return True

    def forget(self, cls: type, node: int) -> None:
        """Drop the receive counter state of one sender (it restarted, or timed out)."""
        self._rx.pop(self.arbitration_id(cls, node), None)

    @property
    def rejected(self) -> int:
        """Total frames rejected so far."""
        return sum(self.errors.values())


def _layout(message: Any) -> list[tuple[Any, ...]]:
    return [
        (s.name, s.start, s.length, s.is_signed, s.scale, s.offset, s.minimum, s.maximum, s.unit)
        for s in message.signals
    ]


def markdown_table(db: Any) -> str:
    """The DBC's messages and signals as a Markdown table (for the README)."""
    lines = [
        "| Message | Id (node i) | Sender | Signal | Bits | Type | Scale | Range | Unit |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for message in sorted(db.messages, key=lambda m: m.frame_id):
        width = 8 if message.is_extended_frame else 3
        ident = f"0x{message.frame_id:0{width}X}" + (" + i" if _node_bits(db, message) else "")
        for n, sig in enumerate(message.signals):
            kind = "float" if sig.is_float else ("int" if sig.is_signed else "uint")
            head = (message.name, ident, ", ".join(message.senders)) if n == 0 else ("", "", "")
            lines.append(
                f"| {' | '.join(head)} | {sig.name} | {sig.start}..{sig.start + sig.length - 1} "
                f"| {kind}{sig.length} | {sig.scale:g} | {sig.minimum:.10g} .. {sig.maximum:.10g} "
                f"| {sig.unit or ''} |"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table(Codec().db))
