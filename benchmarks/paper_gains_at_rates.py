"""The paper's gains sampled at vehicle rates: what the README's table "Putting the paper's gains
on a vehicle" reports, measured with `ppc_embedded.sim` (sampled-data mode, the plant by RK4).

For each case and each seed (vehicle draw): did every funnel hold for the whole run, when was
one first lost, the peak |u| or |v|, and the share of ticks in which some controller saw its
measured error at a funnel edge (FUNNEL_VIOLATION).

    python benchmarks/paper_gains_at_rates.py [--seeds 3] [--jobs 2] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ppc_embedded import load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.scenario import simulation_spec, with_sensor

CONFIG = Path(__file__).resolve().parents[1] / "config"

# (label, config file, rate Hz, overrides of sections)
CASES = [
    ("PF kp=0.1 kv=100", "paper_pf.yaml", 1000, {}),
    ("PF kp=0.1 kv=100", "paper_pf.yaml", 2000, {}),
    ("PF kp=0.1 kv=100", "paper_pf.yaml", 5000, {}),
    ("BD kp=10 kv=1000", "paper_bd.yaml", 100, {}),
    ("BD kp=10 kv=1000", "paper_bd.yaml", 250, {}),
    ("BD kp=10 kv=1000", "paper_bd.yaml", 1000, {}),
    ("BD kp=10 kv=1000", "paper_bd.yaml", 5000, {}),
    ("robots kp=0.001", "ir_robots.yaml", 20, {}),
    ("robots kp=0.001", "ir_robots.yaml", 50, {}),
    ("robots kp=0.001, 2 mm noise", "ir_robots.yaml", 50, {"sensor": {"noise": 0.002}}),
    (
        "robots kp=0.01, 2 mm noise",
        "ir_robots.yaml",
        50,
        {"sensor": {"noise": 0.002}, "gains": {"kp": 0.01}},
    ),
    ("PF tuned (paper_pf_100hz.yaml)", "paper_pf_100hz.yaml", 100, {}),
    ("robots tuned, 1 cm noise (ir_robots_50hz.yaml)", "ir_robots_50hz.yaml", 50, {}),
]


def run_case(job: tuple) -> dict:
    label, name, rate, overrides, seed, duration = job
    config = load_config(CONFIG / name).replace(rate_hz=rate)
    for section, values in overrides.items():
        if section == "sensor":
            config = with_sensor(config, **values)
        else:
            config = config.replace(section, **values)
    spec = dataclasses.replace(simulation_spec(config), seed=seed)
    if duration:
        spec = dataclasses.replace(spec, duration=min(duration, spec.duration))
    result = simulate(config, spec, record_hz=50.0)
    m = result.metrics
    violation = (result.flags & 1) != 0
    return {
        "label": label,
        "rate": rate,
        "seed": seed,
        "held": bool(m.funnel_held.all()),
        "first": float(np.nanmin(m.first_violation)) if not m.funnel_held.all() else None,
        "peak": float(m.max_abs_output.max()),
        "unit": config.unit,
        "edge_share": float(violation.any(axis=1).mean()),
        "duration": spec.duration,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="first 20 s only")
    args = parser.parse_args()
    jobs = [
        (label, name, rate, overrides, seed, 20.0 if args.quick else None)
        for label, name, rate, overrides in CASES
        for seed in range(1, args.seeds + 1)
    ]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(run_case, jobs))
    print(
        "| set-up | rate | funnels held (seeds) | first lost at | peak abs(output) "
        "(median, max) | ticks at a funnel edge |"
    )
    print("|---|---|---|---|---|---|")
    for label, _, rate, _ in CASES:
        group = [r for r in rows if r["label"] == label and r["rate"] == rate]
        held = sum(r["held"] for r in group)
        firsts = [r["first"] for r in group if r["first"] is not None]
        peaks = [r["peak"] for r in group]
        unit = group[0]["unit"]
        scale, shown = (1e-3, "kN") if unit == "N" else (1.0, "m/s")
        first = f"{min(firsts):.3g}-{max(firsts):.3g} s" if firsts else "-"
        edge = max(r["edge_share"] for r in group)
        print(
            f"| {label} | {rate:g} Hz | {held}/{len(group)} | {first} | "
            f"{statistics.median(peaks) * scale:.3g}, {max(peaks) * scale:.3g} {shown} | "
            f"{100 * edge:.1f}% |",
            flush=True,
        )


if __name__ == "__main__":
    main()
