"""ppc campaign: deterministic draws, validated runs, random leaders within bounds, faults,
Parquet rows with --resume, the report (Clopper-Pearson) and replays through ppc simulate."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("distributed")
from ppc_embedded import load_config
from ppc_embedded.cli import main
from ppc_embedded.config import ConfigError
from ppc_embedded.controller import Status
from ppc_embedded.sim.campaign import (
    METRIC_COLUMNS,
    describe_space,
    load_campaign,
    random_leader_profile,
    simulate_case,
    simulate_run,
)
from ppc_embedded.sim.report import clopper_pearson_upper, runs_needed, summarise
from tests.conftest import CONFIG

pq = pytest.importorskip("pyarrow.parquet")

SMALL = """
runs: 3
seed: 5
parameters:
  platoon.vehicles: 3
  simulation.duration: 2.0
  simulation.sensor.noise: {uniform: [0.0, 0.005]}
  simulation.initial.gaps: {uniform: [3.9, 4.1], per_vehicle: true}
leaders:
  - {profile: paper}
  - {profile: random, max_speed: 5.0, max_accel: 1.0, max_jerk: 1.0}
"""

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def base(tmp_path):
    """A copy of the tuned 100 Hz PF config (verdict records land beside it, in tmp_path)."""
    path = tmp_path / "pf.yaml"
    path.write_text((CONFIG / "paper_pf_100hz.yaml").read_text())
    return path


def campaign_file(tmp_path, text=SMALL, name="small.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- Clopper-Pearson ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("k", "n", "upper"),
    [
        (0, 1000, 0.002991),  # 1 - 0.05 ** (1 / 1000): under the 0.3 % target
        (0, 300, 0.009936),  # under the 1 % target
        (0, 8, 0.3123),
        (1, 10, 0.3942),  # the tabulated one-sided 95 % bound
        (5, 100, 0.1023),
        (10, 10, 1.0),
    ],
)
def test_clopper_pearson_upper_bound_matches_known_values(k, n, upper):
    assert clopper_pearson_upper(k, n) == pytest.approx(upper, abs=5e-5)


def test_clopper_pearson_zero_violations_closed_form_and_runs_needed():
    for n in (1, 30, 1000):
        assert clopper_pearson_upper(0, n) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-9)
    with pytest.raises(ValueError):
        clopper_pearson_upper(3, 2)
    assert (runs_needed(0.01), runs_needed(0.003)) == (299, 998)
    for target in (0.01, 0.003, 0.1):
        n = runs_needed(target)
        assert clopper_pearson_upper(0, n) <= target < clopper_pearson_upper(0, n - 1)


# --- the campaign file --------------------------------------------------------------------------
def test_same_file_and_seed_give_the_same_draws_and_more_runs_extend(base, tmp_path):
    config = load_config(base)
    path = campaign_file(tmp_path)
    a = load_campaign(config, path)
    b = load_campaign(config, path, runs=10)
    other = load_campaign(config, path, seed=6)
    assert [a.case(i).values for i in range(3)] == [b.case(i).values for i in range(3)]
    assert a.case(0).values != other.case(0).values
    assert a.digest == b.digest != other.digest
    values = [b.case(i).values for i in range(10)]
    assert len({v["simulation.seed"] for v in values}) == 10
    assert {v["leader"] for v in values} == {"paper", "random"}
    for v in values:
        assert 0.0 <= v["simulation.sensor.noise"] <= 0.005
        assert len(v["simulation.initial.gaps"]) == 3
        assert all(3.9 <= g <= 4.1 for g in v["simulation.initial.gaps"])


def test_without_a_file_a_campaign_draws_vehicles_only(base):
    config = load_config(base)
    campaign = load_campaign(config, runs=4)
    assert campaign.digest == load_campaign(config, seed=1).digest  # the default seed is 1
    values = [campaign.case(i).values for i in range(4)]
    assert [sorted(v) for v in values] == [["simulation.seed"]] * 4
    assert len({v["simulation.seed"] for v in values}) == 4
    assert campaign.case(3).config().raw["simulation"]["leader"] == {"profile": "paper"}


def test_v2v_keys_are_drawn_like_any_other(base, tmp_path):
    text = "parameters: {simulation.v2v.lost_after: {uniform: [20, 100]}}"
    case = load_campaign(load_config(base), campaign_file(tmp_path, text)).case(1)
    lost = case.config().raw["simulation"]["v2v"]["lost_after"]
    assert lost == case.values["simulation.v2v.lost_after"]
    assert 20 <= lost <= 100


def test_each_run_config_is_the_base_with_the_draws(base, tmp_path):
    case = load_campaign(load_config(base), campaign_file(tmp_path)).case(1)
    config = case.config()
    assert config.vehicles == 3
    assert config.raw["simulation"]["sensor"]["noise"] == case.values["simulation.sensor.noise"]
    assert config.raw["simulation"]["seed"] == case.values["simulation.seed"]
    assert config.kp == load_config(base).kp[:3]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("runs: 0", "runs: must be an integer >= 1"),
        ("rnus: 3", "rnus: unknown key"),
        ("parameters: {simulation.sensor.nosie: 0.1}", "simulation.sensor.nosie"),
        ("parameters: {simulation.sensor.noise: {uniform: [2, 1]}}", "low 2 > high 1"),
        ("parameters: {simulation.sensor.noise: {normal: [0, 1]}}", "a distribution is"),
        ("parameters: {noise: 0.1}", "must be a dotted path"),
        ("parameters: {simulation.initial.gaps: 9.0}", "Assumption A1"),
        ("leaders: [{profile: random, max_speed: 5}]", "max_accel: a random profile needs"),
        ("faults: [{kind: brakes, vehicle: 1, start: 0, duration: 1}]", "faults.0.kind"),
        ("faults: [{kind: sensor_dropout, vehicle: 12, start: 0, duration: 1}]", "1..10"),
        ("[1, 2]", "must be a mapping"),
        ("parameters: {platoon.rate_hz.x: 1}", "parameters.platoon.rate_hz.x: rate_hz is 100.0"),
        ("parameters: {simulation.v2v.nope: 1}", "simulation.v2v.nope: unknown key"),
    ],
)
def test_bad_campaign_files_name_file_key_and_reason(base, tmp_path, text, message):
    path = campaign_file(tmp_path, text, "bad.yaml")
    with pytest.raises(ConfigError, match=r"bad\.yaml") as info:
        load_campaign(load_config(base), path)
    assert message in str(info.value)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    max_speed=st.floats(1.0, 40.0),
    max_accel=st.floats(0.1, 3.0),
    max_jerk=st.floats(0.1, 5.0),
    start=st.floats(0.0, 1.0),
)
def test_random_leader_profiles_keep_their_bounds(seed, max_speed, max_accel, max_jerk, start):
    step = 0.05
    t, v = random_leader_profile(
        np.random.default_rng(seed),
        60.0,
        max_speed=max_speed,
        max_accel=max_accel,
        max_jerk=max_jerk,
        start_speed=start * max_speed,
        step=step,
    )
    accel = np.diff(v) / step
    assert t[-1] >= 60.0
    assert v.min() >= -1e-9
    assert v.max() <= max_speed + 1e-9
    assert np.abs(accel).max() <= max_accel + 1e-9
    assert np.abs(np.diff(accel)).max() <= max_jerk * step + 1e-9
    assert v.max() - v.min() > 0  # it does move


def test_a_sensor_dropout_fault_silences_one_vehicle_for_its_window(base, tmp_path):
    text = """
