"""``ppc node mavlink``'s command line: the arguments, the
:class:`~bridges.mavlink.node.NodeOptions` they make, and the process (start-up check, signals,
systemd notify, real-time set-up, then the node's two threads of :mod:`bridges.mavlink.node`)."""

from __future__ import annotations

import argparse
import logging

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.node import CLOCKS, MavlinkNode, NodeOptions
from bridges.mavlink.protocol import (
    BODY_FRAMES,
    add_signing_arguments,
    parse_mode,
    parse_orientation,
    signing_key_from,
)
from bridges.mavlink.runlog import NodeRunCsv
from bridges.runtime import Shutdown, add_check_arguments, startup_check
from bridges.service import NodeService, add_realtime_arguments, apply_realtime
from ppc_embedded import load_config
from ppc_embedded.config import ConfigError

__all__ = ["add_arguments", "options_from", "run"]

log = logging.getLogger("bridges.mavlink.node")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "PPC controller of one follower on a MAVLink rover (ArduPilot or PX4)."
    parser.add_argument("--config", required=True, help="platoon YAML (mode: kinematic)")
    parser.add_argument("--vehicle", type=int, required=True, help="follower index i = 1..N")
    add_check_arguments(parser)
    add_realtime_arguments(parser)
    parser.add_argument(
        "--url",
        required=True,
        help="pymavlink connection: udpout:127.0.0.1:14560, udp:0.0.0.0:14550, tcp:HOST:5760, "
        "/dev/ttyAMA0 (with --baud)",
    )
    parser.add_argument("--baud", type=int, default=115200, help="serial baud rate")
    parser.add_argument("--clock", choices=CLOCKS, default="realtime")
    parser.add_argument("--target-system", type=int, help="autopilot sysid (default: first seen)")
    parser.add_argument("--source-system", type=int, default=1, help="our sysid")
    parser.add_argument(
        "--source-component", type=int, default=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    )
    parser.add_argument(
        "--rear-orientation",
        default="YAW_180",
        help="MAV_SENSOR_ORIENTATION of the rear rangefinder: YAW_180 (4, ArduPilot's usual) "
        "or PITCH_180 (12, the MAVLink text)",
    )
    parser.add_argument(
        "--arm", action="store_true", help="arm the vehicle once, at start (never otherwise)"
    )
    parser.add_argument(
        "--set-mode",
        help="switch to this mode once, at start: GUIDED (ArduPilot) or OFFBOARD (PX4)",
    )
    parser.add_argument(
        "--failsafe-hold",
        action="store_true",
        help="after a fault's zero velocity, switch to HOLD",
    )
    parser.add_argument("--heartbeat-timeout", type=float, default=1.5, help="s")
    parser.add_argument(
        "--arm-deadline",
        type=float,
        default=120.0,
        help="s to keep retrying --arm (with back-off) before giving up",
    )
    parser.add_argument(
        "--mode-deadline",
        type=float,
        default=120.0,
        help="s to keep retrying --set-mode (with back-off) before giving up",
    )
    parser.add_argument(
        "--no-reverse",
        action="store_true",
        help="never command v < 0 (yaw_rate stays ignored; for rovers that must not back up)",
    )
    parser.add_argument(
        "--stop-speed",
        type=float,
        default=0.1,
        help="with --no-reverse, send 0 for v_d below this [m/s] (ArduPilot's ATC_STOP_SPEED: "
        "a small positive target can make its speed controller back up while it brakes)",
    )
    parser.add_argument("--frame", choices=sorted(BODY_FRAMES), default="body_ned")
    parser.add_argument(
        "--v2v-broadcast",
        action="store_true",
        help="send this vehicle's state (LOCAL_POSITION_NED_COV) every tick, for the others "
        "(with cooperative.leader_distance_weight also its distance error, DEBUG_VECT PPC_DIST)",
    )
    parser.add_argument("--v2v-leader", type=int, help="system id of the leader's V2V state")
    parser.add_argument(
        "--v2v-predecessor",
        type=int,
        help="system id of the predecessor's V2V state (follower 1: the leader's)",
    )
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument(
        "--csv", help="write one row per tick, in the run-file layout of ppc simulate (numpy)"
    )
    parser.add_argument(
        "--tlog", help="record every MAVLink message received and sent (telemetry log, .tlog)"
    )
    add_signing_arguments(parser)


def options_from(args: argparse.Namespace) -> NodeOptions:
    try:
        return NodeOptions(
            vehicle=args.vehicle,
            url=args.url,
            baud=args.baud,
            clock=args.clock,
            target_system=args.target_system,
            source_system=args.source_system,
            source_component=args.source_component,
            rear_orientation=parse_orientation(args.rear_orientation),
            arm=args.arm,
            set_mode=None if args.set_mode is None else parse_mode(args.set_mode),
            failsafe_hold=args.failsafe_hold,
            heartbeat_timeout=args.heartbeat_timeout,
            arm_deadline=args.arm_deadline,
            mode_deadline=args.mode_deadline,
            reversing=not args.no_reverse,
            stop_speed=args.stop_speed,
            frame=BODY_FRAMES[args.frame],
            signing_key=signing_key_from(args),
            v2v_broadcast=args.v2v_broadcast,
            v2v_leader=args.v2v_leader,
            v2v_predecessor=args.v2v_predecessor,
            tlog=args.tlog,
        )
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    config = load_config(args.config)
    try:
        config.controller(args.vehicle)
    except IndexError as exc:
        raise ConfigError(f"--vehicle: {exc}") from None
    if not startup_check(config, args.check, args.check_simulate, log):
        return 3
    shutdown = Shutdown()
    shutdown.install_signals()
    recorder = None
    if args.csv:
        recorder = NodeRunCsv(args.csv, config, args.vehicle)
        shutdown.on_close(recorder.close)
    service = NodeService.from_environ(config.rate_hz)
    node = MavlinkNode(config, options_from(args), on_tick=recorder, service=service)
    shutdown.on_close(node.stop)
    shutdown.on_close(service.stopping)  # runs first: STOPPING=1, then the last zero set-point
    apply_realtime(args.realtime, args.cpu, log)  # before node.start(): its threads inherit it
    node.start(args.duration)
    service.ready(f"vehicle {args.vehicle} on {args.url}")
    try:
        while node.running and not shutdown.wait(0.2):
            pass
    finally:
        shutdown.close()
    return 0
