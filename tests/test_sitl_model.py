"""The simulator's rover model against a recorded ArduPilot Rover SITL platoon run.

tests/data/sitl/platoon-*.tlog (README there): leader + 2 followers on SITL, the nodes running
the config of issue 18 (kept as tests/data/sitl/ardupilot_rover_20hz_issue18.yaml); follower 2
latched a funnel violation 15.25 s after engaging. The model is the shipped rover config's
``simulation.vehicle`` (fitted to other SITL runs: docs/vehicle-models.md).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ppc_embedded import load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.models import speed_response
from ppc_embedded.sim.scenario import simulation_spec

mavutil = pytest.importorskip("pymavlink.mavutil")

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "sitl"
ROVER = ROOT / "config" / "ardupilot_rover_20hz.yaml"
M_PER_DEG = 111319.5  # m per degree of latitude (WGS84 mean)
SET_POINT_PATH = 0.03  # s from a node's set-point to its effect: the part of the dead time
#   after the node (fitted to this recording: RMS 0.0026 m/s for follower 1, 0.011 at 0, 0.012
#   at 0.06); the rest of the config's 0.12 s is the range's way to the node


def messages(name: str, kind: str, component: int | None = None) -> list:
    log = mavutil.mavlink_connection(str(DATA / name), dialect="ardupilotmega")
    found = []
    try:
        while (msg := log.recv_match(type=kind)) is not None:
            if component is None or msg.get_srcComponent() == component:
                found.append(msg)
    finally:
        log.close()
    return found


def truth(k: int) -> np.ndarray:
    """(Unix t, north [m of latitude], forward speed [m/s]) from SIM_STATE (SITL's truth)."""
    rows = [
        (
            m._timestamp,
            m.lat_int * 1e-7 * M_PER_DEG,
            m.vn * math.cos(m.yaw) + m.ve * math.sin(m.yaw),
        )
        for m in messages(f"platoon-gcs{k}.tlog", "SIM_STATE")
    ]
    return np.array(rows)


def engaged(i: int) -> float:
    texts = messages(f"platoon-node{i}.tlog", "STATUSTEXT", component=191)
    return next(m._timestamp for m in texts if "engaged" in m.text)


def rover(**changes):
    vehicle = simulation_spec(load_config(ROVER)).vehicle
    return dataclasses.replace(vehicle, reverse=True, **changes)  # the node reversed then


@pytest.mark.parametrize(("i", "tolerance"), [(1, 0.01), (2, 0.03)])
def test_the_model_follows_the_sitl_rovers_set_points(i, tolerance):
    setpoints = messages(f"platoon-node{i}.tlog", "SET_POSITION_TARGET_LOCAL_NED", component=191)
    t = np.array([m._timestamp for m in setpoints])
    model = speed_response(rover(dead_time=SET_POINT_PATH), t - t[0], [m.vx for m in setpoints])
    recorded = truth(i)
    measured = np.interp(t, recorded[:, 0], recorded[:, 2])
    assert np.sqrt(np.mean((model - measured) ** 2)) <= tolerance


def closed_loop(vehicle: dict, workdir: Path) -> tuple:
    """The issue-18 config simulated on this run's leader speed from the nodes' engagement."""
    start = max(engaged(1), engaged(2))
    records = [truth(k) for k in range(3)]
    grid = np.arange(start, records[0][-1, 0], 0.05)
    north = [np.interp(grid, r[:, 0], r[:, 1]) for r in records]
    gaps = np.column_stack([north[0] - north[1], north[1] - north[2]])
    leader = np.column_stack([grid - start, np.interp(grid, records[0][:, 0], records[0][:, 2])])
    path = workdir / "sitl-leader.csv"
    np.savetxt(path, leader, delimiter=",", header="t,v", comments="")
    config = load_config(DATA / "ardupilot_rover_20hz_issue18.yaml").replace(vehicles=2)
    config = config.replace(
        "simulation",
        leader={"profile": "csv", "path": str(path)},
        vehicle=vehicle,
        duration=float(grid[-1] - start),
        initial={"gaps": gaps[0].tolist()},
    )
    return simulate(config, record_hz=20.0), grid - start, gaps


def test_the_simulator_loses_follower_2_where_sitl_did(tmp_path):
    """Follower 1's gap within 6 cm RMS of SITL's over the first 14 s; follower 2's funnel lost
    within 0.5 s of the node's latched fault (15.25 s). The config's own model of then held it."""
    shipped = load_config(ROVER).raw["simulation"]["vehicle"]
    result, t, gaps = closed_loop({**shipped, "reverse": True}, tmp_path)
    simulated = np.interp(t, result.t, result.gaps[:, 0])
    early = t < 14.0
    assert np.sqrt(np.mean((simulated[early] - gaps[early, 0]) ** 2)) < 0.06
    assert result.metrics.funnel_held[0] and not result.metrics.funnel_held[1]
    assert result.metrics.first_violation[1] == pytest.approx(15.25, abs=0.5)
    old = load_config(DATA / "ardupilot_rover_20hz_issue18.yaml").raw["simulation"]["vehicle"]
    assert closed_loop(old, tmp_path)[0].metrics.funnel_held.all()