runs: 1
parameters: {platoon.vehicles: 3, simulation.duration: 1.5}
faults:
  - {kind: sensor_dropout, vehicle: 2, start: 0.5, duration: 0.5}
"""
    case = load_campaign(load_config(base), campaign_file(tmp_path, text)).case(0)
    assert case.values["fault0.sensor_dropout.vehicle"] == 2
    flags = simulate_run(case).metrics.flags
    timeout = int(Status.INPUT_TIMEOUT)
    assert flags[1] & timeout  # 0.5 s silent > guards.input_timeout = 0.1 s
    assert not flags[0] & timeout
    assert not flags[2] & timeout


# --- the command --------------------------------------------------------------------------------
def campaign(*args):
    return main(["campaign", *map(str, args), "--workers", "2", "--no-progress"])


def test_campaign_writes_rows_report_and_replays_that_reproduce(base, tmp_path, capsys):
    out = tmp_path / "out"
    code = campaign(base, "--campaign", campaign_file(tmp_path), "--out", out, "--worst", "2")
    text = capsys.readouterr().out
    assert code in (0, 1)
    table = pq.read_table(out / "results.parquet")
    rows = sorted(table.to_pylist(), key=lambda r: r["run"])
    assert [r["run"] for r in rows] == [0, 1, 2]
    assert set(METRIC_COLUMNS) <= set(table.column_names)
    assert {"simulation.seed", "leader", "simulation.sensor.noise"} <= set(table.column_names)
    assert all(r["error"] is None for r in rows)
    assert all(r["vehicle_seconds"] == 3 * 2.0 for r in rows)
    assert json.loads(rows[0]["simulation.initial.gaps"])[0] == pytest.approx(
        load_campaign(load_config(base), campaign_file(tmp_path))
        .case(0)
        .values["simulation.initial.gaps"][0]
    )
    summary = summarise(rows)
    assert ("verdict: OK" in text) == summary.ok == (code == 0)
    report = (out / "report.md").read_text()
    assert "Clopper-Pearson" in report
    for name in ("margins.png", "margin_vs_parameters.png"):
        assert (out / name).stat().st_size > 1000
    assert list((out / "worst").glob("run_*_errors.png"))
    replays = sorted((out / "worst").glob("run_?????.yaml"))
    assert len(replays) == 2
    for path in replays:
        assert f"ppc simulate {path}" in text
        row = rows[int(path.stem.split("_")[1])]
        assert main(
            ["simulate", str(path), "--no-plots", "--json", "--out", str(tmp_path / "r")]
        ) in (0, 1)
        replayed = json.loads(capsys.readouterr().out)
        assert replayed["min_gap"] == pytest.approx(row["min_gap"], rel=1e-12)
        assert replayed["E_ts"] == pytest.approx(row["e_ts"], rel=1e-12)
        assert replayed["funnels_held"] == row["held"]


def test_resume_runs_only_the_missing_rows(base, tmp_path, capsys):
    out = tmp_path / "out"
    path = campaign_file(tmp_path)
    campaign(base, "--campaign", path, "--out", out, "--runs", "2")
    first = {r["run"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    assert campaign(base, "--campaign", path, "--out", out, "--runs", "3") == 2  # exists
    assert "use --resume" in capsys.readouterr().err
    campaign(base, "--campaign", path, "--out", out, "--runs", "3", "--resume")
    assert "(2 already in" in capsys.readouterr().err
    rows = {r["run"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    assert sorted(rows) == [0, 1, 2]
    for run in (0, 1):  # kept, not re-run
        assert rows[run]["wall_s"] == first[run]["wall_s"]
    # fewer runs report on fewer, but keep every row in the file
    assert campaign(base, "--campaign", path, "--out", out, "--runs", "1", "--resume") in (0, 1)
    assert "1 runs, 1 completed" in capsys.readouterr().out
    assert len(pq.read_table(out / "results.parquet")) == 3
    # another scenario space in the same file is refused
    assert campaign(base, "--campaign", path, "--out", out, "--seed", "9", "--resume") == 2
    assert "holds another campaign" in capsys.readouterr().err


def test_a_crashing_simulation_is_a_failed_row_not_a_lost_campaign(base, tmp_path, capsys):
    text = """
