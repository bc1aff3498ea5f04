"""An in-process python-can bus that applies acceptance filters on delivery, as SocketCAN does.

python-can's ``virtual`` interface deep-copies every frame into every member's queue and
filters in the receiver (``BusABC.recv``): with 150 members on one channel, one ``send`` costs
about 3.4 ms here (python-can 4.6), and a lock-step tick of 150 vehicles sends over a thousand
frames. SocketCAN instead runs the acceptance filters in the kernel, so a node's socket
only ever sees its own few frames. :class:`FilteredVirtualBus` does the same in process: a
frame goes only to the members whose filters accept it (an index by identifier for exact
filters, a scan only for members with masked or no filters), shared rather than copied
(receivers must not modify received frames).
"""

from __future__ import annotations

import queue
import threading
from typing import Any, ClassVar

import can

__all__ = ["FilteredVirtualBus"]

_FULL = {True: 0x1FFFFFFF, False: 0x7FF}


class FilteredVirtualBus(can.BusABC):
    """One member of the in-process channel ``channel`` (see the module docstring)."""

    _channels: ClassVar[dict[str, list[FilteredVirtualBus]]] = {}
    _lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, channel: str, **kwargs: Any) -> None:
        self.channel_info = f"filtered virtual channel {channel!r}"
        self._name = channel
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self._exact: frozenset[tuple[int, bool]] = frozenset()
        self._masked: list[dict[str, Any]] | None = None  # None: accepts everything
        with self._lock:
            self._channels.setdefault(channel, []).append(self)
            self._reindex()
        super().__init__(channel=channel, **kwargs)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        exact, masked = set(), []
        for f in filters or ():
            extended = f.get("extended")
            if extended is not None and f["can_mask"] == _FULL[extended]:
                exact.add((f["can_id"], extended))
            else:
                masked.append(f)
        with self._lock:
            self._exact = frozenset(exact)
            self._masked = masked if filters else None
            self._reindex()

    def _reindex(self) -> None:
        """Rebuild the channel's delivery index (caller holds the lock)."""
        members = self._channels.get(self._name, [])
        index: dict[tuple[int, bool], list[FilteredVirtualBus]] = {}
        scan = []
        for member in members:
            for key in member._exact:
                index.setdefault(key, []).append(member)
            if member._masked is None or member._masked:
                scan.append(member)
        for member in members:
            member._index, member._scan = index, scan

    def _matches_masked(self, msg: can.Message) -> bool:
        if self._masked is None:
            return True
        for f in self._masked:
            extended = f.get("extended")
            if extended is not None and extended != msg.is_extended_id:
                continue
            if (f["can_id"] ^ msg.arbitration_id) & f["can_mask"] == 0:
                return True
        return False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        receivers = self._index.get((msg.arbitration_id, msg.is_extended_id), ())
        for member in receivers:
            if member is not self:
                member._queue.put(msg)
        for member in self._scan:
            if member is not self and member not in receivers and member._matches_masked(msg):
                member._queue.put(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is None:
                return self._queue.get(), True
            return (
                self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
            ), True
        except queue.Empty:
            return None, True

    def shutdown(self) -> None:
        with self._lock:
            members = self._channels.get(self._name, [])
            if self in members:
                members.remove(self)
                self._reindex()
                if not members:
                    del self._channels[self._name]
        super().shutdown()
