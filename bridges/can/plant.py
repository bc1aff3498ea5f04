"""The software plant on the bus: leader + N followers (:mod:`ppc_embedded.sim.models`), CAN I/O.

Each plant tick k (period ``1 / rate_hz``):

1. measure: front gaps with the configured :class:`~ppc_embedded.sim.models.RangeSensor`, rear
   gaps (BD) with a second, independent one, speeds exactly; range frames go out every
   ``round(rate_hz / sensor.rate_hz)`` ticks (their own rate), speed frames every tick;
2. send ``FrontRange``/``RearRange``/``Speed`` of every vehicle, then ``PlantSync(k)``;
3. lock-step: wait until every node has sent its ``Command`` with ``Tick = k`` (a node silent for
   ``wait_timeout`` wall seconds is marked absent and not waited for until it speaks again);
   real time: take whatever commands have arrived;
4. actuators: hold each vehicle's last command for ``command_timeout`` (default
   ``guards.input_timeout``), then apply ``guards.safe_command`` (what a drive-by-wire ECU does
   when its controller goes silent); integrate one tick (RK4, zero-order hold).

In lock-step (``--lockstep``) the plant time is ``k / rate_hz`` and nothing depends on the wall
clock except the absent-node timeout, so runs are deterministic and faster than real time. In real
time the ticks follow a :class:`~bridges.runtime.Ticker`.

Faults (:class:`Faults`) are injected here, seeded and in plant time, so that they are the same
in both clocks: frame loss, transport delay, a sensor that goes silent for a while, and garbage
frames (bad checksum, wrong length, replayed counter, unknown identifier).

V2V (configs with a ``cooperative:`` section): the plant is every vehicle's V2V radio and the air
between them, with the channel of :mod:`ppc_embedded.sim.v2v` (``simulation.v2v``: beacon rate,
latency and jitter, i.i.d. or bursty loss, clock offsets, radio range, hop delay, outage; or the
``--v2v-*`` options), through its per-message :class:`~ppc_embedded.sim.v2v.Radio`, so a bus
run and a simulation share one channel model. A node sends its ``V2VState`` (and ``V2VLeader``,
``V2VDistance``) every tick; its radio keeps the newest of each and broadcasts them at the
node's beacon times (10 Hz by default, each vehicle with its own phase). The plant emulates the
leader's radio too (vehicle 0: its speed, backward-difference acceleration, the tick's stamp).
At a beacon of vehicle j:

* its state (with its distance error, with ``cooperative.leader_distance_weight``; the
  leader's is 0) goes to follower j+1 as ``V2VStateRx`` (+ ``V2VDistanceRx``);
* its leader state goes as ``V2VLeaderRx`` to follower j+1 (in the same message as the state)
  and to every follower whose relay j is (:meth:`Radio.relays
  <ppc_embedded.sim.v2v.Radio.relays>`: the leader for every follower within ``range``, else
  the foremost vehicle in range): the leader's own with Hops 0, a node's ``V2VLeader`` with the
  Hops it carries (its own hop count). A node may so get two leader states in a tick; its
  :class:`~bridges.can.v2v.V2VLink` keeps the newer.

Each message to each receiver is delivered after its latency (at the first tick at or after its
arrival, the next tick at the earliest, before that tick's sync) or lost by its link's loss
draw; the stamps are shifted by the clock offsets of sender and receiver (the receiver's node
reads them against its own clock); nothing is delivered during the outage ``lost_after <= t <
restored_at``. A node's frames reach the radio after the node's tick, so they go out at least
one tick older than the simulator's (the stamps say so).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from bridges.can.bus import add_bus_arguments, bus_kwargs, open_buses
from bridges.can.codec import (
    STAMP_MODULUS,
    Codec,
    Command,
    ControllerStatus,
    FrontRange,
    Mode,
    PlantSync,
    RearRange,
    Speed,
    V2VDistance,
    V2VDistanceRx,
    V2VLeader,
    V2VLeaderRx,
    V2VState,
    V2VStateRx,
    stamp_ms,
)
from bridges.can.recording import BusRecorder, StateRecorder
from bridges.runtime import Shutdown, Ticker
from ppc_embedded import PlatoonConfig, load_config
from ppc_embedded.sim.models import RangeSensor, build_plant
from ppc_embedded.sim.scenario import SimulationSpec, simulation_spec
from ppc_embedded.sim.v2v import (
    PlantRadio,
    Radio,
    V2VSpec,
    add_v2v_arguments,
    v2v_from_args,
    v2v_spec,
)

__all__ = ["CanPlant", "Dropout", "Faults", "add_arguments", "run", "v2v_from_args"]

log = logging.getLogger(__name__)

GARBAGE_KINDS = ("checksum", "length", "replay", "unknown")
V2VRx = V2VStateRx | V2VLeaderRx | V2VDistanceRx
V2VTx = V2VState | V2VLeader | V2VDistance


@dataclass(frozen=True)
class Dropout:
    """Follower ``vehicle``'s front range sensor sends nothing during [start, start + duration)."""

    vehicle: int
    start: float
    duration: float

    @classmethod
    def parse(cls, text: str) -> Dropout:
        """``"I:START:DURATION"`` (seconds of plant time)."""
        try:
            vehicle, start, duration = text.split(":")
            return cls(int(vehicle), float(start), float(duration))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected VEHICLE:START:DURATION, got {text!r}"
            ) from None

    def active(self, vehicle: int, t: float) -> bool:
        return vehicle == self.vehicle and self.start <= t < self.start + self.duration