runs: 2
parameters: {platoon.vehicles: 2, simulation.duration: 1.0}
leaders: [{profile: csv, path: no_such_leader.csv}]
"""
    out = tmp_path / "out"
    path = campaign_file(tmp_path, text)
    assert campaign(base, "--campaign", path, "--out", out, "--keep-going") == 1
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == 2
    assert all("no_such_leader.csv" in r["error"] for r in rows)
    assert all(math.isnan(r["margin"]) for r in rows)
    assert "2 failed" in capsys.readouterr().out


def test_verdict_record_only_on_request_and_states_the_campaign_size(base, tmp_path):
    from ppc_embedded.verdict import record_path

    path = campaign_file(tmp_path, SMALL.replace("  platoon.vehicles: 3\n", ""))
    assert campaign(base, "--campaign", path, "--out", tmp_path / "a", "--runs", "2") in (0, 1)
    assert not record_path(base).exists()
    code = campaign(base, "--campaign", path, "--out", tmp_path / "b", "--runs", "2", "--verdict")
    record = json.loads(record_path(base).read_text())
    assert (
        record["evidence"].startswith("ppc campaign: small.yaml ")
        and "2 runs" in record["evidence"]
    )
    assert code == 1 and record["ok"] is False  # 2 runs never reach the 1 % target
    assert record["verdict"] in ("NO", "INSUFFICIENT") and record["kind"] == "campaign"
    (entry,) = record["campaigns"]
    assert entry["runs"] == 2 and entry["target"] == 0.01 and entry["file"] == "small.yaml"
    assert entry["space"]["leaders"][0] == {"profile": "paper"} and "N = 10" in entry["summary"]


def test_summary_orders_failures_first_and_needs_every_run_clean(tmp_path):
    from ppc_embedded.sim.report import plot_margins

    def row(run, margin, held=True, error=None):
        return {
            "run": run,
            "margin": margin,
            "held": held,
            "gaps_ok": True,
            "error": error,
            "simulation.seed": run,
        }

    rows = [row(0, 0.5), row(1, math.nan, held=False), row(2, 0.02), row(3, math.nan, error="X")]
    s = summarise(rows, margin=0.05)
    assert s.worst == [3, 1, 2, 0]
    assert (s.completed, s.errors, s.violations, s.thin) == (3, [3], [1], [2])
    assert not s.ok
    assert s.upper_95 == pytest.approx(clopper_pearson_upper(1, 3))
    assert s.verdict == "NO"
    clean = summarise([row(0, 0.5), row(1, 0.4)])  # clean, but 2 runs bound it by 0.78 only
    assert clean.verdict == "INSUFFICIENT" and not clean.ok
    assert "verdict: not enough runs for the target" in clean.format()
    assert "299 runs without a violation" in clean.format()
    assert summarise([row(0, 0.5), row(1, 0.4)], target=0.8).ok
    assert not summarise([]).ok
    paths = plot_margins(rows, ["simulation.seed"], tmp_path)  # NaN margins do not break plots
    assert [p.name for p in paths] == ["margins.png"]  # a seed is not a physical parameter
    for r, leader, delay in zip(rows, ["paper", "stop"] * 2, [0.1, 0.2, 0.3, 0.1], strict=True):
        r.update({"leader": leader, "simulation.v2v.delay": delay, "min_gap": 3.9})
    paths = plot_margins(rows, ["simulation.seed", "leader", "simulation.v2v.delay"], tmp_path)
    assert [p.name for p in paths] == [
        "margins.png",
        "margin_vs_parameters.png",
        "min_gap_vs_parameters.png",
    ]


def test_eight_clean_runs_say_not_enough_runs_and_no_ok_record(base, tmp_path, capsys):
    """Issue 20: 8 runs without a violation bound the violation probability by 0.312 only, far
    above the 1 % target: the verdict says so, the exit status is 1, the record is not OK."""
    from ppc_embedded.verdict import record_path, verify_verdict

    text = "parameters: {platoon.vehicles: 2, simulation.duration: 3.0}"
    path = campaign_file(tmp_path, text, "eight.yaml")
    code = campaign(base, "--campaign", path, "--out", tmp_path / "o", "--runs", "8", "--verdict")
    out = capsys.readouterr().out
    assert "violation probability <= 0.312" in out and "target 0.01" in out
    assert "verdict: not enough runs for the target" in out and "verdict: OK" not in out
    record = json.loads(record_path(base).read_text())
    assert code == 1 and record["verdict"] == "INSUFFICIENT" and record["ok"] is False
    verdict = verify_verdict(load_config(base))
    assert not verdict.ok and "not enough runs" in verdict.message
    code = campaign(
        base, "--campaign", path, "--out", tmp_path / "o", "--resume", "--target", "0.5"
    )
    assert code == 0 and "verdict: OK" in capsys.readouterr().out


def test_ctrl_c_keeps_the_finished_rows_for_resume(base, tmp_path, monkeypatch, capsys):
    from ppc_embedded.sim import runner
    from ppc_embedded.sim.runner import Result

    def one_then_ctrl_c(function, items, *, on_result, **options):
        on_result(Result(0, function(items[0]), None, 0.5))
        raise KeyboardInterrupt

    out = tmp_path / "out"
    path = campaign_file(tmp_path)
    monkeypatch.setattr(runner, "run_many", one_then_ctrl_c)
    assert campaign(base, "--campaign", path, "--out", out) == 130
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [(r["run"], r["wall_s"]) for r in rows] == [(0, 0.5)]
    assert not list(out.glob("*.partial"))
    monkeypatch.undo()
    assert campaign(base, "--campaign", path, "--out", out, "--resume") in (0, 1)
    assert "(1 already in" in capsys.readouterr().err
    assert len(pq.read_table(out / "results.parquet")) == 3


def test_sigterm_keeps_the_finished_rows_as_ctrl_c_does(base, tmp_path, monkeypatch):
    """A campaign stopped by SIGTERM (kill, systemd, a CI timeout; a background job ignores
    SIGINT) keeps its finished rows in a readable results.parquet, and restores the handler."""
    import os
    import signal

    from ppc_embedded.sim import runner
    from ppc_embedded.sim.runner import Result

    def one_then_sigterm(function, items, *, on_result, **options):
        on_result(Result(0, function(items[0]), None, 0.5))
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not stop the campaign")

    def unhandled(signum, frame):  # the test's own handler: the campaign must replace it
        pass

    out = tmp_path / "out"
    monkeypatch.setattr(runner, "run_many", one_then_sigterm)
    previous = signal.signal(signal.SIGTERM, unhandled)
    try:
        assert campaign(base, "--campaign", campaign_file(tmp_path), "--out", out) == 130
        assert signal.getsignal(signal.SIGTERM) is unhandled
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert [r["run"] for r in pq.read_table(out / "results.parquet").to_pylist()] == [0]
    assert not list(out.glob("*.partial"))


def test_replay_simulates_one_run_with_its_faults_and_plots_it(base, tmp_path, capsys):
    text = """
