"""ppc campaign: deterministic draws, validated runs, random leaders within bounds, faults,
Parquet rows with --resume, the report (Clopper-Pearson) and replays through ppc simulate."""

from __future__ import annotations

import json
import math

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
    load_campaign,
    random_leader_profile,
    simulate_run,
)
from ppc_embedded.sim.report import clopper_pearson_upper, summarise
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
        (0, 1000, 0.003682),  # 1 - 0.025 ** (1 / 1000)
        (0, 3, 0.7076),
        (1, 10, 0.4450),  # the tabulated exact interval 0.0025..0.4450
        (5, 100, 0.1128),  # 0.0164..0.1128
        (10, 10, 1.0),
    ],
)
def test_clopper_pearson_upper_bound_matches_known_values(k, n, upper):
    assert clopper_pearson_upper(k, n) == pytest.approx(upper, abs=5e-5)


def test_clopper_pearson_zero_violations_closed_form():
    for n in (1, 30, 1000):
        assert clopper_pearson_upper(0, n) == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-9)
    with pytest.raises(ValueError):
        clopper_pearson_upper(3, 2)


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
    assert campaign(base, "--campaign", campaign_file(tmp_path, text), "--out", out) == 1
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
    assert record["evidence"] == "ppc campaign, 2 runs"
    assert record["ok"] == (code == 0)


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
    assert summarise([row(0, 0.5), row(1, 0.4)]).ok
    assert not summarise([]).ok
    paths = plot_margins(rows, ["simulation.seed"], tmp_path)  # NaN margins do not break plots
    assert [p.name for p in paths] == ["margins.png", "margin_vs_parameters.png"]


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
