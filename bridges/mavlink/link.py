"""A pymavlink connection made safe for a control loop.

:class:`Link` wraps ``mavutil.mavlink_connection`` (any connection string: ``udp:``,
``udpin:``, ``udpout:``, ``tcp:``, ``/dev/ttyACM0`` with a baud rate) with MAVLink 2, optional
signing that rejects unsigned and badly signed input, a lock so that the tick thread and the
receive thread can share it, and a receive call that never raises on bad bytes: garbage,
CRC errors and rejected signatures are counted (:attr:`Link.bad_data`,
:attr:`Link.bad_signature`) and logged at a limited rate. ``tlog=PATH`` records every message
received and sent, in the telemetry-log format of MAVProxy and Mission Planner (8-byte
big-endian Unix time in microseconds, then the frame as on the wire).

``tcp:HOST:PORT`` is :class:`TcpClient`, not pymavlink's ``mavtcp``: a node may start before
its autopilot listens (ArduPilot SITL opens SERIAL1 only once it boots) and the autopilot may
restart under it. ``mavtcp`` gives up after 6 blocking one-second attempts, reconnects inside
``send`` (blocking the tick thread for seconds) and keeps selecting on the closed socket after
a reconnect. :class:`TcpClient` never blocks: it connects without waiting, retries every
:data:`RECONNECT_PERIOD` s from the receive side, drops what is sent while it is down, and
starts parsing afresh on every new connection.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import select
import socket
import struct
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["RECONNECT_PERIOD", "Link", "TcpClient", "wait_any"]

log = logging.getLogger(__name__)
_LOG_EVERY = 5.0  # s between two "bad data" log lines
RECONNECT_PERIOD = 0.5  # s between two connection attempts of a TcpClient
_IN_PROGRESS = {errno.EINPROGRESS, errno.EWOULDBLOCK, errno.EALREADY}


class TcpClient(mavutil.mavfile):
    """A MAVLink TCP client that connects, and reconnects, without ever blocking.

    ``fd`` is the connected socket's descriptor (select() on it) or None while there is none
    (:func:`wait_any` then polls). :attr:`connects` counts the connections made, so a caller
    can tell that the peer went away and came back (:attr:`Link.connects`).
    """

    def __init__(self, device: str, *, source_system: int, source_component: int) -> None:
        host, _, port = device.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"TCP address must be HOST:PORT, got {device!r}")
        self.destination = (host, int(port))
        self.port: socket.socket | None = None  # connected
        self._pending: socket.socket | None = None  # connect() in progress
        self._next_attempt = 0.0
        self.connects = 0
        super().__init__(
            None, f"tcp:{device}", source_system=source_system, source_component=source_component
        )
        self._attempt()

    def _attempt(self) -> None:
        """Start a connection, or finish the one in progress; never waits."""
        if self._pending is None:
            now = time.monotonic()
            if now < self._next_attempt:
                return
            self._next_attempt = now + RECONNECT_PERIOD
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setblocking(False)
            code = sock.connect_ex(self.destination)
            if code not in (0, *_IN_PROGRESS):
                sock.close()
                return
            self._pending = sock
        sock = self._pending
        _, writable, _ = select.select([], [sock], [], 0)
        if not writable:
            return  # still connecting
        self._pending = None
        if sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR):
            sock.close()
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.port, self.fd = sock, sock.fileno()
        self.connects += 1
        mav = self.mav  # a new stream: nothing of the old one's last frame
        mav.buf, mav.buf_index = bytearray(), 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def _drop(self) -> None:
        if self.port is not None:
            with contextlib.suppress(OSError):
                self.port.close()
        self.port, self.fd = None, None

    @property
    def connected(self) -> bool:
        return self.port is not None

    def recv(self, n: int | None = None) -> bytes:
        if self.port is None:
            self._attempt()
            if self.port is None:
                return b""
        try:
            data = self.port.recv(n or self.mav.bytes_needed() or 1)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self._drop()
            return b""
        if not data:  # the peer closed: reconnect on a later call
            self._drop()
        return data

    def write(self, buf: bytes) -> None:
        """Send ``buf`` or drop it (not connected, or the socket buffer is full)."""
        if self.port is None:
            return
        try:
            self.port.send(buf)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop()

    def close(self) -> None:
        self._drop()
        if self._pending is not None:
            self._pending.close()
            self._pending = None


class Link:
    """One MAVLink endpoint; :meth:`send` and :meth:`receive` are thread-safe."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        baud: int = 115200,
        signing_key: bytes | None = None,
        tlog: str | Path | None = None,
    ) -> None:
        self.url = url
        if url.startswith("tcp:"):
            self.conn = TcpClient(
                url.removeprefix("tcp:"),
                source_system=source_system,
                source_component=source_component,
            )
        else:
            self.conn = mavutil.mavlink_connection(
                url,
                baud=baud,
                source_system=source_system,
                source_component=source_component,
                dialect="ardupilotmega",
                autoreconnect=True,
            )
        if self.conn.WIRE_PROTOCOL_VERSION != "2.0":
            raise RuntimeError("pymavlink loaded MAVLink 1; import bridges.mavlink first")
        self._datagrams = isinstance(self.conn, mavutil.mavudp)
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("a MAVLink 2 signing key has 32 bytes")
            # No allow_unsigned_callback: every unsigned or wrongly signed message is rejected.
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.bad_data = 0  #: garbage, CRC errors, undecodable frames
        self.bad_signature = 0  #: frames rejected by signing (unsigned or wrong key)
        self._lock = threading.Lock()
        self._last_log = -float("inf")
        self._tlog: BinaryIO | None = None
        if tlog is not None:
            self._tlog = open(tlog, "wb")  # noqa: SIM115 (closed by close())

    @property
    def connects(self) -> int:
        """Connections made so far (TCP; other transports: 1)."""
        return getattr(self.conn, "connects", 1)

    @property
    def fileno(self) -> int | None:
        return self.conn.fd

    @property
    def local_port(self) -> int:
        """The bound UDP port (useful with port 0); raises for other transports."""
        return self.conn.port.getsockname()[1]

    def send(self, msg: mavlink.MAVLink_message) -> None:
        with self._lock:
            self.conn.mav.send(msg)
            self._record(msg.get_msgbuf())

    def forward(self, frame: bytes) -> None:
        """Write an already packed frame unchanged (routing: source ids and signature kept)."""
        with self._lock:
            self.conn.write(frame)
            self._record(frame)

    def _record(self, frame: bytes | bytearray) -> None:
        """One tlog entry (caller holds the lock)."""
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s for input; True if some may be readable."""
        return wait_any([self], timeout)

    def receive(self) -> Iterator[mavlink.MAVLink_message]:
        """Yield every complete, valid message available now, without blocking."""
        while True:
            with self._lock:
                batch = self._read()
            if batch is None:
                return
            for msg in batch:
                if msg.get_type() != "BAD_DATA":
                    if self._tlog is not None:
                        with self._lock:
                            self._record(msg.get_msgbuf())
                    yield msg
                    continue
                reason = getattr(msg, "reason", "")
                if "signature" in reason:
                    self.bad_signature += 1
                    self._bad("rejected by signing", reason, counted=True)
                else:
                    self._bad("bad data", reason)

    def _read(self) -> list[mavlink.MAVLink_message] | None:
        """The messages of one read (None: nothing more to read now). Caller holds the lock.

        On UDP a datagram is parsed on its own: a frame never spans datagrams, so the bytes a
        truncated or garbage datagram leaves in the parser are dropped instead of swallowing
        the next, valid datagram (pymavlink keeps one stream buffer across datagrams).
        """
        conn = self.conn
        try:
            if not self._datagrams:
                msg = conn.recv_msg()
                return None if msg is None else [msg]
            data = conn.recv()
            if not data:
                return None
            mav = conn.mav
            batch = mav.parse_buffer(data) or []
            if mav.buf_len():
                self._bad("truncated frame", f"{mav.buf_len()} bytes left of a datagram")
                mav.buf, mav.buf_index = bytearray(), 0
                mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            for msg in batch:
                if msg.get_type() != "BAD_DATA":
                    conn.post_message(msg)
            return batch
        except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError) as exc:
            self._bad("undecodable input", str(exc))
            return []
        except OSError as exc:
            self._bad("link error", str(exc))
            return None

    def _bad(self, what: str, detail: str, *, counted: bool = False) -> None:
        if not counted:
            self.bad_data += 1
        now = time.monotonic()
        if now - self._last_log >= _LOG_EVERY:
            self._last_log = now
            log.warning(
                "%s: %s (%s); totals: %d bad, %d unsigned/badly signed",
                self.url,
                what,
                detail,
                self.bad_data,
                self.bad_signature,
            )

    def close(self) -> None:
        with self._lock, contextlib.suppress(OSError):
            self.conn.close()
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None


def wait_any(links: Sequence[Link], timeout: float) -> bool:
    """Block up to ``timeout`` s until one of ``links`` may have input; True if one may."""
    fds = [fd for fd in (link.fileno for link in links) if fd is not None]
    if len(fds) < len(links):  # a transport without a file descriptor: poll
        time.sleep(max(0.0, min(timeout, 0.01)))
        return True
    try:
        ready, _, _ = select.select(fds, [], [], max(0.0, timeout))
    except (OSError, ValueError):  # closed under our feet
        return False
    return bool(ready)
