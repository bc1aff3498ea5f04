"""``ppc plant mavlink``: the platoon of the paper's robot experiment behind emulated autopilots.

One emulated autopilot per follower (:class:`~bridges.mavlink.autopilot.RoverAutopilot`, or
:class:`~bridges.mavlink.autopilot.Px4Autopilot` with ``autopilot="px4"``), each with its own
system id and UDP port on 127.0.0.1 (``udpin``: it answers whoever talks to it). The physics
is :mod:`ppc_embedded.sim.models` through ``build_plant`` / ``Plant.advance``: the scripted
leader, the followers' speed response of ``simulation.vehicle`` (first or second order, dead
time, acceleration limits, ArduPilot's stop controller; ``reverse: false`` is left to the
nodes, whose ``--no-reverse`` it stands for) and the ``RangeSensor`` of ``simulation.sensor``,
one for the front and one for the rear of every rover; the autopilots only turn set-points
into speed targets.
Each rover streams HEARTBEAT (1 Hz), ATTITUDE, LOCAL_POSITION_NED and DISTANCE_SENSOR (front:
orientation 0, rear: ``rear_orientation``) at the rates the node asks for and the autopilot
grants (the stock 1 Hz until then), keeping each stream's phase.

With ``v2v`` it also plays the platoon's shared radio: a node's V2V state
(``protocol.V2V_MESSAGE``) is routed unchanged to every other rover's link, as ArduPilot's
MAVLink routing forwards a broadcast, and the leader's own state is broadcast every step from
system id ``sysid_base + N``. With ``cooperative.leader_distance_weight`` > 0 the nodes'
distance errors (``protocol.DISTANCE_MESSAGE``) are routed the same way and the leader
broadcasts its own, 0, beside its state (same stamp). ``--csv`` writes the true states in the
run-file layout.

The road channel (``v2v_channel``: the config's ``simulation.v2v``, or ``--v2v-*``; without
either every message is routed at once, as above) puts the radio of
:mod:`ppc_embedded.sim.v2v` between the rovers (:class:`~ppc_embedded.sim.v2v.PlantRadio`, as
the CAN plant): each rover's radio keeps the newest state (and distance error) its node sent
since its last beacon and broadcasts them at its beacon times (vehicle j = rover j, 0 = the
leader, whose message is its state of that step); each other rover receives a beacon after its
latency or loses it, drawn per link (state and distance error together), its ``time_usec``
shifted by the clock offsets (re-packed, and re-signed with the platoon key, when non-zero);
nothing is delivered during the outage. The nodes take the leader's state from the leader's
own broadcast, so the leader's beacon reaches the rovers within ``range`` of it only and
``hop_delay`` is unused.

Clocks:

* ``realtime``: one step per control period on absolute deadlines (:class:`bridges.runtime.Ticker`),
  serving the sockets while it waits;
* ``lockstep``: step k ends with SYSTEM_TIME(time_boot_ms = k / rate) to every rover, the sync;
  a node ticks on it and answers with a set-point stamped with the same time_boot_ms; the plant
  integrates step k only when every attached rover has answered (or ``lockstep_timeout`` s of
  wall time passed). The run is then as fast as the computers allow and independent of load.

The leader stands still until every rover has been armed in GUIDED (PX4: OFFBOARD) for
``leader_delay`` s (the nodes learn of it from the next 1 Hz heartbeat and engage), then starts
its profile.
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.autopilot import Px4Autopilot, RoverAutopilot, RoverParams
from bridges.mavlink.background import Background
from bridges.mavlink.link import Link, wait_any
from bridges.mavlink.protocol import (
    DISTANCE_MESSAGE,
    UNKNOWN_DISTANCE,
    V2V_MESSAGE,
    add_signing_arguments,
    check_lockstep_rate,
    distance_message,
    parse_orientation,
    signing_key_from,
    v2v_message,
)
from bridges.runtime import Shutdown, Ticker
from ppc_embedded.config import ConfigError, PlatoonConfig, load_config
from ppc_embedded.sim.layout import column_names
from ppc_embedded.sim.models import Leader, RangeSensor, build_plant
from ppc_embedded.sim.scenario import simulation_spec
from ppc_embedded.sim.v2v import (
    PlantRadio,
    Radio,
    V2VSpec,
    add_v2v_arguments,
    v2v_from_args,
    v2v_spec,
)

__all__ = ["MavlinkRoverPlant", "add_arguments", "restamp", "run", "v2v_channel"]

log = logging.getLogger(__name__)
LOOPBACK = "127.0.0.1"
HEARTBEAT_PERIOD = 1.0  # s
CLOCKS = ("lockstep", "realtime")
AUTOPILOTS: dict[str, type[RoverAutopilot]] = {"ardupilot": RoverAutopilot, "px4": Px4Autopilot}


def restamp(msg: mavlink.MAVLink_message, shift_us: int, mav: mavlink.MAVLink) -> bytes:
    """A V2V message with ``time_usec + shift_us`` (at least 0), packed (and signed, if ``mav``
    signs) by ``mav``, which should have the message's source ids; ``msg`` is left as it is."""
    moved = copy.copy(msg)
    moved.time_usec = max(0, msg.time_usec + shift_us)
    return bytes(moved.pack(mav))