runs: 2
parameters: {platoon.vehicles: 2, simulation.duration: 1.0}
faults: [{kind: sensor_dropout, vehicle: 1, start: 0.2, duration: 0.3}]
"""
    out = tmp_path / "out"
    code = campaign(base, "--campaign", campaign_file(tmp_path, text), "--out", out, "--replay", 1)
    assert code in (0, 1)
    text = capsys.readouterr().out
    assert "run 1: " in text
    assert "fault0.sensor_dropout.vehicle=1" in text
    assert (out / "replay" / "run_00001_errors.png").exists()
    assert not (out / "results.parquet").exists()  # a replay runs nothing else


def test_without_dask_one_clear_line(base, tmp_path, monkeypatch, capsys):
    from ppc_embedded.sim import runner

    def missing():
        raise runner.MissingDependency(f"dask.distributed is not installed: {runner.INSTALL_HINT}")

    monkeypatch.setattr(runner, "_distributed", missing)
    assert campaign(base, "--campaign", campaign_file(tmp_path), "--out", tmp_path / "o") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (
        "ppc campaign: dask.distributed is not installed: pip install 'ppc-embedded[sim]'"
    )


# --- certification of the shipped configs --------------------------------------------------------
def test_every_shipped_config_has_a_certification_that_loads():
    from ppc_embedded.resources import shipped_configs, shipped_path
    from ppc_embedded.sim.campaign import certification

    plan = certification()
    assert sorted(plan) == shipped_configs()
    assert {n for n, e in plan.items() if e["purpose"] == "research"} == {
        "paper_pf.yaml",
        "paper_bd.yaml",
        "ir_robots.yaml",
    }
    for name, entry in plan.items():
        for file in entry["campaigns"]:
            campaign = load_campaign(
                load_config(shipped_path(name)), shipped_path(f"campaigns/{file}")
            )
            assert campaign.runs >= 20
    road = {
        f: load_campaign(
            load_config(shipped_path("large_pf_100hz.yaml")), shipped_path(f"campaigns/{f}")
        )
        for f in ("road_n150.yaml", "road_n25.yaml")
    }
    assert (road["road_n150.yaml"].runs, road["road_n150.yaml"].target) == (300, 0.01)
    assert (road["road_n25.yaml"].runs, road["road_n25.yaml"].target) == (1000, 0.003)
    described = describe_space(road["road_n25.yaml"])  # the record's scenario space
    assert described.startswith("N = 25, ") and "vehicles" not in described
    for campaign in road.values():  # the space: 10 Hz, 100-300 ms, 20 % GE bursts of 3
        p = campaign.parameters
        assert p["simulation.v2v.rate_hz"].values == (10.0,)
        assert p["simulation.v2v.delay"].kind == "uniform" and p["simulation.v2v.delay"].values == (
            0.1,
            0.3,
        )
        assert (p["simulation.v2v.loss"].values, p["simulation.v2v.burst"].values) == (
            (0.2,),
            (3.0,),
        )
        assert {"emergency_stop", "hard_brake", "accelerate", "traffic_wave", "stop_and_go"} <= {
            entry["profile"] for entry in campaign.leaders
        }
        assert clopper_pearson_upper(0, campaign.runs) <= campaign.target


def test_road_leaders_are_drawn_per_run_and_recorded(base, tmp_path):
    text = """
