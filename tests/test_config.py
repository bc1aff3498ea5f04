"""load_config / parse_config: the shipped files, and one test per kind of error."""

import copy
import math

import pytest

from ppc_embedded import ConfigError, PlatoonConfig, VehicleController, load_config, parse_config
from tests.conftest import CONFIG

BASE = {
    "platoon": {
        "vehicles": 3,
        "architecture": "bd",
        "mode": "dynamic",
        "rate_hz": 1000,
        "desired_gap": 4.0,
        "collision_gap": 0.2,
        "connectivity_gap": 7.8,
    },
    "funnel": {"rho_inf": 0.05, "decay": 0.1},
    "gains": {"kp": 10.0, "kv": 1000.0},
}


def with_(path: str, value, base=BASE):
    data = copy.deepcopy(base)
    *parents, leaf = path.split(".")
    node = data
    for key in parents:
        node = node.setdefault(int(key) if key.isdigit() else key, {})
    node[int(leaf) if leaf.isdigit() else leaf] = value
    return data


def test_shipped_paper_configs(paper_pf, paper_bd):
    for cfg, arch, kp, kv in ((paper_pf, "pf", 0.1, 100.0), (paper_bd, "bd", 10.0, 1000.0)):
        assert cfg.vehicles == 10 and cfg.architecture == arch and cfg.mode == "dynamic"
        assert cfg.collision_gap == pytest.approx(0.05 * 4) and cfg.connectivity_gap == 7.8
        for f in cfg.funnels:
            assert (f.desired_gap, f.m_lower, f.m_upper) == pytest.approx((4.0, 3.8, 3.8))
            assert (f.rho_inf, f.decay) == (0.05, 0.1)
        assert cfg.kp == (kp,) * 10 and cfg.kv == (kv,) * 10
        vf = cfg.velocity_funnel
        assert (vf.a, vf.b, vf.c, vf.decay) == (2.0, 0.0, 0.1, 0.1)


def test_shipped_robot_config(robots):
    assert robots.vehicles == 4 and robots.mode == "kinematic"
    f = robots.funnel(1)
    assert (f.desired_gap, f.m_lower, f.m_upper) == (0.2, 0.15, 0.45)
    assert robots.collision_gap == 0.05 and robots.connectivity_gap == 0.65
    assert f.floor == pytest.approx(0.22) and 1 - f.floor == pytest.approx(
        0.78
    )  # 0.78 e^-0.5t + 0.22
    assert f.decay == 0.5 and robots.kp == (0.001,) * 4 and robots.output_limit == 0.5


def test_controller_factory_bd_gets_followers_funnel():
    cfg = parse_config(with_("vehicles.3.desired_gap", 5.0))
    c2, c3 = cfg.controller(2), cfg.controller(3)
    assert isinstance(c2, VehicleController)
    assert c2.rear == cfg.funnel(3) and c2.rear.desired_gap == 5.0
    assert c3.rear is None and c3.front.desired_gap == 5.0
    with pytest.raises(IndexError):
        cfg.controller(0)
    with pytest.raises(IndexError):
        cfg.controller(4)


def test_per_vehicle_overrides_and_default_m():
    cfg = parse_config(with_("vehicles.2", {"desired_gap": 3.0, "kp": 2.0, "m_lower": 1.0}))
    f = cfg.funnel(2)
    assert f.m_lower == 1.0 and f.m_upper == pytest.approx(4.8)  # 7.8 - 3.0, eq. M_upper+lower
    assert cfg.kp == (10.0, 2.0, 10.0)


def test_replace_revalidates():
    cfg = parse_config({**BASE, "limits": None})
    assert cfg.replace("limits", output=5.0).output_limit == 5.0  # an empty section is fine
    assert cfg.replace(vehicles=25).vehicles == 25
    with pytest.raises(ConfigError, match=r"platoon\.architecture"):
        cfg.replace(architecture="ring")


def test_check_initial_gaps_assumption_a1():
    cfg = parse_config(BASE)
    assert cfg.check_initial_gaps([4.0, 0.3, 7.7]) == []
    problems = cfg.check_initial_gaps([0.2, 4.0, 7.9])
    assert len(problems) == 2
    assert "vehicle 1" in problems[0] and "Assumption A1" in problems[0]
    assert "vehicle 3" in problems[1]
    assert "expected 3 gaps" in cfg.check_initial_gaps([4.0])[0]
    assert "not a finite number" in cfg.check_initial_gaps([4.0, math.nan, 4.0])[0]
    assert "not a finite number" in cfg.check_initial_gaps([4.0, True, 4.0])[0]
    import numpy as np

    assert cfg.check_initial_gaps(list(np.array([4.0, 4.1, 3.9], dtype=np.float32))) == []
    narrow = parse_config(with_("funnel.m_lower", 1.0))  # funnel stricter than A1
    assert "initial funnel" in narrow.check_initial_gaps([2.5, 4.0, 4.0])[0]


