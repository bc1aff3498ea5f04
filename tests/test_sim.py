"""The simulator: batch path == per-vehicle controllers, models, step halving, the CLI."""

import dataclasses
import json
import math

import numpy as np
import pytest

from ppc_embedded import ConfigError, parse_config
from ppc_embedded.cli import main
from ppc_embedded.sim.batch import BatchController
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.models import CsvLeader, PaperLeader, build_plant
from ppc_embedded.sim.scenario import simulation_spec
from tests.conftest import CONFIG


def config_for(architecture, mode, n, rate_limit=None, output=None, seed=0):
    rng = np.random.default_rng(seed)
    return parse_config(
        {
            "platoon": {
                "vehicles": n,
                "architecture": architecture,
                "mode": mode,
                "rate_hz": 100,
                "desired_gap": 4.0,
                "collision_gap": 0.2,
                "connectivity_gap": 7.8,
            },
            "funnel": {"rho_inf": 0.05, "decay": 0.3},
            "gains": {"kp": 2.0, "kv": 50.0},
            "limits": {"output": output, "rate": rate_limit},
            "vehicles": {
                i: {"desired_gap": float(rng.uniform(3, 5)), "kp": float(rng.uniform(0.5, 3))}
                for i in range(1, n + 1)
            },
        }
    )


@pytest.mark.parametrize("architecture", ["pf", "bd"])
@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
@pytest.mark.parametrize(("rate_limit", "output"), [(None, None), (200.0, 3.0)])
def test_batch_equals_n_vehicle_controllers(architecture, mode, rate_limit, output):
    n = 12
    config = config_for(architecture, mode, n, rate_limit, output)
    batch = BatchController(config)
    vehicles = [config.controller(i) for i in range(1, n + 1)]
    rng = np.random.default_rng(5)
    desired = np.array([f.desired_gap for f in config.funnels])
    saw_flags = 0
    for k in range(60):
        t = 0.01 * k
        # mostly inside the funnel, sometimes far outside (clamped), both sides
        gaps = desired + rng.normal(0, 0.8 if k % 7 else 6.0, n)
        gaps = np.clip(gaps, 0.0, None)
        rear = np.clip(np.append(gaps[1:], 0.0) + rng.normal(0, 0.01, n), 0.0, None)
        speeds = rng.normal(0, 0.3, n)
        out = batch.step(t, gaps, rear, speeds)
        expected = [
            c.step(t, float(gaps[i]), float(rear[i]), float(speeds[i]))
            for i, c in enumerate(vehicles)
        ]
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(batch.flags, [c.flags for c in vehicles])
        saw_flags |= int(np.bitwise_or.reduce(batch.flags))
    assert saw_flags & 1  # clamping was exercised
    if output is not None:
        assert saw_flags & 2 and saw_flags & 4  # saturation and rate limit too


def test_paper_leader_profile_is_continuous():
    leader = PaperLeader()
    for t in (50.0, 70.0, 80.0, 90.0):
        assert leader.speed(t - 1e-9) == pytest.approx(leader.speed(t + 1e-9), abs=1e-6)
    assert leader.speed(0.0) == 0.0 and leader.speed(60.0) == 25.0 and leader.speed(85) == 15.0
    assert leader.speed(90.0) == pytest.approx(15.0) and leader.speed(120.0) == pytest.approx(
        17.5 - 2.5 * math.cos(15.0)
    )


def test_csv_leader(tmp_path):
    path = tmp_path / "v.csv"
    path.write_text("t,v\n0,0\n10,1.0\n20,1.0\n")
    leader = CsvLeader(path)
    assert leader.speed(5.0) == pytest.approx(0.5) and leader.speed(99.0) == 1.0
    path.write_text("t,v\n0,0\n10,x\n")
    with pytest.raises(ConfigError, match=r"v\.csv:3"):
        CsvLeader(path)
    path.write_text("0,0\n0,1\n")
    with pytest.raises(ConfigError, match="strictly increasing"):
        CsvLeader(path)