@dataclass(frozen=True)
class Faults:
    """What goes wrong on the bus; all random draws come from the plant's seeded generator."""

    frame_loss: float = 0.0  #: probability that a sensor or command frame is lost
    sensor_delay: float = 0.0  #: transport delay [s] of the range readings
    command_delay: float = 0.0  #: transport delay [s] of the commands
    dropouts: tuple[Dropout, ...] = ()
    garbage: float = 0.0  #: probability per tick of one garbage frame
    seed: int = 7

    def __post_init__(self) -> None:
        if not (0.0 <= self.frame_loss < 1.0 and 0.0 <= self.garbage <= 1.0):
            raise ValueError("frame_loss must be in [0, 1) and garbage in [0, 1]")
        for delay in (self.sensor_delay, self.command_delay):
            if not (math.isfinite(delay) and delay >= 0.0):
                raise ValueError(f"delays must be finite and >= 0, got {delay!r}")


@dataclass
class PlantCounters:
    """What the plant saw; all counts since start."""

    commands: int = 0  #: commands applied
    late: int = 0  #: lock-step commands for another tick than the one awaited
    missing: collections.Counter[int] = field(default_factory=collections.Counter)
    dropped: int = 0  #: frames dropped by the frame-loss fault
    garbage: collections.Counter[str] = field(default_factory=collections.Counter)
    mode_mismatch: int = 0  #: commands whose Mode is not the config's mode (ignored)
    tx_errors: int = 0
    v2v_delivered: int = 0  #: V2V frames delivered to a node by its emulated radio
    v2v_lost: int = 0  #: V2V frames lost (loss or outage)


