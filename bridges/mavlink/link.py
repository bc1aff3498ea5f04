"""A pymavlink connection made safe for a control loop.

:class:`Link` wraps ``mavutil.mavlink_connection`` (any connection string: ``udp:``,
``udpin:``, ``udpout:``, ``tcp:``, ``/dev/ttyACM0`` with a baud rate) with MAVLink 2, optional
signing that rejects unsigned and badly signed input, a lock so that the tick thread and the
receive thread can share it, and a receive call that never raises on bad bytes: garbage,
CRC errors and rejected signatures are counted (:attr:`Link.bad_data`,
:attr:`Link.bad_signature`) and logged at a limited rate.
"""

from __future__ import annotations

import contextlib
import logging
import select
import struct
import threading
import time
from collections.abc import Iterator, Sequence

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["Link", "wait_any"]

log = logging.getLogger(__name__)
_LOG_EVERY = 5.0  # s between two "bad data" log lines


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
    ) -> None:
        self.url = url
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

    def forward(self, frame: bytes) -> None:
        """Write an already packed frame unchanged (routing: source ids and signature kept)."""
        with self._lock:
            self.conn.write(frame)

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
