"""``ppc plot CONFIG RUN [RUN ...]``: the simulator's summary and figures for a recorded run.

RUN is a ``ppc simulate`` run (``run.npz``, ``run.parquet`` or ``run.csv``), a bus plant's
``--states`` CSV or MAVLink nodes' ``--csv`` logs (same layout, :mod:`ppc_embedded.sim.runfile`),
so a HIL run is judged exactly like a simulation. Several RUNs on the same ticks (every node's
log of a lock-step run) are merged; rows that do not know every gap are left out (counted).
Its metrics come from the recorded samples (a simulation's own summary saw every tick).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ppc_embedded.config import ConfigError, load_config
from ppc_embedded.sim.cli_simulate import format_summary, summarise
from ppc_embedded.sim.plots import plot_result
from ppc_embedded.sim.runfile import complete_rows, merge_runs, read_run, result_from_run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="the platoon YAML the run used")
    parser.add_argument(
        "run",
        type=Path,
        nargs="+",
        help="run .npz/.parquet/.csv (ppc simulate, a plant's --states, nodes' --csv logs)",
    )
    parser.add_argument("--out", type=Path, help="output folder (default: beside the run)")
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    names = ", ".join(map(str, args.run))
    try:
        recorded, dropped = complete_rows(merge_runs([read_run(path) for path in args.run]))
        result = result_from_run(config, recorded)
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"{names}: not a run of {config.source}: {exc}") from exc
    if dropped:
        print(f"left out {dropped} rows that do not know every gap (before the nodes engaged)")
    summary = summarise(result, wall=0.0)
    summary["files"] = [str(p) for p in plot_result(result, args.out or args.run[0].parent)]
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0 if summary["funnels_held"] else 1
