"""Readers of the telemetry logs a SITL platoon run leaves (``hil_tests/sitl/sitl_harness.py``,
tests/data/sitl/): SITL's truth, a node's set-points and its reports, as arrays.

A ``.tlog`` entry is an 8-byte big-endian Unix time in microseconds and a MAVLink frame; the
times below are those (s, Unix).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from ppc_embedded.config import ConfigError
from ppc_embedded.sim.identify import log_source

__all__ = ["M_PER_DEG", "messages", "node_texts", "replay", "setpoints", "simulated_truth"]

M_PER_DEG = 111319.5  # m per degree of latitude (WGS84 mean)
NODE_COMPONENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: what a node sends from


def messages(path: str | Path, kind: str, component: int | None = None) -> list:
    """Every ``kind`` message of the log (from ``component`` only, if given)."""
    source = log_source(path, ".tlog")
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(source, dialect="ardupilotmega")
    found = []
    try:
        while (msg := log.recv_match(type=kind)) is not None:
            if component is None or msg.get_srcComponent() == component:
                found.append(msg)
    finally:
        log.close()
    return found


def simulated_truth(path: str | Path) -> np.ndarray:
    """SITL's SIM_STATE as rows ``(t, north [m of latitude], forward speed [m/s], yaw [rad])``:
    the true state of the simulated vehicle (20 Hz on the harness's ground-station link)."""
    rows = [
        (
            m._timestamp,
            m.lat_int * 1e-7 * M_PER_DEG,
            m.vn * math.cos(m.yaw) + m.ve * math.sin(m.yaw),
            m.yaw,
        )
        for m in messages(path, "SIM_STATE")
    ]
    if not rows:
        raise ConfigError(f"{path}: no SIM_STATE")
    return np.array(rows)


def setpoints(path: str | Path) -> np.ndarray:
    """A node's SET_POSITION_TARGET_LOCAL_NED as rows ``(t, vx)`` (its link's log)."""
    sent = messages(path, "SET_POSITION_TARGET_LOCAL_NED", component=NODE_COMPONENT)
    return np.array([(m._timestamp, m.vx) for m in sent]).reshape(-1, 2)


def node_texts(path: str | Path) -> list[tuple[float, str]]:
    """A node's STATUSTEXTs ``(t, text)`` ("PPC2: engaged, ...", "... funnel violation ...")."""
    return [(m._timestamp, m.text) for m in messages(path, "STATUSTEXT", NODE_COMPONENT)]


def replay(config, truths: list[np.ndarray], start: float, step: float = 0.05):
    """``config`` simulated in the recorded run's conditions: the leader's recorded speed as
    its profile, the recorded gaps at ``start`` (the nodes' engagement) as the initial gaps,
    ``config.vehicles = len(truths) - 1``. ``truths``: :func:`simulated_truth` of the leader
    and each follower. Returns (SimulationResult, t since ``start``, recorded gaps (T, N))."""
    from ppc_embedded.sim.engine import simulate

    grid = np.arange(start, min(r[-1, 0] for r in truths), step)
    north = [np.interp(grid, r[:, 0], r[:, 1]) for r in truths]
    gaps = np.column_stack([north[k - 1] - north[k] for k in range(1, len(truths))])
    leader = np.column_stack([grid - start, np.interp(grid, truths[0][:, 0], truths[0][:, 2])])
    config = config.replace(vehicles=len(truths) - 1)
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "recorded-leader.csv"
        np.savetxt(path, leader, delimiter=",", header="t,v", comments="")
        config = config.replace(
            "simulation",
            leader={"profile": "csv", "path": str(path)},
            duration=float(grid[-1] - start),
            initial={"gaps": gaps[0].tolist()},
        )
        result = simulate(config, record_hz=1.0 / step)
    return result, grid - start, gaps