def test_check_vehicle_gaps_uses_own_sensors_only():
    cfg = parse_config(BASE)  # BD, N = 3
    assert cfg.check_vehicle_gaps(2, 4.0, 4.5) == []
    assert "vehicle 2" in cfg.check_vehicle_gaps(2, 0.1, 4.0)[0]
    assert "vehicle 3" in cfg.check_vehicle_gaps(2, 4.0, 9.0)[0]  # the rear gap is 3's front
    assert "not a finite number" in cfg.check_vehicle_gaps(1, None)[0]
    assert cfg.check_vehicle_gaps(3, 4.0, 99.0) == []  # the last vehicle has no rear term
    pf = parse_config(with_("platoon.architecture", "pf"))
    assert pf.check_vehicle_gaps(1, 4.0, 99.0) == []


def test_load_config_reads_files(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("platoon: {vehicles: 1}\n")
    with pytest.raises(ConfigError, match=r"c.yaml: platoon.architecture: required key"):
        load_config(path)
    assert isinstance(load_config(CONFIG / "paper_pf.yaml"), PlatoonConfig)


def test_missing_file():
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read"):
        load_config("nope.yaml")


def test_invalid_yaml(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("platoon: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: not valid YAML"):
        load_config(path)


@pytest.mark.parametrize(
    ("data", "key", "reason"),
    [
        (["not", "a", "mapping"], "<top level>", "must be a mapping"),
        (with_("extra", {}), "extra", "unknown section"),
        (with_("platoon.speed", 3), "platoon.speed", "unknown key"),
        (with_("funnel.rho_infinity", 3), "funnel.rho_infinity", "unknown key"),
        (with_("platoon.vehicles", 0), "platoon.vehicles", "integer >= 1"),
        (with_("platoon.vehicles", 2.5), "platoon.vehicles", "integer >= 1"),
        (with_("platoon.vehicles", True), "platoon.vehicles", "integer >= 1"),
        (with_("platoon.architecture", "ring"), "platoon.architecture", "one of pf, bd"),
        (with_("platoon.mode", "torque"), "platoon.mode", "one of dynamic, kinematic"),
        (with_("platoon.rate_hz", 0), "platoon.rate_hz", "> 0"),
        (with_("platoon.rate_hz", "fast"), "platoon.rate_hz", "must be a number"),
        (with_("platoon.desired_gap", 0.1), "platoon.desired_gap", "strictly between"),
        (with_("platoon.desired_gap", 9.0), "platoon.desired_gap", "strictly between"),
        (with_("platoon.collision_gap", 8.0), "platoon.connectivity_gap", "> collision_gap"),
        (with_("platoon.collision_gap", -1), "platoon.collision_gap", "> 0"),
        (with_("funnel.rho_inf", 0.0), "funnel.rho_inf", "> 0"),
        (with_("funnel.rho_inf", 5.0), "funnel.rho_inf", "< max"),
        (with_("funnel.rho_inf", math.nan), "funnel.rho_inf", "finite"),
        (with_("funnel.decay", -0.1), "funnel.decay", "> 0"),
        (with_("funnel.m_lower", 0.0), "funnel.m_lower", "> 0"),
        (with_("funnel.m_lower", 3.9), "funnel.m_lower", "admit collisions"),
        (with_("funnel.m_upper", 4.0), "funnel.m_upper", "admit connectivity loss"),
        (with_("gains.kp", 0), "gains.kp", "> 0"),
        (with_("gains.kv", -5), "gains.kv", "> 0"),
        (with_("velocity_funnel.a", 0.5), "velocity_funnel", "a must be >= 1"),
        (with_("velocity_funnel.c", 0.0), "velocity_funnel", "c must be"),
        (with_("limits.output", -1), "limits.output", "> 0"),
        (with_("limits.rate", 0), "limits.rate", "> 0"),
        (with_("guards.input_timeout", -1), "guards.input_timeout", ">= 0"),
        (with_("guards.funnel_clamp", 1.0), "guards.funnel_clamp", "< 1"),
        (with_("guards.max_range", math.inf), "guards.max_range", "finite"),
        (with_("guards.max_range", 3.0), "guards.max_range", "does not exceed the desired gap"),
        (
            with_("limits.output", 10, with_("guards.safe_command", -20)),
            "guards.safe_command",
            "exceeds limits.output",
        ),
        (with_("vehicles.4", {"kp": 1.0}), "vehicles.4", "no such follower"),
        (with_("vehicles.2.mode", "kinematic"), "vehicles.2.mode", "not overridable"),
        (with_("vehicles.2.kp", -1.0), "vehicles.2.kp", "> 0"),
        (with_("vehicles.2.desired_gap", 10.0), "vehicles.2.desired_gap", "strictly between"),
        (with_("vehicles.2", 5), "vehicles.2", "must be a mapping"),
        (with_("simulation", 5), "simulation", "must be a mapping"),
        (
            with_("cooperative.leader_speed", 1.0),
            "cooperative.leader_speed",
            "renamed to cooperative.leader_speed_weight in 0.2.0",
        ),
        (
            with_("cooperative.predecessor_accel", 0.5),
            "cooperative.predecessor_accel",
            "renamed to cooperative.predecessor_accel_gain",
        ),
    ],
)
def test_each_config_error_names_file_key_reason(data, key, reason):
    with pytest.raises(ConfigError) as info:
        parse_config(data, "demo.yaml")
    message = str(info.value)
    assert message.startswith(f"demo.yaml: {key}"), message
    assert reason in message, message
