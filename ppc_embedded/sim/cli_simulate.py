"""``ppc simulate CONFIG``: run a platoon, print what held, write plots and the run."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ppc_embedded.config import PlatoonConfig, load_config
from ppc_embedded.controller import Status
from ppc_embedded.sim.engine import SimulationResult, simulate
from ppc_embedded.sim.metrics import STRING_TOLERANCE
from ppc_embedded.sim.runfile import pyarrow_modules, write_run_file
from ppc_embedded.sim.scenario import simulation_spec

FORMATS = {"npz": "run.npz", "parquet": "run.parquet", "csv": "run.csv"}


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="platoon YAML (e.g. config/paper_pf.yaml)")
    parser.add_argument("--arch", choices=["pf", "bd"], help="override platoon.architecture")
    parser.add_argument("--vehicles", type=int, help="override platoon.vehicles")
    parser.add_argument("--rate", type=float, help="override platoon.rate_hz")
    parser.add_argument("--seed", type=int, help="override simulation.seed")
    parser.add_argument("--duration", type=float, help="override simulation.duration [s]")
    parser.add_argument("--integrator", choices=["sampled", "accurate"])
    parser.add_argument("--backend", choices=["auto", "batch", "vehicles"], default="auto")
    parser.add_argument("--out", type=Path, help="output folder (default out/<config name>)")
    parser.add_argument(
        "--format",
        choices=sorted(FORMATS),
        default="npz",
        help="run data: compressed NPZ (default), Parquet (needs pyarrow) or CSV",
    )
    parser.add_argument(
        "--record-hz",
        type=_positive,
        default=100.0,
        help="recording rate of the run data and plots [Hz] (metrics use every tick)",
    )
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def configure(args: argparse.Namespace) -> PlatoonConfig:
    config = load_config(args.config)
    platoon = {
        k: v
        for k, v in (
            ("architecture", args.arch),
            ("vehicles", args.vehicles),
            ("rate_hz", args.rate),
        )
        if v is not None
    }
    if platoon:
        config = config.replace(**platoon)
    simulation = {
        k: v
        for k, v in (
            ("seed", args.seed),
            ("duration", args.duration),
            ("integrator", args.integrator),
        )
        if v is not None
    }
    if args.vehicles is not None:  # per-vehicle initial lists no longer fit: use defaults
        simulation["initial"] = {}
    if simulation:
        config = config.replace("simulation", **simulation)
    return config


def run(args: argparse.Namespace) -> int:
    config = configure(args)
    if args.format == "parquet":
        pyarrow_modules()  # fail before the simulation, not after it
    spec = simulation_spec(config)
    out = args.out or Path("out") / Path(config.source).stem
    started = time.perf_counter()
    bar = _progress if sys.stderr.isatty() and not args.json else None
    result = simulate(config, spec, backend=args.backend, progress=bar, record_hz=args.record_hz)
    wall = time.perf_counter() - started
    if bar:
        print(file=sys.stderr)
    summary = summarise(result, wall)
    # compression (zlib, zstd) releases the GIL: the run file is written while plotting
    with ThreadPoolExecutor(max_workers=1) as writer:
        written = writer.submit(write_run, result, out, args.format)
        figures = []
        if not args.no_plots:
            from ppc_embedded.sim.plots import plot_result

            figures = plot_result(result, out)
        files = [written.result(), *figures]
    summary["files"] = [str(p) for p in files]
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0 if summary["funnels_held"] else 1


def _progress(fraction: float) -> None:
    filled = int(40 * fraction)
    print(
        f"\r[{'#' * filled}{'.' * (40 - filled)}] {100 * fraction:5.1f}%",
        end="",
        file=sys.stderr,
        flush=True,
    )


def summarise(result: SimulationResult, wall: float) -> dict:
    cfg, m = result.config, result.metrics
    worst = int(np.argmax(m.max_abs_output))
    vehicles = []
    for i in range(cfg.vehicles):
        f = cfg.funnels[i]
        vehicles.append(
            {
                "vehicle": i + 1,
                "funnel_held": bool(m.funnel_held[i]),
                "closest_to_funnel_edge": float(m.position_margin[i]),
                "first_violation_s": None
                if math.isnan(m.first_violation[i])
                else float(m.first_violation[i]),
                "min_gap": float(m.min_gap[i]),
                "max_gap": float(m.max_gap[i]),
                "max_abs_output": float(m.max_abs_output[i]),
                "max_output_at_s": float(m.max_output_time[i]),
                "peak_error": _number(m.peak_error[i]),
                "flags": str(Status(int(m.flags[i]))),
                "desired_gap": f.desired_gap,
            }
        )
    return {
        "config": cfg.source,
        "architecture": cfg.architecture,
        "mode": cfg.mode,
        "vehicles": cfg.vehicles,
        "rate_hz": cfg.rate_hz,
        "integrator": result.integrator,
        "backend": result.backend,
        "duration_s": result.spec.duration,
        "wall_s": wall,
        "funnels_held": bool(m.funnel_held.all()),
        "min_gap": float(m.min_gap.min()),
        "max_gap": float(m.max_gap.max()),
        "collision_gap": cfg.collision_gap,
        "connectivity_gap": cfg.connectivity_gap,
        "gaps_within_limits": bool(
            m.min_gap.min() > cfg.collision_gap and m.max_gap.max() < cfg.connectivity_gap
        ),
        "max_abs_output": float(m.max_abs_output[worst]),
        "max_abs_output_vehicle": worst + 1,
        "max_abs_output_at_s": float(m.max_output_time[worst]),
        "output_unit": cfg.unit,
        "E_ts": m.e_ts,
        "E_ss": m.e_ss,
        "t_s": m.t_s,
        "peak_error": [_number(x) for x in m.peak_error],
        "peak_output": m.max_abs_output.tolist(),
        "amplification_inf": _number(m.amplification_inf),
        "amplification_l2": _number(m.amplification_l2),
        "string_stable": m.string_stable,
        "string_tolerance": STRING_TOLERANCE,
        "per_vehicle": vehicles,
    }


def _number(x: float) -> float | None:
    """JSON has no NaN/inf: None instead."""
    return float(x) if math.isfinite(x) else None


def format_summary(s: dict) -> str:
    unit = s["output_unit"]
    lines = [
        f"{s['config']}: {s['architecture'].upper()} {s['mode']}, N={s['vehicles']}, "
        f"{s['integrator']} at {s['rate_hz']:g} Hz, {s['duration_s']:g} s simulated in "
        f"{s['wall_s']:.1f} s ({s['backend']})",
        "",
        " veh  funnel  closest-to-edge  first-violation  min gap   max gap  peak|e|   max|out|"
        "      at",
    ]
    for v in s["per_vehicle"]:
        first = "-" if v["first_violation_s"] is None else f"{v['first_violation_s']:.3f} s"
        peak = "-" if v["peak_error"] is None else f"{v['peak_error']:.3g}"
        lines.append(
            f"{v['vehicle']:4d}  {'held' if v['funnel_held'] else 'LOST':6s}  "
            f"{100 * v['closest_to_funnel_edge']:14.1f}%  {first:>15s}  {v['min_gap']:7.3f}  "
            f"{v['max_gap']:8.3f}  {peak:>7s}  {v['max_abs_output']:9.4g} {unit:3s} "
            f"{v['max_output_at_s']:6.2f}"
        )
    lines += [
        "",
        "closest-to-edge: smallest funnel margin of the true gap (100% = centred, 0% = on the "
        "edge, < 0 = outside)",
        f"funnels held: {'yes' if s['funnels_held'] else 'NO'}",
        f"gaps: min {s['min_gap']:.4g} m (Delta_col {s['collision_gap']:g}), max "
        f"{s['max_gap']:.4g} m (Delta_con {s['connectivity_gap']:g}): "
        f"{'within limits' if s['gaps_within_limits'] else 'LIMIT VIOLATED'}",
        f"max |output|: {s['max_abs_output']:.4g} {unit}, vehicle {s['max_abs_output_vehicle']} "
        f"at t = {s['max_abs_output_at_s']:.3f} s",
        f"E_ts = {s['E_ts']:.4g}, E_ss = {s['E_ss']:.4g} (eqs. metric, metric2; t_s = "
        f"{s['t_s']:g} s)",
        _string_line(s),
    ]
    if s.get("files"):
        lines.append("wrote: " + ", ".join(s["files"]))
    return "\n".join(lines)


def _string_line(s: dict) -> str:
    """String stability after t_s (``sim.metrics``)."""
    if s["peak_error"][0] is None:
        return f"string stability: no samples after t_s = {s['t_s']:g} s"
    worst = max(range(len(s["peak_error"])), key=lambda i: s["peak_error"][i])
    verdict = "string stable" if s["string_stable"] else "STRING UNSTABLE"

    def ratio(x: float | None) -> str:  # None: follower 1 had no error, another had
        return "inf" if x is None else f"{x:.3g}"

    return (
        f"string: max_i ||e_i||_inf / ||e_1||_inf = {ratio(s['amplification_inf'])} (L2: "
        f"{ratio(s['amplification_l2'])}), worst follower {worst + 1} "
        f"({s['peak_error'][worst]:.3g} m after t_s): {verdict} (tolerance "
        f"{s['string_tolerance']:g})"
    )


def write_run(result: SimulationResult, out: Path, fmt: str) -> Path:
    """The recorded run as NPZ (compressed arrays), Parquet or CSV (``sim.runfile``)."""
    out.mkdir(parents=True, exist_ok=True)
    return write_run_file(
        out / FORMATS[fmt], result.t, result.positions, result.speeds, result.outputs, result.flags
    )


__all__ = ["add_arguments", "configure", "format_summary", "run", "summarise", "write_run"]
