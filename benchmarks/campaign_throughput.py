"""Campaign throughput: simulated vehicle-seconds per wall second per core, Dask against a pool.

The same campaign runs (config/paper_pf_100hz.yaml with the evidence campaign's scenario: random
leader profiles, 1 cm noise, 5% dropout) go through a ``ProcessPoolExecutor`` (the engine
``ppc check``/``ppc compare`` used) and through :func:`ppc_embedded.sim.runner.run_many` on a
LocalCluster of as many workers, for N = 10 and N = 150, interleaved (both see the same load).
Dask's overhead against the pool is given on a running cluster and with its start-up added;
the CPU time per run (the worker process's, all its threads) does not depend on the machine's
load, the wall times do.

    python benchmarks/campaign_throughput.py [--workers 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

from ppc_embedded import load_config
from ppc_embedded.sim.campaign import load_campaign, simulate_case
from ppc_embedded.sim.runner import local_cluster, run_many

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "paper_pf_100hz.yaml"
EVIDENCE = ROOT / "config" / "campaigns" / "pf_100hz_evidence.yaml"


def cases(vehicles: int, runs: int, duration: float, folder: Path) -> list:
    data = yaml.safe_load(EVIDENCE.read_text())
    data["runs"] = runs
    data["parameters"] = {"platoon.vehicles": vehicles, **data["parameters"]}
    path = folder / f"n{vehicles}.yaml"
    path.write_text(yaml.safe_dump(data))
    campaign = load_campaign(load_config(CONFIG), path, duration=duration)
    return [campaign.case(i) for i in range(runs)]


def timed_case(case) -> float:
    """``simulate_case`` and the CPU time of its whole process (all threads) meanwhile."""
    started = time.process_time()
    simulate_case(case)
    return time.process_time() - started


def pool_run(work: list, workers: int) -> tuple[float, list[float]]:
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        cpu = list(pool.map(timed_case, work))
    return time.perf_counter() - started, cpu


def dask_run(work: list, scheduler: str) -> tuple[float, list[float]]:
    started = time.perf_counter()
    results = run_many(timed_case, work, scheduler=scheduler, progress=False)
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    return time.perf_counter() - started, [r.value for r in results]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3, help="medians over this many repeats")
    parser.add_argument("--runs", type=int, default=8, help="runs per measurement")
    parser.add_argument("--duration-10", type=float, default=30.0, help="s simulated, N = 10")
    parser.add_argument("--duration-150", type=float, default=6.0, help="s simulated, N = 150")
    args = parser.parse_args()
    print(
        f"{'N':>4s} {'runs':>5s} {'sim s':>6s} {'pool wall':>10s} {'dask wall':>10s} "
        f"{'start':>6s} {'pool veh-s/s/core':>18s} {'dask veh-s/s/core':>18s} "
        f"{'overhead':>9s} {'+start':>7s} {'CPU/run pool':>13s} {'dask':>7s}"
    )
    with tempfile.TemporaryDirectory() as folder:
        for vehicles, duration in ((10, args.duration_10), (150, args.duration_150)):
            work = cases(vehicles, args.runs, duration, Path(folder))
            started = time.perf_counter()
            cluster = local_cluster(args.workers)
            startup = time.perf_counter() - started
            pools, dasks = [], []
            try:
                dask_run(work[: args.workers], cluster.scheduler_address)  # workers import
                for _ in range(args.repeat):  # interleaved: both see the same machine load
                    pools.append(pool_run(work, args.workers))
                    dasks.append(dask_run(work, cluster.scheduler_address))
            finally:
                cluster.close()
            pool = statistics.median(wall for wall, _ in pools)
            dask = statistics.median(wall for wall, _ in dasks)
            pool_cpu = statistics.median(c for _, cpu in pools for c in cpu)
            dask_cpu = statistics.median(c for _, cpu in dasks for c in cpu)
            volume = vehicles * duration * len(work) / args.workers
            print(
                f"{vehicles:4d} {len(work):5d} {duration:6g} {pool:9.2f}s {dask:9.2f}s "
                f"{startup:5.2f}s {volume / pool:18.1f} {volume / dask:18.1f} "
                f"{100 * (dask / pool - 1):8.1f}% {100 * ((dask + startup) / pool - 1):6.1f}% "
                f"{pool_cpu:12.3f}s {dask_cpu:6.3f}s"
            )


if __name__ == "__main__":
    main()