class CanPlant:
    """Simulated leader and followers exchanging frames with the nodes on ``buses``.

    ``buses``: one shared bus, or one per vehicle (index i-1 for follower i). The caller opens
    and closes them; :meth:`close` flushes the recordings. ``v2v``: the V2V channel (default
    the config's ``simulation.v2v``; see the module docstring); ``platoon_clock``: the clock of
    the V2V stamps (default plant time; real-time runs against nodes on other clocks pass a
    synchronised wall clock).
    """

    def __init__(
        self,
        config: PlatoonConfig,
        buses: Sequence[can.BusABC],
        *,
        lockstep: bool = True,
        spec: SimulationSpec | None = None,
        seed: int | None = None,
        faults: Faults | None = None,
        codec: Codec | None = None,
        bus_log: str | Path | None = None,
        states_csv: str | Path | None = None,
        record_every: int = 1,
        command_timeout: float | None = None,
        wait_timeout: float = 0.5,
        v2v: V2VSpec | None = None,
        platoon_clock: Callable[[], float] | None = None,
    ) -> None:
        n = config.vehicles
        if len(buses) not in (1, n):
            raise ValueError(f"give one shared bus or {n} buses, got {len(buses)}")
        self.config = config
        self.buses = list(buses)
        self.lockstep = lockstep
        self.spec = spec or simulation_spec(config)
        self.world, self.front_sensor = build_plant(config, self.spec, seed)
        seed_value = self.spec.seed if seed is None else seed
        self.rear_sensor = RangeSensor(self.spec.sensor, np.random.default_rng(seed_value + 1))
        self.faults = faults or Faults()
        self.rng = np.random.default_rng(self.faults.seed)
        self.codec = codec or Codec()
        self.dt = 1.0 / config.rate_hz
        self.tick = 0
        self.counters = PlantCounters()
        rate = self.spec.sensor.rate_hz
        self.sensor_every = 1 if rate is None else max(1, round(config.rate_hz / rate))
        self.sensor_delay_ticks = round(self.faults.sensor_delay * config.rate_hz)
        self.command_delay_ticks = round(self.faults.command_delay * config.rate_hz)
        self.command_timeout = (
            config.guards.input_timeout if command_timeout is None else command_timeout
        )
        self.wait_timeout = wait_timeout
        self.mode = Mode.of(config.mode)
        self.bidirectional = config.architecture == "bd"
        self.dynamic = config.mode == "dynamic"
        self.substeps = self.spec.substeps
        # actuators: last command and the plant time it arrived
        self.command = np.full(n, config.guards.safe_command)
        self.command_t = np.full(n, -math.inf)
        self.applied = np.full(n, config.guards.safe_command)
        self.flags = np.full(n, -1.0)
        self.margin = np.full(n, math.nan)
        self.state = np.full(n, -1.0)
        self.absent: set[int] = set()
        self._readings: collections.deque[tuple[np.ndarray, np.ndarray]] = collections.deque()
        self._delayed: collections.deque[tuple[int, int, float]] = collections.deque()
        self._last_sent: dict[int, can.Message] = {}
        self._bus_of = [self.buses[0]] * n if len(self.buses) == 1 else self.buses
        self.bus_recorder = BusRecorder(bus_log) if bus_log else None
        self.state_recorder = StateRecorder(states_csv, n) if states_csv else None
        self.record_every = max(1, record_every)
        self.cooperative = config.cooperation is not None
        self.v2v = v2v_spec(config) if v2v is None else v2v
        self.platoon_clock = platoon_clock
        self.radio = Radio(self.v2v, n, np.random.default_rng(self.faults.seed + 1))
        # each node's newest V2V frame of each kind since its last beacon, the messages in flight
        self.air = PlantRadio(self.radio, self.dt)
        cooperation = config.cooperation
        self.distance = cooperation is not None and cooperation.leader_distance_weight > 0.0
        self._leader_speed = math.nan

    @property
    def t(self) -> float:
        """Plant time [s] of the current tick."""
        return self.tick * self.dt

    # --- one tick ------------------------------------------------------------------------------
    def step(self) -> None:
        """Run plant tick k: publish sensors and sync, collect commands, integrate."""
        k, t = self.tick, self.t
        self._publish_sensors(k, t)
        if self.cooperative:
            self._deliver_v2v(t)
        self._send_all(self.codec.encode(PlantSync(k, self.lockstep), t))
        if self.faults.garbage and self.rng.random() < self.faults.garbage:
            self._send_garbage(t)
        if self.lockstep:
            self._await_commands(k, t)
        else:
            self._drain(t)
        if self.cooperative:  # with the frames the nodes sent in this tick
            self._beacons(t)
            self.counters.v2v_delivered = self.air.delivered
            self.counters.v2v_lost = self.air.lost
        self._apply_delayed(k, t)
        stale = t - self.command_t > self.command_timeout
        self.applied = np.where(stale, self.config.guards.safe_command, self.command)
        if self.state_recorder is not None and k % self.record_every == 0:
            w = self.world
            self.state_recorder.record(
                t, w.p, w.v, self.applied, self.flags, self.margin, self.state
            )
        self.world.advance(self.dt, self.applied, self.substeps)
        self.tick = k + 1

    def _publish_sensors(self, k: int, t: float) -> None:
        gaps = self.world.gaps
        if k % self.sensor_every == 0:
            self._readings.append(
                (self.front_sensor.measure(t, gaps), self.rear_sensor.measure(t, gaps))
            )
        speeds = self.world.v[1:]
        readings = self._readings
        due = len(readings) > self.sensor_delay_ticks // self.sensor_every
        front = rear = None
        if due and k % self.sensor_every == 0:
            front, rear = readings.popleft()
        n = self.config.vehicles
        for i in range(1, n + 1):
            if front is not None:
                if not any(d.active(i, t) for d in self.faults.dropouts):
                    self._send_sensor(FrontRange(i, _finite(front[i - 1])), i, t)
                if self.bidirectional and i < n:
                    self._send_sensor(RearRange(i, _finite(rear[i])), i, t)
            if self.dynamic:
                self._send_sensor(Speed(i, float(speeds[i - 1])), i, t)

    def _deliver_v2v(self, t: float) -> None:
        """The V2V messages due now, each to its receiver's bus (none during an outage)."""
        air = self.air
        for sender, receiver, message in air.arrivals(t):
            shift = round(1000.0 * air.stamp_shift(sender, receiver))  # into its clock [ms]
            for frame in message:
                if shift:
                    frame = dataclasses.replace(frame, stamp=(frame.stamp + shift) % STAMP_MODULUS)
                self._send(self._bus_of[receiver - 1], self.codec.encode(frame, t), t)

    def _beacons(self, t: float) -> None:
        """The beacons due now: the leader's (this tick's state) and the nodes' (their
        newest frames, sent in this tick)."""
        speed = float(self.world.v[0])
        accel = 0.0 if math.isnan(self._leader_speed) else (speed - self._leader_speed) / self.dt
        self._leader_speed = speed
        due = self.air.due(t)
        if not due:
            return
        stamp = stamp_ms(t if self.platoon_clock is None else self.platoon_clock())
        relays = self.radio.relays(self.world.p)
        for sender in due:
            if sender == 0:  # the leader's radio: its state is its leader state, Hops 0
                own: dict[type, V2VTx] = {
                    V2VState: V2VState(0, speed, accel, stamp),
                    V2VLeader: V2VLeader(0, speed, accel, stamp, 0),
                }
                if self.distance:
                    own[V2VDistance] = V2VDistance(0, 0.0, stamp)  # at its place
            else:
                own = self.air.take(sender)
            self._beacon(t, sender, own, np.flatnonzero(relays == sender) + 1)

    def _beacon(self, t: float, sender: int, frames: dict, relayed) -> None:
        """Vehicle ``sender``'s beacon: its state (and distance error) to its follower, its
        leader state to the followers it relays to (``relayed``), each message on its link."""
        messages: dict[int, list[V2VRx]] = {}
        receiver = sender + 1
        if receiver <= self.config.vehicles:
            state, distance = frames.get(V2VState), frames.get(V2VDistance)
            message: list[V2VRx] = []
            if state is not None:
                message.append(V2VStateRx(receiver, state.speed, state.accel, state.stamp))
            if distance is not None and self.distance:
                message.append(V2VDistanceRx(receiver, distance.distance_error, distance.stamp))
            if message:
                messages[receiver] = message
        leader = frames.get(V2VLeader)
        if leader is not None:  # to its follower (in its state's message) and those it relays to
            for i in sorted({*relayed.tolist(), receiver} - {self.config.vehicles + 1}):
                rx = V2VLeaderRx(i, leader.speed, leader.accel, leader.stamp, leader.hops)
                messages.setdefault(i, []).append(rx)
        for i, message in messages.items():
            self.air.send(t, sender, i, message)

    def _forward_v2v(self, frame: V2VTx) -> None:
        """Node j's V2V frame, received now: into its radio, which sends it at its beacon."""
        if 1 <= frame.node <= self.config.vehicles:
            self.air.hold(frame.node, type(frame), frame)

    def _send_sensor(self, frame: FrontRange | RearRange | Speed, vehicle: int, t: float) -> None:
        msg = self.codec.encode(frame, t)
        if self.faults.frame_loss and self.rng.random() < self.faults.frame_loss:
            self.counters.dropped += 1
            return
        self._last_sent[vehicle] = msg
        self._send(self._bus_of[vehicle - 1], msg, t)

    def _send_all(self, msg: can.Message) -> None:
        for bus in self.buses:
            self._send(bus, msg, msg.timestamp)

    def _send(self, bus: can.BusABC, msg: can.Message, t: float) -> None:
        try:
            bus.send(msg)
        except can.CanError as exc:
            self.counters.tx_errors += 1
            if self.counters.tx_errors == 1:
                log.warning("plant: send failed: %s", exc)
            return
        if self.bus_recorder is not None:
            self.bus_recorder(msg, t)

    def _send_garbage(self, t: float) -> None:
        """One malformed frame addressed to a random node, which must count and ignore it."""
        vehicle = int(self.rng.integers(1, self.config.vehicles + 1))
        kind = GARBAGE_KINDS[int(self.rng.integers(len(GARBAGE_KINDS)))]
        last = self._last_sent.get(vehicle)
        if last is None:
            return
        data = bytearray(last.data)
        arbitration_id = last.arbitration_id
        if kind == "checksum":
            data[int(self.rng.integers(0, 7))] ^= 1 << int(self.rng.integers(8))
        elif kind == "length":
            data = data[: int(self.rng.integers(0, 8))]
        elif kind == "unknown":
            arbitration_id = 0x1FFFFFF0 + int(self.rng.integers(0, 16))
            data = bytearray(self.rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
        # "replay": the last genuine frame again, same counter
        msg = can.Message(
            arbitration_id=arbitration_id, data=data, is_extended_id=last.is_extended_id
        )
        self.counters.garbage[kind] += 1
        self._send(self._bus_of[vehicle - 1], msg, t)

    # --- commands ------------------------------------------------------------------------------
    def _await_commands(self, k: int, t: float) -> None:
        """Lock-step: read until every present node's command of tick k is in, or it times out."""
        n = self.config.vehicles
        pending = set(range(1, n + 1)) - self.absent
        deadline = time.monotonic() + self.wait_timeout
        for index, bus in enumerate(self.buses):
            waiting = pending if len(self.buses) == 1 else pending & {index + 1}
            while waiting:
                msg = bus.recv(max(0.0, deadline - time.monotonic()))
                if msg is None:
                    break
                vehicle = self._handle(msg, t, k)
                waiting.discard(vehicle)
                pending.discard(vehicle)
        for vehicle in pending:
            self.counters.missing[vehicle] += 1
            self.absent.add(vehicle)
            log.warning(
                "plant: no command from node %d for tick %d: not waiting for it", vehicle, k
            )
        self._drain(t, k)

    def _drain(self, t: float, k: int | None = None) -> None:
        """Read whatever is queued on every bus without waiting."""
        for bus in self.buses:
            while (msg := bus.recv(0.0)) is not None:
                self._handle(msg, t, k)

    def _handle(self, msg: can.Message, t: float, k: int | None) -> int:
        """Decode one received frame; the node whose command of tick k it is (lock-step), or 0."""
        if self.bus_recorder is not None:
            self.bus_recorder(msg, t)
        frame = self.codec.decode(msg)
        if isinstance(frame, ControllerStatus):
            i = frame.node - 1
            if 0 <= i < self.config.vehicles:
                self.flags[i] = frame.flags
                self.margin[i] = frame.funnel_margin
                self.state[i] = int(frame.state)
            return 0
        if type(frame) in (V2VState, V2VLeader, V2VDistance):
            if self.cooperative:
                self._forward_v2v(frame)
            return 0
        if not isinstance(frame, Command) or frame.node > self.config.vehicles:
            return 0
        if frame.mode != self.mode:
            self.counters.mode_mismatch += 1
            return 0
        self.absent.discard(frame.node)
        if k is not None and frame.tick != k & 0xFFFF:
            self.counters.late += 1
            return 0
        if self.faults.frame_loss and self.rng.random() < self.faults.frame_loss:
            self.counters.dropped += 1
        else:
            self._delayed.append((self.tick + self.command_delay_ticks, frame.node, frame.value))
        return frame.node

    def _apply_delayed(self, k: int, t: float) -> None:
        delayed = self._delayed
        while delayed and delayed[0][0] <= k:
            _, node, value = delayed.popleft()
            self.command[node - 1] = value
            self.command_t[node - 1] = t
            self.counters.commands += 1

    # --- running -------------------------------------------------------------------------------
    def run(self, duration: float, shutdown: Shutdown | None = None) -> None:
        """Tick until plant time ``duration`` (or shutdown); real time paces with a Ticker."""
        ticks = math.ceil(duration * self.config.rate_hz - 1e-9)
        ticker = None if self.lockstep else Ticker(self.config.rate_hz)
        while self.tick < ticks and not (shutdown and shutdown.requested):
            if ticker is not None:
                ticker.wait()
            self.step()
        if ticker is not None and ticker.overruns:
            log.warning("plant: %d tick deadlines missed", ticker.overruns)

    def close(self) -> None:
        """Flush and close the recordings (the buses belong to the caller)."""
        for recorder in (self.bus_recorder, self.state_recorder):
            if recorder is not None:
                recorder.close()


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="platoon YAML (with simulation section)")
    add_bus_arguments(parser, per_vehicle=True)
    parser.add_argument(
        "--duration", type=float, default=None, help="s (default simulation.duration)"
    )
    parser.add_argument("--seed", type=int, default=None, help="overrides simulation.seed")
    parser.add_argument("--record", default=None, help="bus recording: FILE.blf, .asc or .log")
    parser.add_argument("--states", default=None, help="true states CSV")
    parser.add_argument("--record-every", type=int, default=1, help="ticks per CSV row")
    parser.add_argument(
        "--wait-timeout",
        type=float,
        default=2.0,
        help="lock-step: wall seconds to wait for a node's command before treating it as absent",
    )
    parser.add_argument("--start-delay", type=float, default=1.0, help="s to let nodes come up")
    faults = parser.add_argument_group("fault injection")
    faults.add_argument("--frame-loss", type=float, default=0.0, help="probability per frame")
    faults.add_argument("--sensor-delay", type=float, default=0.0, help="range frames [s]")
    faults.add_argument("--command-delay", type=float, default=0.0, help="commands [s]")
    faults.add_argument(
        "--dropout",
        type=Dropout.parse,
        action="append",
        default=[],
        metavar="I:START:DURATION",
        help="follower I's front sensor is silent from START for DURATION s (repeatable)",
    )
    faults.add_argument("--garbage", type=float, default=0.0, help="garbage frames per tick")
    add_v2v_arguments(
        parser.add_argument_group(
            "V2V channel (configs with cooperative:; default simulation.v2v of the config)"
        )
    )