def test_a_missing_csv_leader_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"missing\.csv: cannot read the leader profile"):
        CsvLeader(tmp_path / "missing.csv")


def test_csv_leader_from_config(tmp_path, robots):
    (tmp_path / "profile.csv").write_text("0,0.3\n100,0.3\n")
    cfg = parse_config(
        {**robots.raw, "simulation": {"leader": {"profile": "csv", "path": "profile.csv"}}},
        str(tmp_path / "x.yaml"),
    )
    plant, _ = build_plant(cfg)
    assert plant.leader.speed(50.0) == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("section", "key"),
    [
        ({"duration": 0}, "simulation.duration"),
        ({"duration": float("inf")}, "simulation.duration"),
        ({"leader": {"profile": "constant", "speed": float("nan")}}, "simulation.leader.speed"),
        ({"integrator": "euler"}, "simulation.integrator"),
        ({"leader": {"profile": "sine"}}, "simulation.leader.profile"),
        ({"leader": {"profile": "csv"}}, "simulation.leader.path"),
        ({"initial": {"gaps": [0.01, 0.2, 0.2, 0.2]}}, "simulation.initial.gaps"),
        ({"initial": {"speeds": [0.0]}}, "simulation.initial.speeds"),
        ({"vehicle": {"mass": [10, 1]}}, "simulation.vehicle.mass"),
        ({"vehicle": {"wheels": 4}}, "simulation.vehicle.wheels"),
        ({"sensor": {"dropout": 1.0}}, "simulation.sensor.dropout"),
        ({"sensor": {"noise": -1}}, "simulation.sensor.noise"),
        ({"steps": 3}, "simulation.steps"),
    ],
)
def test_simulation_section_errors(robots, section, key):
    cfg = parse_config({**robots.raw, "simulation": section}, "r.yaml")
    with pytest.raises(ConfigError, match=rf"r\.yaml: {key}"):
        simulation_spec(cfg)


def test_closed_loop_smoke_paper_pf_funnels_hold(paper_pf):
    """N = 10 PF, the paper's gains at 5 kHz, per-vehicle controllers, first 10 s."""
    spec = dataclasses.replace(simulation_spec(paper_pf), duration=10.0)
    result = simulate(paper_pf, spec, backend="vehicles")
    m = result.metrics
    assert m.funnel_held.all() and (m.position_margin > 0).all()
    assert m.min_gap.min() > paper_pf.collision_gap and m.max_gap.max() < 7.8
    assert not m.flags.any()
    lower, upper = result.funnel_bounds()
    assert ((result.e_p > lower) & (result.e_p < upper)).all()


def test_sampled_loss_of_funnel_is_reported(paper_pf):
    """The paper's PF gains at 500 Hz: the sampled loop leaves the funnel, and says so."""
    cfg = paper_pf.replace(rate_hz=500)
    spec = dataclasses.replace(simulation_spec(cfg), duration=10.0)
    m = simulate(cfg, spec).metrics
    assert not m.funnel_held.all()
    assert np.nanmin(m.first_violation) < 10.0
    assert m.flags.any()


@pytest.mark.parametrize("name", ["paper_pf", "paper_bd"])
def test_halving_the_plant_step_changes_metrics_by_under_1_percent(request, name):
    cfg = request.getfixturevalue(name)
    spec = dataclasses.replace(simulation_spec(cfg), duration=15.0)
    coarse = simulate(cfg, spec).metrics
    fine = simulate(cfg, dataclasses.replace(spec, substeps=2)).metrics
    for key in ("e_ts", "e_ss"):
        assert getattr(fine, key) == pytest.approx(getattr(coarse, key), rel=0.01), key
    for key in ("max_abs_output", "min_gap", "max_gap", "position_margin"):
        np.testing.assert_allclose(getattr(fine, key), getattr(coarse, key), rtol=0.01, err_msg=key)


