"""Simulated seconds per wall second: sampled-data mode at 1 kHz vs scipy solve_ivp (LSODA).

The paper's Section V-A platoon (config/paper_bd.yaml, re-sized to N followers at the desired
gaps), 120 s, controllers at 1 kHz with one RK4 step per tick; then the same closed loop in
continuous time with solve_ivp (LSODA, rtol 1e-8, atol 1e-10) over the first --lsoda-duration
seconds (the stiff loop makes a full LSODA run take many minutes), compared as simulated
seconds per wall second. Goal: N=150 for 120 s in < 10 s wall.

    python benchmarks/simulator_speed.py [--vehicles 10 150] [--duration 120]
                                         [--lsoda-duration 10] [--no-lsoda]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from ppc_embedded import load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.scenario import simulation_spec

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_bd.yaml"


def timed(config, spec) -> tuple[float, object]:
    started = time.perf_counter()
    result = simulate(config, spec)
    return time.perf_counter() - started, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 150])
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--lsoda-duration", type=float, default=10.0)
    parser.add_argument("--no-lsoda", action="store_true")
    args = parser.parse_args()
    print(
        f"{'N':>4s}  {'sampled wall':>12s}  {'sim s / wall s':>14s}  "
        f"{'LSODA sim s / wall s':>20s}  {'sampled / LSODA':>15s}"
    )
    for n in args.vehicles:
        config = load_config(CONFIG).replace(vehicles=n, rate_hz=args.rate)
        config = config.replace("simulation", initial={})
        spec = dataclasses.replace(simulation_spec(config), duration=args.duration)
        wall, _ = timed(config, spec)
        line = f"{n:4d}  {wall:10.2f} s  {args.duration / wall:14.1f}"
        if not args.no_lsoda:
            short = dataclasses.replace(spec, integrator="accurate", duration=args.lsoda_duration)
            lsoda, result = timed(config, short)
            speed, lsoda_speed = args.duration / wall, args.lsoda_duration / lsoda
            line += f"  {lsoda_speed:20.2f}  {speed / lsoda_speed:15.1f}"
            line += f"   (LSODA: {args.lsoda_duration:g} s in {lsoda:.1f} s, "
            line += f"{result.extra['rhs_evaluations']} RHS evaluations)"
        print(line, flush=True)


if __name__ == "__main__":
    main()
