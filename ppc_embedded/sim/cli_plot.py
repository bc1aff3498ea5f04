"""``ppc plot CONFIG RUN``: the simulator's summary and figures for a recorded run.

RUN is a ``ppc simulate`` run (``run.npz``, ``run.parquet`` or ``run.csv``) or a bus plant's
``--states`` CSV (same layout, :mod:`ppc_embedded.sim.runfile`), so a HIL run is judged exactly
like a simulation. Its metrics come from the recorded samples (a simulation's own summary saw
every tick).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ppc_embedded.config import ConfigError, load_config
from ppc_embedded.sim.cli_simulate import format_summary, summarise
from ppc_embedded.sim.plots import plot_result
from ppc_embedded.sim.runfile import read_run, result_from_run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="the platoon YAML the run used")
    parser.add_argument(
        "run", type=Path, help="run .npz/.parquet/.csv (ppc simulate, or a plant's --states)"
    )
    parser.add_argument("--out", type=Path, help="output folder (default: beside the run)")
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    try:
        recorded = read_run(args.run)
        result = result_from_run(config, recorded)
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"{args.run}: not a run of {config.source}: {exc}") from exc
    summary = summarise(result, wall=0.0)
    summary["files"] = [str(p) for p in plot_result(result, args.out or args.run.parent)]
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0 if summary["funnels_held"] else 1