def test_sensor_model_noise_quantisation_dropout_range(robots):
    from ppc_embedded.sim.models import RangeSensor
    from ppc_embedded.sim.scenario import SensorSpec

    rng = np.random.default_rng(0)
    sensor = RangeSensor(
        SensorSpec(
            noise=0.002, quantisation=0.001, dropout=0.2, min_range=0.05, max_range=0.65, rate_hz=20
        ),
        rng,
    )
    true = np.full(4000, 0.3)
    first = sensor.measure(0.0, true)
    assert sensor.measure(0.04, true) is first  # held until the next 20 Hz sample
    valid = first[~np.isnan(first)]
    assert 0.7 < valid.size / true.size < 0.9
    assert np.allclose(valid, np.round(valid, 3)) and 0.001 < valid.std() < 0.003
    assert np.isnan(sensor.measure(0.05, np.full(3, 0.7))).all()
    assert np.isnan(sensor.measure(0.10, np.full(3, 0.01))).all()


def test_simulate_cli_writes_summary_plots_and_run(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "simulate",
            str(CONFIG / "ir_robots.yaml"),
            "--duration",
            "3",
            "--rate",
            "50",
            "--out",
            str(out),
            "--json",
            "--format",
            "csv",
        ]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == (0 if summary["funnels_held"] else 1)
    assert summary["vehicles"] == 4 and len(summary["per_vehicle"]) == 4
    for name in ("run.csv", "errors.png", "inputs.png", "gaps.png"):
        assert (out / name).stat().st_size > 1000, name
    data = np.genfromtxt(out / "run.csv", delimiter=",", names=True)
    assert data["t"][-1] == pytest.approx(3.0) and "gap4" in data.dtype.names
    code = main(
        [
            "simulate",
            str(CONFIG / "ir_robots.yaml"),
            "--duration",
            "1",
            "--vehicles",
            "2",
            "--out",
            str(out),
            "--format",
            "npz",
            "--no-plots",
        ]
    )
    assert np.load(out / "run.npz")["outputs"].shape[1] == 2
    assert "N=2" in capsys.readouterr().out


