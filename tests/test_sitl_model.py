"""The simulator's rover model against a recorded ArduPilot Rover SITL platoon run.

tests/data/sitl/platoon-*.tlog (README there): leader + 2 followers on SITL, the nodes running
the config of issue 18 (kept as tests/data/sitl/ardupilot_rover_20hz_issue18.yaml); follower 2
latched a funnel violation 15.25 s after engaging. The model is the shipped rover config's
``simulation.vehicle`` (fitted to other SITL runs: docs/vehicle-models.md).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ppc_embedded import load_config
from ppc_embedded.sim.models import speed_response
from ppc_embedded.sim.scenario import simulation_spec
from ppc_embedded.sim.sitl_recording import node_texts, replay, setpoints, simulated_truth

pytest.importorskip("pymavlink")

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "sitl"
ROVER = ROOT / "config" / "ardupilot_rover_20hz.yaml"
SET_POINT_PATH = 0.03  # s from a node's set-point to its effect: the part of the dead time
#   after the node (fitted to this recording: RMS 0.0026 m/s for follower 1, 0.011 at 0, 0.012
#   at 0.06); the rest of the config's 0.12 s is the range's way to the node


def truth(k: int) -> np.ndarray:
    return simulated_truth(DATA / f"platoon-gcs{k}.tlog")


def engaged(i: int) -> float:
    return next(t for t, text in node_texts(DATA / f"platoon-node{i}.tlog") if "engaged" in text)


def rover(**changes):
    vehicle = simulation_spec(load_config(ROVER)).vehicle
    return dataclasses.replace(vehicle, reverse=True, **changes)  # the node reversed then


@pytest.mark.parametrize(("i", "tolerance"), [(1, 0.01), (2, 0.03)])
def test_the_model_follows_the_sitl_rovers_set_points(i, tolerance):
    sent = setpoints(DATA / f"platoon-node{i}.tlog")
    t = sent[:, 0]
    model = speed_response(rover(dead_time=SET_POINT_PATH), t - t[0], sent[:, 1])
    recorded = truth(i)
    measured = np.interp(t, recorded[:, 0], recorded[:, 2])
    assert np.sqrt(np.mean((model - measured) ** 2)) <= tolerance


def closed_loop(vehicle: dict) -> tuple:
    """The issue-18 config simulated on this run's leader from the nodes' engagement."""
    config = load_config(DATA / "ardupilot_rover_20hz_issue18.yaml")
    config = config.replace("simulation", vehicle=vehicle)
    return replay(config, [truth(k) for k in range(3)], max(engaged(1), engaged(2)))


def test_the_simulator_loses_follower_2_where_sitl_did():
    """Follower 1's gap within 6 cm RMS of SITL's over the first 14 s; follower 2's funnel lost
    within 0.5 s of the node's latched fault (15.25 s). The config's own model of then held it."""
    shipped = load_config(ROVER).raw["simulation"]["vehicle"]
    result, t, gaps = closed_loop({**shipped, "reverse": True})
    simulated = np.interp(t, result.t, result.gaps[:, 0])
    early = t < 14.0
    assert np.sqrt(np.mean((simulated[early] - gaps[early, 0]) ** 2)) < 0.06
    assert result.metrics.funnel_held[0] and not result.metrics.funnel_held[1]
    assert result.metrics.first_violation[1] == pytest.approx(15.25, abs=0.5)
    old = load_config(DATA / "ardupilot_rover_20hz_issue18.yaml").raw["simulation"]["vehicle"]
    assert closed_loop(old)[0].metrics.funnel_held.all()
