"""The MAVLink plant takes its physics from ``ppc_embedded.sim.models`` (no sockets used: its
autopilot objects are driven directly, the plant's UDP ports only opened and closed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import bridges.mavlink  # noqa: F401  (MAVLink 2 before pymavlink loads)
from bridges.mavlink.autopilot import RoverParams
from bridges.mavlink.plant import MavlinkRoverPlant
from bridges.mavlink.protocol import GUIDED, setpoint_message
from ppc_embedded import load_config

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = load_config(ROOT / "config" / "ir_robots_50hz.yaml").replace("platoon", vehicles=1)


def speeds_after_a_step(vehicle: dict, seconds: float = 1.5) -> np.ndarray:
    """Rover 1's true speed each 20 ms step after a 0.4 m/s set-point at t = 0."""
    config = ROBOTS.replace(
        "simulation", vehicle={**ROBOTS.raw["simulation"]["vehicle"], **vehicle}
    )
    plant = MavlinkRoverPlant(config, params=RoverParams(init_time=0.0, position_time=0.0))
    try:
        ap = plant.autopilots[0]
        ap.handle(mavlink.MAVLink_set_mode_message(1, 1, GUIDED), 0.0)
        ap.handle(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), 0.0)
        ap.handle(setpoint_message(1, 1, 0, 0.4), 0.0)
        out = []
        for _ in range(round(seconds / plant.dt)):
            plant._advance(plant.dt)
            out.append(float(plant.plant.v[1]))
        return np.array(out)
    finally:
        plant.close()


def test_dead_time_and_second_order_response_are_the_models():
    quick = speeds_after_a_step({})
    assert quick[0] > 0.0  # default: first order, no dead time
    late = speeds_after_a_step(
        {"dead_time": 0.3, "response": "second", "natural_frequency": 4.0, "damping": 0.4}
    )
    assert np.all(late[: round(0.28 / 0.02)] == 0.0) and late[round(0.4 / 0.02)] > 0.0
    assert late.max() > 0.4 * 1.2  # underdamped: overshoot, as the SITL trace shows
    assert late[-1] == pytest.approx(0.4, abs=0.08)