class _HeldLeader:
    """The configured leader profile, started when the plant says so (stands still before)."""

    def __init__(self, profile: Leader) -> None:
        self.profile = profile
        self.start: float | None = None

    def speed(self, t: float) -> float:
        return 0.0 if self.start is None or t < self.start else self.profile.speed(t - self.start)


@dataclass
class _Rover:
    index: int  # follower i = 1..N
    link: Link
    autopilot: RoverAutopilot
    attached: bool = False  # a peer has sent us a valid message
    down_until: float = -math.inf  # simulated link loss: no rx/tx before this plant time
    next_due: dict[int, tuple[float, float]] = field(default_factory=dict)  # id: (period, t)


class MavlinkRoverPlant(Background):
    """N emulated Rover autopilots on loopback UDP around one simulated platoon."""

    def __init__(
        self,
        config: PlatoonConfig,
        *,
        ports: Sequence[int] | None = None,
        sysid_base: int = 1,
        clock: str = "lockstep",
        params: RoverParams | None = None,
        autopilot: str = "ardupilot",
        rear_orientation: int = mavlink.MAV_SENSOR_ROTATION_YAW_180,
        signing_key: bytes | None = None,
        seed: int | None = None,
        substeps: int | None = None,
        lockstep_timeout: float = 1.0,
        leader_delay: float = 2.0,
        v2v: bool = False,
        v2v_channel: V2VSpec | None = None,
        on_step: Callable[[MavlinkRoverPlant], None] | None = None,
    ) -> None:
        if config.mode != "kinematic":
            raise ConfigError(f"{config.source}: the MAVLink plant emulates kinematic rovers")
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
        if autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {sorted(AUTOPILOTS)}, got {autopilot!r}")
        if clock == "lockstep":
            check_lockstep_rate(config)
        n = config.vehicles
        ports = list(ports) if ports is not None else [0] * n
        if len(ports) != n:
            raise ValueError(f"need {n} ports (one per rover), got {len(ports)}")
        if not 1 <= sysid_base <= 255 - n:
            raise ValueError(f"sysid_base must leave room for {n + 1} system ids in 1..255")
        spec = simulation_spec(config)
        # the emulated rover backs up when told to: never reversing is the node's part
        # (--no-reverse, what simulation.vehicle.reverse: false stands for in the simulator)
        spec = dataclasses.replace(spec, vehicle=dataclasses.replace(spec.vehicle, reverse=True))
        sensor = spec.sensor
        if not math.isfinite(sensor.max_range):
            raise ConfigError(
                f"{config.source}: simulation.sensor.max_range must be set (DISTANCE_SENSOR "
                "reports max_distance)"
            )
        super().__init__()
        self._thread_name = "mavlink-plant"
        self.config = config
        self.clock = clock
        self.dt = 1.0 / config.rate_hz
        self.substeps = substeps or spec.substeps
        self.lockstep_timeout = lockstep_timeout
        self.leader_delay = leader_delay
        self._ready_since: float | None = None
        self.on_step = on_step
        self.v2v = v2v
        self.leader_sysid = sysid_base + n  #: the leader's V2V broadcasts come from this system
        self._signing_key = signing_key
        self._leader_mav = self._encoder(self.leader_sysid, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
        self._encoders = {
            (self.leader_sysid, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER): self._leader_mav
        }
        self.v2v_forwarded = 0  #: V2V frames routed between rovers
        if v2v and v2v_channel is None:
            v2v_channel = configured_channel(config)
        self.v2v_channel = v2v_channel if v2v else None  #: None: every message at once
        self.air: PlantRadio | None = None  #: the road channel's radios (with v2v_channel)
        if self.v2v_channel is not None:
            rng = np.random.default_rng((spec.seed if seed is None else seed) + 1)
            self.air = PlantRadio(Radio(self.v2v_channel, n, rng), self.dt)
        cooperation = config.cooperation
        #: the leader also broadcasts its distance error to itself, 0 (leader_distance > 0)
        self.leader_distance = v2v and cooperation is not None and cooperation.needs_distance
        self.rear_orientation = rear_orientation
        self.plant, self.front_sensor = build_plant(config, spec, seed)
        self.leader = _HeldLeader(self.plant.leader)
        self.plant.leader = self.leader
        self.plant.v[0] = 0.0
        self.rear_sensor = RangeSensor(sensor, np.random.default_rng(spec.seed + 7919))
        self.min_cm = round(sensor.min_range * 100)
        self.max_cm = min(round(sensor.max_range * 100), UNKNOWN_DISTANCE - 1)
        self.body_speed = np.zeros(n)  # the autopilots' targets this step
        self.step_count = 0
        self.lockstep_timeouts = 0
        self.rovers: list[_Rover] = []
        params = params or RoverParams(wp_speed=min(0.5, spec.vehicle.max_speed))
        try:
            for i, port in enumerate(ports, start=1):
                sysid = sysid_base + i - 1
                link = Link(
                    f"udpin:{LOOPBACK}:{port}",
                    source_system=sysid,
                    source_component=mavlink.MAV_COMP_ID_AUTOPILOT1,
                    signing_key=signing_key,
                )
                self.rovers.append(_Rover(i, link, AUTOPILOTS[autopilot](sysid, params)))
        except BaseException:
            self.close()
            raise

    # --- state for callers ---------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.plant.t

    @property
    def ports(self) -> list[int]:
        return [r.link.local_port for r in self.rovers]

    @property
    def urls(self) -> list[str]:
        """Connection strings a node uses to reach each rover."""
        return [f"udpout:{LOOPBACK}:{port}" for port in self.ports]

    @property
    def autopilots(self) -> list[RoverAutopilot]:
        return [r.autopilot for r in self.rovers]

    @property
    def leader_started(self) -> float | None:
        return self.leader.start

    @property
    def v2v_delivered(self) -> int:
        """V2V frames the road channel delivered (0 without one: see ``v2v_forwarded``)."""
        return 0 if self.air is None else self.air.delivered

    @property
    def v2v_lost(self) -> int:
        """V2V frames the road channel lost (link loss, outage, the receiver's radio down)."""
        return 0 if self.air is None else self.air.lost

    def blackout(self, i: int, duration: float) -> None:
        """Cut rover i's link both ways for ``duration`` s of plant time (radio loss)."""
        rover = self.rovers[i - 1]
        rover.down_until = self.t + duration

    # --- sockets -------------------------------------------------------------------------------
    def _serve(self, timeout: float) -> None:
        """Handle all input now, waiting up to ``timeout`` s for the first of it."""
        if timeout > 0:
            wait_any([r.link for r in self.rovers], timeout)
        t = self.t
        for rover in self.rovers:
            for msg in rover.link.receive():
                if t < rover.down_until:
                    continue
                rover.attached = True
                if self.v2v and msg.get_type() in (V2V_MESSAGE, DISTANCE_MESSAGE):
                    if self.air is None:
                        self._route(rover, msg.get_msgbuf())
                    else:  # into the rover's radio, for its next beacon
                        self.air.hold(rover.index, msg.get_type(), msg)
                    continue
                for reply in rover.autopilot.handle(msg, t):
                    rover.link.send(reply)

    def _route(self, source: _Rover | None, frame: bytes) -> None:
        """ArduPilot's routing over the platoon's shared radio: a broadcast reaches every other
        rover's link unchanged (rovers whose radio is down miss it)."""
        for rover in self.rovers:
            if rover is not source and self.t >= rover.down_until:
                rover.link.forward(frame)
                self.v2v_forwarded += 1

    def _encoder(self, sysid: int, compid: int) -> mavlink.MAVLink:
        """A packer with the source ids ``sysid``/``compid``, signing with the platoon's key."""
        mav, key = mavlink.MAVLink(None, sysid, compid), self._signing_key
        if key is not None:
            signing = mav.signing
            signing.secret_key, signing.sign_outgoing, signing.link_id = key, True, 0
            signing.timestamp = int((time.time() - 1420070400) * 100000)  # MAVLink 2 epoch
        return mav

    def _beacons(self, air: PlantRadio) -> None:
        """The beacons due now, each rover's newest V2V frames (the leader's: this step's) to
        every other rover, the leader's to those within its range, one link draw each."""
        t = self.t
        due = air.due(t)
        if not due:
            return
        relays = air.radio.relays(self.plant.p)
        for sender in due:
            message = list(air.take(sender).values())
            if not message:
                continue
            for rover in self.rovers:
                i = rover.index
                if i != sender and (sender != 0 or relays[i - 1] == 0):
                    air.send(t, sender, i, message)

    def _deliver(self, air: PlantRadio) -> None:
        """The V2V frames due now, to their receivers' links (stamps in the receiver's clock)."""
        t = self.t

        def reachable(i: int) -> bool:
            return t >= self.rovers[i - 1].down_until

        for sender, receiver, message in air.arrivals(t, reachable):
            shift = round(1e6 * air.stamp_shift(sender, receiver))  # [us]
            link = self.rovers[receiver - 1].link
            for msg in message:
                link.forward(self._restamped(msg, shift))
                self.v2v_forwarded += 1

    def _restamped(self, msg: mavlink.MAVLink_message, shift_us: int) -> bytes:
        """``msg`` as on the wire, unchanged when ``shift_us`` is 0, else :func:`restamp`-ed
        with a packer of its source ids."""
        if not shift_us:
            return bytes(msg.get_msgbuf())
        ids = msg.get_srcSystem(), msg.get_srcComponent()
        if ids not in self._encoders:
            self._encoders[ids] = self._encoder(*ids)
        return restamp(msg, shift_us, self._encoders[ids])

    def _serve_until(self, duration: float) -> None:
        end = time.monotonic() + duration
        while not self._stop.is_set():
            remaining = end - time.monotonic()
            self._serve(max(0.0, remaining))
            if remaining <= 0:
                return

    def _emit(self, lockstep: bool) -> None:
        """Send what is due at the current plant time: streams, heartbeats, the sync."""
        t = self.t
        ms = round(t * 1000)
        gaps = self.plant.gaps
        rear_true = np.append(gaps[1:], math.inf)
        front = self.front_sensor.measure(t, gaps)
        rear = self.rear_sensor.measure(t, rear_true)
        if self.air is not None:
            self._deliver(self.air)
        if self.v2v:  # the leader's own broadcast, every step (its radio's, at its beacons)
            speed = float(self.plant.v[0])
            accel = (speed - self.leader.speed(t - self.dt)) / self.dt if t > 0 else 0.0
            stamp = t if lockstep else time.time()  # lock-step: plant time; else Unix time
            stamp_us = round(stamp * 1e6)
            messages = [v2v_message(stamp_us, float(self.plant.p[0]), speed, accel)]
            if self.leader_distance:
                messages.append(distance_message(stamp_us, 0.0))
            for msg in messages:
                frame = msg.pack(self._leader_mav)  # also msg's wire bytes, which the radio sends
                if self.air is None:
                    self._route(None, frame)
                else:
                    self.air.hold(0, msg.get_type(), msg)
        for rover in self.rovers:
            if t < rover.down_until:
                continue
            i, ap = rover.index, rover.autopilot
            heading = ap.heading
            forward = (front[i - 1], gaps[i - 1], rear[i - 1], rear_true[i - 1])
            if math.cos(heading) < 0:  # sensors are body-fixed: turned around, they swap
                forward = forward[2:] + forward[:2]
            messages = ap.poll(t)  # start-up events (STATUSTEXT), a heartbeat on a mode change
            if self._due(rover, mavlink.MAVLINK_MSG_ID_HEARTBEAT, HEARTBEAT_PERIOD) or (
                ap.mode_changed
            ):
                ap.mode_changed = False
                messages.append(self._heartbeat(ap))
            if self._due(rover, mavlink.MAVLINK_MSG_ID_ATTITUDE):
                messages.append(
                    mavlink.MAVLink_attitude_message(ms, 0.0, 0.0, heading, 0.0, 0.0, 0.0)
                )
            if self._due(rover, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                p, v = float(self.plant.p[i]), float(self.plant.v[i])
                messages.append(
                    mavlink.MAVLink_local_position_ned_message(ms, p, 0.0, 0.0, v, 0.0, 0.0)
                )
            if self._due(rover, mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR):
                messages.append(
                    self._distance(ms, 0, mavlink.MAV_SENSOR_ROTATION_NONE, *forward[:2])
                )
                messages.append(self._distance(ms, 1, self.rear_orientation, *forward[2:]))
            if lockstep:
                messages.append(mavlink.MAVLink_system_time_message(0, ms))
            for msg in messages:
                rover.link.send(msg)

    def _due(self, rover: _Rover, msg_id: int, period: float | None = None) -> bool:
        """True when the stream is due now; keeps its phase, so 50 ms on 20 ms steps averages
        20 Hz (a new interval starts a new phase at once)."""
        period = rover.autopilot.intervals[msg_id] if period is None else period
        t = self.t
        last_period, due = rover.next_due.get(msg_id, (period, t))
        if last_period != period:
            due = t
        if t < due - 1e-9 or not math.isfinite(period):
            rover.next_due[msg_id] = (period, due)
            return False
        rover.next_due[msg_id] = (period, max(due + period, t))
        return True

    @staticmethod
    def _heartbeat(ap: RoverAutopilot) -> mavlink.MAVLink_heartbeat_message:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.guided:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GROUND_ROVER,
            ap.autopilot_type,
            base,
            ap.custom_mode,
            ap.system_status,
            3,
        )

    def _distance(
        self, ms: int, sensor_id: int, orientation: int, measured: float, true_gap: float
    ) -> mavlink.MAVLink_distance_sensor_message:
        """DISTANCE_SENSOR in cm; a NaN reading is sent as what the sensor would report."""
        if math.isfinite(measured):
            cm = round(measured * 100)
        elif math.isfinite(true_gap) and self.min_cm <= true_gap * 100 <= self.max_cm:
            cm = UNKNOWN_DISTANCE  # a dropout: no reading
        else:  # out of range: the reading is outside [min, max]_distance
            cm = UNKNOWN_DISTANCE - 1 if not math.isfinite(true_gap) else round(true_gap * 100)
        cm = max(0, min(UNKNOWN_DISTANCE, cm))
        return mavlink.MAVLink_distance_sensor_message(
            ms,
            self.min_cm,
            self.max_cm,
            cm,
            mavlink.MAV_DISTANCE_SENSOR_INFRARED,
            sensor_id,
            orientation,
            0,
        )

    # --- stepping ------------------------------------------------------------------------------
    def _wait_for_answers(self) -> None:
        """Lock-step: serve until every attached, connected rover answered this step's sync."""
        ms = round(self.t * 1000)
        deadline = time.monotonic() + self.lockstep_timeout
        while not self._stop.is_set():
            waiting = [
                r
                for r in self.rovers
                if r.attached and self.t >= r.down_until and r.autopilot.last_setpoint_ms < ms
            ]
            if not waiting:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.lockstep_timeouts += 1
                log.warning(
                    "t=%.2f: no set-point from rover(s) %s within %.1f s; stepping on",
                    self.t,
                    [r.index for r in waiting],
                    self.lockstep_timeout,
                )
                return
            self._serve(min(remaining, 0.05))

    def _advance(self, dt: float) -> None:
        t = self.t
        if self.air is not None:  # with the frames the nodes sent in this step
            self._beacons(self.air)
        if self.leader.start is None:
            ready = all(r.autopilot.armed and r.autopilot.guided for r in self.rovers)
            if not ready:
                self._ready_since = None
            elif self._ready_since is None:
                self._ready_since = t
            if ready and t - self._ready_since >= self.leader_delay - 1e-9:
                self.leader.start = t
                log.info("t=%.2f: every rover armed in GUIDED, the leader starts", t)
        for k, rover in enumerate(self.rovers):
            self.body_speed[k] = rover.autopilot.update(t, dt)
        headings = np.array([r.autopilot.heading for r in self.rovers])
        self.plant.advance(dt, self.body_speed * np.cos(headings), self.substeps)
        self.step_count += 1
        if self.on_step is not None:
            self.on_step(self)

    def wait_attached(self, timeout: float | None = None) -> bool:
        """Serve until every rover has a peer (lock-step needs them all before step 0)."""
        end = math.inf if timeout is None else time.monotonic() + timeout
        next_heartbeat = time.monotonic()
        while not self._stop.is_set() and time.monotonic() < end:
            if all(r.attached for r in self.rovers):
                return True
            if time.monotonic() >= next_heartbeat:  # 1 Hz wall time: the plant clock is halted
                next_heartbeat += HEARTBEAT_PERIOD
                for rover in self.rovers:
                    rover.link.send(self._heartbeat(rover.autopilot))
            self._serve(0.05)
        return all(r.attached for r in self.rovers)

    def run(self, duration: float | None = None) -> None:
        """Run until ``duration`` s of plant time have passed or :meth:`stop` is called."""
        end = math.inf if duration is None else self.t + duration
        if self.clock == "lockstep":
            if not self.wait_attached():
                return
            while not self._stop.is_set() and self.t < end - 1e-9:
                self._serve(0.0)
                self._emit(lockstep=True)
                self._wait_for_answers()
                self._advance(self.dt)
            return
        ticker = Ticker(self.config.rate_hz, sleep=self._serve_until)
        last = ticker.wait()
        while not self._stop.is_set() and self.t < end - 1e-9:
            self._emit(lockstep=False)
            k = ticker.wait()
            self._advance((k - last) * self.dt)
            last = k

    def close(self) -> None:
        for rover in self.rovers:
            rover.link.close()


# --- CLI -----------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "Simulated ArduPilot Rover autopilots (one per follower) on loopback UDP."
    parser.add_argument("--config", required=True, help="platoon YAML with a simulation: section")
    parser.add_argument(
        "--port-base",
        type=int,
        default=14560,
        help="rover i listens on udpin:127.0.0.1:PORT_BASE+i-1 (0: any free port each)",
    )
    parser.add_argument("--sysid-base", type=int, default=1, help="rover i has system id BASE+i-1")
    parser.add_argument("--clock", choices=CLOCKS, default="realtime")
    parser.add_argument("--duration", type=float, default=None, help="plant seconds, then exit")
    parser.add_argument("--seed", type=int, default=None, help="override simulation.seed")
    parser.add_argument("--wp-speed", type=float, default=0.5, help="WP_SPEED [m/s]")
    parser.add_argument("--autopilot", choices=sorted(AUTOPILOTS), default="ardupilot")
    defaults = RoverParams()
    parser.add_argument(
        "--init-time",
        type=float,
        default=defaults.init_time,
        help="s of INITIALISING after boot: arming refused ('Arm: System not initialised'), a mode "
        "asked for then is accepted and undone ('Flight mode change failed', then MANUAL)",
    )
    parser.add_argument(
        "--mode-switch-delay",
        type=float,
        default=defaults.mode_switch_delay,
        help="s after the initialisation: the RC mode switch sets MANUAL once (inf: no RC)",
    )
    parser.add_argument(
        "--position-time",
        type=float,
        default=defaults.position_time,
        help="s after boot before the EKF has a position: arming and armed GUIDED refused before "
        "(SITL: at once with fast-start.parm, about 41 s with EKF3)",
    )
    parser.add_argument(
        "--min-interval",
        type=float,
        default=defaults.min_interval,
        help="fastest stream interval [s] SET_MESSAGE_INTERVAL accepts (faster: DENIED)",
    )
    parser.add_argument(
        "--rear-orientation",
        default="YAW_180",
        help="MAV_SENSOR_ORIENTATION of the rear rangefinder (ArduPilot: YAW_180 = 4)",
    )
    parser.add_argument("--lockstep-timeout", type=float, default=1.0, help="wall s per step")
    parser.add_argument(
        "--leader-delay",
        type=float,
        default=2.0,
        help="s the rovers must be armed in GUIDED before the leader starts",
    )
    parser.add_argument(
        "--v2v",
        action="store_true",
        help="route V2V messages between the rovers and broadcast the leader's state (system id "
        "SYSID_BASE + N; with cooperative.leader_distance_weight also its distance error, 0)",
    )
    add_v2v_arguments(
        parser.add_argument_group(
            "road V2V channel (with --v2v; default simulation.v2v of the config, if any, else "
            "every message routed at once)"
        )
    )
    add_signing_arguments(parser)
    parser.add_argument("--csv", help="write the true states in the run-file layout (ppc plot)")


class _CsvLog:
    """``--csv``: the run-file layout of ``ppc simulate`` (:mod:`ppc_embedded.sim.runfile`), so
    ``ppc plot`` reads it: true ``p``, ``v`` (index 0 = leader), ``gap`` at the end of each
    step, ``u`` the along-track speed target the autopilots applied over that step, ``flags``
    -1 (the plant does not see the controllers' status)."""

    def __init__(self, path: str, n: int) -> None:
        self.file = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed in close)
        self.writer = csv.writer(self.file)
        self.writer.writerow(column_names(n))
        self.unknown_flags = ["-1"] * n

    def __call__(self, plant: MavlinkRoverPlant) -> None:
        p = plant.plant
        headings = np.array([ap.heading for ap in plant.autopilots])
        applied = plant.body_speed * np.cos(headings)
        values = (*p.p, *p.v, *p.gaps, *applied)
        self.writer.writerow([f"{p.t:.4f}", *(f"{x:.5f}" for x in values), *self.unknown_flags])

    def close(self) -> None:
        self.file.close()


