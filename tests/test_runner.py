"""run_many on a real LocalCluster: one Result per item, in order; failures are rows; retries;
Ctrl-C closes the cluster."""

from __future__ import annotations

import math
import os
import socket
from pathlib import Path

import pytest

pytest.importorskip("distributed")

import dask

from ppc_embedded.sim import runner
from ppc_embedded.sim.runner import Result, run_many


def die_once(marker: str) -> str:
    """Kills its worker process the first time (no marker yet), then succeeds."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(1)
    return "survived"


def always_die(_: object) -> None:
    os._exit(1)


def worker_profiler_enabled(_: object) -> bool:
    return bool(dask.config.get("distributed.worker.profile.enabled"))


def test_the_local_workers_run_without_the_statistical_profiler():
    # it sampled every task's stack each 10 ms: up to 15 % of an N = 150 run's CPU time
    assert dask.config.get("distributed.worker.profile.enabled")  # dask's default here
    results = run_many(worker_profiler_enabled, [0, 1], workers=2, progress=False)
    assert [r.value for r in results] == [False, False]
    assert dask.config.get("distributed.worker.profile.enabled")  # the caller's is unchanged


def test_every_item_gives_one_result_in_order_and_an_exception_is_a_failed_row(capsys):
    seen: list[Result] = []
    results = run_many(math.sqrt, [4.0, -1.0, 9.0], workers=2, on_result=seen.append)
    assert [r.index for r in results] == [0, 1, 2]
    assert [r.value for r in results] == [2.0, None, 3.0]
    assert [r.ok for r in results] == [True, False, True]
    assert results[1].error.startswith("ValueError: math domain error")
    assert sorted(r.index for r in seen) == [0, 1, 2]
    assert all(r.attempts == 1 for r in results)
    assert "runs 3/3 done (1 failed)" in capsys.readouterr().err  # the progress line


def slow_unless_first(index: int) -> int:
    """Item 0 returns at once, the others after 30 s (never, if the stop cancels them)."""
    if index:
        import time

        time.sleep(30.0)
    return index


def test_stop_cancels_the_pending_runs_and_returns_the_finished_ones():
    import time

    started = time.monotonic()
    results = run_many(
        slow_unless_first, range(6), workers=2, progress=False, stop=lambda r: r.value == 0
    )
    assert [r.index for r in results] == [0]
    assert time.monotonic() - started < 25.0  # the 30 s runs were cancelled, not waited for


def test_a_run_that_kills_its_worker_is_run_again(tmp_path):
    results = run_many(die_once, [str(tmp_path / "marker")], workers=1, progress=False)
    assert results[0].ok, results[0].error
    assert results[0].value == "survived"
    assert (tmp_path / "marker").read_text() == "died"  # it did die once


def test_a_run_that_always_kills_its_worker_is_resubmitted_then_a_failed_row():
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        results = run_many(always_die, [0], workers=1, progress=False, retries=1)
    assert not results[0].ok
    assert "KilledWorker" in results[0].error
    assert results[0].attempts == 2


def test_ctrl_c_cancels_and_closes_the_cluster(monkeypatch):
    clusters = []
    start = runner.local_cluster

    def tracked(workers=None):
        cluster = start(workers)
        clusters.append(cluster)
        return cluster

    def interrupt(result: Result) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "local_cluster", tracked)
    with pytest.raises(KeyboardInterrupt):
        run_many(math.sqrt, [1.0, 2.0, 3.0], workers=1, progress=False, on_result=interrupt)
    assert clusters
    assert clusters[0].status.name == "closed"


def test_an_unreachable_scheduler_is_one_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConnectionError, match="cannot reach the Dask scheduler"):
        run_many(
            math.sqrt, [1.0], scheduler=f"tcp://127.0.0.1:{port}", progress=False, connect_timeout=1
        )


def test_no_items_start_no_cluster(monkeypatch):
    monkeypatch.setattr(runner, "local_cluster", None)  # would fail if called
    assert run_many(math.sqrt, []) == []