def test_cli_reports_config_errors(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text((CONFIG / "ir_robots.yaml").read_text().replace("vehicles: 4", "vehicles: 0"))
    assert main(["simulate", str(bad)]) == 2
    assert "platoon.vehicles" in capsys.readouterr().err


def test_input_constraint_is_flagged_and_reported(paper_pf):
    """|u| <= 8 kN on the paper's PF set-up: the force cannot follow the leader's acceleration.

    The library clips the output and raises SATURATED on those ticks; when the funnel is then
    lost it raises FUNNEL_VIOLATION, the summary reports which vehicles and when, and
    `ppc check` refuses the config ("the output reaches limits.output ...").
    """
    from ppc_embedded.sim.check import check_config

    cfg = paper_pf.replace("limits", output=8000.0)
    spec = dataclasses.replace(simulation_spec(cfg), duration=20.0)
    result = simulate(cfg, spec)
    m = result.metrics
    saturated = (m.flags & 2) != 0
    assert saturated.any() and (np.abs(result.outputs) <= 8000.0).all()
    lost = ~m.funnel_held
    assert lost.any() and (lost <= saturated).all()  # only saturated vehicles lost the funnel
    assert ((m.flags[lost] & 1) != 0).all()
    report = check_config(cfg.replace("simulation", duration=20.0), seeds=1)
    assert not report.ok and any("reaches limits.output" in r for r in report.reasons)


def test_plot_works_on_a_recording_and_on_a_simulation(tmp_path, capsys, robots):
    """`ppc plot` on a sim run.csv reproduces the simulation's own verdict and extremes."""
    out = tmp_path / "sim"
    main(
        [
            "simulate",
            str(CONFIG / "ir_robots.yaml"),
            "--duration",
            "4",
            "--out",
            str(out),
            "--json",
            "--format",
            "csv",
            "--no-plots",
        ]
    )
    simulated = json.loads(capsys.readouterr().out)
    code = main(["plot", str(CONFIG / "ir_robots.yaml"), str(out / "run.csv"), "--json"])
    replayed = json.loads(capsys.readouterr().out)
    assert code == (0 if replayed["funnels_held"] else 1)
    assert replayed["funnels_held"] == simulated["funnels_held"]
    assert replayed["min_gap"] == pytest.approx(simulated["min_gap"], abs=2e-3)
    assert replayed["max_abs_output"] == pytest.approx(simulated["max_abs_output"], rel=1e-6)
    for name in ("errors.png", "inputs.png", "gaps.png"):
        assert (out / name).stat().st_size > 1000
    assert main(["plot", str(CONFIG / "paper_pf.yaml"), str(out / "run.csv")]) == 2
    assert "not a run of" in capsys.readouterr().err


def test_vehicle_draws_follow_the_configured_ranges(paper_pf):
    from ppc_embedded.sim.models import DynamicVehicles

    spec = simulation_spec(paper_pf).vehicle
    first = DynamicVehicles.draw(1000, spec, np.random.default_rng(7))
    again = DynamicVehicles.draw(1000, spec, np.random.default_rng(7))
    np.testing.assert_array_equal(first.mass, again.mass)  # a seed fixes the draw
    assert first.mass.min() >= 500 and first.mass.max() <= 1500
    assert first.amplitude.min() >= 1000 and first.amplitude.max() <= 1500
    assert 2 * np.pi <= first.frequency.min() and first.frequency.max() <= 4 * np.pi
    assert first.mass.std() > 200  # uniform over [500, 1500], not a constant
    np.testing.assert_allclose(first.drag(np.array([2.0] * 1000)), -(50 * 2 + 25 * 4))


def test_accurate_mode_agrees_with_a_fast_sampled_loop(paper_pf):
    """Continuous time (solve_ivp) against the 5 kHz sampled loop, first 5 s of the paper's PF."""
    spec = dataclasses.replace(simulation_spec(paper_pf), duration=5.0)
    sampled = simulate(paper_pf, spec).metrics
    accurate_result = simulate(paper_pf, dataclasses.replace(spec, integrator="accurate"))
    accurate = accurate_result.metrics
    assert accurate_result.integrator == "accurate" and accurate.funnel_held.all()
    assert accurate.e_ts == pytest.approx(sampled.e_ts, rel=0.01)
    np.testing.assert_allclose(accurate.max_gap, sampled.max_gap, rtol=1e-3)
    np.testing.assert_allclose(accurate.position_margin, sampled.position_margin, atol=2e-3)


def test_progress_is_reported_up_to_completion(robots):
    seen = []
    spec = dataclasses.replace(simulation_spec(robots), duration=2.0)
    simulate(robots, spec, progress=seen.append)
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) > 10


@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
def test_batch_bd_with_shared_ideal_sensors_equals_n_controllers(mode):
    """rear_gaps=None (what simulate uses for BD with ideal sensors): follower i+1's front term
    is reused as vehicle i's rear term; equal to N controllers fed rear_gap = gaps[i]."""
    n = 9
    config = config_for("bd", mode, n, output=5.0)
    batch = BatchController(config)
    vehicles = [config.controller(i) for i in range(1, n + 1)]
    rng = np.random.default_rng(11)
    desired = np.array([f.desired_gap for f in config.funnels])
    for k in range(40):
        t = 0.02 * k
        gaps = np.clip(desired + rng.normal(0, 1.0, n), 0.0, None)
        speeds = rng.normal(0, 0.3, n)
        out = batch.step(t, gaps, None, speeds)
        rear = np.append(gaps[1:], np.nan)
        expected = [
            c.step(t, float(gaps[i]), float(rear[i]), float(speeds[i]))
            for i, c in enumerate(vehicles)
        ]
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(batch.flags, [c.flags for c in vehicles])
