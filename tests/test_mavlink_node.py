"""The MAVLink node's pure parts: options, the input rates a config needs, its CSV rows."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import bridges.mavlink  # noqa: F401  (MAVLink 2 before pymavlink loads)
from bridges.mavlink.node import STATES, NodeOptions, NodeRunCsv, TickRecord, required_input_rates
from ppc_embedded import load_config
from ppc_embedded.config import ConfigError
from ppc_embedded.sim.runfile import read_run

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = load_config(ROOT / "config" / "ir_robots_50hz.yaml")


@pytest.mark.parametrize("name", ["heartbeat_timeout", "arm_deadline", "mode_deadline"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_options_reject_bad_times(name, value):
    with pytest.raises(ValueError, match=name):
        NodeOptions(vehicle=1, url="udpout:127.0.0.1:1", **{name: value})


@pytest.mark.parametrize("name", ["v2v_leader", "v2v_predecessor"])
@pytest.mark.parametrize("value", [0, 256, -1])
def test_options_reject_bad_v2v_system_ids(name, value):
    with pytest.raises(ValueError, match=name):
        NodeOptions(vehicle=1, url="udpout:127.0.0.1:1", **{name: value})


def test_required_input_rates():
    assert required_input_rates(ROBOTS) == {"front": 50.0}  # the kinematic law: gaps only
    sensor = {**ROBOTS.raw["simulation"]["sensor"], "rate_hz": 20}
    slower = ROBOTS.replace("simulation", sensor=sensor)
    assert required_input_rates(slower) == {"front": 20.0}
    bd = ROBOTS.replace("platoon", architecture="bd")
    assert required_input_rates(bd) == {"front": 50.0, "rear": 50.0}
    v2v = ROBOTS.replace("cooperative", predecessor_speed=1.0)
    assert required_input_rates(v2v) == {"front": 50.0, "speed": 50.0}  # range-rate fallback


def test_required_input_rates_names_a_bad_sensor_rate():
    raw = {**ROBOTS.raw, "simulation": {**ROBOTS.raw["simulation"], "sensor": {"rate_hz": "x"}}}
    config = type(ROBOTS)(**{**ROBOTS.__dict__, "raw": raw})
    with pytest.raises(ConfigError, match=r"simulation\.sensor\.rate_hz"):
        required_input_rates(config)


def test_node_csv_rows_in_the_run_file_layout(tmp_path):
    path = tmp_path / "node2.csv"
    recorder = NodeRunCsv(str(path), ROBOTS, 2)
    recorder(TickRecord(0.0, "standby", None, None, None, 0.0, 0, math.nan))
    recorder(TickRecord(0.02, "active", 0.21, None, 0.3, 0.35, 2, 0.4, position=1.5))
    recorder.close()
    run = read_run(path)
    assert run["p"].shape == (2, 5) and run["state"][:, 1].tolist() == [
        STATES.index("standby"),
        STATES.index("active"),
    ]
    row = {k: v[1] for k, v in run.items() if k != "t"}
    assert row["p"][2] == 1.5 and row["p"][1] == pytest.approx(1.71)  # predecessor from range
    assert (row["v"][2], row["gap"][1], row["u"][1], row["flags"][1]) == (0.3, 0.21, 0.35, 2)
    assert row["margin"][1] == 0.4
    assert math.isnan(row["p"][0]) and row["flags"][0] == -1  # unknown to node 2
    assert math.isnan(run["p"][0][2])  # no position yet at the first tick
