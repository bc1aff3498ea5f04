"""One follower's :class:`~ppc_embedded.VehicleController` on a python-can bus.

Receive: a python-can ``Notifier`` decodes ``FrontRange``/``RearRange``/``Speed`` frames of this
node (:mod:`bridges.can.codec` rejects and counts malformed ones) into a
:class:`~bridges.runtime.Freshness` stamped with the driver's clock.

Tick k (real time: absolute deadlines of the monotonic clock at ``rate_hz``; lock-step: when
``PlantSync(k)`` arrives, with t = k / rate_hz): inputs older than ``stale_after`` are passed to
the controller as ``None``; the controller holds the last valid value for ``guards.input_timeout``
and then outputs ``guards.safe_command`` with ``INPUT_TIMEOUT`` set, and recovers by itself when
inputs return. Before engaging, the measured gaps must satisfy Assumption A1 and eq. (pp_t_zero)
(:class:`bridges.supervisor.EngageGate`, the MAVLink node's rule); otherwise the node sends the
safe command, reports ``State = refused`` and logs why, once per kind of reason. Unlike the
MAVLink node it latches no fault (no operator frame in the DBC to clear it: see
:mod:`bridges.supervisor`). Every tick sends a ``Command``;
``ControllerStatus`` is sent at ``status_rate_hz`` with the OR of the flags and the minimum
funnel margin since the previous status frame (no event is lost to decimation); ``Heartbeat``
at 10 Hz.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from collections.abc import Callable
from typing import Any

import can

from bridges.can.bus import add_bus_arguments, bus_kwargs, open_bus
from bridges.can.codec import (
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
)
from bridges.can.v2v import V2VLink
from bridges.runtime import (
    Freshness,
    LockStepDriver,
    RealTimeDriver,
    Shutdown,
    add_check_arguments,
    startup_check,
)
from bridges.service import NodeService, add_realtime_arguments, apply_realtime
from bridges.supervisor import EngageGate
from ppc_embedded import PlatoonConfig, Status, load_config

__all__ = ["CanNode", "add_arguments", "run"]

log = logging.getLogger(__name__)

_SAFE = int(Status.INPUT_TIMEOUT | Status.NOT_ENGAGED)
HEARTBEAT_HZ = 10.0


class CanNode:
    """Runs follower ``vehicle``'s controller on ``bus`` (which the caller opens and closes).

    ``stale_after``: age [s] beyond which a received sample counts as missing (default half of
    ``guards.input_timeout``, so the safe command follows at most ``1.5 input_timeout`` after the
    last valid frame). ``status_rate_hz``: default ``min(rate_hz, 100)``. ``service``: told the
    end of every tick (watchdog, garbage collection; see :mod:`bridges.service`).
    """

    def __init__(
        self,
        config: PlatoonConfig,
        vehicle: int,
        bus: can.BusABC,
        *,
        lockstep: bool = False,
        codec: Codec | None = None,
        stale_after: float | None = None,
        status_rate_hz: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        service: NodeService | None = None,
    ) -> None:
        self.config = config
        self.service = service
        self.vehicle = vehicle
        self.bus = bus
        self.controller = config.controller(vehicle)
        self.codec = codec or Codec()
        self.mode = Mode.of(config.mode)
        self.lockstep = lockstep
        stale = config.guards.input_timeout / 2 if stale_after is None else stale_after
        names = ["front"]
        if self.controller.rear is not None:
            names.append("rear")
        if config.mode == "dynamic":
            names.append("speed")
        self.inputs = Freshness(dict.fromkeys(names, stale))
        rate = config.rate_hz
        self.status_every = max(1, round(rate / min(status_rate_hz or 100.0, rate)))
        self.heartbeat_every = max(1, round(rate / min(HEARTBEAT_HZ, rate)))
        self.driver: LockStepDriver | RealTimeDriver = (
            LockStepDriver(rate, self._tick)
            if lockstep
            else RealTimeDriver(rate, self._tick, clock=clock, name=f"ppc-node-{vehicle}")
        )
        self.state = NodeState.WAITING
        self.gate = EngageGate(config, vehicle, self._refusing)
        self.ticks = 0  #: ticks run
        self.tx_errors = 0  #: frames the bus failed to send
        self.callback_errors = 0  #: exceptions caught in the receive path (logged)
        self._flags_since_status = 0
        self._margin_since_status = math.inf
        self._sensor_ids = {
            self.codec.arbitration_id(cls, vehicle): key
            for cls, key in ((FrontRange, "front"), (RearRange, "rear"), (Speed, "speed"))
            if key in names
        }
        self._sync_id = self.codec.arbitration_id(PlantSync, 0)
        self._notifier: can.Notifier | None = None
        # V2V (predecessor and leader state via the radio); stamps in the plant's time under
        # lock-step, else in the platoon's synchronised wall clock
        self.v2v = V2VLink(
            self.codec, vehicle, self.controller, platoon_clock=None if lockstep else time.time
        )

    # --- life cycle ----------------------------------------------------------------------------
    def can_filters(self) -> list[dict[str, Any]]:
        """Acceptance filters for this node's frames (hardware filters on SocketCAN)."""
        codec, own = self.codec, self.inputs.timeouts
        sensors = ((FrontRange, "front"), (RearRange, "rear"), (Speed, "speed"))
        return [
            *(codec.acceptance_filter(cls, self.vehicle) for cls, key in sensors if key in own),
            codec.acceptance_filter(PlantSync, 0),
            *self.v2v.filters(),
        ]

    def start(self) -> None:
        """Install the bus filters, start receiving and ticking."""
        self.bus.set_filters(self.can_filters())
        self.driver.start()
        self._notifier = can.Notifier(self.bus, [self._on_message], timeout=0.1)

    def stop(self) -> None:
        """Stop ticking and receiving, then send one last safe command with State = stopped."""
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None
        try:
            self.driver.stop()
        finally:
            self.state = NodeState.STOPPED
            tick = self.ticks
            self._send(
                Command(self.vehicle, self.controller.safe_command, self.mode, tick, True, False)
            )
            self._send_status(tick)

    # --- receive -------------------------------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        try:
            if self.v2v.on_message(msg):
                return
            key = self._sensor_ids.get(msg.arbitration_id)
            if key is None and msg.arbitration_id != self._sync_id:
                return  # another node's frame on a shared bus without hardware filters
            frame = self.codec.decode(msg)
            if frame is None:
                return
            if isinstance(frame, PlantSync):
                if self.lockstep and frame.lockstep:
                    self.driver.sync(frame.tick)
                return
            value = frame.speed if isinstance(frame, Speed) else frame.range
            self.inputs.update(key, value, self.driver.now())
        except Exception:  # a bug must not kill the receive thread: log it, keep the guards
            self.callback_errors += 1
            log.exception("node %d: error handling %s", self.vehicle, msg)

    # --- tick ----------------------------------------------------------------------------------
    def _tick(self, k: int, t: float) -> None:
        now = self.driver.now()
        inputs = self.inputs
        front = inputs.get("front", now)
        rear = inputs.get("rear", now) if "rear" in inputs.timeouts else None
        speed = inputs.get("speed", now) if "speed" in inputs.timeouts else None
        controller = self.controller
        # V2V frames go out before the command; in kinematic mode the own speed is the last v_d
        for frame in self.v2v.tick(t, controller.output if speed is None else speed):
            self._send(frame)
        if not controller.engaged and not inputs.stale(now) and self._refuse(front, rear):
            output, flags, margin = controller.safe_command, int(Status.NOT_ENGAGED), 0.0
        else:
            output = controller.step(t, front, rear, speed)
            flags = controller.flags
            margin = controller.funnel_margin if controller.engaged else 0.0
            self.state = NodeState.ENGAGED if controller.engaged else NodeState.WAITING
        self.ticks = k + 1
        self._flags_since_status |= flags
        self._margin_since_status = min(self._margin_since_status, margin)
        self._send(
            Command(self.vehicle, output, self.mode, k, bool(flags & _SAFE), controller.engaged)
        )
        if k % self.status_every == 0:
            self._send_status(k)
        if k % self.heartbeat_every == 0:
            self._send(
                Heartbeat(
                    self.vehicle,
                    int(t),
                    self.codec.rejected,
                    getattr(self.driver, "overruns", 0),
                    self.state,
                )
            )
        if self.service is not None:
            self.service.tick(self.driver.lateness)

    @property
    def refusal(self) -> list[str]:
        """Why the node refused to engage at its last check (empty: it passed)."""
        return self.gate.problems

    def _refuse(self, front: float | None, rear: float | None) -> bool:
        """The engage gate on the measured gaps; True if it refuses (logged once per kind)."""
        refused = self.gate.problems
        if not self.gate.check(front, rear):
            self.state = NodeState.REFUSED
            return True
        if refused:
            log.info("node %d: Assumption A1 holds, engaging", self.vehicle)
        return False

    def _refusing(self, reason: str) -> None:
        log.warning("node %d refuses to engage: %s", self.vehicle, reason)

    def _send_status(self, k: int) -> None:
        margin = self._margin_since_status
        self._send(
            ControllerStatus(
                self.vehicle,
                self._flags_since_status,
                margin if math.isfinite(margin) else 0.0,
                k,
                self.state,
            )
        )
        self._flags_since_status = 0
        self._margin_since_status = math.inf

    def _send(self, frame: Any) -> None:
        try:
            self.bus.send(self.codec.encode(frame, time.time()))
        except can.CanError as exc:
            self.tx_errors += 1
            if self.tx_errors == 1 or self.tx_errors % 1000 == 0:
                log.warning(
                    "node %d: send failed (%d so far): %s", self.vehicle, self.tx_errors, exc
                )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="platoon YAML")
    parser.add_argument("--vehicle", type=int, required=True, help="follower index i (1..N)")
    add_bus_arguments(parser, per_vehicle=False)
    parser.add_argument(
        "--stale-after",
        type=float,
        default=None,
        help="age [s] after which a received sample counts as missing "
        "(default guards.input_timeout / 2)",
    )
    parser.add_argument("--status-rate", type=float, default=None, help="status frames [Hz]")
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (default: run)"
    )
    add_check_arguments(parser)
    add_realtime_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """``ppc node can``: run until SIGINT/SIGTERM (or ``--duration``)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    config = load_config(args.config)
    if not 1 <= args.vehicle <= config.vehicles:
        log.error("--vehicle must be in 1..%d", config.vehicles)
        return 2
    if not startup_check(config, args.check, args.check_simulate, log):
        return 3
    shutdown = Shutdown()
    shutdown.install_signals()
    bus = open_bus(args.interface, args.channel, **bus_kwargs(args))
    shutdown.on_close(bus.shutdown)
    service = NodeService.from_environ(config.rate_hz)
    node = CanNode(
        config,
        args.vehicle,
        bus,
        lockstep=args.lockstep,
        codec=Codec(args.dbc),
        stale_after=args.stale_after,
        status_rate_hz=args.status_rate,
        service=service,
    )
    apply_realtime(args.realtime, args.cpu, log)  # before node.start(): its threads inherit it
    node.start()
    shutdown.on_close(node.stop)
    shutdown.on_close(service.stopping)  # runs first: STOPPING=1, then the last safe command
    service.ready(f"vehicle {args.vehicle} on {args.interface}:{args.channel}")
    log.info(
        "node %d on %s:%s, %s clock at %g Hz",
        args.vehicle,
        args.interface,
        args.channel,
        "lock-step" if args.lockstep else "real-time",
        config.rate_hz,
    )
    deadline = math.inf if args.duration is None else time.monotonic() + args.duration
    try:
        # Wake up twice a second: a control loop that died (its exception is re-raised by
        # node.stop() in close()) ends the process instead of leaving the vehicle uncommanded.
        while not shutdown.wait(min(0.5, max(0.0, deadline - time.monotonic()))):
            if time.monotonic() >= deadline or not node.driver.running:
                break
    finally:
        shutdown.close()
    log.info(
        "node %d stopped after %d ticks: %d frames rejected %s, %d overruns",
        args.vehicle,
        node.ticks,
        node.codec.rejected,
        dict(node.codec.errors),
        getattr(node.driver, "overruns", 0),
    )
    return 0
