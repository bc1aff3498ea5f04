"""A node as a systemd service, in real time: sd_notify, watchdog, scheduling, GC, the unit file.

* :class:`Notifier`: the sd_notify protocol spoken directly (one datagram per message to the unix
  socket named by ``$NOTIFY_SOCKET``, ``@`` = Linux abstract namespace; see sd_notify(3)), so no
  libsystemd is needed. Without ``$NOTIFY_SOCKET`` it does nothing.
* :class:`NodeService`: what a node calls. :meth:`~NodeService.ready` after its bus is engaged
  (freezes the start-up objects out of the garbage collector, disables automatic collection and
  sends ``READY=1``), :meth:`~NodeService.tick` at the end of every tick (``WATCHDOG=1`` every
  half ``$WATCHDOG_USEC``, only if no tick since the previous ping started a whole period or more
  late, so systemd restarts a node whose loop stalls; a young-generation collection once enough
  objects were allocated, after the command went out), :meth:`~NodeService.stopping` at SIGTERM.
  No full collection ever runs while the node runs: with the GIL it would stall the tick (as in
  openpilot's control processes, which disable the collector and freeze it after start-up).
* :func:`add_realtime_arguments` / :func:`apply_realtime`: ``--realtime PRIO`` (SCHED_FIFO) and
  ``--cpu N`` (affinity) for the calling thread and every thread it starts later; not permitted
  -> one warning line, the node keeps running.
* ``ppc service can|mavlink NODE-OPTIONS``: prints (or ``--write``\\ s) a systemd unit for one node.
"""

from __future__ import annotations

import argparse
import errno
import gc
import logging
import math
import os
import re
import socket
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

__all__ = [
    "NodeService",
    "Notifier",
    "add_arguments",
    "add_realtime_arguments",
    "apply_realtime",
    "run",
    "unit_file",
    "watchdog_interval",
]

log = logging.getLogger(__name__)


class Notifier:
    """sd_notify(3) over the datagram socket ``address`` (``$NOTIFY_SOCKET`` by default)."""

    def __init__(self, address: str | None) -> None:
        self.address = address or None
        self.failures = 0
        self._socket: socket.socket | None = None
        if self.address is not None:
            if not self.address.startswith(("/", "@")):
                raise ValueError(f"NOTIFY_SOCKET must be a path or @abstract, got {address!r}")
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._target = "\0" + self.address[1:] if self.address[0] == "@" else self.address

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] = os.environ) -> Notifier:
        return cls(environ.get("NOTIFY_SOCKET"))

    @property
    def enabled(self) -> bool:
        return self._socket is not None

    def send(self, *fields: str) -> bool:
        """Send ``KEY=VALUE`` fields as one message; False if disabled or the send failed."""
        if self._socket is None:
            return False
        try:
            self._socket.sendto("\n".join(fields).encode(), self._target)
        except OSError as exc:  # systemd gone or socket full: log the first, never raise
            self.failures += 1
            if self.failures == 1:
                log.warning("sd_notify to %s failed: %s", self.address, exc)
            return False
        return True

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None


def watchdog_interval(environ: Mapping[str, str] = os.environ) -> float | None:
    """Seconds between watchdog pings (half of ``$WATCHDOG_USEC``), None if not requested.

    As sd_watchdog_enabled(3): ``$WATCHDOG_PID``, when set, must be this process.
    """
    usec = environ.get("WATCHDOG_USEC")
    pid = environ.get("WATCHDOG_PID")
    if not usec or (pid and pid != str(os.getpid())):
        return None
    try:
        seconds = int(usec) / 1e6
    except ValueError:
        log.warning("ignoring WATCHDOG_USEC=%r (not an integer)", usec)
        return None
    return seconds / 2 if seconds > 0 else None


