"""Shipped configs, verdict records and the DBC are package data, found from any directory."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ppc_embedded import __version__, load_config
from ppc_embedded.cli import main
from ppc_embedded.config import ConfigError
from ppc_embedded.resources import copy_config, shipped_configs, shipped_path
from ppc_embedded.verdict import verify_verdict
from tests.conftest import CONFIG

DEFAULT_DBC = "from bridges.can.codec import DEFAULT_DBC; print(DEFAULT_DBC)"


def run_elsewhere(tmp_path, code: str, **env: str) -> str:
    """Run ``code`` in a fresh interpreter whose working directory is not the checkout."""
    result = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(CONFIG.parent), **env},
        capture_output=True,
        text=True,
        check=True,
    )
    return result.stdout.strip()


def test_the_shipped_configs_are_the_checkout_configs():
    assert shipped_configs() == sorted(p.name for p in CONFIG.glob("*.yaml"))
    assert shipped_path("platoon.dbc").read_bytes() == (CONFIG / "platoon.dbc").read_bytes()


def test_the_default_dbc_is_found_from_any_directory(tmp_path):
    path = run_elsewhere(tmp_path, DEFAULT_DBC)
    assert path.endswith("platoon.dbc") and os.path.exists(path)


def test_ppc_can_dbc_overrides_the_default(tmp_path):
    dbc = tmp_path / "mine.dbc"
    dbc.write_bytes((CONFIG / "platoon.dbc").read_bytes())
    code = "from bridges.can.codec import Codec; print(Codec().path)"
    assert run_elsewhere(tmp_path, code, PPC_CAN_DBC=str(dbc)) == str(dbc)
    assert run_elsewhere(
        tmp_path, f"from bridges.can.codec import Codec; print(Codec({str(dbc)!r}).path)"
    ) == str(dbc)


def test_copy_brings_the_verdict_record_which_still_verifies(tmp_path):
    written = copy_config("ir_robots_50hz", tmp_path)
    assert [p.name for p in written] == ["ir_robots_50hz.yaml", "ir_robots_50hz.verdict.json"]
    assert verify_verdict(load_config(tmp_path / "ir_robots_50hz.yaml")).ok
    renamed = copy_config("ir_robots_50hz.yaml", tmp_path / "robot.yaml")
    assert [p.name for p in renamed] == ["robot.yaml", "robot.verdict.json"]
    assert verify_verdict(load_config(tmp_path / "robot.yaml")).ok


def test_copy_brings_the_files_the_config_names(tmp_path):
    written = copy_config("ardupilot_rover_20hz", tmp_path)
    assert "ardupilot_rover_leader.csv" in [p.name for p in written]
    assert load_config(tmp_path / "ardupilot_rover_20hz.yaml").raw["simulation"]["leader"]


def test_copy_never_overwrites_and_names_unknown_configs(tmp_path):
    copy_config("paper_pf_100hz", tmp_path)
    with pytest.raises(ConfigError, match="exists already"):
        copy_config("paper_pf_100hz", tmp_path)
    with pytest.raises(ConfigError, match=r"no such shipped config.*paper_pf\.yaml"):
        copy_config("nope", tmp_path)
    with pytest.raises(ConfigError, match=r"\.yaml file name"):
        copy_config("paper_pf", tmp_path / "x.txt")


def test_ppc_config_list_and_copy(tmp_path, capsys):
    assert main(["config", "list"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if not line.startswith(" ")]
    assert len(lines) == len(shipped_configs())  # then one indented line per campaign
    robots = next(line for line in lines if line.startswith("ir_robots_50hz.yaml"))
    assert "50 Hz" in robots and " OK " in robots
    assert " NO " in next(line for line in lines if line.startswith("ir_robots.yaml"))
    assert main(["config", "copy", "paper_pf_100hz", str(tmp_path)]) == 0
    assert (tmp_path / "paper_pf_100hz.verdict.json").exists()
    assert main(["config", "copy", "paper_pf_100hz", str(tmp_path)]) == 2  # exists: one line


def test_ppc_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"ppc {__version__}"


def test_config_list_shows_the_certifying_campaigns_and_research(tmp_path, monkeypatch):
    """A campaign record's scenario space is shown under its config; research is marked."""
    from ppc_embedded import resources
    from ppc_embedded.verdict import write_verdict

    for name in ("a.yaml", "b.yaml"):
        copy_config("ir_robots_50hz", tmp_path / name)
    monkeypatch.setattr(resources, "shipped_path", lambda name: tmp_path / name)
    for name, purpose in (("a.yaml", "vehicle"), ("b.yaml", "research")):
        write_verdict(
            load_config(tmp_path / name),
            ok=True,
            rate_hz=50.0,
            margins=[],
            seeds=[],
            evidence="ppc campaign: robots.yaml 300 runs",
            kind="campaign",
            purpose=purpose,
            campaigns=[{"summary": "robots.yaml: OK, 300 runs, ...; N = 4, v2v.rate_hz 10.0"}],
        )
    a, b = (resources.describe(n).splitlines() for n in ("a.yaml", "b.yaml"))
    assert " OK  campaign " in a[0] and a[1].strip().startswith("robots.yaml: OK, 300 runs")
    assert " NO  research " in b[0] and "research config" in b[0]
