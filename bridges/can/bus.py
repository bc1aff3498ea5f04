"""Opening python-can buses the same way for the node, the plant, the tests and the benchmark.

``udp_multicast`` (python-can's cross-process software bus) is forced to stay on this machine:
the IPv4 TTL / IPv6 hop limit is 0, so the kernel delivers the datagrams to local members of the
group only and never transmits them on a network, and the sending interface is the loopback one.
"""

from __future__ import annotations

import argparse
import ipaddress
import socket
import struct
from typing import Any

import can

__all__ = ["DEFAULT_MULTICAST_GROUP", "add_bus_arguments", "open_bus", "open_buses"]

DEFAULT_MULTICAST_GROUP = "239.74.163.2"  # IPv4 organisation-local scope; TTL 0 keeps it local


def _pin_to_loopback(bus: Any) -> None:
    """Send via, and also join the group on, the loopback interface (IPv4 127.0.0.1, IPv6 lo)."""
    multicast = bus._multicast  # python-can keeps the socket private
    sock: socket.socket = multicast._socket
    if multicast.ip_version == 4:
        loopback = socket.inet_aton("127.0.0.1")
        group = socket.inet_aton(multicast.group)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, group + loopback)
    else:
        index = struct.pack("@I", socket.if_nametoindex("lo"))
        group = socket.inet_pton(socket.AF_INET6, multicast.group)
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, index)
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP, group + index)


def open_bus(interface: str, channel: str, **kwargs: Any) -> can.BusABC:
    """A python-can bus; ``udp_multicast`` is confined to this machine (see module docstring)."""
    if interface == "udp_multicast":
        if not ipaddress.ip_address(channel).is_multicast:
            raise ValueError(f"udp_multicast needs a multicast group as channel, got {channel!r}")
        kwargs["hop_limit"] = 0
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
        try:
            _pin_to_loopback(bus)
        except BaseException:
            bus.shutdown()
            raise
        return bus
    return can.Bus(interface=interface, channel=channel, **kwargs)


def open_buses(interface: str, channel: str, count: int, **kwargs: Any) -> list[can.BusABC]:
    """One bus, or ``count`` buses when ``channel`` contains ``{i}`` (formatted with i = 1..count).

    Buses opened before a failure are shut down again before the error propagates.
    """
    channels = [channel.format(i=i) for i in range(1, count + 1)] if "{i}" in channel else [channel]
    buses: list[can.BusABC] = []
    try:
        for name in channels:
            buses.append(open_bus(interface, name, **kwargs))
    except BaseException:
        for bus in buses:
            bus.shutdown()
        raise
    return buses


def add_bus_arguments(parser: argparse.ArgumentParser, *, per_vehicle: bool) -> None:
    """``--interface``, ``--channel``, ``--bitrate``, ``--dbc`` and ``--lockstep``."""
    parser.add_argument(
        "--interface",
        default="socketcan",
        help="python-can interface: socketcan, virtual, udp_multicast, pcan, ... "
        "(default socketcan)",
    )
    hint = (
        " A channel containing {i} opens one bus per vehicle (e.g. vcan{i})." if per_vehicle else ""
    )
    parser.add_argument(
        "--channel",
        default="can0",
        help="channel: can0, vcan0, a virtual bus name, or a multicast group such as "
        f"{DEFAULT_MULTICAST_GROUP} for udp_multicast.{hint}",
    )
    parser.add_argument("--bitrate", type=int, default=None, help="bit rate, where it applies")
    parser.add_argument(
        "--bus-arg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra python-can bus argument, e.g. port=43113 for udp_multicast (repeatable)",
    )
    parser.add_argument(
        "--dbc",
        default=None,
        help="CAN layout (default: $PPC_CAN_DBC, else the platoon.dbc shipped in the package)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="lock-step clock: tick k runs when the plant's PlantSync(k) arrives, t = k / rate_hz",
    )


def _value(text: str) -> Any:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def bus_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Extra ``open_bus`` arguments from the parsed command line (``--bitrate``, ``--bus-arg``)."""
    kwargs: dict[str, Any] = {} if args.bitrate is None else {"bitrate": args.bitrate}
    for item in args.bus_arg:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--bus-arg needs KEY=VALUE, got {item!r}")
        kwargs[key] = _value(value)
    return kwargs
