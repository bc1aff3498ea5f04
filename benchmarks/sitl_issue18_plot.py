"""docs/rover-platoon-issue18.png: the config of issue 18 on ArduPilot Rover SITL (the recorded
2-follower run of tests/data/sitl/) against the simulator, with the rover model it shipped with
and with the model calibrated on SITL (config/ardupilot_rover_20hz.yaml's simulation.vehicle).

    PYTHONPATH=. python benchmarks/sitl_issue18_plot.py [--out docs/rover-platoon-issue18.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from ppc_embedded import load_config
from ppc_embedded.sim.sitl_recording import node_texts, replay, simulated_truth

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "sitl"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "rover-platoon-issue18.png")
    args = parser.parse_args()
    truths = [simulated_truth(DATA / f"platoon-gcs{k}.tlog") for k in range(3)]
    texts = [node_texts(DATA / f"platoon-node{i}.tlog") for i in (1, 2)]
    start = max(next(t for t, text in node if "engaged" in text) for node in texts)
    fault = next(t for t, text in texts[1] if "funnel violation" in text) - start
    issue = load_config(DATA / "ardupilot_rover_20hz_issue18.yaml")
    calibrated = {
        **load_config(ROOT / "config" / "ardupilot_rover_20hz.yaml").raw["simulation"]["vehicle"],
        "reverse": True,
    }
    runs = {
        "simulated, the model it shipped with": issue,
        "simulated, the model calibrated on SITL": issue.replace("simulation", vehicle=calibrated),
    }
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for label, config in runs.items():
        result, t, gaps = replay(config, truths, start)
        for i, ax in enumerate(axes):
            ax.plot(result.t, result.gaps[:, i], label=label)
    for i, ax in enumerate(axes):
        ax.plot(t, gaps[:, i], "k", lw=1.5, label="ArduPilot Rover SITL (true gap)")
        ax.set_ylabel(f"gap {i + 1} [m]")
        ax.set_ylim(0, 6)
        ax.grid(alpha=0.3)
    axes[1].axvline(fault, color="r", ls=":", label=f"node 2: funnel violation ({fault:.2f} s)")
    axes[0].set_title("Issue 18: 2 followers, the shipped config of then (tests/data/sitl)")
    axes[1].set_xlabel("s since the nodes engaged")
    axes[1].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