class NodeService:
    """The life-cycle calls of a node under systemd (see the module docstring).

    ``period``: the node's tick period [s]; a tick that starts ``period`` or more after its
    deadline (a missed deadline) withholds the next watchdog ping.
    """

    YOUNG_THRESHOLD = 700  # allocations before a young collection (CPython's default threshold)

    def __init__(
        self,
        period: float,
        *,
        notifier: Notifier | None = None,
        watchdog: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.period = period
        self.notifier = notifier or Notifier.from_environ()
        self.watchdog = watchdog_interval() if watchdog is None else watchdog
        self.clock = clock
        self.pings = 0  #: watchdog pings sent
        self.withheld = 0  #: pings not sent because a tick was late
        self._late = False
        self._next_ping = math.inf

    @classmethod
    def from_environ(cls, rate_hz: float) -> NodeService:
        return cls(1.0 / rate_hz)

    def ready(self, status: str = "") -> None:
        """The bus is engaged: freeze start-up objects, stop automatic GC, tell systemd."""
        gc.collect()
        gc.freeze()
        gc.disable()
        # READY=1 first, then arm the pings: the tick thread is already running and must not
        # ping before systemd has heard READY=1 (a CI run saw WATCHDOG=1 arrive first).
        self.notifier.send("READY=1", *([f"STATUS={status}"] if status else []))
        self._next_ping = self.clock()

    def tick(self, lateness: float) -> None:
        """End of a tick that started ``lateness`` s after its deadline (0 under lock-step)."""
        if lateness >= self.period:
            self._late = True
        if self.watchdog is not None:
            now = self.clock()
            if now >= self._next_ping:
                if self._late:
                    self.withheld += 1
                elif self.notifier.send("WATCHDOG=1"):
                    self.pings += 1
                self._late = False
                self._next_ping = now + self.watchdog
        young, middle, _ = gc.get_count()
        if young >= self.YOUNG_THRESHOLD:
            gc.collect(1 if middle >= 10 else 0)

    def stopping(self) -> None:
        """SIGTERM (or the end): tell systemd, give the collector back."""
        self.notifier.send("STOPPING=1")
        gc.enable()


def _priority(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 99:
        raise argparse.ArgumentTypeError(f"SCHED_FIFO priorities are 1..99, got {value}")
    return value


def add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    """``--realtime PRIO`` and ``--cpu N`` (see :func:`apply_realtime`)."""
    parser.add_argument(
        "--realtime",
        type=_priority,
        metavar="PRIO",
        default=None,
        help="run the node's threads under SCHED_FIFO at this priority (1-99; needs CAP_SYS_NICE "
        "or RLIMIT_RTPRIO)",
    )
    parser.add_argument(
        "--cpu",
        type=int,
        metavar="N",
        default=None,
        help="pin the node's threads to CPU N (ideally one isolated from other work)",
    )


def apply_realtime(priority: int | None, cpu: int | None, logger: logging.Logger = log) -> bool:
    """SCHED_FIFO at ``priority`` and affinity to ``cpu`` for this thread and its future threads.

    Call it before the node starts its threads (new threads inherit both). A setting that is not
    permitted or not available is one warning line; True when everything asked for was applied.
    """
    applied = True
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            logger.info("real-time: SCHED_FIFO priority %d", priority)
        except (OSError, AttributeError) as exc:
            applied = False
            reason = "not permitted" if getattr(exc, "errno", None) == errno.EPERM else str(exc)
            logger.warning(
                "real-time: SCHED_FIFO %d %s (needs CAP_SYS_NICE or RLIMIT_RTPRIO); "
                "running under the normal scheduler",
                priority,
                reason,
            )
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            logger.info("real-time: pinned to CPU %d", cpu)
        except (OSError, AttributeError) as exc:
            applied = False
            logger.warning("real-time: cannot pin to CPU %d (%s); running unpinned", cpu, exc)
    return applied


# --- the unit file ---------------------------------------------------------------------------
_PLAIN = re.compile(r"[A-Za-z0-9_@%+=:,./-]+")
PATH_OPTIONS = ("--config", "--dbc", "--csv", "--states")


def _quote(word: str) -> str:
    """One ExecStart word (systemd.service(5) quoting; ``%`` specifiers and ``$`` escaped)."""
    word = word.replace("%", "%%").replace("$", "$$")
    if _PLAIN.fullmatch(word):
        return word
    return '"' + word.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _absolute_paths(words: Sequence[str]) -> list[str]:
    """The values of :data:`PATH_OPTIONS` made absolute (a service runs in ``/``)."""
    out: list[str] = []
    for word in words:
        option, sep, value = word.partition("=")
        if sep and option in PATH_OPTIONS:
            word = f"{option}={Path(value).resolve()}"
        elif out and out[-1] in PATH_OPTIONS and not word.startswith("-"):
            word = str(Path(word).resolve())
        out.append(word)
    return out


def _ppc_command() -> list[str]:
    script = Path(sys.executable).with_name("ppc")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "ppc_embedded.cli"]


def unit_file(
    backend: str,
    node: argparse.Namespace,
    node_words: Sequence[str],
    *,
    user: str = "ppc",
    watchdog_sec: float = 2.0,
) -> str:
    """A systemd service unit running ``ppc node BACKEND NODE_WORDS`` (already validated)."""
    command = [*_ppc_command(), "node", backend, *_absolute_paths(node_words)]
    realtime = getattr(node, "realtime", None) is not None
    caps = "CAP_SYS_NICE" if realtime else ""
    unit = [
        "[Unit]",
        f"Description=ppc-embedded {backend} node, vehicle {node.vehicle} "
        f"({Path(node.config).name.replace('%', '%%')})",
        "Documentation=https://pypi.org/project/ppc-embedded/",
        "StartLimitIntervalSec=60",
        "StartLimitBurst=5",
    ]
    interface = getattr(node, "interface", None)
    if interface == "socketcan":
        device = f"sys-subsystem-net-devices-{node.channel}.device"
        unit += [f"BindsTo={device}", f"After={device}"]
    else:
        unit += ["Wants=network-online.target", "After=network-online.target"]
    service = [
        "",
        "[Service]",
        "Type=notify",
        "NotifyAccess=main",
        "ExecStart=" + " ".join(_quote(word) for word in command),
        f"WatchdogSec={watchdog_sec:g}s",
        "Restart=on-failure",
        "RestartSec=2s",
        "# 2: bad configuration or options, 3: no OK `ppc check` verdict; a restart cannot help",
        "RestartPreventExitStatus=2 3",
        "TimeoutStopSec=5s",
        f"User={user}",
        f"Group={user}",
    ]
    url = getattr(node, "url", "") or ""
    if url.startswith("/dev/") or url.startswith("serial:"):
        service.append("SupplementaryGroups=dialout")
    service += [
        "# CAN_RAW sockets need no capability; configuring the link (bitrate, up) is the system's",
        "# job (systemd-networkd or ip link), so no CAP_NET_ADMIN and no CAP_NET_RAW here.",
        f"AmbientCapabilities={caps}",
        f"CapabilityBoundingSet={caps}",
        "NoNewPrivileges=yes",
        "ProtectSystem=full",
        "ProtectHome=read-only",
        "PrivateTmp=yes",
        "RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6 AF_NETLINK AF_CAN",
        "Environment=PYTHONUNBUFFERED=1",
        "StandardOutput=journal",
        "StandardError=journal",
        f"SyslogIdentifier=ppc-node-{backend}-{node.vehicle}",
        "",
        "[Install]",
        "WantedBy=multi-user.target",
    ]
    return "\n".join(unit + service) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.usage = "ppc service [--user U] [--watchdog-sec S] [--write PATH] {can,mavlink} NODE..."
    parser.add_argument("--user", default="ppc", help="unprivileged user to run as (default ppc)")
    parser.add_argument("--watchdog-sec", type=float, default=2.0, help="WatchdogSec (default 2 s)")
    parser.add_argument("--write", metavar="PATH", help="write the unit here instead of printing")
    parser.add_argument("backend", choices=("can", "mavlink"))
    parser.add_argument(
        "node", nargs=argparse.REMAINDER, help="the options of `ppc node BACKEND` for the unit"
    )


def run(args: argparse.Namespace) -> int:
    """``ppc service``: validate the node options with the node's own parser, emit the unit."""
    import importlib

    from ppc_embedded.cli import BUS_COMMANDS

    module = importlib.import_module(BUS_COMMANDS["node"][args.backend])
    node_parser = argparse.ArgumentParser(prog=f"ppc node {args.backend}")
    module.add_arguments(node_parser)
    node = node_parser.parse_args(args.node)
    if not math.isfinite(args.watchdog_sec) or args.watchdog_sec <= 0:
        print("ppc service: --watchdog-sec must be > 0", file=sys.stderr)
        return 2
    text = unit_file(args.backend, node, args.node, user=args.user, watchdog_sec=args.watchdog_sec)
    if args.write:
        Path(args.write).write_text(text, encoding="utf-8")
        name = Path(args.write).name
        print(f"wrote {args.write}; then: systemctl daemon-reload && systemctl enable --now {name}")
    else:
        sys.stdout.write(text)
    return 0