def run(args: argparse.Namespace) -> int:
    """``ppc plant can``: simulate the platoon on the bus for ``--duration`` seconds."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    config = load_config(args.config)
    spec = simulation_spec(config)
    faults = Faults(
        args.frame_loss, args.sensor_delay, args.command_delay, tuple(args.dropout), args.garbage
    )
    shutdown = Shutdown()
    shutdown.install_signals()
    buses = open_buses(args.interface, args.channel, config.vehicles, **bus_kwargs(args))
    for bus in buses:
        shutdown.on_close(bus.shutdown)
    plant = CanPlant(
        config,
        buses,
        lockstep=args.lockstep,
        spec=spec,
        seed=args.seed,
        faults=faults,
        codec=Codec(args.dbc),
        bus_log=args.record,
        states_csv=args.states,
        record_every=args.record_every,
        wait_timeout=args.wait_timeout,
        v2v=v2v_from_args(config, args),
        platoon_clock=None if args.lockstep else time.time,
    )
    shutdown.on_close(plant.close)
    duration = spec.duration if args.duration is None else args.duration
    started = time.monotonic()
    try:
        if not shutdown.wait(args.start_delay):
            plant.run(duration, shutdown)
    finally:
        shutdown.close()
    c = plant.counters
    log.info(
        "plant: %d ticks (%.3g s plant time) in %.3g s wall; %d commands, %d late, missing %s, "
        "%d dropped, garbage %s, %d frames rejected, V2V %d delivered %d lost",
        plant.tick,
        plant.t,
        time.monotonic() - started,
        c.commands,
        c.late,
        dict(c.missing),
        c.dropped,
        dict(c.garbage),
        plant.codec.rejected,
        c.v2v_delivered,
        c.v2v_lost,
    )
    return 0
