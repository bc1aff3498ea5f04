"""Issue 20's road V2V table on our simulator: the N = 150 configs under 10 Hz beacons, latency
and bursty loss, behind a hard brake + traffic wave and behind an emergency stop.

    python benchmarks/road_v2v.py [--table] [--stop] [--cause] [--seeds 1 2] [--workers 2]
                                  [--backend batch]

``--table``: the paper's leader with its 25 -> 15 m/s brake made hard (3 m/s^2 from 70 s), then
its 15-20 m/s wave from 90 s, 120 s, under five channels (10 Hz / 200 ms / 20 % Gilbert-Elliott
with mean burst 3; 10 Hz / 100 ms / 0 %; 10 Hz / 50 ms / 20 % GE; 100 Hz / 200 ms / 20 % GE; a
message every tick). ``--stop``: the ``emergency_stop`` profile (6 m/s^2 from 25 m/s at 40 s),
60 s, 10 Hz / 200 ms / 20 % GE and every tick. ``--cause``: ``large_pf_100hz.yaml`` (seed 1)
behind the stop at 80 s (settled at 25 m/s) under channels that separate latency, beacon rate,
i.i.d. and bursty loss, and once with a wide funnel (``rho_inf: 1.0``). One line per run (held,
first funnel loss, gap range, margin, peak force), on a Dask LocalCluster of ``--workers``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ppc_embedded import load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.runner import run_many
from ppc_embedded.sim.v2v import V2VSpec

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("large_pf_relay_100hz.yaml", "large_pf_100hz.yaml", "large_bd_100hz.yaml")
GE = {"loss": 0.2, "burst": 3.0}
CHANNELS = {
    "10 Hz, 200 ms, 20 % GE": V2VSpec(rate_hz=10.0, delay=0.2, **GE),
    "10 Hz, 100 ms, 0 %": V2VSpec(rate_hz=10.0, delay=0.1),
    "10 Hz, 50 ms, 20 % GE": V2VSpec(rate_hz=10.0, delay=0.05, **GE),
    "100 Hz, 200 ms, 20 % GE": V2VSpec(rate_hz=100.0, delay=0.2, **GE),
    "every tick, 0 ms": V2VSpec(rate_hz=None),
}
STOP_CHANNELS = ("10 Hz, 200 ms, 20 % GE", "every tick, 0 ms")
CAUSES = {
    "10 Hz, 0 ms, 0 %": V2VSpec(rate_hz=10.0),
    "10 Hz, 200 ms, 0 %": V2VSpec(rate_hz=10.0, delay=0.2),
    "10 Hz, 200 ms, 20 % i.i.d.": V2VSpec(rate_hz=10.0, delay=0.2, loss=0.2),
    "20 Hz, 200 ms, 20 % GE": V2VSpec(rate_hz=20.0, delay=0.2, **GE),
    "50 Hz, 200 ms, 20 % GE": V2VSpec(rate_hz=50.0, delay=0.2, **GE),
}
CHANNELS.update(CAUSES)


def hard_brake_and_wave(t: float) -> float:
    """The paper's v_0(t) (Section V-A) with its 25 -> 15 m/s brake at 3 m/s^2 from 70 s."""
    if t <= 50.0:
        return (75.0 * t * t - t**3) / 2500.0
    if t <= 70.0:
        return 25.0
    if t <= 70.0 + 10.0 / 3.0:
        return 25.0 - 3.0 * (t - 70.0)
    if t <= 90.0:
        return 15.0
    return 17.5 - 2.5 * math.cos((t - 90.0) / 2.0)


def run(job: tuple) -> dict:
    name, channel, seed, leader, duration, backend, funnel = job
    config = load_config(ROOT / "config" / name).replace(
        "simulation", seed=seed, duration=duration, leader=leader
    )
    if funnel:
        config = config.replace("funnel", **funnel)
    started = time.process_time()
    result = simulate(config, backend=backend, v2v=CHANNELS[channel], record_hz=10.0)
    m = result.metrics
    held = bool(m.funnel_held.all())
    first = None if held else int(np.nanargmin(m.first_violation))
    return {
        "config": name + "".join(f" {k} {v:g}" for k, v in funnel.items()),
        "channel": channel,
        "seed": seed,
        "held": held,
        "first": None if held else (float(m.first_violation[first]), first + 1),
        "gaps": (float(m.min_gap.min()), float(m.max_gap.max())),
        "collision": bool(m.min_gap.min() <= config.collision_gap),
        "margin": float(np.nanmin(m.position_margin)),
        "peak_u": float(m.max_abs_output.max()),
        "cpu": time.process_time() - started,
    }


def line(row: dict) -> str:
    state = "held"
    if not row["held"]:
        at, vehicle = row["first"]
        state = f"LOST at {at:.2f} s, vehicle {vehicle}"
    if row["collision"]:
        state += ", COLLISION"
    low, high = row["gaps"]
    return (
        f"{row['config']:26s} {row['channel']:27s} seed {row['seed']}: {state}; gaps "
        f"{low:.2f}..{high:.2f} m, margin {row['margin']:.3g}, peak |u| {row['peak_u']:.0f} N "
        f"({row['cpu']:.1f} s CPU)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", action="store_true")
    parser.add_argument("--stop", action="store_true")
    parser.add_argument("--cause", action="store_true")
    parser.add_argument("--seeds", type=int, nargs="+")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--backend", default="batch", choices=("batch", "vehicles"))
    args = parser.parse_args()
    if not (args.table or args.stop or args.cause):
        args.table = args.stop = args.cause = True
    with tempfile.TemporaryDirectory() as folder:
        csv = Path(folder) / "hard_brake_and_wave.csv"
        t = np.arange(0.0, 120.0 + 1e-9, 0.01)
        csv.write_text("t,v\n" + "".join(f"{x:.2f},{hard_brake_and_wave(x):.9f}\n" for x in t))
        jobs = []
        if args.table:
            wave = {"profile": "csv", "path": str(csv)}
            jobs += [
                (name, channel, seed, wave, 120.0, args.backend, {})
                for name in args.configs
                for channel in CHANNELS
                for seed in args.seeds or (1, 2)
            ]
        if args.stop:
            stop = {"profile": "emergency_stop"}
            jobs += [
                (name, channel, seed, stop, 60.0, args.backend, {})
                for name in args.configs
                for channel in STOP_CHANNELS
                for seed in args.seeds or (1, 2, 3)
            ]
        if args.cause:
            late = {"profile": "emergency_stop", "at": 80.0}
            channels = ["every tick, 0 ms", *CAUSES, "10 Hz, 200 ms, 20 % GE"]
            channels.append("100 Hz, 200 ms, 20 % GE")
            jobs += [
                ("large_pf_100hz.yaml", channel, 1, late, 95.0, args.backend, {})
                for channel in channels
            ]
            jobs.append(
                (
                    "large_pf_100hz.yaml",
                    "10 Hz, 200 ms, 20 % GE",
                    1,
                    late,
                    95.0,
                    args.backend,
                    {"rho_inf": 1.0},
                )
            )
        started = time.perf_counter()
        results = run_many(run, jobs, workers=args.workers, progress=False)
    for result in results:
        print(line(result.value) if result.ok else f"{jobs[result.index]}: FAILED {result.error}")
    print(f"{len(jobs)} runs in {time.perf_counter() - started:.0f} s wall")


if __name__ == "__main__":
    main()
