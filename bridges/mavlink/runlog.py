"""The MAVLink node's run log: one :class:`TickRecord` per tick, and ``--csv`` in the run-file
layout of ``ppc simulate`` (:mod:`ppc_embedded.sim.layout`)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass

from ppc_embedded import PlatoonConfig
from ppc_embedded.sim.layout import column_names

__all__ = ["STATES", "NodeRunCsv", "TickRecord"]

#: The node's states; the index is the CSV's state code (new states are appended, so old files
#: keep their meaning). See :mod:`bridges.mavlink.node`.
STATES = ("waiting", "lost", "standby", "active", "fault", "engaging")


@dataclass(frozen=True)
class TickRecord:
    """What one tick saw and did (for logs, CSV and tests)."""

    t: float
    state: str
    front: float | None
    rear: float | None
    speed: float | None
    command: float
    flags: int
    margin: float
    position: float | None = None  # along the heading, LOCAL_POSITION_NED [m]


class NodeRunCsv:
    """The node's ``--csv``: one row per tick in the run-file layout of ``ppc simulate``, with
    the groups ``margin`` and ``state`` (index in :data:`STATES`) added. Node i knows only its
    own part of the platoon: ``p_i`` (the autopilot's position along the heading), ``v_i``
    (measured speed), ``gap_i`` (front range), ``u_i`` (the command sent), ``flags_i``,
    ``margin_i``, ``state_i``, and its neighbours' positions from its ranges (``p_{i-1} = p_i +
    gap_i``; BD: ``p_{i+1} = p_i - rear``); every other column is NaN (flags -1).
    """

    def __init__(self, path: str, config: PlatoonConfig, vehicle: int) -> None:
        self.columns = column_names(config.vehicles, extra=("margin", "state"))
        self._index = {name: k for k, name in enumerate(self.columns)}
        self._blank = ["-1" if name.startswith("flags") else "nan" for name in self.columns]
        self.vehicle = vehicle
        self.file = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 (close())
        self.writer = csv.writer(self.file)
        self.writer.writerow(self.columns)

    def __call__(self, row: TickRecord) -> None:
        i, values = self.vehicle, list(self._blank)

        def put(name: str, value: float | None) -> None:
            if value is not None and math.isfinite(value):
                values[self._index[name]] = repr(float(value))

        put("t", row.t)
        put(f"p{i}", row.position)
        if row.position is not None and row.front is not None:
            put(f"p{i - 1}", row.position + row.front)
        if row.position is not None and row.rear is not None and f"p{i + 1}" in self._index:
            put(f"p{i + 1}", row.position - row.rear)
        put(f"v{i}", row.speed)
        put(f"gap{i}", row.front)
        put(f"u{i}", row.command)
        put(f"flags{i}", row.flags)
        put(f"margin{i}", row.margin)
        put(f"state{i}", STATES.index(row.state))
        self.writer.writerow(values)

    def close(self) -> None:
        self.file.close()