runs: 40
leaders:
  - {profile: traffic_wave, frequency: {uniform: [0.05, 0.3]}, amplitude: {uniform: [1, 3]}}
  - {profile: emergency_stop, decel: 6.0}
"""
    campaign = load_campaign(load_config(base), campaign_file(tmp_path, text))
    values = [campaign.case(i).values for i in range(40)]
    waves = [v for v in values if v["leader"] == "traffic_wave"]
    stops = [v for v in values if v["leader"] == "emergency_stop"]
    assert waves and stops and all(v["leader.decel"] == 6.0 for v in stops)
    assert all(
        0.05 <= v["leader.frequency"] <= 0.3 and 1 <= v["leader.amplitude"] <= 3 for v in waves
    )
    assert len({v["leader.frequency"] for v in waves}) == len(waves)
    leader = campaign.case(values.index(waves[0])).config().raw["simulation"]["leader"]
    assert leader == {
        "profile": "traffic_wave",
        "frequency": waves[0]["leader.frequency"],
        "amplitude": waves[0]["leader.amplitude"],
    }
    assert "traffic_wave (frequency U[0.05, 0.3], amplitude U[1, 3])" in describe_space(campaign)
    for bad, message in (
        ("leaders: [{profile: emergency_stop, to_speed: 3}]", "leaders.0.to_speed: unknown key"),
        ("leaders: [{profile: traffic_wave, amplitude: {uniform: [30, 40]}}]", "leader.amplitude"),
        ("target: 1.5", "target: must be in (0, 1)"),
    ):
        with pytest.raises(ConfigError, match=re.escape(message)):
            load_campaign(load_config(base), campaign_file(tmp_path, bad, "bad.yaml"))


def test_a_run_records_its_collision_and_physical_parameters(base, tmp_path):
    text = """
