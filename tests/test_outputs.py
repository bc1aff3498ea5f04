"""ppc simulate / ppc plot outputs: recording rate, NPZ/Parquet/CSV run files, decimated plots,
string stability in the summary."""

import builtins
import json

import numpy as np
import pytest

from ppc_embedded import load_config
from ppc_embedded.cli import main
from ppc_embedded.config import ConfigError
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.plots import envelope, plot_result
from ppc_embedded.sim.runfile import pyarrow_modules, read_run, write_run_file
from tests.conftest import CONFIG

ROBOTS = str(CONFIG / "ir_robots.yaml")


def _simulate(tmp_path, capsys, *extra):
    """12 s: past t_s = 10 s, so that the string metrics exist."""
    code = main(["simulate", ROBOTS, "--duration", "12", "--out", str(tmp_path), "--json", *extra])
    summary = json.loads(capsys.readouterr().out)
    assert code == (0 if summary["funnels_held"] else 1)
    return summary


def test_simulate_writes_npz_by_default_with_string_metrics(tmp_path, capsys):
    summary = _simulate(tmp_path, capsys, "--record-hz", "10")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "errors.png",
        "gaps.png",
        "inputs.png",
        "run.npz",
        "string.png",
    ]
    run = read_run(tmp_path / "run.npz")
    assert len(run["t"]) == 121 and run["t"][-1] == pytest.approx(12.0)  # 10 Hz, not 50 Hz
    n = summary["vehicles"]
    assert len(summary["peak_error"]) == n and len(summary["peak_output"]) == n
    assert summary["amplification_inf"] >= 1.0 and summary["amplification_l2"] >= 1.0
    assert isinstance(summary["string_stable"], bool)
    assert summary["per_vehicle"][0]["peak_error"] == summary["peak_error"][0]


def test_metrics_see_every_tick_whatever_the_recording_rate(tmp_path, capsys):
    slow = _simulate(tmp_path / "a", capsys, "--record-hz", "2", "--no-plots")
    fast = _simulate(tmp_path / "b", capsys, "--record-hz", "50", "--no-plots")
    for key in ("min_gap", "max_gap", "max_abs_output", "E_ts", "E_ss", "peak_error"):
        assert slow[key] == fast[key], key
    assert len(read_run(tmp_path / "a" / "run.npz")["t"]) == 25


def test_text_summary_has_the_string_verdict(tmp_path, capsys):
    assert main(["simulate", ROBOTS, "--duration", "12", "--out", str(tmp_path)]) in (0, 1)
    out = capsys.readouterr().out
    assert "max_i ||e_i||_inf / ||e_1||_inf" in out and "peak|e|" in out
    assert "string stable" in out or "STRING UNSTABLE" in out


def test_record_rate_must_be_positive(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["simulate", ROBOTS, "--record-hz", "0", "--out", str(tmp_path)])
    assert "must be a finite number > 0" in capsys.readouterr().err


@pytest.fixture
def short_run(robots):
    config = robots.replace("simulation", duration=2.0)
    return simulate(config, record_hz=25.0)


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".parquet"])
def test_run_files_round_trip(short_run, tmp_path, suffix):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    r = short_run
    path = write_run_file(tmp_path / f"run{suffix}", r.t, r.positions, r.speeds, r.outputs, r.flags)
    run = read_run(path)
    np.testing.assert_allclose(run["t"], r.t)
    np.testing.assert_allclose(run["p"], r.positions, atol=1e-5)
    np.testing.assert_allclose(run["gap"], r.gaps, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(run["u"], r.outputs, rtol=1e-6)
    np.testing.assert_array_equal(run["flags"], r.flags)


def test_npz_before_the_compact_layout_still_loads(short_run, tmp_path):
    r = short_run
    path = tmp_path / "old.npz"
    np.savez_compressed(
        path, t=r.t, positions=r.positions, speeds=r.speeds, outputs=r.outputs, flags=r.flags
    )
    run = read_run(path)
    np.testing.assert_array_equal(run["p"], r.positions)
    np.testing.assert_array_equal(run["gap"], r.gaps)


def test_parquet_without_pyarrow_says_how_to_install(monkeypatch, tmp_path, capsys):
    real_import = builtins.__import__

    def no_pyarrow(name, *args, **kwargs):
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    with pytest.raises(ConfigError, match="Parquet needs pyarrow"):
        pyarrow_modules()
    assert main(["simulate", ROBOTS, "--format", "parquet", "--out", str(tmp_path)]) == 2
    assert "Parquet needs pyarrow" in capsys.readouterr().err
    assert not (tmp_path / "run.parquet").exists()


def test_plot_reads_npz_and_csv_runs_alike(tmp_path, capsys):
    for fmt in ("npz", "csv"):
        _simulate(tmp_path / fmt, capsys, "--format", fmt, "--no-plots")
    summaries = {}
    for fmt in ("npz", "csv"):
        out = tmp_path / f"plots-{fmt}"
        run = tmp_path / fmt / f"run.{fmt}"
        code = main(["plot", ROBOTS, str(run), "--out", str(out), "--json"])
        summaries[fmt] = json.loads(capsys.readouterr().out)
        assert code == (0 if summaries[fmt]["funnels_held"] else 1)
        assert (out / "string.png").stat().st_size > 10_000
    npz, csv = summaries["npz"], summaries["csv"]
    assert npz["min_gap"] == pytest.approx(csv["min_gap"], abs=1e-6)
    assert npz["amplification_inf"] == pytest.approx(csv["amplification_inf"], rel=1e-4)


def test_envelope_keeps_every_peak():
    t = np.arange(100_000) * 1e-3
    y = np.zeros((len(t), 2))
    y[12_345, 0], y[99_000, 1] = 5.0, -7.0  # one-sample spikes
    t2, y2 = envelope(t, y, points=1000)
    assert len(t2) <= 1000 and y2.shape == (len(t2), 2)
    assert y2[:, 0].max() == 5.0 and y2[:, 1].min() == -7.0
    assert t2[0] == 0.0 and np.all(np.diff(t2) >= 0)
    short = envelope(t[:500], y[:500], points=1000)
    assert short[0] is not None and len(short[0]) == 500


def test_many_followers_plot_with_a_colour_bar(tmp_path):
    config = (
        load_config(ROBOTS).replace(vehicles=20).replace("simulation", duration=1.0, initial={})
    )
    paths = plot_result(simulate(config, record_hz=25.0), tmp_path)
    assert [p.name for p in paths] == ["errors.png", "inputs.png", "gaps.png", "string.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_summary_says_when_there_is_no_string_verdict(short_run):
    from ppc_embedded.sim.cli_simulate import format_summary, summarise

    summary = summarise(short_run, wall=0.0)  # 2 s < t_s = 10 s
    assert summary["amplification_inf"] is None and summary["string_stable"] is False
    json.dumps(summary, allow_nan=False)  # strict JSON: no NaN
    assert "string stability: no samples after t_s = 10 s" in format_summary(summary)
    summary["peak_error"] = [0.0, 0.5]
    summary["amplification_inf"] = summary["amplification_l2"] = None  # infinite ratio
    assert "= inf (L2: inf), worst follower 2" in format_summary(summary)