def configured_channel(config: PlatoonConfig) -> V2VSpec | None:
    """The road channel of the config's ``simulation.v2v``; None (every message at once) if it
    has none."""
    return v2v_spec(config) if "v2v" in (config.raw.get("simulation") or {}) else None


def v2v_channel(config: PlatoonConfig, args: argparse.Namespace) -> V2VSpec | None:
    """The road channel of ``simulation.v2v`` with the ``--v2v-*`` options on top; None (every
    message at once) when neither is given."""
    given = any(getattr(args, name) is not None for name in vars(args) if name.startswith("v2v_"))
    return v2v_from_args(config, args) if given else configured_channel(config)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    config = load_config(args.config)
    n = config.vehicles
    ports = [0] * n if args.port_base == 0 else [args.port_base + i for i in range(n)]
    shutdown = Shutdown()
    shutdown.install_signals()
    sink = _CsvLog(args.csv, n) if args.csv else None
    if sink is not None:
        shutdown.on_close(sink.close)
    try:
        params = RoverParams(
            wp_speed=args.wp_speed,
            init_time=args.init_time,
            mode_switch_delay=args.mode_switch_delay,
            position_time=args.position_time,
            min_interval=args.min_interval,
        )
        rear = parse_orientation(args.rear_orientation)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    plant = MavlinkRoverPlant(
        config,
        ports=ports,
        sysid_base=args.sysid_base,
        clock=args.clock,
        params=params,
        autopilot=args.autopilot,
        rear_orientation=rear,
        signing_key=signing_key_from(args),
        seed=args.seed,
        lockstep_timeout=args.lockstep_timeout,
        leader_delay=args.leader_delay,
        v2v=args.v2v,
        v2v_channel=v2v_channel(config, args),
        on_step=sink,
    )
    shutdown.on_close(plant.stop)
    for i, (ap, url) in enumerate(zip(plant.autopilots, plant.urls, strict=True), start=1):
        print(f"rover {i}: sysid {ap.sysid}, node --vehicle {i} --url {url}", flush=True)
    if args.v2v:
        print(f"leader: V2V from sysid {plant.leader_sysid}", flush=True)
        channel = plant.v2v_channel
        log.info("V2V: %s", "every message at once" if channel is None else channel.summary)
    plant.start(args.duration)
    try:
        while plant.running and not shutdown.wait(0.2):
            pass
    finally:
        shutdown.close()
    if args.v2v:
        log.info(
            "plant: %d steps; V2V %d frames forwarded, %d delivered %d lost by the channel",
            plant.step_count,
            plant.v2v_forwarded,
            plant.v2v_delivered,
            plant.v2v_lost,
        )
    return 0