parameters: {platoon.vehicles: 3, simulation.duration: 50.0}
leaders: [{profile: emergency_stop}]
"""
    case = load_campaign(load_config(base), campaign_file(tmp_path, text)).case(0)
    row = simulate_case(case)
    assert row["leader_peak_decel"] == pytest.approx(6.0, abs=0.01)
    assert row["leader_peak_accel"] == pytest.approx(1.0, abs=0.01)
    assert 500 <= row["mass_min"] <= row["mass_max"] <= 1500
    assert row["collision"] == (row["min_gap"] <= 0.2) and 1 <= row["min_gap_vehicle"] <= 3


def test_certify_runs_each_configs_campaigns_and_writes_one_record(tmp_path, monkeypatch, capsys):
    """``ppc campaign --certify``: every campaign of the manifest for that config, one record
    from all of them (here: one campaign OK at its lax target, one with too few runs: the record
    says INSUFFICIENT), the scenario spaces in it, ``ppc config list`` showing both."""
    from ppc_embedded import resources
    from ppc_embedded.verdict import record_path

    shipped = tmp_path / "shipped"
    (shipped / "campaigns").mkdir(parents=True)
    config = load_config(CONFIG / "paper_pf_100hz.yaml").replace(vehicles=2)
    (shipped / "a.yaml").write_text(json.dumps(dict(config.raw)))
    small = "parameters: {simulation.duration: 2.0}\nleaders: [{profile: constant, speed: 0}]\n"
    (shipped / "campaigns" / "lax.yaml").write_text("runs: 2\ntarget: 0.9\n" + small)
    (shipped / "campaigns" / "strict.yaml").write_text("runs: 2\n" + small)
    manifest = "a.yaml: {purpose: vehicle, campaigns: [lax.yaml, strict.yaml]}\n"
    (shipped / "campaigns" / "certify.yaml").write_text(manifest)
    monkeypatch.setattr(resources, "shipped_path", lambda name: shipped / name)
    args = ["campaign", "--certify", "--workers", "1", "--no-progress", "--out", tmp_path / "o"]
    assert main([str(a) for a in args]) == 1
    out = capsys.readouterr().out
    assert "a.yaml: INSUFFICIENT (vehicle)" in out
    record = json.loads(record_path(shipped / "a.yaml").read_text())
    assert [c["file"] for c in record["campaigns"]] == ["lax.yaml", "strict.yaml"]
    assert [c["verdict"] for c in record["campaigns"]] == ["OK", "INSUFFICIENT"]
    assert record["verdict"] == "INSUFFICIENT" and record["kind"] == "campaign"
    assert (tmp_path / "o" / "a" / "strict" / "report.md").exists()
    listed = resources.describe("a.yaml").splitlines()
    assert len(listed) == 3 and listed[1].strip().startswith("lax.yaml: OK, 2 runs")
    assert main(["campaign", "--certify", "--target", "0.5"]) == 2  # the manifest's targets
    # a first campaign that says NO: the others are not run (the record is NO whatever they say)
    assert main([str(a) for a in (*args, "--force", "--margin", "1.01")]) == 1  # all thin
    record = json.loads(record_path(shipped / "a.yaml").read_text())
    assert [c["verdict"] for c in record["campaigns"]] == ["NO", "NOT RUN"]
    assert record["verdict"] == "NO" and "strict.yaml not run" in record["evidence"]
    (shipped / "campaigns" / "certify.yaml").write_text("{}")
    with pytest.raises(ConfigError, match=r"no certification for a\.yaml"):
        from ppc_embedded.sim.campaign import certification

        certification()


def test_a_campaign_stops_at_the_first_run_that_makes_it_no(base, tmp_path, capsys):
    """Every run keeps less than the required 99 % margin: the first finished one makes the
    verdict NO, the rest are cancelled (the verdict is the full campaign's: NO); --keep-going
    runs them all; --resume from the stopped file does not run more."""
    text = "runs: 12\nparameters: {platoon.vehicles: 2, simulation.duration: 2.0}"
    path = campaign_file(tmp_path, text, "thin.yaml")
    args = ("--campaign", path, "--margin", "0.99")
    assert campaign(base, *args, "--out", tmp_path / "a") == 1
    out = capsys.readouterr().out
    rows = pq.read_table(tmp_path / "a" / "results.parquet").to_pylist()
    assert 1 <= len(rows) < 12 and "stopped early" in out and "verdict: NO" in out
    assert campaign(base, *args, "--out", tmp_path / "a", "--resume") == 1
    assert len(pq.read_table(tmp_path / "a" / "results.parquet").to_pylist()) == len(rows)
    capsys.readouterr()
    assert campaign(base, *args, "--out", tmp_path / "b", "--keep-going") == 1
    assert len(pq.read_table(tmp_path / "b" / "results.parquet").to_pylist()) == 12
    assert "stopped early" not in capsys.readouterr().out


def test_a_csv_leader_of_a_config_given_by_a_relative_path_is_found(monkeypatch):
    """`ppc campaign config/ardupilot_rover_20hz.yaml` (relative, from the checkout): every run
    failed with 'config/config/ardupilot_rover_leader.csv: cannot read the leader profile'."""
    monkeypatch.chdir(ROOT)
    campaign = load_campaign(load_config("config/ardupilot_rover_20hz.yaml"), runs=1)
    case = campaign.case(0)
    path = Path(case.raw["simulation"]["leader"]["path"])
    assert path.is_absolute() and path.is_file()
    assert case.config().vehicles == 4  # it loads: the leader profile is read
