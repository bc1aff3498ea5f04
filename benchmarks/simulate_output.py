"""Wall time and output size of a whole ``ppc simulate`` command (issue 11: runs that scale).

Runs ``ppc simulate CONFIG --vehicles N --out DIR [--format F] [--record-hz HZ]`` as a
subprocess (start-up, simulation, run file, plots: what a user waits for), ``--repeat`` times,
and prints the median wall time, the command's CPU time (user + system, all its threads: what
the wall time would be on an idle core, give or take the writer thread's overlap), the
simulation's own wall time from its JSON summary, and the size of the run file and of the whole
output folder. Target: config/paper_bd.yaml with N = 150
in < 15 s, output < 20 MB.

    python benchmarks/simulate_output.py [--config config/paper_bd.yaml] [--vehicles 150]
                                         [--format npz] [--record-hz 100] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "config" / "paper_bd.yaml"))
    parser.add_argument("--vehicles", type=int, default=150)
    parser.add_argument("--format", default="npz", choices=["npz", "parquet", "csv"])
    parser.add_argument("--record-hz", type=float, default=100.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    walls, cpus, sims, sizes, run_sizes = [], [], [], [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as folder:
            out = Path(folder) / "out"
            command = [
                sys.executable,
                "-m",
                "ppc_embedded.cli",
                "simulate",
                args.config,
                "--vehicles",
                str(args.vehicles),
                "--format",
                args.format,
                "--record-hz",
                str(args.record_hz),
                "--out",
                str(out),
                "--json",
            ]
            started = time.perf_counter()
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, check=False)
            walls.append(time.perf_counter() - started)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            if done.returncode not in (0, 1):  # 1 = a funnel was lost, still a complete run
                sys.exit(f"ppc simulate failed ({done.returncode}): {done.stderr.strip()}")
            sims.append(json.loads(done.stdout)["wall_s"])
            files = list(out.iterdir())
            sizes.append(sum(f.stat().st_size for f in files))
            run_sizes.append(sum(f.stat().st_size for f in files if f.stem == "run"))
    print(
        f"ppc simulate {Path(args.config).name} --vehicles {args.vehicles} --format "
        f"{args.format} --record-hz {args.record_hz:g}: median of {args.repeat}: whole command "
        f"{statistics.median(walls):.1f} s, CPU {statistics.median(cpus):.1f} s (simulation "
        f"{statistics.median(sims):.1f} s), "
        f"run file {statistics.median(run_sizes) / 1e6:.1f} MB, output folder "
        f"{statistics.median(sizes) / 1e6:.1f} MB; all walls: "
        + ", ".join(f"{w:.1f}" for w in walls)
    )


if __name__ == "__main__":
    main()
