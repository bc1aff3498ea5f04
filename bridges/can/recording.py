"""Recording a bus run: the frames (python-can `.blf`, `.asc`, `.log`) and the true states (CSV).

States CSV, one row per recorded plant tick, columns::

    t, p0..pN, v0..vN, gap1..gapN, u1..uN, flags1..flagsN, margin1..marginN, state1..stateN

``p``/``v``: true positions and speeds (index 0 = leader); ``gap_i = p_{i-1} - p_i``; ``u_i``:
the command the plant applied over the next tick; ``flags_i``/``margin_i``/``state_i``: the
last ``ControllerStatus`` received from node i (-1, NaN, -1 before the first one).
:func:`read_states` loads it back as arrays, e.g. for the simulator's plots.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO

import can
import numpy as np

from ppc_embedded.sim.layout import column_names
from ppc_embedded.sim.runfile import read_run

__all__ = ["BusRecorder", "StateRecorder", "read_states"]


class BusRecorder:
    """Every frame the plant sends or receives, stamped with plant time, into a python-can log."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer: can.Listener | None = can.Logger(str(self.path))

    def __call__(self, msg: can.Message, t: float) -> None:
        if self._writer is not None:
            msg.timestamp = t
            self._writer.on_message_received(msg)

    def close(self) -> None:
        """Flush and close the file (idempotent; frames after closing are not recorded)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.stop()


class StateRecorder:
    """Writes the states CSV described in the module docstring, buffered in blocks of rows."""

    def __init__(self, path: str | Path, vehicles: int, block: int = 1000) -> None:
        self.path = Path(path)
        self.vehicles = vehicles
        names = column_names(vehicles, extra=("margin", "state"))
        self.columns = names
        self._block = np.empty((block, len(names)))
        self._rows = 0
        self._file: IO[str] = self.path.open("w", encoding="utf-8")
        self._file.write(",".join(names) + "\n")

    def record(
        self,
        t: float,
        p: np.ndarray,
        v: np.ndarray,
        u: np.ndarray,
        flags: np.ndarray,
        margin: np.ndarray,
        state: np.ndarray,
    ) -> None:
        row = self._block[self._rows]
        row[0] = t
        row[1:] = np.concatenate((p, v, p[:-1] - p[1:], u, flags, margin, state))
        self._rows += 1
        if self._rows == len(self._block):
            self.flush()

    def flush(self) -> None:
        np.savetxt(self._file, self._block[: self._rows], delimiter=",", fmt="%.10g")
        self._rows = 0
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self.flush()
            self._file.close()


def read_states(path: str | Path) -> dict[str, np.ndarray]:
    """The states CSV as ``{"t": (T,), "p": (T, N+1), "v", "gap", "u", "flags", "margin",
    "state": (T, N)}`` (the layout of :mod:`ppc_embedded.sim.runfile`)."""
    return read_run(path)
