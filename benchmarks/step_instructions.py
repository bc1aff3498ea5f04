"""Instructions per ``VehicleController.step`` under valgrind's callgrind: a cost that does not
move with the machine's load, where wall time (``benchmarks/controller_step.py``) does.

One follower of each config is stepped with the same input every tick (as in
``controller_step.py``: t = 1, front gap 4.1, rear gap 4.05, speed 0.05, one fresh V2V message
of every kind before the ticks) under callgrind, once with no ticks and once with ``--ticks``;
the difference over the ticks is the count per tick (imports and set-up cancel out).
``--against DIR`` counts another checkout the same way, each with its own copy of the config
(e.g. ``git worktree add /tmp/before 28292ef``, the commit before the stages), and prints the
ratio. Needs ``valgrind`` (Debian: ``apt-get install valgrind``); about 20 s per config.

    python benchmarks/step_instructions.py [--ticks 20000] [--against DIR] [CONFIG ...]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("paper_pf", "paper_bd", "large_bd_100hz", "large_pf_relay_100hz", "road_bd_100hz")
TICKS = """
import sys
from ppc_embedded import load_config
config = load_config(sys.argv[1])
controller = config.controller(1)
if config.cooperation is not None:
    controller.cooperate(1.0, 10.0, 0.5, 10.0, 0.5, predecessor_distance=0.1)
step = controller.step
for _ in range(int(sys.argv[2])):
    step(1.0, 4.1, 4.05, 0.05)
"""


def instructions(checkout: Path, config: str, ticks: int) -> int:
    """Instructions the interpreter ran for ``ticks`` steps of ``checkout``'s ``config``."""
    command = [
        "valgrind",
        "--tool=callgrind",
        "--callgrind-out-file=/dev/null",
        sys.executable,
        "-c",
        TICKS,
        str(checkout / "config" / f"{config}.yaml"),
        str(ticks),
    ]
    environment = {**os.environ, "PYTHONPATH": str(checkout), "PYTHONHASHSEED": "0"}
    run = subprocess.run(  # cwd: `-c` puts it first on sys.path, before PYTHONPATH
        command, capture_output=True, text=True, env=environment, cwd=checkout, check=False
    )
    found = re.search(r"Collected : (\d+)", run.stderr)
    if run.returncode != 0 or found is None:
        raise SystemExit(f"callgrind failed on {checkout} {config}: {run.stderr.strip()[-400:]}")
    return int(found.group(1))


def per_tick(checkout: Path, config: str, ticks: int) -> float:
    return (instructions(checkout, config, ticks) - instructions(checkout, config, 0)) / ticks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="*", default=list(CONFIGS), metavar="CONFIG")
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--against", type=Path, help="another checkout to count the same way")
    args = parser.parse_args()
    if shutil.which("valgrind") is None:  # `tasks.py bench` goes on to the next benchmark
        print("step_instructions: skipped, valgrind is not installed (apt-get install valgrind)")
        return
    header = f"{'config':24s} {'this tree':>10s}"
    if args.against:
        header += f" {str(args.against)[-12:]:>12s} {'ratio':>7s}"
    print(f"instructions per step ({args.ticks} ticks, callgrind)\n{header}")
    for config in args.configs:
        now = per_tick(ROOT, config, args.ticks)
        line = f"{config:24s} {now:10,.0f}"
        if args.against:
            if (args.against / "config" / f"{config}.yaml").exists():
                before = per_tick(args.against, config, args.ticks)
                line += f" {before:12,.0f} {now / before - 1.0:+7.1%}"
            else:
                line += f" {'(no config)':>12s}"
        print(line)


if __name__ == "__main__":
    main()
