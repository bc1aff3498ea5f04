"""ppc campaign against a real Dask cluster: a `dask scheduler` and two `dask worker` processes on
127.0.0.1 (free ports, no dashboards, always killed), one of the workers killed mid-run."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from ppc_embedded import load_config
from ppc_embedded.cli import main
from ppc_embedded.sim.campaign import load_campaign, simulate_case
from ppc_embedded.sim.runner import run_many
from tests.conftest import CONFIG

distributed = pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

CAMPAIGN = """
runs: 6
seed: 3
parameters:
  platoon.vehicles: 3
  simulation.duration: 4.0
  simulation.sensor.noise: {uniform: [0.0, 0.005]}
leaders:
  - {profile: random, max_speed: 5.0, max_accel: 1.0, max_jerk: 1.0}
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args: str) -> list[str]:
    """The `dask` command of this interpreter's environment."""
    return [str(Path(sys.executable).with_name("dask")), *args]


@pytest.fixture
def cluster(tmp_path):
    """(address, [worker processes]) of a scheduler and two single-threaded workers."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "dask-logs"
    logs.mkdir()
    processes: list[subprocess.Popen] = []

    def start(name: str, *args: str) -> subprocess.Popen:
        log = (logs / f"{name}.log").open("w")
        process = subprocess.Popen(_dask(*args), stdout=log, stderr=subprocess.STDOUT)
        processes.append(process)
        return process

    try:
        start(
            "scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"
        )
        workers = [
            start(
                f"worker{k}",
                "worker",
                address,
                "--host",
                "127.0.0.1",
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--name",
                f"w{k}",
            )
            for k in range(2)
        ]
        with distributed.Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for process in reversed(processes):
            process.kill()
        for process in processes:
            process.wait(timeout=30)


@pytest.fixture
def small_campaign(tmp_path):
    path = tmp_path / "campaign.yaml"
    path.write_text(CAMPAIGN)
    return path


def test_campaign_through_a_real_scheduler_writes_every_row(cluster, small_campaign, tmp_path):
    address, _ = cluster
    out = tmp_path / "out"
    code = main(
        [
            "campaign",
            str(CONFIG / "paper_pf_100hz.yaml"),
            "--campaign",
            str(small_campaign),
            "--scheduler",
            address,
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code in (0, 1)
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert sorted(r["run"] for r in rows) == list(range(6))
    assert all(r["error"] is None for r in rows)


def test_a_worker_killed_mid_campaign_loses_no_run(cluster, small_campaign):
    address, workers = cluster
    campaign = load_campaign(load_config(CONFIG / "paper_pf_100hz.yaml"), small_campaign)
    cases = [campaign.case(i) for i in range(campaign.runs)]
    killed = []

    def kill_one_worker(result) -> None:
        if not killed:  # after the first result both workers hold runs: kill one of them
            workers[0].kill()
            killed.append(result.index)

    results = run_many(
        simulate_case, cases, scheduler=address, progress=False, on_result=kill_one_worker
    )
    assert killed
    assert workers[0].wait(timeout=30) != 0
    assert [r.index for r in results] == list(range(6))
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    # the same rows as without the kill: runs are deterministic wherever they ran
    alone = simulate_case(cases[-1])
    assert results[-1].value["e_ts"] == alone["e_ts"]
