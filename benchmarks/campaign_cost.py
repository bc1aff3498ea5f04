"""What a road campaign costs: scenarios per minute and CPU-seconds per scenario, at N = 25 and
N = 150, on a Dask LocalCluster (the engine of ``ppc campaign``), so a user can plan.

The first runs of the shipped road campaigns (config/campaigns/road_n25.yaml and road_n150.yaml:
10 Hz beacons, 100-300 ms, 20 % Gilbert-Elliott loss, the road leaders, 80 s each) of one
config. Wall time depends on what else runs on the machine (the load average is printed before
and after); the CPU time per scenario, measured in the worker around ``simulate_case``, much
less so.

    python benchmarks/campaign_cost.py [--config config/large_pf_relay_100hz.yaml]
                                       [--runs 12] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from ppc_embedded import load_config
from ppc_embedded.sim.campaign import load_campaign, simulate_case
from ppc_embedded.sim.runner import run_many

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGNS = {25: "road_n25.yaml", 150: "road_n150.yaml"}


def timed_case(case) -> tuple[float, float]:
    """CPU seconds of the worker process for one scenario, and its simulated vehicle-seconds."""
    started = time.process_time()
    row = simulate_case(case)
    return time.process_time() - started, row["vehicle_seconds"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "config" / "large_pf_relay_100hz.yaml"))
    parser.add_argument("--runs", type=int, default=12, help="scenarios per N")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    config = load_config(args.config)
    print(f"{Path(args.config).name}, {args.runs} scenarios per N, {args.workers} workers")
    for n, file in CAMPAIGNS.items():
        campaign = load_campaign(config, ROOT / "config" / "campaigns" / file, runs=args.runs)
        cases = [campaign.case(i) for i in range(campaign.runs)]
        load_before = os.getloadavg()[0]
        started = time.perf_counter()
        results = run_many(timed_case, cases, workers=args.workers, progress=False)
        wall = time.perf_counter() - started
        load_after = os.getloadavg()[0]
        cpu = [r.value[0] for r in results if r.ok]
        simulated = sum(r.value[1] for r in results if r.ok)
        print(
            f"N = {n:3d} ({file}): {len(cpu)}/{len(cases)} scenarios in {wall:.1f} s wall = "
            f"{60 * len(cpu) / wall:.1f} scenarios/min; CPU per scenario median "
            f"{statistics.median(cpu):.2f} s (min {min(cpu):.2f}, max {max(cpu):.2f}), "
            f"{simulated / sum(cpu):.0f} vehicle-s per CPU-s; load average {load_before:.1f} -> "
            f"{load_after:.1f}"
        )


if __name__ == "__main__":
    main()
